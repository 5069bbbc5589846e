//! The report's section for `grindmc tune`: per tuned segment its shares
//! against the infeed shift, the targets, the feasible window and the
//! chosen shift; the tolerance table of infeasible segments.

use std::path::Path;

use maud::{html, Markup};

use super::plots::{self, ShareCurve, TUNE_COLORS};
use super::{cell, figure, ReportError};
use crate::output::description::RunDescription;
use crate::output::files::TUNE_CURVES_FILE;
use crate::output::tune::{read_curves, read_tune, CurvePoint, TuneRow};

/// µm of a shift in metres.
fn um(m: Option<f64>) -> String {
    m.map_or("–".into(), |m| format!("{:+.1}", m * 1e6))
}

/// The shares of one segment's last round of the search, in shift order.
fn curves_of(points: &[CurvePoint], row: &TuneRow) -> Vec<ShareCurve> {
    let mine: Vec<&CurvePoint> = points
        .iter()
        .filter(|p| p.segment == row.segment && p.spread.is_none())
        .collect();
    let last = mine.iter().map(|p| p.round).max().unwrap_or(0);
    let mut chosen: Vec<&CurvePoint> = mine.into_iter().filter(|p| p.round == last).collect();
    chosen.sort_by(|a, b| a.delta_shift.total_cmp(&b.delta_shift));
    let share = |k: u64, n: u64| if n == 0 { 1.0 } else { k as f64 / n as f64 };
    // A share is drawn where it has a target or the search saw it: p_under
    // of a segment without a p_under target still shows where the force
    // window's lower side begins to bite.
    let curve = |label, color, target: Option<f64>, count: fn(&CurvePoint) -> u64| {
        let points: Vec<(f64, f64)> = chosen
            .iter()
            .map(|p| (p.delta_shift * 1e6, share(count(p), p.n)))
            .collect();
        (target.is_some() || points.iter().any(|&(_, y)| y > 0.0)).then_some(ShareCurve {
            label,
            color,
            points,
            target,
        })
    };
    [
        curve("p_loss", TUNE_COLORS[0], row.target_p_loss, |p| p.lost),
        curve("p_under", TUNE_COLORS[1], row.target_p_under, |p| p.under),
        curve("p_over", TUNE_COLORS[2], row.target_p_over, |p| p.over),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// The x axis of a tune plot (µm): every candidate, the whole feasible
/// window and the chosen shift inside it, with a margin of 5 % a side (50
/// µm a side around a single shift).
fn shift_axis(curves: &[ShareCurve], window: Option<(f64, f64)>, chosen: f64) -> (f64, f64) {
    let xs = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.0))
        .chain(window.into_iter().flat_map(|(a, b)| [a, b]))
        .chain(std::iter::once(chosen));
    let (lo, hi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(x), hi.max(x)));
    let margin = if hi - lo < 1.0 { 50.0 } else { 0.05 * (hi - lo) };
    (lo - margin, hi + margin)
}

