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
    let curve = |label, color, target: Option<f64>, count: fn(&CurvePoint) -> u64| {
        target.map(|t| ShareCurve {
            label,
            color,
            points: chosen
                .iter()
                .map(|p| (p.delta_shift * 1e6, share(count(p), p.n)))
                .collect(),
            target: Some(t),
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

/// The tune section, when `dir` holds `tune.parquet`.
pub(crate) fn tune_section(dir: &Path, tune_path: &Path) -> Result<(Markup, RunDescription), ReportError> {
    let (rows, meta) = read_tune(tune_path)?;
    let description = RunDescription::from_metadata(&meta).map_err(|e| super::content(tune_path)(e.to_string()))?;
    let tune = description.tune.clone();
    let points = read_curves(&dir.join(TUNE_CURVES_FILE))?;
    let mut figures = Vec::new();
    for row in rows.iter().filter(|r| r.tuned) {
        let curves = curves_of(&points, row);
        let xs: Vec<f64> = curves.iter().flat_map(|c| c.points.iter().map(|p| p.0)).collect();
        if xs.is_empty() {
            continue;
        }
        let range = (
            xs.iter().copied().fold(f64::INFINITY, f64::min),
            xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        );
        let window = row
            .delta_shift_lo
            .zip(row.delta_shift_hi)
            .map(|(a, b)| (a * 1e6, b * 1e6));
        let svg = plots::tune_curves(&curves, window, row.delta_shift.unwrap_or(0.0) * 1e6, range)?;
        let legend: Vec<String> = curves.iter().map(|c| c.label.to_string()).collect();
        figures.push(figure(
            &format!("tune-{}", row.segment),
            &svg,
            &format!(
                "Segment {} '{}': {} against the infeed shift on the search's variants (last round; blue p_loss, orange p_under, red p_over), each target dashed in its colour; the dots are the candidates the bisection evaluated, joined by straight lines, shares above the axis drawn on its top edge; the green band is the feasible window (Wilson bounds widened for the number of window edges claimed), the black line the chosen shift.",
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
                    th { "p_loss" } th { "p_over" } th { "p_under" } th.l { "verified" }
                }
                @for r in &rows {
                    tr {
                        td.l { (r.segment) " " (r.segment_name) @if let Some(n) = &r.note { " (" (n) ")" } }
                        td { @if r.tuned { (um(r.delta_shift)) } @else { "–" } }
                        td {
                            @if !r.tuned { "–" }
                            @else if r.feasible == Some(false) { "none: infeasible" }
                            @else { (um(r.delta_shift_lo)) " … " (um(r.delta_shift_hi)) }
                        }
                        td { (cell(r.delta_start.map(|v| v * 1e3), 4)) }
                        td { (cell(r.delta_end.map(|v| v * 1e3), 4)) }
                        td { (crate::present::summary::share_cell(r.p_loss, "–")) }
                        td { (crate::present::summary::share_cell(r.p_over, "–")) }
                        td { (crate::present::summary::share_cell(r.p_under, "–")) }
                        td.l { (r.verify_verdict.as_deref().unwrap_or("–")) }
                    }
                }
            }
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
