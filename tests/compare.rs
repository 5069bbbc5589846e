//! `grindmc compare` through the binary: the same run against itself shows
//! no difference; a program with more infeed loses contact less often,
//! significantly, and presses harder; different segment lists are refused
//! unless paired by name. The two-proportion test, the Newcombe interval and
//! the MOVER interval of a quantile difference against hand values.

use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::Float64Type;

use grindmc::stats::compare::{quantile_difference, quantile_interval, share_difference};

use crate::common::{output_text, path_arg, read_batch, run_cli, study_path};

#[test]
fn share_differences_match_hand_values() {
    // 20/100 against 35/100: pooled p = 0.275, se = √(0.275·0.725·0.02) =
    // 0.063147, z = 0.15/0.063147 = 2.3754, two-sided p = 0.01753.
    let d = share_difference(20, 100, 35, 100).unwrap();
    assert!((d.difference - 0.15).abs() < 1e-12);
    assert!((d.p_value.unwrap() - 0.01753).abs() < 2e-5, "{d:?}");
    assert!(d.significant);
    // Newcombe (1998), method 10, example (e) of his Table II: 56/70 − 48/80
    // = 0.2 with interval [0.0524, 0.3339].
    let d = share_difference(48, 80, 56, 70).unwrap();
    assert!((d.lo - 0.0524).abs() < 5e-4 && (d.hi - 0.3339).abs() < 5e-4, "{d:?}");
    // Identical shares: no difference, p = 1.
    let d = share_difference(7, 50, 7, 50).unwrap();
    assert_eq!((d.difference, d.significant), (0.0, false));
    assert!(d.lo < 0.0 && d.hi > 0.0);
    assert_eq!(share_difference(0, 0, 1, 10), None);
    // The order-statistic interval of the median of 1..=100: ranks
    // 50 ∓ 1.96·5 → 40 and 60.
    let values: Vec<f64> = (1..=100).map(f64::from).collect();
    let (lo, q, hi) = quantile_interval(&values, 0.5).unwrap();
    assert_eq!((lo, q, hi), (40.0, 50.5, 60.0));
}

/// Two runs with no lossy variant, or every variant lossy: the pooled
/// variance is 0, there is nothing to test (p = 1), and the interval is
/// still Newcombe's, from the Wilson bounds z²/(n + z²) of 0/n and
/// n/(n + z²) of n/n (z = 1.959964): 0/10 against 0/20 gives
/// [−z²/(10 + z²), z²/(20 + z²)] = [−0.2775328, 0.1611252], 10/10 against
/// 20/20 its mirror image.
#[test]
fn shares_without_variance_have_p_one_and_newcombe_bounds() {
    let (below, above) = (0.2775328, 0.1611252);
    let d = share_difference(0, 10, 0, 20).unwrap();
    assert_eq!((d.difference, d.p_value, d.significant), (0.0, Some(1.0), false));
    assert!((d.lo + below).abs() < 1e-6 && (d.hi - above).abs() < 1e-6, "{d:?}");
    let d = share_difference(10, 10, 20, 20).unwrap();
    assert_eq!((d.difference, d.p_value, d.significant), (0.0, Some(1.0), false));
    assert!((d.lo + above).abs() < 1e-6 && (d.hi - below).abs() < 1e-6, "{d:?}");
}

#[test]
fn quantile_differences_match_hand_values() {
    // MOVER (Zou and Donner 2008) from the two order-statistic intervals:
    // lo = d − √((qb − lb)² + (ua − qa)²), hi = d + √((ub − qb)² + (qa − la)²).
    // a = 1..=100: (40, 50.5, 60) as above; b = 2a: (80, 101, 120).
    let a: Vec<f64> = (1..=100).map(f64::from).collect();
    let b: Vec<f64> = a.iter().map(|x| 2.0 * x).collect();
    let d = quantile_difference(&a, &b, 0.5).unwrap();
    assert_eq!((d.a, d.b, d.difference), (50.5, 101.0, 50.5));
    // lo = 50.5 − √(21² + 9.5²) = 50.5 − √531.25, hi = 50.5 + √(19² + 10.5²)
    // = 50.5 + √471.25: 27.451 and 72.208, so significant.
    assert!((d.lo - (50.5 - 531.25f64.sqrt())).abs() < 1e-12, "{d:?}");
    assert!((d.hi - (50.5 + 471.25f64.sqrt())).abs() < 1e-12, "{d:?}");
    assert!(d.significant && d.p_value.is_none());
    // b − a the other way round: the interval mirrored.
    let r = quantile_difference(&b, &a, 0.5).unwrap();
    assert!((r.lo + d.hi).abs() < 1e-12 && (r.hi + d.lo).abs() < 1e-12, "{r:?}");
    assert!(r.significant);
    // The same sample: d = 0 within ±√(10.5² + 9.5²) = ±√200.5.
    let s = quantile_difference(&a, &a, 0.5).unwrap();
    assert_eq!(s.difference, 0.0);
    assert!((s.lo + 200.5f64.sqrt()).abs() < 1e-12 && (s.hi - 200.5f64.sqrt()).abs() < 1e-12);
    assert!(!s.significant);
    // A shift inside the interval is not significant: b = a + 5.
    let shifted: Vec<f64> = a.iter().map(|x| x + 5.0).collect();
    assert!(!quantile_difference(&a, &shifted, 0.5).unwrap().significant);
    assert!(quantile_difference(&[], &a, 0.5).is_none());
}

