//! The general rows that are on in one QP, compacted node by node.
//!
//! A QP's row slots (`OcpQp::gd`, `ng` per node) are mostly off: two-tunnels has 4,575 slots
//! and 1,100-1,900 rows on. The iterate of the rows that are on (slacks, multipliers, their
//! residuals and steps) is gathered into contiguous arrays at the start of a solve and
//! scattered back to the slots at its end, so that the dozen passes of an iteration over the
//! rows run over the rows that are on only, without a test per slot. The slots keep what the
//! next solve's warm start reads (shifted with the plan).
//!
//! The rows' curvature of a stage, `sum_i S_i g_i g_i'`, is one blocked product over its dense
//! rows ([`syrk_lower`]): the 8 x 4 and 4 x 4 blocks of its lower triangle, each summed over
//! the rows in registers, where a rank-1 update per row would load and store the triangle once
//! per row. The rows with few nonzeros ([`Nonzeros`]) add theirs entry by entry.

use super::super::kernels::fma;
use super::{Vu, Vx};
use crate::model::NX;
use crate::ocp::NZ;

/// `NZ` padded to whole blocks of 4.
pub(super) const NZP: usize = NZ.div_ceil(4) * 4;

/// A row with at most this many nonzeros adds its curvature entry by entry (the tilt and
/// rate rows: one or two; a node's clearance rows: 7-10), the others by [`syrk_lower`].
const SPARSE_MAX: usize = 10;

/// Each array sliced to the rows `r` (`mut`: mutably), all of one length, so that a loop over
/// `0..r.len()` indexes them without bounds checks: a row's scalar work, not its multiply-adds,
/// is a pass's cost (a Newton solve at 1,892 rows 0.077 -> 0.056 ms).
macro_rules! rows_of {
    (mut $r:expr; $($v:expr),+ $(,)?) => {{
        let (r, m) = ($r.clone(), $r.len());
        ($(&mut $v[r.clone()][..m]),+)
    }};
    ($r:expr; $($v:expr),+ $(,)?) => {{
        let (r, m) = ($r.clone(), $r.len());
        ($(&$v[r.clone()][..m]),+)
    }};
}

/// A sparse row's nonzeros.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Nonzeros {
    pub(super) len: usize,
    pub(super) idx: [u8; SPARSE_MAX],
}

/// The rows that are on, node-major, and their iterate.
pub(super) struct Rows {
    /// Each row's slot in `OcpQp::gc` and `OcpQp::gd`.
    pub(super) slot: Vec<usize>,
    /// The rows themselves, padded with zeros (node N's: its x part only).
    pub(super) gc: Vec<[f64; NZP]>,
    /// Their nonzeros where they are few (`len = 0`: dense).
    pub(super) nz: Vec<Nonzeros>,
    /// Their squared norms `|g|^2`.
    pub(super) norm2: Vec<f64>,
    /// Node `k`'s rows are `start[k]..start[k + 1]`.
    pub(super) start: Vec<usize>,
    /// Number of nodes, `N + 1`.
    nodes: usize,
    /// Slack `s`, multiplier `l`, l1 slack `sig` and its multiplier `nu`.
    pub(super) s: Vec<f64>,
    pub(super) l: Vec<f64>,
    pub(super) sig: Vec<f64>,
    pub(super) nu: Vec<f64>,
    /// Residuals `r_p = G w + s - sig - d` and `r_sig = rho - l - nu`.
    pub(super) rp: Vec<f64>,
    pub(super) rsig: Vec<f64>,
    /// Steps.
    pub(super) ds: Vec<f64>,
    pub(super) dl: Vec<f64>,
    pub(super) dsig: Vec<f64>,
    pub(super) dnu: Vec<f64>,
    /// The barrier terms of the iterate ([`Rows::barrier`]): `1/s`, `1/sig`, `b = l/s`,
    /// `e = nu/sig`, `1/(b + e)` and the curvature `S = b e/(b + e)`.
    pub(super) inv_s: Vec<f64>,
    pub(super) inv_sig: Vec<f64>,
    pub(super) b: Vec<f64>,
    pub(super) e: Vec<f64>,
    pub(super) inv_be: Vec<f64>,
    pub(super) curv: Vec<f64>,
    /// One Newton solve's terms ([`Rows::newton_terms`]): the complementarity targets
    /// `rc_s`, `rc_sig`, `a` and `f`.
    pub(super) rc_s: Vec<f64>,
    pub(super) rc_sig: Vec<f64>,
    pub(super) a: Vec<f64>,
    pub(super) f: Vec<f64>,
    /// One stage's rows scaled by their curvature (`S g`) and as they are, padded.
    pub(super) sg: Vec<[f64; NZP]>,
    pub(super) g: Vec<[f64; NZP]>,
    /// `G dw` of the last Newton solve (the corrector's is the step taken).
    pub(super) gdw: Vec<f64>,
    /// `G w` at the iterate, kept by [`Rows::advance`] from the step's `G dw` once
    /// `gw_valid` (a full product per iteration otherwise: a third of the rows' residual work).
    pub(super) gw: Vec<f64>,
    pub(super) gw_valid: bool,
}

