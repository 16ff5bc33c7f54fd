//! The optimal control problem (paper eqs. 7-20) in multiple-shooting form.
//!
//! ```text
//! min  sum_{k<N} 1/2 |h_k(x_k, u_k)|^2 + 1/2 |h_N(x_N)|^2
//! s.t. x_0 = x_hat,  x_{k+1} = F(x_k, u_k)  (RK4, eq. 9),
//!      L_min <= L_k <= L_max (k = 1..N),  u_lo <= u_k <= u_hi (optional)
//! ```
//! with the nonlinear least-squares residuals (so that Gauss-Newton applies)
//! `h_k = [sqrt(Q1) ([x_k; u_k] - [x_des; u_des]); sqrt(Q2) Lambda(x_k, t_k)]` (eqs. 12, 15) and
//! `h_N = sqrt(W_N) (x_N - x_des)`. `Lambda` is the potential of [`potential`] at the cable points.
//! `t_k = t + k dt` lets moving plates move along the horizon. The bound on `L_0` is dropped:
//! `x_0` is fixed to the measurement.

pub mod collision;
pub mod potential;
pub mod robust;
pub mod route;

use crate::model::{Input, NU, NX, Params, Real, State, idx};
use crate::world::World;
pub use collision::Collision;
use nalgebra::{SMatrix, SVector};
pub use potential::Potential;
pub use route::Route;

/// Stage variable size `[x; u]`.
pub const NZ: usize = NX + NU;
/// Variables the potential depends on: `x_L` (3), `p` (3), `L`.
const POT_VARS: [usize; 7] = [0, 1, 2, 3, 4, 5, idx::L];

/// The OCP data.
#[derive(Clone, Debug)]
pub struct Ocp {
    /// Planner's model parameters.
    pub params: Params,
    /// Number of shooting intervals `N`.
    pub horizon: usize,
    /// Shooting interval (s).
    pub dt: f64,
    /// Desired state.
    pub x_des: State,
    /// Reference input.
    pub u_des: Input,
    /// `diag(Q1)` on `[x; u]`.
    pub stage_weights: [f64; NZ],
    /// `diag(W_N)`.
    pub terminal_weights: [f64; NX],
    /// `Q2 = obstacle_weight * I`.
    pub obstacle_weight: f64,
    /// The potential field.
    pub potential: Potential,
    /// `[L_min, L_max]`.
    pub length_bounds: [f64; 2],
    /// Input lower bounds (`-inf` where unbounded).
    pub input_lo: Input,
    /// Input upper bounds (`+inf` where unbounded).
    pub input_hi: Input,
    /// Constraints on the true shapes and the optional tilt and rate rows (soft, l1).
    pub collision: Option<Collision>,
    /// Their l1 penalty per unit of violation.
    pub constraint_penalty: f64,
    /// The route through the free space that the constrained planner starts from.
    pub route: Option<Route>,
    /// What the route's planning found (`None` where it did not run: no plates, or the
    /// paper's method).
    pub route_report: Option<route::RouteReport>,
    /// Whether the cost tracks the route (`mpc.reference = "route"` and a route exists)
    /// rather than `x_des` at every node.
    pub tracks_route: bool,
    /// How far the route's clock is behind the flight's (s): it waits while the vehicle is
    /// held back ([`Self::pace`]).
    pub route_lag: f64,
    /// Robust margins (`mpc.robust`): the fixed ancillary feedback and the force bound.
    pub robust: Option<robust::Robust>,
}

/// Lag of the load behind the route's pose at which the route's clock starts to wait (m).
const PACE_SLACK_M: f64 = 0.15;
/// Lag at which the clock stops (m).
const PACE_STOP_M: f64 = 0.45;

