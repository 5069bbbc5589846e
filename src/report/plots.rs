//! The report's figures as SVG strings (plotters' SVG backend: text stays
//! text, the browser renders it; no fonts are needed at build time).

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

mod surface;

pub(crate) use surface::{surface_band, surface_shares};

use crate::output::path_segments::PathSegments;
use crate::stats::compare::Change;
use crate::stats::verdict::Verdict;
use crate::stats::SegmentStats;

/// A figure failed to draw (plotters' error, as text).
#[derive(Debug, thiserror::Error)]
#[error("drawing the {figure} figure failed: {message}")]
pub struct PlotError {
    figure: &'static str,
    message: String,
}

fn err<E: std::fmt::Display>(figure: &'static str) -> impl Fn(E) -> PlotError {
    move |e| PlotError {
        figure,
        message: e.to_string(),
    }
}

const WIDTH: u32 = 1000;
const HEIGHT: u32 = 380;
const CONTACT: RGBColor = RGBColor(31, 102, 178);
const AIR: RGBColor = RGBColor(150, 150, 150);
const LIMIT: RGBColor = RGBColor(200, 30, 30);
/// The lower force limit: orange, told apart from the upper one.
const LOWER: RGBColor = RGBColor(230, 140, 0);
/// A significant change towards less risk.
const BETTER: RGBColor = RGBColor(30, 140, 60);
const FONT: &str = "sans-serif";

fn svg(draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), PlotError>) -> Result<String, PlotError> {
    svg_of_height(HEIGHT, draw)
}

/// The height of a chart of `rows` labelled rows: the standard height, or
/// 18 px a row where that is more (labels of 13 px never overlap).
fn rows_height(rows: usize) -> u32 {
    HEIGHT.max(100 + 18 * rows as u32)
}

fn svg_of_height(
    height: u32,
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), PlotError>,
) -> Result<String, PlotError> {
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (WIDTH, height)).into_drawing_area();
        root.fill(&WHITE).map_err(err("background"))?;
        draw(&root)?;
        root.present().map_err(err("output"))?;
    }
    Ok(out)
}

/// The path as a timeline: segment `j` spans `[start(j), end(j)]` s, its
/// width its duration.
struct Timeline {
    bounds: Vec<f64>,
}

impl Timeline {
    fn of(path: &PathSegments) -> Self {
        let mut bounds = vec![0.0];
        for (j, d) in path.durations.iter().enumerate() {
            // A results file without durations: one second per segment.
            let d = if d.is_finite() && *d > 0.0 { *d } else { 1.0 };
            bounds.push(bounds[j] + d);
        }
        Timeline { bounds }
    }

    fn total(&self) -> f64 {
        self.bounds.last().copied().unwrap_or(1.0).max(1e-9)
    }

    /// `[a, b]` of segment `j` shrunk by `margin` of its width on each side.
    fn slot(&self, j: usize, margin: f64) -> (f64, f64) {
        let (a, b) = (self.bounds[j], self.bounds[j + 1]);
        (a + margin * (b - a), b - margin * (b - a))
    }

    fn centre(&self, j: usize) -> f64 {
        0.5 * (self.bounds[j] + self.bounds[j + 1])
    }
}

/// Up to this many segments the timeline names them.
const MAX_NAMED_SEGMENTS: usize = 14;

type SegmentChart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A chart over path time on x, `0..top` on y.
fn segment_chart<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, Shift>,
    timeline: &Timeline,
    top: f64,
    y_desc: &str,
) -> Result<SegmentChart<'a, 'b>, DrawingAreaErrorKind<std::io::Error>> {
    let mut chart = ChartBuilder::on(root)
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..timeline.total(), 0.0..top)?;
    chart
        .configure_mesh()
        .max_light_lines(0)
        .disable_x_mesh()
        .x_desc("path time t  [s]  (each segment as wide as it lasts)")
        .y_desc(y_desc)
        .label_style((FONT, 13))
        .draw()?;
    Ok(chart)
}