impl Rows {
    /// Room for `m` rows in all, at most `ng` per node, `n + 1` nodes: a solve allocates
    /// nothing.
    pub(super) fn new(n: usize, ng: usize) -> Self {
        let m = ng * (n + 1);
        let v = || Vec::with_capacity(m);
        Self {
            slot: Vec::with_capacity(m),
            gc: Vec::with_capacity(m),
            nz: Vec::with_capacity(m),
            norm2: Vec::with_capacity(m),
            start: Vec::with_capacity(n + 2),
            nodes: n + 1,
            s: v(),
            l: v(),
            sig: v(),
            nu: v(),
            rp: v(),
            rsig: v(),
            ds: v(),
            dl: v(),
            dsig: v(),
            dnu: v(),
            inv_s: v(),
            inv_sig: v(),
            b: v(),
            e: v(),
            inv_be: v(),
            curv: v(),
            rc_s: v(),
            rc_sig: v(),
            a: v(),
            f: v(),
            gdw: v(),
            gw: v(),
            gw_valid: false,
            sg: vec![[0.0; NZP]; ng],
            g: vec![[0.0; NZP]; ng],
        }
    }

    /// Number of rows on.
    pub(super) fn len(&self) -> usize {
        self.slot.len()
    }

    /// Node `k`'s rows.
    pub(super) fn of_node(&self, k: usize) -> std::ops::Range<usize> {
        self.start[k]..self.start[k + 1]
    }

