//! Parquet output: `segments.parquet`, `variants.parquet`, `samples.parquet`
//! with explicit Arrow schemas, units in field metadata, run metadata in the
//! file's key-value metadata, zstd compression.
//!
//! Files are written under a temporary name in the output folder, fsynced
//! and renamed into place, so a reader never sees a half-written file.

use std::collections::HashMap;
use std::fs::File;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow_schema::{ArrowError, DataType, Field, Schema, SchemaRef};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::errors::ParquetError;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;

use super::atomic::write_atomically;
use crate::model::{SegmentMetrics, VariantOutcome};
use crate::sampling::Sample;
use crate::stats::SegmentStats;
use crate::study::Study;

pub const SEGMENTS_FILE: &str = "segments.parquet";
pub const VARIANTS_FILE: &str = "variants.parquet";
pub const SAMPLES_FILE: &str = "samples.parquet";

/// Writing or reading results failed.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("{path}: {source}")]
    Parquet {
        path: PathBuf,
        #[source]
        source: ParquetError,
    },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("{path}: {source}")]
    Arrow {
        path: PathBuf,
        #[source]
        source: ArrowError,
    },
}

/// A results file's key-value metadata as stored, in order. Typed by
/// [`RunDescription`](super::description::RunDescription).
#[derive(Clone, Debug, PartialEq)]
pub struct RunMetadata {
    pub entries: Vec<(String, String)>,
}

impl RunMetadata {
    /// The value of `key`; [`RunDescription`](super::description::RunDescription) reads them all.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.entries.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }
}

pub(crate) fn field(name: &str, data_type: DataType, nullable: bool, unit: &str, doc: &str) -> Field {
    let mut meta = HashMap::from([("description".to_string(), doc.to_string())]);
    if !unit.is_empty() {
        meta.insert("unit".to_string(), unit.to_string());
    }
    Field::new(name, data_type, nullable).with_metadata(meta)
}

fn f64_field(name: &str, unit: &str, doc: &str) -> Field {
    field(name, DataType::Float64, true, unit, doc)
}

/// Schema of `segments.parquet`.
pub fn segments_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        field(
            "segment",
            DataType::UInt32,
            false,
            "",
            "segment index along the path, from 0",
        ),
        field("segment_name", DataType::Utf8, false, "", "segment name in the study"),
        field("expect_contact", DataType::Boolean, false, "", "false for air moves"),
        field("n_variants", DataType::UInt64, false, "", "variants integrated"),
        field(
            "n_failed",
            DataType::UInt64,
            false,
            "",
            "variants that failed numerically (excluded)",
        ),
        f64_field("p_loss", "1", "share of variants with contact loss in this segment"),
        f64_field("p_loss_lo", "1", "Wilson 95 % interval, lower end"),
        f64_field("p_loss_hi", "1", "Wilson 95 % interval, upper end"),
        f64_field("loss_time_mean", "s", "mean time without contact"),
        f64_field("longest_loss_p95", "s", "95 % quantile of the longest loss"),
        f64_field("fn_min", "N", "minimum normal force over all variants"),
        f64_field("fn_max", "N", "maximum normal force over all variants"),
        f64_field("fn_min_p01", "N", "1 % quantile of fn_min"),
        f64_field("fn_min_p05", "N", "5 % quantile of fn_min"),
        f64_field("fn_min_p50", "N", "median of fn_min"),
        f64_field("fn_max_p50", "N", "median of fn_max"),
        f64_field("fn_max_p95", "N", "95 % quantile of fn_max"),
        f64_field("fn_max_p99", "N", "99 % quantile of fn_max"),
        f64_field("fn_mean_mean", "N", "mean of fn_mean"),
        f64_field("fn_mean_sd", "N", "sample sd of fn_mean"),
        f64_field("impulse_mean", "N*s", "mean of impulse"),
        f64_field("impulse_sd", "N*s", "sample sd of impulse"),
        f64_field(
            "removal_mean",
            "m^3",
            "mean of removal (null without a Preston coefficient)",
        ),
        f64_field("removal_sd", "m^3", "sample sd of removal"),
        f64_field(
            "fn_max_limit",
            "N",
            "the segment's fn_max_limit in the study (null if none)",
        ),
        f64_field("p_over", "1", "share of variants whose fn_max exceeds fn_max_limit"),
        f64_field("p_over_lo", "1", "Wilson 95 % interval of p_over, lower end"),
        f64_field("p_over_hi", "1", "Wilson 95 % interval of p_over, upper end"),
    ]))
}

