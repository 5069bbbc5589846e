//! `--estimator importance` and `--estimator subset` (docs/model.md §15):
//! the study's failure regions (every segment's contact loss, over-force
//! and under-force) as margins of the engine's outcomes, the estimators
//! of [`crate::stats::rare`] run on the engine, and the results written
//! as `estimates.parquet` and `design_points.parquet`.
//!
//! The variants are integrated unchanged by either engine: the estimators
//! choose points of the inputs' standard normal space, and the weights
//! (importance sampling) or levels (subset simulation) stay on the host.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::RunError;
use crate::engine::{BackendInfo, Control, Engine};
use crate::model::{SegmentMetrics, VariantOutcome};
use crate::output::checksums::{forget_in_manifest, record_in_manifest};
use crate::output::description::RunDescription;
use crate::output::description::VariantRows;
use crate::output::estimates::{
    write_estimates, write_rare_variants, DesignPointRow, EstimateRow, ForceTailRow, RareTables, RareVariantTables,
};
use crate::output::files::{DESIGN_POINTS_FILE, ESTIMATES_FILE, FORCE_TAILS_FILE, SAMPLES_FILE, VARIANTS_FILE};
use crate::output::path_segments::{PathSegments, TARGETED_SHARES};
use crate::sampling::{sample_from_normals, Sample};
use crate::stats::rare::importance::{importance_sampling, ImportanceResult, ImportanceSettings};
use crate::stats::rare::subset::{subset_simulation, SubsetSettings};
use crate::stats::rare::tails::TailQuantile;
use crate::stats::rare::{Event, LimitStates, Margins, RareEstimate, Status};
use crate::stats::verdict::{judge, sequential_z, Verdict};
use crate::stats::Z95;
use crate::study::{Estimator, Study};

/// The three ways a segment can fail, as `segments.parquet` names their shares.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Share {
    Loss,
    Over,
    Under,
}

impl Share {
    pub fn column(self) -> &'static str {
        match self {
            Share::Loss => "p_loss",
            Share::Over => "p_over",
            Share::Under => "p_under",
        }
    }
}

/// One failure region: a segment and a way to fail there.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Region {
    pub segment: usize,
    pub share: Share,
}

pub use crate::output::estimates::PART_SHARES;

