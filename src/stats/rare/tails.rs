//! Far-tail quantiles of a margin from importance sampling's weighted
//! draws (docs/model.md §15.1): the force envelope's tails where plain
//! Monte Carlo has no sample, `fn_max_p9999` and the like.
//!
//! With weights wᵢ = φ(zᵢ)/q(zᵢ) of n draws, the share of the nominal
//! distribution with margin at most x is estimated without bias by
//! Ŝ(x) = (1/n) Σ wᵢ·1{mᵢ ≤ x}, with the CLT interval of a weighted mean
//! (as the shares' own, [`super::importance::WeightedSums`]). The lower
//! p-quantile is q = inf{x : S(x) ≥ p}; its estimate is the smallest draw's
//! margin at which Ŝ reaches p, and its 95 % interval is the set of
//! margins x at which p lies inside the 95 % interval of Ŝ(x) (the test
//! inversion of Ŝ's interval, as for a plain order-statistic interval).

use super::{Status, MIN_EFFECTIVE_HITS};
use crate::stats::Z95;

/// A margin's lower quantile at a small level.
#[derive(Clone, Debug, PartialEq)]
pub struct TailQuantile {
    /// The share p below the quantile.
    pub level: f64,
    pub value: f64,
    /// 95 % interval.
    pub lo: f64,
    pub hi: f64,
    /// Effective draws at or below the estimate: (Σw)²/Σw² of their weights.
    pub ess: f64,
    pub status: Status,
}

/// The lower `level`-quantile of the margins of `draws` (margin, weight),
/// the draws that did not fail numerically. Untrusted where fewer than
/// [`MIN_EFFECTIVE_HITS`] effective draws lie at or below the estimate
/// (a few large weights carry it) or where the draws' weights do not
/// reach the level; the interval's upper end is the largest margin drawn
/// where Ŝ's interval never passes the level above it.
pub fn lower_quantile(draws: &[(f64, f64)], level: f64) -> TailQuantile {
    let mut sorted: Vec<(f64, f64)> = draws.iter().copied().filter(|(m, _)| !m.is_nan()).collect();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = sorted.len() as f64;
    let untrusted = |why: String| TailQuantile {
        level,
        value: f64::NAN,
        lo: f64::NAN,
        hi: f64::NAN,
        ess: 0.0,
        status: Status::Untrusted(why),
    };
    if sorted.len() < 2 {
        return untrusted("fewer than two draws".into());
    }
    let (mut sum, mut sum_sq) = (0.0, 0.0);
    let (mut value, mut lo, mut hi) = (None, None, None);
    for &(m, w) in &sorted {
        sum += w;
        sum_sq += w * w;
        let s = sum / n;
        let variance = ((sum_sq / n - s * s) * n / (n - 1.0)).max(0.0);
        let half = Z95 * (variance / n).sqrt();
        if lo.is_none() && s + half >= level {
            lo = Some(m);
        }
        if value.is_none() && s >= level {
            value = Some(m);
        }
        if s - half > level {
            hi = Some(m);
            break;
        }
    }
    let (Some(value), Some(lo)) = (value, lo) else {
        return untrusted(format!(
            "the draws' weights sum to a share of {:.3e}, below the level {level:e}",
            sum / n
        ));
    };
    let ess = effective_draws(sorted.iter().take_while(|(m, _)| *m <= value).map(|(_, w)| *w));
    let status = if ess < MIN_EFFECTIVE_HITS {
        Status::Untrusted(format!(
            "effective sample size {ess:.1} of the draws beyond the quantile is below {MIN_EFFECTIVE_HITS}"
        ))
    } else {
        Status::Resolved
    };
    TailQuantile {
        level,
        value,
        lo,
        hi: hi.unwrap_or(sorted[sorted.len() - 1].0),
        ess,
        status,
    }
}