impl Ocp {
    /// The OCP of a world.
    pub fn from_world(w: &World) -> Self {
        let m = &w.spec.mpc;
        let (input_lo, input_hi) = m.bounds.arrays();
        let (route, route_report) = if m.obstacle_method.constraints() {
            Route::plan_with_report(w)
        } else {
            (None, None)
        };
        // no way through the plates: a safe hover at the start instead of flying into them
        let hold = route_report.as_ref().is_some_and(|r| !r.found);
        Ocp {
            params: w.params(),
            horizon: m.horizon,
            dt: m.dt,
            x_des: if hold {
                let s = &w.spec.initial;
                crate::model::hanging_state(s.load_position, s.cable_length)
            } else {
                w.spec.goal.state()
            },
            u_des: w.u_des(),
            stage_weights: std::array::from_fn(|i| m.stage_weights[i]),
            terminal_weights: std::array::from_fn(|i| m.terminal_weights[i]),
            // "constraints" plans on the true shapes alone: no potential in the cost
            obstacle_weight: if m.obstacle_method.potential() {
                m.obstacle_weight
            } else {
                0.0
            },
            potential: Potential {
                plates: w.plates.clone(),
                alpha: m.alpha,
                beta: m.beta,
                gamma: m.gamma,
                cable_points: m.cable_points,
            },
            length_bounds: [w.spec.cable.length_min, w.spec.cable.length_max],
            input_lo,
            input_hi,
            collision: Collision::from_world(w),
            constraint_penalty: m.constraint_penalty,
            tracks_route: route.is_some()
                && m.resolved_reference() == crate::world::Reference::Route,
            route,
            route_report,
            route_lag: 0.0,
            robust: robust::Robust::from_world(w),
        }
    }

    /// The state the cost tracks at time `t`: `x_des`, or on a tracked route the route's
    /// vertical, level pose and its velocities at the route's clock `t - route_lag`
    /// ([`Route::state_at`]); past the route's end, `x_des` (the goal).
    pub fn reference(&self, t: f64) -> State {
        match &self.route {
            Some(r) if self.tracks_route && t - self.route_lag < r.duration => {
                // the route's pose and velocities; the cable's direction and the tilt of the
                // rest target, which the disturbance estimate moves to its equilibrium
                let mut x = r.state_at(t - self.route_lag);
                x[idx::P..idx::P + 3].copy_from_slice(&self.x_des[idx::P..idx::P + 3]);
                x[idx::PHI..idx::PHI + 2].copy_from_slice(&self.x_des[idx::PHI..idx::PHI + 2]);
                x
            }
            _ => self.x_des,
        }
    }

    /// Advances the route's clock after the control step at `t` from the measured state: it
    /// runs with the flight's while the load is less than `PACE_SLACK_M` behind the route's
    /// pose (in progress along the route), slows linearly beyond, and stops at
    /// `PACE_STOP_M`, so that the reference waits for a vehicle held back (by a push, a wind,
    /// the rows) instead of pulling it across a corner. A vehicle ahead takes back lost time.
    pub fn pace(&mut self, t: f64, x_hat: &State) {
        let Some(r) = self.route.as_ref().filter(|_| self.tracks_route) else {
            return;
        };
        let behind = r.arc_at(t - self.route_lag) - r.progress(&[x_hat[0], x_hat[1], x_hat[2]]);
        let wait = ((behind - PACE_SLACK_M) / (PACE_STOP_M - PACE_SLACK_M)).clamp(-1.0, 1.0);
        self.route_lag = (self.route_lag + wait * self.dt).max(0.0);
    }

    /// General rows per node of the QP (0 without constraints).
    pub fn rows_per_node(&self) -> usize {
        self.collision.as_ref().map_or(0, Collision::rows_per_node)
    }

    /// Size of the stage residual `h_k`.
    pub fn stage_residual_len(&self) -> usize {
        NZ + self.potential.cable_points
    }

    /// The stage residual `h_k(x, u)` at time `t` into `out` (length [`Self::stage_residual_len`]).
    pub fn stage_residual<T: Real>(&self, t: f64, x: &State<T>, u: &Input<T>, out: &mut [T]) {
        let x_ref = self.reference(t);
        for i in 0..NX {
            out[i] = (x[i] - x_ref[i]) * self.stage_weights[i].sqrt();
        }
        for j in 0..NU {
            out[NX + j] = (u[j] - self.u_des[j]) * self.stage_weights[NX + j].sqrt();
        }
        let (x_l, p) = ([x[0], x[1], x[2]], [x[3], x[4], x[5]]);
        let sw = self.obstacle_weight.sqrt();
        for i in 0..self.potential.cable_points {
            let q = self.potential.cable_point(&x_l, &p, x[idx::L], i);
            out[NZ + i] = self.potential.field(t, &q) * sw;
        }
    }

