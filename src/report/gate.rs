//! The gate: pass/fail checks with thresholds from the world's `[gate]`.

use crate::sim::{RunOutcome, RunResult};
use crate::world::World;
use serde::Serialize;

/// One check of the gate.
#[derive(Clone, Debug, Serialize)]
pub struct Check {
    /// Stable identifier (`clearance`, `goal`, `qp_failures`, `run_completed`).
    pub name: &'static str,
    /// Whether it passed.
    pub passed: bool,
    /// Measured value.
    pub value: Option<f64>,
    /// Threshold it was held to.
    pub threshold: Option<f64>,
    /// Human-readable explanation with the numbers.
    pub message: String,
}

/// Evaluates every check.
pub fn evaluate(world: &World, r: &RunResult) -> Vec<Check> {
    let g = &world.spec.gate;
    let mut out = Vec::new();
    out.push(match &r.outcome {
        RunOutcome::Completed => Check {
            name: "run_completed",
            passed: true,
            value: Some(r.final_time),
            threshold: Some(world.spec.simulation.t_final),
            message: format!("the run reached t = {:.2} s", r.final_time),
        },
        RunOutcome::PlantFailed { t_s, error } => Check {
            name: "run_completed",
            passed: false,
            value: Some(*t_s),
            threshold: Some(world.spec.simulation.t_final),
            message: format!("the plant failed at t = {t_s:.3} s: {error}"),
        },
    });
    out.push(match &r.point_clearance {
        Some(c) => Check {
            name: "clearance",
            passed: c.min_m >= g.min_clearance_m,
            value: Some(c.min_m),
            threshold: Some(g.min_clearance_m),
            message: format!(
                "minimum point clearance {:.4} m (cable point {} to `{}` at t = {:.3} s) {} the threshold {:.4} m",
                c.min_m,
                c.point,
                c.obstacle,
                c.t_s,
                if c.min_m >= g.min_clearance_m { "meets" } else { "is below" },
                g.min_clearance_m
            ),
        },
        None => Check {
            name: "clearance",
            passed: true,
            value: None,
            threshold: Some(g.min_clearance_m),
            message: "no cable point entered an obstacle footprint".into(),
        },
    });
    let err = super::final_load_error(world, r);
    out.push(Check {
        name: "goal",
        passed: err <= g.goal_tolerance_m,
        value: Some(err),
        threshold: Some(g.goal_tolerance_m),
        message: format!(
            "final load position error {:.4} m {} the tolerance {:.4} m",
            err,
            if err <= g.goal_tolerance_m {
                "within"
            } else {
                "exceeds"
            },
            g.goal_tolerance_m
        ),
    });
    let fails: usize = r.samples.iter().map(|s| s.info.qp_failures).sum();
    out.push(Check {
        name: "qp_failures",
        passed: fails <= g.max_qp_failures,
        value: Some(fails as f64),
        threshold: Some(g.max_qp_failures as f64),
        message: format!("{fails} failed QPs (at most {} allowed)", g.max_qp_failures),
    });
    out
}
