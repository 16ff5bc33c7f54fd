//! The collision audit report: one self-contained HTML file with inline SVG, for a run or a
//! sweep. No external assets and no network: it opens from a CI artifact as it is. The run's
//! page carries one inline script, the replay, with its data in the page.

use super::Report;
use super::plot;
use super::summary::{RunSummary, ShardInfo, worst_key};
use crate::sim::RunResult;
use crate::sim::audit::BODY_NAMES;
use crate::world::World;

const STYLE: &str = "body{font-family:sans-serif;margin:24px;color:#222;max-width:1100px}\
h1{font-size:22px}h2{font-size:18px;margin-top:28px;border-bottom:1px solid #ccc}\
table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 8px;font-size:13px;text-align:right}\
th{background:#f2f2f2}td.l,th.l{text-align:left}.pass{color:#080;font-weight:bold}.fail{color:#b00;font-weight:bold}\
.error{color:#a50;font-weight:bold}.banner{font-size:20px;padding:10px;border-radius:4px;display:inline-block}\
.bp{background:#e6f6e6}.bf{background:#fbe9e9}.bx{background:#fff4d6}.xfail{color:#850;font-weight:bold}svg{max-width:100%;height:auto}\
.scroll{overflow-x:auto;max-width:100%}.failrow{background:#fbe9e9}\
.replay{position:sticky;top:0;background:#fff;border-bottom:1px solid #ccc;padding:6px 0;z-index:2}\
#rp-slider{width:min(60vw,600px);vertical-align:middle}.small{font-size:12px;color:#444}\
.tag{display:inline-block;background:#fbe9e9;color:#900;border-radius:3px;padding:0 5px;margin:1px;font-size:12px}\
figure.facet{display:inline-block;margin:4px 12px 4px 0;vertical-align:top}figcaption{font-size:12px;text-align:center}\
td.l:last-child{min-width:14em}.legend{font-size:12px;margin:4px 0}.sw{display:inline-block;width:60px;height:10px;vertical-align:middle;margin:0 4px}\
details summary{cursor:pointer;color:#06c}\
pre{white-space:pre-wrap;overflow-wrap:anywhere;max-width:100%;background:#f7f7f7;padding:6px;font-size:12px}\
code{overflow-wrap:break-word}#rp-time{white-space:nowrap;display:inline-block;min-width:6.5em}\
@media (max-width:640px){body{margin:10px}.fig{overflow-x:auto}.fig svg{min-width:calc(var(--w,790px)*0.76)}.fig img.shot{min-width:760px}}";

/// What a collision's depth is, said above the collisions (a cable's depth exceeds a plate's
/// thickness).
const DEPTH_MEANS: &str = "<p class=small>Depth is how far the body would have to move to be clear of the plate (parry's penetration depth): for the quadrotor's box and the load's ball how far they went into it; for the cable, which goes through a plate, the length of cable past the plate's face, which can be more than the plate is thick. The point is where the body met the plate at the deepest moment (parry's witness on the plate).</p>\n";

/// Escapes text for HTML.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

pub(crate) fn page(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><title>{}</title><style>{STYLE}</style></head><body>\n{}\n</body></html>\n",
        esc(title),
        responsive(body)
    )
}

/// Tables that scroll inside their own box, and SVGs that scale with a `viewBox`: pages that
/// read on a phone.
fn responsive(body: &str) -> String {
    let mut out = body
        .replace("<table>", "<div class=scroll><table>")
        .replace("</table>", "</table></div>");
    // a viewBox from each SVG's width and height, so that it scales instead of being clipped
    let mut from = 0;
    while let Some(i) = out[from..].find("<svg ") {
        let start = from + i;
        let end = out[start..].find('>').map_or(out.len(), |e| start + e);
        let tag = &out[start..end];
        let num = |k: &str| {
            tag.find(&format!(" {k}=\""))
                .and_then(|p| {
                    let rest = &tag[p + k.len() + 3..];
                    rest.find('"')
                        .map(|q| rest[..q].trim_end_matches("px").to_string())
                })
                .and_then(|v| v.parse::<f64>().ok())
        };
        if let (Some(w), Some(h)) = (num("width"), num("height")) {
            // its own width for the phone's rule: drawn at no less than 0.76 of it in a
            // scrolling `.fig` box, its 12 px text stays above 9 px
            let mut ins = format!(" style=\"--w:{w}px\"");
            if !tag.contains("viewBox") {
                ins += &format!(" viewBox=\"0 0 {w} {h}\"");
            }
            out.insert_str(start + 4, &ins);
        }
        from = start + 4;
    }
    out
}

/// An SVG document as an inline element (without its XML declaration).
fn inline_svg(s: &str) -> &str {
    s.trim_start_matches("<?xml version=\"1.0\" encoding=\"UTF-8\"?>")
}

/// A check's value in the unit a person reads: mm for clearances and the goal error, s, N, ms,
/// and counts as whole numbers.
fn check_value(name: &str, v: Option<f64>) -> String {
    let Some(v) = v else { return "-".into() };
    match name {
        "clearance" | "goal" => format!("{:.1} mm", 1000.0 * v),
        "run_completed" => format!("{v:.2} s"),
        "slack_cable" => format!("{v:.3} N"),
        "step_time" => format!("{v:.2} ms"),
        _ => format!("{v:.0}"),
    }
}

/// A point for a person: (x, y, z) to the millimetre.
fn point(p: [f64; 3]) -> String {
    let c = |v: f64| {
        let s = format!("{v:.3}");
        if s == "-0.000" { "0.000".into() } else { s }
    };
    format!("({}, {}, {})", c(p[0]), c(p[1]), c(p[2]))
}

