//! The final result files from per-batch (or per-shard) files: the part's
//! counts from the rows in variant order, `variants.parquet` copied segment
//! by segment, and each segment's exact statistics and sensitivity from one
//! read of its row groups.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::sensitivity::{with_part_sensitivity, SampledInputs, SegmentOutcomes, SegmentSensitivity};
use super::DurableError;
use crate::output::checksums::{forget_in_manifest, record_in_manifest};
use crate::output::description::VariantRows;
use crate::output::files::{RESULT_FILES, SHARD_FILES, SURFACE_FILES, VARIANTS_FILE};
use crate::output::metadata::RunMetadata;
use crate::output::part::write_part;
use crate::output::path_segments::PathSegments;
pub use crate::output::profile::Profile;
use crate::output::profile::{
    for_each_station_error, read_station_columns, write_profile, write_stations, StationPlaces,
};
use crate::output::samples::{self, SampleCursor, SamplesSchema};
use crate::output::segments::write_segments;
use crate::output::sensitivity::write_sensitivity;
use crate::output::shard_summary::{ShardSummary, SHARD_SUMMARY_FORMAT};
use crate::output::variants::{
    for_each_segment_row, rows_in_variant_order, write_first_variants, write_variants, Footers,
};
use crate::output::OutputError;
use crate::stats::profile::{station_statistics, station_statistics_streamed, StationStats, StationSummary};
use crate::stats::sensitivity::{RankedInput, Sensitivity};
use crate::stats::{PartColumns, PartCounts, PartStats, SegmentRule, SegmentStats, SegmentSummary};
use crate::study::MachineSpec;

/// Each variant's Preston rate Kp·v_belt (`removal` is it times `impulse`,
/// docs/model.md §9), for the rows of one variants file in variant order:
/// from the study where neither factor is sampled, else from the matching
/// samples file's columns of the sampled factors, read alongside the rows.
struct RemovalRates<'a> {
    machine: &'a MachineSpec,
    /// A sample whose rate inputs are those of the current variant (the
    /// other inputs are not read: NaN).
    sample: Vec<f64>,
    inputs: Vec<usize>,
    samples: Option<SampleCursor>,
}

