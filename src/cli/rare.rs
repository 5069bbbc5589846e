//! `grindmc run --estimator importance|subset`: a rare-event run in
//! memory (docs/model.md §15), its tables and verdicts, and its files
//! `estimates.parquet`, `design_points.parquet`, `force_tails.parquet`,
//! `samples.parquet` (with each variant's phase and log weight) and
//! `variants.parquet` (the rows `--keep` keeps).

use super::run_args::RunArgs;
use super::{check_failed_count, check_targets, check_work, durable_error, engine_error, CliError};
use crate::app::auto_step::PilotPlan;
use crate::app::folder::lock_results_folder;
use crate::app::rare::{run_rare, write_rare_results, RareOptions};
use crate::app::RunError;
use crate::engine::EngineError;
use crate::output::description::VariantRows;
use crate::output::files::{default_results_dir, ESTIMATES_FILE, SEGMENTS_FILE};
use crate::present::rare::{rare_judgements, rare_summary, rare_verdicts};
use crate::study::{Design, Estimator, Study};

/// Runs `study` with `estimator` as `args` ask, or refuses the options a
/// rare-event run has no use for.
pub(super) fn run_rare_estimator(args: &RunArgs, study: Study, estimator: Estimator) -> Result<(), CliError> {
    refuse_plain_options(args, &study, estimator)?;
    if study.surface.is_some() {
        eprintln!(
            "note: {}: the estimators judge the forces and contact only: their p_scrap leaves the finished surface ([surface]) out; plain Monte Carlo (`grindmc run` without --estimator) judges it",
            study.file.display()
        );
    }
    super::note_unjudged_band_target(&study, "--estimator");
    let variants = args.variants.unwrap_or(study.variants);
    let seed = args.seed.unwrap_or(study.seed);
    crate::interrupt::install();
    let out = args.out.clone().unwrap_or_else(|| default_results_dir(&study.name));
    // A rare-event run's files, or a plain run's, of another study or seed.
    let refuse_other = |study: &Study| {
        [ESTIMATES_FILE, SEGMENTS_FILE]
            .into_iter()
            .try_for_each(|file| super::refuse_other_results(&out, file, study, seed, args.force))
    };
    refuse_other(&study)?;
    let plan = PilotPlan {
        seed,
        run_variants: variants,
        design: Design::Mc,
    };
    let study = args.step.apply(study, &args.engine, plan)?;
    let engine = args.engine.engine()?;
    eprintln!(
        "running {} with {} ({} variants at most, seed {seed}) on {}",
        study.name,
        estimator.name(),
        variants,
        engine.info().device
    );
    check_work(&study, engine.as_ref(), seed, variants, Some(variants), args.yes)?;
    let _lock = lock_results_folder(&out).map_err(durable_error)?;
    refuse_other(&study)?;
    let keep: VariantRows = args.keep.map(Into::into).unwrap_or_default();
    let opts = RareOptions {
        estimator,
        seed,
        variants,
        rel_error: args.rel_error,
        until_decided: args.until_decided,
        keep,
    };
    let report = run_rare(&study, engine.as_ref(), &opts).map_err(|e| match e {
        RunError::Engine(EngineError::Interrupted) => CliError::Interrupted(format!(
            "interrupted: nothing written to {} (a rare-event run starts afresh when run again)",
            out.display()
        )),
        e => engine_error(e),
    })?;
    let paths = write_rare_results(&study, &report, seed, keep, &out).map_err(engine_error)?;
    print!("{}", rare_summary(&study, &report));
    let judged = rare_judgements(&study, &report);
    print!("{}", rare_verdicts(&judged));
    println!("\nresults:");
    for p in &paths {
        println!("  {}", p.display());
    }
    check_failed_count(report.failed, report.evaluations, args.max_failed_fraction)?;
    check_targets(&judged, args.verdict.exit())
}

/// The options of plain Monte Carlo's durable batches, refused with what
/// to do instead: a rare-event run is one in-memory run whose variants
/// depend on each other (the stages, the chains).
fn refuse_plain_options(args: &RunArgs, study: &Study, estimator: Estimator) -> Result<(), CliError> {
    let name = estimator.name();
    let refuse = |what: &str| Err(CliError::Usage(format!("--estimator {name}: {what}")));
    if args.shard.count > 1 {
        return refuse("--shard splits plain Monte Carlo's independent variants; a rare-event run's stages depend on each other: run it whole (--variants is its budget)");
    }
    if args.target_ci.is_some() {
        return refuse("--target-ci is plain Monte Carlo's stop rule: use --rel-error R (relative to the estimate)");
    }
    if args.batch_size.is_some() {
        return refuse("--batch-size sets plain Monte Carlo's durable batches; a rare-event run has none");
    }
    let design = args.sampling.map(Design::from).unwrap_or(study.sampling);
    if design != Design::Mc {
        return refuse(&format!(
            "the sampling design {} lays out plain Monte Carlo's points; the estimator draws its own (set study.sampling = \"mc\" or leave --sampling out)",
            design.name()
        ));
    }
    if args.until_decided && !study.has_targets() {
        return Err(CliError::Usage(format!(
            "{}: --until-decided needs targets: add a [targets] table (segment_p_loss, part_scrap, ...)",
            study.file.display()
        )));
    }
    if args.until_decided && estimator == Estimator::Subset {
        return refuse("--until-decided looks after every batch, and subset simulation gives one estimate per run: use --estimator importance, or --rel-error R");
    }
    if args.rel_error.is_some() && args.until_decided {
        return Err(CliError::Usage(
            "--rel-error and --until-decided are two stop rules: give one".into(),
        ));
    }
    Ok(())
}
