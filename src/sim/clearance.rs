//! The paper's point clearance: the 11 cable points against the plates.
//!
//! A point's clearance to a plate counts only while the point is inside the plate's footprint.
//! It is the distance to the plate's plane, signed positive on the side the point was on when it
//! entered the footprint (or at the start, if it began inside), so it turns negative once the
//! point has crossed the plate. And a cable segment between two neighbouring points that crosses
//! a plate's plane inside its footprint is a crossing whatever side it came from: its clearance is
//! minus the distance of its nearer end to the plane (a cable that enters a footprint already
//! straddling the plate reads negative). Checked at every plant step.

use crate::model::{State, idx};
use crate::world::Plate;
use serde::Serialize;

/// Where and when the smallest clearance occurred.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ClearanceMin {
    /// Clearance (m); negative means the point crossed the plate.
    pub min_m: f64,
    /// Time (s).
    pub t_s: f64,
    /// Plate name.
    pub obstacle: String,
    /// Cable point index (0 = load, n-1 = quadrotor).
    pub point: usize,
}

/// Tracks the point clearance along a run.
#[derive(Clone, Debug)]
pub struct PointClearance {
    plates: Vec<Plate>,
    n_points: usize,
    /// Entry side per (plate, point): +1, -1, or 0 while outside the footprint.
    side: Vec<f64>,
    /// Overall minimum.
    pub min: Option<ClearanceMin>,
    /// Minimum over the current control interval (reset by `take_interval_min`).
    interval_min: f64,
    /// Whether any cable point was inside a footprint in the current interval.
    interval_inside: bool,
}

/// Keeps `c` in the interval's and the run's minima.
fn record(
    interval: &mut f64,
    min: &mut Option<ClearanceMin>,
    c: f64,
    t: f64,
    plate: &Plate,
    point: usize,
) {
    *interval = interval.min(c);
    if min.as_ref().is_none_or(|m| c < m.min_m) {
        *min = Some(ClearanceMin {
            min_m: c,
            t_s: t,
            obstacle: plate.name.clone(),
            point,
        });
    }
}

impl PointClearance {
    /// A tracker for these plates and `n_points` cable points.
    pub fn new(plates: &[Plate], n_points: usize) -> Self {
        Self {
            plates: plates.to_vec(),
            n_points,
            side: vec![0.0; plates.len() * n_points],
            min: None,
            interval_min: f64::INFINITY,
            interval_inside: false,
        }
    }

    /// Observes the state at time `t`; returns whether any point is inside a footprint.
    pub fn observe(&mut self, t: f64, x: &State) -> bool {
        let mut inside_any = false;
        for (pi, plate) in self.plates.iter().enumerate() {
            for k in 0..self.n_points {
                let s = k as f64 / (self.n_points - 1) as f64 * x[idx::L];
                let q = [x[0] - s * x[3], x[1] - s * x[4], x[2] - s * x[5]];
                let slot = &mut self.side[pi * self.n_points + k];
                if !plate.in_footprint(&q, t) {
                    *slot = 0.0;
                    continue;
                }
                inside_any = true;
                let d = plate.normal_offset(&q, t);
                if *slot == 0.0 {
                    *slot = if d >= 0.0 { 1.0 } else { -1.0 };
                }
                let c = *slot * d;
                record(&mut self.interval_min, &mut self.min, c, t, plate, k);
            }
            // segments that cross the plane inside the footprint
            let point = |k: usize| {
                let s = k as f64 / (self.n_points - 1) as f64 * x[idx::L];
                [x[0] - s * x[3], x[1] - s * x[4], x[2] - s * x[5]]
            };
            for k in 0..self.n_points - 1 {
                let (a, b) = (point(k), point(k + 1));
                let (da, db) = (plate.normal_offset(&a, t), plate.normal_offset(&b, t));
                if da * db >= 0.0 {
                    continue;
                }
                let f = da / (da - db);
                let cross: [f64; 3] = std::array::from_fn(|i| a[i] + f * (b[i] - a[i]));
                if !plate.in_footprint(&cross, t) {
                    continue;
                }
                inside_any = true;
                let (c, near) = if da.abs() <= db.abs() {
                    (-da.abs(), k)
                } else {
                    (-db.abs(), k + 1)
                };
                record(&mut self.interval_min, &mut self.min, c, t, plate, near);
            }
        }
        self.interval_inside |= inside_any;
        inside_any
    }

    /// Minimum clearance since the last call (`None` when no point was inside a footprint).
    pub fn take_interval_min(&mut self) -> Option<f64> {
        let v = self.interval_inside.then_some(self.interval_min);
        self.interval_min = f64::INFINITY;
        self.interval_inside = false;
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::hanging_state;

    #[test]
    fn clearance_is_distance_and_turns_negative_on_crossing() {
        let mut c = PointClearance::new(&[Plate::paper_floor()], 11);
        // outside the footprint: nothing counts
        assert!(!c.observe(0.0, &hanging_state([0.0, 0.0, 1.0], 1.0)));
        assert!(c.min.is_none());
        // load 0.1 m above the floor, cable 0.5 m: load is the closest point
        assert!(c.observe(0.1, &hanging_state([3.0, 0.0, 1.3], 0.5)));
        let m = c.min.clone().unwrap();
        assert!((m.min_m - 0.1).abs() < 1e-12 && m.point == 0 && m.obstacle == "floor");
        // the load drops through the floor: negative clearance
        c.observe(0.2, &hanging_state([3.0, 0.0, 1.15], 0.5));
        let m = c.min.clone().unwrap();
        assert!((m.min_m + 0.05).abs() < 1e-12, "{m:?}");
        let iv = c.take_interval_min().unwrap();
        assert!((iv + 0.05).abs() < 1e-12, "{iv}");
        assert_eq!(c.take_interval_min(), None);
    }

    #[test]
    fn a_cable_that_enters_straddling_the_plate_reads_negative() {
        let mut c = PointClearance::new(&[Plate::paper_floor()], 11);
        // the cable spans z = 1.0 .. 2.0 and slides in from x < 2 at once: points 1 and 2 are
        // 0.1 m apart, at 1.1 and 1.2 (1.2 is on the plane), 1.3: the segment from 1.1 to 1.3
        // crosses the floor (z = 1.2); every point is at least 0 from it but it is a crossing
        c.observe(0.0, &hanging_state([1.9, 0.0, 1.0], 1.0));
        c.observe(0.1, &hanging_state([2.5, 0.0, 1.03], 1.0));
        let m = c.min.clone().unwrap();
        // the points at 1.13 and 1.23 straddle the plane: the nearer, 1.23, is 0.03 from it
        assert!((m.min_m + 0.03).abs() < 1e-9, "{m:?}");
        assert_eq!(m.point, 2);
    }
}
