//! The rapier co-simulation against the analytic model and against physics it must obey.

use quadpulley::model::{self, Params, energy, idx, input_power};
use quadpulley::report;
use quadpulley::sim::{self, ExternalForces, Plant, rapier::RapierPlant};
use quadpulley::world::World;

fn run(w: &World) -> sim::RunResult {
    let mut mpc = sim::controller(w);
    let mut plant = sim::plant(w);
    sim::run(w, plant.as_mut(), &mut mpc)
}

fn one_step(r: &sim::RunResult, group: &str) -> (f64, f64) {
    let g = &r.mismatch["one_step"][group];
    (g["rms"].as_f64().unwrap(), g["max"].as_f64().unwrap())
}

#[test]
fn default_world_passes_under_rapier_with_true_clearance_per_body() {
    let w = World::default_world();
    let r = run(&w);
    let rep = report::build(&w, &r);
    assert!(rep.passed, "{:?}", rep.checks);
    assert!(
        rep.json["plant"]["engine"]
            .as_str()
            .unwrap()
            .starts_with("rapier3d-f64")
    );
    for (i, name) in ["quadrotor", "cable", "load"].iter().enumerate() {
        let m = r.body_clearance[i]
            .as_ref()
            .unwrap_or_else(|| panic!("{name} audited"));
        assert!(m.min_m > 0.0, "{name}: {m:?}");
        assert_eq!(
            rep.json["clearance"]["bodies"][name]["min_m"]
                .as_f64()
                .unwrap(),
            m.min_m
        );
    }
    // the true geometry is tighter than the paper's point clearance (the bodies have size)
    let point = r.point_clearance.as_ref().unwrap().min_m;
    assert!(rep.json["clearance"]["min_m"].as_f64().unwrap() < point);
    assert!(r.collisions.is_empty() && r.cable.slack_events.is_empty());
    // matched parameters, no disturbance: rapier's symplectic Euler and the model's RK4 part by
    // O(h) over a control step; the load position stays within 1 mm at every step
    let (rms, max) = one_step(&r, "load_position_m");
    assert!(
        max < 1e-3 && rms < 2e-4,
        "one-step load mismatch rms {rms}, max {max}"
    );
    let (_, lmax) = one_step(&r, "cable_length_m");
    assert!(lmax < 1e-3, "one-step cable-length mismatch {lmax}");
    for k in ["t_0.4s", "t_1s", "horizon_end"] {
        assert!(
            r.mismatch["horizon"][k]["load_position_m"]["count"]
                .as_u64()
                .unwrap()
                > 0,
            "{k}"
        );
    }
}

#[test]
fn heavier_load_than_planned_gives_larger_mismatch() {
    let mut w = World::default_world();
    w.spec.simulation.t_final = 2.0;
    let matched = run(&w);
    w.spec.plant_vehicle.mass_load = Some(0.2);
    let heavy = run(&w);
    let (a, _) = one_step(&matched, "load_position_m");
    let (b, _) = one_step(&heavy, "load_position_m");
    assert!(b > 3.0 * a, "matched rms {a}, heavy rms {b}");
    let (a, _) = one_step(&matched, "cable_length_m");
    let (b, _) = one_step(&heavy, "cable_length_m");
    assert!(b > 3.0 * a, "cable: matched {a}, heavy {b}");
}

/// A plant at rest with the cable swung out by `amplitude`; the reel's limits are wide so that
/// the slow centrifugal reel-out of a free swing never reaches them.
fn swing(amplitude: f64, l: f64) -> (Params, RapierPlant) {
    let prm = Params::paper();
    let mut x = model::hanging_state([0.0, 0.0, 1.0], l);
    x[idx::P] = amplitude.sin();
    x[idx::P + 2] = -amplitude.cos();
    let p = RapierPlant::new(prm.clone(), &x, [0.0; 3], 1e-3, [0.0, 2.0]);
    (prm, p)
}

