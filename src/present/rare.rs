//! A rare-event run's terminal text: every share with the estimator's
//! interval and status, the part's shares, what the diagnostics distrust,
//! the design points' leading inputs, and the targets' verdicts.

use std::fmt::Write;

use super::summary::Judgement;
use crate::app::rare::{target_of, verdict, RareReport};
use crate::stats::rare::{RareEstimate, Status};
use crate::study::Study;

/// How a small probability is written: percent from 1 %, ppm from 1 ppm,
/// scientific notation below.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Scale {
    Percent,
    Ppm,
    Scientific,
}

impl Scale {
    fn of(p: f64) -> Scale {
        if p >= 0.01 {
            Scale::Percent
        } else if p >= 1e-6 {
            Scale::Ppm
        } else {
            Scale::Scientific
        }
    }
}

/// `p` written in `scale`, three significant digits where the scale is its own.
fn in_scale(p: f64, scale: Scale) -> String {
    match scale {
        _ if p == 0.0 => "0".into(),
        Scale::Percent => format!("{:.2} %", 100.0 * p),
        Scale::Ppm => {
            let ppm = 1e6 * p;
            let decimals = if ppm >= 100.0 {
                0
            } else if ppm >= 10.0 {
                1
            } else {
                2
            };
            format!("{ppm:.decimals$} ppm")
        }
        Scale::Scientific => format!("{p:.2e}"),
    }
}

/// A small probability in its own scale: `12.34 %`, `12.3 ppm`, `1.23e-8`.
pub(crate) fn small_probability(p: f64) -> String {
    in_scale(p, Scale::of(p))
}

/// A share with its interval, all three in the share's scale:
/// `12.3 ppm [9.80 ppm, 15.1 ppm]` is written `12.3 [9.80, 15.1] ppm`.
fn share_with_interval(p: f64, lo: f64, hi: f64) -> String {
    let scale = Scale::of(p);
    let unit = |s: String| s.trim_end_matches(" ppm").trim_end_matches(" %").to_string();
    let suffix = match scale {
        Scale::Percent => " %",
        Scale::Ppm => " ppm",
        Scale::Scientific => "",
    };
    format!(
        "{} [{}, {}]{suffix}",
        unit(in_scale(p, scale)),
        unit(in_scale(lo, scale)),
        unit(in_scale(hi, scale))
    )
}

/// One estimate as a cell: `12.3 [9.80, 15.1] ppm`, `< 0.40 ppm` for a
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
        report.method, report.evaluations, report.failed
    );
    let cell = |j: Option<usize>, share: &str| report.estimate(j, share).map_or("-".to_string(), estimate_cell);
    let width = study.segments.iter().map(|s| s.name.len()).max().unwrap_or(7).max(7);
    let _ = writeln!(
        out,
        "\n{:<width$}  {:<30}  {:<30}  {:<30}",
        "segment", "p_loss", "p_over", "p_under"
    );
    for (j, segment) in study.segments.iter().enumerate() {
        let _ = writeln!(
            out,
            "{:<width$}  {:<30}  {:<30}  {:<30}",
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
    out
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_probabilities_keep_three_digits_down_to_scientific() {
        assert_eq!(small_probability(0.1234), "12.34 %");
        assert_eq!(small_probability(1.234e-3), "1234 ppm");
        assert_eq!(small_probability(1.234e-5), "12.3 ppm");
        assert_eq!(small_probability(1.234e-6), "1.23 ppm");
        assert_eq!(small_probability(1.234e-8), "1.23e-8");
        assert_eq!(small_probability(0.0), "0");
    }

    #[test]
    fn an_interval_is_written_in_its_shares_scale() {
        assert_eq!(share_with_interval(1.01e-6, 8.89e-7, 1.12e-6), "1.01 [0.89, 1.12] ppm");
        assert_eq!(share_with_interval(0.5599, 0.5454, 0.5743), "55.99 [54.54, 57.43] %");
        assert_eq!(
            share_with_interval(2.2e-8, 1.0e-8, 4.9e-8),
            "2.20e-8 [1.00e-8, 4.90e-8]"
        );
    }
}
