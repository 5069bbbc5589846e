//! Comparing two runs (docs/model.md §10): the difference of two shares with
//! Newcombe's hybrid score interval and the two-proportion z-test, and the
//! difference of two quantiles with distribution-free order-statistic
//! intervals combined by MOVER.

use statrs::distribution::{Binomial, ContinuousCDF, DiscreteCDF, Normal};

use super::{quantile_sorted, wilson_interval, Z95};

/// A difference `b − a` with its 95 % interval, and whether it is
/// significant at 5 % (with the test's p-value where there is one).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Difference {
    pub a: f64,
    pub b: f64,
    pub difference: f64,
    pub lo: f64,
    pub hi: f64,
    pub p_value: Option<f64>,
    pub significant: bool,
}

/// Two shares `ka/na` (run A) and `kb/nb` (run B) of independent samples:
/// the difference `pb − pa` with Newcombe's hybrid score interval (method 10
/// of Newcombe 1998, built from the two Wilson intervals), and the pooled
/// two-proportion z-test. `None` when either run has no variant.
pub fn share_difference(ka: u64, na: u64, kb: u64, nb: u64) -> Option<Difference> {
    let (la, ua) = wilson_interval(ka, na, Z95)?;
    let (lb, ub) = wilson_interval(kb, nb, Z95)?;
    let (pa, pb) = (ka as f64 / na as f64, kb as f64 / nb as f64);
    let d = pb - pa;
    let lo = d - ((pb - lb).powi(2) + (ua - pa).powi(2)).sqrt();
    let hi = d + ((ub - pb).powi(2) + (pa - la).powi(2)).sqrt();
    let pooled = (ka + kb) as f64 / (na + nb) as f64;
    let se = (pooled * (1.0 - pooled) * (1.0 / na as f64 + 1.0 / nb as f64)).sqrt();
    let p_value = if se > 0.0 {
        let z = d / se;
        Normal::new(0.0, 1.0).ok().map(|n| 2.0 * (1.0 - n.cdf(z.abs())))
    } else {
        // Both runs all 0 or all 1: no difference to test.
        Some(1.0)
    };
    Some(Difference {
        a: pa,
        b: pb,
        difference: d,
        lo,
        hi,
        significant: p_value.is_some_and(|p| p < 0.05),
        p_value,
    })
}

/// Two independent estimates `a` and `b`, each `(estimate, lo, hi)` with
/// its own 95 % interval (a rare-event estimator's, a bound as `[0, hi]`,
/// or a Wilson interval): the difference `b − a` with the MOVER interval
/// of Zou & Donner (2008), `d − √((b − l_b)² + (u_a − a)²)` to
/// `d + √((u_b − b)² + (a − l_a)²)` (Newcombe's hybrid interval is the
/// case of two Wilson intervals), significant when it excludes 0. No
/// p-value: the intervals are not all of one test's kind.
pub fn interval_difference(a: (f64, f64, f64), b: (f64, f64, f64)) -> Difference {
    let ((pa, la, ua), (pb, lb, ub)) = (a, b);
    let d = pb - pa;
    let lo = d - ((pb - lb).powi(2) + (ua - pa).powi(2)).sqrt();
    let hi = d + ((ub - pb).powi(2) + (pa - la).powi(2)).sqrt();
    Difference {
        a: pa,
        b: pb,
        difference: d,
        lo,
        hi,
        p_value: None,
        significant: lo > 0.0 || hi < 0.0,
    }
}

/// The share of the interval's miss on each side: 2.5 %, for 95 %.
const TAIL: f64 = 0.025;

