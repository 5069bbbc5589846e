//! `grindmc check`: validate a study and print, per segment, the static normal force, the in-contact

use std::path::PathBuf;

use super::{load, CliError};
use crate::study::{StepSizeReport, Study};

/// The arguments of `grindmc check`.
#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// Study file (TOML).
    pub study: PathBuf,
}

pub(super) fn check(args: CheckArgs) -> Result<(), CliError> {
    let CheckArgs { study } = args;

    let study = load(&study)?;
    print!("{}", check_report(&study));
    Ok(())
}

/// The text of `grindmc check`: per segment the static normal force, the
/// in-contact natural frequencies, the step-size margin and chatter warnings.
pub fn check_report(study: &Study) -> String {
    use std::fmt::Write;
    let time_step = study.solver.time_step;
    // Linearised once: the table and the step-size rule read the same segments.
    let segments = study.segment_linearisations();
    let step = StepSizeReport::of(&segments, time_step);
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{}: valid ({} segments, {} inputs sampled per variant)",
        study.file.display(),
        study.segments.len(),
        study.inputs.len()
    );
    let _ = writeln!(
        out,
        "time step {time_step:e} s; omega_max*dt = {:.4} (limit 1, warning above 0.3), set by the {}",
        step.product, step.source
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
    let mut chatter = Vec::new();
    for (j, (seg, nominal)) in study.segments.iter().zip(&segments).enumerate() {
        let lin = &nominal.linearisation;
        let freqs: Vec<String> = lin
            .natural_omega
            .iter()
            .map(|w| format!("{:.2}", w / std::f64::consts::TAU))
            .collect();
        let growth = lin.max_growth_rate();
        let _ = writeln!(
            out,
            "{:>3}  {:<16} {:>7}  {:>10.3}  {:>26}  {:>10.4}  {:>12.3}",
            j,
            seg.name,
            if seg.expect_contact { "yes" } else { "air" },
            lin.fn_static,
            freqs.join(", "),
            nominal.omega_max * time_step,
            growth
        );
        if growth > 1e-9 {
            chatter.push(format!(
                "warning: segment {j} '{}': the in-contact linearised system with friction has an eigenvalue with positive real part ({growth:.3} 1/s): friction-induced chatter is possible",
                seg.name
            ));
        }
        if seg.expect_contact && lin.fn_static == 0.0 {
            chatter.push(format!(
                "warning: segment {j} '{}': expects contact but the nominal static point is out of contact",
                seg.name
            ));
        }
    }
    for w in &chatter {
        let _ = writeln!(out, "{w}");
    }
    out
}
