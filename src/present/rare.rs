//! A rare-event run's terminal text: every share with the estimator's
//! interval and status, the part's shares, what the diagnostics distrust,
//! the design points' leading inputs, and the targets' verdicts.

use std::fmt::Write;

use super::summary::Judgement;
use crate::app::rare::{target_of, verdict, RareReport};
use crate::numbers::{count, share as small_probability, share_with_interval};
use crate::stats::rare::{RareEstimate, Status};
use crate::study::Study;

/// One estimate as a cell: `12.3 ppm [9.80 ppm, 15.1 ppm]`, `< 0.40 ppm` for a
/// bound, with `?` after an untrusted one.
pub(crate) fn estimate_cell(e: &RareEstimate) -> String {
    match e.status {
        Status::Bound => format!("< {}", small_probability(e.hi)),
        _ => {
            let mark = if e.status == Status::Resolved { "" } else { " ?" };
            format!("{}{mark}", share_with_interval(e.p, e.lo, e.hi))
        }
    }
}

/// The estimates table: one row per segment (p_loss, p_over, p_under), then
/// the part's shares, the untrusted ones with why, and the design points.
pub(crate) fn rare_summary(study: &Study, report: &RareReport) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "estimator: {} ({} variants integrated, {} failed numerically)",
        report.method,
        count(report.evaluations),
        count(report.failed)
    );
    let cell = |j: Option<usize>, share: &str| report.estimate(j, share).map_or("-".to_string(), estimate_cell);
    let width = study.segments.iter().map(|s| s.name.len()).max().unwrap_or(7).max(7);
    let _ = writeln!(
        out,
        "\n{:<width$}  {:<34}  {:<34}  {:<34}",
        "segment", "p_loss", "p_over", "p_under"
    );
    for (j, segment) in study.segments.iter().enumerate() {
        let _ = writeln!(
            out,
            "{:<width$}  {:<34}  {:<34}  {:<34}",
            segment.name,
            cell(Some(j), "p_loss"),
            cell(Some(j), "p_over"),
            cell(Some(j), "p_under")
        );
    }
    let _ = writeln!(out, "\npart:");
    for share in crate::app::rare::PART_SHARES {
        if let Some(e) = report.estimate(None, share) {
            let _ = writeln!(out, "  {share:<13} {}", estimate_cell(e));
        }
    }
    let untrusted: Vec<String> = report
        .events
        .labels
        .iter()
        .zip(&report.estimates)
        .filter(|(_, e)| matches!(e.status, Status::Untrusted(_)))
        .map(|(&(j, share), e)| format!("  {} {share}: {}", subject(study, j), e.status.reason()))
        .collect();
    if !untrusted.is_empty() {
        let _ = writeln!(out, "\nnot to be trusted (marked ?), and judged undecided:");
        for line in untrusted {
            let _ = writeln!(out, "{line}");
        }
    }
    let _ = writeln!(
        out,
        "\n< p: no failing variant; the share is below p at 97.5 % (a bound, not 0)."
    );
    out += &design_point_text(study, report);
    out += &force_tail_text(study, report);
    out
}

/// The force envelope's far tails: a table per force (fn_max above its
/// limit, fn_min below), a row per segment, each quantile with its
/// interval and `?` where the draws do not resolve it.
fn force_tail_text(study: &Study, report: &RareReport) -> String {
    if report.tails.is_empty() {
        return String::new();
    }
    let mut out = String::from(
        "\nthe force envelope's far tails (N, 95 % interval; ? not resolved: fewer than 30 effective draws beyond it; all in force_tails.parquet):\n",
    );
    let width = study.segments.iter().map(|s| s.name.len()).max().unwrap_or(7).max(7);
    for force in ["fn_max", "fn_min"] {
        let ours: Vec<_> = report.tails.iter().filter(|t| t.quantile.starts_with(force)).collect();
        let Some(first) = ours.first() else { continue };
        let names: Vec<&str> = ours
            .iter()
            .filter(|t| t.segment == first.segment)
            .map(|t| t.quantile.as_str())
            .collect();
        let _ = write!(out, "{:<width$}", "segment");
        for name in &names {
            let _ = write!(out, "  {name:<24}");
        }
        out.push('\n');
        let mut segments: Vec<usize> = ours.iter().map(|t| t.segment).collect();
        segments.dedup();
        for j in segments {
            let _ = write!(out, "{:<width$}", study.segments[j].name);
            for t in ours.iter().filter(|t| t.segment == j) {
                let _ = write!(out, "  {:<24}", tail_cell(&t.tail, "-"));
            }
            out.push('\n');
        }
    }
    out
}