/// What is estimated: the regions (one per segment and share the study
/// publishes) and the events, each a region or one of the part's unions.
#[derive(Clone, Debug, PartialEq)]
pub struct RareEvents {
    pub regions: Vec<Region>,
    pub events: Vec<Event>,
    /// Per event: its segment (`None` for the part's) and share column.
    pub labels: Vec<(Option<usize>, &'static str)>,
    /// The part's scrap share: the union subset simulation drives on.
    pub scrap: Event,
}

impl RareEvents {
    /// Every segment's p_loss, and p_over and p_under where it has the
    /// limit; then the part's four unions, those that have a region.
    pub fn of(path: &PathSegments) -> RareEvents {
        let mut regions = Vec::new();
        for j in 0..path.names.len() {
            regions.push(Region {
                segment: j,
                share: Share::Loss,
            });
            if path.fn_max_limit[j].is_some() {
                regions.push(Region {
                    segment: j,
                    share: Share::Over,
                });
            }
            if path.fn_min_limit[j].is_some() {
                regions.push(Region {
                    segment: j,
                    share: Share::Under,
                });
            }
        }
        let mut events: Vec<Event> = (0..regions.len()).map(Event::region).collect();
        let mut labels: Vec<(Option<usize>, &'static str)> =
            regions.iter().map(|r| (Some(r.segment), r.share.column())).collect();
        let member = |keep: &dyn Fn(&Region) -> bool| -> Vec<usize> {
            regions
                .iter()
                .enumerate()
                .filter(|(_, r)| keep(r))
                .map(|(i, _)| i)
                .collect()
        };
        let part_loss = member(&|r| r.share == Share::Loss && path.expect_contact[r.segment]);
        let part_over = member(&|r| r.share == Share::Over);
        let part_under = member(&|r| r.share == Share::Under);
        let mut scrap: Vec<usize> = [part_loss.clone(), part_over.clone(), part_under.clone()].concat();
        scrap.sort_unstable();
        for (name, members) in PART_SHARES
            .iter()
            .zip([part_loss, part_over, part_under, scrap.clone()])
        {
            if !members.is_empty() {
                events.push(Event { regions: members });
                labels.push((None, name));
            }
        }
        RareEvents {
            regions,
            events,
            labels,
            scrap: Event { regions: scrap },
        }
    }
}

/// A region's margin on one segment's metrics, N: below 0 exactly where
/// the variant fails there as the plain Monte Carlo statistics count it.
/// Contact loss: `fn_min` while contact holds, minus the time without
/// contact (s, as N: only its sign matters) once it is lost; over-force
/// `fn_max_limit − fn_max`; under-force `fn_min − fn_min_limit`.
pub fn margin(share: Share, path: &PathSegments, segment: usize, m: &SegmentMetrics) -> f64 {
    match share {
        Share::Loss if m.lost => -m.loss_time.max(f64::MIN_POSITIVE),
        Share::Loss => m.fn_min.max(0.0),
        Share::Over => path.fn_max_limit[segment].map_or(f64::INFINITY, |limit| limit - m.fn_max),
        Share::Under => path.fn_min_limit[segment].map_or(f64::INFINITY, |limit| {
            if m.fn_min < limit {
                (m.fn_min - limit).min(-f64::MIN_POSITIVE)
            } else {
                m.fn_min - limit
            }
        }),
    }
}

/// How a rare-event run used a variant, as `samples.parquet`'s `phase` names it.
pub const PHASE_STAGE: &str = "stage";
pub const PHASE_ESTIMATE: &str = "estimate";
pub const PHASE_LEVEL: &str = "level";

/// Every variant a rare-event run integrated, in order: its sampled
/// inputs, how the estimator used it and (importance sampling's estimate
/// draws) its log likelihood ratio, and the rows `--keep` keeps of its
/// metrics, for `samples.parquet` and `variants.parquet`.
#[derive(Clone, Debug, Default)]
pub struct RareVariants {
    pub samples: Vec<Sample>,
    /// `PHASE_STAGE` (a cross-entropy stage), `PHASE_ESTIMATE` (a draw of
    /// importance sampling's estimate) or `PHASE_LEVEL` (subset simulation).
    pub phases: Vec<&'static str>,
    /// log(φ(z)/q(z)) of an estimate draw; `None` elsewhere (a stage's
    /// draws are not weighted in any estimate, subset simulation's are
    /// chained, not weighted).
    pub log_weights: Vec<Option<f64>>,
    /// The kept variants' outcomes (their surface probes dropped).
    pub outcomes: Vec<VariantOutcome>,
}

/// The engine as the estimators see it; it also keeps, per region, the
/// failing point of least |z| seen (the design point's estimate), and
/// every variant's inputs and the outcomes `keep` keeps.
struct EngineStates<'a> {
    study: &'a Study,
    engine: &'a dyn Engine,
    path: &'a PathSegments,
    regions: &'a [Region],
    next_index: u64,
    failed: u64,
    design: Vec<Option<(f64, Vec<f64>)>>,
    keep: VariantRows,
    points: Vec<Vec<f64>>,
    variants: RareVariants,
}

impl EngineStates<'_> {
    fn margins(&self, outcome: &VariantOutcome) -> Margins {
        if outcome.failure.is_some() {
            return None;
        }
        Some(
            self.regions
                .iter()
                .map(|r| margin(r.share, self.path, r.segment, &outcome.segments[r.segment]))
                .collect(),
        )
    }

    fn remember_design_points(&mut self, z: &[f64], margins: &[f64]) {
        let norm2: f64 = z.iter().map(|x| x * x).sum();
        for (best, &g) in self.design.iter_mut().zip(margins) {
            if g < 0.0 && best.as_ref().is_none_or(|(b, _)| norm2 < *b) {
                *best = Some((norm2, z.to_vec()));
            }
        }
    }
}

