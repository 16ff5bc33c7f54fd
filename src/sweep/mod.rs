//! Sweeps: a base world and parameters varied by dotted path, planned into runs with stable IDs.
//!
//! ```toml
//! name = "paper-figures"
//! base = "../paper-fig2.toml"       # relative to the sweep file, or "builtin"
//! seed = 7                          # master seed
//! random_draws = 1                  # draws of the random parameters per grid point
//! [gate]
//! mode = "every"                    # or "pass_rate" with min_pass_rate
//! [[parameters]]
//! name = "gap_m"                    # label (default: the path)
//! paths = ["obstacles.plates[1].at"]  # or path = "..."; several paths get the same value
//! values = [1.7, 1.8]               # or range = {start, stop, step}, uniform = [lo, hi],
//!                                   # normal = {mean, std, min, max}
//! ```
//! The grid is the Cartesian product of the listed values and ranges, in file order; each grid
//! point is combined with `random_draws` draws of the random parameters. A run's ID is a hash
//! (FNV-1a, 64 bit) of its resolved world with the seed zeroed, so it names the world itself; its
//! seed derives from the master seed and the ID, so any run replays alone.

pub mod exec;
pub mod falsify;
pub mod margin;
pub mod merge;
pub mod shard;

pub use crate::report::summary::{GateMode, SweepGate};
use crate::sim::disturbance::stream_seed;
use crate::world::{FieldPath, World, WorldError, WorldFile};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// An error in a sweep file (or in a world it builds): file, line, field and why.
pub type SweepError = WorldError;

/// An inclusive range of values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RangeSpec {
    /// First value.
    pub start: f64,
    /// Last value (included when on the grid).
    pub stop: f64,
    /// Step (> 0).
    pub step: f64,
}

/// A bounded normal distribution (rejection-sampled).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NormalSpec {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
    /// Lower bound.
    pub min: f64,
    /// Upper bound.
    pub max: f64,
}

/// One varied parameter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ParamSpec {
    /// Label in tables (default: the first path).
    #[serde(default)]
    pub name: Option<String>,
    /// A dotted path into the resolved world (`plant_vehicle.mass_load`,
    /// `obstacles.plates[1].at`, `disturbances.wind_force_n[0]`).
    #[serde(default)]
    pub path: Option<String>,
    /// Several paths set to the same value.
    #[serde(default)]
    pub paths: Option<Vec<String>>,
    /// Grid values.
    #[serde(default)]
    #[schemars(with = "Option<Vec<serde_json::Value>>")]
    pub values: Option<Vec<toml::Value>>,
    /// Grid range.
    #[serde(default)]
    pub range: Option<RangeSpec>,
    /// Random: uniform on `[lo, hi]`.
    #[serde(default)]
    pub uniform: Option<[f64; 2]>,
    /// Random: bounded normal.
    #[serde(default)]
    pub normal: Option<NormalSpec>,
}

/// A sweep file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// Sweep name.
    pub name: String,
    /// Base world: a path relative to the sweep file, or `"builtin"`.
    #[serde(default)]
    pub base: Option<String>,
    /// Several base worlds instead of one: the slowest dimension of the grid, labelled `world`;
    /// each a path, or `{ world = "path", expect = "fail" }` to set the world's `expect`.
    #[serde(default)]
    pub bases: Option<Vec<BaseEntry>>,
    /// Master seed.
    #[serde(default)]
    pub seed: u64,
    /// Draws of the random parameters per grid point.
    #[serde(default = "one")]
    pub random_draws: usize,
    /// Gate.
    #[serde(default)]
    pub gate: SweepGate,
    /// Varied parameters.
    #[serde(default)]
    pub parameters: Vec<ParamSpec>,
    /// Settings of `quadpulley falsify` (ignored by `sweep`).
    #[serde(default)]
    pub falsify: Option<falsify::FalsifySpec>,
}

/// One of a sweep's `bases`: a world's path, or a table with its expected verdict.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum BaseEntry {
    /// A path relative to the sweep file, or `"builtin"`.
    Path(String),
    /// `{ world = "path", expect = "fail" }`: the world with its `expect` set (pytest's xfail).
    With(BaseWith),
}

