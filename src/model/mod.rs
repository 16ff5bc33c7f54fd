//! The analytic quadrotor-pulley model (paper eqs. 1-6), written once and generic over the scalar.
//!
//! # Frames and state
//! Inertial frame I with z up and gravity `-g e3`. `R = Rz(yaw) Ry(pitch) Rx(roll)` maps body vectors
//! to I (ZYX, aerospace Euler angles). The state, in this order (see [`idx`]):
//!
//! | index | symbol | meaning |
//! |---|---|---|
//! | 0..3 | `x_L` | load position (I) |
//! | 3..6 | `p` | unit vector quadrotor -> load (I); hanging: `[0, 0, -1]` |
//! | 6..9 | `Phi` | roll, pitch, yaw |
//! | 9..12 | `v_L` | load velocity (I) |
//! | 12..15 | `omega` | cable angular velocity (I), perpendicular to `p` |
//! | 15..18 | `Omega` | quadrotor body rates (B) |
//! | 18 | `L` | cable length |
//! | 19 | `Ldot` | cable length rate |
//!
//! and the input `u = [f, M_x, M_y, M_z, tau]` (thrust along body z, body moments, pulley torque).
//! The quadrotor sits at `x_Q = x_L - L p`.
//!
//! # Equations of motion
//! ```text
//! x_L' = v_L                      p' = omega x p              Phi' = W(Phi)^-1 Omega
//! m_Q L omega' = -p x (f R e3) - 2 m_Q Ldot omega
//! I_Q Omega'   = M - tau e_p - Omega x (I_Q Omega)             e_p = [1, 0, 0] (body)
//! D [v_L' + g e3; L''] + H = [(p . f R e3) p; tau]
//! D = [[(m_Q + m_L) I3, -m_Q p], [m_L r p^T, I_p / r]],  H = [m_Q L |p'|^2 p; 0]
//! ```
//! The 4x4 system is solved in closed form by block elimination (so it stays generic over the
//! scalar): with `b = (p . f R e3) p - m_Q L |p'|^2 p` and `M_t = m_Q + m_L`,
//! `L'' = (tau - m_L r (p . b) / M_t) / (m_L r m_Q |p|^2 / M_t + I_p / r)` and
//! `v_L' = (b + m_Q p L'') / M_t - g e3`.
//!
//! # External forces
//! Constant forces `F_Q` on the quadrotor's centre of mass and `F_L` on the load (N, I; the
//! plants apply `sim::ExternalForces` the same way) enter as parameters. With the
//! tension `T` (load: `m_L (a_L + g e3) = -T p + F_L`, reel: `I_p / r L'' = tau + r T`) the
//! equations above become, exactly (`|p| = 1`):
//! ```text
//! m_Q L omega' = -p x (f R e3 + F_Q - (m_Q / m_L) F_L) - 2 m_Q Ldot omega
//! b = (p . (f R e3 + F_Q + F_L) - m_Q L |p'|^2) p,   tau -> tau + r (p . F_L) in L''
//! v_L' = (b + m_Q p L'') / M_t + (F_L - (p . F_L) p) / m_L - g e3
//! ```
//! Zero forces (the default) leave every number as it was: the force terms are skipped.
//!
//! # Attachment offset
//! With `Params::attachment_offset = d` (body frame; `mpc.attachment_offset`) the cable hangs
//! from `x_A = x_Q + R d`, the state's `p` and `L` are measured from `x_A`, and the tension's
//! moment `d x (T R^T p)` turns the body: the accelerations are then solved again exactly (the
//! private `offset_terms`: one linear equation in the tension; checked by the energy balance in
//! the tests). The plates' rows and the route place the box at `x_A - R d`.
//!
//! The model is singular at pitch = ±90° (Euler rates) and at `L <= 0` (eq. 4); both are
//! reported as a [`ModelError`], never as a NaN.

pub mod estimate;
mod integrate;
mod jet;

