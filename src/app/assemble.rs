//! The final result files from per-batch (or per-shard) files: streamed in
//! variant order, with the exact per-segment statistics.

use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;

use super::sensitivity::analyse_sensitivity;
use super::{DurableError, RunError};
use crate::output::checksums::{forget_in_manifest, record_in_manifest};
use crate::output::parquet::{self, OutputError, RunMetadata};
use crate::output::part::{part_batch, PART_FILE};
use crate::output::sensitivity::SENSITIVITY_FILE;
use crate::stats::sensitivity::Sensitivity;
use crate::stats::{PartColumns, PartStats, SegmentStats};

/// Streams the rows of a `variants.parquet` (one record batch at a time) to
/// `visit`; returns the file's metadata.
pub(super) fn for_each_row(
    path: &Path,
    mut visit: impl FnMut(&parquet::VariantRow),
) -> Result<RunMetadata, OutputError> {
    let (meta, _, reader) = parquet::open_reader(path)?;
    for batch in reader {
        let batch = batch.map_err(|source| OutputError::Arrow {
            path: path.to_path_buf(),
            source,
        })?;
        let rows = parquet::variant_rows(&batch).map_err(|e| OutputError::Invalid {
            path: path.to_path_buf(),
            message: e,
        })?;
        rows.iter().for_each(&mut visit);
    }
    Ok(meta)
}

pub(super) fn read_rows(path: &Path) -> Result<(RunMetadata, Vec<parquet::VariantRow>), OutputError> {
    let mut rows = Vec::new();
    let meta = for_each_row(path, |r| rows.push(r.clone()))?;
    Ok((meta, rows))
}

/// Streams `files` (Parquet, one schema) into one record-batch iterator.
fn stream_files<'a>(files: &'a [PathBuf]) -> impl Iterator<Item = Result<RecordBatch, OutputError>> + 'a {
    files.iter().flat_map(|path| {
        let opened = parquet::open_reader(path);
        let boxed: Box<dyn Iterator<Item = Result<RecordBatch, OutputError>>> = match opened {
            Err(e) => Box::new(std::iter::once(Err(e))),
            Ok((_, _, reader)) => Box::new(reader.map(move |b| {
                b.map_err(|source| OutputError::Arrow {
                    path: path.clone(),
                    source,
                })
            })),
        };
        boxed
    })
}

/// Writes the final files but the sensitivity from per-batch (or
/// per-shard) files, in variant order: the exact statistics one segment at
/// a time, the part's in the first of those passes.
pub(crate) fn assemble(
    path: &parquet::PathSegments,
    samples_schema: arrow_schema::SchemaRef,
    out: &Path,
    variant_files: &[PathBuf],
    sample_files: &[PathBuf],
    meta: &RunMetadata,
) -> Result<(Vec<SegmentStats>, PartStats), DurableError> {
    // The files are about to be replaced: the manifest must not vouch for them.
    forget_in_manifest(out, &RESULT_FILES)?;
    let n_seg = path.names.len();
    let mut stats = Vec::with_capacity(n_seg);
    let mut part = PartColumns::new(path.part_rules());
    for j in 0..n_seg {
        let mut columns = crate::stats::SegmentColumns::new();
        for file in variant_files {
            let mut order = Ok(());
            for_each_row(file, |row| {
                if j == 0 && order.is_ok() {
                    order = part.push_row(row.variant, row.segment as usize, row.metrics.as_ref());
                }
                if row.segment as usize == j {
                    columns.push(row.metrics.as_ref());
                }
            })?;
            order.map_err(|e| corrupt(file, &e))?;
        }
        stats.push(columns.statistics(path.window(j)));
    }
    let part = part
        .statistics()
        .map_err(|e| corrupt(variant_files.last().map_or(out, PathBuf::as_path), &e))?;
    parquet::write_stream_atomic(
        out,
        parquet::SAMPLES_FILE,
        samples_schema,
        meta,
        &mut stream_files(sample_files),
    )?;
    parquet::write_stream_atomic(
        out,
        parquet::VARIANTS_FILE,
        parquet::variants_schema(),
        meta,
        &mut stream_files(variant_files),
    )?;
    let part_table = part_batch(&part, path.part_scrap_target).map_err(RunError::from)?;
    parquet::write_atomic(out, PART_FILE, &part_table, meta)?;
    // segments.parquet last: its presence marks a complete set.
    parquet::write_atomic(
        out,
        parquet::SEGMENTS_FILE,
        &parquet::segments_batch(path, &stats).map_err(RunError::from)?,
        meta,
    )?;
    Ok((stats, part))
}

fn corrupt(file: &Path, why: &str) -> DurableError {
    DurableError::CorruptResults(format!("{}: {why}", file.display()))
}

/// The final step of `run` and `merge` after [`assemble`]: the sensitivity
/// file from the assembled files, then the results manifest over all four
/// (written last: its presence marks complete, verified results).
pub(crate) fn publish(out: &Path, path: &parquet::PathSegments) -> Result<Vec<Sensitivity>, DurableError> {
    let sensitivity = analyse_sensitivity(out, path)?;
    record_in_manifest(out, &RESULT_FILES)?;
    Ok(sensitivity)
}

/// The final files of a run or merge, as the results manifest lists them.
pub const RESULT_FILES: [&str; 5] = [
    parquet::SEGMENTS_FILE,
    PART_FILE,
    parquet::VARIANTS_FILE,
    parquet::SAMPLES_FILE,
    SENSITIVITY_FILE,
];
