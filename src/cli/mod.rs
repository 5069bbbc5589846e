//! Command-line interface: clap definitions, the subcommands, and the mapping
//! of errors to exit codes (0 success, 1 runtime failure, 2 bad input or usage).

use crate::stats::verdict::Verdict;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

use crate::app::auto_step::{choose_time_step, PilotPlan};
use crate::app::{DurableError, RunError};
use crate::engine::cpu::{CpuEngine, CpuKernel};
use crate::engine::gpu::{AdapterChoice, GpuEngine};
use crate::engine::{Engine, EngineError, FallbackEngine};
use crate::present::accuracy::choice_line;
use crate::study::{StepRule, Study, StudyError};

mod belt_life;
mod bench;
mod check;
mod compare;
mod devices;
mod merge;
mod rare;
mod report;
mod run;
mod run_args;
mod sweep;
mod trace;
mod tune;

/// Exit code of a successful run.
pub(crate) const EXIT_OK: u8 = 0;
/// Exit code of a failure while running (I/O, engine).
pub(crate) const EXIT_FAILURE: u8 = 1;
/// Exit code of bad input: an invalid study file or bad arguments.
pub(crate) const EXIT_INPUT: u8 = 2;
/// Exit code of `--backend gpu` without a usable GPU adapter, or a GPU failure.
pub(crate) const EXIT_GPU: u8 = 3;
/// Exit code when more variants failed than `--max-failed-fraction` allows.
pub(crate) const EXIT_TOO_MANY_FAILED: u8 = 4;
/// Exit code when the output folder holds another study's results or run,
/// or another grindmc process is writing into it.
pub(crate) const EXIT_CONFLICT: u8 = 5;
/// Exit code when the study has targets and some target fails (its 95 %
/// interval lies above it); the results are written.
pub(crate) const EXIT_TARGET_FAILED: u8 = 6;
/// Exit code when no target fails but some are undecided (more variants
/// needed); the results are written.
pub(crate) const EXIT_TARGET_UNDECIDED: u8 = 7;
/// Exit code after Ctrl-C or SIGTERM (the run can be resumed).
pub(crate) const EXIT_INTERRUPTED: u8 = 130;

#[derive(Debug, Parser)]
#[command(
    name = "grindmc",
    version,
    about = "Monte Carlo tolerance analysis of robotic belt grinding paths",
    long_about = None,
    after_help = "Order of work: `grindmc check STUDY` (is the study what you meant?), then \
`grindmc run STUDY` (the Monte Carlo run, results/<study name>), then `grindmc report DIR` \
(report.html to decide from). Then, as needed: `sweep` (a process window over one or two \
parameters), `tune` (the infeed that meets the targets, the tolerance the foundry must hold), \
`compare` (two runs: did the change help?), `trace` (one variant's time series)."
)]
pub(crate) struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub(crate) enum Backend {
    /// A hardware GPU (discrete or integrated) if there is one, else the CPU;
    /// the CPU finishes the run if the GPU fails mid-way.
    Auto,
    /// The f32 GPU engine on any adapter, software ones (lavapipe) included; fails if there is none.
    Gpu,
    /// The f64 CPU engine (rayon over variants).
    Cpu,
}

/// Which engine integrates the variants (`run` and `sweep`).
#[derive(Debug, clap::Args)]
pub struct EngineArgs {
    /// Worker threads of the CPU engine (default: one per core). Results do not depend on it.
    #[arg(long, value_parser = at_least_one::<usize>)]
    threads: Option<usize>,
    /// CPU engine kernel: auto (the widest this CPU runs), scalar, portable (4 lanes),
    /// avx2 (8 lanes), avx512 (16 lanes). Results do not depend on it.
    #[arg(long, default_value = "auto")]
    cpu_kernel: CpuKernel,
    /// Engine that integrates the variants.
    #[arg(long, value_enum, default_value = "auto")]
    backend: Backend,
}

impl EngineArgs {
    fn engine(&self) -> Result<Box<dyn Engine>, CliError> {
        make_engine(self.backend, self.threads, self.cpu_kernel)
    }
}

