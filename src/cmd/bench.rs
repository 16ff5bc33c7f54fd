//! `quadpulley bench`: the planner's closed loop per backend, mode and horizon.

use super::load_world;
use super::out::{emit, errln, outln};
use crate::CliError;
use clap::ValueEnum;
use quadpulley::report;
use quadpulley::world::World;
use std::path::PathBuf;

/// Arguments of `bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// World (default: the built-in paper world).
    #[arg(long)]
    world: Option<PathBuf>,
    /// QP backends.
    #[arg(long, value_delimiter = ',', default_value = "clarabel,riccati")]
    backends: Vec<BackendArg>,
    /// Solver modes.
    #[arg(long, value_delimiter = ',', default_value = "rti,converged")]
    modes: Vec<ModeArg>,
    /// Obstacle handling: the paper's potential, constraints on the true shapes, or both.
    #[arg(long, value_delimiter = ',', default_value = "potential,constraints")]
    methods: Vec<MethodArg>,
    /// Horizons N (the world's dt is kept).
    #[arg(long, value_delimiter = ',', default_value = "30,60,120")]
    horizons: Vec<usize>,
    /// Simulated seconds per case (default: the world's t_final).
    #[arg(long)]
    duration: Option<f64>,
    /// Print {"cases": [...]} as JSON instead of the table.
    #[arg(long)]
    json: bool,
    /// Compute the stage sensitivities on two threads.
    #[arg(long)]
    parallel_sensitivities: bool,
    /// Override a field of the resolved world: PATH=VALUE; repeatable.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    sets: Vec<String>,
    /// Fly this controller instead of the built-in planner: a command line (split as a shell
    /// does, run in the current folder) speaking the controller protocol (see docs/controller.md).
    #[arg(long, value_name = "CMD")]
    controller: Option<String>,
}

pub fn run(a: BenchArgs) -> Result<(), CliError> {
    use quadpulley::world::{QpBackend, SolverMode};
    let BenchArgs {
        world,
        backends,
        modes,
        methods,
        horizons,
        duration,
        json,
        parallel_sensitivities,
        sets,
        controller,
    } = a;
    let w = load_world(world.as_ref())?;
    let mut w = quadpulley::sweep::with_overrides(&w, &sets).map_err(CliError::World)?;
    w.spec.mpc.parallel_sensitivities |= parallel_sensitivities;
    super::with_controller(&mut w, controller.as_deref())?;
    if horizons.contains(&0) {
        return Err(CliError::Input(
            "--horizons: every horizon must be at least 1".into(),
        ));
    }
    if duration.is_some_and(|d| !(d > 0.0 && d.is_finite())) {
        return Err(CliError::Input(
            "--duration must be a positive number of seconds".into(),
        ));
    }
    // every case under the same limits as a world file
    for &n in &horizons {
        let mut spec = w.spec.clone();
        spec.mpc.horizon = n;
        if let Some(d) = duration {
            spec.simulation.t_final = d;
        }
        World::from_spec(spec, "", &w.source).map_err(|e| {
            CliError::Input(format!(
                "--horizons {n}{}: {}: {}",
                duration.map_or(String::new(), |d| format!(" with --duration {d}")),
                e.field,
                e.message
            ))
        })?;
    }
    let mut cases = Vec::new();
    for &me in &methods {
        let method = match me {
            MethodArg::Potential => quadpulley::world::ObstacleMethod::Potential,
            MethodArg::Constraints => quadpulley::world::ObstacleMethod::Constraints,
            MethodArg::Both => quadpulley::world::ObstacleMethod::Both,
        };
        for &b in &backends {
            for &m in &modes {
                for &n in &horizons {
                    let backend = match b {
                        BackendArg::Clarabel => QpBackend::Clarabel,
                        BackendArg::Riccati => QpBackend::Riccati,
                    };
                    let mode = match m {
                        ModeArg::Rti => SolverMode::Rti,
                        ModeArg::Converged => SolverMode::Converged,
                    };
                    if !json {
                        errln!("bench: {method:?} {backend:?} {mode:?} N = {n} ...");
                    }
                    cases.push(quadpulley::bench::run_case(
                        &w, method, backend, mode, n, duration,
                    ));
                }
            }
        }
    }
    if json {
        outln!(
            "{}",
            serde_json::json!({ "world": w.spec.name, "versions": report::versions(), "cases": cases })
        );
    } else {
        emit(&quadpulley::bench::table(&cases))?;
    }
    Ok(())
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendArg {
    Clarabel,
    Riccati,
}

#[derive(Clone, Copy, ValueEnum)]
enum MethodArg {
    Potential,
    Constraints,
    Both,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    Rti,
    Converged,
}
