//! Constraints on the true shapes (`mpc.obstacle_method = "constraints"` or `"both"`).
//!
//! The bodies are those of the audit: the quadrotor's box (`vehicle.body_size`, at `x_Q = x_L -
//! L p` and attitude `R(Phi)`), the cable as a capsule of radius `cable.radius` from `x_Q` to the
//! load, and the load's ball. For each body and plate (a box of its thickness, where it is at the
//! sample's time), and for the load against the quadrotor's box, the plan keeps
//! ```text
//! d(x) >= m      linearized at the plan as   n' J dx <= d(x) - m
//! ```
//! TrajOpt's convexification (Schulman et al., IJRR 2014): `d` and the witness point `w` on the
//! body come from parry (`query::contact`, signed: negative in penetration), `n` is the contact
//! normal from the body toward the plate, and `J = dw/dx` is the witness point's Jacobian
//! through the model at a fixed body-frame witness: `dw/dx_L = I`, `dw/dp = -(1 - s) L I`,
//! `dw/dL = -(1 - s) p` for a point at `s` along the cable (`s = 0` at the quadrotor; the box
//! is `s = 0` plus `dR/dPhi` of its body-frame witness). Why this and not the potential: it is
//! the audit's own geometry, so a plan that meets its rows clears the plates by the margin up to
//! the linearization error, which the next iteration corrects.
//!
//! **Between the nodes** the state is sampled at `s = j / (samples + 1)` of each interval on
//! the linearized dynamics, `dx(s) = (1 - s) dx_k + s (A_k dx_k + B_k du_k + c_k)`, so that each
//! row stays on stage `k`'s variables; at 1.5 m/s a body moves 3 cm between two samples, less
//! than a plate's thickness plus twice the margin.
//!
//! A pair whose bounding spheres are farther apart than `activation_distance` (beyond the
//! margin) gets no row (it is off), which keeps the parry queries to the pairs that matter.
//! Optional soft rows bound the tilt (`cos roll cos pitch >= cos tilt_max`) and the body rates,
//! at the nodes whose tilt or rate has come within half of its bound ([`STAGE_ROW_ON`]).

use crate::model::{NU, NX, State, idx, rotation};
use crate::world::{Body, Plate, World};
use nalgebra::{SMatrix, SVector};
use parry3d_f64::math::{Pose, Vector};
use parry3d_f64::query;
use parry3d_f64::shape::{Ball, Capsule, Cuboid};

use super::NZ;

/// The bodies' shapes, the plates, and the constraint settings.
#[derive(Clone, Debug)]
pub struct Collision {
    plates: Vec<Plate>,
    plate_shapes: Vec<Cuboid>,
    plate_radius: Vec<f64>,
    body: Cuboid,
    body_radius: f64,
    cable_radius: f64,
    load: Ball,
    /// Whether the bodies are kept off the plates and the load off the quadrotor.
    pub shapes: bool,
    /// Smallest signed distance kept (m).
    pub margin: f64,
    /// Pairs farther apart than this beyond the margin get no row (m).
    pub activation: f64,
    /// Samples between two nodes.
    pub samples: usize,
    /// `cos` of the largest tilt, if bounded.
    pub tilt_cos: Option<f64>,
    /// Largest body rate (rad/s), if bounded.
    pub rate: Option<f64>,
    /// The cable's attachment point from the box's centre (m, body frame;
    /// `mpc.attachment_offset`): the state's `x_L - L p` is the attachment point.
    offset: [f64; 3],
    /// Leave out the rows that others imply, and keep rows on with hysteresis
    /// ([`Self::node_rows`]); `false`: every row within the activation distance, as before (for
    /// tests and comparisons).
    pub lean: bool,
}

fn v(a: [f64; 3]) -> Vector {
    Vector::new(a[0], a[1], a[2])
}

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `dR/droll`, `dR/dpitch`, `dR/dyaw` of [`rotation`] (rows), in closed form.
pub fn rotation_derivatives(phi: &[f64; 3]) -> [[[f64; 3]; 3]; 3] {
    let (sr, cr) = phi[0].sin_cos();
    let (sp, cp) = phi[1].sin_cos();
    let (sy, cy) = phi[2].sin_cos();
    [
        [
            [0.0, cy * sp * cr + sy * sr, -cy * sp * sr + sy * cr],
            [0.0, sy * sp * cr - cy * sr, -sy * sp * sr - cy * cr],
            [0.0, cp * cr, -cp * sr],
        ],
        [
            [-cy * sp, cy * cp * sr, cy * cp * cr],
            [-sy * sp, sy * cp * sr, sy * cp * cr],
            [-cp, -sp * sr, -sp * cr],
        ],
        [
            [-sy * cp, -sy * sp * sr - cy * cr, -sy * sp * cr + cy * sr],
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [0.0, 0.0, 0.0],
        ],
    ]
}

/// The poses a state puts the bodies in.
struct Pose3 {
    /// The cable's top end (the attachment point, `x_L - L p`).
    q: [f64; 3],
    /// The box's centre, `q - R d` (`d`: the attachment offset).
    c: [f64; 3],
    load: [f64; 3],
    r: [[f64; 3]; 3],
    quad: Pose,
}

impl Pose3 {
    /// The poses at `x` with the cable attached at `d` (body) from the box's centre.
    fn of(x: &State, d: &[f64; 3]) -> Self {
        let l = x[idx::L];
        let q = [x[0] - l * x[3], x[1] - l * x[4], x[2] - l * x[5]];
        let r = rotation(&[x[idx::PHI], x[idx::PHI + 1], x[idx::PHI + 2]]);
        let c = std::array::from_fn(|i| q[i] - dot(&r[i], d));
        Pose3 {
            q,
            c,
            load: [x[0], x[1], x[2]],
            r,
            quad: crate::world::pose_of(c, &r),
        }
    }

    /// `R' (w - c)`: a world point in the quadrotor's frame (from the box's centre).
    fn body_frame(&self, w: &[f64; 3]) -> [f64; 3] {
        let d = [w[0] - self.c[0], w[1] - self.c[1], w[2] - self.c[2]];
        std::array::from_fn(|j| (0..3).map(|i| self.r[i][j] * d[i]).sum())
    }
}

/// Rows per plate and sample: the ball, the cable's two ends, the box.
const ROWS_PER_PLATE: usize = 4;

/// The classes of [`Collision::dominating_key`]: three points times six axis normals.
const DOMINATING_KEYS: usize = 3 * 6;

/// `|n' R e_i|` below which the box's body axis `i` lies in a face of normal `n` (a kink of
/// the box's extent along `n`; about 3 degrees).
const ALIGNED: f64 = 0.05;

/// Ranks a face the plan is already beyond by the margin above every other (m).
const BEYOND: f64 = 1e3;

/// A face of a plate that a body is kept beyond: outward normal `n` (an axis), `n' y >= off`
/// outside, and the plan's support point beyond it by `sup` (m; negative: not beyond).
#[derive(Clone, Copy, Debug)]
struct Face {
    n: [f64; 3],
    off: f64,
    sup: f64,
}

impl Face {
    /// The same plane (the support aside).
    fn same(&self, o: &Face) -> bool {
        self.n == o.n && self.off == o.off
    }
}

