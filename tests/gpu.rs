//! The GPU engine against the CPU engine and against physics: struct layouts
//! against naga's reflection, every WGSL model function against its f64 twin,
//! docs/model.md §11 on the GPU, CPU/GPU agreement on every study, long-path
//! accuracy of phases and sums, and the fault paths.

use std::collections::HashMap;
use std::f64::consts::TAU;
use std::process::Command;

use bytemuck::{Pod, Zeroable};
use grindmc::app::{sample_variants, simulate};
use grindmc::engine::cpu::CpuEngine;
use grindmc::engine::gpu::layout::{self, fixed_phase, MachineParams, SegmentParams};
use grindmc::engine::gpu::shared::{self, Access, BINDINGS};
use grindmc::engine::gpu::{machine_params, segment_params};
use grindmc::engine::{Engine, FallbackEngine};
use grindmc::model::loss::{ContactLaw, LossRuns, StepEnds};
use grindmc::model::VariantOutcome;
use grindmc::model::{self, Excitation, Geometry, Machine, Robot, Segment};
use grindmc::sampling::{open_uniform, variant_stream};
use grindmc::stats::{wilson_interval, Z95};
use grindmc::study::Study;

use crate::common::{load, load_edited, study_path};
use crate::gpu_support;

const MODEL_SOURCE: &str = include_str!("../kernels/model.wgsl");
const TWINS_SOURCE: &str = include_str!("wgsl/model_twins.wgsl");

/// Member offsets and sizes of every named struct naga reflects from `source`.
fn reflect(source: &str) -> HashMap<String, (Vec<(String, u32)>, u32)> {
    let module = naga::front::wgsl::parse_str(source).expect("WGSL parses");
    let mut out = HashMap::new();
    for (_, ty) in module.types.iter() {
        if let (Some(name), naga::TypeInner::Struct { members, span }) = (&ty.name, &ty.inner) {
            let members = members
                .iter()
                .map(|m| (m.name.clone().unwrap_or_default(), m.offset))
                .collect();
            out.insert(name.clone(), (members, *span));
        }
    }
    out
}

macro_rules! assert_layout {
    ($reflected:expr, $wgsl:literal, $host:ty, [$($field:ident),* $(,)?]) => {{
        let (members, span) = $reflected.get($wgsl).unwrap_or_else(|| panic!("struct {} in WGSL", $wgsl));
        assert_eq!(*span as usize, size_of::<$host>(), "size of {}", $wgsl);
        let host: Vec<(String, u32)> = vec![$((stringify!($field).to_string(), core::mem::offset_of!($host, $field) as u32)),*];
        assert_eq!(members, &host, "member offsets of {}", $wgsl);
    }};
}

/// The host's binding table (layout and bind group are built from it) and
/// the workgroup size against the kernel's own declarations.
#[test]
fn bindings_and_workgroup_size_match_naga_reflection() {
    let module = naga::front::wgsl::parse_str(&shared::shader_source()).expect("WGSL parses");
    let mut declared: Vec<(String, u32, u32, Access)> = module
        .global_variables
        .iter()
        .filter_map(|(_, g)| {
            let binding = g.binding.as_ref()?;
            let access = match g.space {
                naga::AddressSpace::Uniform => Access::Uniform,
                naga::AddressSpace::Storage { access } if access.contains(naga::StorageAccess::STORE) => {
                    Access::ReadWrite
                }
                naga::AddressSpace::Storage { .. } => Access::ReadOnly,
                other => panic!("unexpected address space {other:?}"),
            };
            Some((
                g.name.clone().unwrap_or_default(),
                binding.group,
                binding.binding,
                access,
            ))
        })
        .collect();
    declared.sort_by_key(|d| d.2);
    let host: Vec<(String, u32, u32, Access)> = BINDINGS
        .iter()
        .map(|b| (b.name.to_string(), 0, b.binding, b.access))
        .collect();
    assert_eq!(declared, host, "WGSL bindings against shared::BINDINGS");
    let entry = module
        .entry_points
        .iter()
        .find(|e| e.name == "integrate")
        .expect("entry point integrate");
    assert_eq!(entry.workgroup_size, [shared::WORKGROUP, 1, 1]);
}

/// The kernel holds the harmonics in unrolled registers (llvmpipe ends an
/// invocation after 65 535 loop iterations, so the step loop is the only
/// loop): one `load_harmonic` and one `if (nh > k)` block per harmonic, as
/// many as `shared::MAX_HARMONICS` says, or a harmonic would be dropped.
#[test]
fn the_unrolled_harmonics_are_as_many_as_max_harmonics() {
    let kernel = include_str!("../kernels/integrate.wgsl");
    let loads = kernel.matches("load_harmonic(i, ").count() as u32;
    let blocks = (0..8).filter(|k| kernel.contains(&format!("if (nh > {k}u)"))).count() as u32;
    assert_eq!(loads, shared::MAX_HARMONICS, "harmonic registers loaded");
    assert_eq!(blocks, shared::MAX_HARMONICS, "harmonic blocks in the step loop");
}

