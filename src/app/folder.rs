//! The one check of a results folder before `run`, `merge` or `sweep`
//! writes into it: results already there must come from the same study
//! file (SHA-256) and seed, or the command refuses (unless `--force`).

use std::path::Path;

use super::DurableError;
use crate::output::description::RunDescription;
use crate::output::parquet::open_reader;

/// Refuses when `dir/file` exists and holds results of another study file
/// or seed than `study_sha256` and `seed`, or cannot be read as grindmc
/// results at all.
pub(crate) fn check_results_folder(
    dir: &Path,
    file: &str,
    study_name: &str,
    study_sha256: &str,
    seed: u64,
) -> Result<(), DurableError> {
    let path = dir.join(file);
    if !path.exists() {
        return Ok(());
    }
    let existing = open_reader(&path)
        .ok()
        .and_then(|(meta, _, _)| RunDescription::from_metadata(&meta).ok());
    let what = match &existing {
        Some(d) if d.study_sha256 == study_sha256 && d.seed == seed => return Ok(()),
        Some(d) => format!("results of {}", d.identity()),
        None => format!("a {file} that grindmc cannot read"),
    };
    Err(DurableError::Conflict(format!(
        "{}: holds {what}, not of {study_name} (sha256 {study_sha256}) with seed {seed}; use --force to replace them, or another --out",
        dir.display()
    )))
}
