//! Falsification: a search of the parameter box for the run that fails, by CMA-ES on a signed
//! robustness value, then a shrink of what it found toward the nominal world.
//!
//! The spec is a sweep file whose parameters have bounds (`uniform = [lo, hi]`, or `range`,
//! whose `start` and `stop` are the bounds), with a `[falsify]` table:
//! ```toml
//! name = "fig2-falsify"
//! base = "../paper-fig2-disturbed.toml"
//! seed = 1
//! [falsify]
//! objective = "gate"      # or clearance, self_collision, goal, tension, qp_failures
//! budget = 200            # evaluations of the search (and of the random baseline)
//! stop = "first"          # or "budget": go on minimizing after the first failure
//! shrink_budget = 40      # evaluations to shrink the counterexample
//! baseline = true         # random sampling at the same budget, for comparison
//! [[parameters]]
//! path = "disturbances.wind_force_n[1]"
//! uniform = [-1.0, 1.0]
//! ```
//!
//! **The search space.** Each parameter is scaled to `u in [0, 1]`; CMA-ES searches `z` in
//! R^n and `u` is `z` reflected into the box (a triangle wave), so that every point it samples
//! is a point of the box and no bound is ever violated. It starts at the nominal world (the
//! base world's values, clamped to the box) with step `sigma` (in units of the box) and
//! restarts with a doubled population from a seeded random point when it converges (IPOP).
//! Each generation is one batch, evaluated in parallel; the order of a batch's evaluations is
//! the order of their points, so that the same spec and seed give the same search on any
//! number of threads. A batch that would go beyond the budget is not started.
//!
//! **Robustness** ([`crate::report::gate::robustness`]): the smallest signed margin of the
//! objective's checks, negative exactly when it fails; a run that broke is the most negative
//! value. A point whose world is not valid (a plate moved onto the start) is recorded as
//! `invalid` and given a large positive value, so that the search leaves it.
//!
//! **Shrinking** ([`shrink`]): each parameter in turn is set back to its nominal value when the
//! run still fails without it; each that must stay is bisected toward its nominal value to the
//! smallest deviation that still fails (to 1/64 of its range).

use super::{SweepError, SweepFile, err, get_path, paths_of, set_path};
use crate::report::falsify::{Dimension, Evaluation, PhaseInfo, Stop};
use crate::report::gate::{self, Objective};
use crate::sim::disturbance::stream_seed;
use crate::world::{World, WorldError, WorldFile};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Most evaluations of one search (and of its baseline).
pub const MAX_EVALS: usize = 10_000;
/// Most evaluations of the shrink.
pub const MAX_SHRINK: usize = 1_000;
/// The value the optimizer sees for a point whose world is not valid.
pub const INVALID: f64 = 1.0e3;

/// When the search stops.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopRule {
    /// At the first batch with a failing run.
    #[default]
    First,
    /// When the budget is spent, minimizing the robustness after the first failure.
    Budget,
}

/// The `[falsify]` table of a spec.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FalsifySpec {
    /// What to falsify.
    pub objective: Objective,
    /// Evaluations of the search.
    pub budget: usize,
    /// When to stop.
    pub stop: StopRule,
    /// Evaluations of the shrink (0: no shrink; the counterexample is the one found).
    pub shrink_budget: usize,
    /// CMA-ES population of the first run (default `4 + 3 ln n`).
    pub population: Option<usize>,
    /// CMA-ES initial step, in units of the box (0, 1].
    pub sigma: f64,
    /// Also sample the box at random with the same budget, for comparison.
    pub baseline: bool,
}

impl Default for FalsifySpec {
    fn default() -> Self {
        Self {
            objective: Objective::Gate,
            budget: 200,
            stop: StopRule::First,
            shrink_budget: 40,
            population: None,
            sigma: 0.3,
            baseline: true,
        }
    }
}

/// Why a budget below one population is refused: the search would run nothing and report
/// "not falsified".
fn budget_message(budget: usize, smallest: usize, n: usize) -> String {
    format!(
        "{budget} evaluations cannot hold one CMA-ES population ({smallest} for {n} parameter{}): the smallest budget is {smallest}",
        if n == 1 { "" } else { "s" }
    )
}

/// A falsification problem: the base world and the box of parameters.
#[derive(Clone, Debug)]
pub struct Problem {
    /// The spec's name.
    pub name: String,
    /// The spec file.
    pub source: String,
    /// The base world.
    pub base: World,
    base_value: toml::Value,
    /// The parameters.
    pub dims: Vec<Dimension>,
    /// The `[falsify]` settings.
    pub spec: FalsifySpec,
    /// Seed of the search.
    pub seed: u64,
    /// Hash of what determines the search (spec text, base world): the key of its unfinished
    /// folder.
    pub hash: String,
}

