//! `sweep.parquet`: one row per grid point of `grindmc sweep` and segment,
//! the swept values and the segment's main statistics (a subset of
//! `segments.parquet`'s columns, [`SWEEP_STATS`]); its writer, and its
//! reader, which reduces the rows per grid point ([`SweepTable`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow_schema::{ArrowError, DataType, Schema, SchemaRef};

use super::columns::{column, field};
use super::description::RunDescription;
use super::files::SWEEP_FILE;
use super::metadata::RunMetadata;
use super::parquet::{read_table, write_built};
use super::path_segments::PathSegments;
use super::segments::segment_stat_columns;
use super::OutputError;
use crate::stats::SegmentStats;
use crate::study::Study;

/// One row of a sweep: the grid point, its parameter values, the segment
/// and the segment's statistics there.
pub(crate) type SweepRow = (u32, Vec<f64>, usize, SegmentStats);

/// The `segments.parquet` statistics a sweep keeps per grid point and segment.
const SWEEP_STATS: [&str; 9] = [
    "p_loss",
    "p_loss_lo",
    "p_loss_hi",
    "fn_min_p01",
    "fn_max_p99",
    "fn_mean_mean",
    "fn_max_limit",
    "p_over",
    "p_over_hi",
];

/// Schema of `sweep.parquet` over the swept parameters `keys`.
pub(crate) fn sweep_schema(keys: &[String]) -> SchemaRef {
    let mut fields = vec![field("point", DataType::UInt32, false, "", "grid point index")];
    fields.extend(keys.iter().map(|key| {
        field(
            key,
            DataType::Float64,
            false,
            "",
            "swept parameter, in the study file's units",
        )
    }));
    fields.extend([
        field("segment", DataType::UInt32, false, "", "segment index"),
        field("segment_name", DataType::Utf8, false, "", "segment name"),
        field("expect_contact", DataType::Boolean, false, "", "false for air moves"),
        field("n_variants", DataType::UInt64, false, "", "variants integrated"),
        field(
            "n_failed",
            DataType::UInt64,
            false,
            "",
            "variants that failed numerically",
        ),
    ]);
    fields.extend(segment_stat_columns(&SWEEP_STATS).into_iter().map(|(f, _)| f));
    Arc::new(Schema::new(fields))
}

/// The `sweep.parquet` batch, in [`sweep_schema`]'s column order.
fn sweep_batch(keys: &[String], path: &PathSegments, rows: &[SweepRow]) -> Result<RecordBatch, ArrowError> {
    let mut columns: Vec<ArrayRef> = vec![Arc::new(UInt32Array::from_iter_values(rows.iter().map(|r| r.0)))];
    for k in 0..keys.len() {
        columns.push(Arc::new(Float64Array::from_iter_values(rows.iter().map(|r| r.1[k]))));
    }
    columns.push(Arc::new(UInt32Array::from_iter_values(rows.iter().map(|r| r.2 as u32))));
    columns.push(Arc::new(StringArray::from_iter_values(
        rows.iter().map(|r| path.names[r.2].clone()),
    )));
    columns.push(Arc::new(BooleanArray::from_iter(
        rows.iter().map(|r| Some(path.expect_contact[r.2])),
    )));
    columns.push(Arc::new(UInt64Array::from_iter_values(
        rows.iter().map(|r| r.3.n_variants),
    )));
    columns.push(Arc::new(UInt64Array::from_iter_values(
        rows.iter().map(|r| r.3.n_failed),
    )));
    for (_, get) in segment_stat_columns(&SWEEP_STATS) {
        columns.push(Arc::new(Float64Array::from_iter(rows.iter().map(|r| get(&r.3)))));
    }
    RecordBatch::try_new(sweep_schema(keys), columns)
}

/// One grid point of a sweep, reduced over the path.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepPoint {
    pub values: Vec<f64>,
    /// Largest p_loss over the judged segments, and where.
    pub worst_p_loss: Option<f64>,
    pub worst_segment: Option<String>,
    /// Largest fn_max_p99 / fn_max_limit over segments with a limit.
    pub worst_force_ratio: Option<f64>,
    /// Every judged segment has p_loss ≤ the target and fn_max_p99 ≤ its limit.
    pub inside: bool,
}

