//! The multiple-shooting QP of one SQP iteration, and the interface its backends implement.
//!
//! In the step variables `dx_k`, `du_k`:
//! ```text
//! min  sum_{k<N} 1/2 [dx;du]^T H_k [dx;du] + g_k^T [dx;du] + 1/2 dx_N^T H_N dx_N + g_N^T dx_N
//! s.t. dx_0 = x0                                   (multiplier lam_0)
//!      dx_{k+1} - A_k dx_k - B_k du_k = c_k         (multiplier lam_{k+1})
//!      x_lo_k <= dx_k[i] <= x_hi_k  for i in x_bounded, k = 1..N   (mu_x_lo, mu_x_hi >= 0)
//!      u_lo_k <= du_k[j] <= u_hi_k  for j in u_bounded, k = 0..N-1 (mu_u_lo, mu_u_hi >= 0)
//!      G_k [dx_k; du_k] <= d_k + sig_k,  sig_k >= 0      for k = 0..N, `ng` rows each  (mu_g)
//! ```
//! with the cost `+ rho sum sig` added: general stage constraints made soft by an exact (l1)
//! penalty, as acados' soft constraints (`idxs`, `zl`), so that a linearization that no step
//! can satisfy still has a solution; `sig > 0` in a solution is a violation the plan accepts.
//! At node N only the `dx` part of a row is read. A row whose `d` is not finite is off.
//!
//! Multiplier signs follow `H w + g + E^T lam + mu_hi - mu_lo + G^T mu_g = 0` with `E` the
//! equality rows as written above, and `0 <= mu_g <= rho`; [`kkt_residual`] checks a solution
//! against these conditions independently of the backend that produced it.

pub mod clarabel;
mod kernels;
pub mod riccati;

use crate::model::{NU, NX};
use crate::ocp::NZ;
use nalgebra::{SMatrix, SVector};
use serde::Serialize;

/// Stage Hessian on `[dx; du]`.
pub type StageHessian = SMatrix<f64, NZ, NZ>;

/// The structured QP data. Sizes are fixed at construction; values change every iteration.
#[derive(Clone, Debug)]
pub struct OcpQp {
    /// Horizon `N`.
    pub horizon: usize,
    /// `H_k`, k = 0..N-1.
    pub h: Vec<StageHessian>,
    /// `g_k`, k = 0..N-1.
    pub g: Vec<SVector<f64, NZ>>,
    /// `H_N`.
    pub h_n: SMatrix<f64, NX, NX>,
    /// `g_N`.
    pub g_n: SVector<f64, NX>,
    /// `A_k`.
    pub a: Vec<SMatrix<f64, NX, NX>>,
    /// `B_k`.
    pub b: Vec<SMatrix<f64, NX, NU>>,
    /// `c_k` (shooting gaps `F(x_k, u_k) - x_{k+1}`).
    pub c: Vec<SVector<f64, NX>>,
    /// Value of `dx_0`.
    pub x0: SVector<f64, NX>,
    /// State indices with bounds (nodes 1..N).
    pub x_bounded: Vec<usize>,
    /// Input indices with bounds.
    pub u_bounded: Vec<usize>,
    /// State bounds per node (only `x_bounded` entries are read), k = 0..N.
    pub x_lo: Vec<SVector<f64, NX>>,
    /// See `x_lo`.
    pub x_hi: Vec<SVector<f64, NX>>,
    /// Input bounds per node (only `u_bounded` entries are read), k = 0..N-1.
    pub u_lo: Vec<SVector<f64, NU>>,
    /// See `u_lo`.
    pub u_hi: Vec<SVector<f64, NU>>,
    /// General constraint rows per node.
    pub ng: usize,
    /// Rows `G_k` on `[dx; du]`, node-major: row `r` of node `k` is `gc[k * ng + r]`.
    pub gc: Vec<SVector<f64, NZ>>,
    /// Their upper bounds `d_k` (same layout; not finite: the row is off).
    pub gd: Vec<f64>,
    /// The l1 penalty `rho` on every row's slack.
    pub soft_l1: f64,
}

