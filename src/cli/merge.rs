//! `grindmc merge`: merge the result folders of all shards of one run into OUT (same files as a single run).

use std::path::PathBuf;

use super::{check_targets, durable_error, CliError, KeepArg, VerdictArgs};
use crate::present::drivers::drivers_text;
use crate::present::summary::{judgements, part_summary, summary_table, verdict_summary};

/// The arguments of `grindmc merge`.
#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// Output folder.
    pub out: PathBuf,
    /// Result folders of the shards (`grindmc run --shard K/N --out ...`), in any order.
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
    /// Replace another study's results in OUT.
    #[arg(long)]
    pub force: bool,
    /// Merge shards even where their files no longer match their results.sha256.
    #[arg(long)]
    pub no_verify: bool,
    /// Which variants' rows the merged variants.parquet keeps: all, flagged
    /// (variants that lost contact, left a force window or failed, every
    /// segment of them) or none; by default the rows the shards kept. Every
    /// statistic and sensitivity is computed over all variants, also from
    /// shards that kept only flagged rows or none (from the summaries they
    /// leave); a merge cannot keep rows the shards did not.
    #[arg(long, value_enum)]
    pub keep: Option<KeepArg>,
    #[command(flatten)]
    pub verdict: VerdictArgs,
}

pub(super) fn merge(args: MergeArgs) -> Result<(), CliError> {
    let MergeArgs {
        out,
        shards,
        force,
        no_verify,
        keep,
        verdict,
    } = args;

    crate::interrupt::install();
    let report = crate::app::merge(&out, &shards, force, !no_verify, keep.map(Into::into)).map_err(durable_error)?;
    print!("{}", summary_table(&report.path, &report.stats));
    print!("{}", part_summary(&report.part));
    print!(
        "{}",
        crate::present::surface::surface_summary(&report.path, &report.stats, report.profile.as_ref())
    );
    let judged = judgements(&report.path, &report.stats, &report.part);
    print!("{}", verdict_summary(&judged));
    print!("{}", drivers_text(&report.path, &report.sensitivity));
    println!(
        "merged {} shards, {} variants; results in {}",
        report.shards,
        report.variants,
        out.display()
    );
    super::interrupted_after_publishing(&out)?;
    check_targets(&judged, verdict.exit())
}
