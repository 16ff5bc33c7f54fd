//! Outputs of a run: the gate's verdict, `report.json`, `trajectory.csv` and SVG plots.
//!
//! Every file is written to a temporary name and renamed into place, `report.json` last, so a
//! folder never holds a half-written report. Timings (`solver.step_ms`, `timing`) are the only
//! fields of `report.json` that differ between two runs of the same world.

pub mod falsify;
pub mod gate;
pub mod html;
pub mod mcap;
pub mod output;
pub mod summary;

pub use crate::provenance::{dep_version, versions};
pub mod plot;

use crate::model::{NU, NX, idx};
use crate::sim::RunResult;
use crate::world::World;
use gate::Check;
use serde::Serialize;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Summary statistics of a sample (nearest-rank percentiles).
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Stats {
    /// Mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

impl Stats {
    /// Statistics of `v` (zeros when empty).
    pub fn of(v: &[f64]) -> Self {
        if v.is_empty() {
            return Stats {
                mean: 0.0,
                median: 0.0,
                p99: 0.0,
                max: 0.0,
            };
        }
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let rank = |q: f64| s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
        Stats {
            mean: s.iter().sum::<f64>() / s.len() as f64,
            median: rank(0.5),
            p99: rank(0.99),
            max: s[s.len() - 1],
        }
    }
}

/// A run's verdict: the gate's, against what the world expects (`expect`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Every check passed, as expected.
    Pass,
    /// A check failed, or a world expected to fail passed.
    Fail,
    /// A world expected to fail failed (pytest's xfail): not a failure of the gate.
    ExpectedFailure,
}

impl Verdict {
    /// Its name in `report.json`, `runs.jsonl` and `summary.csv`.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Pass => "pass",
            Verdict::Fail => "fail",
            Verdict::ExpectedFailure => "xfail",
        }
    }

    /// Its word for a person (terminal, pages).
    pub fn word(self) -> &'static str {
        match self {
            Verdict::Pass => "PASS",
            Verdict::Fail => "FAIL",
            Verdict::ExpectedFailure => "XFAIL",
        }
    }

    /// Whether the gate accepts it (exit 0): a pass or an expected failure.
    pub fn accepted(self) -> bool {
        self != Verdict::Fail
    }
}

/// The name of the check that holds a world's expectation to fail.
pub const EXPECTED_FAILURE: &str = "expected_failure";

/// The evaluated run: verdict, checks and the JSON report.
pub struct Report {
    /// Whether every check passed (an expected failure's physical checks failed, so `false`:
    /// the gate's acceptance is [`Verdict::accepted`]).
    pub passed: bool,
    /// The verdict against the world's expectation.
    pub verdict: Verdict,
    /// The checks, in order.
    pub checks: Vec<Check>,
    /// The report document.
    pub json: Value,
}

