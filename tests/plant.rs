//! The plant's own physics against closed forms: motors, rotors, drag, the slack rope; and the
//! realistic world's report.

mod common;

use common::{bin, tmp};
use quadpulley::model::{self, Params, idx};
use quadpulley::sim::air::Drag;
use quadpulley::sim::rapier::RapierPlant;
use quadpulley::sim::{ExternalForces, Plant};
use quadpulley::world::{CableModel, PlantVehicleSpec};
use std::path::Path;

const H: f64 = 1e-3;

/// A plant hanging at rest at 1 m of cable, the cable's length held in `bounds`.
fn plant(pv: &PlantVehicleSpec, bounds: [f64; 2]) -> (Params, RapierPlant) {
    let prm = Params::paper();
    let x0 = model::hanging_state([0.0, 0.0, 1.0], 1.0);
    (
        prm.clone(),
        RapierPlant::with_vehicle(prm, &x0, pv, H, bounds),
    )
}

/// The quadrotor's vertical velocity: the load's, the cable held at one length and vertical.
fn vz(p: &RapierPlant) -> f64 {
    p.measure()[idx::V_L + 2]
}

#[test]
fn the_motors_follow_their_first_order_step_response() {
    let tau_m = 0.05;
    let pv = PlantVehicleSpec {
        motor_time_constant_s: tau_m,
        rotor_arm_length_m: Some(0.25),
        rotor_yaw_moment_per_thrust_m: Some(0.016),
        ..Default::default()
    };
    // the cable locked at 1 m: quadrotor and load rise as one body of mass M
    let (prm, mut p) = plant(&pv, [1.0, 1.0]);
    let m = prm.m_q + prm.m_l;
    let mut u = prm.hover_input();
    let df = 4.0;
    u[0] += df;
    let mut worst: f64 = 0.0;
    for k in 1..=300 {
        p.advance(&u, &ExternalForces::default()).unwrap();
        let t = k as f64 * H;
        // thrust f_h + df (1 - exp(-t / tau)), so v(t) = df / M (t - tau (1 - exp(-t / tau)))
        let v = df / m * (t - tau_m * (1.0 - (-t / tau_m).exp()));
        worst = worst.max((vz(&p) - v).abs());
    }
    // instantaneous motors would be df / M * tau = 0.095 m/s ahead; measured 2.3e-5 m/s (not
    // isolated: the winch held at its joint limit is the likely part)
    assert!(
        worst < 1e-4,
        "vertical velocity off the closed form by {worst} m/s"
    );
}

#[test]
fn a_rotor_at_its_limit_caps_the_thrust_and_is_reported() {
    let pv = PlantVehicleSpec {
        rotor_arm_length_m: Some(0.25),
        rotor_yaw_moment_per_thrust_m: Some(0.016),
        rotor_thrust_min_n: Some(0.0),
        rotor_thrust_max_n: Some(6.0),
        ..Default::default()
    };
    let (prm, mut p) = plant(&pv, [1.0, 1.0]);
    let m = prm.m_q + prm.m_l;
    // the cable locked, so no winch torque: a pure thrust of 7.5 N per rotor
    let u = [30.0, 0.0, 0.0, 0.0, 0.0];
    for _ in 0..100 {
        p.advance(&u, &ExternalForces::default()).unwrap();
    }
    // four rotors at 6 N: 24 N, not 30
    let v = (24.0 / m - prm.g) * 0.1;
    assert!((vz(&p) - v).abs() < 1e-4 * v.abs(), "{} vs {v}", vz(&p));
    let s = &p.report()["saturation"];
    assert_eq!(s["steps"], 100);
    // 1.5 N cut from each rotor
    assert!((s["max_n"].as_f64().unwrap() - 6.0).abs() < 1e-12, "{s}");
    assert!(p.take_saturation() > 5.9);
}

#[test]
fn drag_brings_the_fall_to_the_terminal_velocity() {
    let (q, l) = (
        Drag {
            linear: 0.5,
            quadratic: 0.2,
        },
        Drag {
            linear: 0.1,
            quadratic: 0.05,
        },
    );
    let pv = PlantVehicleSpec {
        drag_quadrotor_linear_ns_per_m: q.linear,
        drag_quadrotor_quadratic_ns2_per_m2: q.quadratic,
        drag_load_linear_ns_per_m: l.linear,
        drag_load_quadratic_ns2_per_m2: l.quadratic,
        ..Default::default()
    };
    let (prm, mut p) = plant(&pv, [1.0, 1.0]);
    // no thrust, no moments: the two bodies fall along one vertical line
    let u = [0.0; 5];
    for _ in 0..10_000 {
        p.advance(&u, &ExternalForces::default()).unwrap();
    }
    let both = Drag {
        linear: q.linear + l.linear,
        quadratic: q.quadratic + l.quadratic,
    };
    let vt = both.terminal_speed((prm.m_q + prm.m_l) * prm.g);
    assert!((vt - 7.956).abs() < 1e-3, "{vt}");
    assert!((vz(&p) + vt).abs() < 1e-6, "{} vs -{vt}", vz(&p));
}