/// `--time-step` and `--accuracy` (`run`, `sweep`, `tune`, `bench`).
#[derive(Debug, clap::Args)]
pub struct StepArgs {
    /// Time step: SECONDS, or `auto` (the largest step whose estimated discretisation
    /// error of every reported statistic is at most --accuracy times its Monte Carlo
    /// half-width, chosen by a pilot run). Default: the study's solver.time_step.
    #[arg(long, value_name = "auto|SECONDS", value_parser = parse_time_step)]
    time_step: Option<TimeStepArg>,
    /// With `auto`: the largest discretisation error as a share of the 95 % half-width
    /// (default: the study's solver.accuracy, else 0.1).
    #[arg(long, value_name = "A", value_parser = open_unit_interval_inclusive)]
    accuracy: Option<f64>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum TimeStepArg {
    Auto,
    Seconds(f64),
}

fn parse_time_step(text: &str) -> Result<TimeStepArg, String> {
    if text == "auto" {
        return Ok(TimeStepArg::Auto);
    }
    match text.parse::<f64>() {
        Ok(dt) if dt > 0.0 && dt.is_finite() => Ok(TimeStepArg::Seconds(dt)),
        _ => Err(format!(
            "`{text}`: expected `auto` or a time step in seconds > 0, e.g. 2.5e-4"
        )),
    }
}

fn open_unit_interval_inclusive(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x > 0.0 && x <= 1.0 => Ok(x),
        _ => Err(format!("`{text}`: expected a number in (0, 1]")),
    }
}

impl StepArgs {
    /// `study` with `--time-step` applied and, where its step is `auto`,
    /// the step the pilot chooses for `plan` (one line on stderr about it).
    fn apply(&self, study: Study, engine: &EngineArgs, plan: PilotPlan) -> Result<Study, CliError> {
        self.apply_with(study, engine.threads, engine.cpu_kernel, plan)
    }

    /// [`StepArgs::apply`] with the pilot's CPU threads and kernel.
    fn apply_with(
        &self,
        study: Study,
        threads: Option<usize>,
        kernel: CpuKernel,
        plan: PilotPlan,
    ) -> Result<Study, CliError> {
        let study = match (self.time_step, self.accuracy) {
            (Some(TimeStepArg::Seconds(dt)), None) => study.with_fixed_time_step(dt)?,
            (Some(TimeStepArg::Seconds(_)), Some(_)) => {
                return Err(CliError::Usage("--accuracy applies only with --time-step auto".into()))
            }
            (Some(TimeStepArg::Auto), accuracy) => study.with_auto_time_step(accuracy)?,
            (None, Some(a)) => match study.solver.step_rule {
                StepRule::Auto { .. } => study.with_auto_time_step(Some(a))?,
                StepRule::Fixed => {
                    return Err(CliError::Usage(format!(
                        "--accuracy applies only with a time step `auto`: {} sets solver.time_step = {:e} s (add --time-step auto)",
                        study.file.display(),
                        study.solver.time_step
                    )))
                }
            },
            (None, None) => study,
        };
        for warning in &study.warnings {
            if warning.contains(crate::study::STEP_WARNING_MARK) && self.time_step.is_some() {
                eprintln!("warning: {warning}");
            }
        }
        choose_step(study, threads, kernel, plan)
    }
}

/// The study at the step its `auto` pilot chooses for `plan`, the choice on stderr.
fn choose_step(study: Study, threads: Option<usize>, kernel: CpuKernel, plan: PilotPlan) -> Result<Study, CliError> {
    if !matches!(study.solver.step_rule, StepRule::Auto { chosen: None, .. }) {
        return Ok(study);
    }
    let cpu = cpu_engine(threads, kernel)?;
    say_pilot_cost(&study, &cpu, &plan, true)?;
    let (chosen, _) = choose_time_step(&study, &cpu, &plan).map_err(|e| match e {
        RunError::Engine(EngineError::Interrupted) => {
            CliError::Interrupted("interrupted during the time-step pilot: nothing written".into())
        }
        RunError::Study(e) => CliError::Input(e),
        e => engine_error(e),
    })?;
    if let Some(line) = choice_line(&chosen) {
        eprintln!("{line}");
    }
    Ok(chosen)
}

/// Pilots above this many seconds (at their worst) are announced before
/// they run, with their bound: a pilot is otherwise silent.
const ANNOUNCED_PILOT_SECONDS: f64 = 10.0;

