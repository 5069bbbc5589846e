//! `part.parquet`: one row per run, the part's shares (docs/model.md §10);
//! its schema, writer and reader, in one place.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow_schema::{ArrowError, DataType, Field, Schema, SchemaRef};

use super::columns::{self, stat_columns, StatColumn};
use super::files::PART_FILE;
use super::metadata::RunMetadata;
use super::parquet::{read_table, write_built};
use super::OutputError;
use crate::stats::verdict::{judge, Verdict};
use crate::stats::PartStats;

/// The share columns of `part.parquet`, in file order, after `n_variants`
/// and `n_failed`.
const PART_COLUMNS: [StatColumn<PartStats>; 15] = stat_columns![
    share(
        p_part_loss,
        p_part_loss_lo,
        p_part_loss_hi,
        "share of parts (variants) that lose contact on any contact segment"
    ),
    share(
        p_part_over,
        p_part_over_lo,
        p_part_over_hi,
        "share of parts whose fn_max exceeds fn_max_limit on any segment with one (null if none has)"
    ),
    share(
        p_part_under,
        p_part_under_lo,
        p_part_under_hi,
        "share of parts whose fn_min falls below fn_min_limit on any segment with one (null if none has)"
    ),
    share(
        p_part_band,
        p_part_band_lo,
        p_part_band_hi,
        "share of parts whose finished surface leaves the band somewhere on a contact segment (docs/model.md §16; null without [surface])"
    ),
    share(
        p_scrap,
        p_scrap_lo,
        p_scrap_hi,
        "share of parts with any of the four: contact loss, over-force, under-force, finished surface out of band"
    ),
];

/// The share columns that files written before `[surface]` existed lack.
const SURFACE_PART_COLUMNS: [&str; 3] = ["p_part_band", "p_part_band_lo", "p_part_band_hi"];

/// Schema of `part.parquet`.
pub(crate) fn part_schema() -> SchemaRef {
    let mut fields = vec![
        columns::field("n_variants", DataType::UInt64, false, "", "variants (parts) integrated"),
        columns::field(
            "n_failed",
            DataType::UInt64,
            false,
            "",
            "variants that failed numerically (excluded from every share)",
        ),
    ];
    fields.extend(PART_COLUMNS.iter().map(StatColumn::field));
    fields.extend(scrap_verdict_fields());
    fields.extend(band_verdict_fields());
    Arc::new(Schema::new(fields))
}

/// The scrap target's and its verdict's fields (of `part.parquet`, and of
/// every row of `sweep.parquet`).
pub(crate) fn scrap_verdict_fields() -> [Field; 2] {
    [
        columns::field(
            TARGET_COLUMN,
            DataType::Float64,
            true,
            "1",
            "the study's targets.part_scrap (null if none)",
        ),
        columns::field(
            VERDICT_COLUMN,
            DataType::Utf8,
            true,
            "",
            "pass (p_scrap's 95 % interval at or below the target), fail (above it) or undecided; null without a target",
        ),
    ]
}

/// The band target's and its verdict's fields (`part.parquet`, after the scrap's).
fn band_verdict_fields() -> [Field; 2] {
    [
        columns::field(
            BAND_TARGET_COLUMN,
            DataType::Float64,
            true,
            "1",
            "the study's targets.part_band (null if none)",
        ),
        columns::field(
            BAND_VERDICT_COLUMN,
            DataType::Utf8,
            true,
            "",
            "pass (p_part_band's 95 % interval at or below the target), fail (above it) or undecided; null without a target",
        ),
    ]
}

/// The part's targets as `part.parquet` records them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PartTargets {
    /// `targets.part_scrap`.
    pub scrap: Option<f64>,
    /// `targets.part_band` (a study with `[surface]`).
    pub band: Option<f64>,
}

/// Reads one statistic of the part.
pub(crate) type PartGetter = fn(&PartStats) -> Option<f64>;

/// The scrap share with its interval: fields and getters (for the tables
/// that carry the part's scrap beside other rows, like `sweep.parquet`).
pub(crate) fn scrap_stat_columns() -> Vec<(Field, PartGetter)> {
    PART_COLUMNS
        .iter()
        .filter(|c| c.name.starts_with("p_scrap"))
        .map(|c| (c.field(), c.get))
        .collect()
}