/// A row that was on in the last linearization stays on until its pair is this much farther
/// than `activation_distance` (m): rows do not switch on and off from step to step at the
/// activation distance.
const HYSTERESIS_M: f64 = 0.1;

/// A tilt or rate row is on where the plan's tilt or rate at its node has reached this
/// fraction of the bound, and stays on down to `STAGE_ROW_OFF` of it (lean rows only): far from
/// their bounds they are inactive rows that every interior-point iteration pays for (420 of
/// paper-fig2's 60 nodes, its only rows once past the tunnel).
const STAGE_ROW_ON: f64 = 0.5;
/// See [`STAGE_ROW_ON`].
const STAGE_ROW_OFF: f64 = 0.4;

/// At the plan's last this many nodes, while the plan has rows on at an earlier node, every
/// tilt and rate row is on (the caller says so: `all_stage` of [`Collision::node_rows`]).
/// There the plan swings most from one RTI step to the next (the route pulls the new last node
/// onto it): a rate row off at one linearization (the rate below half its bound) came back
/// 2.8-7.7 rad/s past its 3 rad/s bound at the next, whose QP then started cold from a barrier
/// of 250-450 and took 16-18 iterations (paper-fig4c every third step from 1.64 s, paper-fig2 at
/// 2.0 s). Over the shipped worlds under constraints (`quadpulley run W --plant model --set
/// mpc.obstacle_method=constraints`), QP iterations in all / the largest step / the steps of 12
/// or more: without 14,839 / 18 / 47; 2 nodes 14,751 / 16 / 42; 3: 14,716 / 17 / 36; 5: 14,727
/// / 16 / 40 (rapier plant, without / 3: 16,150 / 19 / 41 -> 15,958 / 19 / 33). With the last 3
/// nodes' rows on whether or not the plan has others (also past the passages, whose QPs then
/// keep rows where they had none; the rows on the rate's side only): 15,952 / 17 / 36; with
/// other rows counted only if they are the shapes' rows: the same as with any.
pub const STAGE_TAIL_NODES: usize = 3;

/// One linearized distance: the value `d` and the row `g = -dd/dx` (so that `g' dx <= d - m`
/// keeps `d + dd/dx dx >= m`).
struct Lin {
    d: f64,
    g: SVector<f64, NX>,
}

impl Collision {
    /// The constraints of a world, if it asks for any.
    pub fn from_world(w: &World) -> Option<Self> {
        let m = &w.spec.mpc;
        let shapes = m.obstacle_method.constraints();
        let (tilt, rate) = (m.resolved_tilt(), m.resolved_body_rate());
        if !shapes && tilt.is_none() && rate.is_none() {
            return None;
        }
        let vs = &w.spec.vehicle;
        let half = vs.body_size.map(|s| 0.5 * s);
        Some(Collision {
            plate_shapes: w
                .plates
                .iter()
                .map(|p| Cuboid::new(v(p.half_extents())))
                .collect(),
            plate_radius: w
                .plates
                .iter()
                .map(|p| {
                    let h = p.half_extents();
                    dot(&h, &h).sqrt()
                })
                .collect(),
            plates: w.plates.clone(),
            body: Cuboid::new(v(half)),
            body_radius: dot(&half, &half).sqrt(),
            cable_radius: w.spec.cable.radius,
            load: Ball::new(vs.load_radius),
            shapes,
            margin: m.safety_margin,
            activation: m.activation_distance,
            samples: m.constraint_samples,
            tilt_cos: tilt.map(f64::cos),
            rate,
            offset: w.params().attachment_offset,
            lean: true,
        })
    }

    /// Rows of one sample: three bodies against every plate, and the load against the box.
    fn rows_per_sample(&self) -> usize {
        if self.shapes {
            ROWS_PER_PLATE * self.plates.len() + 1
        } else {
            0
        }
    }

    /// The face of plate `pi` that each body of the plan's pose `ps` (at `t`) is kept beyond,
    /// `[ball, cable, box]`: the plate is a box, and a body is clear of it when it is beyond one
    /// of its six faces. Each body takes the face that the route's pose is farthest beyond (the
    /// route is clear, so it is beyond one by the margin), axis-aligned, so that a body sliding
    /// under a plate's edge meets the face it will be under, not a tilted plane through the edge.
    fn corridor_faces(
        &self,
        ps: &Pose3,
        route: &super::Route,
        pi: usize,
        t: f64,
    ) -> [Option<Face>; 3] {
        let plate = &self.plates[pi];
        let c = plate.center(t);
        let h = plate.half_extents();
        let bh = [
            self.body.half_extents.x,
            self.body.half_extents.y,
            self.body.half_extents.z,
        ];
        // the route's pose where each body is along the route: the load's, the cable's middle,
        // the quadrotor's
        let mid: [f64; 3] = std::array::from_fn(|i| 0.5 * (ps.load[i] + ps.q[i]));
        let poses = [
            route.pose_for(&ps.q, 1.0),
            route.pose_for(&mid, 0.5),
            route.pose_for(&ps.load, 0.0),
        ];
        // the plan's own supports along each face's normal (the box rotated)
        let own = |body: Body, a: usize, sg: f64| match body {
            Body::Load => sg * ps.load[a] - self.load.radius,
            Body::Cable => (sg * ps.load[a]).min(sg * ps.q[a]) - self.cable_radius,
            Body::Quadrotor => sg * ps.c[a] - (0..3).map(|j| ps.r[a][j].abs() * bh[j]).sum::<f64>(),
        };
        // the face that both the plan's pose and the route's are farthest beyond, among those
        // the plan is beyond by the margin; if there is none, the face the route is farthest
        // beyond
        let face = |body: Body| {
            let (rh, rq) = poses[body.index()];
            let mut best: Option<(Face, f64)> = None;
            for a in 0..3 {
                for sg in [-1.0, 1.0] {
                    let mut n = [0.0; 3];
                    n[a] = sg;
                    let off = sg * c[a] + h[a];
                    // the route pose is vertical and level: supports in closed form
                    let route_sup = match body {
                        Body::Load => sg * rh[a] - self.load.radius,
                        Body::Cable => (sg * rh[a]).min(sg * rq[a]) - self.cable_radius,
                        Body::Quadrotor => sg * (rq[a] - self.offset[a]) - bh[a],
                    } - off;
                    let plan_sup = own(body, a, sg) - off;
                    // a face the plan is beyond by the margin counts with the route's; near an
                    // edge (within the margin of two faces) or inside, the route's side decides
                    let score = if plan_sup >= self.margin {
                        route_sup.min(plan_sup) + BEYOND
                    } else {
                        route_sup
                    };
                    if best.is_none_or(|b| score > b.1) {
                        best = Some((
                            Face {
                                n,
                                off,
                                sup: plan_sup,
                            },
                            score,
                        ));
                    }
                }
            }
            best.map(|b| b.0)
        };
        [face(Body::Load), face(Body::Cable), face(Body::Quadrotor)]
    }