/// Schema of `variants.parquet`.
pub fn variants_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        field("variant", DataType::UInt64, false, "", "variant index"),
        field("segment", DataType::UInt32, false, "", "segment index"),
        field(
            "failed",
            DataType::Boolean,
            false,
            "",
            "the variant failed numerically; its metrics are null",
        ),
        field("lost", DataType::Boolean, true, "", "any step end with Fn = 0"),
        f64_field("loss_time", "s", "time with Fn = 0"),
        f64_field("longest_loss", "s", "longest run of Fn = 0"),
        f64_field(
            "first_loss",
            "s",
            "time from segment start to the first Fn = 0 (null if none)",
        ),
        f64_field("fn_min", "N", "minimum normal force"),
        f64_field("fn_max", "N", "maximum normal force"),
        f64_field("fn_mean", "N", "mean normal force"),
        f64_field("fn_rms", "N", "RMS normal force"),
        f64_field("ft_max", "N", "maximum tangential force mu*Fn"),
        f64_field("impulse", "N*s", "sum of Fn*dt"),
        f64_field("removal", "m^3", "Preston removal Kp*v_belt*impulse (null without Kp)"),
        field(
            "failure",
            DataType::Utf8,
            true,
            "",
            "why the variant failed (null unless failed)",
        ),
        f64_field("failure_time", "s", "path time of the failure (negative: warm-up)"),
    ]))
}

/// Schema of `samples.parquet` for a study's inputs.
pub fn samples_schema(study: &Study) -> SchemaRef {
    let mut fields = vec![field("variant", DataType::UInt64, false, "", "variant index")];
    fields.extend(study.inputs.iter().map(|input| {
        field(
            &input.key,
            DataType::Float64,
            false,
            input.unit,
            "sampled input, SI units",
        )
    }));
    Arc::new(Schema::new(fields))
}

fn opt(values: impl Iterator<Item = Option<f64>>) -> ArrayRef {
    Arc::new(values.collect::<Float64Array>())
}

/// Names and `expect_contact` of a path's segments: all that the segment
/// table needs besides the statistics (a merge has no study file).
#[derive(Clone, Debug, PartialEq)]
pub struct PathSegments {
    pub names: Vec<String>,
    pub expect_contact: Vec<bool>,
    /// `fn_max_limit` per segment, N.
    pub fn_max_limit: Vec<Option<f64>>,
}

impl PathSegments {
    pub fn of(study: &Study) -> Self {
        PathSegments {
            names: study.segments.iter().map(|s| s.name.clone()).collect(),
            expect_contact: study.segments.iter().map(|s| s.expect_contact).collect(),
            fn_max_limit: study.segments.iter().map(|s| s.fn_max_limit).collect(),
        }
    }

    /// Reads them back from a `segments.parquet` batch.
    pub fn from_batch(batch: &RecordBatch) -> Result<Self, String> {
        use arrow_array::Array;
        let names = column::<StringArray>(batch, "segment_name")?;
        let expect = column::<BooleanArray>(batch, "expect_contact")?;
        let limit = column::<Float64Array>(batch, "fn_max_limit")?;
        Ok(PathSegments {
            names: (0..batch.num_rows()).map(|r| names.value(r).to_string()).collect(),
            expect_contact: (0..batch.num_rows()).map(|r| expect.value(r)).collect(),
            fn_max_limit: (0..batch.num_rows())
                .map(|r| (!limit.is_null(r)).then(|| limit.value(r)))
                .collect(),
        })
    }
}

