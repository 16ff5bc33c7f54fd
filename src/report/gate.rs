//! The gate: pass/fail checks with thresholds from the world's `[gate]`.

use crate::sim::{RunOutcome, RunResult};
use crate::world::World;
use serde::Serialize;

/// One check of the gate.
#[derive(Clone, Debug, Serialize)]
pub struct Check {
    /// Stable identifier (`run_completed`, `clearance`, `collisions`, `slack_cable`, `goal`,
    /// `qp_failures`, `step_time`, `constraint_violations`, `self_collision`, `deadline_misses`).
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
        RunOutcome::ControllerFailed { t_s, .. } => Check {
            name: "run_completed",
            passed: false,
            value: Some(*t_s),
            threshold: Some(world.spec.simulation.t_final),
            message: r.outcome.failure().unwrap_or_default(),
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
                "minimum true clearance {:.1} mm ({} to `{}` at t = {:.3} s) {} the threshold {:.1} mm",
                1000.0 * m.min_m,
                crate::sim::audit::BODY_NAMES[b],
                m.obstacle,
                m.t_s,
                if m.min_m >= g.min_clearance_m { "meets" } else { "is below" },
                1000.0 * g.min_clearance_m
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
                "{} collision(s) with plates; first: {} with `{}` at t = {:.3} s for {:.3} s, {:.1} mm deep",
                plates.len(),
                c.body,
                c.obstacle,
                c.start_s,
                c.duration_s,
                1000.0 * c.max_penetration_m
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
                "the load entered the quadrotor's box {} time(s); first at t = {:.3} s for {:.3} s, {:.1} mm deep",
                own.len(),
                c.start_s,
                c.duration_s,
                1000.0 * c.max_penetration_m
            ),
            (None, Some(d)) => format!(
                "the load stayed out of the quadrotor's box (closest {:.1} mm)",
                1000.0 * d
            ),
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
            "final load position error {:.1} mm {} the tolerance {:.1} mm",
            1000.0 * err,
            if err <= g.goal_tolerance_m {
                "within"
            } else {
                "exceeds"
            },
            1000.0 * g.goal_tolerance_m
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
    // the planner's numerics: a step whose model could not be evaluated along the plan flew
    // the shifted old plan, and many such steps are a planner that stopped working
    let singular: Vec<f64> = r
        .samples
        .iter()
        .filter(|s| s.info.status == crate::solver::StepStatus::ModelSingular)
        .map(|s| s.t)
        .collect();
    let qp_failed = r
        .samples
        .iter()
        .filter(|s| s.info.status == crate::solver::StepStatus::QpFailed)
        .count();
    out.push(Check {
        name: "numerics",
        passed: singular.is_empty(),
        value: Some(singular.len() as f64),
        threshold: Some(0.0),
        message: match singular.first() {
            None => format!(
                "the model was regular at every step of the plan ({qp_failed} steps with a failed QP)"
            ),
            Some(t0) => format!(
                "the planner broke down at t = {t0:.2} s: model singular in {} of {} steps, the QP failed in {qp_failed}",
                singular.len(),
                r.samples.len()
            ),
        },
    });
    let fails: usize = r.samples.iter().map(|s| s.info.qp_failures).sum();
    out.push(Check {
        name: "qp_failures",
        passed: fails <= g.max_qp_failures,
        value: Some(fails as f64),
        threshold: Some(g.max_qp_failures as f64),
        message: format!("{fails} failed QPs (at most {} allowed)", g.max_qp_failures),
    });
    if let Some(max) = g.max_deadline_misses {
        let n = r.steps_over(1.0);
        out.push(Check {
            name: "deadline_misses",
            passed: n <= max,
            value: Some(n as f64),
            threshold: Some(max as f64),
            message: format!(
                "{n} {} over the control period {:.0} ms (at most {max} allowed)",
                if r.controller.is_some() {
                    "controller replies"
                } else {
                    "planner steps"
                },
                r.period_ms
            ),
        });
    }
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

/// What a falsification minimizes: the gate as a whole, or one of its checks.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// The smallest margin of every check of the gate: negative exactly when the gate fails.
    #[default]
    Gate,
    /// The true clearance less the gate's margin (m), and the plate collisions.
    Clearance,
    /// The load entering the quadrotor's box: the load-to-box distance (m).
    SelfCollision,
    /// The goal error against its tolerance: `(tol - error) / tol`.
    Goal,
    /// The cable's lowest tension over the load's weight.
    Tension,
    /// The QP failures against their allowance: `(max + 1/2 - failures) / (max + 1)`.
    QpFailures,
}

