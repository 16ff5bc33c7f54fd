//! `quadpulley run`: the closed loop of one world.

use super::load_world;
use super::out::{coloured, emit, outln};
use crate::CliError;
use clap::ValueEnum;
use quadpulley::world::{PlantKind, World};
use quadpulley::{report, sim};
use std::path::PathBuf;

/// Arguments of `run`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// World file (TOML).
    world: Option<PathBuf>,
    /// Take the world from a sweep's plan (with --id).
    #[arg(long, conflicts_with = "world", requires = "id")]
    from_sweep: Option<PathBuf>,
    /// Run ID in the sweep's plan (see `quadpulley plan`).
    #[arg(long, requires = "from_sweep")]
    id: Option<String>,
    /// Output folder (default: out/<world name>/).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Plant to simulate (overrides the world's `simulation.plant`).
    #[arg(long, value_enum)]
    plant: Option<PlantArg>,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
    /// Override a field of the resolved world: PATH=VALUE (dotted path as in sweeps, the
    /// value in TOML syntax, e.g. mpc.obstacle_method=constraints); repeatable.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    sets: Vec<String>,
    /// Fly this controller instead of the built-in planner: a command line (split as a shell
    /// does, run in the current folder) speaking the controller protocol (see docs/controller.md).
    #[arg(long, value_name = "CMD")]
    controller: Option<String>,
}

#[derive(Clone, Copy, ValueEnum)]
enum PlantArg {
    /// The analytic model (RK4 at the world's physics step).
    Model,
    /// The rapier multibody simulation.
    Rapier,
}

/// Runs a world; `Ok(true)` when the gate passed.
pub fn run(a: RunArgs) -> Result<bool, CliError> {
    let RunArgs {
        world,
        from_sweep,
        id,
        out,
        plant,
        quiet,
        sets,
        controller,
    } = a;
    let from_sweep = from_sweep.zip(id);
    let sets = &sets[..];
    let mut w = match &from_sweep {
        Some((sweep, id)) => {
            let plan = quadpulley::sweep::plan_file(sweep).map_err(CliError::World)?;
            plan.run(id).map(|r| r.world.clone()).ok_or_else(|| {
                CliError::Input(format!(
                    "{}: no run with ID {id} in the plan (see `quadpulley plan`)",
                    sweep.display()
                ))
            })?
        }
        None => load_world(world.as_ref())?,
    };
    match plant {
        Some(PlantArg::Model) => w.spec.simulation.plant = PlantKind::Model,
        Some(PlantArg::Rapier) => w.spec.simulation.plant = PlantKind::Rapier,
        None => {}
    }
    // the override must satisfy the same checks as the file
    let text = world.as_ref().map_or_else(
        || quadpulley::world::DEFAULT_WORLD.to_string(),
        |p| quadpulley::world::read_input(p).unwrap_or_default(),
    );
    let w = World::from_spec(w.spec, &text, &w.source).map_err(CliError::World)?;
    let mut w = quadpulley::sweep::with_overrides(&w, sets).map_err(CliError::World)?;
    super::with_controller(&mut w, controller.as_deref())?;
    let dir = out.unwrap_or_else(|| PathBuf::from("out").join(&w.spec.name));
    let inputs: Vec<&std::path::Path> = world
        .iter()
        .chain(from_sweep.as_ref().map(|(s, _)| s))
        .map(|p| p.as_path())
        .collect();
    report::output::check_target(&dir, "run", &inputs).map_err(CliError::Io)?;
    let stage = report::output::Staging::new(&dir, "run", None).map_err(CliError::Io)?;
    // an external controller starts before the run (exit 2 if it cannot), its stderr logged
    // into the outputs, and is told the verdict at the end
    let mut ext = match &w.spec.controller {
        Some(_) => Some(
            quadpulley::controller::external::External::start(&w, Some(stage.path()))
                .map(|mut e| {
                    e.log_shown = Some(dir.join(quadpulley::controller::external::LOG_FILE));
                    e
                })
                .map_err(CliError::Input)?,
        ),
        None => None,
    };
    let result = match ext.as_mut() {
        Some(e) => sim::run_with(&w, sim::plant(&w).as_mut(), e),
        None => sim::simulate(&w),
    };
    let rep = report::build(&w, &result);
    if let Some(mut e) = ext {
        use quadpulley::controller::Controller;
        e.finish(
            &serde_json::json!({ "outcome": result.outcome, "verdict": rep.verdict.as_str() }),
        );
    }
    report::write_outputs(stage.path(), &w, &result, &rep)
        .map_err(|e| CliError::Io(format!("{}: cannot write the outputs: {e}", dir.display())))?;
    stage.commit(&[]).map_err(CliError::Io)?;
    if !quiet {
        emit(&coloured(
            &report::summary(&w, &result, &rep),
            rep.verdict.accepted(),
        ))?;
        outln!("outputs in {}", dir.display());
    }
    if let Some(why) = result.outcome.failure() {
        return Err(CliError::Numerical(format!(
            "{why} (report written to {})",
            dir.display()
        )));
    }
    // an expected failure (`expect = "fail"`) is what the world asked for: exit 0
    Ok(rep.verdict.accepted())
}
