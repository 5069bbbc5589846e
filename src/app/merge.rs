//! `grindmc merge`: shard folders of one run joined into the files a single
//! run would have written.

use std::path::{Path, PathBuf};

use super::assemble::{
    assemble, publish, sensitivity_variants, Assembled, Profile, ResultFiles, Summarised, SurfaceFiles,
};
use super::durable::shard_range;
use super::folder::{check_results_folder, lock_results_folder, ResultsIdentity};
use super::DurableError;
use crate::numbers;
use crate::output::checksums::verify_results;
use crate::output::description::{
    results_revision_of, ReadDescriptionError, RunDescription, Shard, VariantRows, RESULTS_REVISION,
};
use crate::output::files::{
    PART_FILE, RESULT_FILES, SAMPLES_FILE, SEGMENTS_FILE, SHARD_FILES, SHARD_ROWS_FILE, STATIONS_FILE, VARIANTS_FILE,
};
use crate::output::part::read_part;
use crate::output::path_segments::PathSegments;
use crate::output::samples::SamplesSchema;
use crate::output::segments::read_segments;
use crate::output::shard_summary::ShardSummary;
use crate::stats::{PartStats, SegmentStats};

/// A shard's result folder as `merge` sees it.
struct ShardInfo {
    dir: PathBuf,
    description: RunDescription,
    shard: Shard,
    /// Variants `start..end` of the study in this shard.
    start: u64,
    end: u64,
    /// Variants of the whole study, all shards.
    study_variants: u64,
    path: PathSegments,
    samples_schema: SamplesSchema,
    /// Which variants' rows the shard kept.
    kept: VariantRows,
    /// What it left for a merge where it kept only flagged rows or none.
    summary: Option<ShardSummary>,
}

/// The refusal of a set of folders as one run's shards; `dirs` are the
/// folders (or files) it is about.
fn not_shards(dirs: &[&Path], why: String) -> DurableError {
    DurableError::NotShards {
        dirs: dirs.iter().map(|d| d.to_path_buf()).collect(),
        why,
    }
}

/// Reads and checks one shard folder: complete, described, and its three
/// files from one run.
fn read_shard(dir: &Path) -> Result<ShardInfo, DurableError> {
    let bad = |what: String| not_shards(&[dir], what);
    let incomplete = |e: crate::output::OutputError| bad(format!("not a complete grindmc result: {e}"));
    // The description first: a file that grindmc did not write is refused
    // as such before its columns are read.
    let description = RunDescription::read(&dir.join(SEGMENTS_FILE)).map_err(|e| match e {
        ReadDescriptionError::Unreadable(e) => incomplete(e),
        ReadDescriptionError::NotGrindmc(e) => bad(format!("segments.parquet {e}: not written by grindmc run")),
    })?;
    let missing = |what: &str| {
        bad(format!(
            "segments.parquet has no {what} in its metadata: not written by grindmc run"
        ))
    };
    let revision = results_revision_of(description.results_revision);
    if revision != RESULTS_REVISION {
        return Err(bad(format!(
            "written by results revision {revision}, this grindmc writes revision {RESULTS_REVISION}: its numbers would be neither the old run's nor a new one's; rerun the shards with this grindmc, or merge them with the grindmc that wrote them"
        )));
    }
    let shard = description.shard.ok_or_else(|| missing("shard"))?;
    let (start, end) = description.variant_range.ok_or_else(|| missing("variant range"))?;
    let study_variants = description
        .study_variants
        .ok_or_else(|| missing("study variant count"))?;
    let mut path = read_segments(&dir.join(SEGMENTS_FILE)).map_err(incomplete)?.path;
    let targets = read_part(&dir.join(PART_FILE))
        .map_err(|e| bad(format!("not a complete grindmc result: {e}")))?
        .1;
    (path.part_scrap_target, path.part_band_target) = (targets.scrap, targets.band);
    for name in [VARIANTS_FILE, SAMPLES_FILE] {
        let other = RunDescription::read(&dir.join(name)).map_err(|e| bad(format!("{name}: {e}")))?;
        if other.study_sha256 != description.study_sha256 || other.variant_range != description.variant_range {
            return Err(bad(format!("{name} belongs to another run than segments.parquet")));
        }
    }
    let samples_schema = SamplesSchema::read(&dir.join(SAMPLES_FILE)).map_err(|e| bad(e.to_string()))?;
    let kept = description.variant_rows.unwrap_or_default();
    let summary = match kept {
        VariantRows::All => None,
        _ => Some(read_summary(dir, &description, path.names.len(), kept)?),
    };
    Ok(ShardInfo {
        dir: dir.to_path_buf(),
        description,
        shard,
        start,
        end,
        study_variants,
        path,
        samples_schema,
        kept,
        summary,
    })
}

