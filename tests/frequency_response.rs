//! docs/model.md §11 case 1 off the worked example's single parameter
//! point, and a residual harmonic alone, on both engines.
//!
//! The expected amplitudes come from an independent derivation in this file,
//! not from `model::force_amplitude_per_eccentricity`: the linear in-contact
//! system under a harmonic excitation `Re(F̂·e^{iωt})` has the steady
//! response `q̂ = Z⁻¹·F̂` with `Z = −ω²M + iω(D + s·dt·h·gᵀ) + K + s·kt·h·gᵀ`
//! (docs/model.md §3–4), and the normal force oscillates with
//! `|(kt + iω·dt)·(r̂ − g·q̂)|`, where `r̂` is the runout's share of the
//! intersection. For the eccentric wheel `F̂ = s·h·(kt + iω·dt)·κ·e +
//! e3·ms·e·ω²` and `r̂ = κ·e`; for a residual harmonic of amplitude λ alone
//! (e = 0) `F̂ = e3·λ` and `r̂ = 0`. The complex 3×3 system is solved here by
//! Cramer's rule.
//!
//! The engines sample the force at step ends, so the measured half range
//! `(fn_max − fn_min)/2` falls short of the amplitude by at most
//! `1 − cos(ω·Δt/2) ≈ (ω·Δt)²/8` (1.5e-4 at 55 Hz and Δt = 1e-4 s); the
//! warm-up of 3 s leaves less than 1e-6 of the start transient (slowest
//! in-contact decay ≈ 5 1/s). The tolerance 5e-4 covers both with room for
//! the f32 GPU engine (measured: within 1e-5 on both engines).

use std::f64::consts::TAU;

use grindmc::app::simulate;
use grindmc::engine::cpu::CpuEngine;
use grindmc::study::Study;
use nalgebra::Complex;

use crate::gpu_support;

type C = Complex<f64>;

/// One parameter point: robot masses, angles, friction, runout factor,
/// wheel speed, eccentricity, and an optional residual harmonic (N, Hz).
#[derive(Clone, Copy, Debug)]
struct Point {
    m1: f64,
    m2: f64,
    ms: f64,
    alpha_deg: f64,
    theta1_deg: f64,
    theta2_deg: f64,
    mu: f64,
    kappa: f64,
    wheel_hz: f64,
    eccentricity: f64,
    harmonic: Option<(f64, f64)>,
}

const K1: f64 = 1.2e6;
const K2: f64 = 8.0e5;
const KS: f64 = 3.0e5;
const D1: f64 = 900.0;
const D2: f64 = 500.0;
const DS: f64 = 600.0;
const KT: f64 = 8.0e4;
const DT: f64 = 80.0;
const DELTA: f64 = 3.0e-4;

const POINTS: [Point; 4] = [
    // Heavier robot, steeper contact, low friction, half runout, faster wheel.
    Point {
        m1: 90.0,
        m2: 35.0,
        ms: 6.0,
        alpha_deg: 30.0,
        theta1_deg: 70.0,
        theta2_deg: 5.0,
        mu: 0.2,
        kappa: 0.5,
        wheel_hz: 55.0,
        eccentricity: 5.0e-6,
        harmonic: None,
    },
    // Light robot, flat contact, high friction, centrifugal force only, slow wheel.
    Point {
        m1: 35.0,
        m2: 12.0,
        ms: 10.0,
        alpha_deg: 5.0,
        theta1_deg: 85.0,
        theta2_deg: -25.0,
        mu: 0.7,
        kappa: 0.0,
        wheel_hz: 25.0,
        eccentricity: 2.0e-5,
        harmonic: None,
    },
    // Full runout near the top in-contact mode.
    Point {
        m1: 60.0,
        m2: 20.0,
        ms: 8.0,
        alpha_deg: 15.0,
        theta1_deg: 80.0,
        theta2_deg: -10.0,
        mu: 0.4,
        kappa: 1.0,
        wheel_hz: 38.0,
        eccentricity: 5.0e-6,
        harmonic: None,
    },
    // A residual harmonic alone (no eccentricity) at 31 Hz.
    Point {
        m1: 60.0,
        m2: 20.0,
        ms: 8.0,
        alpha_deg: 15.0,
        theta1_deg: 80.0,
        theta2_deg: -10.0,
        mu: 0.4,
        kappa: 1.0,
        wheel_hz: 40.0,
        eccentricity: 0.0,
        harmonic: Some((3.0, 31.0)),
    },
];

fn study(p: &Point) -> Study {
    let harmonic = p.harmonic.map_or(String::new(), |(a, f)| {
        format!("\n[[machine.harmonics]]\namplitude = {a}\nfrequency = {f}\n")
    });
    let text = format!(
        r#"
[study]
name = "frequency-response"
seed = 3
variants = 2

[solver]
time_step = 1.0e-4
warmup = 3.0

[robot]
m1 = {m1}
m2 = {m2}
k1 = {K1:e}
k2 = {K2:e}
d1 = {D1}
d2 = {D2}

[machine]
ms = {ms}
ks = {KS:e}
ds = {DS}
kt = {KT:e}
dt = {DT}
mu = {mu}
s0 = 0.0
eccentricity = {e:e}
kappa = {kappa}
{harmonic}
[path]
alpha = {alpha}
theta1 = {theta1}
theta2 = {theta2}
wheel_speed = {f}

[[path.segment]]
name = "steady"
duration = 0.5
delta_start = {DELTA:e}
"#,
        m1 = p.m1,
        m2 = p.m2,
        ms = p.ms,
        mu = p.mu,
        e = p.eccentricity,
        kappa = p.kappa,
        alpha = p.alpha_deg,
        theta1 = p.theta1_deg,
        theta2 = p.theta2_deg,
        f = p.wheel_hz,
    );
    Study::parse(std::path::Path::new("frequency-response.toml"), &text, "fr".into()).expect("valid study")
}

