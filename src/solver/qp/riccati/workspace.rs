//! The workspace: the iterate, its residuals, steps and factorization buffers, allocated
//! once per horizon, and its starting points (cold, warm after a shift).

use super::super::kernels::gemv_acc;
use super::super::{OcpQp, QpSolution};
use super::rows::Rows;
use super::{Mx, Vu, Vx};
use crate::model::{NU, NX};
use crate::ocp::NZ;
use nalgebra::{SMatrix, SVector};

/// Floor of the warm-started general-row multipliers.
const ROW_FLOOR: f64 = 1e-4;

/// A warm-started bound multiplier: the stored one, raised so that its product with the
/// slack `s` is at least `pair` (the bound's own central path at `mu = pair`), and kept
/// positive where `s` is infinite.
fn warm_multiplier(l: f64, s: f64, pair: f64) -> f64 {
    l.max(pair / s).max(1e-12)
}

/// Slacks, multipliers and their steps for the bounds of one kind (states or inputs).
#[derive(Clone, Debug)]
pub(super) struct Boxes<const D: usize> {
    pub(super) s_lo: Vec<SVector<f64, D>>,
    pub(super) s_hi: Vec<SVector<f64, D>>,
    pub(super) l_lo: Vec<SVector<f64, D>>,
    pub(super) l_hi: Vec<SVector<f64, D>>,
    // residuals r_lo = v - lo - s_lo, r_hi = hi - v - s_hi
    pub(super) r_lo: Vec<SVector<f64, D>>,
    pub(super) r_hi: Vec<SVector<f64, D>>,
    pub(super) ds_lo: Vec<SVector<f64, D>>,
    pub(super) ds_hi: Vec<SVector<f64, D>>,
    pub(super) dl_lo: Vec<SVector<f64, D>>,
    pub(super) dl_hi: Vec<SVector<f64, D>>,
}

impl<const D: usize> Boxes<D> {
    fn new(n: usize) -> Self {
        let z = vec![SVector::<f64, D>::zeros(); n];
        Self {
            s_lo: z.clone(),
            s_hi: z.clone(),
            l_lo: z.clone(),
            l_hi: z.clone(),
            r_lo: z.clone(),
            r_hi: z.clone(),
            ds_lo: z.clone(),
            ds_hi: z.clone(),
            dl_lo: z.clone(),
            dl_hi: z,
        }
    }
}

/// Columns of `A_k` with at most this many nonzeros are multiplied as sparse.
const SPARSE_MAX: usize = 3;

/// A column of `A_k` and whether it is sparse. States that only integrate another one (the
/// model's load position and velocity: `dF/dx_L = [I3; 0]`) make such columns; the
/// factorization then takes `P A e_j` and, by symmetry, `Q e_j = M' A e_j` from a few rows
/// instead of full products (about a fifth of its work for the paper's model).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct SparseColumn {
    pub(super) sparse: bool,
    pub(super) len: usize,
    pub(super) rows: [usize; SPARSE_MAX],
    pub(super) vals: [f64; SPARSE_MAX],
}

impl SparseColumn {
    pub(super) fn of(col: &[f64; NX]) -> Self {
        // most columns are dense: count first, without branches
        if col.iter().map(|&v| usize::from(v != 0.0)).sum::<usize>() > SPARSE_MAX {
            return Self::default();
        }
        let mut c = Self {
            sparse: true,
            ..Self::default()
        };
        for (r, &v) in col.iter().enumerate() {
            if v != 0.0 {
                if c.len == SPARSE_MAX {
                    return Self::default();
                }
                c.rows[c.len] = r;
                c.vals[c.len] = v;
                c.len += 1;
            }
        }
        c
    }
}

