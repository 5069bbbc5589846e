//! The time-step policy (docs/model.md §8): the range a step may take,
//! the stability rule ωmax·Δt at the nominal inputs with its warning and
//! refusal, the ladder of candidate steps that `time_step = "auto"` judges,
//! and a study re-stepped to one of them. The pilot run that chooses among
//! the ladder's steps is in `app::auto_step`.

use std::f64::consts::TAU;
use std::path::{Path, PathBuf};

use super::diagnose::format_number;
use super::{Study, StudyError};
use crate::model;

/// The per-step limit of docs/model.md §8 as evaluated for a study.
#[derive(Clone, Debug, PartialEq)]
pub struct StepSizeReport {
    /// ωmax, rad/s.
    pub omega_max: f64,
    /// What sets ωmax.
    pub source: String,
    /// ωmax·Δt.
    pub product: f64,
}

/// The time steps a study may use, s: below the smallest, a variant of a
/// one-second path is a billion steps; above the largest, no contact mode of a
/// grinding machine is resolved.
pub(super) const MIN_TIME_STEP: f64 = 1e-9;
pub(super) const MAX_TIME_STEP: f64 = 0.1;
/// The most integration steps of one variant (warm-up and path): 1e9 steps
/// are about a minute of one core per variant.
pub(crate) const MAX_STEPS_PER_VARIANT: f64 = 1e9;

pub(super) fn check_time_step_range(file: &Path, time_step: f64) -> Result<(), StudyError> {
    if (MIN_TIME_STEP..=MAX_TIME_STEP).contains(&time_step) {
        return Ok(());
    }
    Err(StudyError::Invalid {
        file: file.to_path_buf(),
        key: "solver.time_step".into(),
        value: format_number(time_step),
        allowed: format!("must lie in [{MIN_TIME_STEP:e}, {MAX_TIME_STEP}] s"),
    })
}

/// The largest `ωmax·Δt` without a warning (docs/model.md §8), and the top
/// of the ladder of `time_step = "auto"`.
pub const AUTO_STEP_LIMIT: f64 = 0.3;
/// Halvings below the ladder's top that `time_step = "auto"` may judge.
const AUTO_LADDER_HALVINGS: u32 = 8;
/// Resolution of the segment durations for the ladder's base, s.
const DURATION_RESOLUTION: f64 = 1e-6;

/// See [`Study::auto_ladder`].
pub(super) fn auto_ladder(study: &Study) -> Vec<f64> {
    let base = duration_gcd(study.segments.iter().map(|s| s.duration));
    let omega = step_size(study).omega_max;
    let limit = if omega > 0.0 {
        AUTO_STEP_LIMIT / omega
    } else {
        f64::INFINITY
    }
    .min(MAX_TIME_STEP);
    let mut parts = (base / limit).ceil().max(1.0);
    while base / parts * omega > AUTO_STEP_LIMIT {
        parts += 1.0;
    }
    let top = base / parts;
    let path_time: f64 = study.solver.warmup + study.segments.iter().map(|s| s.duration).sum::<f64>();
    (0..=AUTO_LADDER_HALVINGS)
        .map(|k| top / f64::from(1u32 << k))
        .take_while(|dt| *dt >= MIN_TIME_STEP && path_time / dt <= MAX_STEPS_PER_VARIANT)
        .collect()
}

/// The top of [`auto_ladder`], or why there is none: the coarsest stable
/// step already gives more steps per variant than allowed.
pub(super) fn auto_top(study: &Study) -> Result<f64, StudyError> {
    auto_ladder(study).first().copied().ok_or_else(|| StudyError::Invalid {
        file: study.file.clone(),
        key: "solver.time_step".into(),
        value: "\"auto\"".into(),
        allowed: format!(
            "cannot choose a step: the largest that keeps ωmax·Δt <= {AUTO_STEP_LIMIT} ({}) gives more than the {MAX_STEPS_PER_VARIANT:e} steps per variant allowed; use shorter segments or softer contact",
            step_size(study).source
        ),
    })
}

/// The greatest common divisor of durations (s), each rounded to
/// [`DURATION_RESOLUTION`].
fn duration_gcd(durations: impl Iterator<Item = f64>) -> f64 {
    fn gcd(a: u64, b: u64) -> u64 {
        if b == 0 {
            a
        } else {
            gcd(b, a % b)
        }
    }
    let ticks = durations
        .map(|d| ((d / DURATION_RESOLUTION).round() as u64).max(1))
        .fold(0, gcd);
    ticks.max(1) as f64 * DURATION_RESOLUTION
}

/// See [`Study::at_time_step`].
pub(super) fn restep(study: &Study, time_step: f64) -> Result<Study, StudyError> {
    check_time_step_range(&study.file, time_step)?;
    let mut s = study.clone();
    for (j, seg) in s.segments.iter_mut().enumerate() {
        let steps = (seg.duration / time_step).round();
        if steps < 1.0 {
            return Err(StudyError::Invalid {
                file: study.file.clone(),
                key: format!("path.segment[{j}].duration"),
                value: format_number(seg.duration),
                allowed: format!("must be at least one time step (time step {time_step} s)"),
            });
        }
        seg.steps = steps as usize;
    }
    s.solver.time_step = time_step;
    s.solver.warmup_steps = (s.solver.warmup / time_step).round() as usize;
    s.warnings.retain(|w| !w.contains(STEP_WARNING_MARK));
    check_step_count(&s)?;
    check_step_size(&mut s)?;
    Ok(s)
}

