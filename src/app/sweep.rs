//! `grindmc sweep`: the study's statistics over a grid of one or two design
//! parameters (wheel speed, a segment's duration or planned intersection,
//! …), written to `DIR/sweep.parquet` (one row per grid point and segment).
//! The question it answers: which settings keep every segment in contact
//! and under its force limit.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use super::progress::format_duration;
use super::rare::{run_rare, RareOptions, RareReport};
use super::{simulate, RunError};
use crate::engine::Engine;
use crate::output::checksums::{forget_in_manifest, record_in_manifest};
use crate::output::description::VariantRows;
use crate::output::description::{RunDescription, SweepDescription};
use crate::output::files::SWEEP_FILE;
use crate::output::path_segments::PathSegments;
use crate::output::sweep::{read_sweep, write_sweep, SweepRow, SweepTable};
use crate::output::OutputError;
use crate::stats::rare::Status;
use crate::stats::{PartStats, SegmentStats};
use crate::study::{Design, Estimator, SegmentTargets, Solver, Study, StudyError};

/// One swept parameter: `KEY=START:STOP:COUNT`, COUNT values evenly spaced
/// from START to STOP inclusive, in the study file's units.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamSpec {
    pub key: String,
    pub start: f64,
    pub stop: f64,
    pub count: usize,
}

impl ParamSpec {
    /// The grid values of this parameter.
    pub fn values(&self) -> Vec<f64> {
        if self.count == 1 {
            return vec![self.start];
        }
        (0..self.count)
            .map(|k| {
                let n = (self.count - 1) as f64;
                let v = (self.start * (n - k as f64) + self.stop * k as f64) / n;
                // To 12 significant digits, so 27.8:35.8:3 gives 31.8, not 31.799999999999997.
                format!("{v:.11e}").parse().unwrap_or(v)
            })
            .collect()
    }
}

impl FromStr for ParamSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let form = "expected KEY=START:STOP:COUNT, for example path.wheel_speed=25:35:5";
        let (key, range) = s.split_once('=').ok_or_else(|| format!("`{s}`: {form}"))?;
        let parts: Vec<&str> = range.split(':').collect();
        if key.trim().is_empty() || parts.len() != 3 {
            return Err(format!("`{s}`: {form}"));
        }
        let number = |what: &str, v: &str| {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("`{s}`: {what} `{v}` is not a finite number ({form})"))
        };
        let start = number("START", parts[0])?;
        let stop = number("STOP", parts[1])?;
        let count: usize = parts[2]
            .trim()
            .parse()
            .ok()
            .filter(|&c| (1..=1000).contains(&c))
            .ok_or_else(|| format!("`{s}`: COUNT `{}` must be a whole number from 1 to 1000", parts[2]))?;
        if count > 1 && start == stop {
            return Err(format!("`{s}`: START equals STOP, so COUNT must be 1"));
        }
        Ok(ParamSpec {
            key: key.trim().to_string(),
            start,
            stop,
            count,
        })
    }
}

/// The swept key that sets each grid point's own time step (recorded per
/// point in its column of sweep.parquet) instead of the command's one.
pub const TIME_STEP_KEY: &str = "solver.time_step";

/// Keys a sweep cannot vary, with what to use instead: the run-level
/// settings every grid point shares (the sweep's own options).
const FIXED_PREFIXES: [(&str, &str); 3] = [
    (
        "study.",
        "the study's name, seed, variant count and estimator are the sweep's own (--seed, --variants, --estimator)",
    ),
    (
        "sampling.",
        "every grid point samples by plain Monte Carlo (or by --estimator's draws) with the same seed",
    ),
    ("solver.", "of the solver, only solver.time_step can be swept"),
];

/// Refuses a `--param` key the sweep would accept and then not apply.
fn check_sweepable(key: &str) -> Result<(), String> {
    if key == TIME_STEP_KEY {
        return Ok(());
    }
    match FIXED_PREFIXES.iter().find(|(prefix, _)| key.starts_with(prefix)) {
        Some((_, why)) => Err(format!(
            "cannot be swept: {why}. A sweep varies a number of the robot, machine, path, tolerances or targets tables (docs/study-keys.md lists them), or solver.time_step"
        )),
        None => Ok(()),
    }
}