/// The workspace, sized for one horizon.
pub(super) struct Work {
    pub(super) n: usize,
    // primal-dual iterate
    pub(super) dx: Vec<Vx>,
    pub(super) du: Vec<Vu>,
    pub(super) lam: Vec<Vx>,
    pub(super) xb: Boxes<NX>,
    pub(super) ub: Boxes<NU>,
    // residuals
    pub(super) rs_x: Vec<Vx>,
    pub(super) rs_u: Vec<Vu>,
    pub(super) r_dyn: Vec<Vx>,
    // Newton right-hand side and step
    pub(super) q_x: Vec<Vx>,
    pub(super) q_u: Vec<Vu>,
    pub(super) stp_x: Vec<Vx>,
    pub(super) stp_u: Vec<Vu>,
    pub(super) stp_lam: Vec<Vx>,
    // factorization
    // `[A B]'` for the matrix-vector products and Q's u columns; `A'` (its first 20 rows) for
    // Q_xx, whose products would otherwise also form the unused Q_ux
    pub(super) abt: Vec<[[f64; NZ]; NX]>,
    pub(super) at: Vec<[[f64; NX]; NX]>,
    pub(super) sparse: Vec<[SparseColumn; NX]>,
    pub(super) p: Vec<Mx>,
    pub(super) k: Vec<SMatrix<f64, NU, NX>>,
    /// `K_k'` by columns (the rows of `K_k`), for `K' q_u` in the Newton solve.
    pub(super) kt: Vec<[[f64; NX]; NU]>,
    pub(super) quu_l: Vec<SMatrix<f64, NU, NU>>,
    pub(super) pv: Vec<Vx>,
    pub(super) kff: Vec<Vu>,
    // barrier diagonals
    pub(super) sig_x: Vec<Vx>,
    pub(super) sig_u: Vec<Vu>,
    // general soft rows by slot, node-major (`ng` per node): slack, multiplier, l1 slack and
    // its multiplier, as the last solve left them (a warm start's starting point)
    pub(super) ng: usize,
    pub(super) g_s: Vec<f64>,
    pub(super) g_l: Vec<f64>,
    pub(super) g_sig: Vec<f64>,
    pub(super) g_nu: Vec<f64>,
    // each row's distance `d - G w` at the warm start's primal point
    pub(super) g_d0: Vec<f64>,
    // the rows on in this solve, compacted: the iterations work on these
    pub(super) rows: Rows,
    // whether each row was on in the last solve (shifted with the multipliers)
    pub(super) g_was_on: Vec<bool>,
    // whether the iterate holds a usable previous solution
    pub(super) warm: bool,
    // whether this solve started from it
    pub(super) started_warm: bool,
    // whether `prepare` left the starting point and its factorization for the next solve
    pub(super) prepared: bool,
}

impl Work {
    pub(super) fn new(n: usize, ng: usize) -> Self {
        let m = ng * (n + 1);
        Self {
            n,
            ng,
            g_s: vec![0.0; m],
            g_l: vec![0.0; m],
            g_sig: vec![0.0; m],
            g_nu: vec![0.0; m],
            g_d0: vec![f64::INFINITY; m],
            rows: Rows::new(n, ng),
            g_was_on: vec![false; m],
            dx: vec![Vx::zeros(); n + 1],
            du: vec![Vu::zeros(); n],
            lam: vec![Vx::zeros(); n + 1],
            xb: Boxes::new(n + 1),
            ub: Boxes::new(n),
            rs_x: vec![Vx::zeros(); n + 1],
            rs_u: vec![Vu::zeros(); n],
            r_dyn: vec![Vx::zeros(); n + 1],
            q_x: vec![Vx::zeros(); n + 1],
            q_u: vec![Vu::zeros(); n],
            stp_x: vec![Vx::zeros(); n + 1],
            stp_u: vec![Vu::zeros(); n],
            stp_lam: vec![Vx::zeros(); n + 1],
            abt: vec![[[0.0; NZ]; NX]; n],
            at: vec![[[0.0; NX]; NX]; n],
            sparse: vec![[SparseColumn::default(); NX]; n],
            p: vec![Mx::zeros(); n + 1],
            k: vec![SMatrix::zeros(); n],
            kt: vec![[[0.0; NX]; NU]; n],
            quu_l: vec![SMatrix::zeros(); n],
            pv: vec![Vx::zeros(); n + 1],
            kff: vec![Vu::zeros(); n],
            sig_x: vec![Vx::zeros(); n + 1],
            sig_u: vec![Vu::zeros(); n],
            warm: false,
            started_warm: false,
            prepared: false,
        }
    }
}

impl Work {
    /// The warm start's primal point: `du = 0` and `dx` carried through the linearized
    /// dynamics from `dx_0 = 0`, so that it has no shooting gaps. The plan has one where the
    /// route pulls its new last node onto the route after the shift (0.1-0.3 m on
    /// two-tunnels); from `dx = 0` the first steps would have to close it through the rows of
    /// the horizon's end, and the warm start crept (step lengths 0.04-0.3) into a cold
    /// restart. Then each row's distance `d - G w` at that point, by slot (`g_d0`).
    pub(super) fn warm_primal(&mut self, qp: &OcpQp) {
        let n = self.n;
        self.dx[0] = nalgebra::zero();
        for k in 0..n {
            self.du[k] = nalgebra::zero();
            let mut x = qp.c[k].data.0[0];
            gemv_acc(&mut x, &qp.a[k].data.0, &self.dx[k].data.0[0]);
            self.dx[k + 1] = Vx::from(x);
        }
        for k in 0..=n {
            let dx = &self.dx[k];
            let ng = self.ng;
            for (i, d0) in self.g_d0[k * ng..(k + 1) * ng].iter_mut().enumerate() {
                let i = k * ng + i;
                *d0 = if qp.gd[i].is_finite() {
                    qp.gd[i] - qp.gc[i].fixed_rows::<NX>(0).dot(dx)
                } else {
                    f64::INFINITY
                };
            }
        }
    }

