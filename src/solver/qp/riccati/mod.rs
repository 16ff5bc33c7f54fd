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

mod factor;
#[macro_use]
mod rows;
mod settings;
mod step;
#[cfg(test)]
mod tests;
mod workspace;

pub use settings::RiccatiSettings;

use super::{OcpQp, QpInfo, QpSolution, QpSolver, QpStatus};
use crate::model::{NU, NX};
use nalgebra::{SMatrix, SVector};
use step::Outcome;
use workspace::Work;

type Mx = SMatrix<f64, NX, NX>;
type Vx = SVector<f64, NX>;
type Vu = SVector<f64, NU>;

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

impl RiccatiQp {
    /// A backend with default settings.
    pub fn new() -> Self {
        Self {
            settings: RiccatiSettings::default(),
            w: None,
        }
    }

    /// A workspace for `qp`'s horizon and rows, unless the one kept fits.
    fn allocate(&mut self, qp: &OcpQp) {
        if self
            .w
            .as_ref()
            .is_none_or(|w| w.n != qp.horizon || w.ng != qp.ng)
        {
            self.w = Some(Work::new(qp.horizon, qp.ng));
        }
    }

    /// The workspace for `qp`'s horizon, at the starting point (warm or cold), with the
    /// transposes of [`Work::transpose_dynamics`].
    fn start(&mut self, qp: &OcpQp) -> &mut Work {
        self.allocate(qp);
        let st = &self.settings;
        let w = self.w.as_mut().expect("allocated above");
        w.started_warm = st.warm_start && w.warm;
        // rows that switched on far violated (or a plan that jumped), measured against the
        // slack kept from the last solution: the warm start would creep at step lengths near 0
        // (60 iterations on paper-fig2's steps 1-2) where a cold start takes 16-20
        if w.started_warm {
            w.warm_primal(qp);
            if w.far_violated_rows(st.cold_violation) > 0 {
                w.started_warm = false;
            }
        }
        if w.started_warm {
            w.warm_start(qp, st);
        }
        if !w.started_warm {
            w.cold_start(qp, st, false);
        }
        w.transpose_dynamics(qp);
        w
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

    fn reserve(&mut self, qp: &OcpQp) {
        self.allocate(qp);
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
        // a measurement far from the plan (the transient from a hover guess): the bounds'
        // barrier from its jump, as far from the boundaries as the step must travel (the
        // preparation's factorization, made before the measurement, is then redone)
        let jump = qp.x0.amax();
        let prepared = if warm_started && !w.has_rows() && jump > st.warm_jump {
            w.raise_bound_multipliers(qp, st.warm_jump_mu * jump);
            false
        } else {
            prepared
        };
        let mut out = w.iterate(qp, &st, prepared);
        let mut cold_restart = false;
        if !out.status.is_usable() && warm_started {
            // a warm start can sit in a bad corner (a row switched on far from its old value):
            // the same QP once more from a cold start
            if st.restart_gap_free {
                w.cold_restart(qp, &st);
            } else {
                w.cold_start(qp, &st, true);
            }
            w.started_warm = false;
            cold_restart = true;
            let iterations = out.iterations;
            out = w.iterate(qp, &st, false);
            out.iterations += iterations;
        }
        w.scatter_rows();
        w.export(qp, sol);
        for (on, d) in w.g_was_on.iter_mut().zip(&qp.gd) {
            *on = d.is_finite();
        }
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

/// The primal and dual step lengths, or their minimum for both unless `split`.
fn step_pair((ap, ad): (f64, f64), split: bool) -> (f64, f64) {
    if split {
        (ap, ad)
    } else {
        (ap.min(ad), ap.min(ad))
    }
}

/// The steps taken from the longest ones `(ap, ad)` that keep every slack and multiplier
/// positive (not capped at 1): `min(1, tau a)` with `tau = max(step_fraction, 1 - mu)`
/// (Ipopt's rule, which tends to 1 near the solution: the full step where the boundary lies
/// just beyond it). With split steps only where both reach the full step, otherwise
/// `step_fraction` of each: a full primal step with a short dual one can undo the
/// stationarity it gains.
fn step_taken((ap, ad): (f64, f64), split: bool, step_fraction: f64, mu: f64) -> (f64, f64) {
    if !split || (ap >= 1.0 && ad >= 1.0) {
        let tau = step_fraction.max(1.0 - mu);
        ((tau * ap).min(1.0), (tau * ad).min(1.0))
    } else {
        (step_fraction * ap.min(1.0), step_fraction * ad.min(1.0))
    }
}

impl Work {
    /// The interior-point iterations from the current iterate; `prepared`: its first
    /// factorization is already done.
    pub(super) fn iterate(&mut self, qp: &OcpQp, st: &RiccatiSettings, prepared: bool) -> Outcome {
        let w = self;
        let gscale = 1.0 + qp.g.iter().map(|g| g.amax()).fold(qp.g_n.amax(), f64::max);
        let mut out = Outcome {
            status: QpStatus::MaxIterations,
            iterations: 0,
            stationarity: f64::NAN,
            equality: f64::NAN,
            mu: f64::NAN,
        };
        // both only where rows are on: the QPs without them (or with all of theirs off) keep
        // their iterates and take one step length
        let stall = if w.started_warm && w.has_rows() {
            st.stall_iterations
        } else {
            0
        };
        let split = st.split_steps && w.has_rows();
        let mut short = 0;
        let mut merit0 = f64::NAN;
        // the best merit so far and the iteration that reached it
        let (mut best_merit, mut best_it) = (f64::INFINITY, 0u32);
        for it in 0..=st.max_iter {
            let (rs, re, mu) = w.residuals(qp);
            (out.stationarity, out.equality, out.mu) = (rs, re, mu);
            // a warm start whose residuals and mu have not halved in a few iterations will not
            // converge soon: a cold start gets there sooner
            let merit = (rs / gscale).max(re).max(mu);
            if it == 0 {
                merit0 = merit;
            } else if stall > 0
                && it == st.probe_iterations
                && !(merit <= st.probe_decrease * merit0)
            {
                break;
            }
            // and one that has stopped making progress (a cycle near the solution)
            if it == 0 || merit < st.probe_decrease * best_merit {
                (best_merit, best_it) = (merit, it);
            } else if stall > 0
                && st.progress_iterations > 0
                && it - best_it >= st.progress_iterations
            {
                break;
            }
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
            let (ap, ad) = step_pair(w.step_lengths(qp), split);
            let mu_aff = w.mu_after(qp, ap.min(1.0), ad.min(1.0));
            let sigma = if mu > 0.0 {
                (mu_aff / mu).powi(3).min(1.0)
            } else {
                0.0
            };
            // corrector (uses the predictor's ds, dl stored in the boxes)
            w.newton(qp, sigma * mu, true);
            let (ap, ad) = step_pair(w.step_lengths(qp), split);
            let (a, ad) = step_taken((ap, ad), split, st.step_fraction, mu);
            w.take_step(qp, a, ad);
            short = if a < st.stall_step { short + 1 } else { 0 };
            if stall > 0 && short >= stall {
                // the warm start creeps: a cold start gets there sooner
                break;
            }
        }
        out
    }
}