/// The summary a shard that kept `kept` rows left for a merge, checked to
/// be of this shard's run and path.
fn read_summary(
    dir: &Path,
    description: &RunDescription,
    segments: usize,
    kept: VariantRows,
) -> Result<ShardSummary, DurableError> {
    let bad = |what: String| not_shards(&[dir], what);
    if description.shard == Some(Shard::WHOLE) {
        return Err(bad(format!(
            "a run of every variant that kept {} leaves no summary for a merge (only shards, --shard K/N, do)",
            kept.held()
        )));
    }
    let summary = ShardSummary::read(dir).map_err(|e| {
        bad(format!(
            "it kept {} and its summary for a merge cannot be read ({e}); rerun the shard with this grindmc",
            kept.held()
        ))
    })?;
    if summary.study_sha256 != description.study_sha256
        || Some(summary.variant_range) != description.variant_range
        || summary.segments.len() != segments
    {
        return Err(bad(
            "its shard_summary.json belongs to another run than segments.parquet".into(),
        ));
    }
    Ok(summary)
}

/// The study a shard ran, as its results embed it: the machine's Preston
/// rate, which `removal` is derived with (docs/model.md §9).
fn recorded_study(shard: &ShardInfo) -> Result<crate::study::Study, DurableError> {
    let d = &shard.description;
    let segments = shard.dir.join(SEGMENTS_FILE);
    let text = d.study_toml.as_deref().ok_or_else(|| {
        not_shards(
            &[&segments],
            "its metadata does not hold the study it ran: not written by this grindmc".into(),
        )
    })?;
    crate::study::Study::from_recorded_text(&segments, text, &d.study_sha256)
        .map_err(|e| not_shards(&[&segments], format!("the study it embeds: {e}")))
}

/// Refuses an output folder that is one of the inputs, inside one, or holds one.
fn check_out_apart(out: &Path, dirs: &[PathBuf]) -> Result<(), DurableError> {
    let resolved = |p: &Path| absolute_resolved(p);
    let out_abs = resolved(out);
    for dir in dirs {
        let dir_abs = resolved(dir);
        if out_abs.starts_with(&dir_abs) || dir_abs.starts_with(&out_abs) {
            return Err(DurableError::BadFolder {
                path: out.to_path_buf(),
                why: format!(
                    "the output folder is, holds or lies inside the shard folder {}; merge into a folder of its own",
                    dir.display()
                ),
            });
        }
    }
    Ok(())
}

/// `path` made absolute with links resolved as far as it exists (the rest
/// of it, not yet created, appended as written).
fn absolute_resolved(path: &Path) -> PathBuf {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut existing = absolute.clone();
    let mut rest = Vec::new();
    while !existing.exists() {
        match (existing.file_name().map(|n| n.to_os_string()), existing.parent()) {
            (Some(name), Some(parent)) => {
                rest.push(name);
                existing = parent.to_path_buf();
            }
            _ => break,
        }
    }
    let mut resolved = existing.canonicalize().unwrap_or(existing);
    for name in rest.into_iter().rev() {
        resolved.push(name);
    }
    resolved
}

/// What a merge produced.
pub struct MergeReport {
    pub stats: Vec<SegmentStats>,
    /// The part (part.parquet).
    pub part: PartStats,
    /// Spearman sensitivity of every sampled input (sensitivity.parquet).
    pub sensitivity: Vec<crate::stats::sensitivity::Sensitivity>,
    pub path: PathSegments,
    pub variants: u64,
    pub shards: usize,
    /// The finished surface along the path (profile.parquet), with `[surface]`.
    pub profile: Option<Profile>,
}

