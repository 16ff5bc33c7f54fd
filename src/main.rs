//! The `quadpulley` command line. Errors map to exit codes in one place ([`CliError::code`]):
//! 0 pass, 1 gate failed, 2 usage, world-file or I/O error, 3 internal or numerical failure.

use clap::{Parser, Subcommand, ValueEnum};
use quadpulley::model::{self, Input, NU, NX, State};
use quadpulley::world::{PlantKind, World, WorldError};
use quadpulley::{report, sim};
use std::io::{BufRead, Read, Write};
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
    },
    /// Evaluate the model: reads JSON lines {"x": [20], "u": [5]} on stdin, writes
    /// {"xdot": [20], "x_next": [20]} per line (x_next: one plain RK4 step of the world's dt).
    Model {
        /// World whose parameters and dt to use (default: the built-in world).
        #[arg(long)]
        world: Option<PathBuf>,
    },
    /// Benchmark the planner: the world's closed loop per backend, mode and horizon.
    Bench(BenchArgs),
    /// List the runs of a sweep with their stable IDs and parameters.
    Plan {
        /// Sweep file (TOML).
        sweep: PathBuf,
        /// Print JSON lines instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Run a sweep (or one shard of it) in parallel.
    Sweep(SweepArgs),
    /// Merge shard folders of one plan into one set of outputs.
    Merge {
        /// Shard output folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Also append a Markdown summary to this file.
        #[arg(long)]
        summary: Option<PathBuf>,
    },
    /// The largest value of one parameter at which a world still passes (bisection).
    Margin(MarginArgs),
    /// Search a box of parameters for a failing run (CMA-ES on a robustness value), then shrink
    /// it toward the nominal world.
    Falsify(FalsifyArgs),
    /// Validate a world or sweep file without running it.
    Check {
        /// World or sweep file (TOML).
        world: PathBuf,
        /// Print the world with every default filled in.
        #[arg(long)]
        resolved: bool,
        /// Override a field of the resolved world (worlds only): PATH=VALUE; repeatable.
        #[arg(long = "set", value_name = "PATH=VALUE")]
        sets: Vec<String>,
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

#[derive(Debug)]
enum CliError {
    World(WorldError),
    Input(String),
    Io(String),
    Numerical(String),
    /// A panic: a bug of quadpulley's, not of the input.
    Internal(String),
}

impl CliError {
    fn code(&self) -> u8 {
        match self {
            CliError::World(_) | CliError::Input(_) | CliError::Io(_) => 2,
            CliError::Numerical(_) | CliError::Internal(_) => 3,
        }
    }
}

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CliError::World(e) => write!(f, "{e}"),
            CliError::Input(m) | CliError::Io(m) | CliError::Numerical(m) => write!(f, "{m}"),
            CliError::Internal(m) => write!(
                f,
                "internal error: {m}; this is a bug of quadpulley (please report it with the command and its input)"
            ),
        }
    }
}

/// Writes to standard output. A closed pipe (`| head`) ends the output quietly, as other
/// command-line tools do: the work is done and the exit code stays the verdict's. Any other
/// failure (a full disk) is an I/O error.
fn emit(text: &str) -> Result<(), CliError> {
    let mut o = std::io::stdout().lock();
    match o.write_all(text.as_bytes()).and_then(|_| o.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(CliError::Io(format!(
            "cannot write to the standard output: {e}"
        ))),
        _ => Ok(()),
    }
}

/// The verdict line in green or red on a terminal (not with `NO_COLOR` set, nor in a pipe).
fn coloured(text: &str, passed: bool) -> String {
    let tty = std::io::IsTerminal::is_terminal(&std::io::stdout());
    if !tty || std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty()) {
        return text.to_string();
    }
    let (first, rest) = text.split_once('\n').unwrap_or((text, ""));
    let code = if passed { "1;32" } else { "1;31" };
    format!("\x1b[{code}m{first}\x1b[0m\n{rest}")
}

/// `println!` through [`emit`], returning its error.
macro_rules! outln {
    ($($t:tt)*) => { emit(&format!("{}\n", format_args!($($t)*)))? };
}

