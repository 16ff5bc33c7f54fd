//! Merging shards: every shard must come from the same plan, and together they must hold every
//! run of the plan exactly once.
//!
//! A shard is untrusted input (it travels between machines as a CI artifact): every name read
//! from it must be a run ID of the plan (16 hex digits, so a plain name), each run line must
//! agree with its run's `report.json` (the plan, the run, the verdict, the failed checks and
//! every metric the line carries), and only the files of a run page ([`RUN_PAGE_FILES`]), as
//! regular files, are copied, into files that did not exist. The gate is that of the runs'
//! reports.

use super::exec::{RunSummary, ShardInfo, read_jsonl, write_outputs};
use super::{GateMode, SweepGate, fnv_hex};
use crate::report::RUN_PAGE_FILES;
use crate::report::output::{Staging, check_file_target_for, check_target};
use serde_json::Value;
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

/// Reads, checks and merges shard folders into `out` (a folder of its own, checked before any
/// work, see [`check_target`]); returns the gate's verdict and the merged runs (plan order).
pub fn merge(dirs: &[PathBuf], out: &Path, summary_md: Option<&Path>) -> Result<Merged, String> {
    if dirs.is_empty() {
        return Err("merge needs at least one shard folder".into());
    }
    let inputs: Vec<&Path> = dirs.iter().map(|d| d.as_path()).collect();
    if let Some(p) = summary_md {
        check_file_target_for(p, "--summary", &inputs, &[out])?;
    }
    check_target(out, "merge", &inputs)?;
    let mut infos: Vec<ShardInfo> = Vec::new();
    let mut runs: Vec<(RunSummary, PathBuf)> = Vec::new();
    for d in dirs {
        let p = d.join("shard.json");
        let text = std::fs::read_to_string(&p).map_err(|e| {
            format!(
                "{}: cannot read: {e} (is it a finished shard?)",
                p.display()
            )
        })?;
        let info = parse_shard(&p, &text)?;
        let lines = read_jsonl(&d.join("runs.jsonl"))?;
        let expected: HashSet<&String> = info.run_ids.iter().collect();
        let got: HashSet<&String> = lines.iter().map(|s| &s.id).collect();
        if expected != got || lines.len() != info.run_ids.len() {
            return Err(format!(
                "{}: partial shard: shard.json lists {} runs, runs.jsonl holds {}",
                d.display(),
                info.run_ids.len(),
                lines.len()
            ));
        }
        if let Some(first) = infos.first() {
            if first.plan_hash != info.plan_hash || first.plan_ids != info.plan_ids {
                return Err(format!(
                    "{}: comes from another plan ({} vs {})",
                    d.display(),
                    info.plan_hash,
                    first.plan_hash
                ));
            }
            if first.gate != info.gate {
                return Err(format!(
                    "{}: field `gate` differs from that of {}",
                    p.display(),
                    dirs[0].join("shard.json").display()
                ));
            }
        }
        for s in &lines {
            check_line(d, &info, s)?;
        }
        runs.extend(lines.into_iter().map(|s| (s, d.clone())));
        infos.push(info);
    }
    let plan = &infos[0];
    let mut by_id: HashMap<&str, (&RunSummary, &PathBuf)> = HashMap::new();
    for (s, d) in &runs {
        if let Some((_, first)) = by_id.insert(s.id.as_str(), (s, d)) {
            let shard_of = |dir: &Path| {
                infos
                    .iter()
                    .zip(dirs)
                    .find(|(_, x)| x.as_path() == dir)
                    .map_or(String::new(), |(i, _)| {
                        format!("{}/{}", i.shard[0], i.shard[1])
                    })
            };
            return Err(format!(
                "run {} is in more than one shard: {} (shard {}) and {} (shard {}); shards of one plan must share one shard count",
                s.id,
                first.display(),
                shard_of(first),
                d.display(),
                shard_of(d)
            ));
        }
    }
    let missing: Vec<&String> = plan
        .plan_ids
        .iter()
        .filter(|id| !by_id.contains_key(id.as_str()))
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "{} of {} runs are missing, first {}",
            missing.len(),
            plan.plan_ids.len(),
            missing[0]
        ));
    }
    let info = ShardInfo {
        shard: [1, 1],
        run_ids: plan.plan_ids.clone(),
        ..plan.clone()
    };
    let merged: Vec<RunSummary> = plan
        .plan_ids
        .iter()
        .map(|id| by_id[id.as_str()].0.clone())
        .collect();
    // stage the combined output beside `out`, then put it in place at once
    let stage = Staging::new(out, "merge", Some(plan.plan_hash.clone()))?;
    let dir = stage.path().to_path_buf();
    let ok = (|| -> std::io::Result<bool> {
        for id in &plan.plan_ids {
            // an ID of the plan (checked): a plain name, so both stay inside their folders
            let src = by_id[id.as_str()].1.join("runs").join(id);
            if !std::fs::symlink_metadata(&src).is_ok_and(|m| m.is_dir()) {
                continue;
            }
            let dst = dir.join("runs").join(id);
            std::fs::create_dir_all(&dst)?;
            for name in RUN_PAGE_FILES {
                let from = src.join(name);
                if !std::fs::symlink_metadata(&from).is_ok_and(|m| m.is_file()) {
                    continue;
                }
                // a new file in the fresh staging folder: nothing is ever written over
                let mut to = std::fs::OpenOptions::new()
                    .write(true)
                    .create_new(true)
                    .open(dst.join(name))?;
                std::io::copy(&mut std::fs::File::open(&from)?, &mut to)?;
            }
        }
        write_outputs(&dir, &info, &merged)
    })()
    .map_err(|e| format!("{}: cannot write the merged outputs: {e}", out.display()))?;
    stage.commit(&[])?;
    if let Some(p) = summary_md {
        super::exec::write_markdown(p, &info, &merged)
            .map_err(|e| format!("--summary {}: cannot write: {e}", p.display()))?;
    }
    Ok(Merged {
        ok,
        runs: merged,
        gate: info.gate,
    })
}

