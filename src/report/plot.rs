//! SVG plots in the manner of the paper's Fig. 4: side view (x-z) with the plates and the cable
//! drawn at intervals, cable length over time, inputs over time. plotters' SVG backend with its
//! built-in font metrics: no system fonts are needed.

use crate::model::{idx, quadrotor_position};
use crate::sim::RunResult;
use crate::world::World;
use plotters::prelude::*;

type PlotResult = Result<String, String>;

fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("plot: {e:?}")
}

/// Every plot of a run, as (file name, SVG text).
pub fn all(world: &World, r: &RunResult) -> Result<Vec<(&'static str, String)>, String> {
    Ok(vec![
        ("side_view.svg", side_view(world, r)?),
        ("top_view.svg", top_view(world, r)?),
        ("cable_length.svg", cable_length(world, r)?),
        ("inputs.svg", inputs(world, r)?),
        ("clearance.svg", clearance(world, r)?),
        ("mismatch.svg", mismatch(r)?),
    ])
}

/// Load and quadrotor paths projected on axes `h` (horizontal) and `v` (vertical), and the values
/// along each axis that a view must show (paths and plate extents).
fn projected(
    world: &World,
    r: &RunResult,
    h: usize,
    v: usize,
) -> (Vec<(f64, f64)>, Vec<(f64, f64)>, Vec<f64>, Vec<f64>) {
    let load: Vec<(f64, f64)> = r.samples.iter().map(|s| (s.x[h], s.x[v])).collect();
    let quad: Vec<(f64, f64)> = r
        .samples
        .iter()
        .map(|s| {
            let q = quadrotor_position(&s.x);
            (q[h], q[v])
        })
        .collect();
    let mut hs: Vec<f64> = load.iter().chain(&quad).map(|p| p.0).collect();
    let mut vs: Vec<f64> = load.iter().chain(&quad).map(|p| p.1).collect();
    for p in &world.plates {
        let sp = p.span_at(0.0);
        let [a, b] = p.normal.in_plane();
        for (j, ax) in [a, b].into_iter().enumerate() {
            if ax == h {
                hs.extend(sp[j]);
            } else if ax == v {
                vs.extend(sp[j]);
            }
        }
        let n = p.normal.index();
        if n == h {
            hs.push(p.at);
        } else if n == v {
            vs.push(p.at);
        }
    }
    (load, quad, hs, vs)
}

