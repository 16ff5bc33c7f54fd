//! What a falsification found, shared by the search (which writes it) and its reports: every
//! evaluation, the parameters with their nominal, worst and minimal failing values, and the
//! page, the convergence plot and the JUnit file drawn from them.

use super::gate::Margin;
use super::html::esc;
use serde::{Deserialize, Serialize};

/// One evaluation: a line of `falsify.jsonl`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Evaluation {
    /// Position among every evaluation of the search, from 0.
    pub index: usize,
    /// `"search"` (CMA-ES), `"shrink"` (toward the nominal world) or `"random"` (the
    /// random-sampling baseline).
    pub phase: String,
    /// The batch it ran in (evaluations of one batch run in parallel).
    pub batch: usize,
    /// The parameters' values, in the spec's order.
    pub values: Vec<f64>,
    /// The signed robustness: negative exactly when the objective fails.
    pub robustness: f64,
    /// `"pass"`, `"fail"`, `"error"` (the run broke) or `"invalid"` (the world at this point is
    /// not a valid world, e.g. a plate moved onto the start; never counted as a failure).
    pub verdict: String,
    /// The gate's failed checks.
    pub failed_checks: Vec<String>,
    /// Why (the failed checks' messages, the error, or why the world is invalid).
    pub reasons: Vec<String>,
    /// Every check's margin.
    pub margins: Vec<Margin>,
    /// Smallest true clearance (m) and the body it was of.
    pub clearance_min_m: Option<f64>,
    /// The body of the smallest clearance.
    pub clearance_body: Option<String>,
}

impl Evaluation {
    /// Whether it falsifies the objective.
    pub fn falsifies(&self) -> bool {
        self.robustness < 0.0 && self.verdict != "invalid"
    }
}

/// One searched parameter.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Dimension {
    /// Label (the first path unless named).
    pub label: String,
    /// The dotted paths it sets.
    pub paths: Vec<String>,
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
    /// The base world's value, clamped to the bounds: where the search starts and what a
    /// counterexample shrinks toward.
    pub nominal: f64,
    /// Whether the world takes an integer there (the value is rounded).
    pub integer: bool,
}

/// How a search phase ended.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Stop {
    /// It found a failing run and was told to stop there.
    Falsified,
    /// The budget is spent (or the next batch would go beyond it).
    Budget,
}

/// A phase's tally.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct PhaseInfo {
    /// Evaluations it ran.
    pub evaluations: usize,
    /// Evaluations spent when the first failing run was known: for CMA-ES, all of the batch
    /// that found it (its members run at once); for random sampling, up to the draw itself.
    pub first_failure_after: Option<usize>,
    /// The lowest robustness it saw.
    pub best_robustness: f64,
    /// CMA-ES restarts (IPOP: the population doubles at each).
    pub restarts: usize,
    /// How it ended.
    pub stop: Stop,
}

/// The whole result: `falsify.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FalsifyInfo {
    /// The spec's name.
    pub name: String,
    /// The spec file.
    pub spec: String,
    /// The base world's name.
    pub base: String,
    /// Seed of the search.
    pub seed: u64,
    /// The objective.
    pub objective: super::gate::Objective,
    /// Evaluation budget of the search (and of the baseline).
    pub budget: usize,
    /// The parameters.
    pub dimensions: Vec<Dimension>,
    /// The CMA-ES search.
    pub search: PhaseInfo,
    /// The random-sampling baseline at the same budget, if it ran.
    pub random: Option<PhaseInfo>,
    /// Index of the evaluation with the lowest robustness.
    pub worst: usize,
    /// Index of the minimal failing evaluation (the shrunk counterexample), if falsified.
    pub minimal: Option<usize>,
    /// The minimal counterexample in words.
    pub finding: String,
    /// Versions of this tool and its engines.
    pub versions: serde_json::Value,
    /// The command that reproduces the search.
    pub command: String,
}

impl FalsifyInfo {
    /// Whether the search falsified the objective.
    pub fn falsified(&self) -> bool {
        self.minimal.is_some()
    }
}

