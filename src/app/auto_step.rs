//! `time_step = "auto"`: a pilot that integrates the run's first variants
//! at the steps of the study's ladder and at their halves (the same
//! samples: common random numbers), and chooses the largest step whose
//! estimated discretisation error of every reported statistic is at most
//! `accuracy` times its Monte Carlo half-width at the run's variant count
//! (docs/model.md §8). The pilot always runs on the f64 CPU engine, so
//! that shards, resumed runs and GPU runs of one study choose the same step.

use std::time::Instant;

use super::RunError;
use crate::engine::cpu::CpuEngine;
use crate::engine::{Control, Engine};
use crate::model::VariantOutcome;
use crate::output::path_segments::PathSegments;
use crate::sampling::{Sample, Sampler};
use crate::stats::step_error::{step_errors, worst, StatError};
use crate::study::{ChosenStep, Design, StepLevel, StepRule, Study};

/// Which run the pilot chooses for: its seed, variant count and design
/// (the pilot's variants are the run's first ones).
#[derive(Clone, Copy, Debug)]
pub struct PilotPlan {
    pub seed: u64,
    pub run_variants: u64,
    pub design: Design,
}

/// The fewest and most pilot variants; in between, a 64th of the run.
const MIN_PILOT_VARIANTS: u64 = 256;
const MAX_PILOT_VARIANTS: u64 = 4096;

impl PilotPlan {
    /// Variants the pilot integrates at every step it judges.
    pub fn pilot_variants(&self) -> u64 {
        (self.run_variants / 64)
            .clamp(MIN_PILOT_VARIANTS, MAX_PILOT_VARIANTS)
            .min(self.run_variants.max(1))
    }

    fn samples(&self, study: &Study) -> Vec<Sample> {
        let sampler = Sampler {
            study,
            seed: self.seed,
            design: self.design,
            variants: self.run_variants,
        };
        (0..self.pilot_variants()).map(|i| sampler.sample(i)).collect()
    }
}

/// One step judged against its half: every statistic's estimated error.
#[derive(Clone, Debug)]
pub struct LevelErrors {
    /// s.
    pub time_step: f64,
    pub errors: Vec<StatError>,
}

impl LevelErrors {
    /// The largest error as a share of its half-width.
    pub fn worst_ratio(&self) -> f64 {
        worst(&self.errors).map_or(0.0, StatError::ratio)
    }

    fn summary(&self, path: &PathSegments) -> StepLevel {
        StepLevel {
            time_step: self.time_step,
            worst_ratio: self.worst_ratio(),
            worst: worst(&self.errors).map_or_else(String::new, |e| statistic_label(e, path)),
        }
    }
}

/// "p_loss of 'front-face'", "p_scrap of the part".
pub fn statistic_label(e: &StatError, path: &PathSegments) -> String {
    match e.segment {
        Some(j) => format!("{} of '{}'", e.statistic, path.names[j]),
        None => format!("{} of the part", e.statistic),
    }
}

/// Integrates the pilot's samples with `study`'s time step, counting the work.
struct PilotEngine<'a> {
    engine: &'a CpuEngine,
    samples: Vec<Sample>,
    variant_steps: u64,
}

impl PilotEngine<'_> {
    fn integrate(&mut self, study: &Study) -> Result<Vec<VariantOutcome>, RunError> {
        let control = Control {
            progress: &|_| {},
            stop: crate::interrupt::flag(),
        };
        self.variant_steps += self.samples.len() as u64 * study.steps_per_variant();
        Ok(self.engine.integrate(study, &self.samples, control)?)
    }
}

/// The errors of `study`'s own time step, from the pilot's variants at it
/// and at its half (`grindmc check --accuracy`).
pub fn errors_at_own_step(study: &Study, engine: &CpuEngine, plan: &PilotPlan) -> Result<LevelErrors, RunError> {
    let mut pilot = PilotEngine {
        engine,
        samples: plan.samples(study),
        variant_steps: 0,
    };
    let coarse = pilot.integrate(study)?;
    let fine = pilot.integrate(&study.at_time_step(study.solver.time_step / 2.0)?)?;
    Ok(LevelErrors {
        time_step: study.solver.time_step,
        errors: step_errors(&coarse, &fine, &PathSegments::of(study).part_rules(), plan.run_variants),
    })
}

/// The most variant-steps the pilot of `study` integrates for `plan`: its
/// variants at the ladder's top step and at the half of every step of the
/// ladder (when no step meets the accuracy sooner). Known before it runs.
pub fn pilot_worst_case(study: &Study, plan: &PilotPlan) -> f64 {
    let ladder = study.auto_ladder();
    let path_time = study.solver.warmup + study.segments.iter().map(|s| s.duration).sum::<f64>();
    let steps = |dt: f64| (path_time / dt).ceil();
    let top = ladder.first().map_or(0.0, |&dt| steps(dt));
    let halves: f64 = ladder.iter().map(|&dt| steps(dt / 2.0)).sum();
    plan.pilot_variants() as f64 * (top + halves)
}

