//! The final result files from per-batch (or per-shard) files: streamed in
//! variant order, with the exact per-segment statistics.

use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;
use rayon::prelude::*;

use super::sensitivity::analyse_sensitivity;
use super::{DurableError, RunError};
use crate::output::checksums::{forget_in_manifest, record_in_manifest};
use crate::output::description::VariantRows;
use crate::output::parquet::{self, OutputError, RunMetadata};
use crate::output::part::{part_batch, PART_FILE};
use crate::output::sensitivity::SENSITIVITY_FILE;
use crate::stats::sensitivity::Sensitivity;
use crate::stats::{PartColumns, PartStats, SegmentStats};

/// Streams the rows of a `variants.parquet` (one record batch at a time) to
/// `visit`, in the file's order; returns the file's metadata.
pub(super) fn for_each_row(
    path: &Path,
    mut visit: impl FnMut(&parquet::VariantRow),
) -> Result<RunMetadata, OutputError> {
    let (meta, _, reader) = parquet::open_reader(path)?;
    for batch in reader {
        decode_rows(path, batch)?.iter().for_each(&mut visit);
    }
    Ok(meta)
}

fn decode_rows(
    path: &Path,
    batch: Result<RecordBatch, arrow_schema::ArrowError>,
) -> Result<Vec<parquet::VariantRow>, OutputError> {
    let batch = batch.map_err(|source| OutputError::Arrow {
        path: path.to_path_buf(),
        source,
    })?;
    parquet::variant_rows(&batch).map_err(|message| OutputError::Invalid {
        path: path.to_path_buf(),
        message,
    })
}

/// Streams segment `j`'s record batches of a `variants.parquet` (or batch
/// file), reading only the row groups that hold it, each batch cut to that
/// segment's rows (in variant order).
pub(super) fn for_each_segment_batch(
    path: &Path,
    j: usize,
    mut visit: impl FnMut(RecordBatch) -> Result<(), OutputError>,
) -> Result<(), OutputError> {
    for batch in parquet::segment_reader(path, j, 65_536)? {
        let batch = batch.map_err(|source| OutputError::Arrow {
            path: path.to_path_buf(),
            source,
        })?;
        let batch = parquet::only_segment(&batch, j).map_err(|message| OutputError::Invalid {
            path: path.to_path_buf(),
            message,
        })?;
        visit(batch)?;
    }
    Ok(())
}

/// Streams segment `j`'s rows of a `variants.parquet`, in variant order.
pub(super) fn for_each_segment_row(
    path: &Path,
    j: usize,
    mut visit: impl FnMut(&parquet::VariantRow),
) -> Result<(), OutputError> {
    for_each_segment_batch(path, j, |batch| {
        decode_rows(path, Ok(batch))?.iter().for_each(&mut visit);
        Ok(())
    })
}

/// One segment's rows of a file, decoded a batch at a time: the cursor
/// [`rows_in_variant_order`] advances for each segment.
struct SegmentCursor {
    path: PathBuf,
    j: usize,
    reader: parquet::BatchReader,
    rows: std::collections::VecDeque<parquet::VariantRow>,
}

impl SegmentCursor {
    fn open(path: &Path, j: usize) -> Result<Self, OutputError> {
        Ok(SegmentCursor {
            path: path.to_path_buf(),
            j,
            reader: parquet::segment_reader(path, j, 8_192)?,
            rows: Default::default(),
        })
    }

    fn next_row(&mut self) -> Result<Option<parquet::VariantRow>, OutputError> {
        while self.rows.is_empty() {
            let Some(batch) = self.reader.next() else {
                return Ok(None);
            };
            let rows = decode_rows(&self.path, batch)?;
            self.rows
                .extend(rows.into_iter().filter(|r| r.segment as usize == self.j));
        }
        Ok(self.rows.pop_front())
    }
}

