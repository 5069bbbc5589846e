//! Targets judged at 95 % (docs/model.md §10): a share passes when its
//! Wilson interval lies at or below the target (demonstrated), fails when
//! the interval lies above it, and is undecided otherwise.

use statrs::distribution::{ContinuousCDF, Normal};

use super::{wilson_interval, Z95};

/// The outcome of judging one share against its target.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Verdict {
    Pass,
    Undecided,
    Fail,
}

impl Verdict {
    /// The name in the results files and the summary.
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Pass => "pass",
            Verdict::Undecided => "undecided",
            Verdict::Fail => "fail",
        }
    }
}

/// The verdict on a share with Wilson interval `[lo, hi]` against `target`;
/// `None` without a target or without an interval (no variant succeeded).
pub fn judge(lo: Option<f64>, hi: Option<f64>, target: Option<f64>) -> Option<Verdict> {
    let (lo, hi, target) = (lo?, hi?, target?);
    Some(if hi <= target {
        Verdict::Pass
    } else if lo > target {
        Verdict::Fail
    } else {
        Verdict::Undecided
    })
}

/// The z of the sequential rule (`--until-decided`) for at most `looks`
/// looks: Φ⁻¹(1 − 0.05/(2·looks)). Each look judges every target on its
/// Wilson interval at this z and the run stops once all are decided; by
/// the union bound over the looks, the chance that a target stops in a
/// wrong pass (or a wrong fail) is at most 2.5 %, however many looks are
/// taken (a run that ends undecided is then judged at 95 %, which can add
/// as much again: docs/model.md §10). A decided interval at this z is decided at 95 % as well (the 95 %
/// interval lies inside it), so the published verdicts agree with the stop.
pub fn sequential_z(looks: u64) -> f64 {
    let alpha = 0.05 / (2.0 * looks.max(1) as f64);
    Normal::new(0.0, 1.0).map_or(Z95, |n| n.inverse_cdf(1.0 - alpha))
}

/// The verdict on `k` of `n` against `target`, on the Wilson interval at `z`.
pub fn judge_counts(k: u64, n: u64, target: f64, z: f64) -> Option<Verdict> {
    let (lo, hi) = wilson_interval(k, n, z)?;
    judge(Some(lo), Some(hi), Some(target))
}

/// Roughly how many variants in all would decide an undecided share: the
/// smallest count at which the Wilson interval of the same observed share
/// `p` leaves the target (to within 5 %); `None` when the share sits on
/// the target or more than 1e12 variants would be needed.
pub fn variants_to_decide(p: f64, n: u64, target: f64) -> Option<u64> {
    let decided = |m: u64| {
        let k = (p * m as f64).round() as u64;
        wilson_interval(k, m, Z95).is_some_and(|(lo, hi)| hi <= target || lo > target)
    };
    // A share on the target is never decided: the doubling runs out.
    let mut hi = n.max(1);
    while !decided(hi) {
        hi = hi.checked_mul(2).filter(|&m| m <= 1_000_000_000_000)?;
    }
    let mut lo = hi / 2;
    while hi - lo > (hi / 20).max(1) {
        let mid = lo + (hi - lo) / 2;
        if decided(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(hi)
}