pub use integrate::{Sensitivities, project, rk4, rk4_sensitivities, simulate_fine};
pub use jet::Jet;

use num_dual::{DualNum, DualStruct};
use serde::Serialize;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Number of states.
pub const NX: usize = 20;
/// Number of inputs.
pub const NU: usize = 5;

/// A state vector (see the module docs for the order).
pub type State<T = f64> = [T; NX];
/// An input vector `[f, M_x, M_y, M_z, tau]`.
pub type Input<T = f64> = [T; NU];

/// Indices into the state vector.
pub mod idx {
    /// Load position (3).
    pub const X_L: usize = 0;
    /// Cable direction (3).
    pub const P: usize = 3;
    /// Euler angles roll, pitch, yaw (3).
    pub const PHI: usize = 6;
    /// Load velocity (3).
    pub const V_L: usize = 9;
    /// Cable angular velocity (3).
    pub const OMEGA: usize = 12;
    /// Quadrotor body rates (3).
    pub const BODY_RATES: usize = 15;
    /// Cable length.
    pub const L: usize = 18;
    /// Cable length rate.
    pub const L_DOT: usize = 19;
    /// Human-readable names of the 20 states, in order (also the CSV column names).
    pub const NAMES: [&str; super::NX] = [
        "xL", "yL", "zL", "px", "py", "pz", "roll", "pitch", "yaw", "vxL", "vyL", "vzL", "wx",
        "wy", "wz", "Wx", "Wy", "Wz", "L", "Ldot",
    ];
    /// Names of the 5 inputs, in order.
    pub const INPUT_NAMES: [&str; super::NU] = ["f", "Mx", "My", "Mz", "tau"];
}

/// The scalar the model is generic over: `f64`, or a forward-mode dual number of `num-dual`
/// (so that exact Jacobians come from the same code).
pub trait Real: DualNum<Primitive = f64> + Copy {}
impl<T: DualNum<Primitive = f64> + Copy> Real for T {}

/// What the model's equations need of a scalar: field arithmetic (also with `f64` on the
/// right), the value, and `sin_cos`. Every [`Real`] is one, and so is the lean [`Jet`] of the
/// sensitivities.
pub trait Scalar:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
{
    /// The value (real part).
    fn re(&self) -> f64;
    /// Sine and cosine.
    fn sin_cos(&self) -> (Self, Self);
}

impl<T: Real> Scalar for T {
    #[inline(always)]
    fn re(&self) -> f64 {
        DualStruct::re(self)
    }
    #[inline(always)]
    fn sin_cos(&self) -> (Self, Self) {
        DualNum::sin_cos(self)
    }
}

/// Below this `|cos(pitch)|` the Euler-rate map is treated as singular.
pub const PITCH_SINGULAR_COS: f64 = 1e-6;
/// Below this cable length eq. 4 is treated as singular.
pub const MIN_CABLE_LENGTH: f64 = 1e-6;

/// Why the model cannot be evaluated at a state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelError {
    /// `|cos(pitch)|` too small: the Euler-rate map `W^-1` is singular.
    #[error("Euler-angle singularity: pitch is at +-90 degrees")]
    PitchSingular,
    /// `L <= 0`: eq. 4 divides by the cable length.
    #[error("cable length is not positive")]
    CableLengthNonPositive,
    /// A non-finite number appeared in the state or input.
    #[error("non-finite state or input")]
    NonFinite,
}

