//! A coarse route through the free space: the constrained planner's way out of bad homotopies.
//!
//! From the hover guess the first plans of a local method cut through the plates before any
//! constraint sees them, and the signed distance of a cable across a thin plate then points
//! the wrong way (out of the tunnel rather than along it). So the constrained planner starts
//! from, and extends its horizon along, a route found before the flight, a sequence of the
//! system's vertical, level poses (load position `x, y, z`, cable length `L`, the level box
//! above the load), each with the load's ball, the vertical cable and the box at least the
//! margin plus half a sample spacing from every plate:
//!
//! 1. **The line** (tried first): the load on the straight line from its start to its goal in
//!    `x, y`, with its height `z_L` and the cable length `L` chosen by dynamic programming over
//!    a grid (2.5 cm in `z_L`, 5 cm in `L`, a sample every 2 cm along the line). The cost is the
//!    vertical travel of the load and of the quadrotor and the areas between their paths and
//!    their straight lines: through a tunnel the DP shortens the cable and lifts the load; where
//!    no gap fits the system it goes over.
//! 2. **The search**, where the line has no way: weighted A* over a lattice of poses (10 cm in `x, y, z`
//!    around the start and goal, 20 cm in `L`; 26 neighbours in space, one step in `L`), each
//!    pose clear by the margin plus half the lattice spacing, then shortcut (string pulling,
//!    each straight piece checked every centimetre) and resampled every 2 cm or less. A graph
//!    search rather than a sampling planner: it is complete on its lattice, so "no route" is a
//!    statement about the lattice, not about luck, and it is deterministic.
//! 3. **The fine line**, where neither has a way (a gap a few centimetres taller than the
//!    system's stack): the line on a 1 cm grid (`LineGrid::FINE`).
//!
//! Moving plates are taken where they are when the flight gets there at a nominal speed
//! (2 m/s along the route); a line route is then planned again on its own clock's times. No
//! route: the planner holds a hover at the start ([`crate::ocp::Ocp`]).
//!
//! The route is timed by its clock ([`Route::state_at`]: a cruise with a smooth start and stop,
//! slowed where the route meets a plate) and gives the plan its initial guess, the new last
//! node after each shift, the faces of the constraint rows and, under `mpc.reference =
//! "route"`, the cost's reference ([`crate::ocp::Ocp::reference`]); the dynamics and the
//! constraints decide the plan.

use crate::model::{State, idx};
use crate::world::{Plate, World};
use serde::Serialize;
use std::collections::BinaryHeap;
use std::time::Instant;

/// Grid steps and limits.
/// The line's grid: steps in `z_L` and `L` (m) and how many of each one sample may move.
#[derive(Clone, Copy)]
struct LineGrid {
    dz: f64,
    dl: f64,
    dz_steps: i64,
    dl_steps: i64,
}

impl LineGrid {
    /// The first try: 2.5 cm in `z_L`, 5 cm in `L`, poses clear by the margin plus half the
    /// sample spacing plus 5 mm.
    const COARSE: LineGrid = LineGrid {
        dz: 0.025,
        dl: 0.05,
        dz_steps: 2,
        dl_steps: 1,
    };
    /// Where neither the coarse line nor the search has a way (a tunnel a few centimetres
    /// taller than the system's stack): 1 cm in both, poses clear by the margin plus
    /// [`FINE_PAD_M`], the bodies grown horizontally by half the sample spacing (a body moving
    /// vertically by at most 2 cm between samples cannot skip a plate thicker than 2 cm
    /// less twice the margin).
    const FINE: LineGrid = LineGrid {
        dz: 0.01,
        dl: 0.01,
        dz_steps: 2,
        dl_steps: 3,
    };
}

/// The fine line's clearance beyond the margin (m).
const FINE_PAD_M: f64 = 0.002;
const SPACING: f64 = 0.02;
const MAX_SAMPLES: usize = 2_000;
/// The speed at which the route expects the flight along the line, for moving plates (m/s):
/// the MPC's flights of the shipped worlds cross their 6 m in about 3 s.
const NOMINAL_SPEED: f64 = 2.0;
/// The search's lattice spacing in `x, y, z` and in `L` (m).
const LATTICE: f64 = 0.1;
const LATTICE_L: f64 = 0.2;
/// Weight of the heuristic (weighted A*: a route at most this factor longer than the
/// lattice's shortest, found in far fewer expansions; string pulling shortens it again).
const GREED: f64 = 1.5;
/// How far the lattice reaches beyond the start and goal: sideways, below, above (m).
const REACH_XY: f64 = 2.0;
const REACH_DOWN: f64 = 1.0;
const REACH_UP: f64 = 1.5;
/// Bounds of the search: lattice cells and node expansions.
const MAX_CELLS: usize = 2_000_000;
const MAX_EXPANSIONS: usize = 600_000;
/// Spacing of the clearance checks along a shortcut (m).
const CHECK_STEP: f64 = 0.01;

/// How the route was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RouteMethod {
    /// The dynamic programme on the start-goal line.
    Line,
    /// The lattice search in 3-D.
    Search,
    /// Neither found one.
    None,
}

/// What the planning before the flight found (`report.json` `planner.route`).
#[derive(Clone, Debug, Serialize)]
pub struct RouteReport {
    /// Whether a route was found.
    pub found: bool,
    /// Which method found it.
    pub method: RouteMethod,
    /// Wall time of the planning, both methods (ms).
    pub planning_ms: f64,
    /// Length of the load's path (m; 0 without a route).
    pub length_m: f64,
    /// Number of poses (samples) of the route.
    pub poses: usize,
    /// Why there is none, in the user's words.
    pub reason: Option<String>,
    /// Lattice cells and node expansions of the search (0 where it did not run).
    pub search_cells: usize,
    /// Node expansions of the search.
    pub search_expansions: usize,
}

/// The gap between two plates that is tightest against what the system needs to pass it.
#[derive(Clone, Debug, PartialEq)]
pub struct Opening {
    /// Free distance between the two plates' facing faces (m).
    pub gap_m: f64,
    /// What the system needs across it, with the margin on both sides (m).
    pub need_m: f64,
    /// Whether the gap is a height (plates apart in `z`) rather than a width.
    pub vertical: bool,
    /// The two plates.
    pub between: [String; 2],
}

