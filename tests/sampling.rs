//! Distributions, truncation limits and the Gaussian copula of the casting field.

use grindmc::app::sample_variants;
use grindmc::study::InputKind;
use grindmc::study::{normal_quantile, Distribution};
use proptest::prelude::*;

use crate::common::load;

proptest! {
    #[test]
    fn bounded_distributions_respect_their_limits(u in 1e-15f64..(1.0 - 1e-15), mean in -1.0f64..1.0, sd in 0.01f64..2.0, a in 0.01f64..3.0, b in 0.01f64..3.0) {
        let (min, max) = (mean - a, mean + b);
        for d in [
            Distribution::TruncatedNormal { mean, sd, min, max },
            Distribution::Uniform { min, max },
            Distribution::Triangular { min, mode: mean, max },
        ] {
            let x = d.quantile(u);
            prop_assert!(min <= x && x <= max, "{d:?} at {u}: {x}");
        }
        let x = Distribution::LogNormal { median: 2.0, sigma: sd }.quantile(u);
        prop_assert!(x > 0.0 && x.is_finite());
    }

    #[test]
    fn quantiles_are_monotone(u in 0.001f64..0.998, du in 0.0f64..0.001) {
        let d = Distribution::TruncatedNormal { mean: 0.0, sd: 2.5e-4, min: -7.5e-4, max: 7.5e-4 };
        prop_assert!(d.quantile(u) <= d.quantile(u + du));
    }
}

#[test]
fn inverse_cdfs_at_known_points() {
    assert!((normal_quantile(0.975) - 1.959964).abs() < 1e-6);
    let tri = Distribution::Triangular {
        min: 0.0,
        mode: 1.0,
        max: 2.0,
    };
    assert!((tri.quantile(0.5) - 1.0).abs() < 1e-12);
    assert!((tri.quantile(0.125) - 0.5).abs() < 1e-12);
    let ln = Distribution::LogNormal {
        median: 3.0,
        sigma: 0.2,
    };
    assert!((ln.quantile(0.5) - 3.0).abs() < 1e-12);
    // Symmetric truncation keeps the median at the mean.
    let tn = Distribution::TruncatedNormal {
        mean: 1.0,
        sd: 0.5,
        min: 0.0,
        max: 2.0,
    };
    assert!((tn.quantile(0.5) - 1.0).abs() < 1e-12);
}

/// Every casting node keeps its stated marginal, and neighbouring nodes are
/// correlated as the copula says (normal scores, correlation ρ).
#[test]
fn casting_copula_keeps_marginals_and_correlation() {
    let study = load("kitchen-spout.toml");
    let rho = study.casting.correlation;
    let n = 4000u64;
    let samples = sample_variants(&study, 99, 0..n);
    let nodes: Vec<(usize, Distribution)> = study
        .inputs
        .iter()
        .enumerate()
        .filter_map(|(k, i)| match &i.kind {
            InputKind::CastingNode(d) => Some((k, d.clone())),
            _ => None,
        })
        .collect();
    assert_eq!(nodes.len(), study.segments.len() + 1);
    // Marginal: the empirical CDF at the marginal's quartiles is 0.25, 0.5, 0.75.
    let tolerance = 4.0 * (0.25f64 * 0.75 / n as f64).sqrt();
    for (k, d) in &nodes {
        let (lo, hi) = d.support();
        for p in [0.25, 0.5, 0.75] {
            let x = d.quantile(p);
            let share = samples.iter().filter(|s| s.values[*k] <= x).count() as f64 / n as f64;
            assert!(
                (share - p).abs() < tolerance,
                "node {k}: F({x}) = {share}, expected {p}"
            );
        }
        assert!(
            samples.iter().all(|s| lo <= s.values[*k] && s.values[*k] <= hi),
            "node {k} outside its limits"
        );
    }
    // Neighbour correlation of the normal scores.
    let score = |d: &Distribution, x: f64| -> f64 {
        // Invert the marginal numerically by bisection on u.
        let (mut a, mut b) = (1e-12, 1.0 - 1e-12);
        for _ in 0..80 {
            let m = 0.5 * (a + b);
            if d.quantile(m) < x {
                a = m
            } else {
                b = m
            }
        }
        normal_quantile(0.5 * (a + b))
    };
    for pair in nodes.windows(2) {
        let (ka, da) = &pair[0];
        let (kb, db) = &pair[1];
        let za: Vec<f64> = samples.iter().map(|s| score(da, s.values[*ka])).collect();
        let zb: Vec<f64> = samples.iter().map(|s| score(db, s.values[*kb])).collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let (ma, mb) = (mean(&za), mean(&zb));
        let cov: f64 = za.iter().zip(&zb).map(|(a, b)| (a - ma) * (b - mb)).sum::<f64>();
        let va: f64 = za.iter().map(|a| (a - ma) * (a - ma)).sum::<f64>();
        let vb: f64 = zb.iter().map(|b| (b - mb) * (b - mb)).sum::<f64>();
        let r = cov / (va * vb).sqrt();
        assert!(
            (r - rho).abs() < 0.04,
            "nodes {ka}-{kb}: correlation {r:.3}, expected {rho}"
        );
    }
}

