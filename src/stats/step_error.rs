//! The discretisation error of the reported statistics, estimated from the
//! same variants integrated at a time step and at its half (common random
//! numbers), against the Monte Carlo half-width those statistics will have
//! at a run's variant count: what `time_step = "auto"` and `check
//! --accuracy` judge a time step by (docs/model.md §8). Shares are judged
//! by the shift of a kernel-smoothed indicator of a continuous margin
//! (`fn_max − limit`, `limit − fn_min`, `−fn_min` for contact), quantiles
//! by the difference of the paired samples' quantiles, means by the mean
//! paired difference.

use super::part::{Defects, SegmentRule};
use super::{mean_sd, quantile_sorted, sorted, wilson_interval, ForceWindow, Z95};
use crate::model::{SegmentMetrics, VariantOutcome};
use crate::study::normal_cdf;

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

/// One share's paired view of a variant at the two steps: whether the
/// event happened (coarse, fine) and its margin, a continuous quantity that
/// is `>= 0` where the event happens (for `p_over`, `fn_max − limit`).
#[derive(Clone, Copy, Debug)]
struct Paired {
    flag: (bool, bool),
    margin: (f64, f64),
    indicator: Indicator,
}

/// How a margin's event is smoothed.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Indicator {
    /// `Φ(m/b)`: the margin crosses its threshold (`p_over`, `p_under`).
    Threshold,
    /// `min(1, 2·Φ(m/b))` for `m = −fn_min <= 0`, 1 for a lost variant
    /// (margin 0): contact loss, where the lost side has no depth.
    OneSided,
}

/// Silverman's bandwidth of `values`: `0.9·min(sd, IQR/1.34)·n^(−1/5)`.
fn bandwidth(values: &[f64]) -> f64 {
    let n = values.len();
    let Some(sd) = mean_sd(values).1 else {
        return 0.0;
    };
    let s = sorted(values.to_vec());
    let iqr = quantile_sorted(&s, 0.75).unwrap_or(0.0) - quantile_sorted(&s, 0.25).unwrap_or(0.0);
    let scale = if iqr > 0.0 { sd.min(iqr / 1.34) } else { sd };
    0.9 * scale * (n as f64).powf(-0.2)
}

/// The smoothed event indicator (the step indicator where `b` is 0).
fn smooth(indicator: Indicator, margin: f64, b: f64) -> f64 {
    if b.is_nan() || b <= 0.0 {
        return f64::from(u8::from(margin >= 0.0));
    }
    match indicator {
        Indicator::Threshold => normal_cdf(margin / b),
        Indicator::OneSided => (2.0 * normal_cdf(margin / b)).min(1.0),
    }
}

/// A share's error from the paired margins: the shift of the share is the
/// mean shift of the kernel-smoothed indicator, `Σ [Φ(m_c/b) − Φ(m_f/b)]/n`
/// with Silverman's bandwidth of the fine margins: the density at the
/// threshold times the mean shift there. A variant that sits on the
/// threshold and flips for a shift far below the margins' spread moves it
/// by that shift, not by one whole variant; a variant whose margin moves
/// across the spread still counts in full.
fn share_error(statistic: &'static str, segment: Option<usize>, paired: &[Paired], run_variants: u64) -> StatError {
    let n = paired.len().max(1) as f64;
    let fine: Vec<f64> = paired.iter().map(|v| v.margin.1).collect();
    let b = bandwidth(&fine);
    let shift = paired
        .iter()
        .map(|v| smooth(v.indicator, v.margin.0, b) - smooth(v.indicator, v.margin.1, b))
        .sum::<f64>()
        / n;
    let p_fine = paired.iter().filter(|v| v.flag.1).count() as f64 / n;
    StatError {
        statistic,
        segment,
        error: ERROR_PER_DIFFERENCE * shift.abs(),
        half_width: share_half_width(p_fine, run_variants),
    }
}

