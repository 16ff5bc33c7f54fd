//! The constrained planner in real time: QP iterations per control step, and the deadline
//! accounting of the closed loop (step time against the control period).

mod common;

use common::world;
use quadpulley::sim;
use quadpulley::solver::qp::QpStatus;

/// Steps 1-2 of paper-fig2 under constraints switch on hundreds of rows far violated: a warm
/// start that ran all 60 iterations before a cold retry took 78 and 76 in all. (A warm start
/// that creeps may still be given up for a cold one, after two short steps.)
#[test]
fn first_constrained_steps_of_paper_fig2_take_at_most_25_qp_iterations() {
    let w = world(
        "paper-fig2.toml",
        &["mpc.obstacle_method=constraints", "simulation.t_final=0.4"],
    );
    let r = sim::simulate(&w);
    assert_eq!(r.samples.len(), 10);
    for (i, s) in r.samples.iter().enumerate() {
        assert_eq!(s.info.qp_status, QpStatus::Solved, "step {i}: {:?}", s.info);
        assert!(
            s.info.qp_iterations <= 25,
            "step {i}: {} QP iterations ({} cold restarts)",
            s.info.qp_iterations,
            s.info.qp_cold_restarts
        );
    }
}

#[test]
fn deadline_misses_are_counted_and_gated() {
    // a period no planner step can meet (1 us) makes every step a miss, whatever the machine
    let w = world("paper-fig2.toml", &["simulation.t_final=0.4"]);
    let mut r = sim::simulate(&w);
    assert_eq!(r.period_ms, 40.0);
    r.period_ms = 1e-3;
    assert_eq!(r.steps_over(1.0), r.samples.len());
    assert_eq!(r.steps_over(0.5), r.samples.len());
    let mut gated = w.clone();
    gated.spec.gate.max_deadline_misses = Some(3);
    let c = quadpulley::report::gate::evaluate(&gated, &r);
    let d = c.iter().find(|c| c.name == "deadline_misses").unwrap();
    assert!(!d.passed, "{}", d.message);
    assert_eq!(d.value, Some(10.0));
    // unset (the default): not checked
    let c = quadpulley::report::gate::evaluate(&w, &r);
    assert!(c.iter().all(|c| c.name != "deadline_misses"));
    // the CSV marks each missed step, the report counts them
    let csv = quadpulley::report::trajectory_csv(&r).unwrap();
    let text = String::from_utf8(csv).unwrap();
    let head: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = head.iter().position(|h| *h == "deadline_missed").unwrap();
    assert!(
        text.lines()
            .skip(1)
            .all(|l| l.split(',').nth(col) == Some("1"))
    );
    let rep = quadpulley::report::build(&gated, &r);
    assert_eq!(rep.json["timing"]["deadline"]["steps_over_period"], 10);
    assert_eq!(rep.json["timing"]["deadline"]["steps_over_half_period"], 10);
    assert!(!rep.passed);
}

/// The first 1.6-2 s of stairs and two-tunnels carry rows the linearization cannot all hold
/// (the l1 penalty active): one step length for slacks and multipliers took up to 36 and 34
/// QP iterations in a step there; split primal and dual steps and giving up a creeping warm
/// start after two short steps took at most 26 and 27, the cold start on the rows' central
/// path takes at most 18 and 15 (in the whole run).
#[test]
fn stairs_and_two_tunnels_under_constraints_take_at_most_25_qp_iterations_per_step() {
    for name in ["stairs.toml", "two-tunnels.toml"] {
        let w = world(
            name,
            &["mpc.obstacle_method=constraints", "simulation.t_final=2.4"],
        );
        let r = sim::simulate(&w);
        assert_eq!(r.samples.len(), 60, "{name}");
        let worst = r
            .samples
            .iter()
            .map(|s| s.info.qp_iterations)
            .max()
            .unwrap();
        assert!(worst <= 25, "{name}: {worst} QP iterations in a step");
        assert!(
            r.samples.iter().all(|s| s.info.qp_status.is_usable()),
            "{name}"
        );
    }
}

/// low-tunnel-30cm under constraints: from 0.88 s on its warm starts stalled and went cold, 25
/// to 30 QP iterations a step from the old cold start (unit slacks, multipliers at rho / 2);
/// the cold start on the rows' central path at a barrier from rho and the violation, and the
/// rows that switch on warm-started on theirs, take at most 22 (in the whole run).
#[test]
fn low_tunnel_30cm_under_constraints_takes_at_most_25_qp_iterations_per_step() {
    let w = world(
        "low-tunnel-30cm.toml",
        &["mpc.obstacle_method=constraints", "simulation.t_final=1.8"],
    );
    let r = sim::simulate(&w);
    assert_eq!(r.samples.len(), 45);
    for (i, s) in r.samples.iter().enumerate() {
        assert!(s.info.qp_status.is_usable(), "step {i}: {:?}", s.info);
        assert!(
            s.info.qp_iterations <= 25,
            "step {i}: {} QP iterations ({} cold restarts)",
            s.info.qp_iterations,
            s.info.qp_cold_restarts
        );
    }
}

/// The RTI's QP of the paper's problem, warm-started after the shift: one interior-point
/// iteration in most steps (the full step where an inactive bound's multiplier lies just
/// beyond it, and the bounds' warm barrier at `warm_bound_mu`; two in 184 of 200 steps
/// before), and the transient from the hover guess without a long step (the barrier of the
/// measurement's jump, `warm_jump`; 17 QP iterations at the second step before, 8 now).
#[test]
fn the_paper_problems_rti_solves_its_qp_in_one_iteration_in_most_steps() {
    let w = world("paper-fig2.toml", &[]);
    let r = sim::simulate(&w);
    assert_eq!(r.samples.len(), 200);
    let its: Vec<u32> = r.samples.iter().map(|s| s.info.qp_iterations).collect();
    assert!(
        r.samples
            .iter()
            .all(|s| s.info.qp_status == QpStatus::Solved)
    );
    let one = its.iter().filter(|&&i| i == 1).count();
    assert!(
        one >= 150,
        "{one} of 200 steps in one QP iteration: {its:?}"
    );
    let most = its.iter().max().unwrap();
    assert!(*most <= 12, "a step took {most} QP iterations: {its:?}");
}