impl LimitStates for EngineStates<'_> {
    type Error = RunError;

    fn dimension(&self) -> usize {
        self.study.inputs.len()
    }

    fn regions(&self) -> usize {
        self.regions.len()
    }

    fn evaluate(&mut self, points: &[Vec<f64>]) -> Result<Vec<Margins>, RunError> {
        let first = self.next_index;
        self.next_index += points.len() as u64;
        let samples: Vec<_> = points
            .iter()
            .enumerate()
            .map(|(i, z)| sample_from_normals(self.study, first + i as u64, z))
            .collect();
        let control = Control {
            progress: &|_| {},
            stop: crate::interrupt::flag(),
        };
        let outcomes = self.engine.integrate(self.study, &samples, control)?;
        let margins: Vec<Margins> = outcomes.iter().map(|o| self.margins(o)).collect();
        for (z, m) in points.iter().zip(&margins) {
            match m {
                Some(m) => self.remember_design_points(z, m),
                None => self.failed += 1,
            }
        }
        for (mut outcome, m) in outcomes.into_iter().zip(&margins) {
            let flagged = m.as_ref().is_none_or(|m| m.iter().any(|&g| g < 0.0));
            let kept = match self.keep {
                VariantRows::All => true,
                VariantRows::Flagged => flagged,
                VariantRows::None => false,
            };
            if kept {
                outcome.probes = Vec::new();
                self.variants.outcomes.push(outcome);
            }
        }
        self.points.extend(points.iter().cloned());
        self.variants.samples.extend(samples);
        Ok(margins)
    }
}

/// How a rare-event run is asked for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RareOptions {
    pub estimator: Estimator,
    pub seed: u64,
    /// Engine variants at most, the stages' or levels' included.
    pub variants: u64,
    /// `--rel-error`: stop once every share's relative half-width is below it.
    pub rel_error: Option<f64>,
    /// `--until-decided`: stop once every target is decided.
    pub until_decided: bool,
    /// `--keep`: the variants whose metrics `variants.parquet` keeps.
    pub keep: VariantRows,
}

/// A failure region's most likely failing input combination: the failing
/// point of least distance β from the origin of the normal space that the
/// run saw, its inputs in SI units, and each input's importance factor
/// αᵢ² = zᵢ²/β² (the share of β² it carries; they sum to 1).
#[derive(Clone, Debug, PartialEq)]
pub struct DesignPoint {
    pub region: Region,
    pub beta: f64,
    pub normals: Vec<f64>,
    pub values: Vec<f64>,
}

impl DesignPoint {
    pub fn importance(&self) -> Vec<f64> {
        let b2 = self.beta * self.beta;
        self.normals
            .iter()
            .map(|z| if b2 > 0.0 { z * z / b2 } else { 0.0 })
            .collect()
    }
}

/// The far-tail levels of the force envelope: the share of parts beyond
/// the quantile, and the quantile's suffix for fn_max (above) and fn_min
/// (below), as `segments.parquet` names `fn_max_p99` and `fn_min_p01`.
pub const TAIL_LEVELS: [(f64, &str, &str); 3] = [
    (1e-2, "p99", "p01"),
    (1e-4, "p9999", "p0001"),
    (1e-6, "p999999", "p000001"),
];

/// One far-tail quantile of a segment's force, N.
#[derive(Clone, Debug, PartialEq)]
pub struct ForceTail {
    pub segment: usize,
    /// `fn_max_p9999` and the like.
    pub quantile: String,
    pub tail: TailQuantile,
}

/// The force envelope's far tails from importance sampling's weighted
/// draws (docs/model.md §15.1): fn_max where a segment has an over-force
/// region (`fn_max = fn_max_limit − margin`, so its upper quantile is the
/// limit minus the margin's lower one), fn_min where it has an under-force
/// region (`fn_min = fn_min_limit + margin`), at every [`TAIL_LEVELS`].
fn force_tails(path: &PathSegments, regions: &[Region], result: &ImportanceResult) -> Vec<ForceTail> {
    let mut tails = Vec::new();
    for (r, region) in regions.iter().enumerate() {
        let (limit, name, sign) = match region.share {
            Share::Over => (path.fn_max_limit[region.segment], "fn_max", -1.0),
            Share::Under => (path.fn_min_limit[region.segment], "fn_min", 1.0),
            Share::Loss => continue,
        };
        let Some(limit) = limit else { continue };
        for (level, above, below) in TAIL_LEVELS {
            let q = result.margin_quantile(r, level);
            let force = |m: f64| limit + sign * m;
            let (lo, hi) = if sign > 0.0 {
                (force(q.lo), force(q.hi))
            } else {
                (force(q.hi), force(q.lo))
            };
            tails.push(ForceTail {
                segment: region.segment,
                quantile: format!("{name}_{}", if sign > 0.0 { below } else { above }),
                tail: TailQuantile {
                    value: force(q.value),
                    lo,
                    hi,
                    ..q
                },
            });
        }
    }
    tails
}

