//! Every per-variant metric of docs/model.md §9 recomputed from first
//! principles: from `grindmc trace` rows of sampled variants that lose
//! contact (both engines). Hand-built force sequences with known runs go
//! through the CPU engine's accumulator in its unit tests (src/engine/cpu.rs).
//!
//! The reference below reads only the trace's columns (`t`, `segment`,
//! `fn`, `ft`) and the study's Preston rate: `first_loss` is measured from
//! the path times of the rows (`t` of the first zero row minus the
//! segment's start, which is the first row's `t` minus one step), not from
//! the engine's step counter.

use std::path::Path;
use std::process::Command;

use grindmc::app::{sample_variants, simulate};
use grindmc::engine::cpu::CpuEngine;
use grindmc::engine::{Control, Engine};
use grindmc::model::SegmentMetrics;
use grindmc::study::Study;

use crate::common::{load, read_trace, study_path, SegmentTrace};
use crate::gpu_support;

/// The metrics of one segment from its step-end rows.
fn reference(s: &SegmentTrace, time_step: f64, removal_rate: Option<f64>) -> SegmentMetrics {
    let n = s.fn_.len() as f64;
    let zero: Vec<bool> = s.fn_.iter().map(|&f| f == 0.0).collect();
    let mut longest = 0usize;
    let mut run = 0usize;
    for &z in &zero {
        run = if z { run + 1 } else { 0 };
        longest = longest.max(run);
    }
    let segment_start = s.t[0] - time_step;
    let first_loss = zero.iter().position(|&z| z).map(|k| s.t[k] - segment_start);
    let sum: f64 = s.fn_.iter().sum();
    let sum_sq: f64 = s.fn_.iter().map(|f| f * f).sum();
    let impulse = sum * time_step;
    SegmentMetrics {
        lost: zero.iter().any(|&z| z),
        loss_time: zero.iter().filter(|&&z| z).count() as f64 * time_step,
        longest_loss: longest as f64 * time_step,
        first_loss,
        fn_min: s.fn_.iter().copied().fold(f64::INFINITY, f64::min),
        fn_max: s.fn_.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        fn_mean: sum / n,
        fn_rms: (sum_sq / n).sqrt(),
        ft_max: s.ft.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        impulse,
        removal: removal_rate.map(|r| r * impulse),
    }
}

/// Times equal up to the rounding of `k·Δt` against `t − t_start`.
fn same_time(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9
}

fn assert_cpu_matches(j: usize, got: &SegmentMetrics, want: &SegmentMetrics) {
    assert_eq!(got.lost, want.lost, "segment {j}: lost");
    assert_eq!(got.loss_time, want.loss_time, "segment {j}: loss_time");
    assert_eq!(got.longest_loss, want.longest_loss, "segment {j}: longest_loss");
    match (got.first_loss, want.first_loss) {
        (None, None) => {}
        (Some(a), Some(b)) => assert!(same_time(a, b), "segment {j}: first_loss {a} vs {b} from the trace"),
        (a, b) => panic!("segment {j}: first_loss {a:?} vs {b:?} from the trace"),
    }
    assert_eq!(got.fn_min, want.fn_min, "segment {j}: fn_min");
    assert_eq!(got.fn_max, want.fn_max, "segment {j}: fn_max");
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1e-300);
    assert!(
        close(got.fn_mean, want.fn_mean),
        "segment {j}: fn_mean {} vs {}",
        got.fn_mean,
        want.fn_mean
    );
    assert!(
        close(got.fn_rms, want.fn_rms),
        "segment {j}: fn_rms {} vs {}",
        got.fn_rms,
        want.fn_rms
    );
    assert!(
        close(got.ft_max, want.ft_max),
        "segment {j}: ft_max {} vs {}",
        got.ft_max,
        want.ft_max
    );
    assert!(close(got.impulse, want.impulse), "segment {j}: impulse");
    match (got.removal, want.removal) {
        (Some(a), Some(b)) => assert!(close(a, b), "segment {j}: removal {a} vs {b}"),
        (a, b) => assert_eq!(a.is_some(), b.is_some(), "segment {j}: removal"),
    }
}