/// Reads the statistics back from a `segments.parquet` batch (the inverse
/// of [`segments_batch`]).
pub fn segment_stats_from_batch(batch: &RecordBatch) -> Result<Vec<SegmentStats>, String> {
    use arrow_array::Array;
    let count = |name: &str| column::<UInt64Array>(batch, name);
    let (n_variants, n_failed) = (count("n_variants")?, count("n_failed")?);
    let f = |name: &str| -> Result<Vec<Option<f64>>, String> {
        let c = column::<Float64Array>(batch, name)?;
        Ok((0..batch.num_rows())
            .map(|r| (!c.is_null(r)).then(|| c.value(r)))
            .collect())
    };
    let names = [
        "p_loss",
        "p_loss_lo",
        "p_loss_hi",
        "loss_time_mean",
        "longest_loss_p95",
        "fn_min",
        "fn_max",
        "fn_min_p01",
        "fn_min_p05",
        "fn_min_p50",
        "fn_max_p50",
        "fn_max_p95",
        "fn_max_p99",
        "fn_mean_mean",
        "fn_mean_sd",
        "impulse_mean",
        "impulse_sd",
        "removal_mean",
        "removal_sd",
        "fn_max_limit",
        "p_over",
        "p_over_lo",
        "p_over_hi",
    ];
    let cols: Vec<Vec<Option<f64>>> = names.iter().map(|n| f(n)).collect::<Result<_, _>>()?;
    Ok((0..batch.num_rows())
        .map(|r| {
            let v = |k: usize| cols[k][r];
            SegmentStats {
                n_variants: n_variants.value(r),
                n_failed: n_failed.value(r),
                p_loss: v(0),
                p_loss_lo: v(1),
                p_loss_hi: v(2),
                loss_time_mean: v(3),
                longest_loss_p95: v(4),
                fn_min: v(5),
                fn_max: v(6),
                fn_min_p01: v(7),
                fn_min_p05: v(8),
                fn_min_p50: v(9),
                fn_max_p50: v(10),
                fn_max_p95: v(11),
                fn_max_p99: v(12),
                fn_mean_mean: v(13),
                fn_mean_sd: v(14),
                impulse_mean: v(15),
                impulse_sd: v(16),
                removal_mean: v(17),
                removal_sd: v(18),
                fn_max_limit: v(19),
                p_over: v(20),
                p_over_lo: v(21),
                p_over_hi: v(22),
            }
        })
        .collect())
}

/// The `segments.parquet` batch.
pub fn segments_batch(path: &PathSegments, stats: &[SegmentStats]) -> Result<RecordBatch, ArrowError> {
    let col = |f: fn(&SegmentStats) -> Option<f64>| opt(stats.iter().map(f));
    let columns: Vec<ArrayRef> = vec![
        Arc::new(UInt32Array::from_iter_values(0..stats.len() as u32)),
        Arc::new(StringArray::from_iter_values(path.names.iter())),
        Arc::new(BooleanArray::from(path.expect_contact.clone())),
        Arc::new(UInt64Array::from_iter_values(stats.iter().map(|s| s.n_variants))),
        Arc::new(UInt64Array::from_iter_values(stats.iter().map(|s| s.n_failed))),
        col(|s| s.p_loss),
        col(|s| s.p_loss_lo),
        col(|s| s.p_loss_hi),
        col(|s| s.loss_time_mean),
        col(|s| s.longest_loss_p95),
        col(|s| s.fn_min),
        col(|s| s.fn_max),
        col(|s| s.fn_min_p01),
        col(|s| s.fn_min_p05),
        col(|s| s.fn_min_p50),
        col(|s| s.fn_max_p50),
        col(|s| s.fn_max_p95),
        col(|s| s.fn_max_p99),
        col(|s| s.fn_mean_mean),
        col(|s| s.fn_mean_sd),
        col(|s| s.impulse_mean),
        col(|s| s.impulse_sd),
        col(|s| s.removal_mean),
        col(|s| s.removal_sd),
        col(|s| s.fn_max_limit),
        col(|s| s.p_over),
        col(|s| s.p_over_lo),
        col(|s| s.p_over_hi),
    ];
    RecordBatch::try_new(segments_schema(), columns)
}

