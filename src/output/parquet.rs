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

use crate::engine::{SegmentMetrics, VariantOutcome};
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
    #[error("{path}: {source}")]
    Arrow {
        path: PathBuf,
        #[source]
        source: ArrowError,
    },
}

/// Run metadata stored in every output file's key-value metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct RunMetadata {
    pub entries: Vec<(String, String)>,
}

impl RunMetadata {
    /// The metadata of a run of `study`.
    pub fn new(study: &Study, seed: u64, variants: u64, backend: &str, device: &str, seconds: f64) -> Self {
        let entries = [
            ("grindmc.version", env!("CARGO_PKG_VERSION").to_string()),
            ("grindmc.study_name", study.name.clone()),
            ("grindmc.study_file", study.file.display().to_string()),
            ("grindmc.study_sha256", study.hash.clone()),
            ("grindmc.seed", seed.to_string()),
            ("grindmc.variants", variants.to_string()),
            ("grindmc.backend", backend.to_string()),
            ("grindmc.device", device.to_string()),
            ("grindmc.time_step_s", format!("{:e}", study.solver.time_step)),
            ("grindmc.warmup_steps", study.solver.warmup_steps.to_string()),
            ("grindmc.steps_per_variant", study.steps_per_variant().to_string()),
            ("grindmc.integration_seconds", format!("{seconds:.6}")),
        ];
        RunMetadata {
            entries: entries.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
        }
    }

    pub fn get(&self, key: &str) -> Option<&str> {
        self.entries.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }
}

fn field(name: &str, data_type: DataType, nullable: bool, unit: &str, doc: &str) -> Field {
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

/// The `segments.parquet` batch.
pub fn segments_batch(study: &Study, stats: &[SegmentStats]) -> Result<RecordBatch, ArrowError> {
    let col = |f: fn(&SegmentStats) -> Option<f64>| opt(stats.iter().map(f));
    let columns: Vec<ArrayRef> = vec![
        Arc::new(UInt32Array::from_iter_values(0..stats.len() as u32)),
        Arc::new(StringArray::from_iter_values(
            study.segments.iter().map(|s| s.name.as_str()),
        )),
        Arc::new(BooleanArray::from(
            study.segments.iter().map(|s| s.expect_contact).collect::<Vec<_>>(),
        )),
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
    let final_path = dir.join(name);
    let tmp_path = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let io_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| OutputError::Io { path, source }
    };
    let result = (|| {
        let file = File::create(&tmp_path).map_err(io_err(&tmp_path))?;
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).map_err(|source| {
                OutputError::Parquet {
                    path: tmp_path.clone(),
                    source,
                }
            })?))
            .set_key_value_metadata(Some(
                meta.entries
                    .iter()
                    .map(|(k, v)| KeyValue::new(k.clone(), v.clone()))
                    .collect(),
            ))
            .build();
        let pq = |source| OutputError::Parquet {
            path: tmp_path.clone(),
            source,
        };
        let mut writer = ArrowWriter::try_new(file, batch.schema(), Some(props)).map_err(pq)?;
        writer.write(batch).map_err(pq)?;
        let file = writer.into_inner().map_err(pq)?;
        file.sync_all().map_err(io_err(&tmp_path))?;
        std::fs::rename(&tmp_path, &final_path).map_err(io_err(&final_path))?;
        if let Ok(d) = File::open(dir) {
            // Makes the rename durable; not all platforms allow fsync on a folder.
            let _ = d.sync_all();
        }
        Ok(final_path.clone())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp_path);
    }
    result
}

/// A Parquet file read back whole: its batches and key-value metadata.
pub struct ParquetTable {
    pub schema: SchemaRef,
    pub batches: Vec<RecordBatch>,
    pub metadata: RunMetadata,
}

/// Reads a Parquet file written by grindmc (or any Parquet file).
pub fn read_table(path: &Path) -> Result<ParquetTable, OutputError> {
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
    let reader = builder.build().map_err(pq)?;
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