/// What a rare-event run found.
#[derive(Clone, Debug)]
pub struct RareReport {
    pub estimator: Estimator,
    pub events: RareEvents,
    /// One per event, in the order of `events.events`.
    pub estimates: Vec<RareEstimate>,
    pub design_points: Vec<DesignPoint>,
    /// The force envelope's far tails (importance sampling only).
    pub tails: Vec<ForceTail>,
    /// Every variant integrated, for the per-variant files.
    pub variants: RareVariants,
    /// Engine variants integrated, and of them failed numerically.
    pub evaluations: u64,
    pub failed: u64,
    /// What the stages or levels did, one line.
    pub method: String,
    pub info: BackendInfo,
    pub seconds: f64,
}

impl RareReport {
    /// The estimate of `share` on `segment` (`None`: the part's).
    pub fn estimate(&self, segment: Option<usize>, share: &str) -> Option<&RareEstimate> {
        self.events
            .labels
            .iter()
            .position(|&(s, name)| s == segment && name == share)
            .map(|i| &self.estimates[i])
    }
}

/// The target the study sets for event `label`, if any: a segment's from
/// [`TARGETED_SHARES`], the part's scrap target.
pub fn target_of(study: &Study, label: (Option<usize>, &str)) -> Option<f64> {
    match label {
        (None, share) => (share == "p_scrap").then_some(study.part_scrap_target).flatten(),
        (Some(j), share) => TARGETED_SHARES
            .iter()
            .find(|t| t.share == share)
            .and_then(|t| (t.target)(&study.segments[j].targets)),
    }
}

/// The verdict on one estimate against its target: its interval as for
/// plain Monte Carlo (pass at or below, fail above); a bound passes when it
/// is at or below the target; an untrusted estimate is never decided.
pub fn verdict(estimate: &RareEstimate, target: Option<f64>) -> Option<Verdict> {
    let target = target?;
    match estimate.status {
        Status::Untrusted(_) => Some(Verdict::Undecided),
        _ => judge(Some(estimate.lo), Some(estimate.hi), Some(target)),
    }
}

/// The shares `--rel-error` is about: those the study sets a target for,
/// or without targets the part's scrap share.
pub fn named_shares(study: &Study, events: &RareEvents) -> Vec<usize> {
    let targeted: Vec<usize> = (0..events.labels.len())
        .filter(|&i| target_of(study, events.labels[i]).is_some())
        .collect();
    if !targeted.is_empty() {
        return targeted;
    }
    events
        .labels
        .iter()
        .position(|l| *l == (None, "p_scrap"))
        .into_iter()
        .collect()
}

/// The regions of the shares a stop rule names ([`named_shares`]; under
/// `--until-decided` every targeted share): the estimate's mixture keeps
/// only their components.
fn focus_regions(study: &Study, events: &RareEvents) -> Vec<usize> {
    let mut regions: Vec<usize> = named_shares(study, events)
        .into_iter()
        .flat_map(|i| events.events[i].regions.clone())
        .collect();
    regions.sort_unstable();
    regions.dedup();
    regions
}

/// The stop rule after each batch of importance sampling: every named
/// share within `--rel-error`, or (`--until-decided`) every target decided
/// on its interval widened for `looks` looks as for plain Monte Carlo
/// ([`sequential_z`]; the CLT interval's half-width scales with z).
fn stop_rule<'a>(
    study: &'a Study,
    events: &'a RareEvents,
    opts: &RareOptions,
    looks: u64,
) -> impl Fn(&[RareEstimate]) -> bool + 'a {
    let named = named_shares(study, events);
    let (rel_error, until_decided) = (opts.rel_error, opts.until_decided);
    let widen = sequential_z(looks) / Z95;
    move |estimates: &[RareEstimate]| {
        let precise = rel_error.is_some_and(|limit| named.iter().all(|&i| estimates[i].meets(limit)));
        let decided = until_decided
            && events.labels.iter().zip(estimates).all(|(&label, e)| {
                let Some(target) = target_of(study, label) else {
                    return true;
                };
                if matches!(e.status, Status::Untrusted(_)) {
                    return false;
                }
                let lo = (e.p - (e.p - e.lo) * widen).max(0.0);
                let hi = e.p + (e.hi - e.p) * widen;
                judge(Some(lo), Some(hi), Some(target)) != Some(Verdict::Undecided)
            });
        precise || decided
    }
}