    /// The corridor rows of one plate: separating planes between the plate and each body of
    /// the route's pose at the sample's progress (`n' y >= c`, `n` from the plate toward the
    /// body, [`Self::corridor_faces`]), and each body of `x` kept on the planes' far side by the
    /// margin through its support points: the ball's lowest point, both ends of the cable, the
    /// box's corner lowest along `n`. Exact for the convex bodies: a body beyond the plane cannot
    /// touch the plate. A body whose support is beyond its face by more than `reach` (per body)
    /// gets no row. Writes up to [`ROWS_PER_PLATE`] linearized rows through `put(slot, Lin)`.
    ///
    /// Rows that other rows imply are left out: the cable's load end where the ball is kept
    /// beyond the same face (the ball is the wider: its row is the stronger one), and the ball
    /// itself when `ball_implied` (a sample whose two nodes keep the ball beyond the same face,
    /// [`Self::node_rows`]).
    #[allow(clippy::too_many_arguments)]
    fn corridor_rows(
        &self,
        x: &State,
        ps: &Pose3,
        faces: &[Option<Face>; 3],
        reach: [f64; 3],
        ball_implied: bool,
        mut put: impl FnMut(usize, Lin),
    ) {
        let l = x[idx::L];
        let p = [x[3], x[4], x[5]];
        let on = |b: usize| faces[b].filter(|f| f.sup <= reach[b]);
        let (ball, cable, boxp) = (on(0), on(1), on(2));
        // f(x) = n' y(x) - c - m >= 0 as the row g = -df/dx, bound f
        let point_row = |n: &[f64; 3], c: f64, y: &[f64; 3], at_quad: bool, extra: f64| {
            let mut g = SVector::<f64, NX>::zeros();
            for i in 0..3 {
                g[i] = -n[i];
                if at_quad {
                    g[idx::P + i] = l * n[i];
                }
            }
            if at_quad {
                g[idx::L] = dot(&p, n);
            }
            Lin {
                d: dot(n, y) - extra - c,
                g,
            }
        };
        if let Some(f) = ball
            && !ball_implied
        {
            put(0, point_row(&f.n, f.off, &ps.load, false, self.load.radius));
        }
        if let Some(f) = cable {
            // the same point and normal as the ball's row, by a smaller radius: implied
            let implied = self.lean
                && ball.is_some_and(|b| b.same(&f))
                && self.load.radius >= self.cable_radius;
            if !implied {
                put(
                    1,
                    point_row(&f.n, f.off, &ps.load, false, self.cable_radius),
                );
            }
            put(2, point_row(&f.n, f.off, &ps.q, true, self.cable_radius));
        }
        if let Some(Face { n, off: c, .. }) = boxp {
            // the corner of the box lowest along n, at the current attitude
            let h = [
                self.body.half_extents.x,
                self.body.half_extents.y,
                self.body.half_extents.z,
            ];
            let mut best = (f64::INFINITY, [0.0; 3]);
            for corner in 0..8 {
                let e = [
                    if corner & 1 == 0 { -h[0] } else { h[0] },
                    if corner & 2 == 0 { -h[1] } else { h[1] },
                    if corner & 4 == 0 { -h[2] } else { h[2] },
                ];
                let we: [f64; 3] = std::array::from_fn(|i| dot(&ps.r[i], &e));
                let proj = dot(&n, &we);
                if proj < best.0 {
                    best = (proj, e);
                }
            }
            let e = best.1;
            let y: [f64; 3] = std::array::from_fn(|i| ps.c[i] + dot(&ps.r[i], &e));
            let mut lin = point_row(&n, c, &y, true, 0.0);
            // the attitude terms at the face's middle along axes in the face (see
            // `Self::support_witness`)
            let nb: [f64; 3] = std::array::from_fn(|j| (0..3).map(|i| ps.r[i][j] * n[i]).sum());
            // (from the attachment point, whose motion the other terms carry)
            let e: [f64; 3] = std::array::from_fn(|i| {
                let along = if nb[i].abs() < ALIGNED { 0.0 } else { e[i] };
                along - self.offset[i]
            });
            let dr = rotation_derivatives(&[x[idx::PHI], x[idx::PHI + 1], x[idx::PHI + 2]]);
            for (a, m) in dr.iter().enumerate() {
                let dw: [f64; 3] = std::array::from_fn(|i| dot(&m[i], &e));
                lin.g[idx::PHI + a] = -dot(&n, &dw);
            }
            put(3, lin);
        }
    }

    /// The class of a corridor row whose row vector depends only on the point it holds and
    /// its face's normal, not on the plate: the load's point (the ball's row and the cable's
    /// load end, `body` 0 and 1), the cable's top end (2) or the box's corner (3), times the
    /// axis and sign of the normal (`g[0..3] = -n`). `None` for a normal off the axes.
    fn dominating_key(body: usize, g: &SVector<f64, NX>) -> Option<usize> {
        let point = [0, 0, 1, 2][body];
        let axis = (0..3).find(|&a| g[a] != 0.0)?;
        if (0..3).any(|a| a != axis && g[a] != 0.0) || g[axis].abs() != 1.0 {
            return None;
        }
        let side = usize::from(g[axis] > 0.0);
        Some(point * 6 + axis * 2 + side)
    }

    /// Whether plate `pi`'s position at the sample `t = t_k + s dt` is the interpolation of its
    /// positions at the two nodes (a plate at rest or at a constant velocity), so that the
    /// sample's faces are too.
    fn interpolates(&self, pi: usize, t_k: f64, t: f64, dt: f64, s: f64) -> bool {
        let p = &self.plates[pi];
        let (a, b, m) = (p.center(t_k), p.center(t_k + dt), p.center(t));
        (0..3).all(|i| ((1.0 - s) * a[i] + s * b[i] - m[i]).abs() <= 1e-9)
    }

    /// Rows per node: the node and its samples, the tilt row, the six rate rows.
    pub fn rows_per_node(&self) -> usize {
        (1 + self.samples) * self.rows_per_sample()
            + usize::from(self.tilt_cos.is_some())
            + if self.rate.is_some() { 6 } else { 0 }
    }

    /// Linearized signed distance of body `b` to plate `pi` at `t`, or `None` when the pair is
    /// beyond the activation distance.
    #[cfg(test)]
    fn body_plate(&self, x: &State, ps: &Pose3, b: Body, pi: usize, t: f64) -> Option<Lin> {
        self.body_plate_within(x, ps, b, pi, t, self.activation)
    }

