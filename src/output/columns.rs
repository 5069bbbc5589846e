//! The building blocks every table's schema, writer and reader share: a
//! field with its unit and description, a statistic column bound to the
//! field of a statistics struct, a typed column of a record batch, and the
//! share-with-interval triple (`p`, `p_lo`, `p_hi`).

use std::collections::HashMap;
use std::sync::Arc;

use arrow_array::{ArrayRef, Float64Array, RecordBatch};
use arrow_schema::{DataType, Field};

pub(crate) fn field(name: &str, data_type: DataType, nullable: bool, unit: &str, doc: &str) -> Field {
    let mut meta = HashMap::from([("description".to_string(), doc.to_string())]);
    if !unit.is_empty() {
        meta.insert("unit".to_string(), unit.to_string());
    }
    Field::new(name, data_type, nullable).with_metadata(meta)
}

pub(crate) fn f64_field(name: &str, unit: &str, doc: &str) -> Field {
    field(name, DataType::Float64, true, unit, doc)
}

/// One statistic column of a statistics file (`segments.parquet`,
/// `part.parquet`): its name, unit and meaning, and the field of the
/// statistics struct `T` it holds. Each file's schema, writer and reader are
/// all built from its one list of these.
pub(crate) struct StatColumn<T> {
    pub name: &'static str,
    pub unit: &'static str,
    pub doc: &'static str,
    pub get: fn(&T) -> Option<f64>,
    pub set: fn(&mut T, Option<f64>),
}

impl<T> StatColumn<T> {
    pub fn field(&self) -> Field {
        f64_field(self.name, self.unit, self.doc)
    }
}

macro_rules! stat_column {
    ($field:ident, $unit:literal, $doc:expr) => {
        $crate::output::columns::StatColumn {
            name: stringify!($field),
            unit: $unit,
            doc: $doc,
            get: |s| s.$field,
            set: |s, v| s.$field = v,
        }
    };
}
pub(crate) use stat_column;

/// A list of [`StatColumn`]s, in file order: `name(unit, doc)` for one
/// column, `share(p, p_lo, p_hi, doc)` for a share with its Wilson 95 %
/// interval (three columns, the interval's descriptions written here once).
macro_rules! stat_columns {
    (@ [$($out:tt)*]) => { [$($out)*] };
    (@ [$($out:tt)*] share($p:ident, $lo:ident, $hi:ident, $doc:literal) $(, $($rest:tt)*)?) => {
        $crate::output::columns::stat_columns!(@ [$($out)*
            $crate::output::columns::stat_column!($p, "1", $doc),
            $crate::output::columns::stat_column!(
                $lo,
                "1",
                concat!("Wilson 95 % interval of ", stringify!($p), ", lower end")
            ),
            $crate::output::columns::stat_column!(
                $hi,
                "1",
                concat!("Wilson 95 % interval of ", stringify!($p), ", upper end")
            ),
        ] $($($rest)*)?)
    };
    (@ [$($out:tt)*] $field:ident($unit:literal, $doc:literal) $(, $($rest:tt)*)?) => {
        $crate::output::columns::stat_columns!(@ [$($out)*
            $crate::output::columns::stat_column!($field, $unit, $doc),
        ] $($($rest)*)?)
    };
    ($($body:tt)*) => { $crate::output::columns::stat_columns!(@ [] $($body)*) };
}
pub(crate) use stat_columns;

pub(crate) fn opt(values: impl Iterator<Item = Option<f64>>) -> ArrayRef {
    Arc::new(values.collect::<Float64Array>())
}

/// A column of names (segments, inputs), every row: a name with a control or
/// bidirectional formatting character is refused (a study cannot give one,
/// so the file was not written by grindmc, and printing the name would act
/// on the terminal that shows it).
pub(crate) fn names(batch: &RecordBatch, name: &str) -> Result<Vec<String>, String> {
    let values = column::<arrow_array::StringArray>(batch, name)?;
    (0..batch.num_rows())
        .map(|r| {
            let value = values.value(r);
            match crate::study::holds_unprintable(value) {
                true => Err(format!(
                    "column `{name}` row {r} holds a control or bidirectional formatting character ({:?}): grindmc never writes one (a study refuses such names)",
                    value.escape_debug().take(80).collect::<String>()
                )),
                false => Ok(value.to_string()),
            }
        })
        .collect()
}

pub(crate) fn column<'a, T: 'static>(batch: &'a RecordBatch, name: &str) -> Result<&'a T, String> {
    batch
        .column_by_name(name)
        .ok_or_else(|| format!("column `{name}` is missing"))?
        .as_any()
        .downcast_ref::<T>()
        .ok_or_else(|| format!("column `{name}` has the wrong type"))
}
