//! `tune.parquet` (one row per segment: the tuned infeed, its window, the
//! risks at the chosen value, the tolerances an infeasible segment needs and
//! the verification run) and `tune_curves.parquet` (every candidate the
//! search evaluated): schemas, writers and readers, in one place.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow_schema::{ArrowError, DataType, Schema, SchemaRef};

use super::columns::{self, field, stat_columns, StatColumn};
use super::files::{TUNE_CURVES_FILE, TUNE_FILE};
use super::metadata::RunMetadata;
use super::parquet::{read_table, write_built};
use super::OutputError;

/// One row of `tune.parquet`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TuneRow {
    pub segment: u32,
    pub segment_name: String,
    /// True when the search tuned this segment.
    pub tuned: bool,
    /// Why a segment was not tuned (null when it was).
    pub note: Option<String>,
    /// `None` for a segment not searched.
    pub feasible: Option<bool>,
    pub verify_verdict: Option<String>,
    pub needed_casting_dctg: Option<u32>,
    /// The window's edge is the end of the search range (null: no window).
    pub window_lo_open: Option<bool>,
    pub window_hi_open: Option<bool>,
    /// The target that sets each window edge, as "segment share".
    pub window_lo_set_by: Option<String>,
    pub window_hi_set_by: Option<String>,
    /// Other segments' targets this segment's shift cannot meet.
    pub unreachable: Option<String>,
    /// The study's own program's verdict on the verification's variants.
    pub verify_verdict_before: Option<String>,
    pub delta_start_before: Option<f64>,
    pub delta_end_before: Option<f64>,
    pub delta_start: Option<f64>,
    pub delta_end: Option<f64>,
    pub delta_shift: Option<f64>,
    pub delta_shift_lo: Option<f64>,
    pub delta_shift_hi: Option<f64>,
    pub target_p_loss: Option<f64>,
    pub target_p_over: Option<f64>,
    pub target_p_under: Option<f64>,
    pub p_loss: Option<f64>,
    pub p_loss_lo: Option<f64>,
    pub p_loss_hi: Option<f64>,
    pub p_over: Option<f64>,
    pub p_over_lo: Option<f64>,
    pub p_over_hi: Option<f64>,
    pub p_under: Option<f64>,
    pub p_under_lo: Option<f64>,
    pub p_under_hi: Option<f64>,
    pub needed_casting_scale: Option<f64>,
    pub needed_placement_scale: Option<f64>,
    pub needed_eccentricity_scale: Option<f64>,
    pub verify_p_loss: Option<f64>,
    pub verify_p_loss_hi: Option<f64>,
    pub verify_p_over: Option<f64>,
    pub verify_p_over_hi: Option<f64>,
    pub verify_p_under: Option<f64>,
    pub verify_p_under_hi: Option<f64>,
    pub delta_shift_resolution: Option<f64>,
}

/// The number columns of `tune.parquet`, in file order, after `segment`,
/// `segment_name`, `tuned`, `note`, `feasible`, `verify_verdict`,
/// `needed_casting_dctg` and the window's flags and names and `verify_verdict_before`.
const TUNE_COLUMNS: [StatColumn<TuneRow>; 29] = stat_columns![
    delta_start_before("m", "delta_start in the study as written"),
    delta_end_before("m", "delta_end in the study as written"),
    delta_start("m", "delta_start of the tuned program"),
    delta_end("m", "delta_end of the tuned program"),
    delta_shift("m", "the shift chosen for this segment (moves both ends; a continuous joint moves by both neighbours' shifts)"),
    delta_shift_lo("m", "smallest shift where every low-side target of the search (p_loss and p_under of the segment and of the untuned segments its shift moves) is demonstrated at the search's z (grindmc.tune_search_z), the others as tuned; null when the window is empty"),
    delta_shift_hi("m", "largest shift where every p_over target of the search (the segment's and its untuned neighbours', the air moves' touch-down included) is demonstrated; null when the window is empty"),
    target_p_loss("1", "the segment's p_loss target (null if none)"),
    target_p_over("1", "the segment's p_over target (null if none)"),
    target_p_under("1", "the segment's p_under target (null if none)"),
    share(p_loss, p_loss_lo, p_loss_hi, "p_loss of the tuned program on the search's variants (whole path)"),
    share(p_over, p_over_lo, p_over_hi, "p_over of the tuned program on the search's variants"),
    share(p_under, p_under_lo, p_under_hi, "p_under of the tuned program on the search's variants"),
    needed_casting_scale("1", "infeasible segment: largest factor on the casting-offset spread with a feasible shift (null if feasible, fixed, or none in [0, 1])"),
    needed_placement_scale("1", "infeasible segment: largest factor on the placement spread with a feasible shift"),
    needed_eccentricity_scale("1", "infeasible segment: largest factor on the wheel eccentricity with a feasible shift"),
    verify_p_loss("1", "p_loss in the verification run (independent seed; with --verify-estimator importance or subset, that estimator's estimate: grindmc.estimator in the metadata)"),
    verify_p_loss_hi("1", "its 95 % upper bound (Wilson's, or the estimator's)"),
    verify_p_over("1", "p_over in the verification run"),
    verify_p_over_hi("1", "its 95 % upper bound"),
    verify_p_under("1", "p_under in the verification run"),
    verify_p_under_hi("1", "its 95 % upper bound"),
    delta_shift_resolution("m", "the grid of the search's shifts"),
];

