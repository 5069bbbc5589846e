//! `belt_life.parquet` (`grindmc run --belt-life`, docs/model.md §17): one
//! row per stage of the belt's life and segment (or the part) and share,
//! with its interval, target and verdict.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow_schema::{ArrowError, DataType, Schema, SchemaRef};

use super::columns::field;
use super::files::BELT_LIFE_FILE;
use super::metadata::RunMetadata;
use super::parquet::write_built;
use super::path_segments::{PathSegments, TARGETED_SHARES};
use super::OutputError;
use crate::stats::verdict::{judge, Verdict};
use crate::stats::{PartStats, SegmentStats};

/// One stage's results as the table holds them.
pub struct StageRows<'a> {
    /// The stage's index in `[belt_life]`'s `parts`.
    pub stage: u32,
    pub parts: u64,
    pub preston_factor: f64,
    pub delta_shift: f64,
    pub kt_factor: f64,
    /// The program's infeed compensation at this stage, m per segment
    /// (`tune --belt-life`; empty: the program as written).
    pub infeed: &'a [Option<f64>],
    pub stats: &'a [SegmentStats],
    pub part: &'a PartStats,
}

/// Schema of `belt_life.parquet`.
pub(crate) fn belt_life_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        field(
            "stage",
            DataType::UInt32,
            false,
            "",
            "stage index, from 0 (a new belt where belt_life.parts starts at 0)",
        ),
        field(
            "parts",
            DataType::UInt64,
            false,
            "",
            "parts ground on the belt before this stage",
        ),
        field(
            "preston_factor",
            DataType::Float64,
            false,
            "1",
            "the Preston coefficient at this stage over a new belt's",
        ),
        field(
            "delta_shift",
            DataType::Float64,
            false,
            "m",
            "the belt's thickness lost: every planned intersection is this much smaller",
        ),
        field(
            "kt_factor",
            DataType::Float64,
            false,
            "1",
            "the cover's stiffness at this stage over a new belt's",
        ),
        field(
            "compensated",
            DataType::Boolean,
            false,
            "",
            "the program with tune --belt-life's infeed compensation at this stage (false: as written)",
        ),
        field(
            "infeed_shift",
            DataType::Float64,
            true,
            "m",
            "the compensation added to this segment's planned intersection (null: none, and for the part)",
        ),
        field(
            "segment",
            DataType::UInt32,
            true,
            "",
            "segment index; null for the part",
        ),
        field("segment_name", DataType::Utf8, false, "", "segment name, or `part`"),
        field(
            "statistic",
            DataType::Utf8,
            false,
            "",
            "the share: p_loss, p_over, p_under, p_below, p_above (segments), p_scrap, p_part_band (the part)",
        ),
        field(
            "value",
            DataType::Float64,
            true,
            "1",
            "the share over the stage's variants",
        ),
        field(
            "lo",
            DataType::Float64,
            true,
            "1",
            "its Wilson 95 % interval, lower end",
        ),
        field(
            "hi",
            DataType::Float64,
            true,
            "1",
            "its Wilson 95 % interval, upper end",
        ),
        field(
            "target",
            DataType::Float64,
            true,
            "1",
            "the study's target for it (null if none)",
        ),
        field(
            "verdict",
            DataType::Utf8,
            true,
            "",
            "pass, fail or undecided at 95 %; null without a target",
        ),
    ]))
}

/// One row's values.
struct Row {
    stage: u32,
    segment: Option<u32>,
    name: String,
    statistic: &'static str,
    value: [Option<f64>; 3],
    target: Option<f64>,
}

fn belt_life_batch(path: &PathSegments, stages: &[StageRows<'_>]) -> Result<RecordBatch, ArrowError> {
    let mut rows: Vec<Row> = Vec::new();
    for (k, stage) in stages.iter().enumerate() {
        let k = k as u32;
        for (j, s) in stage.stats.iter().enumerate() {
            for t in &TARGETED_SHARES {
                rows.push(Row {
                    stage: k,
                    segment: Some(j as u32),
                    name: path.names[j].clone(),
                    statistic: t.share,
                    value: (t.value)(s),
                    target: (t.target)(&path.targets[j]),
                });
            }
            for (statistic, value) in [
                ("p_below", [s.p_below, s.p_below_lo, s.p_below_hi]),
                ("p_above", [s.p_above, s.p_above_lo, s.p_above_hi]),
            ] {
                rows.push(Row {
                    stage: k,
                    segment: Some(j as u32),
                    name: path.names[j].clone(),
                    statistic,
                    value,
                    target: None,
                });
            }
        }
        for (statistic, value, target) in path.part_shares(stage.part) {
            rows.push(Row {
                stage: k,
                segment: None,
                name: "part".into(),
                statistic,
                value,
                target,
            });
        }
    }
    let of_stage = |f: fn(&StageRows<'_>) -> f64| -> ArrayRef {
        Arc::new(Float64Array::from_iter_values(
            rows.iter().map(|r| f(&stages[r.stage as usize])),
        ))
    };
    let value = |i: usize| -> ArrayRef { Arc::new(rows.iter().map(|r| r.value[i]).collect::<Float64Array>()) };
    let columns: Vec<ArrayRef> = vec![
        Arc::new(UInt32Array::from_iter_values(
            rows.iter().map(|r| stages[r.stage as usize].stage),
        )),
        Arc::new(UInt64Array::from_iter_values(
            rows.iter().map(|r| stages[r.stage as usize].parts),
        )),
        of_stage(|s| s.preston_factor),
        of_stage(|s| s.delta_shift),
        of_stage(|s| s.kt_factor),
        Arc::new(
            rows.iter()
                .map(|r| Some(!stages[r.stage as usize].infeed.is_empty()))
                .collect::<BooleanArray>(),
        ),
        Arc::new(
            rows.iter()
                .map(|r| {
                    let infeed = stages[r.stage as usize].infeed;
                    r.segment.and_then(|j| infeed.get(j as usize).copied().flatten())
                })
                .collect::<Float64Array>(),
        ),
        Arc::new(rows.iter().map(|r| r.segment).collect::<UInt32Array>()),
        Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.name.as_str()))),
        Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.statistic))),
        value(0),
        value(1),
        value(2),
        Arc::new(rows.iter().map(|r| r.target).collect::<Float64Array>()),
        Arc::new(
            rows.iter()
                .map(|r| judge(r.value[1], r.value[2], r.target).map(Verdict::name))
                .collect::<StringArray>(),
        ),
    ];
    RecordBatch::try_new(belt_life_schema(), columns)
}

/// Writes `dir/belt_life.parquet` atomically.
pub(crate) fn write_belt_life(
    dir: &Path,
    path: &PathSegments,
    stages: &[StageRows<'_>],
    meta: &RunMetadata,
) -> Result<PathBuf, OutputError> {
    write_built(dir, BELT_LIFE_FILE, belt_life_batch(path, stages), meta)
}
