//! `grindmc trace` and the report's nominal trace: one variant followed step
//! by step with the f64 scalar kernel (the CPU engine's arithmetic, bit for
//! bit).

use crate::engine::cpu::walk_variant;
use crate::model::{Failure, StepEnd, VariantModel};
use crate::study::Study;

/// One variant's recorded step ends, and its failure if it failed (the
/// trace ends there).
pub(crate) struct Trace {
    pub model: VariantModel,
    pub steps: Vec<StepEnd>,
    pub failure: Option<Failure>,
}

/// Follows the variant with sampled inputs `values` over the whole path.
pub(crate) fn trace_variant(study: &Study, values: &[f64]) -> Trace {
    let model = study.variant_model(values);
    let mut steps = Vec::with_capacity(study.recorded_steps() as usize);
    let failure = walk_variant(study, &model, |s| steps.push(*s));
    Trace { model, steps, failure }
}

/// The most steps a figure's trace keeps: the normal force's smallest and
/// largest value in each of this many slices of the path, so that a plot of
/// any length keeps every peak and dip at a bounded cost in memory.
pub(crate) const FIGURE_SLICES: u64 = 20_000;

/// The variant with inputs `values` followed over the whole path, kept as
/// its force envelope: in each of about [`FIGURE_SLICES`] runs of
/// consecutive steps, the step ends with the smallest and the largest
/// normal force, in time order. Memory is bounded whatever the step count
/// (the report's traces; `grindmc trace` writes every step).
pub(crate) fn trace_envelope(study: &Study, values: &[f64]) -> Trace {
    let model = study.variant_model(values);
    let per_slice = study.recorded_steps().div_ceil(FIGURE_SLICES).max(1);
    let mut steps = Vec::with_capacity(2 * FIGURE_SLICES.min(study.recorded_steps()) as usize + 2);
    let mut slice: Option<(StepEnd, StepEnd)> = None;
    let mut in_slice = 0u64;
    let close = |slice: &mut Option<(StepEnd, StepEnd)>, steps: &mut Vec<StepEnd>| {
        if let Some((lo, hi)) = slice.take() {
            let (first, second) = if lo.t <= hi.t { (lo, hi) } else { (hi, lo) };
            let same = first.t == second.t;
            steps.push(first);
            if !same {
                steps.push(second);
            }
        }
    };
    let failure = walk_variant(study, &model, |s| {
        slice = Some(match slice.take() {
            None => (*s, *s),
            Some((lo, hi)) => (
                if s.fn_ < lo.fn_ { *s } else { lo },
                if s.fn_ > hi.fn_ { *s } else { hi },
            ),
        });
        in_slice += 1;
        if in_slice == per_slice {
            close(&mut slice, &mut steps);
            in_slice = 0;
        }
    });
    close(&mut slice, &mut steps);
    Trace { model, steps, failure }
}

/// Bytes `grindmc trace` holds for a trace of `study`: every step end, and
/// the Arrow columns it is written from.
pub(crate) fn trace_memory(study: &Study) -> f64 {
    2.0 * study.recorded_steps() as f64 * std::mem::size_of::<StepEnd>() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_envelope_keeps_every_slice_extreme_of_the_full_trace() {
        let mut study = crate::study::Study::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/studies/bench/basin-mixer-short.toml"
        )))
        .unwrap();
        // A trace of more steps than the figure keeps.
        study = study.at_time_step(study.solver.time_step / 32.0).unwrap();
        let values = study.nominal_sample();
        let full = trace_variant(&study, &values);
        let n = full.steps.len() as u64;
        assert!(n > 2 * FIGURE_SLICES, "{n} steps");
        let env = trace_envelope(&study, &values);
        assert!(env.steps.len() as u64 <= 2 * FIGURE_SLICES + 2, "{}", env.steps.len());
        assert!(env.steps.windows(2).all(|w| w[0].t < w[1].t), "in time order");
        let per = n.div_ceil(FIGURE_SLICES) as usize;
        for chunk in full.steps.chunks(per) {
            let lo = chunk.iter().map(|s| s.fn_).fold(f64::INFINITY, f64::min);
            let hi = chunk.iter().map(|s| s.fn_).fold(f64::NEG_INFINITY, f64::max);
            let (t0, t1) = (chunk[0].t, chunk[chunk.len() - 1].t);
            let kept: Vec<f64> = env
                .steps
                .iter()
                .filter(|s| s.t >= t0 && s.t <= t1)
                .map(|s| s.fn_)
                .collect();
            assert!(kept.contains(&lo) && kept.contains(&hi), "slice {t0}..{t1}");
        }
    }
}
