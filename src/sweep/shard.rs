//! Which shard a process computes: `--shard K/N`, or a scheduler's environment.
//!
//! A shard is named by the plan, not by the array's shape: the count N is fixed (`--shards N`
//! or `QUADPULLEY_SHARDS`) wherever the environment cannot tell it, and a Slurm task's index is
//! `(SLURM_ARRAY_TASK_ID - base) / step + 1`, so a resubmitted task runs its own shard.
//! Conventions: shards are 1-based; Slurm's base is `QUADPULLEY_SHARD_BASE` or
//! `SLURM_ARRAY_TASK_MIN`, its step `QUADPULLEY_SHARD_STEP` or `SLURM_ARRAY_TASK_STEP` (or 1);
//! a Kubernetes `JOB_COMPLETION_INDEX` is 0-based, GitLab's `CI_NODE_INDEX` 1-based.

/// The shard this process computes, and where it came from (for every message about it).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Shard {
    /// 1-based index.
    pub k: usize,
    /// Shard count.
    pub n: usize,
    /// The variables (or option) it was read from, with their values.
    pub from: String,
}

impl Shard {
    /// The whole plan.
    pub fn whole() -> Shard {
        Shard {
            k: 1,
            n: 1,
            from: String::new(),
        }
    }

    /// Whether it holds only part of the plan (its gate is then the merge's).
    pub fn partial(&self) -> bool {
        self.n > 1
    }

    /// "shard 2/3 (from ...)".
    pub fn describe(&self) -> String {
        if self.from.is_empty() {
            return "the whole plan".into();
        }
        format!("shard {}/{} (from {})", self.k, self.n, self.from)
    }
}