/// Physical parameters of the quadrotor-pulley system (paper Table 2 names).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Params {
    /// Quadrotor mass `m_Q` (kg).
    pub m_q: f64,
    /// Load mass `m_L` (kg).
    pub m_l: f64,
    /// Quadrotor principal inertia `diag(I_Q)` (kg m^2).
    pub inertia: [f64; 3],
    /// Pulley moment of inertia `I_p` (kg m^2).
    pub i_p: f64,
    /// Pulley radius `r` (m).
    pub r: f64,
    /// Gravity (m/s^2).
    pub g: f64,
    /// Constant external force on the quadrotor's centre of mass (N, I): the plant's wind, or
    /// the planner's estimate of it ([`estimate`]). Zero by default.
    #[serde(skip_serializing_if = "is_zero3")]
    pub force_quad: [f64; 3],
    /// Constant external force on the load (N, I); a load-mass error `dm` is `-dm g e3`.
    #[serde(skip_serializing_if = "is_zero3")]
    pub force_load: [f64; 3],
    /// Where the cable is attached, from the centre of mass (m, body frame; the planner's
    /// `mpc.attachment_offset`). Zero by default (the paper's: at the centre of mass).
    #[serde(skip_serializing_if = "is_zero3")]
    pub attachment_offset: [f64; 3],
}

fn is_zero3(v: &[f64; 3]) -> bool {
    v.iter().all(|&x| x == 0.0)
}

impl Params {
    /// The paper's Table 2 values.
    pub fn paper() -> Self {
        Self {
            m_q: 2.0,
            m_l: 0.1,
            inertia: [0.01, 0.01, 0.02],
            i_p: 0.0003,
            r: 0.03,
            g: 9.81,
            force_quad: [0.0; 3],
            force_load: [0.0; 3],
            attachment_offset: [0.0; 3],
        }
    }

    /// The true hover equilibrium `[(m_Q + m_L) g, tau_h, 0, 0, tau_h]`, `tau_h = -m_L r g`:
    /// the body must hold the pulley's reaction torque `-tau e_p` (eq. 5).
    pub fn hover_input(&self) -> Input {
        let tau_h = -self.m_l * self.r * self.g;
        [(self.m_q + self.m_l) * self.g, tau_h, 0.0, 0.0, tau_h]
    }

    /// The paper's `u_des = [(m_Q + m_L) g, 0, 0, 0, -m_L r g]` (not an equilibrium: `M_x = 0`).
    pub fn paper_u_des(&self) -> Input {
        [
            (self.m_q + self.m_l) * self.g,
            0.0,
            0.0,
            0.0,
            -self.m_l * self.r * self.g,
        ]
    }
}

