//! The controller protocol: JSON lines, one object per line, on the controller's stdin (from
//! the tool) and stdout (its replies). Numbers are written in shortest round-trip form (serde_json
//! formats `f64` with ryu and, with its `float_roundtrip` feature, parses them back exactly), so
//! a state or an input crosses the pipe bit for bit.
//!
//! 1. tool: `{"type":"hello","protocol":1,"seed":..,"dt":..,"state_names":[20],
//!    "input_names":[5],"world":{resolved world},"plates":[resolved plates],..}`; controller:
//!    `{"type":"hello","name":"..","version":".."}` (`protocol` optional, must be 1).
//! 2. per control step, tool: `{"type":"step","k":0,"t":0.0,"x":[20],"u_applied":[5]}` (`x`
//!    the sensor's output in the model's order and SI units; `u_applied` the input flown over
//!    the last interval); controller: `{"u":[5]}` with optionally `"plan":[[20],..]` (predicted
//!    states at t + dt, t + 2 dt, ..), `"solve_ms"`, `"solver":{..}` ([`SOLVER_FIELDS`]),
//!    `"estimate":{"quad_n":[3],"load_n":[3]}` and `"debug"` (anything, ignored).
//! 3. tool: `{"type":"bye","outcome":{..},"verdict":"pass"|"fail"|"xfail"|null}`; then the
//!    controller's stdin closes and it should exit.

use crate::model::estimate::ForceEstimate;
use crate::model::{Input, NU, NX, State};
use crate::solver::qp::QpStatus;
use crate::solver::{StepInfo, StepStatus};
use serde_json::{Map, Value};

/// The protocol's version, in both hellos.
pub const VERSION: u64 = 1;
/// Longest line a controller may write (bytes): a plan of 1,000 nodes is about 0.5 MB.
pub const MAX_LINE_BYTES: usize = 4 << 20;
/// Most nodes of a reply's plan.
pub const MAX_PLAN_NODES: usize = 10_000;
/// Characters of a bad line quoted in an error.
pub const QUOTE_CHARS: usize = 200;
/// The optional fields of a reply's `solver` object.
pub const SOLVER_FIELDS: [&str; 11] = [
    "status",
    "qp_status",
    "sqp_iterations",
    "qp_iterations",
    "qp_failures",
    "qp_cold_restarts",
    "qp_rows",
    "max_slack",
    "linearize_ms",
    "qp_ms",
    "fallback",
];

/// `text` cut to [`QUOTE_CHARS`] characters, for an error message.
pub fn quote(text: &[u8]) -> String {
    let s = String::from_utf8_lossy(text);
    let s = s.trim_end();
    let mut q: String = s.chars().take(QUOTE_CHARS).collect();
    if s.chars().count() > QUOTE_CHARS {
        q += &format!("... ({} bytes)", text.len());
    }
    format!("`{q}`")
}

/// A reply to a step, checked.
#[derive(Clone, Debug, PartialEq)]
pub struct StepReply {
    /// The inputs.
    pub u: Input,
    /// The plan (may be empty).
    pub plan: Vec<State>,
    /// The controller's own solve time (ms).
    pub solve_ms: Option<f64>,
    /// What the controller says of its solver (defaults where not given).
    pub solver: SolverReport,
    /// Its disturbance estimate.
    pub estimate: Option<ForceEstimate>,
}

/// The `solver` object of a reply.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolverReport {
    /// `status`.
    pub status: Option<StepStatus>,
    /// `qp_status`.
    pub qp_status: Option<QpStatus>,
    /// `sqp_iterations`, `qp_iterations`, `qp_failures`, `qp_cold_restarts`, `qp_rows`.
    pub counts: [u64; 5],
    /// `max_slack`, `linearize_ms`, `qp_ms`.
    pub values: [f64; 3],
    /// `fallback`.
    pub fallback: bool,
}