#[test]
fn phases_are_uniform_on_a_full_turn() {
    let study = load("basin-mixer.toml");
    let k = study
        .inputs
        .iter()
        .position(|i| i.key == "machine.eccentricity_phase")
        .expect("phase input");
    let samples = sample_variants(&study, 5, 0..2000u64);
    let tau = std::f64::consts::TAU;
    assert!(samples.iter().all(|s| (0.0..tau).contains(&s.values[k])));
    let mean = samples.iter().map(|s| s.values[k]).sum::<f64>() / 2000.0;
    assert!((mean - std::f64::consts::PI).abs() < 0.15, "mean phase {mean}");
    // Kolmogorov–Smirnov against the uniform CDF x/2π: the largest gap of
    // the empirical CDF must stay below the 1 % critical value 1.628/√n
    // (asymptotic Kolmogorov distribution), 0.0364 for n = 2000.
    let mut phases: Vec<f64> = samples.iter().map(|s| s.values[k] / tau).collect();
    phases.sort_by(f64::total_cmp);
    let n = phases.len() as f64;
    let d = phases
        .iter()
        .enumerate()
        .map(|(i, &x)| (x - i as f64 / n).abs().max(((i + 1) as f64 / n - x).abs()))
        .fold(0.0, f64::max);
    assert!(d < 1.628 / n.sqrt(), "KS distance {d:.4} of the phases from uniform");
}

/// Marginals at several quantiles against closed forms evaluated with
/// Python's `statistics.NormalDist` (independent of statrs):
/// lognormal `m·exp(σ·Φ⁻¹(u))`, truncated normal
/// `μ + σ·Φ⁻¹(Φ(a') + u·(Φ(b') − Φ(a')))` with `a' = (a − μ)/σ`, `b'` likewise.
#[test]
fn marginals_match_independent_quantiles() {
    let us = [0.01, 0.05, 0.5, 0.9, 0.99];
    let cases: [(Distribution, [f64; 5]); 3] = [
        (
            Distribution::LogNormal {
                median: 3.0,
                sigma: 0.2,
            },
            [
                1.8838973958317258,
                2.1589922529716667,
                3.0,
                3.876460913835795,
                4.777330240974494,
            ],
        ),
        (
            Distribution::TruncatedNormal {
                mean: 1.0,
                sd: 0.5,
                min: 0.2,
                max: 2.5,
            },
            [
                0.2399296146090334,
                0.36485825136822336,
                1.0335195308866831,
                1.653121464724789,
                2.148868061653647,
            ],
        ),
        (
            Distribution::Normal { mean: -2.0, sd: 3.0 },
            [
                -8.979043622122521,
                -6.934560880854418,
                -2.0,
                1.8446546966338024,
                4.979043622122522,
            ],
        ),
    ];
    for (d, want) in cases {
        for (u, w) in us.iter().zip(want) {
            let got = d.quantile(*u);
            assert!(
                (got - w).abs() <= 1e-9 * w.abs().max(1.0),
                "{d:?} at u = {u}: {got}, expected {w}"
            );
        }
    }
}

/// An asymmetric triangular law off zero, min 1, mode 2, max 5, on both
/// sides of its mode: the closed-form quantiles 1 + 2√u below u = 1/4
/// (the mode's share, (2 − 1)/(5 − 1)) and 5 − √(12(1 − u)) above, each
/// checked by the CDF F(x) = (x − 1)²/4 below the mode and
/// 1 − (5 − x)²/12 above it.
#[test]
fn an_asymmetric_triangular_law_has_its_closed_form_quantiles() {
    let tri = Distribution::Triangular {
        min: 1.0,
        mode: 2.0,
        max: 5.0,
    };
    let cases = [
        (0.01, 1.2),
        (0.2, 1.8944271909999157),
        (0.25, 2.0),
        (0.3, 2.1017246507621126),
        (0.5, 2.550510257216822),
        (0.99, 4.653589838486225),
    ];
    for (u, want) in cases {
        let got = tri.quantile(u);
        assert!((got - want).abs() < 1e-12, "at u = {u}: {got}, expected {want}");
    }
}

use grindmc::sampling::{permute, Sampler};
use grindmc::study::Design;