    /// Compacts the rows that are on in `gd` (`ng` per node; their rows in `gc`) with their
    /// slots' iterate.
    pub(super) fn gather(
        &mut self,
        gd: &[f64],
        gc: &[nalgebra::SVector<f64, NZ>],
        ng: usize,
        (s, l, sig, nu): (&[f64], &[f64], &[f64], &[f64]),
    ) {
        self.slot.clear();
        self.gc.clear();
        self.nz.clear();
        self.norm2.clear();
        self.start.clear();
        for v in [&mut self.s, &mut self.l, &mut self.sig, &mut self.nu] {
            v.clear();
        }
        self.start.push(0);
        if ng > 0 {
            for (k, node) in gd.chunks_exact(ng).enumerate() {
                for (r, d) in node.iter().enumerate() {
                    if d.is_finite() {
                        let i = k * ng + r;
                        let dim = if k + 1 < self.nodes { NZ } else { NX };
                        let mut g = [0.0; NZP];
                        g[..dim].copy_from_slice(&gc[i].as_slice()[..dim]);
                        let mut nz = Nonzeros::default();
                        for (j, &v) in g[..dim].iter().enumerate() {
                            if v != 0.0 {
                                if nz.len == SPARSE_MAX {
                                    nz.len = 0;
                                    break;
                                }
                                nz.idx[nz.len] = j as u8;
                                nz.len += 1;
                            }
                        }
                        self.norm2.push(g.iter().map(|v| v * v).sum());
                        self.gc.push(g);
                        self.nz.push(nz);
                        self.slot.push(i);
                        self.s.push(s[i]);
                        self.l.push(l[i]);
                        self.sig.push(sig[i]);
                        self.nu.push(nu[i]);
                    }
                }
                self.start.push(self.slot.len());
            }
        }
        // no rows (`ng = 0`): every node's range is empty
        self.start.resize(self.nodes + 1, self.slot.len());
        let m = self.slot.len();
        for v in [
            &mut self.rp,
            &mut self.rsig,
            &mut self.ds,
            &mut self.dl,
            &mut self.dsig,
            &mut self.dnu,
            &mut self.inv_s,
            &mut self.inv_sig,
            &mut self.b,
            &mut self.e,
            &mut self.inv_be,
            &mut self.curv,
            &mut self.rc_s,
            &mut self.rc_sig,
            &mut self.a,
            &mut self.f,
            &mut self.gdw,
            &mut self.gw,
        ] {
            v.clear();
            v.resize(m, 0.0);
        }
        self.gw_valid = false;
    }

    /// `out[c] = g_c' [x; u]` for node `k`'s rows (`u`: none at node N).
    #[inline(always)]
    pub(super) fn values(&self, k: usize, x: &Vx, u: Option<&Vu>, out: &mut [f64]) {
        let mut w = [0.0; NZP];
        w[..NX].copy_from_slice(x.as_slice());
        if let Some(u) = u {
            w[NX..NZ].copy_from_slice(u.as_slice());
        }
        for c in self.of_node(k) {
            out[c] = dot_padded(&self.gc[c], &w);
        }
    }

    /// `[x; u] += sum_c coef[c] g_c` over node `k`'s rows (`u`: none at node N).
    #[inline(always)]
    pub(super) fn combine(&self, k: usize, coef: &[f64], x: &mut Vx, u: Option<&mut Vu>) {
        let mut acc = [0.0; NZP];
        for c in self.of_node(k) {
            let (g, a) = (&self.gc[c], coef[c]);
            for (y, &v) in acc.iter_mut().zip(g) {
                *y = fma(v, a, *y);
            }
        }
        for (y, v) in x.iter_mut().zip(&acc[..NX]) {
            *y += v;
        }
        if let Some(u) = u {
            for (y, v) in u.iter_mut().zip(&acc[NX..NZ]) {
                *y += v;
            }
        }
    }

    /// The barrier terms of the current iterate (once per factorization; three divisions a
    /// row, which the Newton solves then multiply by).
    pub(super) fn barrier(&mut self) {
        let r = 0..self.len();
        let (s, l, sig, nu) = rows_of!(r; self.s, self.l, self.sig, self.nu);
        let (inv_s, inv_sig, bo, eo, inv_be, curv) =
            rows_of!(mut r; self.inv_s, self.inv_sig, self.b, self.e, self.inv_be, self.curv);
        let m = r.len();
        for c in 0..m {
            let (is, isg) = (1.0 / s[c], 1.0 / sig[c]);
            let (b, e) = (l[c] * is, nu[c] * isg);
            let ibe = 1.0 / (b + e);
            inv_s[c] = is;
            inv_sig[c] = isg;
            bo[c] = b;
            eo[c] = e;
            inv_be[c] = ibe;
            curv[c] = b * e * ibe;
        }
    }

