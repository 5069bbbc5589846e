//! The run description: what every results file says about the run that
//! wrote it, in its Parquet key-value metadata. Every `grindmc.*` key is
//! named here and nowhere else; the rest of grindmc reads and writes the
//! typed fields of [`RunDescription`].

use std::fmt::Display;
use std::path::Path;
use std::str::FromStr;

use super::metadata::RunMetadata;
use crate::study::{ChosenStep, StepLevel, StepRule, Study};

const VERSION: &str = "grindmc.version";
const STUDY_NAME: &str = "grindmc.study_name";
const STUDY_FILE: &str = "grindmc.study_file";
const STUDY_SHA256: &str = "grindmc.study_sha256";
const STUDY_CONTENT_SHA256: &str = "grindmc.study_content_sha256";
const STUDY_TOML: &str = "grindmc.study_toml";
const SCHEMA_VERSION: &str = "grindmc.schema_version";
const RESULTS_REVISION_KEY: &str = "grindmc.results_revision";
const SEED: &str = "grindmc.seed";
const VARIANTS: &str = "grindmc.variants";
const BACKEND: &str = "grindmc.backend";
const DEVICE: &str = "grindmc.device";
const TIME_STEP: &str = "grindmc.time_step_s";
const WARMUP_STEPS: &str = "grindmc.warmup_steps";
const STEPS_PER_VARIANT: &str = "grindmc.steps_per_variant";
const INTEGRATION_SECONDS: &str = "grindmc.integration_seconds";
const DATE: &str = "grindmc.date";
const SAMPLING: &str = "grindmc.sampling";
const ESTIMATOR: &str = "grindmc.estimator";
const SHARD: &str = "grindmc.shard";
const VARIANT_START: &str = "grindmc.variant_start";
const VARIANT_END: &str = "grindmc.variant_end";
const STUDY_VARIANTS: &str = "grindmc.study_variants";
const MERGED_SHARDS: &str = "grindmc.merged_shards";
const VARIANT_ROWS: &str = "grindmc.variant_rows";
const TRACE: &str = "grindmc.trace";
const SWEEP_PARAMS: &str = "grindmc.sweep_params";
const SWEEP_GRID: &str = "grindmc.sweep_grid";
const P_LOSS_TARGET: &str = "grindmc.p_loss_target";
const WINDOW_SEGMENTS: &str = "grindmc.window_segments";
const TUNE_VERIFY_SEED: &str = "grindmc.tune_verify_seed";
const TUNE_VERIFY_VARIANTS: &str = "grindmc.tune_verify_variants";
const TUNE_EVALUATIONS: &str = "grindmc.tune_evaluations";
const TUNE_ROUNDS: &str = "grindmc.tune_rounds";
const TUNE_CONVERGED: &str = "grindmc.tune_converged";
const TUNE_MEETS_TARGETS: &str = "grindmc.tune_meets_targets";
const TUNE_SEARCH_Z: &str = "grindmc.tune_search_z";
const TUNE_VERIFY_P_SCRAP: &str = "grindmc.tune_verify_p_scrap";
const TUNE_PART_SCRAP_TARGET: &str = "grindmc.tune_part_scrap_target";
const TIME_STEP_RULE: &str = "grindmc.time_step_rule";
const TIME_STEP_ACCURACY: &str = "grindmc.time_step_accuracy";
const TIME_STEP_REACHED: &str = "grindmc.time_step_reached";
const PILOT_VARIANTS: &str = "grindmc.time_step_pilot_variants";
const PILOT_RUN_VARIANTS: &str = "grindmc.time_step_pilot_run_variants";
const PILOT_VARIANT_STEPS: &str = "grindmc.time_step_pilot_variant_steps";
const PILOT_SECONDS: &str = "grindmc.time_step_pilot_seconds";
const PILOT_LEVELS: &str = "grindmc.time_step_pilot_levels";

/// The version of the results files' layout (`grindmc.schema_version`):
/// raised whenever a column or a metadata key changes meaning or goes. 1 was
/// every file before the key existed; 2 added the study's text and content
/// hash and put the keys into the Arrow schema too; 3 left out of
/// `variants.parquet` the metrics derived exactly from others (`fn_mean`,
/// `ft_max`, `removal`: `variants::DERIVED_METRICS`).
pub const RESULTS_SCHEMA_VERSION: u32 = 3;

