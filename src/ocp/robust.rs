//! Robust margins (`mpc.robust`): the clearance rows tightened along the horizon by how far an
//! unknown bounded force can push the flown state from the plan, in the spirit of acados'
//! zero-order robust optimization (zoRO; Zanelli et al. 2021, Frey et al. 2023): the
//! uncertainty is propagated on the current linearization with a fixed ancillary feedback and
//! enters the next QP as constant back-offs, so the QP keeps its size and structure.
//!
//! # Model
//! The unknown forces `w = [F_Q; F_L]` (N, world frame, the part the disturbance estimate does
//! not remove) are bounded, `|F_Q| <= f_Q` and `|F_L| <= f_L`, and may vary in any way from one
//! control interval to the next (a persistent bound: a push, a gust, a mass error). On the plan's
//! linearization with the ancillary feedback `du = K dx`, the deviation of the flown state obeys
//! ```text
//! e_0 = 0 (measured),   e_{k+1} = (A_k + B_k K) e_k + G_k w_k,   G_k = h/2 (I + A_k) df/dw
//! ```
//! (`df/dw` is exact: the model is affine in the forces; `G_k` is the trapezoid rule over the
//! interval). The set of `w` lies in the ellipsoid `W = diag(2 f_Q^2 I3, 2 f_L^2 I3)` (the
//! product of two balls; one ball alone needs no factor 2), and the reachable deviations in the
//! outer ellipsoids of Kurzhanski's Minkowski-sum bound,
//! ```text
//! P_{k+1} = (1 + 1/c) M + (1 + c) G W G',  M = A_cl P_k A_cl',  c = sqrt(tr M / tr G W G')
//! ```
//! (`c` minimizes the trace; any `c > 0` is an outer bound). A row `d(x) >= m` whose distance has
//! the state gradient `g` becomes `d(x) >= m + b`, with `b = sqrt(g' P_k g)` the ellipsoid's
//! support (exact for the linear model); a sample at `s` between nodes takes `(1 - s) b_k + s
//! b_{k+1}`, the support of the interpolated deviation. Each back-off is capped at
//! `max_backoff_m`, and the report gives the largest one used, so a cap that bit is seen.
//!
//! # The ancillary feedback
//! `K` is the first-stage gain of the horizon's own unconstrained LQR at hover (the stage and
//! terminal weights of the cost, `N` stages, the model linearized hanging at the start's cable
//! length): what the MPC itself does with a small deviation near hover. It is fixed for the run
//! (zero-order: the back-offs are not differentiated).
//!
//! Cost per control step: one 20 x 20 propagation per node and one quadratic form per active
//! row; no allocation (the ellipsoids live in the solver's workspace).

use crate::model::{Input, NU, NX, Params, State, dynamics_into, hanging_state, rk4_sensitivities};
use nalgebra::{SMatrix, SVector};

/// A 20 x 20 matrix of the state.
pub type StateMatrix = SMatrix<f64, NX, NX>;

/// The robust settings and the fixed ancillary feedback.
#[derive(Clone, Debug)]
pub struct Robust {
    /// Bounds on `|F_Q|` and `|F_L|` (N).
    pub force_n: [f64; 2],
    /// Largest back-off of one row (m).
    pub max_backoff: f64,
    /// Ancillary feedback `du = K dx`.
    pub k: SMatrix<f64, NU, NX>,
    /// Diagonal of the force ellipsoid `W` (N^2).
    w: [f64; 6],
}

impl Robust {
    /// The robust margins of a world, where `mpc.robust` is set.
    pub fn from_world(w: &crate::world::World) -> Option<Self> {
        let r = w.spec.mpc.robust.as_ref()?;
        let m = &w.spec.mpc;
        let prm = w.params();
        let x = hanging_state(w.spec.initial.load_position, w.spec.initial.cable_length);
        let k = lqr_gain(
            &prm,
            &x,
            &prm.hover_input(),
            m.dt,
            m.horizon,
            &m.stage_weights,
            &m.terminal_weights,
        );
        Some(Self::new(
            [r.force_quad_n, r.force_load_n],
            r.max_backoff_m,
            k,
        ))
    }

    /// From the force bounds, the cap and the feedback.
    pub fn new(force_n: [f64; 2], max_backoff: f64, k: SMatrix<f64, NU, NX>) -> Self {
        let both = force_n[0] > 0.0 && force_n[1] > 0.0;
        let scale = if both { 2.0 } else { 1.0 };
        let w = std::array::from_fn(|i| scale * force_n[i / 3].powi(2));
        Robust {
            force_n,
            max_backoff,
            k,
            w,
        }
    }

