//! Sweeps: plan, run, shard, merge, JUnit, and bad input.

mod common;
use common::{bin, fixture, tmp};

use std::path::Path;

fn ids_and_verdicts(dir: &Path) -> Vec<(String, String)> {
    std::fs::read_to_string(dir.join("runs.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (
                v["id"].as_str().unwrap().to_string(),
                v["verdict"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

#[test]
fn plan_is_deterministic_and_replays_a_run() {
    let a = bin()
        .arg("plan")
        .arg(fixture("sweep-small.toml"))
        .output()
        .unwrap();
    let b = bin()
        .arg("plan")
        .arg(fixture("sweep-small.toml"))
        .output()
        .unwrap();
    assert!(a.status.success());
    assert_eq!(a.stdout, b.stdout);
    let text = String::from_utf8(a.stdout).unwrap();
    assert!(text.contains("4 runs"), "{text}");
    let id = text
        .lines()
        .next()
        .unwrap()
        .split_whitespace()
        .nth(1)
        .unwrap()
        .to_string();
    let dir = tmp("replay");
    let out = bin()
        .args(["run", "--from-sweep"])
        .arg(fixture("sweep-small.toml"))
        .args(["--id", &id, "-q", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(rep["world"]["plant_vehicle"]["mass_load"], 0.1);
    let unknown = bin()
        .args(["run", "--from-sweep"])
        .arg(fixture("sweep-small.toml"))
        .args(["--id", "0000000000000000"])
        .output()
        .unwrap();
    assert_eq!(unknown.status.code(), Some(2));
}

#[test]
fn shards_merge_to_the_unsharded_sweep() {
    let (all, s1, s2, merged) = (tmp("all"), tmp("s1"), tmp("s2"), tmp("merged"));
    let run = |args: &[&str], out: &Path| {
        let o = bin()
            .arg("sweep")
            .arg(fixture("sweep-small.toml"))
            .args(args)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap();
        assert_eq!(
            o.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    run(&[], &all);
    run(&["--shard", "1/2"], &s1);
    run(&["--shard", "2/2", "--jobs", "1"], &s2);
    assert_eq!(ids_and_verdicts(&s1).len() + ids_and_verdicts(&s2).len(), 4);
    let md = merged.with_extension("md");
    let o = bin()
        .arg("merge")
        .arg(&s1)
        .arg(&s2)
        .arg("--out")
        .arg(&merged)
        .arg("--summary")
        .arg(&md)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(ids_and_verdicts(&merged), ids_and_verdicts(&all));
    for f in ["summary.csv", "junit.xml", "report.html", "shard.json"] {
        assert!(merged.join(f).is_file(), "{f}");
    }
    assert!(
        std::fs::read_to_string(&md)
            .unwrap()
            .contains("PASS: 0 of 4 runs failed; pass rate 100 %")
    );
    // every run has its own page, linked from the sweep's report
    let html = std::fs::read_to_string(merged.join("report.html")).unwrap();
    for (id, _) in ids_and_verdicts(&merged) {
        assert!(merged.join("runs").join(&id).join("report.html").is_file());
        assert!(html.contains(&format!("runs/{id}/report.html")));
    }
    // the shard environment of a CI matrix selects the same runs
    let env = tmp("env");
    let o = bin()
        .arg("sweep")
        .arg(fixture("sweep-small.toml"))
        .arg("--shard-from-env")
        .arg("--out")
        .arg(&env)
        .env("CI_NODE_INDEX", "2")
        .env("CI_NODE_TOTAL", "2")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    assert_eq!(ids_and_verdicts(&env), ids_and_verdicts(&s2));
}

#[test]
fn junit_parses_and_a_failing_run_fails_the_gate() {
    let dir = tmp("failing");
    let o = bin()
        .arg("sweep")
        .arg(fixture("sweep-failing.toml"))
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let xml = std::fs::read_to_string(dir.join("junit.xml")).unwrap();
    let rep = quick_junit::Report::deserialize_from_str(&xml).unwrap();
    assert_eq!(rep.tests, 2);
    assert_eq!(rep.failures, 1);
    let suite = &rep.test_suites[0];
    let names: std::collections::HashSet<_> = suite
        .test_cases
        .iter()
        .map(|t| t.name.as_str().to_string())
        .collect();
    assert_eq!(names.len(), 2, "testcase names are unique");
    let props: Vec<_> = suite
        .properties
        .iter()
        .map(|p| p.name.as_str().to_string())
        .collect();
    for p in ["seed", "plan_hash", "version.quadpulley"] {
        assert!(props.contains(&p.to_string()), "{props:?}");
    }
    assert!(xml.contains("final load position error"));
}

#[test]
fn bad_input_exits_2_and_leaves_no_partial_output() {
    let check = |args: Vec<std::ffi::OsString>, out: &Path, needle: &str| {
        let o = bin().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(
            !out.join("runs.jsonl").exists() && !out.join("report.html").exists(),
            "{args:?} left output"
        );
    };
    let out = tmp("bad");
    check(
        vec![
            "sweep".into(),
            fixture("sweep-bad-path.toml").into(),
            "--out".into(),
            out.clone().into(),
        ],
        &out,
        "mass_lod",
    );
    check(
        vec![
            "sweep".into(),
            fixture("sweep-no-runs.toml").into(),
            "--out".into(),
            out.clone().into(),
        ],
        &out,
        "no runs",
    );
    check(
        vec![
            "sweep".into(),
            fixture("missing.toml").into(),
            "--out".into(),
            out.clone().into(),
        ],
        &out,
        "missing.toml",
    );
    check(
        vec![
            "sweep".into(),
            fixture("sweep-small.toml").into(),
            "--shard".into(),
            "3/2".into(),
            "--out".into(),
            out.clone().into(),
        ],
        &out,
        "--shard",
    );
    // an output folder that cannot be created: below a regular file
    let file = tmp("a-file");
    std::fs::write(&file, "x").unwrap();
    let under = file.join("sub");
    check(
        vec![
            "sweep".into(),
            fixture("sweep-small.toml").into(),
            "--out".into(),
            under.clone().into(),
        ],
        &under,
        "cannot write",
    );
    // shards: corrupt, partial, from another plan
    let (s1, s2, other) = (tmp("b1"), tmp("b2"), tmp("other"));
    for (args, d) in [(vec!["--shard", "1/2"], &s1), (vec!["--shard", "2/2"], &s2)] {
        assert!(
            bin()
                .arg("sweep")
                .arg(fixture("sweep-small.toml"))
                .args(args)
                .arg("--out")
                .arg(d)
                .output()
                .unwrap()
                .status
                .success()
        );
    }
    assert_eq!(
        bin()
            .arg("sweep")
            .arg(fixture("sweep-failing.toml"))
            .arg("--out")
            .arg(&other)
            .output()
            .unwrap()
            .status
            .code(),
        Some(1)
    );
    let merged = tmp("bad-merged");
    check(
        vec![
            "merge".into(),
            s1.clone().into(),
            other.clone().into(),
            "--out".into(),
            merged.clone().into(),
        ],
        &merged,
        "another plan",
    );
    check(
        vec![
            "merge".into(),
            s1.clone().into(),
            "--out".into(),
            merged.clone().into(),
        ],
        &merged,
        "missing",
    );
    check(
        vec![
            "merge".into(),
            s1.clone().into(),
            s1.clone().into(),
            s2.clone().into(),
            "--out".into(),
            merged.clone().into(),
        ],
        &merged,
        "more than one shard",
    );
    let jsonl = s2.join("runs.jsonl");
    let text = std::fs::read_to_string(&jsonl).unwrap();
    std::fs::write(&jsonl, text.replacen("\"verdict\"", "\"verdict", 1)).unwrap();
    check(
        vec![
            "merge".into(),
            s1.clone().into(),
            s2.clone().into(),
            "--out".into(),
            merged.clone().into(),
        ],
        &merged,
        "corrupt",
    );
    std::fs::write(&jsonl, text.lines().next().unwrap().to_string() + "\n").unwrap();
    check(
        vec![
            "merge".into(),
            s1.clone().into(),
            s2.clone().into(),
            "--out".into(),
            merged.clone().into(),
        ],
        &merged,
        "partial shard",
    );
    assert!(!merged.exists());
}

#[test]
fn check_validates_worlds_and_sweeps() {
    let o = bin()
        .arg("check")
        .arg(fixture("sweep-small.toml"))
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("4 runs"));
    let o = bin()
        .arg("check")
        .arg(fixture("sweep-bad-path.toml"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("sweep-bad-path.toml:5:"), "{err}");
    let o = bin()
        .arg("check")
        .arg(fixture("short-hover.toml"))
        .arg("--resolved")
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("[mpc.converged]"));
}

#[test]
fn every_shipped_world_and_sweep_validates() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds");
    let mut n = 0;
    for d in [dir.clone(), dir.join("sweeps")] {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                let o = bin().arg("check").arg(&p).output().unwrap();
                assert!(
                    o.status.success(),
                    "{}: {}",
                    p.display(),
                    String::from_utf8_lossy(&o.stderr)
                );
                n += 1;
            }
        }
    }
    assert!(n >= 16, "{n} files");
}

/// A folder with `hover.toml` (a short hover that passes) and `hover-fail.toml` (the same hover
/// held to an impossible goal tolerance, declared `expect = "fail"`), and `sweep.toml` over
/// `bases`.
fn expect_folder(name: &str, bases: &str) -> std::path::PathBuf {
    let d = tmp(name);
    std::fs::create_dir_all(&d).unwrap();
    let hover = std::fs::read_to_string(fixture("short-hover.toml")).unwrap();
    std::fs::write(d.join("hover.toml"), &hover).unwrap();
    let failing = hover.replace(
        "name = \"short-hover\"",
        "name = \"hover-fail\"\nexpect = \"fail\"",
    ) + "\n[gate]\ngoal_tolerance_m = 1e-9\n";
    std::fs::write(d.join("hover-fail.toml"), failing).unwrap();
    std::fs::write(
        d.join("sweep.toml"),
        format!("name = \"expect\"\nbases = {bases}\n"),
    )
    .unwrap();
    d
}

#[test]
fn an_expected_failure_is_counted_apart_and_never_the_worst_run() {
    let d = expect_folder("xfail", "[\"hover.toml\", \"hover-fail.toml\"]");
    let out = d.join("out");
    let o = bin()
        .arg("sweep")
        .arg(d.join("sweep.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    // the gate (every run must pass) holds: the failure was expected
    assert_eq!(
        o.status.code(),
        Some(0),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        text.contains("PASS: 0 of 2 runs failed (1 more failed as expected, not counted)"),
        "{text}"
    );
    assert!(text.contains("failed as expected"), "{text}");
    let verdicts: Vec<String> = ids_and_verdicts(&out).into_iter().map(|v| v.1).collect();
    assert_eq!(verdicts, ["pass", "xfail"]);
    let csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert!(csv.contains(",xfail,"), "{csv}");
    // parameter values plain, not JSON-quoted (which CSV tripled)
    assert!(!csv.contains("\"\"\""), "{csv}");
    assert!(csv.contains(",hover-fail,"), "{csv}");
    let xml = std::fs::read_to_string(out.join("junit.xml")).unwrap();
    let rep = quick_junit::Report::deserialize_from_str(&xml).unwrap();
    assert_eq!((rep.tests, rep.failures, rep.errors), (2, 0, 0), "{xml}");
    assert!(xml.contains("expected failure: XFAIL"), "{xml}");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    let xid = ids_and_verdicts(&out)[1].0.clone();
    assert!(html.contains("expected failure"), "the group is named");
    // the line about the worst run names the passing run, never the expected failure
    let worst = html
        .lines()
        .find(|l| l.starts_with("<p>Worst run") || l.starts_with("<p>Closest run"))
        .unwrap();
    assert!(!worst.contains(&xid), "{worst}");
    // the run page says it, and report.json
    let page = std::fs::read_to_string(out.join("runs").join(&xid).join("report.html")).unwrap();
    assert!(
        page.contains("XFAIL (expected failure): "),
        "run page banner"
    );
    let j: serde_json::Value = serde_json::from_slice(
        &std::fs::read(out.join("runs").join(&xid).join("report.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(j["verdict"], "xfail");
    assert_eq!(j["expect"], "fail");
}

#[test]
fn a_world_expected_to_fail_that_passes_fails_the_gate() {
    let d = expect_folder(
        "xpass",
        "[\"hover-fail.toml\", { world = \"hover.toml\", expect = \"fail\" }]",
    );
    let out = d.join("out");
    let o = bin()
        .arg("sweep")
        .arg(d.join("sweep.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(text.contains("FAIL: 1 of 2 runs failed"), "{text}");
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(out.join("runs.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines[0]["verdict"], "xfail");
    assert_eq!(lines[1]["verdict"], "fail");
    assert_eq!(
        lines[1]["failed_checks"],
        serde_json::json!(["expected_failure"])
    );
    assert!(
        lines[1]["headline"]
            .as_str()
            .unwrap()
            .starts_with("FAIL: expected to fail, passed"),
        "{}",
        lines[1]
    );
    // the runs that failed are listed by world on the terminal
    assert!(text.contains("hover: expected_failure [fail]"), "{text}");
    // merge accepts the expected failure's line and gives the same gate
    let merged = d.join("merged");
    let m = bin()
        .arg("merge")
        .arg(&out)
        .arg("--out")
        .arg(&merged)
        .output()
        .unwrap();
    assert_eq!(
        m.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&m.stderr)
    );
    // the same base without the table keeps its ID: the expectation is not the physics
    let plain = d.join("plain.toml");
    std::fs::write(
        &plain,
        "name = \"expect\"\nbases = [\"hover-fail.toml\", \"hover.toml\"]\n",
    )
    .unwrap();
    let plan = |p: &Path| {
        let o = bin().arg("plan").arg(p).output().unwrap();
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    assert_eq!(plan(&plain), plan(&d.join("sweep.toml")));
}

#[test]
fn run_exits_0_on_an_expected_failure_and_1_when_it_passes() {
    let d = expect_folder("xrun", "[\"hover.toml\"]");
    let o = bin()
        .arg("run")
        .arg(d.join("hover-fail.toml"))
        .arg("--out")
        .arg(d.join("a"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{text}");
    assert!(text.starts_with("XFAIL (expected failure): "), "{text}");
    assert!(text.contains("verdict: XFAIL"), "{text}");
    let o = bin()
        .arg("run")
        .arg(d.join("hover.toml"))
        .args(["--set", "expect=fail", "--out"])
        .arg(d.join("b"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(text.starts_with("FAIL: expected to fail, passed"), "{text}");
    // a value it does not take is named in the user's words
    let o = bin()
        .arg("check")
        .arg(d.join("hover.toml"))
        .args(["--set", "expect=maybe"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("expect") && e.contains("fail"), "{e}");
}

#[test]
fn plan_prints_string_parameters_plain_as_set_takes_them() {
    // `world="paper-fig2"` read as JSON text, not as the value a person types
    let sweep = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/sweeps/planner-comparison.toml");
    let o = bin().arg("plan").arg(&sweep).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.contains("obstacle_method=potential"), "{text}");
    assert!(!text.contains('"'), "{text}");
}

#[test]
fn the_sweep_end_is_coloured_when_asked_and_plain_with_no_color_or_in_a_pipe() {
    let dir = tmp("colour");
    let sweep = |out: &str, env: &[(&str, &str)]| {
        let mut c = bin();
        c.arg("sweep")
            .arg(fixture("sweep-failing.toml"))
            .arg("--out")
            .arg(dir.join(out))
            .env_remove("NO_COLOR")
            .env_remove("CLICOLOR_FORCE");
        for (k, v) in env {
            c.env(k, v);
        }
        let o = c.output().unwrap();
        assert_eq!(o.status.code(), Some(1), "the gate fails");
        (
            String::from_utf8(o.stdout).unwrap(),
            String::from_utf8(o.stderr).unwrap(),
        )
    };
    // a pipe: plain
    let (plain, err) = sweep("a", &[]);
    assert!(
        !plain.contains('\x1b') && !err.contains('\x1b'),
        "{plain}{err}"
    );
    // CLICOLOR_FORCE (as a terminal would): the gate, the failures and the failed run in red
    let (col, err) = sweep("b", &[("CLICOLOR_FORCE", "1")]);
    let gate = col.lines().find(|l| l.starts_with("  gate ")).unwrap();
    assert!(gate.starts_with("  gate \x1b[1;31mFAIL"), "{gate:?}");
    assert!(col.contains("\x1b[1;31mfailed goal\x1b[0m"), "{col:?}");
    assert!(col.contains("[\x1b[1;31mfail\x1b[0m]"), "{col:?}");
    // and the progress lines' verdicts
    assert!(err.contains("\x1b[1;32mpass\x1b[0m"), "{err:?}");
    // the same text without the colours
    let strip = |s: &str| {
        s.replace("\x1b[1;31m", "")
            .replace("\x1b[1;32m", "")
            .replace("\x1b[33m", "")
            .replace("\x1b[0m", "")
    };
    let words = |s: &str| {
        s.lines()
            .filter(|l| !l.starts_with("sweep ") && !l.contains("report: "))
            .map(str::to_string)
            .collect::<Vec<_>>()
    };
    assert_eq!(words(&strip(&col)), words(&plain));
    // NO_COLOR wins over CLICOLOR_FORCE
    let (none, err) = sweep("c", &[("CLICOLOR_FORCE", "1"), ("NO_COLOR", "1")]);
    assert!(
        !none.contains('\x1b') && !err.contains('\x1b'),
        "{none}{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