/// The revision of the numbers (`grindmc.results_revision`): raised by any
/// change that makes the same study, seed and options give other values,
/// even in the last bit (a model fix, a new sampling stream). Batches of
/// another revision do not resume a run and shards of another revision do
/// not merge: the result would be neither the old run nor the new one.
/// `tests/golden.rs` refuses to re-record changed digests under the
/// revision they were recorded with. Files without the key (`None`) were
/// written before it, by revision 0. 1: Sobol' points filled across their
/// whole cell. 2: Latin hypercube strata permuted by a Feistel network.
/// 3: `fn_mean` defined as `impulse` over the integrated duration (so that
/// it is derivable from `impulse` exactly; before, the same mean to within
/// a rounding). 4: the faucet studies gained `[surface]` (docs/model.md
/// §16), so their `p_scrap` counts the finished surface's band; a study
/// without `[surface]` gives the values of revision 3.
pub const RESULTS_REVISION: u32 = 4;

/// The revision that wrote numbers recorded with `recorded`: files and
/// manifests from before the key existed (`None`) are revision 0.
pub fn results_revision_of(recorded: Option<u32>) -> u32 {
    recorded.unwrap_or(0)
}

/// Shard `index` of `count` (`K/N`, K from 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: u64,
    pub count: u64,
}

impl Shard {
    /// The whole run: shard 0 of 1.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Parses `K/N` with `N ≥ 1` and `K < N`.
    pub fn parse(text: &str) -> Result<Shard, String> {
        let (k, n) = text
            .split_once('/')
            .ok_or_else(|| format!("`{text}`: expected K/N, for example 3/16"))?;
        let index: u64 = k
            .trim()
            .parse()
            .map_err(|_| format!("`{text}`: K must be a whole number"))?;
        let count: u64 = n
            .trim()
            .parse()
            .map_err(|_| format!("`{text}`: N must be a whole number"))?;
        if count == 0 || index >= count {
            return Err(format!("`{text}`: needs N >= 1 and 0 <= K < N (K counts from 0)"));
        }
        Ok(Shard { index, count })
    }
}

impl Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Which variants' rows a `variants.parquet` holds (`grindmc run --keep`).
/// Every statistic is computed over all variants whatever is kept.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum VariantRows {
    /// Every variant's rows.
    #[default]
    All,
    /// The rows of every variant that lost contact on a contact segment,
    /// exceeded a segment's fn_max_limit, fell below its fn_min_limit, or
    /// failed: all of its segments.
    Flagged,
    /// None: the file holds the schema and no rows.
    None,
}

impl VariantRows {
    pub const NAMES: [&'static str; 3] = ["all", "flagged", "none"];

    pub fn name(self) -> &'static str {
        match self {
            VariantRows::All => "all",
            VariantRows::Flagged => "flagged",
            VariantRows::None => "none",
        }
    }

    /// What a file of these rows holds, for messages: "only the flagged
    /// variants' rows (--keep flagged)".
    pub fn held(self) -> String {
        let what = match self {
            VariantRows::All => "every variant's rows",
            VariantRows::Flagged => "only the flagged variants' rows",
            VariantRows::None => "no variant rows",
        };
        format!("{what} (--keep {})", self.name())
    }

    pub fn parse(text: &str) -> Result<VariantRows, String> {
        match text {
            "all" => Ok(VariantRows::All),
            "flagged" => Ok(VariantRows::Flagged),
            "none" => Ok(VariantRows::None),
            _ => Err(format!("`{text}`: expected one of {}", VariantRows::NAMES.join(", "))),
        }
    }
}