#[test]
fn a_slack_rope_lets_the_load_fly_ballistically_and_retensions_within_the_energy_bound() {
    let pv = PlantVehicleSpec {
        cable: CableModel::Rope,
        ..Default::default()
    };
    // the reel at its stop (1 m, no winch torque): a rope of fixed length
    let (prm, mut p) = plant(&pv, [0.0, 1.0]);
    let (g, m_l, m_q) = (prm.g, prm.m_l, prm.m_q);
    // the quadrotor holds its own weight; the load is thrown up by 3 m_L g over 0.1 s
    let u = [m_q * g, 0.0, 0.0, 0.0, 0.0];
    let throw = ExternalForces {
        quad: [0.0; 3],
        load: [0.0, 0.0, 3.0 * m_l * g],
    };
    let (t_push, a_push) = (0.1, 2.0 * g);
    let (v1, z1) = (a_push * t_push, 0.5 * a_push * t_push * t_push);
    // back at the rope's length (z = 0 relative) at t1 + s, s the root of z1 + v1 s - g s^2 / 2
    let s = (v1 + (v1 * v1 + 2.0 * g * z1).sqrt()) / g;
    let (t_back, v_back) = (t_push + s, v1 - g * s);
    let z0 = p.measure()[2];
    let mut worst_v: f64 = 0.0;
    let mut worst_z: f64 = 0.0;
    let mut peak: f64 = 0.0;
    let mut spike = 0.0;
    let steps = ((t_back + 0.05) / H).round() as usize;
    for k in 1..=steps {
        let ext = if k as f64 * H <= t_push + 1e-9 {
            throw
        } else {
            ExternalForces::default()
        };
        p.advance(&u, &ext).unwrap();
        let t = k as f64 * H;
        let x = p.measure();
        if t < t_back - 2e-3 {
            // slack: the load's closed-form flight (velocity exact under symplectic Euler,
            // position within a step of motion)
            let (v, z) = if t <= t_push {
                (a_push * t, 0.5 * a_push * t * t)
            } else {
                let r = t - t_push;
                (v1 - g * r, z1 + v1 * r - 0.5 * g * r * r)
            };
            worst_v = worst_v.max((x[idx::V_L + 2] - v).abs());
            worst_z = worst_z.max((x[2] - z0 - z).abs());
            assert_eq!(p.tension(), 0.0, "t = {t}: slack rope");
        }
        peak = peak.max(p.tension());
        if p.tension() > 5.0 * m_l * g {
            spike += p.tension() * H;
        }
    }
    assert!(worst_v < 1e-9, "ballistic velocity off by {worst_v} m/s");
    assert!(worst_z < 2.5e-3, "ballistic height off by {worst_z} m");
    // the re-tension stops the relative motion m_red |v_back| within a few steps: an inelastic
    // rope takes that impulse, an elastic one twice it; more would make energy
    let m_red = m_q * m_l / (m_q + m_l);
    let impulse = m_red * v_back.abs();
    eprintln!("re-tension: peak {peak:.1} N, impulse {spike:.4} N s of the inelastic {impulse:.4}");
    assert!(
        spike > 0.9 * impulse && spike < 2.0 * impulse,
        "re-tension impulse {spike} N s against the inelastic {impulse} N s"
    );
    assert!(
        peak > 5.0 * m_l * g && peak * H < 2.0 * impulse,
        "peak {peak} N"
    );
    let rep = p.report();
    let iv = &rep["slack_intervals"][0];
    let apex = z1 + v1 * v1 / (2.0 * g);
    assert!(
        (iv["max_gap_m"].as_f64().unwrap() - apex).abs() < 3e-3,
        "{iv} vs apex {apex}"
    );
    assert!(
        (iv["duration_s"].as_f64().unwrap() - t_back).abs() < 3e-3,
        "{iv} vs {t_back}"
    );
    assert_eq!(iv["retension_peak_n"].as_f64().unwrap(), peak);
}

fn worlds(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("worlds")
        .join(name)
}

