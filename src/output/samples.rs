//! `samples.parquet` (and each batch's or shard's share of it): one row per
//! variant with its sampled inputs, a column per input in the study's
//! order. Its schema, writer and readers: the whole stream (which
//! `samples.parquet` is assembled from), chosen inputs in variant order
//! ([`SampleCursor`]), and one variant's sample.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, UInt64Type};
use arrow_array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow_schema::{ArrowError, DataType, Field, Schema, SchemaRef};

use super::columns::{column, field};
use super::files::SAMPLES_FILE;
use super::metadata::RunMetadata;
use super::parquet::{columns_reader, open_reader, stream_files, write_stream_atomic, BatchReader};
use super::path_segments::PathSegments;
use super::OutputError;
use crate::sampling::Sample;
use crate::study::Study;

/// Schema of `samples.parquet` for a study's inputs.
fn samples_schema(study: &Study) -> SchemaRef {
    let locations = PathSegments::of(study).node_locations();
    let mut fields = vec![variant_field()];
    fields.extend(study.inputs.iter().map(|input| {
        let field = input_field(&input.key, input.unit);
        match locations.of(&input.key) {
            Some(location) => located(field, location),
            None => field,
        }
    }));
    Arc::new(Schema::new(fields))
}

/// The field metadata key of a casting node's place on the path.
pub const LOCATION_KEY: &str = "location";

/// `field` with its place on the path (a casting node's) in its metadata.
fn located(field: Field, location: &str) -> Field {
    let mut meta = field.metadata().clone();
    meta.insert(LOCATION_KEY.to_string(), location.to_string());
    field.with_metadata(meta)
}

/// The first column of a samples file.
fn variant_field() -> Field {
    field("variant", DataType::UInt64, false, "", "variant index")
}

/// The column of the sampled input `key` (its study key), in `unit` (SI).
fn input_field(key: &str, unit: &str) -> Field {
    field(key, DataType::Float64, false, unit, "sampled input, SI units")
}

/// The columns of a samples file with one input, `key` in `unit`, for the
/// column reference.
pub(crate) fn example_schema(key: &str, unit: &str) -> SchemaRef {
    Arc::new(Schema::new(vec![variant_field(), input_field(key, unit)]))
}

/// The `samples.parquet` batch: one row per variant.
pub(crate) fn samples_batch(study: &Study, samples: &[Sample]) -> Result<RecordBatch, ArrowError> {
    let mut columns: Vec<ArrayRef> = vec![Arc::new(UInt64Array::from_iter_values(samples.iter().map(|s| s.index)))];
    for k in 0..study.inputs.len() {
        columns.push(Arc::new(Float64Array::from_iter_values(
            samples.iter().map(|s| s.values[k]),
        )));
    }
    RecordBatch::try_new(samples_schema(study), columns)
}

/// The `samples.parquet` batch of a rare-event run: the plain layout, then
/// each variant's `phase` and `log_weight` (docs/output.md).
pub(crate) fn weighted_samples_batch(
    study: &Study,
    samples: &[Sample],
    phases: &[&str],
    log_weights: &[Option<f64>],
) -> Result<RecordBatch, ArrowError> {
    let plain = samples_batch(study, samples)?;
    let mut fields: Vec<Field> = plain.schema().fields().iter().map(|f| f.as_ref().clone()).collect();
    fields.push(field(
        "phase",
        DataType::Utf8,
        false,
        "",
        "how the estimator used the variant: stage (a cross-entropy stage fitting the proposal), estimate (a draw of importance sampling's estimate) or level (subset simulation)",
    ));
    fields.push(field(
        "log_weight",
        DataType::Float64,
        true,
        "1",
        "log of the likelihood ratio φ(z)/q(z) of an estimate draw: a share is the mean of exp(log_weight) over the failing estimate draws, divided by the estimate draws; null for stage and level rows",
    ));
    let mut columns = plain.columns().to_vec();
    columns.push(Arc::new(StringArray::from(phases.to_vec())));
    columns.push(Arc::new(Float64Array::from(log_weights.to_vec())));
    RecordBatch::try_new(Arc::new(Schema::new(fields)), columns)
}

/// A samples file's named input columns, advanced in variant order.
pub(crate) struct SampleCursor {
    path: PathBuf,
    reader: BatchReader,
    batch: Option<RecordBatch>,
    row: usize,
}

impl SampleCursor {
    pub(crate) fn open(path: &Path, inputs: &[&str]) -> Result<Self, OutputError> {
        let columns: Vec<&str> = std::iter::once("variant").chain(inputs.iter().copied()).collect();
        Ok(SampleCursor {
            path: path.to_path_buf(),
            reader: columns_reader(path, 8_192, &columns)?,
            batch: None,
            row: 0,
        })
    }

