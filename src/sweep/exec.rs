//! Running a plan (or a shard of it) in parallel and writing its outputs.
//!
//! A sweep works in `<out>.partial/` beside its output folder (see [`open_partial`]), locked
//! while it runs. Each run's small summary streams to `runs.jsonl.partial` as it finishes and its
//! own pages go to `runs/<id>/`; trajectories are never held for more than the run that made
//! them. A killed sweep leaves that folder, and the same command resumes it: the runs done are
//! kept, the rest run. At the end the outputs are written there, `runs.jsonl` (plan order),
//! `summary.csv`, `junit.xml`, `report.html`, `shard.json`, and the folder takes the output
//! folder's place at once ([`crate::report::output::Staging::commit`]). A run that panics or
//! fails numerically is recorded as an error and the sweep goes on; an I/O failure stops it.

use super::{GateMode, Plan, PlannedRun};
use crate::report::output::{self, MARKER, Marker, Staging};
pub use crate::report::summary::{Metrics, RunSummary, ShardInfo, worst_key};
use crate::report::{self, write_atomic};
use crate::sim;
use std::io::Write;
use std::path::Path;
use std::sync::Mutex;

/// Runs one planned run; writes its pages to `dir/runs/<id>/`. `Err` when the pages could not
/// be written (an I/O failure of the sweep, not an outcome of the run).
pub fn run_one(plan: &Plan, run: &PlannedRun, dir: &Path) -> Result<RunSummary, String> {
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let w = &run.world;
        let r = sim::simulate(w);
        let rep = report::build(w, &r);
        let ctx = report::html::RunContext {
            back: "../../report.html".into(),
            label: format!("sweep {}", plan.spec.name),
            command: format!(
                "quadpulley run --from-sweep {} --id {}",
                plan.source, run.id
            ),
        };
        let stamp = serde_json::json!({
            "name": plan.spec.name,
            "plan_hash": plan.hash,
            "id": run.id,
            "index": run.index,
            "seed": run.seed,
            "gate": plan.spec.gate,
        });
        let page_dir = dir.join("runs").join(&run.id);
        let pages = report::write_run_page(&page_dir, w, &r, &rep, &ctx, stamp).err();
        (r, rep, pages)
    }));
    let base = |verdict: &str, reasons: Vec<String>| RunSummary {
        index: run.index,
        id: run.id.clone(),
        seed: run.seed,
        params: run.params.clone(),
        verdict: verdict.into(),
        reasons,
        failed_checks: Vec::new(),
        metrics: None,
        headline: String::new(),
    };
    match outcome {
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "panic".into());
            Ok(base("error", vec![format!("the run crashed: {msg}")]))
        }
        Ok((r, rep, pages)) => {
            let mut s = base(rep.verdict.as_str(), Vec::new());
            if let Some(why) = r.outcome.failure() {
                s.verdict = "error".into();
                s.reasons.push(match r.outcome {
                    sim::RunOutcome::PlantFailed { .. } => format!("numerical failure: {why}"),
                    _ => why,
                });
            }
            if let Some(e) = pages {
                return Err(format!("run {}: cannot write its pages: {e}", run.id));
            }
            for c in rep.checks.iter().filter(|c| !c.passed) {
                s.failed_checks.push(c.name.into());
                s.reasons.push(c.message.clone());
            }
            s.headline = report::headline(&run.world, &r, &rep);
            let overall = r.true_clearance();
            let step: Vec<f64> = r.samples.iter().map(|x| x.info.time_ms).collect();
            let st = report::Stats::of(&step);
            s.metrics = Some(Metrics {
                clearance_min_m: overall.map(|(_, m)| m.min_m),
                clearance_body: overall.map(|(b, _)| sim::audit::BODY_NAMES[b].to_string()),
                clearance_obstacle: overall.map(|(_, m)| m.obstacle.clone()),
                point_clearance_min_m: r.point_clearance.as_ref().map(|c| c.min_m),
                final_load_error_m: report::final_load_error(&run.world, &r),
                min_tension_n: r.cable.min_tension_n,
                collisions: r.collisions.len(),
                slack_events: r.cable.slack_events.len(),
                qp_failures: r.samples.iter().map(|x| x.info.qp_failures).sum(),
                step_ms_median: st.median,
                step_ms_max: st.max,
                mismatch_load_position_rms_m: r.mismatch["one_step"]["load_position_m"]["rms"]
                    .as_f64()
                    .unwrap_or(0.0),
                real_time_factor: r.final_time / r.total_wall_s.max(1e-9),
            });
            Ok(s)
        }
    }
}

