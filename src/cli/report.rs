//! `grindmc report`: write DIR/report.html: one self-contained HTML file (inline SVG, opens offline) with

use std::path::PathBuf;

use super::{runtime, CliError};
use crate::present::summary::{judgements, part_summary, summary_table, verdict_summary};

/// The arguments of `grindmc report`.
#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// A result folder of `grindmc run` (or `merge`) and/or `grindmc sweep`.
    pub dir: PathBuf,
    /// Study file for the nominal trace (default: the one named in the results; it must be unchanged).
    #[arg(long)]
    pub study: Option<PathBuf>,
    /// Read the results even where their files no longer match the folder's
    /// results.sha256 (files changed on purpose, or written before manifests).
    #[arg(long)]
    pub no_verify: bool,
}

pub(super) fn report(args: ReportArgs) -> Result<(), CliError> {
    let ReportArgs { dir, study, no_verify } = args;
    crate::interrupt::install();

    let report = crate::report::write_report(&dir, study.as_deref(), !no_verify).map_err(|e| match e {
        e @ (crate::report::ReportError::NoResults { .. }
        | crate::report::ReportError::Content { .. }
        | crate::report::ReportError::Verify(_)) => CliError::Usage(e.to_string()),
        // A results file that is not valid Parquet or not grindmc's layout
        // (read with --no-verify) is bad input, as when it fails its checksum.
        e @ crate::report::ReportError::Output(
            crate::output::OutputError::Parquet { .. } | crate::output::OutputError::Invalid { .. },
        ) => CliError::Usage(e.to_string()),
        e @ crate::report::ReportError::Interrupted => CliError::Interrupted(e.to_string()),
        e => runtime(e),
    })?;
    for note in &report.notes {
        eprintln!("note: {note}");
    }
    if let Some((path, stats)) = &report.run {
        print!("{}", summary_table(path, stats));
    }
    if let Some(part) = &report.part {
        print!("{}", part_summary(part));
        if let Some((path, stats)) = &report.run {
            print!("{}", verdict_summary(&judgements(path, stats, part)));
        }
    }
    println!("wrote {}", report.path.display());
    Ok(())
}