    /// [`Self::body_plate`] with the pair's reach given (`activation` for the rows).
    fn body_plate_within(
        &self,
        x: &State,
        ps: &Pose3,
        b: Body,
        pi: usize,
        t: f64,
        reach: f64,
    ) -> Option<Lin> {
        let plate = &self.plates[pi];
        let c = plate.center(t);
        let l = x[idx::L];
        // bounding spheres first: no query for a pair that is far apart
        let (center, radius) = match b {
            Body::Quadrotor => (ps.c, self.body_radius),
            Body::Cable => (
                std::array::from_fn(|i| 0.5 * (ps.q[i] + ps.load[i])),
                0.5 * l.abs() + self.cable_radius,
            ),
            Body::Load => (ps.load, self.load.radius),
        };
        let dc = [center[0] - c[0], center[1] - c[1], center[2] - c[2]];
        if dot(&dc, &dc).sqrt() - radius - self.plate_radius[pi] > reach + self.margin {
            return None;
        }
        let pp = Pose::from_translation(v(c));
        let shape = &self.plate_shapes[pi];
        let contact = match b {
            Body::Quadrotor => query::contact(&ps.quad, &self.body, &pp, shape, f64::MAX),
            Body::Cable => {
                let cap = Capsule::new(v(ps.q), v(ps.load), self.cable_radius);
                query::contact(&Pose::IDENTITY, &cap, &pp, shape, f64::MAX)
            }
            Body::Load => query::contact(
                &Pose::from_translation(v(ps.load)),
                &self.load,
                &pp,
                shape,
                f64::MAX,
            ),
        };
        let ct = contact.ok().flatten()?;
        if ct.dist > reach + self.margin {
            return None;
        }
        let n = [ct.normal1.x, ct.normal1.y, ct.normal1.z];
        let w = [ct.point1.x, ct.point1.y, ct.point1.z];
        let mut g = SVector::<f64, NX>::zeros();
        // the witness's motion: dw/dx_L = I always; the quadrotor end carries -(1 - s)(L dp + p dL)
        let s_from_quad = match b {
            Body::Quadrotor => 0.0,
            Body::Cable => {
                let ab = [
                    ps.load[0] - ps.q[0],
                    ps.load[1] - ps.q[1],
                    ps.load[2] - ps.q[2],
                ];
                let aw = [w[0] - ps.q[0], w[1] - ps.q[1], w[2] - ps.q[2]];
                let len2 = dot(&ab, &ab);
                if len2 > 0.0 {
                    (dot(&aw, &ab) / len2).clamp(0.0, 1.0)
                } else {
                    1.0
                }
            }
            Body::Load => 1.0,
        };
        let p = [x[3], x[4], x[5]];
        for i in 0..3 {
            g[i] = n[i];
            g[idx::P + i] = -(1.0 - s_from_quad) * l * n[i];
        }
        g[idx::L] = -(1.0 - s_from_quad) * dot(&p, &n);
        if b == Body::Quadrotor {
            // the witness from the attachment point, whose motion the other terms carry
            let bl = self.support_witness(ps, &n, &w);
            let bl: [f64; 3] = std::array::from_fn(|i| bl[i] - self.offset[i]);
            let dr = rotation_derivatives(&[x[idx::PHI], x[idx::PHI + 1], x[idx::PHI + 2]]);
            for (a, m) in dr.iter().enumerate() {
                let dw: [f64; 3] = std::array::from_fn(|i| dot(&m[i], &bl));
                g[idx::PHI + a] = dot(&n, &dw);
            }
        }
        Some(Lin { d: ct.dist, g })
    }

    /// The box's body-frame witness for the rows' attitude terms: against a plate's face, its
    /// support point toward the normal, with the coordinates along body axes that lie in the face (`|n' R e_i| <
    /// ALIGNED`) set to the face's middle. At such a kink of the box's extent `sum_i h_i |n' R
    /// e_i|` (its minimum over the attitude) parry's witness is any point of the face, often a
    /// corner, whose attitude derivative claims that turning one way shrinks the extent: the
    /// plan then yaws and rolls into the edge of a window. The middle gives the kink's
    /// stationary derivative; off the kink the support point is parry's witness.
    fn support_witness(&self, ps: &Pose3, n: &[f64; 3], w: &[f64; 3]) -> [f64; 3] {
        let nb: [f64; 3] = std::array::from_fn(|j| (0..3).map(|i| ps.r[i][j] * n[i]).sum());
        let wb = ps.body_frame(w);
        // only against a plate's face (the plates are axis-aligned): against its edge or
        // corner the witness is a point of an edge of the box, whose place along the edge is
        // the lever arm of the attitude terms
        if n.iter().all(|c| c.abs() < 1.0 - 1e-9) {
            return wb;
        }
        let h = self.body.half_extents;
        std::array::from_fn(|i| {
            if nb[i].abs() < ALIGNED {
                0.0
            } else if (wb[i] - h[i] * nb[i].signum()).abs() < 1e-6 + 0.5 * h[i] {
                h[i] * nb[i].signum()
            } else {
                wb[i]
            }
        })
    }

    /// Linearized signed distance of the load's ball to the quadrotor's box.
    #[cfg(test)]
    fn load_box(&self, x: &State, ps: &Pose3) -> Option<Lin> {
        self.load_box_within(x, ps, self.activation)
    }

    /// [`Self::load_box`] with the pair's reach given.
    fn load_box_within(&self, x: &State, ps: &Pose3, reach: f64) -> Option<Lin> {
        let l = x[idx::L];
        let off = dot(&self.offset, &self.offset).sqrt();
        if l - off - self.load.radius - self.body_radius > reach + self.margin {
            return None;
        }
        let ct = query::contact(
            &Pose::from_translation(v(ps.load)),
            &self.load,
            &ps.quad,
            &self.body,
            f64::MAX,
        )
        .ok()
        .flatten()?;
        let n = [ct.normal1.x, ct.normal1.y, ct.normal1.z];
        let w2 = [ct.point2.x, ct.point2.y, ct.point2.z];
        // d changes by n' (dw_box - dw_load): x_L cancels, the box's end carries -(L dp + p dL)
        let p = [x[3], x[4], x[5]];
        let mut g = SVector::<f64, NX>::zeros();
        for i in 0..3 {
            g[idx::P + i] = l * n[i];
        }
        g[idx::L] = dot(&p, &n);
        let bl = ps.body_frame(&w2);
        let bl: [f64; 3] = std::array::from_fn(|i| bl[i] - self.offset[i]);
        let dr = rotation_derivatives(&[x[idx::PHI], x[idx::PHI + 1], x[idx::PHI + 2]]);
        for (a, m) in dr.iter().enumerate() {
            let dw: [f64; 3] = std::array::from_fn(|i| dot(&m[i], &bl));
            g[idx::PHI + a] = -dot(&n, &dw);
        }
        Some(Lin { d: ct.dist, g })
    }