/// Says on stderr, before a long pilot runs, the most it can take on this
/// machine (measured on the ladder's top step), and, where a run follows
/// it (`then_runs`; not after `check --accuracy`), when that run will need
/// `--yes`; refuses a pilot beyond [`crate::app::estimate::MAX_HOURS`] at
/// its worst.
fn say_pilot_cost(study: &Study, cpu: &CpuEngine, plan: &PilotPlan, then_runs: bool) -> Result<(), CliError> {
    let worst = crate::app::auto_step::pilot_worst_case(study, plan);
    let top = study.at_time_step(study.auto_top()?)?;
    let rate = crate::app::estimate::estimate_work(&top, cpu, plan.seed, plan.pilot_variants())
        .map_err(|e| match e {
            RunError::Engine(EngineError::Interrupted) => {
                CliError::Interrupted("interrupted before the time-step pilot: nothing written".into())
            }
            e => engine_error(e),
        })?
        .rate;
    let seconds = worst / rate.max(1e-9);
    let StepRule::Auto { accuracy, .. } = study.solver.step_rule else {
        return Ok(());
    };
    let bound = format!(
        "the time-step pilot takes at most {} on this machine ({:.3e} variant-steps, when no step of the ladder meets accuracy {} sooner)",
        crate::app::format_duration(seconds),
        worst,
        crate::study::format_number(accuracy)
    );
    if seconds > crate::app::estimate::MAX_HOURS * 3600.0 {
        return Err(CliError::Usage(format!(
            "{}: {bound}: more than {} h; use a larger --accuracy or a fixed --time-step",
            study.file.display(),
            crate::app::estimate::MAX_HOURS
        )));
    }
    // The run after it integrates at the top step or a finer one: at least this.
    let run_at_least = plan.run_variants as f64 * top.steps_per_variant() as f64 / rate.max(1e-9);
    let run_note = if then_runs && run_at_least > crate::app::estimate::MAX_HOURS * 3600.0 {
        format!(
            "; the run after it needs at least {} (at the coarsest step), more than {} h: it will need --yes",
            crate::app::format_duration(run_at_least),
            crate::app::estimate::MAX_HOURS
        )
    } else {
        String::new()
    };
    if seconds > ANNOUNCED_PILOT_SECONDS || !run_note.is_empty() {
        eprintln!("note: {bound}{run_note}; Ctrl-C stops it");
    }
    Ok(())
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Validate a study and print, per segment, the static normal force, the in-contact
    /// natural frequencies, the step-size margin and friction-chatter warnings.
    Check(check::CheckArgs),
    /// Run a study: sample variants, integrate them, write Parquet results and print a summary.
    Run(run_args::RunArgs),
    /// Write DIR/report.html: one self-contained HTML file (inline SVG, opens offline) with
    /// contact-loss probability and force envelope along the path, fn_min histograms of the
    /// riskiest segments, input drivers, the nominal trace, the sweep's process window and
    /// the run's metadata; prints the summary table.
    Report(report::ReportArgs),
    /// Run the study at every point of a grid of one or two parameters and write
    /// DIR/sweep.parquet (grid point x segment); `grindmc report DIR` draws the process window.
    Sweep(sweep::SweepArgs),
    /// Find the infeed shift per contact segment that meets the study's targets with the
    /// largest margin (common random numbers, bisection per segment, rounds until stable),
    /// the tolerance an infeasible segment needs, and verify the tuned program with another
    /// seed; writes tune.parquet, tune_curves.parquet and tuned.toml.
    Tune(tune::TuneArgs),
    /// Compare two runs (e.g. yesterday's program and today's): per segment and for the part,
    /// both estimates, the difference B − A with its 95 % interval and whether it is
    /// significant; writes compare.parquet and compare.html.
    Compare(compare::CompareArgs),
    /// Write the time series (t, segment, x1, x2, xs, p, Fn, Ft) of one variant at every
    /// step end, for comparison with measured signals (f64 CPU engine).
    Trace(trace::TraceArgs),
    /// Merge the result folders of all shards of one run into OUT (same files as a single run).
    Merge(merge::MergeArgs),
    /// Measure the engine's throughput in variant-steps per second (writes no files).
    Bench(bench::BenchArgs),
    /// List the GPU adapters wgpu sees and say which one `--backend auto` would pick.
    Devices,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SamplingArg {
    Mc,
    Lhs,
    Sobol,
}

impl From<SamplingArg> for crate::study::Design {
    fn from(s: SamplingArg) -> Self {
        match s {
            SamplingArg::Mc => crate::study::Design::Mc,
            SamplingArg::Lhs => crate::study::Design::Lhs,
            SamplingArg::Sobol => crate::study::Design::Sobol,
        }
    }
}

/// `run --estimator`: how the shares are estimated (docs/model.md §15).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum EstimatorArg {
    /// Plain Monte Carlo: counts with Wilson intervals, durable batches.
    Mc,
    /// Importance sampling from a cross-entropy mixture proposal.
    Importance,
    /// Subset simulation (modified Metropolis, p0 = 0.1).
    Subset,
}

