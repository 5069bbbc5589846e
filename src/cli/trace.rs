//! `grindmc trace`: write the time series (t, segment, x1, x2, xs, p, Fn, Ft) of one variant at every

use std::path::PathBuf;

use super::{load, runtime, CliError, StepArgs};
use crate::app::auto_step::PilotPlan;
use crate::engine::cpu::CpuKernel;
use crate::output::description::RunDescription;

/// The arguments of `grindmc trace`.
#[derive(Debug, clap::Args)]
pub struct TraceArgs {
    /// Study file (TOML).
    pub study: PathBuf,
    /// The variant to trace (its inputs as in `run` with the same seed).
    #[arg(long, conflicts_with = "nominal", required_unless_present = "nominal")]
    pub variant: Option<u64>,
    /// Trace the nominal variant: every input at its nominal value, phases 0.
    #[arg(long)]
    pub nominal: bool,
    /// Random seed (default: study.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output file; `.csv` writes CSV, anything else Parquet
    /// (default: results/<study name>/trace-<variant|nominal>.parquet).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// With `auto`, the step a `run` of study.variants variants would choose; to trace a
    /// run's variant at its step, give that run's grindmc.time_step_s.
    #[command(flatten)]
    pub step: StepArgs,
}

pub(super) fn trace(args: TraceArgs) -> Result<(), CliError> {
    let TraceArgs {
        study,
        variant,
        nominal,
        seed,
        out,
        step,
    } = args;

    let study = load(&study)?;
    let seed = seed.unwrap_or(study.seed);
    crate::interrupt::install();
    let plan = PilotPlan {
        seed,
        run_variants: study.variants,
        design: study.sampling,
    };
    let study = step.apply_with(study, None, CpuKernel::Auto, plan)?;
    check_trace_memory(&study)?;
    let (label, values) = match variant {
        Some(k) if !nominal => (
            format!("variant-{k}"),
            crate::sampling::sample_variant(&study, seed, k).values,
        ),
        _ => ("nominal".to_string(), study.nominal_sample()),
    };
    let crate::app::trace::Trace {
        model: vm,
        steps,
        failure,
    } = crate::app::trace::trace_variant(&study, &values);
    let out = out.unwrap_or_else(|| crate::output::files::default_trace_file(&study.name, &label));
    let mut description = RunDescription::new(&study, seed, 1, "cpu", "CPU, f64 (trace)", 0.0);
    description.trace = Some(label.clone());
    let names: Vec<String> = study.segments.iter().map(|s| s.name.clone()).collect();
    crate::output::trace::write_trace(&out, &steps, vm.machine.mu, &names, &description.to_metadata())
        .map_err(runtime)?;
    println!(
        "{}: {label}: {} step ends written to {}",
        study.name,
        steps.len(),
        out.display()
    );
    if let Some(f) = failure {
        println!(
            "the variant failed ({}) at t = {:.6} s; the trace ends there",
            f.reason(),
            f.time()
        );
    }
    Ok(())
}

/// Refuses a trace whose step ends do not fit in half this machine's
/// available memory (the allocation would abort the process).
fn check_trace_memory(study: &crate::study::Study) -> Result<(), CliError> {
    use crate::app::estimate::{beyond_memory, bytes_text};
    let needed = crate::app::trace::trace_memory(study);
    match beyond_memory(needed) {
        Some(available) => Err(CliError::Usage(format!(
            "{}: a trace of its {} steps holds about {} of memory, more than half the {} this machine has available; trace it at a larger step (--time-step) or shorten the path",
            study.file.display(),
            study.recorded_steps(),
            bytes_text(needed),
            bytes_text(available)
        ))),
        None => Ok(()),
    }
}
