//! An iterate's residuals, the step length to the boundary, the mean complementarity after
//! a step, the step itself, and where the iterations ended.

use super::super::kernels::gemv_acc;
use super::super::{OcpQp, QpStatus};
use super::workspace::Work;
use super::{Vu, Vx};
use crate::model::NX;
use crate::ocp::NZ;
use nalgebra::SVector;

/// Where the iterations ended.
pub(super) struct Outcome {
    pub(super) status: QpStatus,
    pub(super) iterations: u32,
    pub(super) stationarity: f64,
    pub(super) equality: f64,
    pub(super) mu: f64,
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
    pub(super) fn residuals(&mut self, qp: &OcpQp) -> (f64, f64, f64) {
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
        for r in &self.rows.rsig {
            rs = rs.max(r.abs());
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
        let rw = &self.rows;
        for c in 0..rw.len() {
            sum += rw.s[c] * rw.l[c] + rw.sig[c] * rw.nu[c];
        }
        m += 2 * rw.len();
        (rs, re, if m > 0 { sum / m as f64 } else { 0.0 })
    }

    /// The rows' part of the residuals: `G' l` into the stationarity residuals, `r_p` and
    /// `r_sig`; returns the largest `|r_p|`.
    pub(super) fn row_residuals(&mut self, qp: &OcpQp) -> f64 {
        let mut gw = std::mem::take(&mut self.rows.gw);
        let full = !self.rows.gw_valid;
        for k in 0..=self.n {
            if full {
                self.rows.values(k, &self.dx[k], self.du.get(k), &mut gw);
            }
            self.rows
                .combine(k, &self.rows.l, &mut self.rs_x[k], self.rs_u.get_mut(k));
        }
        let rw = &mut self.rows;
        let mut re: f64 = 0.0;
        let r = 0..rw.slot.len();
        let (gwm, s, sig, l, nu, slot) = rows_of!(r; gw, rw.s, rw.sig, rw.l, rw.nu, rw.slot);
        let (rp, rsig) = rows_of!(mut r; rw.rp, rw.rsig);
        let m = r.len();
        for c in 0..m {
            rp[c] = gwm[c] + s[c] - sig[c] - qp.gd[slot[c]];
            rsig[c] = qp.soft_l1 - l[c] - nu[c];
            re = re.max(rp[c].abs());
        }
        rw.gw = gw;
        rw.gw_valid = true;
        re
    }

    /// Largest steps to the boundary, not capped at 1 (infinite where nothing bounds them): of
    /// the slacks (primal) and of the multipliers (dual).
    pub(super) fn step_lengths(&self, qp: &OcpQp) -> (f64, f64) {
        let (mut ap, mut ad) = (f64::INFINITY, f64::INFINITY);
        let xs = &qp.x_bounded[..];
        let us = &qp.u_bounded[..];
        max_step(&self.xb.s_lo[1..], &self.xb.ds_lo[1..], xs, &mut ap);
        max_step(&self.xb.s_hi[1..], &self.xb.ds_hi[1..], xs, &mut ap);
        max_step(&self.xb.l_lo[1..], &self.xb.dl_lo[1..], xs, &mut ad);
        max_step(&self.xb.l_hi[1..], &self.xb.dl_hi[1..], xs, &mut ad);
        max_step(&self.ub.s_lo, &self.ub.ds_lo, us, &mut ap);
        max_step(&self.ub.s_hi, &self.ub.ds_hi, us, &mut ap);
        max_step(&self.ub.l_lo, &self.ub.dl_lo, us, &mut ad);
        max_step(&self.ub.l_hi, &self.ub.dl_hi, us, &mut ad);
        let rw = &self.rows;
        for (v, d) in [(&rw.s, &rw.ds), (&rw.sig, &rw.dsig)] {
            for (v, d) in v.iter().zip(d) {
                if *d < 0.0 {
                    ap = ap.min(-v / d);
                }
            }
        }
        for (v, d) in [(&rw.l, &rw.dl), (&rw.nu, &rw.dnu)] {
            for (v, d) in v.iter().zip(d) {
                if *d < 0.0 {
                    ad = ad.min(-v / d);
                }
            }
        }
        (ap, ad)
    }

    /// Mean complementarity after a primal step `a` and a dual step `ad`.
    pub(super) fn mu_after(&self, qp: &OcpQp, a: f64, ad: f64) -> f64 {
        let (mut sum, mut m) = (0.0, 0usize);
        for k in 1..=self.n {
            for &i in &qp.x_bounded {
                let b = &self.xb;
                sum += (b.s_lo[k][i] + a * b.ds_lo[k][i]) * (b.l_lo[k][i] + ad * b.dl_lo[k][i]);
                sum += (b.s_hi[k][i] + a * b.ds_hi[k][i]) * (b.l_hi[k][i] + ad * b.dl_hi[k][i]);
                m += 2;
            }
        }
        for k in 0..self.n {
            for &j in &qp.u_bounded {
                let b = &self.ub;
                sum += (b.s_lo[k][j] + a * b.ds_lo[k][j]) * (b.l_lo[k][j] + ad * b.dl_lo[k][j]);
                sum += (b.s_hi[k][j] + a * b.ds_hi[k][j]) * (b.l_hi[k][j] + ad * b.dl_hi[k][j]);
                m += 2;
            }
        }
        let rw = &self.rows;
        for c in 0..rw.len() {
            sum += (rw.s[c] + a * rw.ds[c]) * (rw.l[c] + ad * rw.dl[c]);
            sum += (rw.sig[c] + a * rw.dsig[c]) * (rw.nu[c] + ad * rw.dnu[c]);
        }
        m += 2 * rw.len();
        if m > 0 { sum / m as f64 } else { 0.0 }
    }

    pub(super) fn take_step(&mut self, qp: &OcpQp, a: f64, ad: f64) {
        let n = self.n;
        self.rows.advance(a, ad);
        for k in 0..=n {
            self.dx[k] += self.stp_x[k] * a;
            self.lam[k] += self.stp_lam[k] * ad;
            if k < n {
                self.du[k] += self.stp_u[k] * a;
            }
        }
        for k in 1..=n {
            for &i in &qp.x_bounded {
                let b = &mut self.xb;
                b.s_lo[k][i] += a * b.ds_lo[k][i];
                b.s_hi[k][i] += a * b.ds_hi[k][i];
                b.l_lo[k][i] += ad * b.dl_lo[k][i];
                b.l_hi[k][i] += ad * b.dl_hi[k][i];
            }
        }
        for k in 0..n {
            for &j in &qp.u_bounded {
                let b = &mut self.ub;
                b.s_lo[k][j] += a * b.ds_lo[k][j];
                b.s_hi[k][j] += a * b.ds_hi[k][j];
                b.l_lo[k][j] += ad * b.dl_lo[k][j];
                b.l_hi[k][j] += ad * b.dl_hi[k][j];
            }
        }
    }
}
