//! `grindmc run`: run a study: sample variants, integrate them, write Parquet results and print a summary.

use std::io::IsTerminal;

use super::run_args::RunArgs;
use super::{check_failed_count, check_targets, check_work, durable_error, load, CliError, KeepArg, VerdictExit};
use crate::app::auto_step::PilotPlan;
use crate::app::durable::read_finished;
use crate::app::{run_durable, shard_range, DurableError, ProgressMode, RunOptions, RunReport};
use crate::output::description::Shard;
use crate::output::files::WORK_DIR;
use crate::output::path_segments::PathSegments;
use crate::present::drivers::drivers_text;
use crate::present::run::{already_complete, outcome_text, start_line};
use crate::present::summary::{
    judgements, part_summary, shard_verdict_note, summary_table, verdict_summary, Judgement,
};
use crate::stats::sensitivity::Sensitivity;
use crate::stats::{PartStats, SegmentStats};
use crate::study::{Design, Estimator, Study};

/// Batch size when `--batch-size` is not given: the CPU engine checkpoints
/// more often, a GPU needs large batches to fill the device.
const CPU_BATCH: u64 = 16_384;
const GPU_BATCH: u64 = 131_072;

pub(super) fn run(args: RunArgs) -> Result<(), CliError> {
    let study = load(&args.study)?;
    if args.belt_life {
        return super::belt_life::run_belt_life_stages(&args, study);
    }
    let estimator = args.estimator.map(Estimator::from).unwrap_or(study.estimator);
    if estimator != Estimator::Mc {
        return super::rare::run_rare_estimator(&args, study, estimator);
    }
    if args.rel_error.is_some() {
        return Err(CliError::Usage(
            "--rel-error is the stop rule of --estimator importance or subset; plain Monte Carlo stops on --target-ci W (an absolute width of p_loss) or --until-decided".into(),
        ));
    }
    let variants = args.variants.unwrap_or(study.variants);
    let design = args.sampling.map(Design::from).unwrap_or(study.sampling);
    check_stop_rule(&args, design, &study)?;
    let seed = args.seed.unwrap_or(study.seed);
    crate::interrupt::install();
    let plan = PilotPlan {
        seed,
        run_variants: variants,
        design,
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| crate::output::files::default_results_dir(&study.name));
    // Before the pilot and the estimate; the run checks again under the lock.
    super::refuse_other_results(&out, crate::output::files::SEGMENTS_FILE, &study, seed, args.force)?;
    if let Some(b) = args.batch_size {
        check_batch_memory(&study, b)?;
    }
    let study = args.step.apply(study, &args.engine, plan)?;
    let engine = args.engine.engine()?;
    let batch_size = args.batch_size.unwrap_or(if engine.info().backend == "cpu" {
        CPU_BATCH
    } else {
        GPU_BATCH
    });
    let opts = RunOptions {
        seed,
        variants,
        shard: args.shard,
        batch_size,
        target_ci: args.target_ci,
        until_decided: args.until_decided,
        design,
        keep: args.keep.unwrap_or(KeepArg::All).into(),
        force: args.force,
        progress: if std::io::stderr().is_terminal() {
            ProgressMode::Bar
        } else {
            ProgressMode::Lines
        },
    };
    check_batch_memory(&study, batch_size)?;
    eprintln!("{}", start_line(&study, &opts, &engine.info().device));
    let range = shard_range(opts.variants, opts.shard);
    let estimate = check_work(
        &study,
        engine.as_ref(),
        opts.seed,
        range.end - range.start,
        None,
        args.yes,
    )?;
    check_free_disk(&out, estimate.bytes, args.yes)?;
    let report = match run_durable(&study, engine.as_ref(), &out, &opts) {
        Ok(r) => r,
        Err(DurableError::Interrupted { done, total }) => {
            return Err(CliError::Interrupted(format!(
                "interrupted after {done} of {total} variants; completed batches are kept in {}: run the same command again to resume",
                out.join(WORK_DIR).display()
            )))
        }
        Err(DurableError::AlreadyComplete(finished)) => {
            println!("{}", already_complete(&out, &finished));
            let results = read_finished(&out).map_err(durable_error)?;
            let tables = Tables {
                path: &results.path,
                stats: &results.stats,
                part: &results.part,
                sensitivity: &results.sensitivity,
                profile: results.profile.as_ref(),
            };
            let judged = print_tables(&tables, args.shard);
            return judge(&judged, args.shard, args.verdict.exit());
        }
        Err(e) => return Err(durable_error(e)),
    };
    let path = PathSegments::of(&study);
    let tables = Tables {
        path: &path,
        stats: &report.stats,
        part: &report.part,
        sensitivity: &report.sensitivity,
        profile: report.profile.as_ref(),
    };
    let judged = print_tables(&tables, args.shard);
    print!(
        "{}",
        outcome_text(
            &study,
            &report,
            args.target_ci,
            args.target_ci.is_some() || args.until_decided,
            &out,
        )
    );
    super::interrupted_after_publishing(&out)?;
    check_failed_share(&report, args.max_failed_fraction)?;
    judge(&judged, args.shard, args.verdict.exit())
}

