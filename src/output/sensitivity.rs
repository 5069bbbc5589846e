//! `sensitivity.parquet`: its schema, writer and reader, in one place.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow_schema::{ArrowError, DataType, Schema, SchemaRef};

use super::columns;
use super::files::SENSITIVITY_FILE;
use super::metadata::RunMetadata;
use super::parquet::{read_table, write_built};
use super::path_segments::PathSegments;
use super::OutputError;
use crate::stats::sensitivity::{FirstOrder, Sensitivity};

/// `segment_name` of the part's rows.
pub const PART_NAME: &str = "part";

/// Schema of `sensitivity.parquet`.
pub(crate) fn sensitivity_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        columns::field(
            "segment",
            DataType::UInt32,
            true,
            "",
            "segment index; null for the part (segment_name = part)",
        ),
        columns::field("segment_name", DataType::Utf8, false, "", "segment name, or part"),
        columns::field(
            "input",
            DataType::Utf8,
            false,
            "",
            "the sampled input, by its study key (samples.parquet column)",
        ),
        columns::field(
            "input_location",
            DataType::Utf8,
            true,
            "",
            "where a casting node sits on the path: the segments it bounds and its time from the path's start; null for other inputs",
        ),
        columns::field(
            "outcome",
            DataType::Utf8,
            false,
            "",
            "the outcome: a variants.parquet metric (lost, fn_min, fn_max, ...) or scrap for the part",
        ),
        columns::field(
            "rho",
            DataType::Float64,
            true,
            "1",
            "Spearman rank correlation of the input with the outcome; null when either is constant",
        ),
        columns::field(
            "p_value",
            DataType::Float64,
            true,
            "1",
            "two-sided p-value of rho = 0 (Student t with n - 2 degrees of freedom)",
        ),
        columns::field(
            "significant",
            DataType::Boolean,
            false,
            "",
            "p_value < 0.05 (each test alone, no correction for the number of inputs)",
        ),
        columns::field(
            "n",
            DataType::UInt64,
            false,
            "",
            &format!(
                "variants in the correlation: of the run's (or shard's) first {} \
                 (GRINDMC_SENSITIVITY_VARIANTS), those that did not fail",
                crate::stats::sensitivity::SENSITIVITY_VARIANTS
            ),
        ),
        columns::field(
            "first_order",
            DataType::Float64,
            true,
            "1",
            "first-order (Sobol') index: share of the outcome's variance the input explains alone, bias-corrected (may be slightly below 0)",
        ),
        columns::field(
            "first_order_lo",
            DataType::Float64,
            true,
            "1",
            "95 % interval of first_order (delete-a-group jackknife), lower end",
        ),
        columns::field(
            "first_order_hi",
            DataType::Float64,
            true,
            "1",
            "95 % interval of first_order, upper end",
        ),
    ]))
}

/// The rows as one record batch; `path` names the segments and places the
/// casting nodes.
pub(crate) fn sensitivity_batch(path: &PathSegments, rows: &[Sensitivity]) -> Result<RecordBatch, ArrowError> {
    let names = &path.names;
    let locations = path.node_locations();
    let columns: Vec<ArrayRef> = vec![
        Arc::new(
            rows.iter()
                .map(|r| r.segment.map(|j| j as u32))
                .collect::<UInt32Array>(),
        ),
        Arc::new(
            rows.iter()
                .map(|r| Some(r.segment.map_or(PART_NAME, |j| names[j].as_str())))
                .collect::<StringArray>(),
        ),
        Arc::new(rows.iter().map(|r| Some(r.input.as_str())).collect::<StringArray>()),
        Arc::new(rows.iter().map(|r| locations.of(&r.input)).collect::<StringArray>()),
        Arc::new(rows.iter().map(|r| Some(r.outcome.as_str())).collect::<StringArray>()),
        Arc::new(rows.iter().map(|r| r.rho).collect::<Float64Array>()),
        Arc::new(rows.iter().map(|r| r.p_value).collect::<Float64Array>()),
        Arc::new(BooleanArray::from(
            rows.iter().map(|r| r.significant).collect::<Vec<_>>(),
        )),
        Arc::new(rows.iter().map(|r| r.n).collect::<UInt64Array>()),
        Arc::new(
            rows.iter()
                .map(|r| r.first_order.map(|f| f.index))
                .collect::<Float64Array>(),
        ),
        Arc::new(
            rows.iter()
                .map(|r| r.first_order.map(|f| f.lo))
                .collect::<Float64Array>(),
        ),
        Arc::new(
            rows.iter()
                .map(|r| r.first_order.map(|f| f.hi))
                .collect::<Float64Array>(),
        ),
    ];
    RecordBatch::try_new(sensitivity_schema(), columns)
}

