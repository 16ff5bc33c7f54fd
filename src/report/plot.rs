//! SVG plots in the manner of the paper's Fig. 4: side view (x-z) with the plates and the cable
//! drawn at intervals, cable length over time, inputs over time. plotters' SVG backend with its
//! built-in font metrics: no system fonts are needed.

use crate::model::{idx, quadrotor_position};
use crate::sim::RunResult;
use crate::world::World;
use plotters::prelude::*;

/// A plot with what the replay needs to draw on it.
#[derive(Clone, Debug, Default)]
pub struct Figure {
    /// The SVG.
    pub svg: String,
    /// For a plot over time: where time runs, in the SVG's pixels.
    pub time_axis: Option<TimeAxis>,
    /// For a view: the bodies and the plan at every sample, in the SVG's pixels.
    pub frames: Option<ViewFrames>,
}

/// Where time runs on a plot: `t0..t1` maps linearly onto pixels `x0..x1`; the plot spans
/// `y0..y1`.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct TimeAxis {
    /// First time (s).
    pub t0: f64,
    /// Last time (s).
    pub t1: f64,
    /// Its pixel.
    pub x0: i32,
    /// Its pixel.
    pub x1: i32,
    /// Top of the plot (pixel).
    pub y0: i32,
    /// Bottom of the plot (pixel).
    pub y1: i32,
}

/// The bodies of a view at every sample, in pixels: the load's centre and ball radius, the
/// quadrotor's outline at its attitude, the plan's load and quadrotor paths.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ViewFrames {
    /// The load's ball radius (pixels).
    pub ball: i32,
    /// The load's centre per sample.
    pub load: Vec<[i32; 2]>,
    /// The quadrotor's centre per sample.
    pub quad: Vec<[i32; 2]>,
    /// The quadrotor's box outline per sample.
    pub hull: Vec<Vec<[i32; 2]>>,
    /// The planned load path per sample.
    pub plan_load: Vec<Vec<[i32; 2]>>,
    /// The planned quadrotor path per sample.
    pub plan_quad: Vec<Vec<[i32; 2]>>,
    /// The plotting area (x0, y0, x1, y1), to clip the replay's drawing to.
    pub area: [i32; 4],
    /// The boxes (x0, y0, x1, y1) of the labels, time ticks and legend drawn on the view: no
    /// two overlap.
    #[serde(skip)]
    pub labels: Vec<[i32; 4]>,
}

/// Pixel boxes already taken on a view, for placing labels where they cover no other label.
#[derive(Default)]
struct Taken(Vec<[i32; 4]>);

impl Taken {
    fn free(&self, b: [i32; 4]) -> bool {
        self.0
            .iter()
            .all(|o| b[2] <= o[0] || o[2] <= b[0] || b[3] <= o[1] || o[3] <= b[1])
    }

    /// The first of `b` moved down (then up) by whole lines, on the right of `left` (then on
    /// its left), that is free and inside `area`; taken, and returned. `None` when every place
    /// is taken.
    fn place(&mut self, b: [i32; 4], left: i32, area: [i32; 4]) -> Option<[i32; 4]> {
        let (h, w) = (b[3] - b[1] + 2, b[2] - b[0]);
        let moved = |k: i32, x: i32| [x, b[1] + k * h, x + w, b[3] + k * h];
        let fits =
            |c: &[i32; 4]| c[0] >= area[0] && c[2] <= area[2] && c[1] >= area[1] && c[3] <= area[3];
        let found = (0..12)
            .flat_map(|k| {
                [b[0], left - w - (b[0] - left)]
                    .into_iter()
                    .flat_map(move |x| [moved(k, x), moved(-k, x)])
            })
            .find(|c| fits(c) && self.free(*c))?;
        self.0.push(found);
        Some(found)
    }
}

/// The box of `text` at plotters' size `font_px` drawn from its top left corner `(x, y)`, as
/// plotters places text: its SVG writes the size over 1.24 as `font-size` (so 15 is 12.1 px),
/// and a sans-serif character is about 0.6 of that wide; the height is kept at `font_px`.
fn text_box(text: &str, font_px: i32, x: i32, y: i32) -> [i32; 4] {
    let em = font_px as f64 / 1.24;
    let w = (0.6 * em * text.chars().count() as f64).ceil() as i32;
    [x, y, x + w, y + font_px]
}

impl Figure {
    /// A plot over time.
    fn over_time(svg: String, axis: Option<TimeAxis>) -> Self {
        Self {
            svg,
            time_axis: axis,
            frames: None,
        }
    }
}

fn time_axis<DB: DrawingBackend>(
    c: &ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, impl Ranged<ValueType = f64>>,
    >,
    t1: f64,
    height: i32,
) -> TimeAxis {
    let (xr, _) = c.plotting_area().get_pixel_range();
    TimeAxis {
        t0: 0.0,
        t1,
        x0: xr.start,
        x1: xr.end,
        y0: 0,
        y1: height,
    }
}

fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("plot: {e:?}")
}

/// A run's plots: (file name, figure), in the page's order.
pub type Figures = Vec<(&'static str, Figure)>;

/// Every plot of a run with its replay data, in the page's order.
pub fn figures(world: &World, r: &RunResult) -> Result<Figures, String> {
    Ok(vec![
        (
            "side_view.svg",
            plan_view(world, r, 0, 2, "side view (x-z)", false)?,
        ),
        (
            "side_zoom.svg",
            plan_view(world, r, 0, 2, "side view, zoom on the obstacles", true)?,
        ),
        (
            "top_view.svg",
            plan_view(world, r, 0, 1, "top view (x-y)", false)?,
        ),
        ("clearance.svg", clearance_fig(world, r)?),
        ("cable_length.svg", cable_length_fig(world, r)?),
        ("inputs.svg", inputs_fig(world, r)?),
        ("attitude.svg", attitude_fig(r)?),
        ("solve_time.svg", solve_time_fig(world, r)?),
        ("mismatch.svg", mismatch_fig(r)?),
    ])
}

/// The plates in a view on axes `h` (across) and `v` (up) at `t = 0`: a plate that the view
/// sees edge-on as a line of `stroke` px, one that faces it as a rectangle shaded `shade`.
fn draw_plates<DB: DrawingBackend>(
    c: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    world: &World,
    h: usize,
    v: usize,
    stroke: u32,
    shade: f64,
) -> Result<(), String> {
    let edge = ShapeStyle {
        color: BLACK.mix(0.8),
        filled: true,
        stroke_width: stroke,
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
                BLACK.mix(shade).filled(),
            )])
            .map_err(err)?;
        }
    }
    Ok(())
}

/// A body's colour in the views: the quadrotor red, the load blue, the cable grey.
fn body_colour(body: &str) -> RGBColor {
    match body {
        "quadrotor" => RED,
        "load" => BLUE,
        _ => RGBColor(90, 90, 90),
    }
}

/// Width of [`thumbnail`]'s SVG (px): drawn at 160 px on the sweep page, so its strokes show
/// at half their width.
pub const THUMB_WIDTH: u32 = 320;

