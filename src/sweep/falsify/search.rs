//! The search of the unit box: CMA-ES with IPOP restarts, the random baseline at the same
//! budget, the shrink of a counterexample toward the nominal world, and [`falsify`], which
//! runs the three on a problem through its [`Evaluator`].

use super::evaluate::{Evaluator, INVALID};
use super::spec::{Problem, StopRule};
use crate::report::falsify::{Evaluation, PhaseInfo, Stop};
use crate::sim::disturbance::stream_seed;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Mutex;

/// Settings of a search on the unit box.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Most evaluations.
    pub budget: usize,
    /// Seed.
    pub seed: u64,
    /// Stop at the first batch with a negative value.
    pub stop_at_first: bool,
    /// Population of the first CMA-ES run (default `4 + 3 ln n`).
    pub population: Option<usize>,
    /// Initial step, in units of the box.
    pub sigma: f64,
}

/// What a search on the unit box evaluated, in order.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    /// The points.
    pub points: Vec<Vec<f64>>,
    /// Their values.
    pub values: Vec<f64>,
    /// The batch of each.
    pub batches: Vec<usize>,
    /// Evaluations spent when the first negative value was known (the whole batch).
    pub first_failure_after: Option<usize>,
    /// CMA-ES restarts.
    pub restarts: usize,
    /// Whether it stopped at a failure (else: the budget, or `abort`).
    pub falsified: bool,
}

