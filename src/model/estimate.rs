//! Disturbance estimation for offset-free MPC (Pannocchia and Rawlings 2003): the unknown
//! constant forces `d = [F_Q; F_L]` (N, I) on the quadrotor and on the load, estimated from the
//! sensor's measurements and the inputs applied, and the steady-state target they shift.
//!
//! # Why a Kalman filter on the one-step prediction error
//! The sensor gives the whole state (noisy, delayed), so the augmented model's state part needs
//! no estimating: what is unknown is `d` alone. The augmented EKF `[x; d]` then reduces to a
//! 6-state linear Kalman filter on the prediction error of one control step, with `d` a random
//! walk. This is the disturbance observer with its gain chosen by the noise model (an MHE
//! would solve a QP per step for the same answer on a constant `d`). It lives in the model
//! layer because it needs nothing but the model: the closed loop runs it and writes the estimate
//! into the planner's [`Params`] and target.
//!
//! # Math
//! Every control step `k`, with the previous measurement `y_{k-1}` and the inputs held over the
//! (delayed) interval between the two measurements:
//! ```text
//! prediction   y^ = Phi(y_{k-1}, u; d^)           RK4 sub-steps of at most 10 ms
//! sensitivity  G = dy^/dd                          forward differences, 0.1 N per force
//! residual     e = S (y_k - y^)                    S: v_L, omega, Ldot (7 rows)
//! random walk  P <- P + Q dt,   Q = diag(q_Q^2 I3, q_L^2 I3)
//! update       K = P G^T (G P G^T + R)^-1,  d^ <- d^ + K e,  P <- (I - K G) P
//! cap          |F_Q^|, |F_L^| <= 0.5 (m_Q + m_L) g each (half the system's weight)
//! ```
//! The sensor's delay is taken into account: with a delay `delta` the measurements are
//! `delta` old, and the interval between them held the input before the last for `delta`
//! (modulo `dt`), then the last one.
//!
//! # Tuning (stated, not fitted per world)
//! On the quadrotor `q_Q = 0.4 N/sqrt(s)`, `P_0 = (1 N)^2`: a steady wind is found within about 0.5
//! s (1.5 N on Fig. 2 under constraints: to 0.15 N by 0.4 s, 0.02 N after 1 s). On the load `q_L =
//! 0.02 N/sqrt(s)`, `P_0 = (0.1 N)^2`: the cable dynamics weigh a load force `m_Q / m_L` (20) times
//! a quadrotor force, so a noisy load estimate swings the plan; with `q_L = 0.25` the noisy Fig. 2
//! below (`q_Q = 0.25`) tumbled in its first 0.2 s, with 0.02 it passes, and a 50 g load-mass error
//! is still found to 10% within about 3 s. (Noisy Fig. 2: constraints, sensor noise 0.02 m/s, 0.02
//! rad/s, 5 mm, 5 mrad, 3 ms delay, wind [0.5, 1, 0] N with 0.3 N gusts.) `R = diag(2 sigma^2 +
//! sigma_m^2)` per row, `sigma` the sensor's standard deviation of the row and `sigma_m` a floor
//! for the model's own one-step error: 0.01 m/s for `v_L` and `Ldot`, 0.02 rad/s for `omega`. A
//! measurement or prediction that is not finite is skipped (the estimate held). Per step: 7
//! predictions of one control step, a 7x7 Cholesky factorization; no allocation.

use super::{Input, NU, Params, State, idx, project, rk4};
use nalgebra::{SMatrix, SVector};

/// The rows of the state the residual uses: load velocity, cable angular velocity, `Ldot`.
const ROWS: [usize; 7] = [
    idx::V_L,
    idx::V_L + 1,
    idx::V_L + 2,
    idx::OMEGA,
    idx::OMEGA + 1,
    idx::OMEGA + 2,
    idx::L_DOT,
];
const NR: usize = ROWS.len();
/// Inputs remembered for the delay (delays up to `HISTORY - 2` control periods are exact).
const HISTORY: usize = 16;
/// Random walk intensity `q` (N / sqrt(s)) of the force on the quadrotor and on the load.
pub const RANDOM_WALK_N: [f64; 2] = [0.4, 0.02];
/// Initial standard deviation of each force (N), quadrotor and load.
pub const INITIAL_STD_N: [f64; 2] = [1.0, 0.1];
/// The cap on each body's estimated force, as a fraction of the system's weight.
pub const CAP_WEIGHT_FRACTION: f64 = 0.5;
/// Longest RK4 sub-step of the prediction (s).
const SUB_STEP_S: f64 = 0.01;
/// Forward-difference step of the sensitivity (N).
const FD_N: f64 = 0.1;