/// A sweep page's thumbnail of a run: the side view (x-z) with no text at all (no title, ticks,
/// legend or labels, which a 160 px image would shrink to 3 px), only what reads at that size:
/// the plates, the load's path (blue) and the quadrotor's (red) with a dot where each ended,
/// and a cross where a body met a plate. It spans what the side view spans (the paths and
/// the plates, 30 % beyond), at one scale across and up.
pub fn thumbnail(world: &World, r: &RunResult) -> Result<String, String> {
    let (h, v) = (0, 2);
    let (load, quad, hs, vs) = projected(world, r, h, v);
    let (mut x0, mut x1) = bounds(&hs, 0.3);
    let (mut y0, mut y1) = bounds(&vs, 0.3);
    let width = THUMB_WIDTH as f64;
    // a metre as long across as up, between a third and three quarters of the width high; the
    // scene centred in the room that adds
    let mut height = width * (y1 - y0) / (x1 - x0);
    let (lo, hi) = (width / 3.0, 0.75 * width);
    if height < lo {
        let extra = (lo - height) / width * (x1 - x0);
        y0 -= 0.5 * extra;
        y1 += 0.5 * extra;
        height = lo;
    } else if height > hi {
        let extra = (y1 - y0) * width / hi - (x1 - x0);
        x0 -= 0.5 * extra;
        x1 += 0.5 * extra;
        height = hi;
    }
    let frame: Frame = [x0, x1, y0, y1];
    let mut s = String::new();
    {
        let root =
            SVGBackend::with_string(&mut s, (THUMB_WIDTH, height as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut c = ChartBuilder::on(&root)
            .margin(4)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        draw_plates(&mut c, world, h, v, 5, 0.2)?;
        for (path, colour) in [(&load, BLUE), (&quad, RED)] {
            for piece in clip_path(path, frame) {
                c.draw_series(LineSeries::new(piece, colour.stroke_width(3)))
                    .map_err(err)?;
            }
            // where it ended, so that a hover that barely moves still shows
            if let Some(&end) = path.last().filter(|p| inside(**p, frame)) {
                c.draw_series([Circle::new(end, 5, colour.filled())])
                    .map_err(err)?;
            }
        }
        for k in &r.collisions {
            let at = (k.at_obstacle[h], k.at_obstacle[v]);
            if inside(at, frame) {
                let col = body_colour(&k.body);
                c.draw_series([Cross::new(at, 7, col.stroke_width(3))])
                    .map_err(err)?;
            }
        }
        root.present().map_err(err)?;
    }
    Ok(s)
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

/// The quadrotor's box at the attitude of state `x`, centred at `q` (in the view's axes `h`,
/// `v`): the outline of its 8 corners in the view.
fn box_outline(
    x: &crate::model::State,
    q: (f64, f64),
    half: [f64; 3],
    h: usize,
    v: usize,
) -> Vec<(f64, f64)> {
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
    convex_hull(&corners)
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

/// A view's frame `[x0, x1, y0, y1]` in data units.
type Frame = [f64; 4];

fn inside(p: (f64, f64), f: Frame) -> bool {
    p.0 >= f[0] && p.0 <= f[1] && p.1 >= f[2] && p.1 <= f[3]
}

/// The part of segment `a`-`b` inside the frame (Liang and Barsky), if any.
fn clip_segment(a: (f64, f64), b: (f64, f64), f: Frame) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - f[0]),
        (dx, f[1] - a.0),
        (-dy, a.1 - f[2]),
        (dy, f[3] - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    (t0 <= t1).then(|| {
        (
            (a.0 + t0 * dx, a.1 + t0 * dy),
            (a.0 + t1 * dx, a.1 + t1 * dy),
        )
    })
}

/// The pieces of a path inside the frame, each cut where it crosses the frame: plotters would
/// pin the points outside to the frame's edge, drawing the body where it never was.
fn clip_path(pts: &[(f64, f64)], f: Frame) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut open = false;
    if pts.len() == 1 && inside(pts[0], f) {
        return vec![pts.to_vec()];
    }
    for w in pts.windows(2) {
        match clip_segment(w[0], w[1], f) {
            Some((a, b)) => {
                if !open {
                    out.push(vec![a]);
                }
                let piece = out.last_mut().expect("a piece was opened");
                piece.push(b);
                // the path goes on inside only if the segment ended inside
                open = b == w[1];
            }
            None => open = false,
        }
    }
    out
}

/// A view on axes `h` (horizontal) and `v` (vertical). A plate whose normal is one of the view's
/// axes is drawn as a thick segment; one facing the viewer as a shaded rectangle.
fn plan_view(
    world: &World,
    r: &RunResult,
    h: usize,
    v: usize,
    title: &str,
    zoom: bool,
) -> Result<Figure, String> {
    const AXES: [&str; 3] = ["x (m)", "y (m)", "z (m)"];
    let (load, quad, mut hs, mut vs) = projected(world, r, h, v);
    if zoom && !world.plates.is_empty() {
        // the plates and 0.4 m around them
        (hs, vs) = (Vec::new(), Vec::new());
        for p in &world.plates {
            let (c, e) = (p.center(0.0), p.half_extents());
            hs.extend([c[h] - e[h] - 0.4, c[h] + e[h] + 0.4]);
            vs.extend([c[v] - e[v] - 0.4, c[v] + e[v] + 0.4]);
        }
    }
    let pad = if zoom { 0.0 } else { 0.3 };
    let (x0, mut x1) = bounds(&hs, pad);
    let (mut y0, mut y1) = bounds(&vs, pad);
    // the aspect ratio kept: a metre is as long across as up
    let mut width = 1000.0f64;
    let ratio = (y1 - y0) / (x1 - x0);
    let mut height = (width - 120.0) * ratio + 120.0;
    if height > 900.0 {
        height = 900.0;
        width = ((height - 120.0) / ratio + 120.0).max(400.0);
        x1 = x0 + (width - 120.0) * (y1 - y0) / (height - 120.0);
    } else if height < 300.0 {
        // a flat scene: more height above and below, at the same scale
        let extra = (300.0 - height) / (width - 120.0) * (x1 - x0);
        y0 -= 0.5 * extra;
        y1 += 0.5 * extra;
        height = 300.0;
    }
    let (width, height) = (width as u32, height as u32);
    let frame: Frame = [x0, x1, y0, y1];
    let mut fr = ViewFrames::default();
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
            .label_style(("sans-serif", 15))
            .max_light_lines(1)
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc(AXES[h])
            .y_desc(AXES[v])
            .draw()
            .map_err(err)?;
        draw_plates(&mut c, world, h, v, 4, 0.15)?;
        let spec = c.as_coord_spec().clone();
        let to_px = |p: (f64, f64)| spec.translate(&p);
        let (xr, yr) = c.plotting_area().get_pixel_range();
        let area = [xr.start, yr.start, xr.end, yr.end];
        // the legend in the corner that covers the fewest points of the paths
        let legend_entries = 2 + ["quadrotor", "cable", "load"]
            .iter()
            .filter(|b| r.collisions.iter().any(|k| k.body == **b))
            .count() as i32;
        let (lw, lh) = (210, 22 * legend_entries + 10);
        let corners = [
            (
                SeriesLabelPosition::UpperRight,
                [area[2] - lw - 10, area[1] + 10],
            ),
            (SeriesLabelPosition::UpperLeft, [area[0] + 10, area[1] + 10]),
            (
                SeriesLabelPosition::LowerRight,
                [area[2] - lw - 10, area[3] - lh - 10],
            ),
            (
                SeriesLabelPosition::LowerLeft,
                [area[0] + 10, area[3] - lh - 10],
            ),
        ];
        let covered = |o: [i32; 2]| {
            load.iter()
                .chain(quad.iter())
                .map(|p| to_px(*p))
                .filter(|q| q.0 >= o[0] && q.0 <= o[0] + lw && q.1 >= o[1] && q.1 <= o[1] + lh)
                .count()
        };
        let (legend_at, corner) = corners
            .iter()
            .min_by_key(|(_, o)| covered(*o))
            .map(|(p, o)| (p.clone(), *o))
            .expect("four corners");
        let mut taken = Taken::default();
        taken
            .0
            .push([corner[0], corner[1], corner[0] + lw, corner[1] + lh]);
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
        // and at each body's closest approach (its deepest point, if it collided)
        for m in r.body_clearance.iter().flatten() {
            if let Some(i) = r.samples.iter().rposition(|s| s.t <= m.t_s) {
                snaps.push(i);
            }
        }
        snaps.sort_unstable();
        snaps.dedup();
        let half = world.spec.vehicle.body_size.map(|x| 0.5 * x);
        // only what lies in the view is drawn (a zoom cuts the paths at its frame)
        for &i in &snaps {
            let (l, q) = (load[i], quad[i]);
            if let Some((a, b)) = clip_segment(l, q, frame) {
                c.draw_series(LineSeries::new([a, b], cable)).map_err(err)?;
            }
            let hull = box_outline(&r.samples[i].x, q, half, h, v);
            if hull.iter().all(|p| inside(*p, frame)) {
                c.draw_series([Polygon::new(hull.clone(), RED.mix(0.25).filled())])
                    .map_err(err)?;
                let mut outline = hull;
                outline.push(outline[0]);
                c.draw_series(LineSeries::new(outline, RED.stroke_width(1)))
                    .map_err(err)?;
            }
            if inside(l, frame) {
                c.draw_series([Circle::new(l, ball_px, BLUE.mix(0.5).filled())])
                    .map_err(err)?;
            }
        }
        for (path, colour, name) in [(&load, BLUE, "load"), (&quad, RED, "quadrotor")] {
            let mut pieces = clip_path(path, frame);
            if pieces.is_empty() {
                // nothing in view: the legend keeps its entry
                pieces.push(Vec::new());
            }
            for (k, piece) in pieces.into_iter().enumerate() {
                let a = c
                    .draw_series(LineSeries::new(piece, colour.stroke_width(2)))
                    .map_err(err)?;
                if k == 0 {
                    a.label(name).legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2))
                    });
                }
            }
        }
        // each collision marked where the body met the obstacle, in the body's colour
        let colour = body_colour;
        for (body, name) in [
            ("quadrotor", "quadrotor collision"),
            ("cable", "cable collision"),
            ("load", "load collision"),
        ] {
            let ks: Vec<_> = r
                .collisions
                .iter()
                .filter(|k| k.body == body && inside((k.at_obstacle[h], k.at_obstacle[v]), frame))
                .collect();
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
        // time ticks on the load's path, every second
        let mut k = 1.0;
        while let Some(i) = r.samples.iter().position(|m| m.t >= k - 1e-9) {
            let p = load[i];
            let label = format!("{k:.0} s");
            let (x, y) = to_px(p);
            // a tick whose label would cover another (they stack where the load slows down
            // at the goal) is left out
            let bx = text_box(&label, 15, x + 4, y + 2);
            if inside(p, frame) && taken.free(bx) {
                taken.0.push(bx);
                c.draw_series([Circle::new(p, 3, BLACK.filled())])
                    .map_err(err)?;
                root.draw(&Text::new(
                    label,
                    (bx[0], bx[1]),
                    ("sans-serif", 15).into_font().color(&BLACK.mix(0.8)),
                ))
                .map_err(err)?;
            }
            k += 1.0;
        }
        // the witness segment of each body's closest approach, labelled
        for (b, m) in r.body_clearance.iter().enumerate() {
            let Some(m) = m else { continue };
            if m.min_m > 0.2 {
                continue;
            }
            let col = [RED, RGBColor(90, 90, 90), BLUE][b];
            let a = (m.witness_body[h], m.witness_body[v]);
            let o = (m.witness_obstacle[h], m.witness_obstacle[v]);
            if !(inside(a, frame) && inside(o, frame)) {
                continue;
            }
            c.draw_series(LineSeries::new([a, o], col.stroke_width(2)))
                .map_err(err)?;
            c.draw_series([Circle::new(o, 3, col.filled())])
                .map_err(err)?;
            let label = format!(
                "{} {:.0} mm at {:.2} s",
                crate::sim::audit::BODY_NAMES[b],
                1000.0 * m.min_m,
                m.t_s
            );
            // beside the witness, moved by whole lines off any other label and the legend
            let (x, y) = to_px(a);
            if let Some(bx) = taken.place(text_box(&label, 15, x + 6, y - 18), x, area) {
                // on a light ground, readable over a plate's edge or a path
                root.draw(&Rectangle::new(
                    [(bx[0] - 2, bx[1] - 1), (bx[2] + 2, bx[3] - 1)],
                    WHITE.mix(0.75).filled(),
                ))
                .map_err(err)?;
                root.draw(&Text::new(
                    label,
                    (bx[0], bx[1]),
                    ("sans-serif", 15).into_font().color(&col),
                ))
                .map_err(err)?;
            }
        }
        c.configure_series_labels()
            .label_font(("sans-serif", 15))
            .position(legend_at)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.9))
            .draw()
            .map_err(err)?;
        fr.labels = taken.0;
        // the replay's frames: every sample's bodies and plan, in this view's pixels
        let px = |p: (f64, f64)| {
            let (a, b) = c.as_coord_spec().translate(&p);
            [a, b]
        };
        fr.ball = ball_px;
        fr.area = area;
        for (i, smp) in r.samples.iter().enumerate() {
            let q = quad[i];
            fr.load.push(px(load[i]));
            fr.quad.push(px(q));
            fr.hull.push(
                box_outline(&smp.x, q, half, h, v)
                    .into_iter()
                    .map(px)
                    .collect(),
            );
            fr.plan_load
                .push(smp.plan.iter().map(|n| px((n[0][h], n[0][v]))).collect());
            fr.plan_quad
                .push(smp.plan.iter().map(|n| px((n[1][h], n[1][v]))).collect());
        }
        root.present().map_err(err)?;
    }
    Ok(Figure {
        svg: s,
        time_axis: None,
        frames: Some(fr),
    })
}

