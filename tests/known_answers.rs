//! docs/model.md §11 known-answer cases on the CPU engine, and the §12 worked
//! example on the model functions.

use std::f64::consts::TAU;

use grindmc::engine::cpu::{walk_variant, CpuEngine};
use grindmc::engine::{Control, Engine};
use grindmc::model::{self, force_amplitude_per_eccentricity, linearise};
use grindmc::sampling::{sample_variant, Sample};
use grindmc::stats::{wilson_interval, Z95};

use crate::common::{load, load_edited, run_cpu};

fn assert_close(actual: f64, expected: f64, rel: f64, what: &str) {
    let err = (actual - expected).abs() / expected.abs().max(1e-300);
    assert!(
        err <= rel,
        "{what}: {actual} vs expected {expected} (relative error {err:.3e} > {rel:.1e})"
    );
}

/// §12: geometry, static state and force, natural frequencies, amplitudes.
#[test]
fn worked_example_matches_model_md() {
    let study = load("validation/case3-static.toml");
    let sample = study.nominal_sample();
    let machine = study.machine(&sample);
    let robot = study.robot(0, &sample);
    let geo = study.geometry(0, &sample);
    for (a, e) in geo.g.iter().zip([0.906308, -0.422618, 0.965926]) {
        assert!((a - e).abs() < 1e-6, "g = {:?}", geo.g);
    }
    for (a, e) in geo.h.iter().zip([0.684529, -0.728985, 0.800717]) {
        assert!((a - e).abs() < 1e-6, "h = {:?}", geo.h);
    }
    let lin = linearise(&machine, &robot, &geo, 3.0e-4);
    for (a, e) in lin.q_static.iter().zip([-7.6379e-7, -1.95505e-5, 5.50273e-5]) {
        assert_close(*a, e, 1e-4, "static q");
    }
    assert_close(lin.fn_static, 19.1422, 1e-5, "static normal force");
    for (w, f) in lin.natural_omega.iter().zip([18.332, 33.656, 40.073]) {
        assert_close(w / TAU, f, 1e-4, "natural frequency (Hz)");
    }
    let omega = TAU * 40.0;
    let kappa1 = force_amplitude_per_eccentricity(&machine, &robot, &geo, omega);
    assert_close(kappa1, 248_395.0, 1e-5, "amplitude per metre, kappa = 1");
    let kappa0 = force_amplitude_per_eccentricity(
        &model::Machine {
            kappa: 0.0,
            ..machine.clone()
        },
        &robot,
        &geo,
        omega,
    );
    assert_close(kappa0, 170_852.0, 1e-5, "amplitude per metre, kappa = 0");
    assert_close(lin.fn_static / kappa1, 77.064e-6, 1e-4, "onset eccentricity, kappa = 1");
    assert_close(lin.fn_static / kappa0, 112.04e-6, 1e-4, "onset eccentricity, kappa = 0");
}

/// docs/model.md §13: where the static point is out of contact (p ≤ 0) the
/// linearisation uses `kt` itself as the cover's stiffness, whatever `n`:
/// the worked example with n = 1.5 and the same number for kt then has
/// §12's in-contact frequencies, at p = 0 (δ0 = 0, S0 = 0: the free static
/// point is q = 0) as below it.
#[test]
fn the_linearisation_out_of_contact_uses_kt_for_every_exponent() {
    let study = load("validation/case3-static.toml");
    let sample = study.nominal_sample();
    let machine = model::Machine {
        exponent: 1.5,
        ..study.machine(&sample)
    };
    let (robot, geo) = (study.robot(0, &sample), study.geometry(0, &sample));
    for delta0 in [0.0, -1.0e-4] {
        let lin = linearise(&machine, &robot, &geo, delta0);
        assert_eq!(lin.fn_static, 0.0);
        for (w, f) in lin.natural_omega.iter().zip([18.332, 33.656, 40.073]) {
            assert_close(w / TAU, f, 1e-4, &format!("natural frequency (Hz) at δ0 = {delta0}"));
        }
    }
}