#[test]
fn free_swing_period_under_rapier() {
    let l = 0.8;
    let (prm, mut p) = swing(0.01, l);
    let u = prm.hover_input();
    let (mut prev, mut crossings, mut lengths) = (p.measure()[idx::P], Vec::new(), Vec::new());
    for k in 0..9000 {
        p.advance(&u, &ExternalForces::default()).unwrap();
        let x = p.measure();
        let cur = x[idx::P];
        if prev > 0.0 && cur <= 0.0 {
            crossings.push((k as f64 + prev / (prev - cur)) * 1e-3);
        }
        if !crossings.is_empty() {
            lengths.push(x[idx::L]);
        }
        prev = cur;
    }
    let period = (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
    let l_mean = lengths.iter().sum::<f64>() / lengths.len() as f64;
    let expected =
        2.0 * std::f64::consts::PI * (prm.m_q * l_mean / ((prm.m_q + prm.m_l) * prm.g)).sqrt();
    assert!(
        (period - expected).abs() / expected < 5e-4,
        "period {period} vs {expected}"
    );
}

#[test]
fn energy_balance_under_rapier() {
    // a 0.3 rad swing under hover inputs for 5 s: the energy changes only by the inputs' work
    let (prm, mut p) = swing(0.3, 0.7);
    let u = prm.hover_input();
    let e0 = energy(&prm, &p.measure());
    let mut work = 0.0;
    let swing_energy = prm.m_l * prm.g * 0.7 * (1.0 - 0.3f64.cos());
    let mut worst: f64 = 0.0;
    for _ in 0..5000 {
        let p0 = input_power(&prm, &p.measure(), &u);
        p.advance(&u, &ExternalForces::default()).unwrap();
        work += 0.5 * 1e-3 * (p0 + input_power(&prm, &p.measure(), &u));
        worst = worst.max((energy(&prm, &p.measure()) - e0 - work).abs());
    }
    // bound: 0.1 % of the swing energy over 5 s (measured: about 0.02 % over 3 s)
    assert!(
        worst < 1e-3 * swing_energy,
        "energy error {worst} J vs swing energy {swing_energy} J"
    );
}

#[test]
fn disturbances_are_seeded_and_matter() {
    let mut w = World::default_world();
    w.spec.simulation.t_final = 1.0;
    w.spec.disturbances.gust_std_n = 0.5;
    w.spec.disturbances.gust_time_constant_s = 0.2;
    w.spec.sensor.position_std_m = 0.002;
    let a = run(&w);
    let b = run(&w);
    assert_eq!(a.final_state, b.final_state, "same seed, same run");
    w.spec.simulation.seed = 1;
    let c = run(&w);
    assert_ne!(a.final_state, c.final_state, "another seed, another run");
    // a 2 N push on the load moves it off the calm trajectory
    let mut w = World::default_world();
    w.spec.simulation.t_final = 1.0;
    let calm = run(&w);
    w.spec
        .disturbances
        .pushes
        .push(quadpulley::world::PushSpec {
            t_s: 0.2,
            duration_s: 0.1,
            force_n: [0.0, 2.0, 0.0],
            body: quadpulley::world::PushBody::Load,
        });
    let pushed = run(&w);
    assert!(
        (pushed.final_state[1] - calm.final_state[1]).abs() > 0.01,
        "{} vs {}",
        pushed.final_state[1],
        calm.final_state[1]
    );
}

#[test]
fn as_published_world_slackens_the_cable_under_rapier() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/worlds/paper-fig2-as-published.toml"
    );
    let mut w = World::from_path(std::path::Path::new(path)).unwrap();
    w.spec.simulation.t_final = 1.0;
    let r = run(&w);
    assert!(!r.cable.slack_events.is_empty());
    assert!(r.cable.min_tension_n < 0.0);
    let rep = report::build(&w, &r);
    let slack = rep.checks.iter().find(|c| c.name == "slack_cable").unwrap();
    assert!(!slack.passed, "{slack:?}");
    assert!(
        !rep.json["cable"]["slack_events"]
            .as_array()
            .unwrap()
            .is_empty()
    );
}
