//! The paper's Fig. 2 scenario end to end on the analytic plant, in both solver modes.

use quadpulley::model::idx;
use quadpulley::solver::StepStatus;
use quadpulley::world::{SolverMode, World};
use quadpulley::{report, sim};

#[test]
fn paper_fig2_rti_passes_the_tunnel() {
    let w = World::default_world();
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
    let rep = report::build(&w, &r);
    assert!(rep.passed);
    assert_eq!(rep.json["verdict"], "pass");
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
    let mut rti = sim::controller(&w_rti);
    let (_, info_rti) = rti.step(0.0, &x0);
    assert!(
        info.cost <= info_rti.cost + 1e-9,
        "converged {} vs rti {}",
        info.cost,
        info_rti.cost
    );
}
