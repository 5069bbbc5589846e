//! `estimates.parquet` and `design_points.parquet` of a rare-event run
//! (`--estimator importance` or `subset`, docs/model.md §15): one row per
//! share estimated (each segment's p_loss, p_over, p_under and the part's
//! shares) with the estimator's own interval and diagnostics, and one row
//! per failure region and input for the design points, and (importance
//! sampling) the force envelope's far-tail quantiles in
//! `force_tails.parquet`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow_schema::{ArrowError, DataType, Schema, SchemaRef};

use super::columns::{column, f64_field, field};
use super::files::{DESIGN_POINTS_FILE, ESTIMATES_FILE, FORCE_TAILS_FILE};
use super::metadata::RunMetadata;
use super::parquet::{read_table, write_built};
use super::path_segments::TARGETED_SHARES;
use super::OutputError;
use crate::stats::rare::tails::TailQuantile;
use crate::stats::rare::{RareEstimate, Status};
use crate::stats::verdict::Verdict;

/// One share as a rare-event estimator found it.
#[derive(Clone, Debug)]
pub struct EstimateRow {
    /// The segment's name; `None` for the part's shares.
    pub segment: Option<String>,
    pub share: &'static str,
    pub estimate: RareEstimate,
    pub target: Option<f64>,
    pub verdict: Option<Verdict>,
}

/// One input of one failure region's design point.
#[derive(Clone, Debug)]
pub struct DesignPointRow {
    pub segment: String,
    pub share: &'static str,
    pub beta: f64,
    pub input: String,
    pub unit: String,
    pub normal: f64,
    pub value: f64,
    pub importance: f64,
}

/// Schema of `estimates.parquet`.
pub(crate) fn estimates_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        field("segment", DataType::Utf8, true, "", "the segment's name; null for the part's shares"),
        field(
            "share",
            DataType::Utf8,
            false,
            "",
            "p_loss, p_over, p_under (a segment's) or p_part_loss, p_part_over, p_part_under, p_scrap (the part's)",
        ),
        field("estimator", DataType::Utf8, false, "", "importance or subset"),
        f64_field("estimate", "1", "the share; 0 where status is bound"),
        f64_field(
            "ci_lo",
            "1",
            "95 % interval, lower end: importance sampling's weighted CLT interval, subset simulation's log-normal one",
        ),
        f64_field("ci_hi", "1", "95 % interval, upper end; where status is bound, the share is below it"),
        f64_field("cov", "1", "the estimator's coefficient of variation (standard error over the estimate)"),
        field("hits", DataType::UInt64, false, "", "failing variants behind the estimate"),
        f64_field(
            "effective_hits",
            "1",
            "effective failing samples: (Σw)²/Σw² of the failing weights, or the last level's failing samples over 1 + γ",
        ),
        field(
            "status",
            DataType::Utf8,
            false,
            "",
            "resolved (the interval's diagnostics hold), bound (no failing variant: only ci_hi is known) or untrusted",
        ),
        field("note", DataType::Utf8, false, "", "why an untrusted estimate is not trusted; empty otherwise"),
        f64_field("target", "1", "the study's target for this share (null if none)"),
        field(
            "verdict",
            DataType::Utf8,
            true,
            "",
            "pass (ci_hi at or below the target), fail (ci_lo above it) or undecided (an untrusted estimate always); null without a target",
        ),
        field("method", DataType::Utf8, false, "", "what the estimator's stages or levels did"),
    ]))
}

/// One far-tail quantile of a segment's force, N.
#[derive(Clone, Debug)]
pub struct ForceTailRow {
    pub segment: String,
    /// `fn_max_p9999` and the like, as `segments.parquet` names quantiles.
    pub quantile: String,
    /// The quantile in N: its estimate, interval, effective draws and status.
    pub tail: TailQuantile,
}