impl Opening {
    /// "the tightest opening is ..., the system needs ...", in the user's words.
    pub fn sentence(&self) -> String {
        let what = if self.vertical {
            "the box, the shortest cable and the load's ball one above the other"
        } else {
            "the box's width"
        };
        format!(
            "the tightest opening is {:.3} m {} between `{}` and `{}`, and the system needs {:.3} m ({what}, with the margin on both sides)",
            self.gap_m,
            if self.vertical { "tall" } else { "wide" },
            self.between[0],
            self.between[1],
            self.need_m
        )
    }
}

/// Of every two plates (where they are at the start) that face each other across a gap along
/// one axis and overlap along the other two, the gap that falls shortest of what the system
/// needs across it: in `z` the stack of box, shortest cable and ball (`h/2 + L_min + r`), across
/// `x` or `y` the box's narrower side, each with the margin twice. `None` where every gap is wide
/// enough: then the plates block the way some other way, and no opening is named.
pub fn tightest_opening(w: &World) -> Option<Opening> {
    let vs = &w.spec.vehicle;
    let m = w.spec.mpc.planning_margin();
    let stack = 0.5 * vs.body_size[2] + Route::shortest_cable(w) + vs.load_radius + 2.0 * m;
    let width = vs.body_size[0].min(vs.body_size[1]) + 2.0 * m;
    let boxes: Vec<([f64; 3], [f64; 3])> = w
        .plates
        .iter()
        .map(|p| {
            let (c, h) = (p.center(0.0), p.half_extents());
            (
                std::array::from_fn(|i| c[i] - h[i]),
                std::array::from_fn(|i| c[i] + h[i]),
            )
        })
        .collect();
    let mut best: Option<Opening> = None;
    for a in 0..boxes.len() {
        for b in a + 1..boxes.len() {
            let ((alo, ahi), (blo, bhi)) = (boxes[a], boxes[b]);
            for ax in 0..3 {
                let gap = (blo[ax] - ahi[ax]).max(alo[ax] - bhi[ax]);
                let facing = (0..3)
                    .filter(|&i| i != ax)
                    .all(|i| ahi[i].min(bhi[i]) - alo[i].max(blo[i]) > 0.0);
                if gap <= 0.0 || !facing {
                    continue;
                }
                let need = if ax == 2 { stack } else { width };
                if gap >= need {
                    continue;
                }
                let worse = best
                    .as_ref()
                    .is_none_or(|o| gap - need < o.gap_m - o.need_m);
                if worse {
                    best = Some(Opening {
                        gap_m: gap,
                        need_m: need,
                        vertical: ax == 2,
                        between: [w.plates[a].name.clone(), w.plates[b].name.clone()],
                    });
                }
            }
        }
    }
    best
}

/// Cruise speed of the route's clock (m/s of the clock's distance).
const CRUISE: f64 = 1.0;
/// Cruise speed the clock may take to end the pass before the flight does (m/s).
const CRUISE_MAX: f64 = 2.0;
/// Duration of the clock's smooth start and stop (s).
const RAMP_S: f64 = 1.2;
/// Time the pass leaves at the end of the flight to settle at the goal (s).
const SETTLE_S: f64 = 2.0;

/// Clearance below which the route's clock slows down where it meets a plate (m).
const NEAR_M: f64 = 0.15;
/// Change of the clearance along the route (per metre) at which the clock slows down fully.
const MEETING: f64 = 0.5;
/// Distance before and after a meeting over which the clock is slowed (m of progress).
const MEETING_REACH: f64 = 0.2;
/// Clearance beyond the margin that the shortcut keeps (m): room for the tracking error and
/// the tilt, where a straight piece hugging an edge by the margin would leave none.
const SHORTCUT_BUFFER_M: f64 = 0.04;

/// A pose of the route: load position and cable length.
pub type Pose = [f64; 4];

/// A route: the system's poses at samples along it.
#[derive(Clone, Debug)]
pub struct Route {
    /// The line's start and direction in `x, y` (line routes: progress is along them).
    line: Option<([f64; 2], [f64; 2])>,
    /// The shortcut polyline's corners (search routes) and their arc lengths.
    corners: Vec<Pose>,
    corner_s: Vec<f64>,
    /// Arc length (m): along the line in `x, y`, or of the polyline in `(x, y, z, L)`.
    length: f64,
    /// Poses at samples evenly spaced in arc length, `i * length / (n - 1)`.
    pub points: Vec<Pose>,
    /// Duration of the route's clock (s).
    pub duration: f64,
    /// The clock's cruise speed (m/s of its distance).
    cruise: f64,
    /// Whether a line route is on the coarse grid (else the fine).
    coarse: bool,
    /// The clock's distance at each point: cumulative `(x, y, z, L)` distance between the
    /// points, so that the clock slows where the route climbs or reels (a line route's own
    /// progress is along `x, y` only).
    clock: Vec<f64>,
    /// How it was found.
    pub method: RouteMethod,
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
    /// Every body's horizontal half extents grown by this (m): the fine line's way of covering
    /// the motion between its samples without a vertical pad.
    pad_xy: f64,
    /// The box's centre from the cable's top end (m): `-mpc.attachment_offset` (level).
    box_from_top: [f64; 3],
}

impl Shapes<'_> {
    /// Whether the vertical, level pose with the load at `(x, y, z)` and cable `l` is clear.
    fn clear(&self, x: f64, y: f64, z: f64, l: f64, t: f64) -> bool {
        self.clear_by(x, y, z, l, t, self.clearance)
    }

    /// The same, by `need` (stops at the first plate closer than that).
    fn clear_by(&self, x: f64, y: f64, z: f64, l: f64, t: f64, need: f64) -> bool {
        self.plates
            .iter()
            .all(|p| self.plate_clearance(p, x, y, z, l, t) >= need)
    }

    /// The smallest clearance of the vertical, level pose's three bodies (the load's ball, the
    /// cable's capsule, the quadrotor's box above it) to plate `p` at `t` (m).
    fn plate_clearance(&self, p: &Plate, x: f64, y: f64, z: f64, l: f64, t: f64) -> f64 {
        let c = p.center(t);
        let h = p.half_extents();
        let d = self.pad_xy;
        let ball = aabb_distance(&[x, y, z], &[d, d, 0.0], &c, &h) - self.load_radius;
        let cable =
            aabb_distance(&[x, y, z + 0.5 * l], &[d, d, 0.5 * l], &c, &h) - self.cable_radius;
        let bh = self.body_half;
        let o = self.box_from_top;
        let bx = aabb_distance(
            &[x + o[0], y + o[1], z + l + o[2]],
            &[bh[0] + d, bh[1] + d, bh[2]],
            &c,
            &h,
        );
        ball.min(cable).min(bx)
    }
}