fn f(v: Option<f64>, d: usize) -> String {
    v.map_or("-".into(), |x| format!("{x:.d$}"))
}

/// Where a run page belongs: the page it links back to and the command that replays it.
#[derive(Clone, Debug)]
pub struct RunContext {
    /// The page to link back to (relative).
    pub back: String,
    /// What that page is ("sweep paper-figures").
    pub label: String,
    /// The command that replays the run.
    pub command: String,
}

/// The report of one run, drawn with its figures ([`plot::figures`], made once by the caller,
/// which also writes them as files), with a link back to the page it belongs to, if any.
pub fn run_page(
    world: &World,
    r: &RunResult,
    rep: &Report,
    figs: &Result<plot::Figures, String>,
    ctx: Option<&RunContext>,
) -> String {
    let j = &rep.json;
    let mut b = String::new();
    let verdict = rep.verdict.as_str();
    if let Some(c) = ctx {
        b += &format!(
            "<p class=small><a href=\"{}\">&larr; {}</a> &middot; replay: <code>{}</code></p>\n",
            esc(&c.back),
            esc(&c.label),
            esc(&c.command)
        );
    }
    b += &format!(
        "<h1>quadpulley collision audit: {}</h1>\n<p class=planner>planner: {}</p>\n",
        esc(&world.spec.name),
        esc(&super::planner_name(world, r))
    );
    b += &format!(
        "<div class=\"banner {}\"><span class=\"{verdict}\">{}</span></div>\n<p>{}</p>\n",
        match rep.verdict {
            super::Verdict::Pass => "bp",
            super::Verdict::Fail => "bf",
            super::Verdict::ExpectedFailure => "bx",
        },
        esc(&super::headline(world, r, rep)),
        esc(&world.spec.description)
    );
    b += "<h2>Why</h2><table><tr><th class=l>check</th><th>result</th><th>value</th><th>threshold</th><th class=l>explanation</th></tr>\n";
    for c in &rep.checks {
        b += &format!(
            "<tr><td class=l>{}</td><td class=\"{}\">{}</td><td>{}</td><td>{}</td><td class=l>{}</td></tr>\n",
            c.name,
            match (c.passed, rep.verdict) {
                (true, _) => "pass",
                (false, super::Verdict::ExpectedFailure) => "xfail",
                (false, _) => "fail",
            },
            match (c.passed, rep.verdict) {
                (true, _) => "ok",
                (false, super::Verdict::ExpectedFailure) => "failed, as expected",
                (false, _) => "FAIL",
            },
            check_value(c.name, c.value),
            check_value(c.name, c.threshold),
            esc(&c.message)
        );
    }
    b += "</table>\n<h2>Clearance per body (true geometry, parry)</h2>\n<table><tr><th class=l>body</th><th>closest (mm)</th><th>t (s)</th><th class=l>obstacle</th><th class=l>witness on body (x, y, z m)</th><th class=l>witness on obstacle (x, y, z m)</th></tr>\n";
    for (i, m) in r.body_clearance.iter().enumerate() {
        match m {
            Some(m) => {
                b += &format!(
                    "<tr><td class=l>{}</td><td class=\"{}\">{:.1}</td><td>{:.3}</td><td class=l>{}</td><td class=l>{}</td><td class=l>{}</td></tr>\n",
                    BODY_NAMES[i],
                    if m.min_m >= world.spec.gate.min_clearance_m {
                        "pass"
                    } else {
                        "fail"
                    },
                    1000.0 * m.min_m,
                    m.t_s,
                    esc(&m.obstacle),
                    point(m.witness_body),
                    point(m.witness_obstacle)
                )
            }
            None => {
                b += &format!(
                    "<tr><td class=l>{}</td><td colspan=5 class=l>no obstacles</td></tr>\n",
                    BODY_NAMES[i]
                )
            }
        }
    }
    if let Some(m) = &r.self_clearance {
        b += &format!(
            "<tr><td class=l>load to quadrotor's box</td><td class=\"{}\">{:.1}</td><td>{:.3}</td><td class=l>{}</td><td class=l>{}</td><td class=l>{}</td></tr>\n",
            if m.min_m > 0.0 { "pass" } else { "fail" },
            1000.0 * m.min_m,
            m.t_s,
            esc(&m.obstacle),
            point(m.witness_body),
            point(m.witness_obstacle)
        );
    }
    b += "</table>\n";
    if let Some(c) = &r.point_clearance {
        b += &format!(
            "<p>The paper's point clearance (cable points to the plate planes, inside the footprints): {:.1} mm at t = {:.3} s ({}, cable point {}).</p>\n",
            1000.0 * c.min_m,
            c.t_s,
            esc(&c.obstacle),
            c.point
        );
    }
    b += "<h2>Collisions</h2>\n";
    if r.collisions.is_empty() {
        b += "<p>None.</p>\n";
    } else {
        b += DEPTH_MEANS;
        // one row per body and plate (first contact, last end, events, deepest), the events
        // themselves folded beneath: a run that breaks down has a hundred of them
        let groups = super::collision_groups(&r.collisions);
        b += "<table><tr><th class=l>body</th><th class=l>obstacle</th><th>events</th><th>first (s)</th><th>last end (s)</th><th>in contact (s)</th><th>deepest (mm)</th><th class=l>deepest, where it met the plate (x, y, z m)</th></tr>\n";
        for (body, obstacle, cs) in &groups {
            let deepest = cs
                .iter()
                .max_by(|a, b| a.max_penetration_m.total_cmp(&b.max_penetration_m))
                .expect("a group has an event");
            b += &format!(
                "<tr><td class=l>{body}</td><td class=l>{}</td><td>{}</td><td>{:.3}</td><td>{:.3}</td><td>{:.3}</td><td class=fail>{:.1}</td><td class=l>{}</td></tr>\n",
                esc(obstacle),
                cs.len(),
                cs.iter().map(|c| c.start_s).fold(f64::INFINITY, f64::min),
                cs.iter()
                    .map(|c| c.start_s + c.duration_s)
                    .fold(0.0, f64::max),
                cs.iter().map(|c| c.duration_s).sum::<f64>(),
                1000.0 * deepest.max_penetration_m,
                point(deepest.at_obstacle)
            );
        }
        b += "</table>\n";
        b += &format!(
            "<details><summary>every collision event ({})</summary><table><tr><th class=l>body</th><th class=l>obstacle</th><th>start (s)</th><th>duration (s)</th><th>deepest (mm)</th><th class=l>where it met the plate (x, y, z m)</th></tr>\n",
            r.collisions.len()
        );
        for c in &r.collisions {
            b += &format!(
                "<tr><td class=l>{}</td><td class=l>{}</td><td>{:.3}</td><td>{:.3}</td><td class=fail>{:.1}</td><td class=l>{}</td></tr>\n",
                c.body,
                esc(&c.obstacle),
                c.start_s,
                c.duration_s,
                1000.0 * c.max_penetration_m,
                point(c.at_obstacle)
            );
        }
        b += "</table></details>\n";
    }
    let fig = |name: &str| -> String {
        match figs {
            Ok(v) => v
                .iter()
                .find(|(n, _)| n.trim_end_matches(".svg") == name)
                .map_or(String::new(), |(_, f)| {
                    format!(
                        "<div class=fig data-fig=\"{name}\">{}</div>\n",
                        inline_svg(&f.svg)
                    )
                }),
            Err(e) => format!("<p>plot unavailable: {}</p>", esc(e)),
        }
    };
    b += "<h2>Replay</h2>\n";
    b += REPLAY_CONTROLS;
    b += "<h2>Views</h2>\n<p>Plates at their thickness; the quadrotor's box at its attitude and the load's ball to scale every 0.4 s and at each collision's start; crosses where a body met a plate. In the replay, the dashed lines ahead of the bodies are the plan the MPC held at that time.</p>\n";
    b += &fig("side_view");
    b += &fig("side_zoom");
    b += &fig("top_view");
    b += &fig("clearance");
    b += "<h2>Attitude and solve time</h2>\n";
    b += &fig("attitude");
    b += &fig("solve_time");
    b += "<h2>Cable and inputs</h2>\n";
    b += &format!(
        "<p>Cable length {:.3} m at the shortest; lowest tension {:.3} N; {} slack interval(s).</p>\n",
        r.cable.min_length_m,
        r.cable.min_tension_n,
        r.cable.slack_events.len()
    );
    b += &fig("cable_length");
    b += &fig("inputs");
    b += "<h2>Solver</h2>\n<table><tr><th class=l>quantity</th><th>mean</th><th>median</th><th>p99</th><th>max</th></tr>\n";
    let row = |name: &str, v: &serde_json::Value| {
        format!(
            "<tr><td class=l>{}</td><td>{:.3}</td><td>{:.3}</td><td>{:.3}</td><td>{:.3}</td></tr>\n",
            name,
            v["mean"].as_f64().unwrap_or(0.0),
            v["median"].as_f64().unwrap_or(0.0),
            v["p99"].as_f64().unwrap_or(0.0),
            v["max"].as_f64().unwrap_or(0.0)
        )
    };
    b += &row("step (ms)", &j["solver"]["step_ms"]);
    for k in ["preparation", "feedback", "linearize", "qp"] {
        b += &row(&format!("{k} (ms)"), &j["solver"]["phases_ms"][k]);
    }
    b += &row("QP iterations", &j["solver"]["qp_iterations"]);
    b += &format!(
        "</table><p>Mode {}, QP backend {}, {} failed QPs; plant {} at {} s steps; real-time factor {:.1}.</p>\n",
        esc(j["solver"]["mode"]
            .as_str()
            .unwrap_or("of the external controller")),
        esc(&r.qp_backend),
        j["solver"]["qp_failures"],
        esc(&r.plant_engine),
        r.plant_step,
        j["timing"]["real_time_factor"].as_f64().unwrap_or(0.0)
    );
    if let Some(rt) = &r.route {
        b += &format!(
            "<p>Route planned before the flight in {:.1} ms: {}.</p>\n",
            rt.planning_ms,
            esc(&super::route_line(rt, r.fallback_steps))
        );
    }
    b += "<h2>Model mismatch</h2>\n<table><tr><th class=l>group</th><th>one step rms</th><th>one step max</th><th>0.4 s rms</th><th>1 s rms</th><th>horizon rms</th></tr>\n";
    let mm = &r.mismatch;
    for (g, _, _) in crate::sim::mismatch::GROUPS {
        let v = |path: &[&str]| {
            let mut x = mm;
            for p in path {
                x = &x[*p];
            }
            x.as_f64().map_or("-".into(), |v| format!("{v:.2e}"))
        };
        b += &format!(
            "<tr><td class=l>{g}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            v(&["one_step", g, "rms"]),
            v(&["one_step", g, "max"]),
            v(&["horizon", "t_0.4s", g, "rms"]),
            v(&["horizon", "t_1s", g, "rms"]),
            v(&["horizon", "horizon_end", g, "rms"])
        );
    }
    b += "</table>\n";
    b += &fig("mismatch");
    if let Ok(v) = figs {
        b += &replay_data(world, r, v);
    }
    b += REPLAY_SCRIPT;
    b += &format!(
        "<h2>Provenance</h2><p>seed {}, versions <code>{}</code></p>\n<pre>{}</pre>\n",
        world.spec.simulation.seed,
        esc(&j["versions"].to_string()),
        esc(&world.resolved_toml())
    );
    page(
        &format!(
            "quadpulley: {} ({})",
            world.spec.name,
            super::planner_name(world, r)
        ),
        &b,
    )
}

