//! The rare-event estimators on the engine (docs/model.md §15), against
//! known answers: the onset of contact loss under a uniform eccentricity
//! (§11 case 2), static forces linear in one Gaussian input (one
//! segment, and two failing for opposite signs of it), and the part's
//! union against plain Monte Carlo.

use std::f64::consts::TAU;

use grindmc::app::rare::{run_rare, RareOptions, RareReport};
use grindmc::app::simulate;
use grindmc::engine::cpu::CpuEngine;
use grindmc::engine::{Control, Engine};
use grindmc::model::linearise;
use grindmc::output::description::VariantRows;
use grindmc::sampling::sample_variant;
use grindmc::stats::rare::{RareEstimate, Status};
use grindmc::study::{normal_cdf, normal_quantile, Estimator, Study};

use crate::common::study_path;

fn parse(text: &str) -> Study {
    Study::parse(&study_path("validation/case2-onset.toml"), text, "edited".into()).expect("test study is valid")
}

/// The onset study of §11 case 2 with the eccentricity uniform on
/// `[0, e_max]`, a warm-up of 2 s and a segment of 0.1 s (four wheel
/// revolutions).
fn onset_study(e_max: f64) -> Study {
    let text = std::fs::read_to_string(study_path("validation/case2-onset.toml")).expect("study file readable");
    let text = text
        .replace(
            "eccentricity = { dist = \"uniform\", min = 0.0, max = 1.5e-4 }",
            &format!("eccentricity = {{ dist = \"uniform\", min = 0.0, max = {e_max:e} }}"),
        )
        .replace("warmup = 3.0", "warmup = 2.0")
        .replace("duration = 0.5", "duration = 0.1");
    parse(&text)
}

/// The engine's own onset eccentricity at each phase: the smallest e that
/// loses contact, by bisection to 1e-17 m. It varies with the phase (the
/// start transient and where the step ends fall on the force's peak).
fn engine_onset(phases: &[f64]) -> Vec<f64> {
    let study = onset_study(1.5e-4);
    let column = |key: &str| study.inputs.iter().position(|i| i.key == key).expect("sampled input");
    let (e, phase) = (column("machine.eccentricity"), column("machine.eccentricity_phase"));
    let (mut lo, mut hi) = (vec![70e-6; phases.len()], vec![85e-6; phases.len()]);
    for _ in 0..40 {
        let samples: Vec<_> = phases
            .iter()
            .enumerate()
            .map(|(k, &ph)| {
                let mut s = sample_variant(&study, 1, k as u64);
                s.values[e] = 0.5 * (lo[k] + hi[k]);
                s.values[phase] = ph;
                s
            })
            .collect();
        let outcomes = CpuEngine::default()
            .integrate(&study, &samples, Control::unattended())
            .expect("CPU run");
        for (k, o) in outcomes.iter().enumerate() {
            let mid = 0.5 * (lo[k] + hi[k]);
            if o.segments[0].lost {
                hi[k] = mid;
            } else {
                lo[k] = mid;
            }
        }
    }
    hi
}

/// p_loss = (1/2π)∫ (e_max − e_crit(φ))⁺ dφ / e_max for e uniform on
/// [0, e_max] and the phase uniform: the trapezoidal rule over `onsets` at
/// equally spaced phases (docs/model.md §11 case 2, with the engine's onset).
fn onset_probability(onsets: &[f64], e_max: f64) -> f64 {
    onsets.iter().map(|&c| (e_max - c).max(0.0)).sum::<f64>() / onsets.len() as f64 / e_max
}

fn rare(study: &Study, estimator: Estimator, variants: u64) -> RareReport {
    let opts = RareOptions {
        estimator,
        seed: 11,
        variants,
        rel_error: None,
        until_decided: false,
        keep: VariantRows::None,
    };
    run_rare(study, &CpuEngine::default(), &opts).expect("rare-event run")
}

