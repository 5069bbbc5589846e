//! Same seed, same values: whatever the thread count, and for any subset of
//! variant indices.

use grindmc::app::sample_variants;
use grindmc::engine::cpu::CpuEngine;
use grindmc::engine::{Control, Engine};

use crate::common::{load, run_cpu};

#[test]
fn thread_count_does_not_change_results() {
    let study = load("kitchen-spout.toml");
    let one = run_cpu(&study, 24, Some(1));
    let two = run_cpu(&study, 24, Some(2));
    assert_eq!(one.samples, two.samples);
    assert_eq!(one.outcomes, two.outcomes);
    assert_eq!(one.stats, two.stats);
}

#[test]
fn a_subset_of_variants_reproduces_the_same_rows() {
    let study = load("basin-mixer.toml");
    let full = run_cpu(&study, 20, None);
    let subset = [17u64, 3, 11];
    let samples = sample_variants(&study, study.seed, subset.to_vec());
    let outcomes = CpuEngine::default()
        .integrate(&study, &samples, Control::unattended())
        .expect("CPU run");
    for (k, &i) in subset.iter().enumerate() {
        assert_eq!(samples[k], full.samples[i as usize], "sample of variant {i}");
        assert_eq!(outcomes[k], full.outcomes[i as usize], "outcome of variant {i}");
    }
}

#[test]
fn a_different_seed_gives_different_samples() {
    let study = load("basin-mixer.toml");
    let a = sample_variants(&study, 1, 0..8u64);
    let b = sample_variants(&study, 2, 0..8u64);
    assert_ne!(a, b);
    // Variants of one seed differ from each other too.
    assert_ne!(a[0].values, a[1].values);
}
