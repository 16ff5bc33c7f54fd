//! Shards and output folders are untrusted input (they travel between machines as CI
//! artifacts): names read from them, markers, verdicts and summary targets.

mod common;
use common::{bin, fixture, snapshot, tmp};
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Output;

fn os(s: &str) -> &OsStr {
    OsStr::new(s)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn quad(args: &[&OsStr]) -> Output {
    bin().args(args).output().unwrap()
}

/// A fresh folder for one test.
fn root(name: &str) -> PathBuf {
    let r = tmp(name);
    std::fs::create_dir_all(&r).unwrap();
    r
}

/// Asserts exit 2 with every one of `needles` in the message.
fn assert_refused(o: &Output, needles: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    for n in needles {
        assert!(e.contains(n), "no {n:?} in: {e}");
    }
}

/// `sweep-failing.toml` (two short hovers, one failing) as one shard in `dir`.
fn failing_shard(dir: &Path) {
    let o = quad(&[
        os("sweep"),
        fixture("sweep-failing.toml").as_os_str(),
        os("--out"),
        dir.as_os_str(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
}

fn merge(shards: &[&Path], out: &Path, extra: &[&OsStr]) -> Output {
    let mut args: Vec<&OsStr> = vec![os("merge")];
    args.extend(shards.iter().map(|s| s.as_os_str()));
    args.extend([os("--out"), out.as_os_str()]);
    args.extend(extra);
    quad(&args)
}

/// Replaces `from` by `to` in a text file.
fn edit(path: &Path, from: &str, to: &str) {
    let t = std::fs::read_to_string(path).unwrap();
    assert!(t.contains(from), "{}: no {from:?}", path.display());
    std::fs::write(path, t.replace(from, to)).unwrap();
}

/// A quick run of `short-hover.toml` into `out`.
fn run_into(out: &Path) -> Output {
    quad(&[
        os("run"),
        fixture("short-hover.toml").as_os_str(),
        os("-q"),
        os("--out"),
        out.as_os_str(),
    ])
}

#[test]
fn merge_refuses_run_ids_that_are_paths_and_copies_nothing_onto_itself() {
    let r = root("trust-ids");
    let shard = r.join("s");
    failing_shard(&shard);
    // the user's folder beside the shard, which `s/runs/../../docs` names
    let docs = r.join("docs");
    std::fs::create_dir_all(&docs).unwrap();
    std::fs::write(docs.join("thesis.txt"), "four years").unwrap();
    std::fs::write(docs.join("report.json"), "{\"mine\": true}").unwrap();
    let lines = std::fs::read_to_string(shard.join("runs.jsonl")).unwrap();
    let first: serde_json::Value = serde_json::from_str(lines.lines().next().unwrap()).unwrap();
    let id = first["id"].as_str().unwrap().to_string();
    for f in ["shard.json", "runs.jsonl"] {
        edit(&shard.join(f), &id, "../../docs");
    }
    let out = r.join("merged");
    let o = merge(&[&shard], &out, &[]);
    assert_refused(&o, &["shard.json", "../../docs", "run ID"]);
    assert_eq!(
        std::fs::read_to_string(docs.join("thesis.txt")).unwrap(),
        "four years"
    );
    assert_eq!(
        std::fs::read_to_string(docs.join("report.json")).unwrap(),
        "{\"mine\": true}"
    );
    assert!(!out.exists());
    // an ID of the right form but not of the plan: the plan hash no longer fits
    for f in ["shard.json", "runs.jsonl"] {
        edit(&shard.join(f), "../../docs", "0123456789abcdef");
    }
    assert_refused(&merge(&[&shard], &out, &[]), &["plan_ids", "plan_hash"]);
    std::fs::remove_dir_all(&r).unwrap();
}

#[test]
fn a_marker_listing_files_outside_its_folder_is_refused_and_deletes_nothing() {
    let r = root("trust-marker");
    let out = r.join("out");
    let o = run_into(&out);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let victim = r.join("victim.txt");
    let absolute = r.join("absolute.txt");
    std::fs::write(&victim, "keep").unwrap();
    std::fs::write(&absolute, "keep").unwrap();
    // a link inside the folder to a folder outside it, listed before the link itself
    let elsewhere = r.join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    std::fs::write(elsewhere.join("x"), "keep").unwrap();
    std::os::unix::fs::symlink(&elsewhere, out.join("link")).unwrap();
    let marker_path = out.join(".quadpulley-output.json");
    let good = std::fs::read_to_string(&marker_path).unwrap();
    for bad in [
        "../victim.txt".to_string(),
        absolute.display().to_string(),
        "link/x".to_string(),
    ] {
        let mut m: serde_json::Value = serde_json::from_str(&good).unwrap();
        let files = m["files"].as_array_mut().unwrap();
        files.insert(0, bad.clone().into());
        files.push("link".into());
        std::fs::write(&marker_path, serde_json::to_string(&m).unwrap()).unwrap();
        let o = run_into(&out);
        assert_refused(&o, &[".quadpulley-output.json", "corrupt marker", &bad]);
        for f in [&victim, &absolute, &elsewhere.join("x")] {
            assert_eq!(std::fs::read_to_string(f).unwrap(), "keep", "{bad}");
        }
        assert!(out.join("report.json").is_file());
    }
    std::fs::remove_dir_all(&r).unwrap();
}

#[test]
fn a_summary_that_is_an_input_or_inside_an_input_or_the_output_is_refused() {
    let r = root("trust-summary");
    // the sweep file itself
    for f in ["sweep-small.toml", "short-hover.toml"] {
        std::fs::copy(fixture(f), r.join(f)).unwrap();
    }
    let spec = r.join("sweep-small.toml");
    let before = std::fs::read(&spec).unwrap();
    let out = r.join("out");
    let o = quad(&[
        os("sweep"),
        spec.as_os_str(),
        os("--summary"),
        spec.as_os_str(),
        os("--out"),
        out.as_os_str(),
    ]);
    assert_refused(&o, &["--summary", "input"]);
    assert_eq!(std::fs::read(&spec).unwrap(), before);
    assert!(!out.exists());
    // a file of an input shard, and a file inside the merge's output folder
    let shard = r.join("s1");
    failing_shard(&shard);
    let jsonl = shard.join("runs.jsonl");
    let lines = std::fs::read(&jsonl).unwrap();
    let merged = r.join("merged");
    assert_refused(
        &merge(&[&shard], &merged, &[os("--summary"), jsonl.as_os_str()]),
        &["--summary", "inside the input"],
    );
    assert_eq!(std::fs::read(&jsonl).unwrap(), lines);
    assert_eq!(merge(&[&shard], &merged, &[]).status.code(), Some(1));
    let inside = merged.join("summary.md");
    assert_refused(
        &merge(&[&shard], &merged, &[os("--summary"), inside.as_os_str()]),
        &["--summary", "inside the output folder"],
    );
    assert!(!inside.exists());
    std::fs::remove_dir_all(&r).unwrap();
}

#[test]
fn a_user_folder_named_like_a_dead_staging_folder_is_left_alone() {
    let r = root("trust-stale");
    // the old naming, and the new one, for a process that does not exist: no staging marker
    let lookalikes = [
        r.join(".out.quadpulley-run-999999-1"),
        r.join(".qp-run-999999-0-00000000"),
    ];
    for d in &lookalikes {
        std::fs::create_dir_all(d).unwrap();
        std::fs::write(d.join("keep.txt"), "mine").unwrap();
    }
    let o = run_into(&r.join("out"));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    for d in &lookalikes {
        assert_eq!(
            std::fs::read_to_string(d.join("keep.txt")).unwrap(),
            "mine",
            "{}",
            d.display()
        );
    }
    std::fs::remove_dir_all(&r).unwrap();
}

#[test]
fn merge_refuses_run_lines_that_disagree_with_their_reports() {
    let r = root("trust-verdicts");
    let shard = r.join("s");
    failing_shard(&shard);
    let jsonl = shard.join("runs.jsonl");
    let text = std::fs::read_to_string(&jsonl).unwrap();
    let out = r.join("merged");
    // unedited: the gate fails, as the runs' reports say
    let o = merge(&[&shard], &out, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let fail_id = text
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .find(|v| v["verdict"] == "fail")
        .unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let shown = shard.display().to_string();
    // a failing run claimed to pass
    let passing: String = text
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["verdict"] = "pass".into();
            v["failed_checks"] = serde_json::json!([]);
            v["reasons"] = serde_json::json!([]);
            serde_json::to_string(&v).unwrap() + "\n"
        })
        .collect();
    std::fs::write(&jsonl, &passing).unwrap();
    let merged2 = r.join("merged2");
    let o = merge(&[&shard], &merged2, &[]);
    assert_refused(&o, &[&shown, &fail_id, "`verdict`"]);
    assert!(!merged2.exists());
    // an edited metric of an honest verdict
    for (field, value) in [
        ("min_tension_n", serde_json::json!(99.0)),
        ("collisions", serde_json::json!(3)),
    ] {
        let edited: String = text
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                if v["id"] == fail_id.as_str() {
                    v["metrics"][field] = value.clone();
                }
                serde_json::to_string(&v).unwrap() + "\n"
            })
            .collect();
        std::fs::write(&jsonl, &edited).unwrap();
        assert_refused(
            &merge(&[&shard], &merged2, &[]),
            &[&shown, &fail_id, &format!("metrics.{field}")],
        );
    }
    // a pass or fail line needs its report
    std::fs::write(&jsonl, &text).unwrap();
    std::fs::remove_file(shard.join("runs").join(&fail_id).join("report.json")).unwrap();
    assert_refused(
        &merge(&[&shard], &merged2, &[]),
        &[&fail_id, "no report.json"],
    );
    assert!(!merged2.exists());
    std::fs::remove_dir_all(&r).unwrap();
}

#[test]
fn restart_discards_a_killed_sweep_that_finished_runs() {
    let r = root("trust-restart");
    let out = r.join("out");
    let partial = r.join("out.partial");
    let spec = fixture("sweep-resume.toml");
    let killed = common::kill_sweep_after_lines(&spec, &out, 1);
    assert!(
        killed,
        "the sweep always finished before it could be killed"
    );
    // a finished run's page folder is there, every file of it
    let pages: Vec<PathBuf> = std::fs::read_dir(partial.join("runs"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("report.html").is_file())
        .collect();
    assert!(!pages.is_empty());
    assert!(
        pages
            .iter()
            .all(|p| p.join("side_view.svg").is_file() && p.join("thumb.svg").is_file())
    );
    // another plan into the same folder, discarding the unfinished one
    let o = quad(&[
        os("sweep"),
        fixture("sweep-small.toml").as_os_str(),
        os("--restart"),
        os("--out"),
        out.as_os_str(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(!partial.exists());
    assert_eq!(
        std::fs::read_to_string(out.join("runs.jsonl"))
            .unwrap()
            .lines()
            .count(),
        4
    );
    std::fs::remove_dir_all(&r).unwrap();
}

#[test]
fn an_out_name_of_250_bytes_works() {
    let r = root("trust-long");
    let out = r.join("a".repeat(250));
    for _ in 0..2 {
        // new, then replacing our own outputs
        let o = run_into(&out);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        assert!(out.join("report.json").is_file());
    }
    let sweep = r.join("b".repeat(250));
    let o = quad(&[
        os("sweep"),
        fixture("sweep-failing.toml").as_os_str(),
        os("--out"),
        sweep.as_os_str(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(sweep.join("shard.json").is_file());
    let merged = r.join("c".repeat(250));
    assert_eq!(merge(&[&sweep], &merged, &[]).status.code(), Some(1));
    assert!(merged.join("runs.jsonl").is_file());
    // only the outputs are left: no staging or unfinished folder
    let mut left: Vec<String> = std::fs::read_dir(&r)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(left.len(), 3, "{left:?}");
    std::fs::remove_dir_all(&r).unwrap();
}

#[test]
fn shard_json_errors_name_the_field_in_the_users_words() {
    let r = root("trust-shard-words");
    let shard = r.join("s");
    failing_shard(&shard);
    let p = shard.join("shard.json");
    let good = std::fs::read_to_string(&p).unwrap();
    let out = r.join("merged");
    for (field, value, words) in [
        ("seed", serde_json::json!("x"), "whole number"),
        ("shard", serde_json::json!([1.5, 2]), "whole numbers"),
        ("plan_ids", serde_json::json!("all"), "list of run IDs"),
        ("sweep", serde_json::json!(3), "text"),
    ] {
        let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
        v[field] = value;
        std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
        let o = merge(&[&shard], &out, &[]);
        assert_refused(&o, &["shard.json", &format!("`{field}`"), words]);
        let e = stderr(&o);
        for rust in [
            "u64",
            "usize",
            "invalid type",
            "expected struct",
            "sequence",
        ] {
            assert!(!e.contains(rust), "{e}");
        }
    }
    std::fs::remove_dir_all(&r).unwrap();
}

/// Shard files mutated at random, as a corrupted or hostile CI artifact would be.
mod fuzzed_shards {
    use super::*;
    use proptest::prelude::*;

    /// A mutation of one of a shard's own files: a byte changed, a cut, text spliced in.
    #[derive(Clone, Debug)]
    enum Mutation {
        Byte(usize, u8),
        Cut(usize),
        Splice(usize, String),
    }

    fn mutation() -> impl Strategy<Value = Mutation> {
        let hostile = prop_oneof![
            Just("../".to_string()),
            Just("/etc/passwd".to_string()),
            Just("\"pass\"".to_string()),
            Just("\"fail\"".to_string()),
            Just("18446744073709551615".to_string()),
            Just("-1".to_string()),
            Just("1e400".to_string()),
            Just("null".to_string()),
            Just("[]".to_string()),
            Just("{}".to_string()),
            Just("\u{0}".to_string()),
            Just("\n".to_string()),
            "[a-z0-9./\"{}:,\\[\\]]{1,12}",
        ];
        prop_oneof![
            (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Byte(i, b)),
            any::<usize>().prop_map(Mutation::Cut),
            (any::<usize>(), hostile).prop_map(|(i, s)| Mutation::Splice(i, s)),
        ]
    }

    fn apply(path: &Path, m: &Mutation) {
        let mut b = std::fs::read(path).unwrap();
        if b.is_empty() {
            return;
        }
        match m {
            Mutation::Byte(i, v) => {
                let n = b.len();
                b[i % n] = *v;
            }
            Mutation::Cut(i) => b.truncate(i % b.len()),
            Mutation::Splice(i, s) => {
                let at = i % b.len();
                b.splice(at..at, s.bytes());
            }
        }
        std::fs::write(path, b).unwrap();
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 40, failure_persistence: None, ..ProptestConfig::default() })]
        #[test]
        fn merge_of_a_corrupted_shard_refuses_or_merges_and_touches_nothing_else(
            edits in proptest::collection::vec((0usize..3, mutation()), 1..4)
        ) {
            let r = root("fuzz-shard");
            let pristine = r.join("pristine");
            failing_shard(&pristine);
            // a user's file beside the shard and the output, which nothing may touch
            let user = r.join("docs");
            std::fs::create_dir_all(&user).unwrap();
            std::fs::write(user.join("thesis.txt"), "mine").unwrap();
            let shard = r.join("s");
            std::fs::rename(&pristine, &shard).unwrap();
            let files = ["shard.json", "runs.jsonl", ".quadpulley-output.json"];
            for (f, m) in &edits {
                apply(&shard.join(files[*f]), m);
            }
            let before_user = snapshot(&user);
            let before_shard = snapshot(&shard);
            let out = r.join("merged");
            let o = merge(&[&shard], &out, &[]);
            let e = stderr(&o);
            prop_assert!(matches!(o.status.code(), Some(1) | Some(2)), "exit {:?}: {e}", o.status.code());
            prop_assert!(!e.contains("panicked") && !e.contains("internal error"), "{e}");
            // the gate of a failing sweep never becomes a pass, whatever was edited
            prop_assert!(!String::from_utf8_lossy(&o.stdout).contains("PASS"), "{:?}", edits);
            if o.status.code() == Some(2) {
                prop_assert!(!out.exists(), "a refused merge wrote {}", out.display());
            }
            prop_assert_eq!(snapshot(&user), before_user);
            prop_assert_eq!(snapshot(&shard), before_shard);
            // nothing else appeared beside them
            let names: Vec<String> = std::fs::read_dir(&r).unwrap().flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned()).collect();
            prop_assert!(names.iter().all(|n| ["docs", "s", "merged"].contains(&n.as_str())), "{names:?}");
            std::fs::remove_dir_all(&r).unwrap();
        }
    }
}