/// Resolved, and the 99.9 % interval (z = 3.29 on the estimator's own
/// standard error, normal or log-normal as the estimator's interval is)
/// meets `[lo, hi]`, the known answer with its own uncertainty.
fn assert_consistent(e: &RareEstimate, lo: f64, hi: f64, what: &str) {
    assert_eq!(e.status, Status::Resolved, "{what}: {e:?}");
    let z = 3.290_527;
    let log_normal = e.lo > 0.0 && ((e.hi / e.p).ln() - (e.p / e.lo).ln()).abs() < 1e-9;
    let (a, b) = if log_normal {
        let s = z * (1.0 + e.cov * e.cov).ln().sqrt();
        (e.p * (-s).exp(), e.p * s.exp())
    } else {
        (e.p - z * e.cov * e.p, e.p + z * e.cov * e.p)
    };
    assert!(
        a <= hi && lo <= b,
        "{what}: [{lo:e}, {hi:e}] outside the 99.9 % interval [{a:e}, {b:e}] of {e:?}"
    );
}

/// §11 case 2 at p = 1e-4, 1e-6 and 1e-8: e_max = ē/(1 − p) for the
/// engine's mean onset ē, and the known answer by the trapezoidal rule over
/// 64 phases (its error taken as its difference from 32 phases). Importance
/// sampling at every level; subset simulation at 1e-6.
#[test]
fn both_estimators_find_the_onset_probability_down_to_1e_8() {
    let phases: Vec<f64> = (0..64).map(|k| k as f64 * TAU / 64.0).collect();
    let onsets = engine_onset(&phases);
    let mean = onsets.iter().sum::<f64>() / onsets.len() as f64;
    assert!(
        (mean - 77.064e-6).abs() < 0.01e-6,
        "the engine's onset {mean:e} is §11's 77.064 µm"
    );
    for (p, estimators, variants) in [
        (1e-4, vec![Estimator::Importance], 8000),
        (1e-6, vec![Estimator::Importance, Estimator::Subset], 8000),
        (1e-8, vec![Estimator::Importance], 12_000),
    ] {
        let e_max = mean / (1.0 - p);
        let fine = onset_probability(&onsets, e_max);
        let coarse = onset_probability(&onsets.iter().step_by(2).copied().collect::<Vec<_>>(), e_max);
        let err = (fine - coarse).abs() + 1e-3 * fine;
        let study = onset_study(e_max);
        for estimator in estimators {
            let report = rare(&study, estimator, variants);
            let e = report.estimate(Some(0), "p_loss").expect("p_loss estimated");
            assert_consistent(e, fine - err, fine + err, &format!("{} at p = {p:e}", estimator.name()));
            assert!(report.evaluations <= variants, "{} variants", report.evaluations);
        }
    }
}

/// A static segment (docs/model.md §12's worked example, no excitation)
/// whose infeed is shifted by the part's placement c ~ N(0, sd): the force
/// is K·(δ + c) with K the §12 static force over δ (the model's statics,
/// not the engine), so p_under = Φ((L/K − δ)/sd) and p_over =
/// Φ(−(U/K − δ)/sd) in closed form. One segment with an under-force limit
/// at β = 4.75 (p = 1e-6); two with opposite limits at 1e-5 each for the
/// part's union.
fn static_study(segments: &[(f64, Option<f64>, Option<f64>)], sd: f64) -> Study {
    static_study_with(segments, sd, "")
}

/// [`static_study`] with `extra` TOML (a `[targets]` table) added: §11
/// case 3's study file up to its segments, at a step of 1e-4 s (the force
/// is static), then the placement and the segments.
fn static_study_with(segments: &[(f64, Option<f64>, Option<f64>)], sd: f64, extra: &str) -> Study {
    let case3 = std::fs::read_to_string(study_path("validation/case3-static.toml")).expect("study file readable");
    let head = case3
        .split("[[path.segment]]")
        .next()
        .expect("text before the segments");
    assert!(head.contains("time_step = 2.0e-5"), "case 3's time step changed");
    let mut text = head.replace("time_step = 2.0e-5", "time_step = 1.0e-4");
    text += &format!("\n[tolerances]\nplacement = {{ dist = \"normal\", mean = 0.0, sd = {sd:e} }}\n");
    for (k, (delta, min, max)) in segments.iter().enumerate() {
        text += &format!(
            "\n[[path.segment]]\nname = \"hold-{k}\"\nduration = 0.01\ndelta_start = {delta:e}\ndelta_end = {delta:e}\n"
        );
        if let Some(l) = min {
            text += &format!("fn_min_limit = {l}\n");
        }
        if let Some(u) = max {
            text += &format!("fn_max_limit = {u}\n");
        }
    }
    text += extra;
    parse(&text)
}

