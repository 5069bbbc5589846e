//! `grindmc tune`: the infeed shift per contact segment that meets the
//! study's targets with the largest margin, the tolerance a segment needs
//! where no infeed does, and a verification run of the tuned program with
//! an independent seed.
//!
//! Every candidate is integrated on the same sampled variants (common
//! random numbers), so two candidates differ only by what the infeed does.
//! A candidate on segment j integrates the path up to j's end only: j's
//! metrics do not depend on anything after it. Segments interact through
//! transients and shared joints, so the segments are searched in path
//! order, round after round, until no chosen shift changes (docs/model.md §14).

mod demonstrable;
pub mod part;
pub mod program;
pub mod search;
pub mod tolerance;
pub mod verify;

use std::collections::HashMap;
use std::time::Instant;

use super::RunError;
use crate::engine::{Control, Engine};
use crate::model::VariantOutcome;
use crate::numbers::count;
use crate::output::path_segments::PathSegments;
use crate::output::tune::{CurvePoint, TuneRow};
use crate::sampling::Sample;
use crate::stats::verdict::Verdict;
use crate::stats::{part_statistics, segment_statistics, ForceWindow, PartStats, SegmentStats};
use crate::study::Study;
use program::Infeed;
use search::{Constraint, Constraints, Counts, SideTargets};
use tolerance::Spread;

/// How `tune` searches.
#[derive(Clone, Debug)]
pub struct TuneOptions {
    /// Variants every candidate is evaluated on (the same ones each time).
    pub variants: u64,
    pub seed: u64,
    /// Seed of the verification run (independent of `seed`).
    pub verify_seed: u64,
    /// Variants of the verification run (with a rare-event estimator: its
    /// budget, stages or levels included).
    pub verify_variants: u64,
    /// How the verification's verdicts are reached: plain Monte Carlo's
    /// Wilson intervals, or a rare-event estimator's intervals (targets of
    /// 1e-4 and below, which plain Monte Carlo cannot demonstrate at a
    /// verification's size).
    pub verify_estimator: crate::study::Estimator,
    /// Segments to tune (indices); empty: every contact segment with targets on both sides.
    pub segments: Vec<usize>,
    /// The search range of each shift: ±max_shift, m.
    pub max_shift: f64,
    /// The grid of shifts, m.
    pub resolution: f64,
    /// Rounds over the segments at most.
    pub max_rounds: u32,
    /// The spreads whose needed tolerance is searched for infeasible
    /// segments (empty: none).
    pub spreads: Vec<Spread>,
}

/// Bisection steps of a tolerance factor: a factor to 1/64.
const FACTOR_STEPS: u32 = 6;

/// One engine evaluation of a candidate on one segment.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    /// Round of the search (1, 2, …); 0 for the tolerance searches.
    pub round: u32,
    pub segment: usize,
    /// The candidate shift, m.
    pub shift: f64,
    /// The narrowed spread and its factor, during a tolerance search.
    pub spread: Option<(Spread, f64)>,
    pub counts: Counts,
}

/// The largest factor on each spread at which the segment becomes
/// feasible; `None` where the study holds the spread fixed or no factor
/// in [0, 1] suffices.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NeededScales {
    pub casting: Option<f64>,
    pub placement: Option<f64>,
    pub eccentricity: Option<f64>,
}

impl NeededScales {
    pub fn get(&self, spread: Spread) -> Option<f64> {
        match spread {
            Spread::Casting => self.casting,
            Spread::Placement => self.placement,
            Spread::Eccentricity => self.eccentricity,
        }
    }

    fn set(&mut self, spread: Spread, value: Option<f64>) {
        match spread {
            Spread::Casting => self.casting = value,
            Spread::Placement => self.placement = value,
            Spread::Eccentricity => self.eccentricity = value,
        }
    }
}

/// What `tune` found on one segment.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentTune {
    pub segment: usize,
    /// `None` when the segment was searched; else why not.
    pub skipped: Option<String>,
    pub targets: SideTargets,
    /// The feasible window of the shift at 95 % (m), `None` when empty.
    pub window: Option<(f64, f64)>,
    /// The shift chosen, m (0 for a segment not searched).
    pub shift: f64,
    /// `Some(true)` when a shift meets every constraint of the segment's
    /// search (its own targets and those of the untuned segments it moves).
    pub feasible: Option<bool>,
    /// The window's lower (upper) edge is the end of the search range: the
    /// true edge may lie beyond `--max-shift`.
    pub lo_open: bool,
    pub hi_open: bool,
    /// The constraints that set the window's lower and upper edges.
    pub lo_limit: Option<Constraint>,
    pub hi_limit: Option<Constraint>,
    /// Targets of other segments this segment's shift moves but cannot meet
    /// at any shift in range: left out of its search, said in the summary.
    pub unreachable: Vec<Constraint>,
    /// For an infeasible segment: the spreads that would make it feasible.
    pub needed: NeededScales,
    /// Statistics of the tuned program on the search's variants (whole path).
    pub search: SegmentStats,
    /// Statistics of the verification run.
    pub verify: SegmentStats,
    /// The verification run's verdict over the segment's targets (the worst
    /// of them), `None` without targets.
    pub verify_verdict: Option<Verdict>,
    /// The same verdict for the study's own program on the verification's
    /// variants: what tuning changed.
    pub verify_verdict_before: Option<Verdict>,
}

