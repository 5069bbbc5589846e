//! Durable, batched runs (the `grindmc run` path): conflict checks on the
//! output folder, the batch loop with resume, the `--target-ci` stop rule,
//! then the assembly of the final files.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;

use super::assemble::{assemble, read_rows};
use super::progress::{Progress, ProgressMode};
use super::{DurableError, RunError};
use crate::engine::{Control, Engine, EngineError};
use crate::output::parquet::{self, read_table, OutputError, RunMetadata};
use crate::output::store::{Manifest, Store};
use crate::sampling::Sample;
use crate::stats::SegmentStats;
use crate::study::Study;

/// Options of a batched run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub seed: u64,
    /// Variants of the whole study (all shards); the most `--target-ci` may use.
    pub variants: u64,
    /// `(K, N)`: this run computes shard K of N.
    pub shard: (u64, u64),
    pub batch_size: u64,
    pub target_ci: Option<f64>,
    pub design: crate::study::Design,
    pub force: bool,
    pub progress: ProgressMode,
}

/// Why a batched run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// Every requested variant was integrated.
    AllVariants,
    /// `--target-ci` was met before `--variants`.
    TargetReached,
}

/// What a completed batched run reports.
pub struct RunReport {
    pub stats: Vec<SegmentStats>,
    pub backend: String,
    pub device: String,
    /// Variants in the results.
    pub variants_done: u64,
    /// Batches found complete on disk and reused.
    pub batches_resumed: u64,
    /// Integration seconds over all batches (including resumed ones).
    pub seconds: f64,
    pub stop: StopReason,
    /// Failed variants by (segment name or "warm-up", reason).
    pub failures: BTreeMap<(String, String), u64>,
    pub metadata: RunMetadata,
}

/// The variant range of shard `k` of `n` over `variants` variants.
pub fn shard_range(variants: u64, k: u64, n: u64) -> std::ops::Range<u64> {
    let bound = |i: u64| ((variants as u128 * i as u128) / n as u128) as u64;
    bound(k)..bound(k + 1)
}

/// Counts kept across batches: enough for `--target-ci` and the failure
/// summary without holding any batch in memory.
struct RunningCounts {
    ok: Vec<u64>,
    lost: Vec<u64>,
    failures: BTreeMap<(String, String), u64>,
}

impl RunningCounts {
    fn new(n_seg: usize) -> Self {
        RunningCounts {
            ok: vec![0; n_seg],
            lost: vec![0; n_seg],
            failures: BTreeMap::new(),
        }
    }

    fn add_rows(&mut self, study: &Study, rows: &[parquet::VariantRow]) {
        let times = study.segment_times();
        for row in rows {
            let j = row.segment as usize;
            match (&row.metrics, &row.failure) {
                (Some(m), _) => {
                    self.ok[j] += 1;
                    self.lost[j] += m.lost as u64;
                }
                (None, Some((reason, time))) if j == 0 => {
                    // Count a failure once, in the segment (or warm-up) where it happened.
                    let place = if *time <= 0.0 {
                        "warm-up".to_string()
                    } else {
                        let k = times
                            .iter()
                            .rposition(|t| t < time)
                            .unwrap_or(0)
                            .min(study.segments.len() - 1);
                        study.segments[k].name.clone()
                    };
                    *self.failures.entry((place, reason.clone())).or_insert(0) += 1;
                }
                _ => {}
            }
        }
    }

    /// True when every `expect_contact` segment's Wilson interval is at most `width` wide.
    fn target_met(&self, study: &Study, width: f64) -> bool {
        study
            .segments
            .iter()
            .enumerate()
            .filter(|(_, s)| s.expect_contact)
            .all(|(j, _)| {
                crate::stats::wilson_interval(self.lost[j], self.ok[j], crate::stats::Z95)
                    .is_some_and(|(lo, hi)| hi - lo <= width)
            })
    }
}

/// Checks that `out` holds nothing of another study (unless `force`).
fn check_conflicts(out: &Path, manifest: &Manifest, force: bool) -> Result<(), DurableError> {
    if force {
        return Ok(());
    }
    if let Some(existing) = Store::existing_manifest(out).map_err(DurableError::Conflict)? {
        let diff = existing.differences(manifest);
        if !diff.is_empty() {
            return Err(DurableError::Conflict(format!(
                "{}: holds an unfinished run of another configuration ({}); use --force to discard it, or another --out",
                out.display(),
                diff.join("; ")
            )));
        }
    }
    let segments = out.join(parquet::SEGMENTS_FILE);
    if segments.exists() {
        let meta = read_table(&segments).map(|t| t.metadata).ok();
        let same = meta.as_ref().is_some_and(|m| {
            m.get("grindmc.study_sha256") == Some(manifest.study_sha256.as_str())
                && m.get("grindmc.seed") == Some(manifest.seed.to_string().as_str())
        });
        if !same {
            let what = match &meta {
                Some(m) => format!(
                    "results of study {} (sha256 {}), seed {}",
                    m.get("grindmc.study_name").unwrap_or("?"),
                    m.get("grindmc.study_sha256").unwrap_or("?"),
                    m.get("grindmc.seed").unwrap_or("?")
                ),
                None => "a segments.parquet that grindmc cannot read".to_string(),
            };
            return Err(DurableError::Conflict(format!(
                "{}: holds {what}, not of {} (sha256 {}) with seed {}; use --force to replace them, or another --out",
                out.display(),
                manifest.study_name,
                manifest.study_sha256,
                manifest.seed
            )));
        }
    }
    Ok(())
}

