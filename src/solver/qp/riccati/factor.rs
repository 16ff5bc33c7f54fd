//! The Riccati factorization of the Newton matrix (with the rows' curvature) and the
//! Newton solve: its right-hand side, backward and forward recursions, slack and multiplier
//! steps.

use super::super::OcpQp;
use super::super::kernels::{gemm_acc, gemv_acc, gemv_from_acc, gemv2_acc};
use super::rows::syrk_lower;
use super::workspace::{SparseColumn, Work};
use super::{Vu, Vx};
use crate::model::{NU, NX};
use crate::ocp::NZ;
use nalgebra::SMatrix;

/// A row whose curvature `S |g|^2` is below this fraction of the largest diagonal entry of
/// its stage's Hessian (or 1, if larger) adds nothing to the Newton matrix: its residuals stay
/// exact, only the Newton direction moves, by that fraction. Late in a solve most rows are far
/// from active: at 1e-6 (1e-4 for the default weights, whose largest is 100) a fifth to a half
/// of low-tunnel-30cm's rows drop out of its last iterations' curvature, and every shipped world
/// takes the same QP iterations in every step as with the old absolute floor of 1e-10 on `S`.
const ROW_CURVATURE_FLOOR: f64 = 1e-6;

/// In-place Cholesky of a small SPD matrix (lower factor); `false` if not positive definite.
pub(super) fn cholesky<const D: usize>(a: &mut SMatrix<f64, D, D>) -> bool {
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

/// One stage's operands of `P_k`'s lower triangle ([`Stage::lower_block`]).
struct Stage<'a> {
    h: &'a [[f64; NZ]; NZ],
    at: &'a [[f64; NX]; NX],
    ma: &'a [[f64; NX]; NX],
    sparse: &'a [SparseColumn; NX],
    zt: &'a [[f64; NX]; NU],
    zn: &'a [[f64; NX]; NU],
}

// the blocks of `factorize` cover the columns 0..20
const _: () = assert!(NX <= 20);

impl Stage<'_> {
    /// Columns `F..F+4` of `Q_xx - Z'Z` on the rows from `F` (the rows above, in the upper
    /// triangle, are not computed): each entry summed in the same order as the full products
    /// `H_xx + A' M_A` then `- Z'Z`, so the lower triangle is the same to the bit; the dense
    /// columns two at a time.
    #[inline(always)]
    fn lower_block<const F: usize>(&self, qxx: &mut [[f64; NX]; NX]) {
        if F >= NX {
            return;
        }
        let end = (F + 4).min(NX);
        let (ma, at) = (self.ma, self.at);
        let mut dense = [0usize; 4];
        let mut nd = 0;
        for (j, qj) in qxx.iter_mut().enumerate().take(end).skip(F) {
            qj.copy_from_slice(&self.h[j][..NX]);
            let sc = &self.sparse[j];
            if sc.sparse {
                // by symmetry, Q e_j = M' A e_j: a few rows of M
                for t in 0..sc.len {
                    let (r, v) = (sc.rows[t], sc.vals[t]);
                    for i in F..NX {
                        qj[i] += ma[i][r] * v;
                    }
                }
            } else {
                dense[nd] = j;
                nd += 1;
            }
        }
        for pair in dense[..nd].chunks(2) {
            if let [j0, j1] = *pair {
                let (mut y0, mut y1) = (qxx[j0], qxx[j1]);
                gemv2_acc::<F, NX, NX>(&mut y0, &mut y1, at, &ma[j0], &ma[j1]);
                (qxx[j0], qxx[j1]) = (y0, y1);
            } else {
                gemv_from_acc::<F, NX, NX>(&mut qxx[pair[0]], at, &ma[pair[0]]);
            }
        }
        // - Z'Z: column j takes the columns of Z' weighted by -Z' e_j
        let col = |j: usize| -> [f64; NU] { std::array::from_fn(|c| self.zn[c][j]) };
        let mut j = F;
        while j + 1 < end {
            let (mut y0, mut y1) = (qxx[j], qxx[j + 1]);
            gemv2_acc::<F, NX, NU>(&mut y0, &mut y1, self.zt, &col(j), &col(j + 1));
            (qxx[j], qxx[j + 1]) = (y0, y1);
            j += 2;
        }
        if j < end {
            gemv_from_acc::<F, NX, NU>(&mut qxx[j], self.zt, &col(j));
        }
    }
}

