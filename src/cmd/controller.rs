//! `quadpulley controller`: the built-in planner as a controller protocol server on stdin and
//! stdout, for `--controller 'quadpulley controller'` (the protocol's own test) or for any
//! other tool that speaks it.

use super::load_world;
use crate::CliError;
use std::path::PathBuf;

/// Arguments of `controller`.
#[derive(clap::Args)]
pub struct ControllerArgs {
    /// Plan with this world's model and settings instead of the world the hello sends.
    #[arg(long)]
    world: Option<PathBuf>,
}

/// Serves one run.
pub fn run(a: ControllerArgs) -> Result<(), CliError> {
    let world = match &a.world {
        Some(p) => Some(load_world(Some(p))?),
        None => None,
    };
    let stdin = std::io::stdin().lock();
    let stdout = std::io::stdout().lock();
    quadpulley::controller::server::serve(stdin, stdout, world)
        .map_err(|e| CliError::Input(format!("controller: {e}")))
}