/// `eprintln!` that never panics: a message lost on a closed standard error is not a failure.
macro_rules! errln {
    ($($t:tt)*) => {{ let _ = writeln!(std::io::stderr(), $($t)*); }};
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
    from_sweep: Option<(PathBuf, String)>,
    out: Option<PathBuf>,
    plant: Option<PlantArg>,
    quiet: bool,
    sets: &[String],
) -> Result<bool, CliError> {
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
    let w = quadpulley::sweep::with_overrides(&w, sets).map_err(CliError::World)?;
    let dir = out.unwrap_or_else(|| PathBuf::from("out").join(&w.spec.name));
    let inputs: Vec<&std::path::Path> = world
        .iter()
        .chain(from_sweep.as_ref().map(|(s, _)| s))
        .map(|p| p.as_path())
        .collect();
    report::output::check_target(&dir, "run", &inputs).map_err(CliError::Io)?;
    let stage = report::output::Staging::new(&dir, "run", None).map_err(CliError::Io)?;
    let result = sim::simulate(&w);
    let rep = report::build(&w, &result);
    report::write_outputs(stage.path(), &w, &result, &rep)
        .map_err(|e| CliError::Io(format!("{}: cannot write the outputs: {e}", dir.display())))?;
    stage.commit(&[]).map_err(CliError::Io)?;
    if !quiet {
        emit(&coloured(&report::summary(&w, &result, &rep), rep.passed))?;
        outln!("outputs in {}", dir.display());
    }
    if let sim::RunOutcome::PlantFailed { t_s, error } = &result.outcome {
        return Err(CliError::Numerical(format!(
            "the plant failed at t = {t_s:.3} s: {error} (report written to {})",
            dir.display()
        )));
    }
    Ok(rep.passed)
}

/// The longest line `model` reads from standard input: a line of 25 numbers in full precision
/// is under 1 kB.
const MODEL_MAX_LINE: usize = 64 * 1024;

/// One line of `model`'s input, `{"x": [NX numbers], "u": [NU numbers]}`, checked field by
/// field so that a message names the field and what it must be.
fn model_line(line: &str) -> Result<(State, Input), String> {
    let v: serde_json::Value = serde_json::from_str(line).map_err(|e| {
        format!(
            "not a JSON object {{\"x\": [{NX} numbers], \"u\": [{NU} numbers]}} (column {})",
            e.column()
        )
    })?;
    let serde_json::Value::Object(map) = v else {
        return Err(format!(
            "a line must be a JSON object {{\"x\": [{NX} numbers], \"u\": [{NU} numbers]}}"
        ));
    };
    if let Some(k) = map.keys().find(|k| *k != "x" && *k != "u") {
        return Err(format!("unknown field `{k}`: a line has only `x` and `u`"));
    }
    let numbers = |name: &str, n: usize| -> Result<Vec<f64>, String> {
        let must = format!("`{name}` must be a list of {n} numbers");
        let arr = match map.get(name) {
            None => return Err(format!("missing field `{name}`: {must}")),
            Some(serde_json::Value::Array(a)) => a,
            Some(_) => return Err(must),
        };
        if arr.len() != n {
            return Err(format!("{must}, got {}", arr.len()));
        }
        arr.iter()
            .enumerate()
            .map(|(i, e)| {
                e.as_f64()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| format!("`{name}[{i}]` must be a finite number"))
            })
            .collect()
    };
    let x: State = numbers("x", NX)?.try_into().unwrap_or([0.0; NX]);
    let u: Input = numbers("u", NU)?.try_into().unwrap_or([0.0; NU]);
    Ok((x, u))
}

/// Reads one line of at most `max` bytes (without its newline) into `buf`; `Ok(false)` at the
/// end of the input. A longer line is an error before it is read whole.
fn read_bounded_line(r: &mut impl BufRead, buf: &mut Vec<u8>, max: usize) -> Result<bool, String> {
    buf.clear();
    let n = r
        .by_ref()
        .take(max as u64 + 1)
        .read_until(b'\n', buf)
        .map_err(|e| e.to_string())?;
    if n == 0 {
        return Ok(false);
    }
    if buf.last() == Some(&b'\n') {
        buf.pop();
    } else if buf.len() > max {
        return Err(format!("a line is longer than {max} bytes"));
    }
    Ok(true)
}

