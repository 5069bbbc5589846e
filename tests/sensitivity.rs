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
    // Three values are enough: deviations (−1, 0, 1) and (−1, 1, 0), Σ
    // products 1 over √(2·2), ρ = ½. Two are not, nor columns of two lengths.
    assert_eq!(correlation(&[1.0, 2.0, 3.0], &[1.0, 3.0, 2.0]), Some(0.5));
    assert_eq!(correlation(&[1.0, 2.0], &[2.0, 1.0]), None);
    assert_eq!(correlation(&[1.0, 2.0, 3.0, 4.0], &[1.0, 3.0, 2.0]), None);
    assert_eq!(correlation(&[1.0, 3.0, 2.0], &[1.0, 2.0, 3.0, 4.0]), None);
    // Far from zero, about means that are not exact in f64 (10⁹ + 7/3):
    // deviations (−4, −1, 5)/3 and (5, −4, −1)/3, Σ products −21/9 over
    // √(42/9 · 42/9), ρ = −½. Sums of raw products and squares lose every
    // digit here (Σ x² ≈ 3·10¹⁸, its ulp 512).
    let far = |d: [f64; 3]| d.map(|d| 1e9 + d);
    let rho = correlation(&far([1.0, 2.0, 4.0]), &far([4.0, 1.0, 2.0])).unwrap();
    assert!((rho + 0.5).abs() < 1e-6, "{rho}");
}

/// Mid-ranks by their definition (O(n²)): one more than the count of
/// smaller values, plus half the count of the other equal ones.
fn mid_ranks_by_counting(values: &[f64]) -> Vec<f64> {
    values
        .iter()
        .map(|x| {
            let below = values.iter().filter(|y| *y < x).count() as f64;
            let equal = values.iter().filter(|y| *y == x).count() as f64;
            below + (equal + 1.0) / 2.0
        })
        .collect()
}

