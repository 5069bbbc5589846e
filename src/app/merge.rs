//! `grindmc merge`: shard folders of one run joined into the files a single
//! run would have written.

use std::path::{Path, PathBuf};

use super::assemble::assemble;
use super::durable::shard_range;
use super::{DurableError, RunError};
use crate::output::parquet::{self, read_table, RunMetadata};
use crate::stats::SegmentStats;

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