/// Schema of `force_tails.parquet`.
pub(crate) fn force_tails_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        field("segment", DataType::Utf8, false, "", "the segment's name"),
        field(
            "quantile",
            DataType::Utf8,
            false,
            "",
            "fn_max_p99, fn_max_p9999, fn_max_p999999 (the share of parts above is 1e-2, 1e-4, 1e-6) or fn_min_p01, fn_min_p0001, fn_min_p000001 (the share below)",
        ),
        f64_field("level", "1", "the share of parts beyond the quantile: above it for fn_max, below it for fn_min"),
        f64_field("value", "N", "the quantile's estimate; null where the draws do not reach the level"),
        f64_field(
            "ci_lo",
            "N",
            "95 % interval, lower end: the forces at which the weighted share's 95 % interval holds the level",
        ),
        f64_field("ci_hi", "N", "95 % interval, upper end"),
        f64_field(
            "effective_draws",
            "1",
            "effective weighted draws beyond the estimate, (Σw)²/Σw² of their weights",
        ),
        field(
            "status",
            DataType::Utf8,
            false,
            "",
            "resolved (at least 30 effective draws beyond the estimate) or untrusted",
        ),
        field("note", DataType::Utf8, false, "", "why an untrusted quantile is not trusted; empty otherwise"),
    ]))
}

fn force_tails_batch(rows: &[ForceTailRow]) -> Result<RecordBatch, ArrowError> {
    let f = |get: fn(&TailQuantile) -> f64| -> ArrayRef {
        Arc::new(Float64Array::from(
            rows.iter()
                .map(|r| Some(get(&r.tail)).filter(|v| v.is_finite()))
                .collect::<Vec<_>>(),
        ))
    };
    let s = |get: fn(&ForceTailRow) -> String| -> ArrayRef {
        Arc::new(StringArray::from(rows.iter().map(get).collect::<Vec<_>>()))
    };
    let columns: Vec<ArrayRef> = vec![
        s(|r| r.segment.clone()),
        s(|r| r.quantile.clone()),
        f(|t| t.level),
        f(|t| t.value),
        f(|t| t.lo),
        f(|t| t.hi),
        f(|t| t.ess),
        s(|r| r.tail.status.name().to_string()),
        s(|r| r.tail.status.reason().to_string()),
    ];
    RecordBatch::try_new(force_tails_schema(), columns)
}

/// Schema of `design_points.parquet`.
pub(crate) fn design_points_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        field("segment", DataType::Utf8, false, "", "the failure region's segment"),
        field("share", DataType::Utf8, false, "", "the failure region's share: p_loss, p_over or p_under"),
        f64_field(
            "beta",
            "1",
            "distance of the design point from the nominal in the inputs' standard normal space (the reliability index)",
        ),
        field("input", DataType::Utf8, false, "", "the sampled input, as samples.parquet names it"),
        field("unit", DataType::Utf8, false, "", "the input's SI unit"),
        f64_field("normal", "1", "the input's coordinate of the design point in standard normal space"),
        f64_field("value", "", "the input's value at the design point, in the unit of column unit"),
        f64_field(
            "importance",
            "1",
            "importance factor αᵢ² = zᵢ²/β²: the share of β² this input carries (the region's sum to 1)",
        ),
    ]))
}

fn estimates_batch(rows: &[EstimateRow], estimator: &str, method: &str) -> Result<RecordBatch, ArrowError> {
    let f = |get: fn(&RareEstimate) -> f64| -> ArrayRef {
        Arc::new(Float64Array::from(
            rows.iter().map(|r| get(&r.estimate)).collect::<Vec<_>>(),
        ))
    };
    let s = |values: Vec<String>| -> ArrayRef { Arc::new(StringArray::from(values)) };
    let columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from(
            rows.iter().map(|r| r.segment.clone()).collect::<Vec<_>>(),
        )),
        s(rows.iter().map(|r| r.share.to_string()).collect()),
        s(vec![estimator.to_string(); rows.len()]),
        f(|e| e.p),
        f(|e| e.lo),
        f(|e| e.hi),
        Arc::new(Float64Array::from(
            rows.iter()
                .map(|r| r.estimate.cov.is_finite().then_some(r.estimate.cov))
                .collect::<Vec<_>>(),
        )),
        Arc::new(UInt64Array::from(
            rows.iter().map(|r| r.estimate.hits).collect::<Vec<_>>(),
        )),
        f(|e| e.ess),
        s(rows.iter().map(|r| r.estimate.status.name().to_string()).collect()),
        s(rows.iter().map(|r| r.estimate.status.reason().to_string()).collect()),
        Arc::new(Float64Array::from(rows.iter().map(|r| r.target).collect::<Vec<_>>())),
        Arc::new(StringArray::from(
            rows.iter().map(|r| r.verdict.map(Verdict::name)).collect::<Vec<_>>(),
        )),
        s(vec![method.to_string(); rows.len()]),
    ];
    RecordBatch::try_new(estimates_schema(), columns)
}