impl OcpQp {
    /// A zero QP of the given structure.
    pub fn new(horizon: usize, x_bounded: Vec<usize>, u_bounded: Vec<usize>) -> Self {
        Self {
            horizon,
            h: vec![StageHessian::zeros(); horizon],
            g: vec![SVector::zeros(); horizon],
            h_n: SMatrix::zeros(),
            g_n: SVector::zeros(),
            a: vec![SMatrix::zeros(); horizon],
            b: vec![SMatrix::zeros(); horizon],
            c: vec![SVector::zeros(); horizon],
            x0: SVector::zeros(),
            x_bounded,
            u_bounded,
            x_lo: vec![SVector::repeat(f64::NEG_INFINITY); horizon + 1],
            x_hi: vec![SVector::repeat(f64::INFINITY); horizon + 1],
            u_lo: vec![SVector::repeat(f64::NEG_INFINITY); horizon],
            u_hi: vec![SVector::repeat(f64::INFINITY); horizon],
            ng: 0,
            gc: Vec::new(),
            gd: Vec::new(),
            soft_l1: 0.0,
        }
    }

    /// A zero QP with `ng` general rows per node (all off) and the l1 penalty `rho`.
    pub fn with_constraints(
        horizon: usize,
        x_bounded: Vec<usize>,
        u_bounded: Vec<usize>,
        ng: usize,
        rho: f64,
    ) -> Self {
        let rows = ng * (horizon + 1);
        Self {
            ng,
            gc: vec![SVector::zeros(); rows],
            gd: vec![f64::INFINITY; rows],
            soft_l1: rho,
            ..Self::new(horizon, x_bounded, u_bounded)
        }
    }

    /// Whether row `r` of node `k` is on.
    pub fn row_on(&self, k: usize, r: usize) -> bool {
        self.gd[k * self.ng + r].is_finite()
    }

    /// Number of primal variables.
    pub fn num_vars(&self) -> usize {
        NZ * self.horizon + NX
    }
}

/// A QP solution: primal steps and multipliers (signs as in the module docs).
#[derive(Clone, Debug)]
pub struct QpSolution {
    /// `dx_k`, k = 0..N.
    pub dx: Vec<SVector<f64, NX>>,
    /// `du_k`, k = 0..N-1.
    pub du: Vec<SVector<f64, NU>>,
    /// Equality multipliers `lam_k`, k = 0..N.
    pub lam: Vec<SVector<f64, NX>>,
    /// Lower state-bound multipliers (entries outside `x_bounded` are zero).
    pub mu_x_lo: Vec<SVector<f64, NX>>,
    /// Upper state-bound multipliers.
    pub mu_x_hi: Vec<SVector<f64, NX>>,
    /// Lower input-bound multipliers.
    pub mu_u_lo: Vec<SVector<f64, NU>>,
    /// Upper input-bound multipliers.
    pub mu_u_hi: Vec<SVector<f64, NU>>,
    /// General-row multipliers (layout of [`OcpQp::gc`]; zero for rows that are off).
    pub mu_g: Vec<f64>,
    /// General-row slacks `sig` (violations the solution accepts).
    pub slack_g: Vec<f64>,
}

impl QpSolution {
    /// Zero solution for a horizon.
    pub fn new(horizon: usize) -> Self {
        Self {
            dx: vec![SVector::zeros(); horizon + 1],
            du: vec![SVector::zeros(); horizon],
            lam: vec![SVector::zeros(); horizon + 1],
            mu_x_lo: vec![SVector::zeros(); horizon + 1],
            mu_x_hi: vec![SVector::zeros(); horizon + 1],
            mu_u_lo: vec![SVector::zeros(); horizon],
            mu_u_hi: vec![SVector::zeros(); horizon],
            mu_g: Vec::new(),
            slack_g: Vec::new(),
        }
    }

    /// Sizes the general-row parts for `qp` (allocates only when they grow).
    pub fn fit(&mut self, qp: &OcpQp) {
        let m = qp.ng * (qp.horizon + 1);
        self.mu_g.resize(m, 0.0);
        self.slack_g.resize(m, 0.0);
    }

    /// Largest slack of the general rows (0 without rows).
    pub fn max_slack(&self) -> f64 {
        self.slack_g.iter().fold(0.0, |a, &v| a.max(v))
    }

