//! A coarse route through the free space: the constrained planner's way out of bad homotopies.
//!
//! From the hover guess the first plans of a local method cut through the plates before any
//! constraint sees them, and the signed distance of a cable across a thin plate then points
//! the wrong way (out of the tunnel rather than along it). So the constrained planner starts
//! from, and extends its horizon along, a route found before the flight: the load moves on the
//! straight line from its start to its goal in `x, y`, with its height `z_L` and the cable
//! length `L` chosen by dynamic programming over a grid (2.5 cm in `z_L`, 5 cm in `L`, a
//! sample every 2 cm along the line), the system held in its vertical, level pose: the load's
//! ball, a vertical cable and the level box above it, each at least the margin plus half a
//! sample spacing from every plate, and the load below the box. The cost is the vertical
//! travel of the load and of the quadrotor and the areas between their paths and their straight
//! lines. "Which cable length fits where": through
//! a tunnel the DP shortens the cable and lifts the load; where no gap fits the system it goes
//! over. No route (the grid has none): the planner starts from hover as the paper's does.
//!
//! The route only shapes the plan's initial guess and the new last node after each shift
//! (its `z_L`, `L` are set to the route's at the node's progress along the line); the cost,
//! the dynamics and the constraints decide the plan.

use crate::model::{State, idx};
use crate::world::{Plate, World};

/// Grid steps and limits.
const DZ: f64 = 0.025;
const DL: f64 = 0.05;
const SPACING: f64 = 0.02;
const MAX_SAMPLES: usize = 2_000;
/// The speed at which the route expects the flight along the line, for moving plates (m/s):
/// the MPC's flights of the shipped worlds cross their 6 m in about 3 s.
const NOMINAL_SPEED: f64 = 2.0;

/// A route: load positions and cable lengths at samples along the line.
#[derive(Clone, Debug)]
pub struct Route {
    start: [f64; 2],
    dir: [f64; 2],
    length: f64,
    /// `(z_L, L)` at each sample, `i * length / (n - 1)` along the line.
    pub points: Vec<(f64, f64)>,
    /// Time scale of the initial guess: the route's duration (s).
    pub duration: f64,
}

/// Distance between two axis-aligned boxes (centre, half extents); negative when they overlap
/// (minus the smallest overlap).
fn aabb_distance(c1: &[f64; 3], h1: &[f64; 3], c2: &[f64; 3], h2: &[f64; 3]) -> f64 {
    let mut out2 = 0.0;
    let mut min_overlap = f64::INFINITY;
    for i in 0..3 {
        let gap = (c1[i] - c2[i]).abs() - h1[i] - h2[i];
        if gap > 0.0 {
            out2 += gap * gap;
        } else {
            min_overlap = min_overlap.min(-gap);
        }
    }
    if out2 > 0.0 {
        out2.sqrt()
    } else {
        -min_overlap
    }
}

struct Shapes<'a> {
    plates: &'a [Plate],
    body_half: [f64; 3],
    load_radius: f64,
    cable_radius: f64,
    clearance: f64,
}

impl Shapes<'_> {
    /// Whether the vertical, level pose with the load at `(x, y, z)` and cable `l` is clear.
    fn clear(&self, x: f64, y: f64, z: f64, l: f64, t: f64) -> bool {
        let need = self.clearance;
        for p in self.plates {
            let c = p.center(t);
            let h = p.half_extents();
            let ball = aabb_distance(&[x, y, z], &[0.0; 3], &c, &h) - self.load_radius;
            let cable = aabb_distance(&[x, y, z + 0.5 * l], &[0.0, 0.0, 0.5 * l], &c, &h)
                - self.cable_radius;
            let bx = aabb_distance(&[x, y, z + l], &self.body_half, &c, &h);
            if ball < need || cable < need || bx < need {
                return false;
            }
        }
        true
    }
}