/// Grey lines at the segment boundaries and the names in two alternating
/// rows at `rows` (y values, top first), when the names fit.
fn draw_timeline<DB: DrawingBackend, Y: Ranged<ValueType = f64>>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, Y>>,
    timeline: &Timeline,
    names: &[String],
    span: (f64, f64),
    rows: (f64, f64),
) -> Result<(), PlotError> {
    const FIG: &str = "timeline";
    chart
        .draw_series(
            timeline.bounds[1..timeline.bounds.len() - 1]
                .iter()
                .map(|&b| PathElement::new(vec![(b, span.0), (b, span.1)], AIR.mix(0.6).stroke_width(1))),
        )
        .map_err(err(FIG))?;
    if names.len() <= MAX_NAMED_SEGMENTS {
        let style = (FONT, 12)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Center));
        chart
            .draw_series(names.iter().enumerate().map(|(j, name)| {
                let y = if j % 2 == 0 { rows.0 } else { rows.1 };
                Text::new(name.clone(), (timeline.centre(j), y), style.clone())
            }))
            .map_err(err(FIG))?;
    }
    Ok(())
}

/// The smallest probability the log axis of `p_loss` shows: 1 ppm. Shares
/// below it (zero included) sit on the axis.
const P_FLOOR: f64 = 1e-6;

/// Contact-loss probability per segment with its 95 % interval as whiskers
/// on a log axis from 1 ppm to 1 (a share of 0 on the axis, hollow); air
/// moves grey; each segment's `p_loss` target as a red dash.
pub fn p_loss(path: &PathSegments, stats: &[SegmentStats]) -> Result<String, PlotError> {
    const FIG: &str = "contact-loss";
    let timeline = Timeline::of(path);
    let floor = |p: f64| p.max(P_FLOOR);
    svg(|root| {
        let mut chart = ChartBuilder::on(root)
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(72)
            .build_cartesian_2d(0.0..timeline.total(), (P_FLOOR..10.0).log_scale())
            .map_err(err(FIG))?;
        chart
            .configure_mesh()
            .max_light_lines(0)
            .disable_x_mesh()
            .y_labels(8)
            .y_label_formatter(&|p: &f64| if *p <= 1.0 { probability_tick(*p) } else { String::new() })
            .x_desc("path time t  [s]  (each segment as wide as it lasts)")
            .y_desc("P(contact loss)  (log axis; red dash: target)")
            .label_style((FONT, 13))
            .draw()
            .map_err(err(FIG))?;
        draw_timeline(&mut chart, &timeline, &path.names, (P_FLOOR, 1.0), (6.0, 2.5))?;
        for (j, s) in stats.iter().enumerate() {
            let x = timeline.centre(j);
            let (a, b) = timeline.slot(j, 0.1);
            let tick = 0.15 * (b - a);
            let color = if path.expect_contact[j] { CONTACT } else { AIR };
            if let (Some(lo), Some(hi)) = (s.p_loss_lo, s.p_loss_hi) {
                let (lo, hi) = (floor(lo), floor(hi));
                let whisker = [
                    PathElement::new(vec![(x, lo), (x, hi)], color.stroke_width(2)),
                    PathElement::new(vec![(x - tick, lo), (x + tick, lo)], color.stroke_width(2)),
                    PathElement::new(vec![(x - tick, hi), (x + tick, hi)], color.stroke_width(2)),
                ];
                chart.draw_series(whisker).map_err(err(FIG))?;
            }
            if let Some(p) = s.p_loss {
                let style = if path.expect_contact[j] && p > 0.0 {
                    color.filled()
                } else {
                    color.stroke_width(2)
                };
                chart
                    .draw_series(std::iter::once(Circle::new((x, floor(p)), 6, style)))
                    .map_err(err(FIG))?;
            }
            if let Some(target) = path.targets.get(j).and_then(|t| t.p_loss) {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(a, floor(target)), (b, floor(target))],
                        LIMIT.stroke_width(3),
                    )))
                    .map_err(err(FIG))?;
            }
        }
        Ok(())
    })
}