/// The convex hull of a few points, counter-clockwise (Andrew's monotone chain).
fn convex_hull(pts: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut p = pts.to_vec();
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let it: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in it {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    hull
}

/// Side view (x-z): plates, load and quadrotor paths, the cable every 0.4 s, collisions.
pub fn side_view(world: &World, r: &RunResult) -> PlotResult {
    plan_view(world, r, 0, 2, "side view (x-z)")
}

/// Top view (x-y): plate footprints, load and quadrotor paths, the cable every 0.4 s, collisions.
pub fn top_view(world: &World, r: &RunResult) -> PlotResult {
    plan_view(world, r, 0, 1, "top view (x-y)")
}

/// A view on axes `h` (horizontal) and `v` (vertical). A plate whose normal is one of the view's
/// axes is drawn as a thick segment; one facing the viewer as a shaded rectangle.
fn plan_view(world: &World, r: &RunResult, h: usize, v: usize, title: &str) -> PlotResult {
    const AXES: [&str; 3] = ["x (m)", "y (m)", "z (m)"];
    let (load, quad, hs, vs) = projected(world, r, h, v);
    let (x0, x1) = bounds(&hs, 0.3);
    let (y0, y1) = bounds(&vs, 0.3);
    let width = 1000u32;
    let height =
        ((width as f64 - 120.0) * (y1 - y0) / (x1 - x0) + 120.0).clamp(300.0, 900.0) as u32;
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut c = ChartBuilder::on(&root)
            .caption(format!("{}: {title}", world.spec.name), ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        c.configure_mesh()
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc(AXES[h])
            .y_desc(AXES[v])
            .draw()
            .map_err(err)?;
        let edge = ShapeStyle {
            color: BLACK.mix(0.8),
            filled: true,
            stroke_width: 4,
        };
        for p in &world.plates {
            let sp = p.span_at(0.0);
            let [a, _] = p.normal.in_plane();
            let span = |axis: usize| if axis == a { sp[0] } else { sp[1] };
            let n = p.normal.index();
            if n == h {
                c.draw_series(LineSeries::new(
                    [(p.at, span(v)[0]), (p.at, span(v)[1])],
                    edge,
                ))
                .map_err(err)?;
            } else if n == v {
                c.draw_series(LineSeries::new(
                    [(span(h)[0], p.at), (span(h)[1], p.at)],
                    edge,
                ))
                .map_err(err)?;
            } else {
                let (sh, sv) = (span(h), span(v));
                c.draw_series([Rectangle::new(
                    [(sh[0], sv[0]), (sh[1], sv[1])],
                    BLACK.mix(0.15).filled(),
                )])
                .map_err(err)?;
            }
        }
        let every = ((0.4 / world.spec.mpc.dt).round() as usize).max(1);
        let cable = ShapeStyle {
            color: RGBColor(120, 120, 120).to_rgba(),
            filled: false,
            stroke_width: 1,
        };
        // snapshots every 0.4 s and at each collision's start: the cable, the quadrotor's box at
        // its attitude (the outline of its 8 corners in this view) and the load's ball to scale
        let px_per_m = (width as f64 - 95.0) / (x1 - x0);
        let ball_px = ((world.spec.vehicle.load_radius * px_per_m).round() as i32).max(2);
        let mut snaps: Vec<usize> = (0..load.len()).step_by(every).collect();
        for k in &r.collisions {
            if let Some(i) = r.samples.iter().rposition(|s| s.t <= k.start_s) {
                snaps.push(i);
            }
        }
        snaps.sort_unstable();
        snaps.dedup();
        let half = world.spec.vehicle.body_size.map(|x| 0.5 * x);
        for &i in &snaps {
            let (l, q) = (load[i], quad[i]);
            c.draw_series(LineSeries::new([l, q], cable)).map_err(err)?;
            let x = &r.samples[i].x;
            let rot = crate::model::rotation(&[x[idx::PHI], x[idx::PHI + 1], x[idx::PHI + 2]]);
            let corners: Vec<(f64, f64)> = (0..8)
                .map(|k| {
                    let e = [
                        if k & 1 == 0 { -half[0] } else { half[0] },
                        if k & 2 == 0 { -half[1] } else { half[1] },
                        if k & 4 == 0 { -half[2] } else { half[2] },
                    ];
                    let w = |row: usize| (0..3).map(|j| rot[row][j] * e[j]).sum::<f64>();
                    (q.0 + w(h), q.1 + w(v))
                })
                .collect();
            let hull = convex_hull(&corners);
            c.draw_series([Polygon::new(hull.clone(), RED.mix(0.25).filled())])
                .map_err(err)?;
            let mut outline = hull;
            outline.push(outline[0]);
            c.draw_series(LineSeries::new(outline, RED.stroke_width(1)))
                .map_err(err)?;
            c.draw_series([Circle::new(l, ball_px, BLUE.mix(0.5).filled())])
                .map_err(err)?;
        }
        c.draw_series(LineSeries::new(load, BLUE.stroke_width(2)))
            .map_err(err)?
            .label("load")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE.stroke_width(2)));
        c.draw_series(LineSeries::new(quad, RED.stroke_width(2)))
            .map_err(err)?
            .label("quadrotor")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
        // each collision marked where the body met the obstacle, in the body's colour
        let colour = |body: &str| match body {
            "quadrotor" => RED,
            "load" => BLUE,
            _ => RGBColor(90, 90, 90),
        };
        for (body, name) in [
            ("quadrotor", "quadrotor collision"),
            ("cable", "cable collision"),
            ("load", "load collision"),
        ] {
            let ks: Vec<_> = r.collisions.iter().filter(|k| k.body == body).collect();
            if ks.is_empty() {
                continue;
            }
            let col = colour(body);
            c.draw_series(
                ks.iter().map(|k| {
                    Cross::new((k.at_obstacle[h], k.at_obstacle[v]), 8, col.stroke_width(3))
                }),
            )
            .map_err(err)?
            .label(name)
            .legend(move |(x, y)| Cross::new((x + 10, y), 6, col.stroke_width(3)));
        }
        c.configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.9))
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(s)
}

