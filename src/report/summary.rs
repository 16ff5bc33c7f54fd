//! What a sweep knows of its runs and of itself, shared by the sweep stage (which writes it) and
//! the reports (which draw it): a run's summary line, the shard description, the sweep's gate.

use serde::{Deserialize, Serialize};

/// How the sweep's verdict follows from its runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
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
    /// `"pass"`, `"fail"` or `"error"`.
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

/// Sort key, worst first: errors, then failures, then by clearance.
pub fn worst_key(s: &RunSummary) -> f64 {
    let c = s
        .metrics
        .as_ref()
        .and_then(|m| m.clearance_min_m)
        .unwrap_or(1e9);
    match s.verdict.as_str() {
        "error" => -2e9,
        "fail" => -1e9 + c,
        _ => c,
    }
}

/// How a run failed, for grouping: its failed checks, and for a clearance or collision failure
/// the body and the plate (`"clearance + collisions: cable at second-ceiling"`); `"pass"` for a
/// run that passed, `"error"` for one that broke.
pub fn signature(s: &RunSummary) -> String {
    if s.verdict == "error" {
        return "error (the run broke)".into();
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
    for r in summaries {
        if r.verdict == "error" {
            *by_check.entry("error").or_default() += 1;
        }
        for c in &r.failed_checks {
            *by_check.entry(c.as_str()).or_default() += 1;
        }
    }
    by_check
}

/// The runs grouped by [`signature`], the largest group first (`"pass"` last), each group's
/// runs worst first.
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
    groups.sort_by(|a, b| {
        (a.0 == "pass")
            .cmp(&(b.0 == "pass"))
            .then(b.1.len().cmp(&a.1.len()))
    });
    groups
}
