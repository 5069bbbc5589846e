//! Command-line interface: clap definitions, the subcommands, and the mapping
//! of errors to exit codes (0 success, 1 runtime failure, 2 bad input or usage).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand, ValueEnum};

use crate::engine::cpu::CpuEngine;
use crate::engine::gpu::{list_adapters, pick_adapter, AdapterChoice, GpuEngine};
use crate::engine::{Engine, EngineError, FallbackEngine};
use crate::model;
use crate::output::table::summary_table;
use crate::run::{simulate, write_results, RunError};
use crate::study::{Study, StudyError};

/// Exit code of a successful run.
pub const EXIT_OK: u8 = 0;
/// Exit code of a failure while running (I/O, engine).
pub const EXIT_FAILURE: u8 = 1;
/// Exit code of bad input: an invalid study file or bad arguments.
pub const EXIT_INPUT: u8 = 2;
/// Exit code of `--backend gpu` without a usable GPU adapter, or a GPU failure.
pub const EXIT_GPU: u8 = 3;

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
        /// Worker threads of the CPU engine (default: one per core). Results do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// Engine that integrates the variants.
        #[arg(long, value_enum, default_value = "auto")]
        backend: Backend,
    },
    /// List the GPU adapters wgpu sees and say which one `--backend auto` would pick.
    Devices,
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
        /// Engine to measure; `all` measures the CPU engine and, where an adapter exists, the GPU engine in one run.
        #[arg(long, value_enum, default_value = "all")]
        backend: BenchBackend,
    },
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
    }
}

enum CliError {
    Input(StudyError),
    Usage(String),
    Runtime(anyhow::Error),
    Gpu(String),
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
fn make_engine(backend: Backend, threads: Option<usize>) -> Result<Box<dyn Engine>, CliError> {
    let cpu = CpuEngine { threads };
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
            threads,
            backend,
        } => {
            let study = load(&study)?;
            let variants = variants.unwrap_or(study.variants);
            if variants == 0 {
                return Err(CliError::Usage("--variants 0: must be at least 1".into()));
            }
            let seed = seed.unwrap_or(study.seed);
            let engine = make_engine(backend, threads_arg(threads)?)?;
            let out = out.unwrap_or_else(|| PathBuf::from("results").join(&study.name));
            let info = engine.info();
            eprintln!(
                "{}: {} variants, seed {}, {} steps each, on {}",
                study.name,
                variants,
                seed,
                study.steps_per_variant(),
                info.device
            );
            let results = simulate(&study, engine.as_ref(), seed, variants, std::io::stderr().is_terminal())
                .map_err(engine_error)?;
            write_results(&study, &results, &out).map_err(runtime)?;
            print!("{}", summary_table(&study, &results.stats));
            let failures = results.failures();
            if !failures.is_empty() {
                let list: Vec<String> = failures.iter().map(|(r, n)| format!("{n} {r}")).collect();
                println!("failed variants (excluded from the statistics): {}", list.join(", "));
            }
            println!(
                "{} variants in {:.2} s ({:.3e} variant-steps/s) on {}; results in {}",
                variants,
                results.seconds,
                results.variant_steps_per_second(&study),
                results.info.device,
                out.display()
            );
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
        Command::Bench {
            study,
            variants,
            threads,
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
                engines.push(Box::new(CpuEngine { threads }));
            }
            let mut rates = Vec::new();
            for engine in &engines {
                let started = Instant::now();
                let results = simulate(&study, engine.as_ref(), study.seed, variants, false).map_err(engine_error)?;
                let total = started.elapsed().as_secs_f64();
                let rate = results.variant_steps_per_second(&study);
                println!("engine           {}", results.info.device);
                println!("  integration    {:.3} s", results.seconds);
                println!("  throughput     {rate:.4e} variant-steps/s");
                println!("  wall time      {total:.3} s (sampling and statistics included)");
                rates.push((results.info.backend.clone(), rate));
            }
            if let [(a, ra), (b, rb)] = rates.as_slice() {
                println!("ratio            {a}/{b} = {:.2}", ra / rb);
            }
            Ok(())
        }
    }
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
