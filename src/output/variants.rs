//! `variants.parquet` (and each batch's or shard's share of it): one row per
//! variant and segment with the variant's metrics, sorted by segment then
//! variant so that a segment's rows are its own row groups. Its schema,
//! writer, the copy of batch files into the final file, and the streaming
//! readers (all rows, one segment's, the part's columns in variant order)
//! are built from one column list ([`METRIC_COLUMNS`]).

use std::collections::HashMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::Float64Builder;
use arrow_array::{Array, ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow_schema::{ArrowError, DataType, Schema, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::file::metadata::RowGroupMetaData;
use parquet::file::statistics::Statistics;
use parquet::file::writer::SerializedFileWriter;

use super::atomic::write_atomically;
use super::columns::{column, f64_field, field};
use super::description::VariantRows;
use super::files::{SHARD_ROWS_FILE, VARIANTS_FILE};
use super::metadata::RunMetadata;
use super::parquet::{
    open_file, open_reader, parquet_error, projected_builder, read_footer, schema_with_run_metadata, write_file_atomic,
    writer_properties, BatchReader, Footer, RowGroupSink,
};
use super::OutputError;
use crate::model::{SegmentMetrics, VariantOutcome};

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
const METRIC_COLUMNS: [MetricColumn; 9] = [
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
    metric_column!(
        error_min,
        "m",
        "smallest finished-surface error over the segment's stations (docs/model.md §16; null without [surface] and on air moves)",
        optional
    ),
    metric_column!(
        error_max,
        "m",
        "largest finished-surface error over the segment's stations (null without [surface] and on air moves)",
        optional
    ),
];

/// The metric columns that files written before `[surface]` existed lack:
/// a reader takes them as null there.
const SURFACE_COLUMNS: [&str; 2] = ["error_min", "error_max"];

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
pub(crate) const PART_COLUMNS: [&str; 8] = [
    "variant",
    "segment",
    "failed",
    "lost",
    "fn_min",
    "fn_max",
    "error_min",
    "error_max",
];

/// The columns of `variants.parquet` that a segment's statistics
/// ([`crate::stats::SegmentColumns`]) and sensitivity read: [`statistics_rows`]
/// decodes a batch read with only these.
pub(crate) const STATISTICS_COLUMNS: [&str; 11] = [
    "variant",
    "segment",
    "failed",
    "lost",
    "loss_time",
    "longest_loss",
    "fn_min",
    "fn_max",
    "impulse",
    "error_min",
    "error_max",
];

/// `names` without the [`SURFACE_COLUMNS`] that the file of `footer` lacks.
fn present_in<'a>(footer: &Footer, names: &[&'a str]) -> Vec<&'a str> {
    names
        .iter()
        .copied()
        .filter(|n| !SURFACE_COLUMNS.contains(n) || footer.has_column(n))
        .collect()
}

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
    let variant = column::<UInt64Array>(batch, "variant")?;
    let segment = column::<UInt32Array>(batch, "segment")?;
    let failed = column::<BooleanArray>(batch, "failed")?;
    let lost = column::<BooleanArray>(batch, "lost")?;
    let in_batch = |name: &str| batch.schema().column_with_name(name).is_some();
    let metrics: Vec<(&MetricColumn, &Float64Array)> = METRIC_COLUMNS
        .iter()
        .filter(|c| names.contains(&c.name) && (in_batch(c.name) || !SURFACE_COLUMNS.contains(&c.name)))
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
/// Over a footer already read ([`read_footer`]):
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

/// The rows of `batch` (a `variants.parquet` batch) on segment `j`.
pub(crate) fn only_segment(batch: &RecordBatch, j: usize) -> Result<RecordBatch, String> {
    let segment = column::<UInt32Array>(batch, "segment")?;
    if segment.values().iter().all(|&s| s as usize == j) {
        return Ok(batch.clone());
    }
    let keep: BooleanArray = segment.values().iter().map(|&s| Some(s as usize == j)).collect();
    arrow_select::filter::filter_record_batch(batch, &keep).map_err(|e| e.to_string())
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
                source.copy_segment(j, &mut writer, &final_path)?;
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
        let file = open_file(path)?;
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

    /// Appends this file's row groups of segment `j` to `writer`, as encoded,
    /// into the file at `to`: a failure to write (a full disk) names `to`, a
    /// copy that fails names both files.
    fn copy_segment(
        &self,
        j: usize,
        writer: &mut SerializedFileWriter<&mut File>,
        to: &Path,
    ) -> Result<(), OutputError> {
        use parquet::column::writer::ColumnCloseResult;
        let groups = self.by_segment.as_ref().and_then(|m| m.get(&(j as u32)));
        let Some(groups) = groups.filter(|g| !g.is_empty()) else {
            return Ok(());
        };
        let file = open_file(&self.path)?;
        let page_index = self.metadata.page_index();
        for &k in groups {
            let rg = self.metadata.row_group(k);
            let mut out = writer.next_row_group().map_err(parquet_error(to))?;
            for (c, column) in rg.columns().iter().enumerate() {
                let close = ColumnCloseResult {
                    bytes_written: column.compressed_size() as _,
                    rows_written: rg.num_rows() as _,
                    metadata: column.clone(),
                    bloom_filter: None,
                    column_index: page_index.and_then(|pi| pi.column_index(k, c)).cloned(),
                    offset_index: page_index.and_then(|pi| pi.offset_index(k, c)).cloned(),
                };
                out.append_column(&file, close).map_err(|source| OutputError::Copy {
                    to: to.to_path_buf(),
                    from: self.path.clone(),
                    source,
                })?;
            }
            out.close().map_err(parquet_error(to))?;
        }
        Ok(())
    }
}