impl SolverReport {
    /// The step's info with the measured reply time `time_ms`.
    pub fn info(&self, time_ms: f64) -> StepInfo {
        let mut i = crate::solver::StepInfo::ok(time_ms);
        i.status = self.status.unwrap_or(StepStatus::Ok);
        i.qp_status = self.qp_status.unwrap_or(QpStatus::Solved);
        i.sqp_iterations = self.counts[0] as usize;
        i.qp_iterations = self.counts[1].min(u32::MAX as u64) as u32;
        i.qp_failures = self.counts[2] as usize;
        i.qp_cold_restarts = self.counts[3] as usize;
        i.qp_rows = self.counts[4] as usize;
        [i.max_slack, i.linearize_ms, i.qp_ms] = self.values;
        i
    }

    /// The object the built-in planner's server sends.
    pub fn of(info: &StepInfo, fallback: bool) -> Value {
        serde_json::json!({
            "status": info.status.as_str(),
            "qp_status": info.qp_status,
            "sqp_iterations": info.sqp_iterations,
            "qp_iterations": info.qp_iterations,
            "qp_failures": info.qp_failures,
            "qp_cold_restarts": info.qp_cold_restarts,
            "qp_rows": info.qp_rows,
            "max_slack": info.max_slack,
            "linearize_ms": info.linearize_ms,
            "qp_ms": info.qp_ms,
            "fallback": fallback,
        })
    }
}

const STEP_STATUSES: [(StepStatus, &str); 4] = [
    (StepStatus::Ok, "ok"),
    (StepStatus::NotConverged, "not_converged"),
    (StepStatus::QpFailed, "qp_failed"),
    (StepStatus::ModelSingular, "model_singular"),
];
const QP_STATUSES: [(QpStatus, &str); 5] = [
    (QpStatus::Solved, "solved"),
    (QpStatus::Inaccurate, "inaccurate"),
    (QpStatus::Infeasible, "infeasible"),
    (QpStatus::MaxIterations, "max_iterations"),
    (QpStatus::NumericalError, "numerical_error"),
];

/// Parses one line into a JSON object, in words for the error.
pub fn object(line: &[u8]) -> Result<Map<String, Value>, String> {
    match serde_json::from_slice::<Value>(line) {
        Ok(Value::Object(m)) => Ok(m),
        Ok(_) => Err("not a JSON object".into()),
        Err(e) => Err(format!("not JSON ({e})")),
    }
}

/// `n` finite numbers from `v`, named `what` in the error.
pub fn numbers<const N: usize>(v: &Value, what: &str) -> Result<[f64; N], String> {
    let Some(a) = v.as_array() else {
        return Err(format!("{what} must be a list of {N} numbers"));
    };
    if a.len() != N {
        return Err(format!("{what} has {} numbers, {N} are needed", a.len()));
    }
    let mut out = [0.0; N];
    for (i, (o, x)) in out.iter_mut().zip(a).enumerate() {
        match x.as_f64() {
            Some(f) if f.is_finite() => *o = f,
            _ => return Err(format!("{what}[{i}] is {x}, not a finite number")),
        }
    }
    Ok(out)
}

