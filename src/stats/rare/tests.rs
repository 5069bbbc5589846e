//! The estimators on limit states with known answers: linear margins
//! β − a·z in the standard normal space, where P(fail) = Φ(−β) exactly
//! (any dimension, any unit direction a), and unions of them.

use super::importance::{importance_sampling, ImportanceSettings};
use super::subset::{subset_simulation, SubsetSettings};
use super::*;
use crate::study::normal_cdf;

/// Linear margins βᵣ − aᵣ·z, or (where `folded`) βᵣ − |aᵣ·z|: two
/// disjoint half-spaces in one region.
struct Linear {
    dimension: usize,
    regions: Vec<(f64, Vec<f64>, bool)>,
    evaluations: u64,
}

impl Linear {
    fn new(dimension: usize, regions: Vec<(f64, Vec<f64>, bool)>) -> Linear {
        Linear {
            dimension,
            regions,
            evaluations: 0,
        }
    }

    /// One region at reliability index β along a direction that mixes
    /// every coordinate.
    fn single(dimension: usize, beta: f64) -> Linear {
        Linear::new(dimension, vec![(beta, diagonal(dimension, 1.0), false)])
    }
}

/// The unit vector (±1, …)/√d.
fn diagonal(dimension: usize, sign: f64) -> Vec<f64> {
    let c = sign / (dimension as f64).sqrt();
    vec![c; dimension]
}

impl LimitStates for Linear {
    type Error = std::convert::Infallible;
    fn dimension(&self) -> usize {
        self.dimension
    }
    fn regions(&self) -> usize {
        self.regions.len()
    }
    fn evaluate(&mut self, points: &[Vec<f64>]) -> Result<Vec<Margins>, Self::Error> {
        self.evaluations += points.len() as u64;
        Ok(points
            .iter()
            .map(|z| {
                Some(
                    self.regions
                        .iter()
                        .map(|(beta, a, folded)| {
                            let s: f64 = a.iter().zip(z).map(|(a, x)| a * x).sum();
                            beta - if *folded { s.abs() } else { s }
                        })
                        .collect(),
                )
            })
            .collect())
    }
}

fn beta_for(p: f64) -> f64 {
    -crate::study::normal_quantile(p)
}

fn importance(model: &mut Linear, events: &[Event], variants: u64, seed: u64) -> Vec<RareEstimate> {
    let settings = ImportanceSettings::for_budget(variants);
    let Ok(result) = importance_sampling(model, events, &settings, seed, &|_| false);
    result.estimates
}

fn subset(
    model: &mut Linear,
    drive: &Event,
    events: &[Event],
    settings: &SubsetSettings,
    seed: u64,
) -> Vec<RareEstimate> {
    let Ok(result) = subset_simulation(model, drive, events, settings, seed);
    result.estimates
}

/// A single run's check: resolved, and `p` inside the estimator's 99.9 %
/// interval (z = 3.29 on its own standard error: normal for importance
/// sampling, log-normal for subset simulation), so that a correct
/// estimator fails one check in a thousand; the 95 % intervals' rate is
/// checked by simulation below.
fn assert_covers(e: &RareEstimate, p: f64, what: &str) {
    assert_eq!(e.status, Status::Resolved, "{what}: {e:?}");
    let z = 3.290_527;
    let log_normal = e.lo > 0.0 && ((e.hi / e.p).ln() - (e.p / e.lo).ln()).abs() < 1e-9;
    let inside = if log_normal {
        (e.p / p).ln().abs() <= z * (1.0 + e.cov * e.cov).ln().sqrt()
    } else {
        (e.p - p).abs() <= z * e.cov * e.p
    };
    assert!(inside, "{what}: {p:e} outside the 99.9 % interval of {e:?}");
}

/// p = 1e-4, 1e-6 and 1e-8 in ten dimensions: each estimator's interval
/// contains Φ(−β), within the budgets of docs/model.md §15.
#[test]
fn both_estimators_find_a_linear_failure_probability_down_to_1e_8() {
    for p in [1e-4, 1e-6, 1e-8] {
        let beta = beta_for(p);
        let mut model = Linear::single(10, beta);
        let e = importance(&mut model, &[Event::region(0)], 20_000, 3);
        assert_covers(&e[0], p, &format!("importance at {p:e}"));
        assert!(e[0].relative_half_width() < 0.1, "importance at {p:e}: {e:?}");
        assert!(model.evaluations <= 20_000, "{}", model.evaluations);

        let mut model = Linear::single(10, beta);
        let settings = SubsetSettings::standard();
        let e = subset(&mut model, &Event::region(0), &[Event::region(0)], &settings, 3);
        assert_covers(&e[0], p, &format!("subset at {p:e}"));
    }
}

