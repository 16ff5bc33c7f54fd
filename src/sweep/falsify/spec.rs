//! The spec of a falsification: its `[falsify]` settings, the problem it reads (the base
//! world and the box of parameters), and the checks of its bounds and budget before any run.

use super::search::first_population;
use crate::report::falsify::Dimension;
use crate::report::gate::Objective;
use crate::sweep::{SweepError, SweepFile, err, get_path, paths_of, set_path};
use crate::world::{World, WorldError, WorldFile};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Most evaluations of one search (and of its baseline).
pub const MAX_EVALS: usize = 10_000;
/// Most evaluations of the shrink.
pub const MAX_SHRINK: usize = 1_000;

/// When the search stops.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum StopRule {
    /// At the first batch with a failing run.
    #[default]
    First,
    /// When the budget is spent, minimizing the robustness after the first failure.
    Budget,
}

/// The `[falsify]` table of a spec.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FalsifySpec {
    /// What to falsify.
    pub objective: Objective,
    /// Evaluations of the search.
    pub budget: usize,
    /// When to stop.
    pub stop: StopRule,
    /// Evaluations of the shrink (0: no shrink; the counterexample is the one found).
    pub shrink_budget: usize,
    /// CMA-ES population of the first run (default `4 + 3 ln n`).
    pub population: Option<usize>,
    /// CMA-ES initial step, in units of the box (0, 1].
    pub sigma: f64,
    /// Also sample the box at random with the same budget, for comparison.
    pub baseline: bool,
}

impl Default for FalsifySpec {
    fn default() -> Self {
        Self {
            objective: Objective::Gate,
            budget: 200,
            stop: StopRule::First,
            shrink_budget: 40,
            population: None,
            sigma: 0.3,
            baseline: true,
        }
    }
}

/// Why a budget below one population is refused: the search would run nothing and report
/// "not falsified".
fn budget_message(budget: usize, smallest: usize, n: usize) -> String {
    format!(
        "{budget} evaluations cannot hold one CMA-ES population ({smallest} for {n} parameter{}): the smallest budget is {smallest}",
        if n == 1 { "" } else { "s" }
    )
}

/// A falsification problem: the base world and the box of parameters.
#[derive(Clone, Debug)]
pub struct Problem {
    /// The spec's name.
    pub name: String,
    /// The spec file.
    pub source: String,
    /// The base world.
    pub base: World,
    base_value: toml::Value,
    /// The parameters.
    pub dims: Vec<Dimension>,
    /// The `[falsify]` settings.
    pub spec: FalsifySpec,
    /// Seed of the search.
    pub seed: u64,
    /// Hash of what determines the search (spec text, base world): the key of its unfinished
    /// folder.
    pub hash: String,
}

impl Problem {
    /// Sets the search budget (`--budget`), refused when it is 0, above [`MAX_EVALS`] or below
    /// one CMA-ES population.
    pub fn set_budget(&mut self, budget: usize) -> Result<(), String> {
        let smallest = first_population(self.dims.len(), self.spec.population);
        if budget > MAX_EVALS {
            return Err(format!("--budget must be at most {MAX_EVALS} evaluations"));
        }
        if budget < smallest {
            return Err(format!(
                "--budget {}",
                budget_message(budget, smallest, self.dims.len())
            ));
        }
        self.spec.budget = budget;
        Ok(())
    }
}

/// Reads a falsification spec, with `--set PATH=VALUE` overrides of its base world (as `run`
/// takes them: the nominal values and the bounds' checks are those of the overridden world).
pub fn load(path: &Path, sets: &[String]) -> Result<Problem, SweepError> {
    let file = path.display().to_string();
    let text = crate::world::read_input(path)?;
    load_str(&text, &file, path.parent().unwrap_or(Path::new(".")), sets)
}

