//! The outputs of a falsification: the found worlds (`worst.toml`, `minimal.toml`) replayed
//! from their own text, the evaluations, the summary, the convergence plot and the report.

use super::search::Outcome;
use super::spec::Problem;
use crate::report::falsify::Evaluation;
use crate::report::gate;
use crate::world::World;
use std::path::Path;

/// A found world, as the TOML file that `run` replays: the base world at the evaluation's
/// values, with the base world's seed, named after the search.
pub fn found_world(
    problem: &Problem,
    e: &Evaluation,
    label: &str,
) -> Result<(World, String), String> {
    let mut w = problem.world_at(&e.values).map_err(|e| e.to_string())?;
    w.spec.name = format!("{}-{label}", problem.name);
    let values: Vec<String> = problem
        .dims
        .iter()
        .zip(&e.values)
        .map(|(d, v)| format!("{} = {}", d.label, crate::report::falsify::show(d, *v)))
        .collect();
    w.spec.description = format!(
        "{label} world of falsification {}, evaluation {}: {}",
        problem.name,
        e.index,
        values.join(", ")
    );
    let mut text = format!(
        "# Found by `quadpulley falsify {}` (seed {}), evaluation {} ({}): robustness {:?}, {}.\n# Every default is filled in; `quadpulley run` on this file replays the run bit for bit.\n",
        problem.source, problem.seed, e.index, e.phase, e.robustness, e.verdict
    );
    text += &w.resolved_toml();
    Ok((w, text))
}

/// Writes the outputs of a falsification into `dir`: `falsify.jsonl`, `falsify.json`,
/// `worst.toml` and `minimal.toml` with their runs under `runs/`, `convergence.svg`,
/// `report.html`, `junit.xml`. The runs of the found worlds are run again from their TOML
/// text: the robustness they give is checked against the search's.
pub fn write_outputs(
    problem: &Problem,
    out: &Outcome,
    dir: &Path,
    command: &str,
) -> Result<crate::report::falsify::FalsifyInfo, String> {
    use crate::report::{self, write_atomic};
    let io = |what: &str, e: std::io::Error| format!("{}: cannot write {what}: {e}", dir.display());
    let mut jsonl = String::new();
    for e in &out.evaluations {
        jsonl += &serde_json::to_string(e).map_err(|e| e.to_string())?;
        jsonl.push('\n');
    }
    write_atomic(&dir.join("falsify.jsonl"), jsonl.as_bytes())
        .map_err(|e| io("falsify.jsonl", e))?;
    let mut found = vec![("worst", out.worst)];
    if let Some(m) = out.minimal {
        found.push(("minimal", m));
    }
    for (label, i) in &found {
        let e = &out.evaluations[*i];
        let (_, text) = found_world(problem, e, label)?;
        let file = format!("{label}.toml");
        write_atomic(&dir.join(&file), text.as_bytes()).map_err(|e| io(&file, e))?;
        if e.margins.is_empty() {
            // a run that crashed (or an invalid world) has no run to replay
            continue;
        }
        // the replay: the world read back from its own text
        let w = World::from_str(&text, &file).map_err(|e| e.to_string())?;
        let r = crate::sim::simulate(&w);
        let rep = report::build(&w, &r);
        let again = problem.score(&gate::margins(&w, &r, &rep.checks), rep.passed);
        if again.to_bits() != e.robustness.to_bits() {
            return Err(format!(
                "the {label} world did not replay: the search saw {} (robustness {}), the replay {} ({again})",
                e.verdict,
                e.robustness,
                if rep.passed { "pass" } else { "fail" }
            ));
        }
        let back = report::html::RunContext {
            back: "../../report.html".into(),
            label: format!("falsify {}", problem.name),
            command: format!("quadpulley run {file} (in the falsification's folder)"),
        };
        report::write_outputs_in(&dir.join("runs").join(label), &w, &r, &rep, Some(&back))
            .map_err(|e| io(&format!("runs/{label}"), e))?;
    }
    let finding = match out.minimal {
        Some(m) => crate::report::falsify::describe(&problem.dims, &out.evaluations[m]),
        None => String::new(),
    };
    let info = crate::report::falsify::FalsifyInfo {
        name: problem.name.clone(),
        spec: problem.source.clone(),
        base: problem.base.spec.name.clone(),
        seed: problem.seed,
        objective: problem.spec.objective,
        budget: problem.spec.budget,
        dimensions: problem.dims.clone(),
        search: out.search.clone(),
        random: out.random.clone(),
        worst: out.worst,
        minimal: out.minimal,
        finding,
        versions: report::versions(),
        command: command.into(),
    };
    let mut text = serde_json::to_string_pretty(&info).map_err(|e| e.to_string())?;
    text.push('\n');
    write_atomic(&dir.join("falsify.json"), text.as_bytes()).map_err(|e| io("falsify.json", e))?;
    let of = |phase: &str| -> Vec<f64> {
        out.evaluations
            .iter()
            .filter(|e| e.phase == phase)
            .map(|e| e.robustness)
            .collect()
    };
    let (search, random) = (of("search"), of("random"));
    let mut series: Vec<(&str, &[f64])> = vec![("CMA-ES", &search)];
    if out.random.is_some() {
        series.push(("random sampling", &random));
    }
    let svg = crate::report::falsify::convergence_svg(&series, problem.spec.budget)?;
    write_atomic(&dir.join("convergence.svg"), svg.as_bytes())
        .map_err(|e| io("convergence.svg", e))?;
    let inline = svg.trim_start_matches("<?xml version=\"1.0\" encoding=\"UTF-8\"?>");
    write_atomic(
        &dir.join("report.html"),
        crate::report::falsify::page(&info, &out.evaluations, inline).as_bytes(),
    )
    .map_err(|e| io("report.html", e))?;
    let junit = crate::report::falsify::junit(&info, &out.evaluations)?;
    write_atomic(&dir.join("junit.xml"), junit.as_bytes()).map_err(|e| io("junit.xml", e))?;
    Ok(info)
}
