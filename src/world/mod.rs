//! World files: one scenario each (vehicle, cable, MPC settings, start and goal, obstacles,
//! simulation and gate thresholds), in TOML.
//!
//! Every field has a default, the paper's value (Table 2 with the errata of
//! `conventions.md`), except `name`. Unknown fields are errors. Every error names the file, the line
//! and column, and the dotted path of the field, and says why. The parsed [`WorldFile`] with its
//! defaults filled in is the *resolved* world recorded in every output.
//!
//! The paper's Fig. 2 scenario is built in ([`DEFAULT_WORLD`], also `worlds/paper-fig2.toml`).

mod error;
mod input;
mod obstacle;
mod path;
mod schema;
mod validate;

pub use error::{WorldError, parse_error, user_message, user_message_at};
pub use input::{MAX_INPUT_BYTES, read_input};
pub use path::{FieldPath, Segment};
pub use schema::*;
pub use validate::limits;
use validate::{check_start_clear, resolve_plates, validate};

pub use obstacle::{Axis, Body, Plate, pose_of, quat_of};

use crate::model::{Input, Params};
use std::path::Path;

/// The built-in default world: the paper's Fig. 2 tunnel.
pub const DEFAULT_WORLD: &str = include_str!("../../worlds/paper-fig2.toml");
/// Name shown for the built-in world in error messages.
pub const DEFAULT_WORLD_NAME: &str = "<built-in paper-fig2>";

/// A validated world, ready to run.
#[derive(Clone, Debug)]
pub struct World {
    /// The resolved file contents.
    pub spec: WorldFile,
    /// Where it came from.
    pub source: String,
    /// Resolved plates.
    pub plates: Vec<Plate>,
}

impl World {
    /// The built-in paper world.
    pub fn default_world() -> Self {
        Self::from_str(DEFAULT_WORLD, DEFAULT_WORLD_NAME).expect("the built-in world is valid")
    }

    /// Reads and validates a world file.
    pub fn from_path(path: &Path) -> Result<Self, WorldError> {
        let text = read_input(path)?;
        Self::from_str(&text, &path.display().to_string())
    }

    /// Parses and validates world-file text; `file` names it in errors.
    pub fn from_str(text: &str, file: &str) -> Result<Self, WorldError> {
        if toml::from_str::<toml::Table>(text).is_ok_and(|t| t.contains_key("base")) {
            return Err(WorldError::at(
                text,
                file,
                "base",
                "this is a sweep file, not a world: give it to `quadpulley sweep` (or `plan`, `check`, `run --from-sweep FILE --id ID`)".into(),
            ));
        }
        let spec: WorldFile = toml::from_str(text).map_err(|e| parse_error(text, file, &e))?;
        Self::from_spec(spec, text, file)
    }

    /// Validates an already-parsed spec; `text` is used to locate fields in errors.
    pub fn from_spec(spec: WorldFile, text: &str, file: &str) -> Result<Self, WorldError> {
        let world = Self::from_spec_unplaced(spec, text, file)?;
        world.check_start_clear(text)?;
        Ok(world)
    }

    /// Validates a spec's fields and limits, but not where its start and goal are: a world
    /// whose start or goal meets a plate is returned (see [`World::check_start_clear`]).
    pub fn from_spec_unplaced(spec: WorldFile, text: &str, file: &str) -> Result<Self, WorldError> {
        let err = |field: &str, message: String| WorldError::at(text, file, field, message);
        validate(&spec).map_err(|(f, m)| err(&f, m))?;
        let plates = resolve_plates(&spec).map_err(|(f, m)| err(&f, m))?;
        Ok(World {
            spec,
            source: file.into(),
            plates,
        })
    }

    /// Whether the start and the goal keep every body clear of every plate; `Err` names the
    /// body and the plate.
    pub fn check_start_clear(&self, text: &str) -> Result<(), WorldError> {
        check_start_clear(self).map_err(|(f, m)| WorldError::at(text, &self.source, &f, m))
    }