#[inline(always)]
fn v3<T: Scalar>(x: &[T], i: usize) -> [T; 3] {
    [x[i], x[i + 1], x[i + 2]]
}
#[inline(always)]
pub(crate) fn cross<T: Scalar>(a: &[T; 3], b: &[T; 3]) -> [T; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
#[inline(always)]
pub(crate) fn dot<T: Scalar>(a: &[T; 3], b: &[T; 3]) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Third column of `R = Rz(yaw) Ry(pitch) Rx(roll)`: the body z axis in I.
#[inline(always)]
pub fn body_z<T: Scalar>(phi: &[T; 3]) -> [T; 3] {
    let (sr, cr) = phi[0].sin_cos();
    let (sp, cp) = phi[1].sin_cos();
    let (sy, cy) = phi[2].sin_cos();
    [cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr]
}

/// Rotation matrix `R = Rz(yaw) Ry(pitch) Rx(roll)` (rows), body -> inertial.
pub fn rotation(phi: &[f64; 3]) -> [[f64; 3]; 3] {
    let (sr, cr) = phi[0].sin_cos();
    let (sp, cp) = phi[1].sin_cos();
    let (sy, cy) = phi[2].sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

/// Quadrotor position `x_Q = x_L - L p`.
pub fn quadrotor_position(x: &State) -> [f64; 3] {
    let l = x[idx::L];
    [x[0] - l * x[3], x[1] - l * x[4], x[2] - l * x[5]]
}

/// Quadrotor velocity `v_Q = v_L - Ldot p - L (omega x p)`.
pub fn quadrotor_velocity(x: &State) -> [f64; 3] {
    let (p, v_l, w) = (v3(x, idx::P), v3(x, idx::V_L), v3(x, idx::OMEGA));
    let p_dot = cross(&w, &p);
    std::array::from_fn(|i| v_l[i] - x[idx::L_DOT] * p[i] - x[idx::L] * p_dot[i])
}

/// Continuous-time dynamics `xdot = f(x, u)` (eqs. 1-6).
pub fn dynamics<T: Scalar>(
    prm: &Params,
    x: &State<T>,
    u: &Input<T>,
) -> Result<State<T>, ModelError> {
    let mut out = *x;
    dynamics_into(prm, x, u, &mut out)?;
    Ok(out)
}

/// [`dynamics`] written into `out` (no state-sized temporaries: the dual-number states of the
/// sensitivities are kilobytes).
#[inline(always)]
pub fn dynamics_into<T: Scalar>(
    prm: &Params,
    x: &State<T>,
    u: &Input<T>,
    out: &mut State<T>,
) -> Result<(), ModelError> {
    let p = v3(x, idx::P);
    let phi = v3(x, idx::PHI);
    let v_l = v3(x, idx::V_L);
    let w = v3(x, idx::OMEGA);
    let om = v3(x, idx::BODY_RATES);
    let l = x[idx::L];
    let l_dot = x[idx::L_DOT];
    let (f, tau) = (u[0], u[4]);

    if !x.iter().chain(u.iter()).all(|v| v.re().is_finite()) {
        return Err(ModelError::NonFinite);
    }
    if l.re() < MIN_CABLE_LENGTH {
        return Err(ModelError::CableLengthNonPositive);
    }
    let (sr, cr) = phi[0].sin_cos();
    let (sp, cp) = phi[1].sin_cos();
    if cp.re().abs() < PITCH_SINGULAR_COS {
        return Err(ModelError::PitchSingular);
    }
    let tp = sp / cp;

    let zb = body_z(&phi);
    let thrust = [zb[0] * f, zb[1] * f, zb[2] * f];
    let p_dot = cross(&w, &p);
    let forced = !(is_zero3(&prm.force_quad) && is_zero3(&prm.force_load));
    let (fq, fl) = (prm.force_quad, prm.force_load);

    // eq. 4; the load's force pulls the cable's far end: relative to the quadrotor it counts
    // m_Q / m_L times, against
    let pxf = if forced {
        let k = prm.m_q / prm.m_l;
        cross(
            &p,
            &std::array::from_fn(|i| thrust[i] + (fq[i] - k * fl[i])),
        )
    } else {
        cross(&p, &thrust)
    };
    let den_w = l * prm.m_q;
    let w_dot = [
        (-pxf[0] - w[0] * l_dot * (2.0 * prm.m_q)) / den_w,
        (-pxf[1] - w[1] * l_dot * (2.0 * prm.m_q)) / den_w,
        (-pxf[2] - w[2] * l_dot * (2.0 * prm.m_q)) / den_w,
    ];

    // eq. 6 by block elimination
    let m_t = prm.m_q + prm.m_l;
    let mut s = dot(&p, &thrust) - l * dot(&p_dot, &p_dot) * prm.m_q;
    let mut tau_eff = tau;
    let p_fl = forced.then(|| p[0] * fl[0] + p[1] * fl[1] + p[2] * fl[2]);
    if let Some(p_fl) = p_fl {
        s = s + p[0] * (fq[0] + fl[0]) + p[1] * (fq[1] + fl[1]) + p[2] * (fq[2] + fl[2]);
        tau_eff = tau + p_fl * prm.r;
    }
    let b = [p[0] * s, p[1] * s, p[2] * s];
    let pp = dot(&p, &p);
    let mlr = prm.m_l * prm.r;
    let l_ddot =
        (tau_eff - dot(&p, &b) * (mlr / m_t)) / (pp * (mlr * prm.m_q / m_t) + prm.i_p / prm.r);
    let mut a = [
        (b[0] + p[0] * l_ddot * prm.m_q) / m_t,
        (b[1] + p[1] * l_ddot * prm.m_q) / m_t,
        (b[2] + p[2] * l_ddot * prm.m_q) / m_t - prm.g,
    ];
    if let Some(p_fl) = p_fl {
        // the part of F_L across the cable moves the load alone
        for i in 0..3 {
            a[i] = a[i] + (p[i] * p_fl * -1.0 + fl[i]) / prm.m_l;
        }
    }

    // eq. 5, diagonal I_Q
    let [ix, iy, iz] = prm.inertia;
    let iom = [om[0] * ix, om[1] * iy, om[2] * iz];
    let gyro = cross(&om, &iom);
    let mut om_dot = [
        (u[1] - tau - gyro[0]) / ix,
        (u[2] - gyro[1]) / iy,
        (u[3] - gyro[2]) / iz,
    ];
    let (mut w_dot, mut l_ddot) = (w_dot, l_ddot);
    if !is_zero3(&prm.attachment_offset) {
        offset_terms(prm, x, u, &mut a, &mut w_dot, &mut om_dot, &mut l_ddot);
    }

    // Euler rates, Phi' = W^-1 Omega
    let phi_dot = [
        om[0] + (om[1] * sr + om[2] * cr) * tp,
        om[1] * cr - om[2] * sr,
        (om[1] * sr + om[2] * cr) / cp,
    ];

    out[..3].copy_from_slice(&v_l);
    out[3..6].copy_from_slice(&p_dot);
    out[6..9].copy_from_slice(&phi_dot);
    out[9..12].copy_from_slice(&a);
    out[12..15].copy_from_slice(&w_dot);
    out[15..18].copy_from_slice(&om_dot);
    out[18] = l_dot;
    out[19] = l_ddot;
    Ok(())
}

/// The cable attached at `d` (body) off the centre of mass: the accelerations of eqs. 4-6 again,
/// exactly, with the tension's moment on the body and the attachment point's own acceleration.
///
/// With the tension `T`, `q = R^T p` and `e = R (Omega' x d + Omega x (Omega x d))` (the
/// attachment point's acceleration relative to the centre of mass):
/// ```text
/// m_L a_L = -T p + F_L - m_L g e3        m_Q a_Q = f R e3 + T p + F_Q - m_Q g e3
/// I_Q Omega' = M - tau e_p - Omega x I_Q Omega + d x (T q)       I_p / r L'' = tau + r T
/// a_L = a_Q + e + L'' p + 2 Ldot p' + L p''            (x_L = x_Q + R d + L p)
/// ```
/// Along `p` the last line is one linear equation in `T` (`p . p'' = -|p'|^2`):
/// `T (r^2 / I_p + 1 / m_L + 1 / m_Q + k) = p . (F_L / m_L - (f R e3 + F_Q) / m_Q) + L |p'|^2
/// - r tau / I_p - (d x q) . Omega'_0 - q . (Omega x (Omega x d))`, with `Omega'_0` the rates'
/// acceleration without the tension and `k = (d x q)^T I_Q^-1 (d x q)`; across `p` it gives
/// `L omega' = p x (a_L - a_Q - e) - 2 Ldot omega`. With `d = 0` this is the block elimination
/// of [`dynamics`] (a test holds them to 1e-12).
fn offset_terms<T: Scalar>(
    prm: &Params,
    x: &State<T>,
    u: &Input<T>,
    a: &mut [T; 3],
    w_dot: &mut [T; 3],
    om_dot: &mut [T; 3],
    l_ddot: &mut T,
) {
    let p = v3(x, idx::P);
    let phi = v3(x, idx::PHI);
    let w = v3(x, idx::OMEGA);
    let om = v3(x, idx::BODY_RATES);
    let (l, l_dot, f, tau) = (x[idx::L], x[idx::L_DOT], u[0], u[4]);
    let d = prm.attachment_offset;
    let (fq, fl) = (prm.force_quad, prm.force_load);
    let (sr, cr) = phi[0].sin_cos();
    let (sp, cp) = phi[1].sin_cos();
    let (sy, cy) = phi[2].sin_cos();
    let col = [
        [cy * cp, sy * cp, sp * -1.0],
        [cy * sp * sr - sy * cr, sy * sp * sr + cy * cr, cp * sr],
        body_z(&phi),
    ];
    let to_i = |b: &[T; 3]| -> [T; 3] {
        std::array::from_fn(|i| col[0][i] * b[0] + col[1][i] * b[1] + col[2][i] * b[2])
    };
    let q = [dot(&col[0], &p), dot(&col[1], &p), dot(&col[2], &p)];
    let dq = [
        q[2] * d[1] - q[1] * d[2],
        q[0] * d[2] - q[2] * d[0],
        q[1] * d[0] - q[0] * d[1],
    ];
    // an f64 as the scalar (no derivative)
    let c = |v: f64| om[0] * 0.0 + v;
    let inv_i = prm.inertia.map(|v| 1.0 / v);
    let k_dir = [dq[0] * inv_i[0], dq[1] * inv_i[1], dq[2] * inv_i[2]];
    let kappa = dot(&dq, &k_dir);
    let dv = d.map(c);
    let om_d = cross(&om, &dv);
    let om_om_d = cross(&om, &om_d);
    let thrust = to_i(&[c(0.0), c(0.0), f]);
    let fq_t: [T; 3] = std::array::from_fn(|i| thrust[i] + fq[i]);
    let p_dot = cross(&w, &p);
    let (ml, mq) = (prm.m_l, prm.m_q);
    let rhs = dot(&p, &fl.map(|v| c(v / ml))) - dot(&p, &fq_t) / mq + l * dot(&p_dot, &p_dot)
        - tau * (prm.r / prm.i_p)
        - dot(&dq, om_dot)
        - dot(&q, &om_om_d);
    let t = rhs / (kappa + prm.r * prm.r / prm.i_p + 1.0 / ml + 1.0 / mq);
    *om_dot = std::array::from_fn(|i| om_dot[i] + k_dir[i] * t);
    *l_ddot = (tau + t * prm.r) * (prm.r / prm.i_p);
    *a = std::array::from_fn(|i| (p[i] * t * -1.0 + fl[i]) / ml);
    a[2] = a[2] - prm.g;
    let a_q: [T; 3] = std::array::from_fn(|i| (fq_t[i] + p[i] * t) / mq);
    let om_dot_d = cross(om_dot, &dv);
    let e_b: [T; 3] = std::array::from_fn(|i| om_dot_d[i] + om_om_d[i]);
    let e = to_i(&e_b);
    // a_L - a_Q - e, with the gravity of both cancelling
    let rel: [T; 3] =
        std::array::from_fn(|i| a[i] + if i == 2 { prm.g } else { 0.0 } - a_q[i] - e[i]);
    let pr = cross(&p, &rel);
    *w_dot = std::array::from_fn(|i| (pr[i] - w[i] * l_dot * 2.0) / l);
}

/// Total mechanical energy of the model: kinetic energy of load, quadrotor (translation and
/// rotation) and pulley (`I_p / r^2 Ldot^2 / 2`), plus potential energy.
pub fn energy(prm: &Params, x: &State) -> f64 {
    let v_l = v3(x, idx::V_L);
    let om = v3(x, idx::BODY_RATES);
    let l_dot = x[idx::L_DOT];
    let v_q = quadrotor_velocity(x);
    let x_q = quadrotor_position(x);
    let [ix, iy, iz] = prm.inertia;
    0.5 * prm.m_l * dot(&v_l, &v_l)
        + 0.5 * prm.m_q * dot(&v_q, &v_q)
        + 0.5 * (ix * om[0] * om[0] + iy * om[1] * om[1] + iz * om[2] * om[2])
        + 0.5 * prm.i_p / (prm.r * prm.r) * l_dot * l_dot
        + prm.g * (prm.m_l * x[2] + prm.m_q * x_q[2])
}

/// Power the inputs put into the system: thrust on the quadrotor, body moments less the
/// pulley's reaction torque, and the pulley torque on the reel (`tau Ldot / r`).
pub fn input_power(prm: &Params, x: &State, u: &Input) -> f64 {
    let om = v3(x, idx::BODY_RATES);
    let l_dot = x[idx::L_DOT];
    let v_q = quadrotor_velocity(x);
    let zb = body_z(&v3(x, idx::PHI));
    u[0] * dot(&zb, &v_q)
        + (u[1] - u[4]) * om[0]
        + u[2] * om[1]
        + u[3] * om[2]
        + u[4] * l_dot / prm.r
}

/// A hanging-at-rest state with the load at `x_l` and cable length `l`.
pub fn hanging_state(x_l: [f64; 3], l: f64) -> State {
    let mut x = [0.0; NX];
    x[..3].copy_from_slice(&x_l);
    x[idx::P + 2] = -1.0;
    x[idx::L] = l;
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn offset_state() -> State {
        let mut x = hanging_state([0.3, -0.2, 1.1], 0.6);
        let p: [f64; 3] = [0.2, -0.1, -0.97];
        let n = dot(&p, &p).sqrt();
        for i in 0..3 {
            x[idx::P + i] = p[i] / n;
        }
        x[6..18].copy_from_slice(&[
            0.1, -0.2, 0.05, 0.3, 0.2, -0.1, 0.4, -0.3, 0.2, 0.9, -0.7, 0.4,
        ]);
        x[idx::L_DOT] = -0.15;
        project(&mut x);
        x
    }

    #[test]
    fn the_offset_equations_with_no_offset_are_the_block_elimination() {
        let prm = Params {
            force_quad: [0.4, -0.3, 0.2],
            force_load: [-0.1, 0.2, -0.3],
            ..Params::paper()
        };
        let (x, u) = (offset_state(), [21.0, 0.05, -0.02, 0.01, -0.04]);
        let xd = dynamics(&prm, &x, &u).unwrap();
        let (mut a, mut w_dot, mut l_ddot) = ([0.0; 3], [0.0; 3], 0.0);
        let mut om_dot = [xd[15], xd[16], xd[17]];
        offset_terms(&prm, &x, &u, &mut a, &mut w_dot, &mut om_dot, &mut l_ddot);
        for (got, want) in a
            .iter()
            .chain(&w_dot)
            .chain(&om_dot)
            .chain([&l_ddot])
            .zip(xd[9..18].iter().chain([&xd[19]]))
        {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
    }

    /// The energy with the cable attached at `d`: the centre of mass at `x_L - L p - R d`.
    fn energy_offset(prm: &Params, x: &State) -> f64 {
        let d = prm.attachment_offset;
        let r = rotation(&v3(x, idx::PHI));
        let rot = |b: &[f64; 3]| -> [f64; 3] { std::array::from_fn(|i| dot(&r[i], b)) };
        let om = v3(x, idx::BODY_RATES);
        let (rd, rwd) = (rot(&d), rot(&cross(&om, &d)));
        let (xq, vq) = (quadrotor_position(x), quadrotor_velocity(x));
        let xq: [f64; 3] = std::array::from_fn(|i| xq[i] - rd[i]);
        let vq: [f64; 3] = std::array::from_fn(|i| vq[i] - rwd[i]);
        let v_l = v3(x, idx::V_L);
        let [ix, iy, iz] = prm.inertia;
        let l_dot = x[idx::L_DOT];
        0.5 * prm.m_l * dot(&v_l, &v_l)
            + 0.5 * prm.m_q * dot(&vq, &vq)
            + 0.5 * (ix * om[0] * om[0] + iy * om[1] * om[1] + iz * om[2] * om[2])
            + 0.5 * prm.i_p / (prm.r * prm.r) * l_dot * l_dot
            + prm.g * (prm.m_l * x[2] + prm.m_q * xq[2])
    }

    #[test]
    fn with_an_attachment_offset_the_energy_changes_by_the_inputs_power() {
        // the constraint forces (tension, the joint) do no work: dE/dt is the power of thrust,
        // moments and pulley torque alone, so every coupling term of the offset must be right
        let prm = Params {
            attachment_offset: [0.03, -0.02, -0.06],
            ..Params::paper()
        };
        let (x, u) = (offset_state(), [21.0, 0.05, -0.02, 0.01, -0.04]);
        let xd = dynamics(&prm, &x, &u).unwrap();
        let h = 1e-6;
        let at = |s: f64| -> State { std::array::from_fn(|i| x[i] + s * xd[i]) };
        let de = (energy_offset(&prm, &at(h)) - energy_offset(&prm, &at(-h))) / (2.0 * h);
        // the thrust's power on the centre of mass's velocity
        let r = rotation(&v3(&x, idx::PHI));
        let om = v3(&x, idx::BODY_RATES);
        let rwd: [f64; 3] =
            std::array::from_fn(|i| dot(&r[i], &cross(&om, &prm.attachment_offset)));
        let zb = body_z(&v3(&x, idx::PHI));
        let power = input_power(&prm, &x, &u) - u[0] * dot(&zb, &rwd);
        assert!((de - power).abs() < 1e-6, "dE/dt {de} vs power {power}");
        // and the offset matters: the paper's equations at the same state break the balance
        let mut zero = prm.clone();
        zero.attachment_offset = [0.0; 3];
        let xd0 = dynamics(&zero, &x, &u).unwrap();
        let at0 = |s: f64| -> State { std::array::from_fn(|i| x[i] + s * xd0[i]) };
        let de0 = (energy_offset(&prm, &at0(h)) - energy_offset(&prm, &at0(-h))) / (2.0 * h);
        assert!((de0 - power).abs() > 1e-3, "{de0} vs {power}");
    }

    #[test]
    fn hover_is_equilibrium() {
        let prm = Params::paper();
        let x = hanging_state([0.0, 0.0, 1.0], 1.0);
        let xd = dynamics(&prm, &x, &prm.hover_input()).unwrap();
        assert!(xd.iter().all(|v| v.abs() < 1e-12), "{xd:?}");
    }

    #[test]
    fn paper_u_des_is_not_equilibrium() {
        let prm = Params::paper();
        let x = hanging_state([0.0, 0.0, 1.0], 1.0);
        let xd = dynamics(&prm, &x, &prm.paper_u_des()).unwrap();
        // conventions.md: Omegadot_x = 2.943 rad/s^2
        assert!(
            (xd[idx::BODY_RATES] - 2.943).abs() < 1e-9,
            "{}",
            xd[idx::BODY_RATES]
        );
    }

    #[test]
    fn singularities_are_errors() {
        let prm = Params::paper();
        let mut x = hanging_state([0.0, 0.0, 1.0], 1.0);
        x[idx::PHI + 1] = std::f64::consts::FRAC_PI_2;
        assert_eq!(
            dynamics(&prm, &x, &prm.hover_input()),
            Err(ModelError::PitchSingular)
        );
        let mut x = hanging_state([0.0, 0.0, 1.0], 0.0);
        x[idx::L] = 0.0;
        assert_eq!(
            dynamics(&prm, &x, &prm.hover_input()),
            Err(ModelError::CableLengthNonPositive)
        );
        let mut x = hanging_state([0.0, 0.0, 1.0], 1.0);
        x[0] = f64::NAN;
        assert_eq!(
            dynamics(&prm, &x, &prm.hover_input()),
            Err(ModelError::NonFinite)
        );
    }

    #[test]
    fn rotation_matches_body_z() {
        let phi = [0.3, -0.2, 1.1];
        let r = rotation(&phi);
        let z = body_z(&phi);
        for i in 0..3 {
            assert!((r[i][2] - z[i]).abs() < 1e-15);
        }
    }
}
