//! `grindmc trace`: the time series of one variant agrees exactly with the
//! engine's metrics for that variant.

use std::process::Command;

use grindmc::app::sample_variants;
use grindmc::engine::cpu::{walk_variant, CpuEngine};
use grindmc::engine::{Control, Engine};
use grindmc::model;

use crate::common::{load, read_trace, study_path};

#[test]
fn trace_values_at_step_ends_match_the_engine_metrics_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let study = load("kitchen-spout.toml");
    let k = 5u64;
    let out = dir.path().join("trace.parquet");
    let o = Command::new(env!("CARGO_BIN_EXE_grindmc"))
        .args([
            "trace",
            study_path("kitchen-spout.toml").to_str().unwrap(),
            "--variant",
            &k.to_string(),
            // The step the loaded study integrates at (its `auto` ladder's top).
            "--time-step",
            &format!("{:e}", study.solver.time_step),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let samples = sample_variants(&study, study.seed, [k]);
    let engine = CpuEngine::default()
        .integrate(&study, &samples, Control::unattended())
        .unwrap();
    let metrics = &engine[0].segments;
    let per_segment: Vec<Vec<f64>> = read_trace(&out, study.segments.len())
        .into_iter()
        .map(|s| s.fn_)
        .collect();
    // Fn at each segment's start, from the walk's penetration there.
    let vm = study.variant_model(&samples[0].values);
    let mut starts = vec![None; study.segments.len()];
    walk_variant(&study, &vm, |s| {
        starts[s.segment].get_or_insert(model::normal_force(&vm.machine, s.p_start, s.p_dot_start));
    });
    let dt = study.solver.time_step;
    for (j, (values, m)) in per_segment.iter().zip(metrics).enumerate() {
        assert_eq!(
            values.len(),
            study.segments[j].steps,
            "segment {j}: one row per step end"
        );
        let f0 = starts[j].unwrap();
        let min = values.iter().copied().fold(f0, f64::min);
        let max = values.iter().copied().fold(f0, f64::max);
        let sum: f64 = values.iter().sum();
        let trapezoid = (sum + 0.5 * (f0 - values[values.len() - 1])) * dt;
        assert_eq!(min, m.fn_min, "segment {j}: fn_min");
        assert_eq!(max, m.fn_max, "segment {j}: fn_max");
        assert!(
            (trapezoid - m.impulse).abs() <= 1e-12 * trapezoid.abs(),
            "segment {j}: impulse"
        );
        if values.contains(&0.0) {
            assert!(m.lost, "segment {j}: a step end with Fn = 0 is a loss");
        }
    }
}

#[test]
fn nominal_trace_is_the_static_solution_without_excitation() {
    let study = load("validation/case3-static.toml");
    let vm = study.variant_model(&study.nominal_sample());
    let mut forces = Vec::new();
    assert!(walk_variant(&study, &vm, |s| forces.push(s.fn_)).is_none());
    assert_eq!(forces.len(), study.segments[0].steps);
    assert!(forces.iter().all(|f| (f - 19.1422).abs() < 1e-3), "{:?}", &forces[..3]);
}

#[test]
fn csv_trace_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("nominal.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_grindmc"))
        .args([
            "trace",
            study_path("validation/case3-static.toml").to_str().unwrap(),
            "--nominal",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    // Comment lines first: the study, the seed and what was traced.
    let comments: Vec<&str> = text.lines().take_while(|l| l.starts_with('#')).collect();
    for expected in [
        "# grindmc.study_name = case3-static",
        "# grindmc.trace = nominal",
        "# grindmc.time_step_s = 2e-5",
        "# units: t s, x1 m, x2 m, xs m, p m, p_dot m/s, fn N, ft N",
    ] {
        assert!(comments.contains(&expected), "{expected} not in {comments:?}");
    }
    assert!(
        comments.iter().any(|l| l.starts_with("# grindmc.seed = ")),
        "{comments:?}"
    );
    let mut lines = text.lines().skip(comments.len());
    // The Parquet file's column names (the same list builds both).
    let parquet_names: Vec<String> = grindmc::output::trace::trace_schema()
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect();
    assert_eq!(lines.next(), Some("t,segment,segment_name,x1,x2,xs,p,p_dot,fn,ft"));
    assert_eq!(parquet_names.join(","), "t,segment,segment_name,x1,x2,xs,p,p_dot,fn,ft");
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 25_000);
    assert!(rows.iter().all(|r| r[2] == "hold"), "{:?}", &rows[0]);
    let value = |r: &Vec<&str>, k: usize| -> f64 { r[k].parse().unwrap() };
    assert!(rows
        .iter()
        .all(|r| (value(r, 8) - 19.1422).abs() < 1e-3 && (value(r, 9) - 0.4 * value(r, 8)).abs() < 1e-12));
}
