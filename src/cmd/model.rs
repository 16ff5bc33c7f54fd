//! `quadpulley model`: the model's derivative and one RK4 step, line by line.

use super::load_world;
use super::out::written;
use crate::CliError;
use quadpulley::model::{self, Input, NU, NX, State};
use std::io::{BufRead, Read, Write};
use std::path::PathBuf;

/// Arguments of `model`.
#[derive(clap::Args)]
pub struct ModelArgs {
    /// World whose parameters and dt to use (default: the built-in world).
    #[arg(long)]
    world: Option<PathBuf>,
}

/// The longest line `model` reads from standard input: a line of 25 numbers in full precision
/// is under 1 kB.
const MODEL_MAX_LINE: usize = 64 * 1024;

/// One line of `model`'s input, `{"x": [NX numbers], "u": [NU numbers]}`, checked field by
/// field so that a message names the field and what it must be.
fn model_line(line: &str) -> Result<(State, Input), String> {
    let v: serde_json::Value = serde_json::from_str(line).map_err(|e| {
        format!(
            "not a JSON object {{\"x\": [{NX} numbers], \"u\": [{NU} numbers]}} (column {})",
            e.column()
        )
    })?;
    let serde_json::Value::Object(map) = v else {
        return Err(format!(
            "a line must be a JSON object {{\"x\": [{NX} numbers], \"u\": [{NU} numbers]}}"
        ));
    };
    if let Some(k) = map.keys().find(|k| *k != "x" && *k != "u") {
        return Err(format!("unknown field `{k}`: a line has only `x` and `u`"));
    }
    let numbers = |name: &str, n: usize| -> Result<Vec<f64>, String> {
        let must = format!("`{name}` must be a list of {n} numbers");
        let arr = match map.get(name) {
            None => return Err(format!("missing field `{name}`: {must}")),
            Some(serde_json::Value::Array(a)) => a,
            Some(_) => return Err(must),
        };
        if arr.len() != n {
            return Err(format!("{must}, got {}", arr.len()));
        }
        arr.iter()
            .enumerate()
            .map(|(i, e)| {
                e.as_f64()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| format!("`{name}[{i}]` must be a finite number"))
            })
            .collect()
    };
    let x: State = numbers("x", NX)?.try_into().unwrap_or([0.0; NX]);
    let u: Input = numbers("u", NU)?.try_into().unwrap_or([0.0; NU]);
    Ok((x, u))
}

/// Reads one line of at most `max` bytes (without its newline) into `buf`; `Ok(false)` at the
/// end of the input. A longer line is an error before it is read whole.
fn read_bounded_line(r: &mut impl BufRead, buf: &mut Vec<u8>, max: usize) -> Result<bool, String> {
    buf.clear();
    let n = r
        .by_ref()
        .take(max as u64 + 1)
        .read_until(b'\n', buf)
        .map_err(|e| e.to_string())?;
    if n == 0 {
        return Ok(false);
    }
    if buf.last() == Some(&b'\n') {
        buf.pop();
    } else if buf.len() > max {
        return Err(format!("a line is longer than {max} bytes"));
    }
    Ok(true)
}

pub fn run(a: ModelArgs) -> Result<(), CliError> {
    let ModelArgs { world } = a;
    let w = load_world(world.as_ref())?;
    let prm = w.params();
    let dt = w.spec.mpc.dt;
    let stdin = std::io::stdin();
    let mut input = stdin.lock();
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let mut buf = Vec::new();
    for i in 1.. {
        let bad = |m: String| CliError::Input(format!("stdin:{i}: {m}"));
        if !read_bounded_line(&mut input, &mut buf, MODEL_MAX_LINE).map_err(bad)? {
            break;
        }
        let line = std::str::from_utf8(&buf).map_err(|_| bad("not UTF-8 text".into()))?;
        if line.trim().is_empty() {
            continue;
        }
        let (x, u) = model_line(line).map_err(bad)?;
        let value = match (model::dynamics(&prm, &x, &u), model::rk4(&prm, &x, &u, dt)) {
            (Ok(xd), Ok(xn)) => serde_json::json!({ "xdot": xd, "x_next": xn }),
            (Err(e), _) | (_, Err(e)) => serde_json::json!({ "error": e.to_string() }),
        };
        if !written(writeln!(out, "{value}"))? {
            return Ok(());
        }
    }
    written(out.flush()).map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_lines_are_checked_field_by_field_in_words() {
        let ok = format!("{{\"x\": {:?}, \"u\": {:?}}}", vec![0.0; NX], vec![1.0; NU]);
        assert!(model_line(&ok).is_ok());
        let cases = [
            ("[1, 2]", "JSON object"),
            ("{\"x\": 1, \"u\": []}", "`x` must be a list of 20 numbers"),
            ("{\"x\": [], \"u\": []}", "got 0"),
            ("{\"u\": []}", "missing field `x`"),
            ("{\"x\": [], \"u\": [], \"v\": 1}", "unknown field `v`"),
            ("{\"x\": [\"a\"", "not a JSON object"),
        ];
        for (line, want) in cases {
            let e = model_line(line).unwrap_err();
            assert!(e.contains(want), "{line}: {e}");
            assert!(!e.contains("f64") && !e.contains("expected"), "{line}: {e}");
        }
        let bad = ok.replacen("0.0", "\"z\"", 1);
        assert!(
            model_line(&bad)
                .unwrap_err()
                .contains("`x[0]` must be a finite number")
        );
    }

    #[test]
    fn a_line_without_end_is_refused_before_it_is_read_whole() {
        // an endless line: only `max + 1` bytes are ever taken from it
        let mut endless = std::io::BufReader::new(std::io::repeat(b'0'));
        let mut buf = Vec::new();
        let e = read_bounded_line(&mut endless, &mut buf, 1000).unwrap_err();
        assert!(e.contains("longer than 1000 bytes"), "{e}");
        assert_eq!(buf.len(), 1001);
        let mut two = "ab\ncd".as_bytes();
        assert!(read_bounded_line(&mut two, &mut buf, 10).unwrap());
        assert_eq!(buf, b"ab");
        assert!(read_bounded_line(&mut two, &mut buf, 10).unwrap());
        assert_eq!(buf, b"cd");
        assert!(!read_bounded_line(&mut two, &mut buf, 10).unwrap());
    }
}
