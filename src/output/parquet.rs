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

use arrow_array::builder::Float64Builder;
use arrow_array::{ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow_schema::{ArrowError, DataType, Field, Schema, SchemaRef};
use parquet::arrow::arrow_reader::{ArrowReaderMetadata, ParquetRecordBatchReaderBuilder};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::errors::ParquetError;
use parquet::file::metadata::{KeyValue, RowGroupMetaData, SortingColumn};
use parquet::file::properties::WriterProperties;
use parquet::file::statistics::Statistics;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::ColumnPath;

use super::atomic::write_atomically;
use crate::model::{SegmentMetrics, VariantOutcome};
use crate::sampling::Sample;
use crate::stats::verdict::{judge, Verdict};
use crate::stats::{ForceWindow, SegmentRule, SegmentStats};
use crate::study::{SegmentTargets, Study};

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

/// One statistic column of a statistics file (`segments.parquet`,
/// `part.parquet`): its name, unit and meaning, and the field of the
/// statistics struct `T` it holds. Each file's schema, writer and reader are
/// all built from its one list of these.
pub(crate) struct StatColumn<T> {
    pub name: &'static str,
    pub unit: &'static str,
    pub doc: &'static str,
    pub get: fn(&T) -> Option<f64>,
    pub set: fn(&mut T, Option<f64>),
}

impl<T> StatColumn<T> {
    pub fn field(&self) -> Field {
        f64_field(self.name, self.unit, self.doc)
    }
}

macro_rules! stat_column {
    ($field:ident, $unit:literal, $doc:literal) => {
        $crate::output::parquet::StatColumn {
            name: stringify!($field),
            unit: $unit,
            doc: $doc,
            get: |s| s.$field,
            set: |s, v| s.$field = v,
        }
    };
}
pub(crate) use stat_column;

/// The statistic columns of `segments.parquet`, in file order, after
/// `segment`, `segment_name`, `expect_contact`, `duration`, `n_variants`
/// and `n_failed`.
const SEGMENT_STAT_COLUMNS: [StatColumn<SegmentStats>; 27] = [
    stat_column!(p_loss, "1", "share of variants with contact loss in this segment"),
    stat_column!(p_loss_lo, "1", "Wilson 95 % interval, lower end"),
    stat_column!(p_loss_hi, "1", "Wilson 95 % interval, upper end"),
    stat_column!(loss_time_mean, "s", "mean time without contact"),
    stat_column!(longest_loss_p95, "s", "95 % quantile of the longest loss"),
    stat_column!(fn_min, "N", "minimum normal force over all variants"),
    stat_column!(fn_max, "N", "maximum normal force over all variants"),
    stat_column!(fn_min_p01, "N", "1 % quantile of fn_min"),
    stat_column!(fn_min_p05, "N", "5 % quantile of fn_min"),
    stat_column!(fn_min_p50, "N", "median of fn_min"),
    stat_column!(fn_max_p50, "N", "median of fn_max"),
    stat_column!(fn_max_p95, "N", "95 % quantile of fn_max"),
    stat_column!(fn_max_p99, "N", "99 % quantile of fn_max"),
    stat_column!(fn_mean_mean, "N", "mean of fn_mean"),
    stat_column!(fn_mean_sd, "N", "sample sd of fn_mean"),
    stat_column!(impulse_mean, "N*s", "mean of impulse"),
    stat_column!(impulse_sd, "N*s", "sample sd of impulse"),
    stat_column!(
        removal_mean,
        "m^3",
        "mean of removal (null without a Preston coefficient)"
    ),
    stat_column!(removal_sd, "m^3", "sample sd of removal"),
    stat_column!(
        fn_max_limit,
        "N",
        "the segment's fn_max_limit in the study (null if none)"
    ),
    stat_column!(p_over, "1", "share of variants whose fn_max exceeds fn_max_limit"),
    stat_column!(p_over_lo, "1", "Wilson 95 % interval of p_over, lower end"),
    stat_column!(p_over_hi, "1", "Wilson 95 % interval of p_over, upper end"),
    stat_column!(
        fn_min_limit,
        "N",
        "the segment's fn_min_limit in the study (null if none)"
    ),
    stat_column!(
        p_under,
        "1",
        "share of variants whose fn_min falls below fn_min_limit (contact loss included)"
    ),
    stat_column!(p_under_lo, "1", "Wilson 95 % interval of p_under, lower end"),
    stat_column!(p_under_hi, "1", "Wilson 95 % interval of p_under, upper end"),
];

/// A share of `segments.parquet` that a target can bound: its column, the
/// target in [`SegmentTargets`] and the share with its interval in
/// [`SegmentStats`]. Each gets a `target_<share>` and a `verdict_<share>`
/// column after the statistics.
pub(crate) struct TargetedShare {
    pub share: &'static str,
    pub target: fn(&SegmentTargets) -> Option<f64>,
    pub set_target: fn(&mut SegmentTargets, Option<f64>),
    /// The share, its interval's lower and upper end.
    pub value: fn(&SegmentStats) -> [Option<f64>; 3],
}

pub(crate) const TARGETED_SHARES: [TargetedShare; 3] = [
    TargetedShare {
        share: "p_loss",
        target: |t| t.p_loss,
        set_target: |t, v| t.p_loss = v,
        value: |s| [s.p_loss, s.p_loss_lo, s.p_loss_hi],
    },
    TargetedShare {
        share: "p_over",
        target: |t| t.p_over,
        set_target: |t, v| t.p_over = v,
        value: |s| [s.p_over, s.p_over_lo, s.p_over_hi],
    },
    TargetedShare {
        share: "p_under",
        target: |t| t.p_under,
        set_target: |t, v| t.p_under = v,
        value: |s| [s.p_under, s.p_under_lo, s.p_under_hi],
    },
];

impl TargetedShare {
    /// The verdict on this share of `stats` against the segment's target.
    pub fn verdict(&self, targets: &SegmentTargets, stats: &SegmentStats) -> Option<Verdict> {
        let [_, lo, hi] = (self.value)(stats);
        judge(lo, hi, (self.target)(targets))
    }

    fn target_field(&self) -> Field {
        f64_field(
            &format!("target_{}", self.share),
            "1",
            "the segment's target for this share (null if none)",
        )
    }

    fn verdict_field(&self) -> Field {
        field(
            &format!("verdict_{}", self.share),
            DataType::Utf8,
            true,
            "",
            "pass (95 % interval at or below the target), fail (above it) or undecided; null without a target",
        )
    }
}

/// Reads one statistic of a segment.
pub(crate) type StatGetter = fn(&SegmentStats) -> Option<f64>;

/// The fields and getters of the named `segments.parquet` statistics, in
/// the order given (for tables that keep some of them, like `sweep.parquet`).
pub(crate) fn segment_stat_columns(names: &[&str]) -> Vec<(Field, StatGetter)> {
    names
        .iter()
        .filter_map(|n| SEGMENT_STAT_COLUMNS.iter().find(|c| c.name == *n))
        .map(|c| (c.field(), c.get))
        .collect()
}

/// Schema of `segments.parquet`.
pub(crate) fn segments_schema() -> SchemaRef {
    let mut fields = vec![
        field(
            "segment",
            DataType::UInt32,
            false,
            "",
            "segment index along the path, from 0",
        ),
        field("segment_name", DataType::Utf8, false, "", "segment name in the study"),
        field("expect_contact", DataType::Boolean, false, "", "false for air moves"),
        field(
            "duration",
            DataType::Float64,
            false,
            "s",
            "the segment's duration as integrated: its steps times the time step",
        ),
        field("n_variants", DataType::UInt64, false, "", "variants integrated"),
        field(
            "n_failed",
            DataType::UInt64,
            false,
            "",
            "variants that failed numerically (excluded)",
        ),
    ];
    fields.extend(SEGMENT_STAT_COLUMNS.iter().map(StatColumn::field));
    for t in &TARGETED_SHARES {
        fields.push(t.target_field());
        fields.push(t.verdict_field());
    }
    Arc::new(Schema::new(fields))
}

/// One f64 metric column of `variants.parquet` and the field of
/// [`SegmentMetrics`] it holds; `optional` columns may be null for a
/// variant that did not fail. Schema, writer and reader are built from
/// [`METRIC_COLUMNS`].
struct MetricColumn {
    name: &'static str,
    unit: &'static str,
    doc: &'static str,
    optional: bool,
    get: fn(&SegmentMetrics) -> Option<f64>,
    set: fn(&mut SegmentMetrics, Option<f64>),
}

macro_rules! metric_column {
    ($field:ident, $unit:literal, $doc:literal) => {
        MetricColumn {
            name: stringify!($field),
            unit: $unit,
            doc: $doc,
            optional: false,
            get: |m| Some(m.$field),
            set: |m, v| m.$field = v.unwrap_or(f64::NAN),
        }
    };
    ($field:ident, $unit:literal, $doc:literal, optional) => {
        MetricColumn {
            name: stringify!($field),
            unit: $unit,
            doc: $doc,
            optional: true,
            get: |m| m.$field,
            set: |m, v| m.$field = v,
        }
    };
}

/// The metric columns of `variants.parquet`, in file order, after
/// `variant`, `segment`, `failed` and `lost`. The metrics derived exactly
/// from these ([`DERIVED_METRICS`]) are not stored.
const METRIC_COLUMNS: [MetricColumn; 7] = [
    metric_column!(loss_time, "s", "time with Fn = 0"),
    metric_column!(longest_loss, "s", "longest run of Fn = 0"),
    metric_column!(
        first_loss,
        "s",
        "time from segment start to the first Fn = 0 (null if none)",
        optional
    ),
    metric_column!(fn_min, "N", "minimum normal force"),
    metric_column!(fn_max, "N", "maximum normal force"),
    metric_column!(fn_rms, "N", "RMS normal force"),
    metric_column!(impulse, "N*s", "integral of Fn dt (trapezoidal rule)"),
];

/// The metrics of [`SegmentMetrics`] that `variants.parquet` does not
/// store, each with how a reader derives it exactly (bit for bit) from
/// what the results hold (docs/model.md §9); the file's Arrow schema
/// carries this list ([`DERIVED_METRICS_KEY`]). A reader of the file gets them NaN (`removal`:
/// none) until [`SegmentMetrics::with_derived_from_impulse`] fills in the
/// two that the statistics read.
pub const DERIVED_METRICS: [(&str, &str); 3] = [
    (
        "fn_mean",
        "impulse / duration (N; duration of segments.parquet, the segment's steps * time step)",
    ),
    (
        "ft_max",
        "mu * fn_max (N; mu: samples.parquet's machine.mu, or the study's machine.mu where it is fixed)",
    ),
    (
        "removal",
        "(preston * belt_speed) * impulse (m^3; each from samples.parquet or the study where fixed; none without preston)",
    ),
];

/// Schema of `variants.parquet`.
pub(crate) fn variants_schema() -> SchemaRef {
    let mut fields = vec![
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
    ];
    fields.extend(METRIC_COLUMNS.iter().map(|c| f64_field(c.name, c.unit, c.doc)));
    fields.push(field(
        "failure",
        DataType::Utf8,
        true,
        "",
        "why the variant failed (null unless failed)",
    ));
    fields.push(f64_field(
        "failure_time",
        "s",
        "path time of the failure (negative: warm-up)",
    ));
    let derived = DERIVED_METRICS
        .iter()
        .map(|(name, rule)| format!("{name} = {rule}"))
        .collect::<Vec<_>>()
        .join("\n");
    let metadata = std::collections::HashMap::from([(DERIVED_METRICS_KEY.to_string(), derived)]);
    Arc::new(Schema::new(fields).with_metadata(metadata))
}

/// The key of `variants.parquet`'s schema metadata that lists
/// [`DERIVED_METRICS`], one `name = rule` per line.
pub const DERIVED_METRICS_KEY: &str = "grindmc.derived_metrics";

/// Schema of `samples.parquet` for a study's inputs.
pub(crate) fn samples_schema(study: &Study) -> SchemaRef {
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

/// Names, `expect_contact` and force limits of a path's segments: all that
/// the segment and part tables need besides the variants (a merge has no
/// study file).
#[derive(Clone, Debug, PartialEq)]
pub struct PathSegments {
    pub names: Vec<String>,
    pub expect_contact: Vec<bool>,
    /// `fn_max_limit` per segment, N.
    pub fn_max_limit: Vec<Option<f64>>,
    /// `fn_min_limit` per segment, N.
    pub fn_min_limit: Vec<Option<f64>>,
    /// The targets of every segment.
    pub targets: Vec<SegmentTargets>,
    /// Every segment's duration as integrated (steps · Δt), s.
    pub durations: Vec<f64>,
    /// The target of the part's scrap share (`part.parquet`).
    pub part_scrap_target: Option<f64>,
}

impl PathSegments {
    pub fn of(study: &Study) -> Self {
        PathSegments {
            names: study.segments.iter().map(|s| s.name.clone()).collect(),
            expect_contact: study.segments.iter().map(|s| s.expect_contact).collect(),
            fn_max_limit: study.segments.iter().map(|s| s.fn_max_limit).collect(),
            fn_min_limit: study.segments.iter().map(|s| s.fn_min_limit).collect(),
            targets: study.segments.iter().map(|s| s.targets).collect(),
            part_scrap_target: study.part_scrap_target,
            durations: study
                .segments
                .iter()
                .map(|s| s.steps as f64 * study.solver.time_step)
                .collect(),
        }
    }

    /// Segment `j`'s force window.
    pub fn window(&self, j: usize) -> ForceWindow {
        ForceWindow {
            min: self.fn_min_limit[j],
            max: self.fn_max_limit[j],
        }
    }

    /// Every segment's force window, in path order.
    pub fn windows(&self) -> Vec<ForceWindow> {
        (0..self.names.len()).map(|j| self.window(j)).collect()
    }

    /// What judging a part needs of every segment, in path order.
    pub fn part_rules(&self) -> Vec<SegmentRule> {
        (0..self.names.len())
            .map(|j| SegmentRule {
                expect_contact: self.expect_contact[j],
                window: self.window(j),
            })
            .collect()
    }

    /// Reads them back from a `segments.parquet` batch; the part's target
    /// is in `part.parquet` and left `None` here.
    pub(crate) fn from_batch(batch: &RecordBatch) -> Result<Self, String> {
        use arrow_array::Array;
        let names = column::<StringArray>(batch, "segment_name")?;
        let expect = column::<BooleanArray>(batch, "expect_contact")?;
        let limit = |name: &str| -> Result<Vec<Option<f64>>, String> {
            let c = column::<Float64Array>(batch, name)?;
            Ok((0..batch.num_rows())
                .map(|r| (!c.is_null(r)).then(|| c.value(r)))
                .collect())
        };
        let mut targets = vec![SegmentTargets::default(); batch.num_rows()];
        for t in &TARGETED_SHARES {
            for (row, value) in limit(&format!("target_{}", t.share))?.into_iter().enumerate() {
                (t.set_target)(&mut targets[row], value);
            }
        }
        Ok(PathSegments {
            names: (0..batch.num_rows()).map(|r| names.value(r).to_string()).collect(),
            expect_contact: (0..batch.num_rows()).map(|r| expect.value(r)).collect(),
            fn_max_limit: limit("fn_max_limit")?,
            fn_min_limit: limit("fn_min_limit")?,
            targets,
            part_scrap_target: None,
            durations: limit("duration")?.into_iter().map(|d| d.unwrap_or(f64::NAN)).collect(),
        })
    }
}

/// Reads the statistics back from a `segments.parquet` batch (the inverse
/// of [`segments_batch`]), every column by name.
pub(crate) fn segment_stats_from_batch(batch: &RecordBatch) -> Result<Vec<SegmentStats>, String> {
    use arrow_array::Array;
    let count = |name: &str| column::<UInt64Array>(batch, name);
    let (n_variants, n_failed) = (count("n_variants")?, count("n_failed")?);
    let columns: Vec<&Float64Array> = SEGMENT_STAT_COLUMNS
        .iter()
        .map(|c| column::<Float64Array>(batch, c.name))
        .collect::<Result<_, _>>()?;
    Ok((0..batch.num_rows())
        .map(|r| {
            let mut stats = SegmentStats {
                n_variants: n_variants.value(r),
                n_failed: n_failed.value(r),
                ..SegmentStats::default()
            };
            for (spec, c) in SEGMENT_STAT_COLUMNS.iter().zip(&columns) {
                (spec.set)(&mut stats, (!c.is_null(r)).then(|| c.value(r)));
            }
            stats
        })
        .collect())
}

/// The `segments.parquet` batch.
pub(crate) fn segments_batch(path: &PathSegments, stats: &[SegmentStats]) -> Result<RecordBatch, ArrowError> {
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(UInt32Array::from_iter_values(0..stats.len() as u32)),
        Arc::new(StringArray::from_iter_values(path.names.iter())),
        Arc::new(BooleanArray::from(path.expect_contact.clone())),
        Arc::new(Float64Array::from(path.durations.clone())),
        Arc::new(UInt64Array::from_iter_values(stats.iter().map(|s| s.n_variants))),
        Arc::new(UInt64Array::from_iter_values(stats.iter().map(|s| s.n_failed))),
    ];
    columns.extend(SEGMENT_STAT_COLUMNS.iter().map(|c| opt(stats.iter().map(c.get))));
    for t in &TARGETED_SHARES {
        columns.push(opt(path.targets.iter().map(t.target)));
        let verdicts = path
            .targets
            .iter()
            .zip(stats)
            .map(|(g, s)| t.verdict(g, s).map(Verdict::name));
        columns.push(Arc::new(verdicts.collect::<StringArray>()));
    }
    RecordBatch::try_new(segments_schema(), columns)
}

/// The `variants.parquet` batch: one row per variant and segment, in the
/// file's order ([`VARIANTS_SORTED_BY`]: by segment, then variant;
/// `outcomes` are in variant order).
pub(crate) fn variants_batch(outcomes: &[VariantOutcome], n_segments: usize) -> Result<RecordBatch, ArrowError> {
    let rows = outcomes.len() * n_segments;
    // Each column is written segment by segment, each segment's values in
    // variant order, reading the metrics in place (a column at a time: no
    // copy of a row's metrics).
    let each = || (0..n_segments).flat_map(move |j| outcomes.iter().map(move |o| (o, j)));
    let f64_column = |value: &dyn Fn(&VariantOutcome, usize) -> Option<f64>| -> ArrayRef {
        let mut column = Float64Builder::with_capacity(rows);
        for j in 0..n_segments {
            for o in outcomes {
                column.append_option(value(o, j));
            }
        }
        Arc::new(column.finish())
    };
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(UInt64Array::from_iter_values(each().map(|(o, _)| o.index))),
        Arc::new(UInt32Array::from_iter_values(each().map(|(_, j)| j as u32))),
        Arc::new(BooleanArray::from(
            each().map(|(o, _)| o.failure.is_some()).collect::<Vec<_>>(),
        )),
        Arc::new(BooleanArray::from_iter(
            each().map(|(o, j)| o.segments.get(j).map(|m| m.lost)),
        )),
    ];
    for c in &METRIC_COLUMNS {
        columns.push(f64_column(&|o, j| o.segments.get(j).and_then(c.get)));
    }
    columns.push(Arc::new(
        each()
            .map(|(o, _)| o.failure.map(|f| f.reason()))
            .collect::<StringArray>(),
    ));
    columns.push(f64_column(&|o, _| o.failure.map(|f| f.time())));
    RecordBatch::try_new(variants_schema(), columns)
}