    /// The rows of node `k` of `n` at time `t_k`, into `rows`/`d` (length
    /// [`Self::rows_per_node`]; a row that is off gets `d = inf`). `next` holds what the
    /// samples between node `k` and `k + 1` need: `x_{k+1}`, `A_k`, `B_k`, `c_k`, `dt`.
    /// `tube` (robust margins) holds the deviation ellipsoids of nodes `k` and `k + 1` and the
    /// settings: each clearance row is tightened by its back-off. `was_on` says which of the
    /// slots were on at this node's time in the last linearization, for the hysteresis
    /// (`HYSTERESIS_M`, 0.1 m; [`STAGE_ROW_ON`]); empty at the first linearization, which then
    /// puts every tilt and rate row on, as `all_stage` does ([`STAGE_TAIL_NODES`]). Returns the
    /// largest back-off.
    ///
    /// A sample's ball row is left out where both its nodes keep the ball beyond the same face
    /// (the corridor rows): the ball's support `n' x_L - r` is linear in the state, the sample is
    /// `(1 - s) dx_k + s dx_{k+1}` on the linearized dynamics and its back-off is interpolated
    /// alike, so its row is `(1 - s)` times node `k`'s plus `s` times node `k + 1`'s: implied.
    #[allow(clippy::too_many_arguments)]
    pub fn node_rows(
        &self,
        route: Option<&super::Route>,
        t_k: f64,
        k: usize,
        was_on: &[bool],
        all_stage: bool,
        x_k: &State,
        next: Option<(
            &State,
            &SMatrix<f64, NX, NX>,
            &SMatrix<f64, NX, NU>,
            &SVector<f64, NX>,
            f64,
        )>,
        rows: &mut [SVector<f64, NZ>],
        d: &mut [f64],
        tube: Option<(
            &super::robust::Robust,
            &super::robust::StateMatrix,
            Option<&super::robust::StateMatrix>,
        )>,
    ) -> f64 {
        let mut widest: f64 = 0.0;
        for v in d.iter_mut() {
            *v = f64::INFINITY;
        }
        let was = |slot: usize| was_on.get(slot).copied().unwrap_or(false);
        let per = self.rows_per_sample();
        let on_reach = self.activation + self.margin;
        // the ball's faces at the two nodes where the ball's row is on whatever the hysteresis
        // (both nodes carry rows: not node 0, which is the measurement)
        let ends = next.map(|(x1, .., dt)| {
            (
                Pose3::of(x_k, &self.offset),
                Pose3::of(x1, &self.offset),
                t_k + dt,
            )
        });
        let node_ball = |ps: &Pose3, t: f64, pi: usize, r: &super::Route| {
            self.corridor_faces(ps, r, pi, t)[0].filter(|f| f.sup <= on_reach)
        };
        let mut at = 0;
        for j in 0..=self.samples {
            let base = at;
            at += per;
            // the node itself (node 0 is the measurement: nothing to constrain), then samples
            let (xs, s, dtn) = if j == 0 {
                if k == 0 {
                    continue;
                }
                (*x_k, 0.0, None)
            } else {
                let Some((x1, a, b, c, dt)) = next else {
                    continue;
                };
                let s = j as f64 / (self.samples + 1) as f64;
                let xs: State = std::array::from_fn(|i| (1.0 - s) * x_k[i] + s * x1[i]);
                (xs, s, Some((a, b, c, dt)))
            };
            if per == 0 {
                continue;
            }
            let t = t_k + dtn.map_or(0.0, |(.., dt)| s * dt);
            let ps = Pose3::of(&xs, &self.offset);
            // the corridor rows this sample keeps, by the point they hold and the face's
            // normal ([`Self::dominating_key`]): the slot and bound of each
            let mut kept = [None::<(usize, f64)>; DOMINATING_KEYS];
            let lean_faces = self.lean && route.is_some();
            let plate_slots = ROWS_PER_PLATE * self.plates.len();
            let mut put = |slot: usize, lin: Lin| {
                // the deviation's support along the distance's gradient, interpolated between
                // the nodes' ellipsoids for a sample
                let back = tube.map_or(0.0, |(rb, p0, p1)| {
                    let b0 = rb.backoff(p0, &lin.g);
                    match p1 {
                        Some(p1) if s > 0.0 => (1.0 - s) * b0 + s * rb.backoff(p1, &lin.g),
                        _ => b0,
                    }
                });
                widest = widest.max(back);
                let (row, bound) = match dtn {
                    None => {
                        let mut r = SVector::<f64, NZ>::zeros();
                        r.fixed_rows_mut::<NX>(0).copy_from(&lin.g);
                        (r, lin.d - self.margin - back)
                    }
                    Some((a, b, c, _)) => {
                        // g' ((1 - s) I + s A) on dx_k, s g' B on du_k, s g'c moved right
                        let ga = a.tr_mul(&lin.g);
                        let gb = b.tr_mul(&lin.g);
                        let mut r = SVector::<f64, NZ>::zeros();
                        for i in 0..NX {
                            r[i] = (1.0 - s) * lin.g[i] + s * ga[i];
                        }
                        for i in 0..NU {
                            r[NX + i] = s * gb[i];
                        }
                        (r, lin.d - self.margin - back - s * lin.g.dot(c))
                    }
                };
                // two plates whose faces lie on parallel planes with one normal make the same
                // row for the same point, bounds apart: the tighter implies the other (tunnel
                // floors flush with a wall's edge: a fifth of low-tunnel-30cm's rows)
                let key = (lean_faces && slot - base < plate_slots)
                    .then(|| Self::dominating_key((slot - base) % ROWS_PER_PLATE, &lin.g))
                    .flatten();
                if let Some(key) = key {
                    match kept[key] {
                        Some((old, b)) if rows[old] == row => {
                            if bound >= b {
                                return;
                            }
                            d[old] = f64::INFINITY;
                        }
                        _ => {}
                    }
                    kept[key] = Some((slot, bound));
                }
                rows[slot] = row;
                d[slot] = bound;
            };
            let reach = |slots: &[usize]| {
                let slot_on = slots.iter().any(|&q| was(base + q));
                on_reach
                    + if slot_on && self.lean {
                        HYSTERESIS_M
                    } else {
                        0.0
                    }
            };
            match route {
                Some(r) => {
                    // the faces the route's poses are beyond
                    for pi in 0..self.plates.len() {
                        let q = ROWS_PER_PLATE * pi;
                        let faces = self.corridor_faces(&ps, r, pi, t);
                        let reach = [reach(&[q]), reach(&[q + 1, q + 2]), reach(&[q + 3])];
                        // a sample between two nodes that keep the ball beyond its face
                        let implied = self.lean
                            && j > 0
                            && k > 0
                            && faces[0].is_some_and(|f| {
                                f.sup <= reach[0]
                                    && ends.as_ref().is_some_and(|(p0, p1, t1)| {
                                        self.interpolates(pi, t_k, t, t1 - t_k, s)
                                            && node_ball(p0, t_k, pi, r).is_some_and(|a| a.same(&f))
                                            && node_ball(p1, *t1, pi, r).is_some_and(|b| b.same(&f))
                                    })
                            });
                        self.corridor_rows(&xs, &ps, &faces, reach, implied, |slot, lin| {
                            put(base + q + slot, lin)
                        });
                    }
                }
                None => {
                    // TrajOpt's linearization at the plan itself
                    for pi in 0..self.plates.len() {
                        for body in Body::ALL {
                            let slot = base + ROWS_PER_PLATE * pi + body.index();
                            let reach = reach(&[ROWS_PER_PLATE * pi + body.index()]) - self.margin;
                            if let Some(lin) = self.body_plate_within(&xs, &ps, body, pi, t, reach)
                            {
                                put(slot, lin);
                            }
                        }
                    }
                }
            }
            let q = ROWS_PER_PLATE * self.plates.len();
            if let Some(lin) = self.load_box_within(&xs, &ps, reach(&[q]) - self.margin) {
                put(base + q, lin);
            }
        }
        if k == 0 {
            return widest;
        }
        // the tilt and rate rows near their bounds only, as the pairs within the activation
        // distance; all of them at the first linearization, which has no rows to go by
        let near = |slot: usize, value: f64, bound: f64| {
            !self.lean
                || was_on.is_empty()
                || all_stage
                || value
                    >= bound
                        * if was(slot) {
                            STAGE_ROW_OFF
                        } else {
                            STAGE_ROW_ON
                        }
        };
        if let Some(ct) = self.tilt_cos {
            // cos r cos p + d(cos r cos p) >= cos tilt_max
            let (sr, cr) = x_k[idx::PHI].sin_cos();
            let (sp, cp) = x_k[idx::PHI + 1].sin_cos();
            if near(at, (cr * cp).clamp(-1.0, 1.0).acos(), ct.acos()) {
                let mut r = SVector::<f64, NZ>::zeros();
                r[idx::PHI] = sr * cp;
                r[idx::PHI + 1] = cr * sp;
                rows[at] = r;
                d[at] = cr * cp - ct;
            }
            at += 1;
        }
        if let Some(max) = self.rate {
            for i in 0..3 {
                let w = x_k[idx::BODY_RATES + i];
                for (sign, slot) in [(1.0, at + 2 * i), (-1.0, at + 2 * i + 1)] {
                    if near(slot, sign * w, max) {
                        let mut r = SVector::<f64, NZ>::zeros();
                        r[idx::BODY_RATES + i] = sign;
                        rows[slot] = r;
                        d[slot] = max - sign * w;
                    }
                }
            }
        }
        widest
    }