    /// Stage cost `1/2 |h_k|^2`.
    pub fn stage_cost(&self, t: f64, x: &State, u: &Input) -> f64 {
        let x_ref = self.reference(t);
        let track: f64 = (0..NX)
            .map(|i| self.stage_weights[i] * (x[i] - x_ref[i]).powi(2))
            .chain((0..NU).map(|j| self.stage_weights[NX + j] * (u[j] - self.u_des[j]).powi(2)))
            .sum();
        let (x_l, p) = ([x[0], x[1], x[2]], [x[3], x[4], x[5]]);
        let obs: f64 = (0..self.potential.cable_points)
            .map(|i| {
                self.potential
                    .field(t, &self.potential.cable_point(&x_l, &p, x[idx::L], i))
                    .powi(2)
            })
            .sum();
        0.5 * track + 0.5 * self.obstacle_weight * obs
    }

    /// Terminal cost `1/2 |h_N|^2` of the last node, at time `t`.
    pub fn terminal_cost(&self, t: f64, x: &State) -> f64 {
        let x_ref = self.reference(t);
        0.5 * (0..NX)
            .map(|i| self.terminal_weights[i] * (x[i] - x_ref[i]).powi(2))
            .sum::<f64>()
    }

    /// Gauss-Newton model of the stage at `(x, u)`, time `t`: writes `H = J^T J` and `g = J^T h`
    /// on `[x; u]` and returns the cost `1/2 |h|^2`. Allocation-free.
    pub fn stage_gauss_newton(
        &self,
        t: f64,
        x: &State,
        u: &Input,
        h: &mut SMatrix<f64, NZ, NZ>,
        g: &mut SVector<f64, NZ>,
    ) -> f64 {
        *h = nalgebra::zero();
        let mut cost = 0.0;
        let x_ref = self.reference(t);
        for i in 0..NZ {
            let d = if i < NX {
                x[i] - x_ref[i]
            } else {
                u[i - NX] - self.u_des[i - NX]
            };
            let w = self.stage_weights[i];
            h[(i, i)] = w;
            g[i] = w * d;
            cost += 0.5 * w * d * d;
        }
        if self.obstacle_weight == 0.0 || self.potential.plates.is_empty() {
            return cost;
        }
        // the potential's residuals sqrt(w) lambda(q_i), q_i = x_L - s_i L p: their gradients in
        // (x_L, p, L) are (g, -s_i L g, -s_i p.g) with g = d lambda / dq
        let w = self.obstacle_weight;
        let (xl, p, l) = ([x[0], x[1], x[2]], [x[3], x[4], x[5]], x[idx::L]);
        let n1 = (self.potential.cable_points - 1) as f64;
        // summed over the points on the 7 variables first, then added to H and g once
        let (mut hp, mut gp) = ([[0.0; 7]; 7], [0.0; 7]);
        for i in 0..self.potential.cable_points {
            let q = self.potential.cable_point(&xl, &p, l, i);
            let (lam, gq) = self.potential.field_and_gradient(t, &q);
            let si = i as f64 / n1;
            let grad = [
                gq[0],
                gq[1],
                gq[2],
                -si * l * gq[0],
                -si * l * gq[1],
                -si * l * gq[2],
                -si * (p[0] * gq[0] + p[1] * gq[1] + p[2] * gq[2]),
            ];
            cost += 0.5 * w * lam * lam;
            for a in 0..7 {
                gp[a] += lam * grad[a];
                for b in 0..7 {
                    hp[a][b] += grad[a] * grad[b];
                }
            }
        }
        for (a, &ia) in POT_VARS.iter().enumerate() {
            g[ia] += w * gp[a];
            for (b, &ib) in POT_VARS.iter().enumerate() {
                h[(ia, ib)] += w * hp[a][b];
            }
        }
        cost
    }

    /// Gauss-Newton model of the terminal cost at time `t` (exact: it is quadratic).
    pub fn terminal_gauss_newton(
        &self,
        t: f64,
        x: &State,
        h: &mut SMatrix<f64, NX, NX>,
        g: &mut SVector<f64, NX>,
    ) -> f64 {
        *h = nalgebra::zero();
        let x_ref = self.reference(t);
        for i in 0..NX {
            h[(i, i)] = self.terminal_weights[i];
            g[i] = self.terminal_weights[i] * (x[i] - x_ref[i]);
        }
        self.terminal_cost(t, x)
    }

