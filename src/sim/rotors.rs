//! The actuators as the plant has them: four rotors in an X layout, a mixer from the planner's
//! `[f, M]` to rotor thrusts with per-rotor limits, and first-order motors.
//!
//! Conventions: body frame `x` forward, `z` up (the thrust's direction). Rotor `i` sits at
//! `a (cos t_i, sin t_i, 0)`, `t_i = 45 deg + i 90 deg`, and spins so that its drag torque on the
//! body is `s_i c T_i` about `z`, `s = (+1, -1, +1, -1)` (diagonal rotors turn the same way);
//! `c = k_M / k_F` (m). So `f = sum T_i`, `M_x = sum y_i T_i`, `M_y = -sum x_i T_i`,
//! `M_z = c sum s_i T_i`. The mixer inverts that exactly (the matrix is invertible for `a, c > 0`)
//! and, where a rotor would leave its limits, keeps roll and pitch first, moving the collective
//! thrust, then as much yaw as fits ([`Mixer::desaturate`]; the thrust changed is the saturation,
//! summed over the rotors, in N) and the motors follow the clamped command with `T' = (T_cmd - T) / tau`,
//! integrated exactly over a step held constant: `T += (T_cmd - T) (1 - exp(-h / tau))`, and
//! the force over the step is the closed form's mean over it.
//! Without rotors the same lag acts on the four wrench channels themselves; with neither, the
//! command passes through untouched (bit for bit the ideal plant).

use crate::world::PlantVehicleSpec;
use serde::Serialize;

/// The rotor layout and its limits.
#[derive(Clone, Copy, Debug)]
pub struct Mixer {
    /// Rotor positions `(x_i, y_i)` (m).
    pos: [[f64; 2]; 4],
    /// Spin signs.
    spin: [f64; 4],
    /// Drag torque over thrust (m).
    c: f64,
    /// Per-rotor thrust limits (N).
    limits: [f64; 2],
}

impl Mixer {
    /// An X layout of arm `arm` (m), drag-torque coefficient `c` (m), thrust limits (N).
    pub fn x(arm: f64, c: f64, limits: [f64; 2]) -> Self {
        let d = arm / std::f64::consts::SQRT_2;
        Self {
            pos: [[d, d], [-d, d], [-d, -d], [d, -d]],
            spin: [1.0, -1.0, 1.0, -1.0],
            c,
            limits,
        }
    }

    /// The rotor thrusts that give the wrench `w = [f, M_x, M_y, M_z]`, unclamped.
    pub fn thrusts(&self, w: &[f64; 4]) -> [f64; 4] {
        // the columns of the allocation are orthogonal: its inverse is its scaled transpose
        let d2: f64 = self.pos.iter().map(|p| p[1] * p[1]).sum();
        std::array::from_fn(|i| {
            let [x, y] = self.pos[i];
            w[0] / 4.0 + w[1] * y / d2 - w[2] * x / d2 + w[3] * self.spin[i] / (4.0 * self.c)
        })
    }