/// Streams the rows of a `variants.parquet` (or batch file) of `n_seg`
/// segments to `visit` in variant order, then segment order, whatever the
/// file's order: one cursor per segment, advanced together (memory: one
/// small batch per segment). A segment with fewer rows than another is an error.
pub(super) fn rows_in_variant_order(
    path: &Path,
    n_seg: usize,
    mut visit: impl FnMut(&parquet::VariantRow) -> Result<(), String>,
) -> Result<(), DurableError> {
    let mut cursors: Vec<SegmentCursor> = (0..n_seg)
        .map(|j| SegmentCursor::open(path, j))
        .collect::<Result<_, _>>()?;
    loop {
        let mut ended = 0;
        for (j, cursor) in cursors.iter_mut().enumerate() {
            match cursor.next_row()? {
                Some(row) => visit(&row).map_err(|e| corrupt(path, &e))?,
                None if j == ended => ended += 1,
                None => return Err(corrupt(path, &format!("segment {j} has fewer rows than segment 0"))),
            }
        }
        match ended {
            0 => {}
            e if e == n_seg => return Ok(()),
            e => return Err(corrupt(path, &format!("segment {e} has more rows than segment 0"))),
        }
    }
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

/// The quantile columns' memory budget per segment, in values:
/// `GRINDMC_QUANTILE_BUDGET` if set (README, "Memory"), else
/// [`crate::stats::QUANTILE_BUDGET`].
fn quantile_budget() -> usize {
    std::env::var("GRINDMC_QUANTILE_BUDGET")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(crate::stats::QUANTILE_BUDGET)
}

/// Writes the final files but the sensitivity from per-batch (or
/// per-shard) files: the part's statistics in one pass over them in variant
/// order, then `variants.parquet` one segment at a time (reading only that
/// segment's row groups of each file) with that segment's exact statistics
/// from the same rows. `keep` chooses the variants whose rows are written;
/// the statistics are over all of them.
pub(crate) fn assemble(
    path: &parquet::PathSegments,
    samples_schema: arrow_schema::SchemaRef,
    out: &Path,
    variant_files: &[PathBuf],
    sample_files: &[PathBuf],
    meta: &RunMetadata,
    keep: VariantRows,
) -> Result<(Vec<SegmentStats>, PartStats), DurableError> {
    // The files are about to be replaced: the manifest must not vouch for them.
    forget_in_manifest(out, &RESULT_FILES)?;
    let n_seg = path.names.len();
    let rules = path.part_rules();
    // The part's counts and the flagged variants (only for --keep
    // flagged), each file on its own in parallel, then combined in order.
    let per_file: Vec<(PartColumns, Vec<u64>)> = variant_files
        .par_iter()
        .map(|file| {
            let mut part = PartColumns::new(rules.clone());
            let mut flagged: Vec<u64> = Vec::new();
            rows_in_variant_order(file, n_seg, |row| {
                let j = row.segment as usize;
                if keep == VariantRows::Flagged
                    && flagged.last() != Some(&row.variant)
                    && rules.get(j).is_some_and(|r| r.flags(row.metrics.as_ref()))
                {
                    flagged.push(row.variant);
                }
                part.push_row(row.variant, j, row.metrics.as_ref())
            })?;
            Ok((part, flagged))
        })
        .collect::<Result<_, DurableError>>()?;
    let mut part = PartColumns::new(rules.clone());
    let mut flagged: Vec<u64> = Vec::new();
    for ((counts, flags), file) in per_file.into_iter().zip(variant_files) {
        part = part.combine(counts).map_err(|e| corrupt(file, &e))?;
        flagged.extend(flags);
    }
    flagged.sort_unstable();
    flagged.dedup();
    let kept = |batch: &RecordBatch| -> Result<Option<RecordBatch>, String> {
        match keep {
            VariantRows::All => Ok(Some(batch.clone())),
            VariantRows::None => Ok(None),
            VariantRows::Flagged => parquet::only_variants(batch, &flagged).map(Some),
        }
    };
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
    let stats = parquet::write_variants_atomic(out, parquet::VARIANTS_FILE, meta, |sink| {
        (0..n_seg)
            .map(|j| {
                let mut columns = crate::stats::SegmentColumns::new(path.window(j), quantile_budget());
                for file in variant_files {
                    for_each_segment_batch(file, j, |batch| {
                        for row in decode_rows(file, Ok(batch.clone()))? {
                            columns.push(row.metrics.as_ref());
                        }
                        match kept(&batch).map_err(|message| OutputError::Invalid {
                            path: file.clone(),
                            message,
                        })? {
                            Some(rows) if rows.num_rows() > 0 => sink.write(&rows),
                            _ => Ok(()),
                        }
                    })?;
                }
                // Past the budget the quantiles come from further passes over the same rows.
                let mut reread = |visit: &mut dyn FnMut(&crate::model::SegmentMetrics)| {
                    variant_files.iter().try_for_each(|file| {
                        for_each_segment_row(file, j, |row| {
                            if let Some(m) = &row.metrics {
                                visit(m);
                            }
                        })
                        .map_err(|e| e.to_string())
                    })
                };
                columns.statistics(&mut reread).map_err(|message| OutputError::Invalid {
                    path: out.join(parquet::VARIANTS_FILE),
                    message,
                })
            })
            .collect::<Result<Vec<_>, OutputError>>()
    })?;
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
/// file from `samples.parquet` and the same per-batch (or per-shard) files
/// of variant rows (which hold every variant, whatever `--keep` wrote), then the results manifest over all four
/// (written last: its presence marks complete, verified results).
pub(crate) fn publish(
    out: &Path,
    path: &parquet::PathSegments,
    variant_files: &[PathBuf],
) -> Result<Vec<Sensitivity>, DurableError> {
    let sensitivity = analyse_sensitivity(out, path, variant_files)?;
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