    /// The Newton right-hand side's terms of node `k`'s rows for the complementarity target
    /// `sigma_mu` (less the predictor's `ds dl`, `dsig dnu` when `corrector`), module docs of
    /// `riccati`: `a = (rc_s + l r_p)/s`, `f = rc_sig/sig - r_sig`, `gamma = (a e - b f)/(b +
    /// e)`, and their gradient term `G' gamma` added to `[x; u]` in the same pass.
    #[inline(always)]
    pub(super) fn newton_terms(
        &mut self,
        k: usize,
        sigma_mu: f64,
        corrector: bool,
        x: &mut Vx,
        u: Option<&mut Vu>,
    ) {
        let mut acc = [0.0; NZP];
        // the node's rows as slices of one length, so that the loop indexes without bounds
        // checks (a row's scalar work, not its multiply-adds, was the pass's cost)
        let r = self.of_node(k);
        let (s, l, sig, nu, ds, dl, dsig, dnu) =
            rows_of!(r; self.s, self.l, self.sig, self.nu, self.ds, self.dl, self.dsig, self.dnu);
        let (rp, rsig, inv_s, inv_sig, b, e, inv_be, gc) = rows_of!(r; self.rp, self.rsig, self.inv_s, self.inv_sig, self.b, self.e, self.inv_be, self.gc);
        let (rc_s_out, rc_sig_out, a_out, f_out) =
            rows_of!(mut r; self.rc_s, self.rc_sig, self.a, self.f);
        let m = r.len();
        for c in 0..m {
            let mut rc_s = sigma_mu - s[c] * l[c];
            let mut rc_sig = sigma_mu - sig[c] * nu[c];
            if corrector {
                rc_s -= ds[c] * dl[c];
                rc_sig -= dsig[c] * dnu[c];
            }
            let a = (rc_s + l[c] * rp[c]) * inv_s[c];
            let f = rc_sig * inv_sig[c] - rsig[c];
            rc_s_out[c] = rc_s;
            rc_sig_out[c] = rc_sig;
            a_out[c] = a;
            f_out[c] = f;
            let gamma = (a * e[c] - b[c] * f) * inv_be[c];
            for (y, &v) in acc.iter_mut().zip(&gc[c]) {
                *y = fma(v, gamma, *y);
            }
        }
        for (y, v) in x.iter_mut().zip(&acc[..NX]) {
            *y += v;
        }
        if let Some(u) = u {
            for (y, v) in u.iter_mut().zip(&acc[NX..NZ]) {
                *y += v;
            }
        }
    }

    /// Node `k`'s rows' slack and multiplier steps from `G dw` of the Newton step `dw = [x;
    /// u]` (kept in `gdw`), in one pass.
    #[inline(always)]
    pub(super) fn steps(&mut self, k: usize, x: &Vx, u: Option<&Vu>) {
        let mut w = [0.0; NZP];
        w[..NX].copy_from_slice(x.as_slice());
        if let Some(u) = u {
            w[NX..NZ].copy_from_slice(u.as_slice());
        }
        let r = self.of_node(k);
        let (gc, a, b, f, inv_be, rp, rc_s, rc_sig) = rows_of!(r; self.gc, self.a, self.b, self.f, self.inv_be, self.rp, self.rc_s, self.rc_sig);
        let (l, nu, inv_s, inv_sig) = rows_of!(r; self.l, self.nu, self.inv_s, self.inv_sig);
        let (gdw_out, dsig_out, ds_out, dl_out, dnu_out) =
            rows_of!(mut r; self.gdw, self.dsig, self.ds, self.dl, self.dnu);
        let m = r.len();
        for c in 0..m {
            let gdw = dot_padded(&gc[c], &w);
            gdw_out[c] = gdw;
            let dsig = (a[c] + b[c] * gdw + f[c]) * inv_be[c];
            let ds = -rp[c] - gdw + dsig;
            dsig_out[c] = dsig;
            ds_out[c] = ds;
            dl_out[c] = (rc_s[c] - l[c] * ds) * inv_s[c];
            dnu_out[c] = (rc_sig[c] - nu[c] * dsig) * inv_sig[c];
        }
    }