    /// Rotor thrusts within the limits for the wrench `w`, as flight controllers mix (PX4's
    /// mixer does this): roll and pitch first, the collective thrust moved to make room for
    /// them, then as much of the yaw moment as fits; what still does not fit is clamped.
    pub fn desaturate(&self, w: &[f64; 4]) -> [f64; 4] {
        let [lo, hi] = self.limits;
        let raw = self.thrusts(w);
        if raw.iter().all(|t| (lo..=hi).contains(t)) {
            return raw;
        }
        let rp = self.thrusts(&[w[0], w[1], w[2], 0.0]);
        let (min, max) = rp
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
                (a.min(*t), b.max(*t))
            });
        let shift = if max - min > hi - lo {
            // not even roll and pitch fit: centre them in the range
            (lo + hi) / 2.0 - (min + max) / 2.0
        } else if max > hi {
            hi - max
        } else if min < lo {
            lo - min
        } else {
            0.0
        };
        let base = rp.map(|t| t + shift);
        // the largest fraction of the yaw's share that keeps every rotor in range
        let yaw: [f64; 4] = std::array::from_fn(|i| raw[i] - rp[i]);
        let mut k: f64 = 1.0;
        for i in 0..4 {
            if yaw[i] > 0.0 {
                k = k.min(((hi - base[i]) / yaw[i]).max(0.0));
            } else if yaw[i] < 0.0 {
                k = k.min(((lo - base[i]) / yaw[i]).max(0.0));
            }
        }
        std::array::from_fn(|i| (base[i] + k * yaw[i]).clamp(lo, hi))
    }

    /// The wrench `[f, M_x, M_y, M_z]` of rotor thrusts `t`.
    pub fn wrench(&self, t: &[f64; 4]) -> [f64; 4] {
        let mut w = [0.0; 4];
        for i in 0..4 {
            let [x, y] = self.pos[i];
            w[0] += t[i];
            w[1] += y * t[i];
            w[2] -= x * t[i];
            w[3] += self.c * self.spin[i] * t[i];
        }
        w
    }
}

/// Saturation over a run.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct Saturation {
    /// Physics steps with any rotor's command clamped.
    pub steps: usize,
    /// Sum over those steps of the thrust cut (N summed over rotors, times the step: N s).
    pub impulse_ns: f64,
    /// The largest thrust cut in one step (N, summed over rotors).
    pub max_n: f64,
    /// When it was (s).
    pub max_t_s: Option<f64>,
}

/// The motors and mixer between the planner's command and the forces on the body.
#[derive(Clone, Debug)]
pub struct Actuators {
    mixer: Option<Mixer>,
    /// `1 - exp(-h / tau)`; 1 with instantaneous motors.
    gain: f64,
    /// `(tau / h) (1 - exp(-h / tau))`, the weight of the state in the step's mean; 0 with
    /// instantaneous motors.
    mean_gain: f64,
    /// The motors' state: rotor thrusts, or the wrench channels without rotors.
    state: [f64; 4],
    /// Saturation so far.
    pub saturation: Saturation,
    /// The largest cut since the last [`Actuators::take_interval`] (N).
    interval_max: f64,
}

impl Actuators {
    /// The world's actuators, at rest producing `w0` (the hover wrench of the initial state),
    /// for physics step `h`.
    pub fn new(pv: &PlantVehicleSpec, w0: [f64; 4], h: f64) -> Self {
        let mixer = pv.rotor_arm_length_m.map(|a| {
            Mixer::x(
                a,
                pv.rotor_yaw_moment_per_thrust_m.unwrap_or(1.0),
                [
                    pv.rotor_thrust_min_n.unwrap_or(f64::NEG_INFINITY),
                    pv.rotor_thrust_max_n.unwrap_or(f64::INFINITY),
                ],
            )
        });
        Self::with(mixer, pv.motor_time_constant_s, w0, h)
    }

    /// Actuators of a given mixer (or none) and motor time constant `tau` (s).
    pub fn with(mixer: Option<Mixer>, tau: f64, w0: [f64; 4], h: f64) -> Self {
        let gain = if tau > 0.0 { -(-h / tau).exp_m1() } else { 1.0 };
        let mean_gain = if tau > 0.0 { tau / h * gain } else { 0.0 };
        let mut a = Self {
            mixer,
            gain,
            mean_gain,
            state: w0,
            saturation: Saturation::default(),
            interval_max: 0.0,
        };
        if let Some(m) = &a.mixer {
            a.state = m.thrusts(&w0).map(|t| t.clamp(m.limits[0], m.limits[1]));
        }
        a
    }

    /// Whether the command passes through untouched.
    pub fn is_ideal(&self) -> bool {
        self.mixer.is_none() && self.gain == 1.0
    }

