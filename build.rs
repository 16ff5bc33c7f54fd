//! Records the versions of the engines the binary links, read from Cargo.lock, for the reports.
use std::{env, fs, path::Path};

fn main() {
    let dir = env::var("CARGO_MANIFEST_DIR").unwrap_or_default();
    let lock = Path::new(&dir).join("Cargo.lock");
    println!("cargo:rerun-if-changed=Cargo.lock");
    let text = fs::read_to_string(&lock).unwrap_or_default();
    let mut found = Vec::new();
    for name in [
        "clarabel",
        "cmaes",
        "num-dual",
        "nalgebra",
        "rapier3d-f64",
        "parry3d-f64",
    ] {
        let key = format!("name = \"{name}\"\nversion = \"");
        // the last entry of a name: Cargo.lock lists versions in ascending order, and ours is
        // the newest (cmaes brings an older nalgebra of its own)
        if let Some(i) = text.rfind(&key) {
            let rest = &text[i + key.len()..];
            if let Some(j) = rest.find('"') {
                found.push(format!("{name}={}", &rest[..j]));
            }
        }
    }
    println!(
        "cargo:rustc-env=QUADPULLEY_DEP_VERSIONS={}",
        found.join(",")
    );
    let rustc = env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let v = std::process::Command::new(rustc)
        .arg("--version")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .unwrap_or_default();
    println!("cargo:rustc-env=QUADPULLEY_RUSTC={}", v.trim());
}
