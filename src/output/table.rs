//! The per-segment summary table printed after a run.

use std::fmt::Write;

use crate::output::parquet::PathSegments;
use crate::stats::SegmentStats;

fn cell(x: Option<f64>, digits: usize) -> String {
    x.map_or("-".to_string(), |v| format!("{v:.digits$}"))
}

/// The summary: segment, p_loss with its Wilson interval, fn_min_p01, fn_max_p99.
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
    for (j, ((name, expect), s)) in path.names.iter().zip(&path.expect_contact).zip(stats).enumerate() {
        let interval = match (s.p_loss_lo, s.p_loss_hi) {
            (Some(lo), Some(hi)) => format!("[{lo:.4}, {hi:.4}]"),
            _ => "-".to_string(),
        };
        let _ = writeln!(
            out,
            "{:>3}  {:<name_width$}  {:>7}  {:>8}  {:>19}  {:>11}  {:>11}  {:>8}  {:>6}",
            j,
            name,
            if *expect { "yes" } else { "air" },
            cell(s.p_loss, 4),
            interval,
            cell(s.fn_min_p01, 2),
            cell(s.fn_max_p99, 2),
            cell(s.p_over, 4),
            s.n_failed
        );
    }
    out
}
