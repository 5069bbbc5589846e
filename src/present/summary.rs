//! The per-segment summary: one row model, printed as the terminal table
//! after a run and as the report's segment table.

use std::fmt::Write;

use crate::numbers;
use crate::output::path_segments::{PathSegments, TARGETED_SHARES};
use crate::stats::verdict::judge;
use crate::stats::verdict::{variants_to_decide, Verdict};
use crate::stats::{PartStats, SegmentStats};

/// One segment's summary, every cell formatted; `missing` stands where a
/// statistic is null.
pub(crate) struct SummaryRow {
    pub index: usize,
    pub name: String,
    /// `yes` for a contact segment, `air` for an air move.
    pub contact: &'static str,
    pub p_loss: String,
    /// The Wilson 95 % interval of p_loss.
    pub interval: String,
    pub fn_min_p01: String,
    pub fn_max_p99: String,
    /// The segment's fn_max_limit, N.
    pub limit: String,
    pub p_over: String,
    /// The segment's fn_min_limit, N.
    pub min_limit: String,
    pub p_under: String,
    pub failed: u64,
    /// A contact segment where some variant lost contact or left the force window.
    pub at_risk: bool,
}

/// `x` with `digits` decimals, or `missing` where the statistic is null.
pub(crate) fn cell(x: Option<f64>, digits: usize, missing: &str) -> String {
    x.map_or(missing.to_string(), |v| format!("{v:.digits$}"))
}

/// A share for a table, by [`numbers::share`]'s rule; `missing` where it
/// is undefined.
pub(crate) fn share_cell(p: Option<f64>, missing: &str) -> String {
    p.map_or(missing.to_string(), numbers::share)
}

/// The rows of every segment.
pub(crate) fn summary_rows(path: &PathSegments, stats: &[SegmentStats], missing: &str) -> Vec<SummaryRow> {
    stats
        .iter()
        .enumerate()
        .map(|(j, s)| {
            let contact = path.expect_contact[j];
            SummaryRow {
                index: j,
                name: path.names[j].clone(),
                contact: if contact { "yes" } else { "air" },
                p_loss: share_cell(s.p_loss, missing),
                interval: match (s.p_loss, s.p_loss_lo, s.p_loss_hi) {
                    (Some(p), Some(lo), Some(hi)) => numbers::interval(p, lo, hi),
                    _ => missing.to_string(),
                },
                fn_min_p01: cell(s.fn_min_p01, 2, missing),
                fn_max_p99: cell(s.fn_max_p99, 2, missing),
                limit: cell(path.fn_max_limit[j], 0, missing),
                p_over: share_cell(s.p_over, missing),
                min_limit: cell(path.fn_min_limit[j], 0, missing),
                p_under: share_cell(s.p_under, missing),
                failed: s.n_failed,
                at_risk: contact && [s.p_loss, s.p_over, s.p_under].iter().any(|p| p.unwrap_or(0.0) > 0.0),
            }
        })
        .collect()
}

/// The terminal summary: segment, p_loss with its Wilson interval,
/// fn_min_p01, fn_max_p99, p_over, p_under, failed variants.
pub(crate) fn summary_table(path: &PathSegments, stats: &[SegmentStats]) -> String {
    let name_width = path.names.iter().map(|n| n.len()).max().unwrap_or(4).max(7);
    let mut out = String::new();
    let line = |out: &mut String, cells: [&str; 10]| {
        let [i, name, contact, p_loss, interval, p01, p99, over, under, failed] = cells;
        let _ = writeln!(
            out,
            "{i:>3}  {name:<name_width$}  {contact:>7}  {p_loss:>9}  {interval:>22}  {p01:>11}  {p99:>11}  {over:>9}  {under:>9}  {failed:>6}"
        );
    };
    line(
        &mut out,
        [
            "#",
            "segment",
            "contact",
            "p_loss",
            "95 % interval",
            "fn_min_p01",
            "fn_max_p99",
            "p_over",
            "p_under",
            "failed",
        ],
    );
    line(&mut out, ["", "", "", "", "", "N", "N", "> max", "< min", ""]);
    for r in summary_rows(path, stats, "-") {
        let (index, failed) = (r.index.to_string(), r.failed.to_string());
        line(
            &mut out,
            [
                &index,
                &r.name,
                r.contact,
                &r.p_loss,
                &r.interval,
                &r.fn_min_p01,
                &r.fn_max_p99,
                &r.p_over,
                &r.p_under,
                &failed,
            ],
        );
    }
    out
}

