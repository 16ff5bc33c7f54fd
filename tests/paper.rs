//! The paper's Fig. 2 scenario end to end on the analytic plant, in both solver modes.

use quadpulley::model::idx;
use quadpulley::solver::StepStatus;
use quadpulley::world::{PlantKind, QpBackend, SolverMode, World};
use quadpulley::{report, sim};

fn as_published_on_the_model() -> World {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/worlds/paper-fig2-as-published.toml"
    );
    let mut w = World::from_path(std::path::Path::new(path)).unwrap();
    // the paper's own setting: the analytic model as the plant, Clarabel as the QP solver
    w.spec.simulation.plant = PlantKind::Model;
    w.spec.mpc.qp = QpBackend::Clarabel;
    w
}

#[test]
fn paper_fig2_as_published_clears_the_tunnel_but_fails_on_its_slack_cable() {
    let w = as_published_on_the_model();
    let mut mpc = sim::controller(&w);
    let mut plant = sim::plant(&w);
    let r = sim::run(&w, plant.as_mut(), &mut mpc);
    assert_eq!(r.outcome, sim::RunOutcome::Completed);
    assert_eq!(r.samples.len(), 200);
    // no cable point through a plate, at any plant step
    let c = r
        .point_clearance
        .clone()
        .expect("the cable passes through the tunnel footprint");
    assert!(c.min_m > 0.0, "a cable point crossed a plate: {c:?}");
    // load within 0.1 m of [6, 0, 1] at 8 s
    let err = report::final_load_error(&w, &r);
    assert!(err < 0.1, "final load error {err}");
    // the cable is shorter than the 0.6 m gap whenever a cable point is inside the tunnel
    let inside = r
        .cable
        .max_length_in_obstacle_m
        .expect("inside the tunnel at some time");
    assert!(inside < 0.6, "cable {inside} m inside a 0.6 m gap");
    // and it did reel in and out: long before and after
    assert!(r.samples[0].x[idx::L] > 0.99);
    assert!(r.final_state[idx::L] > inside + 0.2);
    // every RTI step solved its QP
    assert!(r.samples.iter().all(|s| s.info.status == StepStatus::Ok));
    // as published, the plan drives the cable slack right after the start, even on the model
    let rep = report::build(&w, &r);
    let failed: Vec<&str> = rep
        .checks
        .iter()
        .filter(|c| !c.passed)
        .map(|c| c.name)
        .collect();
    assert_eq!(failed, vec!["slack_cable"], "{:?}", rep.checks);
    let first = &r.cable.slack_events[0];
    assert!(first.start_s < 0.2, "{first:?}");
}

#[test]
fn default_world_passes_on_the_model_plant() {
    let mut w = World::default_world();
    w.spec.simulation.plant = PlantKind::Model;
    let mut mpc = sim::controller(&w);
    let mut plant = sim::plant(&w);
    let r = sim::run(&w, plant.as_mut(), &mut mpc);
    let rep = report::build(&w, &r);
    assert!(rep.passed, "{:?}", rep.checks);
    assert!(r.cable.min_tension_n > 0.0);
    // the winch bound holds on every applied input
    assert!(
        r.samples
            .iter()
            .all(|s| (-0.3 - 1e-9..=1e-9).contains(&s.u[4]))
    );
}

#[test]
fn converged_mode_reaches_a_stationary_plan() {
    let mut w = World::default_world();
    w.spec.mpc.mode = SolverMode::Converged;
    w.spec.mpc.converged.max_iterations = 200;
    let mut mpc = sim::controller(&w);
    let x0 = w.spec.initial.state();
    let (_, info) = mpc.step(0.0, &x0);
    assert_eq!(info.status, StepStatus::Ok, "{info:?}");
    assert!(info.sqp_iterations > 1);
    assert!(info.max_gap < w.spec.mpc.converged.tolerance, "{info:?}");
    // the converged plan is at least as good as one RTI step from the same guess
    let mut w_rti = w.clone();
    w_rti.spec.mpc.mode = SolverMode::Rti;
    let ocp = quadpulley::ocp::Ocp::from_world(&w_rti);
    let u0 = ocp.u_des;
    let mut settings = quadpulley::solver::settings(&w_rti);
    settings.evaluate_cost = true;
    let mut rti = quadpulley::solver::Mpc::new(
        ocp,
        settings,
        quadpulley::solver::backend(w_rti.spec.mpc.qp),
        &x0,
        &u0,
    );
    let (_, info_rti) = rti.step(0.0, &x0);
    assert!(info_rti.cost.is_finite());
    assert!(
        info.cost <= info_rti.cost + 1e-9,
        "converged {} vs rti {}",
        info.cost,
        info_rti.cost
    );
}

#[test]
fn converge_first_step_then_real_time_iterations() {
    let mut w = World::default_world();
    w.spec.mpc.converge_first_step = true;
    w.spec.mpc.converged.max_iterations = 200;
    let mut mpc = sim::controller(&w);
    let x0 = w.spec.initial.state();
    let (_, first) = mpc.step(0.0, &x0);
    assert!(
        first.sqp_iterations > 1 && first.status == StepStatus::Ok,
        "{first:?}"
    );
    let (_, second) = mpc.step(w.spec.mpc.dt, &x0);
    assert_eq!(second.sqp_iterations, 1, "{second:?}");
}