/// The `variants.parquet` batch: one row per variant and segment.
pub fn variants_batch(outcomes: &[VariantOutcome], n_segments: usize) -> Result<RecordBatch, ArrowError> {
    let rows = outcomes.len() * n_segments;
    let metric = |o: &VariantOutcome, j: usize| -> Option<SegmentMetrics> { o.segments.get(j).copied() };
    let each = || outcomes.iter().flat_map(move |o| (0..n_segments).map(move |j| (o, j)));
    let col = |f: fn(&SegmentMetrics) -> Option<f64>| opt(each().map(|(o, j)| metric(o, j).and_then(|m| f(&m))));
    let mut variant = Vec::with_capacity(rows);
    let mut segment = Vec::with_capacity(rows);
    let mut failed = Vec::with_capacity(rows);
    let mut lost = Vec::with_capacity(rows);
    for (o, j) in each() {
        variant.push(o.index);
        segment.push(j as u32);
        failed.push(o.failure.is_some());
        lost.push(metric(o, j).map(|m| m.lost));
    }
    let columns: Vec<ArrayRef> = vec![
        Arc::new(UInt64Array::from(variant)),
        Arc::new(UInt32Array::from(segment)),
        Arc::new(BooleanArray::from(failed)),
        Arc::new(BooleanArray::from(lost)),
        col(|m| Some(m.loss_time)),
        col(|m| Some(m.longest_loss)),
        col(|m| m.first_loss),
        col(|m| Some(m.fn_min)),
        col(|m| Some(m.fn_max)),
        col(|m| Some(m.fn_mean)),
        col(|m| Some(m.fn_rms)),
        col(|m| Some(m.ft_max)),
        col(|m| Some(m.impulse)),
        col(|m| m.removal),
        Arc::new(
            each()
                .map(|(o, _)| o.failure.map(|f| f.reason()))
                .collect::<StringArray>(),
        ),
        opt(each().map(|(o, _)| o.failure.map(|f| f.time()))),
    ];
    RecordBatch::try_new(variants_schema(), columns)
}

/// The `samples.parquet` batch: one row per variant.
pub fn samples_batch(study: &Study, samples: &[Sample]) -> Result<RecordBatch, ArrowError> {
    let mut columns: Vec<ArrayRef> = vec![Arc::new(UInt64Array::from_iter_values(samples.iter().map(|s| s.index)))];
    for k in 0..study.inputs.len() {
        columns.push(Arc::new(Float64Array::from_iter_values(
            samples.iter().map(|s| s.values[k]),
        )));
    }
    RecordBatch::try_new(samples_schema(study), columns)
}

/// Writes one batch to `dir/name` atomically: temporary file, fsync, rename.
pub fn write_atomic(dir: &Path, name: &str, batch: &RecordBatch, meta: &RunMetadata) -> Result<PathBuf, OutputError> {
    write_stream_atomic(dir, name, batch.schema(), meta, &mut std::iter::once(Ok(batch.clone())))
}

/// A Parquet file read back whole: its batches and key-value metadata.
pub struct ParquetTable {
    pub schema: SchemaRef,
    pub batches: Vec<RecordBatch>,
    pub metadata: RunMetadata,
}

