//! What the planner does not know: external forces on the plant, and sensor noise and delay.
//!
//! Gusts are a first-order Gauss-Markov force per axis, `g_{k+1} = a g_k + sqrt(1 - a^2) s n_k`,
//! `a = exp(-h / T)`, stationary standard deviation `s`. Every random draw comes from ChaCha8
//! streams seeded from `simulation.seed`, one stream per use, so a run is reproducible.

use super::ExternalForces;
use crate::model::{State, idx, project};
use crate::world::{DisturbanceSpec, PushBody, SensorSpec};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;

/// A standard normal draw (Box-Muller).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Seed of the stream `k` of a master seed (splitmix64 finalizer).
pub fn stream_seed(master: u64, k: u64) -> u64 {
    let mut z = master.wrapping_add(0x9E37_79B9_7F4A_7C15u64.wrapping_mul(k + 1));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The external forces along a run.
pub struct Disturbances {
    spec: DisturbanceSpec,
    rng: ChaCha8Rng,
    gust: [f64; 3],
}

impl Disturbances {
    /// Disturbances of a world with its master seed.
    pub fn new(spec: &DisturbanceSpec, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(seed, 1));
        let gust = std::array::from_fn(|_| spec.gust_std_n * normal(&mut rng));
        Self {
            spec: spec.clone(),
            rng,
            gust,
        }
    }

    /// Forces over the physics step starting at `t` of length `h`.
    pub fn forces(&mut self, t: f64, h: f64) -> ExternalForces {
        let mut f = ExternalForces {
            quad: self.spec.wind_force_n,
            load: [0.0; 3],
        };
        if self.spec.gust_std_n > 0.0 {
            let a = (-h / self.spec.gust_time_constant_s).exp();
            let b = (1.0 - a * a).sqrt() * self.spec.gust_std_n;
            for g in &mut self.gust {
                *g = a * *g + b * normal(&mut self.rng);
            }
            for i in 0..3 {
                f.quad[i] += self.gust[i];
            }
        }
        for p in &self.spec.pushes {
            if t >= p.t_s && t < p.t_s + p.duration_s {
                let target = match p.body {
                    PushBody::Quadrotor => &mut f.quad,
                    PushBody::Load => &mut f.load,
                };
                for i in 0..3 {
                    target[i] += p.force_n[i];
                }
            }
        }
        f
    }
}

/// The sensor: delays the true state by whole physics steps and adds noise.
pub struct Sensor {
    spec: SensorSpec,
    rng: ChaCha8Rng,
    history: VecDeque<State>,
}

impl Sensor {
    /// A sensor with the world's settings and master seed.
    pub fn new(spec: &SensorSpec, seed: u64) -> Self {
        Self {
            spec: spec.clone(),
            rng: ChaCha8Rng::seed_from_u64(stream_seed(seed, 2)),
            history: VecDeque::with_capacity(spec.delay_steps + 1),
        }
    }

    /// Records the true state of a physics step.
    pub fn record(&mut self, x: &State) {
        self.history.push_back(*x);
        while self.history.len() > self.spec.delay_steps + 1 {
            self.history.pop_front();
        }
    }

    /// The measurement: the state `delay_steps` steps ago (the oldest one before that many
    /// steps have passed), with noise, back on `|p| = 1`, `p . omega = 0`.
    pub fn measure(&mut self) -> State {
        let mut x = *self.history.front().expect("record() before measure()");
        let s = &self.spec;
        let groups: [(std::ops::Range<usize>, f64); 8] = [
            (idx::X_L..idx::X_L + 3, s.position_std_m),
            (idx::P..idx::P + 3, s.direction_std),
            (idx::PHI..idx::PHI + 3, s.attitude_std_rad),
            (idx::V_L..idx::V_L + 3, s.velocity_std_mps),
            (idx::OMEGA..idx::OMEGA + 3, s.rate_std_radps),
            (idx::BODY_RATES..idx::BODY_RATES + 3, s.rate_std_radps),
            (idx::L..idx::L + 1, s.length_std_m),
            (idx::L_DOT..idx::L_DOT + 1, s.length_rate_std_mps),
        ];
        let mut noisy = false;
        for (r, std) in groups {
            if std > 0.0 {
                noisy = true;
                for i in r {
                    x[i] += std * normal(&mut self.rng);
                }
            }
        }
        if noisy {
            project(&mut x);
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gusts_are_seeded_and_have_the_stated_spread() {
        let spec = DisturbanceSpec {
            gust_std_n: 0.5,
            gust_time_constant_s: 0.05,
            ..Default::default()
        };
        let (mut a, mut b) = (Disturbances::new(&spec, 7), Disturbances::new(&spec, 7));
        let mut sum2 = 0.0;
        let n = 200_000;
        for k in 0..n {
            let (fa, fb) = (
                a.forces(k as f64 * 1e-3, 1e-3),
                b.forces(k as f64 * 1e-3, 1e-3),
            );
            assert_eq!(fa.quad, fb.quad);
            sum2 += fa.quad[0] * fa.quad[0];
        }
        let std = (sum2 / n as f64).sqrt();
        assert!((std - 0.5).abs() < 0.05, "gust std {std}");
        let mut c = Disturbances::new(&spec, 8);
        assert_ne!(
            c.forces(0.0, 1e-3).quad,
            Disturbances::new(&spec, 7).forces(0.0, 1e-3).quad
        );
    }

    #[test]
    fn sensor_delays_by_whole_steps() {
        let spec = SensorSpec {
            delay_steps: 2,
            ..Default::default()
        };
        let mut s = Sensor::new(&spec, 0);
        for k in 0..5 {
            let mut x = [0.0; crate::model::NX];
            x[0] = k as f64;
            x[idx::P + 2] = -1.0;
            s.record(&x);
        }
        assert_eq!(s.measure()[0], 2.0);
    }
}