/// K: the static force per metre of infeed from the model's statics.
fn static_stiffness(study: &Study) -> f64 {
    let nominal = study.nominal_sample();
    let machine = study.machine(&nominal);
    let robot = study.robot(0, &nominal);
    let geo = study.geometry(0, &nominal);
    linearise(&machine, &robot, &geo, 3.0e-4).fn_static / 3.0e-4
}

#[test]
fn both_estimators_find_a_static_under_force_share_in_closed_form() {
    let (delta, sd, beta) = (3.0e-4, 2.0e-5, 4.753_424_308_822_899);
    let probe = static_study(&[(delta, None, None)], sd);
    let k = static_stiffness(&probe);
    let limit = k * (delta - beta * sd);
    let study = static_study(&[(delta, Some(limit), None)], sd);
    let p = normal_cdf(-beta);
    assert!((p - 1e-6).abs() < 1e-12);
    for estimator in [Estimator::Importance, Estimator::Subset] {
        let report = rare(&study, estimator, 10_000);
        let e = report.estimate(Some(0), "p_under").expect("p_under estimated");
        assert_consistent(e, p, p, &format!("{} p_under", estimator.name()));
        let scrap = report.estimate(None, "p_scrap").expect("p_scrap estimated");
        assert_consistent(scrap, p, p, &format!("{} p_scrap", estimator.name()));
    }
}

/// Two segments failing for opposite signs of the placement: over-force in
/// the first when c > β·sd, under-force in the second when c < −β·sd. The
/// part's scrap share is 2Φ(−β); each segment's is Φ(−β). Importance
/// sampling (a component per region) resolves all three; subset
/// simulation, driven by the union, resolves the union, and a segment's
/// share (its chains stay on one side) either agrees or is flagged
/// untrusted. The design point of each region lies on its own side, at
/// distance β, carried wholly by the placement (importance factor 1).
#[test]
fn two_regions_of_opposite_sign_make_the_part_share_and_have_their_design_points() {
    let (delta, sd, beta) = (3.0e-4, 2.0e-5, 4.264_890_793_922_825);
    let k = static_stiffness(&static_study(&[(delta, None, None)], sd));
    let over = k * (delta + beta * sd);
    let under = k * (delta - beta * sd);
    let study = static_study(&[(delta, None, Some(over)), (delta, Some(under), None)], sd);
    let p = normal_cdf(-beta);
    assert!((p - 1e-5).abs() < 1e-11);
    for estimator in [Estimator::Importance, Estimator::Subset] {
        let report = rare(&study, estimator, 20_000);
        let name = estimator.name();
        for (segment, share) in [(0, "p_over"), (1, "p_under")] {
            let e = report.estimate(Some(segment), share).expect("segment share");
            if estimator == Estimator::Importance || e.status == Status::Resolved {
                assert_consistent(e, p, p, &format!("{name} {share}"));
            }
        }
        let scrap = report.estimate(None, "p_scrap").expect("p_scrap");
        assert_consistent(scrap, 2.0 * p, 2.0 * p, &format!("{name} p_scrap"));
        let force_regions = report.design_points.iter().filter(|d| {
            matches!(
                (d.region.segment, d.region.share),
                (0, grindmc::app::rare::Share::Over) | (1, grindmc::app::rare::Share::Under)
            )
        });
        let mut seen = 0;
        for d in force_regions {
            seen += 1;
            let placement = study
                .inputs
                .iter()
                .position(|i| i.key == "tolerances.placement")
                .expect("sampled");
            let side = if d.region.segment == 0 { 1.0 } else { -1.0 };
            assert!(
                d.normals[placement] * side > 0.0,
                "{name}: design point on the wrong side: {d:?}"
            );
            assert!((d.beta - beta).abs() < 0.3, "{name}: β {} vs {beta}", d.beta);
            assert!(d.importance()[placement] > 0.5, "{name}: {d:?}");
        }
        assert_eq!(seen, 2, "{name}: both force regions have a design point");
    }
}