/// True when the sweep varies the time step itself.
pub fn sweeps_time_step(params: &[ParamSpec]) -> bool {
    params.iter().any(|p| p.key == TIME_STEP_KEY)
}

/// A sweep failed.
#[derive(Debug, thiserror::Error)]
pub(crate) enum SweepError {
    /// The parameter does not name a value of the study file.
    #[error("{file}: --param {key}: {message}")]
    Key {
        file: PathBuf,
        key: String,
        message: String,
    },
    /// The study file could not be read or re-written as TOML for the grid points.
    #[error("{file}: {message}")]
    Read { file: PathBuf, message: String },
    /// The study with a grid point's values is not valid.
    #[error("grid point {point} ({values}): {source}")]
    Point {
        point: usize,
        values: String,
        source: Box<StudyError>,
    },
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(transparent)]
    Output(#[from] OutputError),
}

/// Sets `key` (the study's key syntax, e.g. `path.segment[3].duration` or
/// `machine.kt`) to `value` in the study's TOML document. The key's parent
/// must exist; a distribution at the key is replaced by the fixed value.
pub(crate) fn set_key(doc: &mut toml::Table, key: &str, value: f64) -> Result<(), String> {
    let tokens: Vec<&str> = key.split('.').collect();
    let mut table = doc;
    for (n, token) in tokens.iter().enumerate() {
        let last = n + 1 == tokens.len();
        let (name, index) = match token.split_once('[') {
            Some((name, rest)) => {
                let idx = rest
                    .strip_suffix(']')
                    .and_then(|i| i.parse::<usize>().ok())
                    .ok_or_else(|| format!("`{token}`: an index is written name[K] with K a whole number"))?;
                (name, Some(idx))
            }
            None => (*token, None),
        };
        let done = tokens[..n].join(".");
        let at = if done.is_empty() {
            "the top level".to_string()
        } else {
            format!("`{done}`")
        };
        match (index, last) {
            (None, true) => {
                if let Some(existing) = table.get(name) {
                    if !(existing.is_float() || existing.is_integer() || existing.is_table()) {
                        return Err(format!("`{key}` is not a number or a distribution in the study"));
                    }
                }
                table.insert(name.to_string(), toml::Value::Float(value));
                return Ok(());
            }
            (None, false) => {
                table = table
                    .get_mut(name)
                    .and_then(|v| v.as_table_mut())
                    .ok_or_else(|| format!("there is no table `{name}` in {at}"))?;
            }
            (Some(i), _) => {
                let array = table
                    .get_mut(name)
                    .and_then(|v| v.as_array_mut())
                    .ok_or_else(|| format!("there is no array `{name}` in {at}"))?;
                let len = array.len();
                let item = array.get_mut(i).ok_or_else(|| {
                    format!(
                        "`{name}` has {len} entries (index 0 to {}), not {i}",
                        len.saturating_sub(1)
                    )
                })?;
                if last {
                    return Err(format!("`{key}` names a whole entry, not a value"));
                }
                table = item
                    .as_table_mut()
                    .ok_or_else(|| format!("`{name}[{i}]` is not a table"))?;
            }
        }
    }
    Err(format!("`{key}` is empty"))
}

/// Every grid point: the values of the parameters, the first varying fastest.
pub fn grid(params: &[ParamSpec]) -> Vec<Vec<f64>> {
    let axes: Vec<Vec<f64>> = params.iter().map(ParamSpec::values).collect();
    let total: usize = axes.iter().map(Vec::len).product();
    (0..total)
        .map(|mut n| {
            axes.iter()
                .map(|axis| {
                    let v = axis[n % axis.len()];
                    n /= axis.len();
                    v
                })
                .collect()
        })
        .collect()
}

/// The study of each grid point with the point's parameter values.
pub(crate) type PointStudies = Vec<(Vec<f64>, Study)>;