/// Reads a falsification spec, with `--set PATH=VALUE` overrides of its base world (as `run`
/// takes them: the nominal values and the bounds' checks are those of the overridden world).
impl Problem {
    /// Sets the search budget (`--budget`), refused when it is 0, above [`MAX_EVALS`] or below
    /// one CMA-ES population.
    pub fn set_budget(&mut self, budget: usize) -> Result<(), String> {
        let smallest = first_population(self.dims.len(), self.spec.population);
        if budget > MAX_EVALS {
            return Err(format!("--budget must be at most {MAX_EVALS} evaluations"));
        }
        if budget < smallest {
            return Err(format!(
                "--budget {}",
                budget_message(budget, smallest, self.dims.len())
            ));
        }
        self.spec.budget = budget;
        Ok(())
    }
}

pub fn load(path: &Path, sets: &[String]) -> Result<Problem, SweepError> {
    let file = path.display().to_string();
    let text = crate::world::read_input(path)?;
    load_str(&text, &file, path.parent().unwrap_or(Path::new(".")), sets)
}

/// Reads falsification spec text; `dir` resolves the base world's relative path.
pub fn load_str(
    text: &str,
    file: &str,
    dir: &Path,
    sets: &[String],
) -> Result<Problem, SweepError> {
    let sweep: SweepFile = toml::from_str(text).map_err(|e| {
        if toml::from_str::<toml::Table>(text).is_ok_and(|t| !t.contains_key("base")) {
            err(
                file,
                text,
                "base",
                "a falsification spec is a sweep file: it names its base world with `base = \"world.toml\"`".into(),
            )
        } else {
            crate::world::parse_error(text, file, &e)
        }
    })?;
    let spec = sweep.falsify.clone().unwrap_or_default();
    let base_name = match (&sweep.base, &sweep.bases) {
        (Some(b), None) => b.clone(),
        (_, Some(_)) => {
            return Err(err(
                file,
                text,
                "bases",
                "a falsification searches one base world: give `base`".into(),
            ));
        }
        (None, None) => {
            return Err(err(
                file,
                text,
                "base",
                "a falsification spec names its base world: `base = \"world.toml\"`".into(),
            ));
        }
    };
    if spec.budget == 0 || spec.budget > MAX_EVALS {
        return Err(err(
            file,
            text,
            "falsify.budget",
            format!("must be between 1 and {MAX_EVALS} evaluations"),
        ));
    }
    if spec.shrink_budget > MAX_SHRINK {
        return Err(err(
            file,
            text,
            "falsify.shrink_budget",
            format!("must be at most {MAX_SHRINK} evaluations"),
        ));
    }
    if !(spec.sigma > 0.0 && spec.sigma <= 1.0) {
        return Err(err(
            file,
            text,
            "falsify.sigma",
            "must be in (0, 1] (a fraction of each parameter's range)".into(),
        ));
    }
    if let Some(p) = spec.population
        && !(2..=1000).contains(&p)
    {
        return Err(err(
            file,
            text,
            "falsify.population",
            "must be between 2 and 1000".into(),
        ));
    }
    if sweep.parameters.is_empty() {
        return Err(err(
            file,
            text,
            "parameters",
            "a falsification needs at least one parameter with bounds".into(),
        ));
    }
    let base = if base_name == "builtin" {
        World::default_world()
    } else {
        let p: PathBuf = dir.join(&base_name);
        World::from_path(&p).map_err(|e| {
            if e.field == "<file>" {
                err(
                    file,
                    text,
                    "base",
                    format!("{}: {}", p.display(), e.message),
                )
            } else {
                e
            }
        })?
    };
    let base = super::with_overrides(&base, sets)?;
    let base_value =
        toml::Value::try_from(&base.spec).map_err(|e| err(file, text, "base", e.to_string()))?;
    let mut dims = Vec::new();
    for (i, p) in sweep.parameters.iter().enumerate() {
        let f = |k: &str| format!("parameters[{i}].{k}");
        let paths = paths_of(p, i, file, text)?;
        let (lo, hi, field) = match (&p.uniform, &p.range, &p.values, &p.normal) {
            (Some([lo, hi]), None, None, None) => (*lo, *hi, f("uniform")),
            (None, Some(r), None, None) => (r.start, r.stop, f("range")),
            (None, None, Some(_), None) | (None, None, None, Some(_)) => {
                return Err(err(
                    file,
                    text,
                    &format!("parameters[{i}]"),
                    "a falsification searches between bounds: give `uniform = [lo, hi]` (or a `range`), not `values` or `normal`".into(),
                ));
            }
            _ => {
                return Err(err(
                    file,
                    text,
                    &format!("parameters[{i}]"),
                    "needs bounds: `uniform = [lo, hi]` or `range = {start, stop, step}`".into(),
                ));
            }
        };
        if !(lo.is_finite() && hi.is_finite()) {
            return Err(err(
                file,
                text,
                &field,
                "bounds must be finite numbers".into(),
            ));
        }
        if lo > hi {
            return Err(err(file, text, &field, format!("lo {lo} is above hi {hi}")));
        }
        if lo == hi {
            return Err(err(
                file,
                text,
                &field,
                format!("lo and hi are both {lo}: nothing to search"),
            ));
        }
        let pf = f(if p.path.is_some() { "path" } else { "paths" });
        let current = get_path(&base_value, &paths[0]);
        for path in &paths {
            let mut probe = base_value.clone();
            set_path(&mut probe, path, toml::Value::Float(lo))
                .map_err(|m| err(file, text, &pf, m))?;
            if let Err(e) = probe.try_into::<WorldFile>()
                && e.message().contains("unknown field")
            {
                return Err(err(
                    file,
                    text,
                    &pf,
                    format!(
                        "`{path}` is not a world field: {}",
                        crate::world::user_message(e.message())
                    ),
                ));
            }
        }
        let integer = matches!(current, Some(toml::Value::Integer(_)));
        let nominal = match current {
            Some(toml::Value::Integer(n)) => n as f64,
            Some(toml::Value::Float(x)) => x,
            Some(_) => {
                return Err(err(
                    file,
                    text,
                    &pf,
                    format!("`{}` is not a number in the base world", paths[0]),
                ));
            }
            None => lo,
        }
        .clamp(lo, hi);
        dims.push(Dimension {
            label: p.name.clone().unwrap_or_else(|| paths[0].clone()),
            paths,
            lo,
            hi,
            nominal,
            integer,
        });
    }
    let smallest = first_population(dims.len(), spec.population);
    if spec.budget < smallest {
        return Err(err(
            file,
            text,
            "falsify.budget",
            budget_message(spec.budget, smallest, dims.len()),
        ));
    }
    // the overridden base is in the resolved world, so its text names the search
    let hash = super::fnv_hex(format!("{text}\n{}", base.resolved_toml()).as_bytes());
    let problem = Problem {
        name: sweep.name.clone(),
        source: file.into(),
        base,
        base_value,
        dims,
        spec,
        seed: sweep.seed,
        hash,
    };
    // every bound on its own, before any run: a value the world rejects is named
    let nominal: Vec<f64> = problem.dims.iter().map(|d| d.nominal).collect();
    problem
        .world_at(&nominal)
        .map_err(|m| err(file, text, "base", format!("the nominal world: {m}")))?;
    for (i, d) in problem.dims.iter().enumerate() {
        for v in [d.lo, d.hi] {
            let mut x = nominal.clone();
            x[i] = v;
            if let Err(PointError::Field(m)) = problem.world_at(&x) {
                let field = if sweep.parameters[i].uniform.is_some() {
                    "uniform"
                } else {
                    "range"
                };
                return Err(err(file, text, &format!("parameters[{i}].{field}"), m));
            }
        }
    }
    Ok(problem)
}

