//! `quadpulley schema`: the JSON Schema of a world, sweep or falsification file, generated
//! from the serde types that parse them (schemars), so it cannot drift from the parser.

use super::out::emit;
use crate::CliError;
use quadpulley::sweep::SweepFile;
use quadpulley::world::WorldFile;

/// Which file format.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Kind {
    /// A world file (`worlds/*.toml`).
    World,
    /// A sweep file (`worlds/sweeps/*.toml`).
    Sweep,
    /// A falsification spec (`worlds/falsify/*.toml`): a sweep file whose `[falsify]` table
    /// `quadpulley falsify` reads.
    Falsify,
}

/// Arguments of `schema`.
#[derive(clap::Args)]
pub struct SchemaArgs {
    /// The format whose schema to print.
    kind: Kind,
}

/// The schema of one format, as JSON (draft 2020-12).
pub fn schema(kind: Kind) -> serde_json::Value {
    let (mut s, title) = match kind {
        Kind::World => (schemars::schema_for!(WorldFile), "quadpulley world"),
        Kind::Sweep => (schemars::schema_for!(SweepFile), "quadpulley sweep"),
        Kind::Falsify => (
            schemars::schema_for!(SweepFile),
            "quadpulley falsification spec",
        ),
    };
    // The type's name is a Rust detail: the title says which file it describes.
    s.insert("title".into(), title.into());
    s.to_value()
}

pub fn run(a: SchemaArgs) -> Result<(), CliError> {
    let text = serde_json::to_string_pretty(&schema(a.kind)).expect("a schema serializes");
    emit(&format!("{text}\n"))
}