/// The studies of every grid point, validated before anything runs.
pub(crate) fn point_studies(file: &Path, params: &[ParamSpec]) -> Result<(Study, PointStudies), SweepError> {
    let base = Study::load(file).map_err(|source| SweepError::Point {
        point: 0,
        values: "the study as written".into(),
        source: Box::new(source),
    })?;
    let text = std::fs::read_to_string(file).map_err(|e| SweepError::Read {
        file: file.to_path_buf(),
        message: e.to_string(),
    })?;
    let doc: toml::Table = text.parse().map_err(|e: toml::de::Error| SweepError::Read {
        file: file.to_path_buf(),
        message: e.to_string(),
    })?;
    for p in params {
        check_sweepable(&p.key).map_err(|message| SweepError::Key {
            file: file.to_path_buf(),
            key: p.key.clone(),
            message,
        })?;
    }
    let mut studies = Vec::new();
    for (point, values) in grid(params).into_iter().enumerate() {
        let mut edited = doc.clone();
        for (p, &v) in params.iter().zip(&values) {
            set_key(&mut edited, &p.key, v).map_err(|message| SweepError::Key {
                file: file.to_path_buf(),
                key: p.key.clone(),
                message,
            })?;
        }
        let edited_text = toml::to_string(&edited).map_err(|e| SweepError::Read {
            file: file.to_path_buf(),
            message: e.to_string(),
        })?;
        let study = Study::parse(file, &edited_text, base.hash.clone()).map_err(|source| SweepError::Point {
            point,
            values: describe(params, &values),
            source: Box::new(source),
        })?;
        studies.push((values, study));
    }
    Ok((base, studies))
}

fn describe(params: &[ParamSpec], values: &[f64]) -> String {
    params
        .iter()
        .zip(values)
        .map(|(p, v)| format!("{} = {v}", p.key))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The share target of a judged segment that has none of its own and none
/// from the command line: 1 % (`p_over` at 1 % is `fn_max_p99` at the
/// limit).
pub const DEFAULT_WINDOW_TARGET: f64 = 0.01;

/// The targets a sweep's window is judged by: a grid point is inside when
/// every one is demonstrated at 95 %, outside when one fails, undecided
/// otherwise (docs/commands.md).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WindowRule {
    /// `--p-loss-target`, `--p-over-target`, `--p-under-target`: each
    /// replaces the study's target of that share on every judged segment it
    /// applies to (`p_loss` on contact segments, `p_over` where there is
    /// an `fn_max_limit`, `p_under` on contact segments with an
    /// `fn_min_limit`).
    pub p_loss: Option<f64>,
    pub p_over: Option<f64>,
    pub p_under: Option<f64>,
    /// `--segment`: only these segments are judged (and not the part);
    /// empty: every segment and the part.
    pub segments: Vec<String>,
}

impl WindowRule {
    /// The `p_loss` target of a contact segment without its own.
    pub fn p_loss_default(&self) -> f64 {
        self.p_loss.unwrap_or(DEFAULT_WINDOW_TARGET)
    }

    /// The targets of every segment of `study` and the part's scrap target
    /// as the window judges them: the command line's, else the study's,
    /// else [`DEFAULT_WINDOW_TARGET`] wherever the share applies; none on
    /// a segment that is not judged.
    pub(crate) fn targets(&self, study: &Study) -> (Vec<SegmentTargets>, Option<f64>) {
        let judged = |name: &String| self.segments.is_empty() || self.segments.contains(name);
        let pick = |cli: Option<f64>, own: Option<f64>, applies: bool| {
            cli.filter(|_| applies)
                .or(own)
                .or(applies.then_some(DEFAULT_WINDOW_TARGET))
        };
        let targets = study
            .segments
            .iter()
            .map(|s| match judged(&s.name) {
                false => SegmentTargets::default(),
                true => SegmentTargets {
                    p_loss: pick(self.p_loss, s.targets.p_loss, s.expect_contact),
                    p_over: pick(self.p_over, s.targets.p_over, s.fn_max_limit.is_some()),
                    p_under: pick(
                        self.p_under,
                        s.targets.p_under,
                        s.expect_contact && s.fn_min_limit.is_some(),
                    ),
                },
            })
            .collect();
        let scrap = study.part_scrap_target.filter(|_| self.segments.is_empty());
        (targets, scrap)
    }
}