/// Selects shard `k` of `n` (1-based): runs with `index % n == k - 1`.
pub fn shard_runs(plan: &Plan, k: usize, n: usize) -> Vec<&PlannedRun> {
    plan.runs.iter().filter(|r| r.index % n == k - 1).collect()
}

/// Verdict of a set of runs under the sweep's gate: (passed, pass rate), an expected failure
/// counted as meeting its expectation.
pub fn gate(summaries: &[RunSummary], g: &super::SweepGate) -> (bool, f64) {
    let n = summaries.len().max(1);
    // an expected failure meets its world's expectation, as a pass does
    let pass = summaries
        .iter()
        .filter(|s| s.verdict == "pass" || s.verdict == "xfail")
        .count();
    let rate = pass as f64 / n as f64;
    let ok = match g.mode {
        GateMode::Every => pass == summaries.len(),
        GateMode::PassRate => rate >= g.min_pass_rate,
    };
    (ok, rate)
}

/// Name of the streaming results file in an unfinished sweep's folder.
pub const PARTIAL: &str = "runs.jsonl.partial";

/// Runs `runs` on `jobs` threads into `dir`, appending each finished run's line to
/// [`PARTIAL`] as it ends; `progress` reports each (counting from `done_before`). The first
/// I/O failure stops the sweep: no new run starts, and it is the error.
pub fn run_all(
    plan: &Plan,
    runs: &[&PlannedRun],
    dir: &Path,
    jobs: usize,
    done_before: usize,
    progress: &(dyn Fn(usize, usize, &RunSummary) + Sync),
) -> Result<Vec<RunSummary>, String> {
    let partial = dir.join(PARTIAL);
    let io = |e: std::io::Error| format!("{}: {e}", partial.display());
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&partial)
        .map_err(io)?;
    let file = Mutex::new(file);
    let failed: Mutex<Option<String>> = Mutex::new(None);
    let stop = std::sync::atomic::AtomicBool::new(false);
    let done = Mutex::new(Vec::with_capacity(runs.len()));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.max(1))
        .build()
        .map_err(|e| format!("cannot start {jobs} threads: {e}"))?;
    let total = done_before + runs.len();
    let fail = |m: String| {
        stop.store(true, std::sync::atomic::Ordering::SeqCst);
        let mut f = failed.lock().unwrap_or_else(|p| p.into_inner());
        f.get_or_insert(m);
    };
    pool.install(|| {
        use rayon::prelude::*;
        runs.par_iter().for_each(|r| {
            if stop.load(std::sync::atomic::Ordering::SeqCst) {
                return;
            }
            let s = match run_one(plan, r, dir) {
                Ok(s) => s,
                Err(e) => return fail(e),
            };
            let line = match serde_json::to_string(&s) {
                Ok(l) => l + "\n",
                Err(e) => return fail(format!("run {}: {e}", s.id)),
            };
            {
                let mut f = file.lock().unwrap_or_else(|p| p.into_inner());
                // one write per whole line: a killed sweep leaves at most one torn line
                if let Err(e) = f.write_all(line.as_bytes()).and_then(|_| f.sync_data()) {
                    return fail(io(e));
                }
            }
            let mut d = done.lock().unwrap_or_else(|p| p.into_inner());
            d.push(s);
            progress(done_before + d.len(), total, d.last().expect("just pushed"));
        });
    });
    if let Some(e) = failed.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    let mut out = done.into_inner().unwrap_or_else(|p| p.into_inner());
    out.sort_by_key(|s| s.index);
    Ok(out)
}