    /// This world with `--set PATH=VALUE` overrides applied (dotted paths of the resolved
    /// world, as in sweeps; the value in TOML syntax on one line, a bare word taken as a
    /// string), validated as a file is. Errors name the override (`--set PATH`).
    pub fn with_overrides(&self, sets: &[String]) -> Result<World, WorldError> {
        if sets.is_empty() {
            return Ok(self.clone());
        }
        let bad = |field: &str, m: String| WorldError {
            file: "command line".into(),
            line: None,
            column: None,
            field: field.into(),
            message: m,
        };
        let mut value = toml::Value::try_from(&self.spec)
            .map_err(|e| bad("--set", format!("cannot represent the world: {e}")))?;
        for s in sets {
            let Some((path, text)) = s.split_once('=') else {
                return Err(bad("--set", format!("`{s}`: expected PATH=VALUE")));
            };
            let (path, text) = (path.trim(), text.trim());
            let field = format!("--set {path}");
            if text.contains(['\n', '\r']) {
                return Err(bad(
                    &field,
                    "the value must be on one line (a line break would hide a second setting)"
                        .into(),
                ));
            }
            let target = FieldPath::parse(path).map_err(|m| bad(&field, m))?;
            let v = match toml::from_str::<toml::Table>(&format!("v = {text}")) {
                Ok(mut t) => t.remove("v").expect("the key just written"),
                Err(e) => {
                    let word = !text.is_empty()
                        && !text.starts_with(|c: char| c.is_ascii_digit() || "+-.".contains(c))
                        && text
                            .chars()
                            .all(|c| c.is_ascii_alphanumeric() || "-_".contains(c));
                    if !word {
                        let why = error::user_message_at(path, e.message());
                        return Err(bad(&field, format!("`{text}` {why}")));
                    }
                    toml::Value::String(text.to_string())
                }
            };
            target.set(&mut value, v).map_err(|m| bad(&field, m))?;
            // each override on its own, so that a bad one is named
            check_schema(&value).map_err(|(f, m)| {
                let inner = if f == path || f == "<file>" {
                    String::new()
                } else {
                    format!("`{f}` ")
                };
                bad(&field, format!("{inner}{m}"))
            })?;
            // the text's parser takes what the value's may not (an array too long)
            value
                .clone()
                .try_into::<WorldFile>()
                .map_err(|e: toml::de::Error| {
                    bad(&field, error::user_message_at(path, e.message()))
                })?;
        }
        let spec: WorldFile = value
            .try_into()
            .map_err(|e: toml::de::Error| bad("--set", error::user_message(e.message())))?;
        World::from_spec(spec, "", &self.source).map_err(|e| WorldError {
            file: format!("{} with --set", self.source),
            ..e
        })
    }

    /// Planner parameters.
    pub fn params(&self) -> Params {
        let mut p = self.spec.vehicle.params();
        p.attachment_offset = self.spec.mpc.attachment_offset.unwrap_or_default();
        p
    }

    /// The plant's parameters: the planner's, with `[plant_vehicle]` applied.
    pub fn plant_params(&self) -> Params {
        let mut p = self.params();
        // the rapier plant attaches the cable itself (plant_vehicle.attachment_offset)
        p.attachment_offset = [0.0; 3];
        let o = &self.spec.plant_vehicle;
        p.m_q = o.mass_quadrotor.unwrap_or(p.m_q);
        p.m_l = o.mass_load.unwrap_or(p.m_l);
        p.inertia = o.inertia.unwrap_or(p.inertia);
        p.i_p = o.pulley_inertia.unwrap_or(p.i_p);
        p.r = o.pulley_radius.unwrap_or(p.r);
        p
    }

    /// Reference input `u_des`.
    pub fn u_des(&self) -> Input {
        let p = self.params();
        match &self.spec.mpc.u_des {
            UDesSpec::Named(UDesName::Hover) => p.hover_input(),
            UDesSpec::Named(UDesName::Paper) => p.paper_u_des(),
            UDesSpec::Values(v) => *v,
        }
    }