impl From<EstimatorArg> for crate::study::Estimator {
    fn from(e: EstimatorArg) -> Self {
        match e {
            EstimatorArg::Mc => crate::study::Estimator::Mc,
            EstimatorArg::Importance => crate::study::Estimator::Importance,
            EstimatorArg::Subset => crate::study::Estimator::Subset,
        }
    }
}

/// `run --keep` and `merge --keep`: which variants' rows `variants.parquet` holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum KeepArg {
    /// Every variant's rows.
    All,
    /// Only variants that lost contact on a contact segment, left a force
    /// window or failed (all their segments).
    Flagged,
    /// No rows: the statistics files only.
    None,
}

impl From<KeepArg> for crate::output::description::VariantRows {
    fn from(k: KeepArg) -> Self {
        use crate::output::description::VariantRows;
        match k {
            KeepArg::All => VariantRows::All,
            KeepArg::Flagged => VariantRows::Flagged,
            KeepArg::None => VariantRows::None,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BenchBackend {
    All,
    Gpu,
    Cpu,
}

/// Runs the command line and returns the process exit code.
pub fn main() -> ExitCode {
    crate::engine::gpu::quiet_vulkan_without_runtime_dir();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { EXIT_INPUT } else { EXIT_OK });
        }
    };
    match execute(cli) {
        Ok(()) => ExitCode::from(EXIT_OK),
        Err(CliError::Input(e)) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_INPUT)
        }
        Err(CliError::Usage(message)) => {
            eprintln!("error: {message}");
            ExitCode::from(EXIT_INPUT)
        }
        Err(CliError::Runtime(e)) => {
            eprintln!("error: {}", error_chain(&e));
            ExitCode::from(EXIT_FAILURE)
        }
        Err(CliError::Gpu(e)) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_GPU)
        }
        Err(CliError::TooManyFailed(e)) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_TOO_MANY_FAILED)
        }
        Err(CliError::Conflict(e)) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_CONFLICT)
        }
        Err(CliError::Interrupted(e)) => {
            eprintln!("{e}");
            ExitCode::from(EXIT_INTERRUPTED)
        }
        Err(CliError::Targets(verdict)) => ExitCode::from(match verdict {
            Verdict::Fail => EXIT_TARGET_FAILED,
            Verdict::Undecided => EXIT_TARGET_UNDECIDED,
            Verdict::Pass => EXIT_OK,
        }),
    }
}

/// The error and its causes, each cause once: most messages already name
/// their source ("PATH: Read-only file system"), which is then not repeated.
fn error_chain(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let cause = cause.to_string();
        if !text.contains(&cause) {
            text.push_str(": ");
            text.push_str(&cause);
        }
    }
    text
}

enum CliError {
    Input(StudyError),
    Usage(String),
    Runtime(anyhow::Error),
    Gpu(String),
    TooManyFailed(String),
    Conflict(String),
    Interrupted(String),
    /// The run finished and some target failed or is undecided; the summary said which.
    Targets(Verdict),
}

/// Exit 130 when an interrupt came after the last safe point of `run` or
/// `merge`: every phase answers a signal the same way, though here the
/// results in `out` were already complete (a re-run gives their verdict).
fn interrupted_after_publishing(out: &std::path::Path) -> Result<(), CliError> {
    if crate::interrupt::requested() {
        return Err(CliError::Interrupted(format!(
            "interrupted as the results were published: those in {} are complete and verified; run the same command again for their verdict and exit status",
            out.display()
        )));
    }
    Ok(())
}