/// A probability tick: percent from 1 %, ppm below.
fn probability_tick(p: f64) -> String {
    if p >= 0.01 {
        format!("{} %", 100.0 * p)
    } else {
        format!("{} ppm", (1e6 * p).round())
    }
}

/// The force envelope: per segment the band fn_min_p01 … fn_max_p99, the
/// inner band of the medians of fn_min and fn_max, the mean force, the
/// extremes over all variants, and the force window's limits where the
/// study sets them; with a legend.
pub(crate) fn force_envelope(path: &PathSegments, stats: &[SegmentStats]) -> Result<String, PlotError> {
    const FIG: &str = "force-envelope";
    let limits = path.fn_max_limit.iter().flatten().copied();
    let top = stats
        .iter()
        .filter_map(|s| s.fn_max)
        .chain(limits)
        .fold(1.0f64, f64::max)
        // Room above the data for the segment names.
        * 1.25;
    svg(|root| {
        let timeline = Timeline::of(path);
        let mut chart = segment_chart(root, &timeline, top, "normal force Fn  [N]").map_err(err(FIG))?;
        draw_timeline(&mut chart, &timeline, &path.names, (0.0, top), (top * 0.96, top * 0.9))?;
        let band = |j: usize, lo: f64, hi: f64, style: ShapeStyle| {
            let (a, b) = timeline.slot(j, 0.12);
            Rectangle::new([(a, lo), (b, hi)], style)
        };
        let level = |j: usize, y: f64, style: ShapeStyle| {
            let (a, b) = timeline.slot(j, 0.03);
            PathElement::new(vec![(a, y), (b, y)], style)
        };
        for (j, s) in stats.iter().enumerate() {
            let centre = timeline.centre(j);
            let color = if path.expect_contact[j] { CONTACT } else { AIR };
            if let (Some(lo), Some(hi)) = (s.fn_min_p01, s.fn_max_p99) {
                chart
                    .draw_series(std::iter::once(band(j, lo, hi, color.mix(0.25).filled())))
                    .map_err(err(FIG))?;
            }
            if let (Some(lo), Some(hi)) = (s.fn_min_p50, s.fn_max_p50) {
                chart
                    .draw_series(std::iter::once(band(j, lo, hi, color.mix(0.55).filled())))
                    .map_err(err(FIG))?;
            }
            if let Some(mean) = s.fn_mean_mean {
                chart
                    .draw_series(std::iter::once(level(j, mean, BLACK.stroke_width(2))))
                    .map_err(err(FIG))?;
            }
            for extreme in [s.fn_min, s.fn_max].into_iter().flatten() {
                chart
                    .draw_series(std::iter::once(Cross::new((centre, extreme), 5, BLACK.stroke_width(2))))
                    .map_err(err(FIG))?;
            }
            if let Some(limit) = path.fn_max_limit[j] {
                chart
                    .draw_series(std::iter::once(level(j, limit, LIMIT.stroke_width(3))))
                    .map_err(err(FIG))?;
            }
            if let Some(limit) = path.fn_min_limit[j] {
                chart
                    .draw_series(std::iter::once(level(j, limit, LOWER.stroke_width(3))))
                    .map_err(err(FIG))?;
            }
        }
        Ok(())
    })
}