/// What `grindmc tune` adds to its files' description (`seed` and
/// `variants` are the search's).
#[derive(Clone, Debug, PartialEq)]
pub struct TuneDescription {
    pub verify_seed: u64,
    pub verify_variants: u64,
    /// Engine evaluations of the search (one integration of the variants each).
    pub evaluations: u64,
    pub rounds: u32,
    pub converged: bool,
    /// Every segment feasible and every target passed in the verification run.
    pub meets_targets: bool,
    /// The z of the search's Wilson bounds (Bonferroni over the window edges).
    pub search_z: f64,
    /// The part's scrap share in the verification run, and its target.
    pub verify_p_scrap: Option<f64>,
    pub part_scrap_target: Option<f64>,
}

/// What `grindmc sweep` adds to its file's description.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepDescription {
    /// The swept keys, in grid order.
    pub params: Vec<String>,
    /// The grid as given: `KEY=START:STOP:COUNT` per parameter, space-separated.
    pub grid: String,
    /// The p_loss target of a contact segment without its own.
    pub p_loss_target: f64,
    /// Segments the window is judged on (empty: every segment and the part).
    pub window_segments: Vec<String>,
}

/// The run that wrote a results file.
#[derive(Clone, Debug, PartialEq)]
pub struct RunDescription {
    pub version: String,
    pub study_name: String,
    pub study_file: String,
    /// SHA-256 of the study file's bytes.
    pub study_sha256: String,
    /// SHA-256 of the study's content, comments and layout aside
    /// ([`crate::study::content_sha256`]); `None` in older files.
    pub study_content_sha256: Option<String>,
    /// The study file's text (`None` in older files): the results can be
    /// understood, re-run and reported on without the original file.
    pub study_toml: Option<String>,
    /// [`RESULTS_SCHEMA_VERSION`] of the writer (`None`: version 1).
    pub schema_version: Option<u32>,
    /// [`RESULTS_REVISION`] of the writer (`None`: revision 0).
    pub results_revision: Option<u32>,
    pub seed: u64,
    /// Variants in this file.
    pub variants: u64,
    pub backend: String,
    pub device: String,
    pub time_step_s: f64,
    pub warmup_steps: u64,
    /// Steps per variant, warm-up included.
    pub steps_per_variant: u64,
    /// Integration seconds, summed over batches.
    pub integration_seconds: f64,
    /// UTC, RFC 3339.
    pub date: String,
    /// The sampling design's name (final files and sweeps).
    pub sampling: Option<String>,
    /// The rare-event estimator (`importance`, `subset`) of
    /// `estimates.parquet`; `None` for plain Monte Carlo.
    pub estimator: Option<String>,
    pub shard: Option<Shard>,
    /// The variant indices `start..end` in the file (final files).
    pub variant_range: Option<(u64, u64)>,
    /// Variants of the whole study over all shards (final files).
    pub study_variants: Option<u64>,
    /// Shards joined by `grindmc merge`.
    pub merged_shards: Option<u64>,
    /// Which variants' rows `variants.parquet` holds (`--keep`); `None`
    /// in files older than it, which hold every row.
    pub variant_rows: Option<VariantRows>,
    /// `nominal` or `variant-K` for `grindmc trace` files.
    pub trace: Option<String>,
    pub sweep: Option<SweepDescription>,
    pub tune: Option<TuneDescription>,
    /// `time_step = "auto"`: the accuracy asked for and what the pilot chose
    /// (`None`: the step was fixed).
    pub auto_step: Option<AutoStepDescription>,
}

/// What `time_step = "auto"` asked for and what its pilot measured.
#[derive(Clone, Debug, PartialEq)]
pub struct AutoStepDescription {
    pub accuracy: f64,
    pub chosen: ChosenStep,
}

impl AutoStepDescription {
    fn of(study: &Study) -> Option<Self> {
        match &study.solver.step_rule {
            StepRule::Auto {
                accuracy,
                chosen: Some(chosen),
            } => Some(AutoStepDescription {
                accuracy: *accuracy,
                chosen: chosen.clone(),
            }),
            _ => None,
        }
    }

    /// One line per level judged: `Δt<TAB>worst ratio<TAB>statistic`.
    fn levels_text(&self) -> String {
        self.chosen
            .levels
            .iter()
            .map(|l| format!("{:e}\t{:e}\t{}", l.time_step, l.worst_ratio, l.worst))
            .collect::<Vec<_>>()
            .join("\n")
    }