/// `sweep.parquet` read back and reduced per grid point.
#[derive(Clone, Debug)]
pub struct SweepTable {
    pub params: Vec<String>,
    /// Segments the window is judged on (empty: every contact segment).
    pub window_segments: Vec<String>,
    pub variants: u64,
    pub p_loss_target: f64,
    pub points: Vec<SweepPoint>,
    pub description: RunDescription,
}

impl SweepTable {
    /// The distinct values of parameter `k`, in grid order.
    pub fn axis(&self, k: usize) -> Vec<f64> {
        let mut out: Vec<f64> = Vec::new();
        for p in &self.points {
            if !out.contains(&p.values[k]) {
                out.push(p.values[k]);
            }
        }
        out
    }
}

/// Reads `sweep.parquet` and reduces it per grid point.
pub fn read_sweep(path: &Path) -> Result<SweepTable, OutputError> {
    let table = read_table(path)?;
    let bad = |message: String| OutputError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let description = RunDescription::from_metadata(&table.metadata).map_err(|e| bad(e.to_string()))?;
    let sweep = description
        .sweep
        .clone()
        .ok_or_else(|| bad("no sweep parameters in the metadata: not written by grindmc sweep".into()))?;
    let (params, target, variants) = (sweep.params, sweep.p_loss_target, description.variants);
    // Segments the window is judged on; empty: every contact segment.
    let window = sweep.window_segments;
    let mut points: Vec<SweepPoint> = Vec::new();
    for batch in &table.batches {
        let point = column::<UInt32Array>(batch, "point").map_err(bad)?;
        let values: Vec<&Float64Array> = params
            .iter()
            .map(|p| column::<Float64Array>(batch, p))
            .collect::<Result<_, _>>()
            .map_err(bad)?;
        let name = column::<StringArray>(batch, "segment_name").map_err(bad)?;
        let contact = column::<BooleanArray>(batch, "expect_contact").map_err(bad)?;
        let f = |n: &str| column::<Float64Array>(batch, n).map_err(bad);
        let (p_loss, p99, limit) = (f("p_loss")?, f("fn_max_p99")?, f("fn_max_limit")?);
        let get = |c: &Float64Array, r: usize| (!c.is_null(r)).then(|| c.value(r));
        for r in 0..batch.num_rows() {
            let k = point.value(r) as usize;
            while points.len() <= k {
                points.push(SweepPoint {
                    values: Vec::new(),
                    worst_p_loss: None,
                    worst_segment: None,
                    worst_force_ratio: None,
                    inside: true,
                });
            }
            let pt = &mut points[k];
            pt.values = values.iter().map(|c| c.value(r)).collect();
            let judged = if window.is_empty() {
                contact.value(r)
            } else {
                window.iter().any(|w| w == name.value(r))
            };
            if !judged {
                continue;
            }
            {
                match get(p_loss, r) {
                    Some(p) => {
                        if pt.worst_p_loss.is_none_or(|w| p > w) {
                            pt.worst_p_loss = Some(p);
                            pt.worst_segment = Some(name.value(r).to_string());
                        }
                        if p > target {
                            pt.inside = false;
                        }
                    }
                    None => pt.inside = false,
                }
            }
            if let (Some(p99), Some(limit)) = (get(p99, r), get(limit, r)) {
                let ratio = p99 / limit;
                pt.worst_force_ratio = Some(pt.worst_force_ratio.map_or(ratio, |w| w.max(ratio)));
                if p99 > limit {
                    pt.inside = false;
                }
            }
        }
    }
    Ok(SweepTable {
        params,
        window_segments: window,
        variants,
        p_loss_target: target,
        points,
        description,
    })
}

/// Writes `dir/sweep.parquet` atomically: the swept parameters `keys` (in
/// the study file's units) and the rows, in order.
pub(crate) fn write_sweep(
    dir: &Path,
    keys: &[String],
    base: &Study,
    rows: &[SweepRow],
    meta: &RunMetadata,
) -> Result<PathBuf, OutputError> {
    write_built(dir, SWEEP_FILE, sweep_batch(keys, &PathSegments::of(base), rows), meta)
}