impl Route {
    /// The route of a world, if it has plates, a start and a goal apart, and the grid a way.
    pub fn plan(w: &World) -> Option<Route> {
        if w.plates.is_empty() {
            return None;
        }
        let (s, g) = (&w.spec.initial, &w.spec.goal);
        let (a, b) = (s.load_position, g.load_position);
        let d = [b[0] - a[0], b[1] - a[1]];
        let length = (d[0] * d[0] + d[1] * d[1]).sqrt();
        if length < 0.1 {
            return None;
        }
        let dir = [d[0] / length, d[1] / length];
        let n = ((length / SPACING).ceil() as usize + 1).min(MAX_SAMPLES);
        let vs = &w.spec.vehicle;
        let m = &w.spec.mpc;
        let shapes = Shapes {
            plates: &w.plates,
            body_half: vs.body_size.map(|x| 0.5 * x),
            load_radius: vs.load_radius,
            cable_radius: w.spec.cable.radius,
            clearance: m.safety_margin + 0.5 * SPACING + 0.005,
        };
        let c = &w.spec.cable;
        let l_self = vs.load_radius + 0.5 * vs.body_size[2] + m.safety_margin + 0.01;
        let l_lo = c.length_min.max(l_self);
        if l_lo > c.length_max {
            return None;
        }
        let nl = ((c.length_max - l_lo) / DL).floor() as usize + 1;
        let z_lo = a[2].min(b[2]) - 1.0;
        let z_hi = a[2].max(b[2]) + 1.5;
        let nz = ((z_hi - z_lo) / DZ).ceil() as usize + 1;
        let zs = |j: usize| z_lo + j as f64 * DZ;
        // lengths from the top: length_max is on the grid (the usual start and goal)
        let ls = |j: usize| c.length_max - j as f64 * DL;
        let nearest = |z: f64, l: f64| {
            let jz = (((z - z_lo) / DZ).round().max(0.0) as usize).min(nz - 1);
            let jl = (((c.length_max - l) / DL).round().max(0.0) as usize).min(nl - 1);
            jz * nl + jl
        };
        let states = nz * nl;
        let duration = Self::duration_for(length);
        let pos = |i: usize| {
            let f = i as f64 / (n - 1) as f64;
            (a[0] + f * d[0], a[1] + f * d[1], f)
        };
        let mut cost = vec![f64::INFINITY; states];
        let mut prev = vec![u32::MAX; states * n];
        let mut next = vec![f64::INFINITY; states];
        let start = nearest(a[2], s.cable_length);
        let goal = nearest(b[2], g.cable_length);
        cost[start] = 0.0;
        let mut free = vec![false; states];
        for i in 1..n {
            let (x, y, f) = pos(i);
            // moving plates where they are when the flight gets there, at a nominal speed
            let t = f * length / NOMINAL_SPEED;
            let z_line = a[2] + f * (b[2] - a[2]);
            let q_line = z_line + s.cable_length + f * (g.cable_length - s.cable_length);
            for (si, fr) in free.iter_mut().enumerate() {
                *fr = shapes.clear(x, y, zs(si / nl), ls(si % nl), t);
            }
            next.iter_mut().for_each(|v| *v = f64::INFINITY);
            for (si, &c0) in cost.iter().enumerate() {
                if !c0.is_finite() {
                    continue;
                }
                let (jz, jl) = ((si / nl) as i64, (si % nl) as i64);
                for dz in -2i64..=2 {
                    for dl in -1i64..=1 {
                        let (z2, l2) = (jz + dz, jl + dl);
                        if z2 < 0 || l2 < 0 || z2 >= nz as i64 || l2 >= nl as i64 {
                            continue;
                        }
                        let sj = z2 as usize * nl + l2 as usize;
                        if !free[sj] {
                            continue;
                        }
                        // vertical travel of the load and of the quadrotor (the grid's L runs
                        // down), the areas between their paths and their straight lines (so
                        // that a tunnel is flown through, not under), a little for being short
                        let (zl, ll) = (zs(z2 as usize), ls(l2 as usize));
                        let c1 = c0
                            + (dz as f64 * DZ).abs()
                            + (dz as f64 * DZ - dl as f64 * DL).abs()
                            + SPACING * ((zl - z_line).abs() + (zl + ll - q_line).abs())
                            + 1e-3 * (c.length_max - ll);
                        if c1 < next[sj] {
                            next[sj] = c1;
                            prev[i * states + sj] = si as u32;
                        }
                    }
                }
            }
            std::mem::swap(&mut cost, &mut next);
        }
        if !cost[goal].is_finite() {
            return None;
        }
        let mut points = vec![(0.0, 0.0); n];
        let mut si = goal;
        for i in (0..n).rev() {
            points[i] = (zs(si / nl), ls(si % nl));
            if i > 0 {
                si = prev[i * states + si] as usize;
            }
        }
        // the exact start and goal at the ends
        points[0] = (a[2], s.cable_length);
        points[n - 1] = (b[2], g.cable_length);
        Some(Route {
            start: [a[0], a[1]],
            dir,
            length,
            points,
            duration,
        })
    }

    /// Duration of a minimum-jerk pass over `length` metres peaking at 1.5 m/s.
    fn duration_for(length: f64) -> f64 {
        1.875 * length / 1.5
    }

    /// `(z_L, L)` at `s` metres along the line (clamped to the ends).
    pub fn at(&self, s: f64) -> (f64, f64) {
        let n = self.points.len();
        let f = (s / self.length).clamp(0.0, 1.0) * (n - 1) as f64;
        let i = (f.floor() as usize).min(n - 2);
        let w = f - i as f64;
        let (p, q) = (self.points[i], self.points[i + 1]);
        (p.0 + w * (q.0 - p.0), p.1 + w * (q.1 - p.1))
    }

