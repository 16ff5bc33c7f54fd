//! `quadpulley falsify`: it finds a failing run, shrinks it to the parameter that matters, the
//! found worlds replay bit for bit under `run`, the same seed gives the same search on any
//! number of threads, an interrupted search resumes, and bad specs are refused with the field.

mod common;

use common::{bin, falsify, fixture, tmp};
use std::path::Path;
use std::process::Output;

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn evaluations(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("falsify.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The value of the `k`th parameter of an evaluation.
fn value(e: &serde_json::Value, k: usize) -> f64 {
    e["values"][k].as_f64().unwrap()
}

#[test]
fn it_finds_shrinks_and_replays_a_failure() {
    let root = tmp("falsify");
    std::fs::create_dir_all(&root).unwrap();
    let spec = fixture("falsify-delay.toml");
    let out = root.join("a");
    let o = falsify(&spec, &out, &["--jobs", "2"]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(t.starts_with("FALSIFIED: "), "{t}");
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("falsify.json")).unwrap()).unwrap();
    let evals = evaluations(&out);
    assert!(evals.len() <= 16 + 12, "{}", evals.len());
    // every evaluation of the search is in the box, and the first failure is counted right
    for e in &evals {
        assert!((0.0..=12.0).contains(&value(e, 0)) && value(e, 0).fract() == 0.0);
        assert!(value(e, 1).abs() <= 0.05);
        // each margin as computed from the run, before it is clamped to its check's verdict,
        // has the check's sign: the margins measure what the checks judge
        for m in e["margins"].as_array().unwrap() {
            let (raw, clamped) = (m["raw"].as_f64().unwrap(), m["value"].as_f64().unwrap());
            assert_eq!(raw < 0.0, clamped < 0.0, "{m} of {e}");
        }
        let r = e["robustness"].as_f64().unwrap();
        assert_eq!(r < 0.0, e["verdict"] != "pass", "{e}");
    }
    let search: Vec<_> = evals.iter().filter(|e| e["phase"] == "search").collect();
    let first = info["search"]["first_failure_after"].as_u64().unwrap() as usize;
    assert!(search[..first].iter().any(|e| e["verdict"] == "fail"));
    // the minimal counterexample: the delay alone, and one step less passes
    let m = &evals[info["minimal"].as_u64().unwrap() as usize];
    assert_eq!(value(m, 1), 0.0, "the wind is shrunk back to nominal: {m}");
    let delay = value(m, 0);
    assert!(delay >= 1.0);
    let finding = info["finding"].as_str().unwrap();
    assert!(
        finding.contains("sensor.delay_steps") && finding.contains("nothing else"),
        "{finding}"
    );
    // the found worlds replay bit for bit
    for (file, idx) in [
        ("minimal.toml", &info["minimal"]),
        ("worst.toml", &info["worst"]),
    ] {
        let e = &evals[idx.as_u64().unwrap() as usize];
        let rd = root.join(format!("replay-{file}"));
        let o = bin()
            .args(["run", "-q"])
            .arg(out.join(file))
            .arg("--out")
            .arg(&rd)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{file}: {}", text(&o));
        let rep: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(rd.join("report.json")).unwrap())
                .unwrap();
        let body = e["clearance_body"].as_str().unwrap();
        assert_eq!(
            rep["clearance"]["bodies"][body]["min_m"].as_f64(),
            e["clearance_min_m"].as_f64(),
            "{file}"
        );
        assert!(
            out.join("runs")
                .join(file.trim_end_matches(".toml"))
                .join("report.html")
                .is_file()
        );
    }
    let o = bin()
        .args(["run", "-q"])
        .arg(out.join("minimal.toml"))
        .arg("--set")
        .arg(format!("sensor.delay_steps={}", delay as i64 - 1))
        .arg("--out")
        .arg(root.join("one-less"))
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "one step less passes: {}",
        text(&o)
    );
    // the page, the plot, the JUnit file
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("FALSIFIED: ") && html.contains("minimal.toml"));
    assert!(
        std::fs::read_to_string(out.join("convergence.svg"))
            .unwrap()
            .contains("<svg")
    );
    let junit = std::fs::read_to_string(out.join("junit.xml")).unwrap();
    assert!(junit.contains("failures=\"1\""), "{junit}");

    // the same seed on one thread: the same search
    let b = root.join("b");
    let o = falsify(&spec, &b, &["--jobs", "1"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert_eq!(
        std::fs::read_to_string(out.join("falsify.jsonl")).unwrap(),
        std::fs::read_to_string(b.join("falsify.jsonl")).unwrap()
    );
    assert_eq!(
        std::fs::read(out.join("minimal.toml")).unwrap(),
        std::fs::read(b.join("minimal.toml")).unwrap()
    );
    // another seed: another search
    let c = root.join("c");
    let o = falsify(&spec, &c, &["--seed", "11"]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", text(&o));
    assert_ne!(
        std::fs::read_to_string(out.join("falsify.jsonl")).unwrap(),
        std::fs::read_to_string(c.join("falsify.jsonl")).unwrap()
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn an_interrupted_search_resumes_from_its_evaluations() {
    let root = tmp("falsify-resume");
    std::fs::create_dir_all(&root).unwrap();
    let spec = fixture("falsify-delay.toml");
    let whole = root.join("whole");
    assert_eq!(
        falsify(&spec, &whole, &["--jobs", "1"]).status.code(),
        Some(1)
    );
    let out = root.join("killed");
    let partial = root.join("killed.partial");
    let killed = common::kill_after_lines(
        &[
            "falsify".as_ref(),
            spec.as_os_str(),
            "--jobs".as_ref(),
            "1".as_ref(),
            "--restart".as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
        ],
        &partial.join("falsify.jsonl.partial"),
        3,
        &out,
    );
    assert!(
        killed,
        "the search always finished before it could be killed"
    );
    // a torn last line
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(partial.join("falsify.jsonl.partial"))
        .unwrap();
    std::io::Write::write_all(&mut f, b"{\"index\": 3, \"phase\": \"sea").unwrap();
    drop(f);
    // without --resume: refused, and nothing is lost
    let o = falsify(&spec, &out, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--resume"), "{}", text(&o));
    assert!(partial.join("falsify.jsonl.partial").is_file());
    let o = falsify(&spec, &out, &["--resume"]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(
        t.contains("resuming") && t.contains("evaluations kept"),
        "{t}"
    );
    assert!(!partial.exists());
    assert_eq!(
        std::fs::read_to_string(out.join("falsify.jsonl")).unwrap(),
        std::fs::read_to_string(whole.join("falsify.jsonl")).unwrap()
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_box_without_failures_is_exit_0() {
    let root = tmp("falsify-pass");
    std::fs::create_dir_all(&root).unwrap();
    let spec = root.join("calm.toml");
    std::fs::write(
        &spec,
        "name = \"calm\"\nbase = \"builtin\"\n[falsify]\nbudget = 8\npopulation = 4\nbaseline = false\n[[parameters]]\npath = \"disturbances.wind_force_n[0]\"\nuniform = [-0.01, 0.01]\n",
    )
    .unwrap();
    let out = root.join("out");
    let o = falsify(&spec, &out, &[]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(0), "{t}");
    assert!(t.starts_with("NOT FALSIFIED"), "{t}");
    assert!(out.join("worst.toml").is_file() && !out.join("minimal.toml").exists());
    assert_eq!(evaluations(&out).len(), 8);
    // --set changes the base world, and the found world carries it
    let set = root.join("set");
    let o = falsify(&spec, &set, &["--set", "mpc.obstacle_method=constraints"]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", text(&o));
    let worst = std::fs::read_to_string(set.join("worst.toml")).unwrap();
    assert!(
        worst.contains("obstacle_method = \"constraints\""),
        "{worst}"
    );
    let o = falsify(
        &spec,
        &root.join("bad-set"),
        &["--set", "mpc.obstacle_method=walls"],
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("--set mpc.obstacle_method"),
        "{}",
        text(&o)
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn bad_specs_are_refused_with_the_field_before_any_run() {
    let root = tmp("falsify-bad");
    std::fs::create_dir_all(&root).unwrap();
    let good = "name = \"b\"\nbase = \"builtin\"\n[falsify]\nbudget = 8\n[[parameters]]\npath = \"disturbances.wind_force_n[0]\"\nuniform = [-0.1, 0.1]\n";
    let cases: &[(&str, &str)] = &[
        (
            &good.replace("uniform = [-0.1, 0.1]", "values = [0.1, 0.2]"),
            "parameters[0]",
        ),
        (&good.replace("uniform = [-0.1, 0.1]", ""), "needs bounds"),
        (
            &good.replace("[-0.1, 0.1]", "[0.3, 0.1]"),
            "parameters[0].uniform",
        ),
        (&good.replace("budget = 8", "budget = 0"), "falsify.budget"),
        (
            &good.replace("budget = 8", "budget = 1000000"),
            "falsify.budget",
        ),
        (
            &good.replace("budget = 8", "objective = \"speed\""),
            "objective",
        ),
        (
            &good.replace("wind_force_n[0]", "wind_force_m[0]"),
            "parameters[0].path",
        ),
        (&good.replace("base = \"builtin\"\n", ""), "base"),
        (
            &good.replace(
                "uniform = [-0.1, 0.1]",
                "range = {start = 0.1, stop = -0.1, step = 0.01}",
            ),
            "parameters[0].range",
        ),
    ];
    for (i, (spec, needle)) in cases.iter().enumerate() {
        let p = root.join(format!("bad{i}.toml"));
        std::fs::write(&p, spec).unwrap();
        let out = root.join(format!("out{i}"));
        let t0 = std::time::Instant::now();
        let o = falsify(&p, &out, &[]);
        let t = text(&o);
        assert_eq!(o.status.code(), Some(2), "case {i}: {t}");
        assert!(t.contains(needle), "case {i}: expected `{needle}` in {t}");
        assert!(
            !t.contains("panicked") && !t.contains("f64") && !t.contains("usize"),
            "{t}"
        );
        assert!(!out.exists(), "case {i}: nothing written");
        let _ = t0;
    }
    let p = root.join("good.toml");
    std::fs::write(&p, good).unwrap();
    let o = falsify(&p, &root.join("o"), &["--budget", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--budget"));
    std::fs::remove_dir_all(&root).unwrap();
}