#[test]
fn the_realistic_world_reports_its_rotors_and_its_rope() {
    let dir = tmp("realistic");
    let o = bin()
        .arg("run")
        .arg(worlds("realistic-fig2.toml"))
        .args(["--out"])
        .arg(&dir)
        .args(["-q", "--set", "simulation.t_final=2.0"])
        .output()
        .unwrap();
    assert!(
        o.status.code() == Some(0) || o.status.code() == Some(1),
        "{o:?}"
    );
    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    let v = &rep["plant"]["vehicle"];
    assert_eq!(v["cable"], "rope", "{v}");
    assert!(v["saturation"]["steps"].is_u64(), "{v}");
    assert!(v["slack_intervals"].is_array(), "{v}");
    let csv = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    assert!(csv.lines().next().unwrap().contains("rotor_saturation_n"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn plant_options_are_checked_with_the_field_named() {
    for (set, says) in [
        (
            "plant_vehicle.rotor_thrust_max_n=5.0",
            "needs plant_vehicle.rotor_arm_length_m",
        ),
        (
            "plant_vehicle.motor_time_constant_s=-0.1",
            "must be a number in [0, 10] s",
        ),
        ("plant_vehicle.cable=\"chain\"", "rope"),
        (
            "mpc.motor_time_constant_s=-0.01",
            "mpc.motor_time_constant_s",
        ),
        (
            "plant_vehicle.drag_load_linear_ns_per_m=\"x\"",
            "must be a number",
        ),
    ] {
        let o = bin()
            .arg("check")
            .arg(worlds("paper-fig2.toml"))
            .args(["--set", set])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{set}: {err}");
        assert!(err.contains(says), "{set}: {err}");
        assert!(
            !err.contains("f64") && !err.contains("Option"),
            "{set}: {err}"
        );
    }
}

/// Runs shipped world `name` under ours (`mpc.obstacle_method = "constraints"`) with `sets`;
/// its exit code and report.
fn run_constrained(name: &str, tag: &str, sets: &[&str]) -> (Option<i32>, serde_json::Value) {
    let dir = tmp(&format!("{tag}-{}", sets.len()));
    let o = bin()
        .arg("run")
        .arg(worlds(name))
        .args(["--out"])
        .arg(&dir)
        .args(["-q", "--set", "mpc.obstacle_method=constraints"])
        .args(sets)
        .output()
        .unwrap();
    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    (o.status.code(), rep)
}

/// `mpc.motor_time_constant_s`: the planner that sends the command whose delivered mean is its
/// input passes the realistic world (X500 motors, 25 ms; the world compensates 18 ms) that it
/// fails without it.
#[test]
fn the_planner_that_compensates_the_motors_lag_passes_the_realistic_world() {
    let run = |sets: &[&str]| run_constrained("realistic-fig2.toml", "lag", sets);
    let (code, rep) = run(&[]);
    let clearance = rep["clearance"]["min_m"].as_f64().unwrap();
    assert_eq!(code, Some(0), "compensated: {}", rep["verdict"]);
    // the margin (20 mm) less 2 mm holds on the flown trajectory
    assert!(clearance >= 0.018, "compensated: {clearance} m");
    assert_eq!(rep["world"]["mpc"]["motor_time_constant_s"], 0.018);
    assert_eq!(
        rep["world"]["plant_vehicle"]["motor_time_constant_s"],
        0.025
    );
    let (code, rep) = run(&["--set", "mpc.motor_time_constant_s=0.0"]);
    assert_eq!(code, Some(1), "uncompensated passes: {}", rep["verdict"]);
}

/// `mpc.attachment_offset`: a planner whose model hangs the cable where the plant does (5 cm
/// below the centre of mass) predicts the rapier plant's next step far better, reaches the goal
/// and keeps the margin on the box where it is, where the paper's model, with the cable at the
/// centre of mass, misses the goal.
#[test]
fn the_planner_that_knows_the_attachment_offset_predicts_the_plant_and_reaches_the_goal() {
    let run = |sets: &[&str]| {
        let offset = ["--set", "plant_vehicle.attachment_offset=[0.0, 0.0, -0.05]"];
        let all: Vec<&str> = offset.iter().chain(sets).copied().collect();
        let (code, rep) = run_constrained("paper-fig2.toml", "offset", &all);
        assert!(matches!(code, Some(0 | 1)), "{}", rep["verdict"]);
        let mismatch = rep["model_mismatch"]["one_step"]["load_position_m"]["rms"]
            .as_f64()
            .unwrap();
        let goal = rep["goal"]["final_load_error_m"].as_f64().unwrap();
        (mismatch, goal, code, rep["clearance"]["min_m"].as_f64())
    };
    let (m_known, goal_known, code, clearance) =
        run(&["--set", "mpc.attachment_offset=[0.0, 0.0, -0.05]"]);
    // the box where it is, 5 cm above the cable's top end: the margin holds on it
    assert_eq!(code, Some(0), "offset known: {clearance:?}");
    assert!(clearance.unwrap() >= 0.018, "{clearance:?}");
    let (m_unknown, goal_unknown, ..) = run(&[]);
    assert!(
        m_known * 5.0 < m_unknown,
        "one-step load mismatch {m_known} m (offset known) vs {m_unknown} m"
    );
    assert!(
        goal_known < 0.01,
        "goal error {goal_known} m with the offset known"
    );
    assert!(goal_unknown > 0.1, "goal error {goal_unknown} m without");
}
