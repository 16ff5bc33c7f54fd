//! The Clarabel backend: the sparse multiple-shooting QP, built once and updated in place.
//!
//! Variables are interleaved `[dx_0, du_0, dx_1, du_1, ..., dx_N]` (banded KKT). Rows: the 20(N+1)
//! equalities (zero cone), then per node the state bounds and the input bounds as pairs
//! `+e_i w <= hi`, `-e_i w <= -lo` (nonnegative cone), then the general rows `G w - sig <= d`
//! and `-sig <= 0`, with the slacks `sig` as variables after `w` and `rho` on them in `q` (a row
//! that is off keeps its entries as zeros, with `d = 1`). All dense stage blocks are kept as
//! structural nonzeros so that the pattern never changes; presolve and zero-dropping are off so
//! that Clarabel accepts the in-place updates (`engine-notes.md`).

use super::{OcpQp, QpInfo, QpSolution, QpSolver, QpStatus};
use crate::model::{NU, NX};
use crate::ocp::NZ;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

/// Clarabel backend with its solver object and assembly buffers.
pub struct ClarabelQp {
    settings: DefaultSettings<f64>,
    solver: Option<DefaultSolver<f64>>,
    p_val: Vec<f64>,
    a_val: Vec<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
}

impl Default for ClarabelQp {
    fn default() -> Self {
        Self::new()
    }
}

impl ClarabelQp {
    /// A backend with Clarabel's default tolerances.
    pub fn new() -> Self {
        Self::with_tolerance(1e-8)
    }

    /// A backend with gap and feasibility tolerances `tol` (Clarabel's default: 1e-8); tighter
    /// ones make it the reference in cross-checks.
    pub fn with_tolerance(tol: f64) -> Self {
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .tol_gap_abs(tol)
            .tol_gap_rel(tol)
            .tol_feas(tol)
            .tol_ktratio(tol.max(1e-8) * 1e-2)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .max_iter(200)
            .build()
            .expect("valid Clarabel settings");
        Self {
            settings,
            solver: None,
            p_val: Vec::new(),
            a_val: Vec::new(),
            q: Vec::new(),
            b: Vec::new(),
        }
    }
}

/// Row layout of the inequality block.
struct Rows {
    eq: usize,
    nxb: usize,
    nub: usize,
    n: usize,
    // general rows (and as many slacks)
    m: usize,
    boxes: usize,
}

impl Rows {
    fn new(qp: &OcpQp) -> Self {
        let mut r = Self {
            eq: NX * (qp.horizon + 1),
            nxb: qp.x_bounded.len(),
            nub: qp.u_bounded.len(),
            n: qp.horizon,
            m: qp.ng * (qp.horizon + 1),
            boxes: 0,
        };
        r.boxes = (0..=r.n).map(|k| r.node_rows(k)).sum::<usize>();
        r
    }
    fn g_row(&self, i: usize) -> usize {
        self.eq + self.boxes + i
    }
    fn sig_row(&self, i: usize) -> usize {
        self.eq + self.boxes + self.m + i
    }
    fn node_rows(&self, k: usize) -> usize {
        (if k >= 1 { 2 * self.nxb } else { 0 }) + (if k < self.n { 2 * self.nub } else { 0 })
    }
    fn base(&self, k: usize) -> usize {
        // rows of nodes before k: node 0 has only input rows, nodes 1..N-1 both, node N states
        if k == 0 {
            0
        } else {
            2 * self.nub + (k - 1) * 2 * (self.nxb + self.nub)
        }
    }
    fn x_row(&self, k: usize, bi: usize) -> usize {
        self.eq + self.base(k) + 2 * bi
    }
    fn u_row(&self, k: usize, bj: usize) -> usize {
        self.eq + self.base(k) + if k >= 1 { 2 * self.nxb } else { 0 } + 2 * bj
    }
    fn total(&self) -> usize {
        self.eq + self.boxes + 2 * self.m
    }
}