impl SegmentTune {
    /// The segment passed its targets before tuning and does not after.
    pub fn regressed(&self) -> bool {
        self.verify_verdict_before == Some(Verdict::Pass) && self.verify_verdict.is_some_and(|v| v != Verdict::Pass)
    }
}

/// Everything a tune produced.
pub struct TuneOutcome {
    pub options: TuneOptions,
    pub base_infeed: Infeed,
    pub tuned_infeed: Infeed,
    /// The tuned program as a study (the base study with the tuned infeed).
    pub tuned: Study,
    pub segments: Vec<SegmentTune>,
    pub rounds: u32,
    pub converged: bool,
    /// The z of the search's Wilson bounds (Bonferroni over the window edges).
    pub search_z: f64,
    /// Engine evaluations (one integration of the variants each), and the
    /// variant-steps they integrated.
    pub evaluations: u64,
    pub variant_steps: u64,
    pub curve: Vec<Evaluation>,
    /// The part's pass, when the segments' choices left the part's scrap
    /// target undemonstrated on the search's variants.
    pub part_pass: Option<part::PartPass>,
    /// The part on the search's variants and in the verification run.
    pub search_part: PartStats,
    pub verify_part: PartStats,
    pub verify_part_verdict: Option<Verdict>,
    /// The part for the study's own program on the verification's variants,
    /// and its verdict.
    pub verify_part_before: PartStats,
    pub verify_part_verdict_before: Option<Verdict>,
    /// The verification by a rare-event estimator (`--verify-estimator`),
    /// whose intervals then give every verification verdict.
    pub rare: Option<verify::RareVerification>,
    pub seconds: f64,
}

impl TuneOutcome {
    /// The tune's verdict (and exit status): pass when the tuned program
    /// meets its targets; fail when a segment is infeasible or a verified
    /// target fails; else undecided.
    pub fn verdict(&self) -> crate::stats::verdict::Verdict {
        use crate::stats::verdict::Verdict;
        if self.meets_targets() {
            return Verdict::Pass;
        }
        if self.segments.iter().any(|s| s.feasible == Some(false)) {
            return Verdict::Fail;
        }
        self.verify_verdict().unwrap_or(Verdict::Pass)
    }

    /// The tuned program meets its targets: every searched segment is
    /// feasible and the verification run passes every target.
    pub fn meets_targets(&self) -> bool {
        self.segments
            .iter()
            .all(|s| s.feasible != Some(false) && s.verify_verdict.is_none_or(|v| v == Verdict::Pass))
            && self.verify_part_verdict.is_none_or(|v| v == Verdict::Pass)
    }

    /// The worst verdict of the verification run over every target.
    pub fn verify_verdict(&self) -> Option<Verdict> {
        self.segments
            .iter()
            .filter_map(|s| s.verify_verdict)
            .chain(self.verify_part_verdict)
            .max()
    }
}

/// What one round's search of a segment found.
struct Found {
    window: search::Window,
    /// The constraints that set the window's lower and upper edges.
    limits: (Option<Constraint>, Option<Constraint>),
    /// Neighbours' targets the segment's shift cannot meet.
    unreachable: Vec<Constraint>,
    /// The constraints searched.
    constraints: Constraints,
}

/// The segment's targets as the search judges them.
fn side_targets(study: &Study, j: usize) -> SideTargets {
    let t = study.segments[j].targets;
    SideTargets {
        p_loss: t.p_loss,
        p_over: t.p_over,
        p_under: t.p_under,
    }
}

/// The untuned segments whose targets the search of segment `j` keeps:
/// those whose infeed its shift moves (the air move it touches down from,
/// a ramp it owns a joint of) and the segment after it (the transient of
/// its end). A segment that is tuned keeps its own targets in its own search.
fn neighbours(program: &program::Program, searched: &[usize], j: usize) -> Vec<usize> {
    let n = program.infeed.len();
    let mut list: Vec<usize> = program
        .moved_by(j)
        .into_iter()
        .chain((j + 1 < n).then_some(j + 1))
        .collect();
    list.sort_unstable();
    list.dedup();
    list.retain(|i| *i != j && !searched.contains(i));
    list
}

