use super::super::kernels::{gemm_acc, gemm_nt_acc, gemv_acc};
use super::factor::cholesky;
use super::*;
use crate::ocp::NZ;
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
        assert_same_solve(round, (&ia, &a), (&ib, &b));
        plain.shift();
        prepared.shift();
    }
}

/// Two solves of one QP took the same iterations to the same point, bit for bit.
fn assert_same_solve(
    round: usize,
    (ia, a): (&QpInfo, &QpSolution),
    (ib, b): (&QpInfo, &QpSolution),
) {
    assert_eq!(ia.status, QpStatus::Solved, "round {round}");
    assert_eq!(ia.iterations, ib.iterations, "round {round}");
    for k in 0..a.du.len() {
        assert_eq!(a.du[k], b.du[k], "round {round}, du[{k}]");
        assert_eq!(a.dx[k], b.dx[k], "round {round}, dx[{k}]");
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
    // no row on violated at dw = 0, and no gaps, so that the warm start's primal point is
    // dw = 0: warm (the stall rule, which may give up a creeping warm start later, left out:
    // this checks the decision at the start alone)
    rq.settings.stall_iterations = 0;
    let mut held = far.clone();
    for d in held.gd.iter_mut().filter(|d| d.is_finite()) {
        *d = d.max(0.0);
    }
    held.c.iter_mut().for_each(|c| *c = Vx::zeros());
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

#[test]
fn center_row_puts_a_row_on_its_own_central_path() {
    let mut w = Work::new(2, 1);
    let rho = 1000.0;
    // violated, near active, and far inside, at barriers small and large against rho
    for d in [-0.3, -1e-3, 0.0, 1e-3, 0.5, 40.0] {
        for mu in [1e-6, 1.0, 100.0, 1e5] {
            w.center_row(0, d, rho, mu);
            let (s, l, sig, nu) = (w.g_s[0], w.g_l[0], w.g_sig[0], w.g_nu[0]);
            assert!(s > 0.0 && l > 0.0 && sig > 0.0 && nu > 0.0, "d {d} mu {mu}");
            let tol = 1e-9 * (1.0 + d.abs() + mu / rho);
            assert!((s - sig - d).abs() < tol, "d {d} mu {mu}: s {s} sig {sig}");
            assert!((l + nu - rho).abs() < 1e-9 * rho, "d {d} mu {mu}");
            assert!(
                (s * l - mu).abs() < 1e-8 * mu,
                "d {d} mu {mu}: s l {}",
                s * l
            );
            assert!(
                (sig * nu - mu).abs() < 1e-8 * mu,
                "d {d} mu {mu}: sig nu {}",
                sig * nu
            );
        }
    }
}

#[test]
fn the_cold_start_s_barrier_grows_with_rho_and_the_rows_violation() {
    let n = 12;
    let qp = random_constrained_qp(n, 3, 3, 5.0);
    let mut rq = RiccatiQp::new();
    let mean_row_mu = |rq: &RiccatiQp, qp: &OcpQp| {
        let w = rq.w.as_ref().unwrap();
        let on: Vec<usize> = (0..qp.gd.len()).filter(|&i| qp.gd[i].is_finite()).collect();
        on.iter().map(|&i| w.g_s[i] * w.g_l[i]).sum::<f64>() / on.len() as f64
    };
    rq.prepare(&qp);
    // the rows' largest violation at dw = 0, or twice the largest gap (not x0: `prepare`
    // comes before the measurement)
    let v = qp
        .gd
        .iter()
        .filter(|d| d.is_finite())
        .fold(0.0f64, |a, d| a.max(-d));
    let gap = qp.c.iter().map(|c| c.amax()).fold(0.0, f64::max);
    assert!(v >= 2.0, "{v}");
    let v = v.max(2.0 * gap);
    let mu = mean_row_mu(&rq, &qp);
    assert!(
        (mu - 0.1 * 5.0 * v).abs() < 1e-9 * mu,
        "{mu} vs {}",
        0.5 * v
    );
    let mut stiff = qp.clone();
    stiff.soft_l1 = 50.0;
    let mut rq2 = RiccatiQp::new();
    rq2.prepare(&stiff);
    assert!((mean_row_mu(&rq2, &stiff) - 10.0 * mu).abs() < 1e-9 * mu);
    // and it solves, to the same point as before
    let (mut a, mut b) = (QpSolution::new(n), QpSolution::new(n));
    let ia = rq.solve(&qp, &mut a);
    let mut plain = RiccatiQp::new();
    plain.settings.mu0_scale = 0.0;
    let ib = plain.solve(&qp, &mut b);
    assert_eq!((ia.status, ib.status), (QpStatus::Solved, QpStatus::Solved));
    for k in 0..n {
        assert!((a.du[k] - b.du[k]).amax() < 1e-4, "du[{k}]");
    }
}

/// The factorization as it was before the blocked kernels (full products `P A`, `A' M_A`,
/// `Z'Z` by [`gemm_nt_acc`], both triangles): the reference of
/// `factorization_matches_the_full_products_and_nalgebra`.
impl Work {
    fn factorize_reference(&mut self, qp: &OcpQp) -> bool {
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
        let mut h_eff = Vec::new();
        if rows {
            self.rows.barrier();
            for k in 0..n {
                let mut h = [[0.0; NZ]; NZ];
                self.stage_hessian(qp, k, &mut h);
                h_eff.push(h);
            }
            self.p[n] = self.terminal_hessian(qp);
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
            let h = if rows { &h_eff[k] } else { &qp.h[k].data.0 };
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
}

/// `random_qp` (or with rows) whose `A_k` have columns with a few nonzeros (as the model's load
/// position: `[I3; 0]`), so both paths of the factorization run.
fn qp_with_sparse_columns(n: usize, seed: u64, ng: usize) -> OcpQp {
    let mut qp = if ng > 0 {
        random_constrained_qp(n, seed, ng, 100.0)
    } else {
        random_qp(n, seed)
    };
    for (k, a) in qp.a.iter_mut().enumerate() {
        for j in [1, 6, 7, 13 + k % 5] {
            let keep = (j + k) % NX;
            for i in 0..NX {
                if i != j && i != keep {
                    a[(i, j)] = 0.0;
                }
            }
        }
    }
    qp
}

#[test]
fn factorization_matches_the_full_products_and_nalgebra() {
    use nalgebra::SMatrix;
    for (seed, ng) in [(3, 0), (8, 0), (5, 4)] {
        let n = 9;
        let qp = qp_with_sparse_columns(n, seed, ng);
        let mut w = Work::new(n, qp.ng);
        let st = RiccatiSettings::default();
        w.cold_start(&qp, &st, true);
        // bound multipliers off their unit start, so the barrier diagonals differ per stage
        for k in 0..n {
            for &j in &qp.u_bounded {
                w.ub.l_lo[k][j] = 0.1 + 0.3 * ((k + j) % 4) as f64;
            }
        }
        w.transpose_dynamics(&qp);
        assert!(w.sparse.iter().flatten().any(|c| c.sparse));
        assert!(w.sparse.iter().flatten().any(|c| !c.sparse));
        assert!(w.factorize(&qp));
        let (p, k, l) = (w.p.clone(), w.k.clone(), w.quu_l.clone());
        assert!(w.factorize_reference(&qp));
        // the same sums in the same order: the same bits
        for (s, (ps, ws)) in p.iter().zip(&w.p).enumerate() {
            for (x, y) in ps.iter().zip(ws.iter()) {
                assert_eq!(x.to_bits(), y.to_bits(), "P_{s} (seed {seed})");
            }
        }
        for s in 0..n {
            assert_eq!(k[s], w.k[s], "K_{s} (seed {seed})");
            assert_eq!(l[s], w.quu_l[s], "L_{s} (seed {seed})");
        }
        // and the Riccati recursion by nalgebra's dense products and Cholesky, on the stage
        // Hessians with each row's curvature `S g g'` added one by one, `S = b e/(b + e)` with
        // `b = l/s`, `e = nu/sig` from the slots (the cold start's)
        let (gs, gl, gsig, gnu) = (
            w.g_s.clone(),
            w.g_l.clone(),
            w.g_sig.clone(),
            w.g_nu.clone(),
        );
        let row_hessian = |k: usize, mut h: SMatrix<f64, NZ, NZ>, dim: usize| {
            for r in 0..qp.ng {
                let i = k * qp.ng + r;
                if qp.gd[i].is_finite() {
                    let (b, e) = (gl[i] / gs[i], gnu[i] / gsig[i]);
                    let g = qp.gc[i];
                    for c in 0..dim {
                        for r in 0..dim {
                            h[(r, c)] += b * e / (b + e) * g[r] * g[c];
                        }
                    }
                }
            }
            h
        };
        if qp.ng > 0 {
            let mut want = SMatrix::<f64, NZ, NZ>::zeros();
            want.fixed_view_mut::<NX, NX>(0, 0).copy_from(&qp.h_n);
            let want = row_hessian(n, want, NX)
                .fixed_view::<NX, NX>(0, 0)
                .into_owned();
            let scale = 1.0 + want.amax();
            assert!((w.terminal_hessian(&qp) - want).amax() < 1e-12 * scale);
        }
        for s in 0..n {
            let h = if qp.ng > 0 {
                let want = row_hessian(s, qp.h[s], NZ);
                let mut h = [[0.0; NZ]; NZ];
                w.stage_hessian(&qp, s, &mut h);
                let h = SMatrix::<f64, NZ, NZ>::from_data(nalgebra::ArrayStorage(h));
                assert!(
                    (h - want).amax() < 1e-12 * (1.0 + want.amax()),
                    "H_{s} with its rows (seed {seed})"
                );
                h
            } else {
                qp.h[s]
            };
            let mut ab = SMatrix::<f64, NX, NZ>::zeros();
            ab.fixed_columns_mut::<NX>(0).copy_from(&qp.a[s]);
            ab.fixed_columns_mut::<NU>(NX).copy_from(&qp.b[s]);
            let mut q = h + ab.transpose() * p[s + 1] * ab;
            for j in 0..NU {
                q[(NX + j, NX + j)] += w.sig_u[s][j];
            }
            let quu = q.fixed_view::<NU, NU>(NX, NX).into_owned();
            let qux = q.fixed_view::<NU, NX>(NX, 0).into_owned();
            let chol = quu.cholesky().expect("Q_uu is SPD");
            let k_ref = -chol.solve(&qux);
            let mut p_ref = q.fixed_view::<NX, NX>(0, 0) + qux.transpose() * k_ref;
            for i in 0..NX {
                p_ref[(i, i)] += w.sig_x[s][i];
            }
            let scale = 1.0 + p_ref.amax();
            assert!((p[s] - p_ref).amax() < 1e-11 * scale, "P_{s} (seed {seed})");
            assert!(
                (k[s] - k_ref).amax() < 1e-11 * (1.0 + k_ref.amax()),
                "K_{s}"
            );
            assert!((l[s] * l[s].transpose() - quu).amax() < 1e-11 * (1.0 + quu.amax()));
        }
    }
}

/// Times the factorization against the reference on the default world's QP after 20 steps
/// (alternating, median of 15 rounds of 200): `cargo test --release --lib factorization_time
/// -- --ignored --nocapture`.
#[test]
#[ignore]
fn factorization_time() {
    let w = crate::world::World::default_world();
    let mut mpc = crate::solver::Mpc::of_world(&w);
    let x0 = w.spec.initial.state();
    for s in 0..20 {
        let _ = mpc.step(s as f64 * w.spec.mpc.dt, &x0);
    }
    let qp = mpc.last_qp().clone();
    let mut work = Work::new(qp.horizon, qp.ng);
    work.cold_start(&qp, &RiccatiSettings::default(), true);
    work.transpose_dynamics(&qp);
    let (mut new, mut old) = (Vec::new(), Vec::new());
    for _ in 0..15 {
        let t = std::time::Instant::now();
        for _ in 0..200 {
            assert!(work.factorize(std::hint::black_box(&qp)));
        }
        new.push(t.elapsed().as_secs_f64() / 200.0 * 1e3);
        let t = std::time::Instant::now();
        for _ in 0..200 {
            assert!(work.factorize_reference(std::hint::black_box(&qp)));
        }
        old.push(t.elapsed().as_secs_f64() / 200.0 * 1e3);
    }
    new.sort_by(f64::total_cmp);
    old.sort_by(f64::total_cmp);
    let sparse = work.sparse.iter().flatten().filter(|c| c.sparse).count();
    println!(
        "factorize, N = {}: {:.4} ms (reference {:.4} ms, ratio {:.3}); sparse columns of A: {sparse} of {}",
        qp.horizon,
        new[7],
        old[7],
        new[7] / old[7],
        qp.horizon * NX
    );
}

/// Times the passes of one interior-point iteration on a constrained QP of two-tunnels (about
/// 1,100 rows on): `cargo test --release --lib row_passes_time -- --ignored --nocapture`.
/// Asserts only that the factorizations succeed.
#[test]
#[ignore]
fn row_passes_time() {
    let wf = std::env::var("QP_TIME_WORLD").unwrap_or("worlds/two-tunnels.toml".into());
    let text = std::fs::read_to_string(&wf).expect("run from the crate");
    let mut w = crate::world::World::from_str(&text, "two-tunnels.toml").expect("a world");
    w.spec.mpc.obstacle_method = crate::world::ObstacleMethod::Constraints;
    let mut mpc = crate::solver::Mpc::of_world(&w);
    let mut x = w.spec.initial.state();
    let steps: usize = std::env::var("QP_TIME_STEPS").map_or(10, |s| s.parse().unwrap());
    for s in 0..steps {
        let u = mpc.step(s as f64 * w.spec.mpc.dt, &x).0;
        x = crate::model::rk4(&w.params(), &x, &u, w.spec.mpc.dt).expect("a state");
    }
    let qp = mpc.last_qp().clone();
    // the same QP with every row off: what the rows cost is the difference
    let mut bare = qp.clone();
    bare.gd.iter_mut().for_each(|d| *d = f64::INFINITY);
    for qp in [&qp, &bare] {
        time_passes(qp);
    }
}

fn time_passes(qp: &OcpQp) {
    let qp = qp.clone();
    let mut work = Work::new(qp.horizon, qp.ng);
    work.cold_start(&qp, &RiccatiSettings::default(), true);
    work.transpose_dynamics(&qp);
    let _ = work.residuals(&qp);
    let time = |f: &mut dyn FnMut()| {
        let mut v: Vec<f64> = (0..15)
            .map(|_| {
                let t = std::time::Instant::now();
                for _ in 0..100 {
                    f();
                }
                t.elapsed().as_secs_f64() / 100.0 * 1e3
            })
            .collect();
        // the fastest round: the least disturbed by the machine's other work
        v.sort_by(f64::total_cmp);
        v[0]
    };
    let qpr = &qp;
    let w = &mut work;
    let fac = time(&mut || assert!(w.factorize(std::hint::black_box(qpr))));
    let mut h = [[0.0; NZ]; NZ];
    let cur = time(&mut || {
        for k in 0..qpr.horizon {
            w.stage_hessian(std::hint::black_box(qpr), k, &mut h);
        }
    });
    let newton = time(&mut || w.newton(std::hint::black_box(qpr), 0.1, true));
    let res = time(&mut || {
        let _ = w.residuals(std::hint::black_box(qpr));
    });
    let steps = time(&mut || {
        let _ = w.step_lengths(std::hint::black_box(qpr));
    });
    println!(
        "{} rows on: factorize {fac:.4} ms (curvature {cur:.4}), newton {newton:.4}, residuals {res:.4}, step lengths {steps:.4}",
        w.rows.len()
    );
}

/// The cold restart after a warm start given up begins at the gap-free point: the primal of
/// `warm_primal`, each row centred at its distance there with the barrier of the largest
/// violation there (not of the shooting gaps, which that point has closed), and it solves to
/// the point a cold start from `dw = 0` reaches.
#[test]
fn the_cold_restart_starts_at_the_gap_free_point_with_the_barrier_of_its_rows() {
    let n = 10;
    let mut qp = random_constrained_qp(n, 4, 3, 100.0);
    // a gap of 0.5 at the last stage (the route's pull): from dw = 0 it would set the barrier
    qp.c[n - 1][2] += 0.5;
    let st = RiccatiSettings::default();
    let mut w = Work::new(n, qp.ng);
    w.warm_primal(&qp);
    let (dx, d0) = (w.dx.clone(), w.g_d0.clone());
    w.cold_restart(&qp, &st);
    assert_eq!(w.dx, dx);
    assert!(w.du.iter().all(|u| *u == Vu::zeros()));
    let on: Vec<usize> = (0..qp.gd.len()).filter(|&i| qp.gd[i].is_finite()).collect();
    let v = on.iter().fold(0.0f64, |a, &i| a.max(-d0[i]));
    let v = v.max(st.mu0_gap * qp.x0.amax()).max(st.mu0_violation);
    let mu0 = st.mu0_scale * qp.soft_l1 * v * st.restart_mu0_factor;
    // not the barrier of dw = 0, its rows' violation there and the gap
    let gap = qp.c.iter().map(|c| c.amax()).fold(qp.x0.amax(), f64::max);
    let v_zero = on.iter().fold(0.0f64, |a, &i| a.max(-qp.gd[i]));
    let v_zero = v_zero.max(st.mu0_gap * gap).max(st.mu0_violation);
    assert!(
        (v - v_zero).abs() > 1e-3 * v_zero,
        "{v} vs {v_zero} at dw = 0"
    );
    let mut slots = w.rows.slot.iter();
    for &i in &on {
        // s - sig is the row's distance at the gap-free point, each product the barrier
        assert!((w.g_s[i] - w.g_sig[i] - d0[i]).abs() < 1e-9 * (1.0 + d0[i].abs()));
        assert!((w.g_s[i] * w.g_l[i] - mu0).abs() < 1e-8 * mu0);
        assert!((w.g_sig[i] * w.g_nu[i] - mu0).abs() < 1e-8 * mu0);
        assert_eq!(slots.next(), Some(&i), "gathered");
    }
    // and the solve from there reaches the point a cold start from dw = 0 reaches
    w.transpose_dynamics(&qp);
    let out = w.iterate(&qp, &st, false);
    assert_eq!(out.status, QpStatus::Solved);
    w.scatter_rows();
    let mut sol = QpSolution::new(n);
    w.export(&qp, &mut sol);
    let mut cold = RiccatiQp::new();
    let mut want = QpSolution::new(n);
    assert_eq!(cold.solve(&qp, &mut want).status, QpStatus::Solved);
    for k in 0..n {
        assert!((sol.du[k] - want.du[k]).amax() < 1e-3, "du[{k}]");
    }
}

#[test]
fn the_warm_start_closes_the_shooting_gaps_and_measures_the_rows_there() {
    let n = 10;
    let mut qp = random_constrained_qp(n, 4, 3, 100.0);
    let mut rq = RiccatiQp::new();
    let mut sol = QpSolution::new(n);
    assert_eq!(rq.solve(&qp, &mut sol).status, QpStatus::Solved);
    // a gap at the last stage, as the route's pull of the plan's new last node makes: the
    // last node moves by it, the others not
    let w = rq.w.as_mut().unwrap();
    w.warm_primal(&qp);
    let before = w.dx.clone();
    qp.c[n - 1][2] += 0.2;
    w.warm_primal(&qp);
    for k in 0..n {
        assert_eq!(w.dx[k], before[k]);
    }
    let moved = w.dx[n] - before[n];
    assert!((moved - Vx::from_fn(|i, _| if i == 2 { 0.2 } else { 0.0 })).amax() < 1e-12);
    assert_eq!(w.dx[0], Vx::zeros());
    for k in 0..n {
        assert_eq!(w.du[k], Vu::zeros());
        let gap = w.dx[k + 1] - qp.a[k] * w.dx[k] - qp.b[k] * w.du[k] - qp.c[k];
        assert!(gap.amax() < 1e-12, "stage {k}: {gap}");
    }
    for k in 0..=n {
        let mut z = SVector::<f64, NZ>::zeros();
        z.fixed_rows_mut::<NX>(0).copy_from(&w.dx[k]);
        for r in 0..qp.ng {
            let i = k * qp.ng + r;
            if qp.gd[i].is_finite() {
                assert!((w.g_d0[i] - (qp.gd[i] - qp.gc[i].dot(&z))).abs() < 1e-12);
            } else {
                assert!(w.g_d0[i].is_infinite());
            }
        }
    }
    // and the solve from there reaches the same point as a cold one
    let info = rq.solve(&qp, &mut sol);
    assert_eq!(info.status, QpStatus::Solved);
    let mut cold = RiccatiQp::new();
    let mut want = QpSolution::new(n);
    assert_eq!(cold.solve(&qp, &mut want).status, QpStatus::Solved);
    for k in 0..n {
        assert!((sol.du[k] - want.du[k]).amax() < 1e-5, "du[{k}]");
    }
}

/// A row far from active (its curvature `S |g|^2` below 1e-6 of its stage Hessian's largest
/// diagonal entry) is left out of the Newton matrix, the others are in it exactly: the stage
/// Hessians against sums of `S g g'` over the rows, and the full sum within the floor.
#[test]
fn rows_far_from_active_leave_the_curvature_and_the_others_stay_exact() {
    let n = 9;
    let qp = qp_with_sparse_columns(n, 5, 4);
    let mut w = Work::new(n, qp.ng);
    w.cold_start(&qp, &RiccatiSettings::default(), true);
    // every other row far from active: a long slack and a tiny multiplier, S about 1e-9
    for c in (0..w.rows.len()).step_by(2) {
        w.rows.s[c] = 1e3;
        w.rows.l[c] = 1e-6;
    }
    w.rows.barrier();
    let mut left_out = 0;
    for k in 0..n {
        let scale = (0..NZ).map(|i| qp.h[k][(i, i)]).fold(1.0, f64::max);
        let (mut kept, mut all) = (qp.h[k], qp.h[k]);
        for c in w.rows.of_node(k) {
            let (b, e) = (w.rows.l[c] / w.rows.s[c], w.rows.nu[c] / w.rows.sig[c]);
            let s = b * e / (b + e);
            let g = nalgebra::SVector::<f64, NZ>::from_column_slice(&w.rows.gc[c][..NZ]);
            let sgg = s * g * g.transpose();
            all += sgg;
            if s * g.norm_squared() > 1e-6 * scale {
                kept += sgg;
            } else {
                left_out += 1;
            }
        }
        let mut h = [[0.0; NZ]; NZ];
        w.stage_hessian(&qp, k, &mut h);
        let h = nalgebra::SMatrix::<f64, NZ, NZ>::from_data(nalgebra::ArrayStorage(h));
        let tol = 1e-12 * (1.0 + kept.amax());
        assert!((h - kept).amax() < tol, "stage {k}");
        let rows = w.rows.of_node(k).len() as f64;
        assert!((h - all).amax() <= rows * 1e-6 * scale + tol, "stage {k}");
    }
    assert!(left_out > 0, "some rows far from active");
}

#[test]
fn the_full_step_is_taken_where_the_boundary_lies_just_beyond_it() {
    use super::step_taken;
    // near the solution (mu 1e-6) a boundary 1e-4 beyond the full step: the full step
    assert_eq!(step_taken((1.0001, 1.0001), false, 0.995, 1e-6), (1.0, 1.0));
    // far from it (mu 0.1): 0.995 of the longest step
    let (a, ad) = step_taken((1.0001, 1.0001), false, 0.995, 0.1);
    assert!((a - 0.995 * 1.0001).abs() < 1e-15 && a == ad);
    // a boundary before the full step: tau of it, tau = 1 - mu
    let (a, _) = step_taken((0.5, 0.5), false, 0.995, 1e-3);
    assert!((a - 0.999 * 0.5).abs() < 1e-15);
    // split steps with a short dual one: 0.995 of each, capped at 1, never past it
    assert_eq!(
        step_taken((3.0, 0.5), true, 0.995, 1e-6),
        (0.995, 0.995 * 0.5)
    );
    // both long: as without the split
    assert_eq!(step_taken((3.0, 1.2), true, 0.995, 1e-6), (1.0, 1.0));
}

#[test]
fn raising_the_bounds_barrier_puts_every_pair_at_or_above_it_and_leaves_larger_multipliers() {
    let n = 15;
    let qp = random_qp(n, 11);
    let mut rq = RiccatiQp::new();
    let mut a = QpSolution::new(n);
    assert_eq!(rq.solve(&qp, &mut a).status, QpStatus::Solved);
    let w = rq.w.as_mut().unwrap();
    let before = (w.ub.l_lo.clone(), w.xb.l_hi.clone());
    // the median of the input bounds' products: some above it, some below
    let mut products: Vec<f64> = (0..n)
        .flat_map(|k| [0, 4].map(|j| w.ub.s_lo[k][j] * w.ub.l_lo[k][j]))
        .collect();
    products.sort_by(f64::total_cmp);
    let pair = products[products.len() / 2];
    w.raise_bound_multipliers(&qp, pair);
    let (mut raised, mut kept) = (0, 0);
    for k in 0..n {
        for j in [0, 4] {
            let (s, l, l0) = (w.ub.s_lo[k][j], w.ub.l_lo[k][j], before.0[k][j]);
            assert!(s * l >= pair * (1.0 - 1e-12), "u[{k}][{j}]: {s} * {l}");
            assert_eq!(l, l0.max(pair / s));
            if l0 >= pair / s {
                kept += 1
            } else {
                raised += 1
            }
            assert!(w.ub.s_hi[k][j] * w.ub.l_hi[k][j] >= pair * (1.0 - 1e-12));
        }
    }
    for k in 1..=n {
        let (s, l, l0) = (w.xb.s_hi[k][18], w.xb.l_hi[k][18], before.1[k][18]);
        assert_eq!(l, l0.max(pair / s), "x[{k}]");
        assert!(w.xb.s_lo[k][18] * w.xb.l_lo[k][18] >= pair * (1.0 - 1e-12));
    }
    // the solution has active bounds (kept) and inactive ones (raised)
    assert!(raised > 0 && kept > 0, "{raised} raised, {kept} kept");
}

#[test]
fn reserve_allocates_ahead_and_changes_no_solution() {
    let n = 15;
    let qp = random_qp(n, 5);
    let mut reserved = RiccatiQp::new();
    assert!(reserved.w.is_none());
    reserved.reserve(&qp);
    let w = reserved.w.as_ref().expect("allocated by reserve");
    assert_eq!((w.n, w.ng), (n, qp.ng));
    let (mut a, mut b) = (QpSolution::new(n), QpSolution::new(n));
    let ia = reserved.solve(&qp, &mut a);
    let ib = RiccatiQp::new().solve(&qp, &mut b);
    assert_eq!((ia.status, ia.iterations), (ib.status, ib.iterations));
    for k in 0..n {
        assert_eq!(a.du[k], b.du[k], "du[{k}]");
    }
}

#[test]
fn a_qp_whose_rows_are_all_off_is_solved_as_one_without_rows() {
    let n = 12;
    let qp = random_qp(n, 7);
    let mut laid_out = qp.clone();
    laid_out.ng = 3;
    laid_out.gc = vec![SVector::zeros(); 3 * (n + 1)];
    laid_out.gd = vec![f64::INFINITY; 3 * (n + 1)];
    laid_out.soft_l1 = 1e3;
    let (mut plain, mut rows) = (RiccatiQp::new(), RiccatiQp::new());
    let (mut a, mut b) = (QpSolution::new(n), QpSolution::new(n));
    // a cold start, then warm starts after shifts with a measurement that jumped (the jump
    // rule's barrier) and one that did not
    for (round, jump) in [0.0, 0.05, 0.0].into_iter().enumerate() {
        let (mut p, mut r) = (qp.clone(), laid_out.clone());
        p.x0 += SVector::repeat(jump);
        r.x0 += SVector::repeat(jump);
        let ia = plain.solve(&p, &mut a);
        let ib = rows.solve(&r, &mut b);
        assert_same_solve(round, (&ia, &a), (&ib, &b));
        plain.shift();
        rows.shift();
    }
}

/// The warm start keeps the multiplier of a row that was on and that the new linearization
/// violates (its slack at `warm_violated_slack`, its l1 slack covering the rest, no primal
/// residual), raises a floored inactive row's multiplier to `warm_row_mu / s`, and the solve
/// from there reaches the cold start's solution.
#[test]
fn the_warm_start_keeps_a_violated_row_s_multiplier_and_raises_a_floored_one() {
    let n = 10;
    let qp = random_constrained_qp(n, 5, 3, 100.0);
    let mut rq = RiccatiQp::new();
    let mut sol = QpSolution::new(n);
    assert_eq!(rq.solve(&qp, &mut sol).status, QpStatus::Solved);
    let st = rq.settings.clone();
    let w = rq.w.as_mut().unwrap();
    w.warm_primal(&qp);
    let on: Vec<usize> = (0..qp.gd.len()).filter(|&i| qp.gd[i].is_finite()).collect();
    // the most active row on whose l1 slack is not (the largest multiplier below rho / 2)
    // and the least active row (the smallest)
    let by_l = |a: &&usize, b: &&usize| w.g_l[**a].total_cmp(&w.g_l[**b]);
    let active = *on
        .iter()
        .filter(|&&i| w.g_l[i] < 50.0)
        .max_by(by_l)
        .unwrap();
    let idle = *on.iter().min_by(by_l).unwrap();
    let l_active = w.g_l[active];
    assert!(
        l_active > 1e-2 && l_active < 50.0,
        "an active row: l = {l_active}"
    );
    assert!(w.g_l[idle] < 1e-2, "an inactive row: l = {}", w.g_l[idle]);
    // the new linearization: the active row violated by 3 mm at the warm primal, the idle one
    // held by half the slack floor
    let mut moved = qp.clone();
    moved.gd[active] -= w.g_d0[active] + w.g_sig[active] + 3e-3;
    moved.gd[idle] -= w.g_d0[idle] - 0.5 * st.warm_floor;
    w.warm_primal(&moved);
    let d = w.g_d0[active];
    assert!((d + w.g_sig[active] + 3e-3).abs() < 1e-12);
    w.warm_start(&moved, &st);
    assert_eq!(w.g_l[active], l_active);
    assert_eq!(w.g_nu[active], 100.0 - l_active);
    assert_eq!(w.g_s[active], st.warm_violated_slack);
    assert!((w.g_s[active] - w.g_sig[active] - d).abs() < 1e-15);
    assert_eq!(w.g_s[idle], st.warm_floor);
    assert!((w.g_l[idle] - st.warm_row_mu / st.warm_floor).abs() < 1e-12);
    assert!((w.g_l[idle] + w.g_nu[idle] - 100.0).abs() < 1e-12);
    // the solve from there and a cold one meet (to tight tolerances: the QP has rows whose l1
    // slack is on, and at the defaults the two lie 1e-4 apart)
    let tight = |rq: &mut RiccatiQp| {
        rq.settings.tol_comp = 1e-10;
        rq.settings.tol_stat = 1e-8;
    };
    tight(&mut rq);
    let info = rq.solve(&moved, &mut sol);
    assert_eq!(info.status, QpStatus::Solved);
    assert!(info.warm_started && !info.cold_restart, "{info:?}");
    let mut cold = RiccatiQp::new();
    tight(&mut cold);
    let mut want = QpSolution::new(n);
    assert_eq!(cold.solve(&moved, &mut want).status, QpStatus::Solved);
    for k in 0..n {
        assert!(
            (sol.du[k] - want.du[k]).amax() < 1e-6,
            "du[{k}]: {} vs {}",
            sol.du[k],
            want.du[k]
        );
    }
}
