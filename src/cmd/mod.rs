//! The commands of the binary, one module each: its arguments beside the function that runs
//! it.

pub mod bench;
pub mod check;
pub mod falsify;
pub mod margin;
pub mod merge;
pub mod model;
pub mod out;
pub mod plan;
pub mod run;
pub mod sweep;

use crate::CliError;
use quadpulley::world::World;
use std::path::PathBuf;

/// The world of a file, or the built-in world when none is given.
pub fn load_world(path: Option<&PathBuf>) -> Result<World, CliError> {
    match path {
        Some(p) => World::from_path(p).map_err(CliError::World),
        None => Ok(World::default_world()),
    }
}