impl<'a> RemovalRates<'a> {
    fn open(
        machine: &'a MachineSpec,
        samples_schema: &SamplesSchema,
        samples_file: &Path,
    ) -> Result<Self, OutputError> {
        let inputs = machine.removal_rate_inputs();
        let names = samples_schema.input_names();
        let n_inputs = names.len();
        let samples = match inputs.is_empty() {
            true => None,
            false => {
                let keys = inputs
                    .iter()
                    .map(|&i| {
                        names.get(i).map(String::as_str).ok_or_else(|| OutputError::Invalid {
                            path: samples_file.to_path_buf(),
                            message: format!(
                                "the study's removal rate reads input {i}, but the file has {n_inputs} inputs"
                            ),
                        })
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                Some(SampleCursor::open(samples_file, &keys)?)
            }
        };
        Ok(RemovalRates {
            machine,
            sample: vec![f64::NAN; n_inputs],
            inputs,
            samples,
        })
    }

    fn of(&mut self, variant: u64) -> Result<Option<f64>, OutputError> {
        if let Some(cursor) = &mut self.samples {
            cursor.fill(variant, &mut self.sample, &self.inputs)?;
        }
        Ok(self.machine.removal_rate(&self.sample))
    }
}

/// The quantile columns' memory budget per segment, in values:
/// `GRINDMC_QUANTILE_BUDGET` if set (docs/overnight.md), else
/// [`crate::stats::QUANTILE_BUDGET`].
fn quantile_budget() -> usize {
    count_from_env("GRINDMC_QUANTILE_BUDGET", crate::stats::QUANTILE_BUDGET)
}

/// How many of the first variants the sensitivity is estimated from:
/// `GRINDMC_SENSITIVITY_VARIANTS` if set (docs/overnight.md),
/// else [`crate::stats::sensitivity::SENSITIVITY_VARIANTS`].
pub(crate) fn sensitivity_variants() -> usize {
    count_from_env(
        "GRINDMC_SENSITIVITY_VARIANTS",
        crate::stats::sensitivity::SENSITIVITY_VARIANTS,
    )
}

/// A positive count from the environment variable `name`, else `default`.
fn count_from_env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .filter(|n| *n > 0)
        .unwrap_or(default)
}

/// What the part pass finds over every file, in variant order.
struct PartScan {
    part: PartStats,
    /// The counts behind `part`, for a shard's summary.
    counts: PartCounts,
    /// The variants with a flagged row (only for `--keep flagged`), ascending.
    flagged: Vec<u64>,
    /// The first variants (the sensitivity's), and whether each failed.
    variants: Vec<u64>,
    failed: Vec<bool>,
}

/// Files scanned at once by the part pass: their per-file findings are
/// combined, in file order, before the next files are read, so that what
/// the pass holds is bounded by these files and the sensitivity's variants.
const PART_SCAN_FILES: usize = 16;

/// The part's counts, the flagged variants and which of the first
/// `sensitivity_variants` variants failed: [`PART_SCAN_FILES`] files at a
/// time in parallel (rows in variant order), combined in file order.
fn scan_parts(
    out: &Path,
    variant_files: &[PathBuf],
    n_seg: usize,
    rules: &[SegmentRule],
    keep: VariantRows,
    sensitivity_variants: usize,
) -> Result<PartScan, DurableError> {
    struct FileScan {
        part: PartColumns,
        flagged: Vec<u64>,
        variants: Vec<u64>,
        failed: Vec<bool>,
    }
    let scan_file = |file: &PathBuf, wanted: usize| -> Result<FileScan, DurableError> {
        let mut scan = FileScan {
            part: PartColumns::new(rules.to_vec()),
            flagged: Vec::new(),
            variants: Vec::new(),
            failed: Vec::new(),
        };
        rows_in_variant_order(
            file,
            n_seg,
            |row| {
                let j = row.segment as usize;
                if j == 0 && scan.variants.len() < wanted {
                    scan.variants.push(row.variant);
                    scan.failed.push(row.metrics.is_none());
                }
                if keep == VariantRows::Flagged
                    && scan.flagged.last() != Some(&row.variant)
                    && rules.get(j).is_some_and(|r| r.flags(row.metrics.as_ref()))
                {
                    scan.flagged.push(row.variant);
                }
                scan.part.push_row(row.variant, j, row.metrics.as_ref())
            },
            corrupt,
        )?;
        Ok(scan)
    };
    let mut part = PartColumns::new(rules.to_vec());
    let (mut flagged, mut variants, mut failed) = (Vec::new(), Vec::new(), Vec::<bool>::new());
    for files in variant_files.chunks(PART_SCAN_FILES) {
        stop_point()?;
        let wanted = sensitivity_variants - variants.len();
        let per_file: Vec<FileScan> = files
            .par_iter()
            .map(|file| scan_file(file, wanted))
            .collect::<Result<_, DurableError>>()?;
        for (scan, file) in per_file.into_iter().zip(files) {
            part = part.combine(scan.part).map_err(|e| corrupt(file, &e))?;
            flagged.extend(scan.flagged);
            let wanted = sensitivity_variants - variants.len();
            variants.extend(scan.variants.into_iter().take(wanted));
            failed.extend(scan.failed.into_iter().take(wanted));
        }
    }
    flagged.sort_unstable();
    flagged.dedup();
    let last = |e: String| corrupt(variant_files.last().map_or(out, PathBuf::as_path), &e);
    let counts = part.clone().counts().map_err(last)?;
    let part = part.statistics().map_err(last)?;
    Ok(PartScan {
        part,
        counts,
        flagged,
        variants,
        failed,
    })
}

/// Writes `samples.parquet` from the per-batch (or per-shard) sample files,
/// keeping their inputs for the sensitivity.
fn write_samples(
    out: &Path,
    schema: &SamplesSchema,
    meta: &RunMetadata,
    sample_files: &[PathBuf],
    sensitivity_variants: usize,
) -> Result<SampledInputs, DurableError> {
    let mut inputs = SampledInputs::new(schema, sensitivity_variants);
    samples::write_samples(out, schema, meta, sample_files, |columns| inputs.push(columns))?;
    Ok(inputs)
}

/// Segment `j`'s exact statistics and sensitivity, from its rows in every
/// file (one decode; past the quantile budget, further passes over them),
/// and where `summarise` is set what a shard keeps of it for a merge.
fn analyse_segment(
    path: &PathSegments,
    j: usize,
    rule: SegmentRule,
    read: &SegmentReads<'_>,
    inputs: &[RankedInput],
    sensitivity_variants: usize,
    out: &Path,
) -> Result<AnalysedSegment, OutputError> {
    let (files, footers) = (read.files, read.footers);
    let mut columns = crate::stats::SegmentColumns::new(path.window(j), quantile_budget()).with_band(path.band[j]);
    let mut outcomes = SegmentOutcomes::new(rule, sensitivity_variants);
    let duration = path.durations[j];
    for (k, (file, samples_file)) in files.variants.iter().zip(files.samples).enumerate() {
        let mut rates = RemovalRates::open(files.machine, &files.samples_schema, samples_file)?;
        for_each_segment_row(footers.get(k), file, j, |row| {
            let metrics = match row.metrics {
                Some(m) => Some(m.with_derived_from_impulse(duration, rates.of(row.variant)?)),
                None => None,
            };
            columns.push(metrics.as_ref());
            outcomes.push(metrics.as_ref());
            Ok(())
        })?;
    }
    // Past the quantile budget: the quantiles' columns (`lost`, `fn_min`,
    // `fn_max`) again, as stored.
    let mut reread = |visit: &mut dyn FnMut(&crate::model::SegmentMetrics)| {
        files.variants.iter().enumerate().try_for_each(|(k, file)| {
            for_each_segment_row(footers.get(k), file, j, |row| {
                if let Some(m) = &row.metrics {
                    visit(m);
                }
                Ok(())
            })
            .map_err(|e| e.to_string())
        })
    };
    let invalid = |message| OutputError::Invalid {
        path: out.join(VARIANTS_FILE),
        message,
    };
    let summary = match read.summarise {
        true => Some(columns.summary(&mut reread).map_err(invalid)?),
        false => None,
    };
    let stats = columns.statistics(&mut reread).map_err(invalid)?;
    Ok(AnalysedSegment {
        stats,
        sensitivity: outcomes.analyse(j, inputs),
        summary,
    })
}

/// One segment's statistics, sensitivity and (for a shard's summary) what
/// a merge needs of it.
struct AnalysedSegment {
    stats: SegmentStats,
    sensitivity: SegmentSensitivity,
    summary: Option<SegmentSummary>,
}

/// The final files from per-batch (or per-shard) files: the part's
/// statistics in one pass over them in variant order; `samples.parquet`,
/// whose inputs the sensitivity keeps; then `variants.parquet` (`keep`
/// chooses the variants whose rows are written) beside the segments' exact
/// statistics and sensitivity (over all variants), which read each
/// segment's row groups once, segments in parallel. From shards'
/// summaries ([`ResultFiles::summarised`]) the statistics are merged from
/// them instead. With `shard`, the summary a merge needs is written too
/// (a shard that keeps only flagged rows or none).
pub(crate) fn assemble(
    path: &PathSegments,
    files: &ResultFiles<'_>,
    out: &Path,
    meta: &RunMetadata,
    keep: VariantRows,
    shard: Option<ShardIdentity<'_>>,
) -> Result<Assembled, DurableError> {
    let (variant_files, sample_files) = (files.variants, files.samples);
    stop_point()?;
    // The files are about to be replaced: the manifest must not vouch for them.
    forget_in_manifest(out, &RESULT_FILES)?;
    forget_in_manifest(out, &SURFACE_FILES)?;
    forget_in_manifest(out, &SHARD_FILES)?;
    for name in SURFACE_FILES.into_iter().chain(SHARD_FILES) {
        // Another study's, where this one has no [surface] (or keeps no
        // stations), or a shard's, where this run leaves no summary.
        let _ = std::fs::remove_file(out.join(name));
    }
    let n_seg = path.names.len();
    let rules = path.part_rules();
    let sensitivity_variants = sensitivity_variants();
    // With every row kept, variants.parquet is a copy of the files' row
    // groups: written beside everything else; from shards' summaries, a
    // copy of the rows the shards kept. Otherwise it waits for the
    // flagged variants and goes beside the segments' analysis.
    let (copied, analysed) = rayon::join(
        || match (&files.summarised, keep) {
            (Some(s), VariantRows::None) => write_variants(out, meta, s.kept, n_seg, VariantRows::None, &[]).map(Some),
            (Some(s), _) => write_variants(out, meta, s.kept, n_seg, VariantRows::All, &[]).map(Some),
            (None, VariantRows::All) => write_variants(out, meta, variant_files, n_seg, keep, &[]).map(Some),
            (None, _) => Ok(None),
        },
        || -> Result<_, DurableError> {
            let (scan, samples) = rayon::join(
                || scan_parts(out, variant_files, n_seg, &rules, keep, sensitivity_variants),
                || write_samples(out, &files.samples_schema, meta, sample_files, sensitivity_variants),
            );
            let scan = scan?;
            let inputs = samples?.ranked(out, &scan.variants, &scan.failed)?;
            let (written, analysed) = rayon::join(
                || match (&files.summarised, keep) {
                    (None, VariantRows::Flagged | VariantRows::None) => {
                        write_variants(out, meta, variant_files, n_seg, keep, &scan.flagged)
                    }
                    _ => Ok(()),
                },
                || {
                    let footers = Footers::of(variant_files);
                    (0..n_seg)
                        .into_par_iter()
                        .map(|j| {
                            stop_point()?;
                            let rule = rules[j];
                            Ok(analyse_segment(
                                path,
                                j,
                                rule,
                                &SegmentReads {
                                    files,
                                    footers: &footers,
                                    summarise: shard.is_some(),
                                },
                                &inputs,
                                sensitivity_variants,
                                out,
                            )?)
                        })
                        .collect::<Result<Vec<_>, DurableError>>()
                },
            );
            written?;
            Ok((scan, inputs, analysed?))
        },
    );
    copied?;
    let (mut scan, inputs, analysed) = analysed?;
    let n_kept = scan.failed.iter().filter(|f| !**f).count();
    let mut stats = Vec::with_capacity(n_seg);
    let (mut per_segment, mut summaries) = (Vec::with_capacity(n_seg), Vec::with_capacity(n_seg));
    for segment in analysed {
        stats.push(segment.stats);
        per_segment.push(segment.sensitivity);
        summaries.extend(segment.summary);
    }
    if let Some(shards) = &files.summarised {
        (stats, scan.part) = shards.merged(path).map_err(|why| corrupt(out, &why))?;
    }
    let sensitivity = with_part_sensitivity(per_segment, &inputs, n_kept);
    stop_point()?;
    let targets = crate::output::part::PartTargets {
        scrap: path.part_scrap_target,
        band: path.part_band_target,
    };
    write_part(out, &scan.part, targets, meta)?;
    stop_point()?;
    write_sensitivity(out, path, &sensitivity, meta)?;
    let (profile, stations) = match &files.surface {
        Some(surface) => {
            let write = SurfaceWrite {
                keep,
                variants: n_kept,
                summarise: shard.is_some(),
                merged_from: files.summarised.as_ref().map(|s| s.summaries),
            };
            let (profile, stations) = assemble_surface(path, surface, out, meta, write)?;
            (Some(profile), stations)
        }
        None => (None, Vec::new()),
    };
    if let Some(shard) = shard {
        stop_point()?;
        let below = sensitivity_variants as u64;
        ShardSummary {
            format: SHARD_SUMMARY_FORMAT,
            study_sha256: shard.study_sha256.to_string(),
            variant_range: shard.variant_range,
            rows_below: below,
            part: scan.counts,
            segments: summaries,
            stations,
        }
        .write(out)?;
        write_first_variants(out, meta, variant_files, n_seg, below)?;
    }
    stop_point()?;
    // segments.parquet last: its presence marks a complete set.
    write_segments(out, path, &stats, meta)?;
    Ok(Assembled {
        stats,
        part: scan.part,
        sensitivity,
        profile,
    })
}

/// The shard a run is, where it leaves a summary for `merge`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ShardIdentity<'a> {
    pub study_sha256: &'a str,
    pub variant_range: (u64, u64),
}

