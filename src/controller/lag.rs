//! Motor-lag compensation (`mpc.motor_time_constant_s`): the command that makes lagging motors
//! deliver the planner's input.
//!
//! The planner's model applies its input at once and holds it over the control period `dt`.
//! Real motors follow their command `c` through a first-order lag, `a' = (c - a) / tau` (the
//! plant's rotors, `src/sim/rotors.rs`; in wrench space `[f, M]` too, since the mixer is linear below
//! saturation). Over a period with `c` held, exactly:
//! ```text
//! a_{k+1} = c_k + (a_k - c_k) e^{-dt/tau}
//! mean of a over the period = (1 - beta) c_k + beta a_k,   beta = (tau / dt) (1 - e^{-dt/tau})
//! ```
//! so the command whose delivered mean is the plan's `u_k` is
//! `c_k = (u_k - beta a_k) / (1 - beta)`, clamped to the input bounds; `a_k` is tracked from the
//! commands sent. The impulse of each period is the plan's (what moves the vehicle), and the error
//! of `a` at the period's end is multiplied by `e^{-dt/tau} - beta (1 - e^{-dt/tau}) / (1 - beta)`
//! a period: in (-1, 0] for every `tau` (-0.59 at 25 ms and 40 ms), so it dies out. The pulley torque is not lagged. What the estimator is told was flown is the
//! delivered mean, which is the plan's input unless a bound clamped the command.

use crate::model::{Input, NU};

/// Inputs the motors deliver: thrust and the three moments.
const LAGGED: usize = 4;

/// The compensator's state: the motors' delivered wrench as the commands make it.
#[derive(Clone, Debug)]
pub struct MotorLag {
    decay: f64,
    beta: f64,
    delivered: [f64; LAGGED],
    lo: Input,
    hi: Input,
}

impl MotorLag {
    /// Motors of time constant `tau` (s, > 0), a control period `dt`, at rest delivering `u0`
    /// (the hover input the plant's motors start at), commands kept within `[lo, hi]`.
    pub fn new(tau: f64, dt: f64, u0: &Input, lo: &Input, hi: &Input) -> Self {
        let decay = (-dt / tau).exp();
        let mut delivered = [0.0; LAGGED];
        delivered.copy_from_slice(&u0[..LAGGED]);
        MotorLag {
            decay,
            beta: tau / dt * (1.0 - decay),
            delivered,
            lo: *lo,
            hi: *hi,
        }
    }

    /// The command for the plan's input `u` over the next period; returns it and the input the
    /// motors deliver on the period's mean.
    pub fn command(&mut self, u: &Input) -> (Input, Input) {
        let mut c = *u;
        let mut mean = *u;
        for i in 0..LAGGED {
            let a = self.delivered[i];
            let ci = ((u[i] - self.beta * a) / (1.0 - self.beta)).clamp(self.lo[i], self.hi[i]);
            c[i] = ci;
            mean[i] = (1.0 - self.beta) * ci + self.beta * a;
            self.delivered[i] = ci + (a - ci) * self.decay;
        }
        debug_assert!(NU == LAGGED + 1);
        (c, mean)
    }

    /// The motors' wrench at the start of the next period, as the commands made it.
    pub fn delivered(&self) -> &[f64; LAGGED] {
        &self.delivered
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plant's motor integrated finely (1 us steps of the exact update), independent of
    /// the closed form above.
    fn fine_mean_and_end(tau: f64, dt: f64, a0: f64, c: f64) -> (f64, f64) {
        let n = 40_000;
        let h = dt / n as f64;
        let k = 1.0 - (-h / tau).exp();
        let (mut a, mut sum) = (a0, 0.0);
        for _ in 0..n {
            let next = a + (c - a) * k;
            sum += 0.5 * (a + next) * h;
            a = next;
        }
        (sum / dt, a)
    }

    #[test]
    fn the_command_delivers_the_plan_s_input_on_the_period_s_mean() {
        let inf = f64::INFINITY;
        let lo = [-inf; NU];
        let hi = [inf; NU];
        let u0 = [20.0, 0.0, 0.0, 0.0, -0.03];
        let mut lag = MotorLag::new(0.025, 0.04, &u0, &lo, &hi);
        let plan = [
            [22.0, 0.4, -0.3, 0.05, -0.1],
            [19.0, -0.8, 0.2, 0.0, -0.1],
            [21.0, 0.0, 0.0, -0.1, 0.0],
        ];
        let mut a = [20.0, 0.0, 0.0, 0.0];
        for u in &plan {
            let (c, mean) = lag.command(u);
            assert_eq!(c[4], u[4], "the pulley torque is not lagged");
            for i in 0..4 {
                let (m, end) = fine_mean_and_end(0.025, 0.04, a[i], c[i]);
                assert!(
                    (m - u[i]).abs() < 1e-6,
                    "input {i}: mean {m}, plan {}",
                    u[i]
                );
                assert!((mean[i] - u[i]).abs() < 1e-12);
                assert!((end - lag.delivered()[i]).abs() < 1e-6);
                a[i] = end;
            }
        }
    }

    #[test]
    fn a_clamped_command_reports_what_is_delivered() {
        let inf = f64::INFINITY;
        let mut hi = [inf; NU];
        hi[1] = 1.0;
        let lo = [-inf; NU];
        let mut lag = MotorLag::new(0.025, 0.04, &[20.0, 0.0, 0.0, 0.0, 0.0], &lo, &hi);
        let (c, mean) = lag.command(&[20.0, 0.9, 0.0, 0.0, 0.0]);
        assert_eq!(c[1], 1.0, "a step of 0.9 needs about 1.8: clamped");
        let (m, _) = fine_mean_and_end(0.025, 0.04, 0.0, 1.0);
        assert!((mean[1] - m).abs() < 1e-6 && mean[1] < 0.9);
    }

    #[test]
    fn a_constant_plan_is_held_and_the_error_dies_out() {
        let inf = f64::INFINITY;
        let (lo, hi) = ([-inf; NU], [inf; NU]);
        let mut lag = MotorLag::new(0.025, 0.04, &[0.0; NU], &lo, &hi);
        let u = [10.0, 0.0, 0.0, 0.0, 0.0];
        for _ in 0..60 {
            lag.command(&u);
        }
        let (c, _) = lag.command(&u);
        assert!((c[0] - 10.0).abs() < 1e-9 && (lag.delivered()[0] - 10.0).abs() < 1e-9);
    }
}
