//! What a sweep knows of its runs and of itself, shared by the sweep stage (which writes it) and
//! the reports (which draw it): a run's summary line, the shard description, the sweep's gate.

use serde::{Deserialize, Serialize};

/// How the sweep's verdict follows from its runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SweepGate {
    /// `"every"` (every run must pass) or `"pass_rate"`.
    pub mode: GateMode,
    /// With `pass_rate`: the smallest admissible fraction of passing runs.
    pub min_pass_rate: f64,
}

impl Default for SweepGate {
    fn default() -> Self {
        Self {
            mode: GateMode::Every,
            min_pass_rate: 1.0,
        }
    }
}

/// Gate modes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum GateMode {
    /// Every run passes.
    Every,
    /// The pass rate reaches `min_pass_rate`.
    PassRate,
}

/// One run's line in `runs.jsonl`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RunSummary {
    /// Position in the plan.
    pub index: usize,
    /// Stable ID.
    pub id: String,
    /// Seed.
    pub seed: u64,
    /// Parameter labels and values, in file order.
    pub params: Vec<(String, serde_json::Value)>,
    /// `"pass"`, `"fail"`, `"xfail"` (failed as its world expects: not a failure) or `"error"`.
    pub verdict: String,
    /// Failed checks with their messages (or the error).
    pub reasons: Vec<String>,
    /// Names of the failed checks.
    pub failed_checks: Vec<String>,
    /// Key metrics (absent when the run broke).
    pub metrics: Option<Metrics>,
    /// The run's verdict in one sentence that says why (as its page's banner).
    #[serde(default)]
    pub headline: String,
}

/// Key metrics of a run.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Metrics {
    /// Smallest true clearance (m), if there are obstacles.
    pub clearance_min_m: Option<f64>,
    /// The body it belongs to.
    pub clearance_body: Option<String>,
    /// The obstacle it was to.
    #[serde(default)]
    pub clearance_obstacle: Option<String>,
    /// The paper's point clearance (m).
    pub point_clearance_min_m: Option<f64>,
    /// Final load-position error (m).
    pub final_load_error_m: f64,
    /// Lowest cable tension (N).
    pub min_tension_n: f64,
    /// Collision events.
    pub collisions: usize,
    /// Slack events.
    pub slack_events: usize,
    /// Failed QPs.
    pub qp_failures: usize,
    /// Median planner step (ms).
    pub step_ms_median: f64,
    /// Slowest planner step (ms).
    pub step_ms_max: f64,
    /// One-step load-position mismatch, RMS (m).
    pub mismatch_load_position_rms_m: f64,
    /// Simulated over wall time.
    pub real_time_factor: f64,
}

/// The shard description written beside the outputs, read by `merge`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ShardInfo {
    /// Sweep name.
    pub sweep: String,
    /// Plan hash.
    pub plan_hash: String,
    /// `[K, N]`, 1-based.
    pub shard: [usize; 2],
    /// Every run ID of the plan, in order.
    pub plan_ids: Vec<String>,
    /// The IDs this shard ran.
    pub run_ids: Vec<String>,
    /// Master seed.
    pub seed: u64,
    /// Gate.
    pub gate: SweepGate,
    /// Parameter labels.
    pub labels: Vec<String>,
}

/// Sort key, worst first: errors, then failures, then by clearance; an expected failure
/// (`"xfail"`) last, so that it is never the worst run.
pub fn worst_key(s: &RunSummary) -> f64 {
    let c = s
        .metrics
        .as_ref()
        .and_then(|m| m.clearance_min_m)
        .unwrap_or(1e9);
    match s.verdict.as_str() {
        "error" => -2e9,
        "fail" => -1e9 + c,
        "xfail" => 2e9 + c,
        _ => c,
    }
}

/// A parameter's value as a person reads it: a string without its JSON quotes.
pub fn param_text(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        v => v.to_string(),
    }
}

