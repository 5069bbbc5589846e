//! `time_step = "auto"` (docs/model.md §8): the step it chooses on both
//! faucet studies, the agreement of its statistics with a fine reference
//! run of the same variants, the pilot's error estimate against the true
//! error, and the study keys and command-line options that set it.

use grindmc::app::auto_step::{choose_time_step, errors_at_own_step, pilot_worst_case, step_accuracy, PilotPlan};
use grindmc::app::simulate;
use grindmc::engine::cpu::CpuEngine;
use grindmc::model::VariantOutcome;
use grindmc::stats::compare::quantile_interval;
use grindmc::stats::{quantile_sorted, SegmentStats, Z95};
use grindmc::study::{Design, StepRule, Study};

use crate::common::{fixed_step_study, load, output_text, read_batch, run_cli, study_path, FIXED_STEP_LINE};

/// The fine reference step, s: a quarter of the 1e-4 s the faucet studies had at a fixed step.
const FINE: f64 = 2.5e-5;

fn plan(study: &Study, variants: u64) -> PilotPlan {
    PilotPlan {
        seed: study.seed,
        run_variants: variants,
        design: Design::Mc,
    }
}

/// One segment's values of a metric over the variants that succeeded, ascending.
fn column(outcomes: &[VariantOutcome], j: usize, metric: fn(&grindmc::model::SegmentMetrics) -> f64) -> Vec<f64> {
    let mut v: Vec<f64> = outcomes
        .iter()
        .filter(|o| o.failure.is_none())
        .map(|o| metric(&o.segments[j]))
        .collect();
    v.sort_by(f64::total_cmp);
    v
}

/// Every statistic `auto` judges, at `got` against the reference `want`,
/// as (name, |difference|, the reference's 95 % half-width).
fn differences(
    got: &[SegmentStats],
    want: &[SegmentStats],
    want_outcomes: &[VariantOutcome],
) -> Vec<(String, f64, f64)> {
    let mut out = Vec::new();
    for (j, (g, w)) in got.iter().zip(want).enumerate() {
        let shares = [
            ("p_loss", g.p_loss, w.p_loss, w.p_loss_lo, w.p_loss_hi),
            ("p_over", g.p_over, w.p_over, w.p_over_lo, w.p_over_hi),
            ("p_under", g.p_under, w.p_under, w.p_under_lo, w.p_under_hi),
        ];
        for (name, a, b, lo, hi) in shares {
            if let (Some(a), Some(b), Some(lo), Some(hi)) = (a, b, lo, hi) {
                out.push((format!("{name} of segment {j}"), (a - b).abs(), 0.5 * (hi - lo)));
            }
        }
        let quantiles = [
            (
                "fn_min_p01",
                g.fn_min_p01,
                w.fn_min_p01,
                column(want_outcomes, j, |m| m.fn_min),
                0.01,
            ),
            (
                "fn_max_p99",
                g.fn_max_p99,
                w.fn_max_p99,
                column(want_outcomes, j, |m| m.fn_max),
                0.99,
            ),
        ];
        for (name, a, b, values, q) in quantiles {
            let (lo, _, hi) = quantile_interval(&values, q).unwrap();
            // 400 variants bound the 1 % and 99 % quantiles on both sides
            // (0.99⁴⁰⁰ = 0.018 ≤ 2.5 %); an open end would pass anything.
            assert!(lo.is_finite() && hi.is_finite(), "{name} of segment {j}: [{lo}, {hi}]");
            out.push((
                format!("{name} of segment {j}"),
                (a.unwrap() - b.unwrap()).abs(),
                0.5 * (hi - lo),
            ));
        }
        let n = (w.n_variants - w.n_failed) as f64;
        out.push((
            format!("fn_mean_mean of segment {j}"),
            (g.fn_mean_mean.unwrap() - w.fn_mean_mean.unwrap()).abs(),
            Z95 * w.fn_mean_sd.unwrap() / n.sqrt(),
        ));
    }
    out
}