/// Shards that kept only flagged rows (or none), as `merge` reads them:
/// their summaries stand for the rows they did not keep; the
/// [`ResultFiles::variants`] are then their `shard_rows.parquet` (the rows
/// the sensitivity is estimated from), `kept` their `variants.parquet`.
pub(crate) struct Summarised<'a> {
    pub summaries: &'a [ShardSummary],
    pub kept: &'a [PathBuf],
}

impl Summarised<'_> {
    /// Each segment's statistics and the part's, over every shard's variants.
    fn merged(&self, path: &PathSegments) -> Result<(Vec<SegmentStats>, PartStats), String> {
        let stats = (0..path.names.len())
            .map(|j| {
                let shards: Vec<&SegmentSummary> = self.summaries.iter().map(|s| &s.segments[j]).collect();
                SegmentSummary::merged(&shards).map_err(|e| {
                    format!(
                        "segment {}: {e}; merge shards that kept every row (--keep all)",
                        path.names[j]
                    )
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        let counts: Vec<PartCounts> = self.summaries.iter().map(|s| s.part).collect();
        Ok((stats, PartColumns::of_counts(path.part_rules(), &counts)?))
    }
}

/// Station columns' values held at once while the profile is computed
/// (4 bytes each, and 8 more per value of the stations in work): the
/// stations are read in groups that fit, or past it one at a time in
/// passes. `GRINDMC_PROFILE_BUDGET` overrides it ([`profile_budget`]).
pub(crate) const PROFILE_BUDGET: usize = 1 << 24;

/// [`PROFILE_BUDGET`], or `GRINDMC_PROFILE_BUDGET` where set (docs/overnight.md).
fn profile_budget() -> usize {
    count_from_env("GRINDMC_PROFILE_BUDGET", PROFILE_BUDGET)
}

/// `profile.parquet` from the per-batch (or per-shard) stations files:
/// each station's exact statistics, stations read in groups of columns that
/// fit [`PROFILE_BUDGET`]; `stations.parquet` beside it with `--keep all`.
fn assemble_surface(
    path: &PathSegments,
    surface: &SurfaceFiles<'_>,
    out: &Path,
    meta: &RunMetadata,
    write: SurfaceWrite<'_>,
) -> Result<(Profile, Vec<StationSummary>), DurableError> {
    let places = &surface.places;
    let band = |i: usize| match places.judged[i] {
        true => path.band.get(places.segment[i] as usize).copied().flatten(),
        false => None,
    };
    let invalid = |message: String| OutputError::Invalid {
        path: out.join(crate::output::files::PROFILE_FILE),
        message,
    };
    let mut stats: Vec<StationStats> = Vec::with_capacity(places.len());
    let mut summaries: Vec<StationSummary> = Vec::new();
    let budget = profile_budget();
    if let Some(shards) = write.merged_from {
        // From the shards' summaries: no station's errors are read.
        if let Some(other) = shards.iter().find(|s| s.stations.len() != places.len()) {
            return Err(invalid(format!(
                "a shard's summary has {} stations, the study {}",
                other.stations.len(),
                places.len()
            ))
            .into());
        }
        for i in 0..places.len() {
            let station: Vec<&StationSummary> = shards.iter().map(|s| &s.stations[i]).collect();
            let merged = StationSummary::merged(&station, band(i)).map_err(|e| {
                invalid(format!(
                    "station {i}: {e}; merge shards that kept every row (--keep all)"
                ))
            })?;
            stats.push(merged);
        }
    } else if write.variants <= budget {
        // Groups of stations whose columns fit the budget, held.
        let group = (budget / write.variants.max(1)).clamp(1, places.len().max(1));
        for start in (0..places.len()).step_by(group) {
            stop_point()?;
            let range = start..(start + group).min(places.len());
            let columns = read_station_columns(surface.stations, range.clone())?;
            stats.par_extend(
                columns
                    .par_iter()
                    .zip(range.clone())
                    .map(|(errors, i)| station_statistics(errors, band(i))),
            );
            if write.summarise {
                let held = columns.par_iter().zip(range).map(|(errors, i)| {
                    StationSummary::streamed(band(i), usize::MAX, &mut |visit| {
                        errors.iter().for_each(|&e| visit(e));
                        Ok(())
                    })
                });
                summaries.extend(held.collect::<Result<Vec<_>, String>>().map_err(invalid)?);
            }
        }
    } else {
        // One station at a time, its column streamed: exact order
        // statistics in passes over the files, at most the budget held.
        for i in 0..places.len() {
            stop_point()?;
            let mut pass = |visit: &mut dyn FnMut(f32)| {
                for_each_station_error(surface.stations, i, visit).map_err(|e| e.to_string())
            };
            stats.push(station_statistics_streamed(band(i), budget, &mut pass).map_err(invalid)?);
            if write.summarise {
                summaries.push(StationSummary::streamed(band(i), budget, &mut pass).map_err(invalid)?);
            }
        }
    }
    stop_point()?;
    write_profile(out, places, &stats, meta)?;
    if write.keep == VariantRows::All && write.merged_from.is_none() {
        stop_point()?;
        write_stations(out, surface.stations, places.len(), meta)?;
    }
    let profile = Profile {
        places: places.clone(),
        stats,
    };
    Ok((profile, summaries))
}

/// What [`assemble_surface`] writes and from what.
struct SurfaceWrite<'a> {
    keep: VariantRows,
    /// The variants that did not fail.
    variants: usize,
    /// Whether a shard's summary of each station is wanted.
    summarise: bool,
    /// Shards' summaries to merge the profile from, instead of the stations files.
    merged_from: Option<&'a [ShardSummary]>,
}

/// What each segment's analysis reads: the files, and their footers where
/// they were read once for all segments.
struct SegmentReads<'a> {
    files: &'a ResultFiles<'a>,
    footers: &'a Footers,
    /// Whether a shard's summary of each segment is wanted.
    summarise: bool,
}

/// A safe point of the assembly: after an interrupt (Ctrl-C, SIGTERM) it
/// stops before the next step, leaving every file it wrote whole and
/// nothing published; the batches or shards stay for the next try.
fn stop_point() -> Result<(), DurableError> {
    crate::interrupt::stop_point(|| DurableError::InterruptedAssembly)
}

/// The per-batch (or per-shard) files [`assemble`] reads, pairwise of the
/// same variants, and what reading them needs: the samples' schema (the
/// study's inputs) and the machine, whose Preston rate `removal` needs.
pub(crate) struct ResultFiles<'a> {
    pub variants: &'a [PathBuf],
    pub samples: &'a [PathBuf],
    pub samples_schema: SamplesSchema,
    pub machine: &'a MachineSpec,
    /// The stations files (pairwise with `variants`) of a study with `[surface]`.
    pub surface: Option<SurfaceFiles<'a>>,
    /// Shards' summaries, where the shards kept only flagged rows or none.
    pub summarised: Option<Summarised<'a>>,
}

