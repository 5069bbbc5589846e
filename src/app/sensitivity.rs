//! Spearman sensitivity of every sampled input, per segment and outcome,
//! from a results folder's samples and the variant rows it was assembled from.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::assemble::for_each_segment_row;
use super::{DurableError, RunError};
use crate::output::parquet::{self, read_table, OutputError, RunMetadata};
use crate::output::sensitivity::{sensitivity_batch, SENSITIVITY_FILE};
use crate::stats::sensitivity::Sensitivity;

/// Spearman sensitivity of every sampled input, per segment, from
/// `out/samples.parquet` and `variant_files` (the per-batch or per-shard
/// files `variants.parquet` was assembled from, in variant order: every
/// variant's rows, whatever `--keep` wrote); writes `out/sensitivity.parquet`.
pub fn analyse_sensitivity(
    out: &Path,
    path: &parquet::PathSegments,
    variant_files: &[PathBuf],
) -> Result<Vec<crate::stats::sensitivity::Sensitivity>, DurableError> {
    use crate::stats::sensitivity::{ranks, segment_sensitivity};
    let samples_path = out.join(parquet::SAMPLES_FILE);
    let (_, schema, reader) = parquet::open_reader(&samples_path)?;
    let names: Vec<String> = schema.fields().iter().skip(1).map(|f| f.name().clone()).collect();
    let mut inputs: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut variant_order: Vec<u64> = Vec::new();
    for batch in reader {
        let batch = batch.map_err(|source| OutputError::Arrow {
            path: samples_path.clone(),
            source,
        })?;
        use arrow_array::{Array, Float64Array, UInt64Array};
        let bad = || OutputError::Invalid {
            path: samples_path.clone(),
            message: "unexpected column types".into(),
        };
        let v = batch.column(0).as_any().downcast_ref::<UInt64Array>().ok_or_else(bad)?;
        variant_order.extend(v.values().iter());
        for (k, col) in inputs.iter_mut().enumerate() {
            let c = batch
                .column(k + 1)
                .as_any()
                .downcast_ref::<Float64Array>()
                .ok_or_else(bad)?;
            col.extend(c.values().iter());
        }
    }
    let mut failed = vec![false; variant_order.len()];
    let mut row = 0usize;
    let mut misaligned = false;
    for file in variant_files {
        for_each_segment_row(file, 0, |r| {
            misaligned |= variant_order.get(row) != Some(&r.variant);
            if let Some(f) = failed.get_mut(row) {
                *f = r.metrics.is_none();
            }
            row += 1;
        })?;
    }
    if misaligned || row != variant_order.len() {
        return Err(DurableError::CorruptResults(format!(
            "{}: samples and variants do not list the same variants",
            out.display()
        )));
    }
    let ranked_inputs: Vec<(String, Vec<f64>)> = names
        .into_iter()
        .zip(inputs)
        .map(|(name, values)| {
            let kept: Vec<f64> = values
                .iter()
                .zip(&failed)
                .filter(|(_, f)| !**f)
                .map(|(x, _)| *x)
                .collect();
            (name, ranks(&kept))
        })
        .collect();
    let n_kept = failed.iter().filter(|f| !**f).count();
    let rules = path.part_rules();
    // The segments in parallel, each from its own row groups; the part's
    // flags are the OR of the segments'.
    let per_segment: Vec<(Vec<Sensitivity>, Vec<bool>, Vec<bool>)> = rules
        .par_iter()
        .enumerate()
        .map(|(j, rule)| {
            let (mut lost, mut loss_time, mut fn_min, mut fn_max) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            let (mut lost_here, mut scrap_here) = (Vec::new(), Vec::new());
            let mut visit = |r: &parquet::VariantRow| {
                if let Some(m) = &r.metrics {
                    let loss = rule.expect_contact && m.lost;
                    lost_here.push(loss);
                    scrap_here.push(loss || rule.window.over(m.fn_max) || rule.window.under(m.fn_min));
                    lost.push(m.lost as u8 as f64);
                    loss_time.push(m.loss_time);
                    fn_min.push(m.fn_min);
                    fn_max.push(m.fn_max);
                }
            };
            for file in variant_files {
                for_each_segment_row(file, j, &mut visit)?;
            }
            let rows = segment_sensitivity(
                Some(j),
                &ranked_inputs,
                &[
                    ("lost", lost),
                    ("loss_time", loss_time),
                    ("fn_min", fn_min),
                    ("fn_max", fn_max),
                ],
            );
            Ok((rows, lost_here, scrap_here))
        })
        .collect::<Result<_, OutputError>>()?;
    let (mut part_lost, mut part_scrap) = (vec![false; n_kept], vec![false; n_kept]);
    let mut all = Vec::new();
    for (rows, lost_here, scrap_here) in per_segment {
        all.extend(rows);
        for (k, (l, s)) in lost_here.into_iter().zip(scrap_here).enumerate() {
            if let (Some(pl), Some(ps)) = (part_lost.get_mut(k), part_scrap.get_mut(k)) {
                *pl |= l;
                *ps |= s;
            }
        }
    }
    let indicator = |flags: Vec<bool>| flags.into_iter().map(|f| f as u8 as f64).collect::<Vec<f64>>();
    all.extend(segment_sensitivity(
        None,
        &ranked_inputs,
        &[("lost", indicator(part_lost)), ("scrap", indicator(part_scrap))],
    ));
    write_sensitivity(out, path, &all)?;
    Ok(all)
}

fn write_sensitivity(
    out: &Path,
    path: &parquet::PathSegments,
    rows: &[crate::stats::sensitivity::Sensitivity],
) -> Result<(), DurableError> {
    let batch = sensitivity_batch(&path.names, rows).map_err(RunError::from)?;
    let meta = read_table(&out.join(parquet::SEGMENTS_FILE))
        .map(|t| t.metadata)
        .unwrap_or(RunMetadata { entries: Vec::new() });
    parquet::write_atomic(out, SENSITIVITY_FILE, &batch, &meta)?;
    Ok(())
}
