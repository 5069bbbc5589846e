//! A slow quasi-static ramp of the planned intersection with a casting
//! offset and radius growth (docs/model.md §5): no eccentricity, no
//! harmonics, so the normal force follows the static solution of
//! docs/model.md §7 along the ramp, on both engines.
//!
//! The expected force comes from an independent derivation in this file:
//! for the linear cover and `S0 = 0` the static balance
//! `(K + s·kt·h·gᵀ)·q = s·kt·δ·h` is linear in δ, so `Fn = F1·δ` with
//! `F1 = kt·(1 − g·q1)` and `q1` the solution for δ = 1 m, solved here by
//! Cramer's rule from the geometry of docs/model.md §4. It is checked
//! against the worked example's 19.1422 N at δ = 0.3 mm (docs/model.md §12).
//!
//! Along the ramp the force lags the static solution by the cover damping
//! `dt·ṗ` and the robot's damping of the slow motion: with the ramp rate
//! r = 1.35e-4 m/s here, `dt·ṗ ≈ dt·r·F1/kt ≈ 0.009 N` and `D·q̇` shifts the
//! equilibrium by ≈ 0.006 N; the start of the ramp adds a transient of the
//! same size. So every step end must lie within 0.05 N of `F1·δeff(t)`,
//! while dropping the ramp (14.7 N at the end), the casting offsets
//! (1.3 N at the start, 3.2 N at the end) or the radius growth (1.0 N) is
//! far outside.

use grindmc::app::simulate;
use grindmc::engine::cpu::{walk_variant, CpuEngine};
use grindmc::study::Study;

use crate::gpu_support;

const KT: f64 = 8.0e4;
const DELTA_START: f64 = 3.0e-4;
const DELTA_END: f64 = 5.0e-4;
const NODE_START: f64 = 2.0e-5;
const NODE_END: f64 = 5.0e-5;
const GROWTH: f64 = 1.0e-8; // m/Hz²
const WHEEL_HZ: f64 = 40.0;
const DURATION: f64 = 2.0;
const TIME_STEP: f64 = 1.0e-4;
const TOLERANCE_N: f64 = 0.05;

fn ramp_study() -> Study {
    let text = format!(
        r#"
[study]
name = "quasi-static-ramp"
seed = 1
variants = 2

[solver]
time_step = {TIME_STEP:e}
warmup = 0.0

[robot]
m1 = 60.0
m2 = 20.0
k1 = 1.2e6
k2 = 8.0e5
d1 = 900.0
d2 = 500.0

[machine]
ms = 8.0
ks = 3.0e5
ds = 600.0
kt = {KT:e}
dt = 80.0
mu = 0.4
s0 = 0.0
eccentricity = 0.0
kappa = 1.0
radius_growth = {GROWTH:e}

[path]
alpha = 15.0
theta1 = 80.0
theta2 = -10.0
wheel_speed = {WHEEL_HZ}

[[path.segment]]
name = "ramp"
duration = {DURATION}
delta_start = {DELTA_START:e}
delta_end = {DELTA_END:e}

[tolerances.casting]
nodes = [{NODE_START:e}, {NODE_END:e}]
"#
    );
    Study::parse(std::path::Path::new("quasi-static-ramp.toml"), &text, "ramp".into()).expect("valid ramp study")
}

fn det3(m: [[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// Static normal force per metre of intersection for the worked example's
/// robot, wheel, cover and pose (linear cover, S0 = 0).
fn force_per_metre() -> f64 {
    let (alpha, theta1, theta2, mu) = (15f64.to_radians(), 80f64.to_radians(), (-10f64).to_radians(), 0.4f64);
    let theta3 = alpha + mu.atan();
    let g = [(theta1 - alpha).sin(), (theta2 - alpha).sin(), alpha.cos()];
    let h = [(theta1 - theta3).sin(), (theta2 - theta3).sin(), theta3.cos()];
    let s = (1.0 + mu * mu).sqrt();
    let (k1, k2, ks) = (1.2e6, 8.0e5, 3.0e5);
    let k = [[k1 + k2, -k2, 0.0], [-k2, k2, 0.0], [0.0, 0.0, ks]];
    let mut a = k;
    for (i, row) in a.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x += s * KT * h[i] * g[j];
        }
    }
    let rhs = [s * KT * h[0], s * KT * h[1], s * KT * h[2]];
    let d = det3(a);
    let q1: Vec<f64> = (0..3)
        .map(|col| {
            let mut m = a;
            for row in 0..3 {
                m[row][col] = rhs[row];
            }
            det3(m) / d
        })
        .collect();
    KT * (1.0 - (g[0] * q1[0] + g[1] * q1[1] + g[2] * q1[2]))
}

/// δeff at local time `t` of the ramp (no runout: e = 0).
fn delta_eff(t: f64) -> f64 {
    let growth = GROWTH * WHEEL_HZ * WHEEL_HZ;
    let start = DELTA_START + NODE_START + growth;
    let end = DELTA_END + NODE_END + growth;
    start + (end - start) * t / DURATION
}

#[test]
fn the_derivation_reproduces_the_worked_example() {
    let f = force_per_metre() * 3.0e-4;
    assert!((f - 19.1422).abs() < 1e-3, "{f}");
}

#[test]
fn cpu_force_follows_the_static_solution_along_the_ramp() {
    let study = ramp_study();
    let f1 = force_per_metre();
    let vm = study.variant_model(&study.nominal_sample());
    let mut worst: f64 = 0.0;
    let mut steps = 0;
    let failure = walk_variant(&study, &vm, |s| {
        steps += 1;
        let expected = f1 * delta_eff(s.t);
        worst = worst.max((s.fn_ - expected).abs());
    });
    assert!(failure.is_none());
    assert_eq!(steps, (DURATION / TIME_STEP).round() as usize);
    assert!(
        worst < TOLERANCE_N,
        "largest deviation from the static force along the ramp: {worst} N"
    );
}

/// fn_min at the segment's start, fn_max at its end, fn_mean (the time
/// mean) at the mean intersection over the ramp, (δ(0) + δ(T))/2, for an
/// engine's metrics.
fn check_envelope(engine: &str, m: &grindmc::model::SegmentMetrics) {
    let f1 = force_per_metre();
    let mean_delta = 0.5 * (delta_eff(0.0) + delta_eff(DURATION));
    for (what, got, want) in [
        ("fn_min", m.fn_min, f1 * delta_eff(0.0)),
        ("fn_max", m.fn_max, f1 * delta_eff(DURATION)),
        ("fn_mean", m.fn_mean, f1 * mean_delta),
    ] {
        assert!(
            (got - want).abs() < TOLERANCE_N,
            "{engine}: {what} {got} N, static solution {want} N"
        );
    }
    assert!(!m.lost, "{engine}: contact never breaks on the ramp");
}

#[test]
fn both_engines_give_the_static_envelope_of_the_ramp() {
    let study = ramp_study();
    let cpu = simulate(&study, &CpuEngine::default(), study.seed, 2, false).expect("CPU run");
    check_envelope("CPU", &cpu.outcomes[0].segments[0]);
    let Some(gpu) = gpu_support::engine("ramp") else {
        return;
    };
    let gpu = simulate(&study, &gpu, study.seed, 2, false).expect("GPU run");
    check_envelope("GPU", &gpu.outcomes[0].segments[0]);
}