/// The force envelope's legend, for the page under the figure: each mark's
/// meaning and its colour as CSS, from the colours the figure draws with.
pub(crate) fn envelope_legend() -> Vec<(&'static str, String)> {
    let css = |c: RGBColor, alpha: f64| {
        let mix = |v: u8| (255.0 - (255.0 - v as f64) * alpha).round() as u8;
        format!("rgb({},{},{})", mix(c.0), mix(c.1), mix(c.2))
    };
    vec![
        ("1 % quantile of fn_min to 99 % of fn_max", css(CONTACT, 0.25)),
        ("medians of fn_min and fn_max", css(CONTACT, 0.55)),
        ("mean force (line), extremes over all variants (x)", css(BLACK, 1.0)),
        ("fn_max_limit", css(LIMIT, 1.0)),
        ("fn_min_limit", css(LOWER, 1.0)),
        ("air move (contact not expected)", css(AIR, 0.55)),
    ]
}

/// Histogram of one segment's fn_min or fn_max over the variants, counts as
/// integers, with the force limits that apply drawn as vertical lines
/// (red: fn_max_limit, orange: fn_min_limit).
pub(crate) fn histogram(
    title: &str,
    x_desc: &str,
    values: &[f64],
    limits: &[(f64, bool)],
) -> Result<String, PlotError> {
    const FIG: &str = "force histogram";
    let (lo, hi) = values
        .iter()
        .chain(limits.iter().map(|(l, _)| l))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    let (lo, hi) = if values.is_empty() {
        (0.0, 1.0)
    } else if hi - lo < 1e-9 {
        (lo - 0.5, hi + 0.5)
    } else {
        (lo, hi)
    };
    let bins = 40usize;
    let width = (hi - lo) / bins as f64;
    let mut counts = vec![0u64; bins];
    for &x in values {
        let k = (((x - lo) / width) as usize).min(bins - 1);
        counts[k] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64 * 1.1;
    svg(|root| {
        let mut chart = ChartBuilder::on(root)
            .margin(12)
            .caption(title, (FONT, 18))
            .x_label_area_size(42)
            .y_label_area_size(64)
            .build_cartesian_2d(lo..hi, 0.0..top)
            .map_err(err(FIG))?;
        chart
            .configure_mesh()
            .max_light_lines(0)
            .disable_x_mesh()
            .x_desc(x_desc)
            .y_desc("variants")
            .y_label_formatter(&|c: &f64| {
                if c.fract().abs() < 1e-9 {
                    format!("{c:.0}")
                } else {
                    String::new()
                }
            })
            .label_style((FONT, 14))
            .draw()
            .map_err(err(FIG))?;
        chart
            .draw_series(counts.iter().enumerate().map(|(k, &c)| {
                let x0 = lo + k as f64 * width;
                Rectangle::new([(x0, 0.0), (x0 + width, c as f64)], CONTACT.mix(0.8).filled())
            }))
            .map_err(err(FIG))?;
        for &(limit, upper) in limits {
            let color = if upper { LIMIT } else { LOWER };
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(limit, 0.0), (limit, top)],
                    color.stroke_width(3),
                )))
                .map_err(err(FIG))?;
        }
        Ok(())
    })
}

/// Tick labels of a chart with one row per name, the first name on top
/// (row `k` from the bottom is name `len − 1 − k`).
fn row_label(names: &[String]) -> impl Fn(&f64) -> String + '_ {
    move |y: &f64| {
        let k = y.round();
        if (y - k).abs() < 1e-9 && k >= 0.0 && (k as usize) < names.len() {
            names[names.len() - 1 - k as usize].clone()
        } else {
            String::new()
        }
    }
}

/// A chart with one row per name (the first on top) over `x` on the
/// horizontal axis: the frame of the bar and whisker charts.
fn row_chart<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, Shift>,
    title: &str,
    x: std::ops::Range<f64>,
    names: &[String],
    x_desc: &str,
    x_format: &dyn Fn(&f64) -> String,
) -> Result<SegmentChart<'a, 'b>, PlotError> {
    const FIG: &str = "row chart";
    let n = names.len().max(1);
    let mut chart = ChartBuilder::on(root)
        .margin(12)
        .caption(title, (FONT, 18))
        .x_label_area_size(42)
        .y_label_area_size(220)
        .build_cartesian_2d(x, -0.5..(n as f64 - 0.5))
        .map_err(err(FIG))?;
    chart
        .configure_mesh()
        .max_light_lines(0)
        .disable_y_mesh()
        .y_labels(n + 1)
        .y_label_formatter(&row_label(names))
        .x_label_formatter(x_format)
        .x_desc(x_desc)
        .label_style((FONT, 13))
        .draw()
        .map_err(err(FIG))?;
    Ok(chart)
}