fn cmd_model(world: Option<PathBuf>) -> Result<(), CliError> {
    let w = load_world(world.as_ref())?;
    let prm = w.params();
    let dt = w.spec.mpc.dt;
    let stdin = std::io::stdin();
    let mut input = stdin.lock();
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let mut buf = Vec::new();
    for i in 1.. {
        let bad = |m: String| CliError::Input(format!("stdin:{i}: {m}"));
        if !read_bounded_line(&mut input, &mut buf, MODEL_MAX_LINE).map_err(bad)? {
            break;
        }
        let line = std::str::from_utf8(&buf).map_err(|_| bad("not UTF-8 text".into()))?;
        if line.trim().is_empty() {
            continue;
        }
        let (x, u) = model_line(line).map_err(bad)?;
        let value = match (model::dynamics(&prm, &x, &u), model::rk4(&prm, &x, &u, dt)) {
            (Ok(xd), Ok(xn)) => serde_json::json!({ "xdot": xd, "x_next": xn }),
            (Err(e), _) | (_, Err(e)) => serde_json::json!({ "error": e.to_string() }),
        };
        if !written(writeln!(out, "{value}"))? {
            return Ok(());
        }
    }
    written(out.flush()).map(|_| ())
}

/// `Ok(false)` when standard output was closed (stop quietly), an error for other failures.
fn written(r: std::io::Result<()>) -> Result<bool, CliError> {
    match r {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(false),
        Err(e) => Err(CliError::Io(format!(
            "cannot write to the standard output: {e}"
        ))),
    }
}

/// Arguments of `bench`.
#[derive(clap::Args)]
struct BenchArgs {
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
}

fn cmd_bench(a: BenchArgs) -> Result<(), CliError> {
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
    } = a;
    let w = load_world(world.as_ref())?;
    let mut w = quadpulley::sweep::with_overrides(&w, &sets).map_err(CliError::World)?;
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

fn cmd_plan(sweep: PathBuf, json: bool) -> Result<(), CliError> {
    let plan = quadpulley::sweep::plan_file(&sweep).map_err(CliError::World)?;
    for r in &plan.runs {
        let params: serde_json::Map<String, serde_json::Value> = r.params.iter().cloned().collect();
        if json {
            outln!(
                "{}",
                serde_json::json!({ "index": r.index, "id": r.id, "seed": r.seed, "params": params })
            );
        } else {
            outln!(
                "{:>5}  {}  {}",
                r.index,
                r.id,
                r.params
                    .iter()
                    .map(|(k, v)| format!("{k}={v}"))
                    .collect::<Vec<_>>()
                    .join("  ")
            );
        }
    }
    if !json {
        outln!("{} runs, plan {}", plan.runs.len(), plan.hash);
    }
    Ok(())
}

/// Parses `K/N` (1-based).
fn parse_shard(s: &str) -> Result<(usize, usize), CliError> {
    let bad = || CliError::Input(format!("--shard `{s}`: expected K/N with 1 <= K <= N"));
    let (k, n) = s.split_once('/').ok_or_else(bad)?;
    let (k, n): (usize, usize) = (
        k.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if k == 0 || n == 0 || k > n {
        return Err(bad());
    }
    Ok((k, n))
}

/// The shard from a cluster's environment.
fn shard_from_env() -> Result<(usize, usize), CliError> {
    let var = |k: &str| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.trim().parse::<usize>().ok())
    };
    if let (Some(id), Some(count)) = (var("SLURM_ARRAY_TASK_ID"), var("SLURM_ARRAY_TASK_COUNT")) {
        let min = var("SLURM_ARRAY_TASK_MIN").unwrap_or(0);
        return Ok((id - min + 1, count));
    }
    if let (Some(idx), Some(n)) = (var("JOB_COMPLETION_INDEX"), var("QUADPULLEY_SHARDS")) {
        return Ok((idx + 1, n));
    }
    if let (Some(idx), Some(n)) = (var("CI_NODE_INDEX"), var("CI_NODE_TOTAL")) {
        return Ok((idx, n));
    }
    Err(CliError::Input("--shard-from-env: found none of SLURM_ARRAY_TASK_ID + SLURM_ARRAY_TASK_COUNT, JOB_COMPLETION_INDEX + QUADPULLEY_SHARDS, CI_NODE_INDEX + CI_NODE_TOTAL".into()))
}

/// Arguments of `margin`.
#[derive(clap::Args)]
struct MarginArgs {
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
}

