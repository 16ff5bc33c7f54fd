//! The evaluation of a point of the box: its run and robustness (an [`Evaluation`] record),
//! and the [`Evaluator`] that caches them and appends each to the resumable [`PARTIAL`] stream.

use super::spec::Problem;
use crate::report::falsify::Evaluation;
use crate::report::gate::{self, Objective};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The value the optimizer sees for a point whose world is not valid.
pub const INVALID: f64 = 1.0e3;

impl Problem {
    /// The robustness of a run with these margins and gate verdict.
    pub fn score(&self, margins: &[gate::Margin], passed: bool) -> f64 {
        let mut rob = gate::robustness(self.spec.objective, margins);
        if self.spec.objective == Objective::Gate && !passed {
            // negative exactly when the gate fails, whatever the margins' rounding
            rob = rob.min(-1e-9);
        }
        if rob.is_finite() { rob } else { INVALID }
    }

    /// Runs the world at `values` and measures its robustness under the objective.
    pub fn evaluate(&self, values: &[f64]) -> Evaluation {
        let mut e = Evaluation {
            index: 0,
            phase: String::new(),
            batch: 0,
            values: values.to_vec(),
            robustness: INVALID,
            verdict: "invalid".into(),
            failed_checks: Vec::new(),
            reasons: Vec::new(),
            margins: Vec::new(),
            clearance_min_m: None,
            clearance_body: None,
        };
        let w = match self.world_at(values) {
            Ok(w) => w,
            Err(m) => {
                e.reasons.push(m.to_string());
                return e;
            }
        };
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let r = crate::sim::simulate(&w);
            let rep = crate::report::build(&w, &r);
            let margins = gate::margins(&w, &r, &rep.checks);
            (r, rep, margins)
        }));
        match outcome {
            Err(_) => {
                e.verdict = "error".into();
                e.robustness = gate::BROKEN;
                e.reasons.push("the run crashed".into());
            }
            Ok((r, rep, margins)) => {
                e.robustness = self.score(&margins, rep.passed);
                e.verdict = if let Some(why) = r.outcome.failure() {
                    e.reasons.push(why);
                    "error"
                } else if rep.passed {
                    "pass"
                } else {
                    "fail"
                }
                .into();
                for c in rep.checks.iter().filter(|c| !c.passed) {
                    e.failed_checks.push(c.name.into());
                    e.reasons.push(c.message.clone());
                }
                if let Some((b, m)) = r.true_clearance() {
                    e.clearance_min_m = Some(m.min_m);
                    e.clearance_body = Some(crate::sim::audit::BODY_NAMES[b].into());
                }
                e.margins = margins;
            }
        }
        e
    }
}

/// Evaluations of one search: the cache of earlier ones (an interrupted search's, then this
/// one's), and the stream they are appended to as they finish.
pub struct Evaluator<'a> {
    problem: &'a Problem,
    cache: Mutex<HashMap<Vec<u64>, Evaluation>>,
    log: Mutex<std::fs::File>,
    log_path: PathBuf,
    failure: Mutex<Option<String>>,
    fresh: std::sync::atomic::AtomicUsize,
    kept: usize,
}

/// Name of the stream of evaluations in an unfinished search's folder.
pub const PARTIAL: &str = "falsify.jsonl.partial";

fn key(values: &[f64]) -> Vec<u64> {
    values.iter().map(|v| v.to_bits()).collect()
}

impl<'a> Evaluator<'a> {
    /// Opens the stream in `dir`, keeping the whole lines of an interrupted search (`resume`)
    /// and rewriting the file with just those, so that a torn last line goes.
    pub fn open(problem: &'a Problem, dir: &Path, resume: bool) -> Result<Self, String> {
        let log_path = dir.join(PARTIAL);
        let mut cache = HashMap::new();
        if resume {
            let text = match std::fs::read_to_string(&log_path) {
                Ok(t) => t,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
                Err(e) => return Err(format!("{}: cannot read: {e}", log_path.display())),
            };
            let whole = text.rfind('\n').map_or("", |i| &text[..i]);
            let mut kept = String::new();
            for l in whole.lines() {
                if let Ok(e) = serde_json::from_str::<Evaluation>(l)
                    && e.values.len() == problem.dims.len()
                {
                    kept += l;
                    kept.push('\n');
                    cache.insert(key(&e.values), e);
                }
            }
            crate::report::write_atomic(&log_path, kept.as_bytes())
                .map_err(|e| format!("{}: cannot write: {e}", log_path.display()))?;
        }
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log_path)
            .map_err(|e| format!("{}: {e}", log_path.display()))?;
        Ok(Self {
            problem,
            kept: cache.len(),
            cache: Mutex::new(cache),
            log: Mutex::new(log),
            log_path,
            failure: Mutex::new(None),
            fresh: Default::default(),
        })
    }

    /// Evaluations kept from an interrupted search.
    pub fn resumed(&self) -> usize {
        self.kept
    }

    /// Evaluations run by this process.
    pub fn fresh(&self) -> usize {
        self.fresh.load(std::sync::atomic::Ordering::SeqCst)
    }

    /// The evaluation at `values`: from the cache, or run and appended to the stream.
    pub fn eval(&self, values: &[f64]) -> Evaluation {
        let k = key(values);
        if let Some(e) = self.cache.lock().unwrap_or_else(|p| p.into_inner()).get(&k) {
            return e.clone();
        }
        let e = self.problem.evaluate(values);
        self.fresh.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        match serde_json::to_string(&e) {
            Ok(line) => {
                use std::io::Write;
                let mut f = self.log.lock().unwrap_or_else(|p| p.into_inner());
                // one write per whole line: a killed search leaves at most one torn line
                if let Err(err) = f
                    .write_all((line + "\n").as_bytes())
                    .and_then(|_| f.sync_data())
                {
                    self.fail(format!("{}: {err}", self.log_path.display()));
                }
            }
            Err(err) => self.fail(err.to_string()),
        }
        self.cache
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(k, e.clone());
        e
    }

    fn fail(&self, m: String) {
        self.failure
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get_or_insert(m);
    }

    /// The first I/O failure, if any.
    pub fn failure(&self) -> Option<String> {
        self.failure
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
}
