//! The final result files from per-batch (or per-shard) files: the part's
//! counts from the rows in variant order, `variants.parquet` copied segment
//! by segment, and each segment's exact statistics and sensitivity from one
//! read of its row groups.

use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;
use rayon::prelude::*;

use super::sensitivity::{
    with_part_sensitivity, write_sensitivity, SampledInputs, SegmentOutcomes, SegmentSensitivity,
};
use super::{DurableError, RunError};
use crate::output::checksums::{forget_in_manifest, record_in_manifest};
use crate::output::description::VariantRows;
use crate::output::parquet::{self, OutputError, RunMetadata};
use crate::output::part::{part_batch, PART_FILE};
use crate::output::sensitivity::SENSITIVITY_FILE;
use crate::stats::sensitivity::{RankedInput, Sensitivity};
use crate::stats::{PartColumns, PartStats, SegmentRule, SegmentStats};
use crate::study::MachineSpec;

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
    decode_rows_with(path, batch, parquet::variant_rows)
}

/// A batch read from `path`, decoded into rows by `decode`; either
/// failure names the file.
fn decode_rows_with(
    path: &Path,
    batch: Result<RecordBatch, arrow_schema::ArrowError>,
    decode: fn(&RecordBatch) -> Result<Vec<parquet::VariantRow>, String>,
) -> Result<Vec<parquet::VariantRow>, OutputError> {
    let batch = batch.map_err(|source| OutputError::Arrow {
        path: path.to_path_buf(),
        source,
    })?;
    decode(&batch).map_err(|message| OutputError::Invalid {
        path: path.to_path_buf(),
        message,
    })
}