/// Runs `study` with a rare-event estimator on `engine`.
pub fn run_rare(study: &Study, engine: &dyn Engine, opts: &RareOptions) -> Result<RareReport, RunError> {
    let path = PathSegments::of(study);
    let events = RareEvents::of(&path);
    let mut states = EngineStates {
        study,
        engine,
        path: &path,
        regions: &events.regions,
        next_index: 0,
        failed: 0,
        design: vec![None; events.regions.len()],
        keep: opts.keep,
        points: Vec::new(),
        variants: RareVariants::default(),
    };
    let started = Instant::now();
    let mut tails = Vec::new();
    let (estimates, method) = match opts.estimator {
        Estimator::Importance => {
            let mut settings = ImportanceSettings::for_budget(opts.variants);
            if opts.rel_error.is_some() || opts.until_decided {
                settings.focus = Some(focus_regions(study, &events));
            }
            let looks = (opts.variants / settings.batch_size as u64).max(1);
            let stop = stop_rule(study, &events, opts, looks);
            let r = importance_sampling(&mut states, &events.events, &settings, opts.seed, &stop)?;
            let reached = r.fit.reached.iter().filter(|&&x| x).count();
            let method = format!(
                "importance sampling: {} cross-entropy stages of {} ({} of {} failure regions reached), {} shifted mixture component(s) with defensive share {}, then {} weighted draws",
                r.fit.stages,
                settings.stage_size,
                reached,
                events.regions.len(),
                r.fit.proposal.shifts.len(),
                r.fit.proposal.defensive,
                r.draws
            );
            tails = force_tails(&path, &events.regions, &r);
            let stages = r.fit.evaluations as usize;
            let v = &mut states.variants;
            for (i, z) in states.points.iter().enumerate() {
                let estimate = i >= stages;
                v.phases.push(if estimate { PHASE_ESTIMATE } else { PHASE_STAGE });
                v.log_weights.push(estimate.then(|| r.fit.proposal.log_weight(z)));
            }
            (r.estimates, method)
        }
        Estimator::Subset => {
            let run = subset_run(&mut states, &events, opts)?;
            let n = states.points.len();
            states.variants.phases = vec![PHASE_LEVEL; n];
            states.variants.log_weights = vec![None; n];
            run
        }
        Estimator::Mc => unreachable!("plain Monte Carlo runs through the durable batches"),
    };
    let seconds = started.elapsed().as_secs_f64();
    let design_points = design_points(study, &events, &states.design);
    let (evaluations, failed, variants) = (states.next_index, states.failed, states.variants);
    Ok(RareReport {
        estimator: opts.estimator,
        evaluations,
        failed,
        events,
        estimates,
        design_points,
        tails,
        variants,
        method,
        info: engine.info(),
        seconds,
    })
}

/// Subset simulation on the part's scrap union at N an eighth of
/// `--variants` a level; with `--rel-error` not met and variants left,
/// once more afresh at the N its coefficient of variation asks for
/// (δ ∝ 1/√N), within the variants left.
fn subset_run(
    states: &mut EngineStates<'_>,
    events: &RareEvents,
    opts: &RareOptions,
) -> Result<(Vec<RareEstimate>, String), RunError> {
    let mut settings = SubsetSettings::for_budget(opts.variants);
    let mut r = subset_simulation(states, &events.scrap, &events.events, &settings, opts.seed)?;
    if let Some(target) = opts.rel_error {
        let worst = named_shares(states.study, events)
            .into_iter()
            .map(|i| &r.estimates[i])
            .filter(|e| e.status == Status::Resolved)
            .map(RareEstimate::relative_half_width)
            .fold(0.0f64, f64::max);
        let left = opts.variants.saturating_sub(states.next_index);
        if worst > target && left > r.evaluations {
            let scale = (worst / target).powi(2);
            let n = (settings.level_size as f64 * scale)
                .min(settings.level_size as f64 * left as f64 / r.evaluations as f64);
            settings.level_size = n as usize;
            settings.budget = left as usize;
            r = subset_simulation(states, &events.scrap, &events.events, &settings, opts.seed ^ 1)?;
        }
    }
    let method = format!(
        "subset simulation on the part's scrap margin: {} levels of {} (p0 = {}), least acceptance {:.2}, least share of distinct seeds {:.2}",
        r.thresholds.len() + 1,
        settings.level_size,
        settings.p0,
        r.min_acceptance,
        r.min_distinct_seeds
    );
    Ok((r.estimates, method))
}

