//! Durable, batched runs (the `grindmc run` path): conflict checks on the
//! output folder, the batch loop with resume, the `--target-ci` stop rule,
//! then the assembly of the final files.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;

use super::assemble::{assemble, publish, Assembled, Profile, ResultFiles, ShardIdentity, SurfaceFiles};
use super::folder::{check_results_folder, existing_results, lock_results_folder, ResultsIdentity};
use super::progress::{Progress, ProgressMode};
use super::DurableError;
use crate::engine::{Control, Engine, EngineError};
use crate::model::{SegmentMetrics, VariantOutcome};
use crate::numbers::count;
use crate::output::description::{results_revision_of, RunDescription, Shard, VariantRows, RESULTS_REVISION};
use crate::output::files::SEGMENTS_FILE;
use crate::output::metadata::RunMetadata;
use crate::output::path_segments::PathSegments;
use crate::output::samples::SamplesSchema;
use crate::output::store::{Manifest, Store};
use crate::output::variants::{read_rows, VariantRow};
use crate::sampling::Sample;
use crate::stats::sensitivity::Sensitivity;
use crate::stats::{PartStats, SegmentStats};
use crate::study::Study;

/// Options of a batched run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub seed: u64,
    /// Variants of the whole study (all shards); the most `--target-ci` may use.
    pub variants: u64,
    /// This run computes shard K of N.
    pub shard: Shard,
    pub batch_size: u64,
    pub target_ci: Option<f64>,
    /// `--until-decided`: stop once every target is decided (the sequential
    /// rule of [`crate::stats::verdict::sequential_z`]).
    pub until_decided: bool,
    pub design: crate::study::Design,
    /// Which variants' rows `variants.parquet` keeps (`--keep`).
    pub keep: VariantRows,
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
    /// `--until-decided`: every target passed or failed before `--variants`.
    Decided,
}

/// What a completed batched run reports.
pub struct RunReport {
    pub stats: Vec<SegmentStats>,
    /// The part: a variant is one part (part.parquet).
    pub part: PartStats,
    /// Spearman sensitivity of every sampled input (sensitivity.parquet).
    pub sensitivity: Vec<Sensitivity>,
    /// The devices that integrated the batches, in order of first use.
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
    /// The finished surface along the path (profile.parquet), with `[surface]`.
    pub profile: Option<Profile>,
}

/// The variant range of `shard` over `variants` variants: contiguous,
/// disjoint, and covering `0..variants` over all shards.
pub fn shard_range(variants: u64, shard: Shard) -> std::ops::Range<u64> {
    let bound = |i: u64| ((variants as u128 * i as u128) / shard.count as u128) as u64;
    bound(shard.index)..bound(shard.index + 1)
}

/// Counts kept across batches: enough for `--target-ci` and the failure
/// summary without holding any batch in memory.
struct RunningCounts {
    ok: Vec<u64>,
    lost: Vec<u64>,
    over: Vec<u64>,
    under: Vec<u64>,
    windows: Vec<crate::stats::ForceWindow>,
    /// The part, for `--until-decided`'s scrap target.
    part: crate::stats::PartColumns,
    /// Rows out of order for the part count (a damaged batch): the part is
    /// then not judged before the final assembly, which reports it.
    part_broken: bool,
    failures: BTreeMap<(String, String), u64>,
}

impl RunningCounts {
    fn new(study: &Study) -> Self {
        let n_seg = study.segments.len();
        let path = PathSegments::of(study);
        RunningCounts {
            ok: vec![0; n_seg],
            lost: vec![0; n_seg],
            over: vec![0; n_seg],
            under: vec![0; n_seg],
            windows: path.windows(),
            part: crate::stats::PartColumns::new(path.part_rules()),
            part_broken: false,
            failures: BTreeMap::new(),
        }
    }

