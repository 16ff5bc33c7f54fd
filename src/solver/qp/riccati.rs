//! A structure-exploiting QP backend: a primal-dual interior-point method (Mehrotra
//! predictor-corrector) whose Newton systems are solved by a Riccati recursion over the stages.
//!
//! Bounds `lo <= v <= hi` get slacks `s_lo = v - lo`, `s_hi = hi - v` and multipliers
//! `l_lo, l_hi >= 0`. Eliminating slacks and multipliers from the Newton system leaves an
//! equality-constrained LQ problem with Hessian `H_k + diag(l_lo/s_lo + l_hi/s_hi)`, solved by
//! ```text
//! P_N = H~_N;  Q_xx = H~_xx + A'PA,  Q_ux = H~_ux + B'PA,  Q_uu = H~_uu + B'PB,
//! K = -Q_uu^-1 Q_ux,  P_k = Q_xx + Q_ux' K        (factorization, once per iteration)
//! p_N = q~_N;  t = P c + p,  q_u = q~_u + B't,  k = -Q_uu^-1 q_u,  p_k = q~_x + A't + K'q_u
//! dx_0 = c_init,  du_k = K dx_k + k,  dx_{k+1} = A dx_k + B du_k + c_k,  lam_k = -(P_k dx_k + p_k)
//! ```
//! The predictor and corrector share the factorization. All buffers are allocated when the
//! backend first meets a horizon; an iteration allocates nothing. Multiplier signs are those of
//! [`super::kkt_residual`].
//!
//! A soft general row `G w <= d + sig` (cost `rho sig`) has a slack `s = d + sig - G w >= 0` with
//! multiplier `l >= 0`, and `sig >= 0` with multiplier `nu = rho - l >= 0`. Eliminating `s`, `l`,
//! `sig`, `nu` from the Newton system leaves `H~ + G' S G` with `S = b e / (b + e)`, `b = l/s`,
//! `e = nu/sig` (the two barriers in series: a hard row as `sig`'s barrier stiffens), and the
//! gradient term `G' (a e - b f)/(b + e)` with `a = (rc_s + l r_p)/s`, `f = rc_sig/sig - r_sig`,
//! `r_p = G w + s - sig - d`, `r_sig = rho - l - nu` (HPIPM's `d_ocp_qp` with `ns` soft rows
//! does the same elimination).

use super::kernels::{gemm_acc, gemm_nt_acc, gemv_acc};
use super::{OcpQp, QpInfo, QpSolution, QpSolver, QpStatus, StageHessian};
use crate::model::{NU, NX};
use crate::ocp::NZ;
use nalgebra::{SMatrix, SVector};

type Mx = SMatrix<f64, NX, NX>;
type Vx = SVector<f64, NX>;
type Vu = SVector<f64, NU>;

/// Settings of the interior-point method.
#[derive(Clone, Debug)]
pub struct RiccatiSettings {
    /// Iteration cap.
    pub max_iter: u32,
    /// Tolerance on the stationarity residual (scaled by `1 + |g|_inf`). The defaults
    /// (1e-5 / 1e-7 / 1e-7) suit the RTI, whose QP is one Newton step of the NLP: against
    /// 1e-7 / 1e-9 / 1e-9 they take 2.4 instead of 3.4 iterations per step, and move the applied
    /// inputs by less than 1 % of the RTI's own distance from converged SQP (the cross-check in
    /// `tests/backends.rs` asserts it).
    pub tol_stat: f64,
    /// Tolerance on the equality residual.
    pub tol_eq: f64,
    /// Tolerance on the mean complementarity `mu`.
    pub tol_comp: f64,
    /// Fraction of the step to the boundary.
    pub step_fraction: f64,
    /// Start from the last solution's multipliers (shifted by one stage after the controller's
    /// shift), with slacks and bound multipliers floored at `warm_floor`.
    pub warm_start: bool,
    /// Floor of warm-started slacks and bound multipliers.
    pub warm_floor: f64,
    /// Start cold instead when a row on is violated by more than this at `dw = 0` beyond the
    /// slack kept from the last solution (m, or the row's unit). Measured on the constrained
    /// worlds: 0.05 keeps paper-fig2 and paper-fig4c at 20 iterations or fewer per step (78-80
    /// with the retry) and takes fewer in all than 0.01 or 0.02.
    pub cold_violation: f64,
}

impl Default for RiccatiSettings {
    fn default() -> Self {
        Self {
            max_iter: 60,
            tol_stat: 1e-5,
            tol_eq: 1e-7,
            tol_comp: 1e-7,
            step_fraction: 0.995,
            warm_start: WARM_START_DEFAULT,
            warm_floor: 1e-2,
            cold_violation: 0.05,
        }
    }
}

/// A soft row's Newton coefficients (module docs): its curvature `S = b e/(b + e)`, gradient
/// term `gamma`, and what its slack and multiplier steps need.
struct RowNewton {
    curvature: f64,
    gamma: f64,
    a: f64,
    f: f64,
    be: f64,
    rc_s: f64,
    rc_sig: f64,
}

/// A row whose barrier curvature `S` is below this adds nothing to the Newton matrix.
const ROW_CURVATURE_FLOOR: f64 = 1e-10;

/// Floor of the warm-started general-row multipliers.
const ROW_FLOOR: f64 = 1e-4;

/// Whether the backend warm starts by default (see the README's benchmark for the measurement).
const WARM_START_DEFAULT: bool = true;