/// Reads falsification spec text; `dir` resolves the base world's relative path.
pub fn load_str(
    text: &str,
    file: &str,
    dir: &Path,
    sets: &[String],
) -> Result<Problem, SweepError> {
    let sweep: SweepFile = toml::from_str(text).map_err(|e| {
        if toml::from_str::<toml::Table>(text).is_ok_and(|t| !t.contains_key("base")) {
            err(
                file,
                text,
                "base",
                "a falsification spec is a sweep file: it names its base world with `base = \"world.toml\"`".into(),
            )
        } else {
            crate::world::parse_error(text, file, &e)
        }
    })?;
    let spec = sweep.falsify.clone().unwrap_or_default();
    let base_name = match (&sweep.base, &sweep.bases) {
        (Some(b), None) => b.clone(),
        (_, Some(_)) => {
            return Err(err(
                file,
                text,
                "bases",
                "a falsification searches one base world: give `base`".into(),
            ));
        }
        (None, None) => {
            return Err(err(
                file,
                text,
                "base",
                "a falsification spec names its base world: `base = \"world.toml\"`".into(),
            ));
        }
    };
    if spec.budget == 0 || spec.budget > MAX_EVALS {
        return Err(err(
            file,
            text,
            "falsify.budget",
            format!("must be between 1 and {MAX_EVALS} evaluations"),
        ));
    }
    if spec.shrink_budget > MAX_SHRINK {
        return Err(err(
            file,
            text,
            "falsify.shrink_budget",
            format!("must be at most {MAX_SHRINK} evaluations"),
        ));
    }
    if !(spec.sigma > 0.0 && spec.sigma <= 1.0) {
        return Err(err(
            file,
            text,
            "falsify.sigma",
            "must be in (0, 1] (a fraction of each parameter's range)".into(),
        ));
    }
    if let Some(p) = spec.population
        && !(2..=1000).contains(&p)
    {
        return Err(err(
            file,
            text,
            "falsify.population",
            "must be between 2 and 1000".into(),
        ));
    }
    if sweep.parameters.is_empty() {
        return Err(err(
            file,
            text,
            "parameters",
            "a falsification needs at least one parameter with bounds".into(),
        ));
    }
    let base = if base_name == "builtin" {
        World::default_world()
    } else {
        let p: PathBuf = dir.join(&base_name);
        World::from_path(&p).map_err(|e| {
            if e.field == "<file>" {
                err(
                    file,
                    text,
                    "base",
                    format!("{}: {}", p.display(), e.message),
                )
            } else {
                e
            }
        })?
    };
    let base = crate::sweep::with_overrides(&base, sets)?;
    let base_value =
        toml::Value::try_from(&base.spec).map_err(|e| err(file, text, "base", e.to_string()))?;
    let mut dims = Vec::new();
    for (i, p) in sweep.parameters.iter().enumerate() {
        let f = |k: &str| format!("parameters[{i}].{k}");
        let paths = paths_of(p, i, file, text)?;
        let (lo, hi, field) = match (&p.uniform, &p.range, &p.values, &p.normal) {
            (Some([lo, hi]), None, None, None) => (*lo, *hi, f("uniform")),
            (None, Some(r), None, None) => (r.start, r.stop, f("range")),
            (None, None, Some(_), None) | (None, None, None, Some(_)) => {
                return Err(err(
                    file,
                    text,
                    &format!("parameters[{i}]"),
                    "a falsification searches between bounds: give `uniform = [lo, hi]` (or a `range`), not `values` or `normal`".into(),
                ));
            }
            _ => {
                return Err(err(
                    file,
                    text,
                    &format!("parameters[{i}]"),
                    "needs bounds: `uniform = [lo, hi]` or `range = {start, stop, step}`".into(),
                ));
            }
        };
        if !(lo.is_finite() && hi.is_finite()) {
            return Err(err(
                file,
                text,
                &field,
                "bounds must be finite numbers".into(),
            ));
        }
        if lo > hi {
            return Err(err(file, text, &field, format!("lo {lo} is above hi {hi}")));
        }
        if lo == hi {
            return Err(err(
                file,
                text,
                &field,
                format!("lo and hi are both {lo}: nothing to search"),
            ));
        }
        let pf = f(if p.path.is_some() { "path" } else { "paths" });
        let current = get_path(&base_value, &paths[0]);
        for path in &paths {
            super::super::check_world_field(&base_value, path, toml::Value::Float(lo))
                .map_err(|m| err(file, text, &pf, m))?;
        }
        let integer = matches!(current, Some(toml::Value::Integer(_)));
        let nominal = match current {
            Some(toml::Value::Integer(n)) => n as f64,
            Some(toml::Value::Float(x)) => x,
            Some(_) => {
                return Err(err(
                    file,
                    text,
                    &pf,
                    format!("`{}` is not a number in the base world", paths[0]),
                ));
            }
            None => lo,
        }
        .clamp(lo, hi);
        dims.push(Dimension {
            label: p.name.clone().unwrap_or_else(|| paths[0].clone()),
            paths,
            lo,
            hi,
            nominal,
            integer,
        });
    }
    let smallest = first_population(dims.len(), spec.population);
    if spec.budget < smallest {
        return Err(err(
            file,
            text,
            "falsify.budget",
            budget_message(spec.budget, smallest, dims.len()),
        ));
    }
    // the overridden base is in the resolved world, so its text names the search
    let hash = crate::sweep::fnv_hex(format!("{text}\n{}", base.resolved_toml()).as_bytes());
    let problem = Problem {
        name: sweep.name.clone(),
        source: file.into(),
        base,
        base_value,
        dims,
        spec,
        seed: sweep.seed,
        hash,
    };
    // every bound on its own, before any run: a value the world rejects is named
    let nominal: Vec<f64> = problem.dims.iter().map(|d| d.nominal).collect();
    problem
        .world_at(&nominal)
        .map_err(|m| err(file, text, "base", format!("the nominal world: {m}")))?;
    for (i, d) in problem.dims.iter().enumerate() {
        for v in [d.lo, d.hi] {
            let mut x = nominal.clone();
            x[i] = v;
            if let Err(PointError::Field(m)) = problem.world_at(&x) {
                let field = if sweep.parameters[i].uniform.is_some() {
                    "uniform"
                } else {
                    "range"
                };
                return Err(err(file, text, &format!("parameters[{i}].{field}"), m));
            }
        }
    }
    Ok(problem)
}