    /// `P_{k+1}` from `P_k` over the interval from `(x, u)` with the linearization `(a, b)`.
    pub fn propagate(
        &self,
        prm: &Params,
        x: &State,
        u: &Input,
        a: &StateMatrix,
        b: &SMatrix<f64, NX, NU>,
        h: f64,
        p: &StateMatrix,
    ) -> StateMatrix {
        let gw = force_input(prm, x, u, a, h);
        // G W G'
        let mut q = StateMatrix::zeros();
        for j in 0..6 {
            if self.w[j] > 0.0 {
                let c = gw.column(j);
                q += c * c.transpose() * self.w[j];
            }
        }
        let acl = a + b * self.k;
        let m = acl * p * acl.transpose();
        let (tm, tq) = (m.trace(), q.trace());
        if tq <= 0.0 || !tq.is_finite() {
            return m;
        }
        if tm <= 0.0 || !tm.is_finite() {
            return q;
        }
        let c = (tm / tq).sqrt();
        m * (1.0 + 1.0 / c) + q * (1.0 + c)
    }

    /// The back-off `sqrt(g' P g)` of a distance with the state gradient `g`, capped.
    pub fn backoff(&self, p: &StateMatrix, g: &SVector<f64, NX>) -> f64 {
        let b = (g.dot(&(p * g))).max(0.0).sqrt();
        if b.is_finite() {
            b.min(self.max_backoff)
        } else {
            self.max_backoff
        }
    }
}

/// `G = h/2 (I + A) df/dw` (20 x 6): how the forces `[F_Q; F_L]` held over one interval move
/// the state. `f` is affine in the forces, so a unit difference is exact up to rounding.
pub fn force_input(
    prm: &Params,
    x: &State,
    u: &Input,
    a: &StateMatrix,
    h: f64,
) -> SMatrix<f64, NX, 6> {
    let mut f0 = [0.0; NX];
    let mut bw = SMatrix::<f64, NX, 6>::zeros();
    if dynamics_into(prm, x, u, &mut f0).is_err() {
        return bw;
    }
    let mut f1 = [0.0; NX];
    for j in 0..6 {
        let mut pj = prm.clone();
        if j < 3 {
            pj.force_quad[j] += 1.0;
        } else {
            pj.force_load[j - 3] += 1.0;
        }
        if dynamics_into(&pj, x, u, &mut f1).is_err() {
            continue;
        }
        for i in 0..NX {
            bw[(i, j)] = f1[i] - f0[i];
        }
    }
    (StateMatrix::identity() + a) * bw * (0.5 * h)
}

