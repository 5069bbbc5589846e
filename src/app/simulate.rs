//! In-memory runs: every variant sampled, integrated and reduced at once
//! (tests, `grindmc bench`, sweep points).

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use rayon::prelude::*;

use super::progress::progress_bar;
use super::RunError;
use crate::engine::{BackendInfo, Control, Engine};
use crate::model::VariantOutcome;
use crate::output::path_segments::PathSegments;
use crate::sampling::{sample_variant, Sample};
use crate::stats::{part_statistics, segment_statistics, PartStats, SegmentStats};
use crate::study::Study;

/// Everything a run produced, in memory.
pub struct RunResults {
    pub seed: u64,
    pub samples: Vec<Sample>,
    pub outcomes: Vec<VariantOutcome>,
    pub stats: Vec<SegmentStats>,
    /// The part: a variant is one part.
    pub part: PartStats,
    pub info: BackendInfo,
    /// Wall-clock seconds of the integration.
    pub seconds: f64,
}

impl RunResults {
    /// Integrated variant-steps per second of wall-clock time.
    pub(crate) fn variant_steps_per_second(&self, study: &Study) -> f64 {
        self.outcomes.len() as f64 * study.steps_per_variant() as f64 / self.seconds
    }
}

/// Draws the inputs of the given variant indices (in parallel; the values
/// depend only on the seed and each index).
pub fn sample_variants(study: &Study, seed: u64, indices: impl IntoParallelIterator<Item = u64>) -> Vec<Sample> {
    indices
        .into_par_iter()
        .map(|i| sample_variant(study, seed, i))
        .collect()
}

/// Samples and integrates variants `0..variants`, then reduces them.
pub fn simulate(
    study: &Study,
    engine: &dyn Engine,
    seed: u64,
    variants: u64,
    show_progress: bool,
) -> Result<RunResults, RunError> {
    let samples = sample_variants(study, seed, 0..variants);
    let bar = progress_bar(variants, show_progress, "variants");
    let done = AtomicU64::new(0);
    let started = Instant::now();
    let progress = |n| {
        let now = done.fetch_add(n, Ordering::Relaxed) + n;
        if now.is_multiple_of(64) || now == variants {
            bar.set_position(now);
        }
    };
    let control = Control {
        progress: &progress,
        stop: crate::interrupt::flag(),
    };
    let outcomes = engine.integrate(study, &samples, control)?;
    let seconds = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let path = PathSegments::of(study);
    let stats = segment_statistics(&outcomes, &path.part_rules());
    let part = part_statistics(&outcomes, &path.part_rules());
    Ok(RunResults {
        seed,
        samples,
        outcomes,
        stats,
        part,
        info: engine.info(),
        seconds,
    })
}