impl Work {
    /// Riccati factorization with the barrier diagonals; `false` on a non-SPD `Q_uu`.
    ///
    /// Per stage, with `P = P_{k+1}`: `M = P [A B]`, `Q_xx = H~_xx + A'M_A`,
    /// `[Q_xu; Q_uu] = H~_:u + [A B]'M_B` (by columns), `Q_uu = L L'`, `Z' = Q_xu L^-T`,
    /// `K' = -Z' L^-1` and `P_k = Q_xx - Z'Z` (its lower triangle mirrored). The transposes
    /// come from [`Work::transpose_dynamics`].
    pub(super) fn factorize(&mut self, qp: &OcpQp) -> bool {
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
            self.rows.barrier();
            self.p[n] = self.terminal_hessian(qp);
        } else {
            self.p[n] = qp.h_n;
        }
        for i in 0..NX {
            self.p[n][(i, i)] += self.sig_x[n][i];
        }
        // the stage's Hessian with its rows' curvature, made where it is used (a copy of all
        // stages' would be 300 kB more to write and read back per factorization)
        let mut h_rows = [[0.0; NZ]; NZ];
        for k in (0..n).rev() {
            if rows {
                self.stage_hessian(qp, k, &mut h_rows);
            }
            let (a, b) = (&qp.a[k].data.0, &qp.b[k].data.0);
            let abt = &self.abt[k];
            let pn = &self.p[k + 1].data.0;
            // M = P [A B], by columns (a sparse column of A takes a few columns of P), the
            // dense ones two at a time
            let sparse = &self.sparse[k];
            let mut ma = [[0.0; NX]; NX];
            let mut mb = [[0.0; NX]; NU];
            let mut dense = [0usize; NX];
            let mut nd = 0;
            for (j, sc) in sparse.iter().enumerate() {
                if sc.sparse {
                    let mj = &mut ma[j];
                    for t in 0..sc.len {
                        let (r, v) = (sc.rows[t], sc.vals[t]);
                        for i in 0..NX {
                            mj[i] += pn[r][i] * v;
                        }
                    }
                } else {
                    dense[nd] = j;
                    nd += 1;
                }
            }
            for pair in dense[..nd].chunks(2) {
                if let [j0, j1] = *pair {
                    let (mut y0, mut y1) = (ma[j0], ma[j1]);
                    gemv2_acc::<0, NX, NX>(&mut y0, &mut y1, pn, &a[j0], &a[j1]);
                    (ma[j0], ma[j1]) = (y0, y1);
                } else {
                    gemv_acc(&mut ma[pair[0]], pn, &a[pair[0]]);
                }
            }
            gemm_acc(&mut mb, pn, b);
            let h = if rows { &h_rows } else { &qp.h[k].data.0 };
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
            self.kt[k] = ktc;
            // P_k = Q_xx - Z'Z with Q_xx = H_xx + A' M_A (Q_ux is not needed: Z' comes from
            // Q_xu), on the lower triangle only, by blocks of 4 columns from their diagonal row
            let mut zn = zt;
            for col in &mut zn {
                for v in col {
                    *v = -*v;
                }
            }
            let mut qxx = [[0.0; NX]; NX];
            let stage = Stage {
                h,
                at: &self.at[k],
                ma: &ma,
                sparse,
                zt: &zt,
                zn: &zn,
            };
            stage.lower_block::<0>(&mut qxx);
            stage.lower_block::<4>(&mut qxx);
            stage.lower_block::<8>(&mut qxx);
            stage.lower_block::<12>(&mut qxx);
            stage.lower_block::<16>(&mut qxx);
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

    /// `H_k + G_k' S G_k` of stage `k < N` into `h`, with the curvatures `S` that
    /// [`super::rows::Rows::barrier`] last formed.
    pub(super) fn stage_hessian(&mut self, qp: &OcpQp, k: usize, h: &mut [[f64; NZ]; NZ]) {
        *h = qp.h[k].data.0;
        self.add_row_curvature(k, NZ, h);
    }

    /// `H_N + G_N' S G_N` (the x part of node N's rows).
    pub(super) fn terminal_hessian(&mut self, qp: &OcpQp) -> super::Mx {
        // NX x NX: its columns viewed through the first NX entries of NZ
        let mut t = [[0.0; NZ]; NX];
        for (d, s) in t.iter_mut().zip(qp.h_n.data.0.iter()) {
            d[..NX].copy_from_slice(s);
        }
        self.add_row_curvature(self.n, NX, &mut t);
        let mut out = qp.h_n;
        for (d, s) in out.data.0.iter_mut().zip(t.iter()) {
            d.copy_from_slice(&s[..NX]);
        }
        out
    }

    /// `h += G_k' S G_k` on the leading `dim x dim` block, symmetric.
    ///
    /// Of the rows whose curvature counts, those with few nonzeros add `S g g'` entry by entry;
    /// the others are copied as they are (`g`) and scaled (`S g`), and their sum of rank-1
    /// updates is formed by blocks ([`syrk_lower`]); both on the lower triangle, mirrored.
    fn add_row_curvature(&mut self, k: usize, dim: usize, h: &mut [[f64; NZ]]) {
        let mut m = 0;
        let rw = &mut self.rows;
        let scale = (0..dim).map(|i| h[i][i]).fold(1.0, f64::max);
        let floor = ROW_CURVATURE_FLOOR * scale;
        for c in rw.start[k]..rw.start[k + 1] {
            let sv = rw.curv[c];
            // a row far from active adds nothing the iteration can see (its residuals stay
            // exact: only the Newton direction is approximate)
            if !(sv * rw.norm2[c] > floor) {
                continue;
            }
            let g = &rw.gc[c];
            let nz = &rw.nz[c];
            if nz.len > 0 {
                // entry by entry, on the lower triangle (column a, row b >= a)
                for (t, &a) in nz.idx[..nz.len].iter().enumerate() {
                    let a = a as usize;
                    let wa = sv * g[a];
                    for &b in &nz.idx[t..nz.len] {
                        let b = b as usize;
                        h[a][b] += wa * g[b];
                    }
                }
                continue;
            }
            rw.g[m] = *g;
            rw.sg[m] = g.map(|v| sv * v);
            m += 1;
        }
        syrk_lower(h, &rw.sg[..m], &rw.g[..m], dim);
        if rw.start[k + 1] > rw.start[k] {
            for c in 0..dim {
                for rr in c + 1..dim {
                    h[rr][c] = h[c][rr];
                }
            }
        }
    }

    /// Caches `[A_k B_k]'` (its columns are the rows of `[A_k B_k]`), `A_k'` and the sparse
    /// columns of `A_k` for one solve.
    pub(super) fn transpose_dynamics(&mut self, qp: &OcpQp) {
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
    pub(super) fn newton(&mut self, qp: &OcpQp, sigma_mu: f64, corrector: bool) {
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
            self.rows.newton_terms(
                k,
                sigma_mu,
                corrector,
                &mut self.q_x[k],
                self.q_u.get_mut(k),
            );
        }
        // backward vector pass; c~ = -r_dyn
        self.pv[n] = self.q_x[n];
        for k in (0..n).rev() {
            // t = p_{k+1} - P_{k+1} r_{k+1}
            let mut t = self.pv[k + 1].data.0[0];
            let neg_r = self.r_dyn[k + 1].data.0[0].map(|v| -v);
            gemv_acc(&mut t, &self.p[k + 1].data.0, &neg_r);
            // [qx; qu] = [q_x; q_u] + [A B]' t
            let mut q = [0.0; NZ];
            q[..NX].copy_from_slice(self.q_x[k].as_slice());
            q[NX..].copy_from_slice(self.q_u[k].as_slice());
            gemv_acc(&mut q, &self.abt[k], &t);
            let qu = Vu::from_column_slice(&q[NX..]);
            let mut kff = -qu;
            chol_solve(&self.quu_l[k], &mut kff);
            self.kff[k] = kff;
            // p_k = q_x + Q_ux' k = q_x + K' q_u
            let mut pk = [0.0; NX];
            pk.copy_from_slice(&q[..NX]);
            gemv_acc(&mut pk, &self.kt[k], &qu.data.0[0]);
            self.pv[k] = Vx::from(pk);
        }
        // forward pass
        self.stp_x[0] = -self.r_dyn[0];
        for k in 0..n {
            let mut du = self.kff[k].data.0[0];
            gemv_acc(&mut du, &self.k[k].data.0, &self.stp_x[k].data.0[0]);
            self.stp_u[k] = Vu::from(du);
            let mut x = self.r_dyn[k + 1].data.0[0].map(|v| -v);
            gemv_acc(&mut x, &qp.a[k].data.0, &self.stp_x[k].data.0[0]);
            gemv_acc(&mut x, &qp.b[k].data.0, &du);
            self.stp_x[k + 1] = Vx::from(x);
        }
        for k in 0..=n {
            let mut l = self.pv[k].data.0[0];
            gemv_acc(&mut l, &self.p[k].data.0, &self.stp_x[k].data.0[0]);
            self.stp_lam[k] = -Vx::from(l);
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
        // the rows' slack and multiplier steps from G dw (of the step alone)
        for k in 0..=n {
            self.rows.steps(k, &self.stp_x[k], self.stp_u.get(k));
        }
    }
}
