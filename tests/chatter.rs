//! The growth rate `grindmc check` prints and its friction-chatter warning
//! (docs/model.md §13) against two independent references: the largest
//! real part of the eigenvalues of §13's 6 × 6 matrix, assembled from §3
//! and §4 and solved by NumPy (`numpy.linalg.eigvals`), and the rate at
//! which the engine's own free motion after a small step in the
//! intersection decays or grows.
//!
//! The step puts the part down a little deeper between two segments (as
//! docs/model.md §11 case 4 does), so every in-contact mode starts to ring.
//! Once the faster modes have died out, the normal force swings at the
//! frequency of the mode with the largest real part σ, with an amplitude
//! growing as e^(σt): the force's swing over two of its periods, taken a
//! whole number of periods apart, changes by e^(σ·Δt). The step is small
//! enough that the part stays in contact, where the model is linear for
//! n = 1 and the linearisation about the static point is exact to first
//! order in the step for n ≠ 1.

use std::f64::consts::TAU;

use grindmc::engine::cpu::walk_variant;
use grindmc::study::Study;

use crate::common::{output_text, path_arg, run_cli};

/// The study text: the worked example's masses and stiffnesses (docs/model.md
/// §12) with the damping, cover (kt, n), μ and pose given, a short rest segment at
/// δ = 0.3 mm and a free segment `step` deeper.
fn study_text(
    name: &str,
    damping: [f64; 4],
    (kt, exponent): (f64, f64),
    mu: f64,
    thetas: [f64; 2],
    step: f64,
) -> String {
    let [d1, d2, ds, dt] = damping;
    let [theta1, theta2] = thetas;
    let delta = 3.0e-4;
    let free = delta + step;
    format!(
        r#"
[study]
name = "{name}"
seed = 1
variants = 1

[solver]
time_step = 1.0e-4
warmup = 0.0

[robot]
m1 = 60.0
m2 = 20.0
k1 = 1.2e6
k2 = 8.0e5
d1 = {d1:e}
d2 = {d2:e}

[machine]
ms = 8.0
ks = 3.0e5
ds = {ds:e}
kt = {kt:e}
contact_exponent = {exponent}
dt = {dt:e}
mu = {mu}
s0 = 0.0
eccentricity = 0.0

[path]
alpha = 15.0
theta1 = {theta1}
theta2 = {theta2}
wheel_speed = 40.0

[[path.segment]]
name = "rest"
duration = 0.001
delta_start = {delta:e}

[[path.segment]]
name = "free"
duration = 1.2
delta_start = {free:e}
"#
    )
}

/// `grindmc check --json` on the study: the free segment's growth rate and
/// every warning.
fn checked(dir: &std::path::Path, name: &str, text: &str) -> (f64, Vec<String>) {
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, text).unwrap();
    let o = run_cli(&["check", "--json", path_arg(&file)]);
    assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON document");
    let growth = doc["segments"][1]["growth_rate_per_s"].as_f64().unwrap();
    let warnings = doc["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_str().unwrap().to_owned())
        .collect();
    (growth, warnings)
}

/// The rate σ at which the free segment's normal-force swing changes, from
/// the swing (max − min over two periods of the dominant mode, `omega`
/// rad/s) at `from` s and a whole number of periods later, near `to` s.
fn measured_rate(text: &str, omega: f64, from: f64, to: f64) -> f64 {
    let study = Study::parse(std::path::Path::new("chatter.toml"), text, "chatter".into()).expect("valid study");
    let vm = study.variant_model(&study.nominal_sample());
    let free_start = vm.segments[1].t_start;
    let mut force = Vec::new();
    let failure = walk_variant(&study, &vm, |s| {
        if s.segment == 1 {
            force.push((s.t - free_start, s.fn_));
        }
    });
    assert!(failure.is_none(), "{failure:?}");
    assert!(
        force.iter().all(|&(_, f)| f > 0.0),
        "the free motion must stay in contact, where the model is linear"
    );
    let period = TAU / omega;
    let swing = |start: f64| {
        let window = force.iter().filter(|(t, _)| (start..start + 2.0 * period).contains(t));
        let (lo, hi) = window.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, f)| {
            (lo.min(f), hi.max(f))
        });
        hi - lo
    };
    let later = from + ((to - from) / period).round() * period;
    (swing(later) / swing(from)).ln() / (later - from)
}