/// The part's union at p ≈ 2e-3 (where plain Monte Carlo resolves it):
/// importance sampling and subset simulation agree with plain Monte Carlo
/// on 1e6 variants, the two 95 % intervals overlapping, and both contain
/// the closed form 2Φ(−β).
#[test]
fn the_part_share_agrees_with_plain_monte_carlo_on_a_million_variants() {
    let (delta, sd, beta) = (3.0e-4, 2.0e-5, 3.090_232_306_167_813);
    let k = static_stiffness(&static_study(&[(delta, None, None)], sd));
    let study = static_study(
        &[
            (delta, None, Some(k * (delta + beta * sd))),
            (delta, Some(k * (delta - beta * sd)), None),
        ],
        sd,
    );
    let mc = simulate(&study, &CpuEngine::default(), 5, 1_000_000, false).expect("MC run");
    let (mc_lo, mc_hi) = (
        mc.part.p_scrap_lo.expect("MC interval"),
        mc.part.p_scrap_hi.expect("MC interval"),
    );
    let exact = 2.0 * normal_cdf(-beta);
    assert!(
        mc_lo <= exact && exact <= mc_hi,
        "MC [{mc_lo:e}, {mc_hi:e}] vs {exact:e}"
    );
    for estimator in [Estimator::Importance, Estimator::Subset] {
        let report = rare(&study, estimator, 10_000);
        let scrap = report.estimate(None, "p_scrap").expect("p_scrap");
        assert!(
            scrap.lo <= mc_hi && mc_lo <= scrap.hi,
            "{}: [{:e}, {:e}] vs MC [{mc_lo:e}, {mc_hi:e}]",
            estimator.name(),
            scrap.lo,
            scrap.hi
        );
        assert_consistent(scrap, exact, exact, estimator.name());
    }
}

/// `grindmc run --estimator …` on case 5 (p_under = 1 ppm in closed form):
/// both estimators write `estimates.parquet` whose p_under interval holds
/// it, `design_points.parquet` with the placement carrying the failure,
/// a manifest that verifies, and exit 0 (the 10 ppm target passes);
/// `report` draws the folder.
#[test]
fn the_command_line_writes_estimates_that_hold_the_closed_form() {
    use arrow_array::{Array, Float64Array, StringArray};
    let exact = normal_cdf((13.0761 / (19.1422 / 3.0e-4) - 3.0e-4) / 2.0e-5);
    for estimator in ["importance", "subset"] {
        let dir = tempfile::tempdir().expect("temp dir");
        let out = dir.path().join("r");
        let o = crate::common::run_cli(&[
            "run",
            crate::common::path_arg(&study_path("validation/case5-rare-static.toml")),
            "--estimator",
            estimator,
            "--out",
            crate::common::path_arg(&out),
        ]);
        let text = crate::common::output_text(&o);
        assert_eq!(o.status.code(), Some(0), "{estimator}: {text}");
        assert!(text.contains("pass      hold p_under"), "{text}");
        let batch = crate::common::read_batch(&out.join("estimates.parquet"));
        let col = |name: &str| {
            batch
                .column_by_name(name)
                .unwrap_or_else(|| panic!("column {name}"))
                .clone()
        };
        let share = col("share");
        let share = share.as_any().downcast_ref::<StringArray>().expect("strings");
        let row = (0..batch.num_rows())
            .find(|&i| share.value(i) == "p_under")
            .expect("a p_under row");
        let f = |name: &str| {
            col(name)
                .as_any()
                .downcast_ref::<Float64Array>()
                .expect("f64")
                .value(row)
        };
        assert!(
            f("ci_lo") <= exact && exact <= f("ci_hi"),
            "{estimator}: {exact:e} outside [{}, {}]",
            f("ci_lo"),
            f("ci_hi")
        );
        let status = col("status");
        let status = status.as_any().downcast_ref::<StringArray>().expect("strings");
        assert_eq!(status.value(row), "resolved");
        let points = crate::common::read_batch(&out.join("design_points.parquet"));
        assert!(points.num_rows() >= 1);
        assert_force_tails_hold_the_closed_form(&out.join("force_tails.parquet"), estimator);
        grindmc::output::checksums::verify_results(
            &out,
            &["estimates.parquet", "design_points.parquet", "force_tails.parquet"],
        )
        .expect("the manifest verifies");
        assert_the_report_shows_the_run(&out, &text, estimator);
    }
}