/// Streams segment `j`'s record batches of a `variants.parquet` (or batch
/// file), reading only the row groups that hold it and only the named
/// columns (`None`: all), each batch cut to that segment's rows (in
/// variant order).
pub(super) fn for_each_segment_batch(
    path: &Path,
    j: usize,
    columns: Option<&[&str]>,
    mut visit: impl FnMut(RecordBatch) -> Result<(), OutputError>,
) -> Result<(), OutputError> {
    for batch in parquet::segment_columns_reader(path, j, 65_536, columns)? {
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

/// Streams segment `j`'s rows of a `variants.parquet`, in variant order,
/// with what its statistics and sensitivity read only
/// ([`parquet::statistics_rows`]).
fn for_each_segment_row(
    path: &Path,
    j: usize,
    mut visit: impl FnMut(&parquet::VariantRow) -> Result<(), OutputError>,
) -> Result<(), OutputError> {
    for_each_segment_batch(path, j, Some(&parquet::STATISTICS_COLUMNS), |batch| {
        decode_rows_with(path, Ok(batch), parquet::statistics_rows)?
            .iter()
            .try_for_each(&mut visit)
    })
}

/// Each variant's Preston rate Kp·v_belt (`removal` is it times `impulse`,
/// docs/model.md §9), for the rows of one variants file in variant order:
/// from the study where neither factor is sampled, else from the matching
/// samples file's columns of the sampled factors, read alongside the rows.
struct RemovalRates<'a> {
    machine: &'a MachineSpec,
    /// A sample whose rate inputs are those of the current variant (the
    /// other inputs are not read: NaN).
    sample: Vec<f64>,
    inputs: Vec<usize>,
    samples: Option<SampleCursor>,
}

impl<'a> RemovalRates<'a> {
    fn open(
        machine: &'a MachineSpec,
        samples_schema: &arrow_schema::Schema,
        samples_file: &Path,
    ) -> Result<Self, OutputError> {
        let inputs = machine.removal_rate_inputs();
        let n_inputs = samples_schema.fields().len().saturating_sub(1);
        let samples = match inputs.is_empty() {
            true => None,
            false => {
                let keys = inputs
                    .iter()
                    .map(|&i| {
                        samples_schema
                            .fields()
                            .get(i + 1)
                            .map(|f| f.name().as_str())
                            .ok_or_else(|| OutputError::Invalid {
                                path: samples_file.to_path_buf(),
                                message: format!(
                                    "the study's removal rate reads input {i}, but the file has {n_inputs} inputs"
                                ),
                            })
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                Some(SampleCursor::open(samples_file, &keys)?)
            }
        };
        Ok(RemovalRates {
            machine,
            sample: vec![f64::NAN; n_inputs],
            inputs,
            samples,
        })
    }

    fn of(&mut self, variant: u64) -> Result<Option<f64>, OutputError> {
        if let Some(cursor) = &mut self.samples {
            cursor.fill(variant, &mut self.sample, &self.inputs)?;
        }
        Ok(self.machine.removal_rate(&self.sample))
    }
}

/// A samples file's named input columns, advanced in variant order.
struct SampleCursor {
    path: PathBuf,
    reader: parquet::BatchReader,
    batch: Option<RecordBatch>,
    row: usize,
}

impl SampleCursor {
    fn open(path: &Path, inputs: &[&str]) -> Result<Self, OutputError> {
        let columns: Vec<&str> = std::iter::once("variant").chain(inputs.iter().copied()).collect();
        Ok(SampleCursor {
            path: path.to_path_buf(),
            reader: parquet::columns_reader(path, 8_192, &columns)?,
            batch: None,
            row: 0,
        })
    }

    /// Sets `sample[at[k]]` to the k-th input's value for `variant`,
    /// skipping the variants before it; an error if the file has no row
    /// for it.
    fn fill(&mut self, variant: u64, sample: &mut [f64], at: &[usize]) -> Result<(), OutputError> {
        use arrow_array::cast::AsArray;
        use arrow_array::types::{Float64Type, UInt64Type};
        let invalid = |path: &Path, message: String| OutputError::Invalid {
            path: path.to_path_buf(),
            message,
        };
        loop {
            if self.batch.as_ref().is_none_or(|b| self.row >= b.num_rows()) {
                let next = self.reader.next().ok_or_else(|| {
                    invalid(
                        &self.path,
                        format!("no sampled inputs for variant {variant}: the file ends before it"),
                    )
                })?;
                self.batch = Some(next.map_err(|source| OutputError::Arrow {
                    path: self.path.clone(),
                    source,
                })?);
                self.row = 0;
                continue;
            }
            let Some(batch) = &self.batch else { continue };
            let here = batch
                .column(0)
                .as_primitive_opt::<UInt64Type>()
                .map(|c| c.value(self.row));
            match here {
                Some(v) if v < variant => self.row += 1,
                Some(v) if v == variant => {
                    for (&i, column) in at.iter().zip(&batch.columns()[1..]) {
                        let values = column.as_primitive_opt::<Float64Type>().ok_or_else(|| {
                            invalid(
                                &self.path,
                                format!("an input column is {}, not Float64", column.data_type()),
                            )
                        })?;
                        sample[i] = values.value(self.row);
                    }
                    return Ok(());
                }
                _ => {
                    return Err(invalid(
                        &self.path,
                        format!("no sampled inputs for variant {variant}, or a column of the wrong type"),
                    ))
                }
            }
        }
    }
}

/// One segment's rows of a file, the part's columns only
/// ([`parquet::part_rows`]), decoded a batch at a time: the cursor
/// [`rows_in_variant_order`] advances for each segment.
struct SegmentCursor {
    path: PathBuf,
    j: usize,
    reader: parquet::BatchReader,
    rows: std::collections::VecDeque<parquet::VariantRow>,
}

impl SegmentCursor {
    fn open(footer: &parquet::Footer, path: &Path, j: usize) -> Result<Self, OutputError> {
        Ok(SegmentCursor {
            path: path.to_path_buf(),
            j,
            reader: parquet::segment_columns_reader_with(footer, path, j, 8_192, Some(&parquet::PART_COLUMNS))?,
            rows: Default::default(),
        })
    }

    fn next_row(&mut self) -> Result<Option<parquet::VariantRow>, OutputError> {
        while self.rows.is_empty() {
            let Some(batch) = self.reader.next() else {
                return Ok(None);
            };
            let rows = decode_rows_with(&self.path, batch, parquet::part_rows)?;
            self.rows
                .extend(rows.into_iter().filter(|r| r.segment as usize == self.j));
        }
        Ok(self.rows.pop_front())
    }
}

/// Streams the rows of a `variants.parquet` (or batch file) of `n_seg`
/// segments to `visit` in variant order, then segment order, whatever the
/// file's order: one cursor per segment, advanced together (memory: one
/// small batch per segment). The rows hold what judging a part needs only
/// ([`parquet::part_rows`]). A segment with fewer rows than another is an error.
fn rows_in_variant_order(
    path: &Path,
    n_seg: usize,
    mut visit: impl FnMut(&parquet::VariantRow) -> Result<(), String>,
) -> Result<(), DurableError> {
    // One footer for the segments' cursors: a shard's grows with its size.
    let footer = parquet::read_footer(path)?;
    let mut cursors: Vec<SegmentCursor> = (0..n_seg)
        .map(|j| SegmentCursor::open(&footer, path, j))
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
/// `GRINDMC_QUANTILE_BUDGET` if set (README, "Overnight studies"), else
/// [`crate::stats::QUANTILE_BUDGET`].
fn quantile_budget() -> usize {
    count_from_env("GRINDMC_QUANTILE_BUDGET", crate::stats::QUANTILE_BUDGET)
}

/// How many of the first variants the sensitivity is estimated from:
/// `GRINDMC_SENSITIVITY_VARIANTS` if set (README, "Overnight studies"),
/// else [`crate::stats::sensitivity::SENSITIVITY_VARIANTS`].
fn sensitivity_variants() -> usize {
    count_from_env(
        "GRINDMC_SENSITIVITY_VARIANTS",
        crate::stats::sensitivity::SENSITIVITY_VARIANTS,
    )
}

/// A positive count from the environment variable `name`, else `default`.
fn count_from_env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .filter(|n| *n > 0)
        .unwrap_or(default)
}

/// What the part pass finds over every file, in variant order.
struct PartScan {
    part: PartStats,
    /// The variants with a flagged row (only for `--keep flagged`), ascending.
    flagged: Vec<u64>,
    /// The first variants (the sensitivity's), and whether each failed.
    variants: Vec<u64>,
    failed: Vec<bool>,
}

/// Files scanned at once by the part pass: their per-file findings are
/// combined, in file order, before the next files are read, so that what
/// the pass holds is bounded by these files and the sensitivity's variants.
const PART_SCAN_FILES: usize = 16;

/// The part's counts, the flagged variants and which of the first
/// `sensitivity_variants` variants failed: [`PART_SCAN_FILES`] files at a
/// time in parallel (rows in variant order), combined in file order.
fn scan_parts(
    out: &Path,
    variant_files: &[PathBuf],
    n_seg: usize,
    rules: &[SegmentRule],
    keep: VariantRows,
    sensitivity_variants: usize,
) -> Result<PartScan, DurableError> {
    struct FileScan {
        part: PartColumns,
        flagged: Vec<u64>,
        variants: Vec<u64>,
        failed: Vec<bool>,
    }
    let scan_file = |file: &PathBuf, wanted: usize| -> Result<FileScan, DurableError> {
        let mut scan = FileScan {
            part: PartColumns::new(rules.to_vec()),
            flagged: Vec::new(),
            variants: Vec::new(),
            failed: Vec::new(),
        };
        rows_in_variant_order(file, n_seg, |row| {
            let j = row.segment as usize;
            if j == 0 && scan.variants.len() < wanted {
                scan.variants.push(row.variant);
                scan.failed.push(row.metrics.is_none());
            }
            if keep == VariantRows::Flagged
                && scan.flagged.last() != Some(&row.variant)
                && rules.get(j).is_some_and(|r| r.flags(row.metrics.as_ref()))
            {
                scan.flagged.push(row.variant);
            }
            scan.part.push_row(row.variant, j, row.metrics.as_ref())
        })?;
        Ok(scan)
    };
    let mut part = PartColumns::new(rules.to_vec());
    let (mut flagged, mut variants, mut failed) = (Vec::new(), Vec::new(), Vec::<bool>::new());
    for files in variant_files.chunks(PART_SCAN_FILES) {
        let wanted = sensitivity_variants - variants.len();
        let per_file: Vec<FileScan> = files
            .par_iter()
            .map(|file| scan_file(file, wanted))
            .collect::<Result<_, DurableError>>()?;
        for (scan, file) in per_file.into_iter().zip(files) {
            part = part.combine(scan.part).map_err(|e| corrupt(file, &e))?;
            flagged.extend(scan.flagged);
            let wanted = sensitivity_variants - variants.len();
            variants.extend(scan.variants.into_iter().take(wanted));
            failed.extend(scan.failed.into_iter().take(wanted));
        }
    }
    flagged.sort_unstable();
    flagged.dedup();
    let part = part
        .statistics()
        .map_err(|e| corrupt(variant_files.last().map_or(out, PathBuf::as_path), &e))?;
    Ok(PartScan {
        part,
        flagged,
        variants,
        failed,
    })
}

/// Writes `samples.parquet` from the per-batch (or per-shard) sample files,
/// keeping their inputs for the sensitivity.
fn write_samples(
    out: &Path,
    schema: arrow_schema::SchemaRef,
    meta: &RunMetadata,
    sample_files: &[PathBuf],
    sensitivity_variants: usize,
) -> Result<SampledInputs, DurableError> {
    let mut inputs = SampledInputs::new(&schema, sensitivity_variants);
    let samples_path = out.join(parquet::SAMPLES_FILE);
    let mut batches = stream_files(sample_files).map(|batch| {
        let batch = batch?;
        inputs.push(&samples_path, &batch)?;
        Ok(batch)
    });
    parquet::write_stream_atomic(out, parquet::SAMPLES_FILE, schema.clone(), meta, &mut batches)?;
    drop(batches);
    Ok(inputs)
}

/// Writes `variants.parquet`: every variant's rows copied from the files as
/// encoded (`--keep all`, files of one segment per row group), else
/// segment by segment through a decode, the `--keep` filter and an encode.
fn write_variants(
    out: &Path,
    meta: &RunMetadata,
    variant_files: &[PathBuf],
    n_seg: usize,
    keep: VariantRows,
    flagged: &[u64],
) -> Result<(), OutputError> {
    if keep == VariantRows::All
        && parquet::concatenate_variants_atomic(out, parquet::VARIANTS_FILE, meta, variant_files, n_seg)?
    {
        return Ok(());
    }
    parquet::write_variants_atomic(out, parquet::VARIANTS_FILE, meta, |sink| {
        for j in 0..n_seg {
            for file in variant_files {
                for_each_segment_batch(file, j, None, |batch| {
                    let rows = match keep {
                        VariantRows::All => batch,
                        VariantRows::None => return Ok(()),
                        VariantRows::Flagged => {
                            parquet::only_variants(&batch, flagged).map_err(|message| OutputError::Invalid {
                                path: file.clone(),
                                message,
                            })?
                        }
                    };
                    match rows.num_rows() {
                        0 => Ok(()),
                        _ => sink.write(&rows),
                    }
                })?;
            }
        }
        Ok(())
    })
}

/// Segment `j`'s exact statistics and sensitivity, from its rows in every
/// file (one decode; past the quantile budget, further passes over them).
fn analyse_segment(
    path: &parquet::PathSegments,
    j: usize,
    rule: SegmentRule,
    files: &ResultFiles<'_>,
    inputs: &[RankedInput],
    sensitivity_variants: usize,
    out: &Path,
) -> Result<(SegmentStats, SegmentSensitivity), OutputError> {
    let mut columns = crate::stats::SegmentColumns::new(path.window(j), quantile_budget());
    let mut outcomes = SegmentOutcomes::new(rule, sensitivity_variants);
    let duration = path.durations[j];
    for (file, samples_file) in files.variants.iter().zip(files.samples) {
        let mut rates = RemovalRates::open(files.machine, &files.samples_schema, samples_file)?;
        for_each_segment_row(file, j, |row| {
            let metrics = match row.metrics {
                Some(m) => Some(m.with_derived_from_impulse(duration, rates.of(row.variant)?)),
                None => None,
            };
            columns.push(metrics.as_ref());
            outcomes.push(metrics.as_ref());
            Ok(())
        })?;
    }
    // Past the quantile budget: the quantiles' columns (`lost`, `fn_min`,
    // `fn_max`) again, as stored.
    let mut reread = |visit: &mut dyn FnMut(&crate::model::SegmentMetrics)| {
        files.variants.iter().try_for_each(|file| {
            for_each_segment_row(file, j, |row| {
                if let Some(m) = &row.metrics {
                    visit(m);
                }
                Ok(())
            })
            .map_err(|e| e.to_string())
        })
    };
    let stats = columns
        .statistics(&mut reread)
        .map_err(|message| OutputError::Invalid {
            path: out.join(parquet::VARIANTS_FILE),
            message,
        })?;
    Ok((stats, outcomes.analyse(j, inputs)))
}

/// The final files from per-batch (or per-shard) files: the part's
/// statistics in one pass over them in variant order; `samples.parquet`,
/// whose inputs the sensitivity keeps; then `variants.parquet` (`keep`
/// chooses the variants whose rows are written) beside the segments' exact
/// statistics and sensitivity (over all variants), which read each
/// segment's row groups once, segments in parallel.
pub(crate) fn assemble(
    path: &parquet::PathSegments,
    files: &ResultFiles<'_>,
    out: &Path,
    meta: &RunMetadata,
    keep: VariantRows,
) -> Result<Assembled, DurableError> {
    let (variant_files, sample_files) = (files.variants, files.samples);
    // The files are about to be replaced: the manifest must not vouch for them.
    forget_in_manifest(out, &RESULT_FILES)?;
    let n_seg = path.names.len();
    let rules = path.part_rules();
    let sensitivity_variants = sensitivity_variants();
    // With every row kept, variants.parquet is a copy of the files' row
    // groups: written beside everything else. Otherwise it waits for the
    // flagged variants and goes beside the segments' analysis.
    let (copied, analysed) = rayon::join(
        || match keep {
            VariantRows::All => write_variants(out, meta, variant_files, n_seg, keep, &[]).map(Some),
            _ => Ok(None),
        },
        || -> Result<_, DurableError> {
            let (scan, samples) = rayon::join(
                || scan_parts(out, variant_files, n_seg, &rules, keep, sensitivity_variants),
                || {
                    write_samples(
                        out,
                        files.samples_schema.clone(),
                        meta,
                        sample_files,
                        sensitivity_variants,
                    )
                },
            );
            let scan = scan?;
            let inputs = samples?.ranked(out, &scan.variants, &scan.failed)?;
            let (written, analysed) = rayon::join(
                || match keep {
                    VariantRows::All => Ok(()),
                    _ => write_variants(out, meta, variant_files, n_seg, keep, &scan.flagged),
                },
                || {
                    (0..n_seg)
                        .into_par_iter()
                        .map(|j| {
                            let rule = rules[j];
                            analyse_segment(path, j, rule, files, &inputs, sensitivity_variants, out)
                        })
                        .collect::<Result<Vec<_>, OutputError>>()
                },
            );
            written?;
            Ok((scan, inputs, analysed?))
        },
    );
    copied?;
    let (scan, inputs, analysed) = analysed?;
    let n_kept = scan.failed.iter().filter(|f| !**f).count();
    let (stats, per_segment): (Vec<SegmentStats>, Vec<SegmentSensitivity>) = analysed.into_iter().unzip();
    let sensitivity = with_part_sensitivity(per_segment, &inputs, n_kept);
    let part_table = part_batch(&scan.part, path.part_scrap_target).map_err(RunError::from)?;
    parquet::write_atomic(out, PART_FILE, &part_table, meta)?;
    write_sensitivity(out, path, &sensitivity, meta)?;
    // segments.parquet last: its presence marks a complete set.
    parquet::write_atomic(
        out,
        parquet::SEGMENTS_FILE,
        &parquet::segments_batch(path, &stats).map_err(RunError::from)?,
        meta,
    )?;
    Ok(Assembled {
        stats,
        part: scan.part,
        sensitivity,
    })
}

/// The per-batch (or per-shard) files [`assemble`] reads, pairwise of the
/// same variants, and what reading them needs: the samples' schema (the
/// study's inputs) and the machine, whose Preston rate `removal` needs.
pub(crate) struct ResultFiles<'a> {
    pub variants: &'a [PathBuf],
    pub samples: &'a [PathBuf],
    pub samples_schema: arrow_schema::SchemaRef,
    pub machine: &'a MachineSpec,
}

/// What [`assemble`] found: each segment's statistics, the part's and the sensitivity.
pub(crate) struct Assembled {
    pub stats: Vec<SegmentStats>,
    pub part: PartStats,
    pub sensitivity: Vec<Sensitivity>,
}

fn corrupt(file: &Path, why: &str) -> DurableError {
    DurableError::CorruptResults(format!("{}: {why}", file.display()))
}

/// The final step of `run` and `merge` after [`assemble`]: the results
/// manifest over the final files (written last: its presence marks
/// complete, verified results).
pub(crate) fn publish(out: &Path) -> Result<(), DurableError> {
    record_in_manifest(out, &RESULT_FILES)?;
    Ok(())
}

/// The final files of a run or merge, as the results manifest lists them.
pub const RESULT_FILES: [&str; 5] = [
    parquet::SEGMENTS_FILE,
    PART_FILE,
    parquet::VARIANTS_FILE,
    parquet::SAMPLES_FILE,
    SENSITIVITY_FILE,
];
