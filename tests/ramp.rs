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
//!
//! A held intersection with a belt pretension checks the static start
//! itself, in and out of contact, where the state is not proportional to δ.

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

/// A study of the worked example's robot, wheel and pose (docs/model.md
/// §12) with no eccentricity, no harmonics and no warm-up; `kt`, `n`, `S0`
/// and the radius growth as given, then `path` (its segments and any
/// tolerances).
fn example_study(name: &str, variants: u64, (kt, exponent, s0, growth): (f64, f64, f64, f64), path: &str) -> Study {
    let text = format!(
        r#"
[study]
name = "{name}"
seed = 1
variants = {variants}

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
kt = {kt:e}
contact_exponent = {exponent}
dt = 80.0
mu = 0.4
s0 = {s0:e}
eccentricity = 0.0
kappa = 1.0
radius_growth = {growth:e}

[path]
alpha = 15.0
theta1 = 80.0
theta2 = -10.0
wheel_speed = {WHEEL_HZ}
{path}"#
    );
    Study::parse(std::path::Path::new(&format!("{name}.toml")), &text, name.into()).expect("valid study")
}

fn ramp_study() -> Study {
    let path = format!(
        r#"
[[path.segment]]
name = "ramp"
duration = {DURATION}
delta_start = {DELTA_START:e}
delta_end = {DELTA_END:e}

[tolerances.casting]
nodes = [{NODE_START:e}, {NODE_END:e}]
"#
    );
    example_study("quasi-static-ramp", 2, (KT, 1.0, 0.0, GROWTH), &path)
}