/// Why the world at a point of the box is not a world to run.
#[derive(Clone, Debug, PartialEq)]
pub enum PointError {
    /// A value the world's schema or limits reject: the spec's bounds are wrong.
    Field(String),
    /// The start or the goal meets a plate there (a plate moved onto it): the point is
    /// invalid, the spec is not.
    Blocked(String),
}

impl std::fmt::Display for PointError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PointError::Field(m) | PointError::Blocked(m) => f.write_str(m),
        }
    }
}

impl Problem {
    /// The parameters' values at a point of the unit box (integers rounded).
    pub fn values(&self, u: &[f64]) -> Vec<f64> {
        self.dims
            .iter()
            .zip(u)
            .map(|(d, u)| {
                let v = d.lo + u.clamp(0.0, 1.0) * (d.hi - d.lo);
                if d.integer { v.round() } else { v }
            })
            .collect()
    }

    /// The unit-box point of some values.
    pub fn unit(&self, values: &[f64]) -> Vec<f64> {
        self.dims
            .iter()
            .zip(values)
            .map(|(d, v)| (v - d.lo) / (d.hi - d.lo))
            .collect()
    }

    /// The nominal values.
    pub fn nominal(&self) -> Vec<f64> {
        self.dims.iter().map(|d| d.nominal).collect()
    }

