//! The durable state of a run in progress, in `DIR/.grindmc-run/`: a manifest
//! that says which study, seed and variant range it belongs to, and one pair
//! of Parquet files per completed batch with a SHA-256 checksum file that is
//! written last and marks the batch complete. A batch whose files are
//! missing, truncated or altered fails its checksum and is recomputed.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::atomic::write_text_atomic;
use super::checksums::sha256_file;
use super::description::results_revision_of;
use super::files::WORK_DIR;
use super::metadata::RunMetadata;
use super::parquet::write_atomic;
use super::profile::stations_batch;
use super::safe_file::{check_folder, read_text_limited, MAX_STATE_BYTES};
use super::samples::samples_batch;
use super::variants::{variants_batch, write_variants_atomic};
use super::OutputError;
use crate::model::VariantOutcome;
use crate::sampling::Sample;
use crate::study::Study;

const MANIFEST: &str = "manifest.toml";

/// What a run is: everything that must match for a resume.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct Manifest {
    pub grindmc_version: String,
    /// [`crate::output::description::RESULTS_REVISION`] of the grindmc that
    /// integrated the batches; `None` in manifests older than it (revision 0).
    #[serde(default)]
    pub results_revision: Option<u32>,
    pub study_name: String,
    pub study_sha256: String,
    /// SHA-256 of the study's content (comments and layout aside); `None` in
    /// manifests older than it, which then compare by `study_sha256`.
    #[serde(default)]
    pub study_content_sha256: Option<String>,
    pub seed: u64,
    /// Variants of the whole study (all shards).
    pub variants: u64,
    /// This run's variant indices: `range_start..range_end`.
    pub range_start: u64,
    pub range_end: u64,
    pub shard_index: u64,
    pub shard_count: u64,
    pub batch_size: u64,
    /// `--target-ci`, if set.
    pub target_ci: Option<f64>,
    /// `--until-decided`.
    #[serde(default)]
    pub until_decided: bool,
    /// Sampling design: mc, lhs or sobol.
    pub sampling: String,
    /// The time step the batches are integrated with, s (`None` in
    /// manifests older than `--time-step`: the study's fixed step).
    #[serde(default)]
    pub time_step_s: Option<f64>,
}

impl Manifest {
    /// Number of batches covering the range.
    pub(crate) fn batch_count(&self) -> u64 {
        (self.range_end - self.range_start).div_ceil(self.batch_size)
    }

    /// Variant indices of batch `k`.
    pub(crate) fn batch_range(&self, k: u64) -> std::ops::Range<u64> {
        // Saturating: the last batch of a range ending near u64::MAX.
        let start = self.range_start.saturating_add(k.saturating_mul(self.batch_size));
        start..start.saturating_add(self.batch_size).min(self.range_end)
    }

    /// What differs from `other`, for messages; empty when they match.
    pub(crate) fn differences(&self, other: &Manifest) -> Vec<String> {
        let mut d = Vec::new();
        let mut cmp = |what: &str, a: String, b: String| {
            if a != b {
                d.push(format!("{what} {a} (there) vs {b} (now)"));
            }
        };
        let (a, b) = match (&self.study_content_sha256, &other.study_content_sha256) {
            (Some(a), Some(b)) => (format!("content sha256 {a}"), format!("content sha256 {b}")),
            _ => (
                format!("sha256 {}", self.study_sha256),
                format!("sha256 {}", other.study_sha256),
            ),
        };
        cmp(
            "study",
            format!("{} {a}", self.study_name),
            format!("{} {b}", other.study_name),
        );
        cmp("seed", self.seed.to_string(), other.seed.to_string());
        cmp(
            "results revision",
            results_revision_of(self.results_revision).to_string(),
            results_revision_of(other.results_revision).to_string(),
        );
        if let (Some(a), Some(b)) = (self.time_step_s, other.time_step_s) {
            cmp("time step", format!("{a:e} s"), format!("{b:e} s"));
        }
        cmp("variants", self.variants.to_string(), other.variants.to_string());
        cmp(
            "shard",
            format!("{}/{}", self.shard_index, self.shard_count),
            format!("{}/{}", other.shard_index, other.shard_count),
        );
        cmp("batch size", self.batch_size.to_string(), other.batch_size.to_string());
        cmp(
            "target CI",
            format!("{:?}", self.target_ci),
            format!("{:?}", other.target_ci),
        );
        cmp(
            "--until-decided",
            self.until_decided.to_string(),
            other.until_decided.to_string(),
        );
        cmp("sampling", self.sampling.clone(), other.sampling.clone());
        d
    }
}

