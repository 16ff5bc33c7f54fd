//! Time integration: the RK4 step `F(x, u)` of the OCP (eq. 9), its exact sensitivities by
//! forward-mode automatic differentiation, and the fine-step integrator of the analytic plant.

use super::{Input, Jet, ModelError, NU, NX, Params, Scalar, State, dynamics_into, idx};
use nalgebra::SMatrix;

/// One plain RK4 step of length `h` with the input held (eq. 9, no projection).
pub fn rk4<T: Scalar>(
    prm: &Params,
    x: &State<T>,
    u: &Input<T>,
    h: f64,
) -> Result<State<T>, ModelError> {
    let mut out = *x;
    rk4_into(prm, x, u, h, &mut out)?;
    Ok(out)
}

/// [`rk4`] written into `out`, with the stage derivatives and points in place.
#[inline(always)]
fn rk4_into<T: Scalar>(
    prm: &Params,
    x: &State<T>,
    u: &Input<T>,
    h: f64,
    out: &mut State<T>,
) -> Result<(), ModelError> {
    let (mut k1, mut k2, mut k3, mut k4, mut xs) = (*x, *x, *x, *x, *x);
    dynamics_into(prm, x, u, &mut k1)?;
    for i in 0..NX {
        xs[i] = x[i] + k1[i] * (0.5 * h);
    }
    dynamics_into(prm, &xs, u, &mut k2)?;
    for i in 0..NX {
        xs[i] = x[i] + k2[i] * (0.5 * h);
    }
    dynamics_into(prm, &xs, u, &mut k3)?;
    for i in 0..NX {
        xs[i] = x[i] + k3[i] * h;
    }
    dynamics_into(prm, &xs, u, &mut k4)?;
    for i in 0..NX {
        out[i] = x[i] + (k1[i] + (k2[i] + k3[i]) * 2.0 + k4[i]) * (h / 6.0);
    }
    Ok(())
}

/// `F(x, u)` and its Jacobians `A = dF/dx`, `B = dF/du`.
#[derive(Clone, Debug)]
pub struct Sensitivities {
    /// `F(x, u)`.
    pub x_next: State,
    /// `dF/dx` (20 x 20).
    pub a: SMatrix<f64, NX, NX>,
    /// `dF/du` (20 x 5).
    pub b: SMatrix<f64, NX, NU>,
}

impl Default for Sensitivities {
    fn default() -> Self {
        Self {
            x_next: [0.0; NX],
            a: SMatrix::zeros(),
            b: SMatrix::zeros(),
        }
    }
}

/// States seeded as directions of the sensitivities. `f` reads neither `x_L` nor `v_L`
/// (`x_L' = v_L` is the only place `v_L` appears), so through RK4 `dF/dx_L = [I3; 0]` and
/// `dF/dv_L` is `h I3` in the `x_L` rows and `I3` in the `v_L` rows, exactly: those six columns
/// are written, not differentiated.
const SEEDED: [usize; 14] = [3, 4, 5, 6, 7, 8, 12, 13, 14, 15, 16, 17, 18, 19];
/// Directions: the seeded states, then the inputs.
const ND: usize = SEEDED.len() + NU;

/// Exact RK4 sensitivities: one forward pass with 19-direction [`Jet`]s (stack only).
pub fn rk4_sensitivities(
    prm: &Params,
    x: &State,
    u: &Input,
    h: f64,
    out: &mut Sensitivities,
) -> Result<(), ModelError> {
    let mut xd: State<Jet<ND>> = x.map(Jet::constant);
    for (d, &i) in SEEDED.iter().enumerate() {
        xd[i] = Jet::variable(x[i], d);
    }
    let ud: Input<Jet<ND>> = std::array::from_fn(|j| Jet::variable(u[j], SEEDED.len() + j));
    let mut next = xd;
    rk4_into(prm, &xd, &ud, h, &mut next)?;
    out.a = nalgebra::zero();
    for (i, v) in next.iter().enumerate() {
        out.x_next[i] = v.re;
        for (d, &j) in SEEDED.iter().enumerate() {
            out.a[(i, j)] = v.eps[d];
        }
        for j in 0..NU {
            out.b[(i, j)] = v.eps[SEEDED.len() + j];
        }
    }
    for i in 0..3 {
        out.a[(idx::X_L + i, idx::X_L + i)] = 1.0;
        out.a[(idx::X_L + i, idx::V_L + i)] = 6.0 * (h / 6.0);
        out.a[(idx::V_L + i, idx::V_L + i)] = 1.0;
    }
    Ok(())
}

/// Puts a state back on the constraint manifold: `|p| = 1` and `p . omega = 0`.
///
/// Used after every fine integration step of the plant; the OCP's RK4 map `F` is not projected.
pub fn project(x: &mut State) {
    let n = (x[idx::P].powi(2) + x[idx::P + 1].powi(2) + x[idx::P + 2].powi(2)).sqrt();
    for i in 0..3 {
        x[idx::P + i] /= n;
    }
    let pw: f64 = (0..3).map(|i| x[idx::P + i] * x[idx::OMEGA + i]).sum();
    for i in 0..3 {
        x[idx::OMEGA + i] -= pw * x[idx::P + i];
    }
}