    /// The world at `values`, with the base world's seed (so that `run` replays it bit for
    /// bit).
    pub fn world_at(&self, values: &[f64]) -> Result<World, PointError> {
        let mut v = self.base_value.clone();
        for (d, x) in self.dims.iter().zip(values) {
            let value = if d.integer {
                if *x < 0.0 {
                    return Err(PointError::Field(format!(
                        "{} = {x}: must not be negative",
                        d.label
                    )));
                }
                toml::Value::Integer(x.round() as i64)
            } else {
                toml::Value::Float(*x)
            };
            for p in &d.paths {
                set_path(&mut v, p, value.clone()).map_err(PointError::Field)?;
            }
        }
        let wf: WorldFile = v.try_into().map_err(|e: toml::de::Error| {
            PointError::Field(crate::world::user_message(e.message()))
        })?;
        let shown = |e: WorldError| format!("`{}`: {}", e.field, e.message);
        let w = World::from_spec_unplaced(wf, "", &self.base.source)
            .map_err(|e| PointError::Field(shown(e)))?;
        w.check_start_clear("")
            .map_err(|e| PointError::Blocked(shown(e)))?;
        Ok(w)
    }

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
                e.verdict =
                    if let crate::sim::RunOutcome::PlantFailed { t_s, error } = &r.outcome {
                        e.reasons
                            .push(format!("the plant failed at t = {t_s:.3} s: {error}"));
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

/// Settings of a search on the unit box.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Most evaluations.
    pub budget: usize,
    /// Seed.
    pub seed: u64,
    /// Stop at the first batch with a negative value.
    pub stop_at_first: bool,
    /// Population of the first CMA-ES run (default `4 + 3 ln n`).
    pub population: Option<usize>,
    /// Initial step, in units of the box.
    pub sigma: f64,
}

/// What a search on the unit box evaluated, in order.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    /// The points.
    pub points: Vec<Vec<f64>>,
    /// Their values.
    pub values: Vec<f64>,
    /// The batch of each.
    pub batches: Vec<usize>,
    /// Evaluations spent when the first negative value was known (the whole batch).
    pub first_failure_after: Option<usize>,
    /// CMA-ES restarts.
    pub restarts: usize,
    /// Whether it stopped at a failure (else: the budget, or `abort`).
    pub falsified: bool,
}