/// The tune section, when `dir` holds `tune.parquet`.
pub(crate) fn tune_section(dir: &Path, tune_path: &Path) -> Result<(Markup, RunDescription), ReportError> {
    let (rows, meta) = read_tune(tune_path)?;
    let description = RunDescription::from_metadata(&meta).map_err(|e| super::content(tune_path)(e.to_string()))?;
    let tune = description.tune.clone();
    let points = read_curves(&dir.join(TUNE_CURVES_FILE))?;
    let mut figures = Vec::new();
    for row in rows.iter().filter(|r| r.tuned) {
        let curves = curves_of(&points, row);
        if curves.iter().all(|c| c.points.is_empty()) {
            continue;
        }
        let window = row
            .delta_shift_lo
            .zip(row.delta_shift_hi)
            .map(|(a, b)| (a * 1e6, b * 1e6));
        let chosen = row.delta_shift.unwrap_or(0.0) * 1e6;
        let range = shift_axis(&curves, window, chosen);
        let title = format!(
            "segment {} '{}': shares against its infeed shift",
            row.segment, row.segment_name
        );
        let svg = plots::tune_curves(&title, &curves, window, chosen, range)?;
        let legend: Vec<String> = curves.iter().map(|c| c.label.to_string()).collect();
        figures.push(figure(
            &format!("tune-{}", row.segment),
            &svg,
            &format!(
                "Above: segment {} '{}': {} against the infeed shift on the search's variants (last round; blue p_loss, orange p_under, red p_over; a share is drawn where it has a target or is ever above 0), each target dashed in its colour; the dots are the candidates the bisection evaluated, joined by straight lines, shares above the axis drawn on its top edge; the green band is the feasible window (Wilson bounds widened for the number of window edges claimed), the black line the chosen shift; the axis spans every candidate, the window and the chosen shift.",
                row.segment,
                row.segment_name,
                legend.join(", ")
            ),
        ));
    }
    let infeasible: Vec<&TuneRow> = rows.iter().filter(|r| r.feasible == Some(false)).collect();
    let headline = match &tune {
        Some(t) if t.meets_targets => "The tuned program meets its targets (verification run with another seed).",
        Some(_) => "The tuned program does not meet its targets.",
        None => "",
    };
    let markup = html! {
        section #tune {
            h2 { "Tuned infeed (grindmc tune)" }
            p { (headline) }
            @if let Some(t) = &tune {
                p {
                    (description.variants) " variants per candidate (seed " (description.seed) "), "
                    (t.evaluations) " engine evaluations in " (t.rounds) " rounds"
                    @if !t.converged { ", not converged" }
                    "; verification run: seed " (t.verify_seed) ", " (t.verify_variants) " variants."
                }
            }
            table {
                tr {
                    th.l { "segment" } th { "shift µm" } th { "window µm" }
                    th { "delta_start mm" } th { "delta_end mm" }
                    th { "p_loss" } th { "p_over" } th { "p_under" } th.l { "verified" } th.l { "before tuning" }
                }
                @for r in &rows {
                    tr {
                        td.l { (r.segment) " " (r.segment_name) @if let Some(n) = &r.note { " (" (n) ")" } }
                        td { @if r.tuned { (um(r.delta_shift)) } @else { "–" } }
                        td {
                            @if !r.tuned { "–" }
                            @else if r.feasible == Some(false) { "none: infeasible" }
                            @else {
                                @if r.window_lo_open == Some(true) { "≤ " }
                                (um(r.delta_shift_lo)) " … "
                                @if r.window_hi_open == Some(true) { "≥ " }
                                (um(r.delta_shift_hi))
                            }
                        }
                        td { (cell(r.delta_start.map(|v| v * 1e3), 4)) }
                        td { (cell(r.delta_end.map(|v| v * 1e3), 4)) }
                        td { (crate::present::summary::share_cell(r.p_loss, "–")) }
                        td { (crate::present::summary::share_cell(r.p_over, "–")) }
                        td { (crate::present::summary::share_cell(r.p_under, "–")) }
                        td.l { (r.verify_verdict.as_deref().unwrap_or("–")) }
                        td.l { (r.verify_verdict_before.as_deref().unwrap_or("–")) }
                    }
                }
            }
            @for line in window_notes(&rows) { p { (line) } }
            @for f in &figures { (f) }
            @if !infeasible.is_empty() {
                h3 { "Tolerances that would make an infeasible segment feasible" }
                table {
                    tr { th.l { "segment" } th { "casting spread ×" } th { "≈ DCTG (63–100 mm)" } th { "placement spread ×" } th { "eccentricity ×" } }
                    @for r in &infeasible {
                        tr {
                            td.l { (r.segment_name) }
                            td { (cell(r.needed_casting_scale, 2)) }
                            td { (r.needed_casting_dctg.map_or("–".to_string(), |g| g.to_string())) }
                            td { (cell(r.needed_placement_scale, 2)) }
                            td { (cell(r.needed_eccentricity_scale, 2)) }
                        }
                    }
                }
                p { "A factor f narrows the spread about its nominal value (the eccentricity towards zero); – where that spread alone cannot make the segment feasible or was not searched." }
            }
        }
    };
    Ok((markup, description))
}

