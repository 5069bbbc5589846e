//! `grindmc bench`: measure the engine's throughput in variant-steps per second (writes no files).

use std::path::PathBuf;
use std::time::Instant;

use super::{at_least_one, cpu_engine, engine_error, load, BenchBackend, CliError, StepArgs};
use crate::app::auto_step::PilotPlan;
use crate::app::simulate;
use crate::engine::cpu::CpuKernel;
use crate::engine::gpu::{AdapterChoice, GpuEngine};
use crate::engine::Engine;
use crate::study::Design;

/// The arguments of `grindmc bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Study file (TOML).
    #[arg(default_value = "studies/basin-mixer.toml")]
    pub study: PathBuf,
    /// Number of variants to integrate.
    #[arg(long, default_value_t = 2000, value_parser = at_least_one::<u64>)]
    pub variants: u64,
    /// Worker threads (default: one per core).
    #[arg(long, value_parser = at_least_one::<usize>)]
    pub threads: Option<usize>,
    /// CPU kernel to compare with the scalar one (default: the widest this CPU runs).
    #[arg(long, default_value = "auto")]
    pub cpu_kernel: CpuKernel,
    /// Engine to measure; `all` measures the CPU engine and, where an adapter exists, the GPU engine in one run.
    #[arg(long, value_enum, default_value = "all")]
    pub backend: BenchBackend,
    #[command(flatten)]
    pub step: StepArgs,
}

pub(super) fn bench(args: BenchArgs) -> Result<(), CliError> {
    let BenchArgs {
        study,
        variants,
        threads,
        cpu_kernel,
        backend,
        step,
    } = args;

    let study = load(&study)?;
    // Each engine's run is held in memory whole.
    super::check_run_memory(&study, variants)?;
    let plan = PilotPlan {
        seed: study.seed,
        run_variants: variants,
        design: Design::Mc,
    };
    let study = step.apply_with(study, threads, cpu_kernel, plan)?;
    println!("time step        {}", crate::numbers::seconds(study.solver.time_step));
    println!("study            {}", study.file.display());
    println!("variants         {}", crate::numbers::count(variants));
    println!(
        "steps/variant    {} (warm-up included)",
        crate::numbers::count(study.steps_per_variant())
    );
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
