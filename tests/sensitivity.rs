//! Spearman sensitivity: ranks and correlations against hand-computed values,
//! and the known case where only the eccentricity varies.

use std::process::Command;

use arrow_array::{Array, BooleanArray, Float64Array, StringArray};
use grindmc::output::parquet::read_table;
use grindmc::stats::sensitivity::{correlation, p_value, ranks};

use crate::common::study_path;

#[test]
fn ranks_and_rank_correlation_match_hand_values() {
    assert_eq!(ranks(&[10.0, 30.0, 20.0, 20.0]), vec![1.0, 4.0, 2.5, 2.5]);
    // scipy.stats.spearmanr([1, 2, 3, 4, 5], [5, 6, 7, 8, 7]) = 0.8207826816681233
    let rho = correlation(&ranks(&[1.0, 2.0, 3.0, 4.0, 5.0]), &ranks(&[5.0, 6.0, 7.0, 8.0, 7.0])).unwrap();
    assert!((rho - 0.8207826816681233).abs() < 1e-12, "{rho}");
    // ... with two-sided p-value 0.08858700531354381.
    assert!((p_value(rho, 5) - 0.08858700531354381).abs() < 1e-9);
    assert_eq!(
        correlation(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]),
        None,
        "a constant column has no correlation"
    );
    let r = correlation(&ranks(&[3.0, 2.0, 1.0, 0.0]), &ranks(&[0.0, 1.0, 2.0, 3.0])).unwrap();
    assert!((r + 1.0).abs() < 1e-12);
}

/// Only the eccentricity varies in case 2 (and the phases, which do not
/// matter in steady state): it must be the top driver of contact loss.
#[test]
fn eccentricity_is_the_top_driver_when_only_it_varies() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let o = Command::new(env!("CARGO_BIN_EXE_grindmc"))
        .args([
            "run",
            study_path("validation/case2-onset.toml").to_str().unwrap(),
            "--variants",
            "200",
            "--backend",
            "cpu",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.contains("lost: machine.eccentricity (+0.") && stdout.contains("fn_min: machine.eccentricity (-0.9"),
        "{stdout}"
    );
    let t = read_table(&out.join("sensitivity.parquet")).unwrap();
    let b = &t.batches[0];
    assert_eq!(b.num_rows(), 2 * 3, "1 segment x 2 inputs x 3 outcomes");
    let input = b
        .column_by_name("input")
        .unwrap()
        .as_any()
        .downcast_ref::<StringArray>()
        .unwrap();
    let outcome = b
        .column_by_name("outcome")
        .unwrap()
        .as_any()
        .downcast_ref::<StringArray>()
        .unwrap();
    let rho = b
        .column_by_name("rho")
        .unwrap()
        .as_any()
        .downcast_ref::<Float64Array>()
        .unwrap();
    let significant = b
        .column_by_name("significant")
        .unwrap()
        .as_any()
        .downcast_ref::<BooleanArray>()
        .unwrap();
    for r in 0..b.num_rows() {
        if input.value(r) == "machine.eccentricity" && outcome.value(r) == "lost" {
            // lost = (e > e_crit): the rank correlation of a threshold indicator, ~0.87 for p = 0.49.
            assert!(rho.value(r) > 0.8 && significant.value(r), "rho {}", rho.value(r));
        }
        if input.value(r) == "machine.eccentricity_phase" && outcome.value(r) == "lost" {
            assert!(
                rho.is_null(r) || rho.value(r).abs() < 0.2,
                "the phase does not drive loss: {}",
                rho.value(r)
            );
        }
    }
}