/// `ranks` against the definition on columns with many ties: indicators
/// (0/1, counted, not sorted), all zeros, all ones, signed zeros, and a
/// column of 0, 1 and 2 (not an indicator).
#[test]
fn ranks_are_mid_ranks_on_ties_and_indicators() {
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let indicator: Vec<f64> = (0..301).map(|_| (next() % 3 == 0) as u8 as f64).collect();
    let three: Vec<f64> = (0..200).map(|_| (next() % 3) as f64).collect();
    let zeros: Vec<f64> = (0..50).map(|k| if k % 2 == 0 { 0.0 } else { -0.0 }).collect();
    let mixed: Vec<f64> = (0..257).map(|_| (next() % 40) as f64 / 4.0 - 5.0).collect();
    for column in [
        indicator,
        three,
        zeros,
        mixed,
        vec![1.0; 7],
        vec![0.0; 7],
        vec![1.0, 0.0],
    ] {
        assert_eq!(ranks(&column), mid_ranks_by_counting(&column), "{column:?}");
    }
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
    assert_eq!(
        b.num_rows(),
        2 * 4 + 2 * 2,
        "1 segment x 2 inputs x 4 outcomes, and the part: 2 inputs x 2 outcomes"
    );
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
    let first_order = b
        .column_by_name("first_order")
        .unwrap()
        .as_any()
        .downcast_ref::<Float64Array>()
        .unwrap();
    let name = b
        .column_by_name("segment_name")
        .unwrap()
        .as_any()
        .downcast_ref::<StringArray>()
        .unwrap();
    for r in 0..b.num_rows() {
        // Contact loss is a function of the eccentricity alone (in steady
        // state), so its first-order index is 1 and the phase's 0, up to the
        // binning of a threshold (one bin of 15 straddles it) and noise.
        if outcome.value(r) == "lost" {
            let s = first_order.value(r);
            match input.value(r) {
                "machine.eccentricity" => assert!(s > 0.8, "{}: S(eccentricity) = {s}", name.value(r)),
                _ => assert!(s.abs() < 0.1, "{}: S(phase) = {s}", name.value(r)),
            }
        }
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

/// Two variants give no rank correlation (fewer than 3 values) and no
/// first-order index: every row of `sensitivity.parquet` has n = 2 and null
/// `rho`, `p_value` and `first_order`, and none is significant.
#[test]
fn two_variants_give_no_correlation_and_no_index() {
    use crate::common::{output_text, path_arg, read_batch, run_cli};
    use arrow_array::cast::AsArray;
    use arrow_array::types::UInt64Type;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let study = study_path("validation/case2-onset.toml");
    let o = run_cli(&["run", path_arg(&study), "--variants", "2", "--out", path_arg(&out)]);
    assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
    let b = read_batch(&out.join("sensitivity.parquet"));
    assert!(b.num_rows() > 0);
    for name in ["rho", "p_value", "first_order"] {
        let c = b.column_by_name(name).expect(name);
        assert_eq!(c.null_count(), b.num_rows(), "{name}: {c:?}");
    }
    let n = b.column_by_name("n").unwrap().as_primitive::<UInt64Type>();
    assert!(n.values().iter().all(|n| *n == 2), "{n:?}");
    assert_eq!(b.column_by_name("significant").unwrap().as_boolean().true_count(), 0);
}

/// Independent uniform inputs from a seeded generator, one column each.
fn uniform_columns(n: usize, dims: usize, lo: f64, hi: f64, seed: u64) -> Vec<Vec<f64>> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut cols = vec![Vec::with_capacity(n); dims];
    for _ in 0..n {
        for c in cols.iter_mut() {
            c.push(rng.random_range(lo..hi));
        }
    }
    cols
}

/// The Ishigami function's first-order indices in closed form (Saltelli et
/// al., Global Sensitivity Analysis: The Primer, 2008, §4.3, with a = 7,
/// b = 0.1, inputs uniform on [−π, π]): V1 = (1 + bπ⁴/5)²/2, V2 = a²/8,
/// V3 = 0, V = V1 + V2 + b²π⁸(1/18 − 1/50)·... written out below.
fn ishigami_indices() -> [f64; 3] {
    use std::f64::consts::PI;
    let (a, b) = (7.0, 0.1);
    let v1 = 0.5 * (1.0 + b * PI.powi(4) / 5.0).powi(2);
    let v2 = a * a / 8.0;
    let v13 = b * b * PI.powi(8) * (1.0 / 18.0 - 1.0 / 50.0);
    let v = v1 + v2 + v13;
    [v1 / v, v2 / v, 0.0]
}

#[test]
fn first_order_indices_match_the_ishigami_and_linear_closed_forms() {
    use grindmc::stats::sensitivity::first_order_index;
    // The closed form itself: S1 = 0.3139, S2 = 0.4424 (the Primer's values).
    let known = ishigami_indices();
    assert!(
        (known[0] - 0.3139).abs() < 1e-4 && (known[1] - 0.4424).abs() < 1e-4,
        "{known:?}"
    );
    let n = 20_000;
    let x = uniform_columns(n, 3, -std::f64::consts::PI, std::f64::consts::PI, 11);
    let y: Vec<f64> = (0..n)
        .map(|i| x[0][i].sin() + 7.0 * x[1][i].sin().powi(2) + 0.1 * x[2][i].powi(4) * x[0][i].sin())
        .collect();
    // One draw: the estimate within twice the interval's half-width (about
    // four standard errors; the interval's own 95 % is checked by
    // simulation in the next test).
    let near = |f: grindmc::stats::sensitivity::FirstOrder, expected: f64| (f.index - expected).abs() <= f.hi - f.lo;
    for (k, expected) in known.iter().enumerate() {
        let f = first_order_index(&ranks(&x[k]), &y).expect("an index");
        assert!(near(f, *expected), "S{}: {f:?} vs {expected}", k + 1);
        assert!(
            f.hi - f.lo < 0.05,
            "S{}: interval {f:?} too wide to mean anything",
            k + 1
        );
    }
    // Linear: y = x1 + 2 x2 + 3 x3 with iid inputs: Si = ai² / Σ aj².
    let x = uniform_columns(n, 3, 0.0, 1.0, 12);
    let y: Vec<f64> = (0..n).map(|i| x[0][i] + 2.0 * x[1][i] + 3.0 * x[2][i]).collect();
    for (k, expected) in [1.0 / 14.0, 4.0 / 14.0, 9.0 / 14.0].iter().enumerate() {
        let f = first_order_index(&ranks(&x[k]), &y).expect("an index");
        assert!(near(f, *expected), "linear S{}: {f:?} vs {expected}", k + 1);
    }
    // Too few values, or a constant outcome: no index.
    assert_eq!(first_order_index(&ranks(&x[0][..50]), &y[..50]), None);
    assert_eq!(first_order_index(&ranks(&x[0]), &vec![1.0; n]), None);
}

#[test]
fn first_order_intervals_cover_at_their_stated_rate() {
    // 200 replications of the linear model at n = 2000 (45 bins of 44): the
    // 95 % interval must hold the known index in at least 90 % of them (the
    // binomial 1 % quantile for a true 95 % coverage is 0.91), and an input
    // that does nothing must be estimated near zero on average (the bias
    // correction at work: without it the mean would be (M − 1)/(n − 1) = 0.022).
    use grindmc::stats::sensitivity::first_order_index;
    let (n, reps) = (2000, 200);
    let (mut covered, mut null_sum) = (0, 0.0);
    for r in 0..reps {
        let x = uniform_columns(n, 3, 0.0, 1.0, 1000 + r);
        let y: Vec<f64> = (0..n).map(|i| x[0][i] + 2.0 * x[1][i]).collect();
        let f = first_order_index(&ranks(&x[1]), &y).expect("an index");
        covered += (f.lo <= 0.8 && 0.8 <= f.hi) as u32;
        null_sum += first_order_index(&ranks(&x[2]), &y).expect("an index").index;
    }
    let coverage = covered as f64 / reps as f64;
    assert!(coverage >= 0.90, "coverage {coverage}");
    let null_mean = null_sum / reps as f64;
    assert!(null_mean.abs() < 0.005, "mean index of an inert input {null_mean}");
}

/// A run of more variants than `GRINDMC_SENSITIVITY_VARIANTS` estimates the
/// sensitivity from its first ones: the same `sensitivity.parquet`, column
/// for column, as a run of only those variants (plain Monte Carlo samples
/// variant by variant), while `segments.parquet` and `part.parquet` stay
/// those of every variant. The cap of 1 010 cuts a batch of 50 in the
/// middle, in the second group of files the part pass reads at once; a
/// merge of two shards, the cap reaching into the second, gives the same.
#[test]
fn sensitivity_past_its_variant_cap_is_that_of_the_first_variants() {
    use crate::common::{grindmc_cpu, output_text, path_arg, read_batch};
    use grindmc::output::files::PART_FILE;
    use grindmc::output::files::SEGMENTS_FILE;
    use grindmc::output::files::SENSITIVITY_FILE;

    let dir = tempfile::tempdir().expect("temp dir");
    let study = crate::common::study_path("bench/basin-mixer-short.toml");
    let cap = "1010";
    let command = |cap: Option<&str>, args: &[&str]| {
        let mut c = grindmc_cpu(args);
        match cap {
            Some(n) => c.env("GRINDMC_SENSITIVITY_VARIANTS", n),
            None => c.env_remove("GRINDMC_SENSITIVITY_VARIANTS"),
        };
        let o = c.output().expect("run grindmc");
        assert!(o.status.success(), "{args:?}: {}", output_text(&o));
    };
    let run = |name: &str, variants: &str, cap: Option<&str>, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec!["run", path_arg(&study), "--variants", variants, "--batch-size", "50"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", path_arg(&out)]);
        command(cap, &args);
        out
    };
    let capped = run("capped", "1500", Some(cap), &[]);
    let first = run("first", cap, None, &[]);
    let whole = run("whole", "1500", None, &[]);
    let same = |a: &std::path::Path, b: &std::path::Path, file: &str| {
        let (a, b) = (read_batch(&a.join(file)), read_batch(&b.join(file)));
        assert_eq!(a.columns(), b.columns(), "{file}");
    };
    same(&capped, &first, SENSITIVITY_FILE);
    same(&capped, &whole, SEGMENTS_FILE);
    same(&capped, &whole, PART_FILE);
    let column = |dir: &std::path::Path, name: &str| {
        read_batch(&dir.join(SENSITIVITY_FILE))
            .column_by_name(name)
            .cloned()
            .expect(name)
    };
    let n = column(&capped, "n");
    let n = n.as_any().downcast_ref::<arrow_array::UInt64Array>().expect("u64");
    assert!(n.values().iter().all(|n| *n <= 1010), "{n:?}");
    assert!(n.values().contains(&1010), "{n:?}");
    let (capped_rho, whole_rho) = (column(&capped, "rho"), column(&whole, "rho"));
    assert_ne!(&capped_rho, &whole_rho, "the cap changes the estimate");

    let shards = [
        run("shard0", "1500", Some(cap), &["--shard", "0/2"]),
        run("shard1", "1500", Some(cap), &["--shard", "1/2"]),
    ];
    let merged = dir.path().join("merged");
    command(
        Some(cap),
        &["merge", path_arg(&merged), path_arg(&shards[0]), path_arg(&shards[1])],
    );
    for file in [SENSITIVITY_FILE, SEGMENTS_FILE, PART_FILE] {
        same(&merged, &capped, file);
    }
}

/// p-values of the rank correlation's t-test where Student's t has a
/// closed form. With 1 degree of freedom (n = 3) it is Cauchy:
/// p = 1 − (2/π)·atan|t|, and ρ = ½ gives t = ½·√(1/¾) = 1/√3, atan = π/6,
/// p = 2/3. With 2 (n = 4): p = 1 − |t|/√(2 + t²), and ρ = ½ gives
/// t = √(2/3), p = 1 − √(2/3)/√(8/3) = ½. Fewer than 3 values test
/// nothing (p = 1); a perfect correlation is certain (p = 0).
#[test]
fn p_values_match_students_t_in_closed_form() {
    let close = |got: f64, want: f64| (got - want).abs() < 1e-12;
    for rho in [0.5, -0.5] {
        assert!(
            close(p_value(rho, 3), 2.0 / 3.0),
            "n = 3, rho {rho}: {}",
            p_value(rho, 3)
        );
        assert!(close(p_value(rho, 4), 0.5), "n = 4, rho {rho}: {}", p_value(rho, 4));
    }
    // n = 3, ρ = 0.9: t = 0.9·√(1/0.19).
    let t = 0.9 / 0.19f64.sqrt();
    let cauchy = 1.0 - 2.0 / std::f64::consts::PI * t.atan();
    assert!(close(p_value(0.9, 3), cauchy), "{} vs {cauchy}", p_value(0.9, 3));
    assert_eq!(p_value(0.5, 2), 1.0);
    assert_eq!(p_value(0.0, 0), 1.0);
    assert_eq!(p_value(1.0, 10), 0.0);
    assert_eq!(p_value(-1.0, 10), 0.0);
    assert!(close(p_value(0.0, 10), 1.0), "no correlation: p = 1");
}

/// The first-order index by its definition, written out without the
/// engine's running sums: each value's bin is ⌊(rank − 1)·B/n⌋ over
/// B = ⌈√n⌉ bins (at least 2, at most 200); with the occupied bins' means,
/// SSB = Σ n_b (ȳ_b − ȳ)², SSW = Σ (y − ȳ_b)², SST = SSB + SSW and
/// MSW = SSW/(n − M), the index is (SSB − (M − 1)·MSW)/(SST + MSW).
fn omega_squared_by_definition(y: &[f64], bin: &[usize]) -> f64 {
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    let bins = bin.iter().max().map_or(0, |b| b + 1);
    let (mut count, mut sum) = (vec![0.0; bins], vec![0.0; bins]);
    for (&b, &v) in bin.iter().zip(y) {
        count[b] += 1.0;
        sum[b] += v;
    }
    let bin_mean: Vec<f64> = sum.iter().zip(&count).map(|(s, c)| s / c).collect();
    let occupied = count.iter().filter(|c| **c > 0.0).count() as f64;
    let ssb: f64 = (0..bins)
        .filter(|&b| count[b] > 0.0)
        .map(|b| count[b] * (bin_mean[b] - mean).powi(2))
        .sum();
    let ssw: f64 = bin.iter().zip(y).map(|(&b, &v)| (v - bin_mean[b]).powi(2)).sum();
    let msw = ssw / (n - occupied);
    (ssb - (occupied - 1.0) * msw) / (ssb + ssw + msw)
}

/// `first_order_index` against the definition above and a delete-a-group
/// jackknife done by deleting: for each of the 20 groups (value i in group
/// i mod 20) the index of the other values, in the bins of the whole
/// sample; the variance (k − 1)/k · Σ (θ₋g − θ̄)², the interval the index
/// ± z₀.₉₇₅·√variance with z₀.₉₇₅ = 1.959963984540054. At n = 100 (the
/// fewest values an index is estimated from: 10 bins of 10) and n = 437
/// (21 bins, the last one short), on an outcome with a trend, a bump and
/// noise, over an input given in shuffled order.
#[test]
fn first_order_index_and_its_jackknife_interval_match_the_definition() {
    use grindmc::stats::sensitivity::first_order_index;
    for n in [100usize, 437] {
        let x = uniform_columns(n, 2, 0.0, 1.0, 40 + n as u64);
        let y: Vec<f64> = (0..n)
            .map(|i| 3.0 * x[0][i] + (6.0 * x[0][i]).sin() + 2.0 * x[1][i] - 5.0)
            .collect();
        let rank = ranks(&x[0]);
        let bins = ((n as f64).sqrt().ceil()) as usize;
        let bin: Vec<usize> = rank
            .iter()
            .map(|r| ((r - 1.0) * bins as f64 / n as f64) as usize)
            .collect();
        let index = omega_squared_by_definition(&y, &bin);
        let leave_out: Vec<f64> = (0..20)
            .map(|g| {
                let keep = |i: &usize| i % 20 != g;
                let y: Vec<f64> = (0..n).filter(keep).map(|i| y[i]).collect();
                let bin: Vec<usize> = (0..n).filter(keep).map(|i| bin[i]).collect();
                omega_squared_by_definition(&y, &bin)
            })
            .collect();
        let centre = leave_out.iter().sum::<f64>() / 20.0;
        let variance = 19.0 / 20.0 * leave_out.iter().map(|t| (t - centre).powi(2)).sum::<f64>();
        let half = 1.959963984540054 * variance.sqrt();
        let f = first_order_index(&rank, &y).expect("an index");
        assert!((f.index - index).abs() < 1e-12, "n = {n}: {} vs {index}", f.index);
        let got_half = (f.hi - f.lo) / 2.0;
        assert!(
            (got_half - half).abs() < 1e-6 * half && half > 0.0,
            "n = {n}: half-width {got_half} vs {half}"
        );
        assert!(((f.hi + f.lo) / 2.0 - index).abs() < 1e-12, "centred on the index");
        // The inert input, through the same definition.
        let rank = ranks(&x[1]);
        let bin: Vec<usize> = rank
            .iter()
            .map(|r| ((r - 1.0) * bins as f64 / n as f64) as usize)
            .collect();
        let f = first_order_index(&rank, &y).expect("an index");
        let index = omega_squared_by_definition(&y, &bin);
        assert!((f.index - index).abs() < 1e-12, "n = {n}, x2: {} vs {index}", f.index);
    }
    // One value short of the minimum: no index.
    let x = uniform_columns(99, 1, 0.0, 1.0, 7);
    assert_eq!(first_order_index(&ranks(&x[0]), &x[0]), None);
}

/// An input of two values (a flag, or a law clamped at its bounds) puts
/// its tied mid-ranks into two of the ⌈√n⌉ bins and leaves the others
/// empty: the index is that of the two groups, by the definition above
/// (which counts only occupied bins). The index of an outcome does not
/// depend on its unit or origin: y and 10⁻⁶·y + 5 (a force in MN about an
/// offset) give the same index and interval; so does one of mean 0.
#[test]
fn first_order_index_of_a_tied_input_and_of_an_outcome_in_other_units() {
    use grindmc::stats::sensitivity::first_order_index;
    let n = 400;
    let x = uniform_columns(n, 2, 0.0, 1.0, 99);
    let flag: Vec<f64> = x[0].iter().map(|v| (*v < 0.3) as u8 as f64).collect();
    let y: Vec<f64> = (0..n).map(|i| 2.0 * flag[i] + x[1][i]).collect();
    let rank = ranks(&flag);
    let bins = 20;
    let bin: Vec<usize> = rank
        .iter()
        .map(|r| ((r - 1.0) * bins as f64 / n as f64) as usize)
        .collect();
    let occupied: std::collections::BTreeSet<usize> = bin.iter().copied().collect();
    assert_eq!(occupied.len(), 2, "{occupied:?}");
    let f = first_order_index(&rank, &y).expect("an index");
    let index = omega_squared_by_definition(&y, &bin);
    assert!((f.index - index).abs() < 1e-12, "{} vs {index}", f.index);
    assert!(f.index > 0.5 && f.lo < f.index && f.index < f.hi, "{f:?}");

    let rank = ranks(&x[1]);
    let f = first_order_index(&rank, &y).expect("an index");
    let small: Vec<f64> = y.iter().map(|v| 1e-6 * v + 5.0).collect();
    let g = first_order_index(&rank, &small).expect("an index in other units");
    let close = |a: f64, b: f64| (a - b).abs() < 1e-7 * a.abs().max(1e-3);
    assert!(
        close(f.index, g.index) && close(f.lo, g.lo) && close(f.hi, g.hi),
        "{f:?} vs {g:?}"
    );
    // An outcome whose mean is exactly 0 (values in ± pairs, summed in
    // order): the index of the definition all the same.
    let paired: Vec<f64> = (0..n).map(|i| if i % 2 == 0 { y[i] } else { -y[i - 1] }).collect();
    assert_eq!(paired.iter().sum::<f64>(), 0.0);
    let bin: Vec<usize> = rank
        .iter()
        .map(|r| ((r - 1.0) * bins as f64 / n as f64) as usize)
        .collect();
    let index = omega_squared_by_definition(&paired, &bin);
    let f = first_order_index(&rank, &paired).expect("an index of a zero-mean outcome");
    assert!((f.index - index).abs() < 1e-12, "zero mean: {} vs {index}", f.index);
}

/// Casting node k sits at the start of segment k (the end of segment
/// k − 1; node 0 at the path's start, the last at its end), at the sum of
/// the earlier segments' durations (segments.parquet's `duration`): that
/// place is in samples.parquet's field metadata (`location`), in
/// sensitivity.parquet's `input_location` (null for other inputs), under
/// the run's drivers and in the report, whose charts label a node by the
/// segments it bounds.
#[test]
fn every_casting_node_is_located_on_the_path() {
    use crate::common::{output_text, path_arg, read_batch, run_cli};
    use arrow_array::cast::AsArray;
    use arrow_array::types::Float64Type;
    use arrow_array::Array;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let study = study_path("kitchen-spout.toml");
    let o = run_cli(&["run", path_arg(&study), "--variants", "200", "--out", path_arg(&out)]);
    assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
    let segments = read_batch(&out.join("segments.parquet"));
    let names: Vec<String> = (0..segments.num_rows())
        .map(|r| {
            segments
                .column_by_name("segment_name")
                .unwrap()
                .as_string::<i32>()
                .value(r)
                .to_string()
        })
        .collect();
    let durations = segments
        .column_by_name("duration")
        .unwrap()
        .as_primitive::<Float64Type>()
        .clone();
    let last = names.len() - 1;
    let expected = |k: usize| {
        let t: f64 = (0..k).map(|j| durations.value(j)).fold(0.0, |a, d| a + d);
        let place = match k {
            0 => format!("start of '{}' (the path's start)", names[0]),
            k if k == names.len() => format!("end of '{}' (the path's end)", names[last]),
            k => format!("between '{}' and '{}'", names[k - 1], names[k]),
        };
        format!("{place}, t = {t:.3} s")
    };
    let samples = read_batch(&out.join("samples.parquet"));
    let mut located = 0;
    for field in samples.schema().fields() {
        let node = field
            .name()
            .strip_prefix("tolerances.casting.node[")
            .and_then(|r| r.strip_suffix(']'));
        let location = field.metadata().get("location");
        match node {
            Some(k) => {
                let k: usize = k.parse().unwrap();
                assert_eq!(location, Some(&expected(k)), "{}", field.name());
                located += 1;
            }
            None => assert_eq!(location, None, "{}", field.name()),
        }
    }
    assert_eq!(located, names.len() + 1, "one node per segment boundary");
    let sensitivity = read_batch(&out.join("sensitivity.parquet"));
    let inputs = sensitivity.column_by_name("input").unwrap().as_string::<i32>().clone();
    let places = sensitivity
        .column_by_name("input_location")
        .unwrap()
        .as_string::<i32>()
        .clone();
    for r in 0..sensitivity.num_rows() {
        let node = inputs
            .value(r)
            .strip_prefix("tolerances.casting.node[")
            .and_then(|r| r.strip_suffix(']'));
        match node {
            Some(k) => assert_eq!(places.value(r), expected(k.parse().unwrap())),
            None => assert!(places.is_null(r), "{}", inputs.value(r)),
        }
    }
    let text = output_text(&o);
    assert!(
        text.contains("where the casting nodes named above sit on the path:"),
        "{text}"
    );
    assert!(
        text.contains(&format!("tolerances.casting.node[1]: {}", expected(1))),
        "{text}"
    );
    let report = run_cli(&["report", path_arg(&out)]);
    assert_eq!(report.status.code(), Some(0), "{}", output_text(&report));
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("Where the casting nodes sit"));
    assert!(html.contains(&expected(names.len()).replace('\'', "&#39;")) || html.contains(&expected(names.len())));
    assert!(
        html.contains(&format!("node[1] {}/{}", names[0], names[1])),
        "a chart label names the segments"
    );
}