/// The rows encoded as `sensitivity.parquet` encodes them, into memory
/// (the work estimate's calibration of the assembly); the encoded bytes.
pub(crate) fn encoded_size(path: &PathSegments, rows: &[Sensitivity]) -> Result<usize, OutputError> {
    let name = Path::new(SENSITIVITY_FILE);
    let batch = sensitivity_batch(path, rows).map_err(|source| OutputError::Arrow {
        path: name.to_path_buf(),
        source,
    })?;
    let empty = RunMetadata { entries: Vec::new() };
    let properties = super::parquet::writer_properties(&batch.schema(), &empty, &[]);
    let mut bytes = Vec::new();
    let failed = super::parquet::parquet_error(name);
    let mut writer =
        parquet::arrow::ArrowWriter::try_new(&mut bytes, batch.schema(), Some(properties)).map_err(&failed)?;
    writer.write(&batch).map_err(&failed)?;
    writer.close().map_err(&failed)?;
    Ok(bytes.len())
}

/// Every row of a `sensitivity.parquet`, columns read by name.
pub(crate) fn read_sensitivity(path: &Path) -> Result<Vec<Sensitivity>, OutputError> {
    let table = read_table(path)?;
    let bad = |message: String| OutputError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let mut out = Vec::new();
    for batch in &table.batches {
        let segment = columns::column::<UInt32Array>(batch, "segment").map_err(bad)?;
        let input = columns::names(batch, "input").map_err(bad)?;
        let outcome = columns::names(batch, "outcome").map_err(bad)?;
        let rho = columns::column::<Float64Array>(batch, "rho").map_err(bad)?;
        let p_value = columns::column::<Float64Array>(batch, "p_value").map_err(bad)?;
        let significant = columns::column::<BooleanArray>(batch, "significant").map_err(bad)?;
        let n = columns::column::<UInt64Array>(batch, "n").map_err(bad)?;
        let first = ["first_order", "first_order_lo", "first_order_hi"]
            .map(|name| columns::column::<Float64Array>(batch, name).map_err(bad));
        let [index, lo, hi] = first;
        let (index, lo, hi) = (index?, lo?, hi?);
        let optional = |c: &Float64Array, r: usize| (!c.is_null(r)).then(|| c.value(r));
        for r in 0..batch.num_rows() {
            out.push(Sensitivity {
                segment: (!segment.is_null(r)).then(|| segment.value(r) as usize),
                input: input[r].clone(),
                outcome: outcome[r].clone(),
                rho: optional(rho, r),
                p_value: optional(p_value, r),
                significant: significant.value(r),
                n: n.value(r),
                first_order: match (optional(index, r), optional(lo, r), optional(hi, r)) {
                    (Some(index), Some(lo), Some(hi)) => Some(FirstOrder { index, lo, hi }),
                    _ => None,
                },
            });
        }
    }
    Ok(out)
}

/// Writes `dir/sensitivity.parquet` atomically; `path` names the segments
/// the rows' indices refer to and places the casting nodes.
pub(crate) fn write_sensitivity(
    dir: &Path,
    path: &PathSegments,
    rows: &[Sensitivity],
    meta: &RunMetadata,
) -> Result<PathBuf, OutputError> {
    write_built(dir, SENSITIVITY_FILE, sensitivity_batch(path, rows), meta)
}