#[test]
fn host_structs_match_naga_reflection() {
    let r = reflect(&shared::shader_source());
    assert_layout!(
        r,
        "Machine",
        layout::MachineParams,
        [
            ms,
            ks,
            ds,
            kt,
            dt,
            exponent,
            s0,
            eccentricity,
            kappa,
            _pad0,
            _pad1,
            _pad2
        ]
    );
    assert_layout!(
        r,
        "Segment",
        layout::SegmentParams,
        [
            m1,
            m2,
            k1,
            k2,
            d1,
            d2,
            g0,
            g1,
            g2,
            h0,
            h1,
            h2,
            s,
            omega,
            delta_start,
            delta_rate,
            phase_step_lo,
            phase_step_hi,
            phase_half_lo,
            phase_half_hi
        ]
    );
    assert_layout!(
        r,
        "Harmonic",
        layout::HarmonicParams,
        [amplitude, step_lo, step_hi, half_lo, half_hi, _pad0, _pad1, _pad2]
    );
    assert_layout!(
        r,
        "VariantState",
        layout::VariantState,
        [
            q0,
            q1,
            q2,
            v0,
            v1,
            v2,
            wheel_lo,
            wheel_hi,
            run,
            failed,
            fail_record,
            fail_step,
            steps_done,
            probe_next,
            impulse,
            impulse_c
        ]
    );
    assert_layout!(r, "Probe", layout::ProbeParams, [segment, step, fraction, _pad0]);
    assert_layout!(
        r,
        "SegmentAccum",
        layout::SegmentAccum,
        [steps, loss, longest, first, fn_min, fn_max, sum, sum_c, sum_sq, sum_sq_c, fn_start, fn_end]
    );
    assert_layout!(
        r,
        "Dispatch",
        layout::DispatchParams,
        [
            n_variants,
            n_records,
            n_harmonics,
            record,
            k_start,
            n_steps,
            metric_slot,
            n_slots,
            grid_width,
            time_step,
            bound,
            one
        ]
    );
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct TwinCase {
    machine: MachineParams,
    seg: SegmentParams,
    tau: f32,
    dt: f32,
    p: f32,
    p_dot: f32,
    q: [f32; 3],
    v: [f32; 3],
    ex: [[f32; 3]; 3],
    _pad: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct TwinResult {
    normal_force: f32,
    pen: [f32; 2],
    wheel: f32,
    acc: [f32; 3],
    q: [f32; 3],
    v: [f32; 3],
    _pad: [f32; 3],
}

/// A random value in [lo, hi], rounded to f32 so both twins see the same input.
fn draw(rng: &mut impl rand::RngCore, lo: f64, hi: f64) -> f64 {
    (lo + (hi - lo) * open_uniform(rng)) as f32 as f64
}

fn f32_exact(x: f64) -> f64 {
    x as f32 as f64
}

const LOSS_TWINS_SOURCE: &str = include_str!("wgsl/loss_twins.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct LossCase {
    machine: MachineParams,
    k: f32,
    h: f32,
    ends: [f32; 4],
    runs: [f32; 4],
    _pad: [f32; 2],
}

/// The contact law of a machine (kt, dt, n) as the loss measure takes it.
fn law_of(m: &Machine) -> ContactLaw<f64> {
    ContactLaw {
        kt: m.kt,
        dt: m.dt,
        exponent: m.exponent,
        linear: m.exponent == 1.0,
    }
}

/// The kernel's loss measure of one step (`loss_step`, kernels/model.wgsl)
/// against the host's (`LossRuns::step`, src/model/loss.rs): a loss that
/// starts and ends inside one step whose ends are in contact (0.4 steps, by
/// a parabola the interpolant reproduces), a crossing into loss, a step in
/// loss throughout, and random steps around contact with linear and
/// nonlinear laws and open runs. f32 against f64: where a margin at one of
/// the eighths lies within 1e-3 of its scale from zero, the two may put it
/// on different sides, and the case is not compared.
#[test]
fn wgsl_loss_between_step_ends_matches_its_f64_twin() {
    let Some((device, queue)) = gpu_support::device("wgsl loss twins") else {
        return;
    };
    let base = Machine {
        ms: 8.0,
        ks: 3e5,
        ds: 500.0,
        kt: 1e5,
        dt: 0.0,
        exponent: 1.0,
        s0: 0.0,
        eccentricity: 0.0,
        kappa: 0.0,
        mu: 0.3,
        harmonics: Vec::new(),
        removal_rate: None,
    };
    let h = 1e-4;
    // p(t) = (t − h/2)² − (0.2h)²: negative for 0.4 of the step around its middle.
    let dip = |t: f64| (t - 0.5 * h).powi(2) - (0.2 * h).powi(2);
    let dip_rate = |t: f64| 2.0 * (t - 0.5 * h);
    let mut inputs: Vec<(Machine, f64, [f64; 4], LossRuns)> = vec![
        (
            base.clone(),
            3.0,
            [dip(0.0), dip_rate(0.0), dip(h), dip_rate(h)],
            LossRuns::default(),
        ),
        (base.clone(), 0.0, [2e-6, 0.0, -2e-6, 0.0], LossRuns::default()),
        (
            base.clone(),
            5.0,
            [-1e-5, 0.0, -1e-5, 0.0],
            LossRuns {
                loss: 1.5,
                run: 1.5,
                longest: 1.5,
                first: 3.5,
            },
        ),
    ];
    let mut rng = variant_stream(2027, 0);
    while inputs.len() < 4096 {
        let mut m = base.clone();
        m.kt = draw(&mut rng, 1e4, 3e5);
        m.dt = draw(&mut rng, 0.0, 300.0);
        m.exponent = if inputs.len().is_multiple_of(3) {
            1.0
        } else {
            draw(&mut rng, 1.0, 1.6)
        };
        let ends = [
            draw(&mut rng, -4e-6, 4e-6),
            draw(&mut rng, -0.1, 0.1),
            draw(&mut rng, -4e-6, 4e-6),
            draw(&mut rng, -0.1, 0.1),
        ];
        let open = draw(&mut rng, 0.0, 1.0) < 0.5;
        let runs = LossRuns {
            loss: if open { 2.25 } else { 0.0 },
            run: if open { 0.75 } else { 0.0 },
            longest: if open { 1.5 } else { 0.0 },
            first: if open { 1.0 } else { LossRuns::NONE },
        };
        let law = law_of(&m);
        let e = StepEnds::of(&law, (ends[0], ends[1]), (ends[2], ends[3]));
        let margins: Vec<f64> = (0..=8)
            .map(|i| {
                let (p, v) = e.at(h, i as f64 / 8.0);
                law.margin(p, v)
            })
            .collect();
        let scale = margins.iter().fold(0.0f64, |a, m| a.max(m.abs()));
        if margins.iter().any(|m| m.abs() < 1e-3 * scale) {
            continue;
        }
        inputs.push((m, draw(&mut rng, 0.0, 50.0).floor(), ends, runs));
    }
    let cases: Vec<LossCase> = inputs
        .iter()
        .map(|(m, k, e, r)| LossCase {
            machine: machine_params(m),
            k: *k as f32,
            h: h as f32,
            ends: e.map(|x| x as f32),
            runs: [r.loss as f32, r.run as f32, r.longest as f32, r.first as f32],
            _pad: [0.0; 2],
        })
        .collect();
    let source = format!("{MODEL_SOURCE}\n{LOSS_TWINS_SOURCE}");
    let n = cases.len();
    let out = gpu_support::run(
        &device,
        &queue,
        &source,
        "loss_twins",
        &[bytemuck::cast_slice(&cases)],
        &vec![0u8; n * 16],
        (n as u32).div_ceil(64),
        1,
    );
    let results: Vec<[f32; 4]> = bytemuck::pod_collect_to_vec(&out);
    let mut crossings = 0;
    for (i, ((m, k, e, r), g)) in inputs.iter().zip(&results).enumerate() {
        let law = law_of(m);
        let mut cpu = *r;
        cpu.step(*k, &StepEnds::of(&law, (e[0], e[1]), (e[2], e[3])), &law, h);
        let gpu = [g[0] as f64, g[1] as f64, g[2] as f64, g[3] as f64];
        for (what, a, b) in [
            ("loss", gpu[0], cpu.loss),
            ("run", gpu[1], cpu.run),
            ("longest", gpu[2], cpu.longest),
            ("first", gpu[3], cpu.first),
        ] {
            assert!(
                (a - b).abs() <= 2e-3,
                "case {i}: {what}: GPU {a} vs CPU {b} ({m:?}, k {k}, ends {e:?}, runs {r:?})"
            );
        }
        crossings += (cpu.loss != r.loss && cpu.loss - r.loss < 1.0) as usize;
    }
    // The analytic cases, on both engines: the dip's 0.4 steps from 3.3
    // (a chord moves each root by at most 0.0098 of a step here); the
    // crossing of ±2e-6 with flat ends at the step's middle; a whole step
    // added to an open run.
    let dip_gpu = results[0];
    assert!((dip_gpu[0] as f64 - 0.4).abs() < 0.021, "GPU dip loss {}", dip_gpu[0]);
    assert!((dip_gpu[3] as f64 - 3.3).abs() < 0.011, "GPU dip start {}", dip_gpu[3]);
    assert_eq!(dip_gpu[1], 0.0, "the dip's run closes inside the step");
    assert_eq!(results[1], [0.5, 0.5, 0.5, 0.5]);
    assert_eq!(results[2], [2.5, 2.5, 2.5, 3.5]);
    assert!(
        crossings > 100,
        "only {crossings} random steps cross into or out of loss"
    );
}

#[test]
fn wgsl_model_functions_match_their_f64_twins() {
    let Some((device, queue)) = gpu_support::device("wgsl twins") else {
        return;
    };
    let mut rng = variant_stream(2026, 0);
    let n = 4096;
    let mut cases = Vec::with_capacity(n);
    let mut inputs = Vec::with_capacity(n);
    for k in 0..n {
        let mu = draw(&mut rng, 0.0, 0.6);
        let geometry = model::contact_geometry(
            draw(&mut rng, -1.5, 1.5),
            draw(&mut rng, 0.5, 1.6),
            draw(&mut rng, -0.8, 0.8),
            mu,
        );
        let geometry = Geometry {
            g: geometry.g.map(f32_exact),
            h: geometry.h.map(f32_exact),
            s: f32_exact(geometry.s),
        };
        let machine = Machine {
            ms: draw(&mut rng, 4.0, 12.0),
            ks: draw(&mut rng, 1e5, 5e5),
            ds: draw(&mut rng, 0.0, 1000.0),
            kt: draw(&mut rng, 1e4, 3e5),
            dt: draw(&mut rng, 0.0, 200.0),
            exponent: if k % 3 == 0 { 1.0 } else { draw(&mut rng, 1.0, 1.6) },
            s0: draw(&mut rng, 0.0, 100.0),
            eccentricity: draw(&mut rng, 0.0, 8e-5),
            kappa: draw(&mut rng, 0.0, 1.0),
            mu,
            harmonics: Vec::new(),
            removal_rate: None,
        };
        let seg = Segment {
            steps: 1,
            t_start: 0.0,
            robot: Robot {
                m1: draw(&mut rng, 30.0, 90.0),
                m2: draw(&mut rng, 10.0, 30.0),
                k1: draw(&mut rng, 3e5, 3e6),
                k2: draw(&mut rng, 3e5, 3e6),
                d1: draw(&mut rng, 0.0, 2000.0),
                d2: draw(&mut rng, 0.0, 1000.0),
            },
            geometry,
            omega: draw(&mut rng, 100.0, 300.0),
            phase_start: 0.0,
            delta_start: draw(&mut rng, -5e-4, 1.5e-3),
            delta_rate: draw(&mut rng, -2e-3, 2e-3),
        };
        let ex: [Excitation; 3] = std::array::from_fn(|_| {
            let phi = draw(&mut rng, -3.1, 3.1);
            Excitation {
                sin_phi: f32_exact(phi.sin()),
                cos_phi: f32_exact(phi.cos()),
                harmonic: draw(&mut rng, -3.0, 3.0),
            }
        });
        let q = [
            draw(&mut rng, -2e-4, 2e-4),
            draw(&mut rng, -2e-4, 2e-4),
            draw(&mut rng, -2e-4, 4e-4),
        ];
        let v = [
            draw(&mut rng, -2e-2, 2e-2),
            draw(&mut rng, -2e-2, 2e-2),
            draw(&mut rng, -2e-2, 2e-2),
        ];
        let tau = draw(&mut rng, 0.0, 0.5);
        let dt = draw(&mut rng, 2e-5, 2e-4);
        let p = draw(&mut rng, -5e-4, 1.5e-3);
        let p_dot = draw(&mut rng, -0.05, 0.05);
        let mut record = segment_params(&seg, dt);
        record.phase_step_lo = 0;
        cases.push(TwinCase {
            machine: machine_params(&machine),
            seg: record,
            tau: tau as f32,
            dt: dt as f32,
            p: p as f32,
            p_dot: p_dot as f32,
            q: q.map(|x| x as f32),
            v: v.map(|x| x as f32),
            ex: ex.map(|e| [e.sin_phi as f32, e.cos_phi as f32, e.harmonic as f32]),
            _pad: 0.0,
        });
        inputs.push((machine, seg, tau, dt, p, p_dot, q, v, ex));
    }
    let source = format!("{MODEL_SOURCE}\n{TWINS_SOURCE}");
    let out = gpu_support::run(
        &device,
        &queue,
        &source,
        "twins",
        &[bytemuck::cast_slice(&cases)],
        &vec![0u8; n * size_of::<TwinResult>()],
        (n as u32).div_ceil(64),
        1,
    );
    let results: Vec<TwinResult> = bytemuck::pod_collect_to_vec(&out);
    let close = |gpu: f32, cpu: f64, scale: f64, what: &str, k: usize| {
        let err = (gpu as f64 - cpu).abs();
        assert!(
            err <= 2e-5 * scale + 1e-30,
            "case {k}: {what}: GPU {gpu} vs CPU {cpu} (error {err:.3e}, scale {scale:.3e})"
        );
    };
    for (k, ((machine, seg, tau, dt, p, p_dot, q, v, ex), r)) in inputs.iter().zip(&results).enumerate() {
        let fn_cpu = model::normal_force(machine, *p, *p_dot);
        close(
            r.normal_force,
            fn_cpu,
            machine.kt * p.abs().powf(machine.exponent) + machine.dt * p_dot.abs(),
            "normal_force",
            k,
        );
        let (pen, pen_dot) = model::penetration(machine, seg, *tau, &ex[0], q, v);
        let g = &seg.geometry.g;
        let delta_scale = seg.delta_start.abs()
            + (seg.delta_rate * tau).abs()
            + machine.kappa * machine.eccentricity
            + g.iter().zip(q).map(|(a, b)| (a * b).abs()).sum::<f64>();
        close(r.pen[0], pen, delta_scale, "penetration p", k);
        close(
            r.pen[1],
            pen_dot,
            seg.delta_rate.abs() + machine.kappa * machine.eccentricity * seg.omega + 0.06,
            "penetration p_dot",
            k,
        );
        let wheel = model::wheel_excitation(machine, seg, &ex[0]);
        close(
            r.wheel,
            wheel,
            machine.ms * machine.eccentricity * seg.omega * seg.omega + machine.s0 + 3.0,
            "wheel_excitation",
            k,
        );
        let acc = model::acceleration(machine, seg, *tau, &ex[0], q, v);
        let rb = &seg.robot;
        let force_scale =
            seg.geometry.s * (machine.kt * pen.abs().powf(machine.exponent) + machine.dt * pen_dot.abs()) + wheel.abs();
        let scales = [
            (force_scale + (rb.d1 + 2.0 * rb.d2) * 0.02 + (rb.k1 + 2.0 * rb.k2) * 4e-4) / rb.m1,
            (force_scale + 2.0 * rb.d2 * 0.02 + 2.0 * rb.k2 * 4e-4) / rb.m2,
            (force_scale + machine.ds * 0.02 + machine.ks * 4e-4) / machine.ms,
        ];
        for i in 0..3 {
            close(r.acc[i], acc[i], scales[i], "acceleration", k);
        }
        let (mut q1, mut v1) = (*q, *v);
        model::rk4_step(machine, seg, *tau, *dt, ex, &mut q1, &mut v1);
        for i in 0..3 {
            close(
                r.q[i],
                q1[i],
                q[i].abs() + dt * v[i].abs() + dt * dt * scales[i],
                "rk4_step q",
                k,
            );
            close(r.v[i], v1[i], v[i].abs() + dt * scales[i], "rk4_step v", k);
        }
    }
}

#[test]
fn fixed_point_phases_stay_accurate_over_a_long_path() {
    let Some((device, queue)) = gpu_support::device("phase accumulation") else {
        return;
    };
    // 60 s at Δt = 5e-5 s: 1.2 million steps, for wheel and harmonic speeds.
    let steps = 1_200_000u32;
    let dt = 5e-5;
    let omegas = [TAU * 31.8, TAU * 47.7, TAU * 11.2, TAU * 123.456];
    let starts = [0.0, 1.0, 4.0, -2.5];
    #[repr(C)]
    #[derive(Clone, Copy, Pod, Zeroable)]
    struct PhaseCase {
        step: [u32; 2],
        n: u32,
        _pad: u32,
    }
    #[repr(C)]
    #[derive(Clone, Copy, Pod, Zeroable)]
    struct PhaseState {
        phase: [u32; 2],
        done: u32,
        _pad: u32,
        sin_cos: [f32; 2],
        _pad1: [f32; 2],
    }
    let cases: Vec<PhaseCase> = omegas
        .iter()
        .map(|w| {
            let (lo, hi) = fixed_phase(w * dt);
            PhaseCase {
                step: [lo, hi],
                n: steps,
                _pad: 0,
            }
        })
        .collect();
    let states: Vec<PhaseState> = starts
        .iter()
        .map(|&s| {
            let (lo, hi) = fixed_phase(s);
            PhaseState {
                phase: [lo, hi],
                done: 0,
                _pad: 0,
                sin_cos: [0.0; 2],
                _pad1: [0.0; 2],
            }
        })
        .collect();
    let source = format!("{MODEL_SOURCE}\n{TWINS_SOURCE}");
    let out = gpu_support::run(
        &device,
        &queue,
        &source,
        "phases",
        &[bytemuck::cast_slice(&cases)],
        bytemuck::cast_slice(&states),
        1,
        steps.div_ceil(60_000),
    );
    let got: Vec<PhaseState> = bytemuck::pod_collect_to_vec(&out);
    for ((w, s), st) in omegas.iter().zip(starts).zip(got) {
        assert_eq!(st.done, steps, "every step was taken");
        let exact = s + w * dt * steps as f64;
        let [sin, cos] = st.sin_cos;
        let err = ((sin as f64 - exact.sin()).powi(2) + (cos as f64 - exact.cos()).powi(2)).sqrt();
        assert!(err < 2e-6, "ω = {w}: angle error {err:.3e} rad after {steps} steps");
        // What a plain f32 angle accumulator would do, for scale.
        let mut naive = s as f32;
        for _ in 0..steps {
            naive += (w * dt) as f32;
        }
        let naive_err = ((naive as f64).sin() - exact.sin()).abs();
        eprintln!("ω = {w:.1} rad/s: fixed-point error {err:.2e} rad, f32 accumulation error {naive_err:.2e}");
    }
}

#[test]
fn compensated_sum_survives_shader_compilation() {
    let Some((device, queue)) = gpu_support::device("compensated sum") else {
        return;
    };
    // A 60 s path at Δt = 5e-5 s: 1.2 million normal-force samples around 50 N.
    let n = 1_200_000usize;
    let terms: Vec<f32> = (0..n)
        .map(|k| (50.0 + 20.0 * (k as f64 * 0.0013).sin() + 3.0 * (k as f64 * 0.17).cos()) as f32)
        .collect();
    let exact: f64 = terms.iter().map(|&x| x as f64).sum();
    let params = [1.0f32, 0.0, 0.0, 0.0];
    let source = format!("{MODEL_SOURCE}\n{TWINS_SOURCE}");
    let state = [0u32; 4];
    let out = gpu_support::run(
        &device,
        &queue,
        &source,
        "sum_terms",
        &[bytemuck::cast_slice(&terms), bytemuck::cast_slice(&params)],
        bytemuck::cast_slice(&state),
        1,
        (n as u32).div_ceil(60_000),
    );
    let sums: Vec<f32> = bytemuck::pod_collect_to_vec(&out);
    assert_eq!(sums[3].to_bits() as usize, n, "every term was added");
    let compensated = sums[0] as f64 - sums[1] as f64;
    let naive = sums[2] as f64;
    let rel = (compensated - exact).abs() / exact;
    let naive_rel = (naive - exact).abs() / exact;
    eprintln!("compensated relative error {rel:.3e}, naive f32 {naive_rel:.3e}");
    assert!(rel < 1e-6, "compensated sum relative error {rel:.3e}");
    // The compensation must actually have worked (a naive sum is far worse here).
    assert!(
        naive_rel > 10.0 * rel.max(1e-9),
        "naive {naive_rel:.3e} vs compensated {rel:.3e}"
    );
}

fn gpu_run(study: &Study, variants: u64) -> Option<Vec<VariantOutcome>> {
    let engine = gpu_support::engine(&study.name)?;
    let results = simulate(study, &engine, study.seed, variants, false).expect("GPU run");
    Some(results.outcomes)
}

fn assert_rel(gpu: f64, expected: f64, rel: f64, what: &str) {
    let err = (gpu - expected).abs() / expected.abs();
    assert!(
        err <= rel,
        "{what}: GPU {gpu} vs {expected} (relative {err:.3e} > {rel:.1e})"
    );
}

#[test]
fn gpu_case1_frequency_response() {
    let study = load("validation/case1-frequency-response.toml");
    let Some(outcomes) = gpu_run(&study, study.variants) else {
        return;
    };
    let s = study.nominal_sample();
    let machine = study.machine(&s);
    let amplitude =
        model::force_amplitude_per_eccentricity(&machine, &study.robot(0, &s), &study.geometry(0, &s), TAU * 40.0)
            * machine.eccentricity;
    for o in &outcomes {
        let m = o.segments[0];
        assert!(!m.lost);
        assert_rel(0.5 * (m.fn_max - m.fn_min), amplitude, 5e-3, "case 1 amplitude");
    }
}

#[test]
fn gpu_case2_onset_of_contact_loss() {
    let study = load("validation/case2-onset.toml");
    let Some(outcomes) = gpu_run(&study, study.variants) else {
        return;
    };
    let s = study.nominal_sample();
    let machine = study.machine(&s);
    let (robot, geo) = (study.robot(0, &s), study.geometry(0, &s));
    let e_crit = model::linearise(&machine, &robot, &geo, 3e-4).fn_static
        / model::force_amplitude_per_eccentricity(&machine, &robot, &geo, TAU * 40.0);
    let e_col = study
        .inputs
        .iter()
        .position(|i| i.key == "machine.eccentricity")
        .unwrap();
    let samples = sample_variants(&study, study.seed, 0..study.variants);
    let mut below = f64::NEG_INFINITY;
    let mut above = f64::INFINITY;
    for (sample, o) in samples.iter().zip(&outcomes) {
        let e = sample.values[e_col];
        if o.segments[0].lost {
            above = above.min(e);
        } else {
            below = below.max(e);
        }
    }
    assert!(below < above, "loss must be monotone in e");
    // f32 shifts the onset by far less than the gap between sampled e.
    assert!(
        below <= e_crit * (1.0 + 1e-4) && e_crit * (1.0 - 1e-4) <= above,
        "{below:e} <= {e_crit:e} <= {above:e}"
    );
    let lost = outcomes.iter().filter(|o| o.segments[0].lost).count() as u64;
    let (lo, hi) = wilson_interval(lost, study.variants, Z95).unwrap();
    let expected = 1.0 - e_crit / 1.5e-4;
    assert!(lo <= expected && expected <= hi);
}

#[test]
fn gpu_case3_static_equilibrium_holds() {
    for file in ["validation/case3-static.toml", "validation/case3-static-nonlinear.toml"] {
        let study = load(file);
        let Some(outcomes) = gpu_run(&study, 4) else { return };
        let s = study.nominal_sample();
        let lin = model::linearise(
            &study.machine(&s),
            &study.robot(0, &s),
            &study.geometry(0, &s),
            study.delta_static(0, &s).0,
        );
        for o in &outcomes {
            let m = o.segments[0];
            assert_rel(m.fn_min, lin.fn_static, 2e-4, file);
            assert_rel(m.fn_max, lin.fn_static, 2e-4, file);
            assert_rel(m.fn_mean, lin.fn_static, 2e-4, file);
        }
    }
}

#[test]
fn gpu_case4_free_decay_matches_the_cpu() {
    let study = load("validation/case4-free-decay.toml");
    let Some(gpu) = gpu_run(&study, 2) else { return };
    let cpu = simulate(&study, &CpuEngine::default(), study.seed, 2, false)
        .unwrap()
        .outcomes;
    for (g, c) in gpu.iter().zip(&cpu) {
        let (g, c) = (g.segments[1], c.segments[1]);
        // Undamped: any energy error of the f32 integration shows in the envelope.
        assert_rel(g.fn_max, c.fn_max, 1e-3, "free decay fn_max");
        assert_rel(g.fn_min, c.fn_min, 1e-3, "free decay fn_min");
        assert_rel(g.impulse, c.impulse, 1e-4, "free decay impulse");
    }
}

/// The largest GPU/CPU difference over the rows compared, in units of the
/// rows' scales.
#[derive(Default)]
struct Worst {
    abs_over_scale: f64,
}

impl Worst {
    fn add(&mut self, gpu: f64, cpu: f64, scale: f64) {
        self.abs_over_scale = self.abs_over_scale.max((gpu - cpu).abs() / scale);
    }
}

/// Per row (variant × segment), every metric of the GPU engine against the
/// CPU engine, at the tolerances the f32 kernel achieves. Why these:
///
/// * The kernel's state is f32 (unit roundoff 6e-8) integrated over up to
///   4·10⁴ steps with f64-exact phases and compensated sums; the penetration
///   `p = δ − g·q` is a difference of two numbers of ~0.3 mm whose f32 error
///   is ~1e-7 of δ, i.e. ~3e-11 m, which is ~3e-6 N at kt = 8e4 N/m. So
///   `fn_min` and `fn_max` are compared with 1e-4 of the row's force scale
///   (`max(fn_max, 1 N)` on the CPU), 30× what f32 arithmetic explains and
///   14× what the engines show (measured on lavapipe, both faucet studies,
///   512 variants: 7.0e-6 of the scale; the test prints it).
/// * `fn_mean` and `impulse` average the same errors over the segment: 2e-5
///   of the scale (measured 3.8e-7).
/// * Where the smallest force of both engines stays above 1e-3 of the
///   scale, neither may lose contact and the loss metrics are exact
///   (`lost` false, zero times, no `first_loss`). Where contact is lost, a
///   step end next to a switch between contact and loss may fall on the
///   other side in f32: `loss_time` may differ by a few steps, and
///   `first_loss` and `longest_loss` by at most 2 steps, unless a force
///   within the margin makes the whole row ambiguous (then only `lost` is
///   checked against the margin).
fn agreement(file: &str, variants: u64) {
    agreement_of(&load(file), file, variants);
}

/// [`agreement`] on a study already loaded, named `file` in messages.
fn agreement_of(study: &Study, file: &str, variants: u64) {
    let study = study.clone();
    let Some(engine) = gpu_support::engine(file) else {
        return;
    };
    let gpu = simulate(&study, &engine, study.seed, variants, false).expect("GPU run");
    let cpu = simulate(&study, &CpuEngine::default(), study.seed, variants, false).expect("CPU run");
    let dt = study.solver.time_step;
    let steps = |x: f64| (x / dt).round();
    let (mut force, mut average) = (Worst::default(), Worst::default());
    let mut rows = 0usize;
    let mut lossy = 0usize;
    for (g, c) in gpu.outcomes.iter().zip(&cpu.outcomes) {
        assert_eq!(
            g.failure.is_some(),
            c.failure.is_some(),
            "{file}: variant {} failed on one engine only",
            g.index
        );
        for (j, (gm, cm)) in g.segments.iter().zip(&c.segments).enumerate() {
            rows += 1;
            let row = format!("{file}: variant {} segment {j}", g.index);
            let scale = cm.fn_max.max(1.0);
            // Impulse is Σ Fn·Δt: its scale is the force scale times the segment's duration.
            let duration = study.segments[j].steps as f64 * dt;
            let extremes = [
                ("fn_min", gm.fn_min, cm.fn_min, scale),
                ("fn_max", gm.fn_max, cm.fn_max, scale),
            ];
            let averages = [
                ("fn_mean", gm.fn_mean, cm.fn_mean, scale),
                ("impulse", gm.impulse, cm.impulse, scale * duration),
            ];
            for (group, tol, worst) in [(extremes, 1e-4, &mut force), (averages, 2e-5, &mut average)] {
                for (what, a, b, unit) in group {
                    worst.add(a, b, unit);
                    assert!((a - b).abs() <= tol * unit, "{row}: {what} {a} (GPU) vs {b} (CPU)");
                }
            }
            let margin = 1e-3 * scale;
            if gm.fn_min > margin && cm.fn_min > margin {
                assert!(!gm.lost && !cm.lost, "{row}: lost with fn_min above the margin");
                assert_eq!(
                    (gm.loss_time, gm.longest_loss, gm.first_loss),
                    (0.0, 0.0, None),
                    "{row}"
                );
                continue;
            }
            lossy += 1;
            if gm.fn_min.max(cm.fn_min) > 0.0 {
                // One engine barely holds contact: only the margin is checked.
                assert!(gm.fn_min.max(cm.fn_min) <= margin, "{row}: lost differs");
                continue;
            }
            let d_first = match (gm.first_loss, cm.first_loss) {
                (Some(a), Some(b)) => (steps(a) - steps(b)).abs(),
                other => panic!("{row}: first_loss {other:?}"),
            };
            assert!(d_first <= 2.0, "{row}: first_loss off by {d_first} steps");
            let d_longest = (steps(gm.longest_loss) - steps(cm.longest_loss)).abs();
            assert!(d_longest <= 2.0, "{row}: longest_loss off by {d_longest} steps");
            let d_time = (steps(gm.loss_time) - steps(cm.loss_time)).abs();
            assert!(
                d_time <= 2.0 + 0.01 * steps(cm.loss_time),
                "{row}: loss_time off by {d_time} steps"
            );
        }
    }
    let surface = surface_agreement(&study, file, &gpu.outcomes, &cpu.outcomes);
    for (j, (gs, cs)) in gpu.stats.iter().zip(&cpu.stats).enumerate() {
        let (glo, ghi) = (gs.p_loss_lo.unwrap(), gs.p_loss_hi.unwrap());
        let (clo, chi) = (cs.p_loss_lo.unwrap(), cs.p_loss_hi.unwrap());
        assert!(
            glo <= cs.p_loss.unwrap()
                && cs.p_loss.unwrap() <= ghi
                && clo <= gs.p_loss.unwrap()
                && gs.p_loss.unwrap() <= chi,
            "{file}: segment {j}: p_loss GPU {:?} vs CPU {:?}",
            gs.p_loss,
            cs.p_loss
        );
    }
    eprintln!(
        "{file}: {rows} rows ({lossy} with contact loss); worst fn_min/fn_max difference {:.2e} of the force scale, fn_mean/impulse {:.2e}{surface}",
        force.abs_over_scale, average.abs_over_scale
    );
}

/// The finished surface on both engines (docs/model.md §16), where the
/// study has `[surface]` (both faucet studies): the impulse at every probe within 2e-5 of the
/// path's impulse (as the sums above), and each segment's error extremes
/// within 0.1 µm. Returns what was checked, for the summary line.
fn surface_agreement(study: &Study, file: &str, gpu: &[VariantOutcome], cpu: &[VariantOutcome]) -> String {
    let Some(layout) = study.surface_layout() else {
        return String::new();
    };
    let (mut probes, mut worst_error) = (0usize, 0.0f64);
    for (g, c) in gpu.iter().zip(cpu).filter(|(g, _)| g.failure.is_none()) {
        assert_eq!(
            g.probes.len(),
            layout.probes.len(),
            "{file}: variant {} probes",
            g.index
        );
        let total = c.probes.last().copied().unwrap_or(0.0).max(1e-9);
        for (k, (a, b)) in g.probes.iter().zip(&c.probes).enumerate() {
            assert!(
                (a - b).abs() <= 2e-5 * total,
                "{file}: variant {} probe {k}: {a} (GPU) vs {b} (CPU) N*s",
                g.index
            );
        }
        probes += g.probes.len();
        for (j, (gm, cm)) in g.segments.iter().zip(&c.segments).enumerate() {
            for (what, a, b) in [
                ("error_min", gm.error_min, cm.error_min),
                ("error_max", gm.error_max, cm.error_max),
            ] {
                match (a, b) {
                    (Some(a), Some(b)) => {
                        worst_error = worst_error.max((a - b).abs());
                        assert!(
                            (a - b).abs() <= 1e-7,
                            "{file}: variant {} segment {j}: {what} {a} vs {b} m",
                            g.index
                        );
                    }
                    (None, None) => {}
                    other => panic!("{file}: variant {} segment {j}: {what} {other:?}", g.index),
                }
            }
        }
    }
    assert!(probes > 0, "{file}: no probe compared");
    format!("; {probes} surface probes, worst error difference {worst_error:.2e} m")
}

#[test]
fn gpu_agrees_with_cpu_on_basin_mixer() {
    agreement("basin-mixer.toml", 512);
}

#[test]
fn gpu_agrees_with_cpu_on_kitchen_spout() {
    agreement("kitchen-spout.toml", 512);
}

/// Every harmonic register of the kernel runs: the basin mixer with as
/// many residual harmonics as the kernel holds (`MAX_HARMONICS`; the
/// faucet studies have one or two), each a few newtons at its own
/// frequency, so a harmonic the kernel dropped or mixed up would move the
/// forces by far more than the agreement's 1e-4 of the force scale.
#[test]
fn gpu_agrees_with_cpu_with_every_harmonic_register_in_use() {
    let path = study_path("basin-mixer.toml");
    let mut text = std::fs::read_to_string(&path).expect("study");
    let have = text.matches("[[machine.harmonics]]").count() as u32;
    let at = text.find("[path]").expect("the path table");
    let extra: String = (have..shared::MAX_HARMONICS)
        .map(|k| {
            format!(
                "[[machine.harmonics]]\namplitude = {:.1}\nfrequency = {:.1}\n\n",
                1.5 + 0.5 * k as f64,
                19.0 + 7.3 * k as f64
            )
        })
        .collect();
    assert!(!extra.is_empty(), "the study already fills every register");
    text.insert_str(at, &extra);
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("harmonics.toml");
    std::fs::write(&file, text).expect("write");
    let study = Study::load(&file).expect("the study with every harmonic");
    assert_eq!(study.machine.harmonics.len() as u32, shared::MAX_HARMONICS);
    agreement_of(&study, "basin-mixer.toml with every harmonic", 256);
}

/// impulse, fn_mean and fn_rms within 1e-4 relative of the f64 engine over a
/// 60 s path at Δt = 5e-5 s (1.2 million steps), with wheel and harmonics running.
#[test]
fn gpu_sums_stay_accurate_over_a_60_s_path() {
    let text = std::fs::read_to_string(study_path("validation/case1-frequency-response.toml")).unwrap();
    let text = text
        .replace("time_step = 1.0e-4", "time_step = 5.0e-5")
        .replace("warmup = 3.0", "warmup = 1.0")
        .replace("duration = 0.5", "duration = 60.0")
        .replace(
            "kappa = 1.0\n",
            "kappa = 1.0\n\n[[machine.harmonics]]\namplitude = 2.0\nfrequency = 12.3\n",
        );
    let study = Study::parse(&study_path("validation/long-path.toml"), &text, "long".into()).expect("valid");
    assert_eq!(study.segments[0].steps, 1_200_000);
    let Some(gpu) = gpu_run(&study, 4) else { return };
    let cpu = simulate(&study, &CpuEngine::default(), study.seed, 4, false)
        .unwrap()
        .outcomes;
    for (g, c) in gpu.iter().zip(&cpu) {
        let (g, c) = (g.segments[0], c.segments[0]);
        assert_rel(g.impulse, c.impulse, 1e-4, "impulse over 60 s");
        assert_rel(g.fn_mean, c.fn_mean, 1e-4, "fn_mean over 60 s");
        assert_rel(g.fn_rms, c.fn_rms, 1e-4, "fn_rms over 60 s");
        // The phases kept their accuracy: the envelope matches too.
        assert_rel(g.fn_max, c.fn_max, 1e-3, "fn_max over 60 s");
        assert_rel(g.fn_min, c.fn_min, 1e-3, "fn_min over 60 s");
    }
}

#[test]
fn gpu_failures_are_detected_per_variant() {
    // A bound below the static deflection fails every variant during warm-up
    // or the first steps, without stopping the run.
    let study = load_edited(
        "validation/case3-static.toml",
        "warmup = 0.0",
        "warmup = 0.0\nmax_displacement = 1.0e-5",
    );
    let Some(gpu) = gpu_run(&study, 8) else { return };
    let cpu = simulate(&study, &CpuEngine::default(), study.seed, 8, false)
        .unwrap()
        .outcomes;
    for (g, c) in gpu.iter().zip(&cpu) {
        assert!(g.failure.is_some() && c.failure.is_some());
        assert_eq!(g.failure.unwrap().reason(), c.failure.unwrap().reason());
        assert!((g.failure.unwrap().time() - c.failure.unwrap().time()).abs() < 1e-9);
    }
}

#[test]
fn fallback_finishes_on_the_cpu_when_the_gpu_fails() {
    let Some(mut gpu) = gpu_support::engine("fallback") else {
        return;
    };
    let study = load("kitchen-spout.toml");
    gpu.max_batch = Some(8);
    gpu.fail_after_batches = Some(1);
    let engine = FallbackEngine::new(gpu, CpuEngine::default());
    let results = simulate(&study, &engine, study.seed, 24, false).expect("the run completes");
    assert_eq!(results.outcomes.len(), 24);
    assert!(results.outcomes.iter().enumerate().all(|(k, o)| o.index == k as u64));
    let info = engine.info();
    assert_eq!(info.backend, "gpu+cpu");
    assert!(info.device.contains("for 8 variants"), "{}", info.device);
    let cpu = simulate(&study, &CpuEngine::default(), study.seed, 24, false).unwrap();
    assert_eq!(
        results.outcomes[8..],
        cpu.outcomes[8..],
        "the CPU part is the CPU engine's"
    );
}

#[test]
fn backend_gpu_without_an_adapter_fails_cleanly_and_auto_uses_the_cpu() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let study = study_path("validation/case3-static.toml");
    // No adapter is visible when wgpu may only use a backend this platform lacks.
    let run = |backend: &str| {
        Command::new(env!("CARGO_BIN_EXE_grindmc"))
            .args([
                "run",
                study.to_str().unwrap(),
                "--variants",
                "2",
                "--backend",
                backend,
                "--out",
                out.to_str().unwrap(),
            ])
            .env("WGPU_BACKEND", "metal")
            .output()
            .unwrap()
    };
    let gpu = run("gpu");
    let stderr = String::from_utf8_lossy(&gpu.stderr);
    assert_eq!(gpu.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.contains("--backend gpu") && stderr.contains("no GPU adapter"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"));
    assert!(!out.exists(), "no output after a GPU failure");
    let auto = run("auto");
    let stderr = String::from_utf8_lossy(&auto.stderr);
    assert_eq!(auto.status.code(), Some(0), "{stderr}");
    assert_eq!(
        stderr.lines().filter(|l| l.contains("using the CPU engine")).count(),
        1,
        "{stderr}"
    );
    assert!(out.join("segments.parquet").exists());
}

#[test]
fn two_dimensional_grid_gives_the_same_results() {
    // Past 65 535 workgroups the kernel runs on a 2-D grid; force it here with
    // a grid 2 workgroups wide (5 rows for 600 variants, the last one partial).
    let Some(mut gpu) = gpu_support::engine("2-D grid") else {
        return;
    };
    let study = load("basin-mixer.toml");
    let flat = simulate(&study, &gpu, study.seed, 600, false).unwrap();
    gpu.max_grid_width = Some(2);
    let grid = simulate(&study, &gpu, study.seed, 600, false).unwrap();
    assert_eq!(flat.outcomes, grid.outcomes);
}