impl Trace {
    fn push_batch(&mut self, mut batch: Vec<(Vec<f64>, f64)>, stop_at_first: bool) -> bool {
        // the order of a batch is its points' (threads finish in any order)
        batch.sort_by(|a, b| {
            a.0.iter()
                .zip(&b.0)
                .map(|(x, y)| x.total_cmp(y))
                .find(|o| o.is_ne())
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        let k = self.batches.last().map_or(0, |b| b + 1);
        for (p, v) in batch {
            self.points.push(p);
            self.values.push(v);
            self.batches.push(k);
        }
        if self.first_failure_after.is_none() && self.values.iter().any(|v| *v < 0.0) {
            self.first_failure_after = Some(self.values.len());
        }
        stop_at_first && self.first_failure_after.is_some()
    }

    /// The phase's tally.
    pub fn info(&self) -> PhaseInfo {
        PhaseInfo {
            evaluations: self.values.len(),
            first_failure_after: self.first_failure_after,
            best_robustness: self.values.iter().copied().fold(f64::INFINITY, f64::min),
            restarts: self.restarts,
            stop: if self.falsified {
                Stop::Falsified
            } else {
                Stop::Budget
            },
        }
    }
}

/// `z` reflected into [0, 1] (a triangle wave of period 2).
fn reflect(z: f64) -> f64 {
    let t = z.rem_euclid(2.0);
    if t <= 1.0 { t } else { 2.0 - t }
}

/// The first CMA-ES population for `n` parameters: the spec's, else `4 + 3 ln n` (Hansen's
/// default), at least 2.
pub fn first_population(n: usize, population: Option<usize>) -> usize {
    population
        .unwrap_or(4 + (3.0 * (n.max(1) as f64).ln()).floor() as usize)
        .max(2)
}

/// CMA-ES with IPOP restarts on the unit box, minimizing `f`, from `x0`. Each generation is a
/// batch evaluated in parallel on the current rayon pool; `abort` is asked after each batch
/// (an I/O failure of the caller stops the search).
pub fn cma_es(
    x0: &[f64],
    s: &Settings,
    f: &(dyn Fn(&[f64]) -> f64 + Sync),
    abort: &dyn Fn() -> bool,
    on_batch: &mut dyn FnMut(&Trace),
) -> Trace {
    let n = x0.len();
    let mut trace = Trace::default();
    let base_lambda = first_population(n, s.population);
    let mut restart_rng = ChaCha8Rng::seed_from_u64(stream_seed(s.seed, 0xC3A));
    for run in 0usize.. {
        let lambda = base_lambda.saturating_mul(1usize << run.min(20));
        if trace.values.len() + lambda > s.budget {
            break;
        }
        let mean: Vec<f64> = if run == 0 {
            x0.to_vec()
        } else {
            (0..n).map(|_| restart_rng.random::<f64>()).collect()
        };
        let batch: Mutex<Vec<(Vec<f64>, f64)>> = Mutex::new(Vec::with_capacity(lambda));
        let objective = |z: &cmaes::DVector<f64>| {
            let u: Vec<f64> = z.iter().map(|v| reflect(*v)).collect();
            let v = f(&u);
            batch.lock().unwrap_or_else(|p| p.into_inner()).push((u, v));
            if v.is_finite() { v } else { INVALID }
        };
        let Ok(mut state) = cmaes::CMAESOptions::new(mean, s.sigma)
            .population_size(lambda)
            .seed(stream_seed(s.seed, run as u64))
            .build(objective)
        else {
            break;
        };
        if run > 0 {
            trace.restarts += 1;
        }
        loop {
            if trace.values.len() + lambda > s.budget {
                return trace;
            }
            let end = state.next_parallel();
            let b = std::mem::take(&mut *batch.lock().unwrap_or_else(|p| p.into_inner()));
            let stop = trace.push_batch(b, s.stop_at_first);
            on_batch(&trace);
            if stop {
                trace.falsified = true;
                return trace;
            }
            if abort() {
                return trace;
            }
            if end.is_some() {
                break;
            }
        }
    }
    trace
}

/// Random sampling of the unit box at the same budget, in batches of `batch` (seeded, its
/// draws in a fixed order).
pub fn random_search(
    n: usize,
    s: &Settings,
    batch: usize,
    f: &(dyn Fn(&[f64]) -> f64 + Sync),
    abort: &dyn Fn() -> bool,
    on_batch: &mut dyn FnMut(&Trace),
) -> Trace {
    use rayon::prelude::*;
    let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(s.seed, 0x5A4D));
    let mut trace = Trace::default();
    while trace.values.len() < s.budget {
        let k = batch.max(1).min(s.budget - trace.values.len());
        let pts: Vec<Vec<f64>> = (0..k)
            .map(|_| (0..n).map(|_| rng.random::<f64>()).collect())
            .collect();
        let vals: Vec<f64> = pts.par_iter().map(|p| f(p)).collect();
        let bno = trace.batches.last().map_or(0, |b| b + 1);
        for (p, v) in pts.into_iter().zip(vals) {
            trace.points.push(p);
            trace.values.push(v);
            trace.batches.push(bno);
            if trace.first_failure_after.is_none() && v < 0.0 {
                // a draw's own count: random sampling needs no batch to know it
                trace.first_failure_after = Some(trace.values.len());
            }
        }
        on_batch(&trace);
        if s.stop_at_first && trace.first_failure_after.is_some() {
            trace.falsified = true;
            break;
        }
        if abort() {
            break;
        }
    }
    trace
}

/// Shrinks a failing point toward `nominal` (both in values): each parameter is set back to
/// its nominal value when the point still fails without it, then each that must stay is
/// bisected toward nominal to the smallest deviation that still fails, to `1/64` of `span`
/// (its range). `fails` evaluates a point; at most `budget` calls. Returns the smallest failing
/// point found (the start, if nothing smaller fails).
pub fn shrink(
    failing: &[f64],
    nominal: &[f64],
    span: &[f64],
    budget: usize,
    fails: &mut dyn FnMut(&[f64]) -> bool,
) -> Vec<f64> {
    let n = failing.len();
    let mut x = failing.to_vec();
    let mut used = 0;
    let mut try_point = |y: &[f64], used: &mut usize| -> Option<bool> {
        if *used >= budget {
            return None;
        }
        *used += 1;
        Some(fails(y))
    };
    for i in 0..n {
        if x[i] == nominal[i] {
            continue;
        }
        let mut y = x.clone();
        y[i] = nominal[i];
        match try_point(&y, &mut used) {
            Some(true) => x = y,
            Some(false) => {}
            None => return x,
        }
    }
    for i in 0..n {
        if x[i] == nominal[i] {
            continue;
        }
        // t = 0 passes (the first pass kept it), t = 1 fails
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        let far = x[i];
        while (hi - lo) * (far - nominal[i]).abs() > span[i] / 64.0 {
            let t = 0.5 * (lo + hi);
            let mut y = x.clone();
            y[i] = nominal[i] + t * (far - nominal[i]);
            match try_point(&y, &mut used) {
                Some(true) => {
                    hi = t;
                    x = y;
                }
                Some(false) => lo = t,
                None => return x,
            }
        }
    }
    x
}

/// The outcome of a whole falsification.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// Every evaluation, in order: the search, the random baseline, the shrink.
    pub evaluations: Vec<Evaluation>,
    /// The search's tally.
    pub search: PhaseInfo,
    /// The baseline's tally.
    pub random: Option<PhaseInfo>,
    /// Index of the lowest robustness.
    pub worst: usize,
    /// Index of the minimal failing evaluation.
    pub minimal: Option<usize>,
}

