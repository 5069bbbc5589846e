//! `grindmc tune`: the infeed per contact segment that meets the targets with the largest
//! margin, the tolerance an infeasible segment needs, and a verification run.

use std::path::PathBuf;

use super::{
    at_least_one, check_work, engine_error, load, open_unit_interval, runtime, CliError, EngineArgs, EstimatorArg,
    StepArgs, VerdictArgs,
};
use crate::app::auto_step::PilotPlan;
use crate::app::tune::tolerance::Spread;
use crate::app::tune::{TuneError, TuneOptions};
use crate::app::RunError;
use crate::engine::EngineError;
use crate::present::tune::tune_summary;
use crate::stats::verdict::Verdict;
use crate::study::Design;
use crate::study::Study;

/// The arguments of `grindmc tune`.
#[derive(Debug, clap::Args)]
pub struct TuneArgs {
    /// Study file (TOML) with targets ([targets] or per segment), or give them below.
    pub study: PathBuf,
    /// Variants every candidate infeed is evaluated on: the same variants each time
    /// (common random numbers), so candidates differ only by their infeed.
    #[arg(long, default_value_t = 2000, value_parser = at_least_one::<u64>)]
    pub variants: u64,
    /// Seed of the search's variants (default: study.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Seed of the verification run (default: the search's seed + 1).
    #[arg(long)]
    pub verify_seed: Option<u64>,
    /// Variants of the verification run (default: ten times --variants: one plain run
    /// costs a fraction of the search, and a share near its target needs many to decide).
    #[arg(long, value_parser = at_least_one::<u64>)]
    pub verify_variants: Option<u64>,
    /// How the verification decides: plain Monte Carlo (mc), or a rare-event
    /// estimator (importance, subset) for plant-level targets of 1e-4 and
    /// below, which a plain verification of --verify-variants cannot
    /// demonstrate; its intervals then give every verification verdict, and
    /// --verify-variants is its budget.
    /// [default: mc]
    #[arg(long, value_enum)]
    pub verify_estimator: Option<EstimatorArg>,
    /// Tune only these segments (by name; repeatable; default: every contact segment with targets).
    #[arg(long = "segment", value_name = "NAME")]
    pub segments: Vec<String>,
    /// Largest shift of a segment's infeed searched, either way, m.
    #[arg(long, default_value_t = 0.5e-3, value_parser = positive_length)]
    pub max_shift: f64,
    /// The grid of the shifts searched, m.
    #[arg(long, default_value_t = 2.0e-6, value_parser = positive_length)]
    pub resolution: f64,
    /// Rounds over the segments at most (segments interact; the search stops
    /// earlier once no chosen shift changes).
    #[arg(long, default_value_t = 4, value_parser = at_least_one::<u32>)]
    pub max_rounds: u32,
    /// Target for p_loss on every contact segment (replaces the study's).
    #[arg(long, value_parser = open_unit_interval)]
    pub p_loss_target: Option<f64>,
    /// Target for p_over on every contact segment with fn_max_limit (replaces the study's).
    #[arg(long, value_parser = open_unit_interval)]
    pub p_over_target: Option<f64>,
    /// Target for p_under on every contact segment with fn_min_limit (replaces the study's).
    #[arg(long, value_parser = open_unit_interval)]
    pub p_under_target: Option<f64>,
    /// For segments no infeed can make feasible: the spreads whose needed tolerance is
    /// searched (repeatable: casting, placement, eccentricity; default all three).
    #[arg(long = "spread", value_name = "SPREAD", value_parser = parse_spread)]
    pub spreads: Vec<Spread>,
    /// Skip the tolerance search for segments no infeed can make feasible.
    #[arg(long, conflicts_with = "spreads")]
    pub no_tolerances: bool,
    /// Output folder for tune.parquet, tune_curves.parquet and tuned.toml (default: results/<study name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write the tuned study here: the original file with only the infeed values
    /// changed, each with a comment giving the old value.
    #[arg(long, value_name = "FILE")]
    pub write_study: Option<PathBuf>,
    #[command(flatten)]
    pub engine: EngineArgs,
    #[command(flatten)]
    pub step: StepArgs,
    /// Replace a tune.parquet of another study file or seed in the output folder.
    #[arg(long)]
    pub force: bool,
    /// Instead of the search: the infeed compensation per stage of the
    /// study's [belt_life] (a new belt's nominal removal rate at every
    /// stage), verified at every stage against the program as written;
    /// writes belt_life.parquet. The search's and the verification's
    /// options do not apply and are refused with it.
    #[arg(long, conflicts_with_all = BELT_LIFE_CONFLICTS)]
    pub belt_life: bool,
    /// Run even when the work estimate exceeds 24 h on this machine.
    #[arg(long)]
    pub yes: bool,
    #[command(flatten)]
    pub verdict: VerdictArgs,
}

