//! `--until-decided`'s error rates through the app's own batch loop
//! (`run_durable`: batches, looks, stop rule, the published verdict) on a
//! synthetic engine whose contact loss is a Bernoulli draw with a known
//! share p, against the exact rates of the rule derived here independently
//! by dynamic programming over the looks.

use std::path::Path;

use grindmc::app::{run_durable, ProgressMode, RunOptions, StopReason};
use grindmc::engine::{BackendInfo, Control, Engine, EngineError};
use grindmc::model::metrics::{SegmentMetrics, VariantOutcome};
use grindmc::output::description::{Shard, VariantRows};
use grindmc::sampling::Sample;
use grindmc::study::{Design, Study};

use crate::common::study_path;

/// Loses contact on a variant exactly when its `machine.mu`, sampled
/// uniform on [0, 1], is below `p`: a Bernoulli(p) outcome per variant,
/// independent across variants.
struct BernoulliEngine {
    p: f64,
}

impl Engine for BernoulliEngine {
    fn info(&self) -> BackendInfo {
        BackendInfo {
            backend: "cpu".into(),
            device: "Bernoulli test engine".into(),
        }
    }

    fn integrate(&self, study: &Study, samples: &[Sample], _: Control<'_>) -> Result<Vec<VariantOutcome>, EngineError> {
        let at = study
            .inputs
            .iter()
            .position(|i| i.key == "machine.mu")
            .expect("mu is sampled");
        Ok(samples
            .iter()
            .map(|s| {
                let lost = s.values[at] < self.p;
                let force = if lost { 0.0 } else { 10.0 };
                VariantOutcome {
                    index: s.index,
                    segments: vec![SegmentMetrics {
                        lost,
                        loss_time: 0.0,
                        longest_loss: 0.0,
                        first_loss: lost.then_some(0.0),
                        fn_min: force,
                        fn_max: 10.0,
                        fn_mean: force,
                        fn_rms: force,
                        ft_max: 4.0,
                        impulse: 0.0,
                        removal: None,
                        error_min: None,
                        error_max: None,
                    }],
                    failure: None,
                    probes: Vec::new(),
                }
            })
            .collect())
    }
}

/// The rule's set-up: target 5 % on `p_loss`, batches of 100, 10 batches
/// at most (10 looks).
const TARGET: f64 = 0.05;
const BATCH: u64 = 100;
const LOOKS: u64 = 10;

/// One segment held in contact, its `mu` uniform on [0, 1] (what the
/// engine draws its outcome from), with the target.
fn bernoulli_study(dir: &Path) -> Study {
    let text = std::fs::read_to_string(study_path("validation/case3-static.toml"))
        .unwrap()
        .replacen("mu = 0.4", "mu = { dist = \"uniform\", min = 0.0, max = 1.0 }", 1);
    let text = format!("{text}\n[targets]\nsegment_p_loss = {TARGET}\n");
    let file = dir.join("bernoulli.toml");
    std::fs::write(&file, &text).unwrap();
    Study::load(&file).expect("valid")
}

/// What one `--until-decided` run published: its verdict on the target and
/// whether it stopped early.
fn until_decided(study: &Study, p: f64, seed: u64, out: &Path) -> (Option<grindmc::stats::verdict::Verdict>, bool) {
    let opts = RunOptions {
        seed,
        variants: BATCH * LOOKS,
        shard: Shard { index: 0, count: 1 },
        batch_size: BATCH,
        target_ci: None,
        until_decided: true,
        design: Design::Mc,
        keep: VariantRows::None,
        force: false,
        progress: ProgressMode::Hidden,
    };
    let report = run_durable(study, &BernoulliEngine { p }, out, &opts).expect("run");
    let s = &report.stats[0];
    let verdict = grindmc::stats::verdict::judge(s.p_loss_lo, s.p_loss_hi, Some(TARGET));
    (verdict, report.stop == StopReason::Decided)
}

/// Wilson's score interval of k of n at z, written out here (not the
/// crate's) for the exact rates.
fn wilson(k: usize, n: usize, z: f64) -> (f64, f64) {
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let d = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / d;
    let half = z / d * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).max(0.0).sqrt();
    (centre - half, centre + half)
}

