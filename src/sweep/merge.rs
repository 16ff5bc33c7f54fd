//! Merging shards: every shard must come from the same plan, and together they must hold every
//! run of the plan exactly once.

use super::exec::{RunSummary, ShardInfo, read_jsonl, write_outputs};
use crate::report::output::{Staging, check_file_target, check_target};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Reads, checks and merges shard folders into `out` (a folder of its own, checked before any
/// work, see [`check_target`]); returns the gate's verdict.
pub fn merge(dirs: &[PathBuf], out: &Path, summary_md: Option<&Path>) -> Result<bool, String> {
    if dirs.is_empty() {
        return Err("merge needs at least one shard folder".into());
    }
    let inputs: Vec<&Path> = dirs.iter().map(|d| d.as_path()).collect();
    check_target(out, "merge", &inputs)?;
    if let Some(p) = summary_md {
        check_file_target(p, "--summary")?;
    }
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
        let info: ShardInfo = serde_json::from_str(&text)
            .map_err(|e| format!("{}: corrupt shard description: {e}", p.display()))?;
        let lines = read_jsonl(&d.join("runs.jsonl"))?;
        let expected: std::collections::HashSet<&String> = info.run_ids.iter().collect();
        let got: std::collections::HashSet<&String> = lines.iter().map(|s| &s.id).collect();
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
        }
        runs.extend(lines.into_iter().map(|s| (s, d.clone())));
        infos.push(info);
    }
    let plan = &infos[0];
    let mut by_id: HashMap<&str, (&RunSummary, &PathBuf)> = HashMap::new();
    for (s, d) in &runs {
        if by_id.insert(s.id.as_str(), (s, d)).is_some() {
            return Err(format!("run {} is in more than one shard", s.id));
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
            let src = by_id[id.as_str()].1.join("runs").join(id);
            if src.is_dir() {
                let dst = dir.join("runs").join(id);
                std::fs::create_dir_all(&dst)?;
                for e in std::fs::read_dir(&src)? {
                    let e = e?;
                    if e.file_type()?.is_file() {
                        std::fs::copy(e.path(), dst.join(e.file_name()))?;
                    }
                }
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
    Ok(ok)
}
