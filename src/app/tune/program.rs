//! The robot program as `tune` changes it: the planned intersection
//! (`delta_start`, `delta_end`) of every segment, shifted.
//!
//! Each tuned segment j has a shift s_j (k_j grid steps). A segment with
//! one infeed from start to end (a *level* segment: a face) moves as a
//! whole; a *ramp* (start ≠ end) and an air move join their neighbours.
//! Where two segments join continuously in the study, the joint stays
//! continuous and moves with the side that owns it: a level contact
//! segment owns a joint against a ramp or an air move, a ramp owns one
//! against an air move; two ramps (or two air moves) sum their shifts;
//! two level segments keep their own levels (the joint becomes a step, as
//! between two faces the study already steps between). A joint that is a
//! step in the study stays a step: each side moves with its own segment.
//! So a ramp's shift moves only its free ends (its touch-down or lift-off
//! side), and a ramp between two faces is set by them alone.

use crate::study::{Param, Study};

/// The programmed infeed of every segment, (start, end), m.
pub type Infeed = Vec<(f64, f64)>;

/// The study's infeed values; every segment's must be fixed values (a
/// distribution has no single programmed value to shift).
pub fn base_infeed(study: &Study) -> Result<Infeed, String> {
    study
        .segments
        .iter()
        .enumerate()
        .map(|(j, s)| match (s.delta_start, s.delta_end) {
            (Param::Fixed(a), Param::Fixed(b)) => Ok((a, b)),
            _ => Err(format!(
                "path.segment[{j}] ('{}'): delta_start and delta_end must be fixed values for tune (a distribution is not a programmed infeed)",
                s.name
            )),
        })
        .collect()
}

/// For each joint between segment j and j + 1: true when the study's path
/// is continuous there.
pub fn continuous_joints(infeed: &[(f64, f64)]) -> Vec<bool> {
    infeed.windows(2).map(|w| w[0].1 == w[1].0).collect()
}

/// A value to 12 significant digits, so that a tuned study reads
/// `0.00094`, not `0.0009400000000000001`.
fn tidy(v: f64) -> f64 {
    format!("{v:.11e}").parse().unwrap_or(v)
}

/// What a segment is to its joints.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Role {
    Air,
    Ramp,
    Level,
}

/// Each segment's role: air move, ramp or level contact segment.
pub fn roles(study: &Study, infeed: &[(f64, f64)]) -> Vec<Role> {
    study
        .segments
        .iter()
        .zip(infeed)
        .map(|(s, &(a, b))| match (s.expect_contact, a == b) {
            (false, _) => Role::Air,
            (true, false) => Role::Ramp,
            (true, true) => Role::Level,
        })
        .collect()
}

/// The shifts (grid steps) of the left segment's end and the right
/// segment's start at a continuous joint.
fn joint_shifts(left: (Role, i64), right: (Role, i64)) -> (i64, i64) {
    use std::cmp::Ordering::*;
    match left.0.cmp(&right.0) {
        Greater => (left.1, left.1),
        Less => (right.1, right.1),
        Equal if left.0 == Role::Level => (left.1, right.1),
        Equal => (left.1 + right.1, left.1 + right.1),
    }
}

/// The infeed after shifting segment j by `steps[j]` grid steps of
/// `resolution` metres. Both sides of a continuous joint are computed from
/// the same integer sum, so they are equal bit for bit.
pub fn shifted_infeed(base: &[(f64, f64)], roles: &[Role], joints: &[bool], steps: &[i64], resolution: f64) -> Infeed {
    let n = base.len();
    let mut ends: Vec<(i64, i64)> = steps.iter().map(|&k| (k, k)).collect();
    for j in 0..n.saturating_sub(1) {
        if joints[j] {
            let (l, r) = joint_shifts((roles[j], steps[j]), (roles[j + 1], steps[j + 1]));
            ends[j].1 = l;
            ends[j + 1].0 = r;
        }
    }
    (0..n)
        .map(|j| {
            (
                tidy(base[j].0 + ends[j].0 as f64 * resolution),
                tidy(base[j].1 + ends[j].1 as f64 * resolution),
            )
        })
        .collect()
}

/// True when a shift of segment j changes any infeed value (a ramp whose
/// both ends belong to level neighbours has none of its own).
pub fn shift_moves_anything(base: &[(f64, f64)], roles: &[Role], joints: &[bool], j: usize) -> bool {
    let mut steps = vec![0; base.len()];
    steps[j] = 1;
    shifted_infeed(base, roles, joints, &steps, 1e-6)
        != shifted_infeed(base, roles, joints, &[0].repeat(base.len()), 1e-6)
}

