//! The verification of a tuned program: it and the study's own program on
//! an independent seed, judged on plain Monte Carlo's intervals or, with
//! `--verify-estimator`, on a rare-event estimator's.

use super::TuneError;
use super::TuneOptions;
use crate::app::rare::{run_rare, verdict as rare_verdict, RareOptions, RareReport};
use crate::app::simulate;
use crate::engine::Engine;
use crate::output::path_segments::TARGETED_SHARES;
use crate::stats::verdict::{judge, Verdict};
use crate::stats::{PartStats, SegmentStats};
use crate::study::Study;

/// What the verification found: the plain runs' statistics (the tuned
/// program's per segment, both programs' part) and every verdict, by the
/// rare-event estimator where there is one.
pub(super) struct Verification {
    pub stats: Vec<SegmentStats>,
    pub part: PartStats,
    pub part_before: PartStats,
    pub verdicts: Vec<Option<Verdict>>,
    pub verdicts_before: Vec<Option<Verdict>>,
    pub part_verdict: Option<Verdict>,
    pub part_verdict_before: Option<Verdict>,
    pub rare: Option<RareVerification>,
}

/// Runs `tuned` and `study` on the verification's seed and variants (and
/// the rare-event estimator's verification where asked), and judges both.
pub(super) fn verify(
    study: &Study,
    tuned: &Study,
    engine: &dyn Engine,
    options: &TuneOptions,
) -> Result<Verification, TuneError> {
    let plain = simulate(tuned, engine, options.verify_seed, options.verify_variants, false)?;
    let before = simulate(study, engine, options.verify_seed, options.verify_variants, false)?;
    let rare = rare_verification(study, tuned, engine, options)?;
    let reports = rare.as_ref().map(|r| (&r.tuned, &r.before));
    let segment_verdicts = |s: &Study, stats: &[SegmentStats], report: Option<&RareReport>| {
        (0..s.segments.len())
            .map(|j| match report {
                Some(r) => rare_segment_verdict(s, r, j),
                None => segment_verdict(&s.segments[j].targets, &stats[j]),
            })
            .collect::<Vec<_>>()
    };
    let part_verdict = |part: &PartStats, report: Option<&RareReport>| match report {
        Some(r) => rare_part_verdict(study, r),
        None => judge(part.p_scrap_lo, part.p_scrap_hi, study.part_scrap_target),
    };
    Ok(Verification {
        verdicts: segment_verdicts(tuned, &plain.stats, reports.map(|r| r.0)),
        verdicts_before: segment_verdicts(study, &before.stats, reports.map(|r| r.1)),
        part_verdict: part_verdict(&plain.part, reports.map(|r| r.0)),
        part_verdict_before: part_verdict(&before.part, reports.map(|r| r.1)),
        stats: plain.stats,
        part: plain.part,
        part_before: before.part,
        rare,
    })
}

/// The worst verdict over a segment's targets; `None` without targets.
pub(super) fn segment_verdict(targets: &crate::study::SegmentTargets, stats: &SegmentStats) -> Option<Verdict> {
    TARGETED_SHARES.iter().filter_map(|s| s.verdict(targets, stats)).max()
}

/// The verification by a rare-event estimator: the tuned program and the
/// study's own, on the verification's seed and budget.
pub struct RareVerification {
    pub tuned: RareReport,
    pub before: RareReport,
}

/// [`RareVerification`] where `options.verify_estimator` is one; `None` for plain Monte Carlo.
fn rare_verification(
    study: &Study,
    tuned: &Study,
    engine: &dyn Engine,
    options: &TuneOptions,
) -> Result<Option<RareVerification>, TuneError> {
    if options.verify_estimator == crate::study::Estimator::Mc {
        return Ok(None);
    }
    let rare = RareOptions {
        estimator: options.verify_estimator,
        seed: options.verify_seed,
        variants: options.verify_variants,
        rel_error: None,
        until_decided: false,
        keep: crate::output::description::VariantRows::None,
    };
    Ok(Some(RareVerification {
        tuned: run_rare(tuned, engine, &rare)?,
        before: run_rare(study, engine, &rare)?,
    }))
}

/// Segment `j`'s verdict over its targets from a rare-event run's
/// estimates (the worst; a target whose share was not estimated is
/// undecided), `None` without targets.
fn rare_segment_verdict(study: &Study, report: &RareReport, j: usize) -> Option<Verdict> {
    TARGETED_SHARES
        .iter()
        .filter_map(|t| {
            let target = (t.target)(&study.segments[j].targets)?;
            Some(
                report
                    .estimate(Some(j), t.share)
                    .and_then(|e| rare_verdict(e, Some(target)))
                    .unwrap_or(Verdict::Undecided),
            )
        })
        .max()
}

/// The part's scrap verdict from a rare-event run's estimate of `p_scrap`.
fn rare_part_verdict(study: &Study, report: &RareReport) -> Option<Verdict> {
    let target = study.part_scrap_target?;
    Some(
        report
            .estimate(None, "p_scrap")
            .and_then(|e| rare_verdict(e, Some(target)))
            .unwrap_or(Verdict::Undecided),
    )
}
