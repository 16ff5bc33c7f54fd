//! The gate: pass/fail checks with thresholds from the world's `[gate]`.

use crate::sim::{RunOutcome, RunResult};
use crate::world::World;
use serde::Serialize;

/// One check of the gate.
#[derive(Clone, Debug, Serialize)]
pub struct Check {
    /// Stable identifier (`run_completed`, `clearance`, `collisions`, `slack_cable`, `goal`,
    /// `qp_failures`, `step_time`, `constraint_violations`, `self_collision`).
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

/// A slack of the soft stage rows above this (m, or the row's unit) counts as a violation.
pub const SLACK_TOLERANCE: f64 = 1e-4;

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
    let true_min = r.true_clearance();
    out.push(match true_min {
        Some((b, m)) => Check {
            name: "clearance",
            passed: m.min_m >= g.min_clearance_m,
            value: Some(m.min_m),
            threshold: Some(g.min_clearance_m),
            message: format!(
                "minimum true clearance {:.4} m ({} to `{}` at t = {:.3} s) {} the threshold {:.4} m",
                m.min_m,
                crate::sim::audit::BODY_NAMES[b],
                m.obstacle,
                m.t_s,
                if m.min_m >= g.min_clearance_m { "meets" } else { "is below" },
                g.min_clearance_m
            ),
        },
        None => Check {
            name: "clearance",
            passed: true,
            value: None,
            threshold: Some(g.min_clearance_m),
            message: "no obstacles".into(),
        },
    });
    let (own, plates): (Vec<_>, Vec<_>) = r
        .collisions
        .iter()
        .partition(|c| c.obstacle == crate::sim::audit::SELF_OBSTACLE);
    out.push(Check {
        name: "collisions",
        passed: plates.is_empty(),
        value: Some(plates.len() as f64),
        threshold: Some(0.0),
        message: if plates.is_empty() {
            "no collision with a plate".into()
        } else {
            let c = plates[0];
            format!(
                "{} collision(s) with plates; first: {} with `{}` at t = {:.3} s for {:.3} s, {:.4} m deep",
                plates.len(),
                c.body,
                c.obstacle,
                c.start_s,
                c.duration_s,
                c.max_penetration_m
            )
        },
    });
    let closest = r.self_clearance.as_ref().map(|m| m.min_m);
    out.push(Check {
        name: "self_collision",
        passed: own.is_empty(),
        value: Some(own.len() as f64),
        threshold: Some(0.0),
        message: match (own.first(), closest) {
            (Some(c), _) => format!(
                "the load entered the quadrotor's box {} time(s); first at t = {:.3} s for {:.3} s, {:.4} m deep",
                own.len(),
                c.start_s,
                c.duration_s,
                c.max_penetration_m
            ),
            (None, Some(d)) => format!("the load stayed out of the quadrotor's box (closest {d:.4} m)"),
            (None, None) => "the load stayed out of the quadrotor's box".into(),
        },
    });
    if g.fail_on_slack || !r.cable.slack_events.is_empty() {
        let n = r.cable.slack_events.len();
        out.push(Check {
            name: "slack_cable",
            passed: n == 0 || !g.fail_on_slack,
            value: Some(r.cable.min_tension_n),
            threshold: Some(0.0),
            message: match r.cable.slack_events.first() {
                None => format!("the cable stayed taut (lowest tension {:.4} N)", r.cable.min_tension_n),
                Some(e) => format!(
                    "{n} slack interval(s); first at t = {:.3} s for {:.3} s (tension down to {:.4} N)",
                    e.start_s, e.duration_s, e.min_tension_n
                ),
            },
        });
    }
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
    if let Some(max) = g.max_constraint_violations {
        let steps = r
            .samples
            .iter()
            .filter(|s| s.info.max_slack > SLACK_TOLERANCE)
            .count();
        let worst = r
            .samples
            .iter()
            .map(|s| s.info.max_slack)
            .fold(0.0, f64::max);
        out.push(Check {
            name: "constraint_violations",
            passed: steps <= max,
            value: Some(steps as f64),
            threshold: Some(max as f64),
            message: format!(
                "{steps} steps whose plan accepts a violation of its constraints (largest slack {worst:.2e} m; at most {max} allowed)"
            ),
        });
    }
    let fails: usize = r.samples.iter().map(|s| s.info.qp_failures).sum();
    out.push(Check {
        name: "qp_failures",
        passed: fails <= g.max_qp_failures,
        value: Some(fails as f64),
        threshold: Some(g.max_qp_failures as f64),
        message: format!("{fails} failed QPs (at most {} allowed)", g.max_qp_failures),
    });
    if let Some(budget) = g.max_step_ms {
        let max = r.samples.iter().map(|s| s.info.time_ms).fold(0.0, f64::max);
        out.push(Check {
            name: "step_time",
            passed: max <= budget,
            value: Some(max),
            threshold: Some(budget),
            message: format!(
                "slowest planner step {max:.2} ms {} the budget {budget:.2} ms",
                if max <= budget { "within" } else { "exceeds" }
            ),
        });
    }
    out
}