/// Both faucet studies at 400 variants: `auto` takes at least twice the
/// fixed step of 1e-4 s they had before they moved to `auto`, and every statistic it judges lies within 0.2 of its
/// Monte Carlo half-width of a run of the same variants at 2.5e-5 s.
#[test]
fn both_faucet_studies_choose_at_least_twice_their_step_and_agree_with_a_fine_reference() {
    let variants = 400;
    let cpu = CpuEngine::default();
    for file in ["basin-mixer.toml", "kitchen-spout.toml"] {
        let study = load(file);
        assert!(
            matches!(study.solver.step_rule, StepRule::Auto { .. }),
            "{file}: the study is on time_step = \"auto\""
        );
        let auto = study.with_auto_time_step(None).unwrap();
        let (chosen, levels) = choose_time_step(&auto, &cpu, &plan(&study, variants)).unwrap();
        let dt = chosen.solver.time_step;
        assert!(dt >= 2.0 * 1e-4, "{file}: auto chose {dt:e} s");
        let StepRule::Auto {
            chosen: Some(record), ..
        } = &chosen.solver.step_rule
        else {
            panic!("{file}: the choice is recorded")
        };
        assert!(record.reached && record.levels.len() == levels.len());
        let fine = study.with_fixed_time_step(FINE).unwrap();
        let got = simulate(&chosen, &cpu, study.seed, variants, false).unwrap();
        let want = simulate(&fine, &cpu, study.seed, variants, false).unwrap();
        for (name, d, half) in differences(&got.stats, &want.stats, &want.outcomes) {
            assert!(
                d <= 0.2 * half,
                "{file}: {name} at {dt:e} s differs from {FINE:e} s by {d:.3e}, {:.2} of its half-width {half:.3e}",
                d / half
            );
        }
    }
}

/// The pilot's estimate against the true error, on the kitchen spout's
/// pilot variants at the top of its ladder (ωmax·Δt = 0.3, where the
/// errors are largest): for the force statistics, which converge smoothly,
/// the estimate (twice the difference between Δt and Δt/2) is at least the
/// true error (against 2.5e-5 s on the same variants) wherever that is
/// above 1e-2 N (measured: 1.4 to 2 times it, second-order convergence),
/// at least three quarters of it down to 1e-3 N, and at most four times it.
#[test]
fn the_pilots_error_estimate_is_at_least_the_true_error_of_the_force_statistics() {
    let study = load("kitchen-spout.toml");
    let cpu = CpuEngine::default();
    let plan = plan(&study, 10_000);
    let top = study.at_time_step(study.auto_ladder()[0]).unwrap();
    let level = errors_at_own_step(&top, &cpu, &plan).unwrap();
    // The same variants at the top step and at the fine reference.
    let samples = grindmc::app::sample_variants(&study, plan.seed, 0..plan.pilot_variants());
    let run = |s: &Study| -> Vec<VariantOutcome> {
        use grindmc::engine::{Control, Engine};
        cpu.integrate(s, &samples, Control::unattended()).unwrap()
    };
    let (coarse, fine) = (run(&top), run(&study.with_fixed_time_step(FINE).unwrap()));
    let mut compared = 0;
    for e in level.errors.iter().filter(|e| e.statistic.starts_with("fn_")) {
        let j = e.segment.unwrap();
        let truth = match e.statistic {
            "fn_mean_mean" => {
                let mean = |o: &[VariantOutcome]| column(o, j, |m| m.fn_mean).iter().sum::<f64>() / o.len() as f64;
                (mean(&coarse) - mean(&fine)).abs()
            }
            "fn_min_p01" => (quantile_sorted(&column(&coarse, j, |m| m.fn_min), 0.01).unwrap()
                - quantile_sorted(&column(&fine, j, |m| m.fn_min), 0.01).unwrap())
            .abs(),
            "fn_max_p99" => (quantile_sorted(&column(&coarse, j, |m| m.fn_max), 0.99).unwrap()
                - quantile_sorted(&column(&fine, j, |m| m.fn_max), 0.99).unwrap())
            .abs(),
            other => panic!("unexpected statistic {other}"),
        };
        // Below 1e-3 N the difference of two quantiles is the sampling of
        // the order statistics, not a convergent error.
        if truth < 1e-3 {
            continue;
        }
        compared += 1;
        // Above 1e-2 N the estimate is at least the true error; down to
        // 1e-3 N the quantiles' own sampling can move the difference by a
        // quarter of it.
        let floor = if truth >= 1e-2 { 1.0 } else { 0.75 };
        assert!(
            e.error >= floor * truth,
            "segment {j} {}: estimate {:.3e} below {floor} of the true error {truth:.3e}",
            e.statistic,
            e.error
        );
        assert!(
            e.error <= 4.0 * truth,
            "segment {j} {}: estimate {:.3e} far above the true error {truth:.3e}",
            e.statistic,
            e.error
        );
    }
    assert!(
        compared >= 5,
        "only {compared} force statistics with a resolvable error"
    );
}

