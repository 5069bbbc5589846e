//! The CPU engine: f64 RK4 per variant (MODEL.md §7–9), rayon over variants.

use rayon::prelude::*;

use super::{BackendInfo, Engine, EngineError, Failure, SegmentMetrics, VariantOutcome};
use crate::model::{self, Excitation, Machine, Segment, VariantModel, Vec3};
use crate::sampling::Sample;
use crate::study::Study;

/// The f64 reference engine.
#[derive(Clone, Debug, Default)]
pub struct CpuEngine {
    /// Worker threads; `None` uses rayon's default (one per core).
    pub threads: Option<usize>,
}

impl Engine for CpuEngine {
    fn info(&self) -> BackendInfo {
        let threads = self.threads.unwrap_or_else(rayon::current_num_threads);
        BackendInfo {
            backend: "cpu".into(),
            device: format!("CPU, f64, {threads} thread{}", if threads == 1 { "" } else { "s" }),
        }
    }

    fn integrate(
        &self,
        study: &Study,
        samples: &[Sample],
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<Vec<VariantOutcome>, EngineError> {
        let work = || -> Vec<Option<VariantOutcome>> {
            samples
                .par_iter()
                .with_min_len(1)
                .map(|sample| {
                    // After an interrupt the rest of the batch is skipped, not integrated.
                    if crate::interrupt::requested() {
                        return None;
                    }
                    let outcome = integrate_variant(study, sample.index, &study.variant_model(&sample.values));
                    progress(1);
                    Some(outcome)
                })
                .collect()
        };
        let outcomes = match self.threads {
            None => work(),
            Some(n) => rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| EngineError::ThreadPool(e.to_string()))?
                .install(work),
        };
        outcomes
            .into_iter()
            .collect::<Option<Vec<_>>>()
            .ok_or(EngineError::Interrupted)
    }
}

/// Running reduction of Fn over one segment's step ends, MODEL.md §9.
struct Accumulator {
    steps: u64,
    zero_steps: u64,
    run: u64,
    longest_run: u64,
    first_zero: Option<u64>,
    min: f64,
    max: f64,
    sum: f64,
    sum_sq: f64,
}

impl Accumulator {
    fn new() -> Self {
        Accumulator {
            steps: 0,
            zero_steps: 0,
            run: 0,
            longest_run: 0,
            first_zero: None,
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
            sum: 0.0,
            sum_sq: 0.0,
        }
    }

    #[inline]
    fn record(&mut self, fn_: f64) {
        if fn_ == 0.0 {
            self.zero_steps += 1;
            self.run += 1;
            self.longest_run = self.longest_run.max(self.run);
            self.first_zero.get_or_insert(self.steps + 1);
        } else {
            self.run = 0;
        }
        self.steps += 1;
        self.min = self.min.min(fn_);
        self.max = self.max.max(fn_);
        self.sum += fn_;
        self.sum_sq += fn_ * fn_;
    }

    fn finish(&self, machine: &Machine, dt: f64) -> SegmentMetrics {
        let n = self.steps as f64;
        let impulse = self.sum * dt;
        SegmentMetrics {
            lost: self.zero_steps > 0,
            loss_time: self.zero_steps as f64 * dt,
            longest_loss: self.longest_run as f64 * dt,
            first_loss: self.first_zero.map(|k| k as f64 * dt),
            fn_min: self.min,
            fn_max: self.max,
            fn_mean: self.sum / n,
            fn_rms: (self.sum_sq / n).sqrt(),
            ft_max: machine.mu * self.max,
            impulse,
            removal: machine.removal_rate.map(|rate| rate * impulse),
        }
    }
}

/// Checks the state after a step; `time` is the path time of the step end.
#[inline]
fn check_state(q: &Vec3, v: &Vec3, bound: f64, time: f64) -> Option<Failure> {
    let norm = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
    let finite = q.iter().chain(v.iter()).all(|x| x.is_finite());
    if !finite || norm.is_nan() {
        Some(Failure::NonFinite { time })
    } else if norm > bound {
        Some(Failure::Diverged {
            time,
            displacement: norm,
        })
    } else {
        None
    }
}