    /// True when every target of the study is decided on its Wilson
    /// interval at `z` (and the study has a target).
    fn all_decided(&self, study: &Study, z: f64) -> bool {
        use crate::stats::verdict::{judge_counts, Verdict};
        let decided =
            |k: u64, n: u64, target: f64| judge_counts(k, n, target, z).is_some_and(|v| v != Verdict::Undecided);
        let mut any = false;
        for (j, seg) in study.segments.iter().enumerate() {
            let t = &seg.targets;
            for (target, k) in [
                (t.p_loss, self.lost[j]),
                (t.p_over, self.over[j]),
                (t.p_under, self.under[j]),
            ] {
                if let Some(target) = target {
                    any = true;
                    if !decided(k, self.ok[j], target) {
                        return false;
                    }
                }
            }
        }
        let part_targets = [
            (study.part_scrap_target, self.part.scrap_count()),
            (study.part_band_target, self.part.band_count()),
        ];
        for (target, (k, n)) in part_targets {
            if let Some(target) = target {
                any = true;
                if self.part_broken || !decided(k, n, target) {
                    return false;
                }
            }
        }
        any
    }

    /// Counts rows read back from a batch file (by segment, then variant).
    fn add_rows(&mut self, study: &Study, rows: &[VariantRow]) {
        // The part counts a variant over all its segments: in variant order.
        let mut by_variant: Vec<&VariantRow> = rows.iter().collect();
        by_variant.sort_by_key(|r| (r.variant, r.segment));
        let times = study.segment_times();
        for row in by_variant {
            let failure = row.failure.as_ref().map(|(reason, time)| (reason.as_str(), *time));
            self.count_row(
                study,
                &times,
                row.variant,
                row.segment as usize,
                row.metrics.as_ref(),
                failure,
            );
        }
    }

    /// Counts a batch just integrated from its outcomes (in variant order),
    /// as [`RunningCounts::add_rows`] counts the rows its file holds.
    fn add_outcomes(&mut self, study: &Study, outcomes: &[VariantOutcome]) {
        let times = study.segment_times();
        for o in outcomes {
            let failure = o.failure.map(|f| (f.reason(), f.time()));
            for j in 0..study.segments.len() {
                let metrics = if failure.is_some() { None } else { o.segments.get(j) };
                self.count_row(study, &times, o.index, j, metrics, failure);
            }
        }
    }