#[test]
fn auto_and_accuracy_are_read_from_the_solver_table_and_checked() {
    let text = std::fs::read_to_string(fixed_step_study("basin-mixer.toml")).unwrap();
    let fixed = FIXED_STEP_LINE;
    assert!(text.contains(fixed));
    let with = |replacement: &str| {
        let edited = text.replacen(fixed, &format!("{replacement} #"), 1);
        Study::parse(std::path::Path::new("edited.toml"), &edited, "x".into())
    };
    let auto = with("time_step = \"auto\"\naccuracy = 0.05").unwrap();
    assert_eq!(
        auto.solver.step_rule,
        StepRule::Auto {
            accuracy: 0.05,
            chosen: None
        }
    );
    // Until a pilot chooses, the study sits at its ladder's top, which divides every segment.
    let ladder = auto.auto_ladder();
    assert_eq!(auto.solver.time_step, ladder[0]);
    for s in &auto.segments {
        assert!(((s.duration / ladder[0]) - s.steps as f64).abs() < 1e-9, "{}", s.name);
    }
    assert!(ladder.windows(2).all(|w| w[1] == 0.5 * w[0]));
    let default = with("time_step = \"auto\"").unwrap();
    assert!(matches!(default.solver.step_rule, StepRule::Auto { accuracy, .. } if accuracy == 0.1));
    // A cover so stiff that the coarsest stable step, over an hour-long
    // move, is more than 1e9 steps per variant: refused, not a panic.
    let stiff = text
        .replacen(fixed, "time_step = \"auto\" #", 1)
        .replacen(
            "kt = { dist = \"truncated_normal\", mean = 1.2e5, sd = 1.2e4, min = 0.85e5, max = 1.55e5 }",
            "kt = 1e12",
            1,
        )
        .replacen("duration = 0.25           # s", "duration = 3600.0", 1);
    let message = Study::parse(std::path::Path::new("stiff.toml"), &stiff, "x".into())
        .unwrap_err()
        .to_string();
    assert!(
        message.contains("solver.time_step") && message.contains("cannot choose a step"),
        "{message}"
    );
    for (bad, words) in [
        ("time_step = \"fast\"", vec!["solver.time_step", "\"fast\"", "\"auto\""]),
        (
            "time_step = 1.0e-4\naccuracy = 0.1",
            vec!["solver.accuracy", "only with time_step = \"auto\""],
        ),
        (
            "time_step = \"auto\"\naccuracy = 1.5",
            vec!["solver.accuracy", "1.5", "(0, 1]"],
        ),
        ("time_step = \"auto\"\naccuracy = 0", vec!["solver.accuracy", "(0, 1]"]),
    ] {
        let message = with(bad).unwrap_err().to_string();
        for w in words {
            assert!(message.contains(w), "{bad}: `{message}` lacks `{w}`");
        }
    }
}