/// A base world with its expected verdict.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BaseWith {
    /// A path relative to the sweep file, or `"builtin"`.
    pub world: String,
    /// The verdict its runs are expected to get (default: the world's own `expect`).
    #[serde(default)]
    pub expect: Option<crate::world::Expect>,
}

fn one() -> usize {
    1
}

/// One planned run.
#[derive(Clone, Debug)]
pub struct PlannedRun {
    /// Position in the plan.
    pub index: usize,
    /// Stable ID (16 hex digits).
    pub id: String,
    /// Its seed.
    pub seed: u64,
    /// Parameter labels and values.
    pub params: Vec<(String, serde_json::Value)>,
    /// The resolved, validated world (seed set).
    pub world: World,
}

/// A planned sweep.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The sweep file as parsed.
    pub spec: SweepFile,
    /// Where it came from.
    pub source: String,
    /// The runs, in plan order.
    pub runs: Vec<PlannedRun>,
    /// Hash of the ordered run IDs.
    pub hash: String,
    /// Labels of the parameters, in file order.
    pub labels: Vec<String>,
}

pub use crate::provenance::fnv_hex;

/// Refuses a dotted `path` that names no field of a world: `value` set there in the resolved
/// world `base` must not meet the schema's "unknown field" (other errors of the value are the
/// runs' to report, with their own values).
pub(crate) fn check_world_field(
    base: &toml::Value,
    path: &str,
    value: toml::Value,
) -> Result<(), String> {
    let mut probe = base.clone();
    set_path(&mut probe, path, value)?;
    match probe.try_into::<WorldFile>() {
        Err(e) if e.message().contains("unknown field") => Err(format!(
            "`{path}` is not a world field: {}",
            crate::world::user_message(e.message())
        )),
        _ => Ok(()),
    }
}

/// Most runs in one plan.
pub const MAX_RUNS: usize = 100_000;

/// Whether a TOML text is a sweep file (it has a top-level `base`).
pub fn is_sweep(text: &str) -> bool {
    toml::from_str::<toml::Table>(text)
        .is_ok_and(|t| t.contains_key("base") || t.contains_key("bases"))
}

/// Sets `path` in a TOML value; `Err` says why the path does not exist (see [`FieldPath`]).
fn set_path(root: &mut toml::Value, path: &str, value: toml::Value) -> Result<(), String> {
    FieldPath::parse(path)?.set(root, value)
}

/// The value at `path`, if there is one.
fn get_path(root: &toml::Value, path: &str) -> Option<toml::Value> {
    FieldPath::parse(path).ok()?.get(root).cloned()
}

/// A world with `--set PATH=VALUE` overrides applied: [`World::with_overrides`].
pub fn with_overrides(world: &World, sets: &[String]) -> Result<World, WorldError> {
    world.with_overrides(sets)
}

fn err(file: &str, text: &str, field: &str, message: String) -> SweepError {
    WorldError::at(text, file, field, message)
}

fn json_of(v: &toml::Value) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or(serde_json::Value::Null)
}

/// Reads and plans a sweep file.
pub fn plan_file(path: &Path) -> Result<Plan, SweepError> {
    let text = crate::world::read_input(path)?;
    plan_str(
        &text,
        &path.display().to_string(),
        path.parent().unwrap_or(Path::new(".")),
    )
}