/// The distribution-free 95 % interval of quantile `q` of ascending
/// `sorted` (with the quantile itself): the order statistics x₍ₗ₎ and x₍ᵤ₎
/// (ranks from 1) where, with B ~ Binomial(n, q) the count of values below
/// the quantile, l is the largest rank with P(B < l) ≤ 2.5 % and u the
/// smallest with P(B ≥ u) ≤ 2.5 %. The quantile lies in [x₍ₗ₎, x₍ᵤ₎] exactly
/// when l ≤ B < u, so the interval covers it with probability at least 95 %
/// for every n and q, not only where the normal approximation holds. Where
/// no rank qualifies (too few values beyond the quantile, as for the 1 %
/// quantile of fewer than 368 values: P(B = 0) = 0.99ⁿ > 2.5 %), the
/// sample does not bound the quantile on that side and the end is −∞ or
/// +∞. `None` for no values or `q` outside [0, 1].
pub fn quantile_interval(sorted: &[f64], q: f64) -> Option<(f64, f64, f64)> {
    let n = sorted.len() as u64;
    let estimate = quantile_sorted(sorted, q)?;
    let below = Binomial::new(q, n).ok()?;
    // F(k) = P(B ≤ k) rises with k: l is the first k with F(k) > 2.5 %
    // (then P(B < l) = F(l − 1) ≤ 2.5 %), u − 1 the first with
    // F(k) ≥ 97.5 % among 0..n − 1.
    let lo = match first_count(n, |k| below.cdf(k) > TAIL) {
        Some(l) if l >= 1 => sorted[l as usize - 1],
        _ => f64::NEG_INFINITY,
    };
    let hi = match first_count(n - 1, |k| below.cdf(k) >= 1.0 - TAIL) {
        Some(k) => sorted[k as usize],
        None => f64::INFINITY,
    };
    Some((lo, estimate, hi))
}

/// The smallest `k` in `0..=k_max` for which `holds(k)`, given that it
/// holds from some `k` on (a monotone predicate), by bisection; `None` if it
/// holds for none.
fn first_count(k_max: u64, holds: impl Fn(u64) -> bool) -> Option<u64> {
    if !holds(k_max) {
        return None;
    }
    let (mut lo, mut hi) = (0, k_max);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if holds(mid) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    Some(lo)
}

/// Quantile `q` of two independent samples (each ascending): the difference
/// `b − a` with the MOVER interval (Zou and Donner 2008) from the two
/// order-statistic intervals; significant when it excludes 0.
pub fn quantile_difference(a: &[f64], b: &[f64], q: f64) -> Option<Difference> {
    let (la, qa, ua) = quantile_interval(a, q)?;
    let (lb, qb, ub) = quantile_interval(b, q)?;
    let d = qb - qa;
    let lo = d - ((qb - lb).powi(2) + (ua - qa).powi(2)).sqrt();
    let hi = d + ((ub - qb).powi(2) + (qa - la).powi(2)).sqrt();
    Some(Difference {
        a: qa,
        b: qb,
        difference: d,
        lo,
        hi,
        p_value: None,
        significant: lo > 0.0 || hi < 0.0,
    })
}

/// The side of a statistic where the risk is smaller: a share of scrap,
/// contact loss or force outside its limits is better lower; the low force
/// quantile is better higher (away from contact loss), the high one lower
/// (away from over-force). An air move's contact loss and low force are
/// neither: it is meant to be free of the wheel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BetterWhen {
    Lower,
    Higher,
    Neither,
}

impl BetterWhen {
    pub fn name(self) -> &'static str {
        match self {
            BetterWhen::Lower => "lower",
            BetterWhen::Higher => "higher",
            BetterWhen::Neither => "neither",
        }
    }
}

/// What a difference `b − a` means for the risk: better or worse where it
/// is significant at 5 %, otherwise no significant change; not judged for a
/// statistic that is not a risk either way.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Change {
    Better,
    Worse,
    Unchanged,
    NotJudged,
}

impl Change {
    /// The change of `d` for a statistic that is better on side `better`.
    pub fn of(d: &Difference, better: BetterWhen) -> Change {
        let towards_better = match better {
            BetterWhen::Lower => d.difference < 0.0,
            BetterWhen::Higher => d.difference > 0.0,
            BetterWhen::Neither => return Change::NotJudged,
        };
        match (d.significant, d.difference == 0.0, towards_better) {
            (false, _, _) | (true, true, _) => Change::Unchanged,
            (true, false, true) => Change::Better,
            (true, false, false) => Change::Worse,
        }
    }

    /// The value of `compare.parquet`'s `change` column.
    pub fn name(self) -> &'static str {
        match self {
            Change::Better => "better",
            Change::Worse => "worse",
            Change::Unchanged => "unchanged",
            Change::NotJudged => "not_judged",
        }
    }

    /// The words of the tables: `better`, `worse`, `no significant change`,
    /// `not judged`.
    pub fn words(self) -> &'static str {
        match self {
            Change::Unchanged => "no significant change",
            Change::NotJudged => "not judged",
            c => c.name(),
        }
    }
}