    /// The resolved world as TOML.
    pub fn resolved_toml(&self) -> String {
        toml::to_string(&self.spec).expect("a world serializes")
    }
}

/// Whether a TOML value is a world of the schema; `Err` gives the innermost field's dotted
/// path and what is wrong. The value goes through text so that the parser locates the field.
fn check_schema(value: &toml::Value) -> Result<(), (String, String)> {
    let text = toml::to_string(value).map_err(|e| ("--set".to_string(), e.to_string()))?;
    match toml::from_str::<WorldFile>(&text) {
        Ok(_) => Ok(()),
        Err(e) => {
            let w = parse_error(&text, "", &e);
            Err((w.field, w.message))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model;

    #[test]
    fn default_world_is_the_paper() {
        let w = World::default_world();
        assert_eq!(w.spec.mpc.horizon, 60);
        assert_eq!(w.plates.len(), 2);
        assert_eq!(
            w.spec.initial.state(),
            model::hanging_state([0.0, 0.0, 1.0], 1.0)
        );
        assert_eq!(
            w.spec.goal.state(),
            model::hanging_state([6.0, 0.0, 1.0], 1.0)
        );
    }

    #[test]
    fn unknown_field_names_line_and_field() {
        let text = "name = \"t\"\n[mpc]\nhorizon = 10\nhorizn = 3\n";
        let e = World::from_str(text, "t.toml").unwrap_err();
        assert_eq!(e.line, Some(4), "{e}");
        assert!(e.field.contains("horizn"), "{e}");
        assert!(e.to_string().starts_with("t.toml:4:"), "{e}");
    }

    #[test]
    fn wrong_type_names_field() {
        let text = "name = \"t\"\n[vehicle]\nmass_load = \"heavy\"\n";
        let e = World::from_str(text, "t.toml").unwrap_err();
        assert_eq!(e.line, Some(3), "{e}");
        assert_eq!(e.field, "vehicle.mass_load", "{e}");
    }

    #[test]
    fn semantic_errors_are_located() {
        let cases = [
            (
                "name = \"t\"\n[vehicle]\nmass_load = -0.1\n",
                "vehicle.mass_load",
                3,
            ),
            (
                "name = \"t\"\n[cable]\nlength_min = 0.5\nlength_max = 0.2\n",
                "cable.length_max",
                4,
            ),
            ("name = \"t\"\n[mpc]\nhorizon = 0\n", "mpc.horizon", 3),
            ("name = \"t\"\n[mpc]\ndt = -0.04\n", "mpc.dt", 3),
            (
                "name = \"t\"\n[[obstacles.plates]]\nname = \"a\"\nnormal = \"z\"\nat = 1.0\nx = [1.0, 1.0]\ny = [0.0, 1.0]\n",
                "obstacles.plates[0].x",
                6,
            ),
        ];
        for (text, field, line) in cases {
            let e = World::from_str(text, "t.toml").unwrap_err();
            assert_eq!(e.field, field, "{e}");
            assert_eq!(e.line, Some(line), "{e}");
        }
    }

    #[test]
    fn start_inside_obstacle_is_rejected() {
        let text = "name = \"t\"\n[[obstacles.plates]]\nname = \"a\"\nnormal = \"z\"\nat = 1.5\nx = [-1.0, 1.0]\ny = [-1.0, 1.0]\n";
        let e = World::from_str(text, "t.toml").unwrap_err();
        assert_eq!(e.field, "obstacles.plates[0]", "{e}");
        assert_eq!(e.line, Some(2), "{e}");
    }

    #[test]
    fn resolved_world_round_trips() {
        let w = World::default_world();
        let again = World::from_str(&w.resolved_toml(), "resolved").unwrap();
        assert_eq!(again.spec, w.spec);
    }
}