#[test]
fn keyed_permutation_is_a_bijection() {
    for n in [1u64, 2, 3, 7, 64, 1000, 4097] {
        let mut seen = vec![false; n as usize];
        for i in 0..n {
            let j = permute(i, n, 0xfeed ^ n) as usize;
            assert!(!seen[j], "n = {n}: {j} twice");
            seen[j] = true;
        }
    }
}

/// The eccentricity (uniform on [0, emax]) of variants `indices` of a run of
/// `variants` under `design`.
fn eccentricities(design: Design, variants: u64, indices: std::ops::Range<u64>) -> Vec<f64> {
    let study = load("validation/case2-onset.toml");
    let k = study
        .inputs
        .iter()
        .position(|i| i.key == "machine.eccentricity")
        .unwrap();
    let sampler = Sampler {
        study: &study,
        seed: 11,
        design,
        variants,
    };
    indices.map(|i| sampler.sample(i).values[k]).collect()
}

/// The strata floor(n·e/emax) of `n` eccentricities.
fn strata_of(e: &[f64]) -> Vec<u64> {
    let n = e.len() as f64;
    e.iter().map(|x| (x / 1.5e-4 * n).floor() as u64).collect()
}

/// Strata of the eccentricity for each variant of a run of `n`.
fn strata(design: Design, n: u64) -> Vec<u64> {
    strata_of(&eccentricities(design, n, 0..n))
}

#[test]
fn latin_hypercube_puts_one_variant_in_each_stratum() {
    for n in [10u64, 64, 333] {
        let mut s = strata(Design::Lhs, n);
        s.sort();
        assert_eq!(s, (0..n).collect::<Vec<_>>(), "n = {n}");
    }
}

#[test]
fn sobol_points_are_stratified_at_powers_of_two() {
    for n in [16u64, 256, 1024] {
        let mut s = strata(Design::Sobol, n);
        s.sort();
        assert_eq!(s, (0..n).collect::<Vec<_>>(), "n = {n}");
    }
    // Plain Monte Carlo is not: some stratum gets two of 256.
    let mut s = strata(Design::Mc, 256);
    s.sort();
    s.dedup();
    assert!(s.len() < 256);
}

#[test]
fn every_design_keeps_truncation_limits_and_depends_only_on_the_index() {
    let study = load("kitchen-spout.toml");
    for design in [Design::Mc, Design::Lhs, Design::Sobol] {
        let sampler = Sampler {
            study: &study,
            seed: 3,
            design,
            variants: 500,
        };
        let all: Vec<_> = (0..500).map(|i| sampler.sample(i)).collect();
        assert_eq!(sampler.sample(321), all[321], "{design:?}: point 321 alone");
        for s in &all {
            for (input, x) in study.inputs.iter().zip(&s.values) {
                let (lo, hi) = match &input.kind {
                    InputKind::Scalar(d) | InputKind::CastingNode(d) => d.support(),
                    InputKind::Phase => (0.0, std::f64::consts::TAU),
                };
                assert!(x.is_finite() && lo <= *x && *x <= hi, "{design:?}: {} = {x}", input.key);
            }
        }
    }
    // MC through the sampler is the plain per-variant stream.
    let mc = Sampler {
        study: &study,
        seed: 3,
        design: Design::Mc,
        variants: 500,
    };
    assert_eq!(mc.sample(7), grindmc::sampling::sample_variant(&study, 3, 7));
}

/// The seed matters under every design: two seeds give other values of
/// every sampled input (a scramble or key that ignored the seed would give
/// every seed the same points, apart from the jitter below a Sobol' point's
/// resolution, 2⁻²³: hence "the same" within a relative 1e-6).
#[test]
fn every_design_depends_on_the_seed() {
    let study = load("kitchen-spout.toml");
    for design in [Design::Mc, Design::Lhs, Design::Sobol] {
        let sampler = |seed| Sampler {
            study: &study,
            seed,
            design,
            variants: 64,
        };
        let (a, b) = (sampler(3), sampler(4));
        for i in 0..64 {
            let (x, y) = (a.sample(i), b.sample(i));
            let same = x
                .values
                .iter()
                .zip(&y.values)
                .filter(|(p, q)| (*p - *q).abs() <= 1e-6 * p.abs().max(q.abs()))
                .count();
            assert_eq!(
                same, 0,
                "{design:?}, variant {i}: {same} inputs the same under seeds 3 and 4"
            );
        }
    }
}

