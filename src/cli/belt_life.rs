//! `grindmc run --belt-life`: the program at every stage of the belt's
//! life (docs/model.md §17), in memory, its table and `belt_life.parquet`.

use super::run_args::RunArgs;
use super::{check_work, durable_error, engine_error, CliError};
use crate::app::auto_step::PilotPlan;
use crate::app::belt_life::{compensation_table, first_failed, run_belt_life, run_compensated, stage_misses, Stage};
use crate::app::folder::lock_results_folder;
use crate::app::RunError;
use crate::engine::EngineError;
use crate::output::files::{default_results_dir, BELT_LIFE_FILE};
use crate::output::path_segments::PathSegments;
use crate::present::belt_life::{belt_life_summary, compensation_text};
use crate::stats::verdict::Verdict;
use crate::study::{Design, Study};

/// Runs every stage of `study`'s `[belt_life]` as `args` ask.
pub(super) fn run_belt_life_stages(args: &RunArgs, study: Study) -> Result<(), CliError> {
    refuse_durable_options(args, &study)?;
    let variants = args.variants.unwrap_or(study.variants);
    let seed = args.seed.unwrap_or(study.seed);
    crate::interrupt::install();
    let out = args.out.clone().unwrap_or_else(|| default_results_dir(&study.name));
    super::refuse_other_results(&out, BELT_LIFE_FILE, &study, seed, args.force)?;
    let plan = PilotPlan {
        seed,
        run_variants: variants,
        design: Design::Mc,
    };
    let study = args.step.apply(study, &args.engine, plan)?;
    let engine = args.engine.engine()?;
    let stages = study.belt_life.as_ref().map_or(0, |b| b.parts.len()) as u64;
    eprintln!(
        "running {} at {stages} stages of the belt's life, {variants} variants each (seed {seed}) on {}",
        study.name,
        engine.info().device
    );
    check_work(
        &study,
        engine.as_ref(),
        seed,
        variants * stages,
        Some(variants),
        args.yes,
    )?;
    let _lock = lock_results_folder(&out).map_err(durable_error)?;
    super::refuse_other_results(&out, BELT_LIFE_FILE, &study, seed, args.force)?;
    let results = run_belt_life(&study, engine.as_ref(), seed, variants).map_err(|e| match e {
        RunError::Engine(EngineError::Interrupted) => CliError::Interrupted(format!(
            "interrupted: nothing written to {} (a belt-life run starts afresh when run again)",
            out.display()
        )),
        e => engine_error(e),
    })?;
    let path = PathSegments::of(&study);
    let file =
        crate::app::belt_life::write_belt_life_results(&study, &results, None, seed, variants, &engine.info(), &out)
            .map_err(engine_error)?;
    print!("{}", belt_life_summary(&path, &results));
    println!("results in {}", file.display());
    verdict_exit(&path, &results, args.verdict.exit().0)
}

/// The exit of a belt-life run by its stages' verdicts: 6 when a target
/// fails at a stage, 7 when none fails and one is undecided.
fn verdict_exit(path: &PathSegments, stages: &[Stage], exit: bool) -> Result<(), CliError> {
    if !exit {
        return Ok(());
    }
    let undecided = stages
        .iter()
        .any(|s| stage_misses(path, s).iter().any(|m| m.verdict == Verdict::Undecided));
    match (first_failed(path, stages), undecided) {
        (Some(_), _) => Err(CliError::Targets(Verdict::Fail)),
        (None, true) => Err(CliError::Targets(Verdict::Undecided)),
        (None, false) => Ok(()),
    }
}

/// What `tune --belt-life` takes of tune's options.
pub(super) struct TuneBeltLife<'a> {
    pub variants: u64,
    pub seed: Option<u64>,
    pub out: Option<std::path::PathBuf>,
    pub force: bool,
    pub yes: bool,
    pub verdict: &'a super::VerdictArgs,
    pub step: &'a super::StepArgs,
    pub engine: &'a super::EngineArgs,
}