/// Visits the upper triangle of P in CSC order: `f(col, row, value)`.
fn visit_p(qp: &OcpQp, mut f: impl FnMut(usize, usize, f64)) {
    for k in 0..qp.horizon {
        for j in 0..NZ {
            for i in 0..=j {
                f(NZ * k + j, NZ * k + i, qp.h[k][(i, j)]);
            }
        }
    }
    let off = NZ * qp.horizon;
    for j in 0..NX {
        for i in 0..=j {
            f(off + j, off + i, qp.h_n[(i, j)]);
        }
    }
}

/// Visits A in CSC order: `f(col, row, value)`.
fn visit_a(qp: &OcpQp, rows: &Rows, mut f: impl FnMut(usize, usize, f64)) {
    let n = qp.horizon;
    for k in 0..=n {
        for j in 0..NX {
            let col = NZ * k + j;
            f(col, NX * k + j, 1.0);
            if k < n {
                for i in 0..NX {
                    f(col, NX * (k + 1) + i, -qp.a[k][(i, j)]);
                }
            }
            if let Some(bi) = qp.x_bounded.iter().position(|&b| b == j).filter(|_| k >= 1) {
                f(col, rows.x_row(k, bi), 1.0);
                f(col, rows.x_row(k, bi) + 1, -1.0);
            }
            for r in 0..qp.ng {
                let i = k * qp.ng + r;
                f(
                    col,
                    rows.g_row(i),
                    if qp.row_on(k, r) { qp.gc[i][j] } else { 0.0 },
                );
            }
        }
        if k < n {
            for j in 0..NU {
                let col = NZ * k + NX + j;
                for i in 0..NX {
                    f(col, NX * (k + 1) + i, -qp.b[k][(i, j)]);
                }
                if let Some(bj) = qp.u_bounded.iter().position(|&b| b == j) {
                    f(col, rows.u_row(k, bj), 1.0);
                    f(col, rows.u_row(k, bj) + 1, -1.0);
                }
                for r in 0..qp.ng {
                    let i = k * qp.ng + r;
                    let v = if qp.row_on(k, r) {
                        qp.gc[i][NX + j]
                    } else {
                        0.0
                    };
                    f(col, rows.g_row(i), v);
                }
            }
        }
    }
    // the slacks, after w
    for i in 0..rows.m {
        let col = qp.num_vars() + i;
        f(col, rows.g_row(i), -1.0);
        f(col, rows.sig_row(i), -1.0);
    }
}

fn csc(m: usize, ncols: usize, entries: &[(usize, usize, f64)]) -> CscMatrix<f64> {
    let mut colptr = vec![0usize; ncols + 1];
    let mut rowval = Vec::with_capacity(entries.len());
    let mut nzval = Vec::with_capacity(entries.len());
    for &(c, r, v) in entries {
        colptr[c + 1] += 1;
        rowval.push(r);
        nzval.push(v);
    }
    for c in 0..ncols {
        colptr[c + 1] += colptr[c];
    }
    CscMatrix::new(m, ncols, colptr, rowval, nzval)
}

impl ClarabelQp {
    fn fill_vectors(&mut self, qp: &OcpQp, rows: &Rows) {
        self.q.clear();
        for k in 0..qp.horizon {
            self.q.extend(qp.g[k].iter());
        }
        self.q.extend(qp.g_n.iter());
        self.q.extend(std::iter::repeat_n(qp.soft_l1, rows.m));
        self.b.clear();
        self.b.resize(rows.total(), 0.0);
        self.b[..NX].copy_from_slice(qp.x0.as_slice());
        for k in 0..qp.horizon {
            self.b[NX * (k + 1)..NX * (k + 2)].copy_from_slice(qp.c[k].as_slice());
        }
        for i in 0..rows.m {
            self.b[rows.g_row(i)] = if qp.gd[i].is_finite() { qp.gd[i] } else { 1.0 };
        }
        for k in 0..=qp.horizon {
            if k >= 1 {
                for (bi, &i) in qp.x_bounded.iter().enumerate() {
                    self.b[rows.x_row(k, bi)] = qp.x_hi[k][i];
                    self.b[rows.x_row(k, bi) + 1] = -qp.x_lo[k][i];
                }
            }
            if k < qp.horizon {
                for (bj, &j) in qp.u_bounded.iter().enumerate() {
                    self.b[rows.u_row(k, bj)] = qp.u_hi[k][j];
                    self.b[rows.u_row(k, bj) + 1] = -qp.u_lo[k][j];
                }
            }
        }
    }