/// Runs a study in durable batches into `out`, resuming completed batches.
pub fn run_durable(
    study: &Study,
    engine: &dyn Engine,
    out: &Path,
    opts: &RunOptions,
) -> Result<RunReport, DurableError> {
    let (k, n) = opts.shard;
    let range = shard_range(opts.variants, k, n);
    let manifest = Manifest {
        grindmc_version: env!("CARGO_PKG_VERSION").to_string(),
        study_name: study.name.clone(),
        study_sha256: study.hash.clone(),
        seed: opts.seed,
        variants: opts.variants,
        range_start: range.start,
        range_end: range.end,
        shard_index: k,
        shard_count: n,
        batch_size: opts.batch_size.max(1),
        target_ci: opts.target_ci,
        sampling: opts.design.name().to_string(),
    };
    let sampler = crate::sampling::Sampler {
        study,
        seed: opts.seed,
        design: opts.design,
        variants: opts.variants,
    };
    check_conflicts(out, &manifest, opts.force)?;
    std::fs::create_dir_all(out).map_err(|source| RunError::CreateDir {
        path: out.to_path_buf(),
        source,
    })?;
    let store = Store::open(out, manifest.clone())?;
    let n_seg = study.segments.len();
    let mut counts = RunningCounts::new(n_seg);
    let mut seconds = 0.0;
    let mut devices: Vec<(String, String)> = Vec::new();
    let mut resumed = 0u64;
    let mut batches_done = 0u64;
    let mut stop = StopReason::AllVariants;
    let total = range.end - range.start;
    let progress = Progress::new(opts.progress, &study.name, total, 0);
    for b in 0..manifest.batch_count() {
        let batch_range = manifest.batch_range(b);
        let rows_meta = if store.is_complete(b) {
            read_rows(&store.variants_path(b)).ok()
        } else {
            None
        };
        let (meta, rows) = match rows_meta {
            Some(found) => {
                resumed += 1;
                progress.add(batch_range.end - batch_range.start, 0);
                found
            }
            None => {
                if crate::interrupt::requested() {
                    progress.finish();
                    return Err(DurableError::Interrupted {
                        done: batch_range.start - range.start,
                        total,
                    });
                }
                let samples: Vec<Sample> = batch_range.clone().into_par_iter().map(|i| sampler.sample(i)).collect();
                let started = Instant::now();
                let outcomes = engine
                    .integrate(
                        study,
                        &samples,
                        Control {
                            progress: &|m| progress.add(m, 0),
                            stop: crate::interrupt::flag(),
                        },
                    )
                    .map_err(|e| match e {
                        EngineError::Interrupted => DurableError::Interrupted {
                            done: batch_range.start - range.start,
                            total,
                        },
                        e => DurableError::from(e),
                    })?;
                let elapsed = started.elapsed().as_secs_f64();
                let info = engine.info();
                let meta = RunMetadata::new(
                    study,
                    opts.seed,
                    batch_range.end - batch_range.start,
                    &info.backend,
                    &info.device,
                    elapsed,
                );
                let variants = parquet::variants_batch(&outcomes, n_seg).map_err(RunError::from)?;
                let samples_batch = parquet::samples_batch(study, &samples).map_err(RunError::from)?;
                store.write_batch(b, &variants, &samples_batch, &meta)?;
                let rows = parquet::variant_rows(&variants).map_err(|e| OutputError::Invalid {
                    path: store.variants_path(b),
                    message: e,
                })?;
                (meta, rows)
            }
        };
        seconds += meta
            .get("grindmc.integration_seconds")
            .and_then(|s| s.parse::<f64>().ok())
            .unwrap_or(0.0);
        let device = (
            meta.get("grindmc.backend").unwrap_or("?").to_string(),
            meta.get("grindmc.device").unwrap_or("?").to_string(),
        );
        if !devices.contains(&device) {
            devices.push(device);
        }
        counts.add_rows(study, &rows);
        batches_done = b + 1;
        if let Some(w) = opts.target_ci {
            if batches_done < manifest.batch_count() && counts.target_met(study, w) {
                stop = StopReason::TargetReached;
                break;
            }
        }
    }
    progress.finish();
    let done = manifest.batch_range(batches_done.saturating_sub(1)).end - range.start;
    let backend = devices.iter().map(|d| d.0.clone()).collect::<Vec<_>>().join("+");
    let device = devices.iter().map(|d| d.1.clone()).collect::<Vec<_>>().join("; then ");
    let mut meta = RunMetadata::new(study, opts.seed, done, &backend, &device, seconds);
    meta.entries
        .push(("grindmc.sampling".into(), opts.design.name().into()));
    meta.entries.push(("grindmc.shard".into(), format!("{k}/{n}")));
    meta.entries
        .push(("grindmc.variant_start".into(), range.start.to_string()));
    meta.entries
        .push(("grindmc.variant_end".into(), (range.start + done).to_string()));
    meta.entries
        .push(("grindmc.study_variants".into(), opts.variants.to_string()));
    let variant_files: Vec<PathBuf> = (0..batches_done).map(|b| store.variants_path(b)).collect();
    let sample_files: Vec<PathBuf> = (0..batches_done).map(|b| store.samples_path(b)).collect();
    let stats = assemble(
        &parquet::PathSegments::of(study),
        parquet::samples_schema(study),
        out,
        &variant_files,
        &sample_files,
        &meta,
    )?;
    store.finish()?;
    Ok(RunReport {
        stats,
        backend,
        device,
        variants_done: done,
        batches_resumed: resumed,
        seconds,
        stop,
        failures: counts.failures,
        metadata: meta,
    })
}