/// The runs already done in an unfinished sweep's folder: whole, parseable lines of
/// [`PARTIAL`] whose run is in `wanted` and whose pages are there (a run that broke has
/// none). The file is rewritten with just those lines, so that a torn last line goes.
pub fn resume_done(dir: &Path, wanted: &[&PlannedRun]) -> Result<Vec<RunSummary>, String> {
    let partial = dir.join(PARTIAL);
    let text = match std::fs::read_to_string(&partial) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(format!("{}: cannot read: {e}", partial.display())),
    };
    let want: std::collections::HashMap<&str, usize> =
        wanted.iter().map(|r| (r.id.as_str(), r.index)).collect();
    let mut seen = std::collections::HashSet::new();
    let mut kept = Vec::new();
    let mut lines = String::new();
    let whole = text.rfind('\n').map_or("", |i| &text[..i]);
    for l in whole.lines() {
        let Ok(s) = serde_json::from_str::<RunSummary>(l) else {
            continue;
        };
        let pages = dir.join("runs").join(&s.id);
        let complete = s.verdict == "error"
            || (pages.join(report::RUN_PAGE_JSON).is_file()
                && pages.join(report::RUN_PAGE_HTML).is_file());
        if want.get(s.id.as_str()) == Some(&s.index) && complete && seen.insert(s.id.clone()) {
            lines += l;
            lines.push('\n');
            kept.push(s);
        }
    }
    write_atomic(&partial, lines.as_bytes())
        .map_err(|e| format!("{}: cannot write: {e}", partial.display()))?;
    kept.sort_by_key(|s| s.index);
    Ok(kept)
}

/// Writes the combined outputs of `summaries` (plan order) into `dir`.
pub fn write_outputs(
    dir: &Path,
    info: &ShardInfo,
    summaries: &[RunSummary],
) -> std::io::Result<bool> {
    std::fs::create_dir_all(dir)?;
    let mut jsonl = String::new();
    for s in summaries {
        jsonl += &serde_json::to_string(s).map_err(std::io::Error::other)?;
        jsonl.push('\n');
    }
    write_atomic(&dir.join("runs.jsonl"), jsonl.as_bytes())?;
    write_atomic(&dir.join("summary.csv"), &summary_csv(info, summaries)?)?;
    write_atomic(&dir.join("junit.xml"), junit(info, summaries)?.as_bytes())?;
    let (ok, _) = gate(summaries, &info.gate);
    write_atomic(
        &dir.join("report.html"),
        report::html::sweep_page(info, summaries, ok).as_bytes(),
    )?;
    let mut text = serde_json::to_string_pretty(info).map_err(std::io::Error::other)?;
    text.push('\n');
    write_atomic(&dir.join("shard.json"), text.as_bytes())?;
    Ok(ok)
}

fn summary_csv(info: &ShardInfo, summaries: &[RunSummary]) -> std::io::Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut head: Vec<String> = vec!["index".into(), "id".into(), "seed".into()];
    head.extend(info.labels.iter().cloned());
    head.extend(
        [
            "verdict",
            "failed_checks",
            "clearance_min_m",
            "clearance_body",
            "point_clearance_min_m",
            "final_load_error_m",
            "min_tension_n",
            "collisions",
            "slack_events",
            "qp_failures",
            "step_ms_median",
            "step_ms_max",
            "mismatch_load_position_rms_m",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    w.write_record(&head).map_err(std::io::Error::other)?;
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.6}")).unwrap_or_default();
    for s in summaries {
        let mut row = vec![s.index.to_string(), s.id.clone(), s.seed.to_string()];
        for l in &info.labels {
            row.push(
                s.params
                    .iter()
                    .find(|(k, _)| k == l)
                    .map(|(_, v)| crate::report::summary::param_text(v))
                    .unwrap_or_default(),
            );
        }
        row.push(s.verdict.clone());
        row.push(s.failed_checks.join(";"));
        match &s.metrics {
            Some(m) => row.extend([
                opt(m.clearance_min_m),
                m.clearance_body.clone().unwrap_or_default(),
                opt(m.point_clearance_min_m),
                format!("{:.6}", m.final_load_error_m),
                format!("{:.6}", m.min_tension_n),
                m.collisions.to_string(),
                m.slack_events.to_string(),
                m.qp_failures.to_string(),
                format!("{:.4}", m.step_ms_median),
                format!("{:.4}", m.step_ms_max),
                format!("{:.3e}", m.mismatch_load_position_rms_m),
            ]),
            None => row.extend(std::iter::repeat_n(String::new(), 11)),
        }
        w.write_record(&row).map_err(std::io::Error::other)?;
    }
    w.into_inner()
        .map_err(|e| std::io::Error::other(e.to_string()))
}

