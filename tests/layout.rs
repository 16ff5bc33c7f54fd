//! The arrows of the data flow point one way: a stage uses the stages below it, never one
//! above (model -> world -> ocp -> solver -> controller -> sim -> report -> sweep -> bench; the model is the
//! math and knows no files, the world files build its parameters), so a reader
//! finds the owner of a concept from the file tree and a type two stages share lives in the
//! lower one.

use std::path::Path;

const STAGES: [&str; 10] = [
    "provenance",
    "model",
    "world",
    "ocp",
    "solver",
    "controller",
    "sim",
    "report",
    "sweep",
    "bench",
];

fn files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn no_stage_uses_a_stage_above_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut wrong = Vec::new();
    for (i, stage) in STAGES.iter().enumerate() {
        let mut fs = Vec::new();
        let dir = src.join(stage);
        if dir.is_dir() {
            files(&dir, &mut fs);
        } else {
            fs.push(src.join(format!("{stage}.rs")));
        }
        for f in fs {
            let text = std::fs::read_to_string(&f).unwrap();
            for above in &STAGES[i + 1..] {
                for pat in [
                    format!("crate::{above}::"),
                    format!("crate::{above}}}"),
                    format!("crate::{above};"),
                ] {
                    if text.contains(&pat) {
                        wrong.push(format!(
                            "{} uses {above}",
                            f.strip_prefix(&src).unwrap().display()
                        ));
                    }
                }
            }
        }
    }
    wrong.dedup();
    assert!(wrong.is_empty(), "arrows pointing up: {wrong:?}");
}