/// Schema of `tune.parquet`.
pub(crate) fn tune_schema() -> SchemaRef {
    let mut fields = vec![
        field("segment", DataType::UInt32, false, "", "segment index"),
        field("segment_name", DataType::Utf8, false, "", "segment name"),
        field("tuned", DataType::Boolean, false, "", "true when tune searched this segment's infeed"),
        field("note", DataType::Utf8, true, "", "why the segment was not tuned"),
        field(
            "feasible",
            DataType::Boolean,
            true,
            "",
            "a shift meets every target of the segment at 95 % in the search (null if not searched)",
        ),
        field(
            "verify_verdict",
            DataType::Utf8,
            true,
            "",
            "the verification run's worst verdict over the segment's targets: pass, undecided or fail (null without targets)",
        ),
        field(
            "needed_casting_dctg",
            DataType::UInt32,
            true,
            "",
            "the coarsest ISO 8062-3 DCTG grade (nominal dimension 63-100 mm) within the needed casting spread",
        ),
        field(
            "window_lo_open",
            DataType::Boolean,
            true,
            "",
            "the window's lower edge is the end of --max-shift: the true edge may lie lower (null when the window is empty)",
        ),
        field(
            "window_hi_open",
            DataType::Boolean,
            true,
            "",
            "the window's upper edge is the end of --max-shift: the true edge may lie higher (null when the window is empty)",
        ),
        field(
            "window_lo_set_by",
            DataType::Utf8,
            true,
            "",
            "the target that sets the lower edge (failing just below it), as 'segment share'; null at the end of the range or without an edge",
        ),
        field(
            "window_hi_set_by",
            DataType::Utf8,
            true,
            "",
            "the target that sets the upper edge (failing just above it)",
        ),
        field(
            "unreachable",
            DataType::Utf8,
            true,
            "",
            "targets of other segments this segment's shift moves but cannot meet at any shift in range ('segment share', comma-separated), left out of its search",
        ),
        field(
            "verify_verdict_before",
            DataType::Utf8,
            true,
            "",
            "the study's own program's worst verdict over the segment's targets on the verification's variants: a pass here and not in verify_verdict is a target tuning lost",
        ),
    ];
    fields.extend(TUNE_COLUMNS.iter().map(StatColumn::field));
    Arc::new(Schema::new(fields))
}