/// The report of a rare-event folder: the verdict the run printed, the
/// p_under cell exactly as the run's table printed it (read back from
/// estimates.parquet), the estimator, the design point's input and (for
/// importance sampling) the far-tail quantiles; an altered estimates file
/// is refused by the manifest.
fn assert_the_report_shows_the_run(out: &std::path::Path, run_text: &str, estimator: &str) {
    let o = crate::common::run_cli(&["report", crate::common::path_arg(out)]);
    let text = crate::common::output_text(&o);
    assert_eq!(o.status.code(), Some(0), "{text}");
    let page = std::fs::read_to_string(out.join("report.html")).expect("report.html");
    let cell = run_text
        .lines()
        .find(|l| l.starts_with("hold "))
        .and_then(|l| l.split("  ").map(str::trim).filter(|c| !c.is_empty()).last())
        .expect("the run's row of hold");
    assert!(cell.contains("ppm ["), "{cell}");
    assert!(
        page.contains(cell),
        "{estimator}: the page lacks the run's p_under cell {cell}"
    );
    assert!(page.contains("program meets all 1 targets"), "{estimator}");
    assert!(page.contains(&format!("Shares estimated by {estimator}")));
    assert!(
        page.contains("tolerances.placement 100 %"),
        "{estimator}: the design point"
    );
    assert_eq!(page.contains("fn_min_p0001"), estimator == "importance");
    let estimates = out.join("estimates.parquet");
    let mut bytes = std::fs::read(&estimates).expect("estimates");
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x55;
    std::fs::write(&estimates, bytes).expect("altered");
    let o = crate::common::run_cli(&["report", crate::common::path_arg(out)]);
    let text = crate::common::output_text(&o);
    assert_eq!(o.status.code(), Some(2), "{text}");
    assert!(text.contains("estimates.parquet"), "{text}");
}

/// Case 5's fn_min is K·(δ + c) with c ~ N(0, sd²), so its lower
/// p-quantile is K·(δ + sd·Φ⁻¹(p)) (K = 19.1422 N / δ, δ = 0.3 mm, sd =
/// 20 µm): importance sampling's intervals of fn_min_p01, fn_min_p0001
/// and fn_min_p000001 hold it, every one resolved; subset simulation
/// writes the file without rows (it estimates shares only).
fn assert_force_tails_hold_the_closed_form(file: &std::path::Path, estimator: &str) {
    use arrow_array::{Float64Array, StringArray};
    let batch = crate::common::read_batch(file);
    if estimator == "subset" {
        assert_eq!(batch.num_rows(), 0);
        return;
    }
    let strings = |name: &str| crate::common::typed_column::<StringArray>(&batch, name);
    let numbers = |name: &str| crate::common::typed_column::<Float64Array>(&batch, name);
    let (quantile, status) = (strings("quantile"), strings("status"));
    let (level, lo, hi) = (numbers("level"), numbers("ci_lo"), numbers("ci_hi"));
    let (delta, sd) = (3.0e-4, 2.0e-5);
    let k = 19.1422 / delta;
    let mut names = Vec::new();
    for i in 0..batch.num_rows() {
        let exact = k * (delta + sd * normal_quantile(level.value(i)));
        assert_eq!(status.value(i), "resolved", "{}", quantile.value(i));
        assert!(
            lo.value(i) <= exact && exact <= hi.value(i),
            "{}: {exact} outside [{}, {}]",
            quantile.value(i),
            lo.value(i),
            hi.value(i)
        );
        names.push(quantile.value(i).to_string());
    }
    assert_eq!(names, ["fn_min_p01", "fn_min_p0001", "fn_min_p000001"]);
}