/// The options of the search and its verification, which `--belt-life`
/// (a compensation per stage, verified at every stage) has no use for.
const BELT_LIFE_CONFLICTS: [&str; 13] = [
    "verify_seed",
    "verify_variants",
    "verify_estimator",
    "segments",
    "max_shift",
    "resolution",
    "max_rounds",
    "p_loss_target",
    "p_over_target",
    "p_under_target",
    "spreads",
    "no_tolerances",
    "write_study",
];

/// The verification run's variants per variant of the search, by default.
const VERIFY_VARIANTS_PER_SEARCH_VARIANT: u64 = 10;

fn parse_spread(text: &str) -> Result<Spread, String> {
    Spread::ALL
        .into_iter()
        .find(|s| s.name() == text)
        .ok_or_else(|| "must be casting, placement or eccentricity".to_string())
}

fn positive_length(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x > 0.0 && x <= 0.01 => Ok(x),
        _ => Err("must be a length in metres, above 0 and at most 0.01 (10 mm)".into()),
    }
}

/// Applies the command line's targets to every segment they can judge (an
/// air move gets `p_over` only: it loses contact by design).
fn override_targets(study: &mut Study, args: &TuneArgs) {
    for s in study.segments.iter_mut() {
        if let Some(t) = args.p_loss_target.filter(|_| s.expect_contact) {
            s.targets.p_loss = Some(t);
        }
        if let Some(t) = args.p_over_target.filter(|_| s.fn_max_limit.is_some()) {
            s.targets.p_over = Some(t);
        }
        if let Some(t) = args.p_under_target.filter(|_| s.fn_min_limit.is_some()) {
            s.targets.p_under = Some(t);
        }
    }
}

/// Engine evaluations a tune's search needs at most, in plain runs of its
/// `--variants` (for the work estimate): about 40 candidates per segment and
/// round, on half the path on average. The two verification runs (the
/// tuned program and the study's own, `--verify-variants` each) come on top.
fn estimated_search_runs(study: &Study, max_rounds: u32) -> u64 {
    let contact = study.segments.iter().filter(|s| s.expect_contact).count() as u64;
    contact.saturating_mul(40).saturating_mul(max_rounds as u64).div_ceil(2)
}

/// The variants a tune integrates at most: its search's runs and the two
/// verification runs (four with a rare-event estimator: the plain runs give
/// the tables' statistics, the estimator's the verdicts).
fn work_variants(study: &Study, options: &TuneOptions) -> u64 {
    let verifications = match options.verify_estimator {
        crate::study::Estimator::Mc => 2,
        _ => 4,
    };
    options
        .variants
        .saturating_mul(estimated_search_runs(study, options.max_rounds))
        .saturating_add(options.verify_variants.saturating_mul(verifications))
}