    /// Counts one variant's row on segment `j`; the rows of each variant
    /// come in segment order, variants in ascending order.
    fn count_row(
        &mut self,
        study: &Study,
        times: &[f64],
        variant: u64,
        j: usize,
        metrics: Option<&SegmentMetrics>,
        failure: Option<(&str, f64)>,
    ) {
        if !self.part_broken {
            self.part_broken = self.part.push_row(variant, j, metrics).is_err();
        }
        match (metrics, failure) {
            (Some(m), _) => {
                self.ok[j] += 1;
                self.lost[j] += m.lost as u64;
                self.over[j] += self.windows[j].over(m.fn_max) as u64;
                self.under[j] += self.windows[j].under(m.fn_min) as u64;
            }
            (None, Some((reason, time))) if j == 0 => {
                // Count a failure once, in the segment (or warm-up) where it happened.
                let place = if time <= 0.0 {
                    "warm-up".to_string()
                } else {
                    let k = times
                        .iter()
                        .rposition(|t| *t < time)
                        .unwrap_or(0)
                        .min(study.segments.len() - 1);
                    study.segments[k].name.clone()
                };
                *self.failures.entry((place, reason.to_string())).or_insert(0) += 1;
            }
            _ => {}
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

/// Checks that `out` holds neither an unfinished run of another
/// configuration nor results of another study or seed (unless `force`).
fn check_conflicts(out: &Path, manifest: &Manifest, keep: VariantRows, force: bool) -> Result<(), DurableError> {
    if force {
        return Ok(());
    }
    let unfinished = Store::existing_manifest(out).map_err(|(dir, why)| DurableError::Conflict { dir, why })?;
    if let Some(existing) = &unfinished {
        let diff = existing.differences(manifest);
        if !diff.is_empty() {
            return Err(DurableError::Conflict {
                dir: out.to_path_buf(),
                why: format!(
                    "holds an unfinished run of another configuration ({}); use --force to discard it, or another --out",
                    diff.join("; ")
                ),
            });
        }
    }
    let identity = ResultsIdentity {
        study_name: &manifest.study_name,
        study_sha256: &manifest.study_sha256,
        content_sha256: manifest.study_content_sha256.as_deref(),
        seed: manifest.seed,
    };
    check_results_folder(out, SEGMENTS_FILE, identity)?;
    if unfinished.is_some() {
        // Resuming this run: the results there are replaced when it ends.
        return Ok(());
    }
    let Ok(Some(finished)) = existing_results(out, SEGMENTS_FILE) else {
        return Ok(());
    };
    let diff = finished_differences(&finished, manifest, keep);
    if diff.is_empty() {
        return match verify_finished(out) {
            Ok(()) => Err(DurableError::AlreadyComplete(Box::new(finished))),
            Err(e) => Err(DurableError::Conflict {
                dir: out.to_path_buf(),
                why: format!("holds this run's finished results, but they do not verify ({e}); use --force to compute them again"),
            }),
        };
    }
    Err(DurableError::Conflict {
        dir: out.to_path_buf(),
        why: format!(
            "holds the finished results of another run of this study ({}); use --force to replace them, or another --out",
            diff.join("; ")
        ),
    })
}

/// Checks the finished results in `out` against their manifest: "already
/// complete" is said, and their tables shown, only of results that are
/// whole (a truncated or altered file is not this run's answer).
fn verify_finished(out: &Path) -> Result<(), crate::output::checksums::VerifyError> {
    use crate::output::files::{PART_FILE, PROFILE_FILE, SENSITIVITY_FILE};
    let mut required = vec![SEGMENTS_FILE, PART_FILE, SENSITIVITY_FILE];
    if out.join(PROFILE_FILE).exists() {
        // read_finished shows it: the manifest must vouch for it.
        required.push(PROFILE_FILE);
    }
    crate::output::checksums::verify_results(out, &required)
}

/// What differs between finished results and the run `manifest` would
/// make (empty: the same run). What a run's results depend on: the study's
/// content and seed (checked before), the variant range of the whole study,
/// the shard, the sampling design, the time step, the rows kept
/// (`--keep`) and the results revision of the grindmc that made them (a
/// newer one may compute other values); a stop rule may have
/// ended the run before its range's end. The engine and batch size are not
/// compared: the results do not depend on them beyond rounding.
fn finished_differences(d: &RunDescription, manifest: &Manifest, keep: VariantRows) -> Vec<String> {
    let mut diff = Vec::new();
    let mut cmp = |what: &str, there: String, now: String| {
        if there != now {
            diff.push(format!("{what} {there} (there) vs {now} (now)"));
        }
    };
    let or_none = |x: Option<String>| x.unwrap_or_else(|| "(not recorded)".into());
    cmp(
        "variants",
        or_none(d.study_variants.map(|n| n.to_string())),
        manifest.variants.to_string(),
    );
    let shard = Shard {
        index: manifest.shard_index,
        count: manifest.shard_count,
    };
    cmp("shard", or_none(d.shard.map(|s| s.to_string())), shard.to_string());
    cmp("sampling", or_none(d.sampling.clone()), manifest.sampling.clone());
    cmp(
        "results revision",
        results_revision_of(d.results_revision).to_string(),
        results_revision_of(manifest.results_revision).to_string(),
    );
    cmp(
        "--keep",
        d.variant_rows.unwrap_or_default().name().to_string(),
        keep.name().to_string(),
    );
    if let Some(dt) = manifest.time_step_s {
        cmp("time step", format!("{:e} s", d.time_step_s), format!("{dt:e} s"));
    }
    let stop_rule = manifest.target_ci.is_some() || manifest.until_decided;
    let range_ok = d.variant_range.is_some_and(|(start, end)| {
        start == manifest.range_start && (end == manifest.range_end || (stop_rule && end < manifest.range_end))
    });
    if !range_ok {
        let there = d.variant_range.map(|(a, b)| format!("{a}..{b}"));
        cmp(
            "variant range",
            or_none(there),
            format!("{}..{}", manifest.range_start, manifest.range_end),
        );
    }
    if let Some(n) = d.merged_shards {
        diff.push(format!("merged results of {n} shards (there) vs one run (now)"));
    }
    diff
}

/// The working folder's manifest: what makes a batch file reusable.
fn manifest_for(study: &Study, opts: &RunOptions) -> Manifest {
    let range = shard_range(opts.variants, opts.shard);
    Manifest {
        grindmc_version: env!("CARGO_PKG_VERSION").to_string(),
        results_revision: Some(RESULTS_REVISION),
        study_name: study.name.clone(),
        study_sha256: study.hash.clone(),
        study_content_sha256: Some(study.content_hash.clone()),
        seed: opts.seed,
        variants: opts.variants,
        range_start: range.start,
        range_end: range.end,
        shard_index: opts.shard.index,
        shard_count: opts.shard.count,
        batch_size: opts.batch_size.max(1),
        target_ci: opts.target_ci,
        until_decided: opts.until_decided,
        sampling: opts.design.name().to_string(),
        time_step_s: Some(study.solver.time_step),
    }
}

/// The description of the run that integrated a batch.
struct Batch {
    description: RunDescription,
    resumed: bool,
}

/// What the running counts read of a batch: the rows of its file (a
/// resumed batch), or the outcomes just integrated.
enum BatchRows<'a> {
    Read(&'a [VariantRow]),
    Integrated(&'a [VariantOutcome]),
}

/// Batch `b`'s file on disk, if it is readable and described; `b` is one of
/// the batches [`complete_batches`] found (checksums verified, this run's).
fn resume_batch(store: &Store, b: u64) -> Option<(Batch, Vec<VariantRow>)> {
    let (meta, rows) = read_rows(&store.variants_path(b)).ok()?;
    let description = RunDescription::from_metadata(&meta).ok()?;
    let batch = Batch {
        description,
        resumed: true,
    };
    Some((batch, rows))
}

/// What differs between batch `b` on disk (the descriptions in both its
/// files' footers) and batch `b` of this run; `None` when a footer cannot
/// be read. Its checksums say the files are whole, not whose they are.
fn foreign_batch(store: &Store, study: &Study, b: u64) -> Option<Vec<String>> {
    let variants = RunDescription::read(&store.variants_path(b)).ok()?;
    let samples = RunDescription::read(&store.samples_path(b)).ok()?;
    let mut diff = batch_differences(&variants, study, &store.manifest, b);
    for d in batch_differences(&samples, study, &store.manifest, b) {
        if !diff.contains(&d) {
            diff.push(d);
        }
    }
    Some(diff)
}

/// What differs between the run that integrated a batch (its file's
/// description) and batch `b` of the run `manifest` describes: the study's
/// content, seed, results revision, time step, sampling design and the
/// batch's variant range, the whole identity a shard is checked against at
/// merge. Empty: the batch is this run's.
fn batch_differences(d: &RunDescription, study: &Study, manifest: &Manifest, b: u64) -> Vec<String> {
    let mut diff = Vec::new();
    let mut cmp = |what: &str, there: String, now: String| {
        if there != now {
            diff.push(format!("{what} {there} (batch) vs {now} (run)"));
        }
    };
    let identity = ResultsIdentity::of(study, manifest.seed);
    if !identity.matches(d) {
        cmp(
            "study and seed",
            d.identity(),
            format!("{} with seed {}", study.name, manifest.seed),
        );
    }
    cmp(
        "results revision",
        results_revision_of(d.results_revision).to_string(),
        RESULTS_REVISION.to_string(),
    );
    let step = manifest.time_step_s.unwrap_or(study.solver.time_step);
    cmp("time step", format!("{:e} s", d.time_step_s), format!("{step:e} s"));
    let or_none = |x: Option<String>| x.unwrap_or_else(|| "(not recorded)".into());
    cmp("sampling", or_none(d.sampling.clone()), manifest.sampling.clone());
    let range = manifest.batch_range(b);
    cmp(
        "variant range",
        or_none(d.variant_range.map(|(a, z)| format!("{a}..{z}"))),
        format!("{}..{}", range.start, range.end),
    );
    diff
}

/// What the batch loop needs besides the batch index.
struct BatchContext<'a> {
    study: &'a Study,
    engine: &'a dyn Engine,
    store: &'a Store,
    sampler: crate::sampling::Sampler<'a>,
    progress: &'a Progress,
}

impl BatchContext<'_> {
    /// Samples and integrates batch `b`: its rows for the running counts,
    /// and the write that makes it durable (done by the writer thread while
    /// the next batch integrates).
    fn integrate(&self, b: u64) -> Result<(Batch, BatchWrite), DurableError> {
        let manifest = &self.store.manifest;
        let range = manifest.batch_range(b);
        let interrupted = || DurableError::Interrupted {
            done: range.start - manifest.range_start,
            total: manifest.range_end - manifest.range_start,
        };
        if crate::interrupt::requested() {
            return Err(interrupted());
        }
        let sampler = self.sampler;
        let samples: Vec<Sample> = range.clone().into_par_iter().map(|i| sampler.sample(i)).collect();
        let started = Instant::now();
        let control = Control {
            progress: &|m| self.progress.add(m),
            stop: crate::interrupt::flag(),
        };
        let outcomes = self
            .engine
            .integrate(self.study, &samples, control)
            .map_err(|e| match e {
                EngineError::Interrupted => interrupted(),
                e => DurableError::from(e),
            })?;
        let info = self.engine.info();
        let mut description = RunDescription::new(
            self.study,
            self.sampler.seed,
            range.end - range.start,
            &info.backend,
            &info.device,
            started.elapsed().as_secs_f64(),
        );
        // What a resume checks the batch against (batch_differences).
        description.sampling = Some(manifest.sampling.clone());
        description.variant_range = Some((range.start, range.end));
        let write = BatchWrite {
            b,
            meta: description.to_metadata(),
            outcomes,
            samples,
        };
        let batch = Batch {
            description,
            resumed: false,
        };
        Ok((batch, write))
    }
}

/// A batch integrated but not yet on disk.
struct BatchWrite {
    b: u64,
    meta: RunMetadata,
    outcomes: Vec<crate::model::VariantOutcome>,
    samples: Vec<Sample>,
}

impl BatchWrite {
    /// Writes the batch's two files and then its checksums (which mark it complete).
    fn write(self, study: &Study, store: &Store) -> Result<(), DurableError> {
        store.write_batch(self.b, study, &self.outcomes, &self.samples, &self.meta)?;
        Ok(())
    }
}

/// What the batch loop gathers from every batch, resumed or new.
struct Tally {
    counts: RunningCounts,
    seconds: f64,
    /// (backend, device) in order of first use.
    devices: Vec<(String, String)>,
    resumed: u64,
    batches: u64,
}

impl Tally {
    fn add(&mut self, study: &Study, batch: &Batch, rows: BatchRows<'_>) {
        self.seconds += batch.description.integration_seconds;
        let device = (batch.description.backend.clone(), batch.description.device.clone());
        if !self.devices.contains(&device) {
            self.devices.push(device);
        }
        match rows {
            BatchRows::Read(rows) => self.counts.add_rows(study, rows),
            BatchRows::Integrated(outcomes) => self.counts.add_outcomes(study, outcomes),
        }
        self.resumed += batch.resumed as u64;
        self.batches += 1;
    }

    fn backend(&self) -> String {
        self.devices.iter().map(|d| d.0.clone()).collect::<Vec<_>>().join("+")
    }

    fn device(&self) -> String {
        self.devices
            .iter()
            .map(|d| d.1.clone())
            .collect::<Vec<_>>()
            .join("; then ")
    }
}

/// Integrates (or reads back) the batches in order, hands each new one to
/// the writer, and applies the stop rules after each.
fn batch_loop(
    context: &BatchContext<'_>,
    complete: &BTreeSet<u64>,
    opts: &RunOptions,
    tally: &mut Tally,
    writer: &std::sync::mpsc::SyncSender<BatchWrite>,
) -> Result<StopReason, DurableError> {
    let (study, store) = (context.study, context.store);
    let manifest = &store.manifest;
    // --until-decided's widened interval, for as many looks as batches.
    let sequential_z = crate::stats::verdict::sequential_z(manifest.batch_count());
    for b in 0..manifest.batch_count() {
        match complete.contains(&b).then(|| resume_batch(store, b)).flatten() {
            Some((batch, rows)) => tally.add(study, &batch, BatchRows::Read(&rows)),
            None => {
                let (batch, write) = context.integrate(b)?;
                tally.add(study, &batch, BatchRows::Integrated(&write.outcomes));
                // A closed queue means the writer stopped on an error, which the caller reports.
                if writer.send(write).is_err() {
                    return Ok(StopReason::AllVariants);
                }
            }
        }
        let more_to_come = tally.batches < manifest.batch_count();
        if opts
            .target_ci
            .is_some_and(|w| more_to_come && tally.counts.target_met(study, w))
        {
            return Ok(StopReason::TargetReached);
        }
        if opts.until_decided && more_to_come && tally.counts.all_decided(study, sequential_z) {
            return Ok(StopReason::Decided);
        }
    }
    Ok(StopReason::AllVariants)
}

/// Which batches are complete on disk (their checksums verified once,
/// here) and integrated by this run, and the variants they hold: a resumed
/// run's done work. Only the batches whose checksum files are in the
/// working folder are looked at (not every batch of the range: a run of
/// 1e12 variants starts at once). A batch of another run (copied in, or
/// left by an older grindmc) is said on stderr and integrated again, its
/// files replaced.
fn complete_batches(store: &Store, study: &Study, say: bool) -> (BTreeSet<u64>, u64) {
    let manifest = &store.manifest;
    let this_runs = |b: u64| match foreign_batch(store, study, b) {
        Some(diff) if diff.is_empty() => true,
        Some(diff) => {
            if say {
                eprintln!(
                    "{}: batch {b} is not this run's ({}): integrating it again",
                    store.dir.display(),
                    diff.join("; ")
                );
            }
            false
        }
        None => false,
    };
    let complete: BTreeSet<u64> = store
        .batches_on_disk()
        .into_iter()
        .filter(|&b| b < manifest.batch_count())
        .filter(|&b| !crate::interrupt::requested() && store.is_complete(b, study.surface.is_some()) && this_runs(b))
        .collect();
    let variants = complete
        .iter()
        .map(|&b| {
            let r = manifest.batch_range(b);
            r.end - r.start
        })
        .sum();
    (complete, variants)
}

/// Runs a study in durable batches into `out`, resuming completed batches.
pub fn run_durable(
    study: &Study,
    engine: &dyn Engine,
    out: &Path,
    opts: &RunOptions,
) -> Result<RunReport, DurableError> {
    let manifest = manifest_for(study, opts);
    let _lock = lock_results_folder(out)?;
    check_conflicts(out, &manifest, opts.keep, opts.force)?;
    let store = Store::open(out, manifest)?;
    let manifest = &store.manifest;
    let total = manifest.range_end - manifest.range_start;
    let progress = Progress::new(opts.progress, &study.name, total);
    let (complete, on_disk) = complete_batches(&store, study, opts.progress != ProgressMode::Hidden);
    if on_disk > 0 {
        if opts.progress != ProgressMode::Hidden {
            eprintln!(
                "{}: resuming: {} of {} variants done",
                study.name,
                count(on_disk),
                count(total)
            );
        }
        progress.resume(on_disk);
    }
    let context = BatchContext {
        study,
        engine,
        store: &store,
        sampler: crate::sampling::Sampler {
            study,
            seed: opts.seed,
            design: opts.design,
            variants: opts.variants,
        },
        progress: &progress,
    };
    let mut tally = Tally {
        counts: RunningCounts::new(study),
        seconds: 0.0,
        devices: Vec::new(),
        resumed: 0,
        batches: 0,
    };
    // The batch loop and, beside it, the writer of the batches it
    // integrated: batch k is encoded, written and checksummed while batch
    // k + 1 integrates. The writer finishes every batch it was handed
    // before the loop's result counts (an interrupted run keeps them all).
    let stop = std::thread::scope(|scope| {
        let (handoff, queue) = std::sync::mpsc::sync_channel::<BatchWrite>(1);
        let store = &store;
        let writer = scope.spawn(move || queue.into_iter().try_for_each(|job| job.write(study, store)));
        let looped = batch_loop(&context, &complete, opts, &mut tally, &handoff);
        drop(handoff);
        let written = writer.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        written.and(looped)
    })
    .inspect_err(|_| progress.finish())?;
    progress.finish();
    let done = manifest.batch_range(tally.batches.saturating_sub(1)).end - manifest.range_start;
    if tally.devices.is_empty() {
        // An empty range (a shard of more shards than variants): no batch,
        // so the description names the engine that had nothing to do.
        let info = engine.info();
        tally.devices.push((info.backend, info.device));
    }
    let device = tally.device();
    let mut description = RunDescription::new(study, opts.seed, done, &tally.backend(), &device, tally.seconds);
    description.sampling = Some(opts.design.name().into());
    description.shard = Some(opts.shard);
    description.variant_range = Some((manifest.range_start, manifest.range_start + done));
    description.study_variants = Some(opts.variants);
    description.variant_rows = Some(opts.keep);
    let variant_files: Vec<PathBuf> = (0..tally.batches).map(|b| store.variants_path(b)).collect();
    let sample_files: Vec<PathBuf> = (0..tally.batches).map(|b| store.samples_path(b)).collect();
    let station_files: Vec<PathBuf> = (0..tally.batches).map(|b| store.stations_path(b)).collect();
    let path = PathSegments::of(study);
    // A shard that keeps only flagged rows (or none) leaves what a merge
    // needs of the rows it does not keep.
    let leaves_summary = opts.shard != Shard::WHOLE && opts.keep != VariantRows::All;
    let shard = leaves_summary.then(|| ShardIdentity {
        study_sha256: &description.study_sha256,
        variant_range: description.variant_range.unwrap_or_default(),
    });
    let Assembled {
        stats,
        part,
        sensitivity,
        profile,
    } = assemble(
        &path,
        &ResultFiles {
            variants: &variant_files,
            samples: &sample_files,
            samples_schema: SamplesSchema::of(study),
            machine: &study.machine,
            surface: SurfaceFiles::of(study, &station_files),
            summarised: None,
        },
        out,
        &description.to_metadata(),
        opts.keep,
        shard,
    )?;
    publish(out)?;
    // The batches go only once every final file and the manifest are durable.
    store.finish()?;
    Ok(RunReport {
        stats,
        part,
        sensitivity,
        device,
        variants_done: done,
        batches_resumed: tally.resumed,
        seconds: tally.seconds,
        stop,
        failures: tally.counts.failures,
        profile,
    })
}

/// The finished results in a folder, as a run's tables show them: read
/// back through `output` (the path's targets from `segments.parquet`, the
/// part's from `part.parquet`).
pub struct FinishedResults {
    pub path: PathSegments,
    pub stats: Vec<crate::stats::SegmentStats>,
    pub part: crate::stats::PartStats,
    pub sensitivity: Vec<Sensitivity>,
    /// `profile.parquet`, where the run had `[surface]`.
    pub profile: Option<Profile>,
}

/// Reads the finished results in `out` (for a re-run that finds them
/// complete: it shows and judges them as the first run did).
pub fn read_finished(out: &Path) -> Result<FinishedResults, DurableError> {
    use crate::output::files::{PART_FILE, SENSITIVITY_FILE};
    let segments = crate::output::segments::read_segments(&out.join(SEGMENTS_FILE))?;
    let (part, targets) = crate::output::part::read_part(&out.join(PART_FILE))?;
    let sensitivity = crate::output::sensitivity::read_sensitivity(&out.join(SENSITIVITY_FILE))?;
    let mut path = segments.path;
    (path.part_scrap_target, path.part_band_target) = (targets.scrap, targets.band);
    let profile_file = out.join(crate::output::files::PROFILE_FILE);
    let profile = match profile_file.is_file() {
        true => Some(crate::output::profile::read_profile(&profile_file)?.profile),
        false => None,
    };
    Ok(FinishedResults {
        path,
        stats: segments.stats,
        part,
        sensitivity,
        profile,
    })
}