/// A run in words: its world and planner when the sweep varies them, else its parameters
/// (`"two-tunnels, obstacle_method potential"`), without the ID.
pub fn run_words(s: &RunSummary) -> String {
    s.params
        .iter()
        .map(|(k, v)| {
            if k == "world" {
                param_text(v)
            } else {
                format!("{k} {}", param_text(v))
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The sweep's gate in one sentence that hides no failure: how many runs failed of how many,
/// the expected failures apart, and the pass rate against its threshold.
pub fn gate_sentence(summaries: &[RunSummary], g: &SweepGate, ok: bool) -> String {
    let n = summaries.len();
    let count = |v: &str| summaries.iter().filter(|s| s.verdict == v).count();
    let (pass, xfail) = (count("pass"), count("xfail"));
    let failed = n - pass - xfail;
    let rate = 100.0 * (pass + xfail) as f64 / n.max(1) as f64;
    let mut out = format!(
        "{}: {failed} of {n} runs failed",
        if ok { "PASS" } else { "FAIL" }
    );
    if xfail > 0 {
        out += &format!(" ({xfail} more failed as expected, not counted)");
    }
    out += &match g.mode {
        GateMode::Every => {
            format!("; pass rate {rate:.0} %, every run must pass or fail as expected")
        }
        GateMode::PassRate => format!(
            "; pass rate {rate:.0} % against the minimum {:.0} %",
            100.0 * g.min_pass_rate
        ),
    };
    out
}

/// How a run failed, for grouping: its failed checks, and for a clearance or collision failure
/// the body and the plate (`"clearance + collisions: cable at second-ceiling"`); `"pass"` for a
/// run that passed, `"error"` for one that broke, `"expected failure"` for one that failed as
/// its world expects.
pub fn signature(s: &RunSummary) -> String {
    if s.verdict == "error" {
        return "error (the run broke)".into();
    }
    if s.verdict == "xfail" {
        return "expected failure".into();
    }
    if s.failed_checks.is_empty() {
        return "pass".into();
    }
    let mut out = s.failed_checks.join(" + ");
    let geometric = s
        .failed_checks
        .iter()
        .any(|c| c == "clearance" || c == "collisions");
    if geometric && let Some(m) = &s.metrics {
        if let Some(b) = &m.clearance_body {
            out += &format!(": {b}");
            if let Some(o) = &m.clearance_obstacle {
                out += &format!(" at {o}");
            }
        }
    }
    out
}

/// How many runs failed each check, and how many broke (under `"error"`), by name.
pub fn failures_by_check(summaries: &[RunSummary]) -> std::collections::BTreeMap<&str, usize> {
    let mut by_check: std::collections::BTreeMap<&str, usize> = Default::default();
    // an expected failure is not a failure
    for r in summaries.iter().filter(|r| r.verdict != "xfail") {
        if r.verdict == "error" {
            *by_check.entry("error").or_default() += 1;
        }
        for c in &r.failed_checks {
            *by_check.entry(c.as_str()).or_default() += 1;
        }
    }
    by_check
}

/// The runs grouped by [`signature`], the largest group first (`"expected failure"` and
/// `"pass"` last), each group's runs worst first.
pub fn by_signature(summaries: &[RunSummary]) -> Vec<(String, Vec<&RunSummary>)> {
    let mut groups: Vec<(String, Vec<&RunSummary>)> = Vec::new();
    for r in summaries {
        let k = signature(r);
        match groups.iter_mut().find(|g| g.0 == k) {
            Some(g) => g.1.push(r),
            None => groups.push((k, vec![r])),
        }
    }
    for g in &mut groups {
        g.1.sort_by(|a, b| worst_key(a).total_cmp(&worst_key(b)));
    }
    let rank = |k: &str| match k {
        "pass" => 2,
        "expected failure" => 1,
        _ => 0,
    };
    groups.sort_by(|a, b| rank(&a.0).cmp(&rank(&b.0)).then(b.1.len().cmp(&a.1.len())));
    groups
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(id: &str, verdict: &str, clearance: f64) -> RunSummary {
        RunSummary {
            index: 0,
            id: id.into(),
            seed: 0,
            params: vec![
                ("world".into(), serde_json::json!("two-tunnels")),
                ("obstacle_method".into(), serde_json::json!("potential")),
            ],
            verdict: verdict.into(),
            reasons: Vec::new(),
            failed_checks: if verdict == "pass" {
                Vec::new()
            } else {
                vec!["goal".into()]
            },
            metrics: Some(Metrics {
                clearance_min_m: Some(clearance),
                clearance_body: None,
                clearance_obstacle: None,
                point_clearance_min_m: None,
                final_load_error_m: 0.0,
                min_tension_n: 0.0,
                collisions: 0,
                slack_events: 0,
                qp_failures: 0,
                step_ms_median: 0.0,
                step_ms_max: 0.0,
                mismatch_load_position_rms_m: 0.0,
                real_time_factor: 0.0,
            }),
            headline: String::new(),
        }
    }

    #[test]
    fn the_gate_sentence_says_how_many_failed_against_the_threshold() {
        let runs = [
            run("a", "pass", 0.1),
            run("b", "fail", 0.2),
            run("c", "xfail", -1.0),
        ];
        let g = SweepGate {
            mode: GateMode::PassRate,
            min_pass_rate: 0.0,
        };
        assert_eq!(
            gate_sentence(&runs, &g, true),
            "PASS: 1 of 3 runs failed (1 more failed as expected, not counted); pass rate 67 % against the minimum 0 %"
        );
        let every = SweepGate::default();
        assert!(gate_sentence(&runs, &every, false).starts_with("FAIL: 1 of 3 runs failed"));
    }

    #[test]
    fn an_expected_failure_is_never_the_worst_run_nor_a_failure_by_check() {
        let runs = [run("a", "pass", 0.5), run("c", "xfail", -1.0)];
        let worst = runs
            .iter()
            .min_by(|a, b| worst_key(a).total_cmp(&worst_key(b)))
            .unwrap();
        assert_eq!(worst.id, "a");
        assert!(failures_by_check(&runs).is_empty());
        assert_eq!(signature(&runs[1]), "expected failure");
        let three = [
            run("b", "fail", 0.0),
            run("c", "xfail", -1.0),
            run("a", "pass", 1.0),
        ];
        let groups = by_signature(&three);
        let keys: Vec<&str> = groups.iter().map(|g| g.0.as_str()).collect();
        assert_eq!(keys, ["goal", "expected failure", "pass"]);
    }

    #[test]
    fn runs_are_named_by_world_and_parameters_without_quotes() {
        assert_eq!(
            run_words(&run("a", "pass", 0.0)),
            "two-tunnels, obstacle_method potential"
        );
        assert_eq!(param_text(&serde_json::json!(0.5)), "0.5");
    }
}
