//! The `quadpulley` command line. Errors map to exit codes in one place ([`CliError::code`]):
//! 0 pass, 1 gate failed, 2 usage, world-file or I/O error, 3 internal or numerical failure.
//! Each command, with its arguments, is a module of [`cmd`].

mod cmd;

use clap::{CommandFactory, Parser, Subcommand};
use cmd::out::errln;
use quadpulley::world::WorldError;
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
    Run(cmd::run::RunArgs),
    /// Evaluate the model: reads JSON lines {"x": [20], "u": [5]} on stdin, writes
    /// {"xdot": [20], "x_next": [20]} per line (x_next: one plain RK4 step of the world's dt).
    Model(cmd::model::ModelArgs),
    /// Benchmark the planner: the world's closed loop per backend, mode and horizon.
    Bench(cmd::bench::BenchArgs),
    /// List the runs of a sweep with their stable IDs and parameters.
    Plan(cmd::plan::PlanArgs),
    /// Run a sweep (or one shard of it) in parallel.
    Sweep(cmd::sweep::SweepArgs),
    /// Merge shard folders of one plan into one set of outputs.
    Merge(cmd::merge::MergeArgs),
    /// The largest value of one parameter at which a world still passes (bisection).
    Margin(cmd::margin::MarginArgs),
    /// Search a box of parameters for a failing run (CMA-ES on a robustness value), then shrink
    /// it toward the nominal world.
    Falsify(cmd::falsify::FalsifyArgs),
    /// Validate a world or sweep file without running it.
    Check(cmd::check::CheckArgs),
    /// Serve the built-in planner over the controller protocol (JSON lines on stdin and
    /// stdout), for `--controller 'quadpulley controller'`.
    Controller(cmd::controller::ControllerArgs),
    /// Print the JSON Schema of a world, sweep or falsification file (for editors: taplo).
    Schema(cmd::schema::SchemaArgs),
    /// Print the completion script of a shell (bash, zsh, fish, elvish, powershell).
    Completions(cmd::completions::CompletionsArgs),
    /// Print the man page (roff), e.g. `quadpulley man > quadpulley.1`.
    Man(cmd::completions::ManArgs),
}

#[derive(Debug)]
pub enum CliError {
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
    let verdict = |pass: bool| if pass { 0 } else { 1 };
    match cli.command {
        Command::Run(a) => cmd::run::run(a).map(verdict),
        Command::Model(a) => cmd::model::run(a).map(|_| 0),
        Command::Bench(a) => cmd::bench::run(a).map(|_| 0),
        Command::Plan(a) => cmd::plan::run(a).map(|_| 0),
        Command::Sweep(a) => cmd::sweep::run(a).map(verdict),
        Command::Margin(a) => cmd::margin::run(a).map(|_| 0),
        Command::Falsify(a) => cmd::falsify::run(a).map(verdict),
        Command::Merge(a) => cmd::merge::run(a).map(verdict),
        Command::Check(a) => cmd::check::run(a).map(|_| 0),
        Command::Controller(a) => cmd::controller::run(a).map(|_| 0),
        Command::Schema(a) => cmd::schema::run(a).map(|_| 0),
        Command::Completions(a) => cmd::completions::completions(a, Cli::command()).map(|_| 0),
        Command::Man(a) => cmd::completions::man(a, Cli::command()).map(|_| 0),
    }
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
}
