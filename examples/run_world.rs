//! Runs a world from Rust and prints its verdict and checks, as `quadpulley run` does without
//! writing outputs: `cargo run --release --example run_world -- [WORLD.toml]` (default: the
//! built-in paper Fig. 2 world). Exit 0 when the gate accepts the run, 1 when it fails.

use quadpulley::{report, sim, world::World};

fn main() -> std::process::ExitCode {
    let w = match std::env::args_os().nth(1) {
        Some(path) => match World::from_path(std::path::Path::new(&path)) {
            Ok(w) => w,
            Err(e) => {
                eprintln!("{e}");
                return std::process::ExitCode::from(2);
            }
        },
        None => World::default_world(),
    };
    let result = sim::simulate(&w);
    let rep = report::build(&w, &result);
    println!("{}: {}", w.spec.name, rep.verdict.as_str());
    for c in &rep.checks {
        println!(
            "  {:<24} {}",
            c.name,
            if c.passed { "ok" } else { "FAILED" }
        );
    }
    std::process::ExitCode::from(if rep.verdict.accepted() { 0 } else { 1 })
}