/// Horizontal bars of Spearman ρ per input, for one segment and outcome.
pub fn drivers(title: &str, rows: &[(String, f64, bool)]) -> Result<String, PlotError> {
    const FIG: &str = "drivers";
    svg(|root| {
        let names: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
        let mut chart = row_chart(
            root,
            title,
            -1.0..1.0,
            &names,
            "Spearman rank correlation rho  [1]  (pale: not significant at 5 %)",
            &|x: &f64| format!("{x:.1}"),
        )?;
        for (k, (_, rho, significant)) in rows.iter().enumerate() {
            let y = (rows.len() - 1 - k) as f64;
            let color = if *rho >= 0.0 { CONTACT } else { LIMIT };
            let style = if *significant {
                color.filled()
            } else {
                color.mix(0.3).filled()
            };
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(0.0, y - 0.35), (*rho, y + 0.35)],
                    style,
                )))
                .map_err(err(FIG))?;
        }
        Ok(())
    })
}

/// The nominal variant's normal force over path time (min/max per pixel
/// column, so no peak is lost), segment boundaries as vertical lines.
pub fn trace(times: &[f64], forces: &[f64], boundaries: &[f64], names: &[String]) -> Result<String, PlotError> {
    const FIG: &str = "trace";
    let (t0, t1) = (
        times.first().copied().unwrap_or(0.0),
        times.last().copied().unwrap_or(1.0).max(1e-9),
    );
    // Room above the force for the segment names.
    let top = forces.iter().copied().fold(1.0f64, f64::max) * 1.2;
    let columns = 1200usize;
    let mut lo = vec![f64::INFINITY; columns];
    let mut hi = vec![f64::NEG_INFINITY; columns];
    for (&t, &f) in times.iter().zip(forces) {
        let k = (((t - t0) / (t1 - t0)) * (columns - 1) as f64) as usize;
        let k = k.min(columns - 1);
        lo[k] = lo[k].min(f);
        hi[k] = hi[k].max(f);
    }
    svg(|root| {
        let mut chart = ChartBuilder::on(root)
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(64)
            .build_cartesian_2d(t0..t1, 0.0..top)
            .map_err(err(FIG))?;
        chart
            .configure_mesh()
            .max_light_lines(0)
            .x_desc("path time t  [s]")
            .y_desc("normal force Fn  [N]")
            .label_style((FONT, 14))
            .draw()
            .map_err(err(FIG))?;
        chart
            .draw_series(
                boundaries
                    .iter()
                    .map(|&b| PathElement::new(vec![(b, 0.0), (b, top)], AIR.stroke_width(1))),
            )
            .map_err(err(FIG))?;
        // Each segment's name at its start, when the names fit.
        if names.len() <= MAX_NAMED_SEGMENTS {
            chart
                .draw_series(
                    boundaries.iter().zip(names).map(|(&b, name)| {
                        Text::new(name.clone(), (b, top * 0.97), (FONT, 12).into_font().color(&BLACK))
                    }),
                )
                .map_err(err(FIG))?;
        }
        let points: Vec<(f64, f64)> = (0..columns)
            .filter(|&k| lo[k].is_finite())
            .flat_map(|k| {
                let t = t0 + (t1 - t0) * k as f64 / (columns - 1) as f64;
                [(t, lo[k]), (t, hi[k])]
            })
            .collect();
        chart
            .draw_series(LineSeries::new(points, CONTACT.stroke_width(1)))
            .map_err(err(FIG))?;
        Ok(())
    })
}

