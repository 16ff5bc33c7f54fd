//! The planner benchmark: a world's closed loop per QP backend, solver mode and horizon, with
//! per-phase step times. Timings are measurements of this machine, never test assertions.

use crate::report::Stats;
use crate::sim;
use crate::world::{ObstacleMethod, QpBackend, SolverMode, World};
use serde::Serialize;

/// One benchmark case and its measurements.
#[derive(Clone, Debug, Serialize)]
pub struct Case {
    /// How the planner avoids the plates.
    pub method: ObstacleMethod,
    /// QP backend.
    pub backend: QpBackend,
    /// Solver mode.
    pub mode: SolverMode,
    /// Horizon `N` (with the world's `dt`, so the control period stays the same).
    pub horizon: usize,
    /// Control steps measured.
    pub steps: usize,
    /// Whole step (ms).
    pub step_ms: Stats,
    /// Phases (ms): `linearize` (sensitivities and cost models), `qp` (QP solves),
    /// `preparation` (work before the measurement) and `feedback` (work after it).
    pub phases: serde_json::Value,
    /// QP iterations per step.
    pub qp_iterations: Stats,
    /// Failed QPs.
    pub qp_failures: usize,
    /// Whether the gate passed.
    pub passed: bool,
    /// Simulated time over wall time of the whole closed loop (planner and plant).
    pub real_time_factor: f64,
}

/// Runs one case.
pub fn run_case(
    base: &World,
    method: ObstacleMethod,
    backend: QpBackend,
    mode: SolverMode,
    horizon: usize,
    duration: Option<f64>,
) -> Case {
    let mut w = base.clone();
    w.spec.mpc.obstacle_method = method;
    w.spec.mpc.qp = backend;
    w.spec.mpc.mode = mode;
    w.spec.mpc.horizon = horizon;
    if let Some(d) = duration {
        w.spec.simulation.t_final = d;
    }
    let mut mpc = sim::controller(&w);
    let mut plant = sim::plant(&w);
    let start = std::time::Instant::now();
    let r = sim::run(&w, plant.as_mut(), &mut mpc);
    let wall = start.elapsed().as_secs_f64();
    let rep = crate::report::build(&w, &r);
    let col = |f: fn(&sim::Sample) -> f64| Stats::of(&r.samples.iter().map(f).collect::<Vec<_>>());
    Case {
        method,
        backend,
        mode,
        horizon,
        steps: r.samples.len(),
        step_ms: col(|s| s.info.time_ms),
        phases: serde_json::json!({
            "linearize": col(|s| s.info.linearize_ms),
            "qp": col(|s| s.info.qp_ms),
            "preparation": col(|s| s.info.preparation_ms),
            "feedback": col(|s| s.info.feedback_ms),
        }),
        qp_iterations: col(|s| s.info.qp_iterations as f64),
        qp_failures: r.samples.iter().map(|s| s.info.qp_failures).sum(),
        passed: rep.passed,
        real_time_factor: r.final_time / wall,
    }
}

/// A table of cases for the terminal.
pub fn table(cases: &[Case]) -> String {
    let mut s = String::from(
        "method       backend   mode       N    steps  step ms: mean  median    p99     max | linearize med | qp med  qp it | prep med  feedback med | pass  RTF\n",
    );
    for c in cases {
        let ph = |k: &str| c.phases[k]["median"].as_f64().unwrap_or(f64::NAN);
        s += &format!(
            "{:<12} {:<9} {:<9} {:>4} {:>7} {:>13.2} {:>7.2} {:>6.2} {:>7.2} | {:>13.2} | {:>6.2} {:>6.1} | {:>8.2} {:>13.2} | {:<5} {:.1}\n",
            format!("{:?}", c.method).to_lowercase(),
            format!("{:?}", c.backend).to_lowercase(),
            format!("{:?}", c.mode).to_lowercase(),
            c.horizon,
            c.steps,
            c.step_ms.mean,
            c.step_ms.median,
            c.step_ms.p99,
            c.step_ms.max,
            ph("linearize"),
            ph("qp"),
            c.qp_iterations.mean,
            ph("preparation"),
            ph("feedback"),
            if c.passed { "yes" } else { "no" },
            c.real_time_factor
        );
    }
    s
}
