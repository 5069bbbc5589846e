//! One study run end to end: sample the variants, integrate them with an
//! engine, reduce to per-segment statistics and write the Parquet results.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;

use crate::engine::{BackendInfo, Engine, EngineError, VariantOutcome};
use arrow_array::RecordBatch;

use crate::output::parquet::{self, read_table, OutputError, RunMetadata};
use crate::output::store::{Manifest, Store};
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
        if now.is_multiple_of(64) || now == variants {
            bar.set_position(now);
        }
    })?;
    let seconds = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let limits: Vec<Option<f64>> = study.segments.iter().map(|s| s.fn_max_limit).collect();
    let stats = segment_statistics(&outcomes, &limits);
    Ok(RunResults {
        seed,
        samples,
        outcomes,
        stats,
        info: engine.info(),
        seconds,
    })
}

// ---- Durable, batched runs (the `grindmc run` path) ----

/// How a batched run reports progress on stderr.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProgressMode {
    /// A bar with rate and ETA (stderr is a terminal).
    Bar,
    /// One line every few seconds (a scheduler's log).
    Lines,
    Hidden,
}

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
    pub design: crate::sampling::Design,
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

/// Errors of a batched run that are not engine or I/O failures.
#[derive(Debug, thiserror::Error)]
pub enum DurableError {
    #[error(transparent)]
    Run(#[from] RunError),
    /// The output folder holds another study's results or unfinished run.
    #[error("{0}")]
    Conflict(String),
    /// `merge` was given folders that are not one run's complete, disjoint shards.
    #[error("{0}")]
    Merge(String),
    /// Interrupted by Ctrl-C or SIGTERM; completed batches are kept.
    #[error("interrupted after {done} of {total} variants; run the same command again to resume")]
    Interrupted { done: u64, total: u64 },
}

impl From<OutputError> for DurableError {
    fn from(e: OutputError) -> Self {
        DurableError::Run(RunError::Output(e))
    }
}

impl From<EngineError> for DurableError {
    fn from(e: EngineError) -> Self {
        match e {
            EngineError::Interrupted => DurableError::Interrupted { done: 0, total: 0 },
            e => DurableError::Run(RunError::Engine(e)),
        }
    }
}

/// The variant range of shard `k` of `n` over `variants` variants.
pub fn shard_range(variants: u64, k: u64, n: u64) -> std::ops::Range<u64> {
    let bound = |i: u64| ((variants as u128 * i as u128) / n as u128) as u64;
    bound(k)..bound(k + 1)
}

/// Progress reporting shared by the engine's worker threads.
struct Progress {
    bar: Option<ProgressBar>,
    lines: bool,
    name: String,
    total: u64,
    done: AtomicU64,
    started: Instant,
    last_line: std::sync::Mutex<Instant>,
}

impl Progress {
    fn new(mode: ProgressMode, name: &str, total: u64, already: u64) -> Progress {
        let bar = (mode == ProgressMode::Bar).then(|| {
            let bar = progress_bar(total, true);
            bar.set_position(already);
            bar.reset_eta();
            bar
        });
        Progress {
            bar,
            lines: mode == ProgressMode::Lines,
            name: name.to_string(),
            total,
            done: AtomicU64::new(already),
            started: Instant::now(),
            last_line: std::sync::Mutex::new(Instant::now()),
        }
    }