/// True clearance of each body over time (per control interval), the paper's point clearance,
/// and the gate's threshold, in mm. Values above 500 mm are clipped to keep the near misses
/// readable.
fn clearance_fig(world: &World, r: &RunResult) -> Result<Figure, String> {
    let t1 = r.final_time.max(1e-3);
    // in mm, as the verdict, the tables and the terminal say it
    let cap = 500.0;
    let body = |i: usize| -> Vec<(f64, f64)> {
        r.samples
            .iter()
            .filter(|s| s.body_clearance_m[i].is_finite())
            .map(|s| (s.t, (1000.0 * s.body_clearance_m[i]).min(cap)))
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
                .filter_map(|s| s.clearance_m.map(|c| (s.t, (1000.0 * c).min(cap))))
                .collect(),
        ),
    ];
    let lo = series
        .iter()
        .flat_map(|(_, _, v)| v.iter().map(|p| p.1))
        .fold(1000.0 * world.spec.gate.min_clearance_m, f64::min)
        .min(0.0);
    let mut s = String::new();
    let axis;
    {
        let root = SVGBackend::with_string(&mut s, (900, 400)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut c = ChartBuilder::on(&root)
            .caption(
                "clearance to the obstacles (clipped at 500 mm)",
                ("sans-serif", 20),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t1, (lo - 20.0)..(cap + 20.0))
            .map_err(err)?;
        c.configure_mesh()
            .label_style(("sans-serif", 15))
            .max_light_lines(1)
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc("t (s)")
            .y_desc("clearance (mm)")
            .draw()
            .map_err(err)?;
        let th = 1000.0 * world.spec.gate.min_clearance_m;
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
            .label_font(("sans-serif", 15))
            .border_style(BLACK)
            .background_style(WHITE.mix(0.9))
            .draw()
            .map_err(err)?;
        axis = Some(time_axis(&c, t1, 400));
        root.present().map_err(err)?;
    }
    Ok(Figure::over_time(s, axis))
}

