//! `sweep.parquet`: one row per grid point of `grindmc sweep` and segment,
//! the swept values, the segment's main statistics (a subset of
//! `segments.parquet`'s columns, [`SWEEP_STATS`]), the targets the window
//! judges there with their verdicts, and the part's scrap share (the same on
//! each of a point's rows); its writer, and its reader, which reduces the
//! rows per grid point ([`SweepTable`]) and judges each point by the
//! targets' 95 % rule.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow_schema::{ArrowError, DataType, Schema, SchemaRef};

use super::columns::{column, field};
use super::description::RunDescription;
use super::files::SWEEP_FILE;
use super::metadata::RunMetadata;
use super::parquet::{read_table, write_built};
use super::part::{scrap_stat_columns, scrap_verdict, scrap_verdict_fields, TARGET_COLUMN};
use super::path_segments::{PathSegments, TARGETED_SHARES};
use super::segments::{segment_stat_columns, target_field, verdict_field};
use super::OutputError;
use crate::stats::verdict::{judge, Verdict};
use crate::stats::{PartStats, SegmentStats};
use crate::study::{SegmentTargets, Study};

/// One row of a sweep: the grid point, its parameter values, the segment,
/// the segment's statistics and the targets the window judges it by, and
/// the part's statistics and scrap target at the point.
#[derive(Clone, Debug)]
pub(crate) struct SweepRow {
    pub point: u32,
    pub values: Vec<f64>,
    pub segment: usize,
    pub stats: SegmentStats,
    pub targets: SegmentTargets,
    pub part: PartStats,
    pub scrap_target: Option<f64>,
    /// `mc`, `importance` or `subset`: what estimated the row's shares.
    pub estimator: &'static str,
    /// Why an estimate of the row is not trusted (its interval left out);
    /// empty otherwise.
    pub note: String,
}

/// The `segments.parquet` statistics a sweep keeps per grid point and
/// segment: every share a target judges, with its interval.
const SWEEP_STATS: [&str; 15] = [
    "p_loss",
    "p_loss_lo",
    "p_loss_hi",
    "fn_min_p01",
    "fn_max_p99",
    "fn_mean_mean",
    "fn_max_limit",
    "p_over",
    "p_over_lo",
    "p_over_hi",
    "fn_min_limit",
    "p_under",
    "p_under_lo",
    "p_under_hi",
    "fn_mean_sd",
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
    for t in &TARGETED_SHARES {
        fields.push(target_field(t));
        fields.push(verdict_field(t));
    }
    fields.extend(scrap_stat_columns().into_iter().map(|(f, _)| f));
    fields.extend(scrap_verdict_fields());
    fields.push(field(
        "estimator",
        DataType::Utf8,
        false,
        "",
        "what estimated the row's shares: mc (plain Monte Carlo, Wilson intervals), importance or subset (sweep --estimator; docs/model.md §15)",
    ));
    fields.push(field(
        "note",
        DataType::Utf8,
        false,
        "",
        "a rare-event estimator's shares that are a bound (no failing draw: the share null, below its interval's upper end) or that its diagnostics distrust (the interval null, the target undecided), and why; empty otherwise",
    ));
    Arc::new(Schema::new(fields))
}

/// The `sweep.parquet` batch, in [`sweep_schema`]'s column order.
fn sweep_batch(keys: &[String], path: &PathSegments, rows: &[SweepRow]) -> Result<RecordBatch, ArrowError> {
    let mut columns: Vec<ArrayRef> = vec![Arc::new(UInt32Array::from_iter_values(rows.iter().map(|r| r.point)))];
    for k in 0..keys.len() {
        columns.push(Arc::new(Float64Array::from_iter_values(
            rows.iter().map(|r| r.values[k]),
        )));
    }
    columns.push(Arc::new(UInt32Array::from_iter_values(
        rows.iter().map(|r| r.segment as u32),
    )));
    columns.push(Arc::new(StringArray::from_iter_values(
        rows.iter().map(|r| path.names[r.segment].clone()),
    )));
    columns.push(Arc::new(BooleanArray::from_iter(
        rows.iter().map(|r| Some(path.expect_contact[r.segment])),
    )));
    columns.push(Arc::new(UInt64Array::from_iter_values(
        rows.iter().map(|r| r.stats.n_variants),
    )));
    columns.push(Arc::new(UInt64Array::from_iter_values(
        rows.iter().map(|r| r.stats.n_failed),
    )));
    for (_, get) in segment_stat_columns(&SWEEP_STATS) {
        columns.push(Arc::new(Float64Array::from_iter(rows.iter().map(|r| get(&r.stats)))));
    }
    for t in &TARGETED_SHARES {
        columns.push(Arc::new(Float64Array::from_iter(
            rows.iter().map(|r| (t.target)(&r.targets)),
        )));
        let verdicts = rows.iter().map(|r| t.verdict(&r.targets, &r.stats).map(Verdict::name));
        columns.push(Arc::new(verdicts.collect::<StringArray>()));
    }
    for (_, get) in scrap_stat_columns() {
        columns.push(Arc::new(Float64Array::from_iter(rows.iter().map(|r| get(&r.part)))));
    }
    columns.push(Arc::new(Float64Array::from_iter(rows.iter().map(|r| r.scrap_target))));
    let verdicts = rows
        .iter()
        .map(|r| scrap_verdict(&r.part, r.scrap_target).map(Verdict::name));
    columns.push(Arc::new(verdicts.collect::<StringArray>()));
    columns.push(Arc::new(StringArray::from_iter_values(
        rows.iter().map(|r| r.estimator),
    )));
    columns.push(Arc::new(StringArray::from_iter_values(
        rows.iter().map(|r| r.note.as_str()),
    )));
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
    /// Every target judged at the point, by the targets' 95 % rule: pass
    /// (inside the window: every target demonstrated), fail (outside: some
    /// target fails), undecided (none fails, some is not demonstrated);
    /// `None` where no target is judged.
    pub verdict: Option<Verdict>,
    /// What decides the verdict: the failing targets (`segment share`), or
    /// where none fails the undecided ones; empty for a pass.
    pub deciding: Vec<String>,
}