/// The part's scrap share from its three smoothed components, each with
/// its own bandwidth: `1 − Π(1 − Φ(m_k/b_k))`.
fn scrap_error(components: &[Vec<Paired>], flags: &[(bool, bool)], run_variants: u64) -> StatError {
    let n = flags.len().max(1) as f64;
    let bands: Vec<f64> = components
        .iter()
        .map(|c| bandwidth(&c.iter().map(|v| v.margin.1).collect::<Vec<_>>()))
        .collect();
    let scrap = |i: usize, coarse: bool| {
        1.0 - components
            .iter()
            .zip(&bands)
            .map(|(c, &b)| {
                let v = c[i];
                1.0 - smooth(v.indicator, if coarse { v.margin.0 } else { v.margin.1 }, b)
            })
            .product::<f64>()
    };
    let shift = (0..flags.len()).map(|i| scrap(i, true) - scrap(i, false)).sum::<f64>() / n;
    let p_fine = flags.iter().filter(|f| f.1).count() as f64 / n;
    StatError {
        statistic: "p_scrap",
        segment: None,
        error: ERROR_PER_DIFFERENCE * shift.abs(),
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

/// A quantile's error from the difference of the paired samples' quantiles.
fn quantile_error(
    statistic: &'static str,
    segment: usize,
    values: &[(f64, f64)],
    p: f64,
    run_variants: u64,
) -> StatError {
    let coarse = sorted(values.iter().map(|v| v.0).collect());
    let fine = sorted(values.iter().map(|v| v.1).collect());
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
    let differences: Vec<f64> = values.iter().map(|(c, f)| c - f).collect();
    let fine: Vec<f64> = values.iter().map(|v| v.1).collect();
    StatError {
        statistic,
        segment: Some(segment),
        error: ERROR_PER_DIFFERENCE * mean_sd(&differences).0.unwrap_or(0.0).abs(),
        half_width: Z95 * mean_sd(&fine).1.unwrap_or(0.0) / (run_variants.max(1) as f64).sqrt(),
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
    // Per variant, the part's margins (the largest over segments) and flags.
    let mut part: [Vec<Paired>; 3] = Default::default();
    for (j, rule) in rules.iter().enumerate() {
        let at = |m: &[SegmentMetrics]| m[j];
        let paired = |flag: &dyn Fn(&SegmentMetrics) -> bool,
                      margin: &dyn Fn(&SegmentMetrics) -> f64,
                      indicator: Indicator|
         -> Vec<Paired> {
            pairs
                .iter()
                .map(|(c, f)| Paired {
                    flag: (flag(&at(c)), flag(&at(f))),
                    margin: (margin(&at(c)), margin(&at(f))),
                    indicator,
                })
                .collect()
        };
        let values = |value: &dyn Fn(&SegmentMetrics) -> f64| -> Vec<(f64, f64)> {
            pairs.iter().map(|(c, f)| (value(&at(c)), value(&at(f)))).collect()
        };
        let w: ForceWindow = rule.window;
        let mut shares = Vec::new();
        if rule.expect_contact {
            // A lost variant's margin is 0; one in contact, −fn_min.
            let loss = paired(
                &|m| m.lost,
                &|m| if m.lost { 0.0 } else { -m.fn_min },
                Indicator::OneSided,
            );
            shares.push((0, "p_loss", loss));
        }
        if let Some(limit) = w.max {
            let over = paired(&|m| w.over(m.fn_max), &|m| m.fn_max - limit, Indicator::Threshold);
            shares.push((1, "p_over", over));
        }
        if let Some(limit) = w.min {
            let under = paired(&|m| w.under(m.fn_min), &|m| limit - m.fn_min, Indicator::Threshold);
            shares.push((2, "p_under", under));
        }
        for (k, statistic, v) in shares {
            errors.push(share_error(statistic, Some(j), &v, run_variants));
            merge_into_part(&mut part[k], &v);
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
    let flags = |flag: &dyn Fn(&Defects) -> bool| -> Vec<(bool, bool)> {
        defects.iter().map(|(c, f)| (flag(c), flag(f))).collect()
    };
    let names = ["p_part_loss", "p_part_over", "p_part_under"];
    let parts: [&dyn Fn(&Defects) -> bool; 3] = [&|d| d.loss, &|d| d.over, &|d| d.under];
    let mut present = Vec::new();
    for ((component, name), flag) in part.iter().zip(names).zip(parts) {
        if component.is_empty() {
            continue;
        }
        let with_flags: Vec<Paired> = component
            .iter()
            .zip(flags(flag))
            .map(|(v, flag)| Paired { flag, ..*v })
            .collect();
        errors.push(share_error(name, None, &with_flags, run_variants));
        present.push(with_flags);
    }
    if !present.is_empty() {
        errors.push(scrap_error(&present, &flags(&|d| d.scrap()), run_variants));
    }
    errors
}

/// The part's margin for one defect: the largest over the segments.
fn merge_into_part(part: &mut Vec<Paired>, segment: &[Paired]) {
    if part.is_empty() {
        part.extend_from_slice(segment);
        return;
    }
    for (p, s) in part.iter_mut().zip(segment) {
        p.margin = (p.margin.0.max(s.margin.0), p.margin.1.max(s.margin.1));
    }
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
            probes: Vec::new(),
        }
    }

    fn rule() -> Vec<SegmentRule> {
        vec![SegmentRule {
            expect_contact: true,
            window: ForceWindow {
                min: Some(5.0),
                max: Some(50.0),
            },
            band: None,
        }]
    }

    fn find<'a>(errors: &'a [StatError], statistic: &str) -> &'a StatError {
        errors.iter().find(|e| e.statistic == statistic).unwrap()
    }

    #[test]
    fn a_shift_of_the_margins_moves_the_share_by_density_times_shift() {
        // fn_max uniform on [40, 60) N (density 1/20 per N at the limit
        // 50 N), every coarse value 0.1 N higher: p_over moves by
        // 0.1/20 = 0.005, the error is twice that. The kernel (bandwidth
        // about 1.3 N) sees a flat density there.
        let fine: Vec<_> = (0..1000)
            .map(|i| outcome(i, false, 10.0, 40.0 + 0.02 * i as f64, 20.0))
            .collect();
        let coarse: Vec<_> = (0..1000)
            .map(|i| outcome(i, false, 10.0, 40.1 + 0.02 * i as f64, 20.0))
            .collect();
        let errors = step_errors(&coarse, &fine, &rule(), 10_000);
        let e = find(&errors, "p_over");
        assert!((e.error - 0.01).abs() < 2e-4, "{}", e.error);
        // The half-width is Wilson's at the fine share (about half) for 10 000 variants.
        let over = fine.iter().filter(|o| o.segments[0].fn_max > 50.0).count() as u64;
        assert!((499..=500).contains(&over));
        let (lo, hi) = wilson_interval(over * 10, 10_000, Z95).unwrap();
        assert!((e.half_width - 0.5 * (hi - lo)).abs() < 1e-15);
        assert_eq!(find(&errors, "p_part_over").error, e.error);
        assert_eq!(find(&errors, "p_loss").error, 0.0, "fn_min did not move");
    }

    #[test]
    fn a_variant_on_the_threshold_counts_by_its_shift_not_as_a_whole_flip() {
        // 200 variants spread over [40, 60) N; one sits on the limit and
        // crosses it by 1e-4 N: a raw flip count would say 2/200 = 0.01.
        let fmax = |i: u64| 40.0 + 0.1 * i as f64;
        let fine: Vec<_> = (0..200).map(|i| outcome(i, false, 10.0, fmax(i), 20.0)).collect();
        let mut coarse = fine.clone();
        coarse[100].segments[0].fn_max = 50.0 + 1e-4;
        assert!(!ForceWindow {
            min: None,
            max: Some(50.0)
        }
        .over(fine[100].segments[0].fn_max));
        let e = find(&step_errors(&coarse, &fine, &rule(), 10_000), "p_over").clone();
        assert!(e.error > 0.0 && e.error < 1e-5, "{}", e.error);
    }

    #[test]
    fn a_loss_the_coarse_step_invents_counts_in_full() {
        // 100 variants with fn_min spread over [10, 20) N; 3 of them lose
        // contact only at the coarse step (fn_min 0 there): their one-sided
        // indicator goes from 2Φ(−fn_min/b) ≈ 0 to 1.
        let fine: Vec<_> = (0..100)
            .map(|i| outcome(i, false, 10.0 + 0.1 * i as f64, 40.0, 20.0))
            .collect();
        let mut coarse = fine.clone();
        for i in [10, 50, 90] {
            coarse[i].segments[0].lost = true;
            coarse[i].segments[0].fn_min = 0.0;
        }
        let e = find(&step_errors(&coarse, &fine, &rule(), 10_000), "p_loss").clone();
        assert!((e.error - 2.0 * 3.0 / 100.0).abs() < 1e-6, "{}", e.error);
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
            probes: Vec::new(),
        };
        let errors = step_errors(&coarse, &fine, &rule(), 1000);
        assert!(errors.iter().all(|e| e.error == 0.0), "{errors:?}");
    }

    #[test]
    fn the_ratio_is_the_error_over_the_half_width_and_worst_is_its_largest() {
        let e = |statistic, error, half_width| StatError {
            statistic,
            segment: Some(0),
            error,
            half_width,
        };
        assert_eq!(e("p_loss", 0.1, 0.4).ratio(), 0.25);
        assert_eq!(e("p_loss", 0.0, 0.0).ratio(), 0.0);
        let errors = [
            e("p_loss", 0.1, 0.2),
            e("fn_max_p99", 3.0, 1.5),
            e("fn_mean_mean", 1.0, 1.0),
        ];
        assert_eq!(worst(&errors).map(|w| w.statistic), Some("fn_max_p99"));
        assert_eq!(worst(&[]), None);
    }

    #[test]
    fn the_bandwidth_is_silvermans_rule() {
        // Expected values from NumPy: 0.9·min(std(ddof=1), IQR/1.34)·n^(−1/5)
        // with np.percentile's linear quantiles.
        // 1..=100: sd 29.0115 < IQR/1.34 = 49.5/1.34 = 36.94, the sd rules.
        let a: Vec<f64> = (1..=100).map(f64::from).collect();
        assert!(
            (bandwidth(&a) - 10.394_714_685_648_49).abs() < 1e-9,
            "{}",
            bandwidth(&a)
        );
        // The same with its two ends pulled out to −1000 and 1100: the sd
        // (151.87) grows, the IQR (49.5) does not and rules.
        let mut b = a.clone();
        b[0] = -1000.0;
        b[99] = 1100.0;
        assert!(
            (bandwidth(&b) - 13.235_577_946_386_79).abs() < 1e-9,
            "{}",
            bandwidth(&b)
        );
        // 90 values of 5 and 10 of 6: the IQR is 0, so the sd (0.30151) is used.
        let c: Vec<f64> = [5.0; 90].into_iter().chain([6.0; 10]).collect();
        assert!(
            (bandwidth(&c) - 0.108_030_445_451_670_6).abs() < 1e-12,
            "{}",
            bandwidth(&c)
        );
        assert_eq!(bandwidth(&[3.0]), 0.0, "one value has no spread");
    }

    #[test]
    fn the_smoothed_indicators_are_the_normal_cdf_of_margin_over_bandwidth() {
        // Φ(0.5) = 0.691462461274013, 2Φ(−0.5) = 0.617075077451974 (SciPy).
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(smooth(Indicator::Threshold, 1.0, 2.0), 0.691_462_461_274_013_1));
        assert!(close(smooth(Indicator::OneSided, -1.0, 2.0), 0.617_075_077_451_973_8));
        assert_eq!(smooth(Indicator::OneSided, 1.0, 2.0), 1.0, "capped at 1");
        // Without a bandwidth (0 or NaN) the step indicator, 1 from margin 0 on.
        for b in [0.0, f64::NAN] {
            for indicator in [Indicator::Threshold, Indicator::OneSided] {
                assert_eq!(smooth(indicator, 0.0, b), 1.0);
                assert_eq!(smooth(indicator, -1e-9, b), 0.0);
                assert_eq!(smooth(indicator, 1e-9, b), 1.0);
            }
        }
    }

    #[test]
    fn a_quantiles_half_width_takes_the_slope_over_the_pilots_resolution() {
        // Values i³ for i = 0..=100 at p = 0.5 for 10⁶ run variants:
        // w = z·√(0.25/10⁶), the slope over p ± z·√(0.25/101) (the pilot's
        // resolution, wider than w), where a cubic's secant is steeper than
        // its tangent (w·750 000 = 734.99). From NumPy's percentile:
        // w·(Q(p + h) − Q(p − h))/(2h) = 744.358724887883.
        let cubes: Vec<f64> = (0..=100).map(|i| f64::from(i).powi(3)).collect();
        let h = quantile_half_width(&cubes, 0.5, 1_000_000);
        assert!((h - 744.358_724_887_883).abs() < 1e-9, "{h}");
        // At p = 0 or 1 the interval has no width: 0, not 0/0.
        assert_eq!(quantile_half_width(&cubes, 1.0, 1_000_000), 0.0);
        assert_eq!(quantile_half_width(&cubes, 0.0, 1_000_000), 0.0);
    }

    #[test]
    fn the_scrap_share_moves_by_the_variants_that_become_scrap_once() {
        // 100 variants in contact, fn_min in [10, 20) N and fn_max in
        // [40, 45) N, inside the window [5, 50] N, except ten that are over
        // at both steps (70 N). The coarse step makes three lose contact
        // (fn_min 0, so under too) and two others go over (60 N): five
        // variants become scrap, each margin far beyond the bandwidths
        // (about 1 N), so p_scrap moves by 5/100 and its error is twice
        // that. The three components move by 3, 2 and 3 variants: scrap
        // is their union, not their sum.
        let fine: Vec<_> = (0..100)
            .map(|i| {
                let fn_max = if (80..90).contains(&i) {
                    70.0
                } else {
                    40.0 + 0.05 * i as f64
                };
                outcome(i, false, 10.0 + 0.1 * i as f64, fn_max, 20.0)
            })
            .collect();
        let mut coarse = fine.clone();
        for i in [10, 50, 95] {
            coarse[i].segments[0].lost = true;
            coarse[i].segments[0].fn_min = 0.0;
        }
        for i in [20, 21] {
            coarse[i].segments[0].fn_max = 60.0;
        }
        let errors = step_errors(&coarse, &fine, &rule(), 10_000);
        for (statistic, moved) in [
            ("p_part_loss", 3.0),
            ("p_under", 3.0),
            ("p_part_under", 3.0),
            ("p_part_over", 2.0),
            ("p_scrap", 5.0),
        ] {
            let e = find(&errors, statistic);
            assert!((e.error - 2.0 * moved / 100.0).abs() < 1e-4, "{statistic}: {}", e.error);
        }
        // Its half-width is Wilson's at the fine scrap share, 10/100.
        let (lo, hi) = wilson_interval(1000, 10_000, Z95).unwrap();
        assert!((find(&errors, "p_scrap").half_width - 0.5 * (hi - lo)).abs() < 1e-15);
    }

    #[test]
    fn the_parts_share_counts_a_variant_over_on_any_segment() {
        // Two segments with an upper limit of 50 N: segment 0 is over in
        // variants 0..10, segment 1 in 50..60. The part is over in 20 of
        // 100, so p_part_over's half-width is Wilson's at 0.2, not at
        // segment 0's 0.1.
        let rules = vec![
            SegmentRule {
                expect_contact: false,
                window: ForceWindow {
                    min: None,
                    max: Some(50.0),
                },
                band: None,
            };
            2
        ];
        let fn_max = |over: bool, i: u64| if over { 60.0 } else { 30.0 + 0.1 * i as f64 };
        let fine: Vec<_> = (0..100)
            .map(|i| VariantOutcome {
                index: i,
                segments: vec![
                    SegmentMetrics {
                        fn_max: fn_max(i < 10, i),
                        ..Default::default()
                    },
                    SegmentMetrics {
                        fn_max: fn_max((50..60).contains(&i), i),
                        ..Default::default()
                    },
                ],
                failure: None,
                probes: Vec::new(),
            })
            .collect();
        let errors = step_errors(&fine, &fine, &rules, 10_000);
        let half = |k| {
            let (lo, hi) = wilson_interval(k, 10_000, Z95).unwrap();
            0.5 * (hi - lo)
        };
        let segment0 = errors
            .iter()
            .find(|e| e.statistic == "p_over" && e.segment == Some(0))
            .unwrap();
        assert!((segment0.half_width - half(1000)).abs() < 1e-15);
        assert!((find(&errors, "p_part_over").half_width - half(2000)).abs() < 1e-15);
        assert!((find(&errors, "p_scrap").half_width - half(2000)).abs() < 1e-15);
        assert!(errors.iter().all(|e| e.error == 0.0), "{errors:?}");
    }

    #[test]
    fn a_study_without_contact_or_limits_has_no_part_shares() {
        let rules = vec![SegmentRule {
            expect_contact: false,
            window: ForceWindow { min: None, max: None },
            band: None,
        }];
        let fine: Vec<_> = (0..10).map(|i| outcome(i, false, 10.0, 40.0, 20.0)).collect();
        let names: Vec<_> = step_errors(&fine, &fine, &rules, 1000)
            .iter()
            .map(|e| e.statistic)
            .collect();
        assert_eq!(names, ["fn_min_p01", "fn_max_p99", "fn_mean_mean"]);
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