/// Two regions on opposite sides of one coordinate (two segments failing
/// for opposite signs of one casting node): each gets its own component,
/// so the union's estimate is 2Φ(−β); subset simulation on the union too.
#[test]
fn the_union_of_two_opposite_regions_is_covered_by_both_estimators() {
    let p = 1e-5;
    let beta = beta_for(p);
    let axis = |s: f64| {
        let mut a = vec![0.0; 6];
        a[0] = s;
        a
    };
    let regions = || vec![(beta, axis(1.0), false), (beta, axis(-1.0), false)];
    let union = Event { regions: vec![0, 1] };
    let events = [Event::region(0), Event::region(1), union.clone()];
    let mut model = Linear::new(6, regions());
    let e = importance(&mut model, &events, 20_000, 5);
    assert_covers(&e[0], p, "importance, region 0");
    assert_covers(&e[1], p, "importance, region 1");
    assert_covers(&e[2], 2.0 * p, "importance, union");

    // Chains stay on their side: the last level's correlation is high,
    // and 1000 samples a level leave fewer than 30 effective failing ones
    // (flagged untrusted); 3000 resolve it.
    let mut model = Linear::new(6, regions());
    let wide = SubsetSettings {
        level_size: 3000,
        ..SubsetSettings::standard()
    };
    let e = subset(&mut model, &union, &events, &wide, 5);
    assert_covers(&e[2], 2.0 * p, "subset, union");
}

/// One region made of two disjoint half-spaces (a non-smooth margin
/// β − |z₀|): a single shifted component can cover only one of them, so
/// importance sampling either gets 2Φ(−β) or says it cannot be trusted;
/// it never reports half the answer as resolved. Subset simulation gets it.
#[test]
fn a_folded_region_is_either_right_or_flagged_by_importance_and_right_by_subset() {
    let p = 1e-5;
    let beta = beta_for(p / 2.0);
    for seed in 0..4 {
        let mut axis = vec![0.0; 4];
        axis[0] = 1.0;
        let mut model = Linear::new(4, vec![(beta, axis.clone(), true)]);
        let e = &importance(&mut model, &[Event::region(0)], 20_000, seed)[0];
        let covered = e.lo <= p && p <= e.hi;
        assert!(
            covered || e.status != Status::Resolved,
            "seed {seed}: a resolved estimate that misses {p:e}: {e:?}"
        );
        let mut model = Linear::new(4, vec![(beta, axis, true)]);
        let wide = SubsetSettings {
            level_size: 3000,
            ..SubsetSettings::standard()
        };
        let e = &subset(&mut model, &Event::region(0), &[Event::region(0)], &wide, seed)[0];
        assert_covers(e, p, &format!("subset, seed {seed}"));
    }
}

/// A region that never fails is reported as a bound, never as 0: the
/// importance sampler's 3.7/(α·n) and subset simulation's after its last level.
#[test]
fn a_region_that_never_fails_is_a_bound() {
    let mut model = Linear::single(3, 1e3);
    let e = &importance(&mut model, &[Event::region(0)], 10_000, 1)[0];
    assert_eq!(e.status, Status::Bound, "{e:?}");
    assert_eq!(e.p, 0.0);
    assert!(e.hi > 0.0 && e.hi < 1e-2, "{e:?}");

    let mut model = Linear::single(3, 1e3);
    let settings = SubsetSettings {
        max_levels: 4,
        ..SubsetSettings::standard()
    };
    let e = &subset(&mut model, &Event::region(0), &[Event::region(0)], &settings, 1)[0];
    assert_eq!(e.status, Status::Bound, "{e:?}");
    // Below four levels of p₀ = 0.1: 1e-4 times the last level's bound.
    assert!(e.hi > 0.0 && e.hi <= 1e-4, "{e:?}");
}

/// With all weights 1 the weighted estimate is the plain share k/n with
/// the CLT interval k/n ± 1.96·√(k/n·(1 − k/n)/(n − 1)).
#[test]
fn unit_weights_give_the_plain_share_and_its_normal_interval() {
    let n = 1000usize;
    let terms: Vec<(f64, bool)> = (0..n).map(|i| (1.0, i < 100)).collect();
    let e = importance::weighted_estimate(&terms, 1.0);
    let p: f64 = 0.1;
    let half = crate::stats::Z95 * (p * (1.0 - p) / (n as f64 - 1.0)).sqrt();
    assert!((e.p - p).abs() < 1e-15);
    assert!(
        (e.lo - (p - half)).abs() < 1e-12 && (e.hi - (p + half)).abs() < 1e-12,
        "{e:?}"
    );
    assert_eq!(e.hits, 100);
    assert!((e.ess - 100.0).abs() < 1e-9);
}

