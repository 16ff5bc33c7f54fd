//! Falsification: a search of the parameter box for the run that fails, by CMA-ES on a signed
//! robustness value, then a shrink of what it found toward the nominal world.
//!
//! The spec is a sweep file whose parameters have bounds (`uniform = [lo, hi]`, or `range`,
//! whose `start` and `stop` are the bounds), with a `[falsify]` table:
//! ```toml
//! name = "fig2-falsify"
//! base = "../paper-fig2-disturbed.toml"
//! seed = 1
//! [falsify]
//! objective = "gate"      # or clearance, self_collision, goal, tension, qp_failures
//! budget = 200            # evaluations of the search (and of the random baseline)
//! stop = "first"          # or "budget": go on minimizing after the first failure
//! shrink_budget = 40      # evaluations to shrink the counterexample
//! baseline = true         # random sampling at the same budget, for comparison
//! [[parameters]]
//! path = "disturbances.wind_force_n[1]"
//! uniform = [-1.0, 1.0]
//! ```
//!
//! **The search space.** Each parameter is scaled to `u in [0, 1]`; CMA-ES searches `z` in
//! R^n and `u` is `z` reflected into the box (a triangle wave), so that every point it samples
//! is a point of the box and no bound is ever violated. It starts at the nominal world (the
//! base world's values, clamped to the box) with step `sigma` (in units of the box) and
//! restarts with a doubled population from a seeded random point when it converges (IPOP).
//! Each generation is one batch, evaluated in parallel; the order of a batch's evaluations is
//! the order of their points, so that the same spec and seed give the same search on any
//! number of threads. A batch that would go beyond the budget is not started.
//!
//! **Robustness** ([`crate::report::gate::robustness`]): the smallest signed margin of the
//! objective's checks, negative exactly when it fails; a run that broke is the most negative
//! value. A point whose world is not valid (a plate moved onto the start) is recorded as
//! `invalid` and given a large positive value, so that the search leaves it.
//!
//! **Shrinking** ([`shrink`]): each parameter in turn is set back to its nominal value when the
//! run still fails without it; each that must stay is bisected toward its nominal value to the
//! smallest deviation that still fails (to 1/64 of its range).

mod evaluate;
mod outputs;
mod search;
mod spec;

pub use evaluate::{Evaluator, INVALID, PARTIAL};
pub use outputs::{found_world, write_outputs};
pub use search::{
    Outcome, Settings, Trace, cma_es, falsify, first_population, random_search, shrink,
};
pub use spec::{FalsifySpec, MAX_EVALS, MAX_SHRINK, PointError, Problem, StopRule, load, load_str};