    fn build(&mut self, qp: &OcpQp, rows: &Rows) -> Result<(), String> {
        let nv = qp.num_vars() + rows.m;
        let mut pe = Vec::new();
        visit_p(qp, |c, r, v| pe.push((c, r, v)));
        let mut ae = Vec::new();
        visit_a(qp, rows, |c, r, v| ae.push((c, r, v)));
        let p = csc(nv, nv, &pe);
        let a = csc(rows.total(), nv, &ae);
        let mut cones = vec![SupportedConeT::ZeroConeT(rows.eq)];
        if rows.total() > rows.eq {
            cones.push(SupportedConeT::NonnegativeConeT(rows.total() - rows.eq));
        }
        let solver = DefaultSolver::new(&p, &self.q, &a, &self.b, &cones, self.settings.clone())
            .map_err(|e| format!("{e:?}"))?;
        self.p_val = p.nzval;
        self.a_val = a.nzval;
        self.solver = Some(solver);
        Ok(())
    }
}

impl QpSolver for ClarabelQp {
    fn name(&self) -> &'static str {
        "clarabel"
    }

    fn solve(&mut self, qp: &OcpQp, sol: &mut QpSolution) -> QpInfo {
        let rows = Rows::new(qp);
        self.fill_vectors(qp, &rows);
        let fail = QpInfo::failed(QpStatus::NumericalError);
        if let Some(s) = self.solver.as_mut() {
            self.p_val.clear();
            visit_p(qp, |_, _, v| self.p_val.push(v));
            self.a_val.clear();
            visit_a(qp, &rows, |_, _, v| self.a_val.push(v));
            let ok = s.update_P(&self.p_val).is_ok()
                && s.update_A(&self.a_val).is_ok()
                && s.update_q(&self.q).is_ok()
                && s.update_b(&self.b).is_ok();
            if !ok {
                return fail;
            }
        } else if self.build(qp, &rows).is_err() {
            return fail;
        }
        let Some(s) = self.solver.as_mut() else {
            return fail;
        };
        s.solve();
        let status = match s.solution.status {
            SolverStatus::Solved => QpStatus::Solved,
            SolverStatus::AlmostSolved => QpStatus::Inaccurate,
            SolverStatus::PrimalInfeasible
            | SolverStatus::DualInfeasible
            | SolverStatus::AlmostPrimalInfeasible
            | SolverStatus::AlmostDualInfeasible => QpStatus::Infeasible,
            SolverStatus::MaxIterations | SolverStatus::MaxTime => QpStatus::MaxIterations,
            _ => QpStatus::NumericalError,
        };
        let iterations = s.solution.iterations;
        let (x, z) = (&s.solution.x, &s.solution.z);
        sol.fit(qp);
        for i in 0..rows.m {
            let on = qp.gd[i].is_finite();
            sol.mu_g[i] = if on { z[rows.g_row(i)] } else { 0.0 };
            sol.slack_g[i] = if on { x[qp.num_vars() + i] } else { 0.0 };
        }
        for k in 0..=qp.horizon {
            sol.dx[k].copy_from_slice(&x[NZ * k..NZ * k + NX]);
            sol.lam[k].copy_from_slice(&z[NX * k..NX * k + NX]);
            sol.mu_x_lo[k] = nalgebra::zero();
            sol.mu_x_hi[k] = nalgebra::zero();
            if k >= 1 {
                for (bi, &i) in qp.x_bounded.iter().enumerate() {
                    sol.mu_x_hi[k][i] = z[rows.x_row(k, bi)];
                    sol.mu_x_lo[k][i] = z[rows.x_row(k, bi) + 1];
                }
            }
            if k < qp.horizon {
                sol.du[k].copy_from_slice(&x[NZ * k + NX..NZ * (k + 1)]);
                sol.mu_u_lo[k] = nalgebra::zero();
                sol.mu_u_hi[k] = nalgebra::zero();
                for (bj, &j) in qp.u_bounded.iter().enumerate() {
                    sol.mu_u_hi[k][j] = z[rows.u_row(k, bj)];
                    sol.mu_u_lo[k][j] = z[rows.u_row(k, bj) + 1];
                }
            }
        }
        QpInfo {
            status: super::checked(status, sol),
            iterations,
            warm_started: false,
            cold_restart: false,
            stationarity: s.solution.r_dual,
            equality: s.solution.r_prim,
            complementarity: f64::NAN,
            solve_ms: s.solution.solve_time * 1e3,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::solver::qp::kkt_residual;

    /// A random, well-posed OCP-structured QP (deterministic LCG).
    pub(crate) fn random_qp(n: usize, seed: u64) -> OcpQp {
        let mut s = seed;
        let mut rnd = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let mut qp = OcpQp::new(n, vec![18], vec![0, 4]);
        for k in 0..n {
            let m = nalgebra::SMatrix::<f64, NZ, NZ>::from_fn(|_, _| rnd());
            qp.h[k] = m * m.transpose() * 0.1 + nalgebra::SMatrix::identity();
            qp.g[k] = nalgebra::SVector::from_fn(|_, _| rnd());
            qp.a[k] =
                nalgebra::SMatrix::identity() + nalgebra::SMatrix::from_fn(|_, _| 0.05 * rnd());
            qp.b[k] = nalgebra::SMatrix::from_fn(|_, _| 0.1 * rnd());
            qp.c[k] = nalgebra::SVector::from_fn(|_, _| 0.01 * rnd());
            qp.u_lo[k] = nalgebra::SVector::repeat(-0.3);
            qp.u_hi[k] = nalgebra::SVector::repeat(0.3);
        }
        qp.h_n = nalgebra::SMatrix::identity() * 2.0;
        qp.g_n = nalgebra::SVector::from_fn(|_, _| rnd());
        qp.x0 = nalgebra::SVector::from_fn(|_, _| 0.1 * rnd());
        for k in 1..=n {
            qp.x_lo[k][18] = -0.05;
            qp.x_hi[k][18] = 0.05;
        }
        qp
    }

    #[test]
    fn solution_satisfies_kkt_and_updates_in_place() {
        let mut backend = ClarabelQp::new();
        for seed in 1..4 {
            let qp = random_qp(12, seed);
            let mut sol = QpSolution::new(12);
            let info = backend.solve(&qp, &mut sol);
            assert_eq!(info.status, QpStatus::Solved);
            let r = kkt_residual(&qp, &sol);
            assert!(r.stationarity < 1e-6, "{r:?}");
            assert!(r.equality < 1e-7, "{r:?}");
            assert!(
                r.bounds < 1e-7 && r.dual_sign < 1e-7 && r.complementarity < 1e-6,
                "{r:?}"
            );
            // some bounds are active, so the multipliers are exercised
            let active = sol
                .mu_u_hi
                .iter()
                .chain(sol.mu_u_lo.iter())
                .any(|m| m.max() > 1e-3)
                || sol
                    .mu_x_hi
                    .iter()
                    .chain(sol.mu_x_lo.iter())
                    .any(|m| m.max() > 1e-3);
            assert!(active);
        }
    }
}
