//! Helpers shared by the integration tests that drive the binary.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// The `quadpulley` binary under test.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_quadpulley"))
}

/// A file of `tests/fixtures/`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// A fresh (removed if present) temporary path, unique to this test process.
pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("quadpulley-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Starts `args` up to five times and SIGKILLs it once `file` holds `lines` lines; true when a
/// kill came before the command finished (`out`, its output folder, does not exist then).
pub fn kill_after_lines(args: &[&std::ffi::OsStr], file: &Path, lines: usize, out: &Path) -> bool {
    for _attempt in 0..5 {
        let mut child = bin()
            .args(args)
            .stderr(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let t0 = std::time::Instant::now();
        loop {
            let n = std::fs::read_to_string(file).map_or(0, |t| t.lines().count());
            if n >= lines || t0.elapsed().as_secs() > 60 {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        if !out.exists() {
            return true;
        }
        std::fs::remove_dir_all(out).unwrap();
    }
    false
}

/// Says loudly that a test skipped and why: on standard error past the test harness's capture
/// (so `cargo test` shows it), and as a line of `target/tmp/skipped-tests.txt`, which `.ci/run`
/// prints at the end.
pub fn skip(test: &str, why: &str) {
    use std::io::Write;
    let line = format!("SKIPPED {test}: {why}\n");
    let _ = std::io::stderr().write_all(line.as_bytes());
    let list = Path::new(env!("CARGO_TARGET_TMPDIR")).join("skipped-tests.txt");
    if let Ok(mut f) = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(list)
    {
        let _ = f.write_all(line.as_bytes());
    }
}

/// Every file under `d` (its path and contents), sorted: a tree to compare before and after.
/// A folder that does not exist is empty.
pub fn snapshot(d: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    fn walk(d: &Path, v: &mut Vec<(PathBuf, Vec<u8>)>) {
        for e in std::fs::read_dir(d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, v);
            } else {
                v.push((p.clone(), std::fs::read(&p).unwrap_or_default()));
            }
        }
    }
    let mut v = Vec::new();
    walk(d, &mut v);
    v.sort();
    v
}

/// `sweep SPEC --jobs 1 --out OUT`, killed once its unfinished folder holds `lines` run lines
/// (see [`kill_after_lines`]).
pub fn kill_sweep_after_lines(spec: &Path, out: &Path, lines: usize) -> bool {
    let partial = out.with_file_name(format!(
        "{}.partial",
        out.file_name().unwrap().to_string_lossy()
    ));
    kill_after_lines(
        &[
            "sweep".as_ref(),
            spec.as_os_str(),
            "--jobs".as_ref(),
            "1".as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
        ],
        &partial.join("runs.jsonl.partial"),
        lines,
        out,
    )
}

/// `quadpulley falsify SPEC --out OUT EXTRA...`.
pub fn falsify(spec: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    bin()
        .arg("falsify")
        .arg(spec)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

/// A shipped world of `worlds/` with `--set` overrides.
pub fn world(name: &str, sets: &[&str]) -> quadpulley::world::World {
    let w = quadpulley::world::World::from_path(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("worlds")
            .join(name),
    )
    .unwrap();
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    quadpulley::sweep::with_overrides(&w, &sets).unwrap()
}