/// The static start of MODEL.md §7: equilibrium of segment 0, v = 0.
pub fn initial_state(vm: &VariantModel) -> (Vec3, Vec3) {
    let first = &vm.segments[0];
    let q = model::static_equilibrium(&vm.machine, &first.robot, &first.geometry, first.delta_start);
    (q, [0.0; 3])
}

/// Integrates `steps` steps of `seg` from its start, calling `on_step` with
/// the local time, the state and the excitation at each step end; stops at
/// the first failure.
#[inline]
pub fn integrate_segment(
    machine: &Machine,
    seg: &Segment,
    dt: f64,
    bound: f64,
    q: &mut Vec3,
    v: &mut Vec3,
    mut on_step: impl FnMut(f64, &Vec3, &Vec3, &Excitation),
) -> Option<Failure> {
    let mut start = model::excitation(machine, seg, 0.0);
    for k in 0..seg.steps {
        let tau = k as f64 * dt;
        let tau_end = (k + 1) as f64 * dt;
        let end = model::excitation(machine, seg, tau_end);
        let ex = [start, model::excitation(machine, seg, tau + 0.5 * dt), end];
        model::rk4_step(machine, seg, tau, dt, &ex, q, v);
        if let Some(failure) = check_state(q, v, bound, seg.t_start + tau_end) {
            return Some(failure);
        }
        on_step(tau_end, q, v, &end);
        start = end;
    }
    None
}

/// The state at one recorded step end, as [`walk_variant`] reports it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepEnd {
    /// Segment index.
    pub segment: usize,
    /// Path time, s.
    pub t: f64,
    pub q: Vec3,
    pub v: Vec3,
    /// Penetration, m.
    pub p: f64,
    /// Normal force, N.
    pub fn_: f64,
}

/// Integrates one variant (static start, warm-up, every segment; MODEL.md
/// §7–8) and calls `visit` at every recorded step end. The one traversal
/// behind both the metrics and `grindmc trace`.
pub fn walk_variant(study: &Study, vm: &VariantModel, mut visit: impl FnMut(&StepEnd)) -> Option<Failure> {
    let dt = study.solver.time_step;
    let bound = study.solver.max_displacement;
    let machine = &vm.machine;
    let (mut q, mut v) = initial_state(vm);
    if let Some(failure) = integrate_segment(machine, &vm.warmup, dt, bound, &mut q, &mut v, |_, _, _, _| {}) {
        return Some(failure);
    }
    for (j, seg) in vm.segments.iter().enumerate() {
        let failure = integrate_segment(machine, seg, dt, bound, &mut q, &mut v, |tau, q, v, ex| {
            let (p, p_dot) = model::penetration(machine, seg, tau, ex, q, v);
            visit(&StepEnd {
                segment: j,
                t: seg.t_start + tau,
                q: *q,
                v: *v,
                p,
                fn_: model::normal_force(machine, p, p_dot),
            });
        });
        if failure.is_some() {
            return failure;
        }
    }
    None
}

/// Integrates one variant and reduces it to per-segment metrics (MODEL.md §9).
pub fn integrate_variant(study: &Study, index: u64, vm: &VariantModel) -> VariantOutcome {
    let dt = study.solver.time_step;
    let mut accs: Vec<Accumulator> = vm.segments.iter().map(|_| Accumulator::new()).collect();
    match walk_variant(study, vm, |step| accs[step.segment].record(step.fn_)) {
        Some(failure) => VariantOutcome {
            index,
            segments: Vec::new(),
            failure: Some(failure),
        },
        None => VariantOutcome {
            index,
            segments: accs.iter().map(|a| a.finish(&vm.machine, dt)).collect(),
            failure: None,
        },
    }
}