/// True clearance of each body over time (per control interval), the paper's point clearance,
/// and the gate's threshold. Values above 0.5 m are clipped to keep the near misses readable.
pub fn clearance(world: &World, r: &RunResult) -> PlotResult {
    let t1 = r.final_time.max(1e-3);
    let cap = 0.5;
    let body = |i: usize| -> Vec<(f64, f64)> {
        r.samples
            .iter()
            .filter(|s| s.body_clearance_m[i].is_finite())
            .map(|s| (s.t, s.body_clearance_m[i].min(cap)))
            .collect()
    };
    let series: Vec<(&str, RGBColor, Vec<(f64, f64)>)> = vec![
        ("quadrotor", RED, body(0)),
        ("cable", RGBColor(120, 120, 120), body(1)),
        ("load", BLUE, body(2)),
        (
            "point (paper)",
            RGBColor(0, 150, 0),
            r.samples
                .iter()
                .filter_map(|s| s.clearance_m.map(|c| (s.t, c.min(cap))))
                .collect(),
        ),
    ];
    let lo = series
        .iter()
        .flat_map(|(_, _, v)| v.iter().map(|p| p.1))
        .fold(world.spec.gate.min_clearance_m, f64::min)
        .min(0.0);
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (900, 400)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut c = ChartBuilder::on(&root)
            .caption(
                "clearance to the obstacles (clipped at 0.5 m)",
                ("sans-serif", 20),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t1, (lo - 0.02)..(cap + 0.02))
            .map_err(err)?;
        c.configure_mesh()
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc("t (s)")
            .y_desc("clearance (m)")
            .draw()
            .map_err(err)?;
        let th = world.spec.gate.min_clearance_m;
        c.draw_series(LineSeries::new(
            [(0.0, th), (t1, th)],
            BLACK.stroke_width(2),
        ))
        .map_err(err)?
        .label("threshold")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        for (name, color, pts) in series {
            if pts.is_empty() {
                continue;
            }
            c.draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        c.configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.9))
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(s)
}

/// Model mismatch over time: the one-step errors (load position, cable length, attitude) and the
/// planner's open-loop load-position error 0.4 s, 1 s and one horizon ahead.
pub fn mismatch(r: &RunResult) -> PlotResult {
    use crate::sim::mismatch::{GROUPS, HORIZONS};
    let panels = [
        ("load_position_m", "one-step mismatch: load position (m)"),
        ("cable_length_m", "one-step mismatch: cable length (m)"),
        ("attitude_rad", "one-step mismatch: attitude (rad)"),
    ];
    let t1 = r.final_time.max(1e-3);
    let g_of = |key: &str| {
        GROUPS
            .iter()
            .position(|(n, _, _)| *n == key)
            .expect("group")
    };
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (900, 930)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let areas = root.split_evenly((4, 1));
        for (area, (key, title)) in areas.iter().zip(panels) {
            let g = g_of(key);
            let pts: Vec<(f64, f64)> = r
                .samples
                .iter()
                .filter_map(|s| s.mismatch.map(|m| (s.t, m[g])))
                .collect();
            let hi = pts.iter().map(|p| p.1).fold(1e-9, f64::max);
            let mut c = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(25)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..t1, 0.0..hi * 1.1)
                .map_err(err)?;
            c.configure_mesh()
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .draw()
                .map_err(err)?;
            c.draw_series(LineSeries::new(pts, BLUE.stroke_width(2)))
                .map_err(err)?;
        }
        let g = g_of("load_position_m");
        let colors = [RGBColor(0, 150, 0), BLUE, RED];
        let series: Vec<Vec<(f64, f64)>> = (0..3)
            .map(|k| {
                r.samples
                    .iter()
                    .filter_map(|s| s.horizon_mismatch[k].map(|m| (s.t, m[g])))
                    .collect()
            })
            .collect();
        let hi = series.iter().flatten().map(|p| p.1).fold(1e-9, f64::max);
        let mut c = ChartBuilder::on(&areas[3])
            .caption(
                "open-loop plan error: load position (m), by how far ahead it was planned",
                ("sans-serif", 16),
            )
            .margin(8)
            .x_label_area_size(25)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..t1, 0.0..hi * 1.1)
            .map_err(err)?;
        c.configure_mesh()
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .draw()
            .map_err(err)?;
        for (k, pts) in series.into_iter().enumerate() {
            let color = colors[k];
            c.draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(err)?
                .label(HORIZONS[k].0)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        c.configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.9))
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(s)
}