/// Checks a reply to a step.
pub fn step_reply(line: &[u8]) -> Result<StepReply, String> {
    let m = object(line)?;
    for k in m.keys() {
        if !["u", "plan", "solve_ms", "solver", "estimate", "debug"].contains(&k.as_str()) {
            return Err(format!(
                "unknown field \"{k}\" (a reply has \"u\" and optionally \"plan\", \"solve_ms\", \"solver\", \"estimate\", \"debug\")"
            ));
        }
    }
    let u = numbers::<NU>(
        m.get("u")
            .ok_or("no \"u\" (the 5 inputs f, Mx, My, Mz, tau)")?,
        "\"u\" (the inputs f, Mx, My, Mz, tau)",
    )?;
    let mut plan = Vec::new();
    if let Some(p) = m.get("plan").filter(|p| !p.is_null()) {
        let nodes = p
            .as_array()
            .ok_or("\"plan\" must be a list of states (lists of 20 numbers)")?;
        if nodes.len() > MAX_PLAN_NODES {
            return Err(format!(
                "\"plan\" has {} states, at most {MAX_PLAN_NODES} are taken",
                nodes.len()
            ));
        }
        for (i, n) in nodes.iter().enumerate() {
            plan.push(numbers::<NX>(n, &format!("\"plan\"[{i}]"))?);
        }
    }
    let solve_ms = match m.get("solve_ms") {
        None | Some(Value::Null) => None,
        Some(v) => Some(
            v.as_f64()
                .filter(|f| f.is_finite() && *f >= 0.0)
                .ok_or("\"solve_ms\" must be a number of milliseconds, at least 0")?,
        ),
    };
    let solver = match m.get("solver") {
        None | Some(Value::Null) => SolverReport::default(),
        Some(v) => solver(v)?,
    };
    let estimate = match m.get("estimate") {
        None | Some(Value::Null) => None,
        Some(v) => {
            let q = v.get("quad_n").ok_or("\"estimate\" needs \"quad_n\"")?;
            let l = v.get("load_n").ok_or("\"estimate\" needs \"load_n\"")?;
            Some(ForceEstimate {
                quad_n: numbers::<3>(q, "\"estimate\".\"quad_n\"")?,
                load_n: numbers::<3>(l, "\"estimate\".\"load_n\"")?,
            })
        }
    };
    Ok(StepReply {
        u,
        plan,
        solve_ms,
        solver,
        estimate,
    })
}

fn solver(v: &Value) -> Result<SolverReport, String> {
    let m = v.as_object().ok_or("\"solver\" must be an object")?;
    let mut r = SolverReport::default();
    for (k, x) in m {
        let bad = |what: &str| format!("\"solver\".\"{k}\" is {x}: {what}");
        match k.as_str() {
            "status" => {
                let s = x.as_str().unwrap_or_default();
                r.status = Some(
                    STEP_STATUSES
                        .iter()
                        .find(|(_, n)| *n == s)
                        .map(|(st, _)| *st)
                        .ok_or_else(|| {
                            bad("one of ok, not_converged, qp_failed, model_singular")
                        })?,
                );
            }
            "qp_status" => {
                let s = x.as_str().unwrap_or_default();
                r.qp_status = Some(
                    QP_STATUSES
                        .iter()
                        .find(|(_, n)| *n == s)
                        .map(|(st, _)| *st)
                        .ok_or_else(|| {
                            bad("one of solved, inaccurate, infeasible, max_iterations, numerical_error")
                        })?,
                );
            }
            "sqp_iterations" | "qp_iterations" | "qp_failures" | "qp_cold_restarts" | "qp_rows" => {
                let i = SOLVER_FIELDS[2..7]
                    .iter()
                    .position(|f| f == k)
                    .expect("listed");
                r.counts[i] = x
                    .as_u64()
                    .filter(|n| *n <= 1 << 32)
                    .ok_or_else(|| bad("a whole number from 0 to 2^32"))?;
            }
            "max_slack" | "linearize_ms" | "qp_ms" => {
                let i = SOLVER_FIELDS[7..10]
                    .iter()
                    .position(|f| f == k)
                    .expect("listed");
                r.values[i] = x
                    .as_f64()
                    .filter(|f| f.is_finite())
                    .ok_or_else(|| bad("a finite number"))?;
            }
            "fallback" => r.fallback = x.as_bool().ok_or_else(|| bad("true or false"))?,
            _ => {
                return Err(format!(
                    "unknown field \"solver\".\"{k}\" (known: {})",
                    SOLVER_FIELDS.join(", ")
                ));
            }
        }
    }
    Ok(r)
}