    /// The wrench `[f, M_x, M_y, M_z]` on the body over the step starting at `t` under the
    /// command `w`, and the motors advanced by one step.
    pub fn apply(&mut self, w: &[f64; 4], t: f64, h: f64) -> [f64; 4] {
        if self.is_ideal() {
            return *w;
        }
        let target = match &self.mixer {
            None => *w,
            Some(m) => {
                let raw = m.thrusts(w);
                let clamped = m.desaturate(w);
                let cut: f64 = raw.iter().zip(&clamped).map(|(a, b)| (a - b).abs()).sum();
                if cut > 0.0 {
                    let s = &mut self.saturation;
                    s.steps += 1;
                    s.impulse_ns += cut * h;
                    if cut > s.max_n {
                        s.max_n = cut;
                        s.max_t_s = Some(t);
                    }
                    self.interval_max = self.interval_max.max(cut);
                }
                clamped
            }
        };
        // the force over the step is the motors' mean over it (exact for the held command:
        // the impulse of the closed form), then the motors move toward the command
        let mean: [f64; 4] =
            std::array::from_fn(|i| target[i] + (self.state[i] - target[i]) * self.mean_gain);
        for i in 0..4 {
            self.state[i] += (target[i] - self.state[i]) * self.gain;
        }
        match &self.mixer {
            None => mean,
            Some(m) => m.wrench(&mean),
        }
    }

    /// The largest saturation since the last call (N, summed over rotors).
    pub fn take_interval(&mut self) -> f64 {
        std::mem::take(&mut self.interval_max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mixer_inverts_its_allocation() {
        let m = Mixer::x(0.25, 0.016, [f64::NEG_INFINITY, f64::INFINITY]);
        let w = [20.0, 0.3, -0.2, 0.05];
        let back = m.wrench(&m.thrusts(&w));
        for i in 0..4 {
            assert!((back[i] - w[i]).abs() < 1e-12, "{back:?} vs {w:?}");
        }
        // a pure roll moment speeds the +y rotors and slows the -y ones
        let t = m.thrusts(&[0.0, 1.0, 0.0, 0.0]);
        assert!(
            t[0] > 0.0 && t[1] > 0.0 && t[2] < 0.0 && t[3] < 0.0,
            "{t:?}"
        );
    }

    #[test]
    fn a_clamped_rotor_is_counted_as_saturation() {
        let m = Mixer::x(0.25, 0.016, [0.0, 6.0]);
        let mut a = Actuators::with(Some(m), 0.0, [20.0, 0.0, 0.0, 0.0], 1e-3);
        // 30 N over four rotors asks 7.5 N each: 1.5 N cut per rotor
        let w = a.apply(&[30.0, 0.0, 0.0, 0.0], 0.0, 1e-3);
        assert!((w[0] - 24.0).abs() < 1e-12, "{w:?}");
        assert_eq!(a.saturation.steps, 1);
        assert!((a.saturation.max_n - 6.0).abs() < 1e-12);
        assert!((a.take_interval() - 6.0).abs() < 1e-12);
        assert_eq!(a.take_interval(), 0.0);
    }

    #[test]
    fn a_saturated_mixer_keeps_roll_and_pitch_and_gives_up_thrust_and_yaw_first() {
        let m = Mixer::x(0.25, 0.016, [0.0, 8.0]);
        // full thrust asked with a roll moment and a yaw moment
        let t = m.desaturate(&[32.0, 0.5, 0.0, 0.1]);
        assert!(t.iter().all(|t| (0.0..=8.0).contains(t)), "{t:?}");
        let w = m.wrench(&t);
        assert!((w[1] - 0.5).abs() < 1e-12, "roll kept: {w:?}");
        assert!(
            w[0] < 32.0 && w[3].abs() < 0.1,
            "thrust and yaw given up: {w:?}"
        );
    }

    #[test]
    fn without_rotors_or_lag_the_command_passes_bit_for_bit() {
        let mut a = Actuators::with(None, 0.0, [0.0; 4], 1e-3);
        let w = [20.600000000000001, -0.1, 0.2, 1e-17];
        assert_eq!(a.apply(&w, 0.0, 1e-3), w);
        assert!(a.is_ideal());
    }
}