/// Standard deviations of the measured rows (the world's sensor).
#[derive(Clone, Copy, Debug, Default)]
pub struct MeasurementNoise {
    /// Load velocity (m/s).
    pub velocity_mps: f64,
    /// Cable angular velocity (rad/s).
    pub rate_radps: f64,
    /// Cable length rate (m/s).
    pub length_rate_mps: f64,
}

/// The estimated forces, `[F_Q; F_L]` (N, I).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct ForceEstimate {
    /// On the quadrotor.
    pub quad_n: [f64; 3],
    /// On the load.
    pub load_n: [f64; 3],
}

impl ForceEstimate {
    /// The six numbers `[F_Q; F_L]`.
    pub fn to_array(&self) -> [f64; 6] {
        let (q, l) = (self.quad_n, self.load_n);
        [q[0], q[1], q[2], l[0], l[1], l[2]]
    }
}

/// The `trajectory.csv` columns of the estimate (with estimation on), in [`ForceEstimate::to_array`]'s order.
pub const CSV_COLUMNS: [&str; 6] = [
    "force_quad_x_n",
    "force_quad_y_n",
    "force_quad_z_n",
    "force_load_x_n",
    "force_load_y_n",
    "force_load_z_n",
];

/// The estimator (see the module docs).
#[derive(Clone, Debug)]
pub struct DisturbanceEstimator {
    params: Params,
    dt: f64,
    /// Whole control periods and the remainder of the sensor's delay.
    delay_periods: usize,
    delay_rem: f64,
    d: SVector<f64, 6>,
    p: SMatrix<f64, 6, 6>,
    r: SVector<f64, NR>,
    cap: f64,
    prev: Option<State>,
    /// The inputs applied, newest last (`inputs[HISTORY - 1]`).
    inputs: [Input; HISTORY],
    steps: usize,
}

impl DisturbanceEstimator {
    /// An estimator for the planner's model `params` (its own forces are the starting estimate),
    /// control period `dt`, sensor delay `delay_s` and the sensor's noise. `u0` is the input
    /// assumed before the first control step.
    pub fn new(
        params: &Params,
        dt: f64,
        delay_s: f64,
        noise: MeasurementNoise,
        u0: &Input,
    ) -> Self {
        let floor = |s: f64, m: f64| 2.0 * s * s + m * m;
        let r = SVector::<f64, NR>::from_fn(|i, _| match i {
            0..3 => floor(noise.velocity_mps, 0.01),
            3..6 => floor(noise.rate_radps, 0.02),
            _ => floor(noise.length_rate_mps, 0.01),
        });
        let q = params.force_quad;
        let l = params.force_load;
        let mut base = params.clone();
        base.force_quad = [0.0; 3];
        base.force_load = [0.0; 3];
        let periods = (delay_s / dt + 1e-9).floor();
        Self {
            cap: CAP_WEIGHT_FRACTION * (params.m_q + params.m_l) * params.g,
            params: base,
            dt,
            delay_periods: (periods as usize).min(HISTORY - 2),
            delay_rem: (delay_s - periods * dt).max(0.0),
            d: SVector::from([q[0], q[1], q[2], l[0], l[1], l[2]]),
            p: SMatrix::from_diagonal(&SVector::from_fn(|i, _| INITIAL_STD_N[i / 3].powi(2))),
            r,
            prev: None,
            inputs: [*u0; HISTORY],
            steps: 0,
        }
    }

    /// The current estimate.
    pub fn estimate(&self) -> ForceEstimate {
        let d = &self.d;
        ForceEstimate {
            quad_n: [d[0], d[1], d[2]],
            load_n: [d[3], d[4], d[5]],
        }
    }

    /// The planner's model parameters with the estimate as their forces.
    pub fn params(&self) -> Params {
        let mut p = self.params.clone();
        self.write_forces(&mut p);
        p
    }

    /// Writes the estimate into `p`'s forces.
    pub fn write_forces(&self, p: &mut Params) {
        let e = self.estimate();
        p.force_quad = e.quad_n;
        p.force_load = e.load_n;
    }

    /// Records the input applied from this control step on (call once per step, after
    /// [`Self::update`]).
    pub fn push_input(&mut self, u: &Input) {
        self.inputs.rotate_left(1);
        self.inputs[HISTORY - 1] = *u;
    }

