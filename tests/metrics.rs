//! Every per-variant metric of docs/model.md §9 recomputed from first
//! principles: from `grindmc trace` rows of sampled variants that lose
//! contact (both engines). Hand-built sequences with known runs go through
//! the CPU engine's accumulator in its unit tests (src/engine/cpu.rs) and
//! the loss measure's own (src/model/loss.rs).
//!
//! The reference below reads the trace's columns (`t`, `segment`, `p`,
//! `p_dot`, `fn`, `ft`) and the variant's contact law. The force metrics
//! take the extremes over the segment's start and step ends and the time
//! integrals by the trapezoidal rule over the same points. The loss measures
//! come from an independent dense evaluation: over each step the
//! penetration is the cubic through the step ends' values and rates
//! (written here in Bézier form, not the engine's Hermite basis), the force
//! law of §4 is applied to it at 256 points per step, and a stretch counts
//! as lost where the force is zero at its midpoint. The penetration at a
//! segment's first step start (with that segment's geometry, which the
//! trace rows of the previous segment do not carry) is the walk's.

use std::path::Path;
use std::process::Command;

use grindmc::app::{sample_variants, simulate};
use grindmc::engine::cpu::{walk_variant, CpuEngine};
use grindmc::engine::{Control, Engine};
use grindmc::model::{Machine, SegmentMetrics};
use grindmc::study::Study;

use crate::common::{load, read_trace, study_path, SegmentTrace};
use crate::gpu_support;

/// Points per step of the dense reference.
const DENSE: usize = 256;

/// The force law of docs/model.md §4.
fn force(m: &Machine, p: f64, p_dot: f64) -> f64 {
    if p <= 0.0 {
        0.0
    } else {
        (m.kt * p.powf(m.exponent) + m.dt * p_dot).max(0.0)
    }
}

/// The cubic through (p0, v0) and (p1, v1) over a step of `h` s in Bézier
/// form, and its rate, at s in [0, 1].
fn bezier(p0: f64, v0: f64, p1: f64, v1: f64, h: f64, s: f64) -> (f64, f64) {
    let (c0, c1, c2, c3) = (p0, p0 + h * v0 / 3.0, p1 - h * v1 / 3.0, p1);
    let r = 1.0 - s;
    let p = r * r * r * c0 + 3.0 * r * r * s * c1 + 3.0 * r * s * s * c2 + s * s * s * c3;
    let rate = 3.0 * (r * r * (c1 - c0) + 2.0 * r * s * (c2 - c1) + s * s * (c3 - c2)) / h;
    (p, rate)
}

/// The dense reference's loss measures of one segment (in steps): total,
/// longest, start of the first, the number of switches between contact
/// and loss, and the shortest lost stretch.
#[derive(Debug, Default)]
struct DenseLoss {
    loss: f64,
    longest: f64,
    first: Option<f64>,
    switches: usize,
    shortest: f64,
}

fn dense_loss(s: &SegmentTrace, start: (f64, f64), m: &Machine, h: f64) -> DenseLoss {
    let mut out = DenseLoss {
        shortest: f64::INFINITY,
        ..Default::default()
    };
    let (mut run, mut was_lost) = (0.0, false);
    let (mut p0, mut v0) = start;
    let piece = 1.0 / DENSE as f64;
    let close = |run: f64, out: &mut DenseLoss| {
        out.longest = out.longest.max(run);
        out.shortest = out.shortest.min(run);
    };
    for k in 0..s.p.len() {
        let (p1, v1) = (s.p[k], s.p_dot[k]);
        for i in 0..DENSE {
            let mid = (i as f64 + 0.5) * piece;
            let (p, v) = bezier(p0, v0, p1, v1, h, mid);
            let lost = force(m, p, v) == 0.0;
            if lost {
                if !was_lost {
                    out.first.get_or_insert(k as f64 + i as f64 * piece);
                }
                run += piece;
                out.loss += piece;
            } else if was_lost {
                close(run, &mut out);
                run = 0.0;
            }
            out.switches += (lost != was_lost && (k, i) != (0, 0)) as usize;
            was_lost = lost;
        }
        (p0, v0) = (p1, v1);
    }
    if was_lost {
        close(run, &mut out);
    }
    out
}

/// The force metrics of one segment from its rows and the force at its
/// start, `f0` (the loss measures are compared with [`dense_loss`]
/// separately): extremes over the start and the step ends, time means and
/// the impulse by the trapezoidal rule.
fn reference(s: &SegmentTrace, f0: f64, time_step: f64, machine: &Machine) -> SegmentMetrics {
    let forces: Vec<f64> = std::iter::once(f0).chain(s.fn_.iter().copied()).collect();
    let duration = s.fn_.len() as f64 * time_step;
    let trapezoid =
        |g: &dyn Fn(f64) -> f64| -> f64 { forces.windows(2).map(|w| 0.5 * (g(w[0]) + g(w[1])) * time_step).sum() };
    let impulse = trapezoid(&|f| f);
    let fn_max = forces.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    SegmentMetrics {
        fn_min: forces.iter().copied().fold(f64::INFINITY, f64::min),
        fn_max,
        fn_mean: impulse / duration,
        fn_rms: (trapezoid(&|f| f * f) / duration).sqrt(),
        ft_max: machine.mu * fn_max,
        impulse,
        removal: machine.removal_rate.map(|r| r * impulse),
        ..Default::default()
    }
}

