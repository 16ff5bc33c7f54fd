//! The true-geometry clearance audit: parry's signed distance of each body to every plate, at
//! every physics step.
//!
//! Bodies: the quadrotor's box (`vehicle.body_size`, at its pose), the cable as a capsule of
//! radius `cable.radius` from the attachment point to the load's centre, and the load's ball
//! (`vehicle.load_radius`). Each plate is a box of its thickness, where it is at that time. A
//! negative distance is a penetration depth; a collision event runs from the first step with a
//! distance at or below zero to the last, with its deepest penetration.
//!
//! **Self-collision**: the load's ball against the quadrotor's box, at every physics step, is a
//! collision event like the others (body `load`, obstacle [`SELF_OBSTACLE`]) and its smallest
//! distance is kept in [`Audit::self_min`]. The cable's capsule leaves the box at the
//! attachment point (the centre of mass plus `attachment_offset`), inside the box, so it always
//! touches the box there; it is not checked against it.

use super::Bodies;
use crate::world::{Plate, World};
use parry3d_f64::math::{Pose, Vector};
use parry3d_f64::query;
use parry3d_f64::shape::{Ball, Capsule, Cuboid};
use serde::Serialize;

/// The audited bodies.
pub const BODY_NAMES: [&str; 3] = crate::world::Body::NAMES;

/// The obstacle name of a load-quadrotor contact.
pub const SELF_OBSTACLE: &str = "quadrotor (self)";

/// Smallest clearance of one body.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct BodyMin {
    /// Signed distance (m); negative is penetration.
    pub min_m: f64,
    /// Time (s).
    pub t_s: f64,
    /// Plate.
    pub obstacle: String,
    /// Witness point on the body (m).
    pub witness_body: [f64; 3],
    /// Witness point on the plate (m).
    pub witness_obstacle: [f64; 3],
}

/// One collision: a body touching or inside a plate over an interval.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Collision {
    /// Body name.
    pub body: String,
    /// Plate name.
    pub obstacle: String,
    /// First contact (s).
    pub start_s: f64,
    /// Duration (s).
    pub duration_s: f64,
    /// Deepest penetration (m, positive).
    pub max_penetration_m: f64,
    /// Where the deepest penetration was (witness on the body).
    pub at: [f64; 3],
    /// Where it met the obstacle then (witness on the plate, or on the quadrotor's box).
    pub at_obstacle: [f64; 3],
}

fn v(a: [f64; 3]) -> Vector {
    Vector::new(a[0], a[1], a[2])
}

fn a3(v: Vector) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// One collision event per body and obstacle: opened at the first step with `d <= 0`, its
/// duration and deepest point kept while it lasts, closed into `done` at the first clear step.
fn track(
    open: &mut Option<Collision>,
    done: &mut Vec<Collision>,
    body: &str,
    obstacle: &str,
    (t, h, d): (f64, f64, f64),
    on_body: [f64; 3],
    on_obstacle: [f64; 3],
) {
    if d <= 0.0 {
        let c = open.get_or_insert_with(|| Collision {
            body: body.into(),
            obstacle: obstacle.into(),
            start_s: t,
            duration_s: 0.0,
            max_penetration_m: 0.0,
            at: on_body,
            at_obstacle: on_obstacle,
        });
        c.duration_s = t - c.start_s + h;
        if -d > c.max_penetration_m {
            c.max_penetration_m = -d;
            c.at = on_body;
            c.at_obstacle = on_obstacle;
        }
    } else if let Some(c) = open.take() {
        done.push(c);
    }
}

/// The quadrotor's pose.
fn quad_pose(b: &Bodies) -> Pose {
    crate::world::pose_of(b.quad_position, &b.quad_rotation)
}

/// The audit's shapes and running results.
pub struct Audit {
    plates: Vec<Plate>,
    plate_shapes: Vec<Cuboid>,
    body: Cuboid,
    cable_radius: f64,
    load: Ball,
    /// Per body: the minimum so far.
    pub minima: [Option<BodyMin>; 3],
    /// Closed collision events.
    pub collisions: Vec<Collision>,
    open: Vec<Option<Collision>>,
    /// The smallest distance of the load's ball to the quadrotor's box.
    pub self_min: Option<BodyMin>,
    open_self: Option<Collision>,
    /// Per body: the minimum over the current control interval.
    interval: [f64; 3],
    /// Wall time spent in queries (s).
    pub wall_s: f64,
}