    /// Sets `sample[at[k]]` to the k-th input's value for `variant`,
    /// skipping the variants before it; an error if the file has no row
    /// for it.
    pub(crate) fn fill(&mut self, variant: u64, sample: &mut [f64], at: &[usize]) -> Result<(), OutputError> {
        let invalid = |path: &Path, message: String| OutputError::Invalid {
            path: path.to_path_buf(),
            message,
        };
        loop {
            if self.batch.as_ref().is_none_or(|b| self.row >= b.num_rows()) {
                let next = self.reader.next().ok_or_else(|| {
                    invalid(
                        &self.path,
                        format!("no sampled inputs for variant {variant}: the file ends before it"),
                    )
                })?;
                self.batch = Some(next.map_err(|source| OutputError::Arrow {
                    path: self.path.clone(),
                    source,
                })?);
                self.row = 0;
                continue;
            }
            let Some(batch) = &self.batch else { continue };
            let here = batch
                .column(0)
                .as_primitive_opt::<UInt64Type>()
                .map(|c| c.value(self.row));
            match here {
                Some(v) if v < variant => self.row += 1,
                Some(v) if v == variant => {
                    for (&i, column) in at.iter().zip(&batch.columns()[1..]) {
                        let values = column.as_primitive_opt::<Float64Type>().ok_or_else(|| {
                            invalid(
                                &self.path,
                                format!("an input column is {}, not Float64", column.data_type()),
                            )
                        })?;
                        sample[i] = values.value(self.row);
                    }
                    return Ok(());
                }
                _ => {
                    return Err(invalid(
                        &self.path,
                        format!("no sampled inputs for variant {variant}, or a column of the wrong type"),
                    ))
                }
            }
        }
    }
}

/// The columns of a samples file: `variant`, then one per sampled input.
#[derive(Clone, Debug, PartialEq)]
pub struct SamplesSchema(SchemaRef);

impl SamplesSchema {
    /// The schema a study's samples are written with.
    pub fn of(study: &Study) -> Self {
        SamplesSchema(samples_schema(study))
    }

    /// The schema of the samples file at `path`, as stored.
    pub fn read(path: &Path) -> Result<Self, OutputError> {
        let (_, schema, _) = open_reader(path)?;
        Ok(SamplesSchema(schema))
    }

    /// True when both have the same columns (names, types, units); the
    /// run metadata a file's schema carries aside.
    pub fn same_columns(&self, other: &SamplesSchema) -> bool {
        self.0.fields() == other.0.fields()
    }

    /// The sampled inputs' names, in column order.
    pub fn input_names(&self) -> Vec<String> {
        self.0.fields().iter().skip(1).map(|f| f.name().clone()).collect()
    }
}

/// One batch of samples as read: the variants and each input's values, in
/// row order.
pub(crate) struct SampleColumns<'a> {
    pub variants: &'a [u64],
    pub inputs: Vec<&'a [f64]>,
}

/// A samples batch's columns; an error where they are not the schema's.
fn sample_columns<'a>(batch: &'a RecordBatch, schema: &SamplesSchema) -> Result<SampleColumns<'a>, String> {
    let bad = || "unexpected column types in the samples".to_string();
    if batch.num_columns() != schema.0.fields().len() {
        return Err(bad());
    }
    let variants = batch.column(0).as_primitive_opt::<UInt64Type>().ok_or_else(bad)?;
    let inputs = batch.columns()[1..]
        .iter()
        .map(|c| {
            c.as_primitive_opt::<Float64Type>()
                .map(|a| a.values().as_ref())
                .ok_or_else(bad)
        })
        .collect::<Result<_, _>>()?;
    Ok(SampleColumns {
        variants: variants.values().as_ref(),
        inputs,
    })
}

/// Writes `dir/samples.parquet` from the per-batch (or per-shard) sample
/// files, in their order, showing each batch's columns to `visit` as it
/// passes.
pub(crate) fn write_samples(
    dir: &Path,
    schema: &SamplesSchema,
    meta: &RunMetadata,
    files: &[PathBuf],
    mut visit: impl FnMut(&SampleColumns<'_>),
) -> Result<PathBuf, OutputError> {
    let samples_path = dir.join(SAMPLES_FILE);
    let mut batches = stream_files(files).map(|batch| {
        let batch = batch?;
        let columns = sample_columns(&batch, schema).map_err(|message| OutputError::Invalid {
            path: samples_path.clone(),
            message,
        })?;
        visit(&columns);
        Ok(batch)
    });
    write_stream_atomic(dir, SAMPLES_FILE, schema.0.clone(), meta, &mut batches)
}

/// The sampled inputs of `variant` in the samples file at `path`, in the
/// file's input order, and the inputs' names; `None` where the file has no
/// row for it.
pub fn read_sample(path: &Path, variant: u64) -> Result<(Vec<String>, Option<Vec<f64>>), OutputError> {
    let (_, schema, reader) = open_reader(path)?;
    let schema = SamplesSchema(schema);
    let names = schema.input_names();
    let invalid = |message: String| OutputError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    for batch in reader {
        let batch = batch.map_err(|source| OutputError::Arrow {
            path: path.to_path_buf(),
            source,
        })?;
        let index = column::<UInt64Array>(&batch, "variant").map_err(invalid)?;
        if let Some(row) = (0..batch.num_rows()).find(|&r| index.value(r) == variant) {
            let values = names
                .iter()
                .map(|name| column::<Float64Array>(&batch, name).map(|c| c.value(row)))
                .collect::<Result<Vec<f64>, _>>()
                .map_err(invalid)?;
            return Ok((names, Some(values)));
        }
    }
    Ok((names, None))
}