    /// The true signed distances at a state (the rows' `d` before linearization): smallest over
    /// the plates per body (box, cable, load) at `t`, and the load to the box.
    pub fn distances(&self, t: f64, x: &State) -> [f64; 4] {
        let ps = Pose3::of(x, &self.offset);
        let mut out = [f64::INFINITY; 4];
        for pi in 0..self.plates.len() {
            for (b, o) in Body::ALL.into_iter().zip(out.iter_mut()) {
                if let Some(l) = self.body_plate_within(x, &ps, b, pi, t, f64::INFINITY) {
                    *o = o.min(l.d);
                }
            }
        }
        if let Some(l) = self.load_box_within(x, &ps, f64::INFINITY) {
            out[3] = l.d;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::hanging_state;

    fn world(method: &str) -> World {
        World::from_str(
            &format!(
                "name = \"t\"\n[mpc]\nobstacle_method = \"{method}\"\nactivation_distance = 10.0\n[[obstacles.plates]]\nname = \"c\"\nnormal = \"z\"\nat = 1.8\nx = [2.0, 4.0]\ny = [-0.5, 0.5]\n[[obstacles.plates]]\nname = \"w\"\nnormal = \"x\"\nat = 3.0\ny = [-1.0, 1.0]\nz = [0.0, 1.0]\nthickness = 0.05\n"
            ),
            "t",
        )
        .unwrap()
    }

    #[test]
    fn rotation_derivatives_match_finite_differences() {
        let phi = [0.3, -0.7, 1.1];
        let d = rotation_derivatives(&phi);
        for a in 0..3 {
            let (mut p1, mut p2) = (phi, phi);
            p1[a] += 1e-6;
            p2[a] -= 1e-6;
            let (r1, r2) = (rotation(&p1), rotation(&p2));
            for i in 0..3 {
                for j in 0..3 {
                    let fd = (r1[i][j] - r2[i][j]) / 2e-6;
                    assert!((fd - d[a][i][j]).abs() < 1e-8, "{a} {i} {j}");
                }
            }
        }
    }

    /// A tilted, swinging state near both plates.
    fn state() -> State {
        let mut x = hanging_state([2.6, 0.1, 1.2], 0.45);
        let p = [0.3f64, -0.2, -0.93];
        let n = dot(&p, &p).sqrt();
        for i in 0..3 {
            x[3 + i] = p[i] / n;
        }
        x[idx::PHI] = 0.2;
        x[idx::PHI + 1] = -0.35;
        x[idx::PHI + 2] = 0.4;
        x
    }

    #[test]
    fn distance_gradients_match_finite_differences_of_parry() {
        let w = world("constraints");
        let mut c = Collision::from_world(&w).unwrap();
        distance_gradients_match(&c);
        // the cable attached off the box's centre (mpc.attachment_offset)
        c.offset = [0.03, -0.02, -0.05];
        distance_gradients_match(&c);
    }

    fn distance_gradients_match(c: &Collision) {
        let x = state();
        let ps = Pose3::of(&x, &c.offset);
        let mut checked = 0;
        for pi in 0..2 {
            for b in Body::ALL {
                let lin = c.body_plate(&x, &ps, b, pi, 0.0).unwrap();
                for j in [
                    0,
                    1,
                    2,
                    3,
                    4,
                    5,
                    idx::PHI,
                    idx::PHI + 1,
                    idx::PHI + 2,
                    idx::L,
                ] {
                    let (mut xp, mut xm) = (x, x);
                    xp[j] += 1e-6;
                    xm[j] -= 1e-6;
                    let dp = c
                        .body_plate(&xp, &Pose3::of(&xp, &c.offset), b, pi, 0.0)
                        .unwrap()
                        .d;
                    let dm = c
                        .body_plate(&xm, &Pose3::of(&xm, &c.offset), b, pi, 0.0)
                        .unwrap()
                        .d;
                    let fd = (dp - dm) / 2e-6;
                    assert!(
                        (fd + lin.g[j]).abs() < 1e-5,
                        "plate {pi} body {b:?} state {j}: fd {fd} vs {}",
                        lin.g[j]
                    );
                    checked += 1;
                }
            }
        }
        let lin = c.load_box(&x, &ps).unwrap();
        for j in [0, 3, 4, 5, idx::PHI, idx::PHI + 1, idx::PHI + 2, idx::L] {
            let (mut xp, mut xm) = (x, x);
            xp[j] += 1e-6;
            xm[j] -= 1e-6;
            let fd = (c.load_box(&xp, &Pose3::of(&xp, &c.offset)).unwrap().d
                - c.load_box(&xm, &Pose3::of(&xm, &c.offset)).unwrap().d)
                / 2e-6;
            assert!(
                (fd + lin.g[j]).abs() < 1e-5,
                "self {j}: fd {fd} vs {}",
                -lin.g[j]
            );
        }
        assert_eq!(checked, 60);
    }

    #[test]
    fn the_box_hangs_above_the_attachment_point_by_the_offset() {
        // the box's centre 5 cm above the cable's top end: the load's ball 5 cm farther from
        // the box, and the box 5 cm nearer the ceiling `c` above it
        let w = world("constraints");
        let mut c = Collision::from_world(&w).unwrap();
        let x = hanging_state([0.0, 0.0, 1.5], 0.5);
        let d0 = c.distances(0.0, &x);
        c.offset = [0.0, 0.0, -0.05];
        let d1 = c.distances(0.0, &x);
        assert!((d1[3] - d0[3] - 0.05).abs() < 1e-9, "{d0:?} {d1:?}");
        let x = hanging_state([3.0, 0.0, 1.2], 0.4);
        c.offset = [0.0; 3];
        let q0 = c.distances(0.0, &x)[0];
        c.offset = [0.0, 0.0, -0.05];
        let q1 = c.distances(0.0, &x)[0];
        assert!((q0 - q1 - 0.05).abs() < 1e-9, "{q0} {q1}");
    }

    #[test]
    fn load_to_box_distance_by_hand() {
        // level box 0.4 x 0.4 x 0.1 at z = 2, ball r = 0.05 straight below at 2 - L
        let w = world("constraints");
        let c = Collision::from_world(&w).unwrap();
        for (l, want) in [(0.1, 0.0), (0.101, 0.001), (0.5, 0.4)] {
            let x = hanging_state([0.0, 0.0, 2.0 - l], l);
            let d = c.distances(0.0, &x)[3];
            assert!((d - want).abs() < 1e-9, "L = {l}: {d} vs {want}");
        }
    }

    #[test]
    fn row_counts_and_off_rows() {
        let w = world("potential");
        assert!(Collision::from_world(&w).is_none());
        let c = Collision::from_world(&world("both")).unwrap();
        // the shapes' rows at the node and its samples, then the default tilt row and the six
        // body-rate rows of the constrained methods
        assert_eq!(c.rows_per_node(), (1 + c.samples) * (4 * 2 + 1) + 1 + 6);
        // the bounds of node k's rows at the default state (infinite where off)
        let bounds = |k: usize| {
            let mut rows = vec![SVector::<f64, NZ>::zeros(); c.rows_per_node()];
            let mut d = vec![0.0; c.rows_per_node()];
            let x = state();
            c.node_rows(None, 0.0, k, &[], false, &x, None, &mut rows, &mut d, None);
            d
        };
        // node 0 without a next node: nothing to constrain
        assert!(bounds(0).iter().all(|v| v.is_infinite()));
        let d = bounds(3);
        // 7 rows of the shapes, and the tilt row and the six rate rows
        assert_eq!(d.iter().filter(|v| v.is_finite()).count(), 7 + 7);
    }

    /// paper-fig2 under constraints: its route and rows, and two consecutive nodes on the route
    /// inside the tunnel, a little off it, with made-up dynamics (the implication holds for any).
    fn tunnel_nodes() -> Nodes {
        nodes_at(&fig2_constrained(), 4.0)
    }

    /// The default world (paper-fig2) under constraints.
    fn fig2_constrained() -> World {
        World::from_str(
            &crate::world::DEFAULT_WORLD
                .replace("[mpc]\n", "[mpc]\nobstacle_method = \"constraints\"\n"),
            "paper-fig2",
        )
        .unwrap()
    }

    /// An OCP, two consecutive states and the dynamics `A`, `B`, `c` between them.
    type Nodes = (
        crate::ocp::Ocp,
        State,
        State,
        SMatrix<f64, NX, NX>,
        SMatrix<f64, NX, NU>,
        SVector<f64, NX>,
    );

    /// Two consecutive nodes of `w`'s route from `t`, a little off it, with made-up dynamics.
    fn nodes_at(w: &World, t: f64) -> Nodes {
        let ocp = crate::ocp::Ocp::from_world(w);
        let r = ocp.route.as_ref().expect("the world has a route");
        let dt = ocp.dt;
        let mut x0 = r.state_at(t);
        let mut x1 = r.state_at(t + dt);
        x0[2] += 0.03;
        x1[0] += 0.02;
        x1[idx::PHI] += 0.05;
        let a = SMatrix::<f64, NX, NX>::from_fn(|i, j| {
            if i == j {
                1.0
            } else {
                0.01 * ((i * 7 + j * 3) % 5) as f64 - 0.02
            }
        });
        let b = SMatrix::<f64, NX, NU>::from_fn(|i, j| 0.02 * ((i + 2 * j) % 3) as f64 - 0.01);
        let c = SVector::<f64, NX>::from_fn(|i, _| 1e-3 * (i as f64 - 9.5));
        (ocp, x0, x1, a, b, c)
    }

    /// Whether a row kept among `slots` is `row` with a bound no larger than `bound`: it
    /// implies `row' w <= bound`.
    fn implied_by_kept(
        rows: &[SVector<f64, NZ>],
        d: &[f64],
        slots: std::ops::Range<usize>,
        row: &SVector<f64, NZ>,
        bound: f64,
    ) -> bool {
        slots
            .into_iter()
            .any(|q| d[q].is_finite() && rows[q] == *row && d[q] <= bound)
    }

    /// Every row the lean set leaves out of the full one is implied by rows it keeps: the
    /// cable's load end by the ball's row, a sample's ball row by its nodes' (through the
    /// dynamics), and a plate's row by another plate's identical row with a tighter bound
    /// (`kinds` of each found: `[sample ball, cable end, other plate]`).
    fn lean_rows_implied(w: &World, t: f64) -> [usize; 3] {
        let (ocp, x0, x1, a, b, c) = nodes_at(w, t);
        let lean = ocp.collision.clone().unwrap();
        assert!(lean.lean);
        let mut full = lean.clone();
        full.lean = false;
        let route = ocp.route.as_ref();
        let dt = ocp.dt;
        let per = lean.rows_per_node();
        let rows_of = |col: &Collision, k: usize, x: &State, next: bool, t: f64| {
            let mut rows = vec![SVector::<f64, NZ>::zeros(); per];
            let mut d = vec![0.0; per];
            let nx = next.then_some((&x1, &a, &b, &c, dt));
            col.node_rows(route, t, k, &[], false, x, nx, &mut rows, &mut d, None);
            (rows, d)
        };
        let (lr, ld) = rows_of(&lean, 5, &x0, true, t);
        let (fr, fd) = rows_of(&full, 5, &x0, true, t);
        // node k + 1's own rows (its samples need a next node, which does not matter here)
        let (nr, nd) = rows_of(&full, 6, &x1, false, t + dt);
        let (lnr, lnd) = rows_of(&lean, 6, &x1, false, t + dt);
        let sample = lean.rows_per_sample();
        let plates = lean.plates.len();
        let mut left_out = [0; 3];
        for slot in 0..per {
            if ld[slot].is_finite() {
                // what is kept is the row as it was
                assert_eq!(ld[slot], fd[slot], "slot {slot}");
                assert_eq!(lr[slot], fr[slot], "slot {slot}");
                continue;
            }
            // (the bounds' rows after the shapes' have their own test)
            if !fd[slot].is_finite() || slot >= (1 + lean.samples) * lean.rows_per_sample() {
                continue;
            }
            let (j, q) = (slot / sample, slot % sample);
            assert!(
                q < ROWS_PER_PLATE * plates,
                "only plate rows are left out here: slot {slot}"
            );
            if q % ROWS_PER_PLATE == 1 {
                // the cable's load end: the ball's row of the same sample, with room to spare
                let ball = slot - 1;
                if fd[ball].is_finite() && fr[slot] == fr[ball] && fd[slot] >= fd[ball] {
                    left_out[1] += 1;
                    continue;
                }
            }
            let block = j * sample..j * sample + ROWS_PER_PLATE * plates;
            if implied_by_kept(&lr, &ld, block, &fr[slot], fd[slot]) {
                left_out[2] += 1;
                continue;
            }
            match q % ROWS_PER_PLATE {
                0 => {
                    // a sample's ball row: (1 - s) node k's + s node k + 1's through the dynamics
                    assert!(j > 0);
                    let s = j as f64 / (lean.samples + 1) as f64;
                    let (gk, dk) = (fr[q], fd[q]);
                    let (gn, dn) = (nr[q], nd[q]);
                    assert!(
                        dk.is_finite() && dn.is_finite(),
                        "both nodes keep the ball's row"
                    );
                    // both nodes' rows are kept by the lean set too, or implied by one it keeps
                    let node = 0..ROWS_PER_PLATE * plates;
                    assert!(implied_by_kept(&lr, &ld, node.clone(), &gk, dk));
                    assert!(implied_by_kept(&lnr, &lnd, node, &gn, dn));
                    let gnx = gn.fixed_rows::<NX>(0).into_owned();
                    let mut want = (1.0 - s) * gk;
                    let ga = a.tr_mul(&gnx);
                    let gb = b.tr_mul(&gnx);
                    for i in 0..NX {
                        want[i] += s * ga[i];
                    }
                    for i in 0..NU {
                        want[NX + i] += s * gb[i];
                    }
                    let bound = (1.0 - s) * dk + s * (dn - gnx.dot(&c));
                    assert!(
                        (fr[slot] - want).amax() < 1e-12,
                        "slot {slot}: row {} vs {} (node {})",
                        fr[slot].transpose(),
                        want.transpose(),
                        gk.transpose()
                    );
                    assert!(
                        (fd[slot] - bound).abs() < 1e-12,
                        "slot {slot}: {} vs {bound}",
                        fd[slot]
                    );
                    left_out[0] += 1;
                }
                other => panic!("slot {slot} (body row {other}) left out"),
            }
        }
        left_out
    }

    #[test]
    fn every_row_the_lean_rows_leave_out_is_implied_by_rows_they_keep() {
        let fig2 = lean_rows_implied(&fig2_constrained(), 4.0);
        assert!(fig2[0] > 0 && fig2[1] > 0, "{fig2:?}");
        // a tunnel whose floor and ceiling are flush with the edges of the wall it pierces:
        // each face is two plates', and one of each pair of rows is left out
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/worlds/low-tunnel-30cm.toml"
        ))
        .unwrap()
        .replace(
            "[mpc.bounds]",
            "[mpc]\nobstacle_method = \"constraints\"\n[mpc.bounds]",
        );
        let w = World::from_str(&text, "low-tunnel-30cm").unwrap();
        // inside the tunnel, at the wall
        let r = crate::ocp::Ocp::from_world(&w).route.unwrap();
        let t = (0..400)
            .map(|i| i as f64 * 0.02)
            .find(|&t| r.state_at(t)[0] >= 3.0)
            .expect("the route reaches the wall");
        let low = lean_rows_implied(&w, t);
        assert!(low[2] > 0, "{low:?}");
    }