/// Coverage by simulation at p = 1e-3 in six dimensions (where plain Monte
/// Carlo could run too): over 1000 independent repetitions each
/// estimator's 95 % interval covers Φ(−β) in at least 1000·0.95 − 3 sd of
/// the binomial(1000, 0.95) count, 929 (a true rate of 0.95 falls below it
/// with probability 0.2 %). Importance sampling's interval is the CLT's and
/// must not be wider than stated either: at most 950 + 3 sd, 970. Subset
/// simulation's uses Au & Beck's upper bound on the coefficient of
/// variation and is conservative by design (about 99 %; with their lower
/// bound it covered 921 of 1000).
#[test]
fn both_intervals_cover_at_their_stated_rate() {
    let p = 1e-3;
    let beta = beta_for(p);
    let reps = 1000u64;
    let sd = (reps as f64 * 0.95 * 0.05).sqrt();
    let floor = (reps as f64 * 0.95 - 3.0 * sd).floor() as u64;
    let ceiling = (reps as f64 * 0.95 + 3.0 * sd).ceil() as u64;
    let small_importance = ImportanceSettings {
        stage_size: 500,
        batch_size: 1500,
        ..ImportanceSettings::for_budget(3000)
    };
    let small_subset = SubsetSettings {
        level_size: 500,
        ..SubsetSettings::standard()
    };
    let (mut by_importance, mut by_subset) = (0, 0);
    for rep in 0..reps {
        let mut model = Linear::single(6, beta);
        let Ok(r) = importance_sampling(&mut model, &[Event::region(0)], &small_importance, 1000 + rep, &|_| {
            false
        });
        let e = &r.estimates[0];
        by_importance += u64::from(e.lo <= p && p <= e.hi);
        let mut model = Linear::single(6, beta);
        let e = &subset(
            &mut model,
            &Event::region(0),
            &[Event::region(0)],
            &small_subset,
            1000 + rep,
        )[0];
        by_subset += u64::from(e.lo <= p && p <= e.hi);
    }
    assert!(
        (floor..=ceiling).contains(&by_importance),
        "importance covers {by_importance} of {reps}, outside {floor}..={ceiling}"
    );
    assert!(by_subset >= floor, "subset covers {by_subset} of {reps}, below {floor}");
}

/// γ of chains whose indicator never changes along a chain is Ns − 1 (every
/// lag fully correlated: 2·Σ(1 − k/Ns)); of alternating chains negative
/// lags cancel and it is held at 0.
#[test]
fn the_chain_correlation_factor_has_its_limits() {
    let constant: Vec<Vec<bool>> = (0..10).map(|j| vec![j < 3; 10]).collect();
    let gamma = subset::chain_correlation_for_tests(&constant, 0.3);
    assert!((gamma - 9.0).abs() < 1e-9, "γ = {gamma}");
    let alternating: Vec<Vec<bool>> = (0..10).map(|_| (0..10).map(|i| i % 2 == 0).collect()).collect();
    let gamma = subset::chain_correlation_for_tests(&alternating, 0.5);
    assert!(gamma >= 0.0);
}

#[test]
fn the_normal_tail_helper_is_phi() {
    assert!((normal_cdf(-beta_for(1e-6)) - 1e-6).abs() < 1e-15);
}

/// The exact binomial bound without hits: P(no hit in n) = (1 − p)ⁿ =
/// 0.025 at p = 1 − 0.025^(1/n): one draw bounds p by 0.975, none by 1.
#[test]
fn the_zero_hit_bound_is_the_exact_binomial_one() {
    assert_eq!(zero_hit_bound(0.0), 1.0);
    assert!((zero_hit_bound(1.0) - 0.975).abs() < 1e-15);
    let p = zero_hit_bound(100.0);
    assert!(((1.0 - p).powi(100) - 0.025).abs() < 1e-12, "{p}");
}

/// The far-tail quantiles of the margin β − a·z (a unit vector): its
/// lower p-quantile is β + Φ⁻¹(p) exactly. Over 1000 repetitions at a
/// failure probability of 1e-3, the 95 % interval of the quantile at the
/// failure level (margin 0) and ten times further out (p = 1e-4) covers
/// it at the stated rate, within the binomial(1000, 0.95) count's ±3 sd as
/// for the shares above; every repetition resolves both.
#[test]
fn the_tail_quantiles_cover_at_their_stated_rate() {
    let beta = beta_for(1e-3);
    let reps = 1000u64;
    let sd = (reps as f64 * 0.95 * 0.05).sqrt();
    let floor = (reps as f64 * 0.95 - 3.0 * sd).floor() as u64;
    let ceiling = (reps as f64 * 0.95 + 3.0 * sd).ceil() as u64;
    // Stages of 500 until the region is reached, then 3000 weighted draws.
    let settings = ImportanceSettings {
        stage_size: 500,
        max_stages: 5,
        batch_size: 3000,
        budget: 5500,
        ..ImportanceSettings::for_budget(3000)
    };
    for level in [1e-3, 1e-4] {
        let exact = beta + crate::study::normal_quantile(level);
        let mut covered = 0;
        for rep in 0..reps {
            let mut model = Linear::single(6, beta);
            let Ok(r) = importance_sampling(&mut model, &[Event::region(0)], &settings, 2000 + rep, &|_| false);
            let q = r.margin_quantile(0, level);
            assert_eq!(q.status, Status::Resolved, "level {level:e}, rep {rep}: {q:?}");
            assert!(q.lo <= q.value && q.value <= q.hi, "{q:?}");
            covered += u64::from(q.lo <= exact && exact <= q.hi);
        }
        assert!(
            (floor..=ceiling).contains(&covered),
            "level {level:e}: covers {exact} in {covered} of {reps}, outside {floor}..={ceiling}"
        );
    }
}