fn design_points_batch(rows: &[DesignPointRow]) -> Result<RecordBatch, ArrowError> {
    let s = |get: fn(&DesignPointRow) -> String| -> ArrayRef {
        Arc::new(StringArray::from(rows.iter().map(get).collect::<Vec<_>>()))
    };
    let f = |get: fn(&DesignPointRow) -> f64| -> ArrayRef {
        Arc::new(Float64Array::from(rows.iter().map(get).collect::<Vec<_>>()))
    };
    let columns: Vec<ArrayRef> = vec![
        s(|r| r.segment.clone()),
        s(|r| r.share.to_string()),
        f(|r| r.beta),
        s(|r| r.input.clone()),
        s(|r| r.unit.clone()),
        f(|r| r.normal),
        f(|r| r.value),
        f(|r| r.importance),
    ];
    RecordBatch::try_new(design_points_schema(), columns)
}

/// What a rare-event run writes: its estimates, design points, the
/// estimator's name and what its stages or levels did.
pub struct RareTables<'a> {
    pub rows: &'a [EstimateRow],
    pub points: &'a [DesignPointRow],
    /// The force envelope's far tails (importance sampling; none for subset simulation).
    pub tails: &'a [ForceTailRow],
    pub estimator: &'a str,
    pub method: &'a str,
}

/// Writes the three files into `dir`.
pub(crate) fn write_estimates(
    dir: &Path,
    tables: &RareTables<'_>,
    meta: &RunMetadata,
) -> Result<Vec<PathBuf>, OutputError> {
    let RareTables {
        rows,
        points,
        tails,
        estimator,
        method,
    } = *tables;
    Ok(vec![
        write_built(dir, ESTIMATES_FILE, estimates_batch(rows, estimator, method), meta)?,
        write_built(dir, DESIGN_POINTS_FILE, design_points_batch(points), meta)?,
        write_built(dir, FORCE_TAILS_FILE, force_tails_batch(tails), meta)?,
    ])
}

/// What a rare-event run writes of every variant it integrated:
/// `samples.parquet` with each one's phase and log weight, and
/// `variants.parquet` with the outcomes kept.
pub struct RareVariantTables<'a> {
    pub samples: &'a [crate::sampling::Sample],
    pub phases: &'a [&'a str],
    pub log_weights: &'a [Option<f64>],
    pub outcomes: &'a [crate::model::VariantOutcome],
}

/// Writes the two per-variant files of a rare-event run into `dir`.
pub(crate) fn write_rare_variants(
    dir: &Path,
    study: &crate::study::Study,
    tables: &RareVariantTables<'_>,
    meta: &RunMetadata,
) -> Result<Vec<PathBuf>, OutputError> {
    let samples = super::samples::weighted_samples_batch(study, tables.samples, tables.phases, tables.log_weights);
    let variants = super::variants::variants_batch(tables.outcomes, study.segments.len());
    Ok(vec![
        write_built(dir, super::files::SAMPLES_FILE, samples, meta)?,
        write_built(dir, super::files::VARIANTS_FILE, variants, meta)?,
    ])
}

