//! The Parquet file layer every table is written and read through: run
//! metadata in the footer and the Arrow schema (which pandas, polars and
//! Spark show), zstd and per-column encodings, row groups of bounded size,
//! atomic writes (temporary file, fsync, rename: a reader never sees a
//! half-written file), and streaming readers projected to named columns.
//! What a table holds is its own module's ([`super::segments`], …).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{RecordBatch, UInt32Array};
use arrow_schema::{DataType, Schema, SchemaRef};
use parquet::arrow::arrow_reader::{ArrowReaderMetadata, ParquetRecordBatchReaderBuilder};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::errors::ParquetError;
use parquet::file::metadata::{KeyValue, SortingColumn};
use parquet::file::properties::WriterProperties;
use parquet::schema::types::ColumnPath;

use super::atomic::write_atomically;
use super::columns::column;
use super::metadata::RunMetadata;
use super::OutputError;

/// Writes one batch to `dir/name` atomically: temporary file, fsync, rename.
pub(crate) fn write_atomic(
    dir: &Path,
    name: &str,
    batch: &RecordBatch,
    meta: &RunMetadata,
) -> Result<PathBuf, OutputError> {
    write_stream_atomic(dir, name, batch.schema(), meta, &mut std::iter::once(Ok(batch.clone())))
}

/// Writes a table's batch, as its builder returned it, to `dir/name`
/// atomically; a batch that could not be built is an error naming the file.
pub(crate) fn write_built(
    dir: &Path,
    name: &str,
    batch: Result<RecordBatch, arrow_schema::ArrowError>,
    meta: &RunMetadata,
) -> Result<PathBuf, OutputError> {
    let batch = batch.map_err(|source| OutputError::Arrow {
        path: dir.join(name),
        source,
    })?;
    write_atomic(dir, name, &batch, meta)
}

/// A Parquet file read back whole: its batches and key-value metadata.
pub struct ParquetTable {
    pub schema: SchemaRef,
    pub batches: Vec<RecordBatch>,
    pub metadata: RunMetadata,
}