/// Label of a run in tables and JUnit: its ID and parameters.
pub fn run_label(s: &RunSummary) -> String {
    let p: Vec<String> = s
        .params
        .iter()
        .map(|(k, v)| format!("{k}={}", crate::report::summary::param_text(v)))
        .collect();
    if p.is_empty() {
        s.id.clone()
    } else {
        format!("{} ({})", s.id, p.join(", "))
    }
}

fn junit(info: &ShardInfo, summaries: &[RunSummary]) -> std::io::Result<String> {
    use quick_junit::{NonSuccessKind, Report, TestCase, TestCaseStatus, TestSuite};
    let mut suite = TestSuite::new(info.sweep.clone());
    suite.add_property(("seed", info.seed.to_string().as_str()));
    suite.add_property(("plan_hash", info.plan_hash.as_str()));
    suite.add_property((
        "shard",
        format!("{}/{}", info.shard[0], info.shard[1]).as_str(),
    ));
    if let serde_json::Value::Object(m) = report::versions() {
        for (k, v) in m {
            suite.add_property((format!("version.{k}").as_str(), v.as_str().unwrap_or("")));
        }
    }
    for s in summaries {
        let status = match s.verdict.as_str() {
            "pass" => TestCaseStatus::success(),
            // as pytest writes an xfail: skipped, with the reason
            "xfail" => {
                let mut st = TestCaseStatus::skipped();
                st.set_type("expected failure");
                st.set_message(format!("expected failure: {}", s.headline));
                st.set_description(s.reasons.join("\n"));
                st
            }
            v => {
                let mut st = TestCaseStatus::non_success(if v == "error" {
                    NonSuccessKind::Error
                } else {
                    NonSuccessKind::Failure
                });
                // the verdict's sentence, which says why (a planner that broke down first),
                // and the failed checks by name
                let message = if s.headline.is_empty() {
                    s.reasons.first().cloned().unwrap_or_default()
                } else {
                    s.headline.clone()
                };
                st.set_message(message);
                if !s.failed_checks.is_empty() {
                    st.set_type(s.failed_checks.join(","));
                }
                st.set_description(s.reasons.join("\n"));
                st
            }
        };
        let mut tc = TestCase::new(run_label(s), status);
        tc.set_classname(info.sweep.clone());
        suite.add_test_case(tc);
    }
    let mut rep = Report::new(format!("quadpulley sweep {}", info.sweep));
    rep.add_test_suite(suite);
    rep.to_string().map_err(std::io::Error::other)
}

/// Appends the Markdown summary to `path` (for CI pages such as GitHub's step summary, which
/// is appended to; a user's file is never replaced).
pub fn write_markdown(
    path: &Path,
    info: &ShardInfo,
    summaries: &[RunSummary],
) -> std::io::Result<()> {
    let (ok, _) = gate(summaries, &info.gate);
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)?;
    f.write_all(markdown(info, summaries, ok).as_bytes())?;
    f.sync_data()
}

fn markdown(info: &ShardInfo, summaries: &[RunSummary], ok: bool) -> String {
    let mut s = format!(
        "## quadpulley sweep `{}`: {}\n\n{}; plan `{}`, seed {}.\n\n",
        info.sweep,
        // a shard's share alone does not judge the plan
        if info.shard[1] > 1 {
            format!(
                "shard {}/{}, partial: the gate is decided by merge",
                info.shard[0], info.shard[1]
            )
        } else if ok {
            "PASS".into()
        } else {
            "FAIL".into()
        },
        crate::report::summary::gate_sentence(summaries, &info.gate, ok),
        info.plan_hash,
        info.seed
    );
    // failures by check, by signature, then the worst runs
    let by_check = crate::report::summary::failures_by_check(summaries);
    if !by_check.is_empty() {
        s += "| failed check | runs |\n|---|---|\n";
        for (c, n) in &by_check {
            s += &format!("| `{c}` | {n} |\n");
        }
        s += "\n";
    }
    let sigs: Vec<_> = crate::report::summary::by_signature(summaries)
        .into_iter()
        .filter(|g| g.0 != "pass")
        .collect();
    if !sigs.is_empty() {
        s += "| failure signature | runs | e.g. (`quadpulley run --from-sweep SWEEP --id ID`) |\n|---|---|---|\n";
        for (k, rs) in &sigs {
            let ids: Vec<String> = rs.iter().take(3).map(|r| format!("`{}`", r.id)).collect();
            s += &format!(
                "| {} | {} | {} |\n",
                k.replace('|', "/"),
                rs.len(),
                ids.join(", ")
            );
        }
        s += "\n";
    }
    let mut worst: Vec<&RunSummary> = summaries.iter().collect();
    worst.sort_by(|a, b| worst_key(a).total_cmp(&worst_key(b)));
    if let Some(w) = worst
        .first()
        .filter(|w| w.verdict != "pass" && !w.headline.is_empty())
    {
        s += &format!("Worst run `{}`: {}\n\n", w.id, w.headline.replace('|', "/"));
    }
    s += "| run | verdict | min clearance (m) | why |\n|---|---|---|---|\n";
    for r in worst.iter().take(10) {
        let c = r
            .metrics
            .as_ref()
            .and_then(|m| m.clearance_min_m)
            .map_or("-".into(), |c| format!("{c:.4}"));
        s += &format!(
            "| {} | {} | {} | {} |\n",
            run_label(r),
            r.verdict,
            c,
            if r.headline.is_empty() {
                r.reasons.first().cloned().unwrap_or_default()
            } else {
                r.headline.clone()
            }
            .replace('|', "/")
        );
    }
    s
}