    /// Integrates the interval between two measurements from `x` with forces `d`.
    fn predict(&self, x: &State, d: &SVector<f64, 6>) -> Option<State> {
        let mut prm = self.params.clone();
        prm.force_quad = [d[0], d[1], d[2]];
        prm.force_load = [d[3], d[4], d[5]];
        // newest input: inputs[HISTORY - 1] was applied over the last period (pushed after
        // the previous update); with the delay, the window starts delay_rem into the period
        // of the one before
        let newest = HISTORY - 1 - self.delay_periods;
        let segments = [
            (self.inputs[newest - 1], self.delay_rem),
            (self.inputs[newest], self.dt - self.delay_rem),
        ];
        let mut x = *x;
        for (u, len) in segments {
            if len <= 0.0 {
                continue;
            }
            let n = (len / SUB_STEP_S).ceil().max(1.0);
            for _ in 0..n as usize {
                x = rk4(&prm, &x, &u, len / n).ok()?;
                project(&mut x);
            }
        }
        x.iter().all(|v| v.is_finite()).then_some(x)
    }

    /// One control step: the new measurement `y` (the state the planner is given). Returns
    /// whether the estimate was updated.
    pub fn update(&mut self, y: &State) -> bool {
        self.steps += 1;
        let prev = self.prev.replace(*y);
        if !y.iter().all(|v| v.is_finite()) {
            self.prev = None;
            return false;
        }
        let Some(prev) = prev else {
            return false;
        };
        let Some(y0) = self.predict(&prev, &self.d) else {
            return false;
        };
        let mut g = SMatrix::<f64, NR, 6>::zeros();
        for j in 0..6 {
            let mut dj = self.d;
            dj[j] += FD_N;
            let Some(yj) = self.predict(&prev, &dj) else {
                return false;
            };
            for (i, &row) in ROWS.iter().enumerate() {
                g[(i, j)] = (yj[row] - y0[row]) / FD_N;
            }
        }
        let e = SVector::<f64, NR>::from_fn(|i, _| y[ROWS[i]] - y0[ROWS[i]]);
        for i in 0..6 {
            self.p[(i, i)] += RANDOM_WALK_N[i / 3].powi(2) * self.dt;
        }
        let pgt = self.p * g.transpose();
        let mut s = g * pgt;
        for i in 0..NR {
            s[(i, i)] += self.r[i];
        }
        let Some(chol) = s.cholesky() else {
            return false;
        };
        // K = P G^T S^-1, as (S^-1 G P)^T
        let k = chol.solve(&pgt.transpose()).transpose();
        let d = self.d + k * e;
        if !d.iter().all(|v| v.is_finite()) {
            return false;
        }
        self.d = d;
        self.p = (SMatrix::<f64, 6, 6>::identity() - k * g) * self.p;
        self.p = (self.p + self.p.transpose()) * 0.5;
        for b in 0..2 {
            let n = self.d.fixed_rows::<3>(3 * b).norm();
            if n > self.cap {
                let scale = self.cap / n;
                self.d.fixed_rows_mut::<3>(3 * b).scale_mut(scale);
            }
        }
        true
    }

    /// Control steps seen.
    pub fn steps(&self) -> usize {
        self.steps
    }
}

/// The rest state's cable direction, attitude (roll, pitch at yaw `yaw`) and input under the
/// constant forces of `prm`: the load hangs along `F_L - m_L g e3` with tension `T` its norm,
/// the thrust vector is `(m_Q + m_L) g e3 - F_Q - F_L`, `tau = -r T` and `M = [tau, 0, 0]`.
pub fn equilibrium(prm: &Params, yaw: f64) -> ([f64; 3], [f64; 2], Input) {
    let (fq, fl) = (prm.force_quad, prm.force_load);
    let n = [fl[0], fl[1], fl[2] - prm.m_l * prm.g];
    let t = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    let p = n.map(|v| v / t);
    let mt = prm.m_q + prm.m_l;
    let f = [-fq[0] - fl[0], -fq[1] - fl[1], mt * prm.g - fq[2] - fl[2]];
    let fn_ = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
    let z = f.map(|v| v / fn_);
    // z in the yaw-rotated frame is [sin(pitch) cos(roll), -sin(roll), cos(pitch) cos(roll)]
    let (sy, cy) = yaw.sin_cos();
    let zx = cy * z[0] + sy * z[1];
    let zy = -sy * z[0] + cy * z[1];
    let roll = (-zy).clamp(-1.0, 1.0).asin();
    let pitch = zx.atan2(z[2]);
    let tau = -prm.r * t;
    let mut u = [0.0; NU];
    u[0] = fn_;
    u[1] = tau;
    u[4] = tau;
    (p, [roll, pitch], u)
}