/// Reads a Parquet file written by grindmc (or any Parquet file) whole.
pub fn read_table(path: &Path) -> Result<ParquetTable, OutputError> {
    let (metadata, schema, reader) = open_reader(path)?;
    let batches = reader
        .collect::<Result<Vec<_>, _>>()
        .map_err(|source| OutputError::Arrow {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(ParquetTable {
        schema,
        batches,
        metadata,
    })
}

pub(crate) fn column<'a, T: 'static>(batch: &'a RecordBatch, name: &str) -> Result<&'a T, String> {
    batch
        .column_by_name(name)
        .ok_or_else(|| format!("column `{name}` is missing"))?
        .as_any()
        .downcast_ref::<T>()
        .ok_or_else(|| format!("column `{name}` has the wrong type"))
}

/// One row of `variants.parquet`.
#[derive(Clone, Debug, PartialEq)]
pub struct VariantRow {
    pub variant: u64,
    pub segment: u32,
    /// `None` for a failed variant.
    pub metrics: Option<SegmentMetrics>,
    /// Reason and path time (s) of a failure.
    pub failure: Option<(String, f64)>,
}

/// Decodes a `variants.parquet` batch (as written by [`variants_batch`]).
pub fn variant_rows(batch: &RecordBatch) -> Result<Vec<VariantRow>, String> {
    use arrow_array::Array;
    let variant = column::<UInt64Array>(batch, "variant")?;
    let segment = column::<UInt32Array>(batch, "segment")?;
    let failed = column::<BooleanArray>(batch, "failed")?;
    let lost = column::<BooleanArray>(batch, "lost")?;
    let names = [
        "loss_time",
        "longest_loss",
        "first_loss",
        "fn_min",
        "fn_max",
        "fn_mean",
        "fn_rms",
        "ft_max",
        "impulse",
        "removal",
    ];
    let f: Vec<&Float64Array> = names
        .iter()
        .map(|n| column::<Float64Array>(batch, n))
        .collect::<Result<_, _>>()?;
    let get = |c: &Float64Array, row: usize| (!c.is_null(row)).then(|| c.value(row));
    let failure = column::<StringArray>(batch, "failure")?;
    let failure_time = column::<Float64Array>(batch, "failure_time")?;
    (0..batch.num_rows())
        .map(|row| {
            let metrics = if failed.value(row) {
                None
            } else {
                let need = |k: usize| {
                    get(f[k], row)
                        .ok_or_else(|| format!("row {row}: `{}` is null for a variant that did not fail", names[k]))
                };
                Some(SegmentMetrics {
                    lost: !lost.is_null(row) && lost.value(row),
                    loss_time: need(0)?,
                    longest_loss: need(1)?,
                    first_loss: get(f[2], row),
                    fn_min: need(3)?,
                    fn_max: need(4)?,
                    fn_mean: need(5)?,
                    fn_rms: need(6)?,
                    ft_max: need(7)?,
                    impulse: need(8)?,
                    removal: get(f[9], row),
                })
            };
            Ok(VariantRow {
                variant: variant.value(row),
                segment: segment.value(row),
                metrics,
                failure: (!failure.is_null(row)).then(|| {
                    (
                        failure.value(row).to_string(),
                        get(failure_time, row).unwrap_or(f64::NAN),
                    )
                }),
            })
        })
        .collect()
}

/// Opens a Parquet file for streaming reads of its record batches.
pub fn open_reader(
    path: &Path,
) -> Result<
    (
        RunMetadata,
        SchemaRef,
        parquet::arrow::arrow_reader::ParquetRecordBatchReader,
    ),
    OutputError,
> {
    let pq = |source| OutputError::Parquet {
        path: path.to_path_buf(),
        source,
    };
    let file = File::open(path).map_err(|source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(pq)?;
    let metadata = RunMetadata {
        entries: builder
            .metadata()
            .file_metadata()
            .key_value_metadata()
            .map(|kv| {
                kv.iter()
                    .map(|e| (e.key.clone(), e.value.clone().unwrap_or_default()))
                    .collect()
            })
            .unwrap_or_default(),
    };
    let schema = builder.schema().clone();
    let reader = builder.with_batch_size(65_536).build().map_err(pq)?;
    Ok((metadata, schema, reader))
}

/// Writes record batches streamed from `batches` to `dir/name` atomically
/// (temporary file, fsync, rename), one row group per input batch or more.
pub fn write_stream_atomic(
    dir: &Path,
    name: &str,
    schema: SchemaRef,
    meta: &RunMetadata,
    batches: &mut dyn Iterator<Item = Result<RecordBatch, OutputError>>,
) -> Result<PathBuf, OutputError> {
    let final_path = dir.join(name);
    write_atomically(&final_path, |file| {
        let pq = |source| OutputError::Parquet {
            path: final_path.clone(),
            source,
        };
        let mut writer = ArrowWriter::try_new(file, schema, Some(writer_properties(meta))).map_err(pq)?;
        for batch in batches {
            writer.write(&batch?).map_err(pq)?;
        }
        writer.close().map_err(pq)?;
        Ok(())
    })?;
    Ok(final_path)
}

/// Rows per row group: the writer buffers one row group, so this bounds the
/// memory of writing a file of any size.
const ROW_GROUP_ROWS: usize = 131_072;

fn writer_properties(meta: &RunMetadata) -> WriterProperties {
    WriterProperties::builder()
        .set_max_row_group_row_count(Some(ROW_GROUP_ROWS))
        .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).unwrap_or_default()))
        .set_key_value_metadata(Some(
            meta.entries
                .iter()
                .map(|(k, v)| KeyValue::new(k.clone(), v.clone()))
                .collect(),
        ))
        .build()
}
