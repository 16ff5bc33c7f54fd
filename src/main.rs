//! The `quadpulley` command line. Errors map to exit codes in one place ([`CliError::code`]):
//! 0 pass, 1 gate failed, 2 usage, world-file or I/O error, 3 internal or numerical failure.

use clap::{Parser, Subcommand, ValueEnum};
use quadpulley::model::{self, Input, NU, NX, State};
use quadpulley::world::{PlantKind, World, WorldError};
use quadpulley::{report, sim};
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "quadpulley",
    version,
    about = "MPC for a quadrotor with a load on a winch-driven cable, with a clearance audit"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the closed loop of a world (the built-in paper Fig. 2 world when none is given).
    Run {
        /// World file (TOML).
        world: Option<PathBuf>,
        /// Output folder (default: out/<world name>/).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Plant to simulate (overrides the world's `simulation.plant`).
        #[arg(long, value_enum)]
        plant: Option<PlantArg>,
        /// Print nothing but errors.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Evaluate the model: reads JSON lines {"x": [20], "u": [5]} on stdin, writes
    /// {"xdot": [20], "x_next": [20]} per line (x_next: one plain RK4 step of the world's dt).
    Model {
        /// World whose parameters and dt to use (default: the built-in world).
        #[arg(long)]
        world: Option<PathBuf>,
    },
    /// Benchmark the planner: the world's closed loop per backend, mode and horizon.
    Bench {
        /// World (default: the built-in paper world).
        #[arg(long)]
        world: Option<PathBuf>,
        /// QP backends.
        #[arg(long, value_delimiter = ',', default_value = "clarabel,riccati")]
        backends: Vec<BackendArg>,
        /// Solver modes.
        #[arg(long, value_delimiter = ',', default_value = "rti,converged")]
        modes: Vec<ModeArg>,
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
    },
    /// Validate a world file without running it.
    Check {
        /// World file (TOML).
        world: PathBuf,
        /// Print the world with every default filled in.
        #[arg(long)]
        resolved: bool,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum PlantArg {
    /// The analytic model (RK4 at the world's physics step).
    Model,
    /// The rapier multibody simulation.
    Rapier,
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendArg {
    Clarabel,
    Riccati,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    Rti,
    Converged,
}

#[derive(Debug)]
enum CliError {
    World(WorldError),
    Input(String),
    Io(String),
    Numerical(String),
}

impl CliError {
    fn code(&self) -> u8 {
        match self {
            CliError::World(_) | CliError::Input(_) | CliError::Io(_) => 2,
            CliError::Numerical(_) => 3,
        }
    }
}

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CliError::World(e) => write!(f, "{e}"),
            CliError::Input(m) | CliError::Io(m) | CliError::Numerical(m) => write!(f, "{m}"),
        }
    }
}

fn load_world(path: Option<&PathBuf>) -> Result<World, CliError> {
    match path {
        Some(p) => World::from_path(p).map_err(CliError::World),
        None => Ok(World::default_world()),
    }
}

/// Runs a world; `Ok(true)` when the gate passed.
fn cmd_run(
    world: Option<PathBuf>,
    out: Option<PathBuf>,
    plant: Option<PlantArg>,
    quiet: bool,
) -> Result<bool, CliError> {
    let mut w = load_world(world.as_ref())?;
    match plant {
        Some(PlantArg::Model) => w.spec.simulation.plant = PlantKind::Model,
        Some(PlantArg::Rapier) => w.spec.simulation.plant = PlantKind::Rapier,
        None => {}
    }
    // the override must satisfy the same checks as the file
    let text = world.as_ref().map_or_else(
        || quadpulley::world::DEFAULT_WORLD.to_string(),
        |p| std::fs::read_to_string(p).unwrap_or_default(),
    );
    let w = World::from_spec(w.spec, &text, &w.source).map_err(CliError::World)?;
    let dir = out.unwrap_or_else(|| PathBuf::from("out").join(&w.spec.name));
    std::fs::create_dir_all(&dir).map_err(|e| {
        CliError::Io(format!(
            "{}: cannot create the output folder: {e}",
            dir.display()
        ))
    })?;
    let mut mpc = sim::controller(&w);
    let mut plant = sim::plant(&w);
    let result = sim::run(&w, plant.as_mut(), &mut mpc);
    let rep = report::build(&w, &result);
    report::write_outputs(&dir, &w, &result, &rep)
        .map_err(|e| CliError::Io(format!("{}: cannot write the outputs: {e}", dir.display())))?;
    if !quiet {
        print!("{}", report::summary(&w, &result, &rep));
        println!("outputs in {}", dir.display());
    }
    if let sim::RunOutcome::PlantFailed { t_s, error } = &result.outcome {
        return Err(CliError::Numerical(format!(
            "the plant failed at t = {t_s:.3} s: {error} (report written to {})",
            dir.display()
        )));
    }
    Ok(rep.passed)
}

