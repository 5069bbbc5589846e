//! `grindmc run --belt-life`'s table: per stage of the belt's life the
//! part's scrap share, the finished surface out of band, the worst
//! contact-loss share, and what the stage misses; then the first stage at
//! which a target fails.

use std::fmt::Write;

use super::summary::share_text;
use crate::app::belt_life::{first_failed, stage_misses, Stage};
use crate::output::path_segments::PathSegments;

/// The table of `stages` and the line that says where the program stops holding.
pub fn belt_life_summary(path: &PathSegments, stages: &[Stage]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "belt life ({} stages, the same variants at each; share with its 95 % interval):",
        stages.len()
    );
    let row = |out: &mut String, cells: [&str; 6]| {
        let [parts, kp, scrap, band, loss, missed] = cells;
        let _ = writeln!(
            out,
            "  {parts:>7}  {kp:>6}  {scrap:<30}  {band:<30}  {loss:<32}  {missed}"
        );
    };
    row(
        &mut out,
        [
            "parts",
            "Kp",
            "p_scrap",
            "out of band (part)",
            "worst p_loss (segment)",
            "targets not passed",
        ],
    );
    for stage in stages {
        let worst = stage
            .stats
            .iter()
            .enumerate()
            .filter(|(j, _)| path.expect_contact[*j])
            .max_by(|a, b| a.1.p_loss.unwrap_or(0.0).total_cmp(&b.1.p_loss.unwrap_or(0.0)));
        let loss = worst.map_or("-".to_string(), |(j, s)| {
            format!(
                "{} ({})",
                share_text(s.p_loss, s.p_loss_lo, s.p_loss_hi, "-"),
                path.names[j]
            )
        });
        let missed: Vec<String> = stage_misses(path, stage)
            .iter()
            .map(|m| format!("{} {} {}", m.subject, m.share, m.verdict.name()))
            .collect();
        let p = &stage.part;
        row(
            &mut out,
            [
                &stage.wear.parts.to_string(),
                &format!("{:.3}", stage.wear.preston_factor),
                &share_text(p.p_scrap, p.p_scrap_lo, p.p_scrap_hi, "-"),
                &share_text(p.p_part_band, p.p_part_band_lo, p.p_part_band_hi, "-"),
                &loss,
                &if missed.is_empty() {
                    "none".to_string()
                } else {
                    missed.join(", ")
                },
            ],
        );
    }
    match first_failed(path, stages) {
        Some(failed) => {
            let what: Vec<String> = failed
                .iter()
                .map(|m| {
                    format!(
                        "{} {} {} > target {}",
                        m.subject,
                        m.share,
                        share_text(m.value[0], m.value[1], m.value[2], "-"),
                        m.target
                    )
                })
                .collect();
            let _ = writeln!(
                out,
                "the program first fails a target after {} parts: {}",
                failed[0].parts,
                what.join("; ")
            );
        }
        None => {
            let _ = writeln!(out, "no target fails at any stage");
        }
    }
    out
}

/// The compensation table: per stage the infeed shift to add on every
/// contact segment, µm.
pub fn compensation_text(path: &PathSegments, table: &[crate::app::belt_life::Compensation]) -> String {
    let mut out = String::new();
    let contact: Vec<usize> = (0..path.names.len()).filter(|&j| path.expect_contact[j]).collect();
    let _ = writeln!(
        out,
        "infeed compensation (µm to add to each segment's planned intersection; a new belt's nominal removal rate at every stage):"
    );
    let mut header = format!("  {:>7}", "parts");
    for &j in &contact {
        let _ = write!(header, "  {:>13}", path.names[j]);
    }
    let _ = writeln!(out, "{header}");
    for c in table {
        let mut line = format!("  {:>7}", c.parts);
        for &j in &contact {
            // No "-0.0" for a shift that rounds to nothing.
            let um = |x: f64| if (1e6 * x).abs() < 0.05 { 0.0 } else { 1e6 * x };
            let cell = c.shifts[j].map_or("-".to_string(), |x| format!("{:+.1}", um(x)));
            let _ = write!(line, "  {cell:>13}");
        }
        let _ = writeln!(out, "{line}");
    }
    out
}
