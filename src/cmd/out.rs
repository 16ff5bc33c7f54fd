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

/// The verdict line in green or red on a terminal (not with `NO_COLOR` set, nor in a pipe).
pub fn coloured(text: &str, passed: bool) -> String {
    let tty = std::io::IsTerminal::is_terminal(&std::io::stdout());
    if !tty || std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty()) {
        return text.to_string();
    }
    let (first, rest) = text.split_once('\n').unwrap_or((text, ""));
    let code = if passed { "1;32" } else { "1;31" };
    format!("\x1b[{code}m{first}\x1b[0m\n{rest}")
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