    /// The tilt and rate rows of node 3 (`[tilt, +wx, -wx, +wy, -wy, +wz, -wz]`, finite where
    /// on) at a state, with the slots that were on.
    fn stage_rows(c: &Collision, x: &State, was_on: Option<bool>) -> Vec<bool> {
        stage_rows_of(c, x, was_on, false)
    }

    fn stage_rows_of(c: &Collision, x: &State, was_on: Option<bool>, all: bool) -> Vec<bool> {
        let per = c.rows_per_node();
        let was = was_on.map_or(Vec::new(), |on| vec![on; per]);
        let (_, d) = node3_rows(c, x, &was, all);
        d[per - 7..].iter().map(|v| v.is_finite()).collect()
    }

    /// Node 3's rows and bounds at a state without a route, sample or tube.
    fn node3_rows(
        c: &Collision,
        x: &State,
        was: &[bool],
        all: bool,
    ) -> (Vec<SVector<f64, NZ>>, Vec<f64>) {
        let per = c.rows_per_node();
        let mut rows = vec![SVector::<f64, NZ>::zeros(); per];
        let mut d = vec![0.0; per];
        c.node_rows(None, 0.0, 3, was, all, x, None, &mut rows, &mut d, None);
        (rows, d)
    }

    #[test]
    fn the_tilt_and_rate_rows_are_on_near_their_bounds_only() {
        let c = Collision::from_world(&world("constraints")).unwrap();
        let (tilt, rate) = (c.tilt_cos.unwrap().acos(), c.rate.unwrap());
        let level = |roll: f64, w: [f64; 3]| {
            let mut x = state();
            x[idx::PHI] = roll;
            x[idx::PHI + 1] = 0.0;
            x[idx::BODY_RATES..idx::BODY_RATES + 3].copy_from_slice(&w);
            x
        };
        // far from both bounds: off, unless this is the first linearization or all are kept
        let calm = level(0.1 * tilt, [0.1 * rate, -0.2 * rate, 0.0]);
        assert_eq!(stage_rows(&c, &calm, Some(false)), [false; 7]);
        assert_eq!(stage_rows(&c, &calm, Some(true)), [false; 7]);
        assert_eq!(stage_rows(&c, &calm, None), [true; 7]);
        assert_eq!(stage_rows_of(&c, &calm, Some(false), true), [true; 7]);
        let mut full = c.clone();
        full.lean = false;
        assert_eq!(stage_rows(&full, &calm, Some(false)), [true; 7]);
        // past STAGE_ROW_ON of the bound: on, on the side the rate is on only
        let near = level(0.6 * tilt, [0.6 * rate, -0.7 * rate, 0.2 * rate]);
        let want = [true, true, false, false, true, false, false];
        assert_eq!(stage_rows(&c, &near, Some(false)), want);
        // between STAGE_ROW_OFF and STAGE_ROW_ON: on only if it was on (the hysteresis)
        let band = level(0.45 * tilt, [0.45 * rate, -0.45 * rate, 0.35 * rate]);
        assert_eq!(stage_rows(&c, &band, Some(false)), [false; 7]);
        let want = [true, true, false, false, true, false, false];
        assert_eq!(stage_rows(&c, &band, Some(true)), want);
        // and the rows that are on are the same rows the full set has
        let per = c.rows_per_node();
        let (r1, d1) = node3_rows(&c, &near, &vec![false; per], false);
        let (r2, d2) = node3_rows(&full, &near, &vec![false; per], false);
        for i in per - 7..per {
            if d1[i].is_finite() {
                assert_eq!((r1[i], d1[i]), (r2[i], d2[i]), "slot {i}");
            }
        }
    }

