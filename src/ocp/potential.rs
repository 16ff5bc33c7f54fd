//! The repulsive potential of rectangular plates (paper eqs. 13-15).
//!
//! For a plate with normal axis `n`, in-plane axes `a`, `b`, footprint ranges `[a1, a2]`,
//! `[b1, b2]` and position `n0` (all at the stage's time, for moving plates):
//! ```text
//! lambda(q) = exp(-((q_a - (a1 + a2)/2) / ((a2 - a1)/beta))^alpha)
//!           * exp(-((q_b - (b1 + b2)/2) / ((b2 - b1)/beta))^alpha)
//!           * exp(-gamma (q_n - n0)^2)
//! ```
//! The paper's horizontal plate is `n = z`. The field is the sum over plates (eq. 14) and is
//! evaluated at the cable points `x_L - (i / (n - 1)) L p`, `i = 0 .. n - 1` (paper: n = 11;
//! `i = n - 1` is the quadrotor). The powers are taken as `(s^2)^(alpha/2)`, smooth for `alpha >= 2`.

use crate::model::Real;
use crate::world::Plate;

/// Eq. 13-14 parameters and the plates.
#[derive(Clone, Debug)]
pub struct Potential {
    /// The plates.
    pub plates: Vec<Plate>,
    /// Footprint sharpness.
    pub alpha: f64,
    /// Footprint scale.
    pub beta: f64,
    /// Normal decay (1/m^2).
    pub gamma: f64,
    /// Number of cable points.
    pub cable_points: usize,
}

/// A plate at one time, in eq. 13's coordinates: `s_a = (q_a - c_a) k_a`, `s_b` likewise,
/// `dn = q_n - n0`.
struct Frame {
    a: usize,
    b: usize,
    n: usize,
    c: [f64; 2],
    k: [f64; 2],
    n0: f64,
}

impl Frame {
    fn new(plate: &Plate, beta: f64, t: f64) -> Self {
        let span = plate.span_at(t);
        let [a, b] = plate.normal.in_plane();
        Self {
            a,
            b,
            n: plate.normal.index(),
            c: [
                0.5 * (span[0][0] + span[0][1]),
                0.5 * (span[1][0] + span[1][1]),
            ],
            k: [
                beta / (span[0][1] - span[0][0]),
                beta / (span[1][1] - span[1][0]),
            ],
            n0: plate.at_time(t),
        }
    }

    /// `(s_a, s_b, dn)` at `q`.
    #[inline]
    fn coords<T: Real>(&self, q: &[T; 3]) -> (T, T, T) {
        (
            (q[self.a] - self.c[0]) * self.k[0],
            (q[self.b] - self.c[1]) * self.k[1],
            q[self.n] - self.n0,
        )
    }
}

/// `s2^e`, by `powi` for integer `e`.
#[inline]
fn pow<T: Real>(s2: T, e: f64) -> T {
    if e.fract() == 0.0 {
        s2.powi(e as i32)
    } else {
        s2.powf(e)
    }
}

impl Potential {
    /// Eq. 13 for one plate at time `t`.
    pub fn plate_field<T: Real>(&self, plate: &Plate, t: f64, q: &[T; 3]) -> T {
        let (sa, sb, dn) = Frame::new(plate, self.beta, t).coords(q);
        let e = 0.5 * self.alpha;
        (-(pow(sa * sa, e) + pow(sb * sb, e) + dn * dn * self.gamma)).exp()
    }

    /// Eq. 14 and its gradient in `q`, in closed form (the Gauss-Newton models need only
    /// these): with `E = s_a^alpha + s_b^alpha + gamma dn^2` and `lambda = exp(-E)`,
    /// `d lambda / dq = -lambda dE/dq`, `dE/dq_a = alpha (s_a^2)^(alpha/2 - 1) s_a beta / w_a`
    /// (likewise for `b`) and `dE/dq_n = 2 gamma dn`.
    pub fn field_and_gradient(&self, t: f64, q: &[f64; 3]) -> (f64, [f64; 3]) {
        let (mut lam, mut grad) = (0.0, [0.0; 3]);
        let e = 0.5 * self.alpha;
        for plate in &self.plates {
            let f = Frame::new(plate, self.beta, t);
            let (sa, sb, dn) = f.coords(q);
            let l = (-(pow(sa * sa, e) + pow(sb * sb, e) + dn * dn * self.gamma)).exp();
            // alpha (s^2)^(alpha/2 - 1) s = alpha (s^2)^(alpha/2) / s, written without the division
            let da = self.alpha * pow(sa * sa, e - 1.0) * sa * f.k[0];
            let db = self.alpha * pow(sb * sb, e - 1.0) * sb * f.k[1];
            lam += l;
            grad[f.a] -= l * da;
            grad[f.b] -= l * db;
            grad[f.n] -= l * 2.0 * self.gamma * dn;
        }
        (lam, grad)
    }