/// Case 1: steady-state amplitude within 0.5 % of the analytic one, for
/// κ = 1 and κ = 0.
#[test]
fn case1_frequency_response_amplitude() {
    for kappa in ["1.0", "0.0"] {
        let study = load_edited(
            "validation/case1-frequency-response.toml",
            "kappa = 1.0",
            &format!("kappa = {kappa}"),
        );
        let sample = study.nominal_sample();
        let machine = study.machine(&sample);
        let robot = study.robot(0, &sample);
        let geo = study.geometry(0, &sample);
        let expected = force_amplitude_per_eccentricity(&machine, &robot, &geo, TAU * 40.0) * machine.eccentricity;
        let fn_static = linearise(&machine, &robot, &geo, 3.0e-4).fn_static;
        assert!(expected < 0.5 * fn_static, "the case must stay in contact");
        let results = run_cpu(&study, study.variants, None);
        for outcome in &results.outcomes {
            let m = outcome.segments[0];
            assert!(!m.lost, "case 1 must stay in contact");
            let amplitude = 0.5 * (m.fn_max - m.fn_min);
            assert_close(amplitude, expected, 5e-3, &format!("force amplitude, kappa = {kappa}"));
            assert_close(0.5 * (m.fn_max + m.fn_min), fn_static, 5e-3, "mean level of Fn");
        }
    }
}

/// Case 2: with e uniform on [0, emax], contact is lost exactly above
/// ecrit: the sweep over the sampled e brackets ecrit, and p_loss agrees
/// with 1 − ecrit/emax within its Wilson interval.
#[test]
fn case2_onset_of_contact_loss() {
    let study = load("validation/case2-onset.toml");
    let nominal = study.nominal_sample();
    let machine = study.machine(&nominal);
    let robot = study.robot(0, &nominal);
    let geo = study.geometry(0, &nominal);
    let fn_static = linearise(&machine, &robot, &geo, 3.0e-4).fn_static;
    let e_crit = fn_static / force_amplitude_per_eccentricity(&machine, &robot, &geo, TAU * 40.0);
    assert!((e_crit - 77.064e-6).abs() < 0.01e-6);

    let results = run_cpu(&study, study.variants, None);
    let e_column = study
        .inputs
        .iter()
        .position(|i| i.key == "machine.eccentricity")
        .expect("eccentricity is sampled");
    let mut sweep: Vec<(f64, bool)> = results
        .samples
        .iter()
        .zip(&results.outcomes)
        .map(|(s, o)| (s.values[e_column], o.segments[0].lost))
        .collect();
    sweep.sort_by(|a, b| a.0.total_cmp(&b.0));
    let below = sweep
        .iter()
        .filter(|(_, lost)| !lost)
        .map(|(e, _)| *e)
        .fold(f64::NEG_INFINITY, f64::max);
    let above = sweep
        .iter()
        .filter(|(_, lost)| *lost)
        .map(|(e, _)| *e)
        .fold(f64::INFINITY, f64::min);
    assert!(
        below < above,
        "loss must be monotone in e: largest kept {below}, smallest lost {above}"
    );
    assert!(
        below <= e_crit && e_crit <= above,
        "onset must lie between the neighbouring sampled e: {below:.6e} <= {e_crit:.6e} <= {above:.6e}"
    );

    // A deterministic sweep of e in 0.25 µm steps: the onset lies within one step.
    let resolution = 0.25e-6;
    let grid: Vec<f64> = (0..=160).map(|k| 57.0e-6 + k as f64 * resolution).collect();
    let base = sample_variant(&study, study.seed, 0);
    let samples: Vec<Sample> = grid
        .iter()
        .enumerate()
        .map(|(k, &e)| {
            let mut s = base.clone();
            s.index = k as u64;
            s.values[e_column] = e;
            s
        })
        .collect();
    let outcomes = CpuEngine::default()
        .integrate(&study, &samples, Control::unattended())
        .expect("CPU run");
    let first_lost = outcomes
        .iter()
        .position(|o| o.segments[0].lost)
        .expect("the sweep must reach the onset");
    assert!(first_lost > 0, "the sweep must start below the onset");
    assert!(
        outcomes[first_lost..].iter().all(|o| o.segments[0].lost),
        "loss must persist above the onset"
    );
    let (e_kept, e_lost) = (grid[first_lost - 1], grid[first_lost]);
    assert!(
        e_kept < e_crit && e_crit <= e_lost,
        "onset {e_crit:.6e} m must lie in the sweep step [{e_kept:.6e}, {e_lost:.6e}]"
    );

    let lost = sweep.iter().filter(|(_, l)| *l).count() as u64;
    let (lo, hi) = wilson_interval(lost, sweep.len() as u64, Z95).expect("n > 0");
    let expected = 1.0 - e_crit / 1.5e-4;
    assert!(
        lo <= expected && expected <= hi,
        "p_loss interval [{lo}, {hi}] must contain {expected}"
    );
    assert_eq!(results.stats[0].p_loss, Some(lost as f64 / sweep.len() as f64));
}

