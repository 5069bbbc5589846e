//! `grindmc check`: validate a study and print, per segment, the static normal force, the in-contact

use std::path::PathBuf;

use super::{load, CliError};
use crate::app::auto_step::{step_accuracy, PilotPlan};
use crate::app::check::CheckSummary;
use crate::app::RunError;
use crate::engine::cpu::CpuKernel;
use crate::engine::EngineError;
use crate::present::accuracy::accuracy_text;
use crate::present::check::check_report;
use crate::study::Study;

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
    // The accuracy pilot is the time-step pilot: its bound said (and a
    // pilot beyond a night refused) before it runs.
    let auto = study.with_auto_time_step(accuracy).map_err(CliError::Input)?;
    super::say_pilot_cost(&auto, &cpu, &plan, false)?;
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
