//! `segments.parquet`: one row per path segment with the segment's
//! statistics over the variants, its targets and their verdicts. Its
//! schema, writer and reader are built from one column list
//! ([`SEGMENT_STAT_COLUMNS`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow_schema::{ArrowError, DataType, Field, Schema, SchemaRef};

use super::columns::{column, f64_field, field, opt, stat_columns, StatColumn};
use super::files::SEGMENTS_FILE;
use super::metadata::RunMetadata;
use super::parquet::{read_table, write_built};
use super::path_segments::{PathSegments, TargetedShare, TARGETED_SHARES};
use super::OutputError;
use crate::stats::verdict::Verdict;
use crate::stats::{SegmentStats, SurfaceBand};
use crate::study::SegmentTargets;

/// The statistic columns of `segments.parquet`, in file order, after
/// `segment`, `segment_name`, `expect_contact`, `duration`, `n_variants`
/// and `n_failed`.
const SEGMENT_STAT_COLUMNS: [StatColumn<SegmentStats>; 39] = stat_columns![
    share(
        p_loss,
        p_loss_lo,
        p_loss_hi,
        "share of variants with contact loss in this segment"
    ),
    loss_time_mean("s", "mean time without contact"),
    longest_loss_p95("s", "95 % quantile of the longest loss"),
    fn_min("N", "minimum normal force over all variants"),
    fn_max("N", "maximum normal force over all variants"),
    fn_min_p01("N", "1 % quantile of fn_min"),
    fn_min_p05("N", "5 % quantile of fn_min"),
    fn_min_p50("N", "median of fn_min"),
    fn_max_p50("N", "median of fn_max"),
    fn_max_p95("N", "95 % quantile of fn_max"),
    fn_max_p99("N", "99 % quantile of fn_max"),
    fn_mean_mean("N", "mean of fn_mean"),
    fn_mean_sd("N", "sample sd of fn_mean"),
    impulse_mean("N*s", "mean of impulse"),
    impulse_sd("N*s", "sample sd of impulse"),
    removal_mean("m^3", "mean of removal (null without a Preston coefficient)"),
    removal_sd("m^3", "sample sd of removal"),
    fn_max_limit("N", "the segment's fn_max_limit in the study (null if none)"),
    share(
        p_over,
        p_over_lo,
        p_over_hi,
        "share of variants whose fn_max exceeds fn_max_limit"
    ),
    fn_min_limit("N", "the segment's fn_min_limit in the study (null if none)"),
    share(
        p_under,
        p_under_lo,
        p_under_hi,
        "share of variants whose fn_min falls below fn_min_limit (contact loss included)"
    ),
    band_min(
        "m",
        "the finished surface's band, lower side: -surface.tolerance_below (null without [surface] and on air moves)"
    ),
    band_max("m", "the band's upper side: surface.tolerance_above"),
    error_min_p01(
        "m",
        "1 % quantile of error_min, the smallest finished-surface error over the segment's stations"
    ),
    error_min_p50("m", "median of error_min"),
    error_max_p50(
        "m",
        "median of error_max, the largest finished-surface error over the segment's stations"
    ),
    error_max_p99("m", "99 % quantile of error_max"),
    share(
        p_below,
        p_below_lo,
        p_below_hi,
        "share of variants with error_min below band_min: too much removed (undersize) somewhere on the segment"
    ),
    share(
        p_above,
        p_above_lo,
        p_above_hi,
        "share of variants with error_max above band_max: too little removed (casting skin left, oversize) somewhere"
    ),
];

/// The statistic columns that files written before `[surface]` existed
/// lack: read as null there.
const SURFACE_STAT_COLUMNS: [&str; 12] = [
    "band_min",
    "band_max",
    "error_min_p01",
    "error_min_p50",
    "error_max_p50",
    "error_max_p99",
    "p_below",
    "p_below_lo",
    "p_below_hi",
    "p_above",
    "p_above_lo",
    "p_above_hi",
];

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
        fields.push(target_field(t));
        fields.push(verdict_field(t));
    }
    Arc::new(Schema::new(fields))
}