/// Segment j's own targets and its neighbours', at the search's `z`.
fn constraints_of(study: &Study, j: usize, neighbours: &[usize], z: f64) -> Constraints {
    let list = std::iter::once(j)
        .chain(neighbours.iter().copied())
        .flat_map(|i| side_targets(study, i).constraints_of(i).collect::<Vec<_>>())
        .collect();
    Constraints { list, z }
}

/// Counts of segment j over outcomes (failed variants left out).
fn counts_of(outcomes: &[VariantOutcome], j: usize, window: ForceWindow) -> Counts {
    let mut c = Counts::default();
    for o in outcomes.iter().filter(|o| o.failure.is_none()) {
        let m = &o.segments[j];
        c.n += 1;
        c.lost += m.lost as u64;
        c.over += window.over(m.fn_max) as u64;
        c.under += window.under(m.fn_min) as u64;
    }
    c
}

type CacheKey = (Vec<i64>, usize, Option<(Spread, u64)>);

/// Integrates candidates on the search's variants, remembering each.
struct Evaluator<'a> {
    base: &'a Study,
    engine: &'a dyn Engine,
    samples: Vec<Sample>,
    program: program::Program,
    resolution: f64,
    windows: Vec<ForceWindow>,
    cache: HashMap<CacheKey, Vec<Counts>>,
    /// The part's scrap count and variants, per whole-path candidate.
    part_cache: HashMap<Vec<i64>, (u64, u64)>,
    scaled: Option<((Spread, u64), Vec<Sample>)>,
    evaluations: u64,
    variant_steps: u64,
    /// When the search started and when it last said where it is.
    started: Instant,
    last_said: Instant,
}

/// Seconds between the search's progress lines.
const PROGRESS_EVERY_S: f64 = 5.0;

impl<'a> Evaluator<'a> {
    fn new(
        base: &'a Study,
        engine: &'a dyn Engine,
        seed: u64,
        variants: u64,
        resolution: f64,
    ) -> Result<Self, TuneError> {
        let program = program::Program::of(base).map_err(TuneError::Study)?;
        Ok(Evaluator {
            base,
            engine,
            samples: super::sample_variants(base, seed, 0..variants),
            program,
            resolution,
            windows: PathSegments::of(base).windows(),
            cache: HashMap::new(),
            part_cache: HashMap::new(),
            scaled: None,
            evaluations: 0,
            variant_steps: 0,
            started: Instant::now(),
            last_said: Instant::now(),
        })
    }

    /// A progress line on stderr when the last one is [`PROGRESS_EVERY_S`]
    /// old: the candidate just evaluated, its counts, the work so far.
    fn say_progress(&mut self, round: u32, j: usize, shift: f64, c: &Counts) {
        if self.last_said.elapsed().as_secs_f64() < PROGRESS_EVERY_S {
            return;
        }
        self.last_said = Instant::now();
        let elapsed = self.started.elapsed().as_secs_f64();
        eprintln!(
            "tune: {}segment {j} '{}', candidate {:+.1} µm: {} of {} variants lose contact, {} over-pressed, {} under-pressed; {} evaluations in {:.0} s ({:.1} s each)",
            if round == 0 { "tolerance search, ".to_string() } else { format!("round {round}, ") },
            self.base.segments[j].name,
            shift * 1e6,
            count(c.lost),
            count(c.n),
            count(c.over),
            count(c.under),
            count(self.evaluations),
            elapsed,
            elapsed / self.evaluations.max(1) as f64
        );
    }

    /// The study of a candidate: shifted infeed, the path cut after `upto`.
    fn candidate(&self, steps: &[i64], upto: usize) -> Study {
        let infeed = self.program.shifted(steps, self.resolution);
        let mut study = program::with_infeed(self.base, &infeed);
        study.segments.truncate(upto + 1);
        study
    }

    /// The samples, with `spread` narrowed where a tolerance is searched.
    fn samples_for(&mut self, spread: Option<(Spread, f64)>) -> &[Sample] {
        let Some((s, f)) = spread else {
            return &self.samples;
        };
        let key = (s, f.to_bits());
        if self.scaled.as_ref().is_none_or(|(k, _)| *k != key) {
            self.scaled = Some((key, tolerance::scaled_samples(self.base, &self.samples, s, f)));
        }
        &self.scaled.as_ref().map(|(_, v)| v).expect("just set")[..]
    }