pub(super) fn tune(args: TuneArgs) -> Result<(), CliError> {
    let mut study = load(&args.study)?;
    if args.belt_life {
        let options = super::belt_life::TuneBeltLife {
            variants: args.variants,
            seed: args.seed,
            out: args.out.clone(),
            force: args.force,
            yes: args.yes,
            verdict: &args.verdict,
            step: &args.step,
            engine: &args.engine,
        };
        return super::belt_life::tune_belt_life(&options, study);
    }
    super::note_plain_estimator(&study, "tune");
    super::note_unjudged_band_target(&study, "tune");
    override_targets(&mut study, &args);
    let segments = super::segment_indices(&study, &args.segments)?;
    if let Some(path) = &args.write_study {
        let same = std::fs::canonicalize(path).ok() == std::fs::canonicalize(&args.study).ok();
        if same {
            return Err(CliError::Usage(format!(
                "--write-study {}: that is the study being tuned; write the tuned study to a new file",
                path.display()
            )));
        }
    }
    let seed = args.seed.unwrap_or(study.seed);
    let options = TuneOptions {
        variants: args.variants,
        seed,
        verify_seed: args.verify_seed.unwrap_or(seed.wrapping_add(1)),
        verify_variants: args
            .verify_variants
            .unwrap_or(args.variants.saturating_mul(VERIFY_VARIANTS_PER_SEARCH_VARIANT)),
        verify_estimator: args.verify_estimator.map_or(crate::study::Estimator::Mc, Into::into),
        segments,
        max_shift: args.max_shift,
        resolution: args.resolution,
        max_rounds: args.max_rounds,
        spreads: match (args.no_tolerances, args.spreads.is_empty()) {
            (true, _) => Vec::new(),
            (false, true) => Spread::ALL.to_vec(),
            (false, false) => args.spreads.clone(),
        },
    };
    if options.verify_seed == options.seed {
        return Err(CliError::Usage(format!(
            "--verify-seed {}: equals the search's seed; the verification run needs variants the search did not see",
            options.verify_seed
        )));
    }
    if options.resolution > options.max_shift {
        return Err(CliError::Usage(format!(
            "--resolution {} is larger than --max-shift {}",
            options.resolution, options.max_shift
        )));
    }
    crate::app::tune::check_tunable(&study, &options).map_err(tune_error)?;
    // Refusals before any work: the results folder too.
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| crate::output::files::default_results_dir(&study.name));
    super::refuse_other_results(&out, crate::output::files::TUNE_FILE, &study, seed, args.force)?;
    // The verification's claims are the finest: the step is chosen for its variant count.
    crate::interrupt::install();
    let plan = PilotPlan {
        seed,
        run_variants: options.verify_variants.max(options.variants),
        design: Design::Mc,
    };
    let study = args.step.apply(study, &args.engine, plan)?;
    let engine = args.engine.engine()?;
    check_work(
        &study,
        engine.as_ref(),
        seed,
        work_variants(&study, &options),
        Some(options.verify_variants.max(options.variants)),
        args.yes,
    )?;
    // Nothing is written before the estimate: the folder and its lock come
    // now, and its check again under the lock.
    let _lock = crate::app::folder::lock_results_folder(&out).map_err(super::durable_error)?;
    super::refuse_other_results(&out, crate::output::files::TUNE_FILE, &study, seed, args.force)?;
    let outcome = crate::app::tune::tune(&study, engine.as_ref(), options).map_err(tune_error)?;
    let files = crate::app::tune::write_results(&study, &outcome, &engine.info(), &out, args.write_study.as_deref())
        .map_err(tune_error)?;
    print!("{}", tune_summary(&study, &outcome));
    println!(
        "wrote {}, {} and {}",
        files.tune.display(),
        files.curves.display(),
        files.tuned_study.display()
    );
    if let Some(p) = &files.written_study {
        println!("wrote the tuned study to {}", p.display());
    }
    println!("grindmc report {} draws the search", out.display());
    match outcome.verdict() {
        _ if !args.verdict.exit().0 => Ok(()),
        Verdict::Pass => Ok(()),
        v => Err(CliError::Targets(v)),
    }
}

fn tune_error(e: TuneError) -> CliError {
    match e {
        TuneError::Study(m) => CliError::Usage(m),
        TuneError::Run(RunError::Engine(EngineError::Interrupted)) => {
            CliError::Interrupted("interrupted: nothing written (a tune is not resumable)".into())
        }
        TuneError::Run(e @ RunError::Engine(_)) => engine_error(e),
        TuneError::Run(e) => runtime(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options(variants: u64, verify_variants: u64, max_rounds: u32) -> TuneOptions {
        TuneOptions {
            variants,
            seed: 1,
            verify_seed: 2,
            verify_variants,
            verify_estimator: crate::study::Estimator::Mc,
            segments: Vec::new(),
            max_shift: 5e-4,
            resolution: 1e-5,
            max_rounds,
            spreads: Vec::new(),
        }
    }

    /// The kitchen spout has 8 contact segments: 160 search runs of 20 variants a
    /// round (8 × 40 candidates on half the path), and two verification runs.
    #[test]
    fn the_work_of_a_tune_counts_its_search_and_both_verification_runs() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/kitchen-spout.toml");
        let study = Study::load(&path).unwrap();
        let contact = study.segments.iter().filter(|s| s.expect_contact).count() as u64;
        assert_eq!(contact, 8);
        assert_eq!(work_variants(&study, &options(20, 1000, 1)), 20 * 160 + 2 * 1000);
        assert_eq!(work_variants(&study, &options(20, 1000, 3)), 20 * 480 + 2 * 1000);
        assert_eq!(
            work_variants(&study, &options(20, 1_000_000_000_000, 1)),
            3200 + 2_000_000_000_000
        );
        assert_eq!(work_variants(&study, &options(u64::MAX, u64::MAX, u32::MAX)), u64::MAX);
        let rare = TuneOptions {
            verify_estimator: crate::study::Estimator::Importance,
            ..options(20, 1000, 1)
        };
        assert_eq!(work_variants(&study, &rare), 20 * 160 + 4 * 1000);
    }
}
