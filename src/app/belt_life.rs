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
    let parts = study.belt_life.as_ref().map(|b| b.parts.clone()).unwrap_or_default();
    parts
        .into_iter()
        .map(|n| {
            let stage = study.at_belt_stage(n);
            let results = simulate(&stage, engine, seed, variants, false)?;
            Ok(Stage {
                wear: stage.wear,
                stats: results.stats,
                part: results.part,
            })
        })
        .collect()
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
    let p = &stage.part;
    if let (Some(target), Some(verdict)) = (
        path.part_scrap_target,
        judge(p.p_scrap_lo, p.p_scrap_hi, path.part_scrap_target),
    ) {
        if verdict != Verdict::Pass {
            missed.push(Missed {
                parts,
                subject: "part".into(),
                share: "p_scrap",
                value: [p.p_scrap, p.p_scrap_lo, p.p_scrap_hi],
                target,
                verdict,
            });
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
/// manifest) for `stages` of `study`, `variants` variants of `seed` each.
pub fn write_belt_life_results(
    study: &Study,
    stages: &[Stage],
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
    let rows: Vec<StageRows<'_>> = stages
        .iter()
        .map(|s| StageRows {
            parts: s.wear.parts,
            preston_factor: s.wear.preston_factor,
            delta_shift: s.wear.delta_shift,
            kt_factor: s.wear.kt_factor,
            stats: &s.stats,
            part: &s.part,
        })
        .collect();
    let path = PathSegments::of(study);
    let file = write_belt_life(out, &path, &rows, &description.to_metadata()).map_err(io)?;
    crate::output::checksums::record_in_manifest(out, &[crate::output::files::BELT_LIFE_FILE]).map_err(io)?;
    Ok(file)
}
