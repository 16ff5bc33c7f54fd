//! Disturbance estimation (offset-free MPC, `mpc.disturbance_estimation`): the model's external
//! forces mean what the plants' do, the estimator finds a steady wind and a load-mass error in
//! the closed loop on both plants, the goal is held under a side wind with it and missed without
//! it, and the paper's planner keeps it off.

mod common;

use common::{bin, tmp, world};
use quadpulley::model::{Params, hanging_state, idx};
use quadpulley::sim::{self, AnalyticPlant, ExternalForces, Plant, RunResult, rapier::RapierPlant};
use quadpulley::world::World;

const WIND: [&str; 2] = [
    "mpc.obstacle_method=constraints",
    "disturbances.wind_force_n=[0, 1.5, 0]",
];

/// The closed loop of `w` on the analytic plant (with the world's disturbances applied to it)
/// or on rapier.
fn fly(w: &World, analytic: bool) -> RunResult {
    let mut mpc = sim::controller(w);
    if analytic {
        let s = &w.spec.simulation;
        let mut p = AnalyticPlant::new(w.plant_params(), w.spec.initial.state(), s.step);
        sim::run(w, &mut p, &mut mpc)
    } else {
        let mut p = sim::plant(w);
        sim::run(w, p.as_mut(), &mut mpc)
    }
}

