//! The standard streams: [`emit`] and [`outln!`] to standard output (a closed pipe ends the
//! output quietly), [`errln!`] to standard error (never a panic), the coloured verdict line.

use crate::CliError;
use std::io::Write;

/// Writes to standard output. A closed pipe (`| head`) ends the output quietly, as other
/// command-line tools do: the work is done and the exit code stays the verdict's. Any other
/// failure (a full disk) is an I/O error.
pub fn emit(text: &str) -> Result<(), CliError> {
    let mut o = std::io::stdout().lock();
    match o.write_all(text.as_bytes()).and_then(|_| o.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(CliError::Io(format!(
            "cannot write to the standard output: {e}"
        ))),
        _ => Ok(()),
    }
}

/// Whether a stream (`tty`: whether it is a terminal) takes colour: `NO_COLOR` set (not empty)
/// says never; `CLICOLOR_FORCE` set (not empty, not `0`) says even in a pipe; else a terminal.
pub fn colour_on(tty: bool) -> bool {
    let set = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty());
    if set("NO_COLOR").is_some() {
        return false;
    }
    set("CLICOLOR_FORCE").is_some_and(|v| v != "0") || tty
}

/// Whether standard output takes colour ([`colour_on`]).
pub fn stdout_colour() -> bool {
    colour_on(std::io::IsTerminal::is_terminal(&std::io::stdout()))
}

/// `text` in the SGR colour `code` (`"1;31"` bold red) when `on`.
pub fn paint(text: &str, code: &str, on: bool) -> String {
    if on {
        format!("\x1b[{code}m{text}\x1b[0m")
    } else {
        text.to_string()
    }
}

/// Bold green.
pub const GREEN: &str = "1;32";
/// Bold red.
pub const RED: &str = "1;31";
/// Yellow.
pub const YELLOW: &str = "33";

/// The verdict line in green or red on a terminal (not with `NO_COLOR` set, nor in a pipe).
pub fn coloured(text: &str, passed: bool) -> String {
    let (first, rest) = text.split_once('\n').unwrap_or((text, ""));
    let code = if passed { GREEN } else { RED };
    if !stdout_colour() {
        return text.to_string();
    }
    format!("{}\n{rest}", paint(first, code, true))
}

/// `Ok(false)` when standard output was closed (stop quietly), an error for other failures.
pub fn written(r: std::io::Result<()>) -> Result<bool, CliError> {
    match r {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(false),
        Err(e) => Err(CliError::Io(format!(
            "cannot write to the standard output: {e}"
        ))),
    }
}

/// `println!` through [`emit`], returning its error.
macro_rules! outln {
    ($($t:tt)*) => { $crate::cmd::out::emit(&format!("{}\n", format_args!($($t)*)))? };
}

/// `eprintln!` that never panics: a message lost on a closed standard error is not a failure.
macro_rules! errln {
    ($($t:tt)*) => {{ use ::std::io::Write as _; let _ = writeln!(::std::io::stderr(), $($t)*); }};
}

pub(crate) use {errln, outln};
