//! `grindmc compare` through the binary: the same run against itself shows
//! no difference; a program with more infeed loses contact less often,
//! significantly, and presses harder; different segment lists are refused
//! unless paired by name. The two-proportion test, the Newcombe interval and
//! the MOVER interval of a quantile difference against hand values.

use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::Float64Type;

use grindmc::stats::compare::{
    interval_difference, quantile_difference, quantile_interval, share_difference, BetterWhen, Change,
};

use crate::common::{binomial_probabilities, output_text, path_arg, read_batch, run_cli, study_path};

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
    // The order-statistic interval of the median of 1..=100: with
    // B ~ Binomial(100, ½), P(B < 40) = 0.0176 ≤ 2.5 % < P(B < 41) = 0.0284
    // and P(B ≥ 61) = 0.0176 ≤ 2.5 % < P(B ≥ 60) (scipy.stats.binom): ranks
    // 40 and 61, the 40th value from each end.
    let values: Vec<f64> = (1..=100).map(f64::from).collect();
    let (lo, q, hi) = quantile_interval(&values, 0.5).unwrap();
    assert_eq!((lo, q, hi), (40.0, 50.5, 61.0));
}

/// Better and worse by the risk's side: a significant fall of a share
/// (lower is better) is better, a rise worse; for the low force quantile
/// (higher is better) the other way round; not significant is unchanged
/// whatever the sign.
#[test]
fn a_change_is_better_or_worse_by_the_side_of_the_risk() {
    let fell = share_difference(35, 100, 20, 100).unwrap();
    let rose = share_difference(20, 100, 35, 100).unwrap();
    let noise = share_difference(20, 100, 22, 100).unwrap();
    assert!(fell.significant && rose.significant && !noise.significant);
    assert_eq!(Change::of(&fell, BetterWhen::Lower), Change::Better);
    assert_eq!(Change::of(&rose, BetterWhen::Lower), Change::Worse);
    assert_eq!(Change::of(&fell, BetterWhen::Higher), Change::Worse);
    assert_eq!(Change::of(&rose, BetterWhen::Higher), Change::Better);
    for side in [BetterWhen::Lower, BetterWhen::Higher] {
        assert_eq!(Change::of(&noise, side), Change::Unchanged);
    }
    assert_eq!(
        [Change::Better, Change::Worse, Change::Unchanged].map(Change::words),
        ["better", "worse", "no significant change"]
    );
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
    // a = 1..=100: (40, 50.5, 61) as above; b = 2a: (80, 101, 122).
    let a: Vec<f64> = (1..=100).map(f64::from).collect();
    let b: Vec<f64> = a.iter().map(|x| 2.0 * x).collect();
    let d = quantile_difference(&a, &b, 0.5).unwrap();
    assert_eq!((d.a, d.b, d.difference), (50.5, 101.0, 50.5));
    // lo = 50.5 − √(21² + 10.5²) = 50.5 − √551.25, hi = 50.5 + √(21² +
    // 10.5²) = 50.5 + √551.25: 27.021 and 73.979, so significant.
    assert!((d.lo - (50.5 - 551.25f64.sqrt())).abs() < 1e-12, "{d:?}");
    assert!((d.hi - (50.5 + 551.25f64.sqrt())).abs() < 1e-12, "{d:?}");
    assert!(d.significant && d.p_value.is_none());
    // b − a the other way round: the interval mirrored.
    let r = quantile_difference(&b, &a, 0.5).unwrap();
    assert!((r.lo + d.hi).abs() < 1e-12 && (r.hi + d.lo).abs() < 1e-12, "{r:?}");
    assert!(r.significant);
    // The same sample: d = 0 within ±√(10.5² + 10.5²) = ±√220.5.
    let s = quantile_difference(&a, &a, 0.5).unwrap();
    assert_eq!(s.difference, 0.0);
    assert!((s.lo + 220.5f64.sqrt()).abs() < 1e-12 && (s.hi - 220.5f64.sqrt()).abs() < 1e-12);
    assert!(!s.significant);
    // A shift inside the interval is not significant: b = a + 5.
    let shifted: Vec<f64> = a.iter().map(|x| x + 5.0).collect();
    assert!(!quantile_difference(&a, &shifted, 0.5).unwrap().significant);
    assert!(quantile_difference(&[], &a, 0.5).is_none());
    // 100 values do not bound their 1 % quantile below: a shift of 1 000
    // is not significant, the interval open on both sides (b's open lower
    // end sets the difference's lower one, a's the upper).
    let far: Vec<f64> = a.iter().map(|x| x + 1000.0).collect();
    let d = quantile_difference(&a, &far, 0.01).unwrap();
    assert_eq!(
        (d.lo, d.hi, d.significant),
        (f64::NEG_INFINITY, f64::INFINITY, false),
        "{d:?}"
    );
    assert!((d.difference - 1000.0).abs() < 1e-9, "{d:?}");
}

