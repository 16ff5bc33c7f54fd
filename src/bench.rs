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
    /// The route search's part of `setup_ms` (ms; `None` where no route is planned: the
    /// potential method, or a world without plates).
    pub route_ms: Option<f64>,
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
    let route_ms = mpc.ocp.route_report.as_ref().map(|r| r.planning_ms);
    let start = std::time::Instant::now();
    let r = if w.spec.controller.is_some() {
        sim::simulate(&w)
    } else {
        sim::run(&w, plant.as_mut(), &mut mpc)
    };
    let wall = start.elapsed().as_secs_f64();
    let mut c = case_of(&w, &r, wall);
    c.setup_ms = setup_ms;
    c.route_ms = route_ms;
    c
}

/// The measurements of a finished closed loop `r` of world `w` (planner settings read from
/// `w`) that took `wall` seconds; the setup times are left at zero.
fn case_of(w: &World, r: &sim::RunResult, wall: f64) -> Case {
    let m = &w.spec.mpc;
    let (method, backend, mode, horizon) = (m.obstacle_method, m.qp, m.mode, m.horizon);
    let rep = crate::report::build(w, r);
    // a failed step returns at once: its 0 ms would pull the statistics down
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
        setup_ms: 0.0,
        route_ms: None,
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
    let head = "method       backend   mode       N    steps fail  step ms: mean  median    p99     max | linearize med | qp med  qp it mean max | prep med  feedback med | >dt >dt/2 | setup ms route ms | pass  RTF\n";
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
        "{:<12} {:<9} {:<9} {:>4} {:>7} {:>4} {:>13.2} {:>7.2} {:>6.2} {:>7.2} | {:>13.2} | {:>6.2} {:>8.1} {:>4.0} | {:>8.2} {:>13.2} | {:>3} {:>5} | {:>8.1} {:>8} | {:<5} {:.1}\n",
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
        c.route_ms.map_or("-".to_string(), |v| format!("{v:.1}")),
        if c.passed { "yes" } else { "no" },
        c.real_time_factor
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A short closed loop of the paper's world (0.4 s, ten control steps).
    fn short() -> (World, sim::RunResult) {
        let mut w = World::default_world();
        w.spec.simulation.t_final = 0.4;
        let r = sim::simulate(&w);
        assert_eq!(r.samples.len(), 10);
        (w, r)
    }

    #[test]
    fn failed_steps_are_counted_apart_not_folded_into_the_times() {
        let (w, mut r) = short();
        // three steps whose QP failed: they return at once, with no time and no iterations
        for s in &mut r.samples[2..5] {
            s.info.status = StepStatus::QpFailed;
            s.info.time_ms = 0.0;
            s.info.qp_iterations = 0;
        }
        let kept: Vec<f64> = [0, 1, 5, 6, 7, 8, 9]
            .iter()
            .map(|&i| r.samples[i].info.time_ms)
            .collect();
        let c = case_of(&w, &r, 1.0);
        assert_eq!((c.steps, c.failed_steps), (7, 3));
        assert_eq!(c.step_ms.mean, Stats::of(&kept).mean);
        assert_eq!(c.step_ms.median, Stats::of(&kept).median);
        let its: Vec<f64> = [0, 1, 5, 6, 7, 8, 9]
            .iter()
            .map(|&i| r.samples[i].info.qp_iterations as f64)
            .collect();
        assert!(its.iter().all(|&n| n >= 1.0), "{its:?}");
        assert_eq!(c.qp_iterations.mean, Stats::of(&its).mean);
        assert_eq!(c.qp_iterations.max, Stats::of(&its).max);
        assert!(!c.run_failed);
    }

    #[test]
    fn a_run_that_broke_off_is_listed_apart_and_the_route_search_has_its_time() {
        let (w, r) = short();
        let ok = case_of(&w, &r, 1.0);
        let mut r2 = r.clone();
        r2.outcome = sim::RunOutcome::PlantFailed {
            t_s: 0.2,
            error: crate::model::ModelError::PitchSingular,
        };
        let mut broke = case_of(&w, &r2, 1.0);
        broke.horizon = 99;
        assert!(broke.run_failed);
        let t = table(&[broke, ok]);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 4, "{t}");
        // the completed run first, then the one that broke off under its own heading
        assert!(lines[1].starts_with("potential"), "{t}");
        assert!(!lines[1].contains(" 99 "), "{t}");
        assert!(lines[2].starts_with("runs that broke off"), "{t}");
        assert!(lines[3].contains(" 99 "), "{t}");
        // the potential method plans no route: its column says so
        assert!(lines[1].contains(" - |"), "{t}");
        // the constrained planner's route search is timed, inside the setup
        let c = run_case(
            &w,
            ObstacleMethod::Constraints,
            QpBackend::Riccati,
            SolverMode::Rti,
            30,
            Some(0.08),
        );
        let route = c.route_ms.expect("constraints plan a route");
        assert!(
            route > 0.0 && route <= c.setup_ms,
            "{route} of {}",
            c.setup_ms
        );
    }
}
