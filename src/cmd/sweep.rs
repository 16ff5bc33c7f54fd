//! `quadpulley sweep`: a sweep, or one shard of it (`--shard K/N`, `--shard-from-env`).

use super::out::{GREEN, RED, YELLOW, colour_on, errln, outln, paint, stdout_colour};
use crate::CliError;
use quadpulley::report;
use std::path::PathBuf;

/// Arguments of `sweep`.
#[derive(clap::Args)]
pub struct SweepArgs {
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
    /// Take the shard from Slurm (SLURM_ARRAY_TASK_ID, _MIN, _STEP, _COUNT, or
    /// QUADPULLEY_SHARD_BASE/_STEP), a Kubernetes indexed Job (JOB_COMPLETION_INDEX) or GitLab
    /// (CI_NODE_INDEX, CI_NODE_TOTAL).
    #[arg(long)]
    shard_from_env: bool,
    /// The shard count with --shard-from-env (or QUADPULLEY_SHARDS): required where the
    /// environment cannot tell it (a resubmitted task, a listed array, a Kubernetes Job).
    #[arg(long, value_name = "N", requires = "shard_from_env")]
    shards: Option<usize>,
    /// Judge the gate on this shard's runs alone and exit 1 when it fails (by default a shard
    /// exits 0 once its runs completed, and `merge` decides the gate).
    #[arg(long)]
    shard_gate: bool,
    /// Also append a Markdown summary to this file (for CI pages).
    #[arg(long)]
    summary: Option<PathBuf>,
    /// Discard the runs of an interrupted sweep in `<out>.partial` instead of resuming them.
    #[arg(long)]
    restart: bool,
    /// Fly this controller instead of the built-in planner: a command line (split as a shell
    /// does, run in the current folder) speaking the controller protocol (see docs/controller.md).
    #[arg(long, value_name = "CMD")]
    controller: Option<String>,
}