    /// Rows on whose distance at the warm primal ([`Work::warm_primal`]) is violated by more
    /// than `tol` beyond the slack kept from the last solution (rows that switched on, or a
    /// plan that jumped).
    pub(super) fn far_violated_rows(&self, tol: f64) -> usize {
        self.g_d0
            .iter()
            .zip(&self.g_sig)
            .filter(|(d, sig)| d.is_finite() && **d + **sig < -tol)
            .count()
    }

    /// Puts row `i` (bound `d`, at `dw = 0`) on the central path of its own one-row problem at
    /// barrier `mu`: `s - sig = d`, `l + nu = rho`, `s l = sig nu = mu`.
    pub(super) fn center_row(&mut self, i: usize, d: f64, rho: f64, mu: f64) {
        // sig and s = d + sig are the positive roots of rho y^2 -+ (rho d -+ 2 mu) y -+ mu d
        // = 0, each computed without cancellation (a violated row's s and a satisfied row's
        // sig are tiny differences of large numbers otherwise); then l = mu / s, nu = mu / sig
        let q = (rho * rho * d * d + 4.0 * mu * mu).sqrt();
        let root = |b: f64| {
            if b >= 0.0 {
                (b + q) / (2.0 * rho)
            } else {
                2.0 * mu * d.abs() / (q - b)
            }
        };
        let sig = root(2.0 * mu - rho * d);
        let s = root(2.0 * mu + rho * d);
        self.g_s[i] = s;
        self.g_sig[i] = sig;
        self.g_l[i] = mu / s;
        self.g_nu[i] = mu / sig;
    }

    /// Shifts the stored multipliers by one stage (the last stage keeps its value).
    pub(super) fn shift(&mut self) {
        fn rot<T: Copy>(v: &mut [T]) {
            if v.len() > 1 {
                v.rotate_left(1);
                let last = v.len() - 1;
                v[last] = v[last - 1];
            }
        }
        rot(&mut self.lam);
        rot(&mut self.xb.l_lo);
        rot(&mut self.xb.l_hi);
        rot(&mut self.ub.l_lo);
        rot(&mut self.ub.l_hi);
        // the rows, a node (ng entries) at a time
        let ng = self.ng;
        for v in [&mut self.g_l, &mut self.g_nu, &mut self.g_sig] {
            if ng > 0 && v.len() > ng {
                v.rotate_left(ng);
                let m = v.len();
                v.copy_within(m - 2 * ng..m - ng, m - ng);
            }
        }
        let v = &mut self.g_was_on;
        if ng > 0 && v.len() > ng {
            v.rotate_left(ng);
            let m = v.len();
            v.copy_within(m - 2 * ng..m - ng, m - ng);
        }
    }