/// Maps a batched run's error to its exit code.
fn durable_error(e: DurableError) -> CliError {
    match e {
        DurableError::Run(e) => engine_error(e),
        e @ (DurableError::Conflict { .. } | DurableError::Locked { .. }) => CliError::Conflict(e.to_string()),
        e @ (DurableError::BadFolder { .. } | DurableError::Unverified(_) | DurableError::NotShards { .. }) => {
            CliError::Usage(e.to_string())
        }
        e @ DurableError::CorruptResults { .. } => runtime(anyhow::anyhow!(e.to_string())),
        e @ (DurableError::Interrupted { .. } | DurableError::InterruptedAssembly) => {
            CliError::Interrupted(e.to_string())
        }
        DurableError::AlreadyComplete(d) => {
            CliError::Conflict(format!("the folder already holds these results ({})", d.identity()))
        }
    }
}

/// Maps an engine error: GPU failures get their own exit code.
fn engine_error(e: RunError) -> CliError {
    match e {
        RunError::Engine(
            e @ (EngineError::NoAdapter(_) | EngineError::Device { .. } | EngineError::Unsupported(_)),
        ) => CliError::Gpu(e.to_string()),
        e => runtime(e),
    }
}

/// The engine for `--backend`.
fn make_engine(backend: Backend, threads: Option<usize>, kernel: CpuKernel) -> Result<Box<dyn Engine>, CliError> {
    let cpu = cpu_engine(threads, kernel)?;
    match backend {
        Backend::Cpu => Ok(Box::new(cpu)),
        Backend::Gpu => match GpuEngine::new(AdapterChoice::Any) {
            Ok(gpu) => Ok(Box::new(gpu)),
            Err(e) => Err(CliError::Gpu(format!("--backend gpu: {e}"))),
        },
        Backend::Auto => match GpuEngine::new(AdapterChoice::HardwareOnly) {
            Ok(gpu) => Ok(Box::new(FallbackEngine::new(gpu, cpu))),
            Err(e) => {
                eprintln!("note: {e}; using the CPU engine (--backend gpu accepts software adapters)");
                Ok(Box::new(cpu))
            }
        },
    }
}

impl From<StudyError> for CliError {
    fn from(e: StudyError) -> Self {
        CliError::Input(e)
    }
}

fn runtime(e: impl Into<anyhow::Error>) -> CliError {
    CliError::Runtime(e.into())
}

/// Prints the work estimate of `variants` variants of `study` (the work's
/// whole count) and refuses (bad input) a run above the limits of
/// [`crate::app::estimate`] unless `yes`. `in_memory`, for work held in
/// memory (sweep, tune, rare-event runs: no batches, no assembly), is the
/// variants of its largest single run, refused before anything runs where
/// they do not fit.
fn check_work(
    study: &Study,
    engine: &dyn Engine,
    seed: u64,
    variants: u64,
    in_memory: Option<u64>,
    yes: bool,
) -> Result<crate::app::estimate::WorkEstimate, CliError> {
    if let Some(largest) = in_memory {
        check_run_memory(study, largest)?;
    }
    let estimate = crate::app::estimate::estimate_work(study, engine, seed, variants).map_err(|e| match e {
        RunError::Engine(EngineError::Interrupted) => {
            CliError::Interrupted("interrupted during the work estimate: nothing written".into())
        }
        e => engine_error(e),
    })?;
    let estimate = if in_memory.is_some() {
        estimate.in_memory()
    } else {
        estimate
    };
    eprintln!("{}", estimate.describe());
    check_assembly_memory(study, &estimate)?;
    match estimate.excess() {
        Some(why) if !yes => Err(CliError::Usage(format!(
            "this run needs {why}: pass --yes to start it anyway, or use fewer --variants, a larger solver.time_step or --shard"
        ))),
        _ => Ok(estimate),
    }
}

/// Refuses (bad input, `--yes` or not: the allocation would abort the
/// process) a run of `variants` variants held in memory whole that does not
/// fit in this machine's available memory.
fn check_run_memory(study: &Study, variants: u64) -> Result<(), CliError> {
    use crate::app::estimate::{beyond_memory, bytes_text, run_memory};
    let needed = run_memory(study, variants);
    let Some(available) = beyond_memory(needed) else {
        return Ok(());
    };
    Err(CliError::Usage(format!(
        "{}: a run of {} variants in memory (its samples and outcomes for {} segments) holds about {}, more than half the {} this machine has available; use fewer variants",
        study.file.display(),
        crate::numbers::count(variants),
        study.segments.len(),
        bytes_text(needed),
        bytes_text(available),
    )))
}

