//! What `grindmc check` prints for a valid study.

use std::fmt::Write;

use crate::app::check::CheckSummary;
use crate::study::Study;

/// "1 segment", "9 segments".
fn counted(n: usize, singular: &str, plural: &str) -> String {
    format!("{n} {}", if n == 1 { singular } else { plural })
}

/// The text of `grindmc check`: per segment the static normal force, the
/// in-contact natural frequencies, the step-size margin; then the
/// linearisation's chatter warnings (the study's own went to stderr at load).
pub fn check_report(study: &Study) -> String {
    let summary = CheckSummary::of(study);
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{}: valid ({}, {} sampled per variant)",
        summary.file,
        counted(summary.segment_count, "segment", "segments"),
        counted(summary.inputs_sampled, "input", "inputs")
    );
    let _ = writeln!(
        out,
        "time step {}; omega_max*dt = {:.4} (limit 1, warning above 0.3), set by the {}",
        crate::numbers::seconds(summary.time_step_s),
        summary.omega_max_dt,
        summary.omega_max_source
    );
    let _ = writeln!(
        out,
        "nominal values; frequencies are those of the in-contact linearisation\n"
    );
    let _ = writeln!(
        out,
        "{:>3}  {:<16} {:>7}  {:>10}  {:>26}  {:>10}  {:>12}",
        "#", "segment", "contact", "Fn static", "natural frequencies", "omega*dt", "growth rate"
    );
    let _ = writeln!(
        out,
        "{:>3}  {:<16} {:>7}  {:>10}  {:>26}  {:>10}  {:>12}",
        "", "", "", "N", "Hz", "", "1/s"
    );
    for row in &summary.segments {
        let freqs: Vec<String> = row.natural_frequencies.iter().map(|f| format!("{f:.2}")).collect();
        let _ = writeln!(
            out,
            "{:>3}  {:<16} {:>7}  {:>10.3}  {:>26}  {:>10.4}  {:>12.3}",
            row.index,
            row.name,
            if row.expect_contact { "yes" } else { "air" },
            row.fn_static,
            freqs.join(", "),
            row.omega_dt,
            row.growth_rate_per_s
        );
    }
    for w in &summary.warnings[study.warnings.len()..] {
        let _ = writeln!(out, "warning: {w}");
    }
    out
}
