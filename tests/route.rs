//! The route search in 3-D and the safe stop (issue 17, items 1 and 6): the worlds whose way
//! through is off the start-goal line get a searched route, and the world no plan can pass
//! holds a hover at the start, with no collision and no singular step.

mod common;

use common::{bin, tmp};
use std::path::Path;

/// Runs a shipped world under the constrained planner; returns the exit code and report.json.
fn run(name: &str) -> (i32, serde_json::Value) {
    let world = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("worlds")
        .join(name);
    let out = tmp(&format!("route-{name}"));
    let o = bin()
        .args([
            "run",
            world.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "-q",
        ])
        .args(["--set", "mpc.obstacle_method=constraints"])
        .output()
        .unwrap();
    let j = serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    (o.status.code().unwrap(), j)
}

#[test]
fn the_must_fail_world_has_no_route_and_hovers_without_collision_or_singular_step() {
    let (code, j) = run("low-tunnel-must-fail.toml");
    assert_eq!(code, 0, "the world must fail, as it expects: exit 0");
    assert_eq!(j["verdict"], "xfail");
    let r = &j["planner"]["route"];
    assert_eq!(r["found"], false, "{r}");
    assert_eq!(r["method"], "none", "{r}");
    let why = r["reason"].as_str().unwrap();
    assert!(why.contains("blocked"), "{r}");
    // and names the gap that is too tight: 0.19 m between the tunnel's plates (1.2 and 1.4 m,
    // 1 cm thick) against the stack's 0.27 m (box 0.05 above its centre, shortest cable 0.13 m,
    // ball 0.05 m, 2 cm twice)
    assert!(
        why.contains(
            "the tightest opening is 0.190 m tall between `tunnel-floor` and `tunnel-ceiling`"
        ) && why.contains("the system needs 0.270 m"),
        "{why}"
    );
    assert_eq!(j["collisions"].as_array().unwrap().len(), 0);
    let by = &j["solver"]["steps_by_status"];
    assert!(by["model_singular"].is_null(), "{by}");
    assert_eq!(j["solver"]["fallback_steps"], 0);
    // held at the start: every body clear of every plate by far more than the margin
    for (b, m) in j["clearance"]["bodies"].as_object().unwrap() {
        assert!(m["min_m"].as_f64().unwrap() > 0.5, "{b}: {m}");
    }
}

#[test]
fn the_worlds_off_the_line_get_a_searched_route() {
    for name in ["window-sideways.toml", "slalom.toml"] {
        let (_, j) = run(name);
        let r = &j["planner"]["route"];
        assert_eq!(r["found"], true, "{name}: {r}");
        assert_eq!(r["method"], "search", "{name}: {r}");
        // longer than the 6 m line: it detours to the windows
        assert!(r["length_m"].as_f64().unwrap() > 6.3, "{name}: {r}");
        assert!(r["poses"].as_u64().unwrap() > 300, "{name}: {r}");
    }
}

/// Every world of the kinds passes under ours, every body clear by the margin less
/// 2 mm (the bar): the detour sideways, the slalom, the tunnel along y, the diagonal
/// window, the hole in a floor, the sliding door, the window above the line and the 0.30 m
/// tunnel, each in closed walls (see the worlds' comments).
fn passes_clear_by_the_margin(name: &str) {
    let (code, j) = run(name);
    assert_eq!(code, 0, "{name}: {}", j["reasons"]);
    assert_eq!(j["planner"]["route"]["found"], true, "{name}");
    for (b, m) in j["clearance"]["bodies"].as_object().unwrap() {
        assert!(
            m["min_m"].as_f64().unwrap() >= 0.02 - 0.002,
            "{name} {b}: {m}"
        );
    }
    assert_eq!(j["solver"]["fallback_steps"], 0, "{name}");
}

macro_rules! passable {
    ($($test:ident: $file:literal,)*) => {$(
        #[test]
        fn $test() {
            passes_clear_by_the_margin($file);
        }
    )*};
}

passable! {
    window_sideways_passes_clear_by_the_margin: "window-sideways.toml",
    slalom_passes_clear_by_the_margin: "slalom.toml",
    tunnel_along_y_passes_clear_by_the_margin: "tunnel-along-y.toml",
    diagonal_window_passes_clear_by_the_margin: "diagonal-window.toml",
    hole_in_floor_passes_clear_by_the_margin: "hole-in-floor.toml",
    sliding_door_passes_clear_by_the_margin: "sliding-door.toml",
    window_above_passes_clear_by_the_margin: "window-above.toml",
    low_tunnel_30cm_passes_clear_by_the_margin: "low-tunnel-30cm.toml",
}
