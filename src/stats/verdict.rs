//! Targets judged at 95 % (docs/model.md §10): a share passes when its
//! Wilson interval lies at or below the target (demonstrated), fails when
//! the interval lies above it, and is undecided otherwise.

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

/// Roughly how many variants in all would decide an undecided share: the
/// smallest count at which the Wilson interval of the same observed share
/// `p` leaves the target (to within 5 %); `None` when the share sits on
/// the target or more than 1e12 variants would be needed.
pub fn variants_to_decide(p: f64, n: u64, target: f64) -> Option<u64> {
    let decided = |m: u64| {
        let k = (p * m as f64).round() as u64;
        wilson_interval(k, m, Z95).is_some_and(|(lo, hi)| hi <= target || lo > target)
    };
    if (p - target).abs() < 1e-15 {
        return None;
    }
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