fn dist4(a: &Pose, b: &Pose) -> f64 {
    (0..4).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

fn lerp4(a: &Pose, b: &Pose, w: f64) -> Pose {
    std::array::from_fn(|i| a[i] + w * (b[i] - a[i]))
}

/// The lattice of the search: its origin (the start's load position), steps and extent.
struct Lattice {
    o: [f64; 3],
    lo: [i64; 3],
    n: [usize; 3],
    l_max: f64,
    nl: usize,
}

impl Lattice {
    fn cells(&self) -> usize {
        self.n.iter().product::<usize>() * self.nl
    }
    fn index(&self, c: [i64; 4]) -> Option<usize> {
        let mut id = 0usize;
        for a in 0..3 {
            let i = c[a] - self.lo[a];
            if i < 0 || i >= self.n[a] as i64 {
                return None;
            }
            id = id * self.n[a] + i as usize;
        }
        if c[3] < 0 || c[3] >= self.nl as i64 {
            return None;
        }
        Some(id * self.nl + c[3] as usize)
    }
    fn coords(&self, mut id: usize) -> [i64; 4] {
        let jl = (id % self.nl) as i64;
        id /= self.nl;
        let mut c = [0i64; 4];
        c[3] = jl;
        for a in (0..3).rev() {
            c[a] = (id % self.n[a]) as i64 + self.lo[a];
            id /= self.n[a];
        }
        c
    }
    fn pose(&self, c: [i64; 4]) -> Pose {
        [
            self.o[0] + c[0] as f64 * LATTICE,
            self.o[1] + c[1] as f64 * LATTICE,
            self.o[2] + c[2] as f64 * LATTICE,
            self.l_max - c[3] as f64 * LATTICE_L,
        ]
    }
    fn nearest(&self, p: &Pose) -> [i64; 4] {
        let mut c = [0i64; 4];
        for a in 0..3 {
            c[a] = ((p[a] - self.o[a]) / LATTICE).round() as i64;
        }
        c[3] = (((self.l_max - p[3]) / LATTICE_L).round() as i64).clamp(0, self.nl as i64 - 1);
        c
    }
}

/// Distance that the farthest body moves between two poses (the load, or the box above it).
fn body_move(a: &Pose, b: &Pose) -> f64 {
    let dl = (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt();
    let dq = (0..3)
        .map(|i| {
            let e = if i == 2 { a[3] - b[3] } else { 0.0 };
            (a[i] - b[i] + e).powi(2)
        })
        .sum::<f64>()
        .sqrt();
    dl.max(dq)
}

/// The search's cost of a move: the mean of the load's and the quadrotor's travel.
fn travel(a: &Pose, b: &Pose) -> f64 {
    let dl = (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt();
    let dq = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] + a[3] - b[2] - b[3]).powi(2))
        .sqrt();
    0.5 * (dl + dq)
}

impl Shapes<'_> {
    /// The smallest clearance of the pose's three bodies to every plate at `t` (m).
    fn distance(&self, p: &Pose, t: f64) -> f64 {
        self.plates
            .iter()
            .map(|pl| self.plate_clearance(pl, p[0], p[1], p[2], p[3], t))
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether the straight piece from `a` to `b` is clear by `need`, checked every
    /// [`CHECK_STEP`] of the bodies' travel (by `need` plus half a step), from time `t0`.
    fn segment_clear(&self, a: &Pose, b: &Pose, t0: f64, need: f64) -> bool {
        let e = body_move(a, b);
        let n = (e / CHECK_STEP).ceil().max(1.0) as usize;
        (0..=n).all(|i| {
            let w = i as f64 / n as f64;
            let t = t0 + w * e / NOMINAL_SPEED;
            self.distance(&lerp4(a, b, w), t) >= need + 0.5 * e / n as f64
        })
    }
}

/// Outcome of the search.
struct Searched {
    path: Option<Vec<Pose>>,
    cells: usize,
    expansions: usize,
    why: Option<String>,
}