/// A share with its Wilson interval, both in the share's unit:
/// `41.20 % [40.24 %, 42.17 %]`; `missing` where it is undefined.
pub(crate) fn share_text(p: Option<f64>, lo: Option<f64>, hi: Option<f64>, missing: &str) -> String {
    match (p, lo, hi) {
        (Some(p), Some(lo), Some(hi)) => numbers::share_with_interval(p, lo, hi),
        _ => missing.to_string(),
    }
}

/// The part's lines: a variant is one part.
pub(crate) fn part_lines(part: &PartStats) -> Vec<(&'static str, String)> {
    let line = |p, lo, hi, why: &str| share_text(p, lo, hi, why);
    let mut lines = vec![
        (
            "contact loss on any contact segment",
            line(
                part.p_part_loss,
                part.p_part_loss_lo,
                part.p_part_loss_hi,
                "- (no contact segment)",
            ),
        ),
        (
            "above fn_max_limit on any segment",
            line(
                part.p_part_over,
                part.p_part_over_lo,
                part.p_part_over_hi,
                "- (no fn_max_limit)",
            ),
        ),
        (
            "below fn_min_limit on any segment",
            line(
                part.p_part_under,
                part.p_part_under_lo,
                part.p_part_under_hi,
                "- (no fn_min_limit)",
            ),
        ),
    ];
    if part.p_part_band.is_some() {
        lines.push((
            "finished surface out of band anywhere",
            line(part.p_part_band, part.p_part_band_lo, part.p_part_band_hi, "-"),
        ));
    }
    lines.push((
        "scrap (any of these)",
        line(part.p_scrap, part.p_scrap_lo, part.p_scrap_hi, "-"),
    ));
    lines
}

/// The terminal summary of the part, under the segment table.
pub(crate) fn part_summary(part: &PartStats) -> String {
    let mut out = String::new();
    let n_ok = part.n_variants - part.n_failed;
    let _ = writeln!(
        out,
        "part (a variant is one part; {} of {} variants, {} failed), share with its 95 % interval:",
        numbers::count(n_ok),
        numbers::count(part.n_variants),
        numbers::count(part.n_failed)
    );
    let lines = part_lines(part);
    let width = lines.iter().map(|(label, _)| label.len()).max().unwrap_or(0);
    for (label, text) in lines {
        let _ = writeln!(out, "  {label:<width$}  {text}");
    }
    out
}

/// One target judged: what it bounds, the share with its interval, the
/// target and the verdict.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Judgement {
    /// A segment's name, or `part`.
    pub subject: String,
    /// `p_loss`, `p_over`, `p_under` or `p_scrap`.
    pub share: &'static str,
    /// The share, its interval's lower and upper end.
    pub value: [Option<f64>; 3],
    pub target: f64,
    pub verdict: Verdict,
    /// Variants the share is over.
    pub n: u64,
}

impl Judgement {
    /// `entry-ramp p_loss 18.20 % [15.06 %, 21.82 %], target 5.00 %`.
    fn describe(&self) -> String {
        let [p, lo, hi] = self.value;
        format!(
            "{} {} {}, target {}",
            self.subject,
            self.share,
            share_text(p, lo, hi, "-"),
            numbers::share(self.target)
        )
    }

