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