/// Cable length over time with its bounds.
pub fn cable_length(world: &World, r: &RunResult) -> PlotResult {
    let pts: Vec<(f64, f64)> = r.samples.iter().map(|s| (s.t, s.x[idx::L])).collect();
    let t1 = r.final_time.max(1e-3);
    let (lo, hi) = (world.spec.cable.length_min, world.spec.cable.length_max);
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (900, 350)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut c = ChartBuilder::on(&root)
            .caption("cable length", ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..t1, (lo - 0.05)..(hi + 0.05))
            .map_err(err)?;
        c.configure_mesh()
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc("t (s)")
            .y_desc("L (m)")
            .draw()
            .map_err(err)?;
        for b in [lo, hi] {
            c.draw_series(LineSeries::new(
                [(0.0, b), (t1, b)],
                BLACK.mix(0.5).stroke_width(1),
            ))
            .map_err(err)?;
        }
        c.draw_series(LineSeries::new(pts, BLUE.stroke_width(2)))
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(s)
}

/// The five inputs over time, one panel each: held over each control interval, as the plant
/// receives them, with the planner's bounds dashed.
pub fn inputs(world: &World, r: &RunResult) -> PlotResult {
    let names = [
        "thrust f (N)",
        "M_x (N m)",
        "M_y (N m)",
        "M_z (N m)",
        "pulley torque tau (N m)",
    ];
    let (lo, hi) = world.spec.mpc.bounds.arrays();
    let dt = world.spec.mpc.dt;
    let t1 = r.final_time.max(1e-3);
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (900, 1000)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let panels = root.split_evenly((5, 1));
        for (j, area) in panels.iter().enumerate() {
            // each input held over its control interval, as the plant receives it
            let mut pts: Vec<(f64, f64)> = Vec::with_capacity(2 * r.samples.len());
            for smp in &r.samples {
                pts.push((smp.t, smp.u[j]));
                pts.push(((smp.t + dt).min(t1), smp.u[j]));
            }
            let mut vals: Vec<f64> = pts.iter().map(|p| p.1).collect();
            vals.extend([lo[j], hi[j]].into_iter().filter(|b| b.is_finite()));
            let (y0, y1) = bounds(&vals, 0.1);
            let mut c = ChartBuilder::on(area)
                .caption(names[j], ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(25)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..t1, y0..y1)
                .map_err(err)?;
            c.configure_mesh()
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .draw()
                .map_err(err)?;
            c.draw_series(LineSeries::new(pts, BLUE.stroke_width(2)))
                .map_err(err)?;
            // the planner's bounds, dashed
            for b in [lo[j], hi[j]].into_iter().filter(|b| b.is_finite()) {
                c.draw_series(DashedLineSeries::new(
                    [(0.0, b), (t1, b)],
                    6,
                    4,
                    BLACK.mix(0.6).stroke_width(1),
                ))
                .map_err(err)?;
            }
        }
        root.present().map_err(err)?;
    }
    Ok(s)
}

/// A tick label without "-0.0" (plotters formats a tiny negative value with its sign), in
/// scientific notation below 1e-3.
pub(crate) fn tick(v: &f64) -> String {
    let a = v.abs();
    if a < 1e-12 {
        return "0".into();
    }
    if a < 1e-3 {
        return format!("{v:.1e}");
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

/// A padded range of the finite values of `v` (never empty).
fn bounds(v: &[f64], pad: f64) -> (f64, f64) {
    let (mut lo, mut hi) = v
        .iter()
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    if !lo.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    let span = (hi - lo).max(1e-3 * lo.abs().max(hi.abs()).max(1e-3));
    (lo - pad * span, hi + pad * span)
}