/// The order-statistic interval in the tails (ranks by scipy.stats.binom,
/// B ~ Binomial(n, q) the count below the quantile; l the largest rank with
/// P(B < l) ≤ 2.5 %, u the smallest with P(B ≥ u) ≤ 2.5 %). On 1..=100,
/// where rank r is the value r: q = 0.1 has ranks 5 and 17 around the
/// interpolated 1 + 99·0.1 = 10.9; q = 0.01 has no lower rank (P(B = 0) =
/// 0.99¹⁰⁰ = 0.366) and 4 above, q = 0.99 its mirror image, 97 and no upper
/// rank; one value bounds its median on neither side. On squares, so that a
/// rank off by one shows: q = 0.25 of 1..=40 has ranks 5 and 17, 25 and 289.
#[test]
fn quantile_intervals_in_the_tails_are_the_binomial_order_statistics_by_hand() {
    let values: Vec<f64> = (1..=100).map(f64::from).collect();
    let got = quantile_interval(&values, 0.1).unwrap();
    assert_eq!((got.0, got.2), (5.0, 17.0), "{got:?}");
    assert!((got.1 - 10.9).abs() < 1e-12, "{got:?}");
    let got = quantile_interval(&values, 0.01).unwrap();
    assert_eq!((got.0, got.2), (f64::NEG_INFINITY, 4.0), "{got:?}");
    let got = quantile_interval(&values, 0.99).unwrap();
    assert_eq!((got.0, got.2), (97.0, f64::INFINITY), "{got:?}");
    assert_eq!(
        quantile_interval(&[7.0], 0.5),
        Some((f64::NEG_INFINITY, 7.0, f64::INFINITY))
    );
    assert_eq!(quantile_interval(&[], 0.5), None);
    assert_eq!(quantile_interval(&values, 1.5), None, "q outside [0, 1]");
    let squares: Vec<f64> = (1..=40).map(|i| f64::from(i * i)).collect();
    let got = quantile_interval(&squares, 0.25).unwrap();
    assert_eq!((got.0, got.2), (25.0, 289.0), "{got:?}");
    // The 1 % quantile is bounded below from 368 values on (0.99³⁶⁸ =
    // 0.0247 ≤ 2.5 % < 0.99³⁶⁷ = 0.0250), by the smallest; above by rank 9.
    for (n, lo) in [(367, f64::NEG_INFINITY), (368, 1.0)] {
        let values: Vec<f64> = (1..=n).map(f64::from).collect();
        let got = quantile_interval(&values, 0.01).unwrap();
        assert_eq!((got.0, got.2), (lo, 9.0), "n = {n}: {got:?}");
    }
}