/// `grindmc tune STUDY --belt-life`: the infeed compensation per stage
/// (docs/model.md §17), the program as written and compensated at every
/// stage on the same variants, both in `belt_life.parquet`; the exit is
/// the compensated program's.
pub(super) fn tune_belt_life(args: &TuneBeltLife<'_>, study: Study) -> Result<(), CliError> {
    if study.belt_life.is_none() {
        return Err(CliError::Usage(format!(
            "{}: --belt-life needs a [belt_life] table (parts = [0, 250, 500], and preston_change, thickness_loss, kt_change per part; docs/study-file.md)",
            study.file.display()
        )));
    }
    let (variants, seed) = (args.variants, args.seed.unwrap_or(study.seed));
    crate::interrupt::install();
    let out = args.out.clone().unwrap_or_else(|| default_results_dir(&study.name));
    super::refuse_other_results(&out, BELT_LIFE_FILE, &study, seed, args.force)?;
    let plan = PilotPlan {
        seed,
        run_variants: variants,
        design: Design::Mc,
    };
    let study = args.step.apply(study, args.engine, plan)?;
    let engine = args.engine.engine()?;
    let stages = study.belt_life.as_ref().map_or(0, |b| b.parts.len()) as u64;
    check_work(
        &study,
        engine.as_ref(),
        seed,
        2 * variants * stages,
        Some(variants),
        args.yes,
    )?;
    let _lock = lock_results_folder(&out).map_err(durable_error)?;
    super::refuse_other_results(&out, BELT_LIFE_FILE, &study, seed, args.force)?;
    let interrupted = |e| match e {
        RunError::Engine(EngineError::Interrupted) => CliError::Interrupted(format!(
            "interrupted: nothing written to {} (a belt-life run starts afresh when run again)",
            out.display()
        )),
        e => engine_error(e),
    };
    let table = compensation_table(&study);
    let as_written = run_belt_life(&study, engine.as_ref(), seed, variants).map_err(interrupted)?;
    let compensated = run_compensated(&study, engine.as_ref(), seed, variants, &table).map_err(interrupted)?;
    let path = PathSegments::of(&study);
    let file = crate::app::belt_life::write_belt_life_results(
        &study,
        &as_written,
        Some((&compensated, &table)),
        seed,
        variants,
        &engine.info(),
        &out,
    )
    .map_err(engine_error)?;
    println!("the program as written:");
    print!("{}", belt_life_summary(&path, &as_written));
    print!("{}", compensation_text(&path, &table));
    println!("the program compensated at every stage:");
    print!("{}", belt_life_summary(&path, &compensated));
    println!("results in {}", file.display());
    verdict_exit(&path, &compensated, args.verdict.exit().0)
}

/// The options of durable runs, refused: a belt-life run is in memory.
fn refuse_durable_options(args: &RunArgs, study: &Study) -> Result<(), CliError> {
    let refuse = |what: &str| Err(CliError::Usage(format!("--belt-life: {what}")));
    if study.belt_life.is_none() {
        return Err(CliError::Usage(format!(
            "{}: --belt-life needs a [belt_life] table (parts = [0, 250, 500], and preston_change, thickness_loss, kt_change per part; docs/study-file.md)",
            study.file.display()
        )));
    }
    if args.shard.count > 1 {
        return refuse("every stage runs whole in memory: --shard is not for it");
    }
    if args.target_ci.is_some() || args.until_decided {
        return refuse("every stage integrates --variants variants: --target-ci and --until-decided are the durable run's stop rules");
    }
    if args.batch_size.is_some() || args.keep.is_some() {
        return refuse("a belt-life run writes belt_life.parquet only: --batch-size and --keep are the durable run's");
    }
    if args
        .estimator
        .is_some_and(|e| crate::study::Estimator::from(e) != crate::study::Estimator::Mc)
    {
        return refuse("each stage is plain Monte Carlo");
    }
    if args.sampling.map(Design::from).unwrap_or(study.sampling) != Design::Mc {
        return refuse(
            "each stage draws plain Monte Carlo variants (set study.sampling = \"mc\" or leave --sampling out)",
        );
    }
    Ok(())
}