/// Runs the search, the baseline and the shrink through `ev`; `progress` hears each batch
/// (phase, evaluations, best so far).
pub fn falsify(
    problem: &Problem,
    ev: &Evaluator,
    jobs: usize,
    progress: &mut (dyn FnMut(&str, usize, f64) + Send),
) -> Result<Outcome, String> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.max(1))
        .build()
        .map_err(|e| format!("cannot start {jobs} threads: {e}"))?;
    let spec = &problem.spec;
    let settings = Settings {
        budget: spec.budget,
        seed: problem.seed,
        stop_at_first: spec.stop == StopRule::First,
        population: spec.population,
        sigma: spec.sigma,
    };
    let f = |u: &[f64]| ev.eval(&problem.values(u)).robustness;
    let abort = || ev.failure().is_some();
    let x0 = problem.unit(&problem.nominal());
    let search = pool.install(|| {
        cma_es(&x0, &settings, &f, &abort, &mut |t| {
            progress("search", t.values.len(), t.info().best_robustness)
        })
    });
    if let Some(e) = ev.failure() {
        return Err(e);
    }
    let mut evals: Vec<Evaluation> = Vec::new();
    let add = |phase: &str, u: &[f64], batch: usize, evals: &mut Vec<Evaluation>| {
        let mut e = ev.eval(&problem.values(u));
        e.index = evals.len();
        e.phase = phase.into();
        e.batch = batch;
        evals.push(e);
    };
    for (p, b) in search.points.iter().zip(&search.batches) {
        add("search", p, *b, &mut evals);
    }
    let random = if spec.baseline {
        let batch = search.batches.iter().filter(|b| **b == 0).count().max(jobs);
        let t = pool.install(|| {
            random_search(problem.dims.len(), &settings, batch, &f, &abort, &mut |t| {
                progress("random", t.values.len(), t.info().best_robustness)
            })
        });
        if let Some(e) = ev.failure() {
            return Err(e);
        }
        for (p, b) in t.points.iter().zip(&t.batches) {
            add("random", p, *b, &mut evals);
        }
        Some(t.info())
    } else {
        None
    };
    // shrink the deepest failure of the search (or of the baseline, if only it failed)
    let lowest = |phase: &str| {
        evals
            .iter()
            .filter(|e| e.phase == phase && e.falsifies())
            .min_by(|a, b| a.robustness.total_cmp(&b.robustness))
            .map(|e| e.values.clone())
    };
    let start = lowest("search").or_else(|| lowest("random"));
    let mut minimal = None;
    if let Some(start) = start {
        let nominal = problem.nominal();
        let span: Vec<f64> = problem.dims.iter().map(|d| d.hi - d.lo).collect();
        let mut tried: Vec<Vec<f64>> = Vec::new();
        let small = shrink(&start, &nominal, &span, spec.shrink_budget, &mut |y| {
            let y = problem.values(&problem.unit(y));
            tried.push(y.clone());
            let e = ev.eval(&y);
            progress("shrink", tried.len(), e.robustness);
            e.falsifies()
        });
        if let Some(e) = ev.failure() {
            return Err(e);
        }
        let batch0 = evals.last().map_or(0, |e| e.batch + 1);
        for (k, y) in tried.iter().enumerate() {
            add("shrink", &problem.unit(y), batch0 + k, &mut evals);
        }
        let small = problem.values(&problem.unit(&small));
        minimal = evals
            .iter()
            .rev()
            .find(|e| e.values == small && e.falsifies())
            .or_else(|| evals.iter().find(|e| e.values == start))
            .map(|e| e.index);
    }
    let worst = evals
        .iter()
        .filter(|e| e.verdict != "invalid")
        .min_by(|a, b| a.robustness.total_cmp(&b.robustness))
        .or(evals.first())
        .map_or(0, |e| e.index);
    Ok(Outcome {
        evaluations: evals,
        search: search.info(),
        random,
        worst,
        minimal,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(budget: usize, seed: u64, first: bool) -> Settings {
        Settings {
            budget,
            seed,
            stop_at_first: first,
            population: None,
            sigma: 0.3,
        }
    }

    #[test]
    fn cma_es_finds_the_known_minimum_of_a_shifted_ellipsoid() {
        // f(u) = sum_i 10^(i/2) (u_i - c_i)^2, minimum 0 at c (inside the box)
        let c = [0.81, 0.23, 0.67, 0.12];
        let f = |u: &[f64]| {
            u.iter()
                .zip(c)
                .enumerate()
                .map(|(i, (x, ci))| 10f64.powf(i as f64 / 2.0) * (x - ci).powi(2))
                .sum::<f64>()
        };
        let t = cma_es(
            &[0.5; 4],
            &settings(3000, 1, false),
            &f,
            &|| false,
            &mut |_| {},
        );
        let best = t
            .values
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .unwrap();
        assert!(*best.1 < 1e-8, "best {}", best.1);
        for (x, ci) in t.points[best.0].iter().zip(c) {
            assert!((x - ci).abs() < 1e-3, "{x} vs {ci}");
        }
        assert!(t.values.len() <= 3000);
        // every point it evaluated is in the box
        assert!(t.points.iter().flatten().all(|x| (0.0..=1.0).contains(x)));
    }

    #[test]
    fn a_minimum_on_the_bound_is_reached_through_the_reflection() {
        let f = |u: &[f64]| u[0] + (u[1] - 0.5).powi(2);
        let t = cma_es(
            &[0.9, 0.1],
            &settings(2000, 4, false),
            &f,
            &|| false,
            &mut |_| {},
        );
        let best = t.values.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(best < 1e-6, "{best}");
    }

    #[test]
    fn the_same_seed_gives_the_same_search_on_any_number_of_threads() {
        let f = |u: &[f64]| (u[0] - 0.3).powi(2) + (u[1] - 0.9).powi(2) - 0.001;
        let run = |threads: usize, seed: u64| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                cma_es(
                    &[0.5, 0.5],
                    &settings(400, seed, true),
                    &f,
                    &|| false,
                    &mut |_| {},
                )
            })
        };
        let (a, b) = (run(1, 7), run(2, 7));
        assert_eq!(a.points, b.points);
        assert_eq!(a.values, b.values);
        assert!(a.falsified && a.first_failure_after.is_some());
        // stops at the first batch with a negative value
        let last_batch = *a.batches.last().unwrap();
        assert!(a.values[..a.values.len()].iter().any(|v| *v < 0.0));
        assert!(
            a.values
                .iter()
                .zip(&a.batches)
                .filter(|(_, b)| **b < last_batch)
                .all(|(v, _)| *v >= 0.0)
        );
        assert_ne!(run(1, 8).points, a.points);
    }

    #[test]
    fn the_budget_is_never_exceeded_and_restarts_double_the_population() {
        // a flat function: CMA-ES stops on TolFun and restarts
        let f = |_: &[f64]| 1.0;
        let t = cma_es(
            &[0.5; 3],
            &settings(500, 3, true),
            &f,
            &|| false,
            &mut |_| {},
        );
        assert!(t.values.len() <= 500);
        assert!(t.restarts >= 1, "{}", t.restarts);
        let first = t.batches.iter().filter(|b| **b == 0).count();
        let last = *t.batches.last().unwrap();
        let last_size = t.batches.iter().filter(|b| **b == last).count();
        assert!(last_size >= 2 * first, "{first} then {last_size}");
    }

    #[test]
    fn random_search_is_seeded_and_counts_its_first_failure_exactly() {
        let f = |u: &[f64]| u[0] - 0.05;
        let a = random_search(2, &settings(300, 5, true), 4, &f, &|| false, &mut |_| {});
        let b = random_search(2, &settings(300, 5, true), 7, &f, &|| false, &mut |_| {});
        let n = a.first_failure_after.unwrap();
        assert!(a.values[n - 1] < 0.0 && a.values[..n - 1].iter().all(|v| *v >= 0.0));
        // the draws do not depend on the batch size
        assert_eq!(a.points[..n], b.points[..n]);
    }

    #[test]
    fn shrink_finds_the_one_parameter_that_matters() {
        // fails when x1 > 0.31, whatever the others
        let mut calls = 0;
        let mut fails = |y: &[f64]| {
            calls += 1;
            y[1] > 0.31
        };
        let x = shrink(
            &[0.8, 0.9, -0.7],
            &[0.0, 0.0, 0.0],
            &[2.0, 2.0, 2.0],
            100,
            &mut fails,
        );
        assert_eq!(x[0], 0.0);
        assert_eq!(x[2], 0.0);
        assert!(x[1] > 0.31 && x[1] < 0.31 + 2.0 / 64.0 + 1e-12, "{}", x[1]);
        assert!(calls <= 3 + 8, "{calls}");
        // the budget holds
        let mut n = 0;
        shrink(&[0.8, 0.9, -0.7], &[0.0; 3], &[2.0; 3], 2, &mut |_| {
            n += 1;
            true
        });
        assert_eq!(n, 2);
    }
}
