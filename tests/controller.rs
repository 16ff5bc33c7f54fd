//! External controllers over the protocol: the built-in planner through it bit for bit, and
//! the controllers that go wrong (late, crashing, garbage, hung, flooding, missing). Each
//! external run is short (0.4 s, 10 control steps) so the suite stays fast.

mod common;
use common::{bin, skip, tmp};

use std::path::{Path, PathBuf};
use std::process::Output;

const BIN: &str = env!("CARGO_BIN_EXE_quadpulley");

/// The paper's Fig. 2 world flown for `t_final` s, with `extra` TOML appended.
fn world(dir: &Path, t_final: f64, extra: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let text =
        quadpulley::world::DEFAULT_WORLD.replace("t_final = 8.0", &format!("t_final = {t_final}"));
    assert!(text.contains(&format!("t_final = {t_final}")));
    let p = dir.join("w.toml");
    std::fs::write(&p, format!("{text}\n{extra}")).unwrap();
    p
}

/// A POSIX shell controller: the hello, then `body` per step line (`$n` counts steps from 0,
/// `$HOVER` is a reply with the hover input plus `$n` micronewtons of thrust).
fn script(dir: &Path, body: &str) -> PathBuf {
    let u = quadpulley::world::World::default_world()
        .params()
        .hover_input();
    let p = dir.join("ctl.sh");
    std::fs::write(
        &p,
        format!(
            "#!/bin/sh\necho $$ > \"$(dirname \"$0\")/pid\"\nread hello\necho '{{\"type\":\"hello\",\"name\":\"test-sh\",\"version\":\"7\"}}'\nn=0\nwhile read line; do\n  HOVER=\"{{\\\"u\\\":[{}$n,{},{},{},{}]}}\"\n{body}\n  n=$((n+1))\ndone\n",
            // thrust with a last digit per step: a held input is told from a new one
            format!("{:.3}00", u[0]),
            u[1],
            u[2],
            u[3],
            u[4]
        ),
    )
    .unwrap();
    p
}

fn run(world: &Path, out: &Path, extra: &[&str]) -> Output {
    bin()
        .arg("run")
        .arg(world)
        .arg("--out")
        .arg(out)
        .arg("-q")
        .args(extra)
        .output()
        .unwrap()
}

