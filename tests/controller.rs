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
    let j = report(&out);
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
}

#[test]
fn the_python_lqr_client_flies_paper_fig2() {
    let ok = std::process::Command::new("python3")
        .args(["-c", "import numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        skip(
            "the_python_lqr_client_flies_paper_fig2",
            "python3 with NumPy is not installed",
        );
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
