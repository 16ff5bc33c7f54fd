//! Air drag in the plant only (the planner does not know it): on a body of velocity `v` in still
//! air, `F = -(k1 + k2 |v|) v` (linear and quadratic coefficients of `[plant_vehicle]`). It is
//! evaluated at the velocity at the start of each physics step, like the plant's other forces.

/// Drag coefficients of one body.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Drag {
    /// Linear coefficient (N s/m).
    pub linear: f64,
    /// Quadratic coefficient (N s^2/m^2).
    pub quadratic: f64,
}

impl Drag {
    /// Whether there is no drag.
    pub fn is_none(&self) -> bool {
        self.linear == 0.0 && self.quadratic == 0.0
    }

    /// The drag force at velocity `v` (N).
    pub fn force(&self, v: [f64; 3]) -> [f64; 3] {
        let speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let k = self.linear + self.quadratic * speed;
        v.map(|c| -k * c)
    }

    /// The speed at which the drag balances a force `w` (N): the positive root of
    /// `k2 s^2 + k1 s = w`.
    pub fn terminal_speed(&self, w: f64) -> f64 {
        if self.quadratic == 0.0 {
            return w / self.linear;
        }
        let (a, b) = (self.quadratic, self.linear);
        // the root written without cancellation
        2.0 * w / (b + (b * b + 4.0 * a * w).sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drag_opposes_the_velocity_and_balances_at_the_terminal_speed() {
        let d = Drag {
            linear: 0.3,
            quadratic: 0.05,
        };
        let s = d.terminal_speed(10.0);
        let f = d.force([0.0, 0.0, -s]);
        assert!((f[2] - 10.0).abs() < 1e-12, "{f:?}");
        assert_eq!(f[0], 0.0);
        assert!(
            (Drag {
                linear: 2.0,
                quadratic: 0.0
            }
            .terminal_speed(10.0)
                - 5.0)
                .abs()
                < 1e-15
        );
    }
}
