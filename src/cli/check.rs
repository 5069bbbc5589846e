//! `grindmc check`: validate a study and print, per segment, the static normal force, the in-contact

use std::path::PathBuf;

use super::{load, CliError};
use crate::app::auto_step::{step_accuracy, PilotPlan};
use crate::app::RunError;
use crate::engine::cpu::CpuKernel;
use crate::engine::EngineError;
use crate::present::accuracy::accuracy_text;
use crate::study::{StepSizeReport, Study};

/// The arguments of `grindmc check`.
#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// Study file (TOML).
    pub study: PathBuf,
    /// Also estimate the discretisation error of every reported statistic at the study's
    /// time step and at the step `time_step = "auto"` would choose (pilot runs on the CPU),
    /// against the Monte Carlo half-width at --variants; A is the accuracy `auto` meets
    /// (default: the study's solver.accuracy, else 0.1).
    #[arg(long, value_name = "A", num_args = 0..=1, value_parser = super::open_unit_interval_inclusive)]
    pub accuracy: Option<Option<f64>>,
    /// With --accuracy: the run's variant count the half-widths are for (default: study.variants).
    #[arg(long, value_parser = super::at_least_one::<u64>)]
    pub variants: Option<u64>,
    /// With --accuracy: the seed of the pilot's variants (default: study.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// With --accuracy: worker threads of the CPU engine (default: one per core).
    #[arg(long, value_parser = super::at_least_one::<usize>)]
    pub threads: Option<usize>,
    /// Print the result as one JSON object on stdout (for scripts): the segments' table
    /// and every warning, or `"valid": false` with the error (exit code 2).
    #[arg(long, conflicts_with_all = ["accuracy", "variants", "seed", "threads"])]
    pub json: bool,
}

/// `check --json`: the summary as JSON, or the error as JSON and exit 2.
fn check_json(args: &CheckArgs) -> Result<(), CliError> {
    match Study::load(&args.study) {
        Ok(study) => {
            println!(
                "{}",
                serde_json::to_string_pretty(&CheckSummary::of(&study)).unwrap_or_default()
            );
            Ok(())
        }
        Err(e) => {
            let doc = serde_json::json!({
                "file": args.study.display().to_string(),
                "valid": false,
                "error": e.to_string(),
            });
            println!("{doc:#}");
            Err(CliError::Input(e))
        }
    }
}

pub(super) fn check(args: CheckArgs) -> Result<(), CliError> {
    if args.json {
        return check_json(&args);
    }
    let study = load(&args.study)?;
    print!("{}", check_report(&study));
    let Some(accuracy) = args.accuracy else {
        if args.variants.is_some() || args.seed.is_some() {
            return Err(CliError::Usage(
                "--variants and --seed apply only with --accuracy".into(),
            ));
        }
        return Ok(());
    };
    crate::interrupt::install();
    let plan = PilotPlan {
        seed: args.seed.unwrap_or(study.seed),
        run_variants: args.variants.unwrap_or(study.variants),
        design: study.sampling,
    };
    let cpu = super::cpu_engine(args.threads, CpuKernel::Auto)?;
    let measured = step_accuracy(&study, &cpu, &plan, accuracy).map_err(pilot_error)?;
    print!("{}", accuracy_text(&study, &measured, &plan));
    Ok(())
}

fn pilot_error(e: RunError) -> CliError {
    match e {
        RunError::Engine(EngineError::Interrupted) => {
            CliError::Interrupted("interrupted during the accuracy pilot: nothing written".into())
        }
        RunError::Study(e) => CliError::Input(e),
        e => super::engine_error(e),
    }
}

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

/// "1 segment", "9 segments".
fn counted(n: usize, singular: &str, plural: &str) -> String {
    format!("{n} {}", if n == 1 { singular } else { plural })
}

/// The text of `grindmc check`: per segment the static normal force, the
/// in-contact natural frequencies, the step-size margin; then the
/// linearisation's chatter warnings (the study's own went to stderr at load).
pub fn check_report(study: &Study) -> String {
    use std::fmt::Write;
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
        "time step {:e} s; omega_max*dt = {:.4} (limit 1, warning above 0.3), set by the {}",
        summary.time_step_s, summary.omega_max_dt, summary.omega_max_source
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
