//! The finished surface's figures (docs/model.md §16): the error band and
//! the share out of band along the path, x in mm of path.

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{err, probability_tick, svg, PlotError, AIR, CONTACT, FONT, LIMIT, LOWER, MAX_NAMED_SEGMENTS, P_FLOOR};
use crate::output::profile::Profile;
use crate::stats::profile::StationStats;

/// The finished surface along the path (docs/model.md §16), x in mm of
/// path: each segment's span, air moves shaded grey, boundaries and names.
struct PathAxis {
    /// Each segment's `[start, end]` along the path, mm, from the stations.
    spans: Vec<(String, f64, f64, bool)>,
    total: f64,
}

impl PathAxis {
    fn of(profile: &Profile) -> Self {
        let places = &profile.places;
        let mut spans: Vec<(String, f64, f64, bool)> = Vec::new();
        for k in 0..places.len() {
            let x = 1e3 * places.position[k];
            match spans.last_mut() {
                Some(last) if last.0 == places.segment_name[k] => last.2 = x,
                _ => spans.push((places.segment_name[k].clone(), x, x, places.judged[k])),
            }
        }
        // Each span reaches half a station spacing beyond its outer stations.
        let half = |i: usize| match (spans.get(i), spans.get(i + 1)) {
            (Some(a), Some(b)) => 0.5 * (b.1 - a.2),
            _ => 0.0,
        };
        let gaps: Vec<f64> = (0..spans.len()).map(half).collect();
        for (i, gap) in gaps.iter().enumerate() {
            spans[i].2 += gap;
            if let Some(next) = spans.get_mut(i + 1) {
                next.1 -= gap;
            }
        }
        if let (Some(first), Some(&g)) = (spans.first_mut(), gaps.first()) {
            first.1 = (first.1 - g.max(0.5)).max(0.0);
        }
        let total = spans
            .last()
            .map_or(1.0, |s| s.2 + gaps.first().copied().unwrap_or(0.5).max(0.5));
        if let Some(last) = spans.last_mut() {
            last.2 = total;
        }
        PathAxis { spans, total }
    }

    /// Air moves shaded, boundaries drawn, names in two rows at `rows`.
    fn draw<DB: DrawingBackend, Y: Ranged<ValueType = f64>>(
        &self,
        chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, Y>>,
        span: (f64, f64),
        rows: (f64, f64),
    ) -> Result<(), PlotError> {
        const FIG: &str = "path axis";
        chart
            .draw_series(
                self.spans
                    .iter()
                    .filter(|s| !s.3)
                    .map(|s| Rectangle::new([(s.1, span.0), (s.2, span.1)], AIR.mix(0.18).filled())),
            )
            .map_err(err(FIG))?;
        chart
            .draw_series(
                self.spans
                    .iter()
                    .skip(1)
                    .map(|s| PathElement::new(vec![(s.1, span.0), (s.1, span.1)], AIR.mix(0.6).stroke_width(1))),
            )
            .map_err(err(FIG))?;
        if self.spans.len() <= MAX_NAMED_SEGMENTS {
            let style = (FONT, 12)
                .into_font()
                .color(&BLACK)
                .pos(Pos::new(HPos::Center, VPos::Center));
            chart
                .draw_series(self.spans.iter().enumerate().map(|(j, s)| {
                    let y = if j % 2 == 0 { rows.0 } else { rows.1 };
                    Text::new(s.0.clone(), (0.5 * (s.1 + s.2), y), style.clone())
                }))
                .map_err(err(FIG))?;
        }
        Ok(())
    }
}