impl Trace {
    fn push_batch(&mut self, mut batch: Vec<(Vec<f64>, f64)>, stop_at_first: bool) -> bool {
        // the order of a batch is its points' (threads finish in any order)
        batch.sort_by(|a, b| {
            a.0.iter()
                .zip(&b.0)
                .map(|(x, y)| x.total_cmp(y))
                .find(|o| o.is_ne())
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        let k = self.batches.last().map_or(0, |b| b + 1);
        for (p, v) in batch {
            self.points.push(p);
            self.values.push(v);
            self.batches.push(k);
        }
        if self.first_failure_after.is_none() && self.values.iter().any(|v| *v < 0.0) {
            self.first_failure_after = Some(self.values.len());
        }
        stop_at_first && self.first_failure_after.is_some()
    }

    /// The phase's tally.
    pub fn info(&self) -> PhaseInfo {
        PhaseInfo {
            evaluations: self.values.len(),
            first_failure_after: self.first_failure_after,
            best_robustness: self.values.iter().copied().fold(f64::INFINITY, f64::min),
            restarts: self.restarts,
            stop: if self.falsified {
                Stop::Falsified
            } else {
                Stop::Budget
            },
        }
    }
}

/// `z` reflected into [0, 1] (a triangle wave of period 2).
fn reflect(z: f64) -> f64 {
    let t = z.rem_euclid(2.0);
    if t <= 1.0 { t } else { 2.0 - t }
}

/// CMA-ES with IPOP restarts on the unit box, minimizing `f`, from `x0`. Each generation is a
/// The first CMA-ES population for `n` parameters: the spec's, else `4 + 3 ln n` (Hansen's
/// default), at least 2.
pub fn first_population(n: usize, population: Option<usize>) -> usize {
    population
        .unwrap_or(4 + (3.0 * (n.max(1) as f64).ln()).floor() as usize)
        .max(2)
}

/// batch evaluated in parallel on the current rayon pool; `abort` is asked after each batch
/// (an I/O failure of the caller stops the search).
pub fn cma_es(
    x0: &[f64],
    s: &Settings,
    f: &(dyn Fn(&[f64]) -> f64 + Sync),
    abort: &dyn Fn() -> bool,
    on_batch: &mut dyn FnMut(&Trace),
) -> Trace {
    let n = x0.len();
    let mut trace = Trace::default();
    let base_lambda = first_population(n, s.population);
    let mut restart_rng = ChaCha8Rng::seed_from_u64(stream_seed(s.seed, 0xC3A));
    for run in 0usize.. {
        let lambda = base_lambda.saturating_mul(1usize << run.min(20));
        if trace.values.len() + lambda > s.budget {
            break;
        }
        let mean: Vec<f64> = if run == 0 {
            x0.to_vec()
        } else {
            (0..n).map(|_| restart_rng.random::<f64>()).collect()
        };
        let batch: Mutex<Vec<(Vec<f64>, f64)>> = Mutex::new(Vec::with_capacity(lambda));
        let objective = |z: &cmaes::DVector<f64>| {
            let u: Vec<f64> = z.iter().map(|v| reflect(*v)).collect();
            let v = f(&u);
            batch.lock().unwrap_or_else(|p| p.into_inner()).push((u, v));
            if v.is_finite() { v } else { INVALID }
        };
        let Ok(mut state) = cmaes::CMAESOptions::new(mean, s.sigma)
            .population_size(lambda)
            .seed(stream_seed(s.seed, run as u64))
            .build(objective)
        else {
            break;
        };
        if run > 0 {
            trace.restarts += 1;
        }
        loop {
            if trace.values.len() + lambda > s.budget {
                return trace;
            }
            let end = state.next_parallel();
            let b = std::mem::take(&mut *batch.lock().unwrap_or_else(|p| p.into_inner()));
            let stop = trace.push_batch(b, s.stop_at_first);
            on_batch(&trace);
            if stop {
                trace.falsified = true;
                return trace;
            }
            if abort() {
                return trace;
            }
            if end.is_some() {
                break;
            }
        }
    }
    trace
}

/// Random sampling of the unit box at the same budget, in batches of `batch` (seeded, its
/// draws in a fixed order).
pub fn random_search(
    n: usize,
    s: &Settings,
    batch: usize,
    f: &(dyn Fn(&[f64]) -> f64 + Sync),
    abort: &dyn Fn() -> bool,
    on_batch: &mut dyn FnMut(&Trace),
) -> Trace {
    use rayon::prelude::*;
    let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(s.seed, 0x5A4D));
    let mut trace = Trace::default();
    while trace.values.len() < s.budget {
        let k = batch.max(1).min(s.budget - trace.values.len());
        let pts: Vec<Vec<f64>> = (0..k)
            .map(|_| (0..n).map(|_| rng.random::<f64>()).collect())
            .collect();
        let vals: Vec<f64> = pts.par_iter().map(|p| f(p)).collect();
        let bno = trace.batches.last().map_or(0, |b| b + 1);
        for (p, v) in pts.into_iter().zip(vals) {
            trace.points.push(p);
            trace.values.push(v);
            trace.batches.push(bno);
            if trace.first_failure_after.is_none() && v < 0.0 {
                // a draw's own count: random sampling needs no batch to know it
                trace.first_failure_after = Some(trace.values.len());
            }
        }
        on_batch(&trace);
        if s.stop_at_first && trace.first_failure_after.is_some() {
            trace.falsified = true;
            break;
        }
        if abort() {
            break;
        }
    }
    trace
}

/// Shrinks a failing point toward `nominal` (both in values): each parameter is set back to
/// its nominal value when the point still fails without it, then each that must stay is
/// bisected toward nominal to the smallest deviation that still fails, to `1/64` of `span`
/// (its range). `fails` evaluates a point; at most `budget` calls. Returns the smallest failing
/// point found (the start, if nothing smaller fails).
pub fn shrink(
    failing: &[f64],
    nominal: &[f64],
    span: &[f64],
    budget: usize,
    fails: &mut dyn FnMut(&[f64]) -> bool,
) -> Vec<f64> {
    let n = failing.len();
    let mut x = failing.to_vec();
    let mut used = 0;
    let mut try_point = |y: &[f64], used: &mut usize| -> Option<bool> {
        if *used >= budget {
            return None;
        }
        *used += 1;
        Some(fails(y))
    };
    for i in 0..n {
        if x[i] == nominal[i] {
            continue;
        }
        let mut y = x.clone();
        y[i] = nominal[i];
        match try_point(&y, &mut used) {
            Some(true) => x = y,
            Some(false) => {}
            None => return x,
        }
    }
    for i in 0..n {
        if x[i] == nominal[i] {
            continue;
        }
        // t = 0 passes (the first pass kept it), t = 1 fails
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        let far = x[i];
        while (hi - lo) * (far - nominal[i]).abs() > span[i] / 64.0 {
            let t = 0.5 * (lo + hi);
            let mut y = x.clone();
            y[i] = nominal[i] + t * (far - nominal[i]);
            match try_point(&y, &mut used) {
                Some(true) => {
                    hi = t;
                    x = y;
                }
                Some(false) => lo = t,
                None => return x,
            }
        }
    }
    x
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

/// The outcome of a whole falsification.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// Every evaluation, in order: the search, the random baseline, the shrink.
    pub evaluations: Vec<Evaluation>,
    /// The search's tally.
    pub search: PhaseInfo,
    /// The baseline's tally.
    pub random: Option<PhaseInfo>,
    /// Index of the lowest robustness.
    pub worst: usize,
    /// Index of the minimal failing evaluation.
    pub minimal: Option<usize>,
}

/// Runs the search, the baseline and the shrink through `ev`; `progress` hears each batch
/// (phase, evaluations, best so far).
pub fn falsify(
    problem: &Problem,
    ev: &Evaluator,
    jobs: usize,
    progress: &mut (dyn FnMut(&str, usize, f64) + Send),
) -> Result<Outcome, String> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.max(1))
        .build()
        .map_err(|e| format!("cannot start {jobs} threads: {e}"))?;
    let spec = &problem.spec;
    let settings = Settings {
        budget: spec.budget,
        seed: problem.seed,
        stop_at_first: spec.stop == StopRule::First,
        population: spec.population,
        sigma: spec.sigma,
    };
    let f = |u: &[f64]| ev.eval(&problem.values(u)).robustness;
    let abort = || ev.failure().is_some();
    let x0 = problem.unit(&problem.nominal());
    let search = pool.install(|| {
        cma_es(&x0, &settings, &f, &abort, &mut |t| {
            progress("search", t.values.len(), t.info().best_robustness)
        })
    });
    if let Some(e) = ev.failure() {
        return Err(e);
    }
    let mut evals: Vec<Evaluation> = Vec::new();
    let add = |phase: &str, u: &[f64], batch: usize, evals: &mut Vec<Evaluation>| {
        let mut e = ev.eval(&problem.values(u));
        e.index = evals.len();
        e.phase = phase.into();
        e.batch = batch;
        evals.push(e);
    };
    for (p, b) in search.points.iter().zip(&search.batches) {
        add("search", p, *b, &mut evals);
    }
    let random = if spec.baseline {
        let batch = search.batches.iter().filter(|b| **b == 0).count().max(jobs);
        let t = pool.install(|| {
            random_search(problem.dims.len(), &settings, batch, &f, &abort, &mut |t| {
                progress("random", t.values.len(), t.info().best_robustness)
            })
        });
        if let Some(e) = ev.failure() {
            return Err(e);
        }
        for (p, b) in t.points.iter().zip(&t.batches) {
            add("random", p, *b, &mut evals);
        }
        Some(t.info())
    } else {
        None
    };
    // shrink the deepest failure of the search (or of the baseline, if only it failed)
    let lowest = |phase: &str| {
        evals
            .iter()
            .filter(|e| e.phase == phase && e.falsifies())
            .min_by(|a, b| a.robustness.total_cmp(&b.robustness))
            .map(|e| e.values.clone())
    };
    let start = lowest("search").or_else(|| lowest("random"));
    let mut minimal = None;
    if let Some(start) = start {
        let nominal = problem.nominal();
        let span: Vec<f64> = problem.dims.iter().map(|d| d.hi - d.lo).collect();
        let mut tried: Vec<Vec<f64>> = Vec::new();
        let small = shrink(&start, &nominal, &span, spec.shrink_budget, &mut |y| {
            let y = problem.values(&problem.unit(y));
            tried.push(y.clone());
            let e = ev.eval(&y);
            progress("shrink", tried.len(), e.robustness);
            e.falsifies()
        });
        if let Some(e) = ev.failure() {
            return Err(e);
        }
        let batch0 = evals.last().map_or(0, |e| e.batch + 1);
        for (k, y) in tried.iter().enumerate() {
            add("shrink", &problem.unit(y), batch0 + k, &mut evals);
        }
        let small = problem.values(&problem.unit(&small));
        minimal = evals
            .iter()
            .rev()
            .find(|e| e.values == small && e.falsifies())
            .or_else(|| evals.iter().find(|e| e.values == start))
            .map(|e| e.index);
    }
    let worst = evals
        .iter()
        .filter(|e| e.verdict != "invalid")
        .min_by(|a, b| a.robustness.total_cmp(&b.robustness))
        .or(evals.first())
        .map_or(0, |e| e.index);
    Ok(Outcome {
        evaluations: evals,
        search: search.info(),
        random,
        worst,
        minimal,
    })
}