    #[test]
    fn a_row_that_was_on_stays_on_a_little_beyond_the_activation_distance() {
        let (ocp, x0, x1, a, b, c) = tunnel_nodes();
        let mut col = ocp.collision.clone().unwrap();
        // an activation distance that cuts through the pairs of this pose
        col.activation = 0.3;
        let per = col.rows_per_node();
        let rows_of = |col: &Collision, was_on: &[bool]| {
            let mut rows = vec![SVector::<f64, NZ>::zeros(); per];
            let mut d = vec![0.0; per];
            let next = Some((&x1, &a, &b, &c, ocp.dt));
            col.node_rows(
                ocp.route.as_ref(),
                4.0,
                5,
                was_on,
                false,
                &x0,
                next,
                &mut rows,
                &mut d,
                None,
            );
            d
        };
        // nothing on before (not the first linearization, which puts the tilt and rate rows on)
        let cold = rows_of(&col, &vec![false; per]);
        let warm = rows_of(&col, &vec![true; per]);
        let mut kept = 0;
        for slot in 0..per {
            if cold[slot].is_finite() {
                assert_eq!(cold[slot], warm[slot], "slot {slot}");
            } else if warm[slot].is_finite() {
                kept += 1;
            }
        }
        assert!(kept > 0, "some rows within the hysteresis band");
        // and nothing farther: with a band as wide again, more rows
        col.activation = 0.3 + HYSTERESIS_M;
        let wider = rows_of(&col, &vec![false; per]);
        let (n_warm, n_wider) = (
            warm.iter().filter(|v| v.is_finite()).count(),
            wider.iter().filter(|v| v.is_finite()).count(),
        );
        assert!(n_warm <= n_wider, "{n_warm} {n_wider}");
    }
}