    /// Progress along the line (m) of the load position `x`.
    pub fn progress(&self, x: &State) -> f64 {
        (x[0] - self.start[0]) * self.dir[0] + (x[1] - self.start[1]) * self.dir[1]
    }

    /// The guess at time `t`: the vertical, level pose on the route, moving by a
    /// minimum-jerk profile over [`Route::duration`].
    pub fn state_at(&self, t: f64) -> State {
        let tau = (t / self.duration).clamp(0.0, 1.0);
        let s = self.length * (10.0 * tau.powi(3) - 15.0 * tau.powi(4) + 6.0 * tau.powi(5));
        let sd = if (0.0..1.0).contains(&tau) {
            self.length * (30.0 * tau.powi(2) - 60.0 * tau.powi(3) + 30.0 * tau.powi(4))
                / self.duration
        } else {
            0.0
        };
        let (z, l) = self.at(s);
        let h = 0.01;
        let (z2, l2) = self.at(s + h);
        let mut x = crate::model::hanging_state(
            [
                self.start[0] + s * self.dir[0],
                self.start[1] + s * self.dir[1],
                z,
            ],
            l,
        );
        x[idx::V_L] = sd * self.dir[0];
        x[idx::V_L + 1] = sd * self.dir[1];
        x[idx::V_L + 2] = sd * (z2 - z) / h;
        x[idx::L_DOT] = sd * (l2 - l) / h;
        x
    }

    /// Moves a state's load height and cable length onto the route at its progress, keeping
    /// the rest (the new last node after a shift).
    pub fn pull(&self, x: &mut State) {
        let (z, l) = self.at(self.progress(x));
        x[2] = z;
        x[idx::L] = l;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world(ceiling: f64) -> World {
        World::from_str(
            &format!(
                "name = \"t\"\n[mpc]\nobstacle_method = \"constraints\"\n[initial]\nload_position = [0.0, 0.0, 1.0]\n[goal]\nload_position = [6.0, 0.0, 1.0]\n[[obstacles.plates]]\nname = \"f\"\nnormal = \"z\"\nat = 1.2\nx = [2.0, 4.0]\ny = [-0.5, 0.5]\n[[obstacles.plates]]\nname = \"c\"\nnormal = \"z\"\nat = {ceiling}\nx = [2.0, 4.0]\ny = [-0.5, 0.5]\n"
            ),
            "t",
        )
        .unwrap()
    }

    #[test]
    fn the_route_shortens_the_cable_through_a_tunnel_and_is_clear() {
        for ceiling in [1.8, 1.6] {
            let w = world(ceiling);
            let r = Route::plan(&w).expect("a route");
            let (z, l) = r.at(3.0);
            if ceiling == 1.8 {
                // through: the load above the floor, the box below the ceiling
                assert!(z - 0.05 >= 1.205 + 0.02, "{ceiling}: z {z}");
                assert!(
                    z + l + 0.05 <= ceiling - 0.005 - 0.02,
                    "{ceiling}: z {z} L {l}"
                );
            }
            // every sample clear of every plate by the margin (the same check, exactly)
            let sh = Shapes {
                plates: &w.plates,
                body_half: [0.2, 0.2, 0.05],
                load_radius: 0.05,
                cable_radius: w.spec.cable.radius,
                clearance: 0.02,
            };
            for (i, &(z, l)) in r.points.iter().enumerate() {
                let x = 6.0 * i as f64 / (r.points.len() - 1) as f64;
                assert!(
                    sh.clear(x, 0.0, z, l, 0.0),
                    "{ceiling}: sample {i} at x = {x}"
                );
            }
            assert_eq!(r.at(0.0), (1.0, 1.0));
            assert_eq!(r.at(6.0), (1.0, 1.0));
        }
    }

    #[test]
    fn a_gap_too_low_for_the_system_is_flown_over() {
        let r = Route::plan(&world(1.4)).expect("a route over");
        let (z, _) = r.at(3.0);
        assert!(
            z - 0.05 > 1.405 + 0.02,
            "the load passes over the ceiling: {z}"
        );
    }

    #[test]
    fn aabb_distances_by_hand() {
        let h = [0.5, 0.5, 0.5];
        assert!((aabb_distance(&[2.0, 0.0, 0.0], &[0.0; 3], &[0.0; 3], &h) - 1.5).abs() < 1e-12);
        assert!((aabb_distance(&[0.2, 0.0, 0.0], &[0.0; 3], &[0.0; 3], &h) + 0.3).abs() < 1e-12);
        let d = aabb_distance(&[2.0, 2.0, 0.0], &[0.5; 3], &[0.0; 3], &h);
        assert!((d - 2f64.sqrt()).abs() < 1e-12);
    }
}
