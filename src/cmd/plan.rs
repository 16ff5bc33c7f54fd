//! `quadpulley plan`: the runs of a sweep with their IDs and parameters.

use super::out::outln;
use crate::CliError;
use std::path::PathBuf;

/// Arguments of `plan`.
#[derive(clap::Args)]
pub struct PlanArgs {
    /// Sweep file (TOML).
    sweep: PathBuf,
    /// Print JSON lines instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(a: PlanArgs) -> Result<(), CliError> {
    let PlanArgs { sweep, json } = a;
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
                    .map(|(k, v)| format!("{k}={}", quadpulley::report::summary::param_text(v)))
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