/// The `samples.parquet` batch: one row per variant.
pub(crate) fn samples_batch(study: &Study, samples: &[Sample]) -> Result<RecordBatch, ArrowError> {
    let mut columns: Vec<ArrayRef> = vec![Arc::new(UInt64Array::from_iter_values(samples.iter().map(|s| s.index)))];
    for k in 0..study.inputs.len() {
        columns.push(Arc::new(Float64Array::from_iter_values(
            samples.iter().map(|s| s.values[k]),
        )));
    }
    RecordBatch::try_new(samples_schema(study), columns)
}

/// Writes one batch to `dir/name` atomically: temporary file, fsync, rename.
pub(crate) fn write_atomic(
    dir: &Path,
    name: &str,
    batch: &RecordBatch,
    meta: &RunMetadata,
) -> Result<PathBuf, OutputError> {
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
pub(crate) struct VariantRow {
    pub variant: u64,
    pub segment: u32,
    /// `None` for a failed variant.
    pub metrics: Option<SegmentMetrics>,
    /// Reason and path time (s) of a failure.
    pub failure: Option<(String, f64)>,
}

/// The columns of `variants.parquet` that judging a part (and the
/// `--keep flagged` rule) needs: [`part_rows`] decodes a batch read with
/// only these.
pub(crate) const PART_COLUMNS: [&str; 6] = ["variant", "segment", "failed", "lost", "fn_min", "fn_max"];

/// The columns of `variants.parquet` that a segment's statistics
/// ([`crate::stats::SegmentColumns`]) and sensitivity read: [`statistics_rows`]
/// decodes a batch read with only these.
pub(crate) const STATISTICS_COLUMNS: [&str; 9] = [
    "variant",
    "segment",
    "failed",
    "lost",
    "loss_time",
    "longest_loss",
    "fn_min",
    "fn_max",
    "impulse",
];

/// Decodes a batch of the [`PART_COLUMNS`] only: each row's metrics hold
/// `lost`, `fn_min` and `fn_max` (the other metrics zero), and no failure
/// reason — enough for [`crate::stats::PartColumns`], not for more.
pub(crate) fn part_rows(batch: &RecordBatch) -> Result<Vec<VariantRow>, String> {
    rows_of_columns(batch, &PART_COLUMNS)
}

/// Decodes a batch of the [`STATISTICS_COLUMNS`] only: the metrics the
/// statistics do not read are zero (`first_loss` none), and there is no
/// failure reason.
pub(crate) fn statistics_rows(batch: &RecordBatch) -> Result<Vec<VariantRow>, String> {
    rows_of_columns(batch, &STATISTICS_COLUMNS)
}

/// Decodes a `variants.parquet` batch (as written by [`variants_batch`]).
pub(crate) fn variant_rows(batch: &RecordBatch) -> Result<Vec<VariantRow>, String> {
    let schema = variants_schema();
    let names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
    rows_of_columns(batch, &names)
}

/// Decodes a batch read with the named columns of `variants.parquet`
/// (`variant`, `segment`, `failed` and `lost` among them): each metric
/// column named is required and set, the others stay at their default;
/// the failure reason only if `failure` is named.
fn rows_of_columns(batch: &RecordBatch, names: &[&str]) -> Result<Vec<VariantRow>, String> {
    use arrow_array::Array;
    let variant = column::<UInt64Array>(batch, "variant")?;
    let segment = column::<UInt32Array>(batch, "segment")?;
    let failed = column::<BooleanArray>(batch, "failed")?;
    let lost = column::<BooleanArray>(batch, "lost")?;
    let metrics: Vec<(&MetricColumn, &Float64Array)> = METRIC_COLUMNS
        .iter()
        .filter(|c| names.contains(&c.name))
        .map(|c| column::<Float64Array>(batch, c.name).map(|a| (c, a)))
        .collect::<Result<_, _>>()?;
    let get = |c: &Float64Array, row: usize| (!c.is_null(row)).then(|| c.value(row));
    let failure = names
        .contains(&"failure")
        .then(|| {
            let reason = column::<StringArray>(batch, "failure")?;
            Ok::<_, String>((reason, column::<Float64Array>(batch, "failure_time")?))
        })
        .transpose()?;
    (0..batch.num_rows())
        .map(|row| {
            let metrics = if failed.value(row) {
                None
            } else {
                let mut m = SegmentMetrics {
                    lost: !lost.is_null(row) && lost.value(row),
                    fn_mean: f64::NAN,
                    ft_max: f64::NAN,
                    ..SegmentMetrics::default()
                };
                for (spec, c) in &metrics {
                    let value = get(c, row);
                    if value.is_none() && !spec.optional {
                        return Err(format!(
                            "row {row}: `{}` is null for a variant that did not fail",
                            spec.name
                        ));
                    }
                    (spec.set)(&mut m, value);
                }
                Some(m)
            };
            Ok(VariantRow {
                variant: variant.value(row),
                segment: segment.value(row),
                metrics,
                failure: failure.and_then(|(reason, time)| {
                    (!reason.is_null(row)).then(|| (reason.value(row).to_string(), get(time, row).unwrap_or(f64::NAN)))
                }),
            })
        })
        .collect()
}

/// Opens a Parquet file for streaming reads of its record batches.
pub(crate) fn open_reader(
    path: &Path,
) -> Result<
    (
        RunMetadata,
        SchemaRef,
        parquet::arrow::arrow_reader::ParquetRecordBatchReader,
    ),
    OutputError,
> {
    let builder = open_builder(path)?;
    let metadata = run_metadata(&builder);
    let schema = builder.schema().clone();
    let reader = builder.with_batch_size(65_536).build().map_err(parquet_error(path))?;
    Ok((metadata, schema, reader))
}

fn parquet_error(path: &Path) -> impl Fn(ParquetError) -> OutputError + '_ {
    move |source| OutputError::Parquet {
        path: path.to_path_buf(),
        source,
    }
}