/// Formats a value of a dimension for a person.
pub fn show(d: &Dimension, v: f64) -> String {
    if d.integer {
        format!("{}", v.round() as i64)
    } else {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" { "0".into() } else { s.into() }
    }
}

/// The counterexample in words: the parameters off their nominal value, and what failed.
pub fn describe(dims: &[Dimension], e: &Evaluation) -> String {
    let off: Vec<String> = dims
        .iter()
        .zip(&e.values)
        .filter(|(d, v)| (**v - d.nominal).abs() > 1e-12)
        .map(|(d, v)| {
            format!(
                "{} = {} (nominal {})",
                d.label,
                show(d, *v),
                show(d, d.nominal)
            )
        })
        .collect();
    let what = if e.failed_checks.is_empty() {
        "it fails".to_string()
    } else {
        format!("it fails {}", e.failed_checks.join(", "))
    };
    match off.len() {
        0 => format!("{what} at the nominal world"),
        1 => format!("{what} with {} and nothing else", off[0]),
        _ => format!("{what} with {}", off.join(", ")),
    }
}

/// What the shrink did, in words and per try: why its robustness goes up and down.
fn shrink_section(info: &FalsifyInfo, evals: &[Evaluation]) -> String {
    let tries: Vec<&Evaluation> = evals.iter().filter(|e| e.phase == "shrink").collect();
    let Some(m) = info.minimal.filter(|_| !tries.is_empty()) else {
        return String::new();
    };
    let kept = tries.iter().filter(|e| e.falsifies()).count();
    let mut h = format!(
        "<h2>Shrink</h2><p>The shrink starts from the search's lowest failing run and moves it toward the nominal world, to find the smallest change that still fails: first it sets each parameter back to its nominal value, then it bisects each that must stay off it. A try that still fails is kept, and the next try starts from it; one that does not fail is dropped. So the tries' robustness (the lines <code>[shrink] try N</code> on the terminal) goes up and down: up for a try that went too far back and passes, down for one that still fails. The kept tries are nearer the nominal world and usually fail by less. Here {kept} of {} tries were kept, and the last kept one (the starting run, if none was) is the minimal failing world (evaluation {}).</p>",
        tries.len(),
        evals[m].index
    );
    h += "<div class=scroll><table><tr><th>try</th><th>evaluation</th><th>robustness</th><th>kept</th></tr>";
    for (k, e) in tries.iter().enumerate() {
        h += &format!(
            "<tr class=\"{}\"><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            if e.falsifies() { "failrow" } else { "" },
            k + 1,
            e.index,
            info.objective.show(e.robustness),
            if e.falsifies() {
                "yes: still fails"
            } else {
                "no: does not fail"
            }
        );
    }
    h + "</table></div>"
}

/// Best robustness so far against evaluations, for each phase given, as SVG.
pub fn convergence_svg(series: &[(&str, &[f64])], budget: usize) -> Result<String, String> {
    use plotters::prelude::*;
    let err = |e: &dyn std::fmt::Debug| format!("plot: {e:?}");
    let mut best: Vec<(&str, Vec<(f64, f64)>)> = Vec::new();
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for (name, vals) in series {
        let mut b = f64::INFINITY;
        let pts: Vec<(f64, f64)> = vals
            .iter()
            .enumerate()
            .map(|(i, v)| {
                // a run that broke would flatten the plot: shown at the floor
                b = b.min(v.max(super::gate::MARGIN_FLOOR));
                ((i + 1) as f64, b)
            })
            .collect();
        for p in &pts {
            lo = lo.min(p.1);
            hi = hi.max(p.1);
        }
        best.push((name, pts));
    }
    let pad = 0.05 * (hi - lo).max(1e-3);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 360)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption("best robustness so far", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..(budget.max(1) as f64 + 1.0), (lo - pad)..(hi + pad))
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .y_max_light_lines(0)
            .x_desc("evaluations")
            .y_desc("robustness (negative: fails)")
            .label_style(("sans-serif", 15))
            .y_label_formatter(&super::plot::tick)
            .x_label_formatter(&|v| format!("{v:.0}"))
            .draw()
            .map_err(|e| err(&e))?;
        chart
            .draw_series(LineSeries::new(
                [(0.0, 0.0), (budget as f64 + 1.0, 0.0)],
                BLACK.mix(0.5).stroke_width(1),
            ))
            .map_err(|e| err(&e))?;
        let colours = [RGBColor(0x1f, 0x77, 0xb4), RGBColor(0xd6, 0x27, 0x28)];
        for (k, (name, pts)) in best.iter().enumerate() {
            let c = colours[k % colours.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
                .map_err(|e| err(&e))?
                .label(*name)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], c.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    Ok(svg)
}

