//! The planner on the true geometry (`mpc.obstacle_method = "constraints"`): the QPs of its
//! real RTI loop against Clarabel, its closed loop on the rapier plant cleared by the audit, the
//! world that no plan can pass, and `--set`.

mod common;

use common::{bin, fixture, tmp, world};
use quadpulley::ocp::Ocp;
use quadpulley::sim;
use quadpulley::solver::qp::{QpSolution, QpSolver, QpStatus, kkt_residual, riccati::RiccatiQp};
use quadpulley::solver::{self as qsolver, Mpc, qp::clarabel::ClarabelQp};
use std::path::Path;

#[test]
fn riccati_and_clarabel_agree_on_the_qps_of_the_constrained_rti_loop() {
    let w = world("paper-fig4c.toml", &["mpc.obstacle_method=constraints"]);
    let mut mpc = sim::controller(&w);
    let mut plant = sim::plant(&w);
    let n = w.spec.mpc.horizon;
    let mut riccati = RiccatiQp::new();
    riccati.settings.tol_comp = 1e-13;
    riccati.settings.tol_stat = 1e-10;
    let mut reference = ClarabelQp::with_tolerance(1e-11);
    let (mut sa, mut sb) = (QpSolution::new(n), QpSolution::new(n));
    let sub = (w.spec.mpc.dt / w.spec.simulation.step).round() as usize;
    // moderate tolerances, for the QPs whose tight tolerances are beyond double precision
    let mut loose = RiccatiQp::new();
    loose.settings.tol_stat = 1e-5;
    loose.settings.tol_eq = 1e-7;
    loose.settings.tol_comp = 1e-7;
    let (mut own, mut so) = (RiccatiQp::new(), QpSolution::new(n));
    let (mut sl, mut active, mut rows_on) = (QpSolution::new(n), 0usize, 0usize);
    let (mut worst, mut worst_loose, mut at_loose) = (0.0f64, 0.0f64, 0usize);
    // 1.6 s: the approach, the reeling in and the tunnel's entrance, where the rows bite
    for i in 0..40 {
        let t = i as f64 * w.spec.mpc.dt;
        let x = plant.measure();
        let (u, info) = mpc.step(t, &x);
        assert!(info.qp_status.is_usable(), "step {i}: {info:?}");
        let qp = mpc.last_qp();
        assert!(qp.ng > 0);
        rows_on += (0..qp.gd.len()).filter(|&j| qp.gd[j].is_finite()).count();
        assert_eq!(
            reference.solve(qp, &mut sb).status,
            QpStatus::Solved,
            "step {i}"
        );
        // every QP is compared: at the tight tolerances where Riccati reaches them (1e-6 of the
        // step), else at moderate ones (complementarity 1e-7 per row against rows of weight
        // rho = 1000: 1e-3 of the step)
        let (s, tol) = if riccati.solve(qp, &mut sa).status == QpStatus::Solved {
            (&sa, 1e-6)
        } else {
            assert_eq!(
                loose.solve(qp, &mut sl).status,
                QpStatus::Solved,
                "step {i}"
            );
            at_loose += 1;
            (&sl, 1e-3)
        };
        // the loop's own settings, on every QP, at the loop's tolerances (the RTI's, 1e-4 /
        // 1e-6 / 1e-6: measured at most 4.2e-3 of the input step, at 1e-5 / 1e-7 / 1e-7 5.6e-4)
        assert_eq!(own.solve(qp, &mut so).status, QpStatus::Solved, "step {i}");
        let ds = (0..n)
            .map(|k| (so.du[k] - sb.du[k]).amax())
            .fold(0.0, f64::max);
        let us = sb.du.iter().map(|v| v.amax()).fold(1.0, f64::max);
        assert!(ds / us < 1e-2, "step {i}: loop settings {:.2e}", ds / us);
        let r = kkt_residual(qp, s);
        assert!(r.bounds < 1e-7 && r.dual_sign < 1e-9, "step {i}: {r:?}");
        active += s.mu_g.iter().filter(|m| **m > 1e-3).count();
        // relative to the step's size, as the unconstrained cross-check (tests/backends.rs):
        // the inputs, the states and the rows' slacks
        let scale =
            s.du.iter()
                .map(|v| v.amax())
                .chain(s.dx.iter().map(|v| v.amax()))
                .fold(1.0, f64::max);
        let du = (0..n).map(|k| (s.du[k] - sb.du[k]).amax());
        let dx = (0..=n).map(|k| (s.dx[k] - sb.dx[k]).amax());
        let slack = (0..s.slack_g.len())
            .filter(|&j| qp.gd[j].is_finite())
            .map(|j| (s.slack_g[j] - sb.slack_g[j]).abs());
        let d = du.chain(dx).chain(slack).fold(0.0, f64::max) / scale;
        if tol < 1e-5 {
            worst = worst.max(d);
        } else {
            worst_loose = worst_loose.max(d);
        }
        assert!(
            d < tol,
            "step {i}: relative difference {d:.2e} (scale {scale}); kkt {:?} vs {:?}",
            r,
            kkt_residual(qp, &sb)
        );
        for _ in 0..sub {
            plant
                .advance(&u, &quadpulley::sim::ExternalForces::default())
                .unwrap();
        }
    }
    // the comparison covered rows that were on and active
    assert!(
        rows_on > 1000 && active > 20,
        "rows on {rows_on}, active {active}"
    );
    // most QPs reach the tight tolerances (8 of 40 did not with one step length for slacks and
    // multipliers; 17 with the split steps, whose loop settings are compared on every QP above)
    assert!(
        at_loose <= 18,
        "{at_loose} of 40 QPs only at the loop's tolerances"
    );
    eprintln!(
        "largest relative difference {worst:.2e} over {} QPs at tight tolerances, {worst_loose:.2e} over {at_loose} at the loop's",
        40 - at_loose
    );
}