/// The replay's controls: a bar that stays at the top of the window while the page scrolls.
const REPLAY_CONTROLS: &str = "<div id=replay class=replay><button id=rp-play type=button>play</button> <input id=rp-slider type=range min=0 max=0 value=0 step=1 aria-label=time> <span id=rp-time>t = 0.00 s</span> <select id=rp-speed aria-label=speed><option value=0.25>0.25x</option><option value=1 selected>1x</option><option value=4>4x</option></select><div id=rp-readout class=small></div></div>\n";

/// Rounds for the replay's data: 3 significant decimals are more than a pixel.
fn r3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// The replay's data, as JSON in a script tag: time, the readout's state and inputs, each
/// view's frames and each plot's time axis.
fn replay_data(world: &World, r: &RunResult, figs: &[(&str, plot::Figure)]) -> String {
    use crate::model::idx;
    let deg = 180.0 / std::f64::consts::PI;
    let mut views = serde_json::Map::new();
    let mut axes = serde_json::Map::new();
    for (name, f) in figs {
        let key = name.trim_end_matches(".svg").to_string();
        if let Some(fr) = &f.frames {
            views.insert(key.clone(), serde_json::to_value(fr).unwrap_or_default());
        }
        if let Some(a) = &f.time_axis {
            axes.insert(key, serde_json::to_value(a).unwrap_or_default());
        }
    }
    // a clearance in mm, or null where it was not measured (a negative one is a collision's
    // depth and is shown as such)
    let mm_or_null = |v: f64| {
        if v.is_finite() {
            serde_json::json!(r3(1000.0 * v))
        } else {
            serde_json::Value::Null
        }
    };
    let rows: Vec<serde_json::Value> = r
        .samples
        .iter()
        .map(|m| {
            let x = &m.x;
            let c = m.body_clearance_m;
            serde_json::json!([
                r3(x[0]),
                r3(x[1]),
                r3(x[2]),
                r3(x[idx::L]),
                r3(deg * x[idx::PHI]),
                r3(deg * x[idx::PHI + 1]),
                r3(deg * x[idx::PHI + 2]),
                r3(
                    (x[idx::V_L].powi(2) + x[idx::V_L + 1].powi(2) + x[idx::V_L + 2].powi(2))
                        .sqrt()
                ),
                r3(m.u[0]),
                r3(m.u[1]),
                r3(m.u[2]),
                r3(m.u[3]),
                r3(m.u[4]),
                mm_or_null(c[0]),
                mm_or_null(c[1]),
                mm_or_null(c[2]),
                r3(m.info.time_ms)
            ])
        })
        .collect();
    let data = serde_json::json!({
        "dt": world.spec.mpc.dt,
        "t": r.samples.iter().map(|m| r3(m.t)).collect::<Vec<_>>(),
        "rows": rows,
        "views": views,
        "axes": axes,
    });
    // `</` cannot end the script early: JSON has no other way to hold it
    format!(
        "<script type=\"application/json\" id=\"rp-data\">{}</script>\n",
        data.to_string().replace("</", "<\\/")
    )
}

