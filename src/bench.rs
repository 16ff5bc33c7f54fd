//! The planner benchmark: a world's closed loop per QP backend, solver mode and horizon, with
//! per-phase step times. Timings are measurements of this machine, never test assertions.

use crate::report::Stats;
use crate::sim;
use crate::solver::StepStatus;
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
    /// Control steps measured: those whose step was taken (a failed QP's or model's steps
    /// return at once and are counted in `failed_steps` instead).
    pub steps: usize,
    /// Steps whose QP failed or whose model could not be evaluated.
    pub failed_steps: usize,
    /// Whether the run broke off (the plant failed) before `t_final`.
    pub run_failed: bool,
    /// Setting the planner and plant up (ms): the OCP, the constrained planner's route search,
    /// the workspaces.
    pub setup_ms: f64,
    /// Steps over the control period `mpc.dt`, and over half of it.
    pub deadline_misses: [usize; 2],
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
    let setup = std::time::Instant::now();
    let mut mpc = sim::controller(&w);
    let mut plant = sim::plant(&w);
    let setup_ms = setup.elapsed().as_secs_f64() * 1e3;
    let start = std::time::Instant::now();
    let r = if w.spec.controller.is_some() {
        sim::simulate(&w)
    } else {
        sim::run(&w, plant.as_mut(), &mut mpc)
    };
    let wall = start.elapsed().as_secs_f64();
    let rep = crate::report::build(&w, &r);
    let taken =
        |s: &&sim::Sample| matches!(s.info.status, StepStatus::Ok | StepStatus::NotConverged);
    let col = |f: fn(&sim::Sample) -> f64| {
        Stats::of(&r.samples.iter().filter(taken).map(f).collect::<Vec<_>>())
    };
    let steps = r.samples.iter().filter(taken).count();
    Case {
        method,
        backend,
        mode,
        horizon,
        steps,
        failed_steps: r.samples.len() - steps,
        run_failed: r.outcome != sim::RunOutcome::Completed,
        setup_ms,
        deadline_misses: [r.steps_over(1.0), r.steps_over(0.5)],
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

/// A table of cases for the terminal: the runs that completed, then those that broke off
/// (their statistics cover only the steps taken before).
pub fn table(cases: &[Case]) -> String {
    let head = "method       backend   mode       N    steps fail  step ms: mean  median    p99     max | linearize med | qp med  qp it mean max | prep med  feedback med | >dt >dt/2 | setup ms | pass  RTF\n";
    let mut s = String::from(head);
    let (ok, broke): (Vec<&Case>, Vec<&Case>) = cases.iter().partition(|c| !c.run_failed);
    for (i, part) in [ok, broke].iter().enumerate() {
        if i == 1 && !part.is_empty() {
            s += "runs that broke off (statistics of the steps before):\n";
        }
        for c in part {
            s += &row(c);
        }
    }
    s
}

fn row(c: &Case) -> String {
    let ph = |k: &str| c.phases[k]["median"].as_f64().unwrap_or(f64::NAN);
    format!(
        "{:<12} {:<9} {:<9} {:>4} {:>7} {:>4} {:>13.2} {:>7.2} {:>6.2} {:>7.2} | {:>13.2} | {:>6.2} {:>8.1} {:>4.0} | {:>8.2} {:>13.2} | {:>3} {:>5} | {:>8.1} | {:<5} {:.1}\n",
        format!("{:?}", c.method).to_lowercase(),
        format!("{:?}", c.backend).to_lowercase(),
        format!("{:?}", c.mode).to_lowercase(),
        c.horizon,
        c.steps,
        c.failed_steps,
        c.step_ms.mean,
        c.step_ms.median,
        c.step_ms.p99,
        c.step_ms.max,
        ph("linearize"),
        ph("qp"),
        c.qp_iterations.mean,
        c.qp_iterations.max,
        ph("preparation"),
        ph("feedback"),
        c.deadline_misses[0],
        c.deadline_misses[1],
        c.setup_ms,
        if c.passed { "yes" } else { "no" },
        c.real_time_factor
    )
}