impl SweepPoint {
    /// Inside the window: every target demonstrated at 95 %.
    pub fn inside(&self) -> bool {
        self.verdict == Some(Verdict::Pass)
    }
}

/// The targets judged at one grid point, gathered row by row.
#[derive(Default)]
struct PointJudgement {
    failed: Vec<String>,
    undecided: Vec<String>,
    judged: bool,
}

impl PointJudgement {
    fn add(&mut self, what: impl FnOnce() -> String, verdict: Option<Verdict>, has_target: bool) {
        if !has_target {
            return;
        }
        self.judged = true;
        match verdict {
            Some(Verdict::Pass) => {}
            Some(Verdict::Fail) => self.failed.push(what()),
            // A target without an interval (no variant succeeded) is not demonstrated.
            Some(Verdict::Undecided) | None => self.undecided.push(what()),
        }
    }

    fn verdict(self) -> (Option<Verdict>, Vec<String>) {
        match (self.failed.is_empty(), self.undecided.is_empty(), self.judged) {
            (false, _, _) => (Some(Verdict::Fail), self.failed),
            (true, false, _) => (Some(Verdict::Undecided), self.undecided),
            (true, true, true) => (Some(Verdict::Pass), Vec::new()),
            (true, true, false) => (None, Vec::new()),
        }
    }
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

/// Reads `sweep.parquet` and reduces it per grid point: the largest p_loss
/// and force ratio over the judged segments, and the point's verdict from
/// every row's targets (recomputed from the intervals and targets, as the
/// runs judge them) and the part's scrap target.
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
    // Segments the largest p_loss is taken over; empty: every contact segment.
    let window = sweep.window_segments;
    let mut points: Vec<SweepPoint> = Vec::new();
    let mut judgements: Vec<PointJudgement> = Vec::new();
    for batch in &table.batches {
        let point = column::<UInt32Array>(batch, "point").map_err(bad)?;
        let values: Vec<&Float64Array> = params
            .iter()
            .map(|p| column::<Float64Array>(batch, p))
            .collect::<Result<_, _>>()
            .map_err(bad)?;
        let name = super::columns::names(batch, "segment_name").map_err(bad)?;
        let contact = column::<BooleanArray>(batch, "expect_contact").map_err(bad)?;
        let f = |n: &str| column::<Float64Array>(batch, n).map_err(bad);
        let (p_loss, p99, limit) = (f("p_loss")?, f("fn_max_p99")?, f("fn_max_limit")?);
        // Per targeted share: its interval's ends and its target.
        let shares = TARGETED_SHARES
            .iter()
            .map(|t| {
                let share = t.share;
                Ok((
                    share,
                    f(&format!("{share}_lo"))?,
                    f(&format!("{share}_hi"))?,
                    f(&format!("target_{share}"))?,
                ))
            })
            .collect::<Result<Vec<_>, OutputError>>()?;
        let (scrap_lo, scrap_hi, scrap_target) = (f("p_scrap_lo")?, f("p_scrap_hi")?, f(TARGET_COLUMN)?);
        let get = |c: &Float64Array, r: usize| (!c.is_null(r)).then(|| c.value(r));
        for (r, segment_name) in name.iter().enumerate() {
            let k = point.value(r) as usize;
            while points.len() <= k {
                points.push(SweepPoint {
                    values: Vec::new(),
                    worst_p_loss: None,
                    worst_segment: None,
                    worst_force_ratio: None,
                    verdict: None,
                    deciding: Vec::new(),
                });
                judgements.push(PointJudgement::default());
            }
            let (pt, judgement) = (&mut points[k], &mut judgements[k]);
            if pt.values.is_empty() {
                // The part's scrap, once per point (each of its rows has it).
                let t = get(scrap_target, r);
                let verdict = judge(get(scrap_lo, r), get(scrap_hi, r), t);
                judgement.add(|| "part p_scrap".into(), verdict, t.is_some());
            }
            pt.values = values.iter().map(|c| c.value(r)).collect();
            for (share, lo, hi, t) in &shares {
                let t = get(t, r);
                let verdict = judge(get(lo, r), get(hi, r), t);
                judgement.add(|| format!("{} {share}", segment_name), verdict, t.is_some());
            }
            let judged = if window.is_empty() {
                contact.value(r)
            } else {
                window.iter().any(|w| w == segment_name)
            };
            if !judged {
                continue;
            }
            if let Some(p) = get(p_loss, r) {
                if pt.worst_p_loss.is_none_or(|w| p > w) {
                    pt.worst_p_loss = Some(p);
                    pt.worst_segment = Some(segment_name.clone());
                }
            }
            if let (Some(p99), Some(limit)) = (get(p99, r), get(limit, r)) {
                let ratio = p99 / limit;
                pt.worst_force_ratio = Some(pt.worst_force_ratio.map_or(ratio, |w| w.max(ratio)));
            }
        }
    }
    for (pt, judgement) in points.iter_mut().zip(judgements) {
        (pt.verdict, pt.deciding) = judgement.verdict();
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