/// A grid point's statistics: the segments', the part's, and per
/// segment what the estimator could not resolve (empty for plain Monte
/// Carlo), from the run of the estimator the sweep uses.
struct PointResults {
    stats: Vec<SegmentStats>,
    part: PartStats,
    notes: Vec<String>,
    seconds: f64,
}

/// A grid point by plain Monte Carlo, or by `estimator` with `variants`
/// as its budget (docs/model.md §15).
fn run_point(
    study: &Study,
    engine: &dyn Engine,
    seed: u64,
    variants: u64,
    estimator: Estimator,
    show_progress: bool,
) -> Result<PointResults, RunError> {
    if estimator == Estimator::Mc {
        let results = simulate(study, engine, seed, variants, show_progress)?;
        return Ok(PointResults {
            notes: vec![String::new(); results.stats.len()],
            stats: results.stats,
            part: results.part,
            seconds: results.seconds,
        });
    }
    let opts = RareOptions {
        estimator,
        seed,
        variants,
        rel_error: None,
        until_decided: false,
        keep: VariantRows::None,
    };
    let report = run_rare(study, engine, &opts)?;
    let (stats, part, notes) = rare_statistics(study, &report);
    Ok(PointResults {
        stats,
        part,
        notes,
        seconds: report.seconds,
    })
}

/// A rare-event run's shares as a sweep's rows hold them: each share with
/// the estimator's interval; a bound (no failing draw) without an
/// estimate, its interval `[0, bound]`; the interval left out (null: the
/// target undecided) where the diagnostics distrust it; both said in the
/// segment's note; `fn_max_p99` and `fn_min_p01` from the far
/// tails where importance sampling resolves them.
fn rare_statistics(study: &Study, report: &RareReport) -> (Vec<SegmentStats>, PartStats, Vec<String>) {
    let path = PathSegments::of(study);
    let (n, failed) = (report.evaluations, report.failed);
    let share = |segment: Option<usize>, name: &str, notes: &mut Vec<String>| -> [Option<f64>; 3] {
        let Some(e) = report.estimate(segment, name) else {
            return [None; 3];
        };
        match &e.status {
            Status::Untrusted(why) => {
                notes.push(format!("{name}: {why}"));
                [Some(e.p), None, None]
            }
            Status::Bound => {
                notes.push(format!("{name}: below {:.3e} (no failing draw: a bound)", e.hi));
                [None, Some(0.0), Some(e.hi)]
            }
            Status::Resolved => [Some(e.p), Some(e.lo), Some(e.hi)],
        }
    };
    let tail = |j: usize, name: &str| {
        report
            .tails
            .iter()
            .find(|t| t.segment == j && t.quantile == name && t.tail.status == Status::Resolved)
            .map(|t| t.tail.value)
    };
    let mut stats = Vec::new();
    let mut notes = Vec::new();
    for j in 0..study.segments.len() {
        let mut why = Vec::new();
        let [p_loss, p_loss_lo, p_loss_hi] = share(Some(j), "p_loss", &mut why);
        let [p_over, p_over_lo, p_over_hi] = share(Some(j), "p_over", &mut why);
        let [p_under, p_under_lo, p_under_hi] = share(Some(j), "p_under", &mut why);
        stats.push(SegmentStats {
            n_variants: n,
            n_failed: failed,
            p_loss,
            p_loss_lo,
            p_loss_hi,
            p_over,
            p_over_lo,
            p_over_hi,
            p_under,
            p_under_lo,
            p_under_hi,
            fn_max_limit: path.fn_max_limit[j],
            fn_min_limit: path.fn_min_limit[j],
            fn_max_p99: tail(j, "fn_max_p99"),
            fn_min_p01: tail(j, "fn_min_p01"),
            ..SegmentStats::default()
        });
        notes.push(why.join("; "));
    }
    let mut why = Vec::new();
    let [p_scrap, p_scrap_lo, p_scrap_hi] = share(None, "p_scrap", &mut why);
    if !why.is_empty() {
        for note in notes.iter_mut() {
            let part = format!("part {}", why.join("; "));
            *note = if note.is_empty() {
                part
            } else {
                format!("{note}; {part}")
            };
        }
    }
    let part = PartStats {
        n_variants: n,
        n_failed: failed,
        p_scrap,
        p_scrap_lo,
        p_scrap_hi,
        ..PartStats::default()
    };
    (stats, part, notes)
}