/// The controller's hello, checked: its name and version.
pub fn hello_reply(line: &[u8]) -> Result<(Option<String>, Option<String>), String> {
    let m = object(line)?;
    if m.get("type").and_then(Value::as_str) != Some("hello") {
        return Err("the first line must be {\"type\":\"hello\", ...}".into());
    }
    if let Some(p) = m.get("protocol")
        && p.as_u64() != Some(VERSION)
    {
        return Err(format!(
            "speaks protocol {p}, this quadpulley speaks {VERSION}"
        ));
    }
    let text = |k: &str| {
        m.get(k)
            .and_then(Value::as_str)
            .map(|s| s.chars().take(QUOTE_CHARS).collect::<String>())
    };
    Ok((text("name"), text("version")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_cross_the_protocol_bit_for_bit() {
        // shortest round-trip out, exact in: the edge cases of decimal parsing included
        let vals = [
            0.1,
            -0.0,
            1.0 / 3.0,
            f64::MIN_POSITIVE,
            5e-324,
            f64::MAX,
            9.2559631349317831e61,
            2.2250738585072011e-308,
            0.30000000000000004,
            123456.78901234567,
        ];
        let mut u = [0.0; NU];
        for chunk in vals.chunks(NU) {
            u[..chunk.len()].copy_from_slice(chunk);
            let line = serde_json::to_vec(&serde_json::json!({ "u": u })).unwrap();
            let r = step_reply(&line).unwrap();
            for (a, b) in r.u.iter().zip(&u) {
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "{}",
                    String::from_utf8_lossy(&line)
                );
            }
        }
        // many random ones
        let mut x = 0x9e3779b97f4a7c15u64;
        for _ in 0..20_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let f = f64::from_bits(x);
            if !f.is_finite() {
                continue;
            }
            let s = serde_json::to_string(&f).unwrap();
            let back: f64 = serde_json::from_str::<Value>(&s).unwrap().as_f64().unwrap();
            assert_eq!(back.to_bits(), f.to_bits(), "{s}");
        }
    }

    #[test]
    fn bad_replies_are_told_in_words() {
        let e = |s: &str| step_reply(s.as_bytes()).unwrap_err();
        assert!(e("hello").starts_with("not JSON"), "{}", e("hello"));
        assert_eq!(e("[1]"), "not a JSON object");
        assert!(e(r#"{"u":[1,2,3,4]}"#).contains("has 4 numbers, 5 are needed"));
        assert!(
            e(r#"{"u":[1,2,3,4,null]}"#)
                .contains("\"u\" (the inputs f, Mx, My, Mz, tau)[4] is null")
        );
        assert!(e(r#"{"u":[1,2,3,4,1e999]}"#).starts_with("not JSON"));
        assert!(e(r#"{"inputs":[1,2,3,4,5]}"#).contains("unknown field \"inputs\""));
        assert!(e(r#"{"u":[1,2,3,4,5],"solver":{"status":"great"}}"#).contains("one of ok"));
        assert!(
            e(r#"{"u":[1,2,3,4,5],"plan":[[1]]}"#)
                .contains("\"plan\"[0] has 1 numbers, 20 are needed")
        );
        let ok = step_reply(br#"{"u":[1,2,3,4,5],"solver":{"qp_iterations":7,"status":"qp_failed"},"debug":{"a":1}}"#).unwrap();
        assert_eq!(ok.solver.counts[1], 7);
        assert_eq!(ok.solver.info(1.5).status, StepStatus::QpFailed);
        for m in [
            e("x"),
            e(r#"{"u":"a"}"#),
            e(r#"{"u":[1,2,3,4,5],"solve_ms":-1}"#),
        ] {
            assert!(
                !m.contains("f64") && !m.contains("usize") && !m.contains("struct"),
                "{m}"
            );
        }
    }

    #[test]
    fn a_long_line_is_quoted_cut() {
        let q = quote(&vec![b'a'; 1000]);
        assert!(
            q.starts_with("`aaaa") && q.ends_with("... (1000 bytes)`"),
            "{q}"
        );
        assert_eq!(quote(b"short\n"), "`short`");
    }
}
