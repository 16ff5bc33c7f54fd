//! `quadpulley merge`: shard folders of one plan into one set of outputs.

use super::out::{GREEN, RED, outln, paint, stdout_colour};
use crate::CliError;
use std::path::PathBuf;

/// Arguments of `merge`.
#[derive(clap::Args)]
pub struct MergeArgs {
    /// Shard output folders.
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Also append a Markdown summary to this file.
    #[arg(long)]
    summary: Option<PathBuf>,
}

pub fn run(a: MergeArgs) -> Result<bool, CliError> {
    let MergeArgs { dirs, out, summary } = a;
    let m = quadpulley::sweep::merge::merge(&dirs, &out, summary.as_deref())
        .map_err(CliError::Input)?;
    let on = stdout_colour();
    outln!(
        "merged {} shard(s) into {}: gate {}",
        dirs.len(),
        out.display(),
        paint(
            &quadpulley::report::summary::gate_sentence(&m.runs, &m.gate, m.ok),
            if m.ok { GREEN } else { RED },
            on
        )
    );
    for (check, count) in quadpulley::report::summary::failures_by_check(&m.runs) {
        let what = if check == "error" {
            "broke (error)".to_string()
        } else {
            format!("failed {check}")
        };
        outln!("  {}: {count} run(s)", paint(&what, RED, on));
    }
    Ok(m.ok)
}