impl Objective {
    /// Its name in spec files.
    pub fn name(self) -> &'static str {
        match self {
            Objective::Gate => "gate",
            Objective::Clearance => "clearance",
            Objective::SelfCollision => "self_collision",
            Objective::Goal => "goal",
            Objective::Tension => "tension",
            Objective::QpFailures => "qp_failures",
        }
    }

    /// What its robustness is measured in, for a person.
    pub fn unit(self) -> &'static str {
        match self {
            Objective::Clearance | Objective::SelfCollision => {
                "mm: the clearance less the gate's margin"
            }
            Objective::Gate => {
                "the smallest margin of the gate's checks: metres for clearances, a fraction of its threshold for the others"
            }
            Objective::Goal | Objective::Tension | Objective::QpFailures => {
                "a fraction of the check's threshold"
            }
        }
    }

    /// A robustness value with its unit (clearances in mm), flagged when it fails by less
    /// than a millimetre (or 1 % of a threshold): a marginal failure.
    pub fn show(self, v: f64) -> String {
        let marginal = |small: bool| {
            if v < 0.0 && small {
                " (a marginal failure)"
            } else {
                ""
            }
        };
        match self {
            Objective::Clearance | Objective::SelfCollision if v > BROKEN => {
                format!("{:.1} mm{}", 1000.0 * v, marginal(v > -1e-3))
            }
            _ => format!("{v:.4}{}", marginal(v > -1e-2)),
        }
    }

    /// The checks whose margins it takes the minimum of (`None`: all of them).
    fn checks(self) -> Option<&'static [&'static str]> {
        match self {
            Objective::Gate => None,
            Objective::Clearance => Some(&["clearance", "collisions"]),
            Objective::SelfCollision => Some(&["self_collision"]),
            Objective::Goal => Some(&["goal"]),
            Objective::Tension => Some(&["slack_cable", "tension"]),
            Objective::QpFailures => Some(&["qp_failures"]),
        }
    }
}

/// The robustness of a run that broke (the plant failed): below every margin a run that
/// completes can have (margins are clamped to [`MARGIN_FLOOR`, ...]).
pub const BROKEN: f64 = -1.0e3;
/// The lowest margin of a completed run.
pub const MARGIN_FLOOR: f64 = -1.0e2;

/// One check's signed margin: positive when it passes, negative when it fails.
#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct Margin {
    /// The check (`clearance`, `goal`, ...; `tension` is the cable's margin when the gate does
    /// not fail on slack).
    pub check: String,
    /// The margin, in the check's unit (m for clearances, otherwise normalized), its sign
    /// clamped to the check's verdict.
    pub value: f64,
    /// The margin as computed from the run, before that clamp (floored at [`MARGIN_FLOOR`]):
    /// its sign is the check's verdict unless the margin and the check disagree, which the
    /// tests look for.
    #[serde(default)]
    pub raw: f64,
}

/// The signed margin of every check, continuous where the check is (clearances in metres, the
/// rest normalized by their thresholds), and consistent with the check's verdict: a failed
/// check's margin is negative and a passed one's is not.
pub fn margins(world: &World, r: &RunResult, checks: &[Check]) -> Vec<Margin> {
    let g = &world.spec.gate;
    let passed = |name: &str| checks.iter().find(|c| c.name == name).map(|c| c.passed);
    let mut out = Vec::new();
    if r.outcome != RunOutcome::Completed {
        out.push(Margin {
            check: "run_completed".into(),
            value: BROKEN,
            raw: BROKEN,
        });
    }
    let mut push = |name: &str, raw: f64, ok: Option<bool>| {
        let raw = raw.max(MARGIN_FLOOR);
        let value = match ok {
            Some(true) => raw.max(0.0),
            Some(false) => raw.min(-1e-9),
            None => raw,
        };
        out.push(Margin {
            check: name.into(),
            value,
            raw,
        });
    };
    if let Some((_, m)) = r.true_clearance() {
        push(
            "clearance",
            m.min_m - g.min_clearance_m,
            passed("clearance"),
        );
        push("collisions", m.min_m, passed("collisions"));
    }
    if let Some(m) = &r.self_clearance {
        push("self_collision", m.min_m, passed("self_collision"));
    }
    let weight = world.plant_params().m_l * world.spec.vehicle.gravity;
    let tension = r.cable.min_tension_n / weight.max(1e-9);
    match passed("slack_cable") {
        Some(ok) if g.fail_on_slack => push("slack_cable", tension, Some(ok)),
        // not a check of the gate: the tension's margin for an objective that asks for it
        _ => push("tension", tension, None),
    }
    let err = super::final_load_error(world, r);
    push(
        "goal",
        (g.goal_tolerance_m - err) / g.goal_tolerance_m.max(1e-9),
        passed("goal"),
    );
    for c in checks {
        let (Some(v), Some(t)) = (c.value, c.threshold) else {
            continue;
        };
        match c.name {
            "constraint_violations" | "qp_failures" | "deadline_misses" | "numerics" => {
                push(c.name, (t + 0.5 - v) / (t + 1.0), Some(c.passed));
            }
            "step_time" => push(c.name, (t - v) / t.max(1e-9), Some(c.passed)),
            _ => {}
        }
    }
    out
}

/// The robustness of a run under `objective`: the smallest of its margins (a run that broke is
/// [`BROKEN`]). Under [`Objective::Gate`] it is negative exactly when the gate fails.
pub fn robustness(objective: Objective, margins: &[Margin]) -> f64 {
    let gate_checks = |m: &&Margin| m.check != "tension";
    margins
        .iter()
        .filter(|m| {
            m.check == "run_completed"
                || objective
                    .checks()
                    .is_none_or(|c| c.contains(&m.check.as_str()))
        })
        .filter(|m| objective != Objective::Gate || gate_checks(m))
        .map(|m| m.value)
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robustness_is_shown_with_its_unit_and_a_marginal_failure_is_flagged() {
        assert_eq!(
            Objective::Clearance.show(-0.0003),
            "-0.3 mm (a marginal failure)"
        );
        assert_eq!(Objective::Clearance.show(0.012), "12.0 mm");
        assert_eq!(Objective::Clearance.show(-0.05), "-50.0 mm");
        assert_eq!(Objective::Goal.show(-0.5), "-0.5000");
        assert!(Objective::Clearance.unit().starts_with("mm"));
        assert!(Objective::Gate.unit().contains("metres"));
    }
}