/// The exact probabilities that the rule ends in a pass and in a fail for
/// a true share `p`: the count's distribution is carried from look to look
/// (a binomial batch added each time); at looks 1 … L − 1 the counts whose
/// interval at `z_look` lies wholly below the target stop as passes,
/// wholly above as fails, and are removed; at the last look every count
/// left is judged on the interval at `z_final`.
fn exact_rates(p: f64, z_look: f64, z_final: f64) -> (f64, f64) {
    let step = crate::common::binomial_probabilities(BATCH as usize, p);
    let mut dist = vec![1.0];
    let (mut pass, mut fail) = (0.0, 0.0);
    for look in 1..=LOOKS as usize {
        let mut next = vec![0.0; dist.len() + BATCH as usize];
        for (k, pk) in dist.iter().enumerate().filter(|(_, pk)| **pk > 0.0) {
            for (j, pj) in step.iter().enumerate() {
                next[k + j] += pk * pj;
            }
        }
        dist = next;
        let z = if look < LOOKS as usize { z_look } else { z_final };
        for (k, pk) in dist.iter_mut().enumerate() {
            let (lo, hi) = wilson(k, look * BATCH as usize, z);
            if hi <= TARGET {
                pass += *pk;
                *pk = 0.0;
            } else if lo > TARGET {
                fail += *pk;
                *pk = 0.0;
            }
        }
    }
    (pass, fail)
}

/// Through the app, 600 runs of `--until-decided` at each of three true
/// shares: at the target itself, where a pass and a fail are both wrong
/// (the rule's worst case for both), below it (the power to pass; a fail
/// is wrong) and above it (the power to fail; a pass is wrong). The
/// observed rates of pass and fail must each lie within four binomial
/// standard errors (two-sided, from the 600 repetitions) of the exact
/// rates of the rule as documented: looks at z = Φ⁻¹(1 − 0.05/(2·10)) =
/// 2.807 after each batch but the last, the published verdict on the 95 %
/// interval at the last. The test has power against the rule it guards:
/// the naive rule (95 % at every look: wrong pass 6.7 %, wrong fail 10.4 %
/// at the target) lies outside those bands, and the exact rates at the
/// target stay within the union bound the documentation states (2.5 % for
/// the looks plus 2.5 % for the final verdict, per side).
#[test]
fn until_decided_has_its_exact_error_rates_through_the_batch_loop() {
    use statrs::distribution::{ContinuousCDF, Normal};
    let normal = Normal::new(0.0, 1.0).unwrap();
    let z_look = normal.inverse_cdf(1.0 - 0.05 / (2.0 * LOOKS as f64));
    let z95 = normal.inverse_cdf(0.975);
    let dir = tempfile::tempdir().unwrap();
    let study = bernoulli_study(dir.path());
    const RUNS: u64 = 600;
    let within = |observed: u64, exact: f64| {
        let se = (exact * (1.0 - exact) / RUNS as f64).sqrt().max(0.5 / RUNS as f64);
        (observed as f64 / RUNS as f64 - exact).abs() <= 4.0 * se
    };
    let mut early = 0;
    for (k, p) in [TARGET, 0.035, 0.065].into_iter().enumerate() {
        // The runs are independent (each its own seed and folder): split
        // over the cores.
        let workers = std::thread::available_parallelism().map_or(2, |n| n.get() as u64);
        let tallies: Vec<(u64, u64, u64)> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..workers)
                .map(|w| {
                    let (study, dir) = (&study, dir.path());
                    scope.spawn(move || {
                        use grindmc::stats::verdict::Verdict;
                        let (mut passes, mut fails, mut stops) = (0, 0, 0);
                        for seed in (w..RUNS).step_by(workers as usize) {
                            let out = dir.join(format!("run-{k}-{seed}"));
                            let (verdict, stopped) = until_decided(study, p, RUNS * k as u64 + seed, &out);
                            match verdict {
                                Some(Verdict::Pass) => passes += 1,
                                Some(Verdict::Fail) => fails += 1,
                                _ => {}
                            }
                            stops += stopped as u64;
                            std::fs::remove_dir_all(&out).unwrap();
                        }
                        (passes, fails, stops)
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let passes: u64 = tallies.iter().map(|t| t.0).sum();
        let fails: u64 = tallies.iter().map(|t| t.1).sum();
        early += tallies.iter().map(|t| t.2).sum::<u64>();
        let (pass, fail) = exact_rates(p, z_look, z95);
        assert!(
            within(passes, pass) && within(fails, fail),
            "p = {p}: {passes} passes and {fails} fails of {RUNS}; exact rates {pass:.4} and {fail:.4}"
        );
        if p == TARGET {
            let (naive_pass, naive_fail) = exact_rates(p, z95, z95);
            assert!(
                !within(passes, naive_pass) && !within(fails, naive_fail),
                "the naive rule's rates {naive_pass:.4} / {naive_fail:.4} are not told apart"
            );
            assert!(pass <= 0.05 && fail <= 0.05, "union bound: {pass} / {fail}");
        }
    }
    assert!(early > 0, "some runs stopped early");
}