/// The JUnit file: one test case, failed when the objective was falsified.
pub fn junit(info: &FalsifyInfo, evals: &[Evaluation]) -> Result<String, String> {
    use quick_junit::{NonSuccessKind, Report, TestCase, TestCaseStatus, TestSuite};
    let mut suite = TestSuite::new(format!("falsify {}", info.name));
    suite.add_property(("seed", info.seed.to_string().as_str()));
    suite.add_property(("budget", info.budget.to_string().as_str()));
    if let serde_json::Value::Object(m) = &info.versions {
        for (k, v) in m {
            suite.add_property((format!("version.{k}").as_str(), v.as_str().unwrap_or("")));
        }
    }
    let status = match info.minimal {
        None => TestCaseStatus::success(),
        Some(i) => {
            let mut st = TestCaseStatus::non_success(NonSuccessKind::Failure);
            st.set_message(info.finding.clone());
            st.set_description(evals[i].reasons.join("\n"));
            st
        }
    };
    let mut tc = TestCase::new(
        format!(
            "{} of {} holds over the parameter box ({} evaluations)",
            info.objective.name(),
            info.base,
            info.search.evaluations
        ),
        status,
    );
    tc.set_classname(format!("falsify {}", info.name));
    suite.add_test_case(tc);
    let mut rep = Report::new(format!("quadpulley falsify {}", info.name));
    rep.add_test_suite(suite);
    rep.to_string().map_err(|e| e.to_string())
}

