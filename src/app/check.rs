//! `grindmc check`'s analysis of a valid study: per segment the nominal
//! static force, the in-contact natural frequencies, the step-size margin
//! and the linearised system's growth rate, with the study's warnings and
//! the friction-chatter ones. `present::check` prints it; `--json` writes it.

use crate::study::{StepSizeReport, Study};

/// What `grindmc check` reports about a valid study, for the text and the
/// `--json` output alike.
#[derive(Debug, serde::Serialize)]
pub struct CheckSummary {
    pub file: String,
    pub valid: bool,
    pub study: String,
    pub segment_count: usize,
    pub inputs_sampled: usize,
    pub time_step_s: f64,
    pub omega_max_dt: f64,
    pub omega_max_source: String,
    pub segments: Vec<SegmentCheck>,
    /// Every warning, the study's (units, contact, warm-up, step size) and
    /// the in-contact linearisation's (friction chatter).
    pub warnings: Vec<String>,
}

/// One segment's line of `grindmc check`.
#[derive(Debug, serde::Serialize)]
pub struct SegmentCheck {
    pub index: usize,
    pub name: String,
    pub expect_contact: bool,
    #[serde(rename = "fn_static_N")]
    pub fn_static: f64,
    #[serde(rename = "natural_frequencies_Hz")]
    pub natural_frequencies: Vec<f64>,
    pub omega_dt: f64,
    pub growth_rate_per_s: f64,
}

impl CheckSummary {
    /// The nominal static point, in-contact frequencies and warnings of `study`.
    pub fn of(study: &Study) -> CheckSummary {
        let time_step = study.solver.time_step;
        // Linearised once: the table and the step-size rule read the same segments.
        let segments = study.segment_linearisations();
        let step = StepSizeReport::of(&segments, time_step);
        let mut warnings = study.warnings.clone();
        let rows = study
            .segments
            .iter()
            .zip(&segments)
            .enumerate()
            .map(|(j, (seg, nominal))| {
                let lin = &nominal.linearisation;
                let growth = lin.max_growth_rate();
                if growth > 1e-9 {
                    warnings.push(format!(
                        "segment {j} '{}': the in-contact linearised system with friction has an eigenvalue with positive real part ({growth:.3} 1/s): friction-induced chatter is possible",
                        seg.name
                    ));
                }
                SegmentCheck {
                    index: j,
                    name: seg.name.clone(),
                    expect_contact: seg.expect_contact,
                    fn_static: lin.fn_static,
                    natural_frequencies: lin.natural_omega.iter().map(|w| w / std::f64::consts::TAU).collect(),
                    omega_dt: nominal.omega_max * time_step,
                    growth_rate_per_s: growth,
                }
            })
            .collect();
        CheckSummary {
            file: study.file.display().to_string(),
            valid: true,
            study: study.name.clone(),
            segment_count: study.segments.len(),
            inputs_sampled: study.inputs.len(),
            time_step_s: time_step,
            omega_max_dt: step.product,
            omega_max_source: step.source,
            segments: rows,
            warnings,
        }
    }
}