/// Shifts a rest target `(x_des, u_des)` (given for zero forces) by the change the forces of
/// `prm` make to the rest state: the cable direction, roll and pitch, and the input. With zero
/// forces nothing changes.
pub fn shift_target(prm: &Params, x_des: &State, u_des: &Input) -> (State, Input) {
    let yaw = x_des[idx::PHI + 2];
    let mut zero = prm.clone();
    zero.force_quad = [0.0; 3];
    zero.force_load = [0.0; 3];
    let (p0, a0, u0) = equilibrium(&zero, yaw);
    let (p1, a1, u1) = equilibrium(prm, yaw);
    let mut x = *x_des;
    for i in 0..3 {
        x[idx::P + i] += p1[i] - p0[i];
    }
    for i in 0..2 {
        x[idx::PHI + i] += a1[i] - a0[i];
    }
    let u = std::array::from_fn(|j| u_des[j] + u1[j] - u0[j]);
    (x, u)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{dynamics, hanging_state};

    fn forced(fq: [f64; 3], fl: [f64; 3]) -> Params {
        Params {
            force_quad: fq,
            force_load: fl,
            ..Params::paper()
        }
    }

    #[test]
    fn the_equilibrium_under_forces_is_a_rest_state_of_the_model() {
        let prm = forced([0.4, -1.5, 0.3], [0.2, 0.1, -0.5]);
        let (p, a, u) = equilibrium(&prm, 0.3);
        let mut x = hanging_state([0.0, 0.0, 1.0], 0.8);
        x[idx::P..idx::P + 3].copy_from_slice(&p);
        x[idx::PHI] = a[0];
        x[idx::PHI + 1] = a[1];
        x[idx::PHI + 2] = 0.3;
        let xd = dynamics(&prm, &x, &u).unwrap();
        assert!(xd.iter().all(|v| v.abs() < 1e-10), "{xd:?}");
        // and without forces it is the hover input
        let (_, a0, u0) = equilibrium(&Params::paper(), 0.3);
        assert_eq!(a0, [0.0, 0.0]);
        let h = Params::paper().hover_input();
        assert!(u0.iter().zip(&h).all(|(a, b)| (a - b).abs() < 1e-12));
    }

    #[test]
    fn zero_forces_leave_the_target_as_it_was() {
        let prm = Params::paper();
        let x = hanging_state([1.0, 2.0, 3.0], 0.5);
        let u = prm.paper_u_des();
        let (x1, u1) = shift_target(&prm, &x, &u);
        assert_eq!(x1, x);
        assert_eq!(u1, u);
    }

    #[test]
    fn the_estimator_finds_constant_forces_on_the_model_it_assumes() {
        let truth = forced([0.3, -1.5, 0.0], [0.0, 0.2, -0.4]);
        let model = Params::paper();
        let dt = 0.04;
        let u = truth.hover_input();
        let mut est = DisturbanceEstimator::new(&model, dt, 0.0, MeasurementNoise::default(), &u);
        let mut x = hanging_state([0.0, 0.0, 1.0], 0.8);
        for _ in 0..50 {
            est.update(&x);
            est.push_input(&u);
            crate::model::simulate_fine(&truth, &mut x, &u, dt, 1e-3).unwrap();
        }
        let e = est.estimate().to_array();
        let want = [0.3, -1.5, 0.0, 0.0, 0.2, -0.4];
        for i in 0..6 {
            assert!((e[i] - want[i]).abs() < 0.02, "{e:?}");
        }
    }

    #[test]
    fn a_wild_measurement_leaves_the_estimate_capped() {
        let prm = Params::paper();
        let u = prm.hover_input();
        let mut est = DisturbanceEstimator::new(&prm, 0.04, 0.0, MeasurementNoise::default(), &u);
        let x = hanging_state([0.0, 0.0, 1.0], 0.8);
        est.update(&x);
        est.push_input(&u);
        let mut bad = x;
        bad[idx::V_L] = 1e6;
        est.update(&bad);
        let mut nan = x;
        nan[0] = f64::NAN;
        assert!(!est.update(&nan));
        let e = est.estimate();
        let cap = CAP_WEIGHT_FRACTION * (prm.m_q + prm.m_l) * prm.g;
        for f in [e.quad_n, e.load_n] {
            let n = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
            assert!(n.is_finite() && n <= cap + 1e-9, "{e:?}");
        }
    }
}