/// What the table's window column cannot say: which target sets each edge,
/// an edge at the end of the search range, neighbours' targets no shift of
/// a segment can meet, and targets tuning lost.
fn window_notes(rows: &[TuneRow]) -> Vec<String> {
    let mut notes = Vec::new();
    for r in rows.iter().filter(|r| r.tuned) {
        let edge = |open: Option<bool>, by: &Option<String>, side: &str| {
            match (open, by) {
            (Some(true), _) => Some(format!(
                "its {side} edge is the end of the search range (--max-shift): the true edge lies beyond, the chosen shift does not depend on it"
            )),
            (_, Some(by)) => Some(format!("its {side} edge is set by {by}")),
            _ => None,
        }
        };
        let parts: Vec<String> = [
            edge(r.window_lo_open, &r.window_lo_set_by, "lower"),
            edge(r.window_hi_open, &r.window_hi_set_by, "upper"),
            r.unreachable
                .as_ref()
                .map(|u| format!("{u} not demonstrated under target at any shift of it (left out of its search)")),
        ]
        .into_iter()
        .flatten()
        .collect();
        if !parts.is_empty() {
            notes.push(format!(
                "Segment {} '{}': {}.",
                r.segment,
                r.segment_name,
                parts.join("; ")
            ));
        }
    }
    for r in rows
        .iter()
        .filter(|r| r.verify_verdict_before.as_deref() == Some("pass") && r.verify_verdict.as_deref() != Some("pass"))
    {
        notes.push(format!(
            "Target lost by tuning: segment {} '{}' passed before tuning and is {} after, on the verification's variants.",
            r.segment,
            r.segment_name,
            r.verify_verdict.as_deref().unwrap_or("–")
        ));
    }
    notes
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(round: u32, shift_um: f64, lost: u64, over: u64, under: u64) -> CurvePoint {
        CurvePoint {
            round,
            segment: 1,
            segment_name: "entry".into(),
            spread: None,
            factor: None,
            delta_shift: shift_um * 1e-6,
            n: 100,
            lost,
            over,
            under,
        }
    }

    /// `a` and `b` within 1e-9 µm, pair by pair.
    fn close(a: &[(f64, f64)], b: &[(f64, f64)]) -> bool {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(x, y)| (x.0 - y.0).abs() < 1e-9 && (x.1 - y.1).abs() < 1e-9)
    }

    fn row(p_loss: Option<f64>, p_over: Option<f64>, p_under: Option<f64>) -> TuneRow {
        TuneRow {
            segment: 1,
            segment_name: "entry".into(),
            tuned: true,
            target_p_loss: p_loss,
            target_p_over: p_over,
            target_p_under: p_under,
            ..TuneRow::default()
        }
    }

    /// Every share the search saw above 0 is drawn, with or without a
    /// target (p_under here), one that is always 0 and has no target is
    /// not; only the last round's candidates, in shift order.
    #[test]
    fn every_share_seen_is_drawn_from_the_last_round() {
        let other_segment = CurvePoint {
            segment: 2,
            ..point(2, 0.0, 9, 9, 9)
        };
        let tolerance_search = CurvePoint {
            spread: Some("casting".into()),
            factor: Some(0.5),
            ..point(2, 100.0, 9, 9, 9)
        };
        let points = [
            point(1, 900.0, 9, 9, 9),
            point(2, 300.0, 1, 4, 0),
            point(2, -200.0, 5, 0, 2),
            other_segment,
            tolerance_search,
        ];
        let curves = curves_of(&points, &row(Some(0.01), Some(0.01), None));
        let labels: Vec<&str> = curves.iter().map(|c| c.label).collect();
        assert_eq!(labels, ["p_loss", "p_under", "p_over"]);
        assert_eq!(curves[1].target, None);
        assert!(
            close(&curves[1].points, &[(-200.0, 0.02), (300.0, 0.0)]),
            "{:?}",
            curves[1].points
        );
        let quiet = [point(1, 0.0, 1, 0, 0)];
        let labels: Vec<&str> = curves_of(&quiet, &row(Some(0.01), Some(0.01), None))
            .iter()
            .map(|c| c.label)
            .collect();
        assert_eq!(
            labels,
            ["p_loss", "p_over"],
            "an unseen share without a target is left out"
        );
    }

    /// The axis holds the candidates, the whole window and the chosen shift
    /// (a window or shift past the last candidate included), 5 % a side; a
    /// single candidate gets 50 µm a side.
    #[test]
    fn the_shift_axis_spans_candidates_window_and_choice() {
        let curves = curves_of(
            &[point(1, -100.0, 1, 0, 0), point(1, 200.0, 0, 1, 0)],
            &row(Some(0.01), Some(0.01), None),
        );
        let axis = |w, chosen| [shift_axis(&curves, w, chosen)];
        assert!(close(&axis(None, 0.0), &[(-115.0, 215.0)]), "{:?}", axis(None, 0.0));
        assert!(close(&axis(Some((-50.0, 400.0)), 345.0), &[(-125.0, 425.0)]));
        assert!(close(&axis(None, 500.0), &[(-130.0, 530.0)]));
        let one = curves_of(&[point(1, 20.0, 1, 1, 0)], &row(Some(0.01), Some(0.01), None));
        assert!(close(&[shift_axis(&one, None, 20.0)], &[(-30.0, 70.0)]));
        // 1 µm wide is wide enough for 5 % margins.
        let narrow = curves_of(
            &[point(1, 0.0, 1, 1, 0), point(1, 1.0, 1, 1, 0)],
            &row(Some(0.01), Some(0.01), None),
        );
        assert!(close(&[shift_axis(&narrow, None, 0.0)], &[(-0.05, 1.05)]));
    }
}