#[test]
fn run_with_time_step_auto_records_the_choice_and_bad_options_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("auto");
    let study = study_path("basin-mixer.toml");
    let args = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = [
            "run",
            study.to_str().unwrap(),
            "--variants",
            "300",
            "--backend",
            "cpu",
            "--out",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        a.push(out.to_str().unwrap().to_string());
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let run = |extra: &[&str]| {
        let a = args(extra);
        run_cli(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let o = run(&["--time-step", "auto", "--accuracy", "0.2"]);
    assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
    let text = output_text(&o);
    assert!(text.contains("time step auto: "), "{text}");
    assert!(read_batch(&out.join("segments.parquet")).num_rows() > 0);
    let file = std::fs::File::open(out.join("segments.parquet")).unwrap();
    let reader = parquet::file::reader::SerializedFileReader::new(file).unwrap();
    let kv: std::collections::HashMap<String, String> = parquet::file::reader::FileReader::metadata(&reader)
        .file_metadata()
        .key_value_metadata()
        .unwrap()
        .iter()
        .map(|kv| (kv.key.clone(), kv.value.clone().unwrap_or_default()))
        .collect();
    assert_eq!(kv["grindmc.time_step_rule"], "auto");
    assert_eq!(kv["grindmc.time_step_accuracy"], "2e-1");
    assert_eq!(kv["grindmc.time_step_pilot_run_variants"], "300");
    let dt: f64 = kv["grindmc.time_step_s"].parse().unwrap();
    let top = load("basin-mixer.toml").auto_ladder()[0];
    let first_level: f64 = kv["grindmc.time_step_pilot_levels"]
        .split('\t')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(first_level, top, "the pilot starts at the ladder's top");
    assert!(dt >= 2e-4, "{dt}");
    for (extra, words) in [
        (vec!["--time-step", "0"], vec!["--time-step", "auto"]),
        (
            vec!["--time-step", "1e-4", "--accuracy", "0.1"],
            vec!["--accuracy applies only with --time-step auto"],
        ),
        (
            vec!["--time-step", "auto", "--accuracy", "2"],
            vec!["--accuracy", "(0, 1]"],
        ),
    ] {
        let o = run(&extra);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {}", output_text(&o));
        let text = output_text(&o);
        for w in words {
            assert!(text.contains(w), "{extra:?}: `{text}` lacks `{w}`");
        }
    }
    // `--accuracy` alone on a study at a fixed step: refused, naming the fix.
    let fixed = fixed_step_study("basin-mixer.toml");
    let o = run_cli(&[
        "run",
        fixed.to_str().unwrap(),
        "--variants",
        "300",
        "--accuracy",
        "0.1",
        "--backend",
        "cpu",
        "--out",
        dir.path().join("fixed").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", output_text(&o));
    let text = output_text(&o);
    for w in ["--accuracy applies only", "add --time-step auto"] {
        assert!(text.contains(w), "`{text}` lacks `{w}`");
    }
}

/// At accuracy 0.01 (the error a hundredth of the half-width) the basin
/// mixer's ladder top (ωmax·Δt ≈ 0.3), which meets 0.1 at 10 000
/// variants, no longer does and `auto` goes finer. Every level above the
/// chosen one was judged worse than the accuracy, the chosen one within
/// it: the choice is the coarsest such step of the recorded levels.
#[test]
fn a_strict_accuracy_goes_down_the_ladder_to_the_first_step_within_it() {
    let study = load("basin-mixer.toml");
    let cpu = CpuEngine::default();
    let auto = study.with_auto_time_step(Some(0.01)).unwrap();
    let top = auto.auto_ladder()[0];
    let (chosen, _) = choose_time_step(&auto, &cpu, &plan(&study, 10_000)).unwrap();
    let StepRule::Auto {
        accuracy,
        chosen: Some(record),
    } = &chosen.solver.step_rule
    else {
        panic!("the choice is recorded")
    };
    let dt = chosen.solver.time_step;
    assert!(dt < top, "auto stayed at the top {top:e} s at accuracy 0.01");
    assert!(record.reached, "a step of the ladder meets the accuracy");
    let at = record
        .levels
        .iter()
        .position(|l| l.time_step == dt)
        .expect("the chosen step is a judged level");
    for (k, level) in record.levels.iter().enumerate() {
        if k < at {
            assert!(
                level.worst_ratio > *accuracy,
                "level {k} ({:e} s) would have passed",
                level.time_step
            );
        }
    }
    assert!(record.levels[at].worst_ratio <= *accuracy, "{:?}", record.levels[at]);
    // Each level names its worst statistic and where it is.
    let names: Vec<String> = study.segments.iter().map(|s| format!(" of '{}'", s.name)).collect();
    for level in &record.levels {
        let (statistic, place) = level
            .worst
            .split_at(level.worst.find(" of ").expect("statistic of place"));
        assert!(
            statistic.starts_with("p_") || statistic.starts_with("fn_"),
            "{}",
            level.worst
        );
        assert!(
            names.iter().any(|n| n == place) || place == " of the part",
            "{}",
            level.worst
        );
    }
    // The pilot integrated its variants at the top step and at the half of
    // every judged level (each level's half is the next level's step), and
    // its bound said beforehand covers that.
    let steps: u64 = (0..=record.levels.len() as i32)
        .map(|k| auto.at_time_step(top / 2f64.powi(k)).unwrap().steps_per_variant())
        .sum();
    assert_eq!(record.pilot_variant_steps, record.pilot_variants * steps);
    let bound = pilot_worst_case(&auto, &plan(&study, 10_000));
    assert!(
        bound >= record.pilot_variant_steps as f64,
        "the pilot's bound {bound:e} below its {} variant-steps",
        record.pilot_variant_steps
    );
    // The bound is the pilot that judges every level of the ladder: the top
    // step and each step's half (to a step per integration, its rounding).
    let ladder = auto.auto_ladder();
    let every: u64 = std::iter::once(top)
        .chain(ladder.iter().map(|dt| dt / 2.0))
        .map(|dt| auto.at_time_step(dt).unwrap().steps_per_variant())
        .sum();
    let slack = record.pilot_variants as f64 * (ladder.len() + 1) as f64;
    let want = (record.pilot_variants * every) as f64;
    assert!(
        (bound - want).abs() <= slack,
        "the pilot's bound {bound:e}, every level {want:e}"
    );
}

/// `check --accuracy`'s measurement: the errors at the step `auto` chose
/// are the judged level of that step, within the accuracy.
#[test]
fn check_accuracy_reports_the_errors_at_the_chosen_step() {
    let study = load("basin-mixer.toml");
    let cpu = CpuEngine::default();
    let measured = step_accuracy(&study, &cpu, &plan(&study, 10_000), Some(0.01)).unwrap();
    let dt = measured.chosen.solver.time_step;
    let at = measured.at_chosen().expect("the chosen step was judged");
    assert_eq!(at.time_step, dt);
    assert!(at.worst_ratio() <= 0.01, "{}", at.worst_ratio());
    assert!(measured.own.is_none(), "a study on auto has no step of its own");
}
