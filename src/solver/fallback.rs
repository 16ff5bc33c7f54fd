//! The safe action where the planner breaks down: a hover controller that holds the quadrotor
//! level at a point, the cable's length still, the load left to swing out.
//!
//! A cascade in the model's conventions (module docs of [`crate::model`]), with the load's
//! weight lumped into the quadrotor's:
//! ```text
//! a   = sat(k_p (q* - x_Q) - k_d v_Q, A_MAX)            x_Q, v_Q: the quadrotor's position, velocity
//! F   = (m_Q + m_L) (a + g e3)                           the force the rotors must give
//! z_d = F / |F|, tilted at most TILT_MAX                 roll_d, pitch_d from z_d at yaw*
//! f   = F . R e3                                         thrust along the body's z
//! M   = M_h + I_Q (-k_a (Phi - Phi_d) - k_w Omega)       M_h: the hover moments (the pulley's reaction)
//! tau = tau_h - k_lp (L - L*) - k_l Ldot                 the winch holds the length
//! ```
//! clamped to the input bounds. The position loop (2 rad/s) is slow beside the attitude loop
//! (15 rad/s), so that the swinging load does not excite it. It is not a planner: it knows no
//! plate. It keeps the vehicle upright where the open-loop hover input let it tumble (issue 17:
//! tilts of 2.4-3.0 rad and falls of hundreds of metres), until the planner's QP solves again.

use crate::model::{Input, NU, Params, State, idx, quadrotor_position, quadrotor_velocity};

/// Position loop: natural frequency 2 rad/s, damping 0.8.
const K_P: f64 = 4.0;
const K_D: f64 = 3.2;
/// Largest commanded acceleration (m/s^2).
const A_MAX: f64 = 3.0;
/// Largest commanded tilt (rad).
const TILT_MAX: f64 = 0.5;
/// Attitude loop: natural frequency 15 rad/s, damping 0.8.
const K_A: f64 = 225.0;
const K_W: f64 = 24.0;
/// Winch loop on its effective inertia (about 0.013 kg m^2 at the paper's parameters):
/// natural frequency 3 rad/s, damping 0.8.
const K_LP: f64 = 0.116;
const K_L: f64 = 0.062;

/// The hover controller, holding `target`.
#[derive(Clone, Debug)]
pub struct Hover {
    params: Params,
    lo: Input,
    hi: Input,
    /// The quadrotor's position to hold.
    pub target: [f64; 3],
    /// The yaw to hold (rad).
    pub yaw: f64,
    /// The cable length to hold (m).
    pub length: f64,
}

impl Hover {
    /// A controller for the model `params` within the input bounds `[lo, hi]`, holding the
    /// quadrotor where the state `x` has it, at its yaw.
    pub fn at(params: Params, lo: Input, hi: Input, x: &State) -> Self {
        Hover {
            params,
            lo,
            hi,
            target: quadrotor_position(x),
            yaw: x[idx::PHI + 2],
            length: x[idx::L],
        }
    }