/// One quantile as a cell: `130.6 [129.3, 132.0]`, `?` after an untrusted
/// one, `missing ?` where the draws do not reach its level.
pub(crate) fn tail_cell(q: &crate::stats::rare::tails::TailQuantile, missing: &str) -> String {
    if !q.value.is_finite() {
        return format!("{missing} ?");
    }
    let mark = if q.status == Status::Resolved { "" } else { " ?" };
    format!("{:.1} [{:.1}, {:.1}]{mark}", q.value, q.lo, q.hi)
}

fn subject(study: &Study, segment: Option<usize>) -> String {
    segment.map_or("part".to_string(), |j| study.segments[j].name.clone())
}

/// The shares whose design points the summary shows: a failure that is
/// common has no single most likely cause worth naming.
const RARE: f64 = 0.01;

/// Per failure region found: its reliability index β and the inputs that
/// carry most of it (importance factors, summing to 100 %).
fn design_point_text(study: &Study, report: &RareReport) -> String {
    if report.design_points.is_empty() {
        return String::new();
    }
    let rare: Vec<_> = report
        .design_points
        .iter()
        .filter(|d| {
            let share = d.region.share.column();
            report
                .estimate(Some(d.region.segment), share)
                .is_some_and(|e| e.p < RARE)
        })
        .collect();
    if rare.is_empty() {
        return String::new();
    }
    let mut out = String::from(
        "\nwhat drives each rare failure (below 1 %; design point: the most likely failing inputs seen; all in design_points.parquet):\n",
    );
    for d in rare {
        let mut factors: Vec<(f64, usize)> = d.importance().into_iter().zip(0..).collect();
        factors.sort_by(|a, b| b.0.total_cmp(&a.0));
        let leading: Vec<String> = factors
            .iter()
            .take(3)
            .filter(|(f, _)| *f >= 0.05)
            .map(|&(f, i)| {
                let input = &study.inputs[i];
                format!(
                    "{} {:.0} % (at {:.4e} {}, z = {:+.2})",
                    input.key,
                    100.0 * f,
                    d.values[i],
                    input.unit,
                    d.normals[i]
                )
            })
            .collect();
        let _ = writeln!(
            out,
            "  {} {}: β = {:.2}; {}",
            study.segments[d.region.segment].name,
            d.region.share.column(),
            d.beta,
            leading.join(", ")
        );
    }
    out
}

/// The study's targets judged on the estimates.
pub(crate) fn rare_judgements(study: &Study, report: &RareReport) -> Vec<Judgement> {
    report
        .events
        .labels
        .iter()
        .zip(&report.estimates)
        .filter_map(|(&(j, share), e)| {
            let target = target_of(study, (j, share))?;
            Some(Judgement {
                subject: subject(study, j),
                share,
                value: [Some(e.p), Some(e.lo), Some(e.hi)],
                target,
                verdict: verdict(e, Some(target))?,
                n: report.evaluations,
            })
        })
        .collect()
}

/// The verdict lines: every target with its estimate and verdict.
pub(crate) fn rare_verdicts(judgements: &[Judgement]) -> String {
    if judgements.is_empty() {
        return String::new();
    }
    let mut out = String::from("\ntargets (judged on the estimator's 95 % interval):\n");
    for j in judgements {
        let [p, lo, hi] = j.value.map(|v| v.unwrap_or(0.0));
        let _ = writeln!(
            out,
            "  {:<9} {} {} {}, target {}",
            j.verdict.name(),
            j.subject,
            j.share,
            share_with_interval(p, lo, hi),
            small_probability(j.target)
        );
    }
    out
}