/// One cell of a process-window heatmap.
pub(crate) struct WindowCell {
    pub x: f64,
    pub y: f64,
    pub p_loss: Option<f64>,
    /// The point's verdict over its targets (pass: inside the window).
    pub verdict: Option<Verdict>,
}

/// Undecided grid points: amber, between green and red.
const UNDECIDED: RGBColor = RGBColor(230, 170, 40);

/// The process window over a one- or two-parameter grid: green cells
/// demonstrate every target at 95 %, red cells fail one, amber cells are
/// undecided (grey: nothing judged); each cell shows its largest p_loss,
/// and a black contour surrounds the green cells.
pub(crate) fn process_window(
    title: &str,
    x_label: &str,
    y_label: &str,
    xs: &[f64],
    ys: &[f64],
    cells: &[WindowCell],
    target: f64,
) -> Result<String, PlotError> {
    const FIG: &str = "process window";
    let edges = |v: &[f64]| -> Vec<f64> {
        if v.len() == 1 {
            return vec![v[0] - 0.5, v[0] + 0.5];
        }
        let mut e = vec![v[0] - (v[1] - v[0]) / 2.0];
        e.extend(v.windows(2).map(|w| (w[0] + w[1]) / 2.0));
        e.push(v[v.len() - 1] + (v[v.len() - 1] - v[v.len() - 2]) / 2.0);
        e
    };
    let (ex, ey) = (edges(xs), edges(ys));
    let cell_of = |v: f64, values: &[f64]| values.iter().position(|&x| x == v).unwrap_or(0);
    svg(|root| {
        let mut chart = ChartBuilder::on(root)
            .margin(12)
            .caption(title, (FONT, 18))
            .x_label_area_size(42)
            .y_label_area_size(72)
            .build_cartesian_2d(ex[0]..ex[ex.len() - 1], ey[0]..ey[ey.len() - 1])
            .map_err(err(FIG))?;
        chart
            .configure_mesh()
            .max_light_lines(0)
            .disable_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style((FONT, 14))
            .draw()
            .map_err(err(FIG))?;
        for c in cells {
            let (i, k) = (cell_of(c.x, xs), cell_of(c.y, ys));
            let color = match (c.verdict, c.p_loss) {
                (Some(Verdict::Undecided), _) => UNDECIDED,
                (Some(v), Some(p)) => window_colour(v == Verdict::Pass, p, target),
                (Some(Verdict::Fail), None) => LIMIT,
                _ => AIR,
            };
            chart
                .draw_series([
                    Rectangle::new([(ex[i], ey[k]), (ex[i + 1], ey[k + 1])], color.filled()),
                    Rectangle::new([(ex[i], ey[k]), (ex[i + 1], ey[k + 1])], WHITE.stroke_width(2)),
                ])
                .map_err(err(FIG))?;
            let label = c.p_loss.map_or("-".to_string(), crate::numbers::share);
            chart
                .draw_series(std::iter::once(Text::new(
                    label,
                    ((ex[i] + ex[i + 1]) / 2.0, (ey[k] + ey[k + 1]) / 2.0),
                    (FONT, 13).into_font().color(&WHITE),
                )))
                .map_err(err(FIG))?;
        }
        // The window's contour: a thick line between neighbouring cells on
        // either side of the target.
        let inside = |i: usize, k: usize| {
            cells
                .iter()
                .find(|c| cell_of(c.x, xs) == i && cell_of(c.y, ys) == k)
                .map(|c| c.verdict == Some(Verdict::Pass))
        };
        let mut contour = Vec::new();
        for i in 0..xs.len() {
            for k in 0..ys.len() {
                if i + 1 < xs.len() && inside(i, k).is_some() && inside(i, k) != inside(i + 1, k) {
                    contour.push(vec![(ex[i + 1], ey[k]), (ex[i + 1], ey[k + 1])]);
                }
                if k + 1 < ys.len() && inside(i, k).is_some() && inside(i, k) != inside(i, k + 1) {
                    contour.push(vec![(ex[i], ey[k + 1]), (ex[i + 1], ey[k + 1])]);
                }
            }
        }
        chart
            .draw_series(
                contour
                    .into_iter()
                    .map(|line| PathElement::new(line, BLACK.stroke_width(4))),
            )
            .map_err(err(FIG))?;
        Ok(())
    })
}