/// The per-variant files of an importance-sampled run hold its estimate:
/// p_under recomputed from `samples.parquet` (each estimate draw's
/// log_weight) and `variants.parquet` (its fn_min against the limit) as
/// Σ exp(log_weight)·1{fn_min < limit} over the estimate draws, divided by
/// their number, is estimates.parquet's share; the stage rows carry no
/// weight. `--keep flagged` keeps only the failing variants' rows (and
/// still every sample), `--keep none` none.
#[test]
fn the_per_variant_files_reproduce_the_weighted_estimate() {
    use arrow_array::{Array, Float64Array, StringArray, UInt64Array};
    let limit = 13.0761;
    let study = study_path("validation/case5-rare-static.toml");
    let dir = tempfile::tempdir().expect("temp dir");
    let mut rows_kept = Vec::new();
    for keep in ["all", "flagged", "none"] {
        let out = dir.path().join(keep);
        let o = crate::common::run_cli(&[
            "run",
            crate::common::path_arg(&study),
            "--estimator",
            "importance",
            "--keep",
            keep,
            "--out",
            crate::common::path_arg(&out),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", crate::common::output_text(&o));
        let samples = crate::common::read_batch(&out.join("samples.parquet"));
        let column = |b: &arrow_array::RecordBatch, name: &str| b.column_by_name(name).expect(name).clone();
        let phase = column(&samples, "phase");
        let phase = phase.as_any().downcast_ref::<StringArray>().expect("phase");
        let log_weight = column(&samples, "log_weight");
        let log_weight = log_weight.as_any().downcast_ref::<Float64Array>().expect("log_weight");
        let variants = crate::common::read_batch(&out.join("variants.parquet"));
        rows_kept.push(variants.num_rows());
        let index = column(&variants, "variant");
        let index = index.as_any().downcast_ref::<UInt64Array>().expect("variant");
        let fn_min = column(&variants, "fn_min");
        let fn_min = fn_min.as_any().downcast_ref::<Float64Array>().expect("fn_min");
        let failing: std::collections::HashSet<u64> = (0..variants.num_rows())
            .filter(|&i| fn_min.is_valid(i) && fn_min.value(i) < limit)
            .map(|i| index.value(i))
            .collect();
        let (mut sum, mut draws) = (0.0, 0usize);
        for i in 0..samples.num_rows() {
            match phase.value(i) {
                "estimate" => {
                    draws += 1;
                    if failing.contains(&(i as u64)) {
                        sum += log_weight.value(i).exp();
                    }
                }
                "stage" => assert!(log_weight.is_null(i)),
                other => panic!("phase {other}"),
            }
        }
        assert!(draws > 0 && draws < samples.num_rows());
        let estimates = crate::common::read_batch(&out.join("estimates.parquet"));
        let share = column(&estimates, "share");
        let share = share.as_any().downcast_ref::<StringArray>().expect("share");
        let row = (0..estimates.num_rows())
            .find(|&i| share.value(i) == "p_under")
            .expect("p_under");
        let p = column(&estimates, "estimate");
        let p = p.as_any().downcast_ref::<Float64Array>().expect("estimate").value(row);
        match keep {
            "none" => assert!(failing.is_empty()),
            _ => assert!(
                (sum / draws as f64 - p).abs() <= 1e-12 * p,
                "{keep}: {} from the files vs {p}",
                sum / draws as f64
            ),
        }
    }
    assert_eq!(rows_kept[2], 0, "--keep none");
    assert!(0 < rows_kept[1] && rows_kept[1] < rows_kept[0], "{rows_kept:?}");
}

/// What a rare-event run has no use for is refused with what to do
/// instead, before any work; `--rel-error` without an estimator names the
/// plain Monte Carlo stop rules.
#[test]
fn options_of_the_durable_batches_are_refused_with_what_to_do_instead() {
    let study = study_path("validation/case5-rare-static.toml");
    let study = crate::common::path_arg(&study);
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("never");
    let out_arg = crate::common::path_arg(&out);
    for (args, says) in [
        (vec!["--shard", "0/2"], "--shard"),
        (vec!["--target-ci", "0.01"], "--rel-error"),
        (vec!["--sampling", "sobol"], "sampling design"),
        (
            vec!["--estimator", "subset", "--until-decided"],
            "--estimator importance",
        ),
    ] {
        let mut all = vec!["run", study, "--out", out_arg];
        all.extend(&args);
        let o = crate::common::run_cli(&all);
        let text = crate::common::output_text(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {text}");
        assert!(text.contains(says), "{args:?}: {text}");
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
    let o = crate::common::run_cli(&[
        "run",
        study,
        "--estimator",
        "mc",
        "--rel-error",
        "0.1",
        "--out",
        out_arg,
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(crate::common::output_text(&o).contains("--target-ci"));
}

/// The stop rules with importance sampling on the two-region study, the
/// first segment's p_over = Φ(−β) = 1e-5 targeted: `--rel-error 0.1`
/// stops before the budget with that share resolved within 10 % (and
/// consistent with the closed form); `--until-decided` against a 1e-4
/// target stops early with the target passed, against a 1e-5·(1 ± 0) one
/// (the share itself) it never decides and uses the whole budget.
#[test]
fn the_stop_rules_stop_importance_sampling_when_the_named_share_is_known() {
    let (delta, sd, beta) = (3.0e-4, 2.0e-5, 4.264_890_793_922_825);
    let k = static_stiffness(&static_study(&[(delta, None, None)], sd));
    let p = normal_cdf(-beta);
    let segments = [
        (delta, None, Some(k * (delta + beta * sd))),
        (delta, Some(k * (delta - beta * sd)), None),
    ];
    let run = |target: f64, rel_error: Option<f64>, until_decided: bool| {
        let study = static_study_with(&segments, sd, &format!("\n[targets]\nsegment_p_over = {target:e}\n"));
        let opts = RareOptions {
            estimator: Estimator::Importance,
            seed: 2,
            variants: 100_000,
            rel_error,
            until_decided,
            keep: VariantRows::None,
        };
        let report = run_rare(&study, &CpuEngine::default(), &opts).expect("rare-event run");
        let e = report.estimate(Some(0), "p_over").expect("p_over").clone();
        (report.evaluations, e)
    };
    let (used, e) = run(1e-4, Some(0.1), false);
    assert!(used < 100_000, "--rel-error used the whole budget: {e:?}");
    assert!(e.meets(0.1), "{e:?}");
    assert_consistent(&e, p, p, "--rel-error");

    let (used, e) = run(1e-4, None, true);
    assert!(used < 100_000, "--until-decided used the whole budget: {e:?}");
    assert_eq!(
        grindmc::app::rare::verdict(&e, Some(1e-4)),
        Some(grindmc::stats::verdict::Verdict::Pass)
    );

    let (used, _) = run(p, None, true);
    assert_eq!(used, 100_000, "a share on its target is never decided");
}

/// `sweep --estimator importance` over case 5's fn_min_limit: at each
/// limit L, p_under = Φ((L/K − δ)/sd) in closed form (K = 19.1422 N / δ),
/// 9.7e-8, 2.0e-6 and 2.8e-5 at 12.5, 13.25 and 14 N; each point's
/// interval in sweep.parquet holds it, the 10 ppm target passes at the
/// first two points and fails at the third (plain Monte Carlo's 10 000
/// variants per point, with no failing variant, decide none of them), and
/// every row names its estimator.
#[test]
fn a_sweep_with_importance_sampling_decides_a_ppm_window() {
    use arrow_array::{Array, Float64Array, StringArray, UInt32Array};
    let (delta, sd) = (3.0e-4, 2.0e-5);
    let k = 19.1422 / delta;
    let study = study_path("validation/case5-rare-static.toml");
    let dir = tempfile::tempdir().expect("temp dir");
    let sweep = |estimator: &str| {
        let out = dir.path().join(estimator);
        let o = crate::common::run_cli(&[
            "sweep",
            crate::common::path_arg(&study),
            "--param",
            "path.fn_min_limit=12.5:14:3",
            "--variants",
            "10000",
            "--estimator",
            estimator,
            "--out",
            crate::common::path_arg(&out),
        ]);
        let text = crate::common::output_text(&o);
        assert_eq!(o.status.code(), Some(0), "{estimator}: {text}");
        crate::common::read_batch(&out.join("sweep.parquet"))
    };
    let batch = sweep("importance");
    let f = |name: &str| crate::common::typed_column::<Float64Array>(&batch, name);
    let s = |name: &str| crate::common::typed_column::<StringArray>(&batch, name);
    let point = batch
        .column_by_name("point")
        .expect("point")
        .as_any()
        .downcast_ref::<UInt32Array>()
        .expect("u32")
        .clone();
    let (limit, lo, hi) = (f("path.fn_min_limit"), f("p_under_lo"), f("p_under_hi"));
    let (verdict, estimator) = (s("verdict_p_under"), s("estimator"));
    let mut verdicts = Vec::new();
    for r in 0..batch.num_rows() {
        let exact = normal_cdf((limit.value(r) / k - delta) / sd);
        assert!(
            lo.value(r) <= exact && exact <= hi.value(r),
            "point {}: {exact:e} outside [{:e}, {:e}]",
            point.value(r),
            lo.value(r),
            hi.value(r)
        );
        assert_eq!(estimator.value(r), "importance");
        verdicts.push(verdict.value(r).to_string());
    }
    assert_eq!(verdicts, ["pass", "pass", "fail"]);
    let plain = sweep("mc");
    let verdict = plain
        .column_by_name("verdict_p_under")
        .expect("verdicts")
        .as_any()
        .downcast_ref::<StringArray>()
        .expect("strings")
        .clone();
    let plain_verdicts: Vec<&str> = (0..plain.num_rows()).map(|r| verdict.value(r)).collect();
    assert_eq!(plain_verdicts, ["undecided", "undecided", "undecided"]);
}
