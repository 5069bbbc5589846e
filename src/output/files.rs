//! The name of every file and folder grindmc writes, in one place: the
//! results of `run` and `merge`, of `sweep`, `tune`, `compare`, `trace` and
//! `report`, the working state of a run in progress, and the default
//! results folder. Tables own their schemas ([`super::segments`],
//! [`super::variants`], …); this module owns where they go.

use std::path::{Path, PathBuf};

/// The folder results go to when no `--out` is given: `results/STUDY`.
pub const DEFAULT_RESULTS_DIR: &str = "results";

/// One row per path segment: the statistics, targets and verdicts.
pub const SEGMENTS_FILE: &str = "segments.parquet";
/// One row per variant and segment: the metrics of each variant (`--keep`).
pub const VARIANTS_FILE: &str = "variants.parquet";
/// One row per variant: its sampled inputs.
pub const SAMPLES_FILE: &str = "samples.parquet";
/// One row: the part's shares over all segments.
pub const PART_FILE: &str = "part.parquet";
/// One row per station along the path: the finished-surface error's statistics (`[surface]`).
pub const PROFILE_FILE: &str = "profile.parquet";
/// One row per variant: its finished-surface error at every station (`[surface]`, `--keep all`).
pub const STATIONS_FILE: &str = "stations.parquet";
/// One row per belt-life stage, segment (or the part) and share (`run --belt-life`).
pub const BELT_LIFE_FILE: &str = "belt_life.parquet";
/// One row per segment (and the part), input and outcome: Spearman sensitivity.
pub const SENSITIVITY_FILE: &str = "sensitivity.parquet";
/// One row per share of a rare-event run (`--estimator importance|subset`).
pub const ESTIMATES_FILE: &str = "estimates.parquet";
/// One row per failure region and input of a rare-event run: the design points.
pub const DESIGN_POINTS_FILE: &str = "design_points.parquet";
/// One row per segment and far-tail quantile of a force of an importance-sampled run.
pub const FORCE_TAILS_FILE: &str = "force_tails.parquet";
/// One row per grid point and segment of `grindmc sweep`.
pub const SWEEP_FILE: &str = "sweep.parquet";
/// One row per segment of `grindmc tune`: the tuned infeed and its window.
pub const TUNE_FILE: &str = "tune.parquet";
/// Every candidate `grindmc tune` evaluated.
pub const TUNE_CURVES_FILE: &str = "tune_curves.parquet";
/// The tuned program, as a study file.
pub const TUNED_STUDY_FILE: &str = "tuned.toml";
/// The HTML report of a results folder.
pub const REPORT_FILE: &str = "report.html";
/// `grindmc compare`'s table when no `--out` is given; its page is [`compare_page`].
pub const COMPARE_FILE: &str = "compare.parquet";
/// A shard's statistics for a merge without its rows (`--shard` with `--keep flagged|none`).
pub const SHARD_SUMMARY_FILE: &str = "shard_summary.json";
/// A shard's rows of the variants the sensitivity is estimated from, beside [`SHARD_SUMMARY_FILE`].
pub const SHARD_ROWS_FILE: &str = "shard_rows.parquet";
/// SHA-256 of every final file of a results folder, written last.
pub const RESULTS_MANIFEST: &str = "results.sha256";
/// A results folder's lock file; never deleted (the lock is the OS's
/// advisory lock on it).
pub const LOCK_FILE: &str = ".grindmc.lock";
/// Folder of a run's working state inside the results folder.
pub const WORK_DIR: &str = ".grindmc-run";

/// The final files of a run or merge, as the results manifest lists them.
pub const RESULT_FILES: [&str; 5] = [SEGMENTS_FILE, PART_FILE, VARIANTS_FILE, SAMPLES_FILE, SENSITIVITY_FILE];

/// The final files of a run or merge of a study with `[surface]`, besides
/// [`RESULT_FILES`] (`stations.parquet` only with `--keep all`).
pub const SURFACE_FILES: [&str; 2] = [PROFILE_FILE, STATIONS_FILE];

/// What a shard that keeps only flagged rows (or none) writes besides
/// [`RESULT_FILES`] for `merge`.
pub const SHARD_FILES: [&str; 2] = [SHARD_SUMMARY_FILE, SHARD_ROWS_FILE];

/// Every file a results manifest may list: what `run`, `merge`, `sweep`,
/// `tune` and the rare-event estimators record in it. A line of an
/// existing manifest naming anything else is not grindmc's and is dropped
/// when the manifest is rewritten.
pub const MANIFESTED_FILES: [&str; 17] = [
    SEGMENTS_FILE,
    PART_FILE,
    VARIANTS_FILE,
    SAMPLES_FILE,
    SENSITIVITY_FILE,
    PROFILE_FILE,
    STATIONS_FILE,
    SHARD_SUMMARY_FILE,
    SHARD_ROWS_FILE,
    BELT_LIFE_FILE,
    ESTIMATES_FILE,
    DESIGN_POINTS_FILE,
    FORCE_TAILS_FILE,
    SWEEP_FILE,
    TUNE_FILE,
    TUNE_CURVES_FILE,
    TUNED_STUDY_FILE,
];

/// The default results folder of a study: `results/NAME`.
pub fn default_results_dir(study_name: &str) -> PathBuf {
    Path::new(DEFAULT_RESULTS_DIR).join(study_name)
}

/// The default file of `grindmc trace`'s variant `label`, in the study's
/// default results folder.
pub fn default_trace_file(study_name: &str, label: &str) -> PathBuf {
    default_results_dir(study_name).join(format!("trace-{label}.parquet"))
}

/// The HTML page written next to the comparison table `table` (`.html`).
pub fn compare_page(table: &Path) -> PathBuf {
    table.with_extension("html")
}