/// The one segment a row group holds, by its statistics (`None`: several,
/// or no statistics).
fn only_segment_of(rg: &RowGroupMetaData, segment_column: usize) -> Option<u32> {
    segment_bounds(rg, segment_column).and_then(|(lo, hi)| (lo == hi).then_some(lo))
}

/// Streams the rows of a `variants.parquet` (one record batch at a time) to
/// `visit`, in the file's order; returns the file's metadata.
pub(crate) fn for_each_row(path: &Path, mut visit: impl FnMut(&VariantRow)) -> Result<RunMetadata, OutputError> {
    let (meta, _, reader) = open_reader(path)?;
    for batch in reader {
        decode_rows(path, batch)?.iter().for_each(&mut visit);
    }
    Ok(meta)
}

fn decode_rows(path: &Path, batch: Result<RecordBatch, ArrowError>) -> Result<Vec<VariantRow>, OutputError> {
    decode_rows_with(path, batch, variant_rows)
}

/// A batch read from `path`, decoded into rows by `decode`; either
/// failure names the file.
fn decode_rows_with(
    path: &Path,
    batch: Result<RecordBatch, ArrowError>,
    decode: fn(&RecordBatch) -> Result<Vec<VariantRow>, String>,
) -> Result<Vec<VariantRow>, OutputError> {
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
/// Over `path`'s footer when it was read already (`Some`), else reading it.
fn for_each_segment_batch(
    footer: Option<&Footer>,
    path: &Path,
    j: usize,
    columns: Option<&[&str]>,
    mut visit: impl FnMut(RecordBatch) -> Result<(), OutputError>,
) -> Result<(), OutputError> {
    let read;
    let footer = match footer {
        Some(footer) => footer,
        None => {
            read = read_footer(path)?;
            &read
        }
    };
    let columns = columns.map(|names| present_in(footer, names));
    let reader = segment_columns_reader_with(footer, path, j, 65_536, columns.as_deref())?;
    for batch in reader {
        let batch = batch.map_err(|source| OutputError::Arrow {
            path: path.to_path_buf(),
            source,
        })?;
        let batch = only_segment(&batch, j).map_err(|message| OutputError::Invalid {
            path: path.to_path_buf(),
            message,
        })?;
        visit(batch)?;
    }
    Ok(())
}

/// Streams segment `j`'s rows of a `variants.parquet`, in variant order,
/// with what its statistics and sensitivity read only
/// ([`statistics_rows`]); over `footer` when it was read already.
pub(crate) fn for_each_segment_row(
    footer: Option<&Footer>,
    path: &Path,
    j: usize,
    mut visit: impl FnMut(&VariantRow) -> Result<(), OutputError>,
) -> Result<(), OutputError> {
    for_each_segment_batch(footer, path, j, Some(&STATISTICS_COLUMNS), |batch| {
        decode_rows_with(path, Ok(batch), statistics_rows)?
            .iter()
            .try_for_each(&mut visit)
    })
}

/// One segment's rows of a file, the part's columns only
/// ([`part_rows`]), decoded a batch at a time: the cursor
/// [`rows_in_variant_order`] advances for each segment.
struct SegmentCursor {
    path: PathBuf,
    j: usize,
    reader: BatchReader,
    rows: std::collections::VecDeque<VariantRow>,
}

impl SegmentCursor {
    fn open(footer: &Footer, path: &Path, j: usize) -> Result<Self, OutputError> {
        Ok(SegmentCursor {
            path: path.to_path_buf(),
            j,
            reader: segment_columns_reader_with(footer, path, j, 8_192, Some(&present_in(footer, &PART_COLUMNS)))?,
            rows: Default::default(),
        })
    }

    fn next_row(&mut self) -> Result<Option<VariantRow>, OutputError> {
        while self.rows.is_empty() {
            let Some(batch) = self.reader.next() else {
                return Ok(None);
            };
            let rows = decode_rows_with(&self.path, batch, part_rows)?;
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
/// ([`part_rows`]). A segment with fewer rows than another, or a row
/// `visit` refuses, is an error made by `corrupt` from the file and why.
pub(crate) fn rows_in_variant_order<E: From<OutputError>>(
    path: &Path,
    n_seg: usize,
    mut visit: impl FnMut(&VariantRow) -> Result<(), String>,
    corrupt: impl Fn(&Path, &str) -> E,
) -> Result<(), E> {
    // One footer for the segments' cursors: a shard's grows with its size.
    let footer = read_footer(path)?;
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

pub(crate) fn read_rows(path: &Path) -> Result<(RunMetadata, Vec<VariantRow>), OutputError> {
    let mut rows = Vec::new();
    let meta = for_each_row(path, |r| rows.push(r.clone()))?;
    Ok((meta, rows))
}

/// Writes `variants.parquet`: every variant's rows copied from the files as
/// encoded (`--keep all`, files of one segment per row group), else
/// segment by segment through a decode, the `--keep` filter and an encode.
pub(crate) fn write_variants(
    out: &Path,
    meta: &RunMetadata,
    variant_files: &[PathBuf],
    n_seg: usize,
    keep: VariantRows,
    flagged: &[u64],
) -> Result<(), OutputError> {
    if keep == VariantRows::All && concatenate_variants_atomic(out, VARIANTS_FILE, meta, variant_files, n_seg)? {
        return Ok(());
    }
    write_selected_rows(
        out,
        VARIANTS_FILE,
        meta,
        variant_files,
        n_seg,
        |batch, file| match keep {
            VariantRows::All => Ok(Some(batch)),
            VariantRows::None => Ok(None),
            VariantRows::Flagged => only_variants(&batch, flagged)
                .map(Some)
                .map_err(|message| OutputError::Invalid {
                    path: file.to_path_buf(),
                    message,
                }),
        },
    )
}

/// Writes `DIR/shard_rows.parquet` (the variants.parquet schema): the rows
/// of `files` of the variants below `below`, those the sensitivity of a
/// merge is estimated from.
pub(crate) fn write_first_variants(
    out: &Path,
    meta: &RunMetadata,
    variant_files: &[PathBuf],
    n_seg: usize,
    below: u64,
) -> Result<(), OutputError> {
    write_selected_rows(out, SHARD_ROWS_FILE, meta, variant_files, n_seg, |batch, file| {
        let variant = column::<UInt64Array>(&batch, "variant").map_err(|message| OutputError::Invalid {
            path: file.to_path_buf(),
            message,
        })?;
        let keep: BooleanArray = variant.values().iter().map(|&v| Some(v < below)).collect();
        arrow_select::filter::filter_record_batch(&batch, &keep)
            .map(Some)
            .map_err(|e| OutputError::Invalid {
                path: file.to_path_buf(),
                message: e.to_string(),
            })
    })
}

/// Writes `DIR/NAME` in the variants.parquet layout (segment-major) from
/// the rows of `files` that `select` keeps of each batch (`None`: none).
fn write_selected_rows(
    out: &Path,
    name: &str,
    meta: &RunMetadata,
    variant_files: &[PathBuf],
    n_seg: usize,
    select: impl Fn(RecordBatch, &Path) -> Result<Option<RecordBatch>, OutputError>,
) -> Result<(), OutputError> {
    let footers = Footers::of(variant_files);
    write_variants_atomic(out, name, meta, |sink| {
        for j in 0..n_seg {
            for (k, file) in variant_files.iter().enumerate() {
                for_each_segment_batch(footers.get(k), file, j, None, |batch| match select(batch, file)? {
                    Some(rows) if rows.num_rows() > 0 => sink.write(&rows),
                    _ => Ok(()),
                })?;
            }
        }
        Ok(())
    })
}

/// The most bytes of stored footers the segment analysis keeps parsed for
/// all its files together; past it, each segment's pass reads them again.
const FOOTER_BUDGET: u64 = 32 << 20;

/// The batch (or shard) files' footers, read once for passes that go
/// segment by segment over every file (the segments' analysis, the
/// `--keep` rewrite of variants.parquet) when they are small enough
/// together ([`FOOTER_BUDGET`]): a study of many segments would otherwise
/// parse each file's footer (one row group per segment) once per segment,
/// quadratic in the segments.
pub(crate) struct Footers(Vec<Footer>);

impl Footers {
    pub(crate) fn of(files: &[PathBuf]) -> Self {
        let stored: u64 = files
            .iter()
            .map(|f| stored_footer_len(f).unwrap_or(u64::MAX / 2))
            .fold(0, u64::saturating_add);
        if stored > FOOTER_BUDGET {
            return Footers(Vec::new());
        }
        // A footer that cannot be read is read again (and its error reported) by the pass itself.
        match files.iter().map(|f| read_footer(f)).collect::<Result<Vec<_>, _>>() {
            Ok(footers) => Footers(footers),
            Err(_) => Footers(Vec::new()),
        }
    }

    pub(crate) fn get(&self, k: usize) -> Option<&Footer> {
        self.0.get(k)
    }
}

/// The stored length of a Parquet file's footer: the 4-byte length before
/// the closing magic.
fn stored_footer_len(path: &Path) -> std::io::Result<u64> {
    use std::io::{Read, Seek, SeekFrom};
    let mut file = super::safe_file::open_regular(path)?;
    file.seek(SeekFrom::End(-8))?;
    let mut tail = [0u8; 8];
    file.read_exact(&mut tail)?;
    Ok(u64::from(u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]])))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::parquet::read_table;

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
            probes: Vec::new(),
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
