//! `grindmc trace`: the time series of one variant at every recorded step
//! end, as Parquet or CSV, for comparison with measured force and
//! displacement signals.

use std::io::Write;
use std::path::Path;
use std::sync::Arc;

use arrow_array::{ArrayRef, Float64Array, RecordBatch, UInt32Array};
use arrow_schema::{ArrowError, DataType, Schema, SchemaRef};

use super::atomic::write_atomically;
use super::parquet::{field, write_atomic, OutputError, RunMetadata};
use crate::model::StepEnd;

/// Schema of a trace: t, segment, x1, x2, xs, p, ṗ, Fn, Ft.
pub(crate) fn trace_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        field("t", DataType::Float64, false, "s", "path time"),
        field("segment", DataType::UInt32, false, "", "segment index"),
        field("x1", DataType::Float64, false, "m", "robot DOF 1"),
        field("x2", DataType::Float64, false, "m", "robot DOF 2"),
        field("xs", DataType::Float64, false, "m", "wheel suspension"),
        field("p", DataType::Float64, false, "m", "penetration"),
        field("p_dot", DataType::Float64, false, "m/s", "penetration rate"),
        field("fn", DataType::Float64, false, "N", "normal force"),
        field("ft", DataType::Float64, false, "N", "tangential force mu*Fn"),
    ]))
}

/// The trace as one record batch; `mu` gives Ft = μ·Fn.
pub(crate) fn trace_batch(steps: &[StepEnd], mu: f64) -> Result<RecordBatch, ArrowError> {
    let col = |f: &dyn Fn(&StepEnd) -> f64| -> ArrayRef { Arc::new(steps.iter().map(f).collect::<Float64Array>()) };
    RecordBatch::try_new(
        trace_schema(),
        vec![
            col(&|s| s.t),
            Arc::new(steps.iter().map(|s| s.segment as u32).collect::<UInt32Array>()),
            col(&|s| s.q[0]),
            col(&|s| s.q[1]),
            col(&|s| s.q[2]),
            col(&|s| s.p),
            col(&|s| s.p_dot),
            col(&|s| s.fn_),
            col(&|s| mu * s.fn_),
        ],
    )
}

/// Writes the trace to `path`: CSV when it ends in `.csv`, else Parquet.
pub(crate) fn write_trace(path: &Path, steps: &[StepEnd], mu: f64, meta: &RunMetadata) -> Result<(), OutputError> {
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
            write_csv(&mut out, steps, mu).map_err(io)?;
            out.flush().map_err(io)
        })
    } else {
        let batch = trace_batch(steps, mu).map_err(|source| OutputError::Arrow {
            path: path.to_path_buf(),
            source,
        })?;
        write_atomic(dir, &name, &batch, meta).map(|_| ())
    }
}

/// The trace as CSV with units in the header.
fn write_csv(out: &mut impl Write, steps: &[StepEnd], mu: f64) -> std::io::Result<()> {
    writeln!(out, "t_s,segment,x1_m,x2_m,xs_m,p_m,p_dot_m/s,fn_N,ft_N")?;
    for s in steps {
        // `{:e}` prints the shortest representation that reads back exactly.
        writeln!(
            out,
            "{:e},{},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
            s.t,
            s.segment,
            s.q[0],
            s.q[1],
            s.q[2],
            s.p,
            s.p_dot,
            s.fn_,
            mu * s.fn_
        )?;
    }
    Ok(())
}