/// Reads a Parquet file written by grindmc (or any Parquet file) whole.
pub fn read_table(path: &Path) -> Result<ParquetTable, OutputError> {
    let (metadata, schema, reader) = open_reader(path)?;
    let batches = reader
        .collect::<Result<Vec<_>, _>>()
        .map_err(|source| OutputError::Arrow {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(ParquetTable {
        schema,
        batches,
        metadata,
    })
}

/// A Parquet file's key-value metadata, from its footer alone.
pub(crate) fn read_metadata(path: &Path) -> Result<RunMetadata, OutputError> {
    Ok(run_metadata(&open_builder(path)?))
}

/// Opens a Parquet file for streaming reads of its record batches.
pub(crate) fn open_reader(
    path: &Path,
) -> Result<
    (
        RunMetadata,
        SchemaRef,
        parquet::arrow::arrow_reader::ParquetRecordBatchReader,
    ),
    OutputError,
> {
    let builder = open_builder(path)?;
    let metadata = run_metadata(&builder);
    let schema = builder.schema().clone();
    let reader = builder.with_batch_size(65_536).build().map_err(parquet_error(path))?;
    Ok((metadata, schema, reader))
}

pub(crate) fn parquet_error(path: &Path) -> impl Fn(ParquetError) -> OutputError + '_ {
    move |source| OutputError::Parquet {
        path: path.to_path_buf(),
        source,
    }
}

/// Opens `path` for reading, when it is a regular file and not a link
/// ([`super::safe_file`]); the error names it.
pub(crate) fn open_file(path: &Path) -> Result<File, OutputError> {
    super::safe_file::open_regular(path).map_err(|source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A Parquet file's parsed footer (its metadata and Arrow schema), shared
/// by the readers that [`segment_columns_reader_with`] opens on it.
#[derive(Clone)]
pub(crate) struct Footer(ArrowReaderMetadata);

impl Footer {
    /// Whether the file has a column (a leaf) of this exact name.
    pub(crate) fn has_column(&self, name: &str) -> bool {
        self.0
            .metadata()
            .file_metadata()
            .schema_descr()
            .columns()
            .iter()
            .any(|c| c.name() == name)
    }
}

/// Reads and parses `path`'s footer.
pub(crate) fn read_footer(path: &Path) -> Result<Footer, OutputError> {
    let file = open_file(path)?;
    ArrowReaderMetadata::load(&file, Default::default())
        .map(Footer)
        .map_err(parquet_error(path))
}

fn open_builder(path: &Path) -> Result<ParquetRecordBatchReaderBuilder<File>, OutputError> {
    let file = open_file(path)?;
    ParquetRecordBatchReaderBuilder::try_new(file).map_err(parquet_error(path))
}

fn run_metadata(builder: &ParquetRecordBatchReaderBuilder<File>) -> RunMetadata {
    RunMetadata {
        entries: builder
            .metadata()
            .file_metadata()
            .key_value_metadata()
            .map(|kv| {
                kv.iter()
                    .map(|e| (e.key.clone(), e.value.clone().unwrap_or_default()))
                    .collect()
            })
            .unwrap_or_default(),
    }
}

/// A streaming reader of a Parquet file's record batches.
pub(crate) type BatchReader = parquet::arrow::arrow_reader::ParquetRecordBatchReader;

/// A reader of `path` that reads only the named columns (`None`: all),
/// each of which must be there.
pub(crate) fn projected_builder(
    footer: &Footer,
    path: &Path,
    columns: Option<&[&str]>,
) -> Result<ParquetRecordBatchReaderBuilder<File>, OutputError> {
    let file = open_file(path)?;
    let builder = ParquetRecordBatchReaderBuilder::new_with_metadata(file, footer.0.clone());
    let Some(names) = columns else {
        return Ok(builder);
    };
    // Leaves by exact name: a column's name may hold dots (`machine.mu`),
    // which a path-based projection would read as nesting.
    let schema = builder.parquet_schema();
    let leaves = names
        .iter()
        .map(|n| {
            schema
                .columns()
                .iter()
                .position(|c| c.name() == *n)
                .ok_or_else(|| OutputError::Invalid {
                    path: path.to_path_buf(),
                    message: format!("column `{n}` is missing"),
                })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mask = parquet::arrow::ProjectionMask::leaves(schema, leaves);
    Ok(builder.with_projection(mask))
}

/// Streams the record batches of `path`, of the named columns only, in
/// the file's order.
pub(crate) fn columns_reader(path: &Path, batch_rows: usize, columns: &[&str]) -> Result<BatchReader, OutputError> {
    projected_builder(&read_footer(path)?, path, Some(columns))?
        .with_batch_size(batch_rows)
        .build()
        .map_err(parquet_error(path))
}

/// Writes record batches streamed from `batches` to `dir/name` atomically
/// (temporary file, fsync, rename), one row group per input batch or more.
pub(crate) fn write_stream_atomic(
    dir: &Path,
    name: &str,
    schema: SchemaRef,
    meta: &RunMetadata,
    batches: &mut dyn Iterator<Item = Result<RecordBatch, OutputError>>,
) -> Result<PathBuf, OutputError> {
    write_file_atomic(dir, name, schema, meta, &[], |sink| {
        for batch in batches {
            sink.write(&batch?)?;
        }
        Ok(())
    })?;
    Ok(dir.join(name))
}

/// Where the rows of a file being written go: row groups of at most
/// [`ROW_GROUP_ROWS`] rows and, in a file sorted by some columns, never
/// spanning two values of the first of them.
pub(crate) struct RowGroupSink<'a> {
    writer: ArrowWriter<&'a mut File>,
    path: &'a Path,
    /// The index of the column row groups are split on, and its value in
    /// the row group being written.
    group_by: Option<(usize, Option<u32>)>,
}

impl RowGroupSink<'_> {
    /// Appends `batch`'s rows, starting a row group where the group column's value changes.
    pub fn write(&mut self, batch: &RecordBatch) -> Result<(), OutputError> {
        let Some((g, current)) = self.group_by else {
            return self.writer.write(batch).map_err(parquet_error(self.path));
        };
        let keys =
            column::<UInt32Array>(batch, batch.schema().field(g).name()).map_err(|message| OutputError::Invalid {
                path: self.path.to_path_buf(),
                message,
            })?;
        let keys = keys.values();
        let mut current = current;
        let mut start = 0;
        while start < keys.len() {
            let key = keys[start];
            let end = start + keys[start..].iter().take_while(|&&k| k == key).count();
            if current != Some(key) {
                if self.writer.in_progress_rows() > 0 {
                    self.writer.flush().map_err(parquet_error(self.path))?;
                }
                current = Some(key);
            }
            self.writer
                .write(&batch.slice(start, end - start))
                .map_err(parquet_error(self.path))?;
            start = end;
        }
        self.group_by = Some((g, current));
        Ok(())
    }
}

pub(crate) fn write_file_atomic<T>(
    dir: &Path,
    name: &str,
    schema: SchemaRef,
    meta: &RunMetadata,
    sorted_by: &[&str],
    fill: impl FnOnce(&mut RowGroupSink<'_>) -> Result<T, OutputError>,
) -> Result<T, OutputError> {
    let final_path = dir.join(name);
    let schema = Arc::new(schema_with_run_metadata(&schema, meta));
    write_atomically(&final_path, |file| {
        let properties = writer_properties(&schema, meta, sorted_by);
        let writer =
            ArrowWriter::try_new(file, schema.clone(), Some(properties)).map_err(parquet_error(&final_path))?;
        let group_by = sorted_by
            .first()
            .and_then(|name| schema.index_of(name).ok())
            .map(|g| (g, None));
        let mut sink = RowGroupSink {
            writer,
            path: &final_path,
            group_by,
        };
        let value = fill(&mut sink)?;
        sink.writer.close().map_err(parquet_error(&final_path))?;
        Ok(value)
    })
}

/// The key pandas (2.1 and later) reads `DataFrame.attrs` from, as JSON,
/// in a Parquet file's Arrow schema metadata.
const PANDAS_ATTRS: &str = "PANDAS_ATTRS";

/// `schema` carrying the run's key-value metadata too: the Parquet footer
/// alone is read only by footer-level APIs (`pyarrow.parquet.read_metadata`),
/// while the Arrow schema's metadata is what pyarrow's `read_table`, polars
/// and Spark show, and `PANDAS_ATTRS` fills pandas' `DataFrame.attrs`.
pub(crate) fn schema_with_run_metadata(schema: &Schema, meta: &RunMetadata) -> Schema {
    let mut metadata = schema.metadata().clone();
    let mut attrs = serde_json::Map::new();
    for (k, v) in &meta.entries {
        metadata.insert(k.clone(), v.clone());
        attrs.insert(k.clone(), serde_json::Value::String(v.clone()));
    }
    if !attrs.is_empty() {
        metadata.insert(PANDAS_ATTRS.to_string(), serde_json::Value::Object(attrs).to_string());
    }
    schema.clone().with_metadata(metadata)
}

/// Rows per row group: the writer buffers one row group, so this bounds the
/// memory of writing a file of any size.
const ROW_GROUP_ROWS: usize = 131_072;

/// zstd, the run's metadata, and per column the encoding that suits it:
/// every f64 byte-stream-split (its bytes regrouped by significance, which
/// zstd then compresses; dictionaries do nothing for measured values), the
/// `variant` index delta-encoded (it counts up), the rest dictionary/RLE
/// (flags, segment numbers, failure reasons). `sorted_by` is declared in
/// the row groups' sorting columns.
pub(crate) fn writer_properties(schema: &Schema, meta: &RunMetadata, sorted_by: &[&str]) -> WriterProperties {
    let mut builder = WriterProperties::builder()
        .set_max_row_group_row_count(Some(ROW_GROUP_ROWS))
        .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).unwrap_or_default()))
        .set_key_value_metadata(Some(
            meta.entries
                .iter()
                .map(|(k, v)| KeyValue::new(k.clone(), v.clone()))
                .collect(),
        ));
    for field in schema.fields() {
        let encoding = match field.data_type() {
            DataType::Float64 => Encoding::BYTE_STREAM_SPLIT,
            DataType::UInt64 if field.name() == "variant" => Encoding::DELTA_BINARY_PACKED,
            _ => continue,
        };
        let column = ColumnPath::from(field.name().as_str());
        builder = builder
            .set_column_dictionary_enabled(column.clone(), false)
            .set_column_encoding(column, encoding);
    }
    let sorting: Vec<SortingColumn> = sorted_by
        .iter()
        .filter_map(|name| schema.index_of(name).ok())
        .map(|k| SortingColumn {
            column_idx: k as i32,
            descending: false,
            nulls_first: false,
        })
        .collect();
    if !sorting.is_empty() {
        builder = builder.set_sorting_columns(Some(sorting));
    }
    builder.build()
}

/// Streams `files` (Parquet, one schema) into one record-batch iterator.
pub(crate) fn stream_files<'a>(files: &'a [PathBuf]) -> impl Iterator<Item = Result<RecordBatch, OutputError>> + 'a {
    files.iter().flat_map(|path| {
        let opened = open_reader(path);
        let boxed: Box<dyn Iterator<Item = Result<RecordBatch, OutputError>>> = match opened {
            Err(e) => Box::new(std::iter::once(Err(e))),
            Ok((_, _, reader)) => Box::new(reader.map(move |b| {
                b.map_err(|source| OutputError::Arrow {
                    path: path.clone(),
                    source,
                })
            })),
        };
        boxed
    })
}