    /// Counts of segments 0..=upto for a candidate, and whether they are
    /// new (integrated now, not remembered).
    fn counts(
        &mut self,
        steps: &[i64],
        upto: usize,
        spread: Option<(Spread, f64)>,
    ) -> Result<(Vec<Counts>, bool), RunError> {
        let key = (steps.to_vec(), upto, spread.map(|(s, f)| (s, f.to_bits())));
        if let Some(c) = self.cache.get(&key) {
            return Ok((c.clone(), false));
        }
        let study = self.candidate(steps, upto);
        let engine = self.engine;
        let samples = self.samples_for(spread);
        let control = Control {
            progress: &|_| {},
            stop: crate::interrupt::flag(),
        };
        let outcomes = engine.integrate(&study, samples, control)?;
        self.evaluations += 1;
        self.variant_steps += outcomes.len() as u64 * study.steps_per_variant();
        let counts: Vec<Counts> = (0..=upto).map(|j| counts_of(&outcomes, j, self.windows[j])).collect();
        self.cache.insert(key, counts.clone());
        Ok((counts, true))
    }

    /// The part's scrap count and the variants that did not fail, for a
    /// candidate (the whole path), remembered.
    fn part_scrap(&mut self, steps: &[i64]) -> Result<(u64, u64), RunError> {
        if let Some(&c) = self.part_cache.get(steps) {
            return Ok(c);
        }
        let (_, part) = self.whole_path(steps)?;
        let n = part.n_variants - part.n_failed;
        let counts = ((part.p_scrap.unwrap_or(0.0) * n as f64).round() as u64, n);
        self.part_cache.insert(steps.to_vec(), counts);
        Ok(counts)
    }

    /// Statistics of the whole path for a candidate.
    fn whole_path(&mut self, steps: &[i64]) -> Result<(Vec<SegmentStats>, PartStats), RunError> {
        let study = self.candidate(steps, self.base.segments.len() - 1);
        let control = Control {
            progress: &|_| {},
            stop: crate::interrupt::flag(),
        };
        let outcomes = self.engine.integrate(&study, &self.samples, control)?;
        self.evaluations += 1;
        self.variant_steps += outcomes.len() as u64 * study.steps_per_variant();
        let path = PathSegments::of(&study);
        Ok((
            segment_statistics(&outcomes, &path.part_rules()),
            part_statistics(&outcomes, &path.part_rules()),
        ))
    }
}

/// The whole-path statistics of one candidate (segment j shifted by
/// `steps[j]` grid steps of `resolution` m) on variants `0..variants` of
/// `seed`: what the search sees of it.
pub fn evaluate_candidate(
    study: &Study,
    engine: &dyn Engine,
    seed: u64,
    variants: u64,
    steps: &[i64],
    resolution: f64,
) -> Result<(Vec<SegmentStats>, PartStats), TuneError> {
    let mut ev = Evaluator::new(study, engine, seed, variants, resolution)?;
    Ok(ev.whole_path(steps)?)
}

/// The infeed of a candidate, m per segment end.
pub fn candidate_infeed(study: &Study, steps: &[i64], resolution: f64) -> Result<Infeed, TuneError> {
    let program = program::Program::of(study).map_err(TuneError::Study)?;
    Ok(program.shifted(steps, resolution))
}

/// The segments `tune` searches, and why each other contact segment is not.
fn searched_segments(
    study: &Study,
    requested: &[usize],
    moves: &dyn Fn(usize) -> bool,
) -> (Vec<usize>, HashMap<usize, String>) {
    let mut searched = Vec::new();
    let mut skipped = HashMap::new();
    for (j, s) in study.segments.iter().enumerate() {
        if !requested.is_empty() && !requested.contains(&j) {
            skipped.insert(j, "not in --segment".to_string());
        } else if !s.expect_contact {
            skipped.insert(j, "air move".to_string());
        } else if !moves(j) {
            skipped.insert(j, "ramp between faces".to_string());
        } else if !side_targets(study, j).two_sided() {
            skipped.insert(j, "no two-sided targets".to_string());
        } else {
            searched.push(j);
        }
    }
    (searched, skipped)
}

