//! `quadpulley completions SHELL` (clap_complete) and `quadpulley man` (clap_mangen): both
//! generated from the same clap definition that parses the command line.

use super::out::emit;
use crate::CliError;

/// Arguments of `completions`.
#[derive(clap::Args)]
pub struct CompletionsArgs {
    /// The shell to complete for.
    shell: clap_complete::Shell,
}

/// Arguments of `man`.
#[derive(clap::Args)]
pub struct ManArgs {}

/// Prints the completion script of `shell` for `cli` (the whole command line).
pub fn completions(a: CompletionsArgs, mut cli: clap::Command) -> Result<(), CliError> {
    let mut buf = Vec::new();
    let name = cli.get_name().to_string();
    clap_complete::generate(a.shell, &mut cli, name, &mut buf);
    emit(&String::from_utf8_lossy(&buf))
}

/// Prints the man page (roff) of `cli`: synopsis, options and the list of subcommands
/// (`quadpulley help COMMAND` gives each one's options).
pub fn man(_: ManArgs, cli: clap::Command) -> Result<(), CliError> {
    let mut buf = Vec::new();
    clap_mangen::Man::new(cli)
        .render(&mut buf)
        .map_err(|e| CliError::Io(format!("cannot render the man page: {e}")))?;
    emit(&String::from_utf8_lossy(&buf))
}