/// Final load-position error (m).
pub fn final_load_error(world: &World, r: &RunResult) -> f64 {
    let goal = world.spec.goal.load_position;
    (0..3)
        .map(|i| (r.final_state[i] - goal[i]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Evaluates the gate and builds the report document.
pub fn build(world: &World, r: &RunResult) -> Report {
    let mut checks = gate::evaluate(world, r);
    let held = checks.iter().all(|c| c.passed);
    let verdict = match (world.spec.expect, held) {
        (crate::world::Expect::Pass, true) => Verdict::Pass,
        (crate::world::Expect::Pass, false) => Verdict::Fail,
        (crate::world::Expect::Fail, true) => Verdict::Fail,
        (crate::world::Expect::Fail, false) => Verdict::ExpectedFailure,
    };
    if world.spec.expect == crate::world::Expect::Fail {
        checks.push(Check {
            name: EXPECTED_FAILURE,
            passed: !held,
            value: None,
            threshold: None,
            message: if held {
                "expected to fail, passed: every check of the gate held (`expect = \"fail\"`)"
                    .into()
            } else {
                "expected to fail, and failed (`expect = \"fail\"`): an expected failure".into()
            },
        });
    }
    let passed = checks.iter().all(|c| c.passed);
    let step_ms: Vec<f64> = r.samples.iter().map(|s| s.info.time_ms).collect();
    let qp_failures: usize = r.samples.iter().map(|s| s.info.qp_failures).sum();
    let mut by_status = serde_json::Map::new();
    for s in &r.samples {
        let e = by_status.entry(s.info.status.as_str()).or_insert(json!(0));
        *e = json!(e.as_u64().unwrap_or(0) + 1);
    }
    let qp_it: Vec<f64> = r
        .samples
        .iter()
        .map(|s| s.info.qp_iterations as f64)
        .collect();
    let sqp_it: Vec<f64> = r
        .samples
        .iter()
        .map(|s| s.info.sqp_iterations as f64)
        .collect();
    let err = final_load_error(world, r);
    let sim_time = r.final_time;
    let wall = r.total_wall_s;
    let world_json = serde_json::to_value(&world.spec).expect("world serializes");
    let overall = r.true_clearance();
    let mut bodies = serde_json::Map::new();
    for (i, m) in r.body_clearance.iter().enumerate() {
        bodies.insert(
            crate::sim::audit::BODY_NAMES[i].into(),
            serde_json::to_value(m).expect("numbers"),
        );
    }
    let json = json!({
        "schema": "quadpulley.report/1",
        "verdict": verdict.as_str(),
        "expect": world.spec.expect,
        "reasons": checks.iter().filter(|c| !c.passed || passed || c.name == EXPECTED_FAILURE).map(|c| c.message.clone()).collect::<Vec<_>>(),
        "checks": checks,
        "run": {
            "world": world.spec.name,
            "source": world.source,
            "outcome": r.outcome,
            "t_final_s": sim_time,
            "control_steps": r.samples.len(),
            "mode": world.spec.mpc.mode,
            "horizon": world.spec.mpc.horizon,
            "dt_s": world.spec.mpc.dt,
        },
        "plant": { "engine": r.plant_engine, "step_s": r.plant_step, "seed": world.spec.simulation.seed, "vehicle": r.plant_report },
        "goal": {
            "final_load_error_m": err,
            "final_load_position_m": &r.final_state[..3],
            "target_load_position_m": world.spec.goal.load_position,
            "tolerance_m": world.spec.gate.goal_tolerance_m,
        },
        "clearance": {
            "min_m": overall.map(|(_, m)| m.min_m).or(r.point_clearance.as_ref().map(|c| c.min_m)),
            "kind": if overall.is_some() { "true geometry (parry): quadrotor box, cable capsule, load ball against the plate boxes" } else { "point (no true-geometry minimum: no obstacles)" },
            "body": overall.map(|(b, _)| crate::sim::audit::BODY_NAMES[b]),
            "t_s": overall.map(|(_, m)| m.t_s),
            "obstacle": overall.map(|(_, m)| m.obstacle.clone()),
            "threshold_m": world.spec.gate.min_clearance_m,
            "bodies": bodies,
            "load_to_quadrotor": r.self_clearance,
            "point": {
                "kind": "the paper's: cable points against the plate planes, inside their footprints",
                "min_m": r.point_clearance.as_ref().map(|c| c.min_m),
                "t_s": r.point_clearance.as_ref().map(|c| c.t_s),
                "obstacle": r.point_clearance.as_ref().map(|c| c.obstacle.clone()),
                "cable_point": r.point_clearance.as_ref().map(|c| c.point),
            },
        },
        "motion": {
            "max_tilt_rad": r.samples.iter().map(|s| (s.x[idx::PHI].cos() * s.x[idx::PHI + 1].cos()).clamp(-1.0, 1.0).acos()).fold(0.0, f64::max),
            "max_moment_nm": r.samples.iter().map(|s| s.u[1].abs().max(s.u[2].abs())).fold(0.0, f64::max),
            "max_body_rate_radps": r.samples.iter().map(|s| (0..3).map(|i| s.x[idx::BODY_RATES + i].abs()).fold(0.0, f64::max)).fold(0.0, f64::max),
        },
        "controller": world.spec.controller.as_ref().map(|c| json!({
            "command": c.command,
            "name": r.controller,
            "late": c.late,
            "timeout_s": c.timeout_s,
            "reply_overhead_ms": (!r.reply_overhead_ms.is_empty()).then(|| Stats::of(&r.reply_overhead_ms)),
        })),
        "planner": {
            "route": r.route,
            "went_over": went_over(world, r),
            "disturbance_estimation": r.force_estimate.is_some(),
            "disturbance_estimate": r.force_estimate,
            "robust": world.spec.mpc.robust.as_ref().map(|rb| {
                let widest = r.samples.iter().map(|s| s.info.max_backoff).fold(0.0, f64::max);
                json!({
                    "force_quad_n": rb.force_quad_n,
                    "force_load_n": rb.force_load_n,
                    "max_backoff_m": rb.max_backoff_m,
                    "largest_backoff_m": widest,
                    "capped": widest >= rb.max_backoff_m,
                })
            }),
        },
        "collisions": r.collisions,
        "model_mismatch": r.mismatch,
        "cable": r.cable,
        "solver": {
            // the built-in planner's settings: none of them when another controller flew
            "mode": r.controller.is_none().then_some(world.spec.mpc.mode),
            "qp_backend": r.qp_backend,
            "qp_failures": qp_failures,
            "fallback_steps": r.fallback_steps,
            "obstacle_method": r.controller.is_none().then_some(world.spec.mpc.obstacle_method),
            "planner": planner_name(world, r),
            "constraint_violations": {
                "steps": r.samples.iter().filter(|s| s.info.max_slack > gate::SLACK_TOLERANCE).count(),
                "max_slack": r.samples.iter().map(|s| s.info.max_slack).fold(0.0, f64::max),
                "tolerance": gate::SLACK_TOLERANCE,
            },
            "steps_by_status": by_status,
            "shift_held_steps": r.samples.iter().filter(|s| s.info.shift_held).count(),
            "qp_iterations": Stats::of(&qp_it),
            "sqp_iterations": Stats::of(&sqp_it),
            "step_ms": Stats::of(&step_ms),
            "phases_ms": {
                "linearize": Stats::of(&r.samples.iter().map(|s| s.info.linearize_ms).collect::<Vec<_>>()),
                "qp": Stats::of(&r.samples.iter().map(|s| s.info.qp_ms).collect::<Vec<_>>()),
                "preparation": Stats::of(&r.samples.iter().map(|s| s.info.preparation_ms).collect::<Vec<_>>()),
                "feedback": Stats::of(&r.samples.iter().map(|s| s.info.feedback_ms).collect::<Vec<_>>()),
            },
        },
        "timing": {
            "planner_s": r.planner_wall_s,
            "plant_s": r.plant_wall_s,
            "audit_s": r.audit_wall_s,
            "estimator_s": r.force_estimate.map(|_| r.estimator_wall_s),
            "total_s": r.total_wall_s,
            "real_time_factor": if wall > 0.0 { sim_time / wall } else { 0.0 },
            "deadline": {
                "period_ms": r.period_ms,
                "steps_over_period": r.steps_over(1.0),
                "steps_over_half_period": r.steps_over(0.5),
            },
        },
        "world": world_json,
        "versions": versions(),
    });
    Report {
        passed,
        verdict,
        checks,
        json,
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".tmp-{}", std::process::id()));
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })?;
    std::fs::rename(&tmp, path).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

/// The trajectory as CSV (columns documented in `docs/reports.md`).
pub fn trajectory_csv(r: &RunResult) -> Result<Vec<u8>, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut head: Vec<String> = vec!["t".into()];
    head.extend(idx::NAMES.iter().map(|s| s.to_string()));
    head.extend(idx::INPUT_NAMES.iter().map(|s| s.to_string()));
    head.extend(
        [
            "status",
            "qp_status",
            "sqp_iterations",
            "qp_iterations",
            "step_ms",
            "linearize_ms",
            "qp_ms",
            "point_clearance_m",
            "clearance_quadrotor_m",
            "clearance_cable_m",
            "clearance_load_m",
            "min_tension_n",
            "mismatch_load_position_m",
            "mismatch_attitude_rad",
            "mismatch_cable_length_m",
            "constraint_slack",
            "qp_cold_restarts",
            "deadline_missed",
            "qp_rows",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    // a plant with rotors or a rope (its own report) adds the rotors' saturation
    let realistic = !r.plant_report.is_null();
    if realistic {
        head.push("rotor_saturation_n".into());
    }
    let estimated = r.force_estimate.is_some();
    if estimated {
        head.extend(
            crate::model::estimate::CSV_COLUMNS
                .iter()
                .map(|s| s.to_string()),
        );
    }
    w.write_record(&head)?;
    for s in &r.samples {
        let mut row: Vec<String> = Vec::with_capacity(head.len());
        row.push(format!("{:.3}", s.t));
        row.extend(s.x.iter().take(NX).map(|v| format!("{v:.9e}")));
        row.extend(s.u.iter().take(NU).map(|v| format!("{v:.9e}")));
        row.push(s.info.status.as_str().into());
        row.push(
            serde_json::to_value(s.info.qp_status)
                .ok()
                .and_then(|v| v.as_str().map(String::from))
                .unwrap_or_default(),
        );
        row.push(s.info.sqp_iterations.to_string());
        row.push(s.info.qp_iterations.to_string());
        row.push(format!("{:.4}", s.info.time_ms));
        row.push(format!("{:.4}", s.info.linearize_ms));
        row.push(format!("{:.4}", s.info.qp_ms));
        row.push(s.clearance_m.map(|c| format!("{c:.6}")).unwrap_or_default());
        for c in s.body_clearance_m {
            row.push(if c.is_finite() {
                format!("{c:.6}")
            } else {
                String::new()
            });
        }
        row.push(format!("{:.6}", s.min_tension_n));
        for g in ["load_position_m", "attitude_rad", "cable_length_m"] {
            let i = crate::sim::mismatch::GROUPS
                .iter()
                .position(|(n, _, _)| *n == g)
                .expect("group");
            row.push(
                s.mismatch
                    .map(|m| format!("{:.3e}", m[i]))
                    .unwrap_or_default(),
            );
        }
        row.push(format!("{:.3e}", s.info.max_slack));
        row.push(s.info.qp_cold_restarts.to_string());
        row.push(u8::from(s.info.time_ms > r.period_ms).to_string());
        row.push(s.info.qp_rows.to_string());
        if realistic {
            row.push(format!("{:.6}", s.saturation_n));
        }
        if estimated {
            let e = s.force_estimate.unwrap_or_default().to_array();
            row.extend(e.iter().map(|v| format!("{v:.6}")));
        }
        w.write_record(&row)?;
    }
    w.into_inner().map_err(|e| csv::Error::from(e.into_error()))
}

/// Writes all outputs of a run into `dir` (created if needed; a staging folder of
/// [`output::Staging`] for the command line); `report.json` last.
pub fn write_outputs(
    dir: &Path,
    world: &World,
    r: &RunResult,
    rep: &Report,
) -> std::io::Result<()> {
    write_outputs_in(dir, world, r, rep, None)
}

/// [`write_outputs`] of a run that belongs to another page (a falsification's found world):
/// its page links back to it ([`html::RunContext`]).
pub fn write_outputs_in(
    dir: &Path,
    world: &World,
    r: &RunResult,
    rep: &Report,
    ctx: Option<&html::RunContext>,
) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let csv = trajectory_csv(r).map_err(std::io::Error::other)?;
    write_atomic(&dir.join("trajectory.csv"), &csv)?;
    // the figures once: as files, and in the page
    let figs = plot::figures(world, r);
    for (name, f) in figs
        .as_ref()
        .map_err(|e| std::io::Error::other(e.clone()))?
    {
        write_atomic(&dir.join(name), f.svg.as_bytes())?;
    }
    write_atomic(
        &dir.join("world.resolved.toml"),
        world.resolved_toml().as_bytes(),
    )?;
    write_atomic(
        &dir.join("flight.mcap"),
        &mcap::write(world, r).map_err(std::io::Error::other)?,
    )?;
    write_atomic(
        &dir.join("report.html"),
        html::run_page(world, r, rep, &figs, ctx).as_bytes(),
    )?;
    let mut text = serde_json::to_string_pretty(&rep.json).map_err(std::io::Error::other)?;
    text.push('\n');
    write_atomic(&dir.join("report.json"), text.as_bytes())
}

/// A sweep run page's report (its `sweep` object names the plan and the run, for `merge`).
pub const RUN_PAGE_JSON: &str = "report.json";
/// A sweep run page's side view, with its labels (the falsify page shows it full width).
pub const RUN_PAGE_SIDE_VIEW: &str = "side_view.svg";
/// The sweep page's thumbnail of a run: the side view without text ([`plot::thumbnail`]).
pub const RUN_PAGE_THUMB: &str = "thumb.svg";
/// A sweep run page.
pub const RUN_PAGE_HTML: &str = "report.html";
/// Every file [`write_run_page`] writes into a sweep run's folder `runs/<id>/`: the one list
/// that resuming, `--restart` and `merge` go by.
pub const RUN_PAGE_FILES: [&str; 4] = [
    RUN_PAGE_JSON,
    RUN_PAGE_SIDE_VIEW,
    RUN_PAGE_THUMB,
    RUN_PAGE_HTML,
];

/// Writes a sweep run's page folder `dir`: [`RUN_PAGE_FILES`], the report with `sweep` (the
/// plan and run it belongs to) added, the side view, its thumbnail, the page; the page last.
pub fn write_run_page(
    dir: &Path,
    world: &World,
    r: &RunResult,
    rep: &Report,
    ctx: &html::RunContext,
    sweep: Value,
) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut json = rep.json.clone();
    json["sweep"] = sweep;
    let mut text = serde_json::to_string_pretty(&json).map_err(std::io::Error::other)?;
    text.push('\n');
    write_atomic(&dir.join(RUN_PAGE_JSON), text.as_bytes())?;
    let figs = plot::figures(world, r);
    if let Some((_, f)) = figs
        .iter()
        .flatten()
        .find(|(n, _)| *n == RUN_PAGE_SIDE_VIEW)
    {
        write_atomic(&dir.join(RUN_PAGE_SIDE_VIEW), f.svg.as_bytes())?;
    }
    if let Ok(svg) = plot::thumbnail(world, r) {
        write_atomic(&dir.join(RUN_PAGE_THUMB), svg.as_bytes())?;
    }
    write_atomic(
        &dir.join(RUN_PAGE_HTML),
        html::run_page(world, r, rep, &figs, Some(ctx)).as_bytes(),
    )
}

