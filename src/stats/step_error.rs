//! The discretisation error of the reported statistics, estimated from the
//! same variants integrated at a time step and at its half (common random
//! numbers), against the Monte Carlo half-width those statistics will have
//! at a run's variant count: what `time_step = "auto"` and `check
//! --accuracy` judge a time step by (docs/model.md §8).

use super::part::{Defects, SegmentRule};
use super::{quantile_sorted, wilson_interval, ForceWindow, Z95};
use crate::model::{SegmentMetrics, VariantOutcome};

/// The error at Δt per difference between Δt and Δt/2. For a method of
/// order r the difference is (1 − 2⁻ʳ) of the error at Δt; 2 is the
/// first-order value (r = 1, as a step-end loss count converges), an
/// overestimate by at most 2 for every higher order.
pub const ERROR_PER_DIFFERENCE: f64 = 2.0;

/// One statistic's estimated discretisation error at a time step.
#[derive(Clone, Debug, PartialEq)]
pub struct StatError {
    /// The statistic's name as in segments.parquet or part.parquet
    /// (`p_loss`, `fn_max_p99`, `p_scrap`, ...).
    pub statistic: &'static str,
    /// Its segment; `None` for the part.
    pub segment: Option<usize>,
    /// Estimated |error| at the coarse step, in the statistic's unit.
    pub error: f64,
    /// The 95 % Monte Carlo half-width expected at the run's variant count.
    pub half_width: f64,
}

impl StatError {
    /// The error as a share of the half-width (0 when there is no error,
    /// infinite for an error where the half-width is 0).
    pub fn ratio(&self) -> f64 {
        if self.error == 0.0 {
            0.0
        } else if self.half_width > 0.0 {
            self.error / self.half_width
        } else {
            f64::INFINITY
        }
    }
}

/// The variants that succeeded at both steps, paired: (coarse, fine)
/// metrics on every segment.
fn pairs<'a>(
    coarse: &'a [VariantOutcome],
    fine: &'a [VariantOutcome],
) -> Vec<(&'a [SegmentMetrics], &'a [SegmentMetrics])> {
    coarse
        .iter()
        .zip(fine)
        .filter(|(c, f)| c.failure.is_none() && f.failure.is_none())
        .map(|(c, f)| (c.segments.as_slice(), f.segments.as_slice()))
        .collect()
}

/// The Wilson 95 % half-width of a share `p` over `n` variants.
fn share_half_width(p: f64, n: u64) -> f64 {
    let k = (p * n as f64).round() as u64;
    wilson_interval(k.min(n), n, Z95).map_or(0.0, |(lo, hi)| 0.5 * (hi - lo))
}

/// A share's error from the variants whose flag flips between the steps:
/// |p(Δt) − p(Δt/2)| is at most the flipped share.
fn share_error(
    statistic: &'static str,
    segment: Option<usize>,
    flags: &[(bool, bool)],
    run_variants: u64,
) -> StatError {
    let n = flags.len().max(1) as f64;
    let flips = flags.iter().filter(|(c, f)| c != f).count() as f64;
    let p_fine = flags.iter().filter(|(_, f)| *f).count() as f64 / n;
    StatError {
        statistic,
        segment,
        error: ERROR_PER_DIFFERENCE * flips / n,
        half_width: share_half_width(p_fine, run_variants),
    }
}

/// The 95 % half-width of quantile `p` at `run_variants` variants: the
/// distribution-free interval's width in probability, `w = z·√(p(1−p)/N)`,
/// times the slope of the quantile function, taken from the pilot's values
/// over at least the pilot's own resolution.
fn quantile_half_width(sorted: &[f64], p: f64, run_variants: u64) -> f64 {
    let spread = p * (1.0 - p);
    let w = Z95 * (spread / run_variants.max(1) as f64).sqrt();
    let h = w.max(Z95 * (spread / sorted.len().max(1) as f64).sqrt());
    let (lo, hi) = ((p - h).max(0.0), (p + h).min(1.0));
    match (quantile_sorted(sorted, lo), quantile_sorted(sorted, hi)) {
        (Some(a), Some(b)) if hi > lo => w * (b - a) / (hi - lo),
        _ => 0.0,
    }
}

fn sorted(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    v
}