/// A found world, as the TOML file that `run` replays: the base world at the evaluation's
/// values, with the base world's seed, named after the search.
pub fn found_world(
    problem: &Problem,
    e: &Evaluation,
    label: &str,
) -> Result<(World, String), String> {
    let mut w = problem.world_at(&e.values).map_err(|e| e.to_string())?;
    w.spec.name = format!("{}-{label}", problem.name);
    let values: Vec<String> = problem
        .dims
        .iter()
        .zip(&e.values)
        .map(|(d, v)| format!("{} = {}", d.label, crate::report::falsify::show(d, *v)))
        .collect();
    w.spec.description = format!(
        "{label} world of falsification {}, evaluation {}: {}",
        problem.name,
        e.index,
        values.join(", ")
    );
    let mut text = format!(
        "# Found by `quadpulley falsify {}` (seed {}), evaluation {} ({}): robustness {:?}, {}.\n# Every default is filled in; `quadpulley run` on this file replays the run bit for bit.\n",
        problem.source, problem.seed, e.index, e.phase, e.robustness, e.verdict
    );
    text += &w.resolved_toml();
    Ok((w, text))
}

/// Writes the outputs of a falsification into `dir`: `falsify.jsonl`, `falsify.json`,
/// `worst.toml` and `minimal.toml` with their runs under `runs/`, `convergence.svg`,
/// `report.html`, `junit.xml`. The runs of the found worlds are run again from their TOML
/// text: the robustness they give is checked against the search's.
pub fn write_outputs(
    problem: &Problem,
    out: &Outcome,
    dir: &Path,
    command: &str,
) -> Result<crate::report::falsify::FalsifyInfo, String> {
    use crate::report::{self, write_atomic};
    let io = |what: &str, e: std::io::Error| format!("{}: cannot write {what}: {e}", dir.display());
    let mut jsonl = String::new();
    for e in &out.evaluations {
        jsonl += &serde_json::to_string(e).map_err(|e| e.to_string())?;
        jsonl.push('\n');
    }
    write_atomic(&dir.join("falsify.jsonl"), jsonl.as_bytes())
        .map_err(|e| io("falsify.jsonl", e))?;
    let mut found = vec![("worst", out.worst)];
    if let Some(m) = out.minimal {
        found.push(("minimal", m));
    }
    for (label, i) in &found {
        let e = &out.evaluations[*i];
        let (_, text) = found_world(problem, e, label)?;
        let file = format!("{label}.toml");
        write_atomic(&dir.join(&file), text.as_bytes()).map_err(|e| io(&file, e))?;
        if e.margins.is_empty() {
            // a run that crashed (or an invalid world) has no run to replay
            continue;
        }
        // the replay: the world read back from its own text
        let w = World::from_str(&text, &file).map_err(|e| e.to_string())?;
        let r = crate::sim::simulate(&w);
        let rep = report::build(&w, &r);
        let again = problem.score(&gate::margins(&w, &r, &rep.checks), rep.passed);
        if again.to_bits() != e.robustness.to_bits() {
            return Err(format!(
                "the {label} world did not replay: the search saw {} (robustness {}), the replay {} ({again})",
                e.verdict,
                e.robustness,
                if rep.passed { "pass" } else { "fail" }
            ));
        }
        report::write_outputs(&dir.join("runs").join(label), &w, &r, &rep)
            .map_err(|e| io(&format!("runs/{label}"), e))?;
    }
    let finding = match out.minimal {
        Some(m) => crate::report::falsify::describe(&problem.dims, &out.evaluations[m]),
        None => String::new(),
    };
    let info = crate::report::falsify::FalsifyInfo {
        name: problem.name.clone(),
        spec: problem.source.clone(),
        base: problem.base.spec.name.clone(),
        seed: problem.seed,
        objective: problem.spec.objective,
        budget: problem.spec.budget,
        dimensions: problem.dims.clone(),
        search: out.search.clone(),
        random: out.random.clone(),
        worst: out.worst,
        minimal: out.minimal,
        finding,
        versions: report::versions(),
        command: command.into(),
    };
    let mut text = serde_json::to_string_pretty(&info).map_err(|e| e.to_string())?;
    text.push('\n');
    write_atomic(&dir.join("falsify.json"), text.as_bytes()).map_err(|e| io("falsify.json", e))?;
    let of = |phase: &str| -> Vec<f64> {
        out.evaluations
            .iter()
            .filter(|e| e.phase == phase)
            .map(|e| e.robustness)
            .collect()
    };
    let (search, random) = (of("search"), of("random"));
    let mut series: Vec<(&str, &[f64])> = vec![("CMA-ES", &search)];
    if out.random.is_some() {
        series.push(("random sampling", &random));
    }
    let svg = crate::report::falsify::convergence_svg(&series, problem.spec.budget)?;
    write_atomic(&dir.join("convergence.svg"), svg.as_bytes())
        .map_err(|e| io("convergence.svg", e))?;
    let inline = svg.trim_start_matches("<?xml version=\"1.0\" encoding=\"UTF-8\"?>");
    write_atomic(
        &dir.join("report.html"),
        crate::report::falsify::page(&info, &out.evaluations, inline).as_bytes(),
    )
    .map_err(|e| io("report.html", e))?;
    let junit = crate::report::falsify::junit(&info, &out.evaluations)?;
    write_atomic(&dir.join("junit.xml"), junit.as_bytes()).map_err(|e| io("junit.xml", e))?;
    Ok(info)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(budget: usize, seed: u64, first: bool) -> Settings {
        Settings {
            budget,
            seed,
            stop_at_first: first,
            population: None,
            sigma: 0.3,
        }
    }

    #[test]
    fn cma_es_finds_the_known_minimum_of_a_shifted_ellipsoid() {
        // f(u) = sum_i 10^(i/2) (u_i - c_i)^2, minimum 0 at c (inside the box)
        let c = [0.81, 0.23, 0.67, 0.12];
        let f = |u: &[f64]| {
            u.iter()
                .zip(c)
                .enumerate()
                .map(|(i, (x, ci))| 10f64.powf(i as f64 / 2.0) * (x - ci).powi(2))
                .sum::<f64>()
        };
        let t = cma_es(
            &[0.5; 4],
            &settings(3000, 1, false),
            &f,
            &|| false,
            &mut |_| {},
        );
        let best = t
            .values
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .unwrap();
        assert!(*best.1 < 1e-8, "best {}", best.1);
        for (x, ci) in t.points[best.0].iter().zip(c) {
            assert!((x - ci).abs() < 1e-3, "{x} vs {ci}");
        }
        assert!(t.values.len() <= 3000);
        // every point it evaluated is in the box
        assert!(t.points.iter().flatten().all(|x| (0.0..=1.0).contains(x)));
    }

    #[test]
    fn a_minimum_on_the_bound_is_reached_through_the_reflection() {
        let f = |u: &[f64]| u[0] + (u[1] - 0.5).powi(2);
        let t = cma_es(
            &[0.9, 0.1],
            &settings(2000, 4, false),
            &f,
            &|| false,
            &mut |_| {},
        );
        let best = t.values.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(best < 1e-6, "{best}");
    }

    #[test]
    fn the_same_seed_gives_the_same_search_on_any_number_of_threads() {
        let f = |u: &[f64]| (u[0] - 0.3).powi(2) + (u[1] - 0.9).powi(2) - 0.001;
        let run = |threads: usize, seed: u64| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                cma_es(
                    &[0.5, 0.5],
                    &settings(400, seed, true),
                    &f,
                    &|| false,
                    &mut |_| {},
                )
            })
        };
        let (a, b) = (run(1, 7), run(2, 7));
        assert_eq!(a.points, b.points);
        assert_eq!(a.values, b.values);
        assert!(a.falsified && a.first_failure_after.is_some());
        // stops at the first batch with a negative value
        let last_batch = *a.batches.last().unwrap();
        assert!(a.values[..a.values.len()].iter().any(|v| *v < 0.0));
        assert!(
            a.values
                .iter()
                .zip(&a.batches)
                .filter(|(_, b)| **b < last_batch)
                .all(|(v, _)| *v >= 0.0)
        );
        assert_ne!(run(1, 8).points, a.points);
    }

    #[test]
    fn the_budget_is_never_exceeded_and_restarts_double_the_population() {
        // a flat function: CMA-ES stops on TolFun and restarts
        let f = |_: &[f64]| 1.0;
        let t = cma_es(
            &[0.5; 3],
            &settings(500, 3, true),
            &f,
            &|| false,
            &mut |_| {},
        );
        assert!(t.values.len() <= 500);
        assert!(t.restarts >= 1, "{}", t.restarts);
        let first = t.batches.iter().filter(|b| **b == 0).count();
        let last = *t.batches.last().unwrap();
        let last_size = t.batches.iter().filter(|b| **b == last).count();
        assert!(last_size >= 2 * first, "{first} then {last_size}");
    }

    #[test]
    fn random_search_is_seeded_and_counts_its_first_failure_exactly() {
        let f = |u: &[f64]| u[0] - 0.05;
        let a = random_search(2, &settings(300, 5, true), 4, &f, &|| false, &mut |_| {});
        let b = random_search(2, &settings(300, 5, true), 7, &f, &|| false, &mut |_| {});
        let n = a.first_failure_after.unwrap();
        assert!(a.values[n - 1] < 0.0 && a.values[..n - 1].iter().all(|v| *v >= 0.0));
        // the draws do not depend on the batch size
        assert_eq!(a.points[..n], b.points[..n]);
    }

    #[test]
    fn shrink_finds_the_one_parameter_that_matters() {
        // fails when x1 > 0.31, whatever the others
        let mut calls = 0;
        let mut fails = |y: &[f64]| {
            calls += 1;
            y[1] > 0.31
        };
        let x = shrink(
            &[0.8, 0.9, -0.7],
            &[0.0, 0.0, 0.0],
            &[2.0, 2.0, 2.0],
            100,
            &mut fails,
        );
        assert_eq!(x[0], 0.0);
        assert_eq!(x[2], 0.0);
        assert!(x[1] > 0.31 && x[1] < 0.31 + 2.0 / 64.0 + 1e-12, "{}", x[1]);
        assert!(calls <= 3 + 8, "{calls}");
        // the budget holds
        let mut n = 0;
        shrink(&[0.8, 0.9, -0.7], &[0.0; 3], &[2.0; 3], 2, &mut |_| {
            n += 1;
            true
        });
        assert_eq!(n, 2);
    }
}