/// The verdict in one sentence that says why, in units a person reads (mm, s): for a failure
/// the deepest collision (body, plate, depth, when) or the first failed check, and whether the
/// paper's point clearance saw it; for a pass the closest approach and its margin.
pub fn headline(world: &World, r: &RunResult, rep: &Report) -> String {
    // whole millimetres, but a sub-centimetre depth or margin to a tenth
    let mm = |m: f64| {
        let v = 1000.0 * m;
        if v.abs() < 10.0 && v != 0.0 {
            format!("{v:.1} mm")
        } else {
            format!("{v:.0} mm")
        }
    };
    if rep.passed {
        let over = went_over(world, r);
        let over = if over.is_empty() {
            String::new()
        } else {
            format!(
                "; it went over {} instead of through the gap below",
                over.iter()
                    .map(|n| format!("`{n}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        return match r.true_clearance() {
            Some((b, m)) => format!(
                "PASS: the closest approach was the {} to `{}`, {} at t = {:.2} s (threshold {}){over}",
                crate::sim::audit::BODY_NAMES[b],
                m.obstacle,
                mm(m.min_m),
                m.t_s,
                mm(world.spec.gate.min_clearance_m)
            ),
            None => "PASS: every check held (no obstacles)".into(),
        };
    }
    let deepest = r
        .collisions
        .iter()
        .max_by(|a, b| a.max_penetration_m.total_cmp(&b.max_penetration_m));
    let mut out = match deepest {
        Some(c) => {
            let what = if c.obstacle == crate::sim::audit::SELF_OBSTACLE {
                "the load entered the quadrotor's box".to_string()
            } else {
                format!("the {} cut `{}`", c.body, c.obstacle)
            };
            let (a, b) = (c.start_s, c.start_s + c.duration_s);
            let when = if format!("{a:.2}") == format!("{b:.2}") {
                format!("t = {a:.2} s")
            } else {
                format!("t = {a:.2}-{b:.2} s")
            };
            let mut s = format!("FAIL: {what} {} deep at {when}", mm(c.max_penetration_m));
            if c.body == "cable" {
                // a cable's depth is no plate's thickness: say what it measures
                s += " (depth: the cable's length past the plate's face)";
            }
            if let Some(p) = &r.point_clearance
                && p.min_m > 0.0
                && c.obstacle != crate::sim::audit::SELF_OBSTACLE
            {
                s += &format!(
                    "; the paper's point clearance missed it (+{:.1} mm)",
                    1000.0 * p.min_m
                );
            }
            s
        }
        None => {
            // a planner that broke down first, else the first failed check
            let c = rep
                .checks
                .iter()
                .find(|c| !c.passed && c.name == "numerics")
                .or_else(|| rep.checks.iter().find(|c| !c.passed))
                .expect("a failed check");
            format!("FAIL: {}", c.message)
        }
    };
    // a planner that broke down says so first: its collisions follow from it
    let broke = rep
        .checks
        .iter()
        .find(|c| c.name == "numerics" && !c.passed);
    if let (Some(b), Some(_)) = (broke, deepest) {
        out = format!("FAIL: {}; then {}", b.message, &out["FAIL: ".len()..]);
    }
    // the other failed checks, but the ones the sentence already told
    let told: &[&str] = match deepest {
        Some(c) if c.obstacle == crate::sim::audit::SELF_OBSTACLE => &["self_collision"],
        Some(_) => &["clearance", "collisions"],
        None => &[],
    };
    let others: Vec<&str> = rep
        .checks
        .iter()
        .filter(|c| !c.passed && !told.contains(&c.name))
        .filter(|c| !(broke.is_some() && c.name == "numerics"))
        .map(|c| c.name)
        .collect();
    if deepest.is_some() && !others.is_empty() {
        out += &format!(" (also failed: {})", others.join(", "));
    }
    if rep.verdict == Verdict::ExpectedFailure {
        out = format!("XFAIL (expected failure): {}", &out["FAIL: ".len()..]);
    }
    out
}

/// Which planner flew, in words: its obstacle method, QP backend and solver mode
/// ("ours (constraints on the true shapes), riccati QP, rti").
pub fn planner_label(world: &World) -> String {
    use crate::world::{ObstacleMethod, QpBackend, SolverMode};
    let m = &world.spec.mpc;
    let method = match m.obstacle_method {
        ObstacleMethod::Potential => "the paper's (potential field)",
        ObstacleMethod::Constraints => "ours (constraints on the true shapes)",
        ObstacleMethod::Both => "potential field and constraints",
    };
    let qp = match m.qp {
        QpBackend::Riccati => "riccati",
        QpBackend::Clarabel => "clarabel",
    };
    let mode = match m.mode {
        SolverMode::Rti => "rti",
        SolverMode::Converged => "converged SQP",
    };
    let mut label = format!("{method}, {qp} QP, {mode}");
    if let Some(tau) = m.motor_time_constant_s.filter(|&t| t > 0.0) {
        label += &format!(", motor lag {:.1} ms compensated", tau * 1e3);
    }
    label
}

/// Who flew the run: the external controller (its command, name and version), or the
/// built-in planner's [`planner_label`].
pub fn planner_name(world: &World, r: &RunResult) -> String {
    r.controller.clone().unwrap_or_else(|| planner_label(world))
}

/// The route's outcome in a sentence (terminal and run page).
pub fn route_line(rt: &crate::ocp::route::RouteReport, fallback_steps: usize) -> String {
    let mut s = if rt.found {
        format!(
            "{} route, {:.2} m, {} poses",
            if rt.method == crate::ocp::route::RouteMethod::Line {
                "start-goal line"
            } else {
                "searched"
            },
            rt.length_m,
            rt.poses
        )
    } else {
        format!(
            "no route through the plates: {}; holding a hover at the start",
            rt.reason.as_deref().unwrap_or("none found")
        )
    };
    if fallback_steps > 0 {
        s += &format!("; {fallback_steps} steps on the fallback input");
    }
    s
}

/// The horizontal plates the flight went over: each with another plate below it in its
/// footprint (a tunnel's ceiling, a stair), which the load (the lowest body) stayed above while
/// inside its footprint. A tunnel flown over is not a tunnel passed, so the verdict says so.
pub fn went_over(world: &World, r: &RunResult) -> Vec<String> {
    use crate::world::Axis;
    let level: Vec<_> = world
        .spec
        .obstacles
        .plates
        .iter()
        .filter(|p| p.normal == Axis::Z)
        .collect();
    let overlaps = |a: Option<[f64; 2]>, b: [f64; 2]| a.is_some_and(|a| a[0] < b[1] && b[0] < a[1]);
    let mut out = Vec::new();
    for p in &level {
        let (Some(px), Some(py)) = (p.x, p.y) else {
            continue;
        };
        let below = level
            .iter()
            .any(|q| q.name != p.name && q.at < p.at && overlaps(q.x, px) && overlaps(q.y, py));
        if !below {
            continue;
        }
        let (mut inside, mut above) = (0, true);
        for smp in &r.samples {
            let v = p.velocity;
            let (x, y, z) = (smp.x[0] - v[0] * smp.t, smp.x[1] - v[1] * smp.t, smp.x[2]);
            if (px[0]..=px[1]).contains(&x) && (py[0]..=py[1]).contains(&y) {
                inside += 1;
                above &= z > p.at + v[2] * smp.t + 0.5 * p.thickness;
            }
        }
        if inside > 0 && above {
            out.push(p.name.clone());
        }
    }
    out
}

/// One-paragraph summary for the terminal: the headline first.
pub fn summary(world: &World, r: &RunResult, rep: &Report) -> String {
    let s = &rep.json["solver"]["step_ms"];
    let mut out = headline(world, r, rep) + "\n";
    out += &format!("planner {}\n", planner_name(world, r));
    out += &format!(
        "world {} ({} s, {} control steps, {} / {}, plant {})\n",
        world.spec.name,
        r.final_time.round(),
        r.samples.len(),
        rep.json["solver"]["mode"].as_str().unwrap_or("external"),
        r.qp_backend,
        r.plant_engine
    );
    // the detail lines in one layout: a label column, then clearances in mm (as the verdict)
    out += &format!(
        "  {:<27}{:>9.1} mm; cable {:.3}..{:.3} m, lowest tension {:.3} N\n",
        "final load error",
        1000.0 * final_load_error(world, r),
        r.cable.min_length_m,
        r.samples
            .iter()
            .map(|s| s.x[idx::L])
            .fold(f64::NEG_INFINITY, f64::max),
        r.cable.min_tension_n,
    );
    for (i, m) in r.body_clearance.iter().enumerate() {
        if let Some(m) = m {
            out += &format!(
                "  {:<27}{:>9.1} mm at t = {:.2} s ({})\n",
                format!("true clearance {}", crate::sim::audit::BODY_NAMES[i]),
                1000.0 * m.min_m,
                m.t_s,
                m.obstacle
            );
        }
    }
    if let Some(m) = &r.self_clearance {
        out += &format!(
            "  {:<27}{:>9.1} mm at t = {:.2} s\n",
            "load to quadrotor's box",
            1000.0 * m.min_m,
            m.t_s
        );
    }
    if let Some(c) = &r.point_clearance {
        out += &format!(
            "  {:<27}{:>9.1} mm at t = {:.2} s ({}, cable point {})\n",
            "point clearance (paper's)",
            1000.0 * c.min_m,
            c.t_s,
            c.obstacle,
            c.point
        );
    }
    let mm = &r.mismatch["one_step"];
    if mm["load_position_m"]["count"].as_u64().unwrap_or(0) > 0 {
        out += &format!(
            "  one-step model mismatch: load position rms {:.2e} m (max {:.2e}), cable length rms {:.2e} m, attitude rms {:.2e} rad\n",
            mm["load_position_m"]["rms"].as_f64().unwrap_or(0.0),
            mm["load_position_m"]["max"].as_f64().unwrap_or(0.0),
            mm["cable_length_m"]["rms"].as_f64().unwrap_or(0.0),
            mm["attitude_rad"]["rms"].as_f64().unwrap_or(0.0),
        );
    }
    out += &format!(
        "  wall time: planner {:.2} s, plant {:.2} s, audit {:.2} s; real-time factor {:.1}\n",
        r.planner_wall_s,
        r.plant_wall_s,
        r.audit_wall_s,
        r.final_time / r.total_wall_s.max(1e-9)
    );
    out += &format!(
        "  step time ms: mean {:.2}, median {:.2}, p99 {:.2}, max {:.2}; QP failures {}\n",
        s["mean"].as_f64().unwrap_or(0.0),
        s["median"].as_f64().unwrap_or(0.0),
        s["p99"].as_f64().unwrap_or(0.0),
        s["max"].as_f64().unwrap_or(0.0),
        rep.json["solver"]["qp_failures"]
    );
    if let Some(rt) = &r.route {
        out += &format!(
            "  route planned before the flight in {:.1} ms: {}\n",
            rt.planning_ms,
            route_line(rt, r.fallback_steps)
        );
    }
    if let Some(e) = &r.force_estimate {
        let v = |f: &[f64; 3]| format!("[{:.2}, {:.2}, {:.2}]", f[0], f[1], f[2]);
        out += &format!(
            "  disturbance estimate at the end: quadrotor {} N, load {} N\n",
            v(&e.quad_n),
            v(&e.load_n)
        );
    }
    if let Some(why) = r.outcome.failure() {
        out += &format!("  {why}\n");
    }
    out += &format!("verdict: {}\n", rep.verdict.word());
    for c in &rep.checks {
        let tag = match (c.passed, rep.verdict) {
            (true, _) => "ok",
            (false, Verdict::ExpectedFailure) => "xfail",
            (false, _) => "FAIL",
        };
        out += &format!("  {:<7} {}\n", format!("[{tag}]"), c.message);
    }
    // one line per body and plate, as the page's table: a run that breaks down has a hundred
    for (body, obstacle, cs) in &collision_groups(&r.collisions) {
        let first = cs.iter().map(|c| c.start_s).fold(f64::INFINITY, f64::min);
        let last = cs
            .iter()
            .map(|c| c.start_s + c.duration_s)
            .fold(0.0, f64::max);
        let deepest = cs.iter().map(|c| c.max_penetration_m).fold(0.0, f64::max);
        out += &format!(
            "  collision: {body} with `{obstacle}`, {} event(s) at t = {first:.3}-{last:.3} s, {:.0} ms in contact, {:.1} mm deep at the deepest\n",
            cs.len(),
            1000.0 * cs.iter().map(|c| c.duration_s).sum::<f64>(),
            1000.0 * deepest
        );
    }
    out
}

/// A run's collisions by body and plate, in the order of their first contact: the terminal's
/// lines and the page's table.
pub(crate) type CollisionGroup<'a> = (&'a str, &'a str, Vec<&'a crate::sim::audit::Collision>);

/// Groups collisions by body and plate ([`CollisionGroup`]).
pub(crate) fn collision_groups(
    collisions: &[crate::sim::audit::Collision],
) -> Vec<CollisionGroup<'_>> {
    let mut groups: Vec<CollisionGroup> = Vec::new();
    for c in collisions {
        match groups
            .iter_mut()
            .find(|(b, o, _)| *b == c.body.as_str() && *o == c.obstacle.as_str())
        {
            Some(g) => g.2.push(c),
            None => groups.push((c.body.as_str(), c.obstacle.as_str(), vec![c])),
        }
    }
    groups
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(|i| i as f64).collect();
        let s = Stats::of(&v);
        assert_eq!((s.mean, s.median, s.p99, s.max), (50.5, 50.0, 99.0, 100.0));
        assert_eq!(Stats::of(&[3.0]).p99, 3.0);
    }

    #[test]
    fn atomic_write_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("qp-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write_atomic(&dir.join("a.txt"), b"hello").unwrap();
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("a.txt")]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
