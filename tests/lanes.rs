//! The lane-parallel CPU engine: every kernel bit-identical to the scalar
//! one, the rotation-updated phases against `sin`/`cos` over a 60 s path,
//! and the operation counter behind the FLOP figure.

use grindmc::engine::cpu::{integrate_segment, walk_pack, CpuEngine, CpuKernel};
use grindmc::engine::{Control, Engine};
use grindmc::model::VariantOutcome;
use grindmc::model::{self, Coefficients, Counted, PhaseClock, Real, VariantModel};
use grindmc::sampling::{sample_variant, Sample};
use grindmc::study::Study;

use crate::common::load;

fn outcomes(study: &Study, kernel: CpuKernel, samples: &[Sample]) -> Vec<VariantOutcome> {
    let engine = CpuEngine {
        threads: Some(2),
        kernel,
    };
    engine
        .integrate(study, samples, Control::unattended())
        .expect("CPU run")
}

fn samples(study: &Study, n: u64) -> Vec<Sample> {
    (0..n).map(|i| sample_variant(study, study.seed, i)).collect()
}

/// Every kernel this CPU runs gives the scalar kernel's outcomes bit for bit,
/// with a variant count that leaves a partial last pack.
fn assert_kernels_identical(study: &Study, n: u64) {
    let samples = samples(study, n);
    let reference = outcomes(study, CpuKernel::Scalar, &samples);
    let mut tried = 0;
    for kernel in CpuKernel::ALL
        .into_iter()
        .filter(|k| k.available() && *k != CpuKernel::Scalar)
    {
        tried += 1;
        let lanes = outcomes(study, kernel, &samples);
        assert_eq!(lanes.len(), reference.len());
        for (a, b) in lanes.iter().zip(&reference) {
            assert_eq!(
                a,
                b,
                "{}: kernel {} differs from the scalar kernel",
                study.name,
                kernel.name()
            );
        }
    }
    assert!(tried >= 1, "the portable kernel runs everywhere");
}

#[test]
fn every_kernel_matches_the_scalar_kernel_bit_for_bit() {
    assert_kernels_identical(&load("basin-mixer.toml"), 37);
    assert_kernels_identical(&load("kitchen-spout.toml"), 21);
}

/// The nonlinear contact law (`pow` per lane) and harmonics-free studies.
#[test]
fn lanes_match_with_the_nonlinear_contact_law() {
    assert_kernels_identical(&load("validation/case3-static-nonlinear.toml"), 5);
    assert_kernels_identical(&load("validation/case2-onset.toml"), 9);
}

/// Lanes that fail (displacement bound) are reported like the scalar kernel
/// reports them, and do not disturb the other lanes of their pack.
#[test]
fn failed_lanes_match_the_scalar_kernel() {
    let mut study = load("basin-mixer.toml");
    let samples = samples(&study, 40);
    // A displacement bound at the median of the variants' largest |q|.
    let mut peaks: Vec<f64> = samples
        .iter()
        .map(|s| {
            let vm = study.variant_model(&s.values);
            let mut peak = 0.0f64;
            walk_pack::<f64>(&study, &[&vm], |step| {
                peak = peak.max(step.q.iter().map(|x| x * x).sum::<f64>().sqrt());
            });
            peak
        })
        .collect();
    peaks.sort_by(f64::total_cmp);
    study.solver.max_displacement = peaks[20];
    let reference = outcomes(&study, CpuKernel::Scalar, &samples);
    let failed = reference.iter().filter(|o| o.failure.is_some()).count();
    assert!(
        failed > 0 && failed < reference.len(),
        "the bound must fail some variants, not all ({failed} of {})",
        reference.len()
    );
    for kernel in CpuKernel::ALL.into_iter().filter(|k| k.available()) {
        assert_eq!(
            outcomes(&study, kernel, &samples),
            reference,
            "kernel {}",
            kernel.name()
        );
    }
}

/// One variant with the first contact segment of the default study
/// stretched to 60 s (and no other segment).
fn sixty_second_variant(study: &Study) -> VariantModel {
    let mut vm = study.variant_model(&sample_variant(study, study.seed, 3).values);
    let first_contact = study
        .segments
        .iter()
        .position(|s| s.expect_contact)
        .expect("a contact segment");
    vm.segments.drain(..first_contact);
    vm.segments.truncate(1);
    vm.segments[0].steps = (60.0 / study.solver.time_step).round() as usize;
    vm.segments[0].delta_rate = 0.0;
    vm
}