    /// Whether every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.dx.iter().all(|v| v.iter().all(|x| x.is_finite()))
            && self.du.iter().all(|v| v.iter().all(|x| x.is_finite()))
    }
}

/// Outcome of one QP solve: data, not an error.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum QpStatus {
    /// Solved to the backend's tolerances.
    Solved,
    /// Solved to reduced accuracy; the step is used.
    Inaccurate,
    /// The QP is infeasible (for example, bounds that the dynamics cannot meet).
    Infeasible,
    /// Iteration or time limit reached.
    MaxIterations,
    /// Numerical breakdown, or a non-finite solution.
    NumericalError,
}

impl QpStatus {
    /// Whether the solution may be used.
    pub fn is_usable(self) -> bool {
        matches!(self, QpStatus::Solved | QpStatus::Inaccurate)
    }
}

/// A usable status becomes `NumericalError` when the solution is not finite.
pub(crate) fn checked(status: QpStatus, sol: &QpSolution) -> QpStatus {
    if status.is_usable() && !sol.is_finite() {
        QpStatus::NumericalError
    } else {
        status
    }
}

/// Information about one QP solve (as Clarabel's and HPIPM's: status, iterations, the final
/// residuals and the time).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct QpInfo {
    /// Outcome.
    pub status: QpStatus,
    /// Interior-point iterations, a retry's included.
    pub iterations: u32,
    /// Whether the solve started from the last solution (warm).
    pub warm_started: bool,
    /// Whether the warm start was given up and the QP solved again from a cold start.
    pub cold_restart: bool,
    /// Final stationarity residual (infinity norm; NaN when not reported).
    pub stationarity: f64,
    /// Final equality (primal) residual.
    pub equality: f64,
    /// Final mean complementarity (Riccati; NaN for Clarabel).
    pub complementarity: f64,
    /// Wall time of the solve (ms).
    pub solve_ms: f64,
}

impl QpInfo {
    /// A solve that did nothing but fail.
    pub fn failed(status: QpStatus) -> Self {
        Self {
            status,
            iterations: 0,
            warm_started: false,
            cold_restart: false,
            stationarity: f64::NAN,
            equality: f64::NAN,
            complementarity: f64::NAN,
            solve_ms: 0.0,
        }
    }
}

/// A QP backend. Built once for a QP structure; `solve` reuses its workspace.
pub trait QpSolver {
    /// Backend name for reports.
    fn name(&self) -> &'static str;
    /// Solves `qp` into `sol`. A failure is reported in the returned status, never by panicking.
    fn solve(&mut self, qp: &OcpQp, sol: &mut QpSolution) -> QpInfo;
    /// The controller shifted its plan by one stage: a backend that warm starts shifts what it
    /// kept of the last solution. Default: nothing.
    fn shift(&mut self) {}
    /// Does the work on `qp` that does not read its initial value `x0`, ahead of the
    /// measurement (the RTI's preparation phase); the next [`QpSolver::solve`] of the same QP
    /// (same data but `x0`) continues from it, with the same result as without it.
    /// Default: nothing.
    fn prepare(&mut self, _qp: &OcpQp) {}
    /// Allocates what solving QPs of `qp`'s dimensions needs, ahead of the first
    /// [`QpSolver::solve`] (the controller's setup, before the control loop's clock runs).
    /// Default: nothing.
    fn reserve(&mut self, _qp: &OcpQp) {}
}

/// Residuals of the KKT conditions of a QP solution (infinity norms).
#[derive(Clone, Copy, Debug, Default)]
pub struct KktResidual {
    /// Stationarity `|H w + g + E^T lam + mu_hi - mu_lo|`.
    pub stationarity: f64,
    /// Equality constraints.
    pub equality: f64,
    /// Bound violations.
    pub bounds: f64,
    /// Negative multipliers.
    pub dual_sign: f64,
    /// `|mu * slack|`.
    pub complementarity: f64,
}