/// The first-stage gain of the `n`-stage LQR at `(x, u)` with `diag` stage weights `q` (state,
/// then input) and terminal weights `qn`: `K = -(R + B'SB)^-1 B'SA` after `n` Riccati steps.
pub fn lqr_gain(
    prm: &Params,
    x: &State,
    u: &Input,
    h: f64,
    n: usize,
    q: &[f64],
    qn: &[f64],
) -> SMatrix<f64, NU, NX> {
    let mut s = crate::model::Sensitivities::default();
    if rk4_sensitivities(prm, x, u, h, &mut s).is_err() {
        return SMatrix::zeros();
    }
    let (a, b) = (s.a, s.b);
    let qx = StateMatrix::from_diagonal(&SVector::<f64, NX>::from_fn(|i, _| q[i]));
    let r = SMatrix::<f64, NU, NU>::from_diagonal(&SVector::<f64, NU>::from_fn(|i, _| q[NX + i]));
    let mut p = StateMatrix::from_diagonal(&SVector::<f64, NX>::from_fn(|i, _| qn[i]));
    let mut k = SMatrix::<f64, NU, NX>::zeros();
    for _ in 0..n {
        let bp = b.transpose() * p;
        let Some(inv) = (r + bp * b).try_inverse() else {
            return SMatrix::zeros();
        };
        k = -(inv * bp * a);
        let acl = a + b * k;
        p = qx + k.transpose() * r * k + acl.transpose() * p * acl;
        p = (p + p.transpose()) * 0.5;
    }
    k
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{NU, Params, hanging_state, rk4};

    fn weights() -> (Vec<f64>, Vec<f64>) {
        let m = crate::world::MpcSpec::default();
        (m.stage_weights, m.terminal_weights)
    }

    #[test]
    fn force_input_matches_a_finite_difference_of_the_rk4_step() {
        let prm = Params::paper();
        let mut x = hanging_state([0.0, 0.0, 1.0], 0.8);
        x[crate::model::idx::P] = 0.2;
        x[crate::model::idx::P + 2] = -(1.0f64 - 0.04).sqrt();
        x[crate::model::idx::V_L] = 0.5;
        let u = prm.hover_input();
        let h = 0.04;
        let mut s = crate::model::Sensitivities::default();
        rk4_sensitivities(&prm, &x, &u, h, &mut s).unwrap();
        let g = force_input(&prm, &x, &u, &s.a, h);
        let base = rk4(&prm, &x, &u, h).unwrap();
        for j in 0..6 {
            let mut p = prm.clone();
            let e = 1e-3;
            if j < 3 {
                p.force_quad[j] = e;
            } else {
                p.force_load[j - 3] = e;
            }
            let xn = rk4(&p, &x, &u, h).unwrap();
            for i in 0..NX {
                let fd = (xn[i] - base[i]) / e;
                // the trapezoid rule is second order in h: a few per cent of the column's size
                let scale = g.column(j).amax().max(1e-9);
                assert!(
                    (fd - g[(i, j)]).abs() <= 0.05 * scale,
                    "G[{i},{j}] {} vs finite difference {fd}",
                    g[(i, j)]
                );
            }
        }
    }

    #[test]
    fn the_ancillary_feedback_stabilizes_hover() {
        let prm = Params::paper();
        let x = hanging_state([0.0, 0.0, 1.0], 1.0);
        let u = prm.hover_input();
        let (q, qn) = weights();
        let k = lqr_gain(&prm, &x, &u, 0.04, 60, &q, &qn);
        assert!(k.amax() > 0.0);
        // a deviation of 10 cm in x dies out in closed loop on the nonlinear model
        let mut xs = x;
        xs[0] += 0.1;
        for _ in 0..200 {
            let dx = SVector::<f64, NX>::from_fn(|i, _| xs[i] - x[i]);
            let du = k * dx;
            let ui: Input = std::array::from_fn(|j| u[j] + du[j]);
            xs = rk4(&prm, &xs, &ui, 0.04).unwrap();
            crate::model::project(&mut xs);
        }
        assert!(
            (xs[0] - x[0]).abs() < 0.01,
            "x error after 8 s: {}",
            xs[0] - x[0]
        );
        let _ = NU;
    }

    #[test]
    fn the_tube_bounds_the_worst_deviation_of_a_bounded_force() {
        // the ellipsoid must contain the linear closed loop's deviation for forces at the bound,
        // in every direction tried: constant, alternating and rotating sequences
        let prm = Params::paper();
        let x = hanging_state([0.0, 0.0, 1.0], 1.0);
        let u = prm.hover_input();
        let (q, qn) = weights();
        let h = 0.04;
        let k = lqr_gain(&prm, &x, &u, h, 60, &q, &qn);
        let rb = Robust::new([0.5, 0.05], 10.0, k);
        let mut s = crate::model::Sensitivities::default();
        rk4_sensitivities(&prm, &x, &u, h, &mut s).unwrap();
        let g = force_input(&prm, &x, &u, &s.a, h);
        let acl = s.a + s.b * k;
        let mut p = StateMatrix::zeros();
        let dirs: Vec<[f64; 6]> = vec![
            [0.5, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.5, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.05, 0.0, 0.0],
            [0.35, 0.0, 0.35, 0.035, 0.0, 0.035],
        ];
        let mut es = vec![SVector::<f64, NX>::zeros(); dirs.len() * 2];
        for step in 0..60 {
            p = rb.propagate(&prm, &x, &u, &s.a, &s.b, h, &p);
            for (i, d) in dirs.iter().enumerate() {
                for (sign_flip, e) in [(false, 2 * i), (true, 2 * i + 1)] {
                    let sg = if sign_flip && step % 10 >= 5 {
                        -1.0
                    } else {
                        1.0
                    };
                    let w = SVector::<f64, 6>::from_fn(|j, _| sg * d[j]);
                    es[e] = acl * es[e] + g * w;
                }
            }
            for e in &es {
                for axis in [0usize, 1, 2] {
                    let mut gv = SVector::<f64, NX>::zeros();
                    gv[axis] = 1.0;
                    let b = rb.backoff(&p, &gv);
                    assert!(
                        e[axis].abs() <= b + 1e-9,
                        "step {step} axis {axis}: deviation {} outside the back-off {b}",
                        e[axis]
                    );
                }
            }
        }
        // and it is not vacuous: 0.5 N moves the load by centimetres, not metres
        let mut gv = SVector::<f64, NX>::zeros();
        gv[0] = 1.0;
        let b = rb.backoff(&p, &gv);
        assert!(b > 1e-3 && b < 1.0, "back-off in x after 2.4 s: {b}");
    }
}