/// A study's infeed with what shifting it needs: each segment's role and
/// which joints are continuous, derived once.
#[derive(Clone, Debug, PartialEq)]
pub struct Program {
    pub infeed: Infeed,
    pub roles: Vec<Role>,
    pub joints: Vec<bool>,
}

impl Program {
    pub fn of(study: &Study) -> Result<Self, String> {
        let infeed = base_infeed(study)?;
        Ok(Program {
            roles: roles(study, &infeed),
            joints: continuous_joints(&infeed),
            infeed,
        })
    }

    /// The infeed with segment j shifted by `steps[j]` grid steps.
    pub fn shifted(&self, steps: &[i64], resolution: f64) -> Infeed {
        shifted_infeed(&self.infeed, &self.roles, &self.joints, steps, resolution)
    }

    /// True when a shift of segment j changes any infeed value.
    pub fn moves(&self, j: usize) -> bool {
        shift_moves_anything(&self.infeed, &self.roles, &self.joints, j)
    }

    /// The segments whose infeed a shift of segment j changes (j itself
    /// among them when it moves anything): its joint-following neighbours.
    pub fn moved_by(&self, j: usize) -> Vec<usize> {
        let mut steps = vec![0; self.infeed.len()];
        steps[j] = 1;
        let moved = self.shifted(&steps, 1e-6);
        let base = self.shifted(&vec![0; self.infeed.len()], 1e-6);
        (0..self.infeed.len()).filter(|&i| moved[i] != base[i]).collect()
    }
}

/// The study with the given infeed.
pub fn with_infeed(study: &Study, infeed: &[(f64, f64)]) -> Study {
    let mut s = study.clone();
    for (seg, &(a, b)) in s.segments.iter_mut().zip(infeed) {
        seg.delta_start = Param::Fixed(a);
        seg.delta_end = Param::Fixed(b);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shift_moves_its_segment_and_the_joints_it_owns() {
        use Role::*;
        // approach (air) → ramp → face | step | face2 → face3 (continuous, level)
        let base = [
            (-2e-3, 0.5e-3),
            (0.5e-3, 0.9e-3),
            (0.9e-3, 0.9e-3),
            (0.55e-3, 0.55e-3),
            (0.55e-3, 0.55e-3),
        ];
        let roles = [Air, Ramp, Level, Level, Level];
        let joints = continuous_joints(&base);
        assert_eq!(joints, [true, true, false, true]);
        let res = 1e-6;
        // The face by +20 µm: the ramp's end follows, the step to face2 stays a step.
        let moved = shifted_infeed(&base, &roles, &joints, &[0, 0, 20, 0, 0], res);
        assert_eq!(moved[0], base[0]);
        assert_eq!(moved[1], (0.5e-3, 0.92e-3));
        assert_eq!(moved[2], (0.92e-3, 0.92e-3));
        assert_eq!(&moved[3..], &base[3..]);
        // The ramp by -30 µm: its free start moves, and the approach's end
        // with it; its end belongs to the face. Two level segments that meet
        // keep their own levels.
        let both = shifted_infeed(&base, &roles, &joints, &[0, -30, 20, 7, -4], res);
        assert_eq!(both[0], (-2e-3, 0.47e-3));
        assert_eq!(both[1], (0.47e-3, 0.92e-3));
        assert_eq!(both[2], (0.92e-3, 0.92e-3));
        assert_eq!(both[3], (0.557e-3, 0.557e-3));
        assert_eq!(both[4], (0.546e-3, 0.546e-3));
        for j in 0..2 {
            assert_eq!(both[j].1, both[j + 1].0, "joint {j}");
        }
        // A ramp between two faces has no end of its own.
        let between = [(0.9e-3, 0.9e-3), (0.9e-3, 0.8e-3), (0.8e-3, 0.8e-3)];
        let r = [Level, Ramp, Level];
        let j = continuous_joints(&between);
        assert!(!shift_moves_anything(&between, &r, &j, 1));
        assert!(shift_moves_anything(&between, &r, &j, 0));
        assert!(shift_moves_anything(&base, &roles, &joints, 1));
        // Two ramps that meet sum their shifts.
        let ramps = [(0.5e-3, 0.7e-3), (0.7e-3, 0.9e-3)];
        let s = shifted_infeed(&ramps, &[Ramp, Ramp], &[true], &[5, 3], res);
        assert_eq!((s[0].1, s[1].0), (0.708e-3, 0.708e-3));
    }
}