/// Evaluates the KKT conditions of `sol` for `qp`, from the structured data alone.
pub fn kkt_residual(qp: &OcpQp, sol: &QpSolution) -> KktResidual {
    let n = qp.horizon;
    let mut r = KktResidual::default();
    let upd = |a: &mut f64, v: f64| *a = a.max(v.abs());
    for k in 0..=n {
        // gradient of the Lagrangian w.r.t. dx_k (and du_k for k < N)
        let mut gx: SVector<f64, NX>;
        let mut gu = SVector::<f64, NU>::zeros();
        if k < n {
            let mut z = SVector::<f64, NZ>::zeros();
            z.fixed_rows_mut::<NX>(0).copy_from(&sol.dx[k]);
            z.fixed_rows_mut::<NU>(NX).copy_from(&sol.du[k]);
            let hz = qp.h[k] * z + qp.g[k];
            gx = hz.fixed_rows::<NX>(0).into_owned();
            gu = hz.fixed_rows::<NU>(NX).into_owned();
            gx -= qp.a[k].transpose() * sol.lam[k + 1];
            gu -= qp.b[k].transpose() * sol.lam[k + 1];
            gu += sol.mu_u_hi[k] - sol.mu_u_lo[k];
        } else {
            gx = qp.h_n * sol.dx[n] + qp.g_n;
        }
        gx += sol.lam[k];
        if k > 0 {
            gx += sol.mu_x_hi[k] - sol.mu_x_lo[k];
        }
        // general rows: G' mu_g, and their feasibility, signs and complementarity
        for j in 0..qp.ng {
            if !qp.row_on(k, j) {
                continue;
            }
            let i = k * qp.ng + j;
            let (row, mu, sig) = (&qp.gc[i], sol.mu_g[i], sol.slack_g[i]);
            let mut gw = 0.0;
            for a in 0..NX {
                gx[a] += row[a] * mu;
                gw += row[a] * sol.dx[k][a];
            }
            if k < n {
                for b in 0..NU {
                    gu[b] += row[NX + b] * mu;
                    gw += row[NX + b] * sol.du[k][b];
                }
            }
            let rho = qp.soft_l1;
            r.bounds = r
                .bounds
                .max((gw - qp.gd[i] - sig).max(0.0))
                .max((-sig).max(0.0));
            r.dual_sign = r.dual_sign.max((-mu).max(0.0)).max((mu - rho).max(0.0));
            r.complementarity = r
                .complementarity
                .max((mu * (qp.gd[i] + sig - gw)).abs())
                .max(((rho - mu) * sig).abs());
        }
        gx.iter()
            .chain(gu.iter())
            .for_each(|v| upd(&mut r.stationarity, *v));

        // equalities
        let e = if k == 0 {
            sol.dx[0] - qp.x0
        } else {
            sol.dx[k] - qp.a[k - 1] * sol.dx[k - 1] - qp.b[k - 1] * sol.du[k - 1] - qp.c[k - 1]
        };
        e.iter().for_each(|v| upd(&mut r.equality, *v));

        // bounds
        if k > 0 {
            for &i in &qp.x_bounded {
                let (lo, hi, v) = (qp.x_lo[k][i], qp.x_hi[k][i], sol.dx[k][i]);
                check_bound(&mut r, lo, hi, v, sol.mu_x_lo[k][i], sol.mu_x_hi[k][i]);
            }
        }
        if k < n {
            for &j in &qp.u_bounded {
                let (lo, hi, v) = (qp.u_lo[k][j], qp.u_hi[k][j], sol.du[k][j]);
                check_bound(&mut r, lo, hi, v, sol.mu_u_lo[k][j], sol.mu_u_hi[k][j]);
            }
        }
    }
    r
}

fn check_bound(r: &mut KktResidual, lo: f64, hi: f64, v: f64, mlo: f64, mhi: f64) {
    r.bounds = r.bounds.max((lo - v).max(0.0)).max((v - hi).max(0.0));
    r.dual_sign = r.dual_sign.max((-mlo).max(0.0)).max((-mhi).max(0.0));
    if lo.is_finite() {
        r.complementarity = r.complementarity.max((mlo * (v - lo)).abs());
    }
    if hi.is_finite() {
        r.complementarity = r.complementarity.max((mhi * (hi - v)).abs());
    }
}