/// A cell's colour by how far its worst p_loss is from the target: green
/// inside the window (darker the further below), red outside (darker the
/// further above), on a log scale of p_loss / target over two decades.
fn window_colour(inside: bool, p_loss: f64, target: f64) -> RGBColor {
    let ratio = (p_loss.max(1e-9) / target).log10().clamp(-2.0, 2.0).abs() / 2.0;
    let shade = |light: (f64, f64, f64), dark: (f64, f64, f64)| {
        let mix = |a: f64, b: f64| (a + (b - a) * (0.35 + 0.65 * ratio)) as u8;
        RGBColor(mix(light.0, dark.0), mix(light.1, dark.1), mix(light.2, dark.2))
    };
    if inside {
        shade((150.0, 210.0, 160.0), (20.0, 110.0, 50.0))
    } else {
        shade((240.0, 160.0, 150.0), (160.0, 20.0, 20.0))
    }
}

/// The differences of two runs, one row each (label, difference, 95 %
/// interval, change for the risk): a dot and whiskers, filled where
/// significant, green where better, red where worse, grey where unchanged;
/// a line at 0.
pub(crate) fn differences(
    title: &str,
    x_desc: &str,
    rows: &[(String, f64, f64, f64, Change)],
) -> Result<String, PlotError> {
    const FIG: &str = "differences";
    let n = rows.len().max(1);
    let reach = rows
        .iter()
        .flat_map(|r| [r.2.abs(), r.3.abs()])
        .filter(|x| x.is_finite())
        .fold(0.0f64, f64::max)
        .max(1e-9)
        * 1.1;
    svg_of_height(rows_height(rows.len()), |root| {
        let names: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
        // Enough decimals for two significant digits at the axis's reach:
        // a ppm difference is not a row of "0.0".
        let decimals = ((-reach.log10()).floor() as i64 + 1).clamp(1, 12) as usize;
        let mut chart = row_chart(root, title, -reach..reach, &names, x_desc, &|x: &f64| {
            format!("{x:.decimals$}")
        })?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(0.0, -0.5), (0.0, n as f64 - 0.5)],
                BLACK.stroke_width(1),
            )))
            .map_err(err(FIG))?;
        for (k, (_, d, lo, hi, change)) in rows.iter().enumerate() {
            let y = (rows.len() - 1 - k) as f64;
            let color = match change {
                Change::Better => BETTER,
                Change::Worse => LIMIT,
                Change::Unchanged | Change::NotJudged => AIR,
            };
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(lo.max(-reach), y), (hi.min(reach), y)],
                    color.stroke_width(2),
                )))
                .map_err(err(FIG))?;
            let dot = match change {
                Change::Unchanged | Change::NotJudged => Circle::new((*d, y), 5, color.stroke_width(2)),
                _ => Circle::new((*d, y), 5, color.filled()),
            };
            chart.draw_series(std::iter::once(dot)).map_err(err(FIG))?;
        }
        Ok(())
    })
}