/// The replay: a slider and play/pause move the bodies and the plan in both views and a cursor
/// across every plot over time, and the readout shows the state and inputs. Inline, no network.
/// With `#selftest` in the address it plays to the middle and records what moved in
/// `data-selftest` on the body (for the browser test).
const REPLAY_SCRIPT: &str = concat!("<script>\n", include_str!("replay.js"), "</script>\n");

/// A histogram as inline SVG.
fn histogram(title: &str, values: &[f64], unit: &str) -> String {
    if values.is_empty() {
        return format!("<p>{}: no values</p>", esc(title));
    }
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    // all equal (or nearly): a range around the value, so that the axis' two ends differ
    let (lo, hi) = if hi - lo < 1e-9 {
        let pad = (lo.abs() * 0.05).max(0.05);
        (lo - pad, hi + pad)
    } else {
        (lo, hi)
    };
    let bins = 20usize;
    let width = (hi - lo) / bins as f64;
    // enough decimals that the two ends read differently
    let digits = ((-(hi - lo).log10()).ceil() as i64 + 1).clamp(1, 4) as usize;
    let mut counts = vec![0usize; bins];
    for v in values {
        let k = (((v - lo) / width) as usize).min(bins - 1);
        counts[k] += 1;
    }
    let max = *counts.iter().max().unwrap_or(&1) as f64;
    let (w, h) = (440.0, 180.0);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\"><text x=\"10\" y=\"16\" font-size=\"13\">{}</text>",
        w,
        h + 64.0,
        esc(title)
    );
    for (k, c) in counts.iter().enumerate() {
        let bh = h * *c as f64 / max;
        s += &format!(
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#4a7fc0\"><title>{:.4}..{:.4} {}: {}</title></rect>",
            30.0 + k as f64 * (w - 40.0) / bins as f64,
            25.0 + h - bh,
            (w - 40.0) / bins as f64 - 1.0,
            bh,
            lo + k as f64 * width,
            lo + (k + 1) as f64 * width,
            unit,
            c
        );
    }
    // the axes: runs up, the value across, with its ends and, where it is inside, zero
    s += &format!(
        "<line x1=\"29\" y1=\"25\" x2=\"29\" y2=\"{b:.0}\" stroke=\"#333\"/><line x1=\"29\" y1=\"{b:.0}\" x2=\"{:.0}\" y2=\"{b:.0}\" stroke=\"#333\"/><text x=\"25\" y=\"30\" font-size=\"11\" text-anchor=\"end\">{}</text><text x=\"25\" y=\"{b:.0}\" font-size=\"11\" text-anchor=\"end\">0</text><text x=\"30\" y=\"{:.0}\" font-size=\"11\">{:.digits$} {unit}</text><text x=\"{:.0}\" y=\"{:.0}\" font-size=\"11\" text-anchor=\"end\">{:.digits$} {unit}</text><text x=\"{:.0}\" y=\"{:.0}\" font-size=\"11\" text-anchor=\"middle\">{} ({unit}); bars: runs</text>",
        w - 10.0,
        max as usize,
        h + 40.0,
        lo,
        w - 10.0,
        h + 40.0,
        hi,
        w / 2.0,
        h + 56.0,
        esc(title),
        b = 25.0 + h
    );
    if lo < 0.0 && hi > 0.0 {
        let x0 = 30.0 + (w - 40.0) * (-lo) / (hi - lo);
        s += &format!(
            "<line x1=\"{x0:.1}\" y1=\"25\" x2=\"{x0:.1}\" y2=\"{:.0}\" stroke=\"#b00\" stroke-dasharray=\"4 3\"/>",
            30.0 + h,
        );
        // its label only where it clears the end labels (about 64 px wide)
        if x0 - 30.0 > 70.0 && w - 10.0 - x0 > 70.0 {
            s += &format!(
                "<text x=\"{x0:.1}\" y=\"{:.0}\" font-size=\"11\" text-anchor=\"middle\">0</text>",
                40.0 + h
            );
        }
    }
    s += "</svg>";
    s
}