/// The part's shares as `estimates.parquet` (and `part.parquet`) name
/// them: unions of the segments' failure regions.
pub const PART_SHARES: [&str; 4] = ["p_part_loss", "p_part_over", "p_part_under", "p_scrap"];

/// A rare-event run's files read back: the run's description (the
/// metadata), its estimates, design points and far-tail forces.
pub(crate) struct RareRead {
    pub metadata: RunMetadata,
    pub estimator: String,
    pub method: String,
    pub rows: Vec<EstimateRow>,
    pub points: Vec<DesignPointRow>,
    /// Empty where the folder has no `force_tails.parquet`.
    pub tails: Vec<ForceTailRow>,
}

/// One file's rows as one batch.
fn whole(path: &Path) -> Result<(RunMetadata, RecordBatch), OutputError> {
    let table = read_table(path)?;
    let batch =
        arrow_select::concat::concat_batches(&table.schema, &table.batches).map_err(|source| OutputError::Arrow {
            path: path.to_path_buf(),
            source,
        })?;
    Ok((table.metadata, batch))
}

/// Typed access to a batch's columns, errors naming the file.
struct Columns<'a> {
    path: &'a Path,
    batch: &'a RecordBatch,
}

impl Columns<'_> {
    fn bad(&self, message: String) -> OutputError {
        OutputError::Invalid {
            path: self.path.to_path_buf(),
            message,
        }
    }

    fn strings(&self, name: &str) -> Result<Vec<Option<String>>, OutputError> {
        let c = column::<StringArray>(self.batch, name).map_err(|m| self.bad(m))?;
        Ok((0..c.len())
            .map(|i| c.is_valid(i).then(|| c.value(i).to_string()))
            .collect())
    }

    fn required(&self, name: &str) -> Result<Vec<String>, OutputError> {
        self.strings(name)?
            .into_iter()
            .enumerate()
            .map(|(i, v)| v.ok_or_else(|| self.bad(format!("row {i}: column `{name}` is null"))))
            .collect()
    }

    fn numbers(&self, name: &str) -> Result<Vec<Option<f64>>, OutputError> {
        let c = column::<Float64Array>(self.batch, name).map_err(|m| self.bad(m))?;
        Ok((0..c.len()).map(|i| c.is_valid(i).then(|| c.value(i))).collect())
    }

    fn counts(&self, name: &str) -> Result<Vec<u64>, OutputError> {
        let c = column::<UInt64Array>(self.batch, name).map_err(|m| self.bad(m))?;
        Ok((0..c.len()).map(|i| c.value(i)).collect())
    }

    fn share(&self, name: &str, row: usize) -> Result<&'static str, OutputError> {
        let shares = || TARGETED_SHARES.iter().map(|t| t.share).chain(PART_SHARES);
        shares().find(|s| *s == name).ok_or_else(|| {
            let all: Vec<&str> = shares().collect();
            self.bad(format!("row {row}: share `{name}` is not one of {}", all.join(", ")))
        })
    }

    fn status(&self, name: &str, note: &str, row: usize) -> Result<Status, OutputError> {
        match name {
            "resolved" => Ok(Status::Resolved),
            "bound" => Ok(Status::Bound),
            "untrusted" => Ok(Status::Untrusted(note.to_string())),
            other => Err(self.bad(format!(
                "row {row}: status `{other}` is not one of resolved, bound, untrusted"
            ))),
        }
    }
}

fn verdict_named(name: &str) -> Option<Verdict> {
    [Verdict::Pass, Verdict::Fail, Verdict::Undecided]
        .into_iter()
        .find(|v| v.name() == name)
}