pub(crate) const TARGET_COLUMN: &str = "target_scrap";
pub(crate) const VERDICT_COLUMN: &str = "verdict_scrap";
const BAND_TARGET_COLUMN: &str = "target_band";
const BAND_VERDICT_COLUMN: &str = "verdict_band";

/// The verdict on the part's scrap share against `target`.
pub(crate) fn scrap_verdict(part: &PartStats, target: Option<f64>) -> Option<Verdict> {
    judge(part.p_scrap_lo, part.p_scrap_hi, target)
}

/// The verdict on the part's share out of the finished surface's band against `target`.
pub(crate) fn band_verdict(part: &PartStats, target: Option<f64>) -> Option<Verdict> {
    judge(part.p_part_band_lo, part.p_part_band_hi, target)
}

/// The one-row `part.parquet` batch, with the targets and their verdicts.
pub(crate) fn part_batch(part: &PartStats, targets: PartTargets) -> Result<RecordBatch, ArrowError> {
    let target = targets.scrap;
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(UInt64Array::from(vec![part.n_variants])),
        Arc::new(UInt64Array::from(vec![part.n_failed])),
    ];
    columns.extend(
        PART_COLUMNS
            .iter()
            .map(|c| Arc::new(Float64Array::from(vec![(c.get)(part)])) as ArrayRef),
    );
    columns.push(Arc::new(Float64Array::from(vec![target])));
    columns.push(Arc::new(StringArray::from(vec![
        scrap_verdict(part, target).map(Verdict::name)
    ])));
    columns.push(Arc::new(Float64Array::from(vec![targets.band])));
    columns.push(Arc::new(StringArray::from(vec![
        band_verdict(part, targets.band).map(Verdict::name)
    ])));
    RecordBatch::try_new(part_schema(), columns)
}

/// Reads a `part.parquet` back, every column by name: the part's
/// statistics and its targets (a file written before `targets.part_band`
/// existed has none of it).
pub(crate) fn read_part(path: &Path) -> Result<(PartStats, PartTargets), OutputError> {
    let table = read_table(path)?;
    let bad = |message: String| OutputError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let rows: usize = table.batches.iter().map(RecordBatch::num_rows).sum();
    let batch = match (table.batches.iter().find(|b| b.num_rows() > 0), rows) {
        (Some(batch), 1) => batch,
        _ => return Err(bad(format!("{rows} rows; a part table has one"))),
    };
    let count = |name: &str| columns::column::<UInt64Array>(batch, name).map(|c| c.value(0));
    let mut part = PartStats {
        n_variants: count("n_variants").map_err(bad)?,
        n_failed: count("n_failed").map_err(bad)?,
        ..PartStats::default()
    };
    for spec in &PART_COLUMNS {
        if SURFACE_PART_COLUMNS.contains(&spec.name) && batch.schema().column_with_name(spec.name).is_none() {
            continue;
        }
        let c = columns::column::<Float64Array>(batch, spec.name).map_err(bad)?;
        (spec.set)(&mut part, (!c.is_null(0)).then(|| c.value(0)));
    }
    let target = |name: &str| -> Result<Option<f64>, OutputError> {
        let c = columns::column::<Float64Array>(batch, name).map_err(bad)?;
        Ok((!c.is_null(0)).then(|| c.value(0)))
    };
    let band = match batch.schema().column_with_name(BAND_TARGET_COLUMN) {
        Some(_) => target(BAND_TARGET_COLUMN)?,
        None => None,
    };
    Ok((
        part,
        PartTargets {
            scrap: target(TARGET_COLUMN)?,
            band,
        },
    ))
}

/// Writes `dir/part.parquet` atomically.
pub(crate) fn write_part(
    dir: &Path,
    part: &PartStats,
    targets: PartTargets,
    meta: &RunMetadata,
) -> Result<PathBuf, OutputError> {
    write_built(dir, PART_FILE, part_batch(part, targets), meta)
}
