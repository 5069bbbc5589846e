//! Command-line interface: clap definitions, the subcommands, and the mapping
//! of errors to exit codes (0 success, 1 runtime failure, 2 bad input or usage).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand, ValueEnum};

use crate::app::{
    analyse_sensitivity, merge, run_durable, shard_range, simulate, top_drivers, DurableError, ProgressMode, RunError,
    RunOptions, StopReason,
};
use crate::engine::cpu::{CpuEngine, CpuKernel};
use crate::engine::gpu::{list_adapters, pick_adapter, AdapterChoice, GpuEngine};
use crate::engine::{Engine, EngineError, FallbackEngine};
use crate::model;
use crate::output::parquet::PathSegments;
use crate::output::store::WORK_DIR;
use crate::output::table::summary_table;
use crate::study::{Study, StudyError};

/// Exit code of a successful run.
pub const EXIT_OK: u8 = 0;
/// Exit code of a failure while running (I/O, engine).
pub const EXIT_FAILURE: u8 = 1;
/// Exit code of bad input: an invalid study file or bad arguments.
pub const EXIT_INPUT: u8 = 2;
/// Exit code of `--backend gpu` without a usable GPU adapter, or a GPU failure.
pub const EXIT_GPU: u8 = 3;
/// Exit code when more variants failed than `--max-failed-fraction` allows.
pub const EXIT_TOO_MANY_FAILED: u8 = 4;
/// Exit code when the output folder holds another study's results or run.
pub const EXIT_CONFLICT: u8 = 5;
/// Exit code after Ctrl-C or SIGTERM (the run can be resumed).
pub const EXIT_INTERRUPTED: u8 = 130;

fn parse_shard(text: &str) -> Result<(u64, u64), String> {
    let (k, n) = text
        .split_once('/')
        .ok_or_else(|| format!("`{text}`: expected K/N, for example 3/16"))?;
    let k: u64 = k
        .trim()
        .parse()
        .map_err(|_| format!("`{text}`: K must be a whole number"))?;
    let n: u64 = n
        .trim()
        .parse()
        .map_err(|_| format!("`{text}`: N must be a whole number"))?;
    if n == 0 || k >= n {
        return Err(format!("`{text}`: needs N >= 1 and 0 <= K < N (K counts from 0)"));
    }
    Ok((k, n))
}