    /// Warm start: the primal point of [`Work::warm_primal`] (the plan already holds the last
    /// step), the stored equality multipliers, slacks at the bounds' and rows' distances there
    /// (floored) and the stored multipliers (a bound's raised to `warm_bound_mu / s`, a row's
    /// to `warm_row_mu / s`). A row that just switched on is put on its own central path
    /// (`warm_center`); one that was on and is violated there keeps its multipliers, its slack
    /// at `warm_violated_slack` and its l1 slack covering the rest (`s - sig = d`).
    pub(super) fn warm_start(&mut self, qp: &OcpQp, st: &super::RiccatiSettings) {
        let (n, floor) = (self.n, st.warm_floor);
        let rho = qp.soft_l1;
        // multipliers kept within (0, rho)
        let lf = ROW_FLOOR.min(0.5 * rho);
        let l_max = (rho - lf).max(0.5 * rho);
        for i in 0..self.g_s.len() {
            // the row's distance at the warm primal
            let d = self.g_d0[i];
            if d.is_finite() {
                let viol = -(d + self.g_sig[i]);
                let violated = viol > 0.0;
                let keep = self.g_was_on[i] && st.warm_violated_slack > 0.0;
                if st.warm_center > 0.0 && (!self.g_was_on[i] || (violated && !keep)) {
                    let mu = st.warm_center * rho * viol.max(st.mu0_violation);
                    self.center_row(i, d, rho, mu);
                    continue;
                }
                let l_min = if violated && keep {
                    // no primal residual, and the multiplier the last solve found for it
                    self.g_s[i] = st.warm_violated_slack;
                    self.g_sig[i] = st.warm_violated_slack - d;
                    lf
                } else {
                    // slacks at the row's distance at dw = 0. The l1 slack's multiplier is
                    // about rho where the row holds, so its slack starts at a floor scaled by
                    // 1/rho: the product sig nu starts near the floor of the others, not rho
                    // times it (2-3 fewer iterations, `quadpulley bench`)
                    self.g_sig[i] = self.g_sig[i].max(floor * ROW_FLOOR / rho.max(1.0));
                    self.g_s[i] = (d + self.g_sig[i]).max(floor);
                    // a row the last solve left inactive whose slack the new linearization
                    // floored near 0: on the central path's side of `warm_row_mu`, so that the
                    // first Newton step sees its barrier instead of crossing it
                    lf.max(st.warm_row_mu / self.g_s[i])
                };
                self.g_l[i] = self.g_l[i].max(l_min).min(l_max);
                self.g_nu[i] = (rho - self.g_l[i]).max(lf);
            }
        }
        for k in 1..=n {
            for &i in &qp.x_bounded {
                let (b, v) = (&mut self.xb, self.dx[k][i]);
                b.s_lo[k][i] = (v - qp.x_lo[k][i]).max(floor);
                b.s_hi[k][i] = (qp.x_hi[k][i] - v).max(floor);
            }
        }
        for k in 0..n {
            for &j in &qp.u_bounded {
                let b = &mut self.ub;
                b.s_lo[k][j] = (-qp.u_lo[k][j]).max(floor);
                b.s_hi[k][j] = qp.u_hi[k][j].max(floor);
            }
        }
        self.raise_bound_multipliers(qp, st.warm_bound_mu);
        self.gather_rows(qp);
    }

    /// Raises every bound multiplier to at least `pair / s` (see [`warm_multiplier`]).
    pub(super) fn raise_bound_multipliers(&mut self, qp: &OcpQp, pair: f64) {
        for k in 1..=self.n {
            for &i in &qp.x_bounded {
                let b = &mut self.xb;
                b.l_lo[k][i] = warm_multiplier(b.l_lo[k][i], b.s_lo[k][i], pair);
                b.l_hi[k][i] = warm_multiplier(b.l_hi[k][i], b.s_hi[k][i], pair);
            }
        }
        for k in 0..self.n {
            for &j in &qp.u_bounded {
                let b = &mut self.ub;
                b.l_lo[k][j] = warm_multiplier(b.l_lo[k][j], b.s_lo[k][j], pair);
                b.l_hi[k][j] = warm_multiplier(b.l_hi[k][j], b.s_hi[k][j], pair);
            }
        }
    }

    /// Cold start: zero primal and equality multipliers, unit-scale slacks and multipliers.
    /// `read_x0`: the barrier may depend on `x0` (not in the start that `prepare` makes,
    /// before the measurement).
    pub(super) fn cold_start(&mut self, qp: &OcpQp, st: &super::RiccatiSettings, read_x0: bool) {
        for k in 0..=self.n {
            self.dx[k] = nalgebra::zero();
        }
        self.cold_from(qp, st, read_x0, false);
    }

    /// The cold start after a warm start given up ([`super::RiccatiSettings::restart_gap_free`]):
    /// from the gap-free point of [`Work::warm_primal`], with the barrier of the rows'
    /// violation there and the measurement's jump (times `restart_mu0_factor`), and everything
    /// else as [`Work::cold_start`].
    pub(super) fn cold_restart(&mut self, qp: &OcpQp, st: &super::RiccatiSettings) {
        self.warm_primal(qp);
        self.cold_from(qp, st, true, true);
    }