fn design_points(study: &Study, events: &RareEvents, seen: &[Option<(f64, Vec<f64>)>]) -> Vec<DesignPoint> {
    events
        .regions
        .iter()
        .zip(seen)
        .filter_map(|(region, best)| {
            let (norm2, z) = best.as_ref()?;
            Some(DesignPoint {
                region: *region,
                beta: norm2.sqrt(),
                values: sample_from_normals(study, 0, z).values,
                normals: z.clone(),
            })
        })
        .collect()
}

/// Writes `estimates.parquet`, `design_points.parquet`,
/// `force_tails.parquet`, `samples.parquet` and `variants.parquet` (the
/// rows of `keep`) into `out` and
/// records them in the results manifest; returns their paths.
pub fn write_rare_results(
    study: &Study,
    report: &RareReport,
    seed: u64,
    keep: VariantRows,
    out: &Path,
) -> Result<Vec<PathBuf>, RunError> {
    let rows: Vec<EstimateRow> = report
        .events
        .labels
        .iter()
        .zip(&report.estimates)
        .map(|(&(segment, share), e)| {
            let target = target_of(study, (segment, share));
            EstimateRow {
                segment: segment.map(|j| study.segments[j].name.clone()),
                share,
                estimate: e.clone(),
                target,
                verdict: verdict(e, target),
            }
        })
        .collect();
    let points: Vec<DesignPointRow> = report
        .design_points
        .iter()
        .flat_map(|d| {
            let importance = d.importance();
            study.inputs.iter().enumerate().map(move |(i, input)| DesignPointRow {
                segment: study.segments[d.region.segment].name.clone(),
                share: d.region.share.column(),
                beta: d.beta,
                input: input.key.clone(),
                unit: input.unit.to_string(),
                normal: d.normals[i],
                value: d.values[i],
                importance: importance[i],
            })
        })
        .collect();
    let tails: Vec<ForceTailRow> = report
        .tails
        .iter()
        .map(|t| ForceTailRow {
            segment: study.segments[t.segment].name.clone(),
            quantile: t.quantile.clone(),
            tail: t.tail.clone(),
        })
        .collect();
    let mut description = RunDescription::new(
        study,
        seed,
        report.evaluations,
        &report.info.backend,
        &report.info.device,
        report.seconds,
    );
    description.estimator = Some(report.estimator.name().into());
    description.variant_rows = Some(keep);
    let meta = description.to_metadata();
    std::fs::create_dir_all(out).map_err(|source| RunError::CreateDir {
        path: out.to_path_buf(),
        source,
    })?;
    let files = [
        ESTIMATES_FILE,
        DESIGN_POINTS_FILE,
        FORCE_TAILS_FILE,
        SAMPLES_FILE,
        VARIANTS_FILE,
    ];
    forget_in_manifest(out, &files)?;
    let tables = RareTables {
        rows: &rows,
        points: &points,
        tails: &tails,
        estimator: report.estimator.name(),
        method: &report.method,
    };
    let mut paths = write_estimates(out, &tables, &meta)?;
    let v = &report.variants;
    let per_variant = RareVariantTables {
        samples: &v.samples,
        phases: &v.phases,
        log_weights: &v.log_weights,
        outcomes: &v.outcomes,
    };
    paths.extend(write_rare_variants(out, study, &per_variant, &meta)?);
    record_in_manifest(out, &files)?;
    Ok(paths)
}
