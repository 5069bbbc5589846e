//! What `grindmc sweep` prints: one line per grid point, inside the window,
//! outside or undecided, and why.

use std::fmt::Write;

use crate::output::sweep::{SweepPoint, SweepTable};
use crate::present::summary::share_cell;
use crate::stats::verdict::Verdict;

/// A point's place in the window: `in` (every target demonstrated at 95 %),
/// `out` (some target fails), `undecided`, or `-` (no target judged).
pub(crate) fn window_word(verdict: Option<Verdict>) -> &'static str {
    match verdict {
        Some(Verdict::Pass) => "in",
        Some(Verdict::Fail) => "out",
        Some(Verdict::Undecided) => "undecided",
        None => "-",
    }
}

/// What decides a point: its failing targets (or undecided ones), the
/// first three and how many more.
pub(crate) fn deciding_text(p: &SweepPoint) -> String {
    const SHOWN: usize = 3;
    let mut text = p.deciding.iter().take(SHOWN).cloned().collect::<Vec<_>>().join(", ");
    if p.deciding.len() > SHOWN {
        let _ = write!(text, " and {} more", p.deciding.len() - SHOWN);
    }
    if text.is_empty() {
        "-".into()
    } else {
        text
    }
}

/// How many points are in, out and undecided: `14 in, 3 out, 4 undecided`.
pub(crate) fn window_counts(t: &SweepTable) -> String {
    let count = |v: Verdict| t.points.iter().filter(|p| p.verdict == Some(v)).count();
    format!(
        "{} in, {} out, {} undecided of {} points",
        count(Verdict::Pass),
        count(Verdict::Fail),
        count(Verdict::Undecided),
        t.points.len()
    )
}

/// One line per grid point: inside the window or not, and why.
pub fn sweep_table(t: &SweepTable) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:>5}  {}  {:<9}  {:>12}  {:<16}  {:>14}  decided by",
        "point",
        t.params
            .iter()
            .map(|p| format!("{p:>22}"))
            .collect::<Vec<_>>()
            .join("  "),
        "window",
        "max p_loss",
        "at segment",
        "p99/limit max",
    );
    for (k, p) in t.points.iter().enumerate() {
        let _ = writeln!(
            out,
            "{k:>5}  {}  {:<9}  {:>12}  {:<16}  {:>14}  {}",
            p.values
                .iter()
                .map(|v| format!("{v:>22}"))
                .collect::<Vec<_>>()
                .join("  "),
            window_word(p.verdict),
            share_cell(p.worst_p_loss, "-"),
            p.worst_segment.as_deref().unwrap_or("-"),
            p.worst_force_ratio.map_or("-".into(), |x| format!("{x:.3}")),
            deciding_text(p)
        );
    }
    out
}