    /// The rows' part of a step `a` (primal), `ad` (dual): slacks, multipliers and `G w`.
    pub(super) fn advance(&mut self, a: f64, ad: f64) {
        let r = 0..self.len();
        let (ds, dl, dsig, dnu) = rows_of!(r; self.ds, self.dl, self.dsig, self.dnu);
        let (s, l, sig, nu) = rows_of!(mut r; self.s, self.l, self.sig, self.nu);
        let m = r.len();
        for c in 0..m {
            s[c] += a * ds[c];
            l[c] += ad * dl[c];
            sig[c] += a * dsig[c];
            nu[c] += ad * dnu[c];
        }
        if self.gw_valid {
            for (g, d) in self.gw.iter_mut().zip(&self.gdw) {
                *g = fma(a, *d, *g);
            }
        }
    }

    /// Writes the iterate back to the slots.
    pub(super) fn scatter(
        &self,
        (s, l, sig, nu): (&mut [f64], &mut [f64], &mut [f64], &mut [f64]),
    ) {
        for (c, &i) in self.slot.iter().enumerate() {
            s[i] = self.s[c];
            l[i] = self.l[c];
            sig[i] = self.sig[c];
            nu[i] = self.nu[c];
        }
    }
}

/// `g' w` of two padded vectors, in four partial sums.
#[inline(always)]
fn dot_padded(g: &[f64; NZP], w: &[f64; NZP]) -> f64 {
    let mut v = [0.0; 4];
    for (gb, wb) in g.chunks_exact(4).zip(w.chunks_exact(4)) {
        for i in 0..4 {
            v[i] = fma(gb[i], wb[i], v[i]);
        }
    }
    (v[0] + v[1]) + (v[2] + v[3])
}

/// `h += sum_i sg_i g_i'` on the block of columns `CB..CB + 4` and rows `RB..RB + R` (`R` 8,
/// or 4 where 8 would pass `NZP`; within `D`, the lower triangle only), summed over the rows
/// in registers: per row, `R / 4` loaded row vectors, four broadcasts and `R` fused
/// multiply-adds into independent sums (eight hide the multiply-add's latency one row at a
/// time). The offsets and the dimension are fixed at compile time, so the write-back has no
/// run-time tests.
#[inline(always)]
fn block<const CB: usize, const RB: usize, const R: usize, const D: usize>(
    h: &mut [[f64; NZ]],
    sg: &[[f64; NZP]],
    g: &[[f64; NZP]],
) {
    if CB >= D || RB >= D {
        return;
    }
    let mut acc = [[0.0; R]; 4];
    for (w, x) in sg.iter().zip(g) {
        let xr: [f64; R] = std::array::from_fn(|b| x[RB + b]);
        for (a, col) in acc.iter_mut().enumerate() {
            let wc = w[CB + a];
            for (v, &xv) in col.iter_mut().zip(&xr) {
                *v = fma(wc, xv, *v);
            }
        }
    }
    for (a, col) in acc.iter().enumerate() {
        let c = CB + a;
        if c >= D {
            break;
        }
        if RB >= CB + 4 && RB + R <= D {
            // below the diagonal and inside: the whole column block
            let hc = &mut h[c][RB..RB + R];
            for (y, v) in hc.iter_mut().zip(col) {
                *y += v;
            }
        } else {
            for (b, v) in col.iter().enumerate() {
                let r = RB + b;
                if r >= c && r < D {
                    h[c][r] += v;
                }
            }
        }
    }
}

/// `h += sum_i sg_i g_i'` on the lower triangle (column `c`, rows from `c` on) of the leading
/// `dim x dim` block of the column-major `h` (`dim` is `NZ` or `NX`); the entries above the
/// diagonal are left to the caller's mirror. `sg` and `g` are zero beyond `dim`.
pub(super) fn syrk_lower(h: &mut [[f64; NZ]], sg: &[[f64; NZP]], g: &[[f64; NZP]], dim: usize) {
    if sg.is_empty() {
        return;
    }
    match dim {
        NZ => syrk_lower_of::<NZ>(h, sg, g),
        NX => syrk_lower_of::<NX>(h, sg, g),
        _ => unreachable!("a stage's or the last node's rows"),
    }
}