impl Audit {
    /// An audit of the world's bodies against its plates.
    pub fn new(world: &World) -> Self {
        let vs = &world.spec.vehicle;
        Audit {
            plates: world.plates.clone(),
            plate_shapes: world
                .plates
                .iter()
                .map(|p| Cuboid::new(v(p.half_extents())))
                .collect(),
            body: Cuboid::new(v([
                0.5 * vs.body_size[0],
                0.5 * vs.body_size[1],
                0.5 * vs.body_size[2],
            ])),
            cable_radius: world.spec.cable.radius,
            load: Ball::new(vs.load_radius),
            minima: [None, None, None],
            collisions: Vec::new(),
            open: vec![None; 3 * world.plates.len()],
            self_min: None,
            open_self: None,
            interval: [f64::INFINITY; 3],
            wall_s: 0.0,
        }
    }

    /// Signed distance and witnesses of one body to one plate.
    fn query(
        &self,
        body: usize,
        b: &Bodies,
        plate_pose: &Pose,
        plate: &Cuboid,
    ) -> (f64, [f64; 3], [f64; 3]) {
        let c = match body {
            0 => query::contact(&quad_pose(b), &self.body, plate_pose, plate, f64::MAX),
            1 => {
                let cap = Capsule::new(v(b.attach), v(b.load), self.cable_radius);
                query::contact(&Pose::IDENTITY, &cap, plate_pose, plate, f64::MAX)
            }
            _ => query::contact(
                &Pose::from_translation(v(b.load)),
                &self.load,
                plate_pose,
                plate,
                f64::MAX,
            ),
        };
        match c {
            Ok(Some(c)) => (c.dist, a3(c.point1), a3(c.point2)),
            // convex-convex pairs are always supported; treat anything else as unknown-far
            _ => (f64::INFINITY, [f64::NAN; 3], [f64::NAN; 3]),
        }
    }

    /// The load's ball against the quadrotor's box: distance and witnesses (on the load, on
    /// the box).
    fn self_query(&self, b: &Bodies) -> (f64, [f64; 3], [f64; 3]) {
        match query::contact(
            &Pose::from_translation(v(b.load)),
            &self.load,
            &quad_pose(b),
            &self.body,
            f64::MAX,
        ) {
            Ok(Some(c)) => (c.dist, a3(c.point1), a3(c.point2)),
            _ => (f64::INFINITY, [f64::NAN; 3], [f64::NAN; 3]),
        }
    }

    /// Audits the bodies at time `t`.
    pub fn observe(&mut self, t: f64, b: &Bodies, h: f64) {
        let start = std::time::Instant::now();
        let (d, wl, wq) = self.self_query(b);
        if self.self_min.as_ref().is_none_or(|m| d < m.min_m) {
            self.self_min = Some(BodyMin {
                min_m: d,
                t_s: t,
                obstacle: SELF_OBSTACLE.into(),
                witness_body: wl,
                witness_obstacle: wq,
            });
        }
        track(
            &mut self.open_self,
            &mut self.collisions,
            "load",
            SELF_OBSTACLE,
            (t, h, d),
            wl,
            wq,
        );
        for (pi, plate) in self.plates.iter().enumerate() {
            let pose = Pose::from_translation(v(plate.center(t)));
            for body in 0..3 {
                let (d, wb, wo) = self.query(body, b, &pose, &self.plate_shapes[pi]);
                self.interval[body] = self.interval[body].min(d);
                if self.minima[body].as_ref().is_none_or(|m| d < m.min_m) {
                    self.minima[body] = Some(BodyMin {
                        min_m: d,
                        t_s: t,
                        obstacle: plate.name.clone(),
                        witness_body: wb,
                        witness_obstacle: wo,
                    });
                }
                track(
                    &mut self.open[pi * 3 + body],
                    &mut self.collisions,
                    BODY_NAMES[body],
                    &plate.name,
                    (t, h, d),
                    wb,
                    wo,
                );
            }
        }
        self.wall_s += start.elapsed().as_secs_f64();
    }

    /// Closes open collision events at the end of a run.
    pub fn finish(&mut self) {
        if let Some(c) = self.open_self.take() {
            self.collisions.push(c);
        }
        for slot in &mut self.open {
            if let Some(c) = slot.take() {
                self.collisions.push(c);
            }
        }
        self.collisions
            .sort_by(|a, b| a.start_s.total_cmp(&b.start_s));
    }

    /// Per-body minima over the control interval since the last call.
    pub fn take_interval(&mut self) -> [f64; 3] {
        std::mem::replace(&mut self.interval, [f64::INFINITY; 3])
    }
}