/// What the finished-surface profile is made of: the per-batch (or
/// per-shard) stations files and where the stations lie.
pub(crate) struct SurfaceFiles<'a> {
    pub stations: &'a [PathBuf],
    pub places: StationPlaces,
}

impl<'a> SurfaceFiles<'a> {
    /// The stations files `stations` of a study with `[surface]`; `None` without.
    pub(crate) fn of(study: &crate::study::Study, stations: &'a [PathBuf]) -> Option<Self> {
        let layout = study.surface_layout()?;
        let names: Vec<String> = study.segments.iter().map(|s| s.name.clone()).collect();
        Some(SurfaceFiles {
            stations,
            places: StationPlaces::of(&layout, &names),
        })
    }
}

/// What [`assemble`] found: each segment's statistics, the part's and the sensitivity.
pub(crate) struct Assembled {
    pub stats: Vec<SegmentStats>,
    pub part: PartStats,
    pub sensitivity: Vec<Sensitivity>,
    pub profile: Option<Profile>,
}

fn corrupt(file: &Path, why: &str) -> DurableError {
    DurableError::CorruptResults {
        path: file.to_path_buf(),
        why: why.to_string(),
    }
}

/// The final step of `run` and `merge` after [`assemble`]: the results
/// manifest over the final files (written last: its presence marks
/// complete, verified results).
pub(crate) fn publish(out: &Path) -> Result<(), DurableError> {
    stop_point()?;
    let surface: Vec<&str> = SURFACE_FILES
        .into_iter()
        .chain(SHARD_FILES)
        .filter(|f| out.join(f).is_file())
        .collect();
    record_in_manifest(out, &[RESULT_FILES.as_slice(), &surface].concat())?;
    Ok(())
}
