//! Obstacle geometry: rectangular plates, horizontal or vertical, optionally moving.
//!
//! A plate lies in the plane `x[normal] = at + velocity[normal] t`, over a rectangle given by two
//! ranges along the other two axes (its *footprint*), both shifted by the plate's velocity. The
//! paper's tunnel is two horizontal plates (`normal = z`); walls, windows and boxes are built from
//! vertical ones. `thickness` is used by the true-geometry audit (a thin box); the planner's
//! potential (eq. 13) treats the plate as a surface.

use parry3d_f64::math::{Pose, Vector};
use rapier3d_f64::glamx::{DMat3, DQuat};
use serde::{Deserialize, Serialize};

/// The quaternion of a rotation matrix given by its rows (body -> inertial).
pub fn quat_of(r: &[[f64; 3]; 3]) -> DQuat {
    let m = DMat3::from_cols(
        Vector::new(r[0][0], r[1][0], r[2][0]),
        Vector::new(r[0][1], r[1][1], r[2][1]),
        Vector::new(r[0][2], r[1][2], r[2][2]),
    );
    DQuat::from_mat3(&m).normalize()
}

/// A body's pose from its position and rotation rows (for parry's queries).
pub fn pose_of(position: [f64; 3], r: &[[f64; 3]; 3]) -> Pose {
    Pose::from_parts(
        Vector::new(position[0], position[1], position[2]),
        quat_of(r),
    )
}

/// A coordinate axis of the inertial frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// x
    X,
    /// y
    Y,
    /// z (up)
    Z,
}

impl Axis {
    /// Index 0, 1 or 2.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
    /// The two other axes, in increasing order.
    pub fn in_plane(self) -> [usize; 2] {
        match self {
            Axis::X => [1, 2],
            Axis::Y => [0, 2],
            Axis::Z => [0, 1],
        }
    }
}

/// A resolved rectangular plate.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Plate {
    /// Name used in reports.
    pub name: String,
    /// Axis normal to the plate.
    pub normal: Axis,
    /// Position along the normal at `t = 0` (m).
    pub at: f64,
    /// Ranges of the footprint along the two in-plane axes (`normal.in_plane()` order), at `t = 0`.
    pub span: [[f64; 2]; 2],
    /// Thickness of the plate for the true-geometry audit (m).
    pub thickness: f64,
    /// Constant velocity (m/s), known to the planner.
    pub velocity: [f64; 3],
}

impl Plate {
    /// Offset of the plate at time `t`: `velocity * t`.
    #[inline]
    pub fn shift(&self, t: f64) -> [f64; 3] {
        [
            self.velocity[0] * t,
            self.velocity[1] * t,
            self.velocity[2] * t,
        ]
    }

    /// Position along the normal at time `t`.
    #[inline]
    pub fn at_time(&self, t: f64) -> f64 {
        self.at + self.velocity[self.normal.index()] * t
    }

    /// Footprint ranges at time `t`.
    #[inline]
    pub fn span_at(&self, t: f64) -> [[f64; 2]; 2] {
        let s = self.shift(t);
        let [a, b] = self.normal.in_plane();
        [
            [self.span[0][0] + s[a], self.span[0][1] + s[a]],
            [self.span[1][0] + s[b], self.span[1][1] + s[b]],
        ]
    }

    /// Whether the projection of `pt` along the normal falls inside the footprint at time `t`.
    pub fn in_footprint(&self, pt: &[f64; 3], t: f64) -> bool {
        let sp = self.span_at(t);
        let [a, b] = self.normal.in_plane();
        (sp[0][0]..=sp[0][1]).contains(&pt[a]) && (sp[1][0]..=sp[1][1]).contains(&pt[b])
    }

    /// Signed distance of `pt` from the plate's mid-plane along the normal at time `t`.
    pub fn normal_offset(&self, pt: &[f64; 3], t: f64) -> f64 {
        pt[self.normal.index()] - self.at_time(t)
    }

    /// Centre of the plate at time `t`.
    pub fn center(&self, t: f64) -> [f64; 3] {
        let sp = self.span_at(t);
        let [a, b] = self.normal.in_plane();
        let mut c = [0.0; 3];
        c[self.normal.index()] = self.at_time(t);
        c[a] = 0.5 * (sp[0][0] + sp[0][1]);
        c[b] = 0.5 * (sp[1][0] + sp[1][1]);
        c
    }

    /// Half extents of the plate's box (in the axis order x, y, z).
    pub fn half_extents(&self) -> [f64; 3] {
        let [a, b] = self.normal.in_plane();
        let mut h = [0.0; 3];
        h[self.normal.index()] = 0.5 * self.thickness;
        h[a] = 0.5 * (self.span[0][1] - self.span[0][0]);
        h[b] = 0.5 * (self.span[1][1] - self.span[1][0]);
        h
    }
}

impl Plate {
    /// The floor of the paper's tunnel (z = 1.2 over [2, 4] x [-0.5, 0.5]), static, 0.01 m thick.
    pub fn paper_floor() -> Self {
        Plate {
            name: "floor".into(),
            normal: Axis::Z,
            at: 1.2,
            span: [[2.0, 4.0], [-0.5, 0.5]],
            thickness: 0.01,
            velocity: [0.0; 3],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn floor() -> Plate {
        Plate {
            thickness: 0.02,
            velocity: [0.5, 0.0, 0.1],
            ..Plate::paper_floor()
        }
    }

    #[test]
    fn moving_plate_geometry() {
        let p = floor();
        assert!(p.in_footprint(&[2.1, 0.0, 0.0], 0.0));
        assert!(!p.in_footprint(&[2.1, 0.0, 0.0], 1.0)); // moved to [2.5, 4.5]
        assert!((p.at_time(2.0) - 1.4).abs() < 1e-12);
        assert!((p.normal_offset(&[0.0, 0.0, 1.5], 0.0) - 0.3).abs() < 1e-12);
        assert_eq!(p.center(0.0), [3.0, 0.0, 1.2]);
        assert_eq!(p.half_extents(), [1.0, 0.5, 0.01]);
    }

    #[test]
    fn vertical_plate_axes() {
        let wall = Plate {
            name: "wall".into(),
            normal: Axis::X,
            at: 3.0,
            span: [[-1.0, 1.0], [0.0, 2.0]],
            thickness: 0.1,
            velocity: [0.0; 3],
        };
        assert!(wall.in_footprint(&[0.0, 0.5, 1.0], 0.0));
        assert!(!wall.in_footprint(&[0.0, 0.5, 2.5], 0.0));
        assert_eq!(wall.half_extents(), [0.05, 1.0, 1.0]);
    }
}

/// The system's three bodies that the plates must clear, in one order everywhere (the audit's
/// per-body arrays, the constraint rows, the reports): the quadrotor's box, the cable's
/// capsule, the load's ball.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Body {
    /// The quadrotor's box (`vehicle.body_size`) at its attitude.
    Quadrotor,
    /// The cable: a capsule from the quadrotor's centre to the load's.
    Cable,
    /// The load's ball (`vehicle.load_radius`).
    Load,
}

impl Body {
    /// Every body, in their order.
    pub const ALL: [Body; 3] = [Body::Quadrotor, Body::Cable, Body::Load];
    /// Their names, in their order.
    pub const NAMES: [&'static str; 3] = ["quadrotor", "cable", "load"];

    /// Its index into per-body arrays.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Its name in reports.
    pub fn name(self) -> &'static str {
        Self::NAMES[self.index()]
    }
}