/// Reads a `runs.jsonl`; an unreadable or corrupt line is an error naming file and line.
pub fn read_jsonl(path: &Path) -> Result<Vec<RunSummary>, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| {
                format!(
                    "{}:{}: corrupt run line: {}",
                    path.display(),
                    i + 1,
                    user_words(&e)
                )
            })
        })
        .collect()
}

/// A JSON error in the user's words: where, and what was expected, without Rust's type names.
fn user_words(e: &serde_json::Error) -> String {
    use serde_json::error::Category;
    let col = e.column();
    match e.classify() {
        Category::Syntax | Category::Eof => format!("not valid JSON (column {col})"),
        Category::Io => e.to_string(),
        Category::Data => {
            let msg = e.to_string();
            let msg = msg.split(" at line ").next().unwrap_or(&msg);
            let mut out = msg.replace("invalid type: ", "found ");
            for (rust, words) in [
                ("expected usize", "expected a whole number, 0 or more"),
                ("expected u64", "expected a whole number, 0 or more"),
                ("expected u32", "expected a whole number, 0 or more"),
                ("expected f64", "expected a number"),
                ("expected a string", "expected text"),
                ("expected a sequence", "expected a list"),
                (
                    "expected a tuple of size 2",
                    "expected a pair [name, value]",
                ),
                ("invalid value: ", "found "),
            ] {
                out = out.replace(rust, words);
            }
            if let Some(i) = out.find("expected struct ") {
                out.truncate(i);
                out += "expected an object";
            }
            format!("{out} (column {col})")
        }
    }
}

/// Name of the lock file in an unfinished sweep's folder.
pub const LOCK: &str = ".quadpulley-lock";

/// An unfinished sweep's folder, locked for this process.
#[derive(Debug)]
pub struct Partial {
    /// The folder, committed into the output folder at the end.
    pub stage: Staging,
    /// Runs already done by an earlier, interrupted sweep of the same plan and shard.
    pub done: Vec<RunSummary>,
    _lock: std::fs::File,
}

