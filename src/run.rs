//! One study run end to end: sample the variants, integrate them with an
//! engine, reduce to per-segment statistics and write the Parquet results.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;

use crate::engine::{BackendInfo, Engine, EngineError, VariantOutcome};
use crate::output::parquet::{self, OutputError, RunMetadata};
use crate::sampling::{sample_variant, Sample};
use crate::stats::{segment_statistics, SegmentStats};
use crate::study::Study;

/// Errors of a run after the study was validated.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error("{path}: cannot create the output folder: {source}")]
    CreateDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot assemble the results table: {0}")]
    Arrow(#[from] arrow_schema::ArrowError),
}

/// Everything a run produced, in memory.
pub struct RunResults {
    pub seed: u64,
    pub samples: Vec<Sample>,
    pub outcomes: Vec<VariantOutcome>,
    pub stats: Vec<SegmentStats>,
    pub info: BackendInfo,
    /// Wall-clock seconds of the integration.
    pub seconds: f64,
}

impl RunResults {
    /// Failed variants counted by reason.
    pub fn failures(&self) -> BTreeMap<&'static str, u64> {
        let mut counts = BTreeMap::new();
        for f in self.outcomes.iter().filter_map(|o| o.failure) {
            *counts.entry(f.reason()).or_insert(0) += 1;
        }
        counts
    }

    /// Integrated variant-steps per second of wall-clock time.
    pub fn variant_steps_per_second(&self, study: &Study) -> f64 {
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

fn progress_bar(total: u64, show: bool) -> ProgressBar {
    let target = if show {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    };
    let bar = ProgressBar::with_draw_target(Some(total), target);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} variants  {per_sec}  ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.enable_steady_tick(Duration::from_millis(200));
    bar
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
    let bar = progress_bar(variants, show_progress);
    let done = AtomicU64::new(0);
    let started = Instant::now();
    let outcomes = engine.integrate(study, &samples, &|n| {
        let now = done.fetch_add(n, Ordering::Relaxed) + n;
        if now % 64 == 0 || now == variants {
            bar.set_position(now);
        }
    })?;
    let seconds = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let stats = segment_statistics(&outcomes, study.segments.len());
    Ok(RunResults {
        seed,
        samples,
        outcomes,
        stats,
        info: engine.info(),
        seconds,
    })
}

/// Writes the three result files into `dir` (created if needed).
pub fn write_results(study: &Study, results: &RunResults, dir: &Path) -> Result<RunMetadata, RunError> {
    std::fs::create_dir_all(dir).map_err(|source| RunError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    let meta = RunMetadata::new(
        study,
        results.seed,
        results.outcomes.len() as u64,
        &results.info.backend,
        &results.info.device,
        results.seconds,
    );
    let n_segments = study.segments.len();
    // segments.parquet last: its presence marks a complete set.
    parquet::write_atomic(
        dir,
        parquet::SAMPLES_FILE,
        &parquet::samples_batch(study, &results.samples)?,
        &meta,
    )?;
    parquet::write_atomic(
        dir,
        parquet::VARIANTS_FILE,
        &parquet::variants_batch(&results.outcomes, n_segments)?,
        &meta,
    )?;
    parquet::write_atomic(
        dir,
        parquet::SEGMENTS_FILE,
        &parquet::segments_batch(study, &results.stats)?,
        &meta,
    )?;
    Ok(meta)
}