/// (Σw)²/Σw² of the weights.
fn effective_draws(weights: impl Iterator<Item = f64>) -> f64 {
    let (sum, sum_sq) = weights.fold((0.0, 0.0), |(s, q), w| (s + w, q + w * w));
    if sum_sq > 0.0 {
        sum * sum / sum_sq
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Unit weights: the estimate is the ⌈n·p⌉-th smallest margin, and the
    /// interval's ends are the order statistics where the share's normal
    /// interval k/n ± 1.96·√(k/n·(1 − k/n)/(n − 1)) first reaches and
    /// first passes the level, worked out by hand for n = 1000, p = 0.1.
    #[test]
    fn unit_weights_give_the_order_statistic_and_its_interval() {
        let draws: Vec<(f64, f64)> = (0..1000).rev().map(|i| (i as f64, 1.0)).collect();
        let q = lower_quantile(&draws, 0.1);
        // Ŝ at the margin i is (i + 1)/1000: it reaches 0.1 at i = 99.
        assert_eq!(q.value, 99.0);
        // k = 82: 0.082 + 1.96·√(0.082·0.918/999) = 0.0990 < 0.1;
        // k = 83: 0.083 + 1.96·√(0.083·0.917/999) = 0.1001 ≥ 0.1.
        assert_eq!(q.lo, 82.0);
        // k = 119: 0.119 − 1.96·√(0.119·0.881/999) = 0.0989;
        // k = 120: 0.120 − 0.0201 = 0.0999 ≤ 0.1; k = 121: 0.1008 > 0.1.
        assert_eq!(q.hi, 120.0);
        assert!((q.ess - 100.0).abs() < 1e-9);
        assert_eq!(q.status, Status::Resolved);
    }

    /// Draws tied at the quantile (an atom: fn_min is 0 wherever contact
    /// is lost) all count as beyond it: a quantile inside the atom is
    /// resolved with an interval of the atom alone.
    #[test]
    fn an_atom_at_the_quantile_resolves_it() {
        let mut draws: Vec<(f64, f64)> = (0..50).map(|_| (0.0, 1.0)).collect();
        draws.extend((1..=950).map(|i| (i as f64, 1.0)));
        let q = lower_quantile(&draws, 1e-3);
        assert_eq!((q.value, q.lo, q.hi), (0.0, 0.0, 0.0), "{q:?}");
        assert!((q.ess - 50.0).abs() < 1e-9, "{q:?}");
        assert_eq!(q.status, Status::Resolved);
    }

    /// The share's variance has Bessel's n/(n − 1): ten unit draws, level
    /// 0.29. At the first draw Ŝ = 0.1 with half-width 1.96·√(0.09·10/9/10)
    /// = 0.196, so 0.296 ≥ 0.29 reaches the level and the lower end is the
    /// first margin (with n/(n + 1) the half-width is 0.177 and it would
    /// be the second); the upper end is the seventh, where 0.7 − 0.299 =
    /// 0.401 passes the level and the sixth's 0.6 − 0.320 = 0.280 does not;
    /// the estimate the third (Ŝ = 0.3), untrusted with three effective draws.
    #[test]
    fn a_small_sample_interval_has_the_bessel_corrected_variance() {
        let draws: Vec<(f64, f64)> = (1..=10).map(|i| (i as f64, 1.0)).collect();
        let q = lower_quantile(&draws, 0.29);
        assert_eq!((q.lo, q.value, q.hi), (1.0, 3.0, 7.0), "{q:?}");
        assert!(matches!(q.status, Status::Untrusted(_)));
    }

    /// Exactly 30 effective draws at or below the estimate resolve it (the
    /// threshold is "fewer than 30" untrusted): 300 unit draws at 0.1.
    #[test]
    fn thirty_effective_draws_resolve_the_quantile() {
        let draws: Vec<(f64, f64)> = (0..300).map(|i| (i as f64, 1.0)).collect();
        let q = lower_quantile(&draws, 0.1);
        assert_eq!((q.value, q.ess), (29.0, 30.0), "{q:?}");
        assert_eq!(q.status, Status::Resolved);
    }

    /// Two draws are enough for an estimate; one or none give none, said so.
    #[test]
    fn two_draws_give_an_estimate_and_fewer_say_why_not() {
        let q = lower_quantile(&[(1.0, 1.0), (2.0, 1.0)], 0.5);
        assert_eq!(q.value, 1.0, "{q:?}");
        for draws in [&[][..], &[(1.0, 1.0)][..]] {
            let q = lower_quantile(draws, 0.5);
            assert!(q.value.is_nan(), "{q:?}");
            assert_eq!(q.status, Status::Untrusted("fewer than two draws".into()));
        }
    }

    /// Too few draws below the level is untrusted, and weights that do not
    /// reach the level give no estimate, said so.
    #[test]
    fn thin_tails_are_untrusted_never_a_number_that_looks_resolved() {
        let draws: Vec<(f64, f64)> = (0..1000).map(|i| (i as f64, 1.0)).collect();
        let q = lower_quantile(&draws, 0.01);
        assert!(matches!(q.status, Status::Untrusted(_)), "{q:?}");
        assert_eq!(q.value, 9.0);
        let light: Vec<(f64, f64)> = (0..1000).map(|i| (i as f64, 1e-5)).collect();
        let q = lower_quantile(&light, 0.1);
        assert!(q.value.is_nan() && matches!(q.status, Status::Untrusted(_)), "{q:?}");
    }
}