/// Model mismatch over time: the one-step errors (load position, cable length, attitude) and the
/// planner's open-loop load-position error 0.4 s, 1 s and one horizon ahead.
fn mismatch_fig(r: &RunResult) -> Result<Figure, String> {
    use crate::sim::mismatch::{GROUPS, HORIZONS};
    let panels = [
        (
            "load_position_m",
            "one-step mismatch, load position (m, log scale)",
        ),
        (
            "cable_length_m",
            "one-step mismatch, cable length (m, log scale)",
        ),
        (
            "attitude_rad",
            "one-step mismatch, attitude (rad, log scale)",
        ),
    ];
    let t1 = r.final_time.max(1e-3);
    let g_of = |key: &str| {
        GROUPS
            .iter()
            .position(|(n, _, _)| *n == key)
            .expect("group")
    };
    let mut s = String::new();
    let axis;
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
                .filter(|p| p.1 > 0.0)
                .collect();
            let (lo, hi) = log_range(pts.iter().map(|p| p.1));
            let mut c = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(25)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..t1, (lo..hi).log_scale())
                .map_err(err)?;
            c.configure_mesh()
                .label_style(("sans-serif", 15))
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .y_max_light_lines(0)
                .x_max_light_lines(1)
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
                    .filter(|p| p.1 > 0.0)
                    .collect()
            })
            .collect();
        let (lo, hi) = log_range(series.iter().flatten().map(|p| p.1));
        let mut c = ChartBuilder::on(&areas[3])
            .caption(
                "open-loop plan error, load position (m, log scale), by how far ahead it was planned",
                ("sans-serif", 16),
            )
            .margin(8)
            .x_label_area_size(25)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..t1, (lo..hi).log_scale())
            .map_err(err)?;
        c.configure_mesh()
            .label_style(("sans-serif", 15))
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .y_max_light_lines(0)
            .x_max_light_lines(1)
            .draw()
            .map_err(err)?;
        for (k, pts) in series.into_iter().enumerate() {
            let color = colors[k];
            c.draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(err)?
                .label(match HORIZONS[k].0 {
                    "t_0.4s" => "planned 0.4 s ahead",
                    "t_1s" => "planned 1 s ahead",
                    _ => "planned one horizon ahead",
                })
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        c.configure_series_labels()
            .label_font(("sans-serif", 15))
            .border_style(BLACK)
            .background_style(WHITE.mix(0.9))
            .draw()
            .map_err(err)?;
        axis = Some(time_axis(&c, t1, 930));
        root.present().map_err(err)?;
    }
    Ok(Figure::over_time(s, axis))
}

