//! Quantiles, Wilson intervals and per-segment reductions against hand-computed
//! values, and their invariants as property tests.

use grindmc::model::{Failure, SegmentMetrics, VariantOutcome};
use grindmc::stats::{mean_sd, quantile_sorted, segment_statistics, wilson_interval, ForceWindow, Z95};
use proptest::prelude::*;

#[test]
fn quantiles_match_numpy_linear_interpolation() {
    // numpy.quantile([3, 1, 4, 1, 5, 9, 2, 6], p) with the default method.
    let sorted = [1.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 9.0];
    for (p, expected) in [
        (0.0, 1.0),
        (0.01, 1.0),
        (0.05, 1.0),
        (0.5, 3.5),
        (0.95, 7.95),
        (0.99, 8.79),
        (1.0, 9.0),
    ] {
        let q = quantile_sorted(&sorted, p).unwrap();
        assert!((q - expected).abs() < 1e-12, "p = {p}: {q} vs {expected}");
    }
    assert_eq!(quantile_sorted(&[2.5], 0.37), Some(2.5));
    assert_eq!(quantile_sorted(&[], 0.5), None);
}

#[test]
fn wilson_interval_matches_hand_computed_values() {
    // 5 of 20 at 95 %: the textbook [0.1119, 0.4687].
    let (lo, hi) = wilson_interval(5, 20, Z95).unwrap();
    assert!(
        (lo - 0.11186170069997622).abs() < 1e-12 && (hi - 0.46870087939258864).abs() < 1e-12,
        "{lo} {hi}"
    );
    let (lo, hi) = wilson_interval(0, 10, Z95).unwrap();
    assert!(lo == 0.0 && (hi - 0.2775328030260577).abs() < 1e-12, "{lo} {hi}");
    let (lo, hi) = wilson_interval(10, 10, Z95).unwrap();
    assert!(
        (lo - 0.7224671969739421).abs() < 1e-12 && (hi - 1.0).abs() < 1e-12,
        "{lo} {hi}"
    );
    assert_eq!(wilson_interval(0, 0, Z95), None);
    // 10 of 100: [0.0552, 0.1744] (Newcombe 1998, table I); the digits from
    // the closed form evaluated in Python.
    let (lo, hi) = wilson_interval(10, 100, Z95).unwrap();
    assert!(
        (lo - 0.0552291368050726).abs() < 1e-12 && (hi - 0.17436566221012445).abs() < 1e-12,
        "{lo} {hi}"
    );
    // The 95 % quantile of the normal distribution, not another level.
    assert!((Z95 - 1.959963984540054).abs() < 1e-6);
}

/// The Wilson interval's coverage, exactly: Σₖ P(B = k) over the k whose
/// interval holds p, B ~ Binomial(n, p) (probabilities written out in
/// `common`), over 400 values of p with n·p ≥ 5 and over those below, at
/// n = 400 and 2 000. Wilson's coverage oscillates about its nominal 95 %
/// (Brown, Cai and DasGupta 2001, Statistical Science 16, fig. 4): on
/// average 0.950 where n·p ≥ 5, at least 0.93 there. Below, it has the
/// known dips of that paper's §4.1.1, just below the lower bound of k
/// counts (n·p = 0.177, 0.549, 1.02, 1.56 for k = 1 … 4): below 0.177 only
/// k = 0 covers, so the coverage falls to e^(−0.177) = 0.838 there, and the
/// next dip reaches 0.895 (docs/model.md §10 says so). A z of 1.645 would
/// average 0.90.
#[test]
fn wilson_intervals_cover_at_their_nominal_rate_on_average() {
    use crate::common::binomial_probabilities;
    for n in [400u64, 2000] {
        let intervals: Vec<(f64, f64)> = (0..=n).map(|k| wilson_interval(k, n, Z95).unwrap()).collect();
        let coverage = |p: f64| -> f64 {
            let probabilities = binomial_probabilities(n as usize, p);
            intervals
                .iter()
                .zip(&probabilities)
                .filter(|((lo, hi), _)| *lo <= p && p <= *hi)
                .map(|(_, pk)| pk)
                .sum()
        };
        let grid = |from: f64, to: f64| (0..400).map(move |i| from + (to - from) * (i as f64 + 0.5) / 400.0);
        let large: Vec<f64> = grid(5.0 / n as f64, 0.5).map(coverage).collect();
        let mean = large.iter().sum::<f64>() / large.len() as f64;
        let min = large.iter().copied().fold(1.0, f64::min);
        assert!((mean - 0.95).abs() < 0.003, "n = {n}, n·p ≥ 5: mean coverage {mean}");
        assert!(min >= 0.93, "n = {n}, n·p ≥ 5: coverage down to {min}");
        let (worst, at) = grid(0.05 / n as f64, 5.0 / n as f64)
            .map(|p| (coverage(p), p * n as f64))
            .fold((1.0, 0.0), |a, b| if b.0 < a.0 { b } else { a });
        assert!(
            worst >= 0.838 && (0.16..0.178).contains(&at),
            "n = {n}, n·p < 5: coverage down to {worst} at n·p = {at}"
        );
        // Past the first dip it holds 0.89.
        let small = grid(0.18 / n as f64, 5.0 / n as f64).map(coverage).fold(1.0, f64::min);
        assert!(small >= 0.89, "n = {n}, 0.18 ≤ n·p < 5: coverage down to {small}");
    }
}