    /// Eq. 14: the sum over plates.
    pub fn field<T: Real>(&self, t: f64, q: &[T; 3]) -> T {
        self.plates
            .iter()
            .fold(T::zero(), |acc, p| acc + self.plate_field(p, t, q))
    }

    /// Cable point `i`: `x_L - (i / (n - 1)) L p`.
    #[inline]
    pub fn cable_point<T: Real>(&self, x_l: &[T; 3], p: &[T; 3], l: T, i: usize) -> [T; 3] {
        let s = l * (i as f64 / (self.cable_points - 1) as f64);
        [x_l[0] - p[0] * s, x_l[1] - p[1] * s, x_l[2] - p[2] * s]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::Plate;

    fn pot() -> Potential {
        Potential {
            plates: vec![Plate::paper_floor()],
            alpha: 8.0,
            beta: 1.6,
            gamma: 50.0,
            cable_points: 11,
        }
    }

    #[test]
    fn closed_form_values() {
        let p = pot();
        // centre of the plate: all three factors are 1
        assert!((p.field::<f64>(0.0, &[3.0, 0.0, 1.2]) - 1.0).abs() < 1e-15);
        // 0.1 m above the centre: exp(-50 * 0.01)
        assert!((p.field::<f64>(0.0, &[3.0, 0.0, 1.3]) - (-0.5f64).exp()).abs() < 1e-15);
        // at the x edge: ((1/(2/1.6))^8) = 0.8^8
        let v: f64 = p.field(0.0, &[4.0, 0.0, 1.2]);
        assert!((v - (-(0.8f64.powi(8))).exp()).abs() < 1e-15);
        // far outside: vanishes
        assert!(p.field::<f64>(0.0, &[0.0, 0.0, 1.2]) < 1e-20);
    }

    proptest::proptest! {
        /// The closed-form gradient against forward-mode duals of the generic field, for plates
        /// of every normal, moving ones included, and a non-integer alpha.
        #[test]
        fn closed_form_gradient_matches_duals(
            qx in 1.5..4.5f64, qy in -0.6..0.6f64, qz in 0.8..1.6f64, t in 0.0..2.0f64,
            alpha in proptest::sample::select(vec![2.0, 5.3, 8.0]),
        ) {
            use num_dual::DualSVec64;
            let mut p = pot();
            p.alpha = alpha;
            let mut wall = Plate::paper_floor();
            wall.normal = crate::world::Axis::X;
            wall.at = 3.1;
            wall.velocity = [0.2, 0.0, 0.0];
            let mut side = Plate::paper_floor();
            side.normal = crate::world::Axis::Y;
            side.at = 0.3;
            p.plates.push(wall);
            p.plates.push(side);
            let q = [qx, qy, qz];
            let (v, g) = p.field_and_gradient(t, &q);
            let qd: [DualSVec64<3>; 3] =
                std::array::from_fn(|i| DualSVec64::from_re(q[i]).derivative(i));
            let d = p.field(t, &qd);
            let dg = d.eps.unwrap_generic(nalgebra::Const::<3>, nalgebra::U1);
            proptest::prop_assert!((v - d.re).abs() <= 1e-14 * (1.0 + v.abs()));
            for i in 0..3 {
                proptest::prop_assert!(
                    (g[i] - dg[i]).abs() <= 1e-12 * (1.0 + dg[i].abs()),
                    "d/dq{}: {} vs {}", i, g[i], dg[i]
                );
            }
        }
    }

    #[test]
    fn non_integer_alpha_matches_integer_path() {
        let mut p = pot();
        p.alpha = 8.0000001;
        let a: f64 = p.field(0.0, &[3.7, 0.1, 1.25]);
        p.alpha = 8.0;
        let b = p.field(0.0, &[3.7, 0.1, 1.25]);
        assert!((a - b).abs() < 1e-6);
    }
}