/// The interval's coverage by simulation against its exact rate. With B
/// the number of a continuous sample's n values below the quantile
/// (Binomial(n, q)), the quantile lies in [x₍ₗ₎, x₍ᵤ₎] exactly when
/// l ≤ B ≤ u − 1 (an infinite end: no condition on that side). The ranks
/// found here from the probabilities above (each sample's interval must be
/// at exactly those ranks), the exact coverage is the probabilities' sum
/// over l..u, and it must be at least the stated 95 %. 4 000
/// uniform samples of 200 values, at q = 0.05, 0.5 and 0.99 (the last with
/// no upper end): the share that covers q must lie within four binomial
/// standard errors of the exact rate.
#[test]
fn quantile_intervals_cover_at_their_exact_binomial_rate() {
    use rand::{Rng, SeedableRng};
    let (n, reps) = (200usize, 4000usize);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2008);
    for q in [0.05, 0.5, 0.99] {
        let p = binomial_probabilities(n, q);
        let below = |k: usize| p[..k].iter().sum::<f64>();
        // l: the largest rank in 1..=n with P(B < l) ≤ 2.5 % (0: none);
        // u: the smallest in 1..=n with P(B ≥ u) ≤ 2.5 % (n + 1: none).
        let l = (1..=n).rev().find(|&l| below(l) <= 0.025).unwrap_or(0);
        let u = (1..=n).find(|&u| 1.0 - below(u) <= 0.025).unwrap_or(n + 1);
        // P(l ≤ B ≤ u − 1); l = 0 and u = n + 1 leave that side open.
        let exact: f64 = p[l..u].iter().sum();
        assert!(exact >= 0.95, "q = {q}: exact coverage {exact}");
        let covered = (0..reps)
            .filter(|_| {
                let mut x: Vec<f64> = (0..n).map(|_| rng.random::<f64>()).collect();
                x.sort_by(f64::total_cmp);
                let (lo, _, hi) = quantile_interval(&x, q).unwrap();
                let want = |rank: usize| x.get(rank.wrapping_sub(1)).copied();
                assert_eq!(want(l).unwrap_or(f64::NEG_INFINITY), lo, "q = {q}: lower end");
                assert_eq!(want(u).unwrap_or(f64::INFINITY), hi, "q = {q}: upper end");
                lo <= q && q <= hi
            })
            .count() as f64
            / reps as f64;
        let se = (exact * (1.0 - exact) / reps as f64).sqrt();
        assert!(
            (covered - exact).abs() < 4.0 * se,
            "q = {q}: covered {covered}, exact {exact} (se {se})"
        );
    }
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

