//! Spearman sensitivity of every sampled input, per segment and outcome,
//! gathered while the assembly reads the samples and each segment's rows
//! (docs/model.md §10): no pass of its own over the files.

use std::path::Path;

use rayon::prelude::*;

use super::DurableError;
use crate::model::SegmentMetrics;
use crate::output::samples::{SampleColumns, SamplesSchema};
use crate::stats::sensitivity::{segment_sensitivity, RankedInput, Sensitivity};
use crate::stats::SegmentRule;

/// The sampled inputs of the first `limit` variants, in variant order,
/// taken from the `samples.parquet` batches as they are written.
pub(super) struct SampledInputs {
    names: Vec<String>,
    values: Vec<Vec<f64>>,
    variants: Vec<u64>,
    limit: usize,
}

impl SampledInputs {
    /// For the samples schema: the variant column, then one per input.
    pub(super) fn new(schema: &SamplesSchema, limit: usize) -> Self {
        let names = schema.input_names();
        SampledInputs {
            values: vec![Vec::new(); names.len()],
            names,
            variants: Vec::new(),
            limit,
        }
    }

    /// Keeps the inputs of the batch's variants up to the limit.
    pub(super) fn push(&mut self, batch: &SampleColumns<'_>) {
        let wanted = self.limit - self.variants.len();
        self.variants.extend(batch.variants.iter().take(wanted));
        for (col, values) in self.values.iter_mut().zip(&batch.inputs) {
            col.extend(values.iter().take(wanted));
        }
    }

    /// The inputs ranked over the variants that did not fail. `variants`
    /// and `failed` list the first variants of the variant rows in order
    /// and whether each failed; the samples must list the same variants
    /// in the same order.
    pub(super) fn ranked(
        self,
        out: &Path,
        variants: &[u64],
        failed: &[bool],
    ) -> Result<Vec<RankedInput>, DurableError> {
        if self.variants != variants || failed.len() != variants.len() {
            return Err(DurableError::CorruptResults {
                path: out.to_path_buf(),
                why: "samples and variants do not list the same variants".into(),
            });
        }
        Ok(self
            .names
            .into_par_iter()
            .zip(self.values)
            .map(|(name, values)| {
                let kept: Vec<f64> = values
                    .iter()
                    .zip(failed)
                    .filter(|(_, f)| !**f)
                    .map(|(x, _)| *x)
                    .collect();
                RankedInput::new(name, &kept)
            })
            .collect())
    }
}

/// One segment's outcomes for the sensitivity (of those of its first
/// `limit` rows whose variant did not fail), gathered as the assembly reads
/// the segment's rows, and what the part's sensitivity needs of them.
pub(super) struct SegmentOutcomes {
    rule: SegmentRule,
    limit: usize,
    rows: usize,
    lost: Vec<f64>,
    loss_time: Vec<f64>,
    fn_min: Vec<f64>,
    fn_max: Vec<f64>,
    lost_here: Vec<bool>,
    scrap_here: Vec<bool>,
}

/// A segment's sensitivity rows and its share of the part's flags.
pub(super) struct SegmentSensitivity {
    rows: Vec<Sensitivity>,
    lost_here: Vec<bool>,
    scrap_here: Vec<bool>,
}

impl SegmentOutcomes {
    pub(super) fn new(rule: SegmentRule, limit: usize) -> Self {
        SegmentOutcomes {
            rule,
            limit,
            rows: 0,
            lost: Vec::new(),
            loss_time: Vec::new(),
            fn_min: Vec::new(),
            fn_max: Vec::new(),
            lost_here: Vec::new(),
            scrap_here: Vec::new(),
        }
    }

    pub(super) fn push(&mut self, metrics: Option<&SegmentMetrics>) {
        if self.rows == self.limit {
            return;
        }
        self.rows += 1;
        let Some(m) = metrics else { return };
        let loss = self.rule.expect_contact && m.lost;
        self.lost_here.push(loss);
        // A scrap defect here: the part's own rule (loss, over- or under-force).
        self.scrap_here.push(self.rule.flags(Some(m)));
        self.lost.push(m.lost as u8 as f64);
        self.loss_time.push(m.loss_time);
        self.fn_min.push(m.fn_min);
        self.fn_max.push(m.fn_max);
    }

    /// Segment `j`'s rows against every input.
    pub(super) fn analyse(self, j: usize, inputs: &[RankedInput]) -> SegmentSensitivity {
        let rows = segment_sensitivity(
            Some(j),
            inputs,
            &[
                ("lost", self.lost),
                ("loss_time", self.loss_time),
                ("fn_min", self.fn_min),
                ("fn_max", self.fn_max),
            ],
        );
        SegmentSensitivity {
            rows,
            lost_here: self.lost_here,
            scrap_here: self.scrap_here,
        }
    }
}

/// Every segment's rows, in path order, then the part's (`lost` and
/// `scrap` on any segment: the OR of the segments' flags).
/// `n_kept` counts the sensitivity's variants that did not fail.
pub(super) fn with_part_sensitivity(
    per_segment: Vec<SegmentSensitivity>,
    inputs: &[RankedInput],
    n_kept: usize,
) -> Vec<Sensitivity> {
    let (mut part_lost, mut part_scrap) = (vec![false; n_kept], vec![false; n_kept]);
    let mut all = Vec::new();
    for segment in per_segment {
        all.extend(segment.rows);
        for (k, (l, s)) in segment.lost_here.into_iter().zip(segment.scrap_here).enumerate() {
            if let (Some(pl), Some(ps)) = (part_lost.get_mut(k), part_scrap.get_mut(k)) {
                *pl |= l;
                *ps |= s;
            }
        }
    }
    let indicator = |flags: Vec<bool>| flags.into_iter().map(|f| f as u8 as f64).collect::<Vec<f64>>();
    all.extend(segment_sensitivity(
        None,
        inputs,
        &[("lost", indicator(part_lost)), ("scrap", indicator(part_scrap))],
    ));
    all
}