/// Refuses a study whose variants each take more than
/// [`MAX_STEPS_PER_VARIANT`] steps.
pub(super) fn check_step_count(study: &Study) -> Result<(), StudyError> {
    let steps = study.steps_per_variant() as f64;
    if steps <= MAX_STEPS_PER_VARIANT {
        return Ok(());
    }
    Err(StudyError::Invalid {
        file: study.file.clone(),
        key: "solver.time_step".into(),
        value: format_number(study.solver.time_step),
        allowed: format!(
            "gives {steps:.3e} steps per variant (warm-up and path), more than the {MAX_STEPS_PER_VARIANT:e} allowed; use a larger time step or shorter segments"
        ),
    })
}

/// What marks the step-size warning among a study's warnings.
pub const STEP_WARNING_MARK: &str = "ωmax·Δt = ";

/// Refuses a time step beyond the stability rule of docs/model.md §8 and
/// warns above 0.3.
pub(super) fn check_step_size(study: &mut Study) -> Result<(), StudyError> {
    let file = study.file.clone();
    let file = file.as_path();
    let time_step = study.solver.time_step;
    let report = step_size(study);
    if !report.product.is_finite() {
        return Err(StudyError::Invalid {
            file: PathBuf::from(file),
            key: "solver.time_step".into(),
            value: format_number(time_step),
            allowed: format!(
                "cannot be checked: the in-contact frequencies of the nominal inputs are not finite ({}); check the masses, stiffnesses and damping",
                report.source
            ),
        });
    }
    if report.product > 1.0 {
        return Err(StudyError::Invalid {
            file: PathBuf::from(file),
            key: "solver.time_step".into(),
            value: format_number(time_step),
            allowed: format!(
                "too large: ωmax·Δt = {:.3} > 1 ({}); RK4 is inaccurate there and unstable near 2.8: use Δt <= {:.3e} s (<= {:.3e} s keeps it under {AUTO_STEP_LIMIT}), or time_step = \"auto\"",
                report.product,
                report.source,
                1.0 / report.omega_max,
                AUTO_STEP_LIMIT / report.omega_max
            ),
        });
    }
    if report.product > AUTO_STEP_LIMIT {
        study.warnings.push(format!(
            "{}: solver.time_step = {time_step}: {STEP_WARNING_MARK}{:.3} > {AUTO_STEP_LIMIT} ({}); results may be inaccurate, consider Δt <= {:.3e} s",
            file.display(),
            report.product,
            report.source,
            AUTO_STEP_LIMIT / report.omega_max
        ));
    }
    Ok(())
}

/// docs/model.md §8's step-size rule at the nominal inputs.
pub(super) fn step_size(study: &Study) -> StepSizeReport {
    StepSizeReport::of(&segment_linearisations(study), study.solver.time_step)
}

impl StepSizeReport {
    /// The rule over segments already linearised, for the time step `time_step`.
    pub fn of(segments: &[SegmentLinearisation], time_step: f64) -> StepSizeReport {
        // The first segment that reaches the maximum names its source, as the
        // frequencies are compared in order: modes and wheel speed per segment,
        // then the harmonics.
        let mut best: Option<&SegmentLinearisation> = None;
        for seg in segments {
            if best.is_none_or(|b| seg.omega_max > b.omega_max) {
                best = Some(seg);
            }
        }
        let (omega_max, source) = best.map_or((0.0, String::new()), |b| (b.omega_max, b.source.clone()));
        StepSizeReport {
            omega_max,
            source,
            product: omega_max * time_step,
        }
    }
}

/// One segment's in-contact linearisation at the nominal inputs
/// (docs/model.md §13) and the largest angular frequency the time step
/// must resolve there (docs/model.md §8).
#[derive(Clone, Debug)]
pub struct SegmentLinearisation {
    pub linearisation: model::Linearisation,
    /// The largest of the top in-contact mode, the wheel speed and every
    /// residual harmonic, rad/s.
    pub omega_max: f64,
    /// What sets `omega_max`.
    pub source: String,
}

fn segment_linearisations(study: &Study) -> Vec<SegmentLinearisation> {
    let sample = study.nominal_sample();
    let machine = study.machine(&sample);
    let harmonics: Vec<f64> = study
        .machine
        .harmonics
        .iter()
        .map(|h| TAU * h.frequency.value(&sample))
        .collect();
    study
        .segments
        .iter()
        .enumerate()
        .map(|(j, seg)| {
            let linearisation = model::linearise(
                &machine,
                &study.robot(j, &sample),
                &study.geometry(j, &sample),
                study.delta_static(j, &sample).0,
            );
            let top = linearisation.natural_omega[2];
            let (mut omega_max, mut source) = (0.0, String::new());
            if top > omega_max {
                omega_max = top;
                source = format!("in-contact mode of {:.1} Hz in segment '{}'", top / TAU, seg.name);
            }
            let wheel = TAU * seg.wheel_speed.value(&sample);
            if wheel > omega_max {
                omega_max = wheel;
                source = format!("wheel speed in segment '{}'", seg.name);
            }
            for (i, &w) in harmonics.iter().enumerate() {
                if w > omega_max {
                    omega_max = w;
                    source = format!("machine.harmonics[{i}]");
                }
            }
            SegmentLinearisation {
                linearisation,
                omega_max,
                source,
            }
        })
        .collect()
}

impl Study {
    /// Every segment's linearisation and largest frequency at the nominal inputs.
    pub(crate) fn segment_linearisations(&self) -> Vec<SegmentLinearisation> {
        segment_linearisations(self)
    }
}
