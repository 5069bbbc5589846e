//! The per-segment summary: one row model, printed as the terminal table
//! after a run and as the report's segment table.

use std::fmt::Write;

use crate::output::parquet::PathSegments;
use crate::stats::SegmentStats;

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
    pub failed: u64,
    /// A contact segment where some variant lost contact or exceeded the limit.
    pub at_risk: bool,
}

/// `x` with `digits` decimals, or `missing` where the statistic is null.
pub(crate) fn cell(x: Option<f64>, digits: usize, missing: &str) -> String {
    x.map_or(missing.to_string(), |v| format!("{v:.digits$}"))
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
                p_loss: cell(s.p_loss, 4, missing),
                interval: match (s.p_loss_lo, s.p_loss_hi) {
                    (Some(lo), Some(hi)) => format!("[{lo:.4}, {hi:.4}]"),
                    _ => missing.to_string(),
                },
                fn_min_p01: cell(s.fn_min_p01, 2, missing),
                fn_max_p99: cell(s.fn_max_p99, 2, missing),
                limit: cell(path.fn_max_limit[j], 0, missing),
                p_over: cell(s.p_over, 4, missing),
                failed: s.n_failed,
                at_risk: contact && (s.p_loss.unwrap_or(0.0) > 0.0 || s.p_over.unwrap_or(0.0) > 0.0),
            }
        })
        .collect()
}

/// The terminal summary: segment, p_loss with its Wilson interval,
/// fn_min_p01, fn_max_p99, p_over, failed variants.
pub(crate) fn summary_table(path: &PathSegments, stats: &[SegmentStats]) -> String {
    let name_width = path.names.iter().map(|n| n.len()).max().unwrap_or(4).max(7);
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:>3}  {:<name_width$}  {:>7}  {:>8}  {:>19}  {:>11}  {:>11}  {:>8}  {:>6}",
        "#", "segment", "contact", "p_loss", "95 % interval", "fn_min_p01", "fn_max_p99", "p_over", "failed"
    );
    let _ = writeln!(
        out,
        "{:>3}  {:<name_width$}  {:>7}  {:>8}  {:>19}  {:>11}  {:>11}  {:>8}  {:>6}",
        "", "", "", "", "", "N", "N", "limit", ""
    );
    for r in summary_rows(path, stats, "-") {
        let _ = writeln!(
            out,
            "{:>3}  {:<name_width$}  {:>7}  {:>8}  {:>19}  {:>11}  {:>11}  {:>8}  {:>6}",
            r.index, r.name, r.contact, r.p_loss, r.interval, r.fn_min_p01, r.fn_max_p99, r.p_over, r.failed
        );
    }
    out
}