    /// For an undecided target: roughly how many variants would decide it.
    fn to_decide(&self) -> String {
        match self.value[0].and_then(|p| variants_to_decide(p, self.n, self.target)) {
            Some(m) => format!("about {} variants would decide it at this share", numbers::count(m)),
            None => "the share sits on the target: no variant count decides it".into(),
        }
    }
}

/// Every target of the run judged, segments in path order, then the part.
pub(crate) fn judgements(path: &PathSegments, stats: &[SegmentStats], part: &PartStats) -> Vec<Judgement> {
    let mut out = Vec::new();
    for (j, s) in stats.iter().enumerate() {
        for t in &TARGETED_SHARES {
            let targets = &path.targets[j];
            if let (Some(target), Some(verdict)) = ((t.target)(targets), t.verdict(targets, s)) {
                out.push(Judgement {
                    subject: path.names[j].clone(),
                    share: t.share,
                    value: (t.value)(s),
                    target,
                    verdict,
                    n: s.n_variants - s.n_failed,
                });
            }
        }
    }
    // The part's targets, each judged on its interval as the segments' are.
    for (share, value, target) in path.part_shares(part) {
        if let (Some(target), Some(verdict)) = (target, judge(value[1], value[2], target)) {
            out.push(Judgement {
                subject: "part".into(),
                share,
                value,
                target,
                verdict,
                n: part.n_variants - part.n_failed,
            });
        }
    }
    out
}

/// The worst verdict: any fail, else any undecided, else pass (`None`
/// without targets).
pub(crate) fn overall(judgements: &[Judgement]) -> Option<Verdict> {
    judgements.iter().map(|j| j.verdict).max()
}

/// One line to decide from: `program fails 2 of 9 targets: entry-ramp
/// p_loss, part p_scrap`.
pub(crate) fn verdict_headline(judgements: &[Judgement]) -> Option<String> {
    let n = judgements.len();
    let named = |v: Verdict| -> Vec<String> {
        judgements
            .iter()
            .filter(|j| j.verdict == v)
            .map(|j| format!("{} {}", j.subject, j.share))
            .collect()
    };
    let (failed, undecided) = (named(Verdict::Fail), named(Verdict::Undecided));
    Some(match overall(judgements)? {
        Verdict::Pass => format!("program meets all {n} targets (demonstrated at 95 %)"),
        Verdict::Fail => format!("program fails {} of {n} targets: {}", failed.len(), failed.join(", ")),
        Verdict::Undecided => format!(
            "undecided: {} of {n} targets need more variants: {}; none fails",
            undecided.len(),
            undecided.join(", ")
        ),
    })
}

/// The terminal block of targets: the headline, then every target that did
/// not pass.
pub(crate) fn verdict_summary(judgements: &[Judgement]) -> String {
    let Some(headline) = verdict_headline(judgements) else {
        return String::new();
    };
    let mut out = format!("targets (each judged on its 95 % interval): {headline}\n");
    for line in verdict_lines(judgements) {
        let _ = writeln!(out, "  {line}");
    }
    out
}

/// What a shard run says instead of a verdict: the targets are judged by
/// `grindmc merge` over every shard's variants (empty without targets).
pub(crate) fn shard_verdict_note(judgements: &[Judgement], shards: u64) -> String {
    match judgements.is_empty() {
        true => String::new(),
        false => format!(
            "targets: judged by grindmc merge over all {shards} shards; one shard's share of the variants decides nothing (this shard exits 0)\n"
        ),
    }
}

/// One line for every target that did not pass: verdict, share, interval,
/// target, and for an undecided one the variants that would decide it.
pub(crate) fn verdict_lines(judgements: &[Judgement]) -> Vec<String> {
    let line = |j: &Judgement| match j.verdict {
        Verdict::Undecided => format!("{:<9}  {}; {}", j.verdict.name(), j.describe(), j.to_decide()),
        _ => format!("{:<9}  {}", j.verdict.name(), j.describe()),
    };
    judgements
        .iter()
        .filter(|j| j.verdict != Verdict::Pass)
        .map(line)
        .collect()
}