#[derive(Debug, Parser)]
#[command(name = "grindmc", version, about = "Monte Carlo tolerance analysis of robotic belt grinding paths", long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Backend {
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
    #[arg(long)]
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
        make_engine(self.backend, threads_arg(self.threads)?, self.cpu_kernel)
    }
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a study: sample variants, integrate them, write Parquet results and print a summary.
    Run {
        /// Study file (TOML), for example studies/basin-mixer.toml.
        study: PathBuf,
        /// Number of variants (default: study.variants in the file).
        #[arg(long)]
        variants: Option<u64>,
        /// Random seed (default: study.seed in the file). Variant i depends only on the seed and i.
        #[arg(long)]
        seed: Option<u64>,
        /// Output folder for segments.parquet, variants.parquet and samples.parquet (default: results/<study name>).
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        engine: EngineArgs,
        /// Compute only shard K of N (K from 0), a contiguous share of the variant indices;
        /// `grindmc merge` joins the shards. For Slurm arrays and Kubernetes Indexed Jobs.
        #[arg(long, value_name = "K/N", value_parser = parse_shard, default_value = "0/1")]
        shard: (u64, u64),
        /// Variants per durable batch (default 16384 on the CPU, 131072 on a GPU).
        #[arg(long)]
        batch_size: Option<u64>,
        /// Stop adding batches once the 95 % interval of p_loss of every expect_contact
        /// segment is at most this wide (or --variants is reached).
        #[arg(long, value_name = "W")]
        target_ci: Option<f64>,
        /// Fail (exit code 4, results still written) when a larger share of variants fails numerically.
        #[arg(long, value_name = "F")]
        max_failed_fraction: Option<f64>,
        /// Sampling design (default: study.sampling, else mc): plain Monte Carlo, Latin
        /// hypercube over --variants, or Owen-scrambled Sobol' points.
        #[arg(long, value_enum)]
        sampling: Option<SamplingArg>,
        /// Replace another study's results or unfinished run in the output folder.
        #[arg(long)]
        force: bool,
    },
    /// Merge the result folders of all shards of one run into OUT (same files as a single run).
    Merge {
        /// Output folder.
        out: PathBuf,
        /// Result folders of the shards (`grindmc run --shard K/N --out ...`), in any order.
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// Replace another study's results in OUT.
        #[arg(long)]
        force: bool,
    },
    /// List the GPU adapters wgpu sees and say which one `--backend auto` would pick.
    Devices,
    /// Write the time series (t, segment, x1, x2, xs, p, Fn, Ft) of one variant at every
    /// step end, for comparison with measured signals (f64 CPU engine).
    Trace {
        /// Study file (TOML).
        study: PathBuf,
        /// The variant to trace (its inputs as in `run` with the same seed).
        #[arg(long, conflicts_with = "nominal", required_unless_present = "nominal")]
        variant: Option<u64>,
        /// Trace the nominal variant: every input at its nominal value, phases 0.
        #[arg(long)]
        nominal: bool,
        /// Random seed (default: study.seed).
        #[arg(long)]
        seed: Option<u64>,
        /// Output file; `.csv` writes CSV, anything else Parquet
        /// (default: results/<study name>/trace-<variant|nominal>.parquet).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Write DIR/report.html: one self-contained HTML file (inline SVG, opens offline) with
    /// contact-loss probability and force envelope along the path, fn_min histograms of the
    /// riskiest segments, input drivers, the nominal trace, the sweep's process window and
    /// the run's metadata; prints the summary table.
    Report {
        /// A result folder of `grindmc run` (or `merge`) and/or `grindmc sweep`.
        dir: PathBuf,
        /// Study file for the nominal trace (default: the one named in the results; it must be unchanged).
        #[arg(long)]
        study: Option<PathBuf>,
    },
    /// Run the study at every point of a grid of one or two parameters and write
    /// DIR/sweep.parquet (grid point x segment); `grindmc report DIR` draws the process window.
    Sweep {
        /// Study file (TOML).
        study: PathBuf,
        /// KEY=START:STOP:COUNT with KEY in the study's key syntax, for example
        /// path.wheel_speed=25:35:5 or path.segment[3].duration=0.3:0.6:4 (study units). Once or twice.
        #[arg(long = "param", required = true, value_parser = clap::value_parser!(crate::app::sweep::ParamSpec))]
        params: Vec<crate::app::sweep::ParamSpec>,
        /// Variants per grid point (plain Monte Carlo, the same seed at every point).
        #[arg(long, default_value_t = 1000)]
        variants: u64,
        /// Random seed (default: study.seed).
        #[arg(long)]
        seed: Option<u64>,
        /// The process window keeps p_loss of every contact segment at most this.
        #[arg(long, default_value_t = 0.01)]
        p_loss_target: f64,
        /// Judge the process window on these segments only (by name; repeatable; default: every contact segment).
        #[arg(long = "segment", value_name = "NAME")]
        segments: Vec<String>,
        /// Output folder (default: results/<study name>).
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        engine: EngineArgs,
        /// Replace another study's sweep.parquet in the output folder.
        #[arg(long)]
        force: bool,
    },
    /// Validate a study and print, per segment, the static normal force, the in-contact
    /// natural frequencies, the step-size margin and friction-chatter warnings.
    Check {
        /// Study file (TOML).
        study: PathBuf,
    },
    /// Measure the engine's throughput in variant-steps per second (writes no files).
    Bench {
        /// Study file (TOML).
        #[arg(default_value = "studies/basin-mixer.toml")]
        study: PathBuf,
        /// Number of variants to integrate.
        #[arg(long, default_value_t = 2000)]
        variants: u64,
        /// Worker threads (default: one per core).
        #[arg(long)]
        threads: Option<usize>,
        /// CPU kernel to compare with the scalar one (default: the widest this CPU runs).
        #[arg(long, default_value = "auto")]
        cpu_kernel: CpuKernel,
        /// Engine to measure; `all` measures the CPU engine and, where an adapter exists, the GPU engine in one run.
        #[arg(long, value_enum, default_value = "all")]
        backend: BenchBackend,
    },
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

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BenchBackend {
    All,
    Gpu,
    Cpu,
}

/// Runs the command line and returns the process exit code.
pub fn main() -> ExitCode {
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
            eprintln!("error: {e:#}");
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
    }
}

enum CliError {
    Input(StudyError),
    Usage(String),
    Runtime(anyhow::Error),
    Gpu(String),
    TooManyFailed(String),
    Conflict(String),
    Interrupted(String),
}

