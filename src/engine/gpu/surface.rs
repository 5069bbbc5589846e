//! The finished surface on the GPU (docs/model.md §16): the kernel's probe
//! table, the check that every probe was recorded, and the surface metrics
//! finished on the host from the probe values read back.

use super::layout::{ProbeParams, VariantState};
use super::shared::{NO_SLOT, RUNNING};
use crate::model::surface::SurfaceLayout;
use crate::model::VariantOutcome;
use crate::sampling::Sample;
use crate::study::Study;

/// The kernel's probe table: the study's surface probes, then the one that
/// is never reached (which is all a study without `[surface]` has).
pub(super) fn probe_table(study: &Study) -> Vec<ProbeParams> {
    let probes = study.surface_layout().map(|l| l.probes).unwrap_or_default();
    probes
        .iter()
        .map(|p| ProbeParams {
            segment: p.segment as u32,
            step: p.step as u32,
            fraction: p.fraction as f32,
            _pad0: 0,
        })
        .chain(std::iter::once(ProbeParams {
            segment: NO_SLOT,
            ..Default::default()
        }))
        .collect()
}

/// Every variant that did not fail recorded every probe.
pub(super) fn check_probes(states: &[VariantState], n_probes: usize) -> Result<(), String> {
    match states
        .iter()
        .find(|st| st.failed == RUNNING && st.probe_next as usize != n_probes)
    {
        Some(st) => Err(format!(
            "the GPU recorded {} of {n_probes} surface probes for a variant",
            st.probe_next
        )),
        None => Ok(()),
    }
}

/// The surface metrics of the variants that did not fail, from the probe
/// values read back (f32, `layout.probes.len() + 1` per variant), in f64.
pub(super) fn fill_surface(
    study: &Study,
    layout: &SurfaceLayout,
    samples: &[Sample],
    probe_values: &[f32],
    outcomes: &mut [VariantOutcome],
) {
    let stride = layout.probes.len() + 1;
    for ((o, sample), values) in outcomes.iter_mut().zip(samples).zip(probe_values.chunks(stride)) {
        if o.failure.is_some() {
            continue;
        }
        o.probes = values[..layout.probes.len()].iter().map(|&v| v as f64).collect();
        study.fill_surface_metrics(layout, &sample.values, &o.probes, &mut o.segments);
    }
}