fn report(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

fn csv(out: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(out.join("trajectory.csv"))
        .unwrap()
        .lines()
        .map(|l| l.split(',').map(String::from).collect())
        .collect()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The controller script's process is gone (reaped or killed, no zombie).
fn assert_gone(dir: &Path) {
    let pid = std::fs::read_to_string(dir.join("pid")).unwrap();
    let stat = format!("/proc/{}/stat", pid.trim());
    // a zombie would still have its /proc entry, in state Z
    let t0 = std::time::Instant::now();
    while Path::new(&stat).exists() && t0.elapsed().as_secs() < 5 {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    assert!(
        !Path::new(&stat).exists(),
        "the controller {} is still there: {:?}",
        pid.trim(),
        std::fs::read_to_string(&stat)
    );
}

#[test]
fn the_built_in_planner_through_the_protocol_flies_bit_for_bit_as_in_process() {
    // both obstacle methods (the constrained one with its estimator, whose estimate crosses too)
    for (name, set) in [
        ("potential", "mpc.obstacle_method=\"potential\""),
        ("constraints", "mpc.obstacle_method=\"constraints\""),
    ] {
        let dir = tmp(&format!("bit-{name}"));
        // `late = "use"`: a loaded machine's late reply is counted but flown, as in process
        let w = world(
            &dir,
            1.0,
            &format!("[controller]\ncommand = [{BIN:?}, \"controller\"]\nlate = \"use\"\n"),
        );
        let (a, b) = (dir.join("in-process"), dir.join("protocol"));
        let o = run(&w, &b, &["--set", set]);
        assert!(o.status.code().is_some_and(|c| c <= 1), "{}", stderr(&o));
        // the same world without its [controller]: the in-process planner
        let text = std::fs::read_to_string(&w).unwrap();
        let plain = dir.join("plain.toml");
        std::fs::write(&plain, &text[..text.find("[controller]").unwrap()]).unwrap();
        let o = run(&plain, &a, &["--set", set]);
        assert!(o.status.code().is_some_and(|c| c <= 1), "{}", stderr(&o));
        let (ca, cb) = (csv(&a), csv(&b));
        assert_eq!(ca[0], cb[0], "{name}: the same columns");
        assert_eq!(ca.len(), 26, "{name}: 25 steps");
        let timing = ["step_ms", "linearize_ms", "qp_ms", "deadline_missed"];
        let mut compared = 0;
        for (ra, rb) in ca.iter().zip(&cb).skip(1) {
            for (k, h) in ca[0].iter().enumerate() {
                if !timing.contains(&h.as_str()) {
                    assert_eq!(ra[k], rb[k], "{name}: {h} at t = {}", ra[0]);
                    compared += 1;
                }
            }
        }
        assert!(compared >= 25 * 40, "{compared}");
        // the CSV's 10 digits are not all the bits: the final state is, in the report
        let (ja, jb) = (report(&a), report(&b));
        assert_eq!(
            ja["goal"]["final_load_position_m"], jb["goal"]["final_load_position_m"],
            "{name}"
        );
        assert_eq!(
            ja["model_mismatch"], jb["model_mismatch"],
            "{name}: the plan crossed too"
        );
        assert!(
            jb["solver"]["planner"]
                .as_str()
                .unwrap()
                .contains("quadpulley-builtin 0.1.0"),
            "{}",
            jb["solver"]["planner"]
        );
        assert_eq!(jb["controller"]["command"][1], "controller");
        assert!(
            jb["controller"]["reply_overhead_ms"]["median"]
                .as_f64()
                .unwrap()
                > 0.0
        );
        assert!(b.join("controller.log").is_file());
        let page = std::fs::read_to_string(b.join("report.html")).unwrap();
        assert!(
            page.contains("quadpulley-builtin 0.1.0"),
            "the page names the controller"
        );
    }
}

#[test]
fn a_controller_that_sleeps_past_the_period_misses_its_deadlines_holds_its_input_and_fails_the_gate()
 {
    let dir = tmp("sleepy");
    let w = world(&dir, 0.4, "");
    // steps 2 and 3 answer after 150 ms, over the 40 ms period
    let s = script(
        &dir,
        "  if [ $n -eq 2 ] || [ $n -eq 3 ]; then sleep 0.15; fi\n  echo \"$HOVER\"",
    );
    let out = dir.join("out");
    let cmd = format!("sh {}", s.display());
    let o = run(
        &w,
        &out,
        &["--controller", &cmd, "--set", "gate.max_deadline_misses=0"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let j = report(&out);
    let over = j["timing"]["deadline"]["steps_over_period"]
        .as_u64()
        .unwrap();
    assert!(over >= 2, "{over}");
    assert!(
        j["timing"]["deadline"]["steps_over_half_period"]
            .as_u64()
            .unwrap()
            >= over
    );
    let check = j["checks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == "deadline_misses")
        .expect("the check is there");
    assert_eq!(check["passed"], false);
    assert!(
        check["message"]
            .as_str()
            .unwrap()
            .contains("controller replies over the control period 40 ms"),
        "{check}"
    );
    let rows = csv(&out);
    let col = |h: &str| rows[0].iter().position(|x| x == h).unwrap();
    let (f, miss) = (col("f"), col("deadline_missed"));
    assert_eq!(rows[3][miss], "1");
    assert_eq!(rows[4][miss], "1");
    // held: steps 2 and 3 fly step 1's input; step 4 its own
    assert_eq!(rows[3][f], rows[2][f]);
    assert_eq!(rows[4][f], rows[2][f]);
    assert_ne!(rows[5][f], rows[2][f]);
    assert!(
        j["solver"]["planner"]
            .as_str()
            .unwrap()
            .contains("test-sh 7")
    );
    assert_gone(&dir);
}

#[test]
fn a_controller_that_crashes_at_step_5_ends_the_run_with_exit_3_and_the_report_written() {
    let dir = tmp("crash");
    let w = world(&dir, 0.4, "");
    let s = script(
        &dir,
        "  if [ $n -eq 5 ]; then echo 'segfault in my_mpc' >&2; exit 7; fi\n  echo \"$HOVER\"",
    );
    let out = dir.join("out");
    let o = run(&w, &out, &["--controller", &format!("sh {}", s.display())]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("step 5") && e.contains("exit status 7"), "{e}");
    assert!(e.contains("report written"), "{e}");
    // the log is named where it is after the run, not in the staging folder
    let shown = out.join("controller.log");
    assert!(
        e.contains(&format!("stderr is in {}", shown.display())),
        "{e}"
    );
    let j = report(&out);
    // the built-in planner's settings are not reported for another controller
    assert!(j["solver"]["obstacle_method"].is_null(), "{}", j["solver"]);
    assert!(j["solver"]["mode"].is_null(), "{}", j["solver"]);
    assert_eq!(j["run"]["outcome"]["kind"], "controller_failed");
    assert_eq!(j["run"]["outcome"]["step"], 5);
    assert_eq!(j["verdict"], "fail");
    assert_eq!(csv(&out).len(), 6, "the five steps flown are in the CSV");
    let log = std::fs::read_to_string(out.join("controller.log")).unwrap();
    assert!(log.contains("segfault in my_mpc"), "{log}");
    assert_gone(&dir);
}

#[test]
fn a_controller_that_writes_garbage_ends_the_run_with_exit_3_quoting_the_line() {
    let cases = [
        ("echo 'hello world'", "`hello world`: not JSON"),
        ("echo '{\"u\":[1,2,3,4]}'", "has 4 numbers, 5 are needed"),
        (
            "echo '{\"u\":[NaN,0,0,0,0]}'",
            "`{\"u\":[NaN,0,0,0,0]}`: not JSON",
        ),
        ("echo '{\"u\":[1e999,0,0,0,0]}'", "not JSON"),
        (
            "echo '{\"u\":[null,0,0,0,0]}'",
            "[0] is null, not a finite number",
        ),
    ];
    for (i, (reply, says)) in cases.iter().enumerate() {
        let dir = tmp(&format!("garbage-{i}"));
        let w = world(&dir, 0.4, "");
        let body = format!("  if [ $n -eq 2 ]; then {reply}; else echo \"$HOVER\"; fi");
        let s = script(&dir, &body);
        let out = dir.join("out");
        let o = run(&w, &out, &["--controller", &format!("sh {}", s.display())]);
        assert_eq!(o.status.code(), Some(3), "{reply}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(e.contains("step 2") && e.contains(says), "{reply}: {e}");
        assert_eq!(report(&out)["run"]["outcome"]["step"], 2);
        assert_gone(&dir);
    }
}

#[test]
fn a_hung_or_flooding_controller_is_killed_and_the_run_ends_with_exit_3() {
    for (name, body, timeout, says) in [
        ("hang", "  sleep 1000", "0.3", "no reply within 0.3 s"),
        (
            "flood",
            "  head -c 5000000 /dev/zero | tr '\\0' 'a'",
            "10",
            "longer than 4 MiB: `aaaa",
        ),
    ] {
        let dir = tmp(name);
        std::fs::create_dir_all(&dir).unwrap();
        script(&dir, body);
        let w = world(
            &dir,
            0.4,
            &format!("[controller]\ncommand = [\"sh\", \"ctl.sh\"]\ntimeout_s = {timeout}\n"),
        );
        let out = dir.join("out");
        let o = run(&w, &out, &[]);
        assert_eq!(o.status.code(), Some(3), "{name}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(e.contains("step 0") && e.contains(says), "{name}: {e}");
        assert!(out.join("report.json").is_file());
        assert_gone(&dir);
    }
}

#[test]
fn a_controller_that_is_not_there_or_never_says_hello_exits_2_before_the_run() {
    let dir = tmp("absent");
    let w = world(&dir, 0.4, "");
    let out = dir.join("out");
    let o = run(&w, &out, &["--controller", "/nonexistent/my_mpc --fast"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("`/nonexistent/my_mpc` not found"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists(), "no outputs");
    // exits at once, before its hello
    let o = run(
        &w,
        &out,
        &["--controller", "sh -c 'echo broken >&2; exit 4'"],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("no hello") && e.contains("exit status 4"), "{e}");
    assert!(!out.exists(), "no outputs");
    // unbalanced quotes are a usage error
    let o = run(&w, &out, &["--controller", "python3 'my_mpc.py"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("unbalanced quotes"), "{}", stderr(&o));
    // and an empty command in a file names the field
    let w = world(&dir, 0.4, "[controller]\ncommand = []\n");
    let o = run(&w, &out, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("controller.command"), "{}", stderr(&o));
    // a search with a controller that cannot start stops before its first run
    let w = world(&dir, 0.4, "");
    let m = bin()
        .args(["margin"])
        .arg(&w)
        .args(["--path", "disturbances.wind_force_n[1]", "--hi", "1"])
        .args(["--controller", "/nonexistent/my_mpc"])
        .output()
        .unwrap();
    assert_eq!(m.status.code(), Some(2), "{}", stderr(&m));
    assert!(stderr(&m).contains("not found"), "{}", stderr(&m));
    let spec = dir.join("spec.toml");
    std::fs::write(
        &spec,
        format!(
            "name = \"f\"\nbase = {:?}\n[falsify]\nbudget = 9\n[[parameters]]\nname = \"wy\"\npath = \"disturbances.wind_force_n[1]\"\nuniform = [-0.1, 0.1]\n",
            w.display().to_string()
        ),
    )
    .unwrap();
    let f = bin()
        .args(["falsify"])
        .arg(&spec)
        .arg("--out")
        .arg(dir.join("fz"))
        .args(["--controller", "/nonexistent/my_mpc"])
        .output()
        .unwrap();
    assert_eq!(f.status.code(), Some(2), "{}", stderr(&f));
    assert!(stderr(&f).contains("not found"), "{}", stderr(&f));
    assert!(!dir.join("fz").exists(), "no outputs");
}

/// Whether `python3` imports `modules`; if not, test `name` is reported skipped with `why`.
fn python_has(modules: &str, name: &str, why: &str) -> bool {
    let ok = std::process::Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        skip(name, why);
    }
    ok
}

#[test]
fn the_python_lqr_client_flies_paper_fig2() {
    if !python_has(
        "numpy",
        "the_python_lqr_client_flies_paper_fig2",
        "python3 with NumPy is not installed",
    ) {
        return;
    }
    let dir = tmp("lqr");
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/python/lqr.py");
    let out = dir.join("out");
    let o = bin()
        .args(["run", "worlds/paper-fig2.toml", "-q", "--out"])
        .arg(&out)
        .arg("--controller")
        .arg(format!("python3 {}", example.display()))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(o.status.code().is_some_and(|c| c <= 1), "{}", stderr(&o));
    let j = report(&out);
    assert_eq!(j["run"]["outcome"]["kind"], "completed");
    assert!(j["solver"]["planner"].as_str().unwrap().contains("lqr"));
    // hover-and-go: it flies to the goal; the clearance is the audit's to judge
    let err = j["goal"]["final_load_error_m"].as_f64().unwrap();
    assert!(err < 0.3, "final load error {err} m");
}

#[test]
fn the_python_casadi_nmpc_client_flies_paper_fig2_to_its_goal() {
    if !python_has(
        "casadi, numpy",
        "the_python_casadi_nmpc_client_flies_paper_fig2_to_its_goal",
        "python3 with CasADi and NumPy is not installed (pip install casadi numpy)",
    ) {
        return;
    }
    let dir = tmp("casadi-nmpc");
    std::fs::create_dir_all(&dir).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let example = root.join("examples/python/casadi_nmpc.py");
    // paper-fig2 as shipped, with the controller; `late = "use"`: a loaded machine's late
    // reply is counted but flown, so the flight does not depend on the machine's speed
    let text = std::fs::read_to_string(root.join("worlds/paper-fig2.toml")).unwrap();
    let w = dir.join("w.toml");
    std::fs::write(
        &w,
        format!(
            "{text}\n[controller]\ncommand = [\"python3\", {:?}]\nlate = \"use\"\ntimeout_s = 60\n",
            example.display().to_string()
        ),
    )
    .unwrap();
    let out = dir.join("out");
    let o = run(&w, &out, &[]);
    // 1: the gate fails on the plates (the NMPC knows nothing of them), never 2 or 3
    assert!(o.status.code().is_some_and(|c| c <= 1), "{}", stderr(&o));
    let j = report(&out);
    assert_eq!(j["run"]["outcome"]["kind"], "completed", "{}", j["run"]);
    assert!(
        j["solver"]["planner"]
            .as_str()
            .unwrap()
            .contains("casadi-nmpc-rti 1"),
        "{}",
        j["solver"]["planner"]
    );
    // measured 0.8 mm; 2 cm is a tolerance five times tighter than the world's gate
    let err = j["goal"]["final_load_error_m"].as_f64().unwrap();
    assert!(err < 0.02, "final load error {err} m");
    assert_eq!(j["solver"]["qp_failures"], 0, "{}", j["solver"]);
    assert_eq!(j["solver"]["steps_by_status"]["ok"], 200, "{}", j["solver"]);
    // its plans arrived and predict the plant: load position 0.4 s ahead (measured 2 cm)
    let m = &j["model_mismatch"]["horizon"]["t_0.4s"]["load_position_m"];
    assert!(m["count"].as_u64().unwrap() > 150, "{m}");
    assert!(m["max"].as_f64().unwrap() < 0.1, "{m}");
    let log = std::fs::read_to_string(out.join("controller.log")).unwrap();
    assert!(log.contains("casadi-nmpc: 200 steps"), "{log}");
}

/// The CasADi model of `examples/python/casadi_nmpc.py` at 40 random states and inputs, and at
/// hover: JSON lines `{"x", "u", "xdot", "x_next"}` for the vehicle (JSON) and `dt` given.
const CASADI_MODEL_LINES: &str = r#"
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
import casadi_nmpc as m
v, dt = json.loads(sys.argv[2]), float(sys.argv[3])
f, F = m.model(v, dt)
rng = np.random.default_rng(7)
def line(x, u):
    print(json.dumps({"x": list(x), "u": list(u), "xdot": list(np.array(f(x, u)).ravel()),
                      "x_next": list(np.array(F(x, u)).ravel())}))
for i in range(40):
    x = rng.normal(size=20) * 0.5
    p = rng.normal(size=3)
    x[3:6] = p / np.linalg.norm(p)
    x[12:15] = np.cross(rng.normal(size=3), x[3:6])
    x[18] = 0.3 + rng.random()
    line(x, m.hover_input(v) + rng.normal(size=5) * [2, .05, .05, .05, .05])
hang = np.zeros(20)
hang[2], hang[5], hang[18] = 1.0, -1.0, 1.0
line(hang, m.hover_input(v))
"#;

#[test]
fn the_casadi_nmpc_model_agrees_with_quadpulley_model_on_a_vehicle_unlike_the_papers() {
    if !python_has(
        "casadi, numpy",
        "the_casadi_nmpc_model_agrees_with_quadpulley_model_on_a_vehicle_unlike_the_papers",
        "python3 with CasADi and NumPy is not installed (pip install casadi numpy)",
    ) {
        return;
    }
    let dir = tmp("casadi-model");
    std::fs::create_dir_all(&dir).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    // every vehicle number and dt changed: one the example does not read would show
    let mut text = std::fs::read_to_string(root.join("worlds/paper-fig2.toml")).unwrap();
    for (a, b) in [
        ("mass_quadrotor = 2.0", "mass_quadrotor = 1.7"),
        ("mass_load = 0.1", "mass_load = 0.25"),
        (
            "inertia = [0.01, 0.01, 0.02]",
            "inertia = [0.012, 0.015, 0.03]",
        ),
        ("pulley_inertia = 0.0003", "pulley_inertia = 0.0005"),
        ("pulley_radius = 0.03", "pulley_radius = 0.04"),
        ("gravity = 9.81", "gravity = 9.7"),
        ("dt = 0.04", "dt = 0.05"),
    ] {
        assert!(text.contains(a), "{a}");
        text = text.replace(a, b);
    }
    let w = dir.join("w.toml");
    std::fs::write(&w, text).unwrap();
    let vehicle = r#"{"mass_quadrotor": 1.7, "mass_load": 0.25, "inertia": [0.012, 0.015, 0.03],
        "pulley_inertia": 0.0005, "pulley_radius": 0.04, "gravity": 9.7}"#;
    let o = std::process::Command::new("python3")
        .args(["-c", CASADI_MODEL_LINES])
        .arg(root.join("examples/python"))
        .args([vehicle, "0.05"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let lines: Vec<serde_json::Value> = String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 41);
    let input: String = lines
        .iter()
        .map(|l| format!("{}\n", serde_json::json!({"x": l["x"], "u": l["u"]})))
        .collect();
    let mut child = bin()
        .arg("model")
        .arg("--world")
        .arg(&w)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let ours: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(ours.len(), 41);
    let num = |v: &serde_json::Value, i: usize| v[i].as_f64().unwrap();
    for (n, (c, q)) in lines.iter().zip(&ours).enumerate() {
        for key in ["xdot", "x_next"] {
            for i in 0..20 {
                let (a, b) = (num(&c[key], i), num(&q[key], i));
                assert!(
                    (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
                    "line {n}, {key}[{i}]: CasADi {a}, quadpulley {b}"
                );
            }
        }
    }
    // the last line: hanging still under the example's hover input, nothing moves
    for i in 0..20 {
        let v = num(&ours[40]["xdot"], i);
        assert!(v.abs() < 1e-12, "xdot[{i}] = {v} at hover");
    }
}

#[test]
fn a_sweep_with_an_external_controller_flies_every_run_and_records_a_crash_as_an_error_line() {
    let dir = tmp("sweep");
    std::fs::create_dir_all(&dir).unwrap();
    // the built-in planner through the protocol: the four runs are flown
    let out = dir.join("ok");
    let o = bin()
        .args(["sweep", "--jobs", "2", "--out"])
        .arg(&out)
        .arg(common::fixture("sweep-small.toml"))
        .arg("--controller")
        .arg(format!("{BIN} controller"))
        .output()
        .unwrap();
    assert!(o.status.code().is_some_and(|c| c <= 1), "{}", stderr(&o));
    let lines = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
    assert_eq!(lines.lines().count(), 4, "{lines}");
    assert!(!lines.contains("\"error\""), "{lines}");
    // one that crashes at step 2: every run an error line, the sweep to its end
    let s = script(
        &dir,
        "  if [ $n -eq 2 ]; then exit 9; fi\n  echo \"$HOVER\"",
    );
    let out = dir.join("crash");
    let o = bin()
        .args(["sweep", "--jobs", "2", "--out"])
        .arg(&out)
        .arg(common::fixture("sweep-small.toml"))
        .arg("--controller")
        .arg(format!("sh {}", s.display()))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let lines = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
    assert_eq!(lines.lines().count(), 4, "{lines}");
    for l in lines.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        assert_eq!(v["verdict"], "error", "{l}");
        assert!(
            v["reasons"][0].as_str().unwrap().contains("step 2")
                && v["reasons"][0].as_str().unwrap().contains("exit status 9"),
            "{l}"
        );
    }
}