/// The working folder of one run.
pub(crate) struct Store {
    pub dir: PathBuf,
    pub manifest: Manifest,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl Store {
    /// The manifest of an unfinished run in `out`, if there is one.
    /// An error names the manifest and says why it cannot be read.
    pub(crate) fn existing_manifest(out: &Path) -> Result<Option<Manifest>, (PathBuf, String)> {
        let path = out.join(WORK_DIR).join(MANIFEST);
        match read_text_limited(&path, MAX_STATE_BYTES) {
            Ok(text) => toml::from_str(&text)
                .map(Some)
                .map_err(|e| (path.clone(), format!("unreadable run manifest: {e}"))),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err((path, e.to_string())),
        }
    }

    /// Opens the working folder for `manifest`, creating it (and discarding
    /// one of another run) as needed. The caller has checked for conflicts.
    pub fn open(out: &Path, manifest: Manifest) -> Result<Store, OutputError> {
        let dir = out.join(WORK_DIR);
        check_folder(&dir).map_err(io_err(&dir))?;
        if let Ok(Some(existing)) = Self::existing_manifest(out) {
            if !existing.differences(&manifest).is_empty() {
                std::fs::remove_dir_all(&dir).map_err(io_err(&dir))?;
            }
        }
        std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
        let text = toml::to_string(&manifest).unwrap_or_default();
        write_text_atomic(&dir.join(MANIFEST), &text)?;
        Ok(Store { dir, manifest })
    }

    /// The batches whose checksum files are in the working folder (complete
    /// or not: [`Store::is_complete`] says), in no particular order.
    pub(crate) fn batches_on_disk(&self) -> Vec<u64> {
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return Vec::new();
        };
        entries
            .filter_map(Result::ok)
            .filter_map(|e| {
                let name = e.file_name();
                let k = name.to_str()?.strip_prefix("batch-")?.strip_suffix(".sha256")?;
                // Exactly the name `names` gives batch k (no sign, no extra zeros).
                let b: u64 = k.parse().ok()?;
                (Self::names(b).2 == name.to_str()?).then_some(b)
            })
            .collect()
    }

    fn names(k: u64) -> (String, String, String) {
        (
            format!("batch-{k:06}.variants.parquet"),
            format!("batch-{k:06}.samples.parquet"),
            format!("batch-{k:06}.sha256"),
        )
    }

    fn stations_name(k: u64) -> String {
        format!("batch-{k:06}.stations.parquet")
    }

    /// Batch `k`'s finished-surface errors (a study with `[surface]`).
    pub(crate) fn stations_path(&self, k: u64) -> PathBuf {
        self.dir.join(Self::stations_name(k))
    }

    pub(crate) fn variants_path(&self, k: u64) -> PathBuf {
        self.dir.join(Self::names(k).0)
    }

    pub(crate) fn samples_path(&self, k: u64) -> PathBuf {
        self.dir.join(Self::names(k).1)
    }

    /// True when batch `k` is complete and its files match their
    /// checksums: both, and its stations file where the study has `[surface]`.
    pub(crate) fn is_complete(&self, k: u64, surface: bool) -> bool {
        let (_, _, sums) = Self::names(k);
        let Ok(text) = read_text_limited(&self.dir.join(sums), MAX_STATE_BYTES) else {
            return false;
        };
        let mut lines = text.lines();
        let (Some(v), Some(s)) = (lines.next(), lines.next()) else {
            return false;
        };
        let stations = match (surface, lines.next()) {
            (false, None) => true,
            (true, Some(t)) => sha256_file(&self.stations_path(k)).ok().as_deref() == Some(t),
            _ => false,
        };
        stations
            && sha256_file(&self.variants_path(k)).ok().as_deref() == Some(v)
            && sha256_file(&self.samples_path(k)).ok().as_deref() == Some(s)
    }

    /// Writes batch `k` durably: both files, then their checksums last.
    pub(crate) fn write_batch(
        &self,
        k: u64,
        study: &Study,
        outcomes: &[VariantOutcome],
        samples: &[Sample],
        meta: &RunMetadata,
    ) -> Result<(), OutputError> {
        let (v, s, sums) = Self::names(k);
        let arrow = |name: &str| {
            let path = self.dir.join(name);
            move |source| OutputError::Arrow { path, source }
        };
        let variants = variants_batch(outcomes, study.segments.len()).map_err(arrow(&v))?;
        let stations = stations_of(study, outcomes, samples)
            .map(|batch| batch.map_err(arrow(&Self::stations_name(k))))
            .transpose()?;
        let samples = samples_batch(study, samples).map_err(arrow(&s))?;
        let _ = std::fs::remove_file(self.dir.join(&sums));
        write_variants_atomic(&self.dir, &v, meta, |sink| sink.write(&variants))?;
        write_atomic(&self.dir, &s, &samples, meta)?;
        let mut text = format!(
            "{}\n{}\n",
            sha256_file(&self.variants_path(k)).unwrap_or_default(),
            sha256_file(&self.samples_path(k)).unwrap_or_default()
        );
        if let Some(stations) = stations {
            write_atomic(&self.dir, &Self::stations_name(k), &stations, meta)?;
            text.push_str(&format!(
                "{}\n",
                sha256_file(&self.stations_path(k)).unwrap_or_default()
            ));
        }
        write_text_atomic(&self.dir.join(sums), &text)
    }

    /// Removes the working folder once the final files are in place.
    pub fn finish(self) -> Result<(), OutputError> {
        std::fs::remove_dir_all(&self.dir).map_err(io_err(&self.dir))
    }
}

/// The finished-surface errors of a batch's variants at every station
/// (docs/model.md §16), where the study has `[surface]`.
fn stations_of(
    study: &Study,
    outcomes: &[VariantOutcome],
    samples: &[Sample],
) -> Option<Result<arrow_array::RecordBatch, arrow_schema::ArrowError>> {
    let layout = study.surface_layout()?;
    let errors: Vec<Vec<f64>> = outcomes
        .iter()
        .zip(samples)
        .map(|(o, sample)| match o.failure {
            Some(_) => Vec::new(),
            None => study.surface_errors(&layout, &sample.values, &o.probes),
        })
        .collect();
    Some(stations_batch(layout.stations.len(), outcomes, &errors))
}