/// The phases advanced by rotations stay within a few units in the last
/// place of `sin`/`cos` of the angles over 60 s (600 000 steps): the error is
/// bounded by the re-synchronisation, not accumulated over the path.
#[test]
fn rotation_phases_stay_exact_over_sixty_seconds() {
    let study = load("basin-mixer.toml");
    let vm = sixty_second_variant(&study);
    let seg = &vm.segments[0];
    let dt = study.solver.time_step;
    assert!(
        !vm.machine.harmonics.is_empty(),
        "the default study has harmonics to check"
    );
    let parts = [(&vm.machine, seg)];
    let mut clock = PhaseClock::<f64>::new(&parts, dt);
    let scale: f64 = vm.machine.harmonics.iter().map(|h| h.amplitude.abs()).sum();
    let (mut wheel_err, mut harmonic_err) = (0.0f64, 0.0f64);
    for k in 0..seg.steps {
        let ex = clock.step(k);
        for (stage, tau) in [k as f64 * dt, (k as f64 + 0.5) * dt, (k + 1) as f64 * dt]
            .into_iter()
            .enumerate()
        {
            let exact = model::excitation(&vm.machine, seg, tau);
            wheel_err = wheel_err
                .max((ex[stage].sin_phi - exact.sin_phi).abs())
                .max((ex[stage].cos_phi - exact.cos_phi).abs());
            harmonic_err = harmonic_err.max((ex[stage].harmonic - exact.harmonic).abs() / scale);
        }
    }
    // The direct values carry the rounding of their own arguments (ω·t is
    // ~1e4 rad at 60 s: an ulp is ~2e-12); the rotations add ~1e-13 between
    // re-synchronisations. Allowed: 4 ulp of the largest angle + 1e-13.
    eprintln!("60 s: wheel max |error| {wheel_err:.3e}, harmonics {harmonic_err:.3e}");
    let t_end = seg.steps as f64 * dt;
    let wheel_angle = seg.phase_start.abs() + seg.omega.abs() * t_end;
    let harmonic_angle = vm
        .machine
        .harmonics
        .iter()
        .map(|h| h.omega.abs() * (seg.t_start + t_end).abs() + h.phase.abs())
        .fold(0.0, f64::max);
    let allowed = |angle: f64| 4.0 * angle * f64::EPSILON + 1e-13;
    assert!(
        wheel_err < allowed(wheel_angle),
        "wheel angle: max |error| {wheel_err:.3e}"
    );
    assert!(
        harmonic_err < allowed(harmonic_angle),
        "harmonics: max relative error {harmonic_err:.3e}"
    );
}

/// Over the same 60 s path, the engine's force history (rotations) and the
/// direct reference (`sin`/`cos` at every RK4 stage) agree to 1e-9 relative
/// in every metric the engine reduces.
#[test]
fn rotation_engine_matches_the_direct_reference_over_sixty_seconds() {
    let study = load("basin-mixer.toml");
    let vm = sixty_second_variant(&study);
    let seg = &vm.segments[0];
    let dt = study.solver.time_step;

    let (mut sum, mut min, mut max, mut zeros) = (0.0, f64::INFINITY, 0.0f64, 0u64);
    let failures = walk_pack::<f64>(&study, &[&vm], |s| {
        sum += s.fn_;
        min = min.min(s.fn_);
        max = max.max(s.fn_);
        zeros += (s.fn_ == 0.0) as u64;
    });
    assert!(failures[0].is_none());

    let (mut q, mut v) = vm.initial_state();
    let bound = study.solver.max_displacement;
    assert!(integrate_segment(&vm.machine, &vm.warmup, dt, bound, &mut q, &mut v, |_, _, _, _| {}).is_none());
    let (mut d_sum, mut d_min, mut d_max, mut d_zeros) = (0.0, f64::INFINITY, 0.0f64, 0u64);
    let failure = integrate_segment(&vm.machine, seg, dt, bound, &mut q, &mut v, |tau, q, v, ex| {
        let (p, p_dot) = model::penetration(&vm.machine, seg, tau, ex, q, v);
        let f = model::normal_force(&vm.machine, p, p_dot);
        d_sum += f;
        d_min = d_min.min(f);
        d_max = d_max.max(f);
        d_zeros += (f == 0.0) as u64;
    });
    assert!(failure.is_none());
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-300);
    eprintln!(
        "60 s: impulse rel {:.3e}, fn_max rel {:.3e}, fn_min {min} vs {d_min}, zero steps {zeros} vs {d_zeros}",
        rel(sum, d_sum),
        rel(max, d_max)
    );
    assert!(d_sum > 0.0 && d_max > d_min);
    assert!(rel(sum, d_sum) < 1e-9, "impulse: {sum} vs {d_sum}");
    assert!(rel(max, d_max) < 1e-9, "fn_max: {max} vs {d_max}");
    assert!((min - d_min).abs() < 1e-9 * d_max, "fn_min: {min} vs {d_min}");
    assert_eq!(zeros, d_zeros, "steps without contact");
}

