//! The arguments of `grindmc run`, shared by the plain Monte Carlo run
//! (`run`) and the rare-event run (`rare`).

use std::path::PathBuf;

use super::{
    at_least_one, open_unit_interval, unit_interval, EngineArgs, EstimatorArg, KeepArg, SamplingArg, StepArgs,
    VerdictArgs,
};
use crate::output::description::Shard;

/// The arguments of `grindmc run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Study file (TOML), for example studies/basin-mixer.toml.
    pub study: PathBuf,
    /// Number of variants (default: study.variants in the file).
    #[arg(long, value_parser = at_least_one::<u64>)]
    pub variants: Option<u64>,
    /// Random seed (default: study.seed in the file). Variant i depends only on the seed and i.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output folder for segments.parquet, part.parquet, variants.parquet, samples.parquet,
    /// sensitivity.parquet and results.sha256 (default: results/<study name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub engine: EngineArgs,
    #[command(flatten)]
    pub step: StepArgs,
    /// Compute only shard K of N (K from 0), a contiguous share of the variant indices;
    /// `grindmc merge` joins the shards. For Slurm arrays and Kubernetes Indexed Jobs.
    #[arg(long, value_name = "K/N", value_parser = Shard::parse, default_value = "0/1")]
    pub shard: Shard,
    /// Variants per durable batch (default 16384 on the CPU, 131072 on a GPU).
    #[arg(long, value_parser = at_least_one::<u64>)]
    pub batch_size: Option<u64>,
    /// Stop adding batches once the 95 % interval of p_loss of every expect_contact
    /// segment is at most this wide (or --variants is reached).
    #[arg(long, value_name = "W", value_parser = open_unit_interval)]
    pub target_ci: Option<f64>,
    /// Add batches until every target of the study's [targets] is decided (pass or fail)
    /// or --variants is reached; each look uses a widened interval so that a wrong
    /// verdict stays below 2.5 % per target however many looks are taken.
    #[arg(long)]
    pub until_decided: bool,
    /// Fail (exit code 4, results still written) when a larger share of variants fails
    /// numerically (leaves the model's range); 1 accepts any share.
    #[arg(long, value_name = "F", value_parser = unit_interval, default_value_t = DEFAULT_MAX_FAILED_FRACTION)]
    pub max_failed_fraction: f64,
    /// Sampling design (default: study.sampling, else mc): plain Monte Carlo, Latin
    /// hypercube over --variants, or Owen-scrambled Sobol' points.
    #[arg(long, value_enum)]
    pub sampling: Option<SamplingArg>,
    /// Which variants' rows variants.parquet keeps: all (the default), flagged
    /// (variants that lost contact, left a force window or failed, every
    /// segment of them) or none. Every statistic and sensitivity is computed
    /// over all variants whatever is kept; `merge` needs shards run with all.
    #[arg(long, value_enum)]
    pub keep: Option<KeepArg>,
    /// How the shares are estimated (default: study.estimator, else mc): plain
    /// Monte Carlo, or for small probabilities importance sampling or subset
    /// simulation (docs/model.md §15), which write estimates.parquet and
    /// design_points.parquet; --variants is then their budget.
    #[arg(long, value_enum)]
    pub estimator: Option<EstimatorArg>,
    /// With --estimator importance or subset: stop once every share the study
    /// targets (without targets, the part's scrap share) has a 95 % interval
    /// at most this far from its estimate, relative to it (or --variants is used).
    #[arg(long, value_name = "R", value_parser = open_unit_interval)]
    pub rel_error: Option<f64>,
    /// Evaluate the program at every stage of the study's [belt_life] (in
    /// memory, the same variants at each stage) and say at which part
    /// count a target is first missed; writes belt_life.parquet
    #[arg(long)]
    pub belt_life: bool,
    /// Replace another study's results or unfinished run in the output folder.
    #[arg(long)]
    pub force: bool,
    /// Run even when the work estimate printed before the start exceeds 24 h
    /// on this machine or 200 GB of disk.
    #[arg(long)]
    pub yes: bool,
    #[command(flatten)]
    pub verdict: VerdictArgs,
}

/// `--max-failed-fraction` by default: statistics over the variants that did
/// not fail describe a population that is no longer the study's once more
/// than 1 % of it is missing.
const DEFAULT_MAX_FAILED_FRACTION: f64 = 0.01;
