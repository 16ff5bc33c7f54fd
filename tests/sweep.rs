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
            .contains("4 of 4 runs pass")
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