/// Reads `estimates.parquet`, `design_points.parquet` and (where it is
/// there) `force_tails.parquet` of a rare-event run in `dir`.
pub(crate) fn read_rare(dir: &Path) -> Result<RareRead, OutputError> {
    let path = dir.join(ESTIMATES_FILE);
    let (metadata, batch) = whole(&path)?;
    let c = Columns {
        path: &path,
        batch: &batch,
    };
    let (segment, share, status, note) = (
        c.strings("segment")?,
        c.required("share")?,
        c.required("status")?,
        c.required("note")?,
    );
    let (p, lo, hi, cov, ess, target) = (
        c.numbers("estimate")?,
        c.numbers("ci_lo")?,
        c.numbers("ci_hi")?,
        c.numbers("cov")?,
        c.numbers("effective_hits")?,
        c.numbers("target")?,
    );
    let (hits, verdict) = (c.counts("hits")?, c.strings("verdict")?);
    let (estimator, method) = (c.required("estimator")?, c.required("method")?);
    let mut rows = Vec::new();
    for i in 0..batch.num_rows() {
        let number = |v: &[Option<f64>], name: &str| v[i].ok_or_else(|| c.bad(format!("row {i}: `{name}` is null")));
        rows.push(EstimateRow {
            segment: segment[i].clone(),
            share: c.share(&share[i], i)?,
            estimate: RareEstimate {
                p: number(&p, "estimate")?,
                lo: number(&lo, "ci_lo")?,
                hi: number(&hi, "ci_hi")?,
                cov: cov[i].unwrap_or(f64::INFINITY),
                hits: hits[i],
                ess: ess[i].unwrap_or(0.0),
                status: c.status(&status[i], &note[i], i)?,
            },
            target: target[i],
            verdict: verdict[i].as_deref().and_then(verdict_named),
        });
    }
    Ok(RareRead {
        metadata,
        estimator: estimator.first().cloned().unwrap_or_default(),
        method: method.first().cloned().unwrap_or_default(),
        rows,
        points: read_design_points(&dir.join(DESIGN_POINTS_FILE))?,
        tails: match dir.join(FORCE_TAILS_FILE) {
            tails if tails.exists() => read_force_tails(&tails)?,
            _ => Vec::new(),
        },
    })
}

fn read_design_points(path: &Path) -> Result<Vec<DesignPointRow>, OutputError> {
    let (_, batch) = whole(path)?;
    let c = Columns { path, batch: &batch };
    let (segment, share, input, unit) = (
        c.required("segment")?,
        c.required("share")?,
        c.required("input")?,
        c.required("unit")?,
    );
    let (beta, normal, value, importance) = (
        c.numbers("beta")?,
        c.numbers("normal")?,
        c.numbers("value")?,
        c.numbers("importance")?,
    );
    (0..batch.num_rows())
        .map(|i| {
            Ok(DesignPointRow {
                segment: segment[i].clone(),
                share: c.share(&share[i], i)?,
                beta: beta[i].unwrap_or(f64::NAN),
                input: input[i].clone(),
                unit: unit[i].clone(),
                normal: normal[i].unwrap_or(f64::NAN),
                value: value[i].unwrap_or(f64::NAN),
                importance: importance[i].unwrap_or(f64::NAN),
            })
        })
        .collect()
}

fn read_force_tails(path: &Path) -> Result<Vec<ForceTailRow>, OutputError> {
    let (_, batch) = whole(path)?;
    let c = Columns { path, batch: &batch };
    let (segment, quantile, status, note) = (
        c.required("segment")?,
        c.required("quantile")?,
        c.required("status")?,
        c.required("note")?,
    );
    let (level, value, lo, hi, ess) = (
        c.numbers("level")?,
        c.numbers("value")?,
        c.numbers("ci_lo")?,
        c.numbers("ci_hi")?,
        c.numbers("effective_draws")?,
    );
    let nan = |v: Option<f64>| v.unwrap_or(f64::NAN);
    (0..batch.num_rows())
        .map(|i| {
            Ok(ForceTailRow {
                segment: segment[i].clone(),
                quantile: quantile[i].clone(),
                tail: TailQuantile {
                    level: nan(level[i]),
                    value: nan(value[i]),
                    lo: nan(lo[i]),
                    hi: nan(hi[i]),
                    ess: ess[i].unwrap_or(0.0),
                    status: c.status(&status[i], &note[i], i)?,
                },
            })
        })
        .collect()
}