/// Case 3: without excitation Fn stays at the static solution, for the
/// linear cover and for a contact exponent of 1.5 (Newton's method).
#[test]
fn case3_static_equilibrium_holds() {
    for file in ["validation/case3-static.toml", "validation/case3-static-nonlinear.toml"] {
        let study = load(file);
        let sample = study.nominal_sample();
        let machine = study.machine(&sample);
        let (delta0, _) = study.delta_static(0, &sample);
        let lin = linearise(&machine, &study.robot(0, &sample), &study.geometry(0, &sample), delta0);
        assert!(lin.fn_static > 1.0, "{file}: must be in contact");
        // The static balance itself: K q = S h + S0 e3.
        let k = model::stiffness_matrix(&study.robot(0, &sample), machine.ks);
        let geo = study.geometry(0, &sample);
        let q = nalgebra::Vector3::from(lin.q_static);
        let residual = k * q
            - geo.s * lin.fn_static * nalgebra::Vector3::from(geo.h)
            - machine.s0 * nalgebra::Vector3::new(0.0, 0.0, 1.0);
        assert!(
            residual.norm() < 1e-9 * lin.fn_static,
            "{file}: static balance residual {residual:?}"
        );
        let results = run_cpu(&study, 4, None);
        for o in &results.outcomes {
            let m = o.segments[0];
            assert_close(m.fn_min, lin.fn_static, 1e-9, &format!("{file}: fn_min"));
            assert_close(m.fn_max, lin.fn_static, 1e-9, &format!("{file}: fn_max"));
            assert!(!m.lost);
        }
    }
}

/// Largest |E(t) − E(0)| over the free segment, relative to the peak kinetic energy.
/// The largest energy drift over the free segment relative to the peak
/// kinetic energy, through the engine's own loop (`walk_variant`: the static
/// start, the phase clock and the lane kernel's step functions, as in a run).
fn free_decay_drift(time_step: &str) -> f64 {
    let study = load_edited(
        "validation/case4-free-decay.toml",
        "time_step = 1.0e-3",
        &format!("time_step = {time_step}"),
    );
    let vm = study.variant_model(&study.nominal_sample());
    let free = &vm.segments[1];
    let mut e0 = None;
    let mut drift: f64 = 0.0;
    let mut kinetic_peak: f64 = 0.0;
    let mut min_force = f64::INFINITY;
    let failure = walk_variant(&study, &vm, |s| {
        let tau = s.t - free.t_start;
        if s.segment == 0 {
            // The rest segment's last step end is the free segment's start.
            e0 = Some(model::mechanical_energy(&vm.machine, free, 0.0, &s.q, &s.v));
            return;
        }
        let e0 = e0.expect("the rest segment comes first");
        drift = drift.max((model::mechanical_energy(&vm.machine, free, tau, &s.q, &s.v) - e0).abs());
        let r = &free.robot;
        let v = s.v;
        kinetic_peak = kinetic_peak.max(0.5 * (r.m1 * v[0] * v[0] + r.m2 * v[1] * v[1] + vm.machine.ms * v[2] * v[2]));
        min_force = min_force.min(s.fn_);
    });
    assert!(failure.is_none());
    assert!(min_force > 0.0, "case 4 must stay in contact (min Fn {min_force})");
    assert!(kinetic_peak > 0.0);
    drift / kinetic_peak
}

/// Case 4: energy is conserved to RK4's order (the drift falls by 2⁴ or more
/// when Δt halves, ~2⁵ for RK4's amplitude error) and is small.
#[test]
fn case4_free_decay_conserves_energy() {
    let coarse = free_decay_drift("1.0e-3");
    let fine = free_decay_drift("5.0e-4");
    let finer = free_decay_drift("2.5e-4");
    assert!(coarse < 1e-2, "drift at dt = 1e-3: {coarse:.3e}");
    assert!(
        coarse / fine > 16.0,
        "order: drift ratio {:.2} (coarse {coarse:.3e}, fine {fine:.3e})",
        coarse / fine
    );
    assert!(
        fine / finer > 16.0,
        "order: drift ratio {:.2} (fine {fine:.3e}, finer {finer:.3e})",
        fine / finer
    );
}