    /// Whether input `j` carries a bound.
    pub fn input_bounded(&self, j: usize) -> bool {
        self.input_lo[j].is_finite() || self.input_hi[j].is_finite()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::project;

    fn ocp() -> Ocp {
        Ocp::from_world(&World::default_world())
    }

    /// A state with cable points near the tunnel floor, so the potential matters.
    fn near_tunnel() -> (State, Input) {
        let mut x = crate::model::hanging_state([2.4, 0.05, 1.15], 0.55);
        x[3] = 0.1;
        x[4] = -0.05;
        x[5] = -0.99;
        x[6..18].copy_from_slice(&[
            0.05, -0.1, 0.02, 0.8, 0.1, -0.1, 0.2, 0.1, 0.0, 0.1, 0.2, -0.1,
        ]);
        x[idx::L_DOT] = -0.2;
        project(&mut x);
        (x, [20.0, 0.01, -0.02, 0.0, -0.05])
    }

    #[test]
    fn gauss_newton_matches_finite_differences_of_residual() {
        let ocp = ocp();
        let (x, u) = near_tunnel();
        let mut h = SMatrix::<f64, NZ, NZ>::zeros();
        let mut g = SVector::<f64, NZ>::zeros();
        let cost = ocp.stage_gauss_newton(0.0, &x, &u, &mut h, &mut g);
        assert!((cost - ocp.stage_cost(0.0, &x, &u)).abs() < 1e-12);
        let m = ocp.stage_residual_len();
        let mut r0 = vec![0.0; m];
        ocp.stage_residual(0.0, &x, &u, &mut r0);
        assert!((0.5 * r0.iter().map(|v| v * v).sum::<f64>() - cost).abs() < 1e-12);
        // the potential really is active here
        assert!(r0[NZ..].iter().any(|v| *v > 1e-3), "{:?}", &r0[NZ..]);
        // J by central differences, then compare J^T J and J^T r
        let eps = 1e-6;
        let mut jac = vec![[0.0; NZ]; m];
        for j in 0..NZ {
            let (mut xp, mut xm, mut up, mut um) = (x, x, u, u);
            if j < NX {
                xp[j] += eps;
                xm[j] -= eps;
            } else {
                up[j - NX] += eps;
                um[j - NX] -= eps;
            }
            let (mut rp, mut rm) = (vec![0.0; m], vec![0.0; m]);
            ocp.stage_residual(0.0, &xp, &up, &mut rp);
            ocp.stage_residual(0.0, &xm, &um, &mut rm);
            for i in 0..m {
                jac[i][j] = (rp[i] - rm[i]) / (2.0 * eps);
            }
        }
        for a in 0..NZ {
            let ga: f64 = (0..m).map(|i| jac[i][a] * r0[i]).sum();
            assert!(
                (ga - g[a]).abs() < 1e-6 * (1.0 + ga.abs()),
                "g[{a}]: fd {ga} vs {}",
                g[a]
            );
            for b in 0..NZ {
                let hab: f64 = (0..m).map(|i| jac[i][a] * jac[i][b]).sum();
                assert!(
                    (hab - h[(a, b)]).abs() < 1e-5 * (1.0 + hab.abs()),
                    "H[{a},{b}]: fd {hab} vs {}",
                    h[(a, b)]
                );
            }
        }
    }

    #[test]
    fn gradient_is_cost_derivative() {
        let ocp = ocp();
        let (x, u) = near_tunnel();
        let mut h = SMatrix::<f64, NZ, NZ>::zeros();
        let mut g = SVector::<f64, NZ>::zeros();
        ocp.stage_gauss_newton(0.3, &x, &u, &mut h, &mut g);
        for j in [0, 2, 3, 5, idx::L] {
            let eps = 1e-6;
            let (mut xp, mut xm) = (x, x);
            xp[j] += eps;
            xm[j] -= eps;
            let fd = (ocp.stage_cost(0.3, &xp, &u) - ocp.stage_cost(0.3, &xm, &u)) / (2.0 * eps);
            assert!(
                (fd - g[j]).abs() < 1e-6 * (1.0 + fd.abs()),
                "{j}: {fd} vs {}",
                g[j]
            );
        }
    }
}