/// Slacks, multipliers and their steps for the bounds of one kind (states or inputs).
#[derive(Clone, Debug)]
struct Boxes<const D: usize> {
    s_lo: Vec<SVector<f64, D>>,
    s_hi: Vec<SVector<f64, D>>,
    l_lo: Vec<SVector<f64, D>>,
    l_hi: Vec<SVector<f64, D>>,
    // residuals r_lo = v - lo - s_lo, r_hi = hi - v - s_hi
    r_lo: Vec<SVector<f64, D>>,
    r_hi: Vec<SVector<f64, D>>,
    ds_lo: Vec<SVector<f64, D>>,
    ds_hi: Vec<SVector<f64, D>>,
    dl_lo: Vec<SVector<f64, D>>,
    dl_hi: Vec<SVector<f64, D>>,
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
struct SparseColumn {
    sparse: bool,
    len: usize,
    rows: [usize; SPARSE_MAX],
    vals: [f64; SPARSE_MAX],
}

impl SparseColumn {
    fn of(col: &[f64; NX]) -> Self {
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
struct Work {
    n: usize,
    // primal-dual iterate
    dx: Vec<Vx>,
    du: Vec<Vu>,
    lam: Vec<Vx>,
    xb: Boxes<NX>,
    ub: Boxes<NU>,
    // residuals
    rs_x: Vec<Vx>,
    rs_u: Vec<Vu>,
    r_dyn: Vec<Vx>,
    // Newton right-hand side and step
    q_x: Vec<Vx>,
    q_u: Vec<Vu>,
    stp_x: Vec<Vx>,
    stp_u: Vec<Vu>,
    stp_lam: Vec<Vx>,
    // factorization
    // `[A B]'` for the matrix-vector products and Q's u columns; `A'` (its first 20 rows) for
    // Q_xx, whose products would otherwise also form the unused Q_ux
    abt: Vec<[[f64; NZ]; NX]>,
    at: Vec<[[f64; NX]; NX]>,
    sparse: Vec<[SparseColumn; NX]>,
    p: Vec<Mx>,
    k: Vec<SMatrix<f64, NU, NX>>,
    quu_l: Vec<SMatrix<f64, NU, NU>>,
    pv: Vec<Vx>,
    kff: Vec<Vu>,
    // barrier diagonals
    sig_x: Vec<Vx>,
    sig_u: Vec<Vu>,
    // general soft rows, node-major (`ng` per node): slack, multiplier, l1 slack and its
    // multiplier; residuals r_p, r_sig; steps
    ng: usize,
    g_s: Vec<f64>,
    g_l: Vec<f64>,
    g_sig: Vec<f64>,
    g_nu: Vec<f64>,
    g_rp: Vec<f64>,
    g_rsig: Vec<f64>,
    g_ds: Vec<f64>,
    g_dl: Vec<f64>,
    g_dsig: Vec<f64>,
    g_dnu: Vec<f64>,
    // Hessians with `G' S G` added (used only when there are rows), and their scratch
    h_eff: Vec<StageHessian>,
    hn_eff: Mx,
    hn_tmp: [[f64; NZ]; NX],
    g_w: Vec<[f64; NZ]>,
    // whether the iterate holds a usable previous solution
    warm: bool,
    // whether this solve started from it
    started_warm: bool,
    // whether `prepare` left the starting point and its factorization for the next solve
    prepared: bool,
}

impl Work {
    fn new(n: usize, ng: usize) -> Self {
        let m = ng * (n + 1);
        Self {
            n,
            ng,
            g_s: vec![0.0; m],
            g_l: vec![0.0; m],
            g_sig: vec![0.0; m],
            g_nu: vec![0.0; m],
            g_rp: vec![0.0; m],
            g_rsig: vec![0.0; m],
            g_ds: vec![0.0; m],
            g_dl: vec![0.0; m],
            g_dsig: vec![0.0; m],
            g_dnu: vec![0.0; m],
            h_eff: vec![StageHessian::zeros(); if ng > 0 { n } else { 0 }],
            hn_eff: Mx::zeros(),
            hn_tmp: [[0.0; NZ]; NX],
            g_w: vec![[0.0; NZ]; ng],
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

/// The Riccati interior-point backend.
pub struct RiccatiQp {
    /// Settings.
    pub settings: RiccatiSettings,
    w: Option<Work>,
}

impl Default for RiccatiQp {
    fn default() -> Self {
        Self::new()
    }
}

/// In-place Cholesky of a small SPD matrix (lower factor); `false` if not positive definite.
fn cholesky<const D: usize>(a: &mut SMatrix<f64, D, D>) -> bool {
    for j in 0..D {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[(j, j)] = d;
        for i in j + 1..D {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = s / d;
        }
        for i in 0..j {
            a[(i, j)] = 0.0;
        }
    }
    true
}

/// Solves `L L' x = b` in place.
fn chol_solve<const D: usize, const C: usize>(l: &SMatrix<f64, D, D>, b: &mut SMatrix<f64, D, C>) {
    for c in 0..C {
        for i in 0..D {
            let mut s = b[(i, c)];
            for k in 0..i {
                s -= l[(i, k)] * b[(k, c)];
            }
            b[(i, c)] = s / l[(i, i)];
        }
        for i in (0..D).rev() {
            let mut s = b[(i, c)];
            for k in i + 1..D {
                s -= l[(k, i)] * b[(k, c)];
            }
            b[(i, c)] = s / l[(i, i)];
        }
    }
}

impl RiccatiQp {
    /// A backend with default settings.
    pub fn new() -> Self {
        Self {
            settings: RiccatiSettings::default(),
            w: None,
        }
    }

    /// The workspace for `qp`'s horizon, at the starting point (warm or cold), with the
    /// transposes of [`Work::transpose_dynamics`].
    fn start(&mut self, qp: &OcpQp) -> &mut Work {
        if self
            .w
            .as_ref()
            .is_none_or(|w| w.n != qp.horizon || w.ng != qp.ng)
        {
            self.w = Some(Work::new(qp.horizon, qp.ng));
        }
        let st = &self.settings;
        let w = self.w.as_mut().expect("allocated above");
        w.started_warm = st.warm_start && w.warm;
        if w.started_warm {
            w.warm_start(qp, st.warm_floor);
            // rows that switched on far violated (or a plan that jumped): the warm start would
            // creep at step lengths near 0 (60 iterations on paper-fig2's steps 1-2) where a
            // cold start takes 16-20
            if w.far_violated_rows(qp, st.cold_violation) > 0 {
                w.started_warm = false;
            }
        }
        if !w.started_warm {
            w.cold_start(qp);
        }
        w.transpose_dynamics(qp);
        w
    }
}

/// Largest step in (0, 1] keeping `v + a dv >= 0` (over the listed indices).
fn max_step<const D: usize>(
    v: &[SVector<f64, D>],
    dv: &[SVector<f64, D>],
    idx: &[usize],
    a: &mut f64,
) {
    for (vk, dk) in v.iter().zip(dv) {
        for &i in idx {
            if dk[i] < 0.0 {
                *a = a.min(-vk[i] / dk[i]);
            }
        }
    }
}

impl Work {
    /// Residuals of the current iterate; returns (stationarity, equality, mu).
    fn residuals(&mut self, qp: &OcpQp) -> (f64, f64, f64) {
        let n = self.n;
        let mut rs: f64 = 0.0;
        let mut re: f64 = 0.0;
        for k in 0..=n {
            let mut rx: Vx;
            if k < n {
                // [rx; ru] = H [dx; du] + g - [A B]' lam_{k+1}
                let mut r = qp.g[k].data.0[0];
                let mut w = [0.0; NZ];
                w[..NX].copy_from_slice(self.dx[k].as_slice());
                w[NX..].copy_from_slice(self.du[k].as_slice());
                gemv_acc(&mut r, &qp.h[k].data.0, &w);
                let mut lam_n = self.lam[k + 1].data.0[0];
                for v in &mut lam_n {
                    *v = -*v;
                }
                gemv_acc(&mut r, &self.abt[k], &lam_n);
                rx = Vx::from_column_slice(&r[..NX]);
                let mut ru = Vu::from_column_slice(&r[NX..]);
                for &j in &qp.u_bounded {
                    ru[j] += self.ub.l_hi[k][j] - self.ub.l_lo[k][j];
                    let v = self.du[k][j];
                    self.ub.r_lo[k][j] = v - qp.u_lo[k][j] - self.ub.s_lo[k][j];
                    self.ub.r_hi[k][j] = qp.u_hi[k][j] - v - self.ub.s_hi[k][j];
                    re = re
                        .max(self.ub.r_lo[k][j].abs())
                        .max(self.ub.r_hi[k][j].abs());
                }
                self.rs_u[k] = ru;
                let d = self.dx[k + 1] - qp.a[k] * self.dx[k] - qp.b[k] * self.du[k] - qp.c[k];
                re = re.max(d.amax());
                self.r_dyn[k + 1] = d;
            } else {
                rx = qp.h_n * self.dx[n] + qp.g_n;
            }
            rx += self.lam[k];
            if k >= 1 {
                for &i in &qp.x_bounded {
                    rx[i] += self.xb.l_hi[k][i] - self.xb.l_lo[k][i];
                    let v = self.dx[k][i];
                    self.xb.r_lo[k][i] = v - qp.x_lo[k][i] - self.xb.s_lo[k][i];
                    self.xb.r_hi[k][i] = qp.x_hi[k][i] - v - self.xb.s_hi[k][i];
                    re = re
                        .max(self.xb.r_lo[k][i].abs())
                        .max(self.xb.r_hi[k][i].abs());
                }
            }
            self.rs_x[k] = rx;
        }
        if self.ng > 0 {
            re = re.max(self.row_residuals(qp));
        }
        for k in 0..=n {
            rs = rs.max(self.rs_x[k].amax());
            if k < n {
                rs = rs.max(self.rs_u[k].amax());
            }
        }
        for (k, r) in self.g_rsig.iter().enumerate() {
            if qp.gd[k].is_finite() {
                rs = rs.max(r.abs());
            }
        }
        self.r_dyn[0] = self.dx[0] - qp.x0;
        re = re.max(self.r_dyn[0].amax());
        let (mut sum, mut m) = (0.0, 0usize);
        for k in 1..=n {
            for &i in &qp.x_bounded {
                sum += self.xb.s_lo[k][i] * self.xb.l_lo[k][i]
                    + self.xb.s_hi[k][i] * self.xb.l_hi[k][i];
                m += 2;
            }
        }
        for k in 0..n {
            for &j in &qp.u_bounded {
                sum += self.ub.s_lo[k][j] * self.ub.l_lo[k][j]
                    + self.ub.s_hi[k][j] * self.ub.l_hi[k][j];
                m += 2;
            }
        }
        for i in 0..self.g_s.len() {
            if qp.gd[i].is_finite() {
                sum += self.g_s[i] * self.g_l[i] + self.g_sig[i] * self.g_nu[i];
                m += 2;
            }
        }
        (rs, re, if m > 0 { sum / m as f64 } else { 0.0 })
    }

    /// `G_k [dx; du]` of row `i` (node `k`) at the current iterate.
    fn row_value(&self, qp: &OcpQp, k: usize, i: usize) -> f64 {
        let row = &qp.gc[i];
        let mut v = 0.0;
        for j in 0..NX {
            v += row[j] * self.dx[k][j];
        }
        if k < self.n {
            for j in 0..NU {
                v += row[NX + j] * self.du[k][j];
            }
        }
        v
    }

    /// The rows' part of the residuals: `G' l` into the stationarity residuals, `r_p` and
    /// `r_sig`; returns the largest `|r_p|`.
    fn row_residuals(&mut self, qp: &OcpQp) -> f64 {
        let mut re: f64 = 0.0;
        for k in 0..=self.n {
            for r in 0..self.ng {
                let i = k * self.ng + r;
                if !qp.gd[i].is_finite() {
                    self.g_rp[i] = 0.0;
                    self.g_rsig[i] = 0.0;
                    continue;
                }
                let (row, l) = (&qp.gc[i], self.g_l[i]);
                for j in 0..NX {
                    self.rs_x[k][j] += row[j] * l;
                }
                if k < self.n {
                    for j in 0..NU {
                        self.rs_u[k][j] += row[NX + j] * l;
                    }
                }
                let gw = self.row_value(qp, k, i);
                self.g_rp[i] = gw + self.g_s[i] - self.g_sig[i] - qp.gd[i];
                self.g_rsig[i] = qp.soft_l1 - l - self.g_nu[i];
                re = re.max(self.g_rp[i].abs());
            }
        }
        re
    }

    /// Row `i`'s Newton coefficients for the complementarity target `sigma_mu` (and the
    /// predictor's steps when `corrector`), see the module docs.
    fn row_newton(&self, i: usize, sigma_mu: f64, corrector: bool) -> RowNewton {
        let (s, l, sig, nu) = (self.g_s[i], self.g_l[i], self.g_sig[i], self.g_nu[i]);
        let mut rc_s = sigma_mu - s * l;
        let mut rc_sig = sigma_mu - sig * nu;
        if corrector {
            rc_s -= self.g_ds[i] * self.g_dl[i];
            rc_sig -= self.g_dsig[i] * self.g_dnu[i];
        }
        let (b, e) = (l / s, nu / sig);
        let a = (rc_s + l * self.g_rp[i]) / s;
        let f = rc_sig / sig - self.g_rsig[i];
        let be = b + e;
        RowNewton {
            curvature: b * e / be,
            gamma: (a * e - b * f) / be,
            a,
            f,
            be,
            rc_s,
            rc_sig,
        }
    }

    /// Riccati factorization with the barrier diagonals; `false` on a non-SPD `Q_uu`.
    ///
    /// Per stage, with `P = P_{k+1}`: `M = P [A B]`, `Q_xx = H~_xx + A'M_A`,
    /// `[Q_xu; Q_uu] = H~_:u + [A B]'M_B` (by columns), `Q_uu = L L'`, `Z' = Q_xu L^-T`,
    /// `K' = -Z' L^-1` and `P_k = Q_xx - Z'Z` (its lower triangle mirrored). The transposes
    /// come from [`Work::transpose_dynamics`].
    fn factorize(&mut self, qp: &OcpQp) -> bool {
        let n = self.n;
        for k in 0..=n {
            self.sig_x[k] = nalgebra::zero();
            if k >= 1 {
                for &i in &qp.x_bounded {
                    self.sig_x[k][i] = self.xb.l_lo[k][i] / self.xb.s_lo[k][i]
                        + self.xb.l_hi[k][i] / self.xb.s_hi[k][i];
                }
            }
            if k < n {
                self.sig_u[k] = nalgebra::zero();
                for &j in &qp.u_bounded {
                    self.sig_u[k][j] = self.ub.l_lo[k][j] / self.ub.s_lo[k][j]
                        + self.ub.l_hi[k][j] / self.ub.s_hi[k][j];
                }
            }
        }
        let rows = self.ng > 0;
        if rows {
            self.add_row_curvature(qp);
            self.p[n] = self.hn_eff;
        } else {
            self.p[n] = qp.h_n;
        }
        for i in 0..NX {
            self.p[n][(i, i)] += self.sig_x[n][i];
        }
        for k in (0..n).rev() {
            let (a, b) = (&qp.a[k].data.0, &qp.b[k].data.0);
            let abt = &self.abt[k];
            let pn = &self.p[k + 1].data.0;
            // M = P [A B], by columns (a sparse column of A takes a few columns of P)
            let sparse = &self.sparse[k];
            let mut ma = [[0.0; NX]; NX];
            let mut mb = [[0.0; NX]; NU];
            for ((mj, aj), sc) in ma.iter_mut().zip(a).zip(sparse) {
                if sc.sparse {
                    for t in 0..sc.len {
                        let (r, v) = (sc.rows[t], sc.vals[t]);
                        for i in 0..NX {
                            mj[i] += pn[r][i] * v;
                        }
                    }
                } else {
                    gemv_acc(mj, pn, aj);
                }
            }
            gemm_acc(&mut mb, pn, b);
            // Q_xx = H_xx + A' M_A (Q_ux is not needed: Z' comes from Q_xu)
            let h = if rows {
                &self.h_eff[k].data.0
            } else {
                &qp.h[k].data.0
            };
            let at = &self.at[k];
            let mut qxx = [[0.0; NX]; NX];
            for (j, qj) in qxx.iter_mut().enumerate() {
                qj.copy_from_slice(&h[j][..NX]);
                let sc = &sparse[j];
                if sc.sparse {
                    // by symmetry, Q e_j = M' A e_j: a few rows of M
                    for t in 0..sc.len {
                        let (r, v) = (sc.rows[t], sc.vals[t]);
                        for i in 0..NX {
                            qj[i] += ma[i][r] * v;
                        }
                    }
                } else {
                    gemv_acc(qj, at, &ma[j]);
                }
            }
            // [Q_xu; Q_uu] = H_:u + [A B]' M_B
            let mut qu: [[f64; NZ]; NU] = h[NX..].try_into().expect("NU columns");
            gemm_acc(&mut qu, abt, &mb);
            let mut quu = SMatrix::<f64, NU, NU>::zeros();
            for j in 0..NU {
                for i in 0..NU {
                    quu[(i, j)] = 0.5 * (qu[j][NX + i] + qu[i][NX + j]);
                }
                quu[(j, j)] += self.sig_u[k][j];
            }
            let mut qxu = [[0.0; NX]; NU];
            for (d, src) in qxu.iter_mut().zip(qu.iter()) {
                d.copy_from_slice(&src[..NX]);
            }
            if !cholesky(&mut quu) {
                return false;
            }
            // Z' = Q_xu L^-T, column by column
            let mut zt = [[0.0; NX]; NU];
            for c in 0..NU {
                let mut acc = qxu[c];
                for m in 0..c {
                    let l = quu[(c, m)];
                    for i in 0..NX {
                        acc[i] -= zt[m][i] * l;
                    }
                }
                let inv = 1.0 / quu[(c, c)];
                for v in &mut acc {
                    *v *= inv;
                }
                zt[c] = acc;
            }
            // K' L = -Z', from the last column back
            let kt = &mut self.k[k].data.0;
            let mut ktc = [[0.0; NX]; NU];
            for c in (0..NU).rev() {
                let mut acc = zt[c];
                for v in &mut acc {
                    *v = -*v;
                }
                for m in c + 1..NU {
                    let l = quu[(m, c)];
                    for i in 0..NX {
                        acc[i] -= ktc[m][i] * l;
                    }
                }
                let inv = 1.0 / quu[(c, c)];
                for v in &mut acc {
                    *v *= inv;
                }
                ktc[c] = acc;
            }
            for (j, kj) in kt.iter_mut().enumerate() {
                for (c, kc) in ktc.iter().enumerate() {
                    kj[c] = kc[j];
                }
            }
            // P_k = Q_xx - Z'Z
            let mut zn = zt;
            for col in &mut zn {
                for v in col {
                    *v = -*v;
                }
            }
            gemm_nt_acc(&mut qxx, &zt, &zn);
            // symmetric by construction (the lower triangle mirrored)
            let pk = &mut self.p[k].data.0;
            for j in 0..NX {
                for i in j..NX {
                    let v = qxx[j][i];
                    pk[j][i] = v;
                    pk[i][j] = v;
                }
                pk[j][j] += self.sig_x[k][j];
            }
            self.quu_l[k] = quu;
        }
        true
    }

    /// `h_eff = H + G' S G` per stage and `hn_eff` at node N (only the x part of its rows).
    fn add_row_curvature(&mut self, qp: &OcpQp) {
        let n = self.n;
        for k in 0..=n {
            // the rows that matter, scaled by sqrt(S): H += W'W on the lower triangle, mirrored
            let mut m = 0;
            for r in 0..self.ng {
                let i = k * self.ng + r;
                if !qp.gd[i].is_finite() {
                    continue;
                }
                let sv = self.row_newton(i, 0.0, false).curvature;
                // a row far from active adds nothing the iteration can see (its residuals stay
                // exact: only the Newton direction is approximate)
                if !(sv > ROW_CURVATURE_FLOOR) {
                    continue;
                }
                let q = sv.sqrt();
                let row = &qp.gc[i];
                let dst = &mut self.g_w[m];
                for c in 0..NZ {
                    dst[c] = q * row[c];
                }
                m += 1;
            }
            let dim = if k < n { NZ } else { NX };
            let h: &mut [[f64; NZ]] = if k < n {
                self.h_eff[k] = qp.h[k];
                &mut self.h_eff[k].data.0
            } else {
                self.hn_eff = qp.h_n;
                // the terminal Hessian is NX x NX: view its columns through the first NX entries
                self.hn_tmp = [[0.0; NZ]; NX];
                for (d, s) in self.hn_tmp.iter_mut().zip(self.hn_eff.data.0.iter()) {
                    d[..NX].copy_from_slice(s);
                }
                &mut self.hn_tmp
            };
            for c in 0..dim {
                for rr in c..dim {
                    let mut acc = 0.0;
                    for w in &self.g_w[..m] {
                        acc += w[c] * w[rr];
                    }
                    h[c][rr] += acc;
                    if rr != c {
                        h[rr][c] += acc;
                    }
                }
            }
            if k == n {
                for (d, s) in self.hn_eff.data.0.iter_mut().zip(self.hn_tmp.iter()) {
                    d.copy_from_slice(&s[..NX]);
                }
            }
        }
    }

    /// Caches `[A_k B_k]'` (its columns are the rows of `[A_k B_k]`), `A_k'` and the sparse
    /// columns of `A_k` for one solve.
    fn transpose_dynamics(&mut self, qp: &OcpQp) {
        for (((t, at), a), b) in self.abt.iter_mut().zip(&mut self.at).zip(&qp.a).zip(&qp.b) {
            for (c, col) in a.data.0.iter().enumerate() {
                for (r, &v) in col.iter().enumerate() {
                    t[r][c] = v;
                    at[r][c] = v;
                }
            }
            for (c, col) in b.data.0.iter().enumerate() {
                for (r, &v) in col.iter().enumerate() {
                    t[r][NX + c] = v;
                }
            }
        }
        for (sp, a) in self.sparse.iter_mut().zip(&qp.a) {
            for (sc, col) in sp.iter_mut().zip(&a.data.0) {
                *sc = SparseColumn::of(col);
            }
        }
    }

    /// Builds the LQ gradient for complementarity targets `rc = target - s l [- ds_aff dl_aff]`,
    /// solves by the factorization, and recovers slack and multiplier steps.
    fn newton(&mut self, qp: &OcpQp, sigma_mu: f64, corrector: bool) {
        let n = self.n;
        // gradient q~ = r_stat - (rc_lo - l_lo r_lo)/s_lo + (rc_hi - l_hi r_hi)/s_hi
        macro_rules! rhs {
            ($bx:expr, $k:expr, $i:expr) => {{
                let bx = &$bx;
                let mut rc_lo = sigma_mu - bx.s_lo[$k][$i] * bx.l_lo[$k][$i];
                let mut rc_hi = sigma_mu - bx.s_hi[$k][$i] * bx.l_hi[$k][$i];
                if corrector {
                    rc_lo -= bx.ds_lo[$k][$i] * bx.dl_lo[$k][$i];
                    rc_hi -= bx.ds_hi[$k][$i] * bx.dl_hi[$k][$i];
                }
                let add = -(rc_lo - bx.l_lo[$k][$i] * bx.r_lo[$k][$i]) / bx.s_lo[$k][$i]
                    + (rc_hi - bx.l_hi[$k][$i] * bx.r_hi[$k][$i]) / bx.s_hi[$k][$i];
                (add, rc_lo, rc_hi)
            }};
        }
        for k in 0..=n {
            self.q_x[k] = self.rs_x[k];
            if k >= 1 {
                for &i in &qp.x_bounded {
                    self.q_x[k][i] += rhs!(self.xb, k, i).0;
                }
            }
            if k < n {
                self.q_u[k] = self.rs_u[k];
                for &j in &qp.u_bounded {
                    self.q_u[k][j] += rhs!(self.ub, k, j).0;
                }
            }
        }
        for k in 0..=n {
            for r in 0..self.ng {
                let i = k * self.ng + r;
                if !qp.gd[i].is_finite() {
                    continue;
                }
                let gamma = self.row_newton(i, sigma_mu, corrector).gamma;
                let row = &qp.gc[i];
                for j in 0..NX {
                    self.q_x[k][j] += row[j] * gamma;
                }
                if k < n {
                    for j in 0..NU {
                        self.q_u[k][j] += row[NX + j] * gamma;
                    }
                }
            }
        }
        // backward vector pass; c~ = -r_dyn
        self.pv[n] = self.q_x[n];
        for k in (0..n).rev() {
            let t: Vx = self.pv[k + 1] - self.p[k + 1] * self.r_dyn[k + 1];
            // [qx; qu] = [q_x; q_u] + [A B]' t
            let mut q = [0.0; NZ];
            q[..NX].copy_from_slice(self.q_x[k].as_slice());
            q[NX..].copy_from_slice(self.q_u[k].as_slice());
            gemv_acc(&mut q, &self.abt[k], &t.data.0[0]);
            let qx = Vx::from_column_slice(&q[..NX]);
            let qu = Vu::from_column_slice(&q[NX..]);
            let mut kff = -qu;
            chol_solve(&self.quu_l[k], &mut kff);
            self.kff[k] = kff;
            // p_k = q_x + Q_ux' k = q_x + K' q_u
            let kq: Vx = self.k[k].tr_mul(&qu);
            self.pv[k] = qx + kq;
        }
        // forward pass
        self.stp_x[0] = -self.r_dyn[0];
        for k in 0..n {
            let du = self.k[k] * self.stp_x[k] + self.kff[k];
            self.stp_u[k] = du;
            self.stp_x[k + 1] = qp.a[k] * self.stp_x[k] + qp.b[k] * du - self.r_dyn[k + 1];
        }
        for k in 0..=n {
            self.stp_lam[k] = -(self.p[k] * self.stp_x[k] + self.pv[k]);
        }
        // slack and multiplier steps
        for k in 1..=n {
            for &i in &qp.x_bounded {
                let (_, rc_lo, rc_hi) = rhs!(self.xb, k, i);
                let dv = self.stp_x[k][i];
                let b = &mut self.xb;
                b.ds_lo[k][i] = dv + b.r_lo[k][i];
                b.ds_hi[k][i] = -dv + b.r_hi[k][i];
                b.dl_lo[k][i] = (rc_lo - b.l_lo[k][i] * b.ds_lo[k][i]) / b.s_lo[k][i];
                b.dl_hi[k][i] = (rc_hi - b.l_hi[k][i] * b.ds_hi[k][i]) / b.s_hi[k][i];
            }
        }
        for k in 0..n {
            for &j in &qp.u_bounded {
                let (_, rc_lo, rc_hi) = rhs!(self.ub, k, j);
                let dv = self.stp_u[k][j];
                let b = &mut self.ub;
                b.ds_lo[k][j] = dv + b.r_lo[k][j];
                b.ds_hi[k][j] = -dv + b.r_hi[k][j];
                b.dl_lo[k][j] = (rc_lo - b.l_lo[k][j] * b.ds_lo[k][j]) / b.s_lo[k][j];
                b.dl_hi[k][j] = (rc_hi - b.l_hi[k][j] * b.ds_hi[k][j]) / b.s_hi[k][j];
            }
        }
        // the rows' slack and multiplier steps from G dw
        for k in 0..=n {
            for r in 0..self.ng {
                let i = k * self.ng + r;
                if !qp.gd[i].is_finite() {
                    continue;
                }
                let RowNewton {
                    a,
                    f,
                    be,
                    rc_s,
                    rc_sig,
                    ..
                } = self.row_newton(i, sigma_mu, corrector);
                let (s, l, sig, nu) = (self.g_s[i], self.g_l[i], self.g_sig[i], self.g_nu[i]);
                // G dw, from the step alone
                let gdw = {
                    let row = &qp.gc[i];
                    let mut v = 0.0;
                    for j in 0..NX {
                        v += row[j] * self.stp_x[k][j];
                    }
                    if k < n {
                        for j in 0..NU {
                            v += row[NX + j] * self.stp_u[k][j];
                        }
                    }
                    v
                };
                let dsig = (a + (l / s) * gdw + f) / be;
                let ds = -self.g_rp[i] - gdw + dsig;
                self.g_dsig[i] = dsig;
                self.g_ds[i] = ds;
                self.g_dl[i] = (rc_s - l * ds) / s;
                self.g_dnu[i] = (rc_sig - nu * dsig) / sig;
            }
        }
    }

    fn step_length(&self, qp: &OcpQp) -> f64 {
        let mut a: f64 = 1.0;
        let xs = &qp.x_bounded[..];
        let us = &qp.u_bounded[..];
        max_step(&self.xb.s_lo[1..], &self.xb.ds_lo[1..], xs, &mut a);
        max_step(&self.xb.s_hi[1..], &self.xb.ds_hi[1..], xs, &mut a);
        max_step(&self.xb.l_lo[1..], &self.xb.dl_lo[1..], xs, &mut a);
        max_step(&self.xb.l_hi[1..], &self.xb.dl_hi[1..], xs, &mut a);
        max_step(&self.ub.s_lo, &self.ub.ds_lo, us, &mut a);
        max_step(&self.ub.s_hi, &self.ub.ds_hi, us, &mut a);
        max_step(&self.ub.l_lo, &self.ub.dl_lo, us, &mut a);
        max_step(&self.ub.l_hi, &self.ub.dl_hi, us, &mut a);
        for i in 0..self.g_s.len() {
            if qp.gd[i].is_finite() {
                for (v, d) in [
                    (self.g_s[i], self.g_ds[i]),
                    (self.g_l[i], self.g_dl[i]),
                    (self.g_sig[i], self.g_dsig[i]),
                    (self.g_nu[i], self.g_dnu[i]),
                ] {
                    if d < 0.0 {
                        a = a.min(-v / d);
                    }
                }
            }
        }
        a
    }

    /// Mean complementarity after a step `a`.
    fn mu_after(&self, qp: &OcpQp, a: f64) -> f64 {
        let (mut sum, mut m) = (0.0, 0usize);
        for k in 1..=self.n {
            for &i in &qp.x_bounded {
                let b = &self.xb;
                sum += (b.s_lo[k][i] + a * b.ds_lo[k][i]) * (b.l_lo[k][i] + a * b.dl_lo[k][i]);
                sum += (b.s_hi[k][i] + a * b.ds_hi[k][i]) * (b.l_hi[k][i] + a * b.dl_hi[k][i]);
                m += 2;
            }
        }
        for k in 0..self.n {
            for &j in &qp.u_bounded {
                let b = &self.ub;
                sum += (b.s_lo[k][j] + a * b.ds_lo[k][j]) * (b.l_lo[k][j] + a * b.dl_lo[k][j]);
                sum += (b.s_hi[k][j] + a * b.ds_hi[k][j]) * (b.l_hi[k][j] + a * b.dl_hi[k][j]);
                m += 2;
            }
        }
        for i in 0..self.g_s.len() {
            if qp.gd[i].is_finite() {
                sum += (self.g_s[i] + a * self.g_ds[i]) * (self.g_l[i] + a * self.g_dl[i]);
                sum += (self.g_sig[i] + a * self.g_dsig[i]) * (self.g_nu[i] + a * self.g_dnu[i]);
                m += 2;
            }
        }
        if m > 0 { sum / m as f64 } else { 0.0 }
    }

    fn take_step(&mut self, qp: &OcpQp, a: f64) {
        let n = self.n;
        for i in 0..self.g_s.len() {
            if qp.gd[i].is_finite() {
                self.g_s[i] += a * self.g_ds[i];
                self.g_l[i] += a * self.g_dl[i];
                self.g_sig[i] += a * self.g_dsig[i];
                self.g_nu[i] += a * self.g_dnu[i];
            }
        }
        for k in 0..=n {
            self.dx[k] += self.stp_x[k] * a;
            self.lam[k] += self.stp_lam[k] * a;
            if k < n {
                self.du[k] += self.stp_u[k] * a;
            }
        }
        for k in 1..=n {
            for &i in &qp.x_bounded {
                let b = &mut self.xb;
                b.s_lo[k][i] += a * b.ds_lo[k][i];
                b.s_hi[k][i] += a * b.ds_hi[k][i];
                b.l_lo[k][i] += a * b.dl_lo[k][i];
                b.l_hi[k][i] += a * b.dl_hi[k][i];
            }
        }
        for k in 0..n {
            for &j in &qp.u_bounded {
                let b = &mut self.ub;
                b.s_lo[k][j] += a * b.ds_lo[k][j];
                b.s_hi[k][j] += a * b.ds_hi[k][j];
                b.l_lo[k][j] += a * b.dl_lo[k][j];
                b.l_hi[k][j] += a * b.dl_hi[k][j];
            }
        }
    }

    /// Shifts the stored multipliers by one stage (the last stage keeps its value).
    fn shift(&mut self) {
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
    }

    /// Warm start: zero primal step (the plan already holds the last step), the stored equality
    /// multipliers, slacks at the bounds' distances and stored bound multipliers, both floored.
    fn warm_start(&mut self, qp: &OcpQp, floor: f64) {
        let n = self.n;
        let rho = qp.soft_l1;
        for i in 0..self.g_s.len() {
            if qp.gd[i].is_finite() {
                // multipliers kept within (0, rho); slacks at the row's distance at dw = 0.
                // The l1 slack's multiplier is about rho where the row holds, so its slack
                // starts at a floor scaled by 1/rho: the product sig nu starts near the floor
                // of the others, not rho times it (2-3 fewer iterations, `quadpulley bench`)
                let lf = ROW_FLOOR.min(0.5 * rho);
                self.g_l[i] = self.g_l[i].clamp(lf, (rho - lf).max(0.5 * rho));
                self.g_nu[i] = (rho - self.g_l[i]).max(lf);
                self.g_sig[i] = self.g_sig[i].max(floor * ROW_FLOOR / rho.max(1.0));
                self.g_s[i] = (qp.gd[i] + self.g_sig[i]).max(floor);
            }
        }
        for k in 0..=n {
            self.dx[k] = nalgebra::zero();
            if k < n {
                self.du[k] = nalgebra::zero();
            }
        }
        for k in 1..=n {
            for &i in &qp.x_bounded {
                let b = &mut self.xb;
                b.s_lo[k][i] = (-qp.x_lo[k][i]).max(floor);
                b.s_hi[k][i] = qp.x_hi[k][i].max(floor);
                b.l_lo[k][i] = b.l_lo[k][i].max(floor);
                b.l_hi[k][i] = b.l_hi[k][i].max(floor);
            }
        }
        for k in 0..n {
            for &j in &qp.u_bounded {
                let b = &mut self.ub;
                b.s_lo[k][j] = (-qp.u_lo[k][j]).max(floor);
                b.s_hi[k][j] = qp.u_hi[k][j].max(floor);
                b.l_lo[k][j] = b.l_lo[k][j].max(floor);
                b.l_hi[k][j] = b.l_hi[k][j].max(floor);
            }
        }
    }

    /// Cold start: zero primal and equality multipliers, unit-scale slacks and multipliers.
    fn cold_start(&mut self, qp: &OcpQp) {
        let n = self.n;
        for i in 0..self.g_s.len() {
            if qp.gd[i].is_finite() {
                self.g_sig[i] = 1.0;
                self.g_s[i] = (qp.gd[i] + 1.0).max(1.0);
                self.g_l[i] = 0.5 * qp.soft_l1;
                self.g_nu[i] = 0.5 * qp.soft_l1;
            }
        }
        for k in 0..=n {
            self.dx[k] = nalgebra::zero();
            self.lam[k] = nalgebra::zero();
            if k < n {
                self.du[k] = nalgebra::zero();
            }
        }
        for k in 1..=n {
            for &i in &qp.x_bounded {
                let b = &mut self.xb;
                b.s_lo[k][i] = (-qp.x_lo[k][i]).max(1.0);
                b.s_hi[k][i] = qp.x_hi[k][i].max(1.0);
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
    }

    fn export(&self, qp: &OcpQp, sol: &mut QpSolution) {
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

impl QpSolver for RiccatiQp {
    fn name(&self) -> &'static str {
        "riccati"
    }

    fn shift(&mut self) {
        if let Some(w) = self.w.as_mut() {
            w.shift();
            w.prepared = false;
        }
    }

    /// The starting point and the first factorization need everything but `x0`.
    fn prepare(&mut self, qp: &OcpQp) {
        let w = self.start(qp);
        w.prepared = w.factorize(qp);
    }

    fn solve(&mut self, qp: &OcpQp, sol: &mut QpSolution) -> QpInfo {
        let t0 = std::time::Instant::now();
        let st = self.settings.clone();
        let prepared = self
            .w
            .as_ref()
            .is_some_and(|w| w.prepared && w.n == qp.horizon);
        let w = if prepared {
            self.w.as_mut().expect("prepared")
        } else {
            self.start(qp)
        };
        w.prepared = false;
        let warm_started = w.started_warm;
        let mut out = w.iterate(qp, &st, prepared);
        let mut cold_restart = false;
        if !out.status.is_usable() && warm_started {
            // a warm start can sit in a bad corner (a row switched on far from its old value):
            // the same QP once more from a cold start
            w.cold_start(qp);
            w.started_warm = false;
            cold_restart = true;
            let iterations = out.iterations;
            out = w.iterate(qp, &st, false);
            out.iterations += iterations;
        }
        w.export(qp, sol);
        let status = super::checked(out.status, sol);
        w.warm = status.is_usable();
        QpInfo {
            status,
            iterations: out.iterations,
            warm_started,
            cold_restart,
            stationarity: out.stationarity,
            equality: out.equality,
            complementarity: out.mu,
            solve_ms: t0.elapsed().as_secs_f64() * 1e3,
        }
    }
}

/// Where the iterations ended.
struct Outcome {
    status: QpStatus,
    iterations: u32,
    stationarity: f64,
    equality: f64,
    mu: f64,
}

impl Work {
    /// Rows on whose bound `d` is violated by more than `tol` beyond the slack kept from the
    /// last solution (rows that switched on, or a plan that jumped).
    fn far_violated_rows(&self, qp: &OcpQp, tol: f64) -> usize {
        qp.gd
            .iter()
            .zip(&self.g_sig)
            .filter(|(d, sig)| d.is_finite() && **d + **sig < -tol)
            .count()
    }

    /// The interior-point iterations from the current iterate; `prepared`: its first
    /// factorization is already done.
    fn iterate(&mut self, qp: &OcpQp, st: &RiccatiSettings, prepared: bool) -> Outcome {
        let w = self;
        let gscale = 1.0 + qp.g.iter().map(|g| g.amax()).fold(qp.g_n.amax(), f64::max);
        let mut out = Outcome {
            status: QpStatus::MaxIterations,
            iterations: 0,
            stationarity: f64::NAN,
            equality: f64::NAN,
            mu: f64::NAN,
        };
        for it in 0..=st.max_iter {
            let (rs, re, mu) = w.residuals(qp);
            (out.stationarity, out.equality, out.mu) = (rs, re, mu);
            if !(rs.is_finite() && re.is_finite() && mu.is_finite()) {
                out.status = QpStatus::NumericalError;
                break;
            }
            if rs <= st.tol_stat * gscale && re <= st.tol_eq && mu <= st.tol_comp {
                out.status = QpStatus::Solved;
                break;
            }
            if it == st.max_iter {
                break;
            }
            out.iterations = it + 1;
            if !(it == 0 && prepared) && !w.factorize(qp) {
                out.status = QpStatus::NumericalError;
                break;
            }
            // predictor
            w.newton(qp, 0.0, false);
            let a_aff = w.step_length(qp);
            let mu_aff = w.mu_after(qp, a_aff);
            let sigma = if mu > 0.0 {
                (mu_aff / mu).powi(3).min(1.0)
            } else {
                0.0
            };
            // corrector (uses the predictor's ds, dl stored in the boxes)
            w.newton(qp, sigma * mu, true);
            let a = (st.step_fraction * w.step_length(qp)).min(1.0);
            w.take_step(qp, a);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::qp::clarabel::{ClarabelQp, tests::random_qp};
    use crate::solver::qp::kkt_residual;

    #[test]
    fn prepare_does_not_read_x0_and_changes_nothing() {
        let n = 12;
        let qp = random_qp(n, 5);
        let mut other = qp.clone();
        other.x0 = other.x0 * 3.0 + SVector::repeat(0.7);
        let (mut plain, mut prepared) = (RiccatiQp::new(), RiccatiQp::new());
        let (mut a, mut b) = (QpSolution::new(n), QpSolution::new(n));
        // twice: a cold start, then a warm start after a shift
        for round in 0..2 {
            let ia = plain.solve(&qp, &mut a);
            prepared.prepare(&other);
            let ib = prepared.solve(&qp, &mut b);
            assert_eq!(ia.status, QpStatus::Solved, "round {round}");
            assert_eq!(ia.iterations, ib.iterations, "round {round}");
            for k in 0..n {
                assert_eq!(a.du[k], b.du[k], "round {round}, du[{k}]");
                assert_eq!(a.dx[k], b.dx[k], "round {round}, dx[{k}]");
            }
            plain.shift();
            prepared.shift();
        }
    }

    #[test]
    fn warm_start_reaches_the_same_solution_in_fewer_iterations() {
        let n = 15;
        let qp = random_qp(n, 11);
        let mut rq = RiccatiQp::new();
        rq.settings.tol_comp = 1e-12;
        let (mut a, mut b) = (QpSolution::new(n), QpSolution::new(n));
        let cold = rq.solve(&qp, &mut a);
        // the same QP again (a converged SQP's last iterations look like this): warm
        let mut qp2 = qp.clone();
        // the plan moved by the step just taken: bounds and x0 are relative to it
        for k in 1..=n {
            qp2.x_lo[k][18] -= a.dx[k][18];
            qp2.x_hi[k][18] -= a.dx[k][18];
        }
        for k in 0..n {
            for j in [0, 4] {
                qp2.u_lo[k][j] -= a.du[k][j];
                qp2.u_hi[k][j] -= a.du[k][j];
            }
        }
        let warm = rq.solve(&qp2, &mut b);
        let mut cold_rq = RiccatiQp::new();
        cold_rq.settings.tol_comp = 1e-12;
        let mut c = QpSolution::new(n);
        let cold2 = cold_rq.solve(&qp2, &mut c);
        assert_eq!(
            (cold.status, warm.status, cold2.status),
            (QpStatus::Solved, QpStatus::Solved, QpStatus::Solved)
        );
        for k in 0..n {
            assert!((b.du[k] - c.du[k]).amax() < 1e-6, "du[{k}]");
        }
        assert!(
            warm.iterations <= cold2.iterations,
            "warm {} vs cold {}",
            warm.iterations,
            cold2.iterations
        );
    }

    /// `random_qp` with `ng` general soft rows per node: random directions, bounds that make
    /// some rows active, some violated at any price below `rho` (slack > 0), some off.
    fn random_constrained_qp(n: usize, seed: u64, ng: usize, rho: f64) -> OcpQp {
        let base = random_qp(n, seed);
        let mut qp =
            OcpQp::with_constraints(n, base.x_bounded.clone(), base.u_bounded.clone(), ng, rho);
        qp.h = base.h.clone();
        qp.g = base.g.clone();
        qp.h_n = base.h_n;
        qp.g_n = base.g_n;
        qp.a = base.a.clone();
        qp.b = base.b.clone();
        qp.c = base.c.clone();
        qp.x0 = base.x0;
        qp.x_lo = base.x_lo.clone();
        qp.x_hi = base.x_hi.clone();
        qp.u_lo = base.u_lo.clone();
        qp.u_hi = base.u_hi.clone();
        let mut st = seed.wrapping_mul(7919) + 13;
        let mut rnd = move || {
            st = st
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((st >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for k in 0..=n {
            for r in 0..ng {
                let i = k * ng + r;
                let mut row = SVector::<f64, NZ>::from_fn(|_, _| rnd());
                if k == n {
                    for j in NX..NZ {
                        row[j] = 0.0;
                    }
                }
                if k == 0 && r == 0 {
                    // on dx_0 alone, which is fixed: violated by exactly 1 at any price
                    for j in NX..NZ {
                        row[j] = 0.0;
                    }
                    qp.gc[i] = row;
                    qp.gd[i] = row.fixed_rows::<NX>(0).dot(&qp.x0) - 1.0;
                    continue;
                }
                qp.gc[i] = row;
                // most rows near the unconstrained step's size, a few far off or off
                let u = rnd();
                qp.gd[i] = if r == ng - 1 && k % 3 == 0 {
                    f64::INFINITY
                } else if u < -0.8 {
                    -2.0 // no step of the bounded inputs meets it cheaply: slack
                } else {
                    0.05 * u
                };
            }
        }
        qp
    }

    #[test]
    fn general_soft_rows_match_clarabel_and_meet_the_kkt_conditions() {
        for seed in 1..7 {
            let n = 12;
            let ng = 1 + (seed as usize % 4);
            let qp = random_constrained_qp(n, seed, ng, 5.0);
            let (mut a, mut b) = (QpSolution::new(n), QpSolution::new(n));
            let mut rq = RiccatiQp::new();
            rq.settings.tol_comp = 1e-12;
            rq.settings.tol_stat = 1e-9;
            let ia = rq.solve(&qp, &mut a);
            let ib = ClarabelQp::with_tolerance(1e-11).solve(&qp, &mut b);
            assert_eq!(ia.status, QpStatus::Solved, "seed {seed}");
            assert_eq!(ib.status, QpStatus::Solved, "seed {seed}");
            for sol in [&a, &b] {
                let r = kkt_residual(&qp, sol);
                assert!(
                    r.stationarity < 1e-6 && r.equality < 1e-8 && r.bounds < 1e-8,
                    "seed {seed}: {r:?}"
                );
                assert!(
                    r.dual_sign < 1e-8 && r.complementarity < 1e-6,
                    "seed {seed}: {r:?}"
                );
            }
            // the rows matter: some are active, some take slack
            assert!(
                a.mu_g.iter().any(|m| *m > 1e-3),
                "seed {seed}: no active row"
            );
            assert!(
                (a.slack_g[0] - 1.0).abs() < 1e-8,
                "seed {seed}: {}",
                a.slack_g[0]
            );
            for k in 0..n {
                assert!((a.du[k] - b.du[k]).amax() < 1e-6, "seed {seed} du[{k}]");
                assert!((a.dx[k] - b.dx[k]).amax() < 1e-6, "seed {seed} dx[{k}]");
            }
            for i in 0..a.mu_g.len() {
                assert!(
                    (a.mu_g[i] - b.mu_g[i]).abs() < 1e-5,
                    "seed {seed} mu_g[{i}]"
                );
                assert!(
                    (a.slack_g[i] - b.slack_g[i]).abs() < 1e-6,
                    "seed {seed} slack[{i}]"
                );
            }
            // warm: the same QP again after a shift still solves to the same point
            let mut c = QpSolution::new(n);
            rq.solve(&qp, &mut c);
            let ic = rq.solve(&qp, &mut c);
            assert_eq!(ic.status, QpStatus::Solved);
            for k in 0..n {
                assert!(
                    (a.du[k] - c.du[k]).amax() < 1e-6,
                    "seed {seed} warm du[{k}]"
                );
            }
        }
    }

    #[test]
    fn rows_far_violated_at_the_warm_start_start_cold_at_once() {
        let n = 12;
        let qp = random_constrained_qp(n, 3, 3, 5.0);
        let mut rq = RiccatiQp::new();
        let mut a = QpSolution::new(n);
        assert_eq!(rq.solve(&qp, &mut a).status, QpStatus::Solved);
        // the same QP with every row on moved 0.3 away: far violated at dw = 0
        let mut far = qp.clone();
        for d in far.gd.iter_mut().filter(|d| d.is_finite()) {
            *d -= 0.3;
        }
        let i = rq.solve(&far, &mut a);
        let cold = RiccatiQp::new().solve(&far, &mut QpSolution::new(n));
        assert_eq!(i.status, QpStatus::Solved);
        assert!(!i.warm_started && !i.cold_restart, "{i:?}");
        assert_eq!(i.iterations, cold.iterations);
        // no row on violated at dw = 0: warm
        let mut held = far.clone();
        for d in held.gd.iter_mut().filter(|d| d.is_finite()) {
            *d = d.max(0.0);
        }
        let near = rq.solve(&held, &mut a);
        assert!(near.warm_started && !near.cold_restart, "{near:?}");
    }

    #[test]
    fn matches_clarabel_on_random_ocp_qps() {
        for seed in 1..8 {
            let n = 15;
            let mut qp = random_qp(n, seed);
            if seed % 2 == 0 {
                // the sparse-column path: integrator-like columns, as the model's x_L and v_L
                for a in &mut qp.a {
                    for j in 0..3 {
                        a.set_column(j, &SVector::<f64, NX>::from_fn(|i, _| f64::from(i == j)));
                        let mut c = SVector::<f64, NX>::zeros();
                        c[9 + j] = 1.0;
                        c[j] = 0.04;
                        c[15] = -0.3 * j as f64;
                        a.set_column(9 + j, &c);
                    }
                }
            }
            let (mut a, mut b) = (QpSolution::new(n), QpSolution::new(n));
            let mut rq = RiccatiQp::new();
            rq.settings.tol_comp = 1e-13;
            let ia = rq.solve(&qp, &mut a);
            let ib = ClarabelQp::with_tolerance(1e-11).solve(&qp, &mut b);
            assert_eq!(ia.status, QpStatus::Solved, "seed {seed}");
            assert_eq!(ib.status, QpStatus::Solved);
            let r = kkt_residual(&qp, &a);
            assert!(
                r.stationarity < 1e-7 && r.equality < 1e-9 && r.bounds < 1e-9,
                "{r:?}"
            );
            assert!(r.dual_sign < 1e-12 && r.complementarity < 1e-8, "{r:?}");
            let scale =
                a.dx.iter()
                    .map(|v| v.amax())
                    .chain(a.du.iter().map(|v| v.amax()))
                    .fold(0.0, f64::max);
            for k in 0..n {
                assert!(
                    (a.du[k] - b.du[k]).amax() < 1e-6 * scale.max(1.0),
                    "seed {seed} du[{k}] {} vs {} kkt {:?} {:?}",
                    a.du[k],
                    b.du[k],
                    r,
                    kkt_residual(&qp, &b)
                );
                assert!(
                    (a.dx[k] - b.dx[k]).amax() < 1e-6 * scale.max(1.0),
                    "seed {seed} dx[{k}]"
                );
            }
        }
    }
}