/// Asserts that `check` reports the growth rate `expected` (from NumPy, to
/// 1e-6) and that the engine's free motion changes at it (to 0.5 %,
/// measured from `window.0` to near `window.1` s); returns `check`'s warnings.
fn assert_growth_rate(name: &str, text: &str, expected: f64, omega: f64, window: (f64, f64)) -> Vec<String> {
    let dir = tempfile::tempdir().unwrap();
    let (growth, warnings) = checked(dir.path(), name, text);
    assert!((growth - expected).abs() < 1e-6 * expected.abs(), "check: {growth}");
    let sigma = measured_rate(text, omega, window.0, window.1);
    assert!(
        (sigma - growth).abs() < 0.005 * growth.abs(),
        "engine {sigma} vs check {growth}"
    );
    warnings
}

#[test]
fn the_growth_rate_of_the_worked_example_is_the_rate_its_free_motion_decays_at() {
    // NumPy: the eigenvalues of §13's A for the worked example are
    // −4.836 ± 115.08i, −22.04 ± 249.81i and −40.06 ± 208.50i 1/s.
    const GROWTH: f64 = -4.836_131_666_626_88;
    const OMEGA: f64 = 115.0838;
    let text = study_text(
        "worked-example-step",
        [900.0, 500.0, 600.0, 80.0],
        (8.0e4, 1.0),
        0.4,
        [80.0, -10.0],
        1.0e-5,
    );
    // From 0.45 s the next mode has fallen by e^(−17.2·0.45) ≈ 4e-4
    // relative to the slowest one (from 0.3 s its rest moved the measured
    // rate by 0.75 %; from 0.45 s the rate agrees to 0.05 %).
    let warnings = assert_growth_rate("worked-example-step", &text, GROWTH, OMEGA, (0.45, 1.05));
    assert!(
        !warnings.iter().any(|w| w.contains("chatter")),
        "a decaying system is not warned about: {warnings:?}"
    );
}

#[test]
fn a_positive_growth_rate_is_the_rate_the_free_motion_grows_at_and_is_warned_about() {
    // A fifth of the worked example's damping, μ = 1, kt = 3e5 N/m and the
    // pose θ1 = 170°, θ2 = 50°: friction couples two modes near 39 Hz into
    // a pair that grows. NumPy: 10.549 ± 246.74i, −1.248 ± 122.59i and
    // −22.34 ± 248.35i 1/s.
    const GROWTH: f64 = 10.548_787_588_805_713;
    const OMEGA: f64 = 246.7409;
    // A step of 0.01 nm grows by e^(10.5·1.2) ≈ 3·10⁵ over the segment, to
    // 2 % of the static penetration (0.158 mm): still in contact.
    let text = study_text(
        "chatter-step",
        [180.0, 100.0, 120.0, 16.0],
        (3.0e5, 1.0),
        1.0,
        [170.0, 50.0],
        1.0e-11,
    );
    // From 0.4 s the decaying mode has fallen by e^(−11.8·0.4) ≈ 1 %
    // relative to the growing one (the rate agrees to 0.01 %).
    let warnings = assert_growth_rate("chatter-step", &text, GROWTH, OMEGA, (0.4, 1.0));
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("segment 1 'free'") && w.contains("friction-induced chatter")),
        "{warnings:?}"
    );
}

#[test]
fn a_nonlinear_cover_is_linearised_with_its_tangent_stiffness() {
    // The chatter study with n = 1.5 and kt = 1.6e7 N/m^1.5. SciPy
    // (brentq) on the static balance F = kt·(δ − c·F)^1.5 with
    // c = s·gᵀK⁻¹h = 3.0e-6 m/N gives F = 39.309 N at p = 0.18207 mm, so
    // the tangent n·kt·p^0.5 = 323 843 N/m, and NumPy's eigenvalues of §13's
    // A with it: 10.712 ± 248.51i (with kt itself in its place, −1.80).
    const GROWTH: f64 = 10.711_697_739_985_503;
    const OMEGA: f64 = 248.5086;
    let text = study_text(
        "nonlinear-chatter-step",
        [180.0, 100.0, 120.0, 16.0],
        (1.6e7, 1.5),
        1.0,
        [170.0, 50.0],
        1.0e-12,
    );
    assert_growth_rate("nonlinear-chatter-step", &text, GROWTH, OMEGA, (0.4, 1.0));
}