/// (segment name, statistic, difference, significant, change).
fn rows(path: &Path) -> Vec<(String, String, f64, bool, String)> {
    let b = read_batch(path);
    let s = |n: &str| b.column_by_name(n).unwrap().as_string::<i32>().clone();
    let (name, stat, change) = (s("segment_name"), s("statistic"), s("change"));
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
                change.value(r).to_string(),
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
        // An air move's contact loss and low force quantile are no risk
        // either way: not judged; every other statistic is unchanged.
        let air_only =
            matches!(r.0.as_str(), "approach" | "retract") && matches!(r.1.as_str(), "p_loss" | "fn_min_p01");
        let want = if air_only { "not_judged" } else { "unchanged" };
        assert_eq!((r.2, r.3, r.4.as_str()), (0.0, false, want), "{r:?}");
    }
    assert_eq!(same_rows[0].0, "part", "the part comes first: {same_rows:?}");
    assert!(
        output_text(&o).contains("no significant difference between A and B"),
        "{}",
        output_text(&o)
    );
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
    assert_eq!(loss.4, "better", "{loss:?}");
    let entry = find("entry", "p_loss");
    assert!(entry.2 < 0.0 && entry.3, "{entry:?}");
    assert_eq!(entry.4, "better", "{entry:?}");
    // Which side is better, per statistic, as compare.parquet says it.
    let b = read_batch(&changed);
    let col = |n: &str| b.column_by_name(n).unwrap().as_string::<i32>().clone();
    let (names, stats, sides) = (col("segment_name"), col("statistic"), col("better_when"));
    let side = |seg: &str, stat: &str| {
        (0..b.num_rows())
            .find(|&r| names.value(r) == seg && stats.value(r) == stat)
            .map(|r| sides.value(r).to_string())
    };
    assert_eq!(side("part", "p_scrap").as_deref(), Some("lower"));
    assert_eq!(side("entry", "fn_min_p01").as_deref(), Some("higher"));
    assert_eq!(side("entry", "fn_max_p99").as_deref(), Some("lower"));
    assert_eq!(side("approach", "p_loss").as_deref(), Some("neither"));
    assert_eq!(side("approach", "fn_max_p99").as_deref(), Some("lower"));
    let over = find("part", "p_part_over");
    assert!(over.2 > 0.0 && over.3, "pressed too hard more often: {over:?}");
    assert_eq!(over.4, "worse", "{over:?}");
    // Every force quantile that moved significantly moved up, and some did:
    // the low quantile away from contact loss (better), the high one
    // towards over-force (worse).
    let moved: Vec<_> = changed_rows.iter().filter(|r| r.1.starts_with("fn_") && r.3).collect();
    assert!(!moved.is_empty(), "{changed_rows:?}");
    assert!(moved.iter().all(|r| r.2 > 0.0), "{moved:?}");
    for r in &moved {
        let want = if r.1 == "fn_min_p01" { "better" } else { "worse" };
        assert_eq!(r.4, want, "{r:?}");
    }
    for r in changed_rows.iter().filter(|r| !r.3 && r.4 != "not_judged") {
        assert_eq!(r.4, "unchanged", "{r:?}");
    }
    let count = |c: &str| changed_rows.iter().filter(|r| r.4 == c).count();
    let text = output_text(&o);
    let headline = format!(
        "mixed: B is better than A in {} and worse in {} of {} statistics ({} without significant change at 5 %, {} not judged: air moves' contact loss)",
        count("better"),
        count("worse"),
        changed_rows.len(),
        count("unchanged"),
        count("not_judged"),
    );
    assert!(text.contains(&headline), "{headline} in\n{text}");
    assert!(text.contains("part p_scrap "), "{text}");
    let page = std::fs::read_to_string(dir.path().join("changed.html")).unwrap();
    assert!(
        page.contains("fig-differences") && page.contains("<svg"),
        "the page has its figure"
    );
    assert!(page.contains(&headline), "the page has the headline");
    assert!(
        page.contains("part p_part_loss (better)") && page.contains("part p_part_over (worse)"),
        "the figure's rows say better and worse in words"
    );

    // The same output again: refused (exit 5) without --force, naming it;
    // replaced with it.
    let before = std::fs::read(&changed).unwrap();
    let o = run_cli(&["compare", path_arg(&a), path_arg(&a), "--out", path_arg(&changed)]);
    assert_eq!(o.status.code(), Some(5), "{}", output_text(&o));
    assert!(
        output_text(&o).contains("changed.parquet exists") && output_text(&o).contains("--force"),
        "{}",
        output_text(&o)
    );
    assert_eq!(std::fs::read(&changed).unwrap(), before, "left as it was");
    let o = run_cli(&[
        "compare",
        path_arg(&a),
        path_arg(&a),
        "--out",
        path_arg(&changed),
        "--force",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
    assert!(
        rows(&changed).iter().all(|r| r.4 != "better" && r.4 != "worse"),
        "replaced"
    );
}

/// The page alone, left by an earlier comparison, is not replaced either.
#[test]
fn an_earlier_page_is_not_replaced_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string(study_path("validation/case2-onset.toml")).unwrap();
    let a = run_study(dir.path(), "a", &base);
    let page = dir.path().join("c.html");
    std::fs::write(&page, "mine").unwrap();
    let out = dir.path().join("c.parquet");
    let o = run_cli(&["compare", path_arg(&a), path_arg(&a), "--out", path_arg(&out)]);
    assert_eq!(o.status.code(), Some(5), "{}", output_text(&o));
    assert!(output_text(&o).contains("c.html exists"), "{}", output_text(&o));
    assert_eq!(std::fs::read_to_string(&page).unwrap(), "mine");
    assert!(!out.exists(), "nothing written");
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

/// The exact error rates of the comparison's share methods, by summing
/// over every pair of counts (ka of na, kb of nb) with its binomial
/// probability: the coverage of Newcombe's interval of pb − pa and the
/// type-I error of the pooled two-proportion z-test (pa = pb), at shares
/// near 0, near a plant's target and mid-range, and unequal run sizes.
/// Both are approximate methods: the stated 95 % and 5 % hold to within a
/// few points, as Newcombe (1998) reports for his method 10 (mean coverage
/// 95.6 %, minimum about 93 %); here 95.0 % to 96.6 % and 4.3 % to
/// 5.0 %. An interval at 90 % (coverage near 0.90) or a test at 10 %
/// (type-I error near 0.10) falls outside these bands.
#[test]
fn share_differences_have_their_stated_error_rates_exactly() {
    use crate::common::binomial_probabilities;
    let cases = [
        (0.01, 0.01, 500, 500),
        (0.002, 0.004, 2000, 1000),
        (0.05, 0.05, 400, 400),
        (0.05, 0.08, 400, 300),
        (0.3, 0.3, 200, 200),
        (0.3, 0.4, 150, 250),
    ];
    for (pa, pb, na, nb) in cases {
        let (fa, fb) = (binomial_probabilities(na, pa), binomial_probabilities(nb, pb));
        let (mut covered, mut rejected) = (0.0, 0.0);
        for (ka, wa) in fa.iter().enumerate().filter(|(_, w)| **w > 1e-15) {
            for (kb, wb) in fb.iter().enumerate().filter(|(_, w)| **w > 1e-15) {
                let d = share_difference(ka as u64, na as u64, kb as u64, nb as u64).unwrap();
                if d.lo <= pb - pa && pb - pa <= d.hi {
                    covered += wa * wb;
                }
                if d.significant {
                    rejected += wa * wb;
                }
            }
        }
        assert!(
            (0.93..=0.985).contains(&covered),
            "pa = {pa}, pb = {pb}, na = {na}, nb = {nb}: Newcombe coverage {covered:.4}"
        );
        if pa == pb {
            assert!(
                (0.03..=0.07).contains(&rejected),
                "pa = pb = {pa}, na = {na}, nb = {nb}: type-I error {rejected:.4}"
            );
        } else {
            assert!(rejected > 0.05, "pa = {pa}, pb = {pb}: some power, {rejected:.4}");
        }
    }
}

/// The MOVER difference of two estimates with their own intervals: with
/// the two Wilson intervals it is Newcombe's hybrid interval (the same
/// ends as `share_difference`); by hand for two asymmetric intervals,
/// 2e-6 [1e-6, 4e-6] against 5e-6 [4e-6, 7e-6]: d = 3e-6, lower end
/// 3e-6 − √(1e-12 + 4e-12) = 7.64e-7, upper 3e-6 + √(4e-12 + 1e-12) =
/// 5.236e-6, significant; and a bound [0, 1e-5] against 2e-6 [1e-6,
/// 3e-6] is not.
#[test]
fn interval_differences_are_mover_of_the_runs_own_intervals() {
    let wilson = |k: u64, n: u64| {
        let (lo, hi) = grindmc::stats::wilson_interval(k, n, grindmc::stats::Z95).unwrap();
        (k as f64 / n as f64, lo, hi)
    };
    let newcombe = share_difference(48, 80, 56, 70).unwrap();
    let mover = interval_difference(wilson(48, 80), wilson(56, 70));
    assert!((mover.lo - newcombe.lo).abs() < 1e-15 && (mover.hi - newcombe.hi).abs() < 1e-15);
    assert!(mover.significant && mover.p_value.is_none());
    let d = interval_difference((2e-6, 1e-6, 4e-6), (5e-6, 4e-6, 7e-6));
    assert!((d.difference - 3e-6).abs() < 1e-18);
    assert!((d.lo - (3e-6 - 5e-12f64.sqrt())).abs() < 1e-18, "{d:?}");
    assert!((d.hi - (3e-6 + 5e-12f64.sqrt())).abs() < 1e-18, "{d:?}");
    assert!(d.significant);
    let bound = interval_difference((0.0, 0.0, 1e-5), (2e-6, 1e-6, 3e-6));
    assert!(!bound.significant && bound.lo < 0.0 && bound.hi > 0.0, "{bound:?}");
}

/// Two rare-event runs of case 5 (p_under = Φ((L/K − δ)/sd) in closed
/// form): importance sampling and subset simulation of the same study
/// differ by nothing significant; the study with fn_min_limit 13.5 N
/// (4.9e-6) against 13.0761 N (1.0e-6) is significantly worse, its
/// interval holding the closed-form difference; each row says its method.
#[test]
fn rare_event_runs_compare_on_their_estimators_intervals() {
    let dir = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string(study_path("validation/case5-rare-static.toml")).unwrap();
    let run = |name: &str, text: &str, estimator: &str| {
        let file = dir.path().join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let out = dir.path().join(name);
        let o = run_cli(&[
            "run",
            path_arg(&file),
            "--estimator",
            estimator,
            "--out",
            path_arg(&out),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
        out
    };
    let a = run("a", &base, "importance");
    let same = run("same", &base, "subset");
    let harder = base.replace("fn_min_limit = 13.0761", "fn_min_limit = 13.5");
    assert_ne!(harder, base);
    let b = run("b", &harder, "importance");
    let compare = |b: &Path, name: &str| {
        let out = dir.path().join(format!("{name}.parquet"));
        let o = run_cli(&["compare", path_arg(&a), path_arg(b), "--out", path_arg(&out)]);
        assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
        (read_batch(&out), rows(&out), output_text(&o))
    };
    let under = |rows: &[(String, String, f64, bool, String)]| {
        rows.iter()
            .find(|r| r.0 == "hold" && r.1 == "p_under")
            .cloned()
            .expect("hold p_under")
    };
    let (_, same_rows, _) = compare(&same, "same");
    assert!(!under(&same_rows).3, "{:?}", under(&same_rows));
    let (batch, rows, text) = compare(&b, "harder");
    let (delta, sd) = (3.0e-4, 2.0e-5);
    let k = 19.1422 / delta;
    let p = |limit: f64| grindmc::study::normal_cdf((limit / k - delta) / sd);
    let exact = p(13.5) - p(13.0761);
    let row = under(&rows);
    assert!(row.3 && row.4 == "worse", "{row:?}: {text}");
    let r = (0..batch.num_rows())
        .find(|&r| {
            batch
                .column_by_name("segment_name")
                .unwrap()
                .as_string::<i32>()
                .value(r)
                == "hold"
                && batch.column_by_name("statistic").unwrap().as_string::<i32>().value(r) == "p_under"
        })
        .unwrap();
    let f = |n: &str| batch.column_by_name(n).unwrap().as_primitive::<Float64Type>().value(r);
    assert!(
        f("difference_lo") <= exact && exact <= f("difference_hi"),
        "{exact:e} outside [{:e}, {:e}]",
        f("difference_lo"),
        f("difference_hi")
    );
    let method = batch
        .column_by_name("method")
        .unwrap()
        .as_string::<i32>()
        .value(r)
        .to_string();
    assert!(method.contains("MOVER"), "{method}");
    // hold's p_loss has no failing draw in either run: a bound, said so in
    // a_below and b_below (the estimates' ci_hi) and as "< …" in the table,
    // never as a share of 0; p_under is no bound.
    let named = |r: usize, statistic: &str| {
        let col = |n: &str| batch.column_by_name(n).unwrap().as_string::<i32>().value(r).to_string();
        col("segment_name") == "hold" && col("statistic") == statistic
    };
    let loss = (0..batch.num_rows()).find(|&r| named(r, "p_loss")).unwrap();
    let below = |n: &str, r: usize| {
        let c = batch.column_by_name(n).unwrap().as_primitive::<Float64Type>();
        (!arrow_array::Array::is_null(c, r)).then(|| c.value(r))
    };
    let hi_of = |dir: &Path| {
        let e = read_batch(&dir.join("estimates.parquet"));
        let share = e.column_by_name("share").unwrap().as_string::<i32>().clone();
        let row = (0..e.num_rows()).find(|&i| share.value(i) == "p_loss").unwrap();
        e.column_by_name("ci_hi")
            .unwrap()
            .as_primitive::<Float64Type>()
            .value(row)
    };
    assert_eq!(
        (below("a_below", loss), below("b_below", loss)),
        (Some(hi_of(&a)), Some(hi_of(&b)))
    );
    assert_eq!((below("a_below", r), below("b_below", r)), (None, None));
    let table_row = text
        .lines()
        .find(|l| l.starts_with("hold") && l.contains("p_loss"))
        .unwrap();
    assert_eq!(table_row.matches("< ").count(), 2, "{table_row}");
}