/// Maps a batched run's error to its exit code.
fn durable_error(e: DurableError) -> CliError {
    match e {
        DurableError::Run(e) => engine_error(e),
        DurableError::Conflict(m) => CliError::Conflict(m),
        DurableError::Merge(m) => CliError::Usage(m),
        e @ DurableError::Interrupted { .. } => CliError::Interrupted(e.to_string()),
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
    Ok(CpuEngine { threads, kernel })
}

fn threads_arg(threads: Option<usize>) -> Result<Option<usize>, CliError> {
    match threads {
        Some(0) => Err(CliError::Usage("--threads 0: must be at least 1".into())),
        t => Ok(t),
    }
}

fn execute(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Run {
            study,
            variants,
            seed,
            out,
            engine,
            shard,
            batch_size,
            target_ci,
            max_failed_fraction,
            sampling,
            force,
        } => {
            let study = load(&study)?;
            let variants = variants.unwrap_or(study.variants);
            if variants == 0 {
                return Err(CliError::Usage("--variants 0: must be at least 1".into()));
            }
            let (k, n) = shard;
            if target_ci.is_some() && n > 1 {
                return Err(CliError::Usage(
                    "--target-ci cannot be combined with --shard: each shard would stop at a different count".into(),
                ));
            }
            if let Some(w) = target_ci {
                if !(w > 0.0 && w < 1.0) {
                    return Err(CliError::Usage(format!("--target-ci {w}: must lie in (0, 1)")));
                }
            }
            if let Some(f) = max_failed_fraction {
                if !(0.0..=1.0).contains(&f) {
                    return Err(CliError::Usage(format!(
                        "--max-failed-fraction {f}: must lie in [0, 1]"
                    )));
                }
            }
            if batch_size == Some(0) {
                return Err(CliError::Usage("--batch-size 0: must be at least 1".into()));
            }
            let seed = seed.unwrap_or(study.seed);
            let design = sampling.map(crate::study::Design::from).unwrap_or(study.sampling);
            if design == crate::study::Design::Lhs && target_ci.is_some() {
                return Err(CliError::Usage(
                    "--target-ci cannot be combined with Latin hypercube sampling: a stopped LHS is no LHS (use sobol or mc)".into(),
                ));
            }
            let engine = engine.engine()?;
            let batch_size = batch_size.unwrap_or(if engine.info().backend == "cpu" {
                16_384
            } else {
                131_072
            });
            let out = out.unwrap_or_else(|| PathBuf::from("results").join(&study.name));
            let range = shard_range(variants, k, n);
            eprintln!(
                "{}: variants {}..{} of {variants}{}, seed {seed}, {} sampling, {} steps each, batches of {batch_size}, on {}",
                study.name,
                range.start,
                range.end,
                if n > 1 {
                    format!(" (shard {k}/{n})")
                } else {
                    String::new()
                },
                design.name(),
                study.steps_per_variant(),
                engine.info().device
            );
            crate::interrupt::install();
            let progress = if std::io::stderr().is_terminal() {
                ProgressMode::Bar
            } else {
                ProgressMode::Lines
            };
            let opts = RunOptions {
                seed,
                variants,
                shard,
                batch_size,
                target_ci,
                design,
                force,
                progress,
            };
            let report = match run_durable(&study, engine.as_ref(), &out, &opts) {
                Ok(r) => r,
                Err(DurableError::Interrupted { done, total }) => {
                    return Err(CliError::Interrupted(format!(
                        "interrupted after {done} of {total} variants; completed batches are kept in {}: run the same command again to resume",
                        out.join(WORK_DIR).display()
                    )))
                }
                Err(e) => return Err(durable_error(e)),
            };
            let path = PathSegments::of(&study);
            print!("{}", summary_table(&path, &report.stats));
            let sensitivity = analyse_sensitivity(&out, &path).map_err(durable_error)?;
            print!("{}", drivers_text(&path, &sensitivity));
            let failed: u64 = report.failures.values().sum();
            if failed > 0 {
                let list: Vec<String> = report
                    .failures
                    .iter()
                    .map(|((place, why), c)| format!("{c} in {place} ({why})"))
                    .collect();
                println!(
                    "failed variants (excluded from the statistics): {failed}: {}",
                    list.join(", ")
                );
            }
            if report.batches_resumed > 0 {
                println!(
                    "resumed: {} completed batches were found on disk and reused",
                    report.batches_resumed
                );
            }
            let ended = match report.stop {
                StopReason::AllVariants => "every requested variant was integrated".to_string(),
                StopReason::TargetReached => format!(
                    "--target-ci {} reached: every expect_contact segment's interval is at most that wide",
                    target_ci.unwrap_or_default()
                ),
            };
            if target_ci.is_some() {
                println!("stopped because {ended}");
            }
            println!(
                "{} variants, {:.2} s of integration ({:.3e} variant-steps/s) on {}; results in {}",
                report.variants_done,
                report.seconds,
                report.variants_done as f64 * study.steps_per_variant() as f64 / report.seconds.max(1e-9),
                report.device,
                out.display()
            );
            if let Some(limit) = max_failed_fraction {
                let fraction = failed as f64 / report.variants_done.max(1) as f64;
                if fraction > limit {
                    return Err(CliError::TooManyFailed(format!(
                        "{failed} of {} variants failed ({:.3} %), more than --max-failed-fraction {limit}; the results are written",
                        report.variants_done,
                        100.0 * fraction
                    )));
                }
            }
            Ok(())
        }
        Command::Merge { out, shards, force } => {
            let report = merge(&out, &shards, force).map_err(durable_error)?;
            print!("{}", summary_table(&report.path, &report.stats));
            let sensitivity = analyse_sensitivity(&out, &report.path).map_err(durable_error)?;
            print!("{}", drivers_text(&report.path, &sensitivity));
            println!(
                "merged {} shards, {} variants; results in {}",
                report.shards,
                report.variants,
                out.display()
            );
            Ok(())
        }
        Command::Trace {
            study,
            variant,
            nominal,
            seed,
            out,
        } => {
            let study = load(&study)?;
            let seed = seed.unwrap_or(study.seed);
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
            let out = out.unwrap_or_else(|| {
                PathBuf::from("results")
                    .join(&study.name)
                    .join(format!("trace-{label}.parquet"))
            });
            let mut meta = crate::output::parquet::RunMetadata::new(&study, seed, 1, "cpu", "CPU, f64 (trace)", 0.0);
            meta.entries.push(("grindmc.trace".into(), label.clone()));
            crate::output::trace::write_trace(&out, &steps, vm.machine.mu, &meta).map_err(runtime)?;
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
        Command::Check { study } => {
            let study = load(&study)?;
            print!("{}", check_report(&study));
            Ok(())
        }
        Command::Devices => {
            let list = list_adapters();
            if list.is_empty() {
                println!("no GPU adapters found; --backend auto uses the CPU engine, --backend gpu fails");
                return Ok(());
            }
            let hardware = pick_adapter(&list, AdapterChoice::HardwareOnly);
            let any = pick_adapter(&list, AdapterChoice::Any);
            for (k, a) in list.iter().enumerate() {
                let mut marks = Vec::new();
                if Some(k) == hardware {
                    marks.push("auto");
                }
                if Some(k) == any {
                    marks.push("gpu");
                }
                let marks = if marks.is_empty() {
                    String::new()
                } else {
                    format!("  <- --backend {}", marks.join(", "))
                };
                println!("{k}: {}{marks}", a.describe());
            }
            if hardware.is_none() {
                println!("no hardware GPU: --backend auto uses the CPU engine");
            }
            Ok(())
        }
        Command::Report { dir, study } => {
            let report = crate::report::write_report(&dir, study.as_deref()).map_err(|e| match e {
                e @ (crate::report::ReportError::NoResults { .. } | crate::report::ReportError::Content { .. }) => {
                    CliError::Usage(e.to_string())
                }
                e => runtime(e),
            })?;
            for note in &report.notes {
                eprintln!("note: {note}");
            }
            if let Some((path, stats)) = &report.run {
                print!("{}", summary_table(path, stats));
            }
            println!("wrote {}", report.path.display());
            Ok(())
        }
        Command::Sweep {
            study,
            params,
            variants,
            seed,
            p_loss_target,
            segments,
            out,
            engine,
            force,
        } => {
            if params.len() > 2 {
                return Err(CliError::Usage(format!(
                    "--param given {} times: a sweep has one or two parameters",
                    params.len()
                )));
            }
            if variants == 0 {
                return Err(CliError::Usage("--variants 0: must be at least 1".into()));
            }
            if !(0.0..=1.0).contains(&p_loss_target) {
                return Err(CliError::Usage(format!(
                    "--p-loss-target {p_loss_target}: must lie in [0, 1]"
                )));
            }
            let base = load(&study)?;
            for name in &segments {
                if !base.segments.iter().any(|s| &s.name == name) {
                    return Err(CliError::Usage(format!(
                        "--segment {name}: {} has no such segment (segments: {})",
                        study.display(),
                        base.segments
                            .iter()
                            .map(|s| s.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )));
                }
            }
            let out = out.unwrap_or_else(|| PathBuf::from("results").join(&base.name));
            let existing = out.join(crate::app::sweep::SWEEP_FILE);
            if existing.exists() && !force {
                let other = crate::output::parquet::open_reader(&existing)
                    .ok()
                    .and_then(|(meta, _, _)| meta.get("grindmc.study_name").map(str::to_string));
                if other.as_deref() != Some(base.name.as_str()) {
                    return Err(CliError::Conflict(format!(
                        "{} holds a sweep of {}; use another --out or --force",
                        existing.display(),
                        other.map_or("another study".to_string(), |o| format!("study `{o}`"))
                    )));
                }
            }
            let engine = engine.engine()?;
            crate::interrupt::install();
            let result = crate::app::sweep::run_sweep(
                &study,
                &params,
                variants,
                seed,
                p_loss_target,
                &segments,
                engine.as_ref(),
                &out,
                std::io::stderr().is_terminal(),
            )
            .map_err(|e| match e {
                e @ (crate::app::sweep::SweepError::Key { .. } | crate::app::sweep::SweepError::Point { .. }) => {
                    CliError::Usage(e.to_string())
                }
                crate::app::sweep::SweepError::Run(RunError::Engine(EngineError::Interrupted)) => {
                    CliError::Interrupted("interrupted: nothing written (a sweep is not resumable)".into())
                }
                crate::app::sweep::SweepError::Run(e) => engine_error(e),
                e => runtime(e),
            })?;
            let t = &result.table;
            println!(
                "{:>5}  {}  {:>6}  {:>12}  {:<16}  {:>14}",
                "point",
                t.params
                    .iter()
                    .map(|p| format!("{p:>22}"))
                    .collect::<Vec<_>>()
                    .join("  "),
                "window",
                "max p_loss",
                "at segment",
                "p99/limit max"
            );
            for (k, p) in t.points.iter().enumerate() {
                println!(
                    "{k:>5}  {}  {:>6}  {:>12}  {:<16}  {:>14}",
                    p.values
                        .iter()
                        .map(|v| format!("{v:>22}"))
                        .collect::<Vec<_>>()
                        .join("  "),
                    if p.inside { "in" } else { "out" },
                    p.worst_p_loss.map_or("-".into(), |x| format!("{x:.4}")),
                    p.worst_segment.as_deref().unwrap_or("-"),
                    p.worst_force_ratio.map_or("-".into(), |x| format!("{x:.3}"))
                );
            }
            println!(
                "wrote {} (grindmc report {} draws the process window)",
                result.path.display(),
                out.display()
            );
            Ok(())
        }
        Command::Bench {
            study,
            variants,
            threads,
            cpu_kernel,
            backend,
        } => {
            let study = load(&study)?;
            if variants == 0 {
                return Err(CliError::Usage("--variants 0: must be at least 1".into()));
            }
            let threads = threads_arg(threads)?;
            println!("study            {}", study.file.display());
            println!("variants         {variants}");
            println!("steps/variant    {} (warm-up included)", study.steps_per_variant());
            let mut engines: Vec<Box<dyn Engine>> = Vec::new();
            if backend != BenchBackend::Cpu {
                match GpuEngine::new(AdapterChoice::Any) {
                    Ok(gpu) => engines.push(Box::new(gpu)),
                    Err(e) if backend == BenchBackend::Gpu => return Err(CliError::Gpu(e.to_string())),
                    Err(e) => println!("gpu              skipped: {e}"),
                }
            }
            if backend != BenchBackend::Gpu {
                // The scalar kernel as the baseline, then the lane kernel, in one run.
                engines.push(Box::new(cpu_engine(threads, CpuKernel::Scalar)?));
                if cpu_kernel.resolve() != CpuKernel::Scalar {
                    engines.push(Box::new(cpu_engine(threads, cpu_kernel)?));
                }
            }
            let ops = crate::engine::cpu::ops_per_step(&study);
            let flops = ops.flops();
            println!(
                "FLOP per step    {flops} ({} FMA, {} additions, {} multiplications; {} compares, {} selects, {} pow), counted by running one step",
                ops.fma, ops.add, ops.mul, ops.compare, ops.select, ops.pow
            );
            let mut rates = Vec::new();
            for engine in &engines {
                let started = Instant::now();
                let results = simulate(&study, engine.as_ref(), study.seed, variants, false).map_err(engine_error)?;
                let total = started.elapsed().as_secs_f64();
                let rate = results.variant_steps_per_second(&study);
                println!("engine           {}", results.info.device);
                println!("  integration    {:.3} s", results.seconds);
                println!("  throughput     {rate:.4e} variant-steps/s");
                if results.info.backend == "cpu" {
                    println!(
                        "  arithmetic     {:.2} GFLOP/s ({flops} FLOP per step)",
                        rate * flops as f64 * 1e-9
                    );
                }
                println!("  wall time      {total:.3} s (sampling and statistics included)");
                rates.push((results.info.device.clone(), rate));
            }
            if let Some((base, rb)) = rates.iter().find(|(d, _)| d.contains("scalar kernel")) {
                for (d, r) in rates.iter().filter(|(d, _)| d != base) {
                    println!("ratio            {:.2} x the scalar kernel: {d}", r / rb);
                }
            }
            Ok(())
        }
    }
}

/// The top input driver per `expect_contact` segment for `lost` and
/// `fn_min` (largest significant |Spearman ρ|); all of them are in sensitivity.parquet.
pub fn drivers_text(path: &PathSegments, rows: &[crate::stats::sensitivity::Sensitivity]) -> String {
    use std::fmt::Write;
    let mut out = String::from("top input drivers (Spearman rho, significant at 5 %; all in sensitivity.parquet):\n");
    for (j, name) in path.names.iter().enumerate().filter(|(j, _)| path.expect_contact[*j]) {
        let show = |outcome: &str| match top_drivers(rows, outcome, j) {
            Some(r) => format!("{outcome}: {} ({:+.2})", r.input, r.rho.unwrap_or(0.0)),
            None => format!("{outcome}: none significant"),
        };
        let _ = writeln!(out, "  {j:>2} {name}: {}; {}", show("lost"), show("fn_min"));
    }
    out
}

/// The text of `grindmc check`: per segment the static normal force, the
/// in-contact natural frequencies, the step-size margin and chatter warnings.
pub fn check_report(study: &Study) -> String {
    use std::fmt::Write;
    let sample = study.nominal_sample();
    let machine = study.machine(&sample);
    let dt = study.solver.time_step;
    let step = study.step_size();
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{}: valid ({} segments, {} inputs sampled per variant)",
        study.file.display(),
        study.segments.len(),
        study.inputs.len()
    );
    let _ = writeln!(
        out,
        "time step {dt:e} s; omega_max*dt = {:.4} (limit 1, warning above 0.3), set by the {}",
        step.product, step.source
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
    let mut chatter = Vec::new();
    for (j, seg) in study.segments.iter().enumerate() {
        let lin = model::linearise(
            &machine,
            &study.robot(j, &sample),
            &study.geometry(j, &sample),
            study.delta_static(j, &sample).0,
        );
        let freqs: Vec<String> = lin
            .natural_omega
            .iter()
            .map(|w| format!("{:.2}", w / std::f64::consts::TAU))
            .collect();
        let growth = lin.max_growth_rate();
        let seg_omega = lin.natural_omega[2].max(std::f64::consts::TAU * seg.wheel_speed.value(&sample));
        let _ = writeln!(
            out,
            "{:>3}  {:<16} {:>7}  {:>10.3}  {:>26}  {:>10.4}  {:>12.3}",
            j,
            seg.name,
            if seg.expect_contact { "yes" } else { "air" },
            lin.fn_static,
            freqs.join(", "),
            seg_omega * dt,
            growth
        );
        if growth > 1e-9 {
            chatter.push(format!(
                "warning: segment {j} '{}': the in-contact linearised system with friction has an eigenvalue with positive real part ({growth:.3} 1/s): friction-induced chatter is possible",
                seg.name
            ));
        }
        if seg.expect_contact && lin.fn_static == 0.0 {
            chatter.push(format!(
                "warning: segment {j} '{}': expects contact but the nominal static point is out of contact",
                seg.name
            ));
        }
    }
    for w in &chatter {
        let _ = writeln!(out, "{w}");
    }
    out
}