fn det3(m: [[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// The worked example's contact geometry from its angles and μ
/// (docs/model.md §4): `g`, `h` and `s = √(1 + μ²)`.
fn pose() -> ([f64; 3], [f64; 3], f64) {
    let (alpha, theta1, theta2, mu) = (15f64.to_radians(), 80f64.to_radians(), (-10f64).to_radians(), 0.4f64);
    let theta3 = alpha + mu.atan();
    let g = [(theta1 - alpha).sin(), (theta2 - alpha).sin(), alpha.cos()];
    let h = [(theta1 - theta3).sin(), (theta2 - theta3).sin(), theta3.cos()];
    (g, h, (1.0 + mu * mu).sqrt())
}

/// The static state of docs/model.md §7 for the worked example's robot,
/// wheel, cover and pose with a linear cover: in contact, the balance
/// `K q = s·kt·p·h + S0·e3` with `p = δ − g·q` is the linear system
/// `(K + s·kt·h·gᵀ)·q = s·kt·δ·h + S0·e3`; where its solution has `p <= 0`
/// the part is out of contact and `K q = S0·e3`. Solved by Cramer's rule.
/// Returns `q` and the normal force `kt·p` (0 out of contact).
fn static_state(kt: f64, s0: f64, delta: f64) -> ([f64; 3], f64) {
    let (g, h, s) = pose();
    let (k1, k2, ks) = (1.2e6, 8.0e5, 3.0e5);
    let k = [[k1 + k2, -k2, 0.0], [-k2, k2, 0.0], [0.0, 0.0, ks]];
    let solve = |a: [[f64; 3]; 3], rhs: [f64; 3]| -> [f64; 3] {
        let d = det3(a);
        std::array::from_fn(|col| {
            let mut m = a;
            for row in 0..3 {
                m[row][col] = rhs[row];
            }
            det3(m) / d
        })
    };
    let mut a = k;
    for (i, row) in a.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x += s * kt * h[i] * g[j];
        }
    }
    let pretension = [0.0, 0.0, s0];
    let q = solve(a, std::array::from_fn(|i| s * kt * delta * h[i] + pretension[i]));
    let p = delta - (g[0] * q[0] + g[1] * q[1] + g[2] * q[2]);
    if p > 0.0 {
        (q, kt * p)
    } else {
        (solve(k, pretension), 0.0)
    }
}

/// Static normal force per metre of intersection (linear cover, S0 = 0,
/// where the force is proportional to δ).
fn force_per_metre() -> f64 {
    static_state(KT, 0.0, 1.0).1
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

/// A study held at a constant intersection with a belt pretension, no
/// eccentricity, no harmonics and no warm-up: it starts at its static
/// state and stays there.
fn held_study(s0: f64, delta: f64) -> Study {
    held_study_with(s0, delta, KT, 1.0)
}

fn held_study_with(s0: f64, delta: f64, kt: f64, exponent: f64) -> Study {
    let path = format!(
        r#"
[[path.segment]]
name = "held"
duration = 0.05
delta_start = {delta:e}
delta_end = {delta:e}
"#
    );
    example_study("held", 1, (kt, exponent, s0, 0.0), &path)
}

/// With a belt pretension of 30 N the static start of docs/model.md §7
/// is not proportional to δ: in contact (δ = 0.3 mm) the state and the
/// force are those of the linear balance with `S0·e3`; out of contact
/// (δ = −0.03 mm, where that balance would give p < 0) the wheel rests at
/// `K q = S0·e3` and the force is zero. Every step end of the trace holds
/// that state.
#[test]
fn the_static_start_with_belt_pretension_holds_in_and_out_of_contact() {
    let s0 = 30.0;
    for delta in [3.0e-4, -3.0e-5] {
        let (q_static, fn_static) = static_state(KT, s0, delta);
        let study = held_study(s0, delta);
        let vm = study.variant_model(&study.nominal_sample());
        let scale = q_static.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let (mut worst_q, mut worst_fn, mut steps) = (0.0f64, 0.0f64, 0);
        let failure = walk_variant(&study, &vm, |s| {
            steps += 1;
            for (x, x_static) in s.q.iter().zip(&q_static) {
                worst_q = worst_q.max((x - x_static).abs());
            }
            worst_fn = worst_fn.max((s.fn_ - fn_static).abs());
        });
        assert!(failure.is_none());
        assert_eq!(steps, 500);
        assert!(
            worst_q <= 1e-9 * scale,
            "δ = {delta}: state off the static {q_static:?} by {worst_q} m"
        );
        assert!(
            worst_fn <= 1e-6 * fn_static.max(1.0),
            "δ = {delta}: force off the static {fn_static} N by {worst_fn} N"
        );
        assert_eq!(fn_static > 0.0, delta > 0.0, "in contact at δ = {delta}: {fn_static} N");
    }
}

/// The nonlinear cover (n = 1.5) at a held intersection with a belt
/// pretension: the static start solves `K q = s·kt·pⁿ·h + S0·e3` with
/// `p = δ − g·q` (docs/model.md §7). The map is rank one in the contact, so
/// the penetration alone decides it: `q(p) = K⁻¹·(s·kt·pⁿ·h + S0·e3)`, and
/// `p − δ + g·q(p)` rises strictly with p; bisection finds its root, here
/// to the last bits of p. The trace must hold that state at every step.
#[test]
fn the_static_start_of_a_nonlinear_cover_is_the_root_of_its_balance() {
    let (s0, delta, n) = (30.0, 3.0e-4, 1.5);
    let kt = 8.0e6; // N/m^1.5
    let (q_s0, _) = static_state(0.0, s0, -1.0); // K⁻¹·S0·e3: no cover, out of contact
    let (g, h, s) = pose();
    let (k1, k2, ks) = (1.2e6, 8.0e5, 3.0e5);
    // K⁻¹ of K = [[k1 + k2, −k2, 0], [−k2, k2, 0], [0, 0, ks]] in closed form.
    let k_inv_sh = [
        s * (h[0] + h[1]) / k1,
        s * (h[0] / k1 + h[1] * (k1 + k2) / (k1 * k2)),
        s * h[2] / ks,
    ];
    let q_of = |p: f64| -> [f64; 3] { std::array::from_fn(|i| kt * p.powf(n) * k_inv_sh[i] + q_s0[i]) };
    let balance = |p: f64| {
        let q = q_of(p);
        p - delta + g[0] * q[0] + g[1] * q[1] + g[2] * q[2]
    };
    let (lo, hi) = (0.0, delta.max(1e-3));
    assert!(balance(lo) < 0.0 && balance(hi) > 0.0);
    let p_static = crate::common::rising_root(balance, lo, hi);
    let q_static = q_of(p_static);
    let fn_static = kt * p_static.powf(n);
    assert!(fn_static > 10.0, "in contact: {fn_static} N");

    let study = held_study_with(s0, delta, kt, n);
    let vm = study.variant_model(&study.nominal_sample());
    let scale = q_static.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let (mut worst_q, mut worst_fn) = (0.0f64, 0.0f64);
    let failure = walk_variant(&study, &vm, |s| {
        for (x, x_static) in s.q.iter().zip(&q_static) {
            worst_q = worst_q.max((x - x_static).abs());
        }
        worst_fn = worst_fn.max((s.fn_ - fn_static).abs());
    });
    assert!(failure.is_none());
    assert!(
        worst_q <= 1e-9 * scale,
        "state off the static {q_static:?} by {worst_q} m"
    );
    assert!(
        worst_fn <= 1e-6 * fn_static,
        "force off the static {fn_static} N by {worst_fn} N"
    );
}