/// Integrates `duration` seconds with RK4 steps of at most `h`, projecting after each step.
pub fn simulate_fine(
    prm: &Params,
    x: &mut State,
    u: &Input,
    duration: f64,
    h: f64,
) -> Result<(), ModelError> {
    let steps = (duration / h).round().max(1.0) as usize;
    let hs = duration / steps as f64;
    for _ in 0..steps {
        *x = rk4(prm, x, u, hs)?;
        project(x);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::hanging_state;

    fn test_state() -> State {
        let mut x = hanging_state([0.3, -0.2, 1.1], 0.8);
        let p: [f64; 3] = [0.2, -0.1, -0.97];
        let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        for i in 0..3 {
            x[idx::P + i] = p[i] / n;
        }
        let vals = [
            0.1, -0.2, 0.05, 0.3, 0.2, -0.1, 0.4, -0.3, 0.2, 0.1, -0.05, 0.02,
        ];
        x[6..18].copy_from_slice(&vals);
        x[idx::L_DOT] = -0.15;
        project(&mut x);
        x
    }

    #[test]
    fn sensitivities_match_finite_differences() {
        check_sensitivities(&Params::paper());
    }

    #[test]
    fn sensitivities_match_finite_differences_under_external_forces() {
        // the estimated forces change A and B (through p in the cable and load terms)
        check_sensitivities(&Params {
            force_quad: [0.7, -1.5, 0.4],
            force_load: [-0.3, 0.2, -0.6],
            ..Params::paper()
        });
    }

    #[test]
    fn sensitivities_match_finite_differences_with_an_attachment_offset() {
        // the tension's moment couples the body rates to the whole translational solution
        check_sensitivities(&Params {
            force_load: [-0.3, 0.2, -0.6],
            attachment_offset: [0.02, -0.01, -0.05],
            ..Params::paper()
        });
    }

    fn check_sensitivities(prm: &Params) {
        let prm = prm.clone();
        let x = test_state();
        let u = [21.0, 0.01, -0.02, 0.005, -0.03];
        let h = 0.04;
        let mut s = Sensitivities::default();
        rk4_sensitivities(&prm, &x, &u, h, &mut s).unwrap();
        let f0 = rk4(&prm, &x, &u, h).unwrap();
        for i in 0..NX {
            assert!((f0[i] - s.x_next[i]).abs() < 1e-14);
        }
        let eps = 1e-6;
        for j in 0..NX + NU {
            let (mut xp, mut xm, mut up, mut um) = (x, x, u, u);
            if j < NX {
                xp[j] += eps;
                xm[j] -= eps;
            } else {
                up[j - NX] += eps;
                um[j - NX] -= eps;
            }
            let fp = rk4(&prm, &xp, &up, h).unwrap();
            let fm = rk4(&prm, &xm, &um, h).unwrap();
            for i in 0..NX {
                let fd = (fp[i] - fm[i]) / (2.0 * eps);
                let ad = if j < NX {
                    s.a[(i, j)]
                } else {
                    s.b[(i, j - NX)]
                };
                assert!(
                    (fd - ad).abs() < 1e-6 * (1.0 + ad.abs()),
                    "d{i}/d{j}: fd {fd} ad {ad}"
                );
            }
        }
    }

    #[test]
    fn fine_integration_keeps_constraints() {
        let prm = Params::paper();
        let mut x = test_state();
        let u = [21.5, 0.0, 0.01, 0.0, -0.01];
        simulate_fine(&prm, &mut x, &u, 1.0, 1e-3).unwrap();
        let pn: f64 = (0..3).map(|i| x[idx::P + i].powi(2)).sum::<f64>().sqrt();
        let pw: f64 = (0..3).map(|i| x[idx::P + i] * x[idx::OMEGA + i]).sum();
        assert!((pn - 1.0).abs() < 1e-14, "|p| = {pn}");
        assert!(pw.abs() < 1e-14, "p.omega = {pw}");
        // plain RK4 without projection drifts measurably over the same time
        let mut y = test_state();
        for _ in 0..1000 {
            y = rk4(&prm, &y, &u, 1e-3).unwrap();
        }
        let yn: f64 = (0..3).map(|i| y[idx::P + i].powi(2)).sum::<f64>().sqrt();
        assert!((yn - 1.0).abs() > (pn - 1.0).abs());
    }

    /// A timing loop of one stage's sensitivities (the paper's parameters), run by hand:
    /// `cargo test --release --lib sensitivities_time -- --ignored --nocapture`.
    #[test]
    #[ignore = "a timing loop, run by hand"]
    fn sensitivities_time() {
        let prm = Params::paper();
        let x = test_state();
        let u = [21.0, 0.01, -0.02, 0.005, -0.03];
        let mut s = Sensitivities::default();
        let mut best = f64::INFINITY;
        for _ in 0..15 {
            let t = std::time::Instant::now();
            for _ in 0..2000 {
                rk4_sensitivities(&prm, std::hint::black_box(&x), &u, 0.04, &mut s).unwrap();
                std::hint::black_box(&s);
            }
            best = best.min(t.elapsed().as_secs_f64() / 2000.0 * 1e6);
        }
        eprintln!("one stage's sensitivities: {best:.3} us (fastest of 15 rounds of 2000)");
    }
}