/// Cable length over time with its bounds.
fn cable_length_fig(world: &World, r: &RunResult) -> Result<Figure, String> {
    let pts: Vec<(f64, f64)> = r.samples.iter().map(|s| (s.t, s.x[idx::L])).collect();
    let t1 = r.final_time.max(1e-3);
    let (lo, hi) = (world.spec.cable.length_min, world.spec.cable.length_max);
    let mut s = String::new();
    let axis;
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
            .label_style(("sans-serif", 15))
            .max_light_lines(1)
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
        axis = Some(time_axis(&c, t1, 350));
        root.present().map_err(err)?;
    }
    Ok(Figure::over_time(s, axis))
}

/// The five inputs over time, one panel each: held over each control interval, as the plant
/// receives them, with the planner's bounds dashed.
fn inputs_fig(world: &World, r: &RunResult) -> Result<Figure, String> {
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
    let mut dashes: Vec<String> = Vec::new();
    let mut s = String::new();
    let mut axis = None;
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
                .label_style(("sans-serif", 15))
                .max_light_lines(1)
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .draw()
                .map_err(err)?;
            if j == 0 {
                axis = Some(time_axis(&c, t1, 1000));
            }
            c.draw_series(LineSeries::new(pts, BLUE.stroke_width(2)))
                .map_err(err)?;
            // the planner's bounds, dashed
            for b in [lo[j], hi[j]].into_iter().filter(|b| b.is_finite()) {
                dashes.push(dashed(&c, (0.0, b), (t1, b)));
            }
        }
        root.present().map_err(err)?;
    }
    let s = with_dashes(s, &dashes);
    Ok(Figure::over_time(s, axis))
}

/// Attitude (roll, pitch, yaw) and body rates over time, in degrees.
fn attitude_fig(r: &RunResult) -> Result<Figure, String> {
    let t1 = r.final_time.max(1e-3);
    let deg = 180.0 / std::f64::consts::PI;
    let colours = [RED, RGBColor(0, 150, 0), BLUE];
    let mut s = String::new();
    let mut axis = None;
    {
        let root = SVGBackend::with_string(&mut s, (900, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let panels = root.split_evenly((2, 1));
        for (k, (area, (title, base, names))) in panels
            .iter()
            .zip([
                ("attitude (degrees)", idx::PHI, ["roll", "pitch", "yaw"]),
                (
                    "body rates (degrees/s)",
                    idx::BODY_RATES,
                    ["about x", "about y", "about z"],
                ),
            ])
            .enumerate()
        {
            let series: Vec<Vec<(f64, f64)>> = (0..3)
                .map(|j| {
                    r.samples
                        .iter()
                        .map(|m| (m.t, deg * m.x[base + j]))
                        .collect()
                })
                .collect();
            let vals: Vec<f64> = series.iter().flatten().map(|p| p.1).collect();
            let (y0, y1) = bounds(&vals, 0.1);
            let mut c = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(28)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..t1, y0..y1)
                .map_err(err)?;
            c.configure_mesh()
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .x_max_light_lines(1)
                .y_max_light_lines(1)
                .label_style(("sans-serif", 15))
                .draw()
                .map_err(err)?;
            if k == 0 {
                axis = Some(time_axis(&c, t1, 600));
            }
            for (j, pts) in series.into_iter().enumerate() {
                let col = colours[j];
                c.draw_series(LineSeries::new(pts, col.stroke_width(2)))
                    .map_err(err)?
                    .label(names[j])
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 20, y)], col.stroke_width(2))
                    });
            }
            c.configure_series_labels()
                .border_style(BLACK.mix(0.4))
                .background_style(WHITE.mix(0.9))
                .label_font(("sans-serif", 15))
                .draw()
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(Figure::over_time(s, axis))
}