/// The unfinished sweep's folder of `out`: `<out>.partial` beside it (for a name too long to
/// take the suffix, its first 200 bytes, `~` and a hash of the whole name before `.partial`).
pub fn partial_dir(out: &Path) -> Result<std::path::PathBuf, String> {
    let abs = output::resolve(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let name = abs
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let short = if name.len() + ".partial".len() <= 255 {
        name
    } else {
        let mut cut = 200;
        while !name.is_char_boundary(cut) {
            cut -= 1;
        }
        format!("{}~{}", &name[..cut], super::fnv_hex(name.as_bytes()))
    };
    Ok(abs.with_file_name(format!("{short}.partial")))
}

/// Opens (or makes) the unfinished sweep's folder of `out` for the plan and shard `key`, and
/// locks it: a second sweep into the same folder is refused while the first runs. A folder of
/// the same key is resumed (unless `restart`); one of another key is refused unless `restart`,
/// which removes it, having checked that it holds only files that a sweep writes.
pub fn open_partial(
    out: &Path,
    key: &str,
    runs: &[&PlannedRun],
    restart: bool,
) -> Result<Partial, String> {
    let w = open_work(out, "sweep", key, restart, &sweep_file)?;
    let done = if w.resumed {
        resume_done(w.stage.path(), runs)?
    } else {
        Vec::new()
    };
    Ok(Partial {
        stage: w.stage,
        done,
        _lock: w.lock,
    })
}

/// Whether a file of an unfinished sweep's folder is one a sweep writes.
fn sweep_file(f: &str) -> bool {
    let parts: Vec<&str> = f.split('/').collect();
    match parts.as_slice() {
        [top] => [PARTIAL].contains(top),
        ["runs", _, page] => report::RUN_PAGE_FILES.contains(page) || page.contains(".tmp-"),
        _ => false,
    }
}

/// An unfinished command's folder, locked for this process.
#[derive(Debug)]
pub struct Work {
    /// The folder, committed into the output folder at the end.
    pub stage: Staging,
    /// Whether it holds the work of an earlier, interrupted command of the same key.
    pub resumed: bool,
    /// The lock, held until this is dropped.
    pub lock: std::fs::File,
}

/// Opens (or makes) `<out>.partial`, the unfinished folder of command `kind` (`sweep`,
/// `falsify`) for `key`, and locks it. A folder of the same key is kept for resuming (unless
/// `restart`); one of another key is refused unless `restart`, which empties it, having checked
/// that every file in it is one of `ours` (or the marker, the lock, a temporary file).
pub fn open_work(
    out: &Path,
    kind: &str,
    key: &str,
    restart: bool,
    ours: &dyn Fn(&str) -> bool,
) -> Result<Work, String> {
    let dir = partial_dir(out)?;
    let shown = dir.display().to_string();
    let io = |e: std::io::Error| format!("{shown}: {e}");
    let existed = dir.exists();
    let partial_kind = format!("{kind}-partial");
    if existed {
        let m = output::read_marker(&dir).filter(|m| m.kind == partial_kind);
        if m.is_none() {
            return Err(format!(
                "{shown}: exists and is not an unfinished quadpulley {kind}; move it, or give another --out"
            ));
        }
    } else {
        std::fs::create_dir_all(&dir)
            .map_err(|e| format!("{}: cannot create the output folder: {e}", out.display()))?;
    }
    let lock = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(dir.join(LOCK))
        .map_err(|e| format!("{}: cannot write the output folder: {e}", out.display()))?;
    match lock.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            return Err(format!(
                "{shown}: another quadpulley {kind} is writing into this folder; wait for it, or give another --out"
            ));
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(io(e)),
    }
    let old = output::read_marker(&dir);
    let same = old.as_ref().and_then(|m| m.key.as_deref()) == Some(key);
    if existed && (restart || !same) {
        if !restart {
            return Err(format!(
                "{shown}: holds an unfinished {kind} of another input ({}); rerun that one to finish it, or pass --restart to discard it",
                old.and_then(|m| m.key).unwrap_or_default()
            ));
        }
        clear_partial(&dir, ours)?;
    }
    let mut text = serde_json::to_string_pretty(&Marker::new(&partial_kind, Some(key.into())))
        .map_err(|e| io(e.into()))?;
    text.push('\n');
    write_atomic(&dir.join(MARKER), text.as_bytes()).map_err(io)?;
    Ok(Work {
        stage: Staging::adopt(dir, out, kind, Some(key.into())),
        resumed: existed && same && !restart,
        lock,
    })
}

/// Removes an unfinished command's files, refusing if it holds any that it does not write.
fn clear_partial(dir: &Path, own: &dyn Fn(&str) -> bool) -> Result<(), String> {
    let files = output::list_files(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let ours = |f: &str| [MARKER, LOCK].contains(&f) || f.contains(".tmp-") || own(f);
    if let Some(f) = files.iter().find(|f| !ours(f)) {
        return Err(format!(
            "{}: holds `{f}`, which quadpulley did not write; move it first",
            dir.display()
        ));
    }
    for f in files.iter().filter(|f| f.as_str() != LOCK) {
        std::fs::remove_file(dir.join(f)).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let _ = std::fs::remove_dir_all(dir.join("runs"));
    Ok(())
}
