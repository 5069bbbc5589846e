//! What `grindmc sweep` prints: one line per grid point, inside the window
//! or not, and why.

use std::fmt::Write;

use crate::output::sweep::SweepTable;
use crate::present::summary::share_cell;

/// One line per grid point: inside the window or not, and why.
pub fn sweep_table(t: &SweepTable) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:>5}  {}  {:>6}  {:>12}  {:<16}  {:>14}",
        "point",
        t.params
            .iter()
            .map(|p| format!("{p:>22}"))
            .collect::<Vec<_>>()
            .join("  "),
        "window",
        "max p_loss",
        "at segment",
        "p99/limit max"
    );
    for (k, p) in t.points.iter().enumerate() {
        let _ = writeln!(
            out,
            "{k:>5}  {}  {:>6}  {:>12}  {:<16}  {:>14}",
            p.values
                .iter()
                .map(|v| format!("{v:>22}"))
                .collect::<Vec<_>>()
                .join("  "),
            if p.inside { "in" } else { "out" },
            share_cell(p.worst_p_loss, "-"),
            p.worst_segment.as_deref().unwrap_or("-"),
            p.worst_force_ratio.map_or("-".into(), |x| format!("{x:.3}"))
        );
    }
    out
}
