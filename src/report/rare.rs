//! The report of a rare-event run (`--estimator importance` or `subset`):
//! the verdict on the study's targets judged on the estimator's own
//! intervals, every share with its interval and status, what the
//! diagnostics distrust and why, the design points' leading inputs and the
//! force envelope's far tails, each number marked with the estimator that
//! produced it.

use std::path::Path;

use maud::{html, Markup};

use super::{ReportError, MISSING};
use crate::output::description::RunDescription;
use crate::output::estimates::{read_rare, DesignPointRow, EstimateRow, RareRead, PART_SHARES};
use crate::output::path_segments::TARGETED_SHARES;
use crate::present::rare::{estimate_cell, tail_cell};
use crate::present::summary::{overall, verdict_headline, Judgement};
use crate::stats::rare::Status;
use crate::stats::verdict::Verdict;

/// What the page shows of a rare-event run: its description, the verdict
/// and the sections.
pub(super) struct RareSections {
    pub description: RunDescription,
    pub verdict: Markup,
    pub sections: Vec<Markup>,
}

/// Reads the run's files in `dir` and lays them out.
pub(super) fn rare_sections(dir: &Path) -> Result<RareSections, ReportError> {
    let read = read_rare(dir)?;
    let path = dir.join(crate::output::files::ESTIMATES_FILE);
    let description =
        RunDescription::from_metadata(&read.metadata).map_err(|e| super::content(&path)(e.to_string()))?;
    let judged = judgements(&read, description.variants);
    Ok(RareSections {
        verdict: verdict_section(&read, &judged),
        sections: vec![
            shares_section(&read),
            untrusted_section(&read),
            design_points_section(&read),
            tails_section(&read),
        ],
        description,
    })
}

/// The targets judged on the estimates, as the run judged them.
fn judgements(read: &RareRead, variants: u64) -> Vec<Judgement> {
    read.rows
        .iter()
        .filter_map(|r| {
            Some(Judgement {
                subject: r.segment.clone().unwrap_or_else(|| "part".into()),
                share: r.share,
                value: [Some(r.estimate.p), Some(r.estimate.lo), Some(r.estimate.hi)],
                target: r.target?,
                verdict: r.verdict?,
                n: variants,
            })
        })
        .collect()
}

fn verdict_section(read: &RareRead, judged: &[Judgement]) -> Markup {
    let scrap = read.rows.iter().find(|r| r.segment.is_none() && r.share == "p_scrap");
    let headline = verdict_headline(judged).unwrap_or_else(|| {
        format!(
            "no targets in the study; scrap: {} of the parts",
            scrap.map_or(MISSING.to_string(), |r| estimate_cell(&r.estimate))
        )
    });
    let class = match overall(judged) {
        Some(Verdict::Pass) => "pass",
        Some(Verdict::Fail) => "fail",
        _ => "undecided",
    };
    let unsettled: Vec<&EstimateRow> = read
        .rows
        .iter()
        .filter(|r| r.verdict.is_some_and(|v| v != Verdict::Pass))
        .collect();
    html! {
        section #verdict {
            p class=(format!("verdict {class}")) { (headline) }
            @if !judged.is_empty() { p { "Judged on the " (read.estimator) " estimator's 95 % intervals: a target passes where the interval's upper end (a bound's too) is at or below it, fails where its lower end is above it; an untrusted estimate is never decided." } }
            ul {
                @for r in &unsettled {
                    li { (verdict_line(r)) }
                }
            }
        }
    }
}

/// `fail  exit-ramp p_over 9405 ppm [7887 ppm, 10923 ppm], target 1000 ppm`,
/// with why an untrusted one is not trusted.
fn verdict_line(r: &EstimateRow) -> String {
    let target = r.target.map_or(MISSING.to_string(), crate::numbers::share);
    let mut line = format!(
        "{}  {} {} {}, target {target}",
        r.verdict.map_or("", Verdict::name),
        r.segment.as_deref().unwrap_or("part"),
        r.share,
        estimate_cell(&r.estimate)
    );
    if let Status::Untrusted(why) = &r.estimate.status {
        line += &format!(" (untrusted: {why})");
    }
    line
}

/// Every share by segment, then the part's.
fn shares_section(read: &RareRead) -> Markup {
    let mut segments: Vec<&str> = Vec::new();
    for r in &read.rows {
        if let Some(name) = r.segment.as_deref() {
            if !segments.contains(&name) {
                segments.push(name);
            }
        }
    }
    let cell = |segment: Option<&str>, share: &str| -> (String, &'static str) {
        match read
            .rows
            .iter()
            .find(|r| r.segment.as_deref() == segment && r.share == share)
        {
            None => (MISSING.to_string(), ""),
            Some(r) => (estimate_cell(&r.estimate), row_class(r)),
        }
    };
    let shares: Vec<&str> = TARGETED_SHARES.iter().map(|t| t.share).collect();
    html! {
        section #rare-shares {
            h2 { "Shares estimated by " (read.estimator) }
            p { (read.method) "." }
            table {
                tr { th.l { "segment" } @for s in &shares { th { (s) } } }
                @for name in &segments {
                    tr {
                        td.l { (name) }
                        @for s in &shares {
                            @let (text, class) = cell(Some(name), s);
                            td class=(class) { (text) }
                        }
                    }
                }
            }
            h3 { "Part" }
            table {
                @for s in PART_SHARES {
                    @let (text, class) = cell(None, s);
                    @if text != MISSING {
                        tr { th.l { (s) } td class=(class) { (text) } }
                    }
                }
            }
            p { "95 % intervals: importance sampling's weighted CLT interval, subset simulation's log-normal one (docs/model.md §15). "
                "“< p”: no failing variant, the share is below p at 97.5 % (a bound, not 0); “?”: untrusted (below). Red: a target fails; amber: undecided." }
        }
    }
}

