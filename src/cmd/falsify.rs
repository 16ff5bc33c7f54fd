//! `quadpulley falsify`: the search of a box of parameters for a failing run.

use super::out::{coloured, errln, outln};
use crate::CliError;
use quadpulley::report;
use std::path::PathBuf;

/// Arguments of `falsify`.
#[derive(clap::Args)]
pub struct FalsifyArgs {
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
    /// Fly this controller instead of the built-in planner: a command line (split as a shell
    /// does, run in the current folder) speaking the controller protocol (see docs/controller.md).
    #[arg(long, value_name = "CMD")]
    controller: Option<String>,
}

pub fn run(a: FalsifyArgs) -> Result<bool, CliError> {
    use quadpulley::sweep::{exec, falsify};
    let mut sets = a.sets.clone();
    sets.extend(super::controller_set(a.controller.as_deref())?);
    let mut problem = falsify::load(&a.spec, &sets).map_err(CliError::World)?;
    super::probe_controller(&problem.base)?;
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
    let objective = problem.spec.objective;
    let shrink_budget = problem.spec.shrink_budget;
    let mut shrinking = false;
    let mut progress = |phase: &str, n: usize, value: f64| {
        if phase != "shrink" {
            errln!(
                "[{phase}] {n} evaluations, lowest robustness so far {}",
                objective.show(value)
            );
            return;
        }
        // each try's own robustness, not a running minimum: it goes up and down
        if !shrinking {
            shrinking = true;
            errln!(
                "[shrink] toward the nominal world: each try sets a parameter back (or halfway back); one that still fails is kept, one that does not is dropped"
            );
        }
        errln!(
            "[shrink] try {n} of at most {shrink_budget}: robustness {}, {}",
            objective.show(value),
            if value < 0.0 {
                "still fails: kept"
            } else {
                "does not fail: dropped"
            }
        );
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