fn det3(m: &[[C; 3]; 3]) -> C {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

fn solve3(a: &[[C; 3]; 3], b: &[C; 3]) -> [C; 3] {
    let d = det3(a);
    let mut x = [C::new(0.0, 0.0); 3];
    for (col, xc) in x.iter_mut().enumerate() {
        let mut m = *a;
        for row in 0..3 {
            m[row][col] = b[row];
        }
        *xc = det3(&m) / d;
    }
    x
}

/// The steady normal-force amplitude of the linear in-contact system.
fn expected_amplitude(p: &Point) -> f64 {
    let (alpha, theta1, theta2) = (
        p.alpha_deg.to_radians(),
        p.theta1_deg.to_radians(),
        p.theta2_deg.to_radians(),
    );
    let theta3 = alpha + p.mu.atan();
    let g = [(theta1 - alpha).sin(), (theta2 - alpha).sin(), alpha.cos()];
    let h = [(theta1 - theta3).sin(), (theta2 - theta3).sin(), theta3.cos()];
    let s = (1.0 + p.mu * p.mu).sqrt();
    let omega = match p.harmonic {
        Some((_, f)) => TAU * f,
        None => TAU * p.wheel_hz,
    };
    let iw = C::new(0.0, omega);
    let mass = [p.m1, p.m2, p.ms];
    let k = [[K1 + K2, -K2, 0.0], [-K2, K2, 0.0], [0.0, 0.0, KS]];
    let d = [[D1 + D2, -D2, 0.0], [-D2, D2, 0.0], [0.0, 0.0, DS]];
    let mut z = [[C::new(0.0, 0.0); 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let m_ij = if i == j { mass[i] } else { 0.0 };
            let stiff = k[i][j] + s * KT * h[i] * g[j];
            let damp = d[i][j] + s * DT * h[i] * g[j];
            z[i][j] = C::new(stiff - omega * omega * m_ij, 0.0) + iw * damp;
        }
    }
    let cover = C::new(KT, 0.0) + iw * DT;
    let (force, runout) = match p.harmonic {
        Some((lambda, _)) => (
            [C::new(0.0, 0.0), C::new(0.0, 0.0), C::new(lambda, 0.0)],
            C::new(0.0, 0.0),
        ),
        None => {
            let runout = C::new(p.kappa * p.eccentricity, 0.0);
            let centrifugal = C::new(p.ms * p.eccentricity * omega * omega, 0.0);
            (
                [
                    cover * runout * (s * h[0]),
                    cover * runout * (s * h[1]),
                    cover * runout * (s * h[2]) + centrifugal,
                ],
                runout,
            )
        }
    };
    let q = solve3(&z, &force);
    let gq = q[0] * g[0] + q[1] * g[1] + q[2] * g[2];
    (cover * (runout - gq)).norm()
}

/// The measured half range of Fn and the static force, per engine.
fn check(engine_name: &str, p: &Point, m: &grindmc::model::SegmentMetrics) {
    let want = expected_amplitude(p);
    let got = 0.5 * (m.fn_max - m.fn_min);
    eprintln!(
        "{engine_name}: amplitude {got:.5} N, expected {want:.5} N ({:+.1e})",
        got / want - 1.0
    );
    assert!(
        !m.lost,
        "{engine_name} {p:?}: must stay in contact (fn_min {})",
        m.fn_min
    );
    assert!(
        (got - want).abs() <= 5e-4 * want,
        "{engine_name} {p:?}: amplitude {got} N, frequency response {want} N"
    );
}

#[test]
fn the_derivation_reproduces_the_worked_example() {
    // docs/model.md §12: 248 395 N/m of eccentricity at 40 Hz with κ = 1.
    let p = Point {
        wheel_hz: 40.0,
        eccentricity: 1.0,
        ..POINTS[2]
    };
    let per_metre = expected_amplitude(&p);
    assert!((per_metre - 248_395.0).abs() < 2.0, "{per_metre}");
}

#[test]
fn amplitudes_follow_the_frequency_response_at_other_parameter_points() {
    let gpu = gpu_support::engine("frequency response");
    for p in &POINTS {
        let study = study(p);
        let cpu = simulate(&study, &CpuEngine::default(), study.seed, 2, false).expect("CPU run");
        assert_eq!(cpu.outcomes.len(), 2);
        for o in &cpu.outcomes {
            check("CPU", p, &o.segments[0]);
        }
        if let Some(gpu) = &gpu {
            let run = simulate(&study, gpu, study.seed, 2, false).expect("GPU run");
            for o in &run.outcomes {
                check("GPU", p, &o.segments[0]);
            }
        }
    }
}