/// The study at the time step a `time_step = "auto"` pilot chooses for
/// `plan`, with what it measured in `solver.step_rule`; a study with a
/// fixed or an already chosen step is returned as it is. Along with it,
/// every level's errors.
pub fn choose_time_step(
    study: &Study,
    engine: &CpuEngine,
    plan: &PilotPlan,
) -> Result<(Study, Vec<LevelErrors>), RunError> {
    let accuracy = match &study.solver.step_rule {
        StepRule::Auto { accuracy, chosen: None } => *accuracy,
        _ => return Ok((study.clone(), Vec::new())),
    };
    let started = Instant::now();
    study.auto_top()?;
    let ladder = study.auto_ladder();
    let rules = PathSegments::of(study).part_rules();
    let mut pilot = PilotEngine {
        engine,
        samples: plan.samples(study),
        variant_steps: 0,
    };
    let mut levels: Vec<LevelErrors> = Vec::new();
    let mut coarse_study = study.at_time_step(ladder[0])?;
    let mut coarse = pilot.integrate(&coarse_study)?;
    let mut reached = false;
    for &time_step in &ladder {
        let fine_study = study.at_time_step(time_step / 2.0)?;
        let fine = pilot.integrate(&fine_study)?;
        let level = LevelErrors {
            time_step,
            errors: step_errors(&coarse, &fine, &rules, plan.run_variants),
        };
        let passes = level.worst_ratio() <= accuracy;
        levels.push(level);
        if passes {
            reached = true;
            break;
        }
        (coarse_study, coarse) = (fine_study, fine);
    }
    // Not reached: the finest step the pilot integrated.
    let mut result = coarse_study;
    let path = PathSegments::of(study);
    result.solver.step_rule = StepRule::Auto {
        accuracy,
        chosen: Some(ChosenStep {
            pilot_variants: pilot.samples.len() as u64,
            pilot_variant_steps: pilot.variant_steps,
            pilot_seconds: started.elapsed().as_secs_f64(),
            run_variants: plan.run_variants,
            levels: levels.iter().map(|l| l.summary(&path)).collect(),
            reached,
        }),
    };
    Ok((result, levels))
}

/// What `grindmc check --accuracy` measures: the errors at the study's own
/// step (a fixed one; `None` when the study's step is `auto`) and the step
/// a `time_step = "auto"` pilot with `accuracy` chooses, with every level
/// it judged.
pub struct StepAccuracy {
    /// The accuracy the `auto` pilot met or tried to meet.
    pub accuracy: f64,
    pub own: Option<LevelErrors>,
    /// The study at the chosen step, the choice in its `solver.step_rule`.
    pub chosen: Study,
    pub levels: Vec<LevelErrors>,
}

impl StepAccuracy {
    /// The errors at the chosen step, if the pilot judged it.
    pub fn at_chosen(&self) -> Option<&LevelErrors> {
        self.levels.iter().find(|l| l.time_step == self.chosen.solver.time_step)
    }
}

/// Both pilots of `grindmc check --accuracy` (`accuracy`: the study's
/// `solver.accuracy` unless given).
pub fn step_accuracy(
    study: &Study,
    cpu: &CpuEngine,
    plan: &PilotPlan,
    accuracy: Option<f64>,
) -> Result<StepAccuracy, RunError> {
    let auto = study.with_auto_time_step(accuracy)?;
    let StepRule::Auto { accuracy, .. } = auto.solver.step_rule else {
        unreachable!("with_auto_time_step gives an auto rule")
    };
    let own = match study.solver.step_rule {
        StepRule::Fixed => Some(errors_at_own_step(study, cpu, plan)?),
        StepRule::Auto { .. } => None,
    };
    let (chosen, levels) = choose_time_step(&auto, cpu, plan)?;
    Ok(StepAccuracy {
        accuracy,
        own,
        chosen,
        levels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 64th of the run, never fewer than 256 (or the run) nor more than 4096.
    #[test]
    fn the_pilot_takes_a_64th_of_the_run_between_256_and_4096_variants() {
        let plan = |run_variants| PilotPlan {
            seed: 1,
            run_variants,
            design: Design::Mc,
        };
        for (run, pilot) in [
            (0, 1),
            (10, 10),
            (1_000, 256),
            (16_384, 256),
            (100_000, 1_562),
            (262_144, 4_096),
            (1_000_000, 4_096),
        ] {
            assert_eq!(plan(run).pilot_variants(), pilot, "a run of {run}");
        }
    }
}