/// The planner's time per control step (ms), with the control period dashed: a step above it
/// could not run in real time.
fn solve_time_fig(world: &World, r: &RunResult) -> Result<Figure, String> {
    let t1 = r.final_time.max(1e-3);
    let period = 1000.0 * world.spec.mpc.dt;
    let pts: Vec<(f64, f64)> = r.samples.iter().map(|m| (m.t, m.info.time_ms)).collect();
    let top = pts.iter().map(|p| p.1).fold(period, f64::max) * 1.1;
    let mut dashes: Vec<String> = Vec::new();
    let mut s = String::new();
    let axis;
    {
        let root = SVGBackend::with_string(&mut s, (900, 320)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut c = ChartBuilder::on(&root)
            .caption("planner time per control step", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t1, 0.0..top)
            .map_err(err)?;
        c.configure_mesh()
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_max_light_lines(1)
            .y_max_light_lines(1)
            .label_style(("sans-serif", 15))
            .x_desc("t (s)")
            .y_desc("time (ms)")
            .draw()
            .map_err(err)?;
        axis = Some(time_axis(&c, t1, 320));
        dashes.push(dashed(&c, (0.0, period), (t1, period)));
        // an invisible series for the legend entry of the dashed line
        c.draw_series(LineSeries::new(
            std::iter::empty::<(f64, f64)>(),
            BLACK.mix(0.7).stroke_width(1),
        ))
        .map_err(err)?
        .label(format!("control period {period:.0} ms (dashed)"))
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.mix(0.7).stroke_width(1)));
        c.draw_series(LineSeries::new(pts, BLUE.stroke_width(1)))
            .map_err(err)?
            .label("planner step")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE.stroke_width(2)));
        c.configure_series_labels()
            .border_style(BLACK.mix(0.4))
            .background_style(WHITE.mix(0.9))
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    let s = with_dashes(s, &dashes);
    Ok(Figure::over_time(s, axis))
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

/// A dashed line between two points of a chart, as an SVG element: plotters draws a dashed
/// series as one element per dash, hundreds per line.
fn dashed<DB: DrawingBackend, X: Ranged<ValueType = f64>, Y: Ranged<ValueType = f64>>(
    c: &ChartContext<'_, DB, Cartesian2d<X, Y>>,
    a: (f64, f64),
    b: (f64, f64),
) -> String {
    let (p, q) = (
        c.as_coord_spec().translate(&a),
        c.as_coord_spec().translate(&b),
    );
    format!(
        "<line x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"#444\" stroke-width=\"1.2\" stroke-dasharray=\"6 4\"/>",
        p.0, p.1, q.0, q.1
    )
}

/// The SVG with extra elements drawn last.
fn with_dashes(mut s: String, extra: &[String]) -> String {
    if let Some(i) = s.rfind("</svg>") {
        s.insert_str(i, &extra.concat());
    }
    s
}

/// A range for a log axis over positive values: a factor 2 beyond them (never empty).
fn log_range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite() && *x > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(a, b), x| (a.min(x), b.max(x)));
    if hi <= 0.0 {
        return (1e-9, 1e-3);
    }
    (lo / 2.0, (hi * 2.0).max(lo * 10.0))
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

#[cfg(test)]
mod tests {
    use super::*;

    const F: Frame = [0.0, 10.0, 0.0, 5.0];

    #[test]
    fn segments_are_cut_at_the_frame() {
        // through the frame from left to right: cut at x = 0 and x = 10, at the line's height
        let (a, b) = clip_segment((-5.0, 1.0), (15.0, 3.0), F).unwrap();
        assert!(
            (a.0 - 0.0).abs() < 1e-12 && (a.1 - 1.5).abs() < 1e-12,
            "{a:?}"
        );
        assert!(
            (b.0 - 10.0).abs() < 1e-12 && (b.1 - 2.5).abs() < 1e-12,
            "{b:?}"
        );
        // wholly inside: unchanged; wholly outside (even beside a corner): nothing
        assert_eq!(
            clip_segment((1.0, 1.0), (2.0, 2.0), F),
            Some(((1.0, 1.0), (2.0, 2.0)))
        );
        assert_eq!(clip_segment((-1.0, 6.0), (11.0, 6.0), F), None);
        assert_eq!(clip_segment((-2.0, 4.0), (1.0, 7.0), F), None);
    }

    #[test]
    fn a_path_that_leaves_and_comes_back_is_two_pieces() {
        let pts = [
            (1.0, 1.0),
            (5.0, 1.0),
            (15.0, 1.0),
            (20.0, 1.0),
            (5.0, 2.0),
            (6.0, 2.0),
        ];
        let pieces = clip_path(&pts, F);
        assert_eq!(pieces.len(), 2, "{pieces:?}");
        assert_eq!(pieces[0], vec![(1.0, 1.0), (5.0, 1.0), (10.0, 1.0)]);
        let back = &pieces[1];
        assert!((back[0].0 - 10.0).abs() < 1e-12, "{back:?}");
        assert_eq!(back[back.len() - 1], (6.0, 2.0));
        assert!(pieces.iter().flatten().all(|p| inside(*p, F)));
    }