/// The search's page: the finding first, the parameter table (bounds, nominal, worst, minimal),
/// the convergence plot, links to the runs of the worst and the minimal world, every evaluation
/// folded.
pub fn page(info: &FalsifyInfo, evals: &[Evaluation], convergence: &str) -> String {
    let mut h = String::new();
    let falsified = info.falsified();
    let headline = if falsified {
        format!("FALSIFIED: {}", info.finding)
    } else {
        format!(
            "NOT FALSIFIED within {} evaluations: the lowest robustness was {}",
            info.search.evaluations,
            info.objective.show(info.search.best_robustness)
        )
    };
    h += &format!(
        "<h1>quadpulley falsify <code>{}</code></h1><div class=\"banner {}\">{}</div>",
        esc(&info.name),
        if falsified { "bf" } else { "bp" },
        esc(&headline)
    );
    h += &format!(
        "<p>Objective <code>{}</code> of <code>{}</code> (robustness in {}; negative: fails), CMA-ES with IPOP restarts, seed {}, budget {} evaluations. Reproduce: <code>{}</code></p>",
        info.objective.name(),
        info.objective.unit(),
        esc(&info.base),
        info.seed,
        info.budget,
        esc(&info.command)
    );
    let first = |p: &PhaseInfo| {
        p.first_failure_after
            .map_or("none".to_string(), |n| format!("after {n} evaluations"))
    };
    h += "<table><tr><th>search</th><th>evaluations</th><th>first failure</th><th>lowest robustness</th><th>restarts</th><th>ended</th></tr>";
    let mut row = |name: &str, p: &PhaseInfo| {
        h += &format!(
            "<tr><td>{name}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:?}</td></tr>",
            p.evaluations,
            first(p),
            info.objective.show(p.best_robustness),
            p.restarts,
            p.stop
        );
    };
    row("CMA-ES", &info.search);
    if let Some(r) = &info.random {
        row("random sampling", r);
    }
    h += "</table>";
    h += "<h2>Parameters</h2><table><tr><th>parameter</th><th>range</th><th>nominal</th><th>worst</th>";
    if info.minimal.is_some() {
        h += "<th>minimal failing</th>";
    }
    h += "</tr>";
    for (k, d) in info.dimensions.iter().enumerate() {
        h += &format!(
            "<tr><td><code>{}</code></td><td>[{}, {}]</td><td>{}</td><td>{}</td>",
            esc(&d.label),
            show(d, d.lo),
            show(d, d.hi),
            show(d, d.nominal),
            show(d, evals[info.worst].values[k])
        );
        if let Some(m) = info.minimal {
            let v = evals[m].values[k];
            let off = (v - d.nominal).abs() > 1e-12;
            h += &format!(
                "<td>{}{}{}</td>",
                if off { "<b>" } else { "" },
                show(d, v),
                if off { "</b>" } else { "" }
            );
        }
        h += "</tr>";
    }
    h += "</table>";
    h += "<h2>Found worlds</h2><ul>";
    let w = &evals[info.worst];
    h += &format!(
        "<li>worst (evaluation {}, robustness {}, {}): <a href=\"worst.toml\">worst.toml</a>, <a href=\"runs/worst/report.html\">its run</a>; replay with <code>quadpulley run worst.toml</code></li>",
        w.index,
        info.objective.show(w.robustness),
        esc(&w.verdict)
    );
    if let Some(m) = info.minimal {
        let e = &evals[m];
        h += &format!(
            "<li>minimal failing (evaluation {}, robustness {}): <a href=\"minimal.toml\">minimal.toml</a>, <a href=\"runs/minimal/report.html\">its run</a>; why: {}</li>",
            e.index,
            info.objective.show(e.robustness),
            esc(&e.reasons.join("; "))
        );
    }
    h += "</ul>";
    // the failing flight itself (else the closest to failing), its side view linked to its
    // page (a crash has no run to draw)
    let pictured = info
        .minimal
        .map(|m| ("minimal", m, "the minimal failing run"))
        .unwrap_or((
            "worst",
            info.worst,
            if falsified {
                "the worst run"
            } else {
                "the run closest to failing"
            },
        ));
    if !evals[pictured.1].margins.is_empty() {
        h += &format!(
            "<figure class=fig><a href=\"runs/{0}/report.html\"><img class=shot src=\"runs/{0}/{3}\" alt=\"side view of {1}\" style=\"max-width:100%\"></a><figcaption>side view of {1} (evaluation {2}); its page has the replay</figcaption></figure>",
            pictured.0,
            pictured.2,
            evals[pictured.1].index,
            super::RUN_PAGE_SIDE_VIEW
        );
    }
    h += &shrink_section(info, evals);
    h += "<h2>Convergence</h2>";
    h += &format!("<div class=fig>{convergence}</div>");
    h += "<details><summary>Every evaluation</summary><table><tr><th>#</th><th>phase</th><th>batch</th><th>robustness</th><th>verdict</th><th>failed checks</th>";
    for d in &info.dimensions {
        h += &format!("<th><code>{}</code></th>", esc(&d.label));
    }
    h += "</tr>";
    for e in evals {
        h += &format!(
            "<tr class=\"{}\"><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>",
            if e.falsifies() { "failrow" } else { "" },
            e.index,
            e.phase,
            e.batch,
            info.objective.show(e.robustness),
            esc(&e.verdict),
            esc(&e.failed_checks.join(", "))
        );
        for (d, v) in info.dimensions.iter().zip(&e.values) {
            h += &format!("<td>{}</td>", show(d, *v));
        }
        h += "</tr>";
    }
    h += "</table></details>";
    // in code, which wraps anywhere: a JSON line would widen the page on a phone
    h += &format!(
        "<p>versions: <code>{}</code></p>",
        esc(&info.versions.to_string())
    );
    super::html::page(&format!("falsify {}", info.name), &h)
}
