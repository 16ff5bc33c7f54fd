//! The binary: exit codes, error messages, outputs and determinism.

mod common;
use common::{bin, fixture, tmp};

use std::path::Path;
use std::process::Stdio;

#[test]
fn bad_world_files_exit_2_naming_file_line_and_field() {
    let cases = [
        ("bad-unknown-field.toml", 5, "mass_lod"),
        ("bad-negative-mass.toml", 4, "vehicle.mass_load"),
        ("bad-cable-bounds.toml", 5, "cable.length_max"),
        ("bad-start-inside.toml", 3, "obstacles.plates[0]"),
    ];
    for (file, line, field) in cases {
        let out_dir = tmp(file);
        let out = bin()
            .arg("run")
            .arg(fixture(file))
            .arg("--out")
            .arg(&out_dir)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{file}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(&format!("{file}:{line}:")), "{file}: {err}");
        assert!(err.contains(field), "{file}: {err}");
        assert!(
            !out_dir.exists(),
            "{file}: an output folder was left behind"
        );
        // `check` reports the same error
        let out = bin().arg("check").arg(fixture(file)).output().unwrap();
        assert_eq!(out.status.code(), Some(2));
    }
    let out = bin()
        .args(["run", "/nonexistent/world.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/world.toml"));
}

#[test]
fn usage_error_exits_2() {
    let out = bin().args(["run", "--no-such-flag"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn run_writes_outputs_and_passes() {
    let dir = tmp("short-hover");
    let out = bin()
        .arg("run")
        .arg(fixture("short-hover.toml"))
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "report.json",
        "report.html",
        "trajectory.csv",
        "side_view.svg",
        "cable_length.svg",
        "inputs.svg",
        "world.resolved.toml",
        ".quadpulley-output.json",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    // every file the user guide's table of `run` outputs names is written
    let guide =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/reports.md")).unwrap();
    let table = guide.split("## Outputs of `run`").nth(1).unwrap();
    let rows: Vec<&str> = table
        .lines()
        .skip_while(|l| !l.starts_with("| `"))
        .take_while(|l| l.starts_with('|'))
        .collect();
    assert!(rows.len() >= 10, "{rows:?}");
    for r in rows {
        let name = r.split('`').nth(1).unwrap();
        assert!(
            dir.join(name).is_file(),
            "docs/reports.md lists {name}, the run did not write it"
        );
    }
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.iter().all(|n| !n.contains(".tmp")),
        "temporary files left: {names:?}"
    );
    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(rep["verdict"], "pass");
    assert_eq!(rep["world"]["name"], "short-hover");
    assert!(rep["versions"]["clarabel"].is_string());
    for k in ["mean", "median", "p99", "max"] {
        assert!(rep["solver"]["step_ms"][k].as_f64().unwrap() > 0.0);
    }
    let csv = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(head.len(), 1 + 20 + 5 + 19);
    assert!(head.contains(&"qp_cold_restarts") && head.contains(&"deadline_missed"));
    assert!(head.contains(&"qp_rows"));
    assert!(head.contains(&"constraint_slack"));
    assert!(head.contains(&"clearance_quadrotor_m") && head.contains(&"mismatch_load_position_m"));
    assert_eq!(lines.count(), 10); // 0.4 s / 0.04 s
    let svg = std::fs::read_to_string(dir.join("side_view.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("</svg>"));
}

#[test]
fn failing_gate_exits_1_with_reasons() {
    let dir = tmp("low-tunnel-gate");
    let out = bin()
        .arg("run")
        .arg(fixture("low-tunnel-gate.toml"))
        .arg("--out")
        .arg(&dir)
        .arg("-q")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(rep["verdict"], "fail");
    let failed: Vec<&str> = rep["checks"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["passed"] == false)
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert!(failed.contains(&"clearance"), "{failed:?}");
    assert!(
        rep["reasons"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r.as_str().unwrap().contains("below the threshold"))
    );
}

/// Removes the fields that measure wall time.
fn strip_timings(mut v: serde_json::Value) -> serde_json::Value {
    v["solver"].as_object_mut().unwrap().remove("step_ms");
    v["solver"].as_object_mut().unwrap().remove("phases_ms");
    v.as_object_mut().unwrap().remove("timing");
    v
}

#[test]
fn default_world_runs_are_deterministic() {
    let (a, b) = (tmp("det-a"), tmp("det-b"));
    for d in [&a, &b] {
        let out = bin()
            .arg("run")
            .arg("--out")
            .arg(d)
            .arg("-q")
            .output()
            .unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let ra: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("report.json")).unwrap()).unwrap();
    let rb: serde_json::Value =
        serde_json::from_slice(&std::fs::read(b.join("report.json")).unwrap()).unwrap();
    assert_eq!(ra["verdict"], "pass");
    assert_eq!(strip_timings(ra), strip_timings(rb));
}

#[test]
fn model_command_matches_the_library() {
    use std::io::Write;
    let x = quadpulley::model::hanging_state([0.0, 0.0, 1.0], 1.0);
    let prm = quadpulley::model::Params::paper();
    let u = [21.0, 0.0, 0.01, 0.0, -0.03];
    let mut child = bin()
        .arg("model")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let line = serde_json::json!({"x": x, "u": u}).to_string();
    let mut sing = x;
    sing[7] = std::f64::consts::FRAC_PI_2;
    let line2 = serde_json::json!({"x": sing, "u": u}).to_string();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(format!("{line}\n{line2}\n").as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let mut rows = text.lines();
    let v: serde_json::Value = serde_json::from_str(rows.next().unwrap()).unwrap();
    let xd = quadpulley::model::dynamics(&prm, &x, &u).unwrap();
    let xn = quadpulley::model::rk4(&prm, &x, &u, 0.04).unwrap();
    for i in 0..20 {
        assert_eq!(v["xdot"][i].as_f64().unwrap(), xd[i]);
        assert_eq!(v["x_next"][i].as_f64().unwrap(), xn[i]);
    }
    let e: serde_json::Value = serde_json::from_str(rows.next().unwrap()).unwrap();
    assert!(e["error"].as_str().unwrap().contains("singularity"));
    // a malformed line is a usage error naming the line
    let mut child = bin()
        .arg("model")
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"{\"x\": [1, 2], \"u\": [0, 0, 0, 0, 0]}\n")
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("stdin:1"));
}

#[test]
fn tunnel_too_low_for_the_bodies_fails_with_a_collision() {
    let dir = tmp("low-tunnel");
    let world = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/low-tunnel-must-fail.toml");
    let out = bin()
        .arg("run")
        .arg(world)
        .arg("--out")
        .arg(&dir)
        .arg("-q")
        .output()
        .unwrap();
    // the world expects to fail (`expect = "fail"`): an expected failure is exit 0
    assert_eq!(out.status.code(), Some(0));
    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(rep["verdict"], "xfail");
    let failed: Vec<&str> = rep["checks"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["passed"] == false)
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert!(
        failed.contains(&"collisions") || failed.contains(&"goal"),
        "{failed:?}"
    );
    assert!(!rep["collisions"].as_array().unwrap().is_empty());
    assert!(rep["clearance"]["min_m"].as_f64().unwrap() < 0.0);
}

#[test]
fn the_terminal_says_the_verdict_first_and_why() {
    // a failing run: the deepest collision with body, plate, depth and time, no colour in a pipe
    let dir = tmp("headline-fail");
    let out = bin()
        .arg("run")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/two-tunnels.toml"))
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8_lossy(&out.stdout);
    let first = text.lines().next().unwrap();
    assert!(
        first.starts_with("FAIL: the cable cut `second-ceiling`")
            && first.contains("mm deep at t = "),
        "{first}"
    );
    assert!(!text.contains('\u{1b}'), "colour in a pipe");
    assert!(
        text.contains("collision: cable with `second-ceiling`"),
        "{text}"
    );
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(html.contains("the cable cut `second-ceiling`") && html.contains("name=\"viewport\""));
    assert!(html.matches("<svg ").count() == html.matches("viewBox").count());
    // a passing run: the closest approach
    let dir = tmp("headline-pass");
    let out = bin().args(["run", "--out"]).arg(&dir).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.starts_with("PASS: the closest approach was the load to `tunnel-floor`, 29 mm"),
        "{text}"
    );
}

#[test]
fn margin_finds_the_largest_passing_value_and_replays_it() {
    let w = fixture("short-hover.toml");
    let out = bin()
        .args([
            "margin",
            w.to_str().unwrap(),
            "--path",
            "disturbances.wind_force_n[0]",
        ])
        .args(["--hi", "20", "--tol", "0.5", "--json"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let (pass, fail) = (
        m["passing"].as_f64().unwrap(),
        m["failing"].as_f64().unwrap(),
    );
    assert!(fail - pass <= 0.5 && pass > 0.0, "{m}");
    // the bracket replays: the passing value passes, the failing one fails
    for (v, code) in [(pass, 0), (fail, 1)] {
        let dir = tmp(&format!("margin-{code}"));
        let o = bin()
            .args(["run", w.to_str().unwrap(), "-q", "--out"])
            .arg(&dir)
            .args(["--set", &format!("disturbances.wind_force_n[0]={v:?}")])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(code), "wind {v}");
    }
    // a world that fails at --lo, and a path that is not a number, are refused
    for args in [
        vec![
            "--path",
            "disturbances.wind_force_n[0]",
            "--lo",
            "19.9",
            "--hi",
            "0",
        ],
        vec!["--path", "name", "--hi", "1"],
    ] {
        let o = bin()
            .args(["margin", w.to_str().unwrap()])
            .args(&args)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
    }
}
