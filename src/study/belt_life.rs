//! `[belt_life]`: how the belt and the wheel change with the parts ground
//! (docs/model.md §17), validated; and the study at one stage of the
//! belt's life, whose physics the engines integrate unchanged.

use super::raw::RawStudy;
use super::surface::Keys;
use super::{Study, StudyError};

/// The most stages a belt-life run evaluates (each is a whole run in memory).
pub const MAX_STAGES: usize = 50;

/// `[belt_life]`, validated: the stages' part counts and the changes per part.
#[derive(Clone, Debug, PartialEq)]
pub struct BeltLifeSpec {
    /// Parts ground on the belt at each stage, ascending, the first usually 0.
    pub parts: Vec<u64>,
    /// Relative change of the Preston coefficient per part (negative: the grit dulls).
    pub preston_change: f64,
    /// The belt's thickness lost per part, m: the wheel's surface recedes
    /// and every planned intersection shrinks by it.
    pub thickness_loss: f64,
    /// Relative change of the cover's stiffness kt per part.
    pub kt_change: f64,
}

/// The wear a stage applies to every variant: factors on Kp and kt, a
/// shift of δ; and the infeed compensation the program adds at the stage.
#[derive(Clone, Debug, PartialEq)]
pub struct Wear {
    /// Parts ground before this stage.
    pub parts: u64,
    pub preston_factor: f64,
    /// Subtracted from every segment's planned intersection, m.
    pub delta_shift: f64,
    pub kt_factor: f64,
    /// Added to each segment's planned intersection, m (`tune
    /// --belt-life`'s compensation; empty: none).
    pub infeed: Vec<f64>,
}

impl Default for Wear {
    fn default() -> Self {
        Wear {
            parts: 0,
            preston_factor: 1.0,
            delta_shift: 0.0,
            kt_factor: 1.0,
            infeed: Vec::new(),
        }
    }
}

impl BeltLifeSpec {
    /// The wear after `parts` parts.
    pub fn wear(&self, parts: u64) -> Wear {
        let n = parts as f64;
        Wear {
            parts,
            preston_factor: 1.0 + self.preston_change * n,
            delta_shift: self.thickness_loss * n,
            kt_factor: 1.0 + self.kt_change * n,
            infeed: Vec::new(),
        }
    }
}

/// `[belt_life]`; `None` without the table.
pub(super) fn belt_life_table(b: &Keys<'_>, raw: &RawStudy) -> Result<Option<BeltLifeSpec>, StudyError> {
    let Some(t) = &raw.belt_life else {
        return Ok(None);
    };
    let parts = t.parts.clone();
    let ascending = parts.windows(2).all(|w| w[0] < w[1]);
    if parts.len() < 2 || parts.len() > MAX_STAGES || !ascending {
        return Err(b.invalid(
            "belt_life.parts",
            format!("{parts:?}"),
            format!("2 to {MAX_STAGES} part counts in ascending order, for example [0, 250, 500, 750, 1000]"),
        ));
    }
    let last = *parts.last().unwrap_or(&0) as f64;
    let change = |key: &str, value: Option<f64>, bound: f64, unit: &str| -> Result<f64, StudyError> {
        let v = value.unwrap_or(0.0);
        if !v.is_finite() || v.abs() > bound {
            return Err(b.invalid(
                key,
                format!("{v}"),
                format!("a change per part of at most {bound:e}{unit} in size"),
            ));
        }
        Ok(v)
    };
    let spec = BeltLifeSpec {
        preston_change: change("belt_life.preston_change", t.preston_change, 1e-2, " (relative)")?,
        thickness_loss: change("belt_life.thickness_loss", t.thickness_loss, 1e-5, " m")?,
        kt_change: change("belt_life.kt_change", t.kt_change, 1e-2, " (relative)")?,
        parts,
    };
    let end = spec.wear(last as u64);
    if end.preston_factor <= 0.0 || end.kt_factor <= 0.0 {
        return Err(b.invalid(
            "belt_life.parts",
            format!("{last}"),
            format!(
                "at the last stage the Preston coefficient would be {:.3} and the cover's stiffness {:.3} of new: both must stay above 0 (fewer parts, or smaller changes per part)",
                end.preston_factor, end.kt_factor
            ),
        ));
    }
    Ok(Some(spec))
}

impl Study {
    /// The study at the stage of its belt's life after `parts` parts: the
    /// same variants (seed, samples), integrated with the wear applied.
    /// The study itself where it has no `[belt_life]`.
    pub fn at_belt_stage(&self, parts: u64) -> Study {
        let mut stage = self.clone();
        if let Some(spec) = &self.belt_life {
            stage.wear = spec.wear(parts);
        }
        stage
    }

    /// [`Study::at_belt_stage`] with the infeed `shifts` (m, one per
    /// segment) added to the program's planned intersections.
    pub fn at_belt_stage_compensated(&self, parts: u64, shifts: &[f64]) -> Study {
        let mut stage = self.at_belt_stage(parts);
        stage.wear.infeed = shifts.to_vec();
        stage
    }
}
