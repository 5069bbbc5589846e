//! `grindmc run --belt-life`: the program at every stage of the belt's
//! life (docs/model.md §17), each stage a run in memory of the same
//! variants (common random numbers: only the wear differs), and the first
//! stage at which a target is missed.

use super::{simulate, RunError};
use crate::engine::Engine;
use crate::output::path_segments::{PathSegments, TARGETED_SHARES};
use crate::stats::verdict::{judge, Verdict};
use crate::stats::{PartStats, SegmentStats};
use crate::study::belt_life::Wear;
use crate::study::Study;

/// One stage's results.
#[derive(Clone, Debug)]
pub struct Stage {
    pub wear: Wear,
    pub stats: Vec<SegmentStats>,
    pub part: PartStats,
}

/// One target missed at a stage: what it bounds, the share's interval and the verdict.
#[derive(Clone, Debug, PartialEq)]
pub struct Missed {
    pub parts: u64,
    /// A segment's name, or `part`.
    pub subject: String,
    pub share: &'static str,
    pub value: [Option<f64>; 3],
    pub target: f64,
    pub verdict: Verdict,
}

/// Every stage of `study`'s `[belt_life]`, in order, each over variants
/// `0..variants` of `seed`.
pub fn run_belt_life(study: &Study, engine: &dyn Engine, seed: u64, variants: u64) -> Result<Vec<Stage>, RunError> {
    run_stages(study, engine, seed, variants, |n| study.at_belt_stage(n))
}

/// [`run_belt_life`] of the program compensated at every stage by `table`
/// (one row per stage: each segment's infeed shift, m).
pub fn run_compensated(
    study: &Study,
    engine: &dyn Engine,
    seed: u64,
    variants: u64,
    table: &[Compensation],
) -> Result<Vec<Stage>, RunError> {
    run_stages(study, engine, seed, variants, |n| {
        let shifts = table
            .iter()
            .find(|c| c.parts == n)
            .map_or(Vec::new(), Compensation::shifts);
        study.at_belt_stage_compensated(n, &shifts)
    })
}

fn run_stages(
    study: &Study,
    engine: &dyn Engine,
    seed: u64,
    variants: u64,
    at: impl Fn(u64) -> Study,
) -> Result<Vec<Stage>, RunError> {
    let parts = study.belt_life.as_ref().map(|b| b.parts.clone()).unwrap_or_default();
    parts
        .into_iter()
        .map(|n| {
            let stage = at(n);
            let results = simulate(&stage, engine, seed, variants, false)?;
            Ok(Stage {
                wear: stage.wear.clone(),
                stats: results.stats,
                part: results.part,
            })
        })
        .collect()
}

/// One stage's infeed compensation: per segment the shift to add to the
/// program's planned intersection (m), `None` on air moves and on segments
/// out of contact at the nominal point.
#[derive(Clone, Debug, PartialEq)]
pub struct Compensation {
    pub parts: u64,
    pub shifts: Vec<Option<f64>>,
}

impl Compensation {
    /// The shifts with 0 where there is none.
    pub fn shifts(&self) -> Vec<f64> {
        self.shifts.iter().map(|s| s.unwrap_or(0.0)).collect()
    }
}

/// The compensation table of `study`'s `[belt_life]` (docs/model.md §17):
/// at every stage and contact segment, the infeed shift `x` that gives the
/// nominal variant a new belt's removal rate at the segment's middle,
/// `Kp(n)·Fn(δ(n) + x) = Kp·Fn(δ)` with `Fn` the static force (§7) and
/// `δ(n)` the worn belt's intersection; found by bisection to 0.1 nm.
pub fn compensation_table(study: &Study) -> Vec<Compensation> {
    let parts = study.belt_life.as_ref().map(|b| b.parts.clone()).unwrap_or_default();
    let sample = study.nominal_sample();
    let static_force = |s: &Study, j: usize, shift: f64| {
        let (d0, d1) = s.delta_static(j, &sample);
        let delta = 0.5 * (d0 + d1) + shift;
        crate::model::linearise(
            &s.machine(&sample),
            &s.robot(j, &sample),
            &s.geometry(j, &sample),
            delta,
        )
        .fn_static
    };
    let rate = |s: &Study| s.removal_rate(&sample).unwrap_or(1.0);
    parts
        .into_iter()
        .map(|n| {
            let stage = study.at_belt_stage(n);
            let shifts = (0..study.segments.len())
                .map(|j| {
                    let wanted = rate(study) * static_force(study, j, 0.0);
                    if !study.segments[j].expect_contact || wanted <= 0.0 {
                        return None;
                    }
                    let gap = |x: f64| rate(&stage) * static_force(&stage, j, x) - wanted;
                    bisect(gap, -5e-3, 5e-3)
                })
                .collect();
            Compensation { parts: n, shifts }
        })
        .collect()
}