pub fn run(a: SweepArgs) -> Result<bool, CliError> {
    use quadpulley::sweep::exec;
    let mut plan = quadpulley::sweep::plan_file(&a.sweep).map_err(CliError::World)?;
    for r in &mut plan.runs {
        super::with_controller(&mut r.world, a.controller.as_deref())?;
    }
    use quadpulley::sweep::shard;
    let env = |k: &str| std::env::var(k).ok();
    let shard = match (&a.shard, a.shard_from_env) {
        (Some(s), _) => shard::parse(s).map_err(CliError::Input)?,
        (None, true) => shard::from_env(&env, a.shards).map_err(CliError::Input)?,
        (None, false) => shard::Shard::whole(),
    };
    let (k, n) = (shard.k, shard.n);
    let runs = exec::shard_runs(&plan, k, n);
    if runs.is_empty() {
        // an array larger than the sweep: this shard's share is empty, and that is no error
        errln!(
            "{}: no runs (the plan has {} runs for {n} shards); writing an empty shard",
            shard.describe(),
            plan.runs.len()
        );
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
    // an external controller's runs are not the built-in planner's: another key to resume
    let key = match &a.controller {
        Some(c) => format!("plan {} shard {k}/{n} controller {c}", plan.hash),
        None => format!("plan {} shard {k}/{n}", plan.hash),
    };
    let partial = exec::open_partial(&a.out, &key, &runs, a.restart)
        .map_err(|e| CliError::Io(format!("{e} (this process computes {})", shard.describe())))?;
    let kept: std::collections::HashSet<&str> =
        partial.done.iter().map(|s| s.id.as_str()).collect();
    let todo: Vec<&quadpulley::sweep::PlannedRun> = runs
        .iter()
        .copied()
        .filter(|r| !kept.contains(r.id.as_str()))
        .collect();
    if !partial.done.is_empty() {
        errln!(
            "resuming {} ({}): {} of {} runs already done",
            partial.stage.path().display(),
            shard.describe(),
            partial.done.len(),
            runs.len()
        );
    }
    let cores = shard::cpus(&env);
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
    // the bar is on a terminal; plain progress lines take colour only where stderr is one
    let err_colour = colour_on(std::io::IsTerminal::is_terminal(&std::io::stderr()));
    let verdict = move |v: &str| paint(v, verdict_colour(v), err_colour);
    let progress = |done: usize, total: usize, s: &exec::RunSummary| match &bar {
        Some(b) => {
            b.set_position(done as u64);
            b.set_message(format!(
                "last: {} {}",
                report::summary::run_words(s),
                verdict(&s.verdict)
            ));
        }
        None => errln!(
            "[{done}/{total}] {} {}",
            exec::run_label(s),
            verdict(&s.verdict)
        ),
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
    let partial_done = partial.done.len();
    let exec::Partial { stage, .. } = partial;
    stage
        .commit(&[exec::PARTIAL, exec::LOCK])
        .map_err(CliError::Io)?;
    if let Some(p) = &a.summary {
        exec::write_markdown(p, &info, &summaries)
            .map_err(|e| CliError::Io(format!("--summary {}: cannot write: {e}", p.display())))?;
    }
    let wall = start.elapsed().as_secs_f64();
    // the rate is that of the runs run here, not of those kept from an interrupted sweep
    let ran = summaries.len() - partial_done;
    outln!(
        "sweep {}, {}: {ran} runs in {:.1} s ({:.2} runs/s, {jobs} jobs){}; outputs in {}",
        plan.spec.name,
        shard.describe(),
        wall,
        ran as f64 / wall,
        if partial_done > 0 {
            format!("; {partial_done} kept from the interrupted sweep")
        } else {
            String::new()
        },
        a.out.display()
    );
    // the gate in one sentence (how many failed, against what threshold), then the failures
    // by check and which runs failed
    let on = stdout_colour();
    // a shard's share alone does not judge the plan: the merge does, unless --shard-gate
    let judged = !shard.partial() || a.shard_gate;
    if judged {
        outln!(
            "  gate {}",
            paint(
                &report::summary::gate_sentence(&summaries, &info.gate, ok),
                if ok { GREEN } else { RED },
                on
            )
        );
    } else {
        outln!(
            "  partial: the gate is decided by merge (this shard alone: {})",
            report::summary::gate_sentence(&summaries, &info.gate, ok)
        );
    }
    let by_check = report::summary::failures_by_check(&summaries);
    for (check, count) in &by_check {
        if *check == "error" {
            outln!("  {}: {count} run(s)", paint("broke (error)", RED, on));
        } else {
            outln!(
                "  {}: {count} run(s)",
                paint(&format!("failed {check}"), RED, on)
            );
        }
    }
    let mut failed: Vec<&exec::RunSummary> = summaries
        .iter()
        .filter(|s| s.verdict == "fail" || s.verdict == "error")
        .collect();
    failed.sort_by(|a, b| report::summary::worst_key(a).total_cmp(&report::summary::worst_key(b)));
    if !failed.is_empty() {
        outln!(
            "  runs that failed, worst first (replay: quadpulley run --from-sweep SWEEP --id ID):"
        );
    }
    for s in &failed {
        outln!(
            "    {} {}: {} [{}]",
            s.id,
            report::summary::run_words(s),
            if s.verdict == "error" {
                "broke".to_string()
            } else {
                s.failed_checks.join(", ")
            },
            paint(&s.verdict, RED, on)
        );
    }
    let xfail: Vec<&exec::RunSummary> = summaries.iter().filter(|s| s.verdict == "xfail").collect();
    if !xfail.is_empty() {
        outln!(
            "  {}",
            paint("failed as expected (expect = \"fail\"):", YELLOW, on)
        );
    }
    for s in &xfail {
        outln!("    {} {}", s.id, report::summary::run_words(s));
    }
    outln!("  report: {}", a.out.join("report.html").display());
    Ok(ok || !judged)
}

/// The colour of a run's verdict.
fn verdict_colour(v: &str) -> &'static str {
    match v {
        "pass" => GREEN,
        "xfail" => YELLOW,
        _ => RED,
    }
}
