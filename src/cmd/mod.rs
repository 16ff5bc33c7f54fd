//! The commands of the binary, one module each: its arguments beside the function that runs
//! it.

pub mod bench;
pub mod check;
pub mod completions;
pub mod controller;
pub mod falsify;
pub mod margin;
pub mod merge;
pub mod model;
pub mod out;
pub mod plan;
pub mod run;
pub mod schema;
pub mod sweep;

use crate::CliError;
use quadpulley::world::World;
use std::path::PathBuf;

/// Where a world flies an external controller, starts it once and says goodbye, so that a
/// search (`falsify`, `margin`) with a controller that cannot start ends with exit 2 before any
/// run instead of counting every run as failed.
pub fn probe_controller(w: &World) -> Result<(), CliError> {
    use quadpulley::controller::Controller;
    if w.spec.controller.is_none() {
        return Ok(());
    }
    let mut e =
        quadpulley::controller::external::External::start(w, None).map_err(CliError::Input)?;
    e.finish(&serde_json::json!({ "outcome": "probe", "verdict": null }));
    Ok(())
}

/// Puts the command line's `--controller 'CMD ARGS'` (split as a POSIX shell does) into the
/// world, run in the current folder; the world's own `timeout_s` and `late` are kept.
pub fn with_controller(w: &mut World, command: Option<&str>) -> Result<(), CliError> {
    let Some(c) = command else {
        return Ok(());
    };
    let bad = |why: &str| CliError::Input(format!("--controller {c:?}: {why}"));
    let words = shlex::split(c).ok_or_else(|| bad("unbalanced quotes or a trailing backslash"))?;
    if words.is_empty() {
        return Err(bad("no command"));
    }
    if words.len() > quadpulley::world::limits::MAX_COMMAND_ARGS {
        return Err(bad(&format!(
            "more than {} words",
            quadpulley::world::limits::MAX_COMMAND_ARGS
        )));
    }
    let cwd = std::env::current_dir()
        .map_err(|e| CliError::Io(format!("cannot read the current folder: {e}")))?;
    let spec = w
        .spec
        .controller
        .get_or_insert_with(|| quadpulley::world::ControllerSpec {
            command: Vec::new(),
            timeout_s: 10.0,
            late: Default::default(),
            cwd: None,
        });
    spec.command = words;
    spec.cwd = Some(cwd);
    Ok(())
}

/// `--controller 'CMD ARGS'` as a `--set` override of the whole `[controller]` table (for the
/// commands that build their worlds from overrides).
pub fn controller_set(command: Option<&str>) -> Result<Option<String>, CliError> {
    let mut w = World::default_world();
    with_controller(&mut w, command)?;
    Ok(w.spec.controller.map(|c| {
        let words = toml::Value::Array(c.command.into_iter().map(toml::Value::String).collect());
        let cwd = toml::Value::String(c.cwd.unwrap_or_default().display().to_string());
        format!("controller={{command={words},cwd={cwd}}}")
    }))
}

/// The world of a file, or the built-in world when none is given.
pub fn load_world(path: Option<&PathBuf>) -> Result<World, CliError> {
    match path {
        Some(p) => World::from_path(p).map_err(CliError::World),
        None => Ok(World::default_world()),
    }
}