/// Every shard comes from one run: study, seed, variant count, shard
/// count, sampling, segments and sampled inputs agree with the first (each
/// shard's results revision is this grindmc's: [`read_shard`]).
fn check_one_run(shards: &[ShardInfo]) -> Result<(), DurableError> {
    let first = &shards[0];
    for s in &shards[1..] {
        let (a, b) = (&first.description, &s.description);
        let mut diff = Vec::new();
        let checks = [
            ("study sha256", a.study_sha256.clone(), b.study_sha256.clone()),
            ("seed", a.seed.to_string(), b.seed.to_string()),
            (
                "time step",
                format!("{:e} s", a.time_step_s),
                format!("{:e} s", b.time_step_s),
            ),
            (
                "variants",
                first.study_variants.to_string(),
                s.study_variants.to_string(),
            ),
            ("shard count", first.shard.count.to_string(), s.shard.count.to_string()),
            (
                "sampling",
                a.sampling.clone().unwrap_or_default(),
                b.sampling.clone().unwrap_or_default(),
            ),
            ("kept rows", first.kept.name().to_string(), s.kept.name().to_string()),
        ];
        for (what, x, y) in checks {
            if x != y {
                diff.push(format!("{what} {x} vs {y}"));
            }
        }
        if !diff.is_empty() {
            return Err(not_shards(
                &[&first.dir, &s.dir],
                format!("not shards of one run: {}", diff.join(", ")),
            ));
        }
        if s.path != first.path || !s.samples_schema.same_columns(&first.samples_schema) {
            return Err(not_shards(
                &[&first.dir, &s.dir],
                "different segments or sampled inputs".into(),
            ));
        }
    }
    Ok(())
}

/// The shards (sorted) are disjoint, each complete, and none is missing.
fn check_coverage(shards: &[ShardInfo]) -> Result<(), DurableError> {
    let count = shards[0].shard.count;
    let total = shards[0].study_variants;
    for pair in shards.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        if a.shard.index == b.shard.index || a.end > b.start {
            return Err(not_shards(
                &[&a.dir, &b.dir],
                format!(
                    "overlap: shard {} (variants {}..{}) and shard {} (variants {}..{})",
                    a.shard,
                    numbers::count(a.start),
                    numbers::count(a.end),
                    b.shard,
                    numbers::count(b.start),
                    numbers::count(b.end)
                ),
            ));
        }
    }
    for s in shards {
        let expected = shard_range(total, s.shard);
        if s.start != expected.start || s.end != expected.end {
            return Err(not_shards(
                &[&s.dir],
                format!(
                    "shard {} holds variants {}..{}, not all of {}..{}: it is incomplete (stopped by --target-ci?)",
                    s.shard,
                    numbers::count(s.start),
                    numbers::count(s.end),
                    numbers::count(expected.start),
                    numbers::count(expected.end)
                ),
            ));
        }
    }
    let missing: Vec<String> = (0..count)
        .filter(|k| !shards.iter().any(|s| s.shard.index == *k))
        .map(|k| Shard { index: k, count }.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(not_shards(&[], format!("shards missing: {}", missing.join(", "))));
    }
    Ok(())
}

/// The description of the merged files: the first shard's, with the
/// variants, devices and integration time of all of them.
fn merged_description(shards: &[ShardInfo], keep: VariantRows) -> RunDescription {
    let mut devices: Vec<String> = Vec::new();
    let mut backends: Vec<String> = Vec::new();
    for s in shards {
        for (list, value) in [
            (&mut devices, &s.description.device),
            (&mut backends, &s.description.backend),
        ] {
            if !list.contains(value) {
                list.push(value.clone());
            }
        }
    }
    let total = shards[0].study_variants;
    let mut merged = shards[0].description.clone();
    merged.variants = total;
    merged.shard = Some(Shard::WHOLE);
    merged.variant_range = Some((0, total));
    merged.backend = backends.join("+");
    merged.device = devices.join("; ");
    merged.integration_seconds = shards.iter().map(|s| s.description.integration_seconds).sum();
    merged.merged_shards = Some(shards[0].shard.count);
    merged.variant_rows = Some(keep);
    merged
}