/// Runs a world through the CLI; returns the exit code and report.json.
fn run(world_path: &Path, sets: &[&str], name: &str) -> (i32, serde_json::Value) {
    let dir = tmp(name);
    let mut c = bin();
    c.arg("run")
        .arg(world_path)
        .arg("--out")
        .arg(&dir)
        .arg("-q");
    for s in sets {
        c.arg("--set").arg(s);
    }
    let o = c.output().unwrap();
    let rep = serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    (o.status.code().unwrap(), rep)
}

fn worlds(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("worlds")
        .join(name)
}

#[test]
fn the_constrained_planner_clears_the_plates_where_the_paper_s_cuts_them() {
    // paper-fig4c: the paper's planner cuts a plate with its cable; on the true geometry every
    // body clears every plate by the margin less 5 mm, and the load stays out of the box
    let (code, paper) = run(&worlds("paper-fig4c.toml"), &[], "fig4c-potential");
    assert_eq!(code, 1);
    assert!(paper["clearance"]["min_m"].as_f64().unwrap() < 0.0);
    let (code, rep) = run(
        &worlds("paper-fig4c.toml"),
        &["mpc.obstacle_method=constraints"],
        "fig4c-constraints",
    );
    assert_eq!(code, 0, "{:?}", rep["reasons"]);
    let margin = rep["world"]["mpc"]["safety_margin"].as_f64().unwrap();
    for b in ["quadrotor", "cable", "load"] {
        let m = rep["clearance"]["bodies"][b]["min_m"].as_f64().unwrap();
        assert!(m >= margin - 0.005, "{b}: {m}");
    }
    let own = rep["clearance"]["load_to_quadrotor"]["min_m"]
        .as_f64()
        .unwrap();
    assert!(own >= margin - 0.005, "load to box {own}");
    assert_eq!(rep["solver"]["obstacle_method"], "constraints");
    assert!(rep["solver"]["constraint_violations"]["steps"].is_u64());
}