/// A* over the lattice from `start` to `goal` (exact poses at the ends).
fn search(sh: &Shapes, start: &Pose, goal: &Pose, l_lo: f64, margin: f64) -> Searched {
    let moving = sh
        .plates
        .iter()
        .any(|p| p.velocity.iter().any(|v| *v != 0.0));
    let mut lo = [0i64; 3];
    let mut n = [0usize; 3];
    for a in 0..3 {
        let (down, up) = if a == 2 {
            (REACH_DOWN, REACH_UP)
        } else {
            (REACH_XY, REACH_XY)
        };
        let min = start[a].min(goal[a]) - down - start[a];
        let max = start[a].max(goal[a]) + up - start[a];
        lo[a] = (min / LATTICE).floor() as i64;
        n[a] = ((max / LATTICE).ceil() as i64 - lo[a] + 1) as usize;
    }
    let l_max = start[3].max(goal[3]);
    let nl = ((l_max - l_lo) / LATTICE_L).floor().max(0.0) as usize + 1;
    let lat = Lattice {
        o: [start[0], start[1], start[2]],
        lo,
        n,
        l_max,
        nl,
    };
    let cells = lat.cells();
    let fail = |expansions, why: String| Searched {
        path: None,
        cells,
        expansions,
        why: Some(why),
    };
    if cells > MAX_CELLS {
        return fail(
            0,
            format!(
                "the search lattice would have {cells} poses (at most {MAX_CELLS}): start and goal too far apart"
            ),
        );
    }
    let need_node = sh.clearance;
    let need_cont = margin + 0.005;
    // clearance per cell, computed once where the plates stand still (NaN: not yet)
    let mut cache = vec![f32::NAN; if moving { 0 } else { cells }];
    let mut clearance = |id: usize, p: &Pose, t: f64| -> f64 {
        if moving {
            return sh.distance(p, t);
        }
        if cache[id].is_nan() {
            cache[id] = sh.distance(p, t) as f32;
        }
        cache[id] as f64
    };
    let (s0, g0) = (lat.nearest(start), lat.nearest(goal));
    let (Some(si), Some(gi)) = (lat.index(s0), lat.index(goal_clamp(&lat, g0))) else {
        return fail(0, "the goal is outside the search lattice".into());
    };
    let (sp, gp) = (lat.pose(s0), lat.pose(lat.coords(gi)));
    // the exact ends join the lattice by straight pieces clear by the margin
    if !sh.segment_clear(start, &sp, 0.0, need_cont) {
        return fail(
            0,
            "the start pose has no clear lattice pose beside it".into(),
        );
    }
    if !sh.segment_clear(&gp, goal, 0.0, need_cont) && !moving {
        return fail(
            0,
            "the goal pose has no clear lattice pose beside it".into(),
        );
    }
    let heur = |p: &Pose| GREED * travel(p, &gp);
    let key = |f: f64| std::cmp::Reverse(f.to_bits());
    // cost so far and parent per cell (u32::MAX: none), closed cells
    let mut cost = vec![f64::INFINITY; cells];
    let mut parent = vec![u32::MAX; cells];
    let mut closed = vec![false; cells];
    let mut heap = BinaryHeap::new();
    cost[si] = 0.0;
    heap.push((key(heur(&sp)), si));
    let mut expansions = 0;
    let mut moves: Vec<[i64; 4]> = Vec::with_capacity(28);
    for dx in -1..=1 {
        for dy in -1..=1 {
            for dz in -1..=1 {
                if (dx, dy, dz) != (0, 0, 0) {
                    moves.push([dx, dy, dz, 0]);
                }
            }
        }
    }
    moves.push([0, 0, 0, 1]);
    moves.push([0, 0, 0, -1]);
    while let Some((_, id)) = heap.pop() {
        if closed[id] {
            continue;
        }
        closed[id] = true;
        if id == gi {
            let mut path = vec![*goal];
            let mut k = id as u32;
            while k != u32::MAX {
                path.push(lat.pose(lat.coords(k as usize)));
                k = parent[k as usize];
            }
            path.push(*start);
            path.reverse();
            return Searched {
                path: Some(path),
                cells,
                expansions,
                why: None,
            };
        }
        expansions += 1;
        if expansions > MAX_EXPANSIONS {
            return fail(
                expansions,
                format!("the search stopped after {MAX_EXPANSIONS} expansions"),
            );
        }
        let g = cost[id];
        let c = lat.coords(id);
        let p = lat.pose(c);
        let t = g / NOMINAL_SPEED;
        let cp = if id == si {
            f64::INFINITY
        } else {
            clearance(id, &p, t)
        };
        for m in &moves {
            let c2 = [c[0] + m[0], c[1] + m[1], c[2] + m[2], c[3] + m[3]];
            let Some(id2) = lat.index(c2) else { continue };
            if closed[id2] {
                continue;
            }
            let p2 = lat.pose(c2);
            let e = body_move(&p, &p2);
            let t2 = t + e / NOMINAL_SPEED;
            let c2v = clearance(id2, &p2, t2);
            if c2v < need_node && id2 != gi {
                continue;
            }
            // every point of the move is within e/2 of an end, or e/4 of the middle
            let ends = cp.min(c2v);
            if ends - 0.5 * e < need_cont {
                let mid = lerp4(&p, &p2, 0.5);
                if ends.min(sh.distance(&mid, 0.5 * (t + t2))) - 0.25 * e < need_cont {
                    continue;
                }
            }
            let g2 = g + travel(&p, &p2);
            if g2 < cost[id2] {
                cost[id2] = g2;
                parent[id2] = id as u32;
                heap.push((key(g2 + heur(&p2)), id2));
            }
        }
    }
    fail(
        expansions,
        format!(
            "every pose reachable from the start ({expansions} on a {} cm lattice) is blocked short of the goal",
            LATTICE * 100.0
        ),
    )
}

/// The goal's lattice coordinates, with its cable length on the lattice.
fn goal_clamp(lat: &Lattice, c: [i64; 4]) -> [i64; 4] {
    [c[0], c[1], c[2], c[3].clamp(0, lat.nl as i64 - 1)]
}

/// String pulling: from each corner, the farthest later pose reached by a clear straight piece.
fn shortcut(sh: &Shapes, path: &[Pose], need: f64) -> Vec<Pose> {
    let mut out = vec![path[0]];
    let mut i = 0;
    let mut s = 0.0;
    while i + 1 < path.len() {
        let t0 = s / NOMINAL_SPEED;
        let mut j = i + 1;
        while j + 1 < path.len() && sh.segment_clear(&path[i], &path[j + 1], t0, need) {
            j += 1;
        }
        s += dist4(&path[i], &path[j]);
        out.push(path[j]);
        i = j;
    }
    out
}

impl Route {
    /// The route of a world, if it has plates, a start and a goal, and a way.
    pub fn plan(w: &World) -> Option<Route> {
        Self::plan_with_report(w).0
    }