    /// The cold start's duals, slacks and `du = 0` at the primal `dx` already set: at `dx = 0`
    /// (`gap_free` false) or at [`Work::warm_primal`]'s point, whose rows' distances are in
    /// `g_d0` and whose only equality residual is `x0`'s.
    fn cold_from(
        &mut self,
        qp: &OcpQp,
        st: &super::RiccatiSettings,
        read_x0: bool,
        gap_free: bool,
    ) {
        let n = self.n;
        let rho = qp.soft_l1;
        let dist = if gap_free { &self.g_d0 } else { &qp.gd };
        let vmax = dist
            .iter()
            .zip(&qp.gd)
            .filter(|(_, d)| d.is_finite())
            .fold(0.0f64, |a, (v, _)| a.max(-v));
        // the equality residual at the start (the shooting gaps at dw = 0, and the
        // measurement's jump from the plan where `x0` may be read): a step that long crosses
        // rows that hold there
        let x0 = if read_x0 { qp.x0.amax() } else { 0.0 };
        let gap = if gap_free {
            x0
        } else {
            qp.c.iter().map(|c| c.amax()).fold(x0, f64::max)
        };
        let v = vmax.max(st.mu0_gap * gap).max(st.mu0_violation);
        let restart = if gap_free { st.restart_mu0_factor } else { 1.0 };
        let mu0 = st.mu0_scale * rho * v * restart;
        let centered = st.mu0_scale > 0.0 && qp.ng > 0;
        for i in 0..self.g_s.len() {
            if qp.gd[i].is_finite() {
                let d = if gap_free { self.g_d0[i] } else { qp.gd[i] };
                if centered {
                    self.center_row(i, d, rho, mu0);
                    continue;
                }
                self.g_sig[i] = 1.0;
                self.g_s[i] = (d + 1.0).max(1.0);
                self.g_l[i] = 0.5 * qp.soft_l1;
                self.g_nu[i] = 0.5 * qp.soft_l1;
            }
        }
        for k in 0..=n {
            self.lam[k] = nalgebra::zero();
            if k < n {
                self.du[k] = nalgebra::zero();
            }
        }
        for k in 1..=n {
            for &i in &qp.x_bounded {
                let (b, v) = (&mut self.xb, self.dx[k][i]);
                b.s_lo[k][i] = (v - qp.x_lo[k][i]).max(1.0);
                b.s_hi[k][i] = (qp.x_hi[k][i] - v).max(1.0);
                b.l_lo[k][i] = 1.0;
                b.l_hi[k][i] = 1.0;
            }
        }
        for k in 0..n {
            for &j in &qp.u_bounded {
                let b = &mut self.ub;
                b.s_lo[k][j] = (-qp.u_lo[k][j]).max(1.0);
                b.s_hi[k][j] = qp.u_hi[k][j].max(1.0);
                b.l_lo[k][j] = 1.0;
                b.l_hi[k][j] = 1.0;
            }
        }
        self.gather_rows(qp);
    }

    /// Whether any row is on in this solve ([`Self::gather_rows`]).
    pub(super) fn has_rows(&self) -> bool {
        !self.rows.slot.is_empty()
    }

    /// The rows on in `qp`, with their slots' iterate, into [`Rows`].
    pub(super) fn gather_rows(&mut self, qp: &OcpQp) {
        self.rows.gather(
            &qp.gd,
            &qp.gc,
            self.ng,
            (&self.g_s, &self.g_l, &self.g_sig, &self.g_nu),
        );
    }

    /// The rows' iterate back to their slots (for the export and the next warm start).
    pub(super) fn scatter_rows(&mut self) {
        self.rows.scatter((
            &mut self.g_s,
            &mut self.g_l,
            &mut self.g_sig,
            &mut self.g_nu,
        ));
    }

    pub(super) fn export(&self, qp: &OcpQp, sol: &mut QpSolution) {
        let n = self.n;
        sol.fit(qp);
        for i in 0..self.g_s.len() {
            let on = qp.gd[i].is_finite();
            sol.mu_g[i] = if on { self.g_l[i] } else { 0.0 };
            sol.slack_g[i] = if on { self.g_sig[i] } else { 0.0 };
        }
        for k in 0..=n {
            sol.dx[k] = self.dx[k];
            sol.lam[k] = self.lam[k];
            sol.mu_x_lo[k] = nalgebra::zero();
            sol.mu_x_hi[k] = nalgebra::zero();
            if k >= 1 {
                for &i in &qp.x_bounded {
                    sol.mu_x_lo[k][i] = self.xb.l_lo[k][i];
                    sol.mu_x_hi[k][i] = self.xb.l_hi[k][i];
                }
            }
            if k < n {
                sol.du[k] = self.du[k];
                sol.mu_u_lo[k] = nalgebra::zero();
                sol.mu_u_hi[k] = nalgebra::zero();
                for &j in &qp.u_bounded {
                    sol.mu_u_lo[k][j] = self.ub.l_lo[k][j];
                    sol.mu_u_hi[k][j] = self.ub.l_hi[k][j];
                }
            }
        }
    }
}