#[test]
fn a_bound_below_the_static_deflection_fails_every_variant_at_the_first_step() {
    // The state starts at the static equilibrium (docs/model.md §7), whose
    // deflection at δ = 0.3 mm is about 1e-4 m; a displacement bound of 1e-9 m
    // is exceeded at the first checked point, the first step end, so every
    // variant fails there: path time Δt (no warm-up), with the bound's reason.
    let study = crate::common::load_edited(
        "validation/case3-static.toml",
        "warmup = 0.0",
        "warmup = 0.0\nmax_displacement = 1.0e-9",
    );
    let results = crate::common::run_cpu(&study, 4, Some(1));
    for outcome in &results.outcomes {
        let failure = outcome.failure.expect("every variant fails");
        assert_eq!(failure.reason(), "displacement bound exceeded");
        assert!(
            (failure.time() - study.solver.time_step).abs() < 1e-15,
            "failed at {} s, expected the first step end {} s",
            failure.time(),
            study.solver.time_step
        );
        assert!(outcome.segments.is_empty(), "a failed variant has no metrics");
    }
}

/// The nonlinear static start (docs/model.md §7) across the allowed cover
/// laws, against an independent root. With F = kt·pⁿ the balance
/// K q = s·F·h + S0·e3 gives q = K⁻¹(s·F·h + S0·e3), so the penetration
/// p = δ0 − g·q solves the scalar equation
/// φ(p) = p + s·(gᵀK⁻¹h)·kt·pⁿ − (δ0 − S0·gᵀK⁻¹e3) = 0, increasing in p
/// when s·gᵀK⁻¹h > 0: bisection on [0, δ0 − S0·gᵀK⁻¹e3] finds it to the
/// last bits. The static force of `linearise` must be kt·pⁿ of that root,
/// for covers from soft to the stiff end (kt up to 1e12 N/mⁿ, n from 1 to
/// 3; kt = 1.2e7 at δ = 0.6 mm and 3e7 at 0.3 mm among them, where a wrong
/// Newton tangent fails to converge) and intersections from 10 µm to 10 mm.
#[test]
fn the_nonlinear_static_start_is_the_root_of_the_balance_everywhere() {
    let study = load("validation/case3-static-nonlinear.toml");
    let sample = study.nominal_sample();
    let robot = study.robot(0, &sample);
    let geo = study.geometry(0, &sample);
    let base = study.machine(&sample);
    let k = model::stiffness_matrix(&robot, base.ks);
    let k_inv = k.try_inverse().expect("K is regular");
    let (g, h) = (nalgebra::Vector3::from(geo.g), nalgebra::Vector3::from(geo.h));
    let c1 = geo.s * g.dot(&(k_inv * h));
    let c0 = base.s0 * g.dot(&(k_inv * nalgebra::Vector3::new(0.0, 0.0, 1.0)));
    assert!(c1 > 0.0, "φ increases with p");
    let mut checked = 0;
    let mut failures = Vec::new();
    for kt in [1e3, 1e5, 2e6, 1.2e7, 3e7, 1e9, 1e12] {
        for n in [1.0, 1.2, 1.5, 2.0, 2.5, 3.0] {
            for delta0 in [1e-5, 1e-4, 3e-4, 6e-4, 2e-3, 1e-2] {
                let reach = delta0 - c0;
                if reach <= 0.0 {
                    continue; // out of contact: the free balance, tested elsewhere
                }
                let root = crate::common::rising_root(|p| p + c1 * kt * p.powf(n) - reach, 0.0, reach);
                let want = kt * root.powf(n);
                let mut machine = base.clone();
                machine.kt = kt;
                machine.exponent = n;
                let got = linearise(&machine, &robot, &geo, delta0).fn_static;
                // The engine's penetration is δ0 − g·q, a difference known to
                // a few hundred ulps of δ0 (1e-13·δ0); that much of p, through
                // the tangent n·kt·pⁿ⁻¹, bounds the force's rounding on top
                // of 1e-9 of it.
                let rounding = n * kt * root.powf(n - 1.0) * 1e-13 * delta0;
                if (got - want).abs() > 1e-9 * want + rounding {
                    failures.push(format!(
                        "kt = {kt:e}, n = {n}, δ0 = {delta0:e}: static force {got} N, root of the balance {want} N"
                    ));
                }
                checked += 1;
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!(checked > 200, "{checked} cover laws checked");
}
