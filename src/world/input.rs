//! Reading an input file (world, sweep, falsification spec) with a cap on its size, so that
//! `/dev/zero` or a huge file is refused before it is read.

use super::WorldError;
use std::io::Read;
use std::path::Path;

/// Largest input file this tool reads (4 MiB; the largest shipped world is a few kB).
pub const MAX_INPUT_BYTES: u64 = 4 << 20;

/// The text of an input file: a regular file of at most [`MAX_INPUT_BYTES`], in UTF-8. `Err`
/// names the file (field `<file>`) and says why, before reading more than the cap.
pub fn read_input(path: &Path) -> Result<String, WorldError> {
    let file = path.display().to_string();
    let fail = |message: String| WorldError {
        file: file.clone(),
        line: None,
        column: None,
        field: "<file>".into(),
        message,
    };
    let meta = std::fs::metadata(path).map_err(|e| fail(format!("cannot read: {e}")))?;
    if !meta.is_file() {
        return Err(fail(
            "cannot read: not a regular file (a device, a pipe or a folder)".into(),
        ));
    }
    let too_big = || {
        fail(format!(
            "is larger than the {} MiB this tool reads as an input",
            MAX_INPUT_BYTES >> 20
        ))
    };
    if meta.len() > MAX_INPUT_BYTES {
        return Err(too_big());
    }
    // the file may grow after the check: read at most one byte beyond the cap
    let f = std::fs::File::open(path).map_err(|e| fail(format!("cannot read: {e}")))?;
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    f.take(MAX_INPUT_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| fail(format!("cannot read: {e}")))?;
    if bytes.len() as u64 > MAX_INPUT_BYTES {
        return Err(too_big());
    }
    String::from_utf8(bytes).map_err(|e| {
        fail(format!(
            "is not UTF-8 text (invalid byte at offset {})",
            e.utf8_error().valid_up_to()
        ))
    })
}