/// Merges shard result folders into `out`: checks that they belong to one
/// study and seed, are complete, disjoint and cover every variant, then
/// writes the same files a single run with `--keep keep` would (`None`:
/// the rows the shards kept). Shards that kept only flagged rows (or
/// none) are merged from the summaries they left (docs/overnight.md).
/// Unless `verify` is false, every shard's files must match its results
/// manifest; `out` may not be, contain or lie inside a shard folder.
pub fn merge(
    out: &Path,
    dirs: &[PathBuf],
    force: bool,
    verify: bool,
    keep: Option<VariantRows>,
) -> Result<MergeReport, DurableError> {
    if dirs.is_empty() {
        return Err(not_shards(&[], "no shard folders given".into()));
    }
    check_out_apart(out, dirs)?;
    if verify {
        for dir in dirs {
            verify_results(dir, &RESULT_FILES)?;
        }
    }
    let mut shards = dirs.iter().map(|d| read_shard(d)).collect::<Result<Vec<_>, _>>()?;
    shards.sort_by_key(|s| (s.shard.index, s.start));
    check_one_run(&shards)?;
    check_coverage(&shards)?;
    let first = &shards[0];
    let keep = merged_rows(&shards, keep)?;
    let summarised = first.kept != VariantRows::All;
    if summarised {
        check_first_rows(&shards)?;
        if verify {
            for shard in &shards {
                verify_results(&shard.dir, &SHARD_FILES)?;
            }
        }
    }
    let _lock = lock_results_folder(out)?;
    if !force {
        let d = &first.description;
        check_results_folder(out, SEGMENTS_FILE, ResultsIdentity::recorded(d))?;
    }
    let description = merged_description(&shards, keep);
    let variant_files: Vec<PathBuf> = shards.iter().map(|s| s.dir.join(VARIANTS_FILE)).collect();
    let first_rows: Vec<PathBuf> = shards.iter().map(|s| s.dir.join(SHARD_ROWS_FILE)).collect();
    let sample_files: Vec<PathBuf> = shards.iter().map(|s| s.dir.join(SAMPLES_FILE)).collect();
    let study = recorded_study(first)?;
    let station_files: Vec<PathBuf> = shards.iter().map(|s| s.dir.join(STATIONS_FILE)).collect();
    // Shards that kept every row merge the profile from their stations'
    // errors (the others from their summaries).
    if study.surface.is_some() && !summarised {
        for (shard, file) in shards.iter().zip(&station_files) {
            if !file.is_file() {
                return Err(not_shards(
                    &[&shard.dir],
                    format!(
                        "the study has [surface] and the shard has no {STATIONS_FILE}: rerun the shard with --keep all"
                    ),
                ));
            }
            if verify {
                verify_results(&shard.dir, &[STATIONS_FILE])?;
            }
        }
    }
    let summaries: Vec<ShardSummary> = shards.iter().filter_map(|s| s.summary.clone()).collect();
    let Assembled {
        stats,
        part,
        sensitivity,
        profile,
    } = assemble(
        &first.path,
        &ResultFiles {
            variants: if summarised { &first_rows } else { &variant_files },
            samples: &sample_files,
            samples_schema: first.samples_schema.clone(),
            machine: &study.machine,
            surface: SurfaceFiles::of(&study, &station_files),
            summarised: summarised.then_some(Summarised {
                summaries: &summaries,
                kept: &variant_files,
            }),
        },
        out,
        &description.to_metadata(),
        keep,
        None,
    )?;
    publish(out)?;
    Ok(MergeReport {
        stats,
        part,
        sensitivity,
        path: first.path.clone(),
        variants: description.variants,
        shards: shards.len(),
        profile,
    })
}

/// The rows the merged variants.parquet keeps: `asked`, or by default the
/// rows the shards kept; refused where the shards did not keep them.
fn merged_rows(shards: &[ShardInfo], asked: Option<VariantRows>) -> Result<VariantRows, DurableError> {
    let kept = shards[0].kept;
    let keep = asked.unwrap_or(kept);
    let holds = match kept {
        VariantRows::All => true,
        VariantRows::Flagged => keep != VariantRows::All,
        VariantRows::None => keep == VariantRows::None,
    };
    if !holds {
        let dirs: Vec<&Path> = shards.iter().map(|s| s.dir.as_path()).collect();
        return Err(not_shards(
            &dirs,
            format!(
                "the shards' variants.parquet hold {}: a merge cannot keep {}; merge with --keep {} (or rerun the shards with --keep {})",
                kept.held(),
                keep.held(),
                kept.name(),
                keep.name()
            ),
        ));
    }
    Ok(keep)
}

/// The shards' rows of the variants this merge's sensitivity is estimated
/// from (the first [`sensitivity_variants`]) are in their shard_rows.parquet.
fn check_first_rows(shards: &[ShardInfo]) -> Result<(), DurableError> {
    let wanted = sensitivity_variants() as u64;
    for s in shards {
        let below = s.summary.as_ref().map_or(0, |summary| summary.rows_below);
        if s.start < wanted && below < s.end.min(wanted) {
            return Err(not_shards(
                &[&s.dir],
                format!(
                    "the shard kept the rows of its variants below {} for the sensitivity, this merge's sensitivity reads the first {} (GRINDMC_SENSITIVITY_VARIANTS): merge with the value the shards ran with",
                    numbers::count(below),
                    numbers::count(wanted)
                ),
            ));
        }
    }
    Ok(())
}