    fn add(&self, n: u64, base: u64) {
        let now = self.done.fetch_add(n, Ordering::Relaxed) + n;
        if let Some(bar) = &self.bar {
            if now.is_multiple_of(64) || now == self.total {
                bar.set_position(now);
            }
        }
        if self.lines {
            let Ok(mut last) = self.last_line.try_lock() else {
                return;
            };
            if last.elapsed() >= Duration::from_secs(5) {
                *last = Instant::now();
                let rate = (now - base) as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
                let eta = (self.total - now) as f64 / rate.max(1e-9);
                eprintln!(
                    "{}: {now}/{} variants ({:.1} %), {rate:.0} variants/s, ETA {}",
                    self.name,
                    self.total,
                    100.0 * now as f64 / self.total as f64,
                    format_duration(eta)
                );
            }
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

fn format_duration(seconds: f64) -> String {
    let s = seconds.round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, (s % 3600) / 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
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

/// Streams the rows of a `variants.parquet` (one record batch at a time) to
/// `visit`; returns the file's metadata.
fn for_each_row(path: &Path, mut visit: impl FnMut(&parquet::VariantRow)) -> Result<RunMetadata, OutputError> {
    let (meta, _, reader) = parquet::open_reader(path)?;
    for batch in reader {
        let batch = batch.map_err(|source| OutputError::Arrow {
            path: path.to_path_buf(),
            source,
        })?;
        let rows = parquet::variant_rows(&batch).map_err(|e| OutputError::Invalid {
            path: path.to_path_buf(),
            message: e,
        })?;
        rows.iter().for_each(&mut visit);
    }
    Ok(meta)
}

fn read_rows(path: &Path) -> Result<(RunMetadata, Vec<parquet::VariantRow>), OutputError> {
    let mut rows = Vec::new();
    let meta = for_each_row(path, |r| rows.push(r.clone()))?;
    Ok((meta, rows))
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
                    .integrate(study, &samples, &|m| progress.add(m, 0))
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

/// Streams `files` (Parquet, one schema) into one record-batch iterator.
fn stream_files<'a>(files: &'a [PathBuf]) -> impl Iterator<Item = Result<RecordBatch, OutputError>> + 'a {
    files.iter().flat_map(|path| {
        let opened = parquet::open_reader(path);
        let boxed: Box<dyn Iterator<Item = Result<RecordBatch, OutputError>>> = match opened {
            Err(e) => Box::new(std::iter::once(Err(e))),
            Ok((_, _, reader)) => Box::new(reader.map(move |b| {
                b.map_err(|source| OutputError::Arrow {
                    path: path.clone(),
                    source,
                })
            })),
        };
        boxed
    })
}

/// Writes the final three files from per-batch (or per-shard) files, in
/// variant order, and computes the exact statistics one segment at a time.
pub fn assemble(
    path: &parquet::PathSegments,
    samples_schema: arrow_schema::SchemaRef,
    out: &Path,
    variant_files: &[PathBuf],
    sample_files: &[PathBuf],
    meta: &RunMetadata,
) -> Result<Vec<SegmentStats>, DurableError> {
    let n_seg = path.names.len();
    let mut stats = Vec::with_capacity(n_seg);
    for j in 0..n_seg {
        let mut columns = crate::stats::SegmentColumns::new();
        for path in variant_files {
            for_each_row(path, |row| {
                if row.segment as usize == j {
                    columns.push(row.metrics.as_ref());
                }
            })?;
        }
        stats.push(columns.statistics(path.fn_max_limit[j]));
    }
    parquet::write_stream_atomic(
        out,
        parquet::SAMPLES_FILE,
        samples_schema,
        meta,
        &mut stream_files(sample_files),
    )?;
    parquet::write_stream_atomic(
        out,
        parquet::VARIANTS_FILE,
        parquet::variants_schema(),
        meta,
        &mut stream_files(variant_files),
    )?;
    // segments.parquet last: its presence marks a complete set.
    parquet::write_atomic(
        out,
        parquet::SEGMENTS_FILE,
        &parquet::segments_batch(path, &stats).map_err(RunError::from)?,
        meta,
    )?;
    Ok(stats)
}

/// A shard's result folder as `merge` sees it.
struct ShardInfo {
    dir: PathBuf,
    meta: RunMetadata,
    index: u64,
    count: u64,
    start: u64,
    end: u64,
    path: parquet::PathSegments,
    samples_schema: arrow_schema::SchemaRef,
}

fn read_shard(dir: &Path) -> Result<ShardInfo, DurableError> {
    let bad = |what: String| DurableError::Merge(format!("{}: {what}", dir.display()));
    let segments = read_table(&dir.join(parquet::SEGMENTS_FILE))
        .map_err(|e| bad(format!("not a complete grindmc result: {e}")))?;
    let meta = segments.metadata;
    let get = |key: &str| {
        meta.get(key).map(str::to_string).ok_or_else(|| {
            bad(format!(
                "segments.parquet has no `{key}` metadata: not written by grindmc run"
            ))
        })
    };
    let (index, count) = get("grindmc.shard")?
        .split_once('/')
        .and_then(|(a, b)| Some((a.parse::<u64>().ok()?, b.parse::<u64>().ok()?)))
        .ok_or_else(|| bad("unreadable grindmc.shard metadata".into()))?;
    let number = |key: &str| -> Result<u64, DurableError> {
        get(key)?.parse().map_err(|_| bad(format!("unreadable {key} metadata")))
    };
    let (start, end) = (number("grindmc.variant_start")?, number("grindmc.variant_end")?);
    let path = segments
        .batches
        .first()
        .ok_or_else(|| bad("segments.parquet is empty".into()))
        .and_then(|b| parquet::PathSegments::from_batch(b).map_err(|e| bad(format!("segments.parquet: {e}"))))?;
    for name in [parquet::VARIANTS_FILE, parquet::SAMPLES_FILE] {
        let (other, _, _) = parquet::open_reader(&dir.join(name)).map_err(|e| bad(format!("{name}: {e}")))?;
        if other.get("grindmc.study_sha256") != meta.get("grindmc.study_sha256")
            || other.get("grindmc.variant_start") != meta.get("grindmc.variant_start")
        {
            return Err(bad(format!("{name} belongs to another run than segments.parquet")));
        }
    }
    let (_, samples_schema, _) =
        parquet::open_reader(&dir.join(parquet::SAMPLES_FILE)).map_err(|e| bad(e.to_string()))?;
    Ok(ShardInfo {
        dir: dir.to_path_buf(),
        meta,
        index,
        count,
        start,
        end,
        path,
        samples_schema,
    })
}

/// What a merge produced.
pub struct MergeReport {
    pub stats: Vec<SegmentStats>,
    pub path: parquet::PathSegments,
    pub variants: u64,
    pub shards: usize,
}

/// Merges shard result folders into `out`: checks that they belong to one
/// study and seed, are complete, disjoint and cover every variant, then
/// writes the same three files a single run would.
pub fn merge(out: &Path, dirs: &[PathBuf], force: bool) -> Result<MergeReport, DurableError> {
    if dirs.is_empty() {
        return Err(DurableError::Merge("no shard folders given".into()));
    }
    let mut shards = dirs.iter().map(|d| read_shard(d)).collect::<Result<Vec<_>, _>>()?;
    shards.sort_by_key(|s| (s.index, s.start));
    let first = &shards[0];
    let key = |s: &ShardInfo| {
        (
            s.meta.get("grindmc.study_sha256").unwrap_or_default().to_string(),
            s.meta.get("grindmc.seed").unwrap_or_default().to_string(),
            s.meta.get("grindmc.study_variants").unwrap_or_default().to_string(),
            s.count,
            s.meta.get("grindmc.sampling").unwrap_or_default().to_string(),
        )
    };
    let reference = key(first);
    for s in &shards[1..] {
        let other = key(s);
        if other != reference {
            let mut diff = Vec::new();
            for (what, a, b) in [
                ("study sha256", &reference.0, &other.0),
                ("seed", &reference.1, &other.1),
                ("variants", &reference.2, &other.2),
                ("shard count", &reference.3.to_string(), &other.3.to_string()),
                ("sampling", &reference.4, &other.4),
            ] {
                if a != b {
                    diff.push(format!("{what} {a} vs {b}"));
                }
            }
            return Err(DurableError::Merge(format!(
                "{} and {} are not shards of one run: {}",
                first.dir.display(),
                s.dir.display(),
                diff.join(", ")
            )));
        }
        if s.path != first.path || s.samples_schema.fields() != first.samples_schema.fields() {
            return Err(DurableError::Merge(format!(
                "{} and {}: different segments or sampled inputs",
                first.dir.display(),
                s.dir.display()
            )));
        }
    }
    let total: u64 = reference
        .2
        .parse()
        .map_err(|_| DurableError::Merge("unreadable grindmc.study_variants metadata".into()))?;
    let count = reference.3;
    for pair in shards.windows(2) {
        if pair[0].index == pair[1].index || pair[0].end > pair[1].start {
            return Err(DurableError::Merge(format!(
                "{} and {} overlap: shard {}/{count} (variants {}..{}) and shard {}/{count} (variants {}..{})",
                pair[0].dir.display(),
                pair[1].dir.display(),
                pair[0].index,
                pair[0].start,
                pair[0].end,
                pair[1].index,
                pair[1].start,
                pair[1].end
            )));
        }
    }
    for s in &shards {
        let expected = shard_range(total, s.index, count);
        if s.start != expected.start || s.end != expected.end {
            return Err(DurableError::Merge(format!(
                "{}: shard {}/{count} holds variants {}..{}, not all of {}..{}: it is incomplete (stopped by --target-ci?)",
                s.dir.display(),
                s.index,
                s.start,
                s.end,
                expected.start,
                expected.end
            )));
        }
    }
    let present: Vec<u64> = shards.iter().map(|s| s.index).collect();
    let missing: Vec<String> = (0..count)
        .filter(|k| !present.contains(k))
        .map(|k| format!("{k}/{count}"))
        .collect();
    if !missing.is_empty() {
        return Err(DurableError::Merge(format!("shards missing: {}", missing.join(", "))));
    }
    if !force {
        if let Ok(existing) = read_table(&out.join(parquet::SEGMENTS_FILE)) {
            if existing.metadata.get("grindmc.study_sha256") != Some(reference.0.as_str())
                || existing.metadata.get("grindmc.seed") != Some(reference.1.as_str())
            {
                return Err(DurableError::Conflict(format!(
                    "{}: holds results of another study or seed; use --force to replace them, or another output folder",
                    out.display()
                )));
            }
        }
    }
    std::fs::create_dir_all(out).map_err(|source| RunError::CreateDir {
        path: out.to_path_buf(),
        source,
    })?;
    let seconds: f64 = shards
        .iter()
        .filter_map(|s| s.meta.get("grindmc.integration_seconds")?.parse::<f64>().ok())
        .sum();
    let mut devices: Vec<String> = Vec::new();
    let mut backends: Vec<String> = Vec::new();
    for s in &shards {
        for (list, key) in [(&mut devices, "grindmc.device"), (&mut backends, "grindmc.backend")] {
            let v = s.meta.get(key).unwrap_or("?").to_string();
            if !list.contains(&v) {
                list.push(v);
            }
        }
    }
    let mut meta = RunMetadata {
        entries: first.meta.entries.clone(),
    };
    for (k, v) in [
        ("grindmc.variants", total.to_string()),
        ("grindmc.shard", "0/1".to_string()),
        ("grindmc.variant_start", "0".to_string()),
        ("grindmc.variant_end", total.to_string()),
        ("grindmc.backend", backends.join("+")),
        ("grindmc.device", devices.join("; ")),
        ("grindmc.integration_seconds", format!("{seconds:.6}")),
        ("grindmc.merged_shards", count.to_string()),
    ] {
        meta.entries.retain(|(key, _)| key != k);
        meta.entries.push((k.to_string(), v));
    }
    let variant_files: Vec<PathBuf> = shards.iter().map(|s| s.dir.join(parquet::VARIANTS_FILE)).collect();
    let sample_files: Vec<PathBuf> = shards.iter().map(|s| s.dir.join(parquet::SAMPLES_FILE)).collect();
    let path = first.path.clone();
    let stats = assemble(
        &path,
        first.samples_schema.clone(),
        out,
        &variant_files,
        &sample_files,
        &meta,
    )?;
    Ok(MergeReport {
        stats,
        path,
        variants: total,
        shards: shards.len(),
    })
}

/// Spearman sensitivity of every sampled input, per segment, from the final
/// files in `out`; writes `out/sensitivity.parquet`.
pub fn analyse_sensitivity(
    out: &Path,
    path: &parquet::PathSegments,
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
    let variants_path = out.join(parquet::VARIANTS_FILE);
    let mut failed = vec![false; variant_order.len()];
    let mut row = 0usize;
    let mut misaligned = false;
    for_each_row(&variants_path, |r| {
        if r.segment == 0 {
            misaligned |= variant_order.get(row) != Some(&r.variant);
            if let Some(f) = failed.get_mut(row) {
                *f = r.metrics.is_none();
            }
            row += 1;
        }
    })?;
    if misaligned || row != variant_order.len() {
        return Err(DurableError::Merge(format!(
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
    let mut all = Vec::new();
    for j in 0..path.names.len() {
        let (mut lost, mut loss_time, mut fn_min) = (Vec::new(), Vec::new(), Vec::new());
        for_each_row(&variants_path, |r| {
            if let (true, Some(m)) = (r.segment as usize == j, &r.metrics) {
                lost.push(m.lost as u8 as f64);
                loss_time.push(m.loss_time);
                fn_min.push(m.fn_min);
            }
        })?;
        all.extend(segment_sensitivity(
            j,
            &ranked_inputs,
            &[("lost", lost), ("loss_time", loss_time), ("fn_min", fn_min)],
        ));
    }
    write_sensitivity(out, path, &all)?;
    Ok(all)
}

fn write_sensitivity(
    out: &Path,
    path: &parquet::PathSegments,
    rows: &[crate::stats::sensitivity::Sensitivity],
) -> Result<(), DurableError> {
    use arrow_array::{ArrayRef, BooleanArray, Float64Array, StringArray, UInt32Array, UInt64Array};
    use arrow_schema::{DataType, Field, Schema};
    use std::sync::Arc;
    let schema = Arc::new(Schema::new(vec![
        Field::new("segment", DataType::UInt32, false),
        Field::new("segment_name", DataType::Utf8, false),
        Field::new("input", DataType::Utf8, false),
        Field::new("outcome", DataType::Utf8, false),
        Field::new("rho", DataType::Float64, true),
        Field::new("p_value", DataType::Float64, true),
        Field::new("significant", DataType::Boolean, false),
        Field::new("n", DataType::UInt64, false),
    ]));
    let columns: Vec<ArrayRef> = vec![
        Arc::new(rows.iter().map(|r| r.segment as u32).collect::<UInt32Array>()),
        Arc::new(
            rows.iter()
                .map(|r| Some(path.names[r.segment].as_str()))
                .collect::<StringArray>(),
        ),
        Arc::new(rows.iter().map(|r| Some(r.input.as_str())).collect::<StringArray>()),
        Arc::new(rows.iter().map(|r| Some(r.outcome)).collect::<StringArray>()),
        Arc::new(rows.iter().map(|r| r.rho).collect::<Float64Array>()),
        Arc::new(rows.iter().map(|r| r.p_value).collect::<Float64Array>()),
        Arc::new(BooleanArray::from(
            rows.iter().map(|r| r.significant).collect::<Vec<_>>(),
        )),
        Arc::new(rows.iter().map(|r| r.n).collect::<UInt64Array>()),
    ];
    let batch = RecordBatch::try_new(schema, columns).map_err(RunError::from)?;
    let meta = read_table(&out.join(parquet::SEGMENTS_FILE))
        .map(|t| t.metadata)
        .unwrap_or(RunMetadata { entries: Vec::new() });
    parquet::write_atomic(out, SENSITIVITY_FILE, &batch, &meta)?;
    Ok(())
}

/// Name of the sensitivity table in a result folder.
pub const SENSITIVITY_FILE: &str = "sensitivity.parquet";

/// The input with the largest significant |ρ| with `outcome` on each segment.
pub fn top_drivers<'a>(
    rows: &'a [crate::stats::sensitivity::Sensitivity],
    outcome: &str,
    segment: usize,
) -> Option<&'a crate::stats::sensitivity::Sensitivity> {
    rows.iter()
        .filter(|r| r.segment == segment && r.outcome == outcome && r.significant && r.rho.is_some())
        .max_by(|a, b| a.rho.unwrap_or(0.0).abs().total_cmp(&b.rho.unwrap_or(0.0).abs()))
}