    fn parse_levels(text: &str) -> Result<Vec<StepLevel>, DescriptionError> {
        let bad = |line: &str| DescriptionError {
            key: PILOT_LEVELS,
            problem: format!("`{line}`: expected time step, ratio and statistic separated by tabs"),
        };
        text.lines()
            .filter(|l| !l.is_empty())
            .map(|line| {
                let mut parts = line.splitn(3, '\t');
                let mut next_number = || {
                    parts
                        .next()
                        .and_then(|x| x.parse::<f64>().ok())
                        .ok_or_else(|| bad(line))
                };
                let time_step = next_number()?;
                let worst_ratio = next_number()?;
                let worst = line.splitn(3, '\t').nth(2).ok_or_else(|| bad(line))?.to_string();
                Ok(StepLevel {
                    time_step,
                    worst_ratio,
                    worst,
                })
            })
            .collect()
    }

    fn entries(&self) -> Vec<(&'static str, String)> {
        let c = &self.chosen;
        vec![
            (TIME_STEP_ACCURACY, format!("{:e}", self.accuracy)),
            (TIME_STEP_REACHED, c.reached.to_string()),
            (PILOT_VARIANTS, c.pilot_variants.to_string()),
            (PILOT_RUN_VARIANTS, c.run_variants.to_string()),
            (PILOT_VARIANT_STEPS, c.pilot_variant_steps.to_string()),
            (PILOT_SECONDS, format!("{:.6}", c.pilot_seconds)),
            (PILOT_LEVELS, self.levels_text()),
        ]
    }

    fn from_metadata(meta: &RunMetadata) -> Result<Option<Self>, DescriptionError> {
        if meta.get(TIME_STEP_RULE) != Some("auto") {
            return Ok(None);
        }
        Ok(Some(AutoStepDescription {
            accuracy: number(meta, TIME_STEP_ACCURACY)?,
            chosen: ChosenStep {
                pilot_variants: number(meta, PILOT_VARIANTS)?,
                pilot_variant_steps: number(meta, PILOT_VARIANT_STEPS)?,
                pilot_seconds: number(meta, PILOT_SECONDS)?,
                run_variants: number(meta, PILOT_RUN_VARIANTS)?,
                levels: Self::parse_levels(meta.get(PILOT_LEVELS).unwrap_or_default())?,
                reached: number(meta, TIME_STEP_REACHED)?,
            },
        }))
    }
}

/// A file's metadata lacks a key or holds a value grindmc cannot read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("metadata `{key}`: {problem}")]
pub(crate) struct DescriptionError {
    pub key: &'static str,
    pub problem: String,
}