    /// The input for state `x`.
    pub fn input(&self, x: &State) -> Input {
        let prm = &self.params;
        let (q, v) = (quadrotor_position(x), quadrotor_velocity(x));
        let mut a: [f64; 3] = std::array::from_fn(|i| K_P * (self.target[i] - q[i]) - K_D * v[i]);
        let an = a.iter().map(|c| c * c).sum::<f64>().sqrt();
        if an > A_MAX {
            a.iter_mut().for_each(|c| *c *= A_MAX / an);
        }
        let m_t = prm.m_q + prm.m_l;
        let mut force = [m_t * a[0], m_t * a[1], m_t * (a[2] + prm.g)];
        // never ask for a downward force (an upright body cannot give one); tilt bounded
        force[2] = force[2].max(0.2 * m_t * prm.g);
        let horiz = force[0].hypot(force[1]);
        let tilt_max = TILT_MAX.tan() * force[2];
        if horiz > tilt_max {
            force[0] *= tilt_max / horiz;
            force[1] *= tilt_max / horiz;
        }
        let norm = force.iter().map(|c| c * c).sum::<f64>().sqrt();
        let zd = force.map(|c| c / norm);
        // z_d in the frame turned by -yaw: [sin(pitch) cos(roll), -sin(roll), cos(pitch) cos(roll)]
        let (sy, cy) = self.yaw.sin_cos();
        let (a1, b1) = (cy * zd[0] + sy * zd[1], -sy * zd[0] + cy * zd[1]);
        let phi_d = [(-b1).clamp(-1.0, 1.0).asin(), a1.atan2(zd[2]), self.yaw];
        let phi = [x[idx::PHI], x[idx::PHI + 1], x[idx::PHI + 2]];
        let zb = crate::model::body_z(&phi);
        let f = (0..3).map(|i| force[i] * zb[i]).sum::<f64>().max(0.0);
        let hover = prm.hover_input();
        let mut u = [0.0; NU];
        u[0] = f;
        for j in 0..3 {
            let mut e = phi[j] - phi_d[j];
            if j == 2 {
                e = (e + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
                    - std::f64::consts::PI;
            }
            u[1 + j] = hover[1 + j] + prm.inertia[j] * (-K_A * e - K_W * x[idx::BODY_RATES + j]);
        }
        u[4] = hover[4] - K_LP * (x[idx::L] - self.length) - K_L * x[idx::L_DOT];
        std::array::from_fn(|j| u[j].clamp(self.lo[j], self.hi[j]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{hanging_state, project, rk4};

    fn sim(x0: State, seconds: f64) -> (Vec<State>, Hover) {
        let prm = Params::paper();
        let lo = [f64::NEG_INFINITY; NU];
        let hi = [f64::INFINITY; NU];
        let hover = Hover::at(prm.clone(), lo, hi, &hanging_state([0.0, 0.0, 1.0], 1.0));
        let mut x = x0;
        let mut xs = vec![x];
        let h = 0.002;
        for _ in 0..(seconds / h) as usize {
            let u = hover.input(&x);
            x = rk4(&prm, &x, &u, h).expect("the model stays regular");
            project(&mut x);
            xs.push(x);
        }
        (xs, hover)
    }

    #[test]
    fn it_rights_a_tilted_spinning_vehicle_and_holds_it_at_the_point() {
        // 0.6 rad of roll, 0.4 of pitch, spinning at 3 rad/s, moving at 1 m/s, 20 cm off
        let mut x0 = hanging_state([0.2, -0.1, 1.1], 1.0);
        x0[idx::PHI] = 0.6;
        x0[idx::PHI + 1] = -0.4;
        x0[idx::BODY_RATES] = 3.0;
        x0[idx::BODY_RATES + 1] = -2.0;
        x0[idx::V_L] = 1.0;
        project(&mut x0);
        let (xs, hover) = sim(x0, 8.0);
        let tilt_max = xs
            .iter()
            .map(|x| (x[idx::PHI].cos() * x[idx::PHI + 1].cos()).acos())
            .fold(0.0, f64::max);
        assert!(tilt_max < 1.0, "the tilt stays bounded: {tilt_max}");
        let end = xs.last().unwrap();
        let q = quadrotor_position(end);
        let err = (0..3)
            .map(|i| (q[i] - hover.target[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(
            err < 0.05,
            "held within 5 cm of the point: {err} m, at {q:?}"
        );
        let tilt = (end[idx::PHI].cos() * end[idx::PHI + 1].cos()).acos();
        assert!(tilt < 0.02, "level at the end: {tilt}");
        assert!(
            end[idx::L_DOT].abs() < 1e-2,
            "the winch is still: {}",
            end[idx::L_DOT]
        );
        assert!(
            (end[idx::L] - 1.0).abs() < 0.02,
            "the length held: {}",
            end[idx::L]
        );
    }

    #[test]
    fn at_the_hover_it_returns_the_hover_input() {
        let prm = Params::paper();
        let x = hanging_state([0.0, 0.0, 1.0], 1.0);
        let h = Hover::at(
            prm.clone(),
            [f64::NEG_INFINITY; NU],
            [f64::INFINITY; NU],
            &x,
        );
        let u = h.input(&x);
        let want = prm.hover_input();
        for j in 0..NU {
            assert!(
                (u[j] - want[j]).abs() < 1e-9,
                "{j}: {} vs {}",
                u[j],
                want[j]
            );
        }
    }
}
