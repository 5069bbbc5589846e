//! `grindmc sweep`: run the study at every point of a grid of one or two parameters and write

use std::io::IsTerminal;
use std::path::PathBuf;

use super::{
    at_least_one, check_work, engine_error, load, runtime, unit_interval, CliError, EngineArgs, EstimatorArg, StepArgs,
};
use crate::app::auto_step::PilotPlan;
use crate::app::RunError;
use crate::engine::EngineError;
use crate::study::Design;

/// The arguments of `grindmc sweep`.
#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    /// Study file (TOML).
    pub study: PathBuf,
    /// KEY=START:STOP:COUNT with KEY in the study's key syntax, for example
    /// path.wheel_speed=25:35:5 or path.segment[3].duration=0.3:0.6:4 (study units). Once or twice.
    #[arg(long = "param", required = true, value_parser = clap::value_parser!(crate::app::sweep::ParamSpec))]
    pub params: Vec<crate::app::sweep::ParamSpec>,
    /// Variants per grid point (the same seed at every point; with a
    /// rare-event estimator, each point's budget).
    #[arg(long, default_value_t = 1000, value_parser = at_least_one::<u64>)]
    pub variants: u64,
    /// How each point's shares are estimated (default: study.estimator):
    /// plain Monte Carlo, or importance sampling or subset simulation for
    /// targets below 1e-3 (docs/model.md §15).
    #[arg(long, value_enum)]
    pub estimator: Option<EstimatorArg>,
    /// Random seed (default: study.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// The p_loss target of every contact segment, in place of the study's (default: the study's, else 0.01).
    #[arg(long, value_parser = unit_interval)]
    pub p_loss_target: Option<f64>,
    /// The p_over target of every segment with an fn_max_limit, in place of the study's (default: the study's, else 0.01).
    #[arg(long, value_parser = unit_interval)]
    pub p_over_target: Option<f64>,
    /// The p_under target of every contact segment with an fn_min_limit, in place of the study's (default: the study's, else 0.01).
    #[arg(long, value_parser = unit_interval)]
    pub p_under_target: Option<f64>,
    /// Judge the process window on these segments only, and not the part's scrap (by name; repeatable; default: every segment and the part).
    #[arg(long = "segment", value_name = "NAME")]
    pub segments: Vec<String>,
    /// Output folder (default: results/<study name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub engine: EngineArgs,
    #[command(flatten)]
    pub step: StepArgs,
    /// Replace a sweep.parquet of another study file or seed in the output folder.
    #[arg(long)]
    pub force: bool,
    /// Run even when the work estimate (every grid point) exceeds 24 h on this
    /// machine or 200 GB.
    #[arg(long)]
    pub yes: bool,
}

pub(super) fn sweep(args: SweepArgs) -> Result<(), CliError> {
    let SweepArgs {
        study,
        params,
        variants,
        estimator,
        seed,
        p_loss_target,
        p_over_target,
        p_under_target,
        segments,
        out,
        engine,
        step,
        force,
        yes,
    } = args;

    if params.len() > 2 {
        return Err(CliError::Usage(format!(
            "--param given {} times: a sweep has one or two parameters",
            params.len()
        )));
    }
    let base = load(&study)?;
    let estimator = estimator.map_or(base.estimator, Into::into);
    super::note_unjudged_band_target(&base, "sweep");
    super::segment_indices(&base, &segments)?;
    // Refusals before any work: every grid point's study, and the folder.
    let grid_studies = crate::app::sweep::point_studies(&study, &params).map_err(sweep_error)?;
    let out = out.unwrap_or_else(|| crate::output::files::default_results_dir(&base.name));
    super::refuse_other_results(
        &out,
        crate::output::files::SWEEP_FILE,
        &base,
        seed.unwrap_or(base.seed),
        force,
    )?;
    if crate::app::sweep::sweeps_time_step(&params) && (step.time_step.is_some() || step.accuracy.is_some()) {
        return Err(CliError::Usage(format!(
            "--param {}: the swept step is each grid point's own; drop --time-step and --accuracy",
            crate::app::sweep::TIME_STEP_KEY
        )));
    }
    // One step for every grid point, chosen on the study as written.
    crate::interrupt::install();
    let plan = PilotPlan {
        seed: seed.unwrap_or(base.seed),
        run_variants: variants,
        design: Design::Mc,
    };
    let base = step.apply(base, &engine, plan)?;
    let engine = engine.engine()?;
    let points = grid_studies.1.len() as u64;
    // A swept time step: the work is that of the finest point's.
    let heaviest = if crate::app::sweep::sweeps_time_step(&params) {
        grid_studies
            .1
            .iter()
            .map(|(_, s)| s)
            .max_by_key(|s| s.steps_per_variant())
            .unwrap_or(&base)
    } else {
        &base
    };
    check_work(
        heaviest,
        engine.as_ref(),
        seed.unwrap_or(base.seed),
        variants.saturating_mul(points),
        Some(variants),
        yes,
    )?;
    // Nothing is written before the estimate: the folder and its lock come
    // now, and its check again under the lock.
    let _lock = crate::app::folder::lock_results_folder(&out).map_err(super::durable_error)?;
    super::refuse_other_results(
        &out,
        crate::output::files::SWEEP_FILE,
        &base,
        seed.unwrap_or(base.seed),
        force,
    )?;
    crate::interrupt::install();
    let result = crate::app::sweep::run_sweep(
        grid_studies,
        &params,
        variants,
        seed,
        estimator,
        &crate::app::sweep::WindowRule {
            p_loss: p_loss_target,
            p_over: p_over_target,
            p_under: p_under_target,
            segments,
        },
        engine.as_ref(),
        &base.solver,
        &out,
        std::io::stderr().is_terminal(),
    )
    .map_err(sweep_error)?;
    print!("{}", crate::present::sweep::sweep_table(&result.table));
    println!(
        "window: {} (each target judged on its 95 % interval)",
        crate::present::sweep::window_counts(&result.table)
    );
    println!(
        "wrote {} (grindmc report {} draws the process window)",
        result.path.display(),
        out.display()
    );
    Ok(())
}

fn sweep_error(e: crate::app::sweep::SweepError) -> CliError {
    match e {
        e @ (crate::app::sweep::SweepError::Key { .. }
        | crate::app::sweep::SweepError::Read { .. }
        | crate::app::sweep::SweepError::Point { .. }) => CliError::Usage(e.to_string()),
        crate::app::sweep::SweepError::Run(RunError::Engine(EngineError::Interrupted)) => {
            CliError::Interrupted("interrupted: nothing written (a sweep is not resumable)".into())
        }
        crate::app::sweep::SweepError::Run(e) => engine_error(e),
        e => runtime(e),
    }
}