/// The engine's loss measures against the dense reference, in steps. The
/// engine takes the margin as linear on eighths of a step: a crossing moves
/// by at most curvature·(1/8)²/(8·slope), and the reference's by 1/256, so
/// each switch may shift the totals by `per_switch` steps; a loss shorter
/// than an eighth of a step may be missed altogether (then not compared).
fn assert_loss_matches(label: &str, got: &SegmentMetrics, want: &DenseLoss, dt: f64, per_switch: f64) -> bool {
    let steps = |x: f64| x / dt;
    if want.shortest < 0.125 {
        return false;
    }
    assert_eq!(got.lost, want.first.is_some(), "{label}: lost");
    let tolerance = per_switch * want.switches.max(1) as f64;
    let d_loss = (steps(got.loss_time) - want.loss).abs();
    assert!(
        d_loss <= tolerance,
        "{label}: loss_time off by {d_loss} steps ({} switches)",
        want.switches
    );
    let d_longest = (steps(got.longest_loss) - want.longest).abs();
    assert!(
        d_longest <= 2.0 * per_switch,
        "{label}: longest_loss off by {d_longest} steps"
    );
    match (got.first_loss, want.first) {
        (None, None) => {}
        (Some(a), Some(b)) => {
            let d = (steps(a) - b).abs();
            assert!(
                d <= per_switch,
                "{label}: first_loss off by {d} steps ({a} s vs {b} steps)"
            )
        }
        (a, b) => panic!("{label}: first_loss {a:?} vs {b:?} from the trace"),
    }
    want.switches > 0
}

fn assert_cpu_matches(j: usize, got: &SegmentMetrics, want: &SegmentMetrics) {
    // The start force comes from this file's force law, which rounds
    // differently from the engine's fused multiply-add: extremes agree to
    // rounding, not bit for bit.
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1e-300);
    for (what, a, b) in [
        ("fn_min", got.fn_min, want.fn_min),
        ("fn_max", got.fn_max, want.fn_max),
        ("fn_mean", got.fn_mean, want.fn_mean),
        ("fn_rms", got.fn_rms, want.fn_rms),
        ("ft_max", got.ft_max, want.ft_max),
        ("impulse", got.impulse, want.impulse),
    ] {
        assert!(close(a, b), "segment {j}: {what} {a} vs {b}");
    }
    match (got.removal, want.removal) {
        (Some(a), Some(b)) => assert!(close(a, b), "segment {j}: removal {a} vs {b}"),
        (a, b) => assert_eq!(a.is_some(), b.is_some(), "segment {j}: removal"),
    }
}

/// Traces variant `k` at `dt`, the step the loaded study integrates at (a
/// study on `auto` sits at its ladder's top until a pilot chooses).
fn trace_variant(study_file: &str, k: u64, dt: f64, out: &Path) {
    let o = Command::new(env!("CARGO_BIN_EXE_grindmc"))
        .arg("trace")
        .arg(study_path(study_file))
        .args(["--variant", &k.to_string(), "--time-step", &format!("{dt:e}"), "--out"])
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
    let (mut switches, mut compared) = (0, 0);
    for (i, &k) in variants.iter().enumerate() {
        let path = dir.path().join(format!("trace-{k}.parquet"));
        trace_variant(study_file, k, dt, &path);
        let traces = read_trace(&path, study.segments.len());
        let vm = study.variant_model(&samples[i].values);
        let mut starts = vec![None; study.segments.len()];
        walk_variant(&study, &vm, |s| {
            starts[s.segment].get_or_insert((s.p_start, s.p_dot_start));
        });
        for (j, s) in traces.iter().enumerate() {
            let (p0, p_dot0) = starts[j].unwrap();
            let want = reference(s, force(&vm.machine, p0, p_dot0), dt, &vm.machine);
            assert_cpu_matches(j, &cpu[i].segments[j], &want);
            let dense = dense_loss(s, starts[j].unwrap(), &vm.machine, dt);
            switches += dense.switches;
            let label = format!("{study_file} variant {k} segment {j}");
            compared += assert_loss_matches(&label, &cpu[i].segments[j], &dense, dt, 0.02) as usize;
            if let Some(gpu) = &gpu {
                // f32: the margin's sign near a switch may differ over a
                // few hundredths of a step more.
                assert_loss_matches(&format!("GPU {label}"), &gpu[i].segments[j], &dense, dt, 0.1);
            }
        }
    }
    assert!(
        switches > 0,
        "{study_file}: the traces must switch between contact and loss"
    );
    assert!(
        compared > 0,
        "{study_file}: some segment with switches must be compared"
    );
    eprintln!("{study_file}: {switches} switches; {compared} segments with switches compared");
}

#[test]
fn every_metric_from_the_traces_of_losing_variants_of_the_kitchen_spout() {
    metrics_from_traces("kitchen-spout.toml");
}

#[test]
fn every_metric_from_the_traces_of_losing_variants_of_the_basin_mixer() {
    metrics_from_traces("basin-mixer.toml");
}