/// The `tune.parquet` batch.
fn tune_batch(rows: &[TuneRow]) -> Result<RecordBatch, ArrowError> {
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(UInt32Array::from_iter_values(rows.iter().map(|r| r.segment))),
        Arc::new(StringArray::from_iter_values(
            rows.iter().map(|r| r.segment_name.as_str()),
        )),
        Arc::new(BooleanArray::from_iter(rows.iter().map(|r| Some(r.tuned)))),
        Arc::new(StringArray::from_iter(rows.iter().map(|r| r.note.as_deref()))),
        Arc::new(BooleanArray::from_iter(rows.iter().map(|r| r.feasible))),
        Arc::new(StringArray::from_iter(rows.iter().map(|r| r.verify_verdict.as_deref()))),
        Arc::new(UInt32Array::from_iter(rows.iter().map(|r| r.needed_casting_dctg))),
        Arc::new(BooleanArray::from_iter(rows.iter().map(|r| r.window_lo_open))),
        Arc::new(BooleanArray::from_iter(rows.iter().map(|r| r.window_hi_open))),
        Arc::new(StringArray::from_iter(
            rows.iter().map(|r| r.window_lo_set_by.as_deref()),
        )),
        Arc::new(StringArray::from_iter(
            rows.iter().map(|r| r.window_hi_set_by.as_deref()),
        )),
        Arc::new(StringArray::from_iter(rows.iter().map(|r| r.unreachable.as_deref()))),
        Arc::new(StringArray::from_iter(
            rows.iter().map(|r| r.verify_verdict_before.as_deref()),
        )),
    ];
    columns.extend(
        TUNE_COLUMNS
            .iter()
            .map(|c| Arc::new(Float64Array::from_iter(rows.iter().map(c.get))) as ArrayRef),
    );
    RecordBatch::try_new(tune_schema(), columns)
}

/// Reads `tune.parquet` back, every column by name.
pub fn read_tune(path: &Path) -> Result<(Vec<TuneRow>, RunMetadata), OutputError> {
    let table = read_table(path)?;
    let bad = |message: String| OutputError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let mut rows = Vec::new();
    for batch in &table.batches {
        let segment = columns::column::<UInt32Array>(batch, "segment").map_err(bad)?;
        let name = columns::names(batch, "segment_name").map_err(bad)?;
        let tuned = columns::column::<BooleanArray>(batch, "tuned").map_err(bad)?;
        let note = columns::column::<StringArray>(batch, "note").map_err(bad)?;
        let feasible = columns::column::<BooleanArray>(batch, "feasible").map_err(bad)?;
        let verdict = columns::column::<StringArray>(batch, "verify_verdict").map_err(bad)?;
        let dctg = columns::column::<UInt32Array>(batch, "needed_casting_dctg").map_err(bad)?;
        let flag = |name: &str| columns::column::<BooleanArray>(batch, name).map_err(bad);
        let string = |name: &str| columns::column::<StringArray>(batch, name).map_err(bad);
        let (lo_open, hi_open) = (flag("window_lo_open")?, flag("window_hi_open")?);
        let (lo_by, hi_by) = (string("window_lo_set_by")?, string("window_hi_set_by")?);
        let (unreachable, before) = (string("unreachable")?, string("verify_verdict_before")?);
        let numbers: Vec<&Float64Array> = TUNE_COLUMNS
            .iter()
            .map(|c| columns::column::<Float64Array>(batch, c.name))
            .collect::<Result<_, _>>()
            .map_err(bad)?;
        for (r, segment_name) in name.iter().enumerate() {
            let text = |c: &StringArray| (!c.is_null(r)).then(|| c.value(r).to_string());
            let yes = |c: &BooleanArray| (!c.is_null(r)).then(|| c.value(r));
            let mut row = TuneRow {
                segment: segment.value(r),
                segment_name: segment_name.clone(),
                tuned: tuned.value(r),
                note: text(note),
                feasible: yes(feasible),
                verify_verdict: text(verdict),
                needed_casting_dctg: (!dctg.is_null(r)).then(|| dctg.value(r)),
                window_lo_open: yes(lo_open),
                window_hi_open: yes(hi_open),
                window_lo_set_by: text(lo_by),
                window_hi_set_by: text(hi_by),
                unreachable: text(unreachable),
                verify_verdict_before: text(before),
                ..TuneRow::default()
            };
            for (spec, c) in TUNE_COLUMNS.iter().zip(&numbers) {
                (spec.set)(&mut row, (!c.is_null(r)).then(|| c.value(r)));
            }
            rows.push(row);
        }
    }
    Ok((rows, table.metadata))
}

/// One candidate the search evaluated (`tune_curves.parquet`).
#[derive(Clone, Debug, PartialEq)]
pub struct CurvePoint {
    pub round: u32,
    pub segment: u32,
    pub segment_name: String,
    /// The spread narrowed in a tolerance search, and its factor.
    pub spread: Option<String>,
    pub factor: Option<f64>,
    pub delta_shift: f64,
    pub n: u64,
    pub lost: u64,
    pub over: u64,
    pub under: u64,
}

