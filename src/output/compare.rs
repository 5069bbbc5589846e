//! `compare.parquet`: one row per compared statistic of two runs; its
//! schema and writer, in one place.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt32Array};
use arrow_schema::{ArrowError, DataType, Schema, SchemaRef};

use super::columns::field;
use super::metadata::RunMetadata;
use super::parquet::write_built;
use super::OutputError;
use crate::stats::compare::{BetterWhen, Change, Difference};

/// One compared statistic: where, what, both estimates and the difference.
#[derive(Clone, Debug, PartialEq)]
pub struct ComparedStatistic {
    /// The segment's index in run A; `None` for the part.
    pub segment: Option<usize>,
    /// The segment's name (`part` for the part).
    pub segment_name: String,
    /// `p_loss`, `p_over`, `p_under`, `fn_min_p01`, `fn_max_p99`, or the
    /// part's `p_part_loss`, `p_part_over`, `p_part_under`, `p_scrap`.
    pub statistic: &'static str,
    pub difference: Difference,
    /// The side where the risk is smaller.
    pub better_when: BetterWhen,
    /// The interval and test used.
    pub method: &'static str,
    /// Where a run's share is a rare-event estimator's bound (no failing
    /// variant): the share is below it at 97.5 %, and `a` or `b` is 0 only
    /// as a placeholder.
    pub bounds: (Option<f64>, Option<f64>),
}

impl ComparedStatistic {
    /// Better, worse or no significant change, for the risk.
    pub fn change(&self) -> Change {
        Change::of(&self.difference, self.better_when)
    }
}

pub(crate) fn compare_schema() -> SchemaRef {
    let f = |name: &str, unit: &str, doc: &str| field(name, DataType::Float64, true, unit, doc);
    Arc::new(Schema::new(vec![
        field(
            "segment",
            DataType::UInt32,
            true,
            "",
            "segment index in run A; null for the part",
        ),
        field("segment_name", DataType::Utf8, false, "", "segment name, or part"),
        field("statistic", DataType::Utf8, false, "", "the statistic compared"),
        f(
            "a",
            "",
            "its value in run A (the first folder); N for forces, 1 for shares",
        ),
        f("b", "", "its value in run B"),
        f("difference", "", "b - a"),
        f("difference_lo", "", "95 % interval of the difference, lower end"),
        f("difference_hi", "", "95 % interval of the difference, upper end"),
        f(
            "p_value",
            "1",
            "two-sided p-value of the two-proportion z-test (null for quantiles and for a rare-event run's shares)",
        ),
        field(
            "significant",
            DataType::Boolean,
            false,
            "",
            "different at 5 %: p_value < 0.05 for shares of two plain runs, the interval excludes 0 for quantiles and for a rare-event run's shares",
        ),
        field(
            "better_when",
            DataType::Utf8,
            false,
            "",
            "lower (shares, fn_max_p99: less risk), higher (fn_min_p01: further from contact loss) or neither (an air move's p_loss and fn_min_p01: no risk either way)",
        ),
        field(
            "change",
            DataType::Utf8,
            false,
            "",
            "better or worse (significant at 5 %, towards less or more risk), unchanged (not significant) or not_judged (better_when neither)",
        ),
        field("method", DataType::Utf8, false, "", "the interval and test used"),
        f(
            "a_below",
            "1",
            "where run A's share is a rare-event estimator's bound (no failing variant): the share is below it at 97.5 % and a is 0 only as a placeholder; null otherwise",
        ),
        f("b_below", "1", "the same for run B"),
    ]))
}

fn compare_batch(rows: &[ComparedStatistic]) -> Result<RecordBatch, ArrowError> {
    let num = |get: fn(&Difference) -> Option<f64>| -> ArrayRef {
        Arc::new(rows.iter().map(|r| get(&r.difference)).collect::<Float64Array>())
    };
    let columns: Vec<ArrayRef> = vec![
        Arc::new(
            rows.iter()
                .map(|r| r.segment.map(|j| j as u32))
                .collect::<UInt32Array>(),
        ),
        Arc::new(
            rows.iter()
                .map(|r| Some(r.segment_name.as_str()))
                .collect::<StringArray>(),
        ),
        Arc::new(rows.iter().map(|r| Some(r.statistic)).collect::<StringArray>()),
        num(|d| Some(d.a)),
        num(|d| Some(d.b)),
        num(|d| Some(d.difference)),
        num(|d| Some(d.lo)),
        num(|d| Some(d.hi)),
        num(|d| d.p_value),
        Arc::new(BooleanArray::from(
            rows.iter().map(|r| r.difference.significant).collect::<Vec<_>>(),
        )),
        Arc::new(rows.iter().map(|r| Some(r.better_when.name())).collect::<StringArray>()),
        Arc::new(rows.iter().map(|r| Some(r.change().name())).collect::<StringArray>()),
        Arc::new(rows.iter().map(|r| Some(r.method)).collect::<StringArray>()),
        Arc::new(rows.iter().map(|r| r.bounds.0).collect::<Float64Array>()),
        Arc::new(rows.iter().map(|r| r.bounds.1).collect::<Float64Array>()),
    ];
    RecordBatch::try_new(compare_schema(), columns)
}

/// Writes the comparison's rows to `dir/name` atomically.
pub(crate) fn write_compare(
    dir: &Path,
    name: &str,
    rows: &[ComparedStatistic],
    meta: &RunMetadata,
) -> Result<PathBuf, OutputError> {
    write_built(dir, name, compare_batch(rows), meta)
}