fn run_study(dir: &Path, name: &str, text: &str) -> PathBuf {
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, text).unwrap();
    let out = dir.join(name);
    let o = run_cli(&[
        "run",
        path_arg(&file),
        "--variants",
        "400",
        "--backend",
        "cpu",
        "--out",
        path_arg(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
    out
}

/// (segment name, statistic) → (difference, significant).
fn rows(path: &Path) -> Vec<(String, String, f64, bool)> {
    let b = read_batch(path);
    let s = |n: &str| b.column_by_name(n).unwrap().as_string::<i32>().clone();
    let (name, stat) = (s("segment_name"), s("statistic"));
    let diff = b
        .column_by_name("difference")
        .unwrap()
        .as_primitive::<Float64Type>()
        .clone();
    let sig = b.column_by_name("significant").unwrap().as_boolean().clone();
    (0..b.num_rows())
        .map(|r| {
            (
                name.value(r).to_string(),
                stat.value(r).to_string(),
                diff.value(r),
                sig.value(r),
            )
        })
        .collect()
}

#[test]
fn more_infeed_loses_contact_less_and_presses_harder() {
    let dir = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string(study_path("kitchen-spout.toml")).unwrap();
    let placement = "placement = { dist = \"normal\", mean = 0.0, sd = 4.0e-5 }";
    assert!(base.contains(placement));
    let a = run_study(dir.path(), "a", &base);
    // 0.15 mm more material everywhere: more infeed on every segment.
    let b = run_study(
        dir.path(),
        "b",
        &base.replace(
            placement,
            "placement = { dist = \"normal\", mean = 1.5e-4, sd = 4.0e-5 }",
        ),
    );

    let same = dir.path().join("same.parquet");
    let o = run_cli(&["compare", path_arg(&a), path_arg(&a), "--out", path_arg(&same)]);
    assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
    let same_rows = rows(&same);
    assert!(
        same_rows.iter().any(|r| r.0 == "part" && r.1 == "p_scrap"),
        "{same_rows:?}"
    );
    for r in &same_rows {
        assert_eq!((r.2, r.3), (0.0, false), "{r:?}");
    }
    assert!(dir.path().join("same.html").exists());

    let changed = dir.path().join("changed.parquet");
    let o = run_cli(&["compare", path_arg(&a), path_arg(&b), "--out", path_arg(&changed)]);
    assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
    let changed_rows = rows(&changed);
    let find = |seg: &str, stat: &str| {
        changed_rows
            .iter()
            .find(|r| r.0 == seg && r.1 == stat)
            .unwrap_or_else(|| panic!("{seg} {stat} in {changed_rows:?}"))
            .clone()
    };
    let loss = find("part", "p_part_loss");
    assert!(loss.2 < 0.0 && loss.3, "the part loses contact less often: {loss:?}");
    let entry = find("entry", "p_loss");
    assert!(entry.2 < 0.0 && entry.3, "{entry:?}");
    let over = find("part", "p_part_over");
    assert!(over.2 > 0.0 && over.3, "pressed too hard more often: {over:?}");
    // Every force quantile that moved significantly moved up, and some did.
    let moved: Vec<_> = changed_rows.iter().filter(|r| r.1.starts_with("fn_") && r.3).collect();
    assert!(!moved.is_empty(), "{changed_rows:?}");
    assert!(moved.iter().all(|r| r.2 > 0.0), "{moved:?}");
    let page = std::fs::read_to_string(dir.path().join("changed.html")).unwrap();
    assert!(
        page.contains("fig-differences") && page.contains("<svg"),
        "the page has its figure"
    );
}

#[test]
fn different_segment_lists_need_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string(study_path("validation/case2-onset.toml")).unwrap();
    assert!(base.contains("name = \"steady\""));
    let a = run_study(dir.path(), "a", &base);
    let b = run_study(
        dir.path(),
        "b",
        &base.replace("name = \"steady\"", "name = \"renamed\""),
    );
    let out = dir.path().join("c.parquet");
    let o = run_cli(&["compare", path_arg(&a), path_arg(&b), "--out", path_arg(&out)]);
    assert_eq!(o.status.code(), Some(2), "{}", output_text(&o));
    assert!(
        output_text(&o).contains("different segment lists"),
        "{}",
        output_text(&o)
    );
    assert!(output_text(&o).contains("--by-name"), "{}", output_text(&o));
    let o = run_cli(&[
        "compare",
        path_arg(&a),
        path_arg(&b),
        "--by-name",
        "--out",
        path_arg(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
    let text = output_text(&o);
    assert!(
        text.contains("steady (A only)") && text.contains("renamed (B only)"),
        "{text}"
    );
    // Only the part is left to compare.
    assert!(rows(&out).iter().all(|r| r.0 == "part"));
}