    /// The route, and what the planning found (`None` without plates: nothing to plan round).
    pub fn plan_with_report(w: &World) -> (Option<Route>, Option<RouteReport>) {
        if w.plates.is_empty() {
            return (None, None);
        }
        let t0 = Instant::now();
        let vs = &w.spec.vehicle;
        let margin = w.spec.mpc.planning_margin();
        let shapes = |clearance| Shapes {
            plates: &w.plates,
            body_half: vs.body_size.map(|x| 0.5 * x),
            load_radius: vs.load_radius,
            cable_radius: w.spec.cable.radius,
            clearance,
            pad_xy: 0.0,
            box_from_top: w.params().attachment_offset.map(|v| -v),
        };
        let mut report = RouteReport {
            found: false,
            method: RouteMethod::None,
            planning_ms: 0.0,
            length_m: 0.0,
            poses: 0,
            reason: None,
            search_cells: 0,
            search_expansions: 0,
        };
        let l_lo = Self::shortest_cable(w);
        let nominal = |s: f64| s / NOMINAL_SPEED;
        // the line's poses: clear by the margin plus half the sample spacing plus 5 mm
        // (coarse), or by the margin plus FINE_PAD_M with the bodies grown horizontally (fine)
        let line_shapes = |coarse: bool| {
            if coarse {
                shapes(margin + 0.5 * SPACING + 0.005)
            } else {
                Shapes {
                    pad_xy: 0.5 * SPACING,
                    ..shapes(margin + FINE_PAD_M)
                }
            }
        };
        let mut route = if l_lo > w.spec.cable.length_max {
            report.reason = Some(format!(
                "the cable cannot be longer than {:.3} m, the system needs at least {l_lo:.3} m to keep the load below the box",
                w.spec.cable.length_max
            ));
            None
        } else {
            Self::plan_line(w, &line_shapes(true), &LineGrid::COARSE, &nominal)
        };
        if route.is_none() && report.reason.is_none() {
            let (s, g) = (&w.spec.initial, &w.spec.goal);
            let a = s.load_position;
            let b = g.load_position;
            let start = [a[0], a[1], a[2], s.cable_length];
            let goal = [b[0], b[1], b[2], g.cable_length];
            let sh = shapes(margin + 0.5 * LATTICE + 0.005);
            let found = search(&sh, &start, &goal, l_lo, margin);
            report.search_cells = found.cells;
            report.search_expansions = found.expansions;
            match found.path {
                Some(path) => {
                    let corners = shortcut(&sh, &path, margin + SHORTCUT_BUFFER_M);
                    route = Some(Self::polyline(corners));
                }
                None => report.reason = found.why,
            }
        }
        if route.is_none() && l_lo <= w.spec.cable.length_max {
            // a gap too tight for both grids' pads: the line again on a fine grid, padded
            // horizontally only (see `LineGrid::FINE`)
            if let Some(mut r) = Self::plan_line(w, &line_shapes(false), &LineGrid::FINE, &nominal)
            {
                r.coarse = false;
                route = Some(r);
                report.reason = None;
            }
        }
        if let Some(r) = &mut route {
            r.set_clock(Some(&shapes(margin)));
            r.retime(w.spec.simulation.t_final);
        }
        let moving = w
            .plates
            .iter()
            .any(|p| p.velocity.iter().any(|v| *v != 0.0));
        if let Some(first) = route.as_ref().filter(|r| moving && r.line.is_some()) {
            // moving plates where the route's own clock, not the nominal speed, gets there:
            // the line once more on the first route's times
            let time_of = |s: f64| first.time_at(s);
            let grid = if first.coarse {
                LineGrid::COARSE
            } else {
                LineGrid::FINE
            };
            if let Some(mut r) = Self::plan_line(w, &line_shapes(first.coarse), &grid, &time_of) {
                r.coarse = first.coarse;
                r.set_clock(Some(&shapes(margin)));
                r.retime(w.spec.simulation.t_final);
                route = Some(r);
            }
        }
        if let Some(r) = &route {
            report.found = true;
            report.method = r.method;
            report.length_m = r.load_path_length();
            report.poses = r.points.len();
        } else if let Some(o) = tightest_opening(w) {
            let why = report.reason.take().unwrap_or_default();
            report.reason = Some(format!(
                "{why}{}{}",
                if why.is_empty() { "" } else { "; " },
                o.sentence()
            ));
        }
        report.planning_ms = t0.elapsed().as_secs_f64() * 1e3;
        (route, Some(report))
    }

    /// The shortest cable that keeps the load's ball below the box by the margin (m).
    fn shortest_cable(w: &World) -> f64 {
        let vs = &w.spec.vehicle;
        let l_self = vs.load_radius + 0.5 * vs.body_size[2] + w.spec.mpc.planning_margin() + 0.01;
        w.spec.cable.length_min.max(l_self)
    }

    /// A search route from its corners: arc lengths in `(x, y, z, L)`, samples every 2 cm or
    /// less.
    fn polyline(corners: Vec<Pose>) -> Route {
        let mut corner_s = vec![0.0];
        for k in 1..corners.len() {
            corner_s.push(corner_s[k - 1] + dist4(&corners[k - 1], &corners[k]));
        }
        let length = *corner_s.last().expect("two corners at least");
        let mut r = Route {
            line: None,
            corners,
            corner_s,
            length,
            points: Vec::new(),
            duration: 0.0,
            cruise: CRUISE,
            coarse: true,
            clock: Vec::new(),
            method: RouteMethod::Search,
        };
        let n = ((length / SPACING).ceil() as usize).max(1) + 1;
        r.points = (0..n)
            .map(|i| r.at(length * i as f64 / (n - 1) as f64))
            .collect();
        r.set_clock(None);
        r
    }

    /// The clock's distances of the points and its duration at [`CRUISE`]. With the
    /// shapes, a piece where the route meets a plate counts up to three times its length, so
    /// that the clock slows down at a window or a tunnel's mouth, where a tracking error
    /// turns into a collision: closer than [`NEAR_M`] to a plate *and* the clearance changing
    /// along the route (by [`MEETING`] per metre or more), within [`MEETING_REACH`] of the
    /// piece. Inside a tunnel the clearance stays the same and the clock cruises.
    fn set_clock(&mut self, shapes: Option<&Shapes>) {
        let n = self.points.len();
        let step = self.length / (n - 1).max(1) as f64;
        let c: Vec<f64> = match shapes {
            Some(sh) => (0..n)
                .map(|i| sh.distance(&self.points[i], i as f64 * step / NOMINAL_SPEED))
                .collect(),
            None => vec![f64::INFINITY; n],
        };
        let here: Vec<f64> = (0..n)
            .map(|i| {
                let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
                let ds = dist4(&self.points[a], &self.points[b]);
                let change = if ds > 0.0 && c[a].is_finite() && c[b].is_finite() {
                    (c[b] - c[a]).abs() / ds
                } else {
                    0.0
                };
                (1.0 - c[i] / NEAR_M).clamp(0.0, 1.0) * (change / MEETING).min(1.0)
            })
            .collect();
        // the largest within the reach, so that the clock has slowed before the mouth
        let reach = (MEETING_REACH / self.length * (n - 1) as f64).ceil() as usize;
        let slow: Vec<f64> = (0..n)
            .map(|i| {
                let w = here[i.saturating_sub(reach)..(i + reach + 1).min(n)]
                    .iter()
                    .fold(0.0, |m: f64, v| m.max(*v));
                1.0 + 2.0 * w
            })
            .collect();
        let mut acc = 0.0;
        let mut clock = Vec::with_capacity(n);
        clock.push(0.0);
        for i in 1..n {
            acc += dist4(&self.points[i - 1], &self.points[i]) * 0.5 * (slow[i - 1] + slow[i]);
            clock.push(acc);
        }
        self.clock = clock;
        self.set_cruise(CRUISE);
    }

