//! `quadpulley merge`: shard folders of one plan into one set of outputs.

use super::out::outln;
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