/// The tables of a run: the segments, the part, the verdict (a shard's
/// says the merge judges), the input drivers; returns the targets' judgements.
fn print_tables(results: &Tables<'_>, shard: Shard) -> Vec<Judgement> {
    let Tables {
        path,
        stats,
        part,
        sensitivity,
        profile,
    } = *results;
    print!("{}", summary_table(path, stats));
    print!("{}", part_summary(part));
    print!("{}", crate::present::surface::surface_summary(path, stats, profile));
    let judged = judgements(path, stats, part);
    match shard.count {
        1 => print!("{}", verdict_summary(&judged)),
        n => print!("{}", shard_verdict_note(&judged, n)),
    }
    print!("{}", drivers_text(path, sensitivity));
    judged
}

/// What the tables of a run show.
#[derive(Clone, Copy)]
struct Tables<'a> {
    path: &'a PathSegments,
    stats: &'a [SegmentStats],
    part: &'a PartStats,
    sensitivity: &'a [Sensitivity],
    profile: Option<&'a crate::app::Profile>,
}

/// The exit of a run by its verdict: a shard's is always 0 (the merge
/// judges), a whole run's 6 or 7 when a target fails or is undecided
/// (unless `--no-verdict-exit`).
fn judge(judged: &[Judgement], shard: Shard, exit: VerdictExit) -> Result<(), CliError> {
    if shard.count > 1 {
        return Ok(());
    }
    check_targets(judged, exit)
}

/// `--target-ci` and `--until-decided` need one run over one sequence of
/// variants; `--until-decided` needs targets, and the two do not combine.
fn check_stop_rule(args: &RunArgs, design: Design, study: &Study) -> Result<(), CliError> {
    let flag = match (args.target_ci.is_some(), args.until_decided) {
        (false, false) => return Ok(()),
        (true, true) => {
            return Err(CliError::Usage(
                "--target-ci and --until-decided are two stop rules: give one".into(),
            ))
        }
        (true, false) => "--target-ci",
        (false, true) => "--until-decided",
    };
    if args.until_decided && !study.has_targets() {
        return Err(CliError::Usage(format!(
            "{}: --until-decided needs targets: add a [targets] table (segment_p_loss, part_scrap, ...)",
            study.file.display()
        )));
    }
    if args.shard.count > 1 {
        return Err(CliError::Usage(format!(
            "{flag} cannot be combined with --shard: each shard would stop at a different count"
        )));
    }
    if design == Design::Lhs {
        return Err(CliError::Usage(format!(
            "{flag} cannot be combined with Latin hypercube sampling: a stopped LHS is no LHS (use sobol or mc)"
        )));
    }
    Ok(())
}

/// Exit code 4 when more variants failed than `--max-failed-fraction` allows.
fn check_failed_share(report: &RunReport, limit: f64) -> Result<(), CliError> {
    let failed: u64 = report.failures.values().sum();
    check_failed_count(failed, report.variants_done, limit)
}

/// Refuses (bad input, `--yes` or not: the allocation would abort the
/// process) a batch size whose batches do not fit in this machine's
/// available memory, naming the size that does.
fn check_batch_memory(study: &Study, batch_size: u64) -> Result<(), CliError> {
    use crate::app::estimate::{batch_memory, beyond_memory, bytes_text};
    let needed = batch_memory(study, batch_size);
    let Some(available) = beyond_memory(needed) else {
        return Ok(());
    };
    let fits = (available / 2.0 / batch_memory(study, 1)).floor().max(1.0) as u64;
    Err(CliError::Usage(format!(
        "--batch-size {batch_size}: batches of {batch_size} variants of {} hold about {} of memory, more than half the {} this machine has available; use --batch-size {} or less",
        study.name,
        bytes_text(needed),
        bytes_text(available),
        fits
    )))
}

/// Refuses a run whose results need more disk than the results folder's
/// file system has free, unless `yes` (the estimate is an upper bound: the
/// files uncompressed).
fn check_free_disk(out: &std::path::Path, needed: f64, yes: bool) -> Result<(), CliError> {
    use crate::app::estimate::{bytes_text, free_disk};
    match free_disk(out) {
        Some(free) if needed > free && !yes => Err(CliError::Usage(format!(
            "{}: this run needs up to {} of disk at the peak, and {} is free there; free space, use another --out, fewer --variants or --shard, or pass --yes (the estimate is an upper bound: the files uncompressed)",
            out.display(),
            bytes_text(needed),
            bytes_text(free)
        ))),
        _ => Ok(()),
    }
}