/// The root of an increasing `f` in `[lo, hi]` to 1e-10, if it changes sign there.
fn bisect(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> Option<f64> {
    if f(lo) > 0.0 || f(hi) < 0.0 {
        return None;
    }
    while hi - lo > 1e-10 {
        let mid = 0.5 * (lo + hi);
        if f(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(0.5 * (lo + hi))
}

/// The targets a stage does not pass (fail or undecided), segments first.
pub fn stage_misses(path: &PathSegments, stage: &Stage) -> Vec<Missed> {
    let parts = stage.wear.parts;
    let mut missed = Vec::new();
    for (j, s) in stage.stats.iter().enumerate() {
        for t in &TARGETED_SHARES {
            let (Some(target), Some(verdict)) = ((t.target)(&path.targets[j]), t.verdict(&path.targets[j], s)) else {
                continue;
            };
            if verdict != Verdict::Pass {
                missed.push(Missed {
                    parts,
                    subject: path.names[j].clone(),
                    share: t.share,
                    value: (t.value)(s),
                    target,
                    verdict,
                });
            }
        }
    }
    for (share, value, target) in path.part_shares(&stage.part) {
        if let (Some(target), Some(verdict)) = (target, judge(value[1], value[2], target)) {
            if verdict != Verdict::Pass {
                missed.push(Missed {
                    parts,
                    subject: "part".into(),
                    share,
                    value,
                    target,
                    verdict,
                });
            }
        }
    }
    missed
}

/// The first stage at which a target fails, and what fails there.
pub fn first_failed(path: &PathSegments, stages: &[Stage]) -> Option<Vec<Missed>> {
    stages.iter().find_map(|stage| {
        let failed: Vec<Missed> = stage_misses(path, stage)
            .into_iter()
            .filter(|m| m.verdict == Verdict::Fail)
            .collect();
        (!failed.is_empty()).then_some(failed)
    })
}

/// Writes `out/belt_life.parquet` (and records it in the folder's results
/// manifest) for `stages` of `study`, `variants` variants of `seed` each,
/// then the `compensated` stages with their table where `tune --belt-life` ran them.
pub fn write_belt_life_results(
    study: &Study,
    stages: &[Stage],
    compensated: Option<(&[Stage], &[Compensation])>,
    seed: u64,
    variants: u64,
    info: &crate::engine::BackendInfo,
    out: &std::path::Path,
) -> Result<std::path::PathBuf, RunError> {
    use crate::output::belt_life::{write_belt_life, StageRows};
    let io = RunError::Output;
    std::fs::create_dir_all(out).map_err(|source| RunError::CreateDir {
        path: out.to_path_buf(),
        source,
    })?;
    let description =
        crate::output::description::RunDescription::new(study, seed, variants, &info.backend, &info.device, 0.0);
    fn row<'a>(k: usize, s: &'a Stage, infeed: &'a [Option<f64>]) -> StageRows<'a> {
        StageRows {
            stage: k as u32,
            parts: s.wear.parts,
            preston_factor: s.wear.preston_factor,
            delta_shift: s.wear.delta_shift,
            kt_factor: s.wear.kt_factor,
            infeed,
            stats: &s.stats,
            part: &s.part,
        }
    }
    let mut rows: Vec<StageRows<'_>> = stages.iter().enumerate().map(|(k, s)| row(k, s, &[])).collect();
    if let Some((done, table)) = compensated {
        for (k, (s, c)) in done.iter().zip(table).enumerate() {
            rows.push(row(k, s, &c.shifts));
        }
    }
    let path = PathSegments::of(study);
    let file = write_belt_life(out, &path, &rows, &description.to_metadata()).map_err(io)?;
    crate::output::checksums::record_in_manifest(out, &[crate::output::files::BELT_LIFE_FILE]).map_err(io)?;
    Ok(file)
}
