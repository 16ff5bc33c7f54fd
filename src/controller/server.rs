//! The built-in planner as a protocol server (`quadpulley controller`): reads the tool's lines
//! on `input`, answers on `output`. It flies the world of the hello unless given one, so a run
//! through the protocol plans exactly as the in-process run; given another world, it plans
//! with that world's model and settings (a planner that believes other parameters than the
//! plant has).

use super::protocol::{self, SolverReport, quote};
use super::{Builtin, Controller};
use crate::model::{NU, NX};
use crate::world::{World, WorldFile};
use serde_json::{Value, json};
use std::io::{BufRead, Write};

/// The planner a world asks for, with its initial plan.
pub fn planner(world: &World) -> crate::solver::Mpc {
    crate::solver::Mpc::of_world(world)
}

/// Serves one run: the hello, the steps, until `bye` or the end of `input`. An error is a
/// sentence (the caller exits with it); a line is never longer than
/// [`protocol::MAX_LINE_BYTES`] before it is refused.
pub fn serve(
    input: impl BufRead,
    mut output: impl Write,
    world: Option<World>,
) -> Result<(), String> {
    let mut lines = input.split(b'\n');
    let mut next = || -> Result<Option<Vec<u8>>, String> {
        for l in lines.by_ref() {
            let l = l.map_err(|e| format!("cannot read stdin: {e}"))?;
            if l.len() > protocol::MAX_LINE_BYTES {
                return Err(format!("a line of {} bytes: too long", l.len()));
            }
            if !l.iter().all(u8::is_ascii_whitespace) {
                return Ok(Some(l));
            }
        }
        Ok(None)
    };
    let Some(hello) = next()? else {
        return Ok(());
    };
    let m = protocol::object(&hello).map_err(|e| format!("hello {}: {e}", quote(&hello)))?;
    if m.get("type").and_then(Value::as_str) != Some("hello") {
        return Err(format!(
            "the first line must be a hello, got {}",
            quote(&hello)
        ));
    }
    let world = match world {
        Some(w) => w,
        None => {
            let spec: WorldFile =
                serde_json::from_value(m.get("world").cloned().unwrap_or_default())
                    .map_err(|e| format!("the hello's world: {e}"))?;
            World::from_spec_unplaced(spec, "", "<the hello's world>")
                .map_err(|e| format!("the hello's world: {e}"))?
        }
    };
    let h = m
        .get("plant_step")
        .and_then(Value::as_f64)
        .unwrap_or(world.spec.simulation.step);
    let mut mpc = planner(&world);
    let mut ctl = Builtin::new(&world, &mut mpc, h);
    let mut say = |v: &Value| -> Result<(), String> {
        let mut line = serde_json::to_vec(v).expect("numbers and strings");
        line.push(b'\n');
        output
            .write_all(&line)
            .and_then(|_| output.flush())
            .map_err(|e| format!("cannot write stdout: {e}"))
    };
    say(&json!({
        "type": "hello",
        "protocol": protocol::VERSION,
        "name": "quadpulley-builtin",
        "version": env!("CARGO_PKG_VERSION"),
    }))?;
    while let Some(line) = next()? {
        let m = protocol::object(&line).map_err(|e| format!("{}: {e}", quote(&line)))?;
        match m.get("type").and_then(Value::as_str) {
            Some("bye") => return Ok(()),
            Some("step") => {}
            _ => return Err(format!("expected a step or a bye, got {}", quote(&line))),
        }
        let bad = |e: String| format!("step {}: {e}", quote(&line));
        let k = m.get("k").and_then(Value::as_u64).unwrap_or(0) as usize;
        let t = m
            .get("t")
            .and_then(Value::as_f64)
            .ok_or_else(|| bad("no time \"t\"".into()))?;
        let x =
            protocol::numbers::<NX>(m.get("x").unwrap_or(&Value::Null), "\"x\"").map_err(bad)?;
        let u_applied = match m.get("u_applied") {
            Some(v) => protocol::numbers::<NU>(v, "\"u_applied\"").map_err(bad)?,
            None => [0.0; NU],
        };
        let r = ctl.step(k, t, &x, &u_applied).map_err(|f| f.message)?;
        let plan = ctl.plan();
        let mut reply = json!({
            "u": r.u,
            "solve_ms": r.info.time_ms,
            "solver": SolverReport::of(&r.info, r.fallback),
        });
        // a plan that broke down to non-finite numbers is not sent (JSON has no NaN)
        if plan.iter().flatten().all(|v| v.is_finite()) {
            reply["plan"] = json!(plan);
        }
        if let Some(e) = r.force_estimate {
            reply["estimate"] = json!(e);
        }
        say(&reply)?;
    }
    Ok(())
}