/// Reads the statistics back from a `segments.parquet` batch (the inverse
/// of [`segments_batch`]), every column by name.
fn segment_stats_from_batch(batch: &RecordBatch) -> Result<Vec<SegmentStats>, String> {
    let count = |name: &str| column::<UInt64Array>(batch, name);
    let (n_variants, n_failed) = (count("n_variants")?, count("n_failed")?);
    let columns: Vec<Option<&Float64Array>> = SEGMENT_STAT_COLUMNS
        .iter()
        .map(|c| match batch.schema().column_with_name(c.name) {
            None if SURFACE_STAT_COLUMNS.contains(&c.name) => Ok(None),
            _ => column::<Float64Array>(batch, c.name).map(Some),
        })
        .collect::<Result<_, _>>()?;
    Ok((0..batch.num_rows())
        .map(|r| {
            let mut stats = SegmentStats {
                n_variants: n_variants.value(r),
                n_failed: n_failed.value(r),
                ..SegmentStats::default()
            };
            for (spec, c) in SEGMENT_STAT_COLUMNS.iter().zip(&columns) {
                (spec.set)(&mut stats, c.and_then(|c| (!c.is_null(r)).then(|| c.value(r))));
            }
            stats
        })
        .collect())
}

/// The `segments.parquet` batch.
fn segments_batch(path: &PathSegments, stats: &[SegmentStats]) -> Result<RecordBatch, ArrowError> {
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

pub(crate) fn target_field(share: &TargetedShare) -> Field {
    f64_field(
        &format!("target_{}", share.share),
        "1",
        "the segment's target for this share (null if none)",
    )
}

pub(crate) fn verdict_field(share: &TargetedShare) -> Field {
    field(
        &format!("verdict_{}", share.share),
        DataType::Utf8,
        true,
        "",
        "pass (95 % interval at or below the target), fail (above it) or undecided; null without a target",
    )
}

/// The path's segments read back from a `segments.parquet` batch; the
/// part's target is in `part.parquet` and left `None` here.
fn path_segments_from_batch(batch: &RecordBatch) -> Result<PathSegments, String> {
    let names = super::columns::names(batch, "segment_name")?;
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
    // Files written before [surface] existed have no band columns.
    let band_side = |name: &str| match batch.schema().column_with_name(name) {
        Some(_) => limit(name),
        None => Ok(vec![None; batch.num_rows()]),
    };
    let band = band_side("band_min")?
        .into_iter()
        .zip(band_side("band_max")?)
        .map(|(min, max)| Some(SurfaceBand { min: min?, max: max? }))
        .collect();
    Ok(PathSegments {
        names,
        expect_contact: (0..batch.num_rows()).map(|r| expect.value(r)).collect(),
        fn_max_limit: limit("fn_max_limit")?,
        fn_min_limit: limit("fn_min_limit")?,
        band,
        targets,
        part_scrap_target: None,
        part_band_target: None,
        durations: limit("duration")?.into_iter().map(|d| d.unwrap_or(f64::NAN)).collect(),
    })
}

/// `segments.parquet` read back: its run metadata, the path's segments (the
/// part's target left `None`: it is in `part.parquet`) and each segment's
/// statistics.
pub struct SegmentsTable {
    pub metadata: RunMetadata,
    pub path: PathSegments,
    pub stats: Vec<SegmentStats>,
}

/// Reads a `segments.parquet` whole; a file without rows, or whose columns
/// are not those grindmc writes, is an error naming it.
pub fn read_segments(path: &Path) -> Result<SegmentsTable, OutputError> {
    let table = read_table(path)?;
    let invalid = |message: String| OutputError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let batch =
        arrow_select::concat::concat_batches(&table.schema, &table.batches).map_err(|source| OutputError::Arrow {
            path: path.to_path_buf(),
            source,
        })?;
    if batch.num_rows() == 0 {
        return Err(invalid("it has no segments".into()));
    }
    Ok(SegmentsTable {
        metadata: table.metadata,
        path: path_segments_from_batch(&batch).map_err(invalid)?,
        stats: segment_stats_from_batch(&batch).map_err(invalid)?,
    })
}

/// Writes `dir/segments.parquet` atomically.
pub(crate) fn write_segments(
    dir: &Path,
    path: &PathSegments,
    stats: &[SegmentStats],
    meta: &RunMetadata,
) -> Result<PathBuf, OutputError> {
    write_built(dir, SEGMENTS_FILE, segments_batch(path, stats), meta)
}