/// A quantile's error from the difference of the paired samples' quantiles.
fn quantile_error(
    statistic: &'static str,
    segment: usize,
    values: &[(f64, f64)],
    p: f64,
    run_variants: u64,
) -> StatError {
    let coarse = sorted(values.iter().map(|v| v.0));
    let fine = sorted(values.iter().map(|v| v.1));
    let difference = match (quantile_sorted(&coarse, p), quantile_sorted(&fine, p)) {
        (Some(a), Some(b)) => (a - b).abs(),
        _ => 0.0,
    };
    StatError {
        statistic,
        segment: Some(segment),
        error: ERROR_PER_DIFFERENCE * difference,
        half_width: quantile_half_width(&fine, p, run_variants),
    }
}

/// A mean's error from the mean paired difference.
fn mean_error(statistic: &'static str, segment: usize, values: &[(f64, f64)], run_variants: u64) -> StatError {
    let n = values.len().max(1) as f64;
    let difference = values.iter().map(|(c, f)| c - f).sum::<f64>() / n;
    let mean = values.iter().map(|v| v.1).sum::<f64>() / n;
    let var = values.iter().map(|v| (v.1 - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    StatError {
        statistic,
        segment: Some(segment),
        error: ERROR_PER_DIFFERENCE * difference.abs(),
        half_width: Z95 * (var / run_variants.max(1) as f64).sqrt(),
    }
}

/// The estimated errors at the coarse step of every statistic the run
/// reports and `time_step = "auto"` judges: per segment `p_loss` (contact
/// segments), `p_over` and `p_under` (where the segment has the limit),
/// `fn_min_p01`, `fn_max_p99`, `fn_mean_mean`; for the part `p_part_loss`,
/// `p_part_over`, `p_part_under` and `p_scrap` where a segment can produce
/// them. `coarse` and `fine` are the same variants at Δt and Δt/2; variants
/// that failed at either are left out.
pub fn step_errors(
    coarse: &[VariantOutcome],
    fine: &[VariantOutcome],
    rules: &[SegmentRule],
    run_variants: u64,
) -> Vec<StatError> {
    let pairs = pairs(coarse, fine);
    let mut errors = Vec::new();
    for (j, rule) in rules.iter().enumerate() {
        let at = |m: &[SegmentMetrics]| m[j];
        let flags = |flag: &dyn Fn(&SegmentMetrics) -> bool| -> Vec<(bool, bool)> {
            pairs.iter().map(|(c, f)| (flag(&at(c)), flag(&at(f)))).collect()
        };
        let values = |value: &dyn Fn(&SegmentMetrics) -> f64| -> Vec<(f64, f64)> {
            pairs.iter().map(|(c, f)| (value(&at(c)), value(&at(f)))).collect()
        };
        let w: ForceWindow = rule.window;
        if rule.expect_contact {
            errors.push(share_error("p_loss", Some(j), &flags(&|m| m.lost), run_variants));
        }
        if w.max.is_some() {
            errors.push(share_error(
                "p_over",
                Some(j),
                &flags(&|m| w.over(m.fn_max)),
                run_variants,
            ));
        }
        if w.min.is_some() {
            errors.push(share_error(
                "p_under",
                Some(j),
                &flags(&|m| w.under(m.fn_min)),
                run_variants,
            ));
        }
        errors.push(quantile_error(
            "fn_min_p01",
            j,
            &values(&|m| m.fn_min),
            0.01,
            run_variants,
        ));
        errors.push(quantile_error(
            "fn_max_p99",
            j,
            &values(&|m| m.fn_max),
            0.99,
            run_variants,
        ));
        errors.push(mean_error("fn_mean_mean", j, &values(&|m| m.fn_mean), run_variants));
    }
    let defects: Vec<(Defects, Defects)> = pairs
        .iter()
        .map(|(c, f)| (Defects::of(rules, c), Defects::of(rules, f)))
        .collect();
    let part = |statistic, exists: bool, flag: &dyn Fn(&Defects) -> bool| {
        exists.then(|| {
            let flags: Vec<(bool, bool)> = defects.iter().map(|(c, f)| (flag(c), flag(f))).collect();
            share_error(statistic, None, &flags, run_variants)
        })
    };
    let any_contact = rules.iter().any(|r| r.expect_contact);
    let any_max = rules.iter().any(|r| r.window.max.is_some());
    let any_min = rules.iter().any(|r| r.window.min.is_some());
    errors.extend(part("p_part_loss", any_contact, &|d| d.loss));
    errors.extend(part("p_part_over", any_max, &|d| d.over));
    errors.extend(part("p_part_under", any_min, &|d| d.under));
    errors.extend(part("p_scrap", any_contact || any_max || any_min, &|d| d.scrap()));
    errors
}

/// The statistic with the largest error as a share of its half-width.
pub fn worst(errors: &[StatError]) -> Option<&StatError> {
    errors.iter().max_by(|a, b| a.ratio().total_cmp(&b.ratio()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(index: u64, lost: bool, fn_min: f64, fn_max: f64, fn_mean: f64) -> VariantOutcome {
        VariantOutcome {
            index,
            segments: vec![SegmentMetrics {
                lost,
                fn_min,
                fn_max,
                fn_mean,
                ..Default::default()
            }],
            failure: None,
        }
    }

    fn rule() -> Vec<SegmentRule> {
        vec![SegmentRule {
            expect_contact: true,
            window: ForceWindow {
                min: Some(5.0),
                max: Some(50.0),
            },
        }]
    }

    fn find<'a>(errors: &'a [StatError], statistic: &str) -> &'a StatError {
        errors.iter().find(|e| e.statistic == statistic).unwrap()
    }

    #[test]
    fn flipped_variants_give_the_share_error() {
        // 200 variants; 3 lose contact only at the coarse step, 1 only at the fine one.
        let coarse: Vec<_> = (0..200)
            .map(|i| outcome(i, i < 10 || (20..23).contains(&i), 10.0, 40.0, 20.0))
            .collect();
        let fine: Vec<_> = (0..200)
            .map(|i| outcome(i, i < 10 || i == 30, 10.0, 40.0, 20.0))
            .collect();
        let errors = step_errors(&coarse, &fine, &rule(), 10_000);
        let e = find(&errors, "p_loss");
        assert!((e.error - 2.0 * 4.0 / 200.0).abs() < 1e-15);
        // Wilson 95 % at 55 of 10 000 (p = 11/200): half-width by hand.
        let (lo, hi) = wilson_interval(550, 10_000, Z95).unwrap();
        assert!((e.half_width - 0.5 * (hi - lo)).abs() < 1e-15);
        assert!((e.half_width - 0.00447).abs() < 1e-4, "{}", e.half_width);
        let part = find(&errors, "p_part_loss");
        assert_eq!(part.error, e.error);
        assert_eq!(find(&errors, "p_over").error, 0.0);
        assert_eq!(find(&errors, "p_over").ratio(), 0.0);
    }

    #[test]
    fn quantile_and_mean_errors_follow_the_paired_shift() {
        // Fine values 0..999 (uniform spacing 1 N); coarse shifted by 0.25 N.
        let fine: Vec<_> = (0..1000)
            .map(|i| outcome(i, false, i as f64, i as f64, i as f64))
            .collect();
        let coarse: Vec<_> = (0..1000)
            .map(|i| outcome(i, false, i as f64 + 0.25, i as f64 + 0.25, i as f64 + 0.25))
            .collect();
        let errors = step_errors(&coarse, &fine, &rule(), 1_000_000);
        let q = find(&errors, "fn_max_p99");
        assert!((q.error - 0.5).abs() < 1e-12);
        // Slope of the quantile function 999 N per unit probability;
        // w = 1.96·√(0.99·0.01/1e6).
        let expected = 999.0 * Z95 * (0.99f64 * 0.01 / 1e6).sqrt();
        assert!(
            (q.half_width - expected).abs() < 1e-9 * expected,
            "{} vs {expected}",
            q.half_width
        );
        let m = find(&errors, "fn_mean_mean");
        assert!((m.error - 0.5).abs() < 1e-12);
        // sd of 0..999 is √(1000·1001/12) ≈ 288.82.
        let sd = (1000.0f64 * 1001.0 / 12.0).sqrt();
        assert!((m.half_width - Z95 * sd / 1000.0).abs() < 1e-9);
    }

    #[test]
    fn failed_variants_are_left_out_of_both_sides() {
        let mut coarse: Vec<_> = (0..100).map(|i| outcome(i, false, 10.0, 40.0, 20.0)).collect();
        let fine = coarse.clone();
        coarse[7] = VariantOutcome {
            index: 7,
            segments: Vec::new(),
            failure: Some(crate::model::Failure::NonFinite { time: 0.1 }),
        };
        let errors = step_errors(&coarse, &fine, &rule(), 1000);
        assert!(errors.iter().all(|e| e.error == 0.0), "{errors:?}");
    }

    #[test]
    fn an_error_where_nothing_varies_is_infinitely_large() {
        let e = StatError {
            statistic: "fn_min_p01",
            segment: Some(0),
            error: 0.1,
            half_width: 0.0,
        };
        assert_eq!(e.ratio(), f64::INFINITY);
    }
}
