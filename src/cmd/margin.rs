//! `quadpulley margin`: the largest value of one parameter at which a world still passes.

use super::load_world;
use super::out::{errln, outln};
use crate::CliError;
use quadpulley::world::World;
use std::path::PathBuf;

/// Arguments of `margin`.
#[derive(clap::Args)]
pub struct MarginArgs {
    /// World file (TOML; default: the built-in world).
    world: Option<PathBuf>,
    /// Dotted path of the parameter in the resolved world, e.g. disturbances.wind_force_n[1].
    #[arg(long)]
    path: String,
    /// A value at which the world passes (default: the world's own value).
    #[arg(long)]
    lo: Option<f64>,
    /// A value at which it fails: the search's other end.
    #[arg(long)]
    hi: f64,
    /// Stop when the bracket is narrower than this (default: (hi - lo) / 256).
    #[arg(long)]
    tol: Option<f64>,
    /// Override fields first: PATH=VALUE; repeatable.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    sets: Vec<String>,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
    /// Fly this controller instead of the built-in planner: a command line (split as a shell
    /// does, run in the current folder) speaking the controller protocol (see docs/controller.md).
    #[arg(long, value_name = "CMD")]
    controller: Option<String>,
}

pub fn run(a: MarginArgs) -> Result<bool, CliError> {
    quadpulley::sweep::margin::check_flags(a.lo, a.hi, a.tol).map_err(CliError::Input)?;
    let w = load_world(a.world.as_ref())?;
    let mut w = quadpulley::sweep::with_overrides(&w, &a.sets).map_err(CliError::World)?;
    super::with_controller(&mut w, a.controller.as_deref())?;
    super::probe_controller(&w)?;
    // the world's own value, and the path checked, before any run
    let current = serde_json::to_value(&w.spec).ok().and_then(|v| {
        let mut cur = &v;
        for part in a.path.split('.') {
            let (name, rest) = part.split_once('[').unwrap_or((part, ""));
            cur = cur.get(name)?;
            for idx in rest.split('[').filter(|x| !x.is_empty()) {
                cur = cur.get(idx.trim_end_matches(']').parse::<usize>().ok()?)?;
            }
        }
        Some((cur.as_f64()?, cur.is_u64() || cur.is_i64()))
    });
    let integer = current.is_some_and(|c| c.1);
    let current = current.map(|c| c.0);
    let lo = match (a.lo, current) {
        (Some(lo), _) => lo,
        (None, Some(c)) => c,
        (None, None) => {
            return Err(CliError::Input(format!(
                "--path {}: not a number of the resolved world; give --lo",
                a.path
            )));
        }
    };
    quadpulley::sweep::with_overrides(
        &w,
        &[quadpulley::sweep::margin::assignment(
            &a.path, a.hi, integer,
        )],
    )
    .map_err(CliError::World)?;
    if !(lo.is_finite() && a.hi.is_finite()) || lo == a.hi {
        return Err(CliError::Input(
            "--lo and --hi must be two different finite numbers".into(),
        ));
    }
    let tol = a.tol.unwrap_or((a.hi - lo).abs() / 256.0);
    if !(tol > 0.0 && tol.is_finite()) {
        return Err(CliError::Input("--tol must be a positive number".into()));
    }
    if ((a.hi - lo).abs() / tol).log2() > 40.0 {
        return Err(CliError::Input(
            "--tol is too small for the bracket (more than 40 bisections)".into(),
        ));
    }
    let mut eval = |w: &World, p: &str, v: f64| {
        let ok = quadpulley::sweep::margin::passes(w, p, v, integer)?;
        errln!("  {p} = {v}: {}", if ok { "pass" } else { "fail" });
        Ok(ok)
    };
    let m = quadpulley::sweep::margin::search(&w, &a.path, lo, a.hi, tol, integer, &mut eval)
        .map_err(CliError::World)?
        .map_err(CliError::Input)?;
    if a.json {
        outln!(
            "{}",
            serde_json::to_string(&m).map_err(|e| CliError::Io(e.to_string()))?
        );
    } else {
        match m.failing {
            Some(f) => outln!(
                "{}: largest passing value {} (it fails at {}; bracket [{}, {}], {} runs)",
                m.path,
                m.passing,
                f,
                m.passing.min(f),
                m.passing.max(f),
                m.probes.len()
            ),
            None => outln!(
                "{}: passes at {} too; no failure found in [{lo}, {}] ({} runs)",
                m.path,
                m.passing,
                a.hi,
                m.probes.len()
            ),
        }
    }
    Ok(true)
}