/// Sobol' points come in blocks of 65 536 with their own scramble: the
/// first 256 points of the second block are stratified like those of the
/// first, and are other points.
#[test]
fn the_second_sobol_block_is_stratified_and_scrambled_anew() {
    let n = 256u64;
    let first = eccentricities(Design::Sobol, 1 << 17, 0..n);
    let second = eccentricities(Design::Sobol, 1 << 17, 65_536..65_536 + n);
    let mut s = strata_of(&second);
    s.sort();
    assert_eq!(s, (0..n).collect::<Vec<_>>());
    for (i, (a, b)) in first.iter().zip(&second).enumerate() {
        assert_ne!(a, b, "point {i}");
    }
}

fn spearman(study: &grindmc::study::Study, samples: &[grindmc::sampling::Sample], a: &str, b: &str) -> f64 {
    use grindmc::stats::sensitivity::{correlation, ranks};
    let col = |name: &str| {
        let d = study
            .inputs
            .iter()
            .position(|i| i.key == name)
            .expect("a sampled input");
        ranks(&samples.iter().map(|s| s.values[d]).collect::<Vec<_>>())
    };
    correlation(&col(a), &col(b)).expect("defined")
}

/// `[[correlation]]`: the sampled inputs have the requested rank correlation
/// under every design, the others stay uncorrelated, and each marginal is
/// still the one the study states.
#[test]
fn named_inputs_get_their_rank_correlation_and_keep_their_marginals() {
    let study = load("kitchen-spout.toml");
    let copula = study.copula.as_ref().expect("kitchen-spout correlates kt and dt");
    assert_eq!(copula.pairs.len(), 1);
    let n = 20_000u64;
    for design in [
        grindmc::study::Design::Mc,
        grindmc::study::Design::Lhs,
        grindmc::study::Design::Sobol,
    ] {
        let sampler = grindmc::sampling::Sampler {
            study: &study,
            seed: 7,
            design,
            variants: n,
        };
        let samples: Vec<_> = (0..n).map(|i| sampler.sample(i)).collect();
        let rho = spearman(&study, &samples, "machine.kt", "machine.dt");
        // Standard error of ρs at n = 20 000 is ~0.005.
        assert!((rho - 0.6).abs() < 0.02, "{design:?}: rank correlation {rho}");
        let other = spearman(&study, &samples, "machine.kt", "machine.mu");
        assert!(
            other.abs() < 0.03,
            "{design:?}: kt and mu must stay independent ({other})"
        );
        // dt's marginal: its quantiles at 10/50/90 % match the stated law.
        let d = study.inputs.iter().position(|i| i.key == "machine.dt").unwrap();
        let InputKind::Scalar(law) = &study.inputs[d].kind else {
            panic!("dt is a scalar input")
        };
        let mut dt: Vec<f64> = samples.iter().map(|s| s.values[d]).collect();
        dt.sort_by(f64::total_cmp);
        for p in [0.1, 0.5, 0.9] {
            let empirical = dt[(p * n as f64) as usize];
            let expected = law.quantile(p);
            // A quantile's standard error here is ~0.2 N*s/m.
            assert!(
                (empirical - expected).abs() < 1.0,
                "{design:?}: dt quantile {p}: {empirical} vs {expected}"
            );
        }
        assert!(dt[0] >= 60.0 && dt[dt.len() - 1] <= 120.0, "truncation kept");
    }
}

#[test]
fn inconsistent_or_unknown_correlations_are_refused() {
    let path = crate::common::study_path("kitchen-spout.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let entry = "[[correlation]]\ninputs = [\"machine.kt\", \"machine.dt\"]\nrank = 0.6";
    assert!(text.contains(entry));
    let cases = [
        (
            "[[correlation]]\ninputs = [\"machine.kt\", \"machine.nope\"]\nrank = 0.6",
            "correlation[0].inputs",
            "machine.mu",
        ),
        ("[[correlation]]\ninputs = [\"machine.kt\", \"machine.dt\"]\nrank = 1.0", "correlation[0].rank", "between -1 and 1"),
        (
            "[[correlation]]\ninputs = [\"machine.kt\", \"machine.dt\"]\nrank = 0.9\n[[correlation]]\ninputs = [\"machine.dt\", \"machine.mu\"]\nrank = 0.9\n[[correlation]]\ninputs = [\"machine.kt\", \"machine.mu\"]\nrank = -0.9",
            "correlation",
            "not positive definite",
        ),
        (
            "[[correlation]]\ninputs = [\"machine.kt\", \"tolerances.casting.node[1]\"]\nrank = 0.5",
            "correlation[0].inputs",
            "casting",
        ),
    ];
    for (replacement, key, allowed) in cases {
        let edited = text.replace(entry, replacement);
        let err = grindmc::study::Study::parse(&path, &edited, "x".into())
            .expect_err("must be refused")
            .to_string();
        assert!(err.contains(key) && err.contains(allowed), "{err}");
        assert!(err.contains("kitchen-spout.toml"), "names the file: {err}");
    }
}