#[test]
fn running_moments_match_the_two_pass_formula() {
    let values: Vec<f64> = (0..1000).map(|k| 50.0 + (k as f64 * 0.37).sin() * 7.0).collect();
    let mut m = grindmc::stats::Moments::default();
    values.iter().for_each(|&x| m.push(x));
    let (a, b) = (m.mean_sd(), mean_sd(&values));
    assert!(
        (a.0.unwrap() - b.0.unwrap()).abs() < 1e-12 && (a.1.unwrap() - b.1.unwrap()).abs() < 1e-12,
        "{a:?} vs {b:?}"
    );
}

#[test]
fn mean_and_sample_sd() {
    let (m, s) = mean_sd(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
    assert_eq!(m, Some(5.0));
    assert!((s.unwrap() - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
    assert_eq!(mean_sd(&[1.0]), (Some(1.0), None));
    // Two values are enough for a sample sd: |a − b| / √2.
    assert_eq!(mean_sd(&[1.0, 3.0]), (Some(2.0), Some(2f64.sqrt())));
    assert_eq!(mean_sd(&[]), (None, None));
}

#[test]
fn sample_sd_stays_accurate_far_from_zero() {
    // Forces or impulses with a large common offset and a mean that f64
    // cannot hold exactly (1e9 + 7/3): the squared deviations from the mean
    // are summed, not (x + mean)(x − mean), whose terms are 2e9 times the
    // rounding of x − mean (about 1e-7) and so off by hundreds.
    let values = [1e9 + 1.0, 1e9 + 2.0, 1e9 + 4.0];
    // Deviations −4/3, −1/3, 5/3: (16 + 1 + 25)/9 / 2 = 7/3.
    let sd = (7.0f64 / 3.0).sqrt();
    let (m, s) = mean_sd(&values);
    assert!((m.unwrap() - (1e9 + 7.0 / 3.0)).abs() < 1e-6, "{m:?}");
    assert!((s.unwrap() - sd).abs() < 1e-6, "{s:?} vs {sd}");
    let mut moments = grindmc::stats::Moments::default();
    values.iter().for_each(|&x| moments.push(x));
    let (m, s) = moments.mean_sd();
    assert!((m.unwrap() - (1e9 + 7.0 / 3.0)).abs() < 1e-6, "{m:?}");
    assert!((s.unwrap() - sd).abs() < 1e-6, "{s:?} vs {sd}");
}

/// A contact segment's rule with the force window `window` and no surface band.
fn rule(window: ForceWindow) -> grindmc::stats::SegmentRule {
    grindmc::stats::SegmentRule {
        expect_contact: true,
        window,
        band: None,
    }
}

fn metrics(fn_min: f64, fn_max: f64, lost: bool) -> SegmentMetrics {
    SegmentMetrics {
        lost,
        loss_time: if lost { 0.002 } else { 0.0 },
        longest_loss: if lost { 0.001 } else { 0.0 },
        first_loss: lost.then_some(0.01),
        fn_min,
        fn_max,
        fn_mean: 0.5 * (fn_min + fn_max),
        fn_rms: 0.5 * (fn_min + fn_max),
        ft_max: 0.4 * fn_max,
        impulse: fn_max * 0.1,
        removal: None,
        error_min: None,
        error_max: None,
    }
}

#[test]
fn failed_variants_are_excluded_and_counted() {
    let ok = |i: u64, lost: bool| VariantOutcome {
        index: i,
        segments: vec![metrics(if lost { 0.0 } else { 10.0 + i as f64 }, 50.0 + i as f64, lost)],
        failure: None,
        probes: Vec::new(),
    };
    let outcomes = vec![
        ok(0, false),
        ok(1, true),
        VariantOutcome {
            index: 2,
            segments: vec![],
            failure: Some(Failure::NonFinite { time: 0.1 }),
            probes: Vec::new(),
        },
        ok(3, false),
        ok(4, false),
    ];
    let window = ForceWindow {
        min: Some(13.0),
        max: Some(52.5),
    };
    let s = &segment_statistics(&outcomes, &[rule(window)])[0];
    assert_eq!((s.n_variants, s.n_failed), (5, 1));
    assert_eq!(s.p_loss, Some(0.25));
    let (lo, hi) = wilson_interval(1, 4, Z95).unwrap();
    assert_eq!((s.p_loss_lo, s.p_loss_hi), (Some(lo), Some(hi)));
    assert_eq!(s.fn_min, Some(0.0));
    assert_eq!(s.fn_max, Some(54.0));
    // fn_max of the kept variants: 50, 51, 53, 54 → median 52.
    assert_eq!(s.fn_max_p50, Some(52.0));
    assert_eq!(s.loss_time_mean, Some(0.0005));
    assert_eq!(s.removal_mean, None);
    // Above the 52.5 N limit: 53 and 54 of the four kept.
    assert_eq!((s.fn_max_limit, s.p_over), (Some(52.5), Some(0.5)));
    assert_eq!(
        (s.p_over_lo, s.p_over_hi),
        wilson_interval(2, 4, Z95).map(|(a, b)| (Some(a), Some(b))).unwrap()
    );
    // Below the 13 N lower limit: 10 and the lost variant's 0 of the four
    // kept; 13 itself is inside the window.
    assert_eq!((s.fn_min_limit, s.p_under), (Some(13.0), Some(0.5)));
    assert_eq!(
        (s.p_under_lo, s.p_under_hi),
        wilson_interval(2, 4, Z95).map(|(a, b)| (Some(a), Some(b))).unwrap()
    );
    let none = &segment_statistics(&outcomes, &[rule(ForceWindow::default())])[0];
    assert_eq!((none.p_over, none.p_over_lo, none.fn_max_limit), (None, None, None));
    assert_eq!((none.p_under, none.p_under_hi, none.fn_min_limit), (None, None, None));
    // A limit equal to a value keeps that value inside: above 53 N only 54.
    let at = ForceWindow {
        min: Some(0.0),
        max: Some(53.0),
    };
    let s = &segment_statistics(&outcomes, &[rule(at)])[0];
    assert_eq!((s.p_over, s.p_under), (Some(0.25), Some(0.0)));
}

proptest! {
    #[test]
    fn quantiles_are_monotone_and_bounded(mut values in prop::collection::vec(-1e6f64..1e6, 1..200), p in 0.0f64..1.0, dp in 0.0f64..1.0) {
        values.sort_by(f64::total_cmp);
        let q1 = quantile_sorted(&values, p).unwrap();
        let q2 = quantile_sorted(&values, (p + dp).min(1.0)).unwrap();
        prop_assert!(q1 <= q2);
        prop_assert!(values[0] <= q1 && q2 <= values[values.len() - 1]);
    }

    /// Regression: at k = n rounding put the upper end just below 1, outside p̂ = 1.
    #[test]
    fn wilson_contains_the_estimate(n in 1u64..100_000, frac in 0.0f64..=1.0) {
        let k = ((n as f64) * frac).floor() as u64;
        let (lo, hi) = wilson_interval(k, n, Z95).unwrap();
        let p = k as f64 / n as f64;
        prop_assert!(0.0 <= lo && lo <= p && p <= hi && hi <= 1.0, "[{lo}, {hi}] for {k}/{n}");
    }
}

/// The values at `ranks` of `column` by a full sort (total order): the
/// reference for the bounded-memory search.
fn ranked_by_sort(column: &[f64], ranks: &[u64]) -> Vec<u64> {
    let mut sorted = column.to_vec();
    sorted.sort_by(f64::total_cmp);
    ranks.iter().map(|&r| sorted[r as usize].to_bits()).collect()
}

/// `order_statistics` finds exactly the values a full sort puts at each
/// rank, whatever the memory budget (0 forces all four narrowing passes,
/// 1 and 7 a collecting pass after one or more, a large one the collecting
/// pass alone): ties (many exact zeros, as a segment's fn_min where contact
/// is lost), both zeros, negative values, infinities, a constant column.
#[test]
fn order_statistics_equal_a_full_sort_at_any_memory_budget() {
    use grindmc::stats::order::order_statistics;
    let n = 2000usize;
    let spread: Vec<f64> = (0..n).map(|i| ((i * 7919) % n) as f64 * 0.37 - 300.0).collect();
    let tied: Vec<f64> = (0..n)
        .map(|i| match i % 5 {
            0 | 1 => 0.0,
            2 => -0.0,
            3 => 1e-300 * (i as f64),
            _ => 40.0 + (i % 13) as f64,
        })
        .collect();
    let wild: Vec<f64> = (0..n)
        .map(|i| match i % 97 {
            0 => f64::INFINITY,
            1 => f64::NEG_INFINITY,
            k => (k as f64 - 48.0).powi(7),
        })
        .collect();
    let constant = vec![12.5; n];
    let last = n as u64 - 1;
    let ranks = [
        vec![0, 1, 19, 20, 999, 1000, last - 1, last],
        vec![0, 399, 400, 1199, 1200, 1999],
        vec![0, 20, 21, last],
        vec![0, 1000, last],
    ];
    for budget in [0usize, 1, 7, 50, 1 << 20] {
        let mut passes = 0;
        let got = order_statistics(n as u64, &ranks, budget, &mut |visit| {
            passes += 1;
            for i in 0..n {
                visit([spread[i], tied[i], wild[i], constant[i]]);
            }
            Ok(())
        })
        .expect("search");
        for (c, column) in [&spread, &tied, &wild, &constant].into_iter().enumerate() {
            let bits: Vec<u64> = got[c].iter().map(|x| x.to_bits()).collect();
            assert_eq!(bits, ranked_by_sort(column, &ranks[c]), "column {c}, budget {budget}");
        }
        // The passes show the memory bound at work: within the budget one
        // collecting pass; past it at least one narrowing pass first; with no
        // budget at all every rank narrowed to a single key (four passes of
        // 16 bits) and nothing collected.
        match budget {
            0 => assert_eq!(passes, 4, "budget 0: {passes} passes"),
            b if b >= n => assert_eq!(passes, 1, "within the budget one collecting pass suffices"),
            _ => assert!((2..=5).contains(&passes), "budget {budget}: {passes} passes"),
        }
    }
    // Passes that see other values than counted are an error, not a wrong answer.
    let miscounted = order_statistics(n as u64 + 1, &[vec![5]], 10, &mut |visit| {
        spread.iter().for_each(|&x| visit([x]));
        Ok(())
    });
    assert!(miscounted.is_err(), "{miscounted:?}");
}

/// Past the quantile budget `run` computes the quantiles by passes over the
/// batch files: a budget of 3 values gives the same `segments.parquet`, bit
/// for bit, as the default one that holds every value.
#[test]
fn bounded_memory_quantiles_equal_the_in_memory_ones() {
    use crate::common::{grindmc_cpu, output_text, path_arg, read_batch};
    let dir = tempfile::tempdir().expect("temp dir");
    let study = crate::common::study_path("bench/basin-mixer-short.toml");
    let run = |name: &str, budget: Option<&str>| {
        let out = dir.path().join(name);
        let mut c = grindmc_cpu(&[
            "run",
            path_arg(&study),
            "--variants",
            "1500",
            "--batch-size",
            "400",
            "--out",
            path_arg(&out),
        ]);
        match budget {
            Some(b) => c.env("GRINDMC_QUANTILE_BUDGET", b),
            None => c.env_remove("GRINDMC_QUANTILE_BUDGET"),
        };
        let o = c.output().expect("run grindmc");
        assert!(o.status.success(), "{}", output_text(&o));
        read_batch(&out.join("segments.parquet"))
    };
    let held = run("held", None);
    let bounded = run("bounded", Some("3"));
    assert_eq!(bounded.columns(), held.columns());
    let p01 = held
        .column_by_name("fn_min_p01")
        .unwrap()
        .as_any()
        .downcast_ref::<arrow_array::Float64Array>()
        .unwrap();
    assert!(
        p01.iter().flatten().any(|x| x > 0.0),
        "some quantile is not a tie at zero"
    );
}