/// Refuses (bad input, `--yes` or not: the allocation would abort the
/// process at the end of the run) a run whose assembly does not fit in
/// this machine's available memory.
fn check_assembly_memory(study: &Study, estimate: &crate::app::estimate::WorkEstimate) -> Result<(), CliError> {
    use crate::app::estimate::{beyond_memory, bytes_text};
    let needed = estimate.assembly.bytes;
    let Some(available) = beyond_memory(needed) else {
        return Ok(());
    };
    Err(CliError::Usage(format!(
        "{}: assembling the results of {} variants holds about {} of memory (the sensitivity of {} inputs for {} segments), more than half the {} this machine has available; set GRINDMC_SENSITIVITY_VARIANTS to fewer variants (docs/overnight.md), or run it on a machine with more memory",
        study.file.display(),
        crate::numbers::count(estimate.variants),
        bytes_text(needed),
        study.inputs.len(),
        study.segments.len(),
        bytes_text(available),
    )))
}

/// The indices of the segments named by `--segment` (`sweep`, `tune`); an
/// unknown name is refused with the list of the study's segments.
fn segment_indices(study: &Study, names: &[String]) -> Result<Vec<usize>, CliError> {
    names
        .iter()
        .map(|name| {
            study.segments.iter().position(|s| &s.name == name).ok_or_else(|| {
                CliError::Usage(format!(
                    "--segment {name}: {} has no such segment (segments: {})",
                    study.file.display(),
                    study
                        .segments
                        .iter()
                        .map(|s| s.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })
        })
        .collect()
}

fn load(path: &std::path::Path) -> Result<Study, CliError> {
    let study = Study::load(path)?;
    for warning in &study.warnings {
        eprintln!("warning: {warning}");
    }
    Ok(study)
}

/// The CPU engine, refusing a kernel this CPU cannot run.
fn cpu_engine(threads: Option<usize>, kernel: CpuKernel) -> Result<CpuEngine, CliError> {
    if !kernel.available() {
        return Err(CliError::Usage(format!(
            "--cpu-kernel {}: this CPU cannot run it (available: {})",
            kernel.name(),
            CpuKernel::ALL
                .iter()
                .filter(|k| k.available())
                .map(|k| k.name())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    Ok(CpuEngine {
        threads: threads.map(capped_threads),
        kernel,
    })
}

/// At most [`THREADS_PER_CORE`] threads per core: more only add scheduling
/// and memory, never speed.
const THREADS_PER_CORE: usize = 4;

fn capped_threads(requested: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let cap = THREADS_PER_CORE * cores;
    if requested > cap {
        eprintln!("note: --threads {requested}: using {cap} ({THREADS_PER_CORE} per core on this machine's {cores}); more threads would not run faster");
        cap
    } else {
        requested
    }
}

/// clap value parser: a whole number of at least 1.
fn at_least_one<T: std::str::FromStr + Default + PartialEq>(text: &str) -> Result<T, String> {
    let whole = "must be a whole number of at least 1 (1000000, 1_000_000 and 1e6 are the same)";
    let digits = whole_number_text(text).ok_or(whole)?;
    match digits.parse::<T>() {
        Ok(n) if n == T::default() => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        // Digits that do not parse are too many for the option's type.
        Err(_) if digits.bytes().all(|b| b.is_ascii_digit()) => Err(format!(
            "is too large: at most {} (of the option's {}-bit range)",
            u64_max_of::<T>(),
            8 * std::mem::size_of::<T>()
        )),
        Err(_) => Err(whole.into()),
    }
}

/// The largest value of an unsigned integer type of `T`'s size.
fn u64_max_of<T>() -> u64 {
    match std::mem::size_of::<T>() {
        n @ 1..=7 => (1u64 << (8 * n)) - 1,
        _ => u64::MAX,
    }
}

/// A count as people write it, as plain digits: `1_000_000` without its
/// separators (each between digits), `1e6` or `2.5e5` where the value is a
/// whole number that f64 holds exactly (up to 2^53); `None` for anything
/// else (`1.5`, `1e-3`, `1__0`, `_1`).
fn whole_number_text(text: &str) -> Option<String> {
    let text = text.trim();
    let bytes = text.as_bytes();
    let separators_between_digits = bytes.iter().enumerate().all(|(k, &b)| {
        b != b'_' || (k > 0 && k + 1 < bytes.len() && bytes[k - 1].is_ascii_digit() && bytes[k + 1].is_ascii_digit())
    });
    if !separators_between_digits {
        return None;
    }
    let digits = text.replace('_', "");
    if !digits.contains(['e', 'E']) {
        return Some(digits);
    }
    let x: f64 = digits.parse().ok()?;
    let exact = x.is_finite() && x >= 0.0 && x.fract() == 0.0 && x <= 2f64.powi(53);
    exact.then(|| format!("{x:.0}"))
}

/// clap value parser: a number in [0, 1].
fn unit_interval(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if (0.0..=1.0).contains(&x) => Ok(x),
        _ => Err("must be a number in [0, 1]".into()),
    }
}

/// clap value parser: a number strictly between 0 and 1.
fn open_unit_interval(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x > 0.0 && x < 1.0 => Ok(x),
        _ => Err("must be a number strictly between 0 and 1".into()),
    }
}

fn execute(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Run(args) => run::run(args),
        Command::Merge(args) => merge::merge(args),
        Command::Devices => devices::devices(),
        Command::Trace(args) => trace::trace(args),
        Command::Report(args) => report::report(args),
        Command::Compare(args) => compare::compare(args),
        Command::Sweep(args) => sweep::sweep(args),
        Command::Check(args) => check::check(args),
        Command::Bench(args) => bench::bench(args),
        Command::Tune(args) => tune::tune(args),
    }
}

/// Exit 6 when a target fails, 7 when none fails but some are undecided.
fn check_targets(judgements: &[crate::present::summary::Judgement], verdict_exit: VerdictExit) -> Result<(), CliError> {
    if !verdict_exit.0 {
        return Ok(());
    }
    match crate::present::summary::overall(judgements) {
        Some(v @ (Verdict::Fail | Verdict::Undecided)) => Err(CliError::Targets(v)),
        _ => Ok(()),
    }
}

/// Refuses, unless `force`, an output folder whose `file` holds another
/// study's or seed's results: the commands check it before any work, and
/// again under the folder's lock.
fn refuse_other_results(
    out: &std::path::Path,
    file: &str,
    study: &Study,
    seed: u64,
    force: bool,
) -> Result<(), CliError> {
    if force {
        return Ok(());
    }
    crate::app::folder::check_results_folder(out, file, crate::app::folder::ResultsIdentity::of(study, seed))
        .map_err(durable_error)
}

/// Whether a command's exit code carries its verdict (6 fail, 7 undecided)
/// or only whether the computation succeeded (`--no-verdict-exit`).
#[derive(Clone, Copy, Debug)]
pub(crate) struct VerdictExit(pub bool);

/// `--no-verdict-exit`, shared by the commands that judge targets.
#[derive(Debug, clap::Args)]
pub struct VerdictArgs {
    /// Exit 0 whenever the computation succeeded, whatever the verdict
    /// (the verdict is still printed and written): for scripts and
    /// schedulers that treat any other exit code as a failed job.
    #[arg(long)]
    pub no_verdict_exit: bool,
}

impl VerdictArgs {
    fn exit(&self) -> VerdictExit {
        VerdictExit(!self.no_verdict_exit)
    }
}

/// Says on stderr that `command` estimates by plain Monte Carlo when the
/// study asks for a rare-event estimator (which only `run` uses so far).
fn note_plain_estimator(study: &Study, command: &str) {
    if study.estimator != crate::study::Estimator::Mc {
        eprintln!(
            "note: {}: study.estimator = \"{}\" applies to `grindmc run`; {command} estimates every share by plain Monte Carlo",
            study.file.display(),
            study.estimator.name()
        );
    }
}

/// Says that `command` does not judge `targets.part_band` (the part's
/// share out of the finished surface's band is judged by `run`, `merge`,
/// `report` and `--belt-life`; `p_scrap` counts the band everywhere).
fn note_unjudged_band_target(study: &Study, command: &str) {
    if let Some(t) = study.part_band_target {
        eprintln!(
            "note: {}: targets.part_band = {t} is not judged by {command}; its p_scrap counts the finished surface's band (run judges the target itself)",
            study.file.display()
        );
    }
}

/// Exit code 4 when `failed` of `done` variants is more than `limit` allows.
fn check_failed_count(failed: u64, done: u64, limit: f64) -> Result<(), CliError> {
    let fraction = failed as f64 / done.max(1) as f64;
    if fraction > limit {
        return Err(CliError::TooManyFailed(format!(
            "{failed} of {done} variants failed ({:.3} %), more than --max-failed-fraction {limit}; the results are written",
            100.0 * fraction
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{at_least_one, open_unit_interval, unit_interval};

    #[test]
    fn counts_must_be_whole_and_positive() {
        assert_eq!(at_least_one::<u64>("1"), Ok(1));
        assert_eq!(at_least_one::<u64>("262144"), Ok(262_144));
        let too_large = at_least_one::<u64>("18446744073709551616").unwrap_err();
        assert!(
            too_large.contains("too large: at most 18446744073709551615"),
            "{too_large}"
        );
        let too_large = at_least_one::<u32>("4294967296").unwrap_err();
        assert!(too_large.contains("at most 4294967295"), "{too_large}");
        assert_eq!(at_least_one::<u32>("4294967295"), Ok(u32::MAX));
        assert!(at_least_one::<u64>("0").is_err());
        assert!(at_least_one::<u64>("-3").is_err());
        assert!(at_least_one::<u64>("2.5").is_err());
        assert_eq!(at_least_one::<usize>("2"), Ok(2));
        assert!(at_least_one::<usize>("0").is_err());
        // As people write large counts: separators and powers of ten.
        assert_eq!(at_least_one::<u64>("1e6"), Ok(1_000_000));
        assert_eq!(at_least_one::<u64>("1E6"), Ok(1_000_000));
        assert_eq!(at_least_one::<u64>("2.5e5"), Ok(250_000));
        assert_eq!(at_least_one::<u64>("1_000_000"), Ok(1_000_000));
        assert_eq!(at_least_one::<u64>("1e8"), Ok(100_000_000));
        assert_eq!(at_least_one::<u64>("9007199254740992"), Ok(1 << 53));
        for bad in [
            "1.5e0", "1e-3", "2.5", "1__000", "_1", "1_", "1e400", "0e0", "-1e3", "1e", "e6", "1e16.5",
        ] {
            assert!(at_least_one::<u64>(bad).is_err(), "{bad}");
        }
        // Past 2^53 a power of ten is no longer an exact count.
        assert!(at_least_one::<u64>("1e17").is_err());
    }

    #[test]
    fn an_error_names_each_cause_once() {
        let io = std::io::Error::new(
            std::io::ErrorKind::ReadOnlyFilesystem,
            "Read-only file system (os error 30)",
        );
        let repeated = anyhow::Error::new(io).context("/r/segments.parquet: Read-only file system (os error 30)");
        assert_eq!(
            super::error_chain(&repeated),
            "/r/segments.parquet: Read-only file system (os error 30)"
        );
        let io = std::io::Error::other("disk quota exceeded");
        let separate = anyhow::Error::new(io).context("cannot write the batch");
        assert_eq!(
            super::error_chain(&separate),
            "cannot write the batch: disk quota exceeded"
        );
    }

    #[test]
    fn thread_counts_are_capped_at_a_multiple_of_the_cores() {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        assert_eq!(super::capped_threads(1), 1);
        assert_eq!(super::capped_threads(10_000), super::THREADS_PER_CORE * cores);
    }

    #[test]
    fn shares_lie_in_their_intervals() {
        assert_eq!(unit_interval("0"), Ok(0.0));
        assert_eq!(unit_interval("1"), Ok(1.0));
        assert!(unit_interval("1.0001").is_err());
        assert!(unit_interval("nan").is_err());
        assert!(open_unit_interval("0").is_err());
        assert!(open_unit_interval("1").is_err());
        assert_eq!(open_unit_interval("0.05"), Ok(0.05));
        assert!(open_unit_interval("NaN").is_err());
    }
}