/// [`syrk_lower`] at a dimension `D` fixed at compile time: the lower triangle by column
/// blocks of 4, each by row blocks of 8 from its diagonal, and of 4 where 8 would pass `NZP`.
fn syrk_lower_of<const D: usize>(h: &mut [[f64; NZ]], sg: &[[f64; NZP]], g: &[[f64; NZP]]) {
    macro_rules! blocks {
        ($($cb:literal: $($rb:literal)* ; $($rb4:literal)*),* $(,)?) => {
            $(
                $(block::<$cb, $rb, 8, D>(h, sg, g);)*
                $(block::<$cb, $rb4, 4, D>(h, sg, g);)*
            )*
        };
    }
    blocks!(
        0: 0 8 16; 24,
        4: 4 12 20;,
        8: 8 16; 24,
        12: 12 20;,
        16: 16; 24,
        20: 20;,
        24: ; 24,
    );
}

// the blocks of `syrk_lower` cover NZP
const _: () = assert!(NZP == 28);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_blocked_product_is_the_sum_of_the_rank_one_updates() {
        for (dim, m) in [(NZ, 7), (NZ, 1), (20, 5), (NZ, 0)] {
            let row = |i: usize| -> [f64; NZP] {
                std::array::from_fn(|j| {
                    if j < dim {
                        ((i * 31 + j * 7) % 13) as f64 / 13.0 - 0.4
                    } else {
                        0.0
                    }
                })
            };
            let g: Vec<[f64; NZP]> = (0..m).map(row).collect();
            let w: Vec<f64> = (0..m).map(|i| 0.5 + i as f64).collect();
            let sg: Vec<[f64; NZP]> = g
                .iter()
                .zip(&w)
                .map(|(r, s)| std::array::from_fn(|j| s * r[j]))
                .collect();
            let mut h = vec![[0.25; NZ]; NZ];
            syrk_lower(&mut h, &sg, &g, dim);
            for c in 0..NZ {
                for r in 0..NZ {
                    let want = if c < dim && r < dim && r >= c {
                        0.25 + (0..m).map(|i| w[i] * g[i][c] * g[i][r]).sum::<f64>()
                    } else {
                        0.25
                    };
                    assert!((h[c][r] - want).abs() < 1e-12, "dim {dim} m {m} ({r}, {c})");
                }
            }
        }
    }

    /// The blocked product's time per stage for 8-32 dense rows (a timing loop run by hand:
    /// `cargo test --release --lib syrk_time -- --ignored --nocapture`; it asserts nothing).
    #[test]
    #[ignore]
    fn syrk_time() {
        for m in [8usize, 16, 24, 32] {
            let g: Vec<[f64; NZP]> = (0..m)
                .map(|i| {
                    std::array::from_fn(|j| {
                        if j < NZ {
                            ((i * 31 + j * 7) % 13) as f64 / 13.0 - 0.4
                        } else {
                            0.0
                        }
                    })
                })
                .collect();
            let sg = g.clone();
            let mut h = vec![[0.0; NZ]; NZ];
            let reps = 200_000 / m;
            let mut best = f64::INFINITY;
            for _ in 0..5 {
                let t = std::time::Instant::now();
                for _ in 0..reps {
                    syrk_lower(
                        std::hint::black_box(&mut h),
                        std::hint::black_box(&sg),
                        &g,
                        NZ,
                    );
                }
                best = best.min(t.elapsed().as_secs_f64() / reps as f64);
            }
            let fma = (m * NZ * (NZ + 1) / 2) as f64;
            println!(
                "{m} rows: {:.3} us per stage, {:.2} G fused multiply-adds/s",
                best * 1e6,
                fma / best / 1e9
            );
        }
    }
}