    /// The clock at cruise speed `v` (m/s), or slower if the route is too short to reach it
    /// between the smooth start and stop: `duration = distance / v + RAMP_S`.
    fn set_cruise(&mut self, v: f64) {
        let sigma = self.clock_length();
        self.cruise = v.min(sigma / RAMP_S).max(1e-9);
        self.duration = sigma / self.cruise + RAMP_S;
    }

    /// Total distance of the clock (m).
    fn clock_length(&self) -> f64 {
        self.clock.last().copied().unwrap_or(0.0)
    }

    /// Length of the load's path (m).
    pub fn load_path_length(&self) -> f64 {
        self.points
            .windows(2)
            .map(|p| {
                (0..3)
                    .map(|i| (p[1][i] - p[0][i]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .sum()
    }

    /// Arc length of the route (m): along the line in `x, y` (line routes), of the polyline
    /// in `(x, y, z, L)` (search routes).
    pub fn length(&self) -> f64 {
        self.length
    }

    /// The line's dynamic programme (module docs); `None` where its grid has no way.
    fn plan_line(
        w: &World,
        shapes: &Shapes,
        grid: &LineGrid,
        time_of: &dyn Fn(f64) -> f64,
    ) -> Option<Route> {
        let LineGrid {
            dz: step_z,
            dl: step_l,
            dz_steps,
            dl_steps,
        } = *grid;
        let (s, g) = (&w.spec.initial, &w.spec.goal);
        let (a, b) = (s.load_position, g.load_position);
        let d = [b[0] - a[0], b[1] - a[1]];
        let length = (d[0] * d[0] + d[1] * d[1]).sqrt();
        if length < 0.1 {
            return None;
        }
        let dir = [d[0] / length, d[1] / length];
        let n = ((length / SPACING).ceil() as usize + 1).min(MAX_SAMPLES);
        let c = &w.spec.cable;
        let l_lo = Self::shortest_cable(w);
        if l_lo > c.length_max {
            return None;
        }
        let nl = ((c.length_max - l_lo) / step_l + 1e-9).floor() as usize + 1;
        let z_lo = a[2].min(b[2]) - 1.0;
        let z_hi = a[2].max(b[2]) + 2.5;
        let nz = ((z_hi - z_lo) / step_z).ceil() as usize + 1;
        let zs = |j: usize| z_lo + j as f64 * step_z;
        // lengths from the top: length_max is on the grid (the usual start and goal)
        let ls = |j: usize| c.length_max - j as f64 * step_l;
        let nearest = |z: f64, l: f64| {
            let jz = (((z - z_lo) / step_z).round().max(0.0) as usize).min(nz - 1);
            let jl = (((c.length_max - l) / step_l).round().max(0.0) as usize).min(nl - 1);
            jz * nl + jl
        };
        let states = nz * nl;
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
            let t = time_of(f * length);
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
                for dz in -dz_steps..=dz_steps {
                    for dl in -dl_steps..=dl_steps {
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
                            + (dz as f64 * step_z).abs()
                            + (dz as f64 * step_z - dl as f64 * step_l).abs()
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
        let mut points = vec![[0.0; 4]; n];
        let mut si = goal;
        for i in (0..n).rev() {
            let (x, y, _) = pos(i);
            points[i] = [x, y, zs(si / nl), ls(si % nl)];
            if i > 0 {
                si = prev[i * states + si] as usize;
            }
        }
        // the exact start and goal at the ends
        points[0] = [a[0], a[1], a[2], s.cable_length];
        points[n - 1] = [b[0], b[1], b[2], g.cable_length];
        let mut r = Route {
            line: Some(([a[0], a[1]], dir)),
            corners: Vec::new(),
            corner_s: Vec::new(),
            length,
            points,
            duration: 0.0,
            cruise: CRUISE,
            coarse: true,
            clock: Vec::new(),
            method: RouteMethod::Line,
        };
        r.set_clock(None);
        Some(r)
    }

    /// Fits the pass into a flight of `t_final` seconds: it ends [`SETTLE_S`] before, at a
    /// cruise of [`CRUISE_MAX`] at most (a longer route then ends later).
    fn retime(&mut self, t_final: f64) {
        if self.duration > t_final - SETTLE_S {
            let avail = (t_final - SETTLE_S - RAMP_S).max(1e-3);
            self.set_cruise((self.clock_length() / avail).min(CRUISE_MAX));
        }
    }

    /// The pose (load `x, y, z`, `L`) at arc length `s` (clamped to the ends).
    pub fn at(&self, s: f64) -> Pose {
        if let Some((a, dir)) = self.line {
            let n = self.points.len();
            let f = (s / self.length).clamp(0.0, 1.0) * (n - 1) as f64;
            let i = (f.floor() as usize).min(n - 2);
            let w = f - i as f64;
            let (p, q) = (self.points[i], self.points[i + 1]);
            return [
                a[0] + s * dir[0],
                a[1] + s * dir[1],
                p[2] + w * (q[2] - p[2]),
                p[3] + w * (q[3] - p[3]),
            ];
        }
        let s = s.clamp(0.0, self.length);
        let k = self
            .corner_s
            .partition_point(|&c| c <= s)
            .clamp(1, self.corners.len() - 1);
        let (s0, s1) = (self.corner_s[k - 1], self.corner_s[k]);
        let w = if s1 > s0 { (s - s0) / (s1 - s0) } else { 0.0 };
        lerp4(&self.corners[k - 1], &self.corners[k], w)
    }

    /// Progress (arc length, m) of the load at `p`: along the line in `x, y`, or at the
    /// nearest point of the polyline.
    pub fn progress(&self, p: &[f64; 3]) -> f64 {
        self.progress_of(p, 0.0)
    }

    /// Progress of a point `frac` of the cable up from the load (0 the load, 1 the quadrotor):
    /// the nearest point of that point's polyline.
    fn progress_of(&self, p: &[f64; 3], frac: f64) -> f64 {
        if let Some((a, dir)) = self.line {
            return (p[0] - a[0]) * dir[0] + (p[1] - a[1]) * dir[1];
        }
        let up = |c: &Pose| [c[0], c[1], c[2] + frac * c[3]];
        let (mut best, mut at) = (f64::INFINITY, 0.0);
        for k in 1..self.corners.len() {
            let (u, v) = (up(&self.corners[k - 1]), up(&self.corners[k]));
            let d: [f64; 3] = std::array::from_fn(|i| v[i] - u[i]);
            let dd: f64 = d.iter().map(|x| x * x).sum();
            let w = if dd > 0.0 {
                ((0..3).map(|i| (p[i] - u[i]) * d[i]).sum::<f64>() / dd).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let e: f64 = (0..3).map(|i| (u[i] + w * d[i] - p[i]).powi(2)).sum();
            if e < best {
                best = e;
                at = self.corner_s[k - 1] + w * (self.corner_s[k] - self.corner_s[k - 1]);
            }
        }
        at
    }

    /// The route's pose for a body at `y`, `frac` of the cable up from the load: the load's and
    /// the quadrotor's positions. Line routes keep the body's own `x, y` (the line's pose moved
    /// sideways onto it); search routes give the polyline's pose at the body's progress.
    pub fn pose_for(&self, y: &[f64; 3], frac: f64) -> ([f64; 3], [f64; 3]) {
        let p = self.at(self.progress_of(y, frac));
        let (x, yy) = if self.line.is_some() {
            (y[0], y[1])
        } else {
            (p[0], p[1])
        };
        ([x, yy, p[2]], [x, yy, p[2] + p[3]])
    }

    /// The clock's distance at time `t`: a cruise at [`Route::cruise`] between a smooth start
    /// and stop of [`RAMP_S`] each (the speed ramps by the quintic smoothstep
    /// `S(x) = 10x^3 - 15x^4 + 6x^5`, so that the acceleration is continuous).
    fn clock_at(&self, t: f64) -> f64 {
        let (v, ta, total) = (self.cruise, RAMP_S, self.clock_length());
        let ramp = |x: f64| v * ta * (2.5 * x.powi(4) - 3.0 * x.powi(5) + x.powi(6));
        if t <= 0.0 {
            0.0
        } else if t < ta {
            ramp(t / ta)
        } else if t < self.duration - ta {
            0.5 * v * ta + v * (t - ta)
        } else if t < self.duration {
            total - ramp((self.duration - t) / ta)
        } else {
            total
        }
    }

    /// Progress (arc length, m) reached at time `t` of the clock (`Self::clock_at`), mapped
    /// back to the route's progress.
    pub fn arc_at(&self, t: f64) -> f64 {
        let sigma = self.clock_at(t);
        let n = self.points.len();
        let i = self.clock.partition_point(|&c| c <= sigma).clamp(1, n - 1);
        let (c0, c1) = (self.clock[i - 1], self.clock[i]);
        let w = if c1 > c0 {
            (sigma - c0) / (c1 - c0)
        } else {
            0.0
        };
        self.length * ((i - 1) as f64 + w.clamp(0.0, 1.0)) / (n - 1) as f64
    }

    /// The first time of the clock at which the progress reaches `s` (bisection: the clock
    /// never runs back).
    fn time_at(&self, s: f64) -> f64 {
        let (mut lo, mut hi) = (0.0, self.duration);
        if self.arc_at(hi) <= s {
            return hi;
        }
        for _ in 0..50 {
            let mid = 0.5 * (lo + hi);
            if self.arc_at(mid) < s {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        hi
    }

    /// The route's state at time `t` of its clock: the vertical, level pose, with the
    /// velocities of the load and of the cable length along it (central differences in time).
    pub fn state_at(&self, t: f64) -> State {
        const H: f64 = 1e-3;
        let p = self.at(self.arc_at(t));
        let (a, b) = (self.at(self.arc_at(t - H)), self.at(self.arc_at(t + H)));
        let mut x = crate::model::hanging_state([p[0], p[1], p[2]], p[3]);
        for i in 0..3 {
            x[idx::V_L + i] = (b[i] - a[i]) / (2.0 * H);
        }
        x[idx::L_DOT] = (b[3] - a[3]) / (2.0 * H);
        x
    }

    /// Moves a state onto the route at its progress, keeping the rest (the new last node after
    /// a shift): its load height and cable length (line routes), and its load's `x, y` too
    /// (search routes).
    pub fn pull(&self, x: &mut State) {
        let p = self.at(self.progress(&[x[0], x[1], x[2]]));
        if self.line.is_none() {
            x[0] = p[0];
            x[1] = p[1];
        }
        x[2] = p[2];
        x[idx::L] = p[3];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default vehicle's shapes against `w`'s plates, clear by the default 2 cm margin.
    fn default_shapes(w: &World) -> Shapes<'_> {
        Shapes {
            plates: &w.plates,
            body_half: [0.2, 0.2, 0.05],
            load_radius: 0.05,
            cable_radius: w.spec.cable.radius,
            clearance: 0.02,
            box_from_top: [0.0; 3],
            pad_xy: 0.0,
        }
    }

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
            let [_, _, z, l] = r.at(3.0);
            if ceiling == 1.8 {
                // through: the load above the floor, the box below the ceiling
                assert!(z - 0.05 >= 1.205 + 0.02, "{ceiling}: z {z}");
                assert!(
                    z + l + 0.05 <= ceiling - 0.005 - 0.02,
                    "{ceiling}: z {z} L {l}"
                );
            }
            // every sample clear of every plate by the margin (the same check, exactly)
            let sh = default_shapes(&w);
            for (i, &[_, _, z, l]) in r.points.iter().enumerate() {
                let x = 6.0 * i as f64 / (r.points.len() - 1) as f64;
                assert!(
                    sh.clear(x, 0.0, z, l, 0.0),
                    "{ceiling}: sample {i} at x = {x}"
                );
            }
            assert_eq!(r.at(0.0), [0.0, 0.0, 1.0, 1.0]);
            assert_eq!(r.at(6.0), [6.0, 0.0, 1.0, 1.0]);
        }
    }

    #[test]
    fn a_gap_too_low_for_the_system_is_flown_over() {
        let r = Route::plan(&world(1.4)).expect("a route over");
        let [_, _, z, _] = r.at(3.0);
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

    /// A closed wall across the line at x = 3 (40 m x 40 m), with a 0.8 m x 0.8 m window at
    /// `y` in `[wy, wy + 0.8]`, `z` in [1.1, 1.9], or none.
    fn wall(window: Option<f64>) -> World {
        let plate = |name: &str, y: [f64; 2], z: [f64; 2]| {
            format!(
                "[[obstacles.plates]]\nname = \"{name}\"\nnormal = \"x\"\nat = 3.0\ny = [{:?}, {:?}]\nz = [{:?}, {:?}]\nthickness = 0.05\n",
                y[0], y[1], z[0], z[1]
            )
        };
        let mut text = String::from("name = \"t\"\n[mpc]\nobstacle_method = \"constraints\"\n");
        match window {
            Some(wy) => {
                text += &plate("below", [-20.0, 20.0], [-20.0, 1.1]);
                text += &plate("above", [-20.0, 20.0], [1.9, 20.0]);
                text += &plate("left", [-20.0, wy], [1.1, 1.9]);
                text += &plate("right", [wy + 0.8, 20.0], [1.1, 1.9]);
            }
            None => text += &plate("closed", [-20.0, 20.0], [-20.0, 20.0]),
        }
        World::from_str(&text, "t").unwrap()
    }

    #[test]
    fn the_search_finds_the_window_to_the_side_and_its_route_is_clear() {
        let w = wall(Some(1.1));
        let (r, rep) = Route::plan_with_report(&w);
        let (r, rep) = (r.expect("a route"), rep.unwrap());
        assert_eq!(r.method, RouteMethod::Search);
        assert!(rep.found && rep.search_expansions > 0 && rep.poses == r.points.len());
        assert!(rep.search_expansions <= MAX_EXPANSIONS && rep.search_cells <= MAX_CELLS);
        // the ends are the start's and the goal's poses
        assert_eq!(r.at(0.0), [0.0, 0.0, 1.0, 1.0]);
        assert_eq!(r.at(r.length()), [6.0, 0.0, 1.0, 1.0]);
        // samples at most 2 cm apart (of the poses), clear by the margin, and through the window
        let sh = default_shapes(&w);
        let mut crossed = false;
        for (i, p) in r.points.iter().enumerate() {
            assert!(sh.clear(p[0], p[1], p[2], p[3], 0.0), "sample {i}: {p:?}");
            if i > 0 {
                assert!(dist4(p, &r.points[i - 1]) <= SPACING + 1e-9);
                let q = r.points[i - 1];
                if (q[0] - 3.0) * (p[0] - 3.0) <= 0.0 {
                    // the whole system within the window's free square
                    assert!(p[1] > 1.1 + 0.2 && p[1] < 1.9 - 0.2, "{p:?}");
                    assert!(p[2] > 1.1 + 0.05 && p[2] + p[3] < 1.9 - 0.05, "{p:?}");
                    crossed = true;
                }
            }
        }
        assert!(crossed);
        // progress: the pose at a sample projects back onto it
        let p = r.points[r.points.len() / 3];
        let s = r.progress(&[p[0], p[1], p[2]]);
        assert!(dist4(&r.at(s), &p) < 1e-6, "{:?} vs {p:?}", r.at(s));
    }

    #[test]
    fn a_closed_wall_has_no_route_and_says_why() {
        let (r, rep) = Route::plan_with_report(&wall(None));
        let rep = rep.unwrap();
        assert!(r.is_none() && !rep.found && rep.method == RouteMethod::None);
        assert!(rep.reason.unwrap().contains("blocked short of the goal"));
        // the search ran out of poses, not of its budget
        assert!(rep.search_expansions > 1000 && rep.search_expansions < MAX_EXPANSIONS);
    }

    #[test]
    fn the_tightest_opening_is_the_gap_shortest_of_the_system_s_need() {
        let tunnel = |ceiling: f64| {
            World::from_str(
                &format!(
                    "name = \"t\"\n[mpc]\nobstacle_method = \"constraints\"\n\
                     [[obstacles.plates]]\nname = \"floor\"\nnormal = \"z\"\nat = 1.2\nx = [2, 4]\ny = [-0.5, 0.5]\n\
                     [[obstacles.plates]]\nname = \"roof\"\nnormal = \"z\"\nat = {ceiling}\nx = [2, 4]\ny = [-0.5, 0.5]\n\
                     [[obstacles.plates]]\nname = \"far\"\nnormal = \"z\"\nat = 1.3\nx = [8, 9]\ny = [-0.5, 0.5]\n"
                ),
                "t",
            )
            .unwrap()
        };
        // 1 cm plates 0.2 m apart: 0.19 m free; the stack needs 0.05 + 0.13 + 0.05 + 2 x 0.02
        let o = tightest_opening(&tunnel(1.4)).unwrap();
        assert!(
            (o.gap_m - 0.19).abs() < 1e-9 && (o.need_m - 0.27).abs() < 1e-9,
            "{o:?}"
        );
        assert!(o.vertical && o.between == ["floor".to_string(), "roof".to_string()]);
        assert!(
            o.sentence()
                .contains("0.190 m tall between `floor` and `roof`")
        );
        // a gap that fits names nothing (the plate far away overlaps neither in x)
        assert_eq!(tightest_opening(&tunnel(1.6)), None);
    }

    #[test]
    fn a_world_without_plates_plans_no_route_and_reports_none() {
        let w = World::from_str(
            "name = \"t\"\n[mpc]\nobstacle_method = \"constraints\"\n",
            "t",
        )
        .unwrap();
        let (r, rep) = Route::plan_with_report(&w);
        assert!(r.is_none() && rep.is_none());
    }
}
