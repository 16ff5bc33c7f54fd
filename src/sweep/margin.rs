//! The margin a world really has along one parameter: the largest value at which it still
//! passes, by bisection between a passing and a failing value.

use crate::world::{World, WorldError};
use crate::{report, sim};

/// One evaluation of the search.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Probe {
    /// The parameter's value.
    pub value: f64,
    /// Whether the run passed the gate.
    pub passed: bool,
}

/// The result: the largest passing value found and the bracket it lies in.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Margin {
    /// Dotted path of the parameter.
    pub path: String,
    /// Largest value that passed.
    pub passing: f64,
    /// Smallest value above it that failed (`None`: `hi` passed too).
    pub failing: Option<f64>,
    /// Every run, in order.
    pub probes: Vec<Probe>,
}

/// The override `path = value`, a whole number for an integer field (TOML's `nan`, `inf` for
/// those values, so that the world's range check names the field).
pub fn assignment(path: &str, value: f64, integer: bool) -> String {
    if integer && value.is_finite() {
        format!("{path}={}", value.round() as i64)
    } else if value.is_nan() {
        format!("{path}=nan")
    } else if value.is_infinite() {
        format!("{path}={}inf", if value < 0.0 { "-" } else { "" })
    } else {
        format!("{path}={value:?}")
    }
}

/// The search's flags checked before any run: `--hi`, `--lo` and `--tol` must be finite
/// (`--tol` positive); `Err` names the flag.
pub fn check_flags(lo: Option<f64>, hi: f64, tol: Option<f64>) -> Result<(), String> {
    for (flag, v) in [("--lo", lo), ("--hi", Some(hi)), ("--tol", tol)] {
        if let Some(v) = v
            && !v.is_finite()
        {
            return Err(format!("{flag} must be a finite number, got {v}"));
        }
    }
    if let Some(t) = tol
        && t <= 0.0
    {
        return Err(format!("--tol must be a positive number, got {t}"));
    }
    Ok(())
}

/// Runs `world` with `path = value`; whether it passes its gate.
pub fn passes(world: &World, path: &str, value: f64, integer: bool) -> Result<bool, WorldError> {
    let w = super::with_overrides(world, &[assignment(path, value, integer)])?;
    let r = sim::simulate(&w);
    Ok(report::build(&w, &r).passed)
}

/// Bisects `path` on `[lo, hi]` until the bracket is narrower than `tol`. `lo` must pass; if
/// `hi` passes too the search stops there (the bracket is open above). For an `integer` field
/// the midpoints are whole numbers and the search ends at a bracket of 1.
pub fn search(
    world: &World,
    path: &str,
    lo: f64,
    hi: f64,
    tol: f64,
    integer: bool,
    eval: &mut dyn FnMut(&World, &str, f64) -> Result<bool, WorldError>,
) -> Result<Result<Margin, String>, WorldError> {
    let mut probes = Vec::new();
    let mut probe = |v: f64, probes: &mut Vec<Probe>| -> Result<bool, WorldError> {
        let p = eval(world, path, v)?;
        probes.push(Probe {
            value: v,
            passed: p,
        });
        Ok(p)
    };
    if !probe(lo, &mut probes)? {
        return Ok(Err(format!(
            "the world fails already at {path} = {lo}: no margin to find (give a passing --lo)"
        )));
    }
    if probe(hi, &mut probes)? {
        return Ok(Ok(Margin {
            path: path.into(),
            passing: hi,
            failing: None,
            probes,
        }));
    }
    let (mut a, mut b) = (lo, hi);
    let tol = if integer { tol.max(1.0) } else { tol };
    while (b - a).abs() > tol {
        let m = if integer {
            (0.5 * (a + b)).round()
        } else {
            0.5 * (a + b)
        };
        if probe(m, &mut probes)? {
            a = m;
        } else {
            b = m;
        }
    }
    Ok(Ok(Margin {
        path: path.into(),
        passing: a,
        failing: Some(b),
        probes,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_flags_are_named() {
        assert!(
            check_flags(None, f64::NAN, None)
                .unwrap_err()
                .starts_with("--hi")
        );
        assert!(
            check_flags(Some(f64::INFINITY), 1.0, None)
                .unwrap_err()
                .starts_with("--lo")
        );
        assert!(
            check_flags(None, 1.0, Some(f64::NAN))
                .unwrap_err()
                .starts_with("--tol")
        );
        assert!(
            check_flags(None, 1.0, Some(0.0))
                .unwrap_err()
                .starts_with("--tol")
        );
        assert!(check_flags(Some(0.0), 1.0, Some(0.1)).is_ok());
        // a non-finite value reaches the world as TOML's own spelling, not as a string
        assert_eq!(assignment("mpc.dt", f64::NAN, false), "mpc.dt=nan");
        assert_eq!(assignment("x", f64::NEG_INFINITY, true), "x=-inf");
        let e = World::default_world()
            .with_overrides(&[assignment("mpc.dt", f64::INFINITY, false)])
            .unwrap_err();
        assert!(e.message.contains("[1e-3, 10] s"), "{e}");
    }

    #[test]
    fn bisection_finds_a_known_threshold_within_its_tolerance() {
        let w = World::default_world();
        // a stand-in for the closed loop with a known threshold: passes below 0.3137
        let mut eval = |_: &World, _: &str, v: f64| Ok(v <= 0.3137);
        let m = search(&w, "x", 0.0, 1.0, 1e-3, false, &mut eval)
            .unwrap()
            .unwrap();
        assert!(m.passing <= 0.3137 && m.failing.unwrap() > 0.3137);
        assert!(m.failing.unwrap() - m.passing <= 1e-3);
        assert!(m.probes.len() <= 2 + 10);
        // an open bracket, and a failing start
        let mut all = |_: &World, _: &str, _: f64| Ok(true);
        assert!(
            search(&w, "x", 0.0, 1.0, 1e-3, false, &mut all)
                .unwrap()
                .unwrap()
                .failing
                .is_none()
        );
        let mut none = |_: &World, _: &str, _: f64| Ok(false);
        assert!(
            search(&w, "x", 0.0, 1.0, 1e-3, false, &mut none)
                .unwrap()
                .is_err()
        );
        // a whole-number field: whole midpoints, a bracket of 1
        let mut probes = Vec::new();
        let mut steps = |_: &World, _: &str, v: f64| {
            probes.push(v);
            Ok(v <= 4.0)
        };
        let m = search(&w, "x", 0.0, 20.0, 0.1, true, &mut steps)
            .unwrap()
            .unwrap();
        assert_eq!((m.passing, m.failing), (4.0, Some(5.0)));
        assert!(probes.iter().all(|v| v.fract() == 0.0), "{probes:?}");
    }
}
