//! Hostile inputs of issue 20 that the command line itself handles: a falsification budget
//! that cannot hold one population, the model's standard input, and panics. (Files from
//! elsewhere, shards and markers, are in `trust_outputs.rs`; world text and `--set` in
//! `trust_inputs.rs`.)

mod common;

use common::{bin, falsify, fixture, tmp};
use std::io::Write;
use std::path::Path;
use std::process::{Output, Stdio};

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_budget_below_one_population_is_refused_not_a_quiet_pass() {
    let root = tmp("hostile-budget");
    let paper = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/falsify/paper-fig2.toml");
    // the spec's six parameters make a first population of 4 + floor(3 ln 6) = 9
    let o = falsify(&paper, &root.join("a"), &["--budget", "8"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("--budget") && e.contains("the smallest budget is 9"),
        "{e}"
    );
    assert!(!String::from_utf8_lossy(&o.stdout).contains("NOT FALSIFIED"));
    // a spec of population 4 without the random baseline: budget 1 used to panic (exit 101),
    // and so did its --resume
    let spec = fixture("falsify-delay.toml");
    for extra in [&["--budget", "1"][..], &["--budget", "1", "--resume"]] {
        let o = falsify(&spec, &root.join("b"), extra);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {e}");
        assert!(e.contains("the smallest budget is 4"), "{e}");
        assert!(!e.contains("panicked"), "{e}");
    }
    // the same limit in the spec's own field
    std::fs::create_dir_all(&root).unwrap();
    let text = std::fs::read_to_string(&spec)
        .unwrap()
        .replace("budget = 16", "budget = 3");
    let small = root.join("small.toml");
    std::fs::write(&small, text).unwrap();
    let o = falsify(&small, &root.join("c"), &[]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("falsify.budget") && e.contains("smallest budget is 4"),
        "{e}"
    );
    assert!(!root.join("a").exists() && !root.join("b").exists() && !root.join("c").exists());
    let _ = std::fs::remove_dir_all(&root);
}

fn model(input: &[u8]) -> Output {
    let mut c = bin()
        .arg("model")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = c.stdin.take().unwrap();
    let data = input.to_vec();
    // the child may stop reading early (that is the point): a broken pipe here is expected
    let writer = std::thread::spawn(move || {
        let _ = stdin.write_all(&data);
    });
    let o = c.wait_with_output().unwrap();
    writer.join().unwrap();
    o
}

#[test]
fn the_model_s_input_is_read_in_bounded_lines_and_judged_in_words() {
    // 8 MB without a newline: refused after 64 KiB, not buffered whole
    let o = model(&vec![b'0'; 8 << 20]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("stdin:1: a line is longer than 65536 bytes"),
        "{e}"
    );
    // wrong values are named by field, in words, never by a Rust type
    let cases: [(&str, &str); 4] = [
        (
            r#"{"x": ["a"], "u": []}"#,
            "`x` must be a list of 20 numbers, got 1",
        ),
        (r#"{"x": 3, "u": []}"#, "`x` must be a list of 20 numbers"),
        (r#"{"x": [], "w": []}"#, "unknown field `w`"),
        (r#"[1, 2, 3]"#, "must be a JSON object"),
    ];
    for (line, want) in cases {
        let o = model(format!("{line}\n").as_bytes());
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{line}: {e}");
        assert!(e.contains(want), "{line}: {e}");
        for rust in ["f64", "usize", "expected", "invalid type"] {
            assert!(!e.contains(rust), "{line}: a Rust type in {e}");
        }
    }
    // a good line still gets its answer, and the next bad line its own line number
    let good = format!(
        "{{\"x\": {:?}, \"u\": [1.0, 0.0, 0.0, 0.0, 0.0]}}\n",
        [
            0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            0.0, 1.0, 0.0
        ]
    );
    let o = model(format!("{good}\n{{\"x\": [\"a\"], \"u\": []}}\n").as_bytes());
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.lines().next().is_some_and(|l| l.contains("x_next")),
        "{out}"
    );
    assert!(
        stderr(&o).contains("stdin:3: `x[0]` must be a finite number")
            || stderr(&o).contains("stdin:3: `x` must be a list"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn check_reads_a_falsification_spec_as_the_search_does() {
    // planned as a sweep, its `uniform` bounds drew fractions for an integer field and failed
    for spec in [
        Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/falsify/paper-fig2.toml"),
        fixture("falsify-delay.toml"),
    ] {
        let o = bin().arg("check").arg(&spec).output().unwrap();
        let out = String::from_utf8_lossy(&o.stdout);
        assert_eq!(
            o.status.code(),
            Some(0),
            "{}: {}",
            spec.display(),
            stderr(&o)
        );
        assert!(out.contains("ok (falsification"), "{out}");
    }
}
