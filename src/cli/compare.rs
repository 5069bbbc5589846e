//! `grindmc compare DIR_A DIR_B`: two runs side by side.

use std::path::PathBuf;

use super::{runtime, CliError};
use crate::app::compare::{compare as compare_runs, CompareError};
use crate::present::compare::{compare_headlines, compare_table};

/// The arguments of `grindmc compare`.
#[derive(Debug, clap::Args)]
pub struct CompareArgs {
    /// Run A: a result folder of `grindmc run` or `merge` (e.g. yesterday's program).
    pub a: PathBuf,
    /// Run B, compared with A (differences are B − A).
    pub b: PathBuf,
    /// The Parquet file of the comparison; the HTML page is written next to it (.html).
    #[arg(long, default_value = crate::output::files::COMPARE_FILE)]
    pub out: PathBuf,
    /// Pair segments by name when the runs' segment lists differ (the unpaired ones are listed).
    #[arg(long)]
    pub by_name: bool,
    /// Read the results even where their files no longer match their results.sha256.
    #[arg(long)]
    pub no_verify: bool,
    /// Replace the comparison's file and page where they are there already.
    #[arg(long)]
    pub force: bool,
}

pub(super) fn compare(args: CompareArgs) -> Result<(), CliError> {
    crate::interrupt::install();
    let cmp =
        compare_runs(&args.a, &args.b, args.by_name, !args.no_verify, &args.out, args.force).map_err(|e| match e {
            e @ (CompareError::Mismatch(_)
            | CompareError::Verify(_)
            | CompareError::Content { .. }
            | CompareError::BadOut { .. }) => CliError::Usage(e.to_string()),
            e @ CompareError::Exists { .. } => CliError::Conflict(e.to_string()),
            e @ CompareError::Interrupted => CliError::Interrupted(e.to_string()),
            e => runtime(e),
        })?;
    let page = crate::report::compare::write_compare_page(&cmp, &args.out).map_err(runtime)?;
    print!("{}", compare_table(&cmp.rows));
    for (label, run) in [("A", &cmp.a), ("B", &cmp.b)] {
        if let Some(estimator) = &run.estimator {
            println!(
                "{label}'s shares are estimated by {estimator} (docs/model.md §15): compared on its intervals (MOVER)"
            );
        }
    }
    if !cmp.unpaired.is_empty() {
        println!("not compared: {}", cmp.unpaired.join(", "));
    }
    for line in compare_headlines(&cmp) {
        println!("{line}");
    }
    println!("wrote {} and {}", args.out.display(), page.display());
    Ok(())
}