/// The smallest of the per-body minima, with the body's index into [`BODY_NAMES`].
pub fn smallest(minima: &[Option<BodyMin>; 3]) -> Option<(usize, &BodyMin)> {
    minima
        .iter()
        .enumerate()
        .filter_map(|(i, m)| m.as_ref().map(|m| (i, m)))
        .min_by(|a, b| a.1.min_m.total_cmp(&b.1.min_m))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::rotation;

    fn tunnel_world() -> World {
        World::default_world()
    }

    fn level(quad: [f64; 3], load: [f64; 3]) -> Bodies {
        Bodies {
            quad_position: quad,
            quad_rotation: rotation(&[0.0; 3]),
            attach: quad,
            load,
        }
    }

    #[test]
    fn level_quadrotor_between_the_plates() {
        let w = tunnel_world();
        let mut a = Audit::new(&w);
        // quadrotor centre at z = 1.6: box top at 1.65, ceiling's lower face at 1.795
        a.observe(0.0, &level([3.0, 0.0, 1.6], [3.0, 0.0, 1.3]), 1e-3);
        let q = a.minima[0].clone().unwrap();
        assert_eq!(q.obstacle, "tunnel-ceiling");
        assert!((q.min_m - 0.145).abs() < 1e-9, "{q:?}");
        // load ball bottom at 1.25, floor's upper face at 1.205
        let l = a.minima[2].clone().unwrap();
        assert!((l.min_m - 0.045).abs() < 1e-9, "{l:?}");
        assert_eq!(l.obstacle, "tunnel-floor");
        assert!(a.collisions.is_empty());
    }

    #[test]
    fn rolled_quadrotor_reaches_higher() {
        let w = tunnel_world();
        let mut a = Audit::new(&w);
        let roll = 0.3f64;
        let b = Bodies {
            quad_position: [3.0, 0.0, 1.6],
            quad_rotation: rotation(&[roll, 0.0, 0.0]),
            attach: [3.0, 0.0, 1.6],
            load: [3.0, 0.0, 1.3],
        };
        a.observe(0.0, &b, 1e-3);
        // highest corner of a 0.4 x 0.1 section rolled by 0.3 rad: 0.2 sin + 0.05 cos
        let top = 1.6 + 0.2 * roll.sin() + 0.05 * roll.cos();
        let q = a.minima[0].clone().unwrap();
        assert!(
            (q.min_m - (1.795 - top)).abs() < 1e-9,
            "{q:?} vs {}",
            1.795 - top
        );
    }

    #[test]
    fn load_against_the_box_by_hand() {
        let w = tunnel_world();
        // level 0.4 x 0.4 x 0.1 box at z = 3; ball r = 0.05 below it: touching at L = 0.1,
        // 1 mm clear at L = 0.101, 0.2 m at L = 0.3
        for (l, want) in [(0.1, 0.0), (0.101, 0.001), (0.3, 0.2)] {
            let mut a = Audit::new(&w);
            a.observe(0.0, &level([0.0, 0.0, 3.0], [0.0, 0.0, 3.0 - l]), 1e-3);
            let m = a.self_min.clone().unwrap();
            assert!((m.min_m - want).abs() < 1e-9, "L = {l}: {m:?}");
            a.finish();
            if want > 0.0 {
                assert!(a.collisions.is_empty(), "L = {l}");
            }
        }
        // inside the box: a collision with its depth
        let mut a = Audit::new(&w);
        a.observe(0.0, &level([0.0, 0.0, 3.0], [0.0, 0.0, 2.98]), 1e-3);
        a.observe(1e-3, &level([0.0, 0.0, 3.0], [0.0, 0.0, 2.98]), 1e-3);
        a.finish();
        let c = &a.collisions[0];
        assert_eq!(
            (c.body.as_str(), c.obstacle.as_str()),
            ("load", SELF_OBSTACLE)
        );
        // the nearest face is the bottom one, 0.03 below the centre: 0.03 + r deep
        assert!((c.max_penetration_m - 0.08).abs() < 1e-9, "{c:?}");
        assert!((c.duration_s - 2e-3).abs() < 1e-12);
    }

    #[test]
    fn cable_through_a_plate_is_a_collision() {
        let w = tunnel_world();
        let mut a = Audit::new(&w);
        // cable from z = 1.5 down to a load under the floor: crosses the floor plate
        let b = level([3.0, 0.0, 1.5], [3.0, 0.0, 1.0]);
        a.observe(0.0, &b, 1e-3);
        a.observe(1e-3, &b, 1e-3);
        a.observe(2e-3, &level([3.0, 0.0, 1.6], [3.0, 0.0, 1.4]), 1e-3);
        a.finish();
        let c = a.minima[1].clone().unwrap();
        assert!(c.min_m < 0.0, "{c:?}");
        let cable: Vec<_> = a.collisions.iter().filter(|c| c.body == "cable").collect();
        assert_eq!(cable.len(), 1, "{:?}", a.collisions);
        assert_eq!(cable[0].obstacle, "tunnel-floor");
        assert!((cable[0].duration_s - 2e-3).abs() < 1e-12);
        // penetration: the plate is 0.01 thick, a vertical segment through it penetrates by the
        // shallowest way out of the box: half the plate width in y minus nothing... at least the
        // plate half-thickness plus the radius
        assert!(cable[0].max_penetration_m >= 0.005, "{:?}", cable[0]);
    }
}