/// What a sweep produced.
pub(crate) struct SweepResult {
    pub path: PathBuf,
    pub table: SweepTable,
}

/// Runs every grid point of `points` ([`point_studies`]) with `variants`
/// variants (plain Monte Carlo, the same seed, so the points differ only
/// in the swept values; or `estimator` with `variants` as each point's
/// budget) and writes `out/sweep.parquet`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_sweep(
    points: (Study, PointStudies),
    params: &[ParamSpec],
    variants: u64,
    seed: Option<u64>,
    estimator: Estimator,
    rule: &WindowRule,
    engine: &dyn Engine,
    solver: &Solver,
    out: &Path,
    show_progress: bool,
) -> Result<SweepResult, SweepError> {
    let (mut base, studies) = points;
    // Every point at the step the command chose for the study as written,
    // unless the step is what is swept: then each point keeps its own.
    let own_step = sweeps_time_step(params);
    let stepped = |study: &Study| -> Result<Study, SweepError> {
        if own_step {
            return Ok(study.clone());
        }
        let mut s = study
            .at_time_step(solver.time_step)
            .map_err(|e| SweepError::Run(e.into()))?;
        s.solver.step_rule = solver.step_rule.clone();
        Ok(s)
    };
    base = stepped(&base)?;
    let studies = studies
        .into_iter()
        .map(|(values, study)| Ok((values, stepped(&study)?)))
        .collect::<Result<PointStudies, SweepError>>()?;
    let seed = seed.unwrap_or(base.seed);
    let mut rows: Vec<SweepRow> = Vec::new();
    let mut seconds = 0.0;
    let total = studies.len();
    let started = std::time::Instant::now();
    for (point, (values, study)) in studies.iter().enumerate() {
        let results = run_point(study, engine, seed, variants, estimator, show_progress)?;
        seconds += results.seconds;
        let elapsed = started.elapsed().as_secs_f64();
        let eta = elapsed / (point + 1) as f64 * (total - point - 1) as f64;
        eprintln!(
            "{}point {point} done ({} of {total}; elapsed {}, ETA {}): {}: {:.1} s, largest p_loss {}",
            if show_progress {
                String::new()
            } else {
                format!("{} ", crate::output::description::utc_now())
            },
            point + 1,
            format_duration(elapsed),
            format_duration(eta),
            describe(params, values),
            results.seconds,
            results
                .stats
                .iter()
                .zip(&study.segments)
                .filter(|(_, s)| s.expect_contact)
                .filter_map(|(st, _)| st.p_loss)
                .fold(0.0f64, f64::max)
        );
        let (targets, scrap_target) = rule.targets(study);
        for (((j, stats), targets), note) in results.stats.into_iter().enumerate().zip(targets).zip(results.notes) {
            rows.push(SweepRow {
                point: point as u32,
                values: values.clone(),
                segment: j,
                stats,
                targets,
                part: results.part.clone(),
                scrap_target,
                estimator: estimator.name(),
                note,
            });
        }
    }
    let info = engine.info();
    let mut description = RunDescription::new(&base, seed, variants, &info.backend, &info.device, seconds);
    description.sampling = Some(Design::Mc.name().into());
    description.estimator = (estimator != Estimator::Mc).then(|| estimator.name().into());
    description.sweep = Some(SweepDescription {
        params: params.iter().map(|p| p.key.clone()).collect(),
        grid: params
            .iter()
            .map(|p| format!("{}={}:{}:{}", p.key, p.start, p.stop, p.count))
            .collect::<Vec<_>>()
            .join(" "),
        p_loss_target: rule.p_loss_default(),
        window_segments: rule.segments.clone(),
    });
    let meta = description.to_metadata();
    std::fs::create_dir_all(out).map_err(|source| {
        SweepError::Output(OutputError::Io {
            path: out.to_path_buf(),
            source,
        })
    })?;
    forget_in_manifest(out, &[SWEEP_FILE])?;
    let keys: Vec<String> = params.iter().map(|p| p.key.clone()).collect();
    let path = write_sweep(out, &keys, &base, &rows, &meta)?;
    record_in_manifest(out, &[SWEEP_FILE])?;
    let table = read_sweep(&path)?;
    Ok(SweepResult { path, table })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::rare::RareEvents;
    use crate::stats::rare::RareEstimate;

    /// A rare-event point's rows: a resolved share keeps its interval, a
    /// bound has no estimate and the interval `[0, bound]`, an untrusted share keeps its estimate without
    /// an interval (so its target is undecided) and says why in the note;
    /// the part's untrusted scrap share is named on every row.
    #[test]
    fn untrusted_estimates_lose_their_interval_and_say_why() {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/validation/case5-rare-static.toml");
        let study = Study::load(&file).unwrap();
        let events = RareEvents::of(&PathSegments::of(&study));
        let estimate = |p: f64, status: Status| RareEstimate {
            p,
            lo: p / 2.0,
            hi: 2.0 * p,
            cov: 0.3,
            hits: 5,
            ess: 5.0,
            status,
        };
        let estimates: Vec<RareEstimate> = events
            .labels
            .iter()
            .map(|&(_, share)| match share {
                "p_loss" | "p_part_loss" => RareEstimate {
                    p: 0.0,
                    lo: 0.0,
                    hi: 1e-3,
                    ..estimate(0.0, Status::Bound)
                },
                "p_under" => estimate(1e-6, Status::Untrusted("too few".into())),
                "p_scrap" => estimate(2e-6, Status::Untrusted("few".into())),
                _ => estimate(3e-6, Status::Resolved),
            })
            .collect();
        let report = RareReport {
            estimator: Estimator::Importance,
            events,
            estimates,
            design_points: Vec::new(),
            tails: Vec::new(),
            variants: Default::default(),
            evaluations: 100,
            failed: 1,
            method: String::new(),
            info: crate::engine::BackendInfo {
                backend: "cpu".into(),
                device: "test".into(),
            },
            seconds: 0.0,
        };
        let (stats, part, notes) = rare_statistics(&study, &report);
        let s = &stats[0];
        assert_eq!((s.p_loss, s.p_loss_lo, s.p_loss_hi), (None, Some(0.0), Some(1e-3)));
        assert_eq!((s.p_under, s.p_under_lo, s.p_under_hi), (Some(1e-6), None, None));
        assert_eq!(s.p_over, None, "case 5 has no fn_max_limit");
        assert_eq!((s.n_variants, s.n_failed), (100, 1));
        assert_eq!(s.fn_min_limit, Some(13.0761));
        assert_eq!(
            (part.p_scrap, part.p_scrap_lo, part.p_scrap_hi),
            (Some(2e-6), None, None)
        );
        assert_eq!(
            notes,
            ["p_loss: below 1.000e-3 (no failing draw: a bound); p_under: too few; part p_scrap: few"]
        );
    }

    /// A contact segment without force limits is judged on its contact
    /// loss only: no `p_over` or `p_under` target where the share cannot
    /// be measured (it would stay undecided for ever); the command line's
    /// `p_loss` target replaces the default.
    #[test]
    fn a_share_without_its_limit_gets_no_target() {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/validation/case3-static.toml");
        let study = Study::load(&file).unwrap();
        assert!(study.segments[0].expect_contact && study.segments[0].fn_min_limit.is_none());
        let (targets, scrap) = WindowRule::default().targets(&study);
        assert_eq!(
            targets,
            [SegmentTargets {
                p_loss: Some(DEFAULT_WINDOW_TARGET),
                p_over: None,
                p_under: None,
            }]
        );
        assert_eq!(scrap, None);
        let rule = WindowRule {
            p_loss: Some(0.2),
            p_under: Some(0.3),
            ..WindowRule::default()
        };
        assert_eq!(rule.targets(&study).0[0].p_loss, Some(0.2));
        assert_eq!(rule.targets(&study).0[0].p_under, None, "no fn_min_limit: not applied");
    }
}
