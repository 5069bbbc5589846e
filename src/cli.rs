//! Command-line interface: clap definitions, the subcommands, and the mapping
//! of errors to exit codes (0 success, 1 runtime failure, 2 bad input or usage).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand, ValueEnum};

use crate::engine::cpu::CpuEngine;
use crate::engine::Engine;
use crate::model;
use crate::output::table::summary_table;
use crate::run::{simulate, write_results};
use crate::study::{Study, StudyError};

/// Exit code of a successful run.
pub const EXIT_OK: u8 = 0;
/// Exit code of a failure while running (I/O, engine).
pub const EXIT_FAILURE: u8 = 1;
/// Exit code of bad input: an invalid study file or bad arguments.
pub const EXIT_INPUT: u8 = 2;

#[derive(Debug, Parser)]
#[command(name = "grindmc", version, about = "Monte Carlo tolerance analysis of robotic belt grinding paths", long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Backend {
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
        #[arg(long, value_enum, default_value = "cpu")]
        backend: Backend,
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
    },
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
    }
}

enum CliError {
    Input(StudyError),
    Usage(String),
    Runtime(anyhow::Error),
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
            let engine = match backend {
                Backend::Cpu => CpuEngine {
                    threads: threads_arg(threads)?,
                },
            };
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
            let results =
                simulate(&study, &engine, seed, variants, std::io::stderr().is_terminal()).map_err(runtime)?;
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
                info.device,
                out.display()
            );
            Ok(())
        }
        Command::Check { study } => {
            let study = load(&study)?;
            print!("{}", check_report(&study));
            Ok(())
        }
        Command::Bench {
            study,
            variants,
            threads,
        } => {
            let study = load(&study)?;
            if variants == 0 {
                return Err(CliError::Usage("--variants 0: must be at least 1".into()));
            }
            let engine = CpuEngine {
                threads: threads_arg(threads)?,
            };
            let started = Instant::now();
            let results = simulate(&study, &engine, study.seed, variants, false).map_err(runtime)?;
            let total = started.elapsed().as_secs_f64();
            println!("study            {}", study.file.display());
            println!("engine           {}", results.info.device);
            println!("variants         {variants}");
            println!("steps/variant    {} (warm-up included)", study.steps_per_variant());
            println!("integration      {:.3} s", results.seconds);
            println!(
                "throughput       {:.4e} variant-steps/s",
                results.variant_steps_per_second(&study)
            );
            println!("total wall time  {total:.3} s (sampling and statistics included)");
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