/// Why the world at a point of the box is not a world to run.
#[derive(Clone, Debug, PartialEq)]
pub enum PointError {
    /// A value the world's schema or limits reject: the spec's bounds are wrong.
    Field(String),
    /// The start or the goal meets a plate there (a plate moved onto it): the point is
    /// invalid, the spec is not.
    Blocked(String),
}

impl std::fmt::Display for PointError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PointError::Field(m) | PointError::Blocked(m) => f.write_str(m),
        }
    }
}

impl Problem {
    /// The parameters' values at a point of the unit box (integers rounded).
    pub fn values(&self, u: &[f64]) -> Vec<f64> {
        self.dims
            .iter()
            .zip(u)
            .map(|(d, u)| {
                let v = d.lo + u.clamp(0.0, 1.0) * (d.hi - d.lo);
                if d.integer { v.round() } else { v }
            })
            .collect()
    }

    /// The unit-box point of some values.
    pub fn unit(&self, values: &[f64]) -> Vec<f64> {
        self.dims
            .iter()
            .zip(values)
            .map(|(d, v)| (v - d.lo) / (d.hi - d.lo))
            .collect()
    }

    /// The nominal values.
    pub fn nominal(&self) -> Vec<f64> {
        self.dims.iter().map(|d| d.nominal).collect()
    }

    /// The world at `values`, with the base world's seed (so that `run` replays it bit for
    /// bit).
    pub fn world_at(&self, values: &[f64]) -> Result<World, PointError> {
        let mut v = self.base_value.clone();
        for (d, x) in self.dims.iter().zip(values) {
            let value = if d.integer {
                if *x < 0.0 {
                    return Err(PointError::Field(format!(
                        "{} = {x}: must not be negative",
                        d.label
                    )));
                }
                toml::Value::Integer(x.round() as i64)
            } else {
                toml::Value::Float(*x)
            };
            for p in &d.paths {
                set_path(&mut v, p, value.clone()).map_err(PointError::Field)?;
            }
        }
        let wf: WorldFile = v.try_into().map_err(|e: toml::de::Error| {
            PointError::Field(crate::world::user_message(e.message()))
        })?;
        let shown = |e: WorldError| format!("`{}`: {}", e.field, e.message);
        let w = World::from_spec_unplaced(wf, "", &self.base.source)
            .map_err(|e| PointError::Field(shown(e)))?;
        w.check_start_clear("")
            .map_err(|e| PointError::Blocked(shown(e)))?;
        Ok(w)
    }
}