/// A cell's class: its verdict's colour.
fn row_class(r: &EstimateRow) -> &'static str {
    match r.verdict {
        Some(Verdict::Fail) => "fail",
        Some(Verdict::Undecided) => "undecided",
        _ => "",
    }
}

/// The estimates the diagnostics distrust, and why.
fn untrusted_section(read: &RareRead) -> Markup {
    let untrusted: Vec<&EstimateRow> = read
        .rows
        .iter()
        .filter(|r| matches!(r.estimate.status, Status::Untrusted(_)))
        .collect();
    if untrusted.is_empty() {
        return html! {};
    }
    html! {
        section #rare-untrusted {
            h2 { "Not to be trusted" }
            p.note { "These estimates rest on too few effective samples, or on failure regions the estimator did not reach: their numbers are not measurements, and their targets stay undecided." }
            ul {
                @for r in &untrusted {
                    li { (r.segment.as_deref().unwrap_or("part")) " " (r.share) ": " (r.estimate.status.reason()) }
                }
            }
        }
    }
}

/// The shares whose design points the page shows: a failure that is common
/// has no single most likely cause worth naming.
const RARE: f64 = 0.01;

/// Per failure region whose share is below 1 %: β and the inputs that
/// carry at least 5 % of β², up to three.
fn design_points_section(read: &RareRead) -> Markup {
    let points = &read.points;
    let rare = |segment: &str, share: &str| {
        read.rows
            .iter()
            .any(|r| r.segment.as_deref() == Some(segment) && r.share == share && r.estimate.p < RARE)
    };
    let mut regions: Vec<(&str, &str, f64)> = Vec::new();
    for p in points {
        if !regions.iter().any(|(s, sh, _)| *s == p.segment && *sh == p.share) && rare(&p.segment, p.share) {
            regions.push((&p.segment, p.share, p.beta));
        }
    }
    if regions.is_empty() {
        return html! {};
    }
    let leading = |segment: &str, share: &str| -> Vec<&DesignPointRow> {
        let mut of: Vec<&DesignPointRow> = points
            .iter()
            .filter(|p| p.segment == segment && p.share == share && p.importance >= 0.05)
            .collect();
        of.sort_by(|a, b| b.importance.total_cmp(&a.importance));
        of.truncate(3);
        of
    };
    html! {
        section #design-points {
            h2 { "What drives each rare failure" }
            p { "Per failure region whose share is below 1 %: the design point, the most likely failing combination of inputs the run integrated, its distance β from the nominal in the inputs' standard normal space, and the inputs that carry most of β² (importance factors, summing to 100 %): what to tighten first. All inputs are in design_points.parquet." }
            table {
                tr { th.l { "segment" } th.l { "share" } th { "β" } th.l { "leading inputs: importance, value at the design point" } }
                @for (segment, share, beta) in &regions {
                    tr {
                        td.l { (segment) }
                        td.l { (share) }
                        td { (format!("{beta:.2}")) }
                        td.l {
                            @for (k, p) in leading(segment, share).iter().enumerate() {
                                @if k > 0 { "; " }
                                (format!("{} {:.0} % (at {:.4e} {}, z = {:+.2})", p.input, 100.0 * p.importance, p.value, p.unit, p.normal))
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The force envelope's far tails, a row per segment and force.
fn tails_section(read: &RareRead) -> Markup {
    if read.tails.is_empty() {
        return html! {};
    }
    // One table per force: fn_max's quantiles, then fn_min's.
    let tables: Vec<(Vec<&str>, Vec<&str>)> = ["fn_max", "fn_min"]
        .iter()
        .map(|force| {
            let (mut names, mut segments): (Vec<&str>, Vec<&str>) = (Vec::new(), Vec::new());
            for t in read.tails.iter().filter(|t| t.quantile.starts_with(force)) {
                if !names.contains(&t.quantile.as_str()) {
                    names.push(&t.quantile);
                }
                if !segments.contains(&t.segment.as_str()) {
                    segments.push(&t.segment);
                }
            }
            (names, segments)
        })
        .filter(|(names, _)| !names.is_empty())
        .collect();
    let cell = |segment: &str, name: &str| -> String {
        read.tails
            .iter()
            .find(|t| t.segment == segment && t.quantile == name)
            .map_or(MISSING.to_string(), |t| tail_cell(&t.tail, MISSING))
    };
    html! {
        section #far-tails {
            h2 { "The force envelope's far tails" }
            p { "N, with the 95 % interval from importance sampling's weighted draws: fn_max above which 1 %, 0.01 % and 1 ppm of the parts lie (fn_max_p99, fn_max_p9999, fn_max_p999999), fn_min below which they lie (fn_min_p01, …). “?”: fewer than 30 effective draws beyond it, not resolved (force_tails.parquet's note says why)." }
            @for (names, segments) in &tables {
                table {
                    tr { th.l { "segment" } @for n in names { th { (n) } } }
                    @for s in segments {
                        tr { td.l { (s) } @for n in names { td { (cell(s, n)) } } }
                    }
                }
                br;
            }
        }
    }
}
