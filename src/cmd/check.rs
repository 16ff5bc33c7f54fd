//! `quadpulley check`: a world, sweep or falsification file validated without a run.

use super::out::{emit, outln};
use crate::CliError;
use quadpulley::world::World;
use std::path::PathBuf;

/// Arguments of `check`.
#[derive(clap::Args)]
pub struct CheckArgs {
    /// World or sweep file (TOML).
    world: PathBuf,
    /// Print the world with every default filled in.
    #[arg(long)]
    resolved: bool,
    /// Override a field of the resolved world (worlds only): PATH=VALUE; repeatable.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    sets: Vec<String>,
}

pub fn run(a: CheckArgs) -> Result<(), CliError> {
    let CheckArgs {
        world,
        resolved,
        sets,
    } = a;
    let sets = &sets[..];
    let text = quadpulley::world::read_input(&world).map_err(CliError::World)?;
    // a falsification spec is a sweep file with a `[falsify]` table: checked as the search
    // reads it (bounds, budget), not planned as a sweep
    let is_falsify = toml::from_str::<toml::Table>(&text).is_ok_and(|t| t.contains_key("falsify"));
    if is_falsify {
        let p = quadpulley::sweep::falsify::load(&world, sets).map_err(CliError::World)?;
        if resolved {
            emit(&p.base.resolved_toml())?;
        } else {
            outln!(
                "{}: ok (falsification `{}`, {} parameters, budget {})",
                world.display(),
                p.name,
                p.dims.len(),
                p.spec.budget
            );
        }
        return Ok(());
    }
    if quadpulley::sweep::is_sweep(&text) {
        if !sets.is_empty() {
            return Err(CliError::Input(
                "--set applies to a world; a sweep varies its world with [[parameters]]".into(),
            ));
        }
        let plan = quadpulley::sweep::plan_file(&world).map_err(CliError::World)?;
        if resolved {
            for r in &plan.runs {
                outln!("# run {} {}\n{}", r.index, r.id, r.world.resolved_toml());
            }
        } else {
            outln!(
                "{}: ok (sweep `{}`, {} runs, plan {})",
                world.display(),
                plan.spec.name,
                plan.runs.len(),
                plan.hash
            );
        }
        return Ok(());
    }
    let w = World::from_path(&world).map_err(CliError::World)?;
    let w = quadpulley::sweep::with_overrides(&w, sets).map_err(CliError::World)?;
    if resolved {
        emit(&w.resolved_toml())?;
    } else {
        outln!("{}: ok (world `{}`)", world.display(), w.spec.name);
    }
    Ok(())
}