    #[test]
    fn the_zoom_draws_no_path_along_its_frame() {
        // the paper's Fig. 2: the load starts and ends outside the zoom on the tunnel; the
        // old view pinned 152 of its 200 points to the frame's edges
        let w = World::default_world();
        let r = crate::sim::simulate(&w);
        let fig = plan_view(&w, &r, 0, 2, "zoom", true).unwrap();
        let fr = fig.frames.unwrap();
        let [x0, _, x1, _] = fr.area;
        let paths = fig.svg.split("<polyline").skip(1).filter(|p| {
            p.contains("stroke=\"#0000FF\" stroke-width=\"2\"")
                || p.contains("stroke=\"#FF0000\" stroke-width=\"2\"")
        });
        let mut n = 0;
        for p in paths {
            let pts: Vec<(i32, i32)> = p
                .split("points=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap()
                .split_whitespace()
                .map(|xy| {
                    let (a, b) = xy.split_once(',').unwrap();
                    (a.parse().unwrap(), b.parse().unwrap())
                })
                .collect();
            n += pts.len();
            let on_edge = |q: &(i32, i32)| (q.0 - x0).abs() <= 1 || (q.0 - x1).abs() <= 1;
            // a piece may start or end on the frame, where it was cut, but never runs along it
            let along = pts
                .windows(2)
                .filter(|w| on_edge(&w[0]) && on_edge(&w[1]) && w[0].0 == w[1].0)
                .count();
            assert_eq!(along, 0, "{pts:?}");
        }
        assert!(n > 20, "the paths are drawn: {n} points");
    }

    /// The boxes of the labels drawn on an SVG view (witness labels and time ticks), from its
    /// text elements.
    fn label_boxes(svg: &str) -> Vec<(String, [i32; 4])> {
        svg.split("<text ")
            .skip(1)
            .filter_map(|t| {
                let attr = |k: &str| -> Option<f64> {
                    t.split(&format!("{k}=\""))
                        .nth(1)?
                        .split('"')
                        .next()?
                        .parse()
                        .ok()
                };
                let body = t.split('>').nth(1)?.split('<').next()?.trim().to_string();
                let is_label = body.contains(" mm at ") || body.ends_with(" s") && body.len() <= 5;
                is_label.then(|| {
                    let (x, y, size) = (attr("x")?, attr("y")?, attr("font-size")?);
                    let w = 0.6 * size * body.chars().count() as f64;
                    Some((
                        body,
                        [x as i32, y as i32, (x + w) as i32, (y + size) as i32],
                    ))
                })?
            })
            .collect()
    }

    #[test]
    fn labels_wanted_at_one_place_are_placed_apart_inside_the_area_or_left_out() {
        // where the load slows down at the goal, every label wants the same spot
        let area = [0, 0, 300, 60];
        let mut taken = Taken::default();
        let want = text_box("cable 77 mm at 1.87 s", 15, 100, 20);
        let placed: Vec<[i32; 4]> = (0..6)
            .filter_map(|_| taken.place(want, 100, area))
            .collect();
        assert!(placed.len() >= 2, "{placed:?}");
        assert!(placed.len() < 6, "the area holds no six: {placed:?}");
        for (i, a) in placed.iter().enumerate() {
            assert!(a[0] >= 0 && a[1] >= 0 && a[2] <= 300 && a[3] <= 60, "{a:?}");
            for b in &placed[i + 1..] {
                assert!(
                    a[2] <= b[0] || b[2] <= a[0] || a[3] <= b[1] || b[3] <= a[1],
                    "{a:?} {b:?}"
                );
            }
        }
        // the first keeps its place
        assert_eq!(placed[0], want);
    }

    #[test]
    fn no_label_of_a_view_covers_another() {
        // the top view of the paper's Fig. 2 had "load 29 mm" on "cable 77 mm", and time ticks
        // stacked at the goal
        let w = World::default_world();
        let r = crate::sim::simulate(&w);
        for (h, v, zoom) in [(0, 1, false), (0, 2, false), (0, 2, true)] {
            let fig = plan_view(&w, &r, h, v, "view", zoom).unwrap();
            let boxes = label_boxes(&fig.svg);
            assert!(
                boxes.iter().any(|(t, _)| t.contains(" mm at ")),
                "{boxes:?}"
            );
            for (i, (ta, a)) in boxes.iter().enumerate() {
                for (tb, b) in &boxes[i + 1..] {
                    let apart = a[2] <= b[0] || b[2] <= a[0] || a[3] <= b[1] || b[3] <= a[1];
                    assert!(
                        apart,
                        "view {h}{v} zoom {zoom}: `{ta}` {a:?} covers `{tb}` {b:?}"
                    );
                }
            }
        }
    }
}
