//! Robust margins (`mpc.robust`): the clearance rows tightened along the horizon by the tube of
//! a bounded unknown force (the tube's math is checked in `src/ocp/robust.rs`'s unit tests: it
//! contains the linear closed loop's deviations, its force input matches finite differences).
//! Here: the tightening reaches the flight (more clearance than without, by about the back-off),
//! the report says what was used, and bad settings get clear errors.

mod common;

use common::{bin, tmp, world};
use quadpulley::sim;
use quadpulley::world::World;

const ROBUST: &str = "mpc.robust={force_quad_n = 0.3, force_load_n = 0.03, max_backoff_m = 0.04}";

fn min_clearance(w: &World) -> (f64, sim::RunResult) {
    let mut mpc = sim::controller(w);
    let mut p = sim::plant(w);
    let r = sim::run(w, p.as_mut(), &mut mpc);
    let c = r
        .body_clearance
        .iter()
        .flatten()
        .map(|b| b.min_m)
        .fold(f64::INFINITY, f64::min);
    (c, r)
}

#[test]
fn robust_margins_keep_the_flight_farther_from_the_plates() {
    let plain = world("paper-fig2.toml", &["mpc.obstacle_method=constraints"]);
    let robust = world(
        "paper-fig2.toml",
        &["mpc.obstacle_method=constraints", ROBUST],
    );
    let (c0, r0) = min_clearance(&plain);
    let (c1, r1) = min_clearance(&robust);
    let widest = r1
        .samples
        .iter()
        .map(|s| s.info.max_backoff)
        .fold(0.0, f64::max);
    assert!(
        r0.samples.iter().all(|s| s.info.max_backoff == 0.0),
        "no back-off without mpc.robust"
    );
    assert!(
        widest > 0.0 && widest <= 0.04 + 1e-12,
        "largest back-off {widest}"
    );
    // the tube reaches the flown clearance: at least half the cap more than without
    assert!(
        c1 >= c0 + 0.02,
        "robust clearance {c1:.4} m vs {c0:.4} m without"
    );
    // and it still flies through: the goal reached, no failed QP
    let g = robust.spec.goal.load_position;
    let err = (0..3)
        .map(|i| (r1.final_state[i] - g[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(err < 0.1, "final error {err} m");
    assert_eq!(
        r1.samples.iter().map(|s| s.info.qp_failures).sum::<usize>(),
        0
    );
}

#[test]
fn the_report_says_what_the_robust_margins_used() {
    let out = tmp("robust-report");
    let o = bin()
        .args(["run", "worlds/paper-fig2.toml", "--set"])
        .arg("mpc.obstacle_method=constraints")
        .arg("--set")
        .arg(ROBUST)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let rb = &r["planner"]["robust"];
    assert_eq!(rb["force_quad_n"], 0.3);
    assert_eq!(rb["max_backoff_m"], 0.04);
    let widest = rb["largest_backoff_m"].as_f64().unwrap();
    assert!(widest > 0.0 && widest <= 0.04);
    assert_eq!(rb["capped"].as_bool().unwrap(), widest >= 0.04);
    // and off by default
    let plain = tmp("robust-report-off");
    let o = bin()
        .args(["run", "worlds/paper-fig2.toml", "--set"])
        .arg("mpc.obstacle_method=constraints")
        .arg("--out")
        .arg(&plain)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(plain.join("report.json")).unwrap()).unwrap();
    assert!(r["planner"]["robust"].is_null());
}

#[test]
fn bad_robust_settings_get_clear_errors() {
    for (sets, field, words) in [
        (
            vec!["mpc.robust={force_quad_n = 0.3}"],
            "mpc.robust",
            "obstacle_method",
        ),
        (
            vec![
                "mpc.obstacle_method=constraints",
                "mpc.robust={force_quad_n = -1}",
            ],
            "mpc.robust.force_quad_n",
            "must be a number in",
        ),
        (
            vec![
                "mpc.obstacle_method=constraints",
                "mpc.robust={force_quad_n = 1e6}",
            ],
            "mpc.robust.force_quad_n",
            "half the system's weight",
        ),
        (
            vec![
                "mpc.obstacle_method=constraints",
                "mpc.robust={max_backoff_m = 0}",
            ],
            "mpc.robust.max_backoff_m",
            "positive",
        ),
        (
            vec![
                "mpc.obstacle_method=constraints",
                "mpc.robust={force_quad = 0.3}",
            ],
            "force_quad",
            "",
        ),
    ] {
        let mut c = bin();
        c.args(["check", "worlds/paper-fig2.toml"]);
        for s in &sets {
            c.arg("--set").arg(s);
        }
        let o = c.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{sets:?}: {err}");
        assert!(
            err.contains(field) && err.contains(words),
            "{sets:?}: {err}"
        );
        assert!(!err.contains("panicked") && !err.contains("f64"), "{err}");
    }
}