/// Plans sweep text; `dir` resolves the base world's relative path.
pub fn plan_str(text: &str, file: &str, dir: &Path) -> Result<Plan, SweepError> {
    if let Ok(t) = toml::from_str::<toml::Table>(text)
        && !t.contains_key("base")
        && !t.contains_key("bases")
        && [
            "vehicle",
            "cable",
            "mpc",
            "initial",
            "goal",
            "obstacles",
            "simulation",
            "gate",
        ]
        .iter()
        .any(|k| t.contains_key(*k))
    {
        return Err(err(
            file,
            text,
            "base",
            "this is a world file, not a sweep: give it to `quadpulley run` (or `check`); a sweep names its base world with `base`".into(),
        ));
    }
    let spec: SweepFile =
        toml::from_str(text).map_err(|e| crate::world::parse_error(text, file, &e))?;
    if spec.random_draws == 0 {
        return Err(err(file, text, "random_draws", "must be at least 1".into()));
    }
    if spec.gate.mode == GateMode::PassRate && !(0.0..=1.0).contains(&spec.gate.min_pass_rate) {
        return Err(err(
            file,
            text,
            "gate.min_pass_rate",
            "must be in [0, 1]".into(),
        ));
    }
    type Named = (String, String, Option<crate::world::Expect>);
    let names: Vec<Named> = match (&spec.base, &spec.bases) {
        (Some(b), None) => vec![("base".to_string(), b.clone(), None)],
        (None, Some(bs)) if !bs.is_empty() => bs
            .iter()
            .enumerate()
            .map(|(i, b)| match b {
                BaseEntry::Path(p) => (format!("bases[{i}]"), p.clone(), None),
                BaseEntry::With(w) => (format!("bases[{i}]"), w.world.clone(), w.expect),
            })
            .collect(),
        (Some(_), Some(_)) => {
            return Err(err(
                file,
                text,
                "bases",
                "give `base` or `bases`, not both".into(),
            ));
        }
        _ => {
            return Err(err(
                file,
                text,
                "base",
                "a sweep names its base world: `base = \"world.toml\"` (or `bases = [...]`)".into(),
            ));
        }
    };
    let mut bases: Vec<(String, toml::Value)> = Vec::new();
    for (field, name, expect) in &names {
        let mut w = if name == "builtin" {
            World::default_world()
        } else {
            let p: PathBuf = dir.join(name);
            World::from_path(&p).map_err(|e| {
                if e.field == "<file>" {
                    err(file, text, field, format!("{}: {}", p.display(), e.message))
                } else {
                    e
                }
            })?
        };
        if let Some(e) = expect {
            w.spec.expect = *e;
        }
        let v =
            toml::Value::try_from(&w.spec).map_err(|e| err(file, text, field, e.to_string()))?;
        bases.push((w.spec.name.clone(), v));
    }
    let many = spec.bases.is_some();
    let base_value = bases[0].1.clone();

    // each parameter: its paths, and either grid values or a sampler
    let mut grid: Vec<(usize, Vec<toml::Value>)> = Vec::new();
    let mut random: Vec<usize> = Vec::new();
    let mut labels = Vec::new();
    for (i, p) in spec.parameters.iter().enumerate() {
        let f = |k: &str| format!("parameters[{i}].{k}");
        let paths = paths_of(p, i, file, text)?;
        labels.push(p.name.clone().unwrap_or_else(|| paths[0].clone()));
        // every path must exist in the resolved base world
        let pf = f(if p.path.is_some() { "path" } else { "paths" });
        for path in &paths {
            let value = get_path(&base_value, path).unwrap_or(toml::Value::Float(1.0));
            check_world_field(&base_value, path, value).map_err(|m| err(file, text, &pf, m))?;
        }
        let kinds = [
            p.values.is_some(),
            p.range.is_some(),
            p.uniform.is_some(),
            p.normal.is_some(),
        ];
        if kinds.iter().filter(|k| **k).count() != 1 {
            return Err(err(
                file,
                text,
                &format!("parameters[{i}]"),
                "needs exactly one of `values`, `range`, `uniform`, `normal`".into(),
            ));
        }
        if let Some(v) = &p.values {
            if v.is_empty() {
                return Err(err(
                    file,
                    text,
                    &f("values"),
                    "is empty: the sweep would have no runs".into(),
                ));
            }
            grid.push((i, v.clone()));
        } else if let Some(r) = &p.range {
            if !(r.step > 0.0 && r.step.is_finite() && r.start.is_finite() && r.stop.is_finite())
                || r.stop < r.start
            {
                return Err(err(
                    file,
                    text,
                    &f("range"),
                    "needs finite start <= stop and step > 0".into(),
                ));
            }
            // in floating point: a step of 1e-300 must not wrap the count around to 0
            let count = ((r.stop - r.start) / r.step + 1e-9).floor() + 1.0;
            if !(count <= MAX_RUNS as f64) {
                return Err(err(
                    file,
                    text,
                    &f("range"),
                    format!(
                        "has {count:.3e} values (from {} to {} by {}), more than one plan holds (at most {MAX_RUNS} runs)",
                        r.start, r.stop, r.step
                    ),
                ));
            }
            let n = count as usize;
            grid.push((
                i,
                (0..n)
                    .map(|k| toml::Value::Float(r.start + k as f64 * r.step))
                    .collect(),
            ));
        } else if let Some(u) = p.uniform {
            if !(u[0].is_finite() && u[1].is_finite() && u[1] >= u[0]) {
                return Err(err(
                    file,
                    text,
                    &f("uniform"),
                    "needs finite [lo, hi] with hi >= lo".into(),
                ));
            }
            random.push(i);
        } else if let Some(nm) = &p.normal {
            if !(nm.std >= 0.0 && nm.min <= nm.max && nm.mean.is_finite() && nm.std.is_finite()) {
                return Err(err(
                    file,
                    text,
                    &f("normal"),
                    "needs std >= 0 and min <= max".into(),
                ));
            }
            random.push(i);
        }
    }
    // checked: a 65536^4 grid must not wrap around to a small number
    let total = grid
        .iter()
        .try_fold(1usize, |acc, (_, v)| acc.checked_mul(v.len()))
        .and_then(|g| g.checked_mul(spec.random_draws).map(|t| (g, t)))
        .and_then(|(g, t)| t.checked_mul(bases.len()).map(|t| (g, t)))
        .filter(|(_, t)| *t <= MAX_RUNS);
    let Some((grid_points, total)) = total else {
        let approx: f64 =
            grid.iter().map(|(_, v)| v.len() as f64).product::<f64>() * spec.random_draws as f64;
        return Err(err(
            file,
            text,
            if spec.random_draws > MAX_RUNS {
                "random_draws"
            } else {
                "parameters"
            },
            format!("{approx:.3e} runs is beyond what one plan holds (at most {MAX_RUNS})"),
        ));
    };

    if many {
        labels.insert(0, "world".to_string());
    }
    let mut runs = Vec::with_capacity(total);
    let mut ids = std::collections::HashSet::new();
    for (bi, (bname, bvalue)) in bases.iter().enumerate() {
        for g0 in 0..grid_points {
            // the random streams of base `bi` follow those of the bases before it
            let g = bi * grid_points + g0;
            // mixed-radix digits, first parameter slowest
            let mut rem = g0;
            let mut choice = vec![0usize; grid.len()];
            for (slot, (_, vals)) in grid.iter().enumerate().rev() {
                choice[slot] = rem % vals.len();
                rem /= vals.len();
            }
            for d in 0..spec.random_draws {
                let mut value = bvalue.clone();
                let mut params = Vec::new();
                if many {
                    params.push((
                        "world".to_string(),
                        serde_json::Value::String(bname.clone()),
                    ));
                }
                let mut assigned: Vec<(usize, toml::Value)> = grid
                    .iter()
                    .zip(&choice)
                    .map(|((i, vals), c)| (*i, vals[*c].clone()))
                    .collect();
                for &i in &random {
                    let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(
                        spec.seed,
                        1_000 + (g * spec.random_draws + d) as u64 * 1_000 + i as u64,
                    ));
                    assigned.push((i, toml::Value::Float(sample(&spec.parameters[i], &mut rng))));
                }
                assigned.sort_by_key(|a| a.0);
                for (i, v) in assigned {
                    for path in param_paths(&spec.parameters[i]).expect("checked") {
                        set_path(&mut value, &path, v.clone())
                            .map_err(|m| err(file, text, &format!("parameters[{i}]"), m))?;
                    }
                    params.push((labels[i + usize::from(many)].clone(), json_of(&v)));
                }
                let index = runs.len();
                let field = format!(
                    "parameters (run {index}: {})",
                    params
                        .iter()
                        .map(|(k, v)| format!("{k} = {v}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
                let mut wf: WorldFile = value.try_into().map_err(|e: toml::de::Error| {
                    err(file, text, &field, crate::world::user_message(e.message()))
                })?;
                wf.simulation.seed = 0;
                // the ID names the physics: neither the seed nor the expected verdict
                let expect = std::mem::take(&mut wf.expect);
                let world =
                    World::from_spec(wf, "", &format!("{file} run {index}")).map_err(|e| {
                        err(file, text, &field, format!("`{}`: {}", e.field, e.message))
                    })?;
                let id = fnv_hex(world.resolved_toml().as_bytes());
                if !ids.insert(id.clone()) {
                    return Err(err(
                        file,
                        text,
                        "parameters",
                        format!("run {index} repeats another run's world (ID {id})"),
                    ));
                }
                let seed = stream_seed(spec.seed, u64::from_str_radix(&id, 16).expect("hex"));
                let mut world = world;
                world.spec.simulation.seed = seed;
                world.spec.expect = expect;
                // name the run after the sweep (set after the ID: the ID names the physics only)
                world.spec.name = format!("{}-{}", spec.name, id);
                world.spec.description = format!(
                    "sweep {} run {index}: {}",
                    spec.name,
                    params
                        .iter()
                        .map(|(k, v)| format!("{k} = {v}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
                runs.push(PlannedRun {
                    index,
                    id,
                    seed,
                    params,
                    world,
                });
            }
        }
    }
    if runs.is_empty() {
        return Err(err(
            file,
            text,
            "parameters",
            "the sweep has no runs".into(),
        ));
    }
    let hash = fnv_hex(
        runs.iter()
            .map(|r| r.id.as_str())
            .collect::<Vec<_>>()
            .join(",")
            .as_bytes(),
    );
    Ok(Plan {
        spec,
        source: file.into(),
        runs,
        hash,
        labels,
    })
}

/// Parameter `i`'s paths, or the error that it has none.
fn paths_of(p: &ParamSpec, i: usize, file: &str, text: &str) -> Result<Vec<String>, SweepError> {
    param_paths(p).ok_or_else(|| {
        err(
            file,
            text,
            &format!("parameters[{i}]"),
            "needs `path` or `paths`".into(),
        )
    })
}

fn param_paths(p: &ParamSpec) -> Option<Vec<String>> {
    match (&p.path, &p.paths) {
        (Some(a), None) => Some(vec![a.clone()]),
        (None, Some(v)) if !v.is_empty() => Some(v.clone()),
        _ => None,
    }
}

fn sample(p: &ParamSpec, rng: &mut ChaCha8Rng) -> f64 {
    if let Some([lo, hi]) = p.uniform {
        return lo + (hi - lo) * rng.random::<f64>();
    }
    let n = p.normal.as_ref().expect("a random parameter");
    truncated_normal(n, rng.random::<f64>())
}

/// The draw of N(mean, std) truncated to [min, max] at probability `u` in [0, 1), by inverting
/// its distribution function: exact whatever the mass inside the bounds, where a rejection
/// sampler gives up far in a tail. Worked on the side of the mean where the bounds lie, so that
/// a tail's probabilities do not round to 1.
fn truncated_normal(n: &NormalSpec, u: f64) -> f64 {
    if n.std == 0.0 {
        return n.mean.clamp(n.min, n.max);
    }
    let z = |x: f64| (x - n.mean) / (n.std * std::f64::consts::SQRT_2);
    let upper = n.min > n.mean;
    // increasing in x below the mean (the distribution function), decreasing above it (the
    // survival function); both are exact in their tails
    let f = |x: f64| {
        if upper {
            0.5 * libm::erfc(z(x))
        } else {
            0.5 * libm::erfc(-z(x))
        }
    };
    // an infinite bound: 40 deviations hold every double's worth of the mass
    let lo = n.min.max(n.mean - 40.0 * n.std);
    let hi = n.max.min(n.mean + 40.0 * n.std);
    if lo >= hi {
        return if (n.min - n.mean).abs() <= (n.max - n.mean).abs() {
            n.min
        } else {
            n.max
        };
    }
    let (flo, fhi) = (f(lo), f(hi));
    if flo == fhi {
        // beyond what doubles resolve: the mass sits at the bound nearest the mean
        return if upper { lo } else { hi };
    }
    let target = flo + u * (fhi - flo);
    let (mut a, mut b) = (lo, hi);
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if m <= a || m >= b {
            break;
        }
        // f is monotone: keep the side whose end brackets the target
        if (f(m) - target) * (fhi - flo) < 0.0 {
            a = m;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

impl Plan {
    /// Finds a run by ID.
    pub fn run(&self, id: &str) -> Option<&PlannedRun> {
        self.runs.iter().find(|r| r.id == id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SWEEP: &str = "name = \"t\"\nbase = \"builtin\"\nseed = 3\nrandom_draws = 2\n[[parameters]]\nname = \"gap\"\npath = \"obstacles.plates[1].at\"\nvalues = [1.7, 1.8]\n[[parameters]]\npath = \"plant_vehicle.mass_load\"\nuniform = [0.08, 0.12]\n";

    #[test]
    fn truncated_normal_draws_have_the_closed_form_mean_even_far_in_a_tail() {
        // E[X | a <= X <= b] = mean + std (phi(alpha) - phi(beta)) / (Phi(beta) - Phi(alpha))
        let closed = |n: &NormalSpec| {
            let phi = |x: f64| (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt();
            let cdf = |x: f64| 0.5 * libm::erfc(-x / std::f64::consts::SQRT_2);
            let sf = |x: f64| 0.5 * libm::erfc(x / std::f64::consts::SQRT_2);
            let (a, b) = ((n.min - n.mean) / n.std, (n.max - n.mean) / n.std);
            let mass = if a > 0.0 {
                sf(a) - sf(b)
            } else {
                cdf(b) - cdf(a)
            };
            n.mean + n.std * (phi(a) - phi(b)) / mass
        };
        for (mean, std, min, max) in [
            (0.0, 1.0, -1.0, 2.0),
            (0.0, 1.0, 1.0, 3.0),
            (5.0, 0.1, 3.0, 4.9),
            // 10 deviations out: a rejection sampler of 1,000 tries returned the clamped mean
            (0.0, 1.0, 10.0, 11.0),
        ] {
            let n = NormalSpec {
                mean,
                std,
                min,
                max,
            };
            let k = 20_000;
            let draws: Vec<f64> = (0..k)
                .map(|i| truncated_normal(&n, (i as f64 + 0.5) / k as f64))
                .collect();
            assert!(draws.iter().all(|x| (min..=max).contains(x)), "{n:?}");
            let m = draws.iter().sum::<f64>() / k as f64;
            assert!(
                (m - closed(&n)).abs() < 1e-3 * std,
                "{n:?}: {m} vs {}",
                closed(&n)
            );
        }
        let n = NormalSpec {
            mean: 1.0,
            std: 0.0,
            min: 0.0,
            max: 0.5,
        };
        assert_eq!(truncated_normal(&n, 0.3), 0.5);
    }

    #[test]
    fn plan_is_deterministic_and_ids_are_stable() {
        let a = plan_str(SWEEP, "t.toml", Path::new(".")).unwrap();
        let b = plan_str(SWEEP, "t.toml", Path::new(".")).unwrap();
        assert_eq!(a.runs.len(), 4);
        assert_eq!(a.hash, b.hash);
        let ids: Vec<_> = a.runs.iter().map(|r| (&r.id, r.seed)).collect();
        assert_eq!(
            ids,
            b.runs.iter().map(|r| (&r.id, r.seed)).collect::<Vec<_>>()
        );
        assert_eq!(a.runs[0].world.plates[1].at, 1.7);
        assert_eq!(a.runs[2].world.plates[1].at, 1.8);
        let m = a.runs[0].world.spec.plant_vehicle.mass_load.unwrap();
        assert!((0.08..=0.12).contains(&m));
        // a different master seed draws other masses, so other IDs
        let c = plan_str(
            &SWEEP.replace("seed = 3", "seed = 4"),
            "t.toml",
            Path::new("."),
        )
        .unwrap();
        assert_ne!(c.hash, a.hash);
    }

    #[test]
    fn bad_parameter_paths_are_located() {
        let bad = SWEEP.replace("obstacles.plates[1].at", "obstacles.plates[5].at");
        let e = plan_str(&bad, "t.toml", Path::new(".")).unwrap_err();
        assert_eq!(e.field, "parameters[0].path", "{e}");
        assert_eq!(e.line, Some(7), "{e}");
        let bad = SWEEP.replace("plant_vehicle.mass_load", "plant_vehicle.mass_lod");
        let e = plan_str(&bad, "t.toml", Path::new(".")).unwrap_err();
        assert!(e.message.contains("mass_lod"), "{e}");
        let empty = SWEEP.replace("values = [1.7, 1.8]", "values = []");
        let e = plan_str(&empty, "t.toml", Path::new(".")).unwrap_err();
        assert!(e.message.contains("no runs"), "{e}");
        // a value the world rejects names the run and the field
        let neg = SWEEP.replace("uniform = [0.08, 0.12]", "values = [-1.0]");
        let e = plan_str(&neg, "t.toml", Path::new(".")).unwrap_err();
        assert!(e.message.contains("plant_vehicle.mass_load"), "{e}");
    }
}