/// Step ends where Fn switches between zero and positive.
fn transitions(s: &SegmentTrace) -> usize {
    s.fn_.windows(2).filter(|w| (w[0] == 0.0) != (w[1] == 0.0)).count()
}

/// The GPU's count metrics against the CPU trace. In f32 a step end next to
/// a switch between contact and loss can fall on the other side, so each
/// switch may move the counts by one step; a segment whose CPU forces come
/// within `margin` of zero without reaching it is not compared (f32 may
/// lose contact there). Everything else must agree.
fn assert_gpu_matches(j: usize, got: &SegmentMetrics, want: &SegmentMetrics, s: &SegmentTrace, dt: f64) {
    let margin = 1e-3 * want.fn_max.max(1.0);
    if s.fn_.iter().any(|&f| f > 0.0 && f < margin) {
        return;
    }
    let switches = transitions(s) as f64;
    let steps = |x: f64| (x / dt).round();
    assert_eq!(got.lost, want.lost, "GPU segment {j}: lost");
    let d_loss = (steps(got.loss_time) - steps(want.loss_time)).abs();
    assert!(
        d_loss <= switches,
        "GPU segment {j}: loss_time off by {d_loss} steps, {switches} switches"
    );
    let d_longest = (steps(got.longest_loss) - steps(want.longest_loss)).abs();
    assert!(
        d_longest <= 2.0,
        "GPU segment {j}: longest_loss off by {d_longest} steps"
    );
    match (got.first_loss, want.first_loss) {
        (None, None) => {}
        (Some(a), Some(b)) => {
            let d = (steps(a) - steps(b)).abs();
            assert!(d <= 1.0, "GPU segment {j}: first_loss off by {d} steps")
        }
        (a, b) => panic!("GPU segment {j}: first_loss {a:?} vs {b:?} from the trace"),
    }
}

fn trace_variant(study_file: &str, k: u64, out: &Path) {
    let o = Command::new(env!("CARGO_BIN_EXE_grindmc"))
        .arg("trace")
        .arg(study_path(study_file))
        .args(["--variant", &k.to_string(), "--out"])
        .arg(out)
        .output()
        .expect("run grindmc trace");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Variants (of the first `n`) that lose contact on some contact segment,
/// at most `count` of them.
fn losing_variants(study: &Study, n: u64, count: usize) -> Vec<u64> {
    let run = simulate(study, &CpuEngine::default(), study.seed, n, false).expect("CPU run");
    run.outcomes
        .iter()
        .filter(|o| {
            o.segments
                .iter()
                .zip(&study.segments)
                .any(|(m, s)| s.expect_contact && m.lost)
        })
        .map(|o| o.index)
        .take(count)
        .collect()
}

fn metrics_from_traces(study_file: &str) {
    let study = load(study_file);
    let dt = study.solver.time_step;
    let variants = losing_variants(&study, 48, 3);
    assert!(!variants.is_empty(), "{study_file}: some variant must lose contact");
    let samples = sample_variants(&study, study.seed, variants.clone());
    let cpu = CpuEngine::default()
        .integrate(&study, &samples, Control::unattended())
        .expect("CPU engine");
    let gpu = gpu_support::engine(study_file).map(|e| {
        e.integrate(&study, &samples, Control::unattended())
            .expect("GPU engine")
    });
    let dir = tempfile::tempdir().unwrap();
    for (i, &k) in variants.iter().enumerate() {
        let path = dir.path().join(format!("trace-{k}.parquet"));
        trace_variant(study_file, k, &path);
        let traces = read_trace(&path, study.segments.len());
        let removal_rate = study.machine(&samples[i].values).removal_rate;
        for (j, s) in traces.iter().enumerate() {
            let want = reference(s, dt, removal_rate);
            assert_cpu_matches(j, &cpu[i].segments[j], &want);
            if let Some(gpu) = &gpu {
                assert_gpu_matches(j, &gpu[i].segments[j], &want, s, dt);
            }
        }
    }
}

#[test]
fn every_metric_from_the_traces_of_losing_variants_of_the_kitchen_spout() {
    metrics_from_traces("kitchen-spout.toml");
}

#[test]
fn every_metric_from_the_traces_of_losing_variants_of_the_basin_mixer() {
    metrics_from_traces("basin-mixer.toml");
}