fn goal_error(w: &World, r: &RunResult) -> f64 {
    let g = w.spec.goal.load_position;
    (0..3)
        .map(|i| (r.final_state[i] - g[i]).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn the_model_s_forces_mean_what_the_rapier_plant_s_do() {
    // one control step from hover with a force on each body: the analytic plant (the model with
    // the forces as parameters) and rapier (forces on its bodies) move alike, and the forces move
    // them by much more than the two differ
    let prm = Params::paper();
    // off the winch's stop at L = 1 m: the load's force unreels the cable
    let x0 = hanging_state([0.0, 0.0, 1.0], 0.8);
    let ext = ExternalForces {
        quad: [0.8, -1.5, 0.5],
        load: [0.3, 0.2, -0.4],
    };
    let u = prm.hover_input();
    let mut r = RapierPlant::new(prm.clone(), &x0, [0.0; 3], 1e-3, [0.0, 1.0]);
    let mut a = AnalyticPlant::new(prm.clone(), x0, 1e-3);
    let mut still = AnalyticPlant::new(prm.clone(), x0, 1e-3);
    for _ in 0..40 {
        r.advance(&u, &ext).unwrap();
        a.advance(&u, &ext).unwrap();
        still.advance(&u, &ExternalForces::default()).unwrap();
    }
    let (xr, xa, xs) = (r.measure(), a.measure(), still.measure());
    for i in [
        idx::V_L,
        idx::V_L + 1,
        idx::V_L + 2,
        idx::OMEGA,
        idx::OMEGA + 1,
        idx::L_DOT,
    ] {
        let moved = (xa[i] - xs[i]).abs();
        assert!(moved > 1e-3, "state {i}: the forces moved it by {moved}");
        assert!(
            (xr[i] - xa[i]).abs() < 0.02 * moved + 1e-4,
            "state {i}: rapier {} vs model {} (moved {moved})",
            xr[i],
            xa[i]
        );
    }
}

#[test]
fn the_estimator_finds_a_steady_side_wind_within_one_second_on_both_plants() {
    // stated: from t = 1 s on, every component within 0.1 N of the true [0, 1.5, 0] N on the
    // quadrotor and [0, 0, 0] N on the load, while flying Fig. 2's tunnel
    let w = world("paper-fig2.toml", &WIND);
    assert!(w.spec.mpc.disturbance_estimation());
    for analytic in [true, false] {
        let r = fly(&w, analytic);
        let want = [0.0, 1.5, 0.0, 0.0, 0.0, 0.0];
        let mut seen = 0;
        for s in r.samples.iter().filter(|s| s.t >= 1.0) {
            let e = s.force_estimate.expect("estimation is on").to_array();
            seen += 1;
            for k in 0..6 {
                assert!(
                    (e[k] - want[k]).abs() < 0.1,
                    "analytic {analytic}, t = {}: {e:?}",
                    s.t
                );
            }
        }
        assert!(seen > 150, "{seen}");
        let end = r.force_estimate.unwrap();
        assert!((end.quad_n[1] - 1.5).abs() < 0.05, "{end:?}");
    }
}

#[test]
fn a_load_mass_error_is_seen_as_a_vertical_load_force_of_m_err_g() {
    // the plant's load is 50 g heavier than the planner's: at the goal, at rest, the estimate is
    // the extra weight, -m_err g e3 on the load, and nothing on the quadrotor
    let m_err = 0.05;
    let w = world(
        "paper-fig2.toml",
        &[
            "mpc.obstacle_method=constraints",
            "plant_vehicle.mass_load=0.15",
        ],
    );
    let want = -m_err * w.spec.vehicle.gravity;
    for analytic in [true, false] {
        let r = fly(&w, analytic);
        let e = r.force_estimate.unwrap();
        assert!(
            (e.load_n[2] - want).abs() < 0.03,
            "analytic {analytic}: {e:?}, want load z {want}"
        );
        for k in 0..2 {
            assert!(e.load_n[k].abs() < 0.03, "analytic {analytic}: {e:?}");
        }
        for k in 0..3 {
            assert!(e.quad_n[k].abs() < 0.05, "analytic {analytic}: {e:?}");
        }
        assert!(goal_error(&w, &r) < w.spec.gate.goal_tolerance_m);
    }
}

#[test]
fn with_estimation_the_goal_is_held_under_a_side_wind_and_without_it_it_is_not() {
    // the honest A/B on rapier: the same world, the same wind, estimation on and off
    let on = world("paper-fig2.toml", &WIND);
    let mut sets = WIND.to_vec();
    sets.push("mpc.disturbance_estimation=false");
    let off = world("paper-fig2.toml", &sets);
    let tol = on.spec.gate.goal_tolerance_m;
    let (e_on, e_off) = (
        goal_error(&on, &fly(&on, false)),
        goal_error(&off, &fly(&off, false)),
    );
    assert!(e_on < tol, "with estimation: {e_on} m (tolerance {tol} m)");
    assert!(e_off > tol, "without: {e_off} m (tolerance {tol} m)");
}

#[test]
fn estimation_is_off_for_the_paper_s_planner_unless_asked_and_on_for_the_constrained_one() {
    let paper = world("paper-fig2.toml", &[]);
    assert!(!paper.spec.mpc.disturbance_estimation());
    assert!(
        world("paper-fig2.toml", &["mpc.obstacle_method=constraints"])
            .spec
            .mpc
            .disturbance_estimation()
    );
    assert!(
        !world(
            "paper-fig2.toml",
            &[
                "mpc.obstacle_method=constraints",
                "mpc.disturbance_estimation=false"
            ]
        )
        .spec
        .mpc
        .disturbance_estimation()
    );
    assert!(
        world("paper-fig2.toml", &["mpc.disturbance_estimation=true"])
            .spec
            .mpc
            .disturbance_estimation()
    );
    // the paper's run plans with no forces and reports none
    let mut short = paper.clone();
    short.spec.simulation.t_final = 0.4;
    let r = fly(&short, false);
    assert!(r.force_estimate.is_none());
    assert!(r.samples.iter().all(|s| s.force_estimate.is_none()));
}

#[test]
fn the_run_reports_the_estimate_and_a_wrong_value_is_refused_in_words() {
    let dir = tmp("estimate-report");
    let o = bin()
        .args(["run", "worlds/paper-fig2.toml", "--out"])
        .arg(&dir)
        .args(["--set", "mpc.obstacle_method=constraints"])
        .args(["--set", "disturbances.wind_force_n=[0, 1.5, 0]"])
        .args(["--set", "simulation.t_final=1.2"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("disturbance estimate at the end: quadrotor ["),
        "{out}"
    );
    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(rep["planner"]["disturbance_estimation"], true);
    let y = rep["planner"]["disturbance_estimate"]["quad_n"][1]
        .as_f64()
        .unwrap();
    assert!((y - 1.5).abs() < 0.1, "{y}");
    let csv = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = head.iter().position(|h| *h == "force_quad_y_n").unwrap();
    let last: f64 = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .nth(col)
        .unwrap()
        .parse()
        .unwrap();
    assert!((last - 1.5).abs() < 0.1, "{last}");
    let _ = std::fs::remove_dir_all(&dir);

    let o = bin()
        .args(["run", "worlds/paper-fig2.toml", "--out"])
        .arg(tmp("estimate-refused"))
        .args(["--set", "mpc.disturbance_estimation=\"yes\""])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert_ne!(o.status.code(), Some(0));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("disturbance_estimation") && err.contains("true or false"),
        "{err}"
    );
    assert!(!err.contains("bool"), "{err}");
}