fn cmd_margin(a: MarginArgs) -> Result<bool, CliError> {
    quadpulley::sweep::margin::check_flags(a.lo, a.hi, a.tol).map_err(CliError::Input)?;
    let w = load_world(a.world.as_ref())?;
    let w = quadpulley::sweep::with_overrides(&w, &a.sets).map_err(CliError::World)?;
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

/// Arguments of `falsify`.
#[derive(clap::Args)]
struct FalsifyArgs {
    /// Falsification spec: a sweep file with bounded parameters and a `[falsify]` table.
    spec: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Evaluations of the search (default: the spec's `falsify.budget`).
    #[arg(long)]
    budget: Option<usize>,
    /// Parallel runs per batch (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Seed of the search (default: the spec's `seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Go on from the evaluations of an interrupted search in `<out>.partial`.
    #[arg(long, conflicts_with = "restart")]
    resume: bool,
    /// Discard the evaluations of an interrupted search in `<out>.partial`.
    #[arg(long)]
    restart: bool,
    /// Override a field of the base world first: PATH=VALUE (e.g.
    /// mpc.obstacle_method=constraints); repeatable.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    sets: Vec<String>,
}

fn cmd_falsify(a: FalsifyArgs) -> Result<bool, CliError> {
    use quadpulley::sweep::{exec, falsify};
    let mut problem = falsify::load(&a.spec, &a.sets).map_err(CliError::World)?;
    if let Some(b) = a.budget {
        problem.set_budget(b).map_err(CliError::Input)?;
    }
    if let Some(s) = a.seed {
        problem.seed = s;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let jobs = match a.jobs {
        Some(0) => return Err(CliError::Input("--jobs must be at least 1".into())),
        Some(j) => j.min(cores),
        None => cores,
    };
    // the spec and its base world are inputs (the built-in world has no file)
    let base = PathBuf::from(&problem.base.source);
    let mut inputs = vec![a.spec.as_path()];
    if base.is_file() {
        inputs.push(base.as_path());
    }
    report::output::check_target(&a.out, "falsify", &inputs).map_err(CliError::Io)?;
    let key = format!(
        "falsify {} seed {} budget {}",
        problem.hash, problem.seed, problem.spec.budget
    );
    let work = exec::open_work(&a.out, "falsify", &key, a.restart, &|f| {
        f == falsify::PARTIAL
    })
    .map_err(CliError::Io)?;
    let dir = work.stage.path().to_path_buf();
    if work.resumed && !a.resume {
        return Err(CliError::Io(format!(
            "{}: holds the evaluations of an interrupted search of this spec; pass --resume to go on from them, or --restart to discard them",
            dir.display()
        )));
    }
    let ev = falsify::Evaluator::open(&problem, &dir, work.resumed).map_err(CliError::Io)?;
    if ev.resumed() > 0 {
        errln!(
            "resuming {}: {} evaluations kept",
            dir.display(),
            ev.resumed()
        );
    }
    let start = std::time::Instant::now();
    let mut progress = |phase: &str, n: usize, best: f64| {
        errln!("[{phase}] {n} evaluations, lowest robustness {best:.4}");
    };
    let out = falsify::falsify(&problem, &ev, jobs, &mut progress).map_err(|e| {
        CliError::Io(format!(
            "{e}; the evaluations done are kept in {}, and --resume goes on from them",
            dir.display()
        ))
    })?;
    let command = format!(
        "quadpulley falsify {} --out {} --seed {} --budget {}{}",
        a.spec.display(),
        a.out.display(),
        problem.seed,
        problem.spec.budget,
        a.sets
            .iter()
            .map(|s| format!(" --set {s}"))
            .collect::<String>()
    );
    let info = falsify::write_outputs(&problem, &out, &dir, &command).map_err(CliError::Io)?;
    let exec::Work { stage, .. } = work;
    stage
        .commit(&[falsify::PARTIAL, exec::LOCK])
        .map_err(CliError::Io)?;
    let wall = start.elapsed().as_secs_f64();
    let first = |p: &Option<usize>| p.map_or("none".into(), |n| format!("after {n}"));
    if info.falsified() {
        outln!(
            "{}",
            coloured(&format!("FALSIFIED: {}", info.finding), false)
        );
    } else {
        outln!(
            "{}",
            coloured(
                &format!(
                    "NOT FALSIFIED: no failing run in {} evaluations (lowest robustness {:.4})",
                    info.search.evaluations, info.search.best_robustness
                ),
                true
            )
        );
    }
    outln!(
        "  CMA-ES: {} evaluations, first failure {}, lowest robustness {:.4}, {} restart(s)",
        info.search.evaluations,
        first(&info.search.first_failure_after),
        info.search.best_robustness,
        info.search.restarts
    );
    if let Some(r) = &info.random {
        outln!(
            "  random sampling: {} evaluations, first failure {}, lowest robustness {:.4}",
            r.evaluations,
            first(&r.first_failure_after),
            r.best_robustness
        );
    }
    outln!(
        "  {} evaluations run in {wall:.1} s ({} from an earlier search), {jobs} jobs",
        ev.fresh(),
        ev.resumed()
    );
    outln!("  report: {}", a.out.join("report.html").display());
    Ok(!info.falsified())
}

/// Arguments of `sweep`.
#[derive(clap::Args)]
struct SweepArgs {
    /// Sweep file (TOML).
    sweep: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Parallel runs (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Run shard K of N (1-based), e.g. 2/4.
    #[arg(long, conflicts_with = "shard_from_env")]
    shard: Option<String>,
    /// Take the shard from Slurm (SLURM_ARRAY_TASK_ID, _MIN, _COUNT), a Kubernetes indexed
    /// job (JOB_COMPLETION_INDEX with QUADPULLEY_SHARDS) or GitLab (CI_NODE_INDEX, CI_NODE_TOTAL).
    #[arg(long)]
    shard_from_env: bool,
    /// Also append a Markdown summary to this file (for CI pages).
    #[arg(long)]
    summary: Option<PathBuf>,
    /// Discard the runs of an interrupted sweep in `<out>.partial` instead of resuming them.
    #[arg(long)]
    restart: bool,
}

fn cmd_sweep(a: SweepArgs) -> Result<bool, CliError> {
    use quadpulley::sweep::exec;
    let plan = quadpulley::sweep::plan_file(&a.sweep).map_err(CliError::World)?;
    let (k, n) = match (&a.shard, a.shard_from_env) {
        (Some(s), _) => parse_shard(s)?,
        (None, true) => shard_from_env()?,
        (None, false) => (1, 1),
    };
    if k > n || k == 0 {
        return Err(CliError::Input(format!("shard {k}/{n} does not exist")));
    }
    let runs = exec::shard_runs(&plan, k, n);
    if runs.is_empty() {
        return Err(CliError::Input(format!(
            "shard {k}/{n} of a {}-run plan has no runs",
            plan.runs.len()
        )));
    }
    if let Some(p) = &a.summary {
        // not an input (the sweep, a base world), nor inside the outputs or the unfinished folder
        let mut inputs = vec![a.sweep.as_path()];
        inputs.extend(runs.iter().map(|r| std::path::Path::new(&r.world.source)));
        let partial = exec::partial_dir(&a.out).map_err(CliError::Io)?;
        report::output::check_file_target_for(
            p,
            "--summary",
            &inputs,
            &[a.out.as_path(), partial.as_path()],
        )
        .map_err(CliError::Io)?;
    }
    report::output::check_target(&a.out, "sweep", &[a.sweep.as_path()]).map_err(CliError::Io)?;
    let key = format!("plan {} shard {k}/{n}", plan.hash);
    let partial = exec::open_partial(&a.out, &key, &runs, a.restart).map_err(CliError::Io)?;
    let kept: std::collections::HashSet<&str> =
        partial.done.iter().map(|s| s.id.as_str()).collect();
    let todo: Vec<&quadpulley::sweep::PlannedRun> = runs
        .iter()
        .copied()
        .filter(|r| !kept.contains(r.id.as_str()))
        .collect();
    if !partial.done.is_empty() {
        errln!(
            "resuming {}: {} of {} runs already done",
            partial.stage.path().display(),
            partial.done.len(),
            runs.len()
        );
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let jobs = match a.jobs {
        Some(0) => return Err(CliError::Input("--jobs must be at least 1".into())),
        Some(j) => j.min(cores),
        None => cores,
    }
    .min(todo.len().max(1));
    let start = std::time::Instant::now();
    let bar = std::io::IsTerminal::is_terminal(&std::io::stderr()).then(|| {
        let b = indicatif::ProgressBar::new(runs.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} runs, {elapsed} elapsed, eta {eta} {msg}",
            )
            .expect("a valid template"),
        );
        b.set_position(partial.done.len() as u64);
        b
    });
    let progress = |done: usize, total: usize, s: &exec::RunSummary| match &bar {
        Some(b) => {
            b.set_position(done as u64);
            b.set_message(format!("last: {} {}", s.id, s.verdict));
        }
        None => errln!("[{done}/{total}] {} {}", exec::run_label(s), s.verdict),
    };
    let fresh = exec::run_all(
        &plan,
        &todo,
        partial.stage.path(),
        jobs,
        partial.done.len(),
        &progress,
    )
    .map_err(|e| {
        CliError::Io(format!(
            "{e}; the runs done are kept in {}, and the same command resumes them",
            partial.stage.path().display()
        ))
    })?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let mut summaries = partial.done.clone();
    summaries.extend(fresh);
    summaries.sort_by_key(|s| s.index);
    let info = exec::ShardInfo {
        sweep: plan.spec.name.clone(),
        plan_hash: plan.hash.clone(),
        shard: [k, n],
        plan_ids: plan.runs.iter().map(|r| r.id.clone()).collect(),
        run_ids: runs.iter().map(|r| r.id.clone()).collect(),
        seed: plan.spec.seed,
        gate: plan.spec.gate.clone(),
        labels: plan.labels.clone(),
    };
    let ok = exec::write_outputs(partial.stage.path(), &info, &summaries).map_err(|e| {
        CliError::Io(format!(
            "{}: cannot write the outputs: {e}",
            a.out.display()
        ))
    })?;
    let exec::Partial { stage, .. } = partial;
    stage
        .commit(&[exec::PARTIAL, exec::LOCK])
        .map_err(CliError::Io)?;
    if let Some(p) = &a.summary {
        exec::write_markdown(p, &info, &summaries)
            .map_err(|e| CliError::Io(format!("--summary {}: cannot write: {e}", p.display())))?;
    }
    let (_, rate) = exec::gate(&summaries, &info.gate);
    let wall = start.elapsed().as_secs_f64();
    outln!(
        "sweep {} shard {k}/{n}: {} runs in {:.1} s ({:.2} runs/s, {jobs} jobs), pass rate {:.1} %, gate {}; outputs in {}",
        plan.spec.name,
        summaries.len(),
        wall,
        summaries.len() as f64 / wall,
        100.0 * rate,
        if ok { "PASS" } else { "FAIL" },
        a.out.display()
    );
    // the failures by check, the gate's threshold and where to look
    let by_check = report::summary::failures_by_check(&summaries);
    let g = &info.gate;
    outln!(
        "  gate: {}",
        match g.mode {
            quadpulley::sweep::GateMode::Every => "every run must pass".to_string(),
            quadpulley::sweep::GateMode::PassRate =>
                format!("a pass rate of at least {:.1} %", 100.0 * g.min_pass_rate),
        }
    );
    for (check, count) in &by_check {
        if *check == "error" {
            outln!("  broke (error): {count} run(s)");
        } else {
            outln!("  failed {check}: {count} run(s)");
        }
    }
    outln!("  report: {}", a.out.join("report.html").display());
    Ok(ok)
}

fn cmd_merge(dirs: Vec<PathBuf>, out: PathBuf, summary: Option<PathBuf>) -> Result<bool, CliError> {
    let ok = quadpulley::sweep::merge::merge(&dirs, &out, summary.as_deref())
        .map_err(CliError::Input)?;
    outln!(
        "merged {} shard(s) into {}: gate {}",
        dirs.len(),
        out.display(),
        if ok { "PASS" } else { "FAIL" }
    );
    Ok(ok)
}

fn cmd_check(world: PathBuf, resolved: bool, sets: &[String]) -> Result<(), CliError> {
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

/// The message and place of the last panic on this thread, kept by the panic hook for
/// [`guarded`].
static LAST_PANIC: std::sync::Mutex<Option<String>> = std::sync::Mutex::new(None);

/// Runs `f`, turning a panic anywhere below it into [`CliError::Internal`] (exit 3) instead of
/// Rust's exit 101. The hook keeps the message instead of printing it: a panic of one run of a
/// sweep, caught there, becomes that run's `error` line, and one here is printed once, by `main`.
fn guarded<T>(f: impl FnOnce() -> Result<T, CliError>) -> Result<T, CliError> {
    std::panic::set_hook(Box::new(|info| {
        let msg = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("a panic");
        let at = info
            .location()
            .map_or(String::new(), |l| format!(" at {}:{}", l.file(), l.line()));
        *LAST_PANIC.lock().unwrap_or_else(|p| p.into_inner()) = Some(format!("{msg}{at}"));
    }));
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(_) => {
            let what = LAST_PANIC
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .take()
                .unwrap_or_else(|| "a panic".into());
            Err(CliError::Internal(what))
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = guarded(|| dispatch(cli));
    match result {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            errln!("quadpulley: error: {e}");
            ExitCode::from(e.code())
        }
    }
}

/// Runs the command; the exit code of its verdict.
fn dispatch(cli: Cli) -> Result<u8, CliError> {
    Ok(match cli.command {
        Command::Run {
            world,
            from_sweep,
            id,
            out,
            plant,
            quiet,
            sets,
        } => cmd_run(world, from_sweep.zip(id), out, plant, quiet, &sets)
            .map(|pass| if pass { 0 } else { 1 }),
        Command::Model { world } => cmd_model(world).map(|_| 0),
        Command::Bench(a) => cmd_bench(a).map(|_| 0),
        Command::Plan { sweep, json } => cmd_plan(sweep, json).map(|_| 0),
        Command::Sweep(a) => cmd_sweep(a).map(|ok| if ok { 0 } else { 1 }),
        Command::Margin(a) => cmd_margin(a).map(|_| 0),
        Command::Falsify(a) => cmd_falsify(a).map(|ok| if ok { 0 } else { 1 }),
        Command::Merge { dirs, out, summary } => {
            cmd_merge(dirs, out, summary).map(|ok| if ok { 0 } else { 1 })
        }
        Command::Check {
            world,
            resolved,
            sets,
        } => cmd_check(world, resolved, &sets).map(|_| 0),
    }?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_is_an_internal_error_with_exit_3() {
        let e = guarded(|| -> Result<(), CliError> { panic!("boom {}", 7) }).unwrap_err();
        assert_eq!(e.code(), 3);
        let m = e.to_string();
        assert!(
            m.starts_with("internal error: boom 7 at src/main.rs:"),
            "{m}"
        );
        // no panic: the closure's own result, unchanged
        assert_eq!(guarded(|| Ok::<u8, CliError>(1)).unwrap(), 1);
        assert_eq!(
            guarded(|| Err::<(), _>(CliError::Input("x".into())))
                .unwrap_err()
                .code(),
            2
        );
    }

    #[test]
    fn model_lines_are_checked_field_by_field_in_words() {
        let ok = format!("{{\"x\": {:?}, \"u\": {:?}}}", vec![0.0; NX], vec![1.0; NU]);
        assert!(model_line(&ok).is_ok());
        let cases = [
            ("[1, 2]", "JSON object"),
            ("{\"x\": 1, \"u\": []}", "`x` must be a list of 20 numbers"),
            ("{\"x\": [], \"u\": []}", "got 0"),
            ("{\"u\": []}", "missing field `x`"),
            ("{\"x\": [], \"u\": [], \"v\": 1}", "unknown field `v`"),
            ("{\"x\": [\"a\"", "not a JSON object"),
        ];
        for (line, want) in cases {
            let e = model_line(line).unwrap_err();
            assert!(e.contains(want), "{line}: {e}");
            assert!(!e.contains("f64") && !e.contains("expected"), "{line}: {e}");
        }
        let bad = ok.replacen("0.0", "\"z\"", 1);
        assert!(
            model_line(&bad)
                .unwrap_err()
                .contains("`x[0]` must be a finite number")
        );
    }

    #[test]
    fn a_line_without_end_is_refused_before_it_is_read_whole() {
        // an endless line: only `max + 1` bytes are ever taken from it
        let mut endless = std::io::BufReader::new(std::io::repeat(b'0'));
        let mut buf = Vec::new();
        let e = read_bounded_line(&mut endless, &mut buf, 1000).unwrap_err();
        assert!(e.contains("longer than 1000 bytes"), "{e}");
        assert_eq!(buf.len(), 1001);
        let mut two = "ab\ncd".as_bytes();
        assert!(read_bounded_line(&mut two, &mut buf, 10).unwrap());
        assert_eq!(buf, b"ab");
        assert!(read_bounded_line(&mut two, &mut buf, 10).unwrap());
        assert_eq!(buf, b"cd");
        assert!(!read_bounded_line(&mut two, &mut buf, 10).unwrap());
    }
}