pub(crate) fn curve_schema() -> SchemaRef {
    let count = |name: &str, doc: &str| field(name, DataType::UInt64, false, "", doc);
    Arc::new(Schema::new(vec![
        field(
            "round",
            DataType::UInt32,
            false,
            "",
            "round of the search over the segments (from 1); 0 for tolerance searches",
        ),
        field("segment", DataType::UInt32, false, "", "segment searched"),
        field("segment_name", DataType::Utf8, false, "", "segment name"),
        field(
            "spread",
            DataType::Utf8,
            true,
            "",
            "casting, placement or eccentricity during a tolerance search; null otherwise",
        ),
        field("factor", DataType::Float64, true, "1", "the factor on that spread"),
        field(
            "delta_shift",
            DataType::Float64,
            false,
            "m",
            "the candidate shift of the segment",
        ),
        count("n", "variants that did not fail, on the path up to the segment's end"),
        count("lost", "of them, variants that lose contact on the segment"),
        count("over", "variants whose fn_max exceeds fn_max_limit on the segment"),
        count("under", "variants whose fn_min falls below fn_min_limit on the segment"),
    ]))
}

fn curve_batch(points: &[CurvePoint]) -> Result<RecordBatch, ArrowError> {
    let u64s =
        |get: fn(&CurvePoint) -> u64| Arc::new(UInt64Array::from_iter_values(points.iter().map(get))) as ArrayRef;
    RecordBatch::try_new(
        curve_schema(),
        vec![
            Arc::new(UInt32Array::from_iter_values(points.iter().map(|p| p.round))),
            Arc::new(UInt32Array::from_iter_values(points.iter().map(|p| p.segment))),
            Arc::new(StringArray::from_iter_values(
                points.iter().map(|p| p.segment_name.as_str()),
            )),
            Arc::new(StringArray::from_iter(points.iter().map(|p| p.spread.as_deref()))),
            Arc::new(Float64Array::from_iter(points.iter().map(|p| p.factor))),
            Arc::new(Float64Array::from_iter_values(points.iter().map(|p| p.delta_shift))),
            u64s(|p| p.n),
            u64s(|p| p.lost),
            u64s(|p| p.over),
            u64s(|p| p.under),
        ],
    )
}

/// Reads `tune_curves.parquet` back.
pub fn read_curves(path: &Path) -> Result<Vec<CurvePoint>, OutputError> {
    let table = read_table(path)?;
    let bad = |message: String| OutputError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let mut points = Vec::new();
    for batch in &table.batches {
        let u32s = |n: &str| columns::column::<UInt32Array>(batch, n).map_err(bad);
        let u64s = |n: &str| columns::column::<UInt64Array>(batch, n).map_err(bad);
        let (round, segment) = (u32s("round")?, u32s("segment")?);
        let name = columns::names(batch, "segment_name").map_err(bad)?;
        let spread = columns::column::<StringArray>(batch, "spread").map_err(bad)?;
        let factor = columns::column::<Float64Array>(batch, "factor").map_err(bad)?;
        let shift = columns::column::<Float64Array>(batch, "delta_shift").map_err(bad)?;
        let (n, lost, over, under) = (u64s("n")?, u64s("lost")?, u64s("over")?, u64s("under")?);
        for (r, segment_name) in name.iter().enumerate() {
            points.push(CurvePoint {
                round: round.value(r),
                segment: segment.value(r),
                segment_name: segment_name.clone(),
                spread: (!spread.is_null(r)).then(|| spread.value(r).to_string()),
                factor: (!factor.is_null(r)).then(|| factor.value(r)),
                delta_shift: shift.value(r),
                n: n.value(r),
                lost: lost.value(r),
                over: over.value(r),
                under: under.value(r),
            });
        }
    }
    Ok(points)
}

/// Writes `dir/tune.parquet` atomically.
pub(crate) fn write_tune(dir: &Path, rows: &[TuneRow], meta: &RunMetadata) -> Result<PathBuf, OutputError> {
    write_built(dir, TUNE_FILE, tune_batch(rows), meta)
}

/// Writes `dir/tune_curves.parquet` atomically.
pub(crate) fn write_curves(dir: &Path, points: &[CurvePoint], meta: &RunMetadata) -> Result<PathBuf, OutputError> {
    write_built(dir, TUNE_CURVES_FILE, curve_batch(points), meta)
}