/// What a merge decided.
pub struct Merged {
    /// Whether the gate passed.
    pub ok: bool,
    /// The runs, in plan order.
    pub runs: Vec<RunSummary>,
    /// The sweep's gate.
    pub gate: super::SweepGate,
}

/// Whether `id` has the form of a run ID: 16 lowercase hex digits (so a plain file name).
fn is_run_id(id: &str) -> bool {
    id.len() == 16
        && id
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

/// Reads a `shard.json`, with messages in the user's words (the field and what it must be),
/// and checks its IDs: run IDs of one plan (the plan hash is that of its IDs), each once, the
/// shard's runs those of its `shard` `[K, N]`.
fn parse_shard(p: &Path, text: &str) -> Result<ShardInfo, String> {
    let shown = p.display();
    let bad = |field: &str, what: &str| format!("{shown}: field `{field}` must be {what}");
    let v: Value = serde_json::from_str(text).map_err(|e| {
        format!(
            "{shown}: corrupt shard description: not valid JSON (line {}, column {})",
            e.line(),
            e.column()
        )
    })?;
    let Some(o) = v.as_object() else {
        return Err(format!(
            "{shown}: corrupt shard description: it must be a JSON object"
        ));
    };
    let get = |f: &str| {
        o.get(f)
            .ok_or_else(|| format!("{shown}: corrupt shard description: field `{f}` is missing"))
    };
    let text_of = |f: &str| -> Result<String, String> {
        get(f)?
            .as_str()
            .map(String::from)
            .ok_or_else(|| bad(f, "text"))
    };
    let whole = |f: &str, x: &Value| {
        x.as_u64()
            .ok_or_else(|| bad(f, "a whole number, 0 or more"))
    };
    let ids = |f: &str| -> Result<Vec<String>, String> {
        let what = "a list of run IDs (16 hex digits each)";
        let list = get(f)?.as_array().ok_or_else(|| bad(f, what))?;
        let mut out = Vec::with_capacity(list.len());
        for x in list {
            match x.as_str() {
                Some(id) if is_run_id(id) => out.push(id.to_string()),
                _ => {
                    return Err(format!(
                        "{shown}: field `{f}` holds {x}, which is not a run ID (16 hex digits); refusing the shard"
                    ));
                }
            }
        }
        Ok(out)
    };
    let sweep = text_of("sweep")?;
    let plan_hash = text_of("plan_hash")?;
    let shard = match get("shard")?.as_array().map(|a| a.as_slice()) {
        Some([k, n]) if k.is_u64() && n.is_u64() => {
            [k.as_u64().unwrap_or(0), n.as_u64().unwrap_or(0)]
        }
        _ => return Err(bad("shard", "a pair [K, N] of whole numbers")),
    };
    let plan_ids = ids("plan_ids")?;
    let run_ids = ids("run_ids")?;
    let seed = whole("seed", get("seed")?)?;
    let g = get("gate")?;
    let mode = match g.get("mode").and_then(Value::as_str) {
        Some("every") => GateMode::Every,
        Some("pass_rate") => GateMode::PassRate,
        _ => return Err(bad("gate.mode", "\"every\" or \"pass_rate\"")),
    };
    let min_pass_rate = match g.get("min_pass_rate") {
        None => 1.0,
        Some(x) => x
            .as_f64()
            .filter(|r| (0.0..=1.0).contains(r))
            .ok_or_else(|| bad("gate.min_pass_rate", "a number from 0 to 1"))?,
    };
    let labels = get("labels")?
        .as_array()
        .and_then(|a| a.iter().map(|x| x.as_str().map(String::from)).collect())
        .ok_or_else(|| bad("labels", "a list of parameter names"))?;
    // the IDs: those of one plan, each once, and this shard's share of it
    if plan_ids.is_empty() || fnv_hex(plan_ids.join(",").as_bytes()) != plan_hash {
        return Err(format!(
            "{shown}: field `plan_ids` does not belong to `plan_hash` {plan_hash:?} (edited?); refusing the shard"
        ));
    }
    if plan_ids.iter().collect::<HashSet<_>>().len() != plan_ids.len() {
        return Err(bad("plan_ids", "a list of distinct run IDs"));
    }
    let [k, n] = shard;
    if n == 0 || k == 0 || k > n {
        return Err(bad("shard", "[K, N] with 1 <= K <= N"));
    }
    let share: Vec<&String> = plan_ids
        .iter()
        .enumerate()
        .filter(|(i, _)| *i as u64 % n == k - 1)
        .map(|(_, id)| id)
        .collect();
    if run_ids.iter().collect::<Vec<_>>() != share {
        return Err(format!(
            "{shown}: field `run_ids` is not the share of shard {k}/{n} of `plan_ids`; refusing the shard"
        ));
    }
    Ok(ShardInfo {
        sweep,
        plan_hash,
        shard: [k as usize, n as usize],
        plan_ids,
        run_ids,
        seed,
        gate: SweepGate {
            mode,
            min_pass_rate,
        },
        labels,
    })
}

/// Checks a run line of shard `dir` against its run's `runs/<id>/report.json`: the plan, the
/// run (ID, index, seed), the gate, the verdict, the failed checks and every metric the line
/// carries. A `pass` or `fail` line needs its report. An `error` line (a run that broke) may
/// have none, as a crashed run has none; it never counts as a pass, and without a report it may
/// carry no metrics.
fn check_line(dir: &Path, info: &ShardInfo, s: &RunSummary) -> Result<(), String> {
    let id = &s.id;
    let refuse = |field: &str, why: &str| {
        format!(
            "{}: run {id}: `{field}` {why}; refusing the shard",
            dir.display()
        )
    };
    if info.plan_ids.get(s.index) != Some(id) {
        return Err(refuse("index", "is not the run's place in the plan"));
    }
    let page = dir.join("runs").join(id);
    let rep_path = page.join(RUN_PAGE_FILES[0]);
    if std::fs::symlink_metadata(&page).is_ok_and(|m| !m.is_dir()) {
        return Err(refuse("runs/<id>", "is not a folder"));
    }
    let rep: Value = match std::fs::symlink_metadata(&rep_path) {
        Ok(m) if m.is_file() => std::fs::read(&rep_path)
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok())
            .ok_or_else(|| refuse("report.json", "is not a readable JSON report"))?,
        Ok(_) => return Err(refuse("report.json", "is not a regular file")),
        Err(_) if s.verdict == "error" => {
            return match s.metrics {
                None => Ok(()),
                Some(_) => Err(refuse(
                    "metrics",
                    "is given for a run that broke and has no report.json",
                )),
            };
        }
        Err(_) => {
            return Err(refuse(
                "verdict",
                "is pass, fail or xfail, but the run has no report.json",
            ));
        }
    };
    let stamp = &rep["sweep"];
    if stamp["plan_hash"].as_str() != Some(info.plan_hash.as_str()) {
        return Err(refuse("plan_hash", "differs from the run's report.json"));
    }
    if stamp["id"].as_str() != Some(id.as_str()) {
        return Err(refuse("id", "differs from the run's report.json"));
    }
    if stamp["index"].as_u64() != Some(s.index as u64) {
        return Err(refuse("index", "differs from the run's report.json"));
    }
    if stamp["seed"].as_u64() != Some(s.seed) {
        return Err(refuse("seed", "differs from the run's report.json"));
    }
    if serde_json::from_value::<SweepGate>(stamp["gate"].clone()).ok() != Some(info.gate.clone()) {
        return Err(refuse("gate", "differs from the run's report.json"));
    }
    match s.verdict.as_str() {
        "error" => {}
        "pass" | "fail" | "xfail" => {
            if rep["verdict"].as_str() != Some(s.verdict.as_str()) {
                return Err(refuse("verdict", "differs from the run's report.json"));
            }
            let failed: Option<Vec<&str>> = rep["checks"].as_array().map(|c| {
                c.iter()
                    .filter(|c| c["passed"] == Value::Bool(false))
                    .filter_map(|c| c["name"].as_str())
                    .collect()
            });
            let line: Vec<&str> = s.failed_checks.iter().map(String::as_str).collect();
            if failed.as_ref() != Some(&line) {
                return Err(refuse("failed_checks", "differ from the run's report.json"));
            }
            if s.metrics.is_none() {
                return Err(refuse("metrics", "are missing"));
            }
        }
        _ => return Err(refuse("verdict", "is not pass, fail, xfail or error")),
    }
    let Some(m) = &s.metrics else { return Ok(()) };
    let num = |ptr: &str| rep.pointer(ptr).and_then(Value::as_f64);
    let len = |ptr: &str| rep.pointer(ptr).and_then(Value::as_array).map(Vec::len);
    let text = |ptr: &str| rep.pointer(ptr).and_then(Value::as_str).map(String::from);
    let same = |a: Option<f64>, b: Option<f64>| match (a.filter(|x| x.is_finite()), b) {
        (Some(a), Some(b)) => (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0),
        (None, None) => true,
        _ => false,
    };
    let body = text("/clearance/body");
    let checks: [(&str, bool); 13] = [
        (
            "clearance_min_m",
            same(
                m.clearance_min_m,
                body.is_some().then(|| num("/clearance/min_m")).flatten(),
            ),
        ),
        ("clearance_body", m.clearance_body == body),
        (
            "clearance_obstacle",
            m.clearance_obstacle.is_none() || m.clearance_obstacle == text("/clearance/obstacle"),
        ),
        (
            "point_clearance_min_m",
            same(m.point_clearance_min_m, num("/clearance/point/min_m")),
        ),
        (
            "final_load_error_m",
            same(Some(m.final_load_error_m), num("/goal/final_load_error_m")),
        ),
        (
            "min_tension_n",
            same(Some(m.min_tension_n), num("/cable/min_tension_n")),
        ),
        ("collisions", Some(m.collisions) == len("/collisions")),
        (
            "slack_events",
            Some(m.slack_events) == len("/cable/slack_events"),
        ),
        (
            "qp_failures",
            Some(m.qp_failures as u64)
                == rep.pointer("/solver/qp_failures").and_then(Value::as_u64),
        ),
        (
            "step_ms_median",
            same(Some(m.step_ms_median), num("/solver/step_ms/median")),
        ),
        (
            "step_ms_max",
            same(Some(m.step_ms_max), num("/solver/step_ms/max")),
        ),
        (
            "mismatch_load_position_rms_m",
            same(
                Some(m.mismatch_load_position_rms_m),
                num("/model_mismatch/one_step/load_position_m/rms").or(Some(0.0)),
            ),
        ),
        (
            "real_time_factor",
            same(Some(m.real_time_factor), num("/timing/real_time_factor")),
        ),
    ];
    if let Some((field, _)) = checks.iter().find(|(_, ok)| !ok) {
        return Err(refuse(
            &format!("metrics.{field}"),
            "differs from the run's report.json",
        ));
    }
    Ok(())
}