#[test]
fn a_world_that_no_plan_can_pass_fails_under_both_planners() {
    for method in ["potential", "constraints"] {
        let (code, rep) = run(
            &worlds("low-tunnel-must-fail.toml"),
            &[&format!("mpc.obstacle_method={method}")],
            &format!("must-fail-{method}"),
        );
        // it expects to fail (`expect = "fail"`): an expected failure, exit 0
        assert_eq!(code, 0, "{method}");
        assert_eq!(rep["verdict"], "xfail");
        let failed: Vec<&str> = rep["checks"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|c| c["passed"] == false)
            .map(|c| c["name"].as_str().unwrap())
            .collect();
        if method == "constraints" {
            // no route through the plates: it holds a hover at the start and misses the goal
            assert_eq!(failed, ["goal"], "{failed:?}");
            assert_eq!(rep["planner"]["route"]["method"], "none");
        } else {
            assert!(failed.contains(&"collisions"), "{method}: {failed:?}");
        }
    }
}

#[test]
fn set_overrides_are_checked_like_the_file() {
    let w = fixture("short-hover.toml");
    for (set, needle) in [
        ("mpc.obstacle_method=sideways", "--set mpc.obstacle_method"),
        ("mpc.no_such=1", "--set mpc.no_such"),
        ("mpc.safety_margin=-1", "mpc.safety_margin"),
        ("mpc.bounds.tilt_rad=2", "mpc.bounds.tilt_rad"),
        ("obstacles.plates[3].at=1", "index 3"),
        ("mpc.horizon", "PATH=VALUE"),
    ] {
        let o = bin()
            .args(["check", w.to_str().unwrap(), "--set", set])
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{set}: {e}");
        assert!(e.contains(needle), "{set}: {e}");
    }
    let o = bin()
        .args([
            "check",
            w.to_str().unwrap(),
            "--resolved",
            "--set",
            "mpc.obstacle_method=both",
            "--set",
            "mpc.safety_margin=0.03",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("obstacle_method = \"both\"") && text.contains("safety_margin = 0.03"));
}

#[test]
fn without_constraints_the_qp_has_no_rows_and_the_route_is_not_planned() {
    let w = world("paper-fig2.toml", &[]);
    let ocp = Ocp::from_world(&w);
    assert!(ocp.collision.is_none() && ocp.route.is_none());
    let u = ocp.u_des;
    let m = Mpc::new(
        ocp,
        qsolver::settings(&w),
        Box::new(RiccatiQp::new()),
        &w.spec.initial.state(),
        &u,
    );
    assert_eq!(m.last_qp().ng, 0);
}

#[test]
fn the_paper_s_planner_flies_the_default_world_as_in_the_last_release() {
    // the default (potential) is untouched by the constrained planner: the true clearances and
    // the one-step mismatch of the built-in world, as the last release's README reported them
    let dir = tmp("default-as-before");
    let o = bin()
        .args(["run", "--out"])
        .arg(&dir)
        .arg("-q")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(rep["solver"]["obstacle_method"], "potential");
    // the numbers live in a golden file, with the command that refreshes them and why they may
    // change
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/default-world.json");
    let mut g: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&golden).unwrap()).unwrap();
    let b = &rep["clearance"]["bodies"];
    let mm = rep["model_mismatch"]["one_step"]["load_position_m"]["rms"]
        .as_f64()
        .unwrap();
    if std::env::var_os("QUADPULLEY_BLESS").is_some() {
        for body in ["quadrotor", "cable", "load"] {
            let m = b[body]["min_m"].as_f64().unwrap();
            g["clearance_min_m"][body] = serde_json::json!((m * 1e4).round() / 1e4);
        }
        g["one_step_load_position_rms_m"] =
            serde_json::json!(format!("{mm:.3e}").parse::<f64>().unwrap());
        std::fs::write(&golden, serde_json::to_string_pretty(&g).unwrap() + "\n").unwrap();
        eprintln!("refreshed {}", golden.display());
    }
    let tol = g["clearance_tolerance_m"].as_f64().unwrap();
    for body in ["quadrotor", "cable", "load"] {
        let was = g["clearance_min_m"][body].as_f64().unwrap();
        let m = b[body]["min_m"].as_f64().unwrap();
        assert!(
            (m - was).abs() < tol,
            "{body}: {m} (golden {was}; {})",
            g["refresh"]
        );
    }
    let was = g["one_step_load_position_rms_m"].as_f64().unwrap();
    let tol = g["one_step_tolerance_m"].as_f64().unwrap();
    assert!(
        (mm - was).abs() < tol,
        "{mm} (golden {was}; {})",
        g["refresh"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A warm start that cycles near the solution is given up (`progress_iterations`): in the
/// paper-figures sweep's world with the ceiling at 1.9 m, the tunnel to x = 5 and a load 50 %
/// heavier than planned, one warm start ran all 60 iterations, its stationarity cycling between
/// 1e-3 and 3e-2, and the step took 72 QP iterations with the cold restart; now at most 25.
#[test]
fn a_warm_start_that_cycles_is_given_up_and_no_step_takes_more_than_25_qp_iterations() {
    let (code, rep) = run(
        &worlds("paper-fig2.toml"),
        &[
            "mpc.obstacle_method=constraints",
            "obstacles.plates[1].at=1.9",
            "obstacles.plates[0].x[1]=5.0",
            "obstacles.plates[1].x[1]=5.0",
            "plant_vehicle.mass_load=0.15",
        ],
        "cycling-warm-start",
    );
    assert_eq!(code, 0, "{}", rep["verdict"]);
    let most = rep["solver"]["qp_iterations"]["max"].as_f64().unwrap();
    assert!(most <= 25.0, "a step took {most} QP iterations");
}

/// At the plan's last `STAGE_TAIL_NODES` nodes every tilt and rate row is on while the plan has
/// rows at an earlier node, and not from that rule once it has none (past the tunnel).
#[test]
fn the_last_nodes_keep_every_tilt_and_rate_row_while_the_plan_has_rows() {
    use quadpulley::ocp::collision::STAGE_TAIL_NODES;
    let w = world("paper-fig2.toml", &["mpc.obstacle_method=constraints"]);
    let mut mpc = sim::controller(&w);
    let mut plant = sim::plant(&w);
    let n = w.spec.mpc.horizon;
    let sub = (w.spec.mpc.dt / w.spec.simulation.step).round() as usize;
    let (mut busy, mut calm_tail_off) = (0, 0);
    for i in 0..200 {
        let t = i as f64 * w.spec.mpc.dt;
        let x = plant.measure();
        let (u, info) = mpc.step(t, &x);
        assert!(info.qp_status.is_usable(), "step {i}: {info:?}");
        // the QP's rows as the step left them, shifted by one node for the next step (the
        // solved QP's node k + 1 is node k here; node 0 has none, the new last node none yet)
        let qp = mpc.last_qp();
        let ng = qp.ng;
        let on = |k: usize, r: usize| qp.gd[k * ng + r].is_finite();
        let first_tail = n - STAGE_TAIL_NODES;
        let earlier = (0..first_tail).any(|k| (0..ng).any(|r| on(k, r)));
        // the tilt row and the six rate rows are each node's last 7
        let tail_all = (first_tail..n).all(|k| (ng - 7..ng).all(|r| on(k, r)));
        if i > 0 && earlier {
            let off: Vec<(usize, usize)> = (first_tail..n)
                .flat_map(|k| (ng - 7..ng).map(move |r| (k, r)))
                .filter(|&(k, r)| !on(k, r))
                .collect();
            assert!(
                tail_all,
                "step {i}: tilt or rate rows off at the plan's last nodes: {off:?} (ng {ng})"
            );
            busy += 1;
        } else if i > 0 && !tail_all {
            calm_tail_off += 1;
        }
        for _ in 0..sub {
            plant
                .advance(&u, &quadpulley::sim::ExternalForces::default())
                .unwrap();
        }
    }
    assert!(busy > 20, "{busy} steps with rows");
    assert!(
        calm_tail_off > 20,
        "{calm_tail_off} steps past the tunnel with the rule off"
    );
}