fn cmd_model(world: Option<PathBuf>) -> Result<(), CliError> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Line {
        x: Vec<f64>,
        u: Vec<f64>,
    }
    let w = load_world(world.as_ref())?;
    let prm = w.params();
    let dt = w.spec.mpc.dt;
    let stdin = std::io::stdin();
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    for (i, line) in stdin.lock().lines().enumerate() {
        let line = line.map_err(|e| CliError::Io(format!("stdin: {e}")))?;
        if line.trim().is_empty() {
            continue;
        }
        let bad = |m: String| CliError::Input(format!("stdin:{}: {m}", i + 1));
        let l: Line = serde_json::from_str(&line).map_err(|e| bad(e.to_string()))?;
        let x: State =
            l.x.try_into()
                .map_err(|v: Vec<f64>| bad(format!("`x` needs {NX} numbers, got {}", v.len())))?;
        let u: Input =
            l.u.try_into()
                .map_err(|v: Vec<f64>| bad(format!("`u` needs {NU} numbers, got {}", v.len())))?;
        let value = match (model::dynamics(&prm, &x, &u), model::rk4(&prm, &x, &u, dt)) {
            (Ok(xd), Ok(xn)) => serde_json::json!({ "xdot": xd, "x_next": xn }),
            (Err(e), _) | (_, Err(e)) => serde_json::json!({ "error": e.to_string() }),
        };
        writeln!(out, "{value}").map_err(|e| CliError::Io(format!("stdout: {e}")))?;
    }
    out.flush()
        .map_err(|e| CliError::Io(format!("stdout: {e}")))
}

/// Arguments of `bench`.
struct BenchArgs {
    world: Option<PathBuf>,
    backends: Vec<BackendArg>,
    modes: Vec<ModeArg>,
    horizons: Vec<usize>,
    duration: Option<f64>,
    json: bool,
    parallel_sensitivities: bool,
}

fn cmd_bench(a: BenchArgs) -> Result<(), CliError> {
    use quadpulley::world::{QpBackend, SolverMode};
    let BenchArgs {
        world,
        backends,
        modes,
        horizons,
        duration,
        json,
        parallel_sensitivities,
    } = a;
    let mut w = load_world(world.as_ref())?;
    w.spec.mpc.parallel_sensitivities |= parallel_sensitivities;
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
    let mut cases = Vec::new();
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
                    eprintln!("bench: {backend:?} {mode:?} N = {n} ...");
                }
                cases.push(quadpulley::bench::run_case(&w, backend, mode, n, duration));
            }
        }
    }
    if json {
        println!(
            "{}",
            serde_json::json!({ "world": w.spec.name, "versions": report::versions(), "cases": cases })
        );
    } else {
        print!("{}", quadpulley::bench::table(&cases));
    }
    Ok(())
}

fn cmd_check(world: PathBuf, resolved: bool) -> Result<(), CliError> {
    let w = World::from_path(&world).map_err(CliError::World)?;
    if resolved {
        print!("{}", w.resolved_toml());
    } else {
        println!("{}: ok (world `{}`)", world.display(), w.spec.name);
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run {
            world,
            out,
            plant,
            quiet,
        } => cmd_run(world, out, plant, quiet).map(|pass| if pass { 0 } else { 1 }),
        Command::Model { world } => cmd_model(world).map(|_| 0),
        Command::Bench {
            world,
            backends,
            modes,
            horizons,
            duration,
            json,
            parallel_sensitivities,
        } => cmd_bench(BenchArgs {
            world,
            backends,
            modes,
            horizons,
            duration,
            json,
            parallel_sensitivities,
        })
        .map(|_| 0),
        Command::Check { world, resolved } => cmd_check(world, resolved).map(|_| 0),
    };
    match result {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("quadpulley: error: {e}");
            ExitCode::from(e.code())
        }
    }
}