/// Why the description of a results file could not be read: the file is
/// not readable Parquet, or its metadata is not a grindmc run's.
#[derive(Debug, thiserror::Error)]
pub(crate) enum ReadDescriptionError {
    #[error(transparent)]
    Unreadable(#[from] super::OutputError),
    #[error(transparent)]
    NotGrindmc(#[from] DescriptionError),
}

impl RunDescription {
    /// The description a results file carries, from its footer alone.
    pub(crate) fn read(path: &Path) -> Result<Self, ReadDescriptionError> {
        let metadata = super::parquet::read_metadata(path)?;
        Ok(Self::from_metadata(&metadata)?)
    }

    /// A run of `study` with `seed` over `variants` variants on `backend`/`device`.
    pub fn new(study: &Study, seed: u64, variants: u64, backend: &str, device: &str, seconds: f64) -> Self {
        RunDescription {
            version: env!("CARGO_PKG_VERSION").to_string(),
            study_name: study.name.clone(),
            study_file: study.file.display().to_string(),
            study_sha256: study.hash.clone(),
            study_content_sha256: Some(study.content_hash.clone()),
            study_toml: Some(study.text.clone()),
            schema_version: Some(RESULTS_SCHEMA_VERSION),
            results_revision: Some(RESULTS_REVISION),
            seed,
            variants,
            backend: backend.to_string(),
            device: device.to_string(),
            time_step_s: study.solver.time_step,
            warmup_steps: study.solver.warmup_steps as u64,
            steps_per_variant: study.steps_per_variant(),
            integration_seconds: seconds,
            date: utc_now(),
            sampling: None,
            estimator: None,
            shard: None,
            variant_range: None,
            study_variants: None,
            merged_shards: None,
            variant_rows: None,
            trace: None,
            sweep: None,
            tune: None,
            auto_step: AutoStepDescription::of(study),
        }
    }

    /// "study NAME (sha256 HASH), seed SEED", for messages.
    pub(crate) fn identity(&self) -> String {
        format!(
            "study {} (sha256 {}), seed {}",
            self.study_name, self.study_sha256, self.seed
        )
    }

    /// The key-value metadata written into a Parquet file.
    pub(crate) fn to_metadata(&self) -> RunMetadata {
        let mut entries: Vec<(&str, String)> = vec![
            (VERSION, self.version.clone()),
            (STUDY_NAME, self.study_name.clone()),
            (STUDY_FILE, self.study_file.clone()),
            (STUDY_SHA256, self.study_sha256.clone()),
            (SEED, self.seed.to_string()),
            (VARIANTS, self.variants.to_string()),
            (BACKEND, self.backend.clone()),
            (DEVICE, self.device.clone()),
            (TIME_STEP, self.time_step_text()),
            (WARMUP_STEPS, self.warmup_steps.to_string()),
            (STEPS_PER_VARIANT, self.steps_per_variant.to_string()),
            (INTEGRATION_SECONDS, self.integration_seconds_text()),
            (DATE, self.date.clone()),
        ];
        if let Some(h) = &self.study_content_sha256 {
            entries.push((STUDY_CONTENT_SHA256, h.clone()));
        }
        if let Some(t) = &self.study_toml {
            entries.push((STUDY_TOML, t.clone()));
        }
        if let Some(v) = self.schema_version {
            entries.push((SCHEMA_VERSION, v.to_string()));
        }
        if let Some(r) = self.results_revision {
            entries.push((RESULTS_REVISION_KEY, r.to_string()));
        }
        entries.push((
            TIME_STEP_RULE,
            if self.auto_step.is_some() { "auto" } else { "fixed" }.into(),
        ));
        if let Some(a) = &self.auto_step {
            entries.extend(a.entries());
        }
        if let Some(s) = &self.sampling {
            entries.push((SAMPLING, s.clone()));
        }
        if let Some(s) = &self.estimator {
            entries.push((ESTIMATOR, s.clone()));
        }
        if let Some(s) = self.shard {
            entries.push((SHARD, s.to_string()));
        }
        if let Some((start, end)) = self.variant_range {
            entries.push((VARIANT_START, start.to_string()));
            entries.push((VARIANT_END, end.to_string()));
        }
        if let Some(n) = self.study_variants {
            entries.push((STUDY_VARIANTS, n.to_string()));
        }
        if let Some(n) = self.merged_shards {
            entries.push((MERGED_SHARDS, n.to_string()));
        }
        if let Some(rows) = self.variant_rows {
            entries.push((VARIANT_ROWS, rows.name().to_string()));
        }
        if let Some(t) = &self.trace {
            entries.push((TRACE, t.clone()));
        }
        if let Some(s) = &self.sweep {
            entries.push((SWEEP_PARAMS, s.params.join(";")));
            entries.push((SWEEP_GRID, s.grid.clone()));
            entries.push((P_LOSS_TARGET, format!("{}", s.p_loss_target)));
            entries.push((WINDOW_SEGMENTS, s.window_segments.join(";")));
        }
        if let Some(t) = &self.tune {
            entries.push((TUNE_VERIFY_SEED, t.verify_seed.to_string()));
            entries.push((TUNE_VERIFY_VARIANTS, t.verify_variants.to_string()));
            entries.push((TUNE_EVALUATIONS, t.evaluations.to_string()));
            entries.push((TUNE_ROUNDS, t.rounds.to_string()));
            entries.push((TUNE_CONVERGED, t.converged.to_string()));
            entries.push((TUNE_MEETS_TARGETS, t.meets_targets.to_string()));
            entries.push((TUNE_SEARCH_Z, format!("{:e}", t.search_z)));
            if let Some(p) = t.verify_p_scrap {
                entries.push((TUNE_VERIFY_P_SCRAP, format!("{p:e}")));
            }
            if let Some(p) = t.part_scrap_target {
                entries.push((TUNE_PART_SCRAP_TARGET, format!("{p:e}")));
            }
        }
        RunMetadata {
            entries: entries.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
        }
    }

    /// Reads the description back from a file's key-value metadata.
    pub(crate) fn from_metadata(meta: &RunMetadata) -> Result<Self, DescriptionError> {
        let text = |key: &'static str| {
            meta.get(key).map(str::to_string).ok_or(DescriptionError {
                key,
                problem: "missing: not written by grindmc".into(),
            })
        };
        let optional = |key: &'static str| meta.get(key).map(str::to_string);
        let sweep = match optional(SWEEP_PARAMS) {
            None => None,
            Some(params) => Some(SweepDescription {
                params: params.split(';').map(str::to_string).collect(),
                grid: optional(SWEEP_GRID).unwrap_or_default(),
                p_loss_target: number(meta, P_LOSS_TARGET)?,
                window_segments: optional(WINDOW_SEGMENTS)
                    .filter(|w| !w.is_empty())
                    .map(|w| w.split(';').map(str::to_string).collect())
                    .unwrap_or_default(),
            }),
        };
        let tune = match optional_number::<u64>(meta, TUNE_VERIFY_SEED)? {
            None => None,
            Some(verify_seed) => Some(TuneDescription {
                verify_seed,
                verify_variants: number(meta, TUNE_VERIFY_VARIANTS)?,
                evaluations: number(meta, TUNE_EVALUATIONS)?,
                rounds: number(meta, TUNE_ROUNDS)?,
                converged: number(meta, TUNE_CONVERGED)?,
                meets_targets: number(meta, TUNE_MEETS_TARGETS)?,
                search_z: number(meta, TUNE_SEARCH_Z)?,
                verify_p_scrap: optional_number(meta, TUNE_VERIFY_P_SCRAP)?,
                part_scrap_target: optional_number(meta, TUNE_PART_SCRAP_TARGET)?,
            }),
        };
        let variant_range = match (
            optional_number(meta, VARIANT_START)?,
            optional_number(meta, VARIANT_END)?,
        ) {
            (Some(start), Some(end)) => Some((start, end)),
            _ => None,
        };
        Ok(RunDescription {
            version: text(VERSION)?,
            study_name: text(STUDY_NAME)?,
            study_file: text(STUDY_FILE)?,
            study_sha256: text(STUDY_SHA256)?,
            study_content_sha256: optional(STUDY_CONTENT_SHA256),
            study_toml: optional(STUDY_TOML),
            schema_version: optional_number(meta, SCHEMA_VERSION)?,
            results_revision: optional_number(meta, RESULTS_REVISION_KEY)?,
            seed: number(meta, SEED)?,
            variants: number(meta, VARIANTS)?,
            backend: text(BACKEND)?,
            device: text(DEVICE)?,
            time_step_s: number(meta, TIME_STEP)?,
            warmup_steps: number(meta, WARMUP_STEPS)?,
            steps_per_variant: number(meta, STEPS_PER_VARIANT)?,
            integration_seconds: number(meta, INTEGRATION_SECONDS)?,
            date: text(DATE)?,
            sampling: optional(SAMPLING),
            estimator: optional(ESTIMATOR),
            shard: optional(SHARD)
                .map(|s| Shard::parse(&s).map_err(|problem| DescriptionError { key: SHARD, problem }))
                .transpose()?,
            variant_range,
            study_variants: optional_number(meta, STUDY_VARIANTS)?,
            merged_shards: optional_number(meta, MERGED_SHARDS)?,
            variant_rows: optional(VARIANT_ROWS)
                .map(|s| {
                    VariantRows::parse(&s).map_err(|problem| DescriptionError {
                        key: VARIANT_ROWS,
                        problem,
                    })
                })
                .transpose()?,
            trace: optional(TRACE),
            sweep,
            tune,
            auto_step: AutoStepDescription::from_metadata(meta)?,
        })
    }

    /// The time step as written: shortest exponent form, reads back exactly.
    fn time_step_text(&self) -> String {
        format!("{:e}", self.time_step_s)
    }

    /// "fixed", or "auto: accuracy A, pilot of N variants judged Δt …".
    fn time_step_rule_text(&self) -> String {
        let Some(a) = &self.auto_step else {
            return "fixed".into();
        };
        let levels: Vec<String> = a
            .chosen
            .levels
            .iter()
            .map(|l| {
                format!(
                    "{}: {:.2} ({})",
                    crate::numbers::seconds(l.time_step),
                    l.worst_ratio,
                    l.worst
                )
            })
            .collect();
        format!(
            "auto, accuracy {}: pilot of {} variants{}; worst error per step as a share of the half-width at {} variants: {}",
            a.accuracy,
            crate::numbers::count(a.chosen.pilot_variants),
            if a.chosen.reached { "" } else { " (accuracy not reached)" },
            crate::numbers::count(a.chosen.run_variants),
            levels.join("; ")
        )
    }

    /// Integration seconds for a reader: to the hundredth (the file's
    /// metadata keeps the microseconds).
    fn integration_seconds_text(&self) -> String {
        format!("{:.2}", self.integration_seconds)
    }

    /// Label and value of every field a reader of the report wants to see.
    pub(crate) fn display_rows(&self) -> Vec<(&'static str, String)> {
        let mut rows = vec![
            ("study", self.study_name.clone()),
            ("study file", self.study_file.clone()),
            ("study file SHA-256", self.study_sha256.clone()),
            ("seed", self.seed.to_string()),
            ("variants", crate::numbers::count(self.variants)),
        ];
        if let Some(s) = &self.sampling {
            rows.push(("sampling design", s.clone()));
        }
        if let Some(s) = &self.estimator {
            rows.push(("estimator", s.clone()));
        }
        rows.extend([
            ("backend", self.backend.clone()),
            ("device / adapter", self.device.clone()),
            ("time step", crate::numbers::seconds(self.time_step_s)),
            ("time step rule", self.time_step_rule_text()),
            ("steps per variant", crate::numbers::count(self.steps_per_variant)),
            ("integration time (s)", self.integration_seconds_text()),
            ("run date", self.date.clone()),
            ("grindmc version", self.version.clone()),
        ]);
        rows
    }
}

fn parse<T: FromStr>(meta: &RunMetadata, key: &'static str) -> Option<Result<T, DescriptionError>> {
    meta.get(key).map(|v| {
        v.parse().map_err(|_| DescriptionError {
            key,
            problem: format!("`{v}` is not a number"),
        })
    })
}

fn number<T: FromStr>(meta: &RunMetadata, key: &'static str) -> Result<T, DescriptionError> {
    parse(meta, key).unwrap_or(Err(DescriptionError {
        key,
        problem: "missing: not written by grindmc".into(),
    }))
}

fn optional_number<T: FromStr>(meta: &RunMetadata, key: &'static str) -> Result<Option<T>, DescriptionError> {
    parse(meta, key).transpose()
}

/// The current time in UTC, RFC 3339, to the second.
pub(crate) fn utc_now() -> String {
    humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string()
}

const COMPARE_A: &str = "grindmc.compare_a";
const COMPARE_B: &str = "grindmc.compare_b";

/// The metadata of `compare.parquet`: grindmc's version, the date, and each
/// run's folder with its study name and SHA-256 (`DIR (study, sha256)`).
pub fn compare_metadata(a: (&Path, &RunDescription), b: (&Path, &RunDescription)) -> RunMetadata {
    let side = |(dir, d): (&Path, &RunDescription)| format!("{} ({}, {})", dir.display(), d.study_name, d.study_sha256);
    RunMetadata {
        entries: vec![
            (VERSION.to_string(), env!("CARGO_PKG_VERSION").to_string()),
            (DATE.to_string(), utc_now()),
            (COMPARE_A.to_string(), side(a)),
            (COMPARE_B.to_string(), side(b)),
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn full() -> RunDescription {
        RunDescription {
            version: "0.1.0".into(),
            study_name: "basin-mixer".into(),
            study_file: "studies/basin-mixer.toml".into(),
            study_sha256: "ab12".into(),
            study_content_sha256: Some("cd34".into()),
            study_toml: Some("[study]\nname = \"basin-mixer\" # a comment\n".into()),
            schema_version: Some(RESULTS_SCHEMA_VERSION),
            results_revision: Some(RESULTS_REVISION),
            seed: 20261213,
            variants: 4096,
            backend: "gpu+cpu".into(),
            device: "GPU x; then CPU".into(),
            time_step_s: 1.0e-4,
            warmup_steps: 4000,
            steps_per_variant: 36_000,
            integration_seconds: 12.5,
            date: "2026-12-15T09:00:00Z".into(),
            sampling: Some("sobol".into()),
            estimator: Some("importance".into()),
            shard: Some(Shard { index: 3, count: 16 }),
            variant_range: Some((768, 1024)),
            study_variants: Some(4096),
            merged_shards: Some(16),
            variant_rows: Some(VariantRows::Flagged),
            trace: Some("variant-7".into()),
            sweep: Some(SweepDescription {
                params: vec!["path.wheel_speed".into(), "path.segment[1].duration".into()],
                grid: "path.wheel_speed=28:36:3 path.segment[1].duration=0.2:0.3:2".into(),
                p_loss_target: 0.01,
                window_segments: vec!["entry-ramp".into()],
            }),
            tune: Some(TuneDescription {
                verify_seed: 20261214,
                verify_variants: 3000,
                evaluations: 187,
                rounds: 3,
                converged: true,
                meets_targets: false,
                search_z: 2.8652602385321346,
                verify_p_scrap: Some(0.0125),
                part_scrap_target: Some(0.05),
            }),
            auto_step: Some(AutoStepDescription {
                accuracy: 0.1,
                chosen: ChosenStep {
                    pilot_variants: 256,
                    pilot_variant_steps: 11_520_000,
                    pilot_seconds: 1.25,
                    run_variants: 10_000,
                    levels: vec![
                        StepLevel {
                            time_step: 1.0e-3,
                            worst_ratio: 1.75,
                            worst: "p_loss of 'left\tside'".into(),
                        },
                        StepLevel {
                            time_step: 5.0e-4,
                            worst_ratio: 0.0,
                            worst: "p_scrap of the part".into(),
                        },
                    ],
                    reached: true,
                },
            }),
        }
    }

    #[test]
    fn every_field_survives_the_metadata_round_trip() {
        let d = full();
        assert_eq!(RunDescription::from_metadata(&d.to_metadata()), Ok(d));
        let mut minimal = full();
        (
            minimal.sampling,
            minimal.estimator,
            minimal.shard,
            minimal.variant_range,
        ) = (None, None, None, None);
        (
            minimal.study_variants,
            minimal.merged_shards,
            minimal.trace,
            minimal.sweep,
        ) = (None, None, None, None);
        (minimal.tune, minimal.auto_step) = (None, None);
        assert_eq!(RunDescription::from_metadata(&minimal.to_metadata()), Ok(minimal));
    }

    #[test]
    fn missing_and_unreadable_keys_are_named() {
        let mut meta = full().to_metadata();
        meta.entries.retain(|(k, _)| k != SEED);
        assert_eq!(RunDescription::from_metadata(&meta).unwrap_err().key, SEED);
        let mut meta = full().to_metadata();
        for (k, v) in &mut meta.entries {
            if k == VARIANTS {
                *v = "many".into();
            }
        }
        let err = RunDescription::from_metadata(&meta).unwrap_err();
        assert_eq!(err.key, VARIANTS);
        assert!(err.problem.contains("many"), "{}", err.problem);
    }

    #[test]
    fn shards_parse_as_k_of_n() {
        assert_eq!(Shard::parse("0/1"), Ok(Shard::WHOLE));
        assert_eq!(Shard::parse("15/16"), Ok(Shard { index: 15, count: 16 }));
        for bad in ["16/16", "1/0", "a/2", "3", "-1/4"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        assert_eq!(Shard { index: 2, count: 8 }.to_string(), "2/8");
    }
}