/// The finished-surface error along the path: the band from its 1 % to
/// its 99 % quantile over the variants at every station, the median, and
/// the tolerance band's sides (red: above, too little removed; orange:
/// below, too much removed); air moves shaded grey.
pub(crate) fn surface_band(profile: &Profile) -> Result<String, PlotError> {
    const FIG: &str = "finished-surface";
    let axis = PathAxis::of(profile);
    let mm = |x: Option<f64>| x.map(|x| 1e3 * x);
    let at = |k: usize| 1e3 * profile.places.position[k];
    let stats = &profile.stats;
    let values = stats
        .iter()
        .flat_map(|s| [mm(s.error_p01), mm(s.error_p99), mm(s.band_min), mm(s.band_max)])
        .flatten();
    let (lo, hi) = values.fold((0.0f64, 0.0f64), |(a, b), x| (a.min(x), b.max(x)));
    let pad = 0.15 * (hi - lo).max(1e-3);
    let (bottom, top) = (lo - pad, hi + 2.5 * pad);
    svg(|root| {
        let mut chart = ChartBuilder::on(root)
            .margin(12)
            // Room for the last position tick, which sits on the edge.
            .margin_right(28)
            .x_label_area_size(42)
            .y_label_area_size(72)
            .build_cartesian_2d(0.0..axis.total, bottom..top)
            .map_err(err(FIG))?;
        chart
            .configure_mesh()
            .max_light_lines(0)
            .disable_x_mesh()
            .x_desc("position along the path  [mm]")
            .y_desc("finished-surface error  [mm]  (+: material left)")
            // Two decimals, and no "-0.00" at zero.
            .y_label_formatter(&|y: &f64| format!("{:.2}", if y.abs() < 5e-4 { 0.0 } else { *y }))
            .label_style((FONT, 13))
            .draw()
            .map_err(err(FIG))?;
        axis.draw(&mut chart, (bottom, top), (top - 0.6 * pad, top - 1.5 * pad))?;
        let band: Vec<(f64, f64, f64)> = (0..stats.len())
            .filter_map(|k| Some((at(k), mm(stats[k].error_p01)?, mm(stats[k].error_p99)?)))
            .collect();
        let polygon: Vec<(f64, f64)> = band
            .iter()
            .map(|&(x, a, _)| (x, a))
            .chain(band.iter().rev().map(|&(x, _, b)| (x, b)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(polygon, CONTACT.mix(0.25).filled())))
            .map_err(err(FIG))?;
        let median: Vec<(f64, f64)> = (0..stats.len())
            .filter_map(|k| Some((at(k), mm(stats[k].error_p50)?)))
            .collect();
        chart
            .draw_series(std::iter::once(PathElement::new(median, CONTACT.stroke_width(2))))
            .map_err(err(FIG))?;
        type Side = fn(&StationStats) -> Option<f64>;
        let sides: [(Side, RGBColor); 2] = [(|s| s.band_max, LIMIT), (|s| s.band_min, LOWER)];
        for (side, colour) in sides {
            // One dash per judged segment's stretch of stations.
            let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
            for (k, station) in stats.iter().enumerate() {
                match mm(side(station)) {
                    Some(y) if profile.places.judged[k] => match runs.last_mut() {
                        Some(run) if k > 0 && profile.places.judged[k - 1] => run.push((at(k), y)),
                        _ => runs.push(vec![(at(k), y)]),
                    },
                    _ => {}
                }
            }
            chart
                .draw_series(
                    runs.into_iter()
                        .map(|run| PathElement::new(run, colour.stroke_width(3))),
                )
                .map_err(err(FIG))?;
        }
        Ok(())
    })
}

/// The shares out of the band at every judged station, on a log axis from
/// 1 ppm (a share of 0 sits on the axis): above the band red, below it
/// orange; air moves shaded grey.
pub(crate) fn surface_shares(profile: &Profile) -> Result<String, PlotError> {
    const FIG: &str = "surface-shares";
    let axis = PathAxis::of(profile);
    let at = |k: usize| 1e3 * profile.places.position[k];
    let floor = |p: f64| p.max(P_FLOOR);
    svg(|root| {
        let mut chart = ChartBuilder::on(root)
            .margin(12)
            // Room for the last position tick, which sits on the edge.
            .margin_right(28)
            .x_label_area_size(42)
            .y_label_area_size(72)
            .build_cartesian_2d(0.0..axis.total, (P_FLOOR..10.0).log_scale())
            .map_err(err(FIG))?;
        chart
            .configure_mesh()
            .max_light_lines(0)
            .disable_x_mesh()
            .y_labels(8)
            .y_label_formatter(&|p: &f64| if *p <= 1.0 { probability_tick(*p) } else { String::new() })
            .x_desc("position along the path  [mm]")
            .y_desc("share out of band  (log axis)")
            .label_style((FONT, 13))
            .draw()
            .map_err(err(FIG))?;
        axis.draw(&mut chart, (P_FLOOR, 10.0), (6.0, 2.5))?;
        type Side = fn(&StationStats) -> Option<f64>;
        let sides: [(Side, RGBColor); 2] = [(|s| s.p_above, LIMIT), (|s| s.p_below, LOWER)];
        for (side, colour) in sides {
            let points: Vec<(f64, f64)> = (0..profile.stats.len())
                .filter(|&k| profile.places.judged[k])
                .filter_map(|k| Some((at(k), floor(side(&profile.stats[k])?))))
                .collect();
            chart
                .draw_series(std::iter::once(PathElement::new(
                    points.clone(),
                    colour.stroke_width(2),
                )))
                .map_err(err(FIG))?;
            chart
                .draw_series(points.into_iter().map(|p| Circle::new(p, 3, colour.filled())))
                .map_err(err(FIG))?;
        }
        Ok(())
    })
}
