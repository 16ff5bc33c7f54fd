//! Model mismatch: how far the planner's analytic model is from what the plant did.
//!
//! * *One step*: at each control step, the analytic model (planner parameters, RK4 at the
//!   physics step, projected) from the true state at the start of the step with the applied
//!   input, against the true state the plant reached at the next control step.
//! * *Horizon*: the planner's open-loop prediction made at a control step, against the true state
//!   0.4 s, 1 s and one horizon later.
//!
//! The error of a group is the Euclidean norm of its difference; reported as RMS and max.

use crate::model::{self, Input, Params, State, idx};
use serde::Serialize;
use std::collections::VecDeque;

/// The state groups compared, with their ranges.
pub const GROUPS: [(&str, usize, usize); 6] = [
    ("load_position_m", idx::X_L, 3),
    ("cable_direction", idx::P, 3),
    ("attitude_rad", idx::PHI, 3),
    ("load_velocity_mps", idx::V_L, 3),
    ("cable_length_m", idx::L, 1),
    ("cable_length_rate_mps", idx::L_DOT, 1),
];
/// Number of groups.
pub const NG: usize = GROUPS.len();

/// Per-group errors of one comparison.
pub type GroupErrors = [f64; NG];

/// Errors of `a` against `b`, per group.
pub fn group_errors(a: &State, b: &State) -> GroupErrors {
    std::array::from_fn(|g| {
        let (_, s, n) = GROUPS[g];
        (s..s + n)
            .map(|i| (a[i] - b[i]).powi(2))
            .sum::<f64>()
            .sqrt()
    })
}

/// RMS and max of one group.
#[derive(Clone, Copy, Debug, Serialize, Default, PartialEq)]
pub struct RmsMax {
    /// Root mean square.
    pub rms: f64,
    /// Maximum.
    pub max: f64,
    /// Comparisons.
    pub count: usize,
}

#[derive(Clone, Debug, Default)]
struct Acc {
    sum2: GroupErrors,
    max: GroupErrors,
    n: usize,
}

impl Acc {
    fn add(&mut self, e: &GroupErrors) {
        for g in 0..NG {
            self.sum2[g] += e[g] * e[g];
            self.max[g] = self.max[g].max(e[g]);
        }
        self.n += 1;
    }
    fn summary(&self) -> Vec<(&'static str, RmsMax)> {
        (0..NG)
            .map(|g| {
                let rms = if self.n > 0 {
                    (self.sum2[g] / self.n as f64).sqrt()
                } else {
                    0.0
                };
                (
                    GROUPS[g].0,
                    RmsMax {
                        rms,
                        max: self.max[g],
                        count: self.n,
                    },
                )
            })
            .collect()
    }
}

/// Horizon offsets: labels and times.
pub const HORIZONS: [(&str, f64); 3] = [("t_0.4s", 0.4), ("t_1s", 1.0), ("horizon_end", f64::NAN)];

/// The mismatch tracker of a run.
pub struct Mismatch {
    params: Params,
    dt: f64,
    h: f64,
    offsets: [usize; 3],
    pending_one: Option<State>,
    pending: VecDeque<(usize, usize, State)>,
    one: Acc,
    horizon: [Acc; 3],
}

impl Mismatch {
    /// A tracker for the planner's parameters, control period `dt`, physics step `h` and horizon.
    pub fn new(params: Params, dt: f64, h: f64, horizon: usize) -> Self {
        let offsets = std::array::from_fn(|i| {
            let t = HORIZONS[i].1;
            if t.is_nan() {
                horizon
            } else {
                ((t / dt).round() as usize).clamp(1, horizon)
            }
        });
        Self {
            params,
            dt,
            h,
            offsets,
            pending_one: None,
            pending: VecDeque::new(),
            one: Acc::default(),
            horizon: Default::default(),
        }
    }

    /// At control step `i` with true state `x`: closes the comparisons due now (returns the
    /// one-step errors and the horizon errors per offset of [`HORIZONS`], where due), then
    /// opens the one-step prediction for `u`.
    pub fn control_step(
        &mut self,
        i: usize,
        x: &State,
        u: &Input,
    ) -> (Option<GroupErrors>, [Option<GroupErrors>; 3]) {
        let mut due_now = [None; 3];
        let e = self.pending_one.take().map(|pred| {
            let e = group_errors(&pred, x);
            self.one.add(&e);
            e
        });
        while self.pending.front().is_some_and(|p| p.0 <= i) {
            let (due, slot, pred) = self.pending.pop_front().expect("checked");
            if due == i {
                let e = group_errors(&pred, x);
                self.horizon[slot].add(&e);
                due_now[slot] = Some(e);
            }
        }
        let mut pred = *x;
        if model::simulate_fine(&self.params, &mut pred, u, self.dt, self.h).is_ok() {
            self.pending_one = Some(pred);
        }
        (e, due_now)
    }

    /// Records the planner's (shifted) plan after control step `i`: `plan[m - 1]` predicts the
    /// state at step `i + m`.
    pub fn plan(&mut self, i: usize, plan: &[State]) {
        for (slot, &m) in self.offsets.iter().enumerate() {
            if let Some(x) = plan.get(m - 1) {
                self.pending.push_back((i + m, slot, *x));
            }
        }
        self.pending.make_contiguous().sort_by_key(|p| p.0);
    }

    /// The JSON summary: `one_step.<group>` and `horizon.<offset>.<group>`.
    pub fn summary(&self) -> serde_json::Value {
        let to_map = |a: &Acc| {
            let mut m = serde_json::Map::new();
            for (k, v) in a.summary() {
                m.insert(k.into(), serde_json::to_value(v).expect("numbers"));
            }
            serde_json::Value::Object(m)
        };
        let mut h = serde_json::Map::new();
        for (slot, (label, _)) in HORIZONS.iter().enumerate() {
            let mut v = to_map(&self.horizon[slot]);
            v["offset_s"] = serde_json::json!(self.offsets[slot] as f64 * self.dt);
            h.insert((*label).into(), v);
        }
        serde_json::json!({ "one_step": to_map(&self.one), "horizon": h })
    }

    /// One-step RMS and max of a group by name.
    pub fn one_step(&self, group: &str) -> Option<RmsMax> {
        self.one
            .summary()
            .into_iter()
            .find(|(k, _)| *k == group)
            .map(|(_, v)| v)
    }
}