/// Opens `path` for reading; the error names it.
fn open_file(path: &Path) -> Result<File, OutputError> {
    File::open(path).map_err(|source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A Parquet file's parsed footer (its metadata and Arrow schema), shared
/// by the readers that [`segment_columns_reader_with`] opens on it.
#[derive(Clone)]
pub(crate) struct Footer(ArrowReaderMetadata);

/// Reads and parses `path`'s footer.
pub(crate) fn read_footer(path: &Path) -> Result<Footer, OutputError> {
    let file = open_file(path)?;
    ArrowReaderMetadata::load(&file, Default::default())
        .map(Footer)
        .map_err(parquet_error(path))
}

fn open_builder(path: &Path) -> Result<ParquetRecordBatchReaderBuilder<File>, OutputError> {
    let file = open_file(path)?;
    ParquetRecordBatchReaderBuilder::try_new(file).map_err(parquet_error(path))
}

fn run_metadata(builder: &ParquetRecordBatchReaderBuilder<File>) -> RunMetadata {
    RunMetadata {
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
    }
}

/// The rows of `batch` (a `variants.parquet` batch) of the variants in
/// `variants` (ascending).
pub(crate) fn only_variants(batch: &RecordBatch, variants: &[u64]) -> Result<RecordBatch, String> {
    let variant = column::<UInt64Array>(batch, "variant")?;
    let keep: BooleanArray = variant
        .values()
        .iter()
        .map(|v| Some(variants.binary_search(v).is_ok()))
        .collect();
    arrow_select::filter::filter_record_batch(batch, &keep).map_err(|e| e.to_string())
}

/// A streaming reader of a Parquet file's record batches.
pub(crate) type BatchReader = parquet::arrow::arrow_reader::ParquetRecordBatchReader;

/// The columns `variants.parquet` (and each batch's share of it) is sorted
/// by, declared in the file's sorting columns: all rows of segment 0 in
/// variant order, then segment 1, and so on. Its row groups never span two
/// segments, so that a reader filtering on `segment` skips the others by
/// their row-group statistics.
pub const VARIANTS_SORTED_BY: [&str; 2] = ["segment", "variant"];

/// True when row group `rg` may hold rows of segment `j`: its `segment`
/// column's statistics span `j`, or it has none.
fn may_hold_segment(rg: &RowGroupMetaData, segment_column: usize, j: u32) -> bool {
    segment_bounds(rg, segment_column).is_none_or(|(lo, hi)| lo <= j && j <= hi)
}

/// The smallest and largest segment in row group `rg`, by its statistics.
fn segment_bounds(rg: &RowGroupMetaData, segment_column: usize) -> Option<(u32, u32)> {
    match rg.column(segment_column).statistics() {
        Some(Statistics::Int32(s)) => match (s.min_opt(), s.max_opt()) {
            (Some(&lo), Some(&hi)) => Some((lo as u32, hi as u32)),
            _ => None,
        },
        _ => None,
    }
}

/// Streams the record batches of a `variants.parquet` (or a batch file)
/// that hold segment `j`, of the named columns only (`None`: all of them),
/// reading only the row groups that may hold it (all of them in files
/// written before the segment-major order). The batches may still hold
/// other segments' rows: [`only_segment`] drops them.
pub(crate) fn segment_columns_reader(
    path: &Path,
    j: usize,
    batch_rows: usize,
    columns: Option<&[&str]>,
) -> Result<BatchReader, OutputError> {
    segment_columns_reader_with(&read_footer(path)?, path, j, batch_rows, columns)
}

/// [`segment_columns_reader`] over a footer already read ([`read_footer`]):
/// several readers of one file share it instead of each holding a copy
/// (a merged shard's footer grows with its row groups).
pub(crate) fn segment_columns_reader_with(
    footer: &Footer,
    path: &Path,
    j: usize,
    batch_rows: usize,
    columns: Option<&[&str]>,
) -> Result<BatchReader, OutputError> {
    let builder = projected_builder(footer, path, columns)?;
    let segment_column = builder
        .parquet_schema()
        .columns()
        .iter()
        .position(|c| c.name() == "segment")
        .ok_or_else(|| OutputError::Invalid {
            path: path.to_path_buf(),
            message: "column `segment` is missing".into(),
        })?;
    let groups: Vec<usize> = builder
        .metadata()
        .row_groups()
        .iter()
        .enumerate()
        .filter(|(_, rg)| may_hold_segment(rg, segment_column, j as u32))
        .map(|(k, _)| k)
        .collect();
    builder
        .with_row_groups(groups)
        .with_batch_size(batch_rows)
        .build()
        .map_err(parquet_error(path))
}

/// A reader of `path` that reads only the named columns (`None`: all),
/// each of which must be there.
fn projected_builder(
    footer: &Footer,
    path: &Path,
    columns: Option<&[&str]>,
) -> Result<ParquetRecordBatchReaderBuilder<File>, OutputError> {
    let file = open_file(path)?;
    let builder = ParquetRecordBatchReaderBuilder::new_with_metadata(file, footer.0.clone());
    let Some(names) = columns else {
        return Ok(builder);
    };
    // Leaves by exact name: a column's name may hold dots (`machine.mu`),
    // which a path-based projection would read as nesting.
    let schema = builder.parquet_schema();
    let leaves = names
        .iter()
        .map(|n| {
            schema
                .columns()
                .iter()
                .position(|c| c.name() == *n)
                .ok_or_else(|| OutputError::Invalid {
                    path: path.to_path_buf(),
                    message: format!("column `{n}` is missing"),
                })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mask = parquet::arrow::ProjectionMask::leaves(schema, leaves);
    Ok(builder.with_projection(mask))
}

/// Streams the record batches of `path`, of the named columns only, in
/// the file's order.
pub(crate) fn columns_reader(path: &Path, batch_rows: usize, columns: &[&str]) -> Result<BatchReader, OutputError> {
    projected_builder(&read_footer(path)?, path, Some(columns))?
        .with_batch_size(batch_rows)
        .build()
        .map_err(parquet_error(path))
}

/// The rows of `batch` (a `variants.parquet` batch) on segment `j`.
pub(crate) fn only_segment(batch: &RecordBatch, j: usize) -> Result<RecordBatch, String> {
    let segment = column::<UInt32Array>(batch, "segment")?;
    if segment.values().iter().all(|&s| s as usize == j) {
        return Ok(batch.clone());
    }
    let keep: BooleanArray = segment.values().iter().map(|&s| Some(s as usize == j)).collect();
    arrow_select::filter::filter_record_batch(batch, &keep).map_err(|e| e.to_string())
}

/// Writes record batches streamed from `batches` to `dir/name` atomically
/// (temporary file, fsync, rename), one row group per input batch or more.
pub(crate) fn write_stream_atomic(
    dir: &Path,
    name: &str,
    schema: SchemaRef,
    meta: &RunMetadata,
    batches: &mut dyn Iterator<Item = Result<RecordBatch, OutputError>>,
) -> Result<PathBuf, OutputError> {
    write_file_atomic(dir, name, schema, meta, &[], |sink| {
        for batch in batches {
            sink.write(&batch?)?;
        }
        Ok(())
    })?;
    Ok(dir.join(name))
}

/// Writes a `variants.parquet` (or a batch's share of it) to `dir/name`
/// atomically with `fill`, which writes its rows in [`VARIANTS_SORTED_BY`]
/// order through the sink: one row group per segment at least.
pub(crate) fn write_variants_atomic<T>(
    dir: &Path,
    name: &str,
    meta: &RunMetadata,
    fill: impl FnOnce(&mut RowGroupSink<'_>) -> Result<T, OutputError>,
) -> Result<T, OutputError> {
    write_file_atomic(dir, name, variants_schema(), meta, &VARIANTS_SORTED_BY, fill)
}

/// Writes `variants.parquet` from `files` (batch or shard files with its
/// schema and one segment per row group) without decoding them: the row
/// groups that hold segment 0 in every file, in the files' order, then
/// those of segment 1, and so on, each column chunk copied as encoded, with
/// its statistics and page index. Returns `false` (and writes nothing)
/// where some file's row groups are not all of one segment, as in files
/// written before the segment-major order, or where they are smaller than
/// [`MIN_COPIED_ROW_GROUP_ROWS`] rows on average (small batches): the
/// caller then re-encodes.
pub(crate) fn concatenate_variants_atomic(
    dir: &Path,
    name: &str,
    meta: &RunMetadata,
    files: &[PathBuf],
    n_seg: usize,
) -> Result<bool, OutputError> {
    let sources = files
        .iter()
        .map(|path| SegmentGroups::open(path))
        .collect::<Result<Vec<_>, _>>()?;
    let groups: usize = sources.iter().map(|s| s.metadata.num_row_groups()).sum();
    let rows: i64 = sources.iter().map(|s| s.metadata.file_metadata().num_rows()).sum();
    if sources.iter().any(|s| s.by_segment.is_none()) || rows < (groups * MIN_COPIED_ROW_GROUP_ROWS) as i64 {
        return Ok(false);
    }
    let final_path = dir.join(name);
    let schema = Arc::new(schema_with_run_metadata(&variants_schema(), meta));
    write_atomically(&final_path, |file| {
        let properties = writer_properties(&schema, meta, &VARIANTS_SORTED_BY);
        let writer =
            ArrowWriter::try_new(file, schema.clone(), Some(properties)).map_err(parquet_error(&final_path))?;
        let (mut writer, _) = writer.into_serialized_writer().map_err(parquet_error(&final_path))?;
        if let Some(other) = sources
            .iter()
            .find(|s| s.metadata.file_metadata().schema_descr().root_schema() != writer.schema_descr().root_schema())
        {
            return Err(OutputError::Invalid {
                path: other.path.clone(),
                message: format!("its columns are not those of {VARIANTS_FILE}"),
            });
        }
        for j in 0..n_seg {
            for source in &sources {
                source.copy_segment(j, &mut writer)?;
            }
        }
        writer.close().map_err(parquet_error(&final_path))?;
        Ok(())
    })?;
    Ok(true)
}

/// The fewest rows per row group, on average, that `variants.parquet` is
/// copied with from its batch or shard files; smaller row groups (batches
/// of fewer variants) are re-encoded into row groups of up to
/// [`ROW_GROUP_ROWS`].
pub const MIN_COPIED_ROW_GROUP_ROWS: usize = 1024;

/// A `variants.parquet` (or batch file) whose metadata is read for copying
/// its row groups segment by segment. The file itself is opened for each
/// copy: a run of 10⁸ variants assembles thousands of batch files, more
/// than a process may usually hold open.
struct SegmentGroups {
    path: PathBuf,
    metadata: parquet::file::metadata::ParquetMetaData,
    /// The file's row groups of each segment, in file order; `None` when
    /// some row group holds more than one segment.
    by_segment: Option<HashMap<u32, Vec<usize>>>,
}

impl SegmentGroups {
    fn open(path: &Path) -> Result<Self, OutputError> {
        use parquet::file::metadata::{PageIndexPolicy, ParquetMetaDataReader};
        let file = File::open(path).map_err(|source| OutputError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let metadata = ParquetMetaDataReader::new()
            .with_page_index_policy(PageIndexPolicy::Optional)
            .parse_and_finish(&file)
            .map_err(parquet_error(path))?;
        let segment_column = metadata
            .file_metadata()
            .schema_descr()
            .columns()
            .iter()
            .position(|c| c.name() == "segment");
        let mut by_segment: Option<HashMap<u32, Vec<usize>>> = Some(HashMap::new());
        for (k, rg) in metadata.row_groups().iter().enumerate() {
            let one = segment_column.and_then(|c| only_segment_of(rg, c));
            match (one, by_segment.as_mut()) {
                (Some(j), Some(map)) => map.entry(j).or_default().push(k),
                _ => by_segment = None,
            }
        }
        Ok(SegmentGroups {
            path: path.to_path_buf(),
            metadata,
            by_segment,
        })
    }

    /// Appends this file's row groups of segment `j` to `writer`, as encoded.
    fn copy_segment(&self, j: usize, writer: &mut SerializedFileWriter<&mut File>) -> Result<(), OutputError> {
        use parquet::column::writer::ColumnCloseResult;
        let groups = self.by_segment.as_ref().and_then(|m| m.get(&(j as u32)));
        let Some(groups) = groups.filter(|g| !g.is_empty()) else {
            return Ok(());
        };
        let file = File::open(&self.path).map_err(|source| OutputError::Io {
            path: self.path.clone(),
            source,
        })?;
        let page_index = self.metadata.page_index();
        for &k in groups {
            let rg = self.metadata.row_group(k);
            let mut out = writer.next_row_group().map_err(parquet_error(&self.path))?;
            for (c, column) in rg.columns().iter().enumerate() {
                let close = ColumnCloseResult {
                    bytes_written: column.compressed_size() as _,
                    rows_written: rg.num_rows() as _,
                    metadata: column.clone(),
                    bloom_filter: None,
                    column_index: page_index.and_then(|pi| pi.column_index(k, c)).cloned(),
                    offset_index: page_index.and_then(|pi| pi.offset_index(k, c)).cloned(),
                };
                out.append_column(&file, close).map_err(parquet_error(&self.path))?;
            }
            out.close().map_err(parquet_error(&self.path))?;
        }
        Ok(())
    }
}

/// The one segment a row group holds, by its statistics (`None`: several,
/// or no statistics).
fn only_segment_of(rg: &RowGroupMetaData, segment_column: usize) -> Option<u32> {
    segment_bounds(rg, segment_column).and_then(|(lo, hi)| (lo == hi).then_some(lo))
}

/// Where the rows of a file being written go: row groups of at most
/// [`ROW_GROUP_ROWS`] rows and, in a file sorted by some columns, never
/// spanning two values of the first of them.
pub(crate) struct RowGroupSink<'a> {
    writer: ArrowWriter<&'a mut File>,
    path: &'a Path,
    /// The index of the column row groups are split on, and its value in
    /// the row group being written.
    group_by: Option<(usize, Option<u32>)>,
}

impl RowGroupSink<'_> {
    /// Appends `batch`'s rows, starting a row group where the group column's value changes.
    pub fn write(&mut self, batch: &RecordBatch) -> Result<(), OutputError> {
        let Some((g, current)) = self.group_by else {
            return self.writer.write(batch).map_err(parquet_error(self.path));
        };
        let keys =
            column::<UInt32Array>(batch, batch.schema().field(g).name()).map_err(|message| OutputError::Invalid {
                path: self.path.to_path_buf(),
                message,
            })?;
        let keys = keys.values();
        let mut current = current;
        let mut start = 0;
        while start < keys.len() {
            let key = keys[start];
            let end = start + keys[start..].iter().take_while(|&&k| k == key).count();
            if current != Some(key) {
                if self.writer.in_progress_rows() > 0 {
                    self.writer.flush().map_err(parquet_error(self.path))?;
                }
                current = Some(key);
            }
            self.writer
                .write(&batch.slice(start, end - start))
                .map_err(parquet_error(self.path))?;
            start = end;
        }
        self.group_by = Some((g, current));
        Ok(())
    }
}

fn write_file_atomic<T>(
    dir: &Path,
    name: &str,
    schema: SchemaRef,
    meta: &RunMetadata,
    sorted_by: &[&str],
    fill: impl FnOnce(&mut RowGroupSink<'_>) -> Result<T, OutputError>,
) -> Result<T, OutputError> {
    let final_path = dir.join(name);
    let schema = Arc::new(schema_with_run_metadata(&schema, meta));
    write_atomically(&final_path, |file| {
        let properties = writer_properties(&schema, meta, sorted_by);
        let writer =
            ArrowWriter::try_new(file, schema.clone(), Some(properties)).map_err(parquet_error(&final_path))?;
        let group_by = sorted_by
            .first()
            .and_then(|name| schema.index_of(name).ok())
            .map(|g| (g, None));
        let mut sink = RowGroupSink {
            writer,
            path: &final_path,
            group_by,
        };
        let value = fill(&mut sink)?;
        sink.writer.close().map_err(parquet_error(&final_path))?;
        Ok(value)
    })
}

/// The key pandas (2.1 and later) reads `DataFrame.attrs` from, as JSON,
/// in a Parquet file's Arrow schema metadata.
const PANDAS_ATTRS: &str = "PANDAS_ATTRS";

/// `schema` carrying the run's key-value metadata too: the Parquet footer
/// alone is read only by footer-level APIs (`pyarrow.parquet.read_metadata`),
/// while the Arrow schema's metadata is what pyarrow's `read_table`, polars
/// and Spark show, and `PANDAS_ATTRS` fills pandas' `DataFrame.attrs`.
fn schema_with_run_metadata(schema: &Schema, meta: &RunMetadata) -> Schema {
    let mut metadata = schema.metadata().clone();
    let mut attrs = serde_json::Map::new();
    for (k, v) in &meta.entries {
        metadata.insert(k.clone(), v.clone());
        attrs.insert(k.clone(), serde_json::Value::String(v.clone()));
    }
    if !attrs.is_empty() {
        metadata.insert(PANDAS_ATTRS.to_string(), serde_json::Value::Object(attrs).to_string());
    }
    schema.clone().with_metadata(metadata)
}

/// Rows per row group: the writer buffers one row group, so this bounds the
/// memory of writing a file of any size.
const ROW_GROUP_ROWS: usize = 131_072;

/// zstd, the run's metadata, and per column the encoding that suits it:
/// every f64 byte-stream-split (its bytes regrouped by significance, which
/// zstd then compresses; dictionaries do nothing for measured values), the
/// `variant` index delta-encoded (it counts up), the rest dictionary/RLE
/// (flags, segment numbers, failure reasons). `sorted_by` is declared in
/// the row groups' sorting columns.
fn writer_properties(schema: &Schema, meta: &RunMetadata, sorted_by: &[&str]) -> WriterProperties {
    let mut builder = WriterProperties::builder()
        .set_max_row_group_row_count(Some(ROW_GROUP_ROWS))
        .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).unwrap_or_default()))
        .set_key_value_metadata(Some(
            meta.entries
                .iter()
                .map(|(k, v)| KeyValue::new(k.clone(), v.clone()))
                .collect(),
        ));
    for field in schema.fields() {
        let encoding = match field.data_type() {
            DataType::Float64 => Encoding::BYTE_STREAM_SPLIT,
            DataType::UInt64 if field.name() == "variant" => Encoding::DELTA_BINARY_PACKED,
            _ => continue,
        };
        let column = ColumnPath::from(field.name().as_str());
        builder = builder
            .set_column_dictionary_enabled(column.clone(), false)
            .set_column_encoding(column, encoding);
    }
    let sorting: Vec<SortingColumn> = sorted_by
        .iter()
        .filter_map(|name| schema.index_of(name).ok())
        .map(|k| SortingColumn {
            column_idx: k as i32,
            descending: false,
            nulls_first: false,
        })
        .collect();
    if !sorting.is_empty() {
        builder = builder.set_sorting_columns(Some(sorting));
    }
    builder.build()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two variants on two segments, with made-up metrics.
    fn two_by_two() -> RecordBatch {
        let outcome = |index: u64| VariantOutcome {
            index,
            segments: (0..2)
                .map(|j| SegmentMetrics {
                    fn_min: 10.0 * j as f64 + index as f64,
                    fn_max: 100.0 + index as f64,
                    ..SegmentMetrics::default()
                })
                .collect(),
            failure: None,
        };
        variants_batch(&[outcome(0), outcome(1)], 2).expect("batch")
    }

    /// A file whose row groups hold one segment each (the segment-major
    /// writer) is copied as it is; one whose single row group holds both
    /// segments (a file sorted by variant only, as before the segment-major
    /// order) is not: `concatenate_variants_atomic` leaves the re-encoding to
    /// the caller and writes nothing.
    #[test]
    fn only_files_of_one_segment_per_row_group_are_copied() {
        let dir = tempfile::tempdir().expect("temp dir");
        let meta = RunMetadata { entries: Vec::new() };
        let rows = two_by_two().num_rows();
        let big = vec![two_by_two(); MIN_COPIED_ROW_GROUP_ROWS];
        // Variant indices need not be distinct for the copy; the row count must pass the bound.
        let sorted = dir.path().join("sorted.parquet");
        write_variants_atomic(dir.path(), "sorted.parquet", &meta, |sink| {
            for j in 0..2 {
                for b in &big {
                    sink.write(&only_segment(b, j).expect("segment"))?;
                }
            }
            Ok(())
        })
        .expect("segment-major file");
        let mixed = dir.path().join("mixed.parquet");
        write_file_atomic(dir.path(), "mixed.parquet", variants_schema(), &meta, &[], |sink| {
            big.iter().try_for_each(|b| sink.write(b))
        })
        .expect("mixed file");
        assert!(
            concatenate_variants_atomic(dir.path(), "copy.parquet", &meta, std::slice::from_ref(&sorted), 2)
                .expect("copy")
        );
        let copied = read_table(&dir.path().join("copy.parquet")).expect("copied file");
        assert_eq!(
            copied.batches.iter().map(|b| b.num_rows()).sum::<usize>(),
            rows * big.len()
        );
        assert!(!concatenate_variants_atomic(dir.path(), "not.parquet", &meta, &[sorted, mixed], 2).expect("checked"));
        assert!(!dir.path().join("not.parquet").exists(), "nothing written");
    }
}