/// Runs `search` on segment j's counts as a function of its shift, the
/// other shifts as they are, recording each new candidate in `curve`; any
/// engine error ends it and is returned.
#[allow(clippy::too_many_arguments)]
fn on_segment<T>(
    ev: &mut Evaluator<'_>,
    steps: &[i64],
    j: usize,
    spread: Option<(Spread, f64)>,
    round: u32,
    curve: &mut Vec<Evaluation>,
    upto: usize,
    search: impl FnOnce(&mut search::Eval<'_>) -> T,
) -> Result<T, RunError> {
    let mut failure: Option<RunError> = None;
    let resolution = ev.resolution;
    let mut eval = |k: i64| -> Vec<Counts> {
        if failure.is_some() {
            return Vec::new();
        }
        let mut candidate = steps.to_vec();
        candidate[j] = k;
        match ev.counts(&candidate, upto, spread) {
            Ok((c, new)) => {
                if new {
                    curve.push(Evaluation {
                        round,
                        segment: j,
                        shift: k as f64 * resolution,
                        spread,
                        counts: c[j],
                    });
                    ev.say_progress(round, j, k as f64 * resolution, &c[j]);
                }
                c
            }
            Err(e) => {
                failure = Some(e);
                Vec::new()
            }
        }
    };
    let found = search(&mut eval);
    match failure {
        Some(e) => Err(e),
        None => Ok(found),
    }
}

/// What `tune` works on: the program it changes, the segments it
/// searches, and why each other segment is skipped.
type Tunable = (program::Program, Vec<usize>, HashMap<usize, String>);

/// [`Tunable`] of `study`; a study with nothing to tune (no program it can
/// shift, or no contact segment with targets on both sides) is refused.
fn tunable(study: &Study, options: &TuneOptions) -> Result<Tunable, TuneError> {
    let program = program::Program::of(study).map_err(TuneError::Study)?;
    let (searched, skipped) = searched_segments(study, &options.segments, &|j| program.moves(j));
    if searched.is_empty() {
        return Err(TuneError::Study(
            "no segment to tune: a contact segment needs targets on both sides (segment_p_loss or segment_p_under, and segment_p_over, in [targets] or on the segment, or --p-loss-target or --p-under-target with --p-over-target) and the force limits they judge".into(),
        ));
    }
    demonstrable::refuse_undemonstrable(study, &program, &searched, options.variants)?;
    Ok((program, searched, skipped))
}

/// Refuses, before any work, a study `tune` has nothing to tune in (its
/// targets already set).
pub fn check_tunable(study: &Study, options: &TuneOptions) -> Result<(), TuneError> {
    tunable(study, options).map(|_| ())
}

/// Tunes `study` (its targets already set) with `engine`.
pub fn tune(study: &Study, engine: &dyn Engine, options: TuneOptions) -> Result<TuneOutcome, TuneError> {
    let started = Instant::now();
    let (program, searched, skipped) = tunable(study, &options)?;
    let k_max = (options.max_shift / options.resolution).round() as i64;
    let z = search::search_z(2 * searched.len() as u64);
    let n = study.segments.len();
    let mut ev = Evaluator::new(study, engine, options.seed, options.variants, options.resolution)?;
    let mut steps = vec![0i64; n];
    let plan: HashMap<usize, (Constraints, usize)> = searched
        .iter()
        .map(|&j| {
            let near = neighbours(&program, &searched, j);
            let upto = near.iter().copied().fold(j, usize::max);
            (j, (constraints_of(study, j, &near, z), upto))
        })
        .collect();
    let mut found: HashMap<usize, Found> = HashMap::new();
    let mut curve = Vec::new();
    let (mut rounds, mut converged) = (0, false);
    while rounds < options.max_rounds && !converged {
        rounds += 1;
        converged = true;
        for &j in &searched {
            let (all, upto) = &plan[&j];
            let hint = found.get(&j).map(|f| f.window);
            let f = on_segment(&mut ev, &steps, j, None, rounds, &mut curve, *upto, |eval| {
                let (constraints, unreachable) = search::reachable(eval, all, j, k_max);
                let window = search::search(eval, &constraints, k_max, hint.as_ref());
                let limits = search::edge_limits(eval, &constraints, &window, k_max);
                Found {
                    window,
                    limits,
                    unreachable,
                    constraints,
                }
            })?;
            eprintln!(
                "round {rounds}, segment {j} '{}': {}, chosen {:+.1} µm ({} evaluations so far)",
                study.segments[j].name,
                describe_window(study, &f, options.resolution, k_max),
                f.window.chosen as f64 * options.resolution * 1e6,
                ev.evaluations
            );
            converged &= f.window.chosen == steps[j];
            steps[j] = f.window.chosen;
            found.insert(j, f);
        }
    }
    let mut needed: HashMap<usize, NeededScales> = HashMap::new();
    if !options.spreads.is_empty() {
        for &j in searched.iter().filter(|j| !found[j].window.feasible()) {
            let c = (&found[&j].constraints, plan[&j].1);
            needed.insert(
                j,
                needed_scales(&mut ev, &steps, j, k_max, c, &options.spreads, &mut curve)?,
            );
        }
    }
    let part_pass = match study.part_scrap_target {
        Some(t) => part::part_pass(&mut ev, &mut steps, &searched, &found, t, z)?,
        None => None,
    };
    let (search_stats, search_part) = ev.whole_path(&steps)?;
    let tuned_infeed = program.shifted(&steps, options.resolution);
    let tuned = program::with_infeed(study, &tuned_infeed);
    let verification = verify::verify(study, &tuned, engine, &options)?;
    let res = options.resolution;
    let segments = (0..n)
        .map(|j| {
            let f = found.get(&j);
            let w = f.map(|f| f.window);
            SegmentTune {
                segment: j,
                skipped: skipped.get(&j).cloned(),
                targets: side_targets(study, j),
                window: w
                    .filter(|w| w.feasible())
                    .map(|w| (w.lo.unwrap_or(0) as f64 * res, w.hi.unwrap_or(0) as f64 * res)),
                shift: steps[j] as f64 * res,
                feasible: w.map(|w| w.feasible()),
                lo_open: w.is_some_and(|w| w.feasible() && w.lo_open(k_max)),
                hi_open: w.is_some_and(|w| w.feasible() && w.hi_open(k_max)),
                lo_limit: f.and_then(|f| f.limits.0),
                hi_limit: f.and_then(|f| f.limits.1),
                unreachable: f.map(|f| f.unreachable.clone()).unwrap_or_default(),
                needed: needed.get(&j).copied().unwrap_or_default(),
                search: search_stats[j].clone(),
                verify: verification.stats[j].clone(),
                verify_verdict: verification.verdicts[j],
                verify_verdict_before: verification.verdicts_before[j],
            }
        })
        .collect();
    Ok(TuneOutcome {
        options,
        base_infeed: program.infeed.clone(),
        tuned_infeed,
        tuned,
        segments,
        rounds,
        converged,
        search_z: z,
        evaluations: ev.evaluations,
        variant_steps: ev.variant_steps,
        curve,
        part_pass,
        search_part,
        verify_part: verification.part,
        verify_part_verdict: verification.part_verdict,
        verify_part_before: verification.part_before,
        verify_part_verdict_before: verification.part_verdict_before,
        rare: verification.rare,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// A constraint in words: the segment's name quoted, and the share.
pub fn describe_constraint(study: &Study, c: &Constraint) -> String {
    format!("'{}' {}", study.segments[c.segment].name, c.share.name())
}

/// A constraint as `tune.parquet` names it: "segment share".
pub fn constraint_label(study: &Study, c: &Constraint) -> String {
    format!("{} {}", study.segments[c.segment].name, c.share.name())
}

/// The window in words, µm, with what sets each edge and which
/// neighbours' targets the segment cannot meet.
fn describe_window(study: &Study, f: &Found, resolution: f64, k_max: i64) -> String {
    let w = &f.window;
    let um = |k: i64, limit: Option<Constraint>| {
        let why = match limit {
            _ if k.abs() == k_max => " (end of --max-shift)".to_string(),
            Some(c) => format!(" (set by {})", describe_constraint(study, &c)),
            None => String::new(),
        };
        format!("{:+.1}{why}", k as f64 * resolution * 1e6)
    };
    let (lo_limit, hi_limit) = f.limits;
    let mut text = match (w.lo, w.hi) {
        (Some(lo), Some(hi)) if lo <= hi => format!("feasible window {} … {} µm", um(lo, lo_limit), um(hi, hi_limit)),
        (Some(lo), Some(hi)) => format!(
            "no feasible shift (the low side holds from {} µm, the high side only up to {} µm)",
            um(lo, lo_limit),
            um(hi, hi_limit)
        ),
        (None, _) => "no feasible shift (contact loss or under-force above target at every shift)".into(),
        (_, None) => "no feasible shift (over-force above target at every shift)".into(),
    };
    if !f.unreachable.is_empty() {
        let names: Vec<String> = f.unreachable.iter().map(|c| describe_constraint(study, c)).collect();
        text.push_str(&format!(
            "; {} not demonstrated under target at any shift of this segment",
            names.join(", ")
        ));
    }
    text
}

/// The largest factor on each spread at which segment j has a feasible shift.
fn needed_scales(
    ev: &mut Evaluator<'_>,
    steps: &[i64],
    j: usize,
    k_max: i64,
    (targets, upto): (&Constraints, usize),
    spreads: &[Spread],
    curve: &mut Vec<Evaluation>,
) -> Result<NeededScales, RunError> {
    let mut needed = NeededScales::default();
    for &spread in spreads {
        if spread.inputs(ev.base).is_empty() {
            continue;
        }
        let mut failure = None;
        let mut hint = None;
        let mut feasible = |f: f64| {
            if failure.is_some() {
                return false;
            }
            let found = on_segment(ev, steps, j, Some((spread, f)), 0, curve, upto, |eval| {
                search::feasible(eval, targets, k_max, hint)
            });
            match found {
                Ok((ok, lo)) => {
                    hint = lo.or(hint);
                    ok
                }
                Err(e) => {
                    failure = Some(e);
                    false
                }
            }
        };
        let factor = search::largest_feasible_factor(&mut feasible, FACTOR_STEPS);
        if let Some(e) = failure {
            return Err(e);
        }
        eprintln!(
            "segment {j} '{}': {}",
            ev.base.segments[j].name,
            match factor {
                Some(f) => format!("feasible with {}", tolerance::describe_needed(ev.base, spread, f)),
                None => format!("not feasible even without {} spread", spread.name()),
            }
        );
        needed.set(spread, factor);
    }
    Ok(needed)
}

/// A tune that could not run.
#[derive(Debug, thiserror::Error)]
pub enum TuneError {
    /// The study cannot be tuned as it is.
    #[error("{0}")]
    Study(String),
    #[error(transparent)]
    Run(#[from] RunError),
}

/// Where `tune` wrote its results.
pub struct TuneFiles {
    pub tune: std::path::PathBuf,
    pub curves: std::path::PathBuf,
    pub tuned_study: std::path::PathBuf,
    /// `--write-study`'s copy, if asked for.
    pub written_study: Option<std::path::PathBuf>,
}

/// The rows of `tune.parquet`.
/// Segment `j`'s shares in the verification as tune.parquet gives them:
/// the plain run's, or with a rare-event estimator that estimator's
/// (estimate and upper bound; `None` where it estimated no such share).
fn verify_shares(outcome: &TuneOutcome, j: usize, plain: &SegmentStats) -> SegmentStats {
    let Some(rare) = &outcome.rare else {
        return plain.clone();
    };
    let of = |share: &str| rare.tuned.estimate(Some(j), share).map(|e| (e.p, e.hi));
    let (loss, over, under) = (of("p_loss"), of("p_over"), of("p_under"));
    SegmentStats {
        p_loss: loss.map(|e| e.0),
        p_loss_hi: loss.map(|e| e.1),
        p_over: over.map(|e| e.0),
        p_over_hi: over.map(|e| e.1),
        p_under: under.map(|e| e.0),
        p_under_hi: under.map(|e| e.1),
        ..SegmentStats::default()
    }
}

pub fn tune_rows(outcome: &TuneOutcome) -> Vec<TuneRow> {
    let study = &outcome.tuned;
    outcome
        .segments
        .iter()
        .map(|s| {
            let j = s.segment;
            let casting_dctg = s
                .needed
                .casting
                .and_then(|f| tolerance::casting_total(study, f))
                .and_then(|t| tolerance::dctg_grade(t * 1e3))
                .map(u32::from);
            let (v, st) = (verify_shares(outcome, j, &s.verify), &s.search);
            TuneRow {
                segment: j as u32,
                segment_name: study.segments[j].name.clone(),
                tuned: s.skipped.is_none(),
                note: s.skipped.clone(),
                feasible: s.feasible,
                verify_verdict: s.verify_verdict.map(|v| v.name().to_string()),
                needed_casting_dctg: casting_dctg,
                window_lo_open: s.window.map(|_| s.lo_open),
                window_hi_open: s.window.map(|_| s.hi_open),
                window_lo_set_by: s.lo_limit.map(|c| constraint_label(study, &c)),
                window_hi_set_by: s.hi_limit.map(|c| constraint_label(study, &c)),
                unreachable: (!s.unreachable.is_empty()).then(|| {
                    let names: Vec<String> = s.unreachable.iter().map(|c| constraint_label(study, c)).collect();
                    names.join(", ")
                }),
                verify_verdict_before: s.verify_verdict_before.map(|v| v.name().to_string()),
                delta_start_before: Some(outcome.base_infeed[j].0),
                delta_end_before: Some(outcome.base_infeed[j].1),
                delta_start: Some(outcome.tuned_infeed[j].0),
                delta_end: Some(outcome.tuned_infeed[j].1),
                delta_shift: Some(s.shift),
                delta_shift_lo: s.window.map(|w| w.0),
                delta_shift_hi: s.window.map(|w| w.1),
                target_p_loss: s.targets.p_loss,
                target_p_over: s.targets.p_over,
                target_p_under: s.targets.p_under,
                p_loss: st.p_loss,
                p_loss_lo: st.p_loss_lo,
                p_loss_hi: st.p_loss_hi,
                p_over: st.p_over,
                p_over_lo: st.p_over_lo,
                p_over_hi: st.p_over_hi,
                p_under: st.p_under,
                p_under_lo: st.p_under_lo,
                p_under_hi: st.p_under_hi,
                needed_casting_scale: s.needed.casting,
                needed_placement_scale: s.needed.placement,
                needed_eccentricity_scale: s.needed.eccentricity,
                verify_p_loss: v.p_loss,
                verify_p_loss_hi: v.p_loss_hi,
                verify_p_over: v.p_over,
                verify_p_over_hi: v.p_over_hi,
                verify_p_under: v.p_under,
                verify_p_under_hi: v.p_under_hi,
                delta_shift_resolution: Some(outcome.options.resolution),
            }
        })
        .collect()
}

/// The evaluated candidates, for `tune_curves.parquet`.
fn curve_points(outcome: &TuneOutcome) -> Vec<CurvePoint> {
    outcome
        .curve
        .iter()
        .map(|e| CurvePoint {
            round: e.round,
            segment: e.segment as u32,
            segment_name: outcome.tuned.segments[e.segment].name.clone(),
            spread: e.spread.map(|(s, _)| s.name().to_string()),
            factor: e.spread.map(|(_, f)| f),
            delta_shift: e.shift,
            n: e.counts.n,
            lost: e.counts.lost,
            over: e.counts.over,
            under: e.counts.under,
        })
        .collect()
}

/// The tuned study's text: the original file with only the infeed values
/// changed (and a comment on each changed line), checked to load as a
/// study with exactly the tuned infeed.
pub fn tuned_study_text(study: &Study, outcome: &TuneOutcome) -> Result<String, TuneError> {
    let text = std::fs::read_to_string(&study.file)
        .map_err(|e| TuneError::Study(format!("{}: cannot read the study file: {e}", study.file.display())))?;
    let edited = crate::study::edit::with_infeed(&text, &outcome.base_infeed, &outcome.tuned_infeed)
        .map_err(|e| TuneError::Study(format!("{}: {e}", study.file.display())))?;
    let reread = Study::parse(&study.file, &edited, String::new())
        .map_err(|e| TuneError::Study(format!("the tuned study does not load: {e}")))?;
    if program::base_infeed(&reread).ok().as_deref() != Some(&outcome.tuned_infeed[..]) {
        return Err(TuneError::Study(
            "the tuned study file does not read back with the tuned infeed".into(),
        ));
    }
    Ok(edited)
}

/// Writes `tune.parquet`, `tune_curves.parquet` and `tuned.toml` into
/// `out` (and the tuned study to `write_study`), each atomically.
pub fn write_results(
    study: &Study,
    outcome: &TuneOutcome,
    info: &crate::engine::BackendInfo,
    out: &std::path::Path,
    write_study: Option<&std::path::Path>,
) -> Result<TuneFiles, TuneError> {
    use crate::output::checksums::{forget_in_manifest, record_in_manifest};
    use crate::output::description::{RunDescription, TuneDescription};
    use crate::output::files::{TUNED_STUDY_FILE, TUNE_CURVES_FILE, TUNE_FILE};
    use crate::output::tune::{write_curves, write_tune};
    let text = tuned_study_text(study, outcome)?;
    let output = |e: crate::output::OutputError| TuneError::Run(RunError::Output(e));
    std::fs::create_dir_all(out).map_err(|source| {
        TuneError::Run(RunError::CreateDir {
            path: out.to_path_buf(),
            source,
        })
    })?;
    let o = &outcome.options;
    let mut description = RunDescription::new(study, o.seed, o.variants, &info.backend, &info.device, outcome.seconds);
    description.tune = Some(TuneDescription {
        verify_seed: o.verify_seed,
        verify_variants: o.verify_variants,
        evaluations: outcome.evaluations,
        rounds: outcome.rounds,
        converged: outcome.converged,
        meets_targets: outcome.meets_targets(),
        search_z: outcome.search_z,
        verify_p_scrap: match &outcome.rare {
            Some(r) => r.tuned.estimate(None, "p_scrap").map(|e| e.p),
            None => outcome.verify_part.p_scrap,
        },
        part_scrap_target: study.part_scrap_target,
    });
    description.estimator = outcome.rare.as_ref().map(|r| r.tuned.estimator.name().to_string());
    let meta = description.to_metadata();
    let files = [TUNE_FILE, TUNE_CURVES_FILE, TUNED_STUDY_FILE];
    forget_in_manifest(out, &files).map_err(output)?;
    let tune = write_tune(out, &tune_rows(outcome), &meta).map_err(output)?;
    let curves = write_curves(out, &curve_points(outcome), &meta).map_err(output)?;
    let tuned_study = out.join(TUNED_STUDY_FILE);
    crate::output::atomic::write_text_atomic(&tuned_study, &text).map_err(output)?;
    record_in_manifest(out, &files).map_err(output)?;
    let written_study = match write_study {
        Some(path) => {
            crate::output::atomic::write_text_atomic(path, &text).map_err(output)?;
            Some(path.to_path_buf())
        }
        None => None,
    };
    Ok(TuneFiles {
        tune,
        curves,
        tuned_study,
        written_study,
    })
}