/// Parses `--shard K/N` (1-based).
pub fn parse(s: &str) -> Result<Shard, String> {
    let bad = || format!("--shard `{s}`: expected K/N with 1 <= K <= N");
    let (k, n) = s.split_once('/').ok_or_else(bad)?;
    let (k, n): (usize, usize) = (
        k.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if k == 0 || n == 0 || k > n {
        return Err(bad());
    }
    Ok(Shard {
        k,
        n,
        from: format!("--shard {k}/{n}"),
    })
}

/// A variable read as a whole number: `None` when unset or empty, an error naming it when it is
/// not a number (never wrapped around, never ignored).
fn num(get: &dyn Fn(&str) -> Option<String>, name: &str) -> Result<Option<u64>, String> {
    match get(name) {
        None => Ok(None),
        Some(v) if v.trim().is_empty() => Ok(None),
        Some(v) => v.trim().parse::<u64>().map(Some).map_err(|_| {
            format!("--shard-from-env: {name}=`{v}` is not a whole number (0 or more)")
        }),
    }
}

/// The shard from a scheduler's environment (`get` reads a variable), with the count from
/// `--shards` (`flag`) or `QUADPULLEY_SHARDS`.
pub fn from_env(
    get: &dyn Fn(&str) -> Option<String>,
    flag: Option<usize>,
) -> Result<Shard, String> {
    let var = |name: &str| num(get, name);
    // the fixed count, from the option and/or the variable, which must agree
    let env_n = var("QUADPULLEY_SHARDS")?;
    let fixed: Option<(u64, String)> = match (flag, env_n) {
        (Some(f), Some(e)) if f as u64 != e => {
            return Err(format!(
                "--shard-from-env: --shards {f} and QUADPULLEY_SHARDS={e} disagree; give one"
            ));
        }
        (Some(f), _) => Some((f as u64, format!("--shards {f}"))),
        (None, Some(e)) => Some((e, format!("QUADPULLEY_SHARDS={e}"))),
        (None, None) => None,
    };
    if let Some((0, w)) = &fixed {
        return Err(format!(
            "--shard-from-env: {w}: there must be at least 1 shard"
        ));
    }
    let found: Vec<&str> = [
        "SLURM_ARRAY_TASK_ID",
        "JOB_COMPLETION_INDEX",
        "CI_NODE_INDEX",
    ]
    .into_iter()
    .filter(|v| get(v).is_some_and(|s| !s.trim().is_empty()))
    .collect();
    if found.len() > 1 {
        return Err(format!(
            "--shard-from-env: {} are all set: which scheduler started this process cannot be told (stale variables of an outer job?); unset the others",
            found.join(" and ")
        ));
    }
    let done = |k: u64, n: u64, from: Vec<String>| -> Result<Shard, String> {
        Ok(Shard {
            k: usize::try_from(k).map_err(|_| "--shard-from-env: shard index too large")?,
            n: usize::try_from(n).map_err(|_| "--shard-from-env: shard count too large")?,
            from: from.join(", "),
        })
    };
    match found.first().copied() {
        Some("SLURM_ARRAY_TASK_ID") => slurm(&var, fixed, &done),
        Some("JOB_COMPLETION_INDEX") => {
            let idx = var("JOB_COMPLETION_INDEX")?.unwrap_or(0);
            let Some((n, w)) = fixed else {
                return Err(format!(
                    "--shard-from-env: JOB_COMPLETION_INDEX={idx} (a Kubernetes indexed Job) does not tell the shard count: pass --shards N or set QUADPULLEY_SHARDS to the Job's completions"
                ));
            };
            if idx >= n {
                return Err(format!(
                    "--shard-from-env: JOB_COMPLETION_INDEX={idx} with {w}: shard {}/{n} does not exist (indices 0..{} are shards 1..{n}); set the Job's completions to {n}",
                    idx + 1,
                    n - 1
                ));
            }
            done(idx + 1, n, vec![format!("JOB_COMPLETION_INDEX={idx}"), w])
        }
        Some(_) => {
            let idx = var("CI_NODE_INDEX")?.unwrap_or(0);
            let total = var("CI_NODE_TOTAL")?;
            let (n, mut from) = match (total, fixed) {
                (Some(t), Some((n, w))) if t != n => {
                    return Err(format!(
                        "--shard-from-env: CI_NODE_TOTAL={t} and {w} disagree; give `parallel: {n}` or drop {w}"
                    ));
                }
                (Some(t), _) => (t, vec![format!("CI_NODE_TOTAL={t}")]),
                (None, Some((n, w))) => (n, vec![w]),
                (None, None) => {
                    return Err(format!(
                        "--shard-from-env: CI_NODE_INDEX={idx} without CI_NODE_TOTAL: pass --shards N or set QUADPULLEY_SHARDS"
                    ));
                }
            };
            if idx == 0 || idx > n {
                return Err(format!(
                    "--shard-from-env: CI_NODE_INDEX={idx} with {}: GitLab's node index runs from 1 to the total",
                    from.join(", ")
                ));
            }
            from.insert(0, format!("CI_NODE_INDEX={idx}"));
            done(idx, n, from)
        }
        None => Err("--shard-from-env: found none of SLURM_ARRAY_TASK_ID (a Slurm array), JOB_COMPLETION_INDEX (a Kubernetes indexed Job), CI_NODE_INDEX (GitLab's `parallel:`)".into()),
    }
}

type Done<'a> = &'a dyn Fn(u64, u64, Vec<String>) -> Result<Shard, String>;

/// A Slurm array task's shard.
fn slurm(
    var: &dyn Fn(&str) -> Result<Option<u64>, String>,
    fixed: Option<(u64, String)>,
    done: Done,
) -> Result<Shard, String> {
    let id = var("SLURM_ARRAY_TASK_ID")?.unwrap_or(0);
    let (min, max, count) = (
        var("SLURM_ARRAY_TASK_MIN")?,
        var("SLURM_ARRAY_TASK_MAX")?,
        var("SLURM_ARRAY_TASK_COUNT")?,
    );
    let mut from = vec![format!("SLURM_ARRAY_TASK_ID={id}")];
    let (base, base_explicit) = match (var("QUADPULLEY_SHARD_BASE")?, min) {
        (Some(b), _) => {
            from.push(format!("QUADPULLEY_SHARD_BASE={b}"));
            (b, true)
        }
        (None, Some(m)) => {
            from.push(format!("SLURM_ARRAY_TASK_MIN={m}"));
            (m, false)
        }
        (None, None) => {
            return Err(format!(
                "--shard-from-env: SLURM_ARRAY_TASK_ID={id} without SLURM_ARRAY_TASK_MIN: set QUADPULLEY_SHARD_BASE to the array's first task ID"
            ));
        }
    };
    let slurm_step = var("SLURM_ARRAY_TASK_STEP")?;
    let step = match (var("QUADPULLEY_SHARD_STEP")?, slurm_step) {
        (Some(s), Some(ss)) if ss > 1 && ss != s => {
            // Slurm reports a step above 1 only for a stepped range `A-B:S` (a resubmitted
            // task or a list reports 1): a fixed step that disagrees would put shards where
            // the array has no task
            return Err(format!(
                "--shard-from-env: the array steps by {ss} (SLURM_ARRAY_TASK_STEP) but QUADPULLEY_SHARD_STEP={s}: export QUADPULLEY_SHARD_STEP={ss} for the array and its merge"
            ));
        }
        (Some(s), _) => {
            from.push(format!("QUADPULLEY_SHARD_STEP={s}"));
            s
        }
        (None, Some(s)) => {
            from.push(format!("SLURM_ARRAY_TASK_STEP={s}"));
            s
        }
        (None, None) => 1,
    };
    if step == 0 {
        return Err(format!(
            "--shard-from-env: a step of 0 ({})",
            from.join(", ")
        ));
    }
    // a range `MIN-MAX:STEP` as a whole, as opposed to a list or a part of the array
    let range = match (min, max, count) {
        (Some(lo), Some(hi), Some(c)) => {
            hi >= lo && (hi - lo) % step == 0 && (hi - lo) / step + 1 == c
        }
        _ => false,
    };
    let n = match fixed {
        Some((n, w)) => {
            // a part of an array (a resubmitted task) says nothing of where the shards start
            if !base_explicit && count.is_some_and(|c| c < n) {
                return Err(format!(
                    "--shard-from-env: this array has {} task(s) (SLURM_ARRAY_TASK_COUNT) for {w}: a partial array (a resubmitted task?) cannot tell which task ID is shard 1; set QUADPULLEY_SHARD_BASE to the first task ID of the full array (0 for --array=0-{})",
                    count.unwrap_or(0),
                    n - 1
                ));
            }
            from.push(w);
            n
        }
        None => match count {
            Some(c) if range && c > 1 && !base_explicit => {
                from.push(format!("SLURM_ARRAY_TASK_COUNT={c}"));
                c
            }
            _ => {
                let why = match count {
                    Some(1) => "an array of one task (a resubmitted task?)".to_string(),
                    Some(_) if !range => "an array listing task IDs, not a range".into(),
                    None => "no SLURM_ARRAY_TASK_COUNT".into(),
                    _ => "an explicit QUADPULLEY_SHARD_BASE".into(),
                };
                return Err(format!(
                    "--shard-from-env: {} with {why} does not tell the shard count: pass --shards N or set QUADPULLEY_SHARDS (and QUADPULLEY_SHARD_BASE, so a resubmitted task keeps its shard)",
                    from.join(", ")
                ));
            }
        },
    };
    let mapping = || {
        let shown: Vec<String> = (0..n.min(6))
            .map(|i| (base + i * step).to_string())
            .collect();
        format!(
            "shard K is task {base} + (K - 1) x {step}: tasks {}{} for shards 1..{n}",
            shown.join(", "),
            if n > 6 { ", ..." } else { "" }
        )
    };
    if id < base || (id - base) % step != 0 || (id - base) / step >= n {
        return Err(format!(
            "--shard-from-env: task {id} is no shard ({}); {}; submit the array with those task IDs",
            from.join(", "),
            mapping()
        ));
    }
    done((id - base) / step + 1, n, from)
}

/// The CPUs this process may use: the affinity mask and cgroup quota (which std's
/// `available_parallelism` reads), and no more than Slurm's `SLURM_CPUS_PER_TASK` (a 1-CPU task
/// under `TaskPlugin=task/none` sees every core).
pub fn cpus(get: &dyn Fn(&str) -> Option<String>) -> usize {
    let seen = std::thread::available_parallelism().map_or(1, |n| n.get());
    match get("SLURM_CPUS_PER_TASK").and_then(|v| v.trim().parse::<usize>().ok()) {
        Some(c) if c >= 1 => seen.min(c),
        _ => seen,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(vars: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let m: std::collections::HashMap<String, String> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |k: &str| m.get(k).cloned()
    }

    /// Slurm's variables for task `id` of `--array=lo-hi:step` (as sbatch sets them).
    fn array(id: u64, lo: u64, hi: u64, step: u64, count: u64) -> Vec<(String, String)> {
        [
            ("SLURM_ARRAY_TASK_ID", id),
            ("SLURM_ARRAY_TASK_MIN", lo),
            ("SLURM_ARRAY_TASK_MAX", hi),
            ("SLURM_ARRAY_TASK_STEP", step),
            ("SLURM_ARRAY_TASK_COUNT", count),
        ]
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
    }

    fn shard(
        vars: &[(String, String)],
        extra: &[(&str, &str)],
        flag: Option<usize>,
    ) -> Result<(usize, usize), String> {
        let mut all: Vec<(&str, &str)> =
            vars.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
        all.extend_from_slice(extra);
        from_env(&env(&all), flag).map(|s| (s.k, s.n))
    }

    #[test]
    fn contiguous_offset_and_stepped_arrays_cover_every_shard() {
        for id in 0..3 {
            assert_eq!(
                shard(&array(id, 0, 2, 1, 3), &[], None),
                Ok((id as usize + 1, 3))
            );
            assert_eq!(
                shard(&array(id + 5, 5, 7, 1, 3), &[], None),
                Ok((id as usize + 1, 3))
            );
            assert_eq!(
                shard(&array(2 * id, 0, 4, 2, 3), &[], None),
                Ok((id as usize + 1, 3))
            );
        }
    }

    #[test]
    fn a_fixed_step_that_disagrees_with_a_stepped_array_is_refused() {
        // sbatch --array=0-4:2 with the script's QUADPULLEY_SHARD_STEP=1: task 2 would run
        // shard 3 and task 4 none (seen on a real Slurm 22.05)
        let fixed = [
            ("QUADPULLEY_SHARDS", "3"),
            ("QUADPULLEY_SHARD_BASE", "0"),
            ("QUADPULLEY_SHARD_STEP", "1"),
        ];
        let e = shard(&array(2, 0, 4, 2, 3), &fixed, None).unwrap_err();
        assert!(e.contains("export QUADPULLEY_SHARD_STEP=2"), "{e}");
        let fixed2 = [fixed[0], fixed[1], ("QUADPULLEY_SHARD_STEP", "2")];
        assert_eq!(shard(&array(2, 0, 4, 2, 3), &fixed2, None), Ok((2, 3)));
        // its task 2 resubmitted alone (Slurm reports a step of 1) keeps shard 2
        assert_eq!(shard(&array(2, 2, 2, 1, 1), &fixed2, None), Ok((2, 3)));
    }

    #[test]
    fn a_resubmitted_task_keeps_its_shard_or_is_refused() {
        // sbatch --array=1 of a 0-2 array: MIN=1, COUNT=1
        let one = array(1, 1, 1, 1, 1);
        let e = shard(&one, &[], None).unwrap_err();
        assert!(e.contains("--shards N") && e.contains("one task"), "{e}");
        let e = shard(&one, &[], Some(3)).unwrap_err();
        assert!(e.contains("QUADPULLEY_SHARD_BASE"), "{e}");
        assert_eq!(
            shard(&one, &[("QUADPULLEY_SHARD_BASE", "0")], Some(3)),
            Ok((2, 3))
        );
        let one = array(4, 4, 4, 1, 1);
        let fixed = [
            ("QUADPULLEY_SHARD_BASE", "0"),
            ("QUADPULLEY_SHARD_STEP", "2"),
            ("QUADPULLEY_SHARDS", "3"),
        ];
        assert_eq!(shard(&one, &fixed, None), Ok((3, 3)));
    }

    #[test]
    fn lists_and_inconsistent_variables_are_refused_with_the_mapping() {
        // --array=0,1,5 (Slurm gives a step of 1 for a list)
        let e = shard(&array(5, 0, 5, 1, 3), &[], None).unwrap_err();
        assert!(e.contains("listing task IDs"), "{e}");
        let e = shard(&array(5, 0, 5, 1, 3), &[], Some(3)).unwrap_err();
        assert!(
            e.contains("task 5 is no shard") && e.contains("tasks 0, 1, 2 for shards 1..3"),
            "{e}"
        );
        assert_eq!(shard(&array(1, 0, 5, 1, 3), &[], Some(3)), Ok((2, 3)));
        // below the start: no wrap-around
        let e = shard(&array(1, 4, 6, 1, 3), &[], None).unwrap_err();
        assert!(e.contains("task 1 is no shard"), "{e}");
        let e = shard(
            &array(1, 0, 2, 1, 3),
            &[("SLURM_ARRAY_TASK_MIN", "x")],
            None,
        );
        assert!(e.is_err());
        let e = shard(
            &array(1, 0, 2, 1, 3),
            &[("QUADPULLEY_SHARDS", "4")],
            Some(3),
        )
        .unwrap_err();
        assert!(e.contains("disagree"), "{e}");
    }

    #[test]
    fn kubernetes_and_gitlab() {
        let k8s = |i: &str, n: Option<usize>| {
            from_env(&env(&[("JOB_COMPLETION_INDEX", i)]), n).map(|s| (s.k, s.n))
        };
        assert_eq!(k8s("0", Some(3)), Ok((1, 3)));
        assert!(k8s("0", None).unwrap_err().contains("--shards N"));
        assert!(
            k8s("3", Some(3))
                .unwrap_err()
                .contains("shard 4/3 does not exist")
        );
        let gl =
            |i: &str, t: &str| from_env(&env(&[("CI_NODE_INDEX", i), ("CI_NODE_TOTAL", t)]), None);
        let s = gl("2", "3").unwrap();
        assert_eq!((s.k, s.n), (2, 3));
        assert_eq!(
            s.describe(),
            "shard 2/3 (from CI_NODE_INDEX=2, CI_NODE_TOTAL=3)"
        );
        assert!(gl("0", "3").is_err() && gl("4", "3").is_err());
        assert_eq!(Shard::whole().describe(), "the whole plan");
        let both = env(&[
            ("CI_NODE_INDEX", "1"),
            ("CI_NODE_TOTAL", "2"),
            ("SLURM_ARRAY_TASK_ID", "0"),
        ]);
        assert!(from_env(&both, None).unwrap_err().contains("are all set"));
    }

    #[test]
    fn slurm_cpus_per_task_caps_the_cpus() {
        assert_eq!(cpus(&env(&[("SLURM_CPUS_PER_TASK", "1")])), 1);
        assert!(cpus(&env(&[])) >= 1);
    }
}