/// The width of a character of 12 px text, at most (px), for laying out labels.
const LABEL_EM: f64 = 7.0;

/// A map per check over the first two parameters, one small map per combination of the others
/// (small multiples), each cell coloured by whether its runs pass the check (green) or not
/// (red), darker with more margin or a deeper failure, and linked to its worst run.
fn check_maps(
    info: &ShardInfo,
    summaries: &[RunSummary],
    check: &str,
    value: &dyn Fn(&RunSummary) -> Option<f64>,
    unit: &str,
    higher_is_better: bool,
) -> String {
    if info.labels.is_empty() {
        return "<p>No swept parameters.</p>".into();
    }
    let key = |s: &RunSummary, i: usize| {
        s.params
            .get(i)
            .map(|(_, v)| super::summary::param_text(v))
            .unwrap_or_default()
    };
    let distinct = |i: usize| {
        let mut v: Vec<String> = Vec::new();
        for s in summaries {
            let k = key(s, i);
            if !v.contains(&k) {
                v.push(k);
            }
        }
        v
    };
    let xs = distinct(0);
    let ys = if info.labels.len() > 1 {
        distinct(1)
    } else {
        vec![String::new()]
    };
    // the facets: every combination of the remaining parameters
    let facet = |s: &RunSummary| -> String {
        (2..info.labels.len())
            .map(|i| format!("{} = {}", info.labels[i], key(s, i)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut facets: Vec<String> = Vec::new();
    for s in summaries {
        let f = facet(s);
        if !facets.contains(&f) {
            facets.push(f);
        }
    }
    if xs.len() * ys.len() > 2500 || facets.len() > 48 {
        return "<p>Too many distinct values for a map (random parameters?): see the table.</p>"
            .into();
    }
    let vals: Vec<f64> = summaries
        .iter()
        .filter_map(value)
        .filter(|v| v.is_finite())
        .collect();
    let (lo, hi) = vals
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let span = if hi > lo { hi - lo } else { 1.0 };
    // how good a value is, in [0, 1]: the darkness of its cell
    let shade = |v: f64| {
        let x = ((v - lo) / span).clamp(0.0, 1.0);
        if higher_is_better { x } else { 1.0 - x }
    };
    let mut out = String::new();
    out += &format!(
        "<div class=legend><span class=sw style=\"background:linear-gradient(90deg,{},{})\"></span> fails {check} (darker: worse) <span class=sw style=\"background:linear-gradient(90deg,{},{})\"></span> passes {check} (darker: more margin); cell text: the worst run's value ({unit}) and the runs that pass {check}; a cell links to its worst run.</div>\n",
        fill(false, 0.2),
        fill(false, 1.0),
        fill(true, 0.0),
        fill(true, 1.0)
    );
    // column labels wider than a column are turned (40 degrees) so that none overlaps the next
    let (cw, ch) = (86.0, 36.0);
    let longest = xs.iter().map(|x| x.chars().count()).max().unwrap_or(0) as f64 * LABEL_EM;
    let turned = longest > cw - 6.0;
    let drop = if turned { 0.65 * longest + 14.0 } else { 20.0 };
    for f in &facets {
        let (w, h) = (
            120.0 + cw * xs.len() as f64,
            42.0 + drop + ch * ys.len() as f64,
        );
        let mut sv = format!(
            "<figure class=facet><svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h:.0}\">"
        );
        let top = 10.0 + ch * ys.len() as f64;
        for (xi, x) in xs.iter().enumerate() {
            let cx = 120.0 + cw * (xi as f64 + 0.5);
            sv += &if turned {
                format!(
                    "<text x=\"{cx:.0}\" y=\"{y:.0}\" font-size=\"12\" text-anchor=\"end\" transform=\"rotate(-40 {cx:.0} {y:.0})\">{}</text>",
                    esc(x),
                    y = top + 12.0
                )
            } else {
                format!(
                    "<text x=\"{cx:.0}\" y=\"{:.0}\" font-size=\"12\" text-anchor=\"middle\">{}</text>",
                    top + 16.0,
                    esc(x)
                )
            };
        }
        sv += &format!(
            "<text x=\"{:.0}\" y=\"{:.0}\" font-size=\"13\" text-anchor=\"middle\">{}</text>",
            120.0 + cw * xs.len() as f64 / 2.0,
            h - 10.0,
            esc(&info.labels[0])
        );
        for (yi, y) in ys.iter().enumerate() {
            sv += &format!(
                "<text x=\"110\" y=\"{:.0}\" font-size=\"12\" text-anchor=\"end\">{}</text>",
                10.0 + ch * (yi as f64 + 0.6),
                esc(y)
            );
        }
        if info.labels.len() > 1 {
            sv += &format!(
                "<text x=\"4\" y=\"{:.0}\" font-size=\"13\">{}</text>",
                h - 10.0,
                esc(&info.labels[1])
            );
        }
        for (xi, x) in xs.iter().enumerate() {
            for (yi, y) in ys.iter().enumerate() {
                let cell: Vec<&RunSummary> = summaries
                    .iter()
                    .filter(|s| {
                        key(s, 0) == *x
                            && (info.labels.len() < 2 || key(s, 1) == *y)
                            && facet(s) == *f
                    })
                    .collect();
                if cell.is_empty() {
                    continue;
                }
                let failed = |s: &&RunSummary| {
                    s.verdict == "error" || s.failed_checks.iter().any(|c| c == check)
                };
                let pass = cell.iter().filter(|s| !failed(s)).count();
                let worst = cell
                    .iter()
                    .min_by(|a, b| {
                        let k = |s: &RunSummary| {
                            (failed(&s) as u8, value(s).map_or(f64::NEG_INFINITY, shade))
                        };
                        let (ka, kb) = (k(a), k(b));
                        kb.0.cmp(&ka.0).then(ka.1.total_cmp(&kb.1))
                    })
                    .expect("not empty");
                let v = value(worst);
                let colour = match v {
                    _ if worst.verdict == "error" => "#888".to_string(),
                    Some(v) if pass < cell.len() => fill(false, 1.0 - shade(v)),
                    Some(v) => fill(true, shade(v)),
                    None => "#888".into(),
                };
                let (cx, cy) = (120.0 + cw * xi as f64, 10.0 + ch * yi as f64);
                sv += &format!(
                    "<a href=\"runs/{id}/report.html\"><rect x=\"{cx:.0}\" y=\"{cy:.0}\" width=\"{:.0}\" height=\"{:.0}\" fill=\"{colour}\" stroke=\"#fff\"><title>{id}: {}</title></rect><text x=\"{:.0}\" y=\"{:.0}\" font-size=\"11\" text-anchor=\"middle\" fill=\"#fff\">{} {}/{}</text></a>",
                    cw - 2.0,
                    ch - 2.0,
                    esc(&worst
                        .reasons
                        .first()
                        .cloned()
                        .unwrap_or_else(|| "pass".into())),
                    cx + cw / 2.0,
                    cy + ch / 2.0 + 4.0,
                    // no value: a run that broke, or one with nothing to measure (no plates)
                    v.map_or(
                        if worst.verdict == "error" {
                            "err"
                        } else {
                            "none"
                        }
                        .into(),
                        |v| if v.abs() >= 100.0 {
                            format!("{v:.0}")
                        } else {
                            format!("{v:.1}")
                        }
                    ),
                    pass,
                    cell.len(),
                    id = esc(&worst.id)
                );
            }
        }
        sv += "</svg>";
        if !f.is_empty() {
            sv += &format!("<figcaption>{}</figcaption>", esc(f));
        }
        sv += "</figure>";
        out += &sv;
    }
    out
}

/// A cell's colour: green for a pass, red for a failure; `x` in [0, 1] the darkness.
fn fill(pass: bool, x: f64) -> String {
    let x = x.clamp(0.0, 1.0);
    if pass {
        format!(
            "rgb({},{},{})",
            (120.0 - 100.0 * x) as u8,
            (190.0 - 60.0 * x) as u8,
            (120.0 - 90.0 * x) as u8
        )
    } else {
        format!(
            "rgb({},{},{})",
            (230.0 - 90.0 * x) as u8,
            (110.0 - 90.0 * x) as u8,
            (110.0 - 90.0 * x) as u8
        )
    }
}

/// The report of a sweep (or a merged set of shards).
pub fn sweep_page(info: &ShardInfo, summaries: &[RunSummary], ok: bool) -> String {
    let mut b = String::new();
    b += &format!("<h1>quadpulley sweep: {}</h1>\n", esc(&info.sweep));
    // the gate says how many runs failed and against what threshold, never a bare PASS
    b += &format!(
        "<div class=\"banner {}\"><span class=\"{}\">{}</span></div>\n",
        if ok { "bp" } else { "bf" },
        if ok { "pass" } else { "fail" },
        esc(&(if info.shard[1] > 1 {
            "partial: the gate is decided by merge; this shard alone: "
        } else {
            ""
        }
        .to_string()
            + &super::summary::gate_sentence(summaries, &info.gate, ok)))
    );
    b += &format!(
        "<p>Gate: {}; an expected failure (a world with <code>expect = \"fail\"</code> that failed) counts as meeting its expectation. Plan {}, master seed {}, shard {} of {}.</p>\n",
        match info.gate.mode {
            super::summary::GateMode::Every => "every run must pass".to_string(),
            super::summary::GateMode::PassRate => format!(
                "at least {:.0} % of the runs must pass",
                100.0 * info.gate.min_pass_rate
            ),
        },
        esc(&info.plan_hash),
        info.seed,
        info.shard[0],
        info.shard[1]
    );
    let mut by_worst: Vec<&RunSummary> = summaries.iter().collect();
    by_worst.sort_by(|a, b| worst_key(a).total_cmp(&worst_key(b)));
    if let Some(w) = by_worst.first().filter(|w| !w.headline.is_empty()) {
        b += &format!(
            "<p>{} run <a href=\"runs/{1}/report.html\">{1}</a>: {2}</p>\n",
            if w.verdict == "pass" {
                "Closest"
            } else {
                "Worst"
            },
            esc(&w.id),
            esc(&w.headline)
        );
    }
    // how the runs failed
    let groups = super::summary::by_signature(summaries);
    b += "<h2>How the runs failed</h2>\n<table><tr><th class=l>failure signature (checks: body at plate)</th><th>runs</th><th class=l>runs (worst first)</th></tr>\n";
    for (k, rs) in &groups {
        let links: Vec<String> = rs
            .iter()
            .take(8)
            .map(|r| {
                let words = super::summary::run_words(r);
                format!(
                    "<a href=\"runs/{0}/report.html\" title=\"run {0}\">{1}</a>",
                    esc(&r.id),
                    esc(if words.is_empty() { &r.id } else { &words })
                )
            })
            .collect();
        b += &format!(
            "<tr><td class=\"l {}\">{}</td><td>{}</td><td class=l>{}{}</td></tr>\n",
            match k.as_str() {
                "pass" => "pass",
                "expected failure" => "xfail",
                _ => "fail",
            },
            esc(k),
            rs.len(),
            links.join("; "),
            if rs.len() > 8 { " ..." } else { "" }
        );
    }
    b += "</table>\n";
    let over = format!(
        "{}{}{}",
        esc(info.labels.first().map_or("-", |s| s.as_str())),
        info.labels
            .get(1)
            .map_or(String::new(), |l| format!(" and {}", esc(l))),
        if info.labels.len() > 2 {
            ", one map per value of the others"
        } else {
            ""
        }
    );
    b += &format!("<h2>Clearance over {over}</h2>\n");
    b += &check_maps(
        info,
        summaries,
        "clearance",
        &|s| {
            s.metrics
                .as_ref()
                .and_then(|m| m.clearance_min_m)
                .map(|m| 1000.0 * m)
        },
        "mm",
        true,
    );
    b += &format!("<h2>Goal over {over}</h2>\n");
    b += &check_maps(
        info,
        summaries,
        "goal",
        &|s| s.metrics.as_ref().map(|m| 1000.0 * m.final_load_error_m),
        "mm of final load error",
        false,
    );
    b += "<h2>Distributions</h2>\n";
    let clear: Vec<f64> = summaries
        .iter()
        .filter_map(|s| s.metrics.as_ref().and_then(|m| m.clearance_min_m))
        .map(|m| 1000.0 * m)
        .collect();
    let steps: Vec<f64> = summaries
        .iter()
        .filter_map(|s| s.metrics.as_ref().map(|m| m.step_ms_median))
        .collect();
    b += &histogram("minimum true clearance", &clear, "mm");
    b += &histogram("median planner step time", &steps, "ms");
    b += "<h2>Runs, worst first</h2>\n<table><tr><th class=l>run</th><th>side view</th>";
    for l in &info.labels {
        b += &format!("<th>{}</th>", esc(l));
    }
    b += "<th>verdict</th><th>clearance (mm)</th><th class=l>body</th><th>goal error (mm)</th><th>min tension (N)</th><th>step median (ms)</th><th class=l>why</th></tr>\n";
    let mut order: Vec<&RunSummary> = summaries.iter().collect();
    order.sort_by(|a, b| worst_key(a).total_cmp(&worst_key(b)));
    for s in order {
        b += &format!(
            "<tr id=\"run-{0}\"><td class=l><a href=\"runs/{0}/report.html\">{0}</a></td><td>{1}</td>",
            esc(&s.id),
            if s.metrics.is_some() {
                format!(
                    "<a href=\"runs/{0}/report.html\"><img src=\"runs/{0}/{1}\" width=160 loading=lazy alt=\"side view of {0}\"></a>",
                    esc(&s.id),
                    super::RUN_PAGE_THUMB
                )
            } else {
                String::new()
            }
        );
        for l in &info.labels {
            b += &format!(
                "<td>{}</td>",
                s.params
                    .iter()
                    .find(|(k, _)| k == l)
                    .map(|(_, v)| esc(&super::summary::param_text(v)))
                    .unwrap_or_default()
            );
        }
        let m = s.metrics.as_ref();
        let mm = |v: Option<f64>| v.map_or("-".into(), |v| format!("{:.1}", 1000.0 * v));
        let tags: String = s
            .failed_checks
            .iter()
            .map(|c| format!("<span class=tag>{}</span>", esc(c)))
            .collect();
        b += &format!(
            "<td class=\"{0}\">{0}</td><td>{1}</td><td class=l>{2}</td><td>{3}</td><td>{4}</td><td>{5}</td><td class=l>{6}{7}</td></tr>\n",
            s.verdict,
            mm(m.and_then(|m| m.clearance_min_m)),
            m.and_then(|m| m.clearance_body.clone()).unwrap_or_default(),
            mm(m.map(|m| m.final_load_error_m)),
            f(m.map(|m| m.min_tension_n), 3),
            f(m.map(|m| m.step_ms_median), 2),
            tags,
            if s.reasons.is_empty() {
                String::new()
            } else {
                format!(
                    "<details><summary>why</summary>{}</details>",
                    esc(&s.reasons.join("; "))
                )
            }
        );
    }
    b += "</table>\n";
    page(&format!("quadpulley sweep {}", info.sweep), &b)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(world: &str, method: &str) -> RunSummary {
        RunSummary {
            index: 0,
            id: format!("{world}-{method}"),
            seed: 0,
            params: vec![
                ("world".into(), serde_json::json!(world)),
                ("obstacle_method".into(), serde_json::json!(method)),
            ],
            verdict: "pass".into(),
            reasons: Vec::new(),
            failed_checks: Vec::new(),
            metrics: None,
            headline: String::new(),
        }
    }

    fn info() -> ShardInfo {
        ShardInfo {
            sweep: "s".into(),
            plan_hash: "0".into(),
            shard: [1, 1],
            plan_ids: Vec::new(),
            run_ids: Vec::new(),
            seed: 0,
            gate: Default::default(),
            labels: vec!["world".into(), "obstacle_method".into()],
        }
    }

    /// The column labels of a map: (centre x, text, turned).
    fn column_labels(svg: &str) -> Vec<(f64, String, bool)> {
        svg.split("<text ")
            .skip(1)
            .filter(|t| {
                t.contains("font-size=\"12\"") && !t.contains("text-anchor=\"end\">")
                    || t.contains("rotate(")
            })
            .filter_map(|t| {
                let x: f64 = t.split("x=\"").nth(1)?.split('"').next()?.parse().ok()?;
                let text = t.split('>').nth(1)?.split('<').next()?.to_string();
                Some((x, text, t.contains("rotate(-40")))
            })
            .collect()
    }

    #[test]
    fn map_labels_never_overlap_and_values_are_unquoted() {
        // long world names, as in the planner comparison: turned, so they cannot overlap
        let long: Vec<RunSummary> = ["long-narrow-tunnel", "low-tunnel-must-fail", "stairs"]
            .iter()
            .flat_map(|w| [summary(w, "potential"), summary(w, "constraints")])
            .collect();
        let svg = check_maps(&info(), &long, "clearance", &|_| Some(1.0), "mm", true);
        assert!(!svg.contains("&quot;potential&quot;") && !svg.contains("\"potential\""));
        let labels = column_labels(&svg);
        assert!(
            labels.iter().any(|l| l.1 == "low-tunnel-must-fail"),
            "{labels:?}"
        );
        assert!(
            labels
                .iter()
                .filter(|l| l.1.contains("tunnel"))
                .all(|l| l.2),
            "{labels:?}"
        );
        // short names stay level, each narrower than its column
        let short: Vec<RunSummary> = ["a", "b"]
            .iter()
            .flat_map(|w| [summary(w, "potential")])
            .collect();
        let svg = check_maps(&info(), &short, "clearance", &|_| Some(1.0), "mm", true);
        let labels = column_labels(&svg);
        let cols: Vec<_> = labels.iter().filter(|l| l.1 == "a" || l.1 == "b").collect();
        assert_eq!(cols.len(), 2, "{labels:?}");
        assert!(cols.iter().all(|l| !l.2));
        assert!(cols[1].0 - cols[0].0 >= LABEL_EM * 1.0 + 6.0);
    }

    #[test]
    fn a_map_cell_without_a_value_says_none_and_err_only_for_a_run_that_broke() {
        // a world without plates has no clearance: its passing runs read "err" before
        let mut broke = summary("b", "potential");
        broke.verdict = "error".into();
        let runs = vec![summary("a", "potential"), broke];
        let svg = check_maps(&info(), &runs, "clearance", &|_| None, "mm", true);
        assert!(svg.contains(">none 1/1</text>"), "{svg}");
        assert!(svg.contains(">err 0/1</text>"), "{svg}");
    }

    #[test]
    fn a_histogram_of_equal_values_has_two_different_ends() {
        let svg = histogram("median planner step time", &[0.3, 0.3, 0.3], "ms");
        let ends: Vec<&str> = svg
            .split("font-size=\"11\"")
            .filter_map(|t| t.split('>').nth(1)?.split('<').next())
            .filter(|t| t.ends_with(" ms"))
            .collect();
        assert_eq!(ends.len(), 2, "{svg}");
        assert_ne!(ends[0], ends[1], "{svg}");
        // and a spread range keeps its one decimal
        let svg = histogram("x", &[1.0, 3.0], "mm");
        assert!(
            svg.contains(">1.0 mm<") && svg.contains(">3.0 mm<"),
            "{svg}"
        );
    }
}
