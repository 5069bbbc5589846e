//! `grindmc trace`: the time series of one variant at every recorded step
//! end, as Parquet or CSV, for comparison with measured force and
//! displacement signals.

use std::io::Write;
use std::path::Path;
use std::sync::Arc;

use arrow_array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt32Array};
use arrow_schema::{ArrowError, DataType, Schema, SchemaRef};

use super::atomic::write_atomically;
use super::columns::field;
use super::metadata::RunMetadata;
use super::parquet::write_atomic;
use super::OutputError;
use crate::model::StepEnd;

/// One numeric column of a trace: name, unit, meaning and value at a step
/// end. The Parquet schema and the CSV header are both built from
/// [`TRACE_VALUES`], so the two files have the same column names.
struct TraceColumn {
    name: &'static str,
    unit: &'static str,
    doc: &'static str,
    value: fn(&StepEnd, f64) -> f64,
}

/// The trace's numeric columns after `t`, `segment` and `segment_name`.
const TRACE_VALUES: [TraceColumn; 7] = [
    TraceColumn {
        name: "x1",
        unit: "m",
        doc: "robot DOF 1 displacement",
        value: |s, _| s.q[0],
    },
    TraceColumn {
        name: "x2",
        unit: "m",
        doc: "robot DOF 2 displacement",
        value: |s, _| s.q[1],
    },
    TraceColumn {
        name: "xs",
        unit: "m",
        doc: "wheel suspension displacement",
        value: |s, _| s.q[2],
    },
    TraceColumn {
        name: "p",
        unit: "m",
        doc: "penetration of the casting into the wheel cover",
        value: |s, _| s.p,
    },
    TraceColumn {
        name: "p_dot",
        unit: "m/s",
        doc: "penetration rate",
        value: |s, _| s.p_dot,
    },
    TraceColumn {
        name: "fn",
        unit: "N",
        doc: "normal force",
        value: |s, _| s.fn_,
    },
    TraceColumn {
        name: "ft",
        unit: "N",
        doc: "tangential force mu*Fn",
        value: |s, mu| mu * s.fn_,
    },
];

/// Schema of a trace: t, segment, segment_name, then [`TRACE_VALUES`].
pub fn trace_schema() -> SchemaRef {
    let mut fields = vec![
        field("t", DataType::Float64, false, "s", "path time"),
        field("segment", DataType::UInt32, false, "", "segment index"),
        field("segment_name", DataType::Utf8, false, "", "segment name"),
    ];
    fields.extend(
        TRACE_VALUES
            .iter()
            .map(|c| field(c.name, DataType::Float64, false, c.unit, c.doc)),
    );
    Arc::new(Schema::new(fields))
}

/// The trace as one record batch; `mu` gives Ft = μ·Fn, `names` the
/// segments' names.
pub(crate) fn trace_batch(steps: &[StepEnd], mu: f64, names: &[String]) -> Result<RecordBatch, ArrowError> {
    let name = |s: &StepEnd| names.get(s.segment).map_or("", String::as_str);
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(steps.iter().map(|s| s.t).collect::<Float64Array>()),
        Arc::new(steps.iter().map(|s| s.segment as u32).collect::<UInt32Array>()),
        Arc::new(steps.iter().map(|s| Some(name(s))).collect::<StringArray>()),
    ];
    for c in &TRACE_VALUES {
        columns.push(Arc::new(
            steps.iter().map(|s| (c.value)(s, mu)).collect::<Float64Array>(),
        ));
    }
    RecordBatch::try_new(trace_schema(), columns)
}

/// Writes the trace to `path`: CSV when it ends in `.csv`, else Parquet.
pub(crate) fn write_trace(
    path: &Path,
    steps: &[StepEnd],
    mu: f64,
    names: &[String],
    meta: &RunMetadata,
) -> Result<(), OutputError> {
    let io = |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    };
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(io)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "trace.parquet".into());
    if name.ends_with(".csv") {
        write_atomically(path, |file| {
            let mut out = std::io::BufWriter::new(file);
            write_csv(&mut out, steps, mu, names, meta).map_err(io)?;
            out.flush().map_err(io)
        })
    } else {
        let batch = trace_batch(steps, mu, names).map_err(|source| OutputError::Arrow {
            path: path.to_path_buf(),
            source,
        })?;
        write_atomic(dir, &name, &batch, meta).map(|_| ())
    }
}

/// Metadata keys too long or too structured for a CSV comment line.
const NOT_IN_CSV_COMMENTS: [&str; 1] = ["grindmc.study_toml"];

/// The trace as CSV: `#` comment lines with the run's metadata (study, seed,
/// variant, time step, ...) and the units, then a header with the Parquet
/// file's column names.
fn write_csv(
    out: &mut impl Write,
    steps: &[StepEnd],
    mu: f64,
    names: &[String],
    meta: &RunMetadata,
) -> std::io::Result<()> {
    for (k, v) in &meta.entries {
        if !NOT_IN_CSV_COMMENTS.contains(&k.as_str()) && !v.contains('\n') {
            writeln!(out, "# {k} = {v}")?;
        }
    }
    let units: Vec<String> = std::iter::once("t s".to_string())
        .chain(TRACE_VALUES.iter().map(|c| format!("{} {}", c.name, c.unit)))
        .collect();
    writeln!(out, "# units: {}", units.join(", "))?;
    let header: Vec<&str> = ["t", "segment", "segment_name"]
        .into_iter()
        .chain(TRACE_VALUES.iter().map(|c| c.name))
        .collect();
    writeln!(out, "{}", header.join(","))?;
    for s in steps {
        // `{:e}` prints the shortest representation that reads back exactly.
        write!(
            out,
            "{:e},{},{}",
            s.t,
            s.segment,
            csv_text(names.get(s.segment).map_or("", String::as_str))
        )?;
        for c in &TRACE_VALUES {
            write!(out, ",{:e}", (c.value)(s, mu))?;
        }
        writeln!(out)?;
    }
    Ok(())
}

/// A text field of a CSV row, quoted (RFC 4180) when it holds a comma, a
/// quote or a line break.
fn csv_text(text: &str) -> std::borrow::Cow<'_, str> {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\"")).into()
    } else {
        text.into()
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn csv_text_is_quoted_only_where_it_must_be() {
        assert_eq!(super::csv_text("front-face"), "front-face");
        assert_eq!(super::csv_text("a,b"), "\"a,b\"");
        assert_eq!(super::csv_text("say \"hi\""), "\"say \"\"hi\"\"\"");
    }
}