/// The operation counter counts what the code does: the linear contact law
/// is a multiplication, a fused multiply-add, two comparisons and two selects,
/// and counted arithmetic gives the same bits as f64.
#[test]
fn operation_counts_follow_the_code() {
    Counted::reset();
    let f = model::normal_force_law(
        Counted(2.0e5),
        Counted(50.0),
        Counted(1.0),
        true,
        Counted(1e-4),
        Counted(-0.1),
    );
    let c = Counted::counts();
    assert_eq!(
        (c.add, c.mul, c.fma, c.compare, c.select, c.pow),
        (0, 1, 1, 2, 2, 0),
        "{c:?}"
    );
    assert_eq!(c.flops(), 3);
    assert_eq!(f.0, model::normal_force_law(2.0e5, 50.0, 1.0, true, 1e-4, -0.1));

    let study = load("basin-mixer.toml");
    let vm = study.variant_model(&study.nominal_sample());
    let parts = [(&vm.machine, &vm.segments[0])];
    let dt = study.solver.time_step;
    let (c64, cc) = (
        Coefficients::<f64>::gather(&parts),
        Coefficients::<Counted>::gather(&parts),
    );
    let (mut clock64, mut clockc) = (
        PhaseClock::<f64>::new(&parts, dt),
        PhaseClock::<Counted>::new(&parts, dt),
    );
    let (q0, _) = vm.initial_state();
    let (mut q, mut v) = (q0, [1e-3, -2e-3, 5e-4]);
    let (mut qc, mut vc) = (q.map(Counted), v.map(Counted));
    for k in 0..10 {
        let tau = k as f64 * dt;
        let (ex64, exc) = (clock64.step(k), clockc.step(k));
        let f64_start = model::normal_force_at(&c64, tau, &ex64[0], &q, &v);
        let fc_start = model::normal_force_at(&cc, Counted::splat(tau), &exc[0], &qc, &vc);
        model::rk4(&c64, tau, dt, &ex64, f64_start, &mut q, &mut v);
        model::rk4(&cc, Counted::splat(tau), dt, &exc, fc_start, &mut qc, &mut vc);
    }
    assert_eq!(qc.map(|x| x.0), q);
    assert_eq!(vc.map(|x| x.0), v);
    let per_step = grindmc::engine::cpu::ops_per_step(&study);
    // Four right-hand sides of ~30 operations each plus the update: hundreds.
    assert!((200..2000).contains(&per_step.flops()), "{per_step:?}");
}

/// A pack whose lanes mix contact exponents (`linear` false) keeps the
/// linear law exactly, `kt·p`, on its lanes with n = 1, and `kt·pⁿ` on the
/// others: the scalar law (`linear` true for n = 1) lane for lane. No
/// study gives such a pack by sampling (a sampled exponent is 1 with
/// probability 0), so it is built here.
#[test]
fn a_pack_of_mixed_exponents_keeps_the_linear_law_on_its_n_one_lanes() {
    use grindmc::model::real::Pack;
    let (kt, p) = (2.0e5, 3.0e-4);
    let exponents = [1.0, 1.5, 1.0, 2.0];
    let force = model::elastic_term(Pack([kt; 4]), Pack(exponents), false, Pack([p; 4]));
    for (lane, n) in exponents.into_iter().enumerate() {
        let got = force.0[lane];
        assert_eq!(
            got,
            model::elastic_term(kt, n, n == 1.0, p),
            "lane {lane}: the scalar law"
        );
        if n == 1.0 {
            assert_eq!(got, kt * p, "lane {lane}: n = 1 exactly");
        } else {
            // The kernels' own pow: within a few ulp of the library's.
            let want = kt * p.powf(n);
            assert!(
                (got - want).abs() <= 4.0 * f64::EPSILON * want,
                "lane {lane}: {got} vs {want}"
            );
        }
    }
}