/// The Pareto of contributions: horizontal bars of first-order indices,
/// largest first, with their 95 % intervals as whiskers.
pub(crate) fn contributions(title: &str, rows: &[(String, f64, f64, f64)]) -> Result<String, PlotError> {
    const FIG: &str = "contributions";
    let right = rows.iter().map(|r| r.3).fold(0.1f64, f64::max).min(1.2) * 1.05;
    svg(|root| {
        let names: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
        let mut chart = row_chart(
            root,
            title,
            0.0..right,
            &names,
            "first-order index: share of the variance explained alone",
            &|x: &f64| format!("{:.0} %", 100.0 * x),
        )?;
        for (k, (_, index, lo, hi)) in rows.iter().enumerate() {
            let y = (rows.len() - 1 - k) as f64;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(0.0, y - 0.35), (index.max(0.0), y + 0.35)],
                    CONTACT.filled(),
                )))
                .map_err(err(FIG))?;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(lo.max(0.0), y), (hi.max(0.0), y)],
                    BLACK.stroke_width(2),
                )))
                .map_err(err(FIG))?;
        }
        Ok(())
    })
}

/// One share's curve over the candidate shifts of a segment (`tune`).
pub(crate) struct ShareCurve {
    pub label: &'static str,
    pub color: RGBColor,
    /// (shift µm, share) in shift order.
    pub points: Vec<(f64, f64)>,
    pub target: Option<f64>,
}

/// The colours of the tune curves: contact loss, under-force, over-force.
pub(crate) const TUNE_COLORS: [RGBColor; 3] = [CONTACT, LOWER, LIMIT];

/// A segment's shares against its infeed shift as `tune` evaluated them:
/// each share's points and its target (dashed), the feasible window
/// (green band) and the chosen shift (black line).
pub(crate) fn tune_curves(
    title: &str,
    curves: &[ShareCurve],
    window: Option<(f64, f64)>,
    chosen: f64,
    range: (f64, f64),
) -> Result<String, PlotError> {
    const FIG: &str = "tune";
    // The axis ends at four times the largest target (at least 5 %), so
    // the targets and the window stay readable; shares above it are drawn
    // on the top edge.
    let largest_target = curves.iter().filter_map(|c| c.target).fold(0.0f64, f64::max);
    let top = (4.0 * largest_target).clamp(0.05, 1.0);
    let clip = |points: &[(f64, f64)]| -> Vec<(f64, f64)> { points.iter().map(|&(x, y)| (x, y.min(top))).collect() };
    svg(|root| {
        let mut chart = ChartBuilder::on(root)
            .margin(12)
            .caption(title, (FONT, 18))
            .x_label_area_size(42)
            .y_label_area_size(64)
            .build_cartesian_2d(range.0..range.1, 0.0..top)
            .map_err(err(FIG))?;
        chart
            .configure_mesh()
            .max_light_lines(0)
            .x_desc("infeed shift of the segment  [µm]")
            .y_desc("share of variants")
            .y_label_formatter(&|y| {
                if top < 0.2 {
                    format!("{:.1} %", y * 100.0)
                } else {
                    format!("{:.0} %", y * 100.0)
                }
            })
            .label_style((FONT, 14))
            .draw()
            .map_err(err(FIG))?;
        if let Some((lo, hi)) = window {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(lo, 0.0), (hi, top)],
                    RGBColor(42, 125, 42).mix(0.15).filled(),
                )))
                .map_err(err(FIG))?;
        }
        for c in curves {
            if let Some(t) = c.target {
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(range.0, t), (range.1, t)],
                        8,
                        5,
                        c.color.stroke_width(1),
                    ))
                    .map_err(err(FIG))?;
            }
            let points = clip(&c.points);
            chart
                .draw_series(LineSeries::new(points.clone(), c.color.stroke_width(2)))
                .map_err(err(FIG))?;
            chart
                .draw_series(points.iter().map(|&p| Circle::new(p, 3, c.color.filled())))
                .map_err(err(FIG))?;
        }
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(chosen, 0.0), (chosen, top)],
                BLACK.stroke_width(2),
            )))
            .map_err(err(FIG))?;
        Ok(())
    })
}
