//! The CPU engine: f64 RK4 (docs/model.md §7–9) over packs of variants in
//! vector lanes, rayon over packs.
//!
//! The physics is `crate::model`'s, written once over [`Real`]: a pack of
//! `N` variants goes through the same RK4 steps together (structure of
//! arrays, the contact switch as a lane select), with the phases advanced by
//! exact rotations ([`PhaseClock`]). The scalar kernel is the same code on
//! one `f64`, so every kernel gives bit-identical results. Which vector
//! width the code is compiled for is chosen at run time from the CPU's
//! features ([`CpuKernel`]), not assumed from the build machine.

use std::sync::atomic::{AtomicBool, Ordering};

use rayon::prelude::*;

use super::{BackendInfo, Control, Engine, EngineError};
use crate::model::loss::{ContactLaw, LossRuns, StepEnds};
use crate::model::{
    self, Coefficients, Excitation, Failure, Machine, Pack, PhaseClock, Real, Segment, SegmentMetrics, StepEnd,
    StepReduction, VariantModel, VariantOutcome, Vec3,
};
use crate::sampling::Sample;
use crate::study::Study;

/// How the CPU engine's inner loop is compiled: one variant at a time, or
/// packs of variants in vector lanes for an instruction set.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CpuKernel {
    /// The widest kernel this CPU supports.
    #[default]
    Auto,
    /// One variant at a time (the same code on one f64).
    Scalar,
    /// 4 lanes, compiled for the build's baseline instruction set.
    Portable,
    /// 8 lanes (two 4-wide vectors per operation, for instruction-level
    /// parallelism), compiled for AVX2 (x86-64-v3).
    Avx2,
    /// 16 lanes (two 8-wide vectors per operation), compiled for AVX-512F
    /// (x86-64-v4).
    Avx512,
}

impl CpuKernel {
    /// Every kernel, in order of preference for `Auto` (widest first).
    pub const ALL: [CpuKernel; 4] = [
        CpuKernel::Avx512,
        CpuKernel::Avx2,
        CpuKernel::Portable,
        CpuKernel::Scalar,
    ];

    /// The name used on the command line and in metadata.
    pub fn name(self) -> &'static str {
        match self {
            CpuKernel::Auto => "auto",
            CpuKernel::Scalar => "scalar",
            CpuKernel::Portable => "portable",
            CpuKernel::Avx2 => "avx2",
            CpuKernel::Avx512 => "avx512",
        }
    }

    /// Variants integrated together.
    pub fn lanes(self) -> usize {
        match self.resolve() {
            CpuKernel::Scalar => 1,
            CpuKernel::Avx512 => 16,
            CpuKernel::Avx2 => 8,
            _ => 4,
        }
    }

    /// Whether this CPU can run the kernel.
    pub fn available(self) -> bool {
        match self {
            CpuKernel::Auto | CpuKernel::Scalar | CpuKernel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            CpuKernel::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            CpuKernel::Avx512 => is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            CpuKernel::Avx2 | CpuKernel::Avx512 => false,
        }
    }

    /// `Auto` as the widest available kernel; others unchanged.
    pub(crate) fn resolve(self) -> CpuKernel {
        match self {
            CpuKernel::Auto => *Self::ALL.iter().find(|k| k.available()).unwrap_or(&CpuKernel::Portable),
            k => k,
        }
    }

    /// Integrates one pack of samples (at most [`CpuKernel::lanes`]).
    /// `None` when `stop` was set before the pack ended.
    fn integrate_pack(self, study: &Study, samples: &[Sample], stop: &AtomicBool) -> Option<Vec<VariantOutcome>> {
        match self.resolve() {
            #[cfg(target_arch = "x86_64")]
            CpuKernel::Scalar if CpuKernel::Avx2.available() => {
                // SAFETY: the CPU has AVX2 and FMA (checked just above).
                unsafe { x86::integrate_scalar_fma(study, samples, stop) }
            }
            CpuKernel::Scalar => integrate_samples::<f64>(study, samples, stop),
            #[cfg(target_arch = "x86_64")]
            CpuKernel::Avx512 if self.resolve().available() => {
                // SAFETY: the CPU has AVX-512F (checked just above).
                unsafe { x86::integrate_avx512(study, samples, stop) }
            }
            #[cfg(target_arch = "x86_64")]
            CpuKernel::Avx2 if self.resolve().available() => {
                // SAFETY: the CPU has AVX2 and FMA (checked just above).
                unsafe { x86::integrate_avx2(study, samples, stop) }
            }
            _ => integrate_samples::<Pack<4>>(study, samples, stop),
        }
    }
}

impl std::str::FromStr for CpuKernel {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        [CpuKernel::Auto]
            .iter()
            .chain(Self::ALL.iter())
            .find(|k| k.name() == s)
            .copied()
            .ok_or_else(|| format!("unknown CPU kernel {s:?}: expected auto, scalar, portable, avx2 or avx512"))
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::*;

    #[target_feature(enable = "avx512f")]
    pub unsafe fn integrate_avx512(
        study: &Study,
        samples: &[Sample],
        stop: &AtomicBool,
    ) -> Option<Vec<VariantOutcome>> {
        integrate_samples::<Pack<16>>(study, samples, stop)
    }

    /// The scalar kernel with FMA as one instruction (same bits as without).
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn integrate_scalar_fma(
        study: &Study,
        samples: &[Sample],
        stop: &AtomicBool,
    ) -> Option<Vec<VariantOutcome>> {
        integrate_samples::<f64>(study, samples, stop)
    }

    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn integrate_avx2(study: &Study, samples: &[Sample], stop: &AtomicBool) -> Option<Vec<VariantOutcome>> {
        integrate_samples::<Pack<8>>(study, samples, stop)
    }
}

/// The f64 CPU engine.
#[derive(Clone, Debug, Default)]
pub struct CpuEngine {
    /// Worker threads; `None` uses rayon's default (one per core).
    pub threads: Option<usize>,
    /// Inner-loop kernel; results do not depend on it.
    pub kernel: CpuKernel,
}

impl Engine for CpuEngine {
    fn info(&self) -> BackendInfo {
        let threads = self.threads.unwrap_or_else(rayon::current_num_threads);
        let kernel = self.kernel.resolve();
        BackendInfo {
            backend: "cpu".into(),
            device: format!(
                "CPU, f64, {} kernel ({} lane{}), {threads} thread{}",
                kernel.name(),
                kernel.lanes(),
                if kernel.lanes() == 1 { "" } else { "s" },
                if threads == 1 { "" } else { "s" }
            ),
        }
    }

    fn integrate(
        &self,
        study: &Study,
        samples: &[Sample],
        control: Control<'_>,
    ) -> Result<Vec<VariantOutcome>, EngineError> {
        let kernel = self.kernel.resolve();
        if !kernel.available() {
            return Err(EngineError::Unsupported(format!(
                "this CPU cannot run the {} kernel",
                kernel.name()
            )));
        }
        let work = || -> Vec<Option<Vec<VariantOutcome>>> {
            samples
                .par_chunks(kernel.lanes())
                .with_min_len(1)
                .map(|pack| {
                    // After an interrupt the rest of the batch is skipped, not integrated.
                    if control.stop_requested() {
                        return None;
                    }
                    // None also when the stop came inside the pack: it is discarded.
                    let outcomes = kernel.integrate_pack(study, pack, control.stop)?;
                    control.report(pack.len() as u64);
                    Some(outcomes)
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
        let mut all = Vec::with_capacity(samples.len());
        for pack in outcomes {
            all.extend(pack.ok_or(EngineError::Interrupted)?);
        }
        Ok(all)
    }
}

/// Running reduction of one segment's steps, docs/model.md §9, lane by
/// lane: the loss measures in steps ([`LossRuns`], between step ends
/// included) and the step-end force extremes and sums. Counts are kept as
/// f64 (exact below 2⁵³ steps).
struct Accumulator<L> {
    steps: f64,
    loss: L,
    run: L,
    longest: L,
    /// Where the first loss began, in steps; [`LossRuns::NONE`] if none.
    first: L,
    min: L,
    max: L,
    sum: L,
    sum_sq: L,
    /// Fn at the segment's start and at the last step end.
    start: L,
    last: L,
}

impl<L: Real> Accumulator<L> {
    fn new() -> Self {
        Accumulator {
            steps: 0.0,
            loss: L::splat(0.0),
            run: L::splat(0.0),
            longest: L::splat(0.0),
            first: L::splat(LossRuns::NONE),
            min: L::splat(f64::INFINITY),
            max: L::splat(f64::NEG_INFINITY),
            sum: L::splat(0.0),
            sum_sq: L::splat(0.0),
            start: L::splat(0.0),
            last: L::splat(0.0),
        }
    }

    /// Adds one step: its ends' penetration and rate, and the force at its
    /// start and end.
    #[inline(always)]
    fn record(&mut self, ends: &StepEnds<L>, fn_start: L, fn_: L, law: &ContactLaw<L>, time_step: f64) {
        self.record_loss(ends, law, time_step);
        if self.steps == 0.0 {
            self.start = fn_start;
        }
        self.last = fn_;
        self.steps += 1.0;
        self.min = self.min.min(fn_);
        self.max = self.max.max(fn_);
        self.sum += fn_;
        self.sum_sq += fn_ * fn_;
    }

    /// The loss measures of one step: lanes whose margin provably keeps one
    /// sign over the step at once, the others on pieces ([`LossRuns::step`]).
    #[inline(always)]
    fn record_loss(&mut self, ends: &StepEnds<L>, law: &ContactLaw<L>, time_step: f64) {
        let zero = L::splat(0.0);
        let one = L::splat(1.0);
        let (lo, hi) = ends.margin_bounds(law, time_step);
        let unresolved = L::and(zero.lt(hi), lo.le(zero));
        let pieces: Vec<(usize, LossRuns)> = if (0..L::LANES).any(|i| L::mask_lane(unresolved, i)) {
            (0..L::LANES)
                .filter(|&i| L::mask_lane(unresolved, i))
                .map(|i| {
                    let mut runs = self.lane_runs(i);
                    let lane_ends = StepEnds {
                        p0: ends.p0.lane(i),
                        p_dot0: ends.p_dot0.lane(i),
                        elastic0: ends.elastic0.lane(i),
                        p1: ends.p1.lane(i),
                        p_dot1: ends.p_dot1.lane(i),
                        elastic1: ends.elastic1.lane(i),
                    };
                    // The lanes' bounds already said the margin may change sign.
                    runs.sub_stepped(self.steps, &lane_ends, &law.lane(i), time_step);
                    (i, runs)
                })
                .collect()
        } else {
            Vec::new()
        };
        // Whole steps: in loss throughout (hi <= 0), or in contact (the run ends).
        let lost = hi.le(zero);
        let begins = L::and(lost, self.first.lt(zero));
        self.first = L::select(begins, L::splat(self.steps), self.first);
        self.loss += L::select(lost, one, zero);
        self.run = L::select(lost, self.run + one, zero);
        self.longest = self.longest.max(self.run);
        if !pieces.is_empty() {
            self.set_lanes(&pieces);
        }
    }

    fn lane_runs(&self, i: usize) -> LossRuns {
        LossRuns {
            loss: self.loss.lane(i),
            run: self.run.lane(i),
            longest: self.longest.lane(i),
            first: self.first.lane(i),
        }
    }

    /// Overwrites the loss measures of the lanes resolved on pieces.
    #[cold]
    fn set_lanes(&mut self, pieces: &[(usize, LossRuns)]) {
        let pick = |v: L, f: fn(&LossRuns) -> f64| {
            L::from_fn(|i| pieces.iter().find(|(j, _)| *j == i).map_or(v.lane(i), |(_, r)| f(r)))
        };
        self.loss = pick(self.loss, |r| r.loss);
        self.run = pick(self.run, |r| r.run);
        self.longest = pick(self.longest, |r| r.longest);
        self.first = pick(self.first, |r| r.first);
    }

    fn finish(&self, lane: usize, machine: &Machine, time_step: f64) -> SegmentMetrics {
        StepReduction {
            steps: self.steps,
            loss: self.lane_runs(lane),
            fn_min: self.min.lane(lane),
            fn_max: self.max.lane(lane),
            sum: self.sum.lane(lane),
            sum_sq: self.sum_sq.lane(lane),
            fn_start: self.start.lane(lane),
            fn_end: self.last.lane(lane),
        }
        .metrics(time_step, machine.mu, machine.removal_rate)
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

/// The direct reference: integrates `steps` steps of `seg` from its start
/// with the excitation from `sin`/`cos` of the angles at every stage (no
/// rotations), calling `on_step` with
/// the local time, the state and the excitation at each step end; stops at
/// the first failure.
#[inline]
pub fn integrate_segment(
    machine: &Machine,
    seg: &Segment,
    time_step: f64,
    bound: f64,
    q: &mut Vec3,
    v: &mut Vec3,
    mut on_step: impl FnMut(f64, &Vec3, &Vec3, &Excitation),
) -> Option<Failure> {
    let c = model::coefficients(machine, seg);
    let mut start = model::excitation(machine, seg, 0.0);
    for k in 0..seg.steps {
        let tau = k as f64 * time_step;
        let tau_end = (k + 1) as f64 * time_step;
        let end = model::excitation(machine, seg, tau_end);
        let ex = [start, model::excitation(machine, seg, tau + 0.5 * time_step), end];
        let fn_start = model::normal_force_at(&c, tau, &ex[0], q, v);
        model::rk4(&c, tau, time_step, &ex, fn_start, q, v);
        if let Some(failure) = check_state(q, v, bound, seg.t_start + tau_end) {
            return Some(failure);
        }
        on_step(tau_end, q, v, &end);
        start = end;
    }
    None
}

/// Integrates one variant with the scalar kernel (the engine's arithmetic,
/// bit for bit) and calls `visit` at every recorded step end; stops at the
/// first failure. Behind `grindmc trace`.
pub fn walk_variant(study: &Study, vm: &VariantModel, mut visit: impl FnMut(&StepEnd)) -> Option<Failure> {
    let failures = walk_pack::<f64>(study, &[vm], |s| {
        visit(&StepEnd {
            segment: s.segment,
            t: vm.segments[s.segment].t_start + s.tau,
            q: *s.q,
            v: *s.v,
            p: s.ends.p1,
            p_dot: s.ends.p_dot1,
            p_start: s.ends.p0,
            p_dot_start: s.ends.p_dot0,
            fn_: s.fn_,
        })
    });
    failures[0]
}

/// Floating-point work of one RK4 step of the default kernel on the study's
/// first segment, counted by running the step on [`model::Counted`] numbers
/// (phase rotations, the four right-hand sides — the first reuses the
/// previous step's end force —, the update, the step-end force and the
/// reduction included; the periodic re-synchronisation left out).
pub fn ops_per_step(study: &Study) -> model::OpCounts {
    use model::Counted;
    let vm = study.variant_model(&study.nominal_sample());
    let parts = [(&vm.machine, &vm.segments[0])];
    let c = Coefficients::<Counted>::gather(&parts);
    let mut clock = PhaseClock::<Counted>::new(&parts, study.solver.time_step);
    let mut q = [Counted(0.0); 3];
    let mut v = [Counted(0.0); 3];
    let mut acc = Accumulator::<Counted>::new();
    Counted::reset();
    let time_step = study.solver.time_step;
    let ex = clock.step(0);
    // The start force and penetration are the previous step's end values (carried, not recomputed).
    let fn_start = Counted(0.0);
    let _ = advance(&c, 0.0, time_step, &ex, fn_start, &mut q, &mut v, Counted(1.0));
    let (p, p_dot, elastic, fn_end) = step_end(&c, time_step, &ex[2], &q, &v);
    let ends = StepEnds {
        p0: Counted(0.0),
        p_dot0: Counted(0.0),
        elastic0: Counted(0.0),
        p1: p,
        p_dot1: p_dot,
        elastic1: elastic,
    };
    acc.record(&ends, fn_start, fn_end, &c.contact_law(), time_step);
    Counted::counts()
}

/// One RK4 step of the lane kernel from the step's start force, then the
/// cheap screen of |q|² against the displacement bound: lanes outside it
/// (or with a non-finite velocity) need the exact check. [`walk_pack`] runs
/// it for every step, [`ops_per_step`] counts it.
#[inline(always)]
#[allow(clippy::too_many_arguments)] // the state and the step's inputs, as the kernel's registers
fn advance<L: Real>(
    c: &Coefficients<L>,
    tau: f64,
    time_step: f64,
    ex: &[Excitation<L>; 3],
    fn_start: L,
    q: &mut [L; 3],
    v: &mut [L; 3],
    screen_limit: L,
) -> L::Mask {
    model::rk4(c, L::splat(tau), time_step, ex, fn_start, q, v);
    let screen = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + L::splat(0.0) * (v[0] + v[1] + v[2]);
    screen.le(screen_limit)
}

/// The penetration, its rate, the elastic term and the normal force at a
/// step's end (the next step's start values), docs/model.md §8.
#[inline(always)]
fn step_end<L: Real>(
    c: &Coefficients<L>,
    tau_end: f64,
    ex_end: &Excitation<L>,
    q: &[L; 3],
    v: &[L; 3],
) -> (L, L, L, L) {
    let (p, p_dot) = model::penetration_of(c, L::splat(tau_end), ex_end, q, v);
    let (elastic, force) = model::contact_terms_of(c, p, p_dot);
    (p, p_dot, elastic, force)
}

/// What [`walk_pack`] shows its visitor at every recorded step end of a
/// segment, lane by lane.
pub struct PackStep<'a, L> {
    /// Segment index.
    pub segment: usize,
    /// The step's index within the segment (0: its first step).
    pub step: usize,
    /// Local time of the step end, s.
    pub tau: f64,
    pub q: &'a [L; 3],
    pub v: &'a [L; 3],
    /// Penetration (m) and its rate (m/s) at the step's start and end.
    pub ends: StepEnds<L>,
    /// Normal force at the start and the end, N.
    pub fn_start: L,
    pub fn_: L,
    /// The segment's contact law.
    pub law: &'a ContactLaw<L>,
}

/// Integrates a pack of variants (static start, warm-up, every segment;
/// docs/model.md §7–8) in lanes and calls `visit` at every recorded step end.
/// Lanes past `models.len()` repeat the last model. Returns each variant's
/// failure; a failed lane is reset to rest and its later steps are
/// meaningless. The one traversal behind the metrics, the trace and every
/// kernel.
#[inline(always)]
pub fn walk_pack<L: Real>(
    study: &Study,
    models: &[&VariantModel],
    visit: impl FnMut(&PackStep<'_, L>),
) -> Vec<Option<Failure>> {
    walk_pack_until(study, models, &super::NEVER_STOP, visit).unwrap_or_default()
}

/// Steps between two looks at the stop flag inside a pack: a few
/// microseconds of work, so that an interrupt ends even a pack of a
/// billion steps within milliseconds.
const STOP_CHECK_STEPS: usize = 4096;

/// [`walk_pack`] that gives up (`None`) once `stop` is set, looking at it
/// every [`STOP_CHECK_STEPS`] steps. Always inlined, as `walk_pack` was: the
/// lane kernels are compiled inside `#[target_feature]` functions and only
/// get AVX2/AVX-512 code for what is inlined into them.
#[inline(always)]
pub(crate) fn walk_pack_until<L: Real>(
    study: &Study,
    models: &[&VariantModel],
    stop: &AtomicBool,
    mut visit: impl FnMut(&PackStep<'_, L>),
) -> Option<Vec<Option<Failure>>> {
    if models.is_empty() {
        return Some(Vec::new());
    }
    let time_step = study.solver.time_step;
    let bound = study.solver.max_displacement;
    // |q|² at most this with finite v is inside the bound for certain; only
    // lanes outside it get the exact check.
    let screen_limit = L::splat(bound * bound * (1.0 - 1e-9));
    let last = models.len() - 1;
    let starts: Vec<(Vec3, Vec3)> = models.iter().map(|vm| vm.initial_state()).collect();
    let start = |i: usize| L::from_fn(|lane| starts[lane.min(last)].0[i]);
    let mut q = [start(0), start(1), start(2)];
    let mut v = [L::splat(0.0); 3];
    let mut failures: Vec<Option<Failure>> = vec![None; L::LANES];
    let mut dead = vec![false; L::LANES];
    let segments = std::iter::once(None).chain((0..models[0].segments.len()).map(Some));
    for j in segments {
        let parts: Vec<(&Machine, &Segment)> = models
            .iter()
            .map(|vm| (&vm.machine, j.map_or(&vm.warmup, |j| &vm.segments[j])))
            .collect();
        let steps = parts[0].1.steps;
        let t_start = parts[0].1.t_start;
        let c = Coefficients::<L>::gather(&parts);
        let mut clock = PhaseClock::<L>::new(&parts, time_step);
        // The normal force at the current step's start: computed once per
        // segment here, then carried over from each step's end.
        let law = c.contact_law();
        let (mut p_start, mut p_dot_start) = model::penetration_of(&c, L::splat(0.0), &clock.now(), &q, &v);
        let (mut elastic_start, mut fn_start) = model::contact_terms_of(&c, p_start, p_dot_start);
        for k in 0..steps {
            if k % STOP_CHECK_STEPS == 0 && stop.load(Ordering::Relaxed) {
                return None;
            }
            let tau = k as f64 * time_step;
            let tau_end = (k + 1) as f64 * time_step;
            let ex: [Excitation<L>; 3] = clock.step(k);
            let inside = advance(&c, tau, time_step, &ex, fn_start, &mut q, &mut v, screen_limit);
            if (0..L::LANES).any(|i| !L::mask_lane(inside, i)) {
                let mut reset = false;
                for lane in 0..L::LANES {
                    if L::mask_lane(inside, lane) || dead[lane] {
                        continue;
                    }
                    let ql = [q[0].lane(lane), q[1].lane(lane), q[2].lane(lane)];
                    let vl = [v[0].lane(lane), v[1].lane(lane), v[2].lane(lane)];
                    if let Some(failure) = check_state(&ql, &vl, bound, t_start + tau_end) {
                        failures[lane] = Some(failure);
                        dead[lane] = true;
                        reset = true;
                    }
                }
                if reset {
                    if dead.iter().take(models.len()).all(|&d| d) {
                        failures.truncate(models.len());
                        return Some(failures);
                    }
                    let keep = |x: L| L::from_fn(|lane| if dead[lane] { 0.0 } else { x.lane(lane) });
                    q = q.map(keep);
                    v = v.map(keep);
                }
            }
            let (p, p_dot, elastic, fn_end) = step_end(&c, tau_end, &ex[2], &q, &v);
            if let Some(segment) = j {
                visit(&PackStep {
                    segment,
                    step: k,
                    tau: tau_end,
                    q: &q,
                    v: &v,
                    ends: StepEnds {
                        p0: p_start,
                        p_dot0: p_dot_start,
                        elastic0: elastic_start,
                        p1: p,
                        p_dot1: p_dot,
                        elastic1: elastic,
                    },
                    fn_start,
                    fn_: fn_end,
                    law: &law,
                });
            }
            (fn_start, p_start, p_dot_start, elastic_start) = (fn_end, p, p_dot, elastic);
        }
    }
    failures.truncate(models.len());
    Some(failures)
}

/// Integrates samples (at most `L::LANES`) together and reduces each to
/// per-segment metrics (docs/model.md §9).
#[inline(always)]
fn integrate_samples<L: Real>(study: &Study, samples: &[Sample], stop: &AtomicBool) -> Option<Vec<VariantOutcome>> {
    let time_step = study.solver.time_step;
    let models: Vec<VariantModel> = samples.iter().map(|s| study.variant_model(&s.values)).collect();
    let refs: Vec<&VariantModel> = models.iter().collect();
    let mut accs: Vec<Accumulator<L>> = study.segments.iter().map(|_| Accumulator::new()).collect();
    let layout = study.surface_layout();
    let mut probes = layout.as_ref().map(LaneProbes::<L>::new);
    let failures = walk_pack_until::<L>(study, &refs, stop, |step| {
        accs[step.segment].record(&step.ends, step.fn_start, step.fn_, step.law, time_step);
        if let Some(p) = &mut probes {
            p.record(step.segment, step.step, step.fn_start, step.fn_, time_step);
        }
    })?;
    let outcomes = samples
        .iter()
        .zip(failures)
        .enumerate()
        .map(|(lane, (sample, failure))| {
            if failure.is_some() {
                return VariantOutcome {
                    index: sample.index,
                    failure,
                    ..VariantOutcome::default()
                };
            }
            let mut segments: Vec<SegmentMetrics> = accs
                .iter()
                .map(|a| a.finish(lane, &models[lane].machine, time_step))
                .collect();
            let at_probes = match (&layout, &probes) {
                (Some(layout), Some(p)) => {
                    let at_probes = p.lane(lane);
                    study.fill_surface_metrics(layout, &sample.values, &at_probes, &mut segments);
                    at_probes
                }
                _ => Vec::new(),
            };
            VariantOutcome {
                index: sample.index,
                segments,
                failure: None,
                probes: at_probes,
            }
        })
        .collect();
    Some(outcomes)
}

/// The cumulative impulse at the surface probes, lane by lane: what
/// [`crate::model::surface::ProbeRecorder`] does for one variant. Every
/// lane passes a probe at the same step (the path is the same), so only
/// the values are per lane.
struct LaneProbes<'a, L> {
    probes: &'a [crate::model::surface::Probe],
    next: usize,
    impulse: L,
    at_probes: Vec<L>,
}

impl<'a, L: Real> LaneProbes<'a, L> {
    fn new(layout: &'a crate::model::surface::SurfaceLayout) -> Self {
        LaneProbes {
            probes: &layout.probes,
            next: 0,
            impulse: L::splat(0.0),
            at_probes: vec![L::splat(0.0); layout.probes.len()],
        }
    }

    #[inline(always)]
    fn record(&mut self, segment: usize, step: usize, fn_start: L, fn_end: L, time_step: f64) {
        let increment = L::splat(0.5) * (fn_start + fn_end) * L::splat(time_step);
        while let Some(p) = self.probes.get(self.next) {
            if (p.segment, p.step) != (segment, step) {
                break;
            }
            self.at_probes[self.next] = self.impulse + L::splat(p.fraction) * increment;
            self.next += 1;
        }
        self.impulse += increment;
    }

    fn lane(&self, lane: usize) -> Vec<f64> {
        self.at_probes.iter().map(|v| v.lane(lane)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::Accumulator;
    use crate::model::loss::{ContactLaw, StepEnds};
    use crate::model::{Machine, Pack, Real};

    fn machine() -> Machine {
        Machine {
            ms: 1.0,
            ks: 1.0,
            ds: 0.0,
            kt: 1.0,
            dt: 0.0,
            exponent: 1.0,
            s0: 0.0,
            eccentricity: 0.0,
            kappa: 0.0,
            mu: 0.5,
            harmonics: Vec::new(),
            removal_rate: Some(2.0),
        }
    }

    /// A contact law whose margin is the penetration (kt = 1, no damping).
    fn law<L: Real>() -> ContactLaw<L> {
        ContactLaw {
            kt: L::splat(1.0),
            dt: L::splat(0.0),
            exponent: L::splat(1.0),
            linear: true,
        }
    }

    /// Steps between step ends with penetrations `p` (the first is the
    /// segment's start) and zero rates: the interpolant is a smoothstep
    /// between the ends, which crosses zero halfway when the ends are ±1.
    fn record_all(acc: &mut Accumulator<f64>, p: &[f64], time_step: f64) {
        for w in p.windows(2) {
            let ends = StepEnds::of(&law(), (w[0], 0.0), (w[1], 0.0));
            acc.record(&ends, w[0].max(0.0), w[1].max(0.0), &law(), time_step);
        }
    }

    /// (penetrations at the segment's start and step ends, loss steps,
    /// longest run, start of the first loss in steps)
    type Case = (&'static [f64], f64, f64, Option<f64>);

    const CASES: [Case; 6] = [
        // In loss from the start for one and a half steps.
        (&[-1.0, -1.0, 1.0, 1.0], 1.5, 1.5, Some(0.0)),
        // Out at 1.5, back at 4.5; out again at 6.5 for one step.
        (&[1.0, 1.0, -1.0, -1.0, -1.0, 1.0, 1.0, -1.0, 1.0], 4.0, 3.0, Some(1.5)),
        // A crossing into loss in the last step: the run is cut at the end.
        (&[1.0, 1.0, 1.0, -1.0], 0.5, 0.5, Some(2.5)),
        // In loss throughout.
        (&[-1.0, -1.0, -1.0, -1.0], 3.0, 3.0, Some(0.0)),
        // Always in contact.
        (&[1.0, 3.0, 2.0], 0.0, 0.0, None),
        // A zero penetration at a step end is a loss of no length.
        (&[1.0, 0.0, 1.0], 0.0, 0.0, Some(1.0)),
    ];

    #[test]
    fn known_runs_give_known_loss_metrics() {
        let dt = 0.5;
        for (p, loss, longest, first) in CASES {
            let mut acc = Accumulator::<f64>::new();
            record_all(&mut acc, p, dt);
            let m = acc.finish(0, &machine(), dt);
            assert_eq!(m.lost, first.is_some(), "{p:?}");
            assert_eq!(m.loss_time, loss * dt, "{p:?}: loss_time");
            assert_eq!(m.longest_loss, longest * dt, "{p:?}: longest_loss");
            assert_eq!(m.first_loss, first.map(|k| k * dt), "{p:?}: first_loss");
        }
    }

    #[test]
    fn a_crossing_inside_a_piece_is_placed_by_the_chord() {
        // Smoothstep from 3 to -1: p(s) = 3 - 4(3s² - 2s³) is 0 at s = 0.6736
        // (3s² - 2s³ = 3/4). The chord over the piece [0.625, 0.75] crosses at
        // 0.625 + 0.125·p(0.625)/(p(0.625) - p(0.75)).
        let p = |s: f64| 3.0 - 4.0 * (3.0 * s * s - 2.0 * s * s * s);
        let chord = 0.625 + 0.125 * p(0.625) / (p(0.625) - p(0.75));
        let mut acc = Accumulator::<f64>::new();
        record_all(&mut acc, &[3.0, -1.0, -1.0], 1.0);
        let m = acc.finish(0, &machine(), 1.0);
        assert!(
            (m.first_loss.unwrap() - chord).abs() < 1e-12,
            "{:?} vs {chord}",
            m.first_loss
        );
        assert!((chord - 0.6736).abs() < 0.005, "the chord is near the root");
        assert!((m.loss_time - (2.0 - chord)).abs() < 1e-12);
    }

    #[test]
    fn lanes_keep_their_own_runs() {
        // Lane i sees case i (the last case repeated in lanes past the end),
        // padded with contact; each lane must equal the scalar accumulator
        // on the same sequence.
        let dt = 0.25;
        let len = CASES.iter().map(|c| c.0.len()).max().unwrap();
        let padded = |i: usize| -> Vec<f64> {
            let case = CASES[i.min(CASES.len() - 1)].0;
            (0..len).map(|k| case.get(k).copied().unwrap_or(9.0)).collect()
        };
        let mut acc = Accumulator::<Pack<8>>::new();
        for k in 1..len {
            // kt = 1, n = 1: the elastic term is the pressed penetration.
            let ends = StepEnds {
                p0: Pack::from_fn(|i| padded(i)[k - 1]),
                p_dot0: Pack::splat(0.0),
                elastic0: Pack::from_fn(|i| padded(i)[k - 1].max(0.0)),
                p1: Pack::from_fn(|i| padded(i)[k]),
                p_dot1: Pack::splat(0.0),
                elastic1: Pack::from_fn(|i| padded(i)[k].max(0.0)),
            };
            let force = |k: usize| Pack::from_fn(|i| padded(i)[k].max(0.0));
            acc.record(&ends, force(k - 1), force(k), &law(), dt);
        }
        for i in 0..8 {
            let mut scalar = Accumulator::<f64>::new();
            record_all(&mut scalar, &padded(i), dt);
            assert_eq!(
                acc.finish(i, &machine(), dt),
                scalar.finish(0, &machine(), dt),
                "lane {i}"
            );
        }
        // The padding of case 1 (longest) is none: its known answer holds in its lane.
        let m = acc.finish(1, &machine(), dt);
        assert_eq!((m.loss_time, m.longest_loss), (4.0 * dt, 3.0 * dt));
    }

    #[test]
    fn force_sums_give_mean_rms_impulse_and_removal() {
        // Fn = 1 at the start, 1 and 3 at the two step ends of 0.5 s. The
        // trapezoidal rule: impulse 0.5·(1/2 + 1 + 3/2) = 1.5 N·s over 1 s,
        // mean 1.5 N; mean square 0.5·(1/2 + 1 + 9/2) = 3 N², rms √3;
        // ft_max = μ·3, removal = Kp·v·impulse = 2·1.5.
        let mut acc = Accumulator::<f64>::new();
        record_all(&mut acc, &[1.0, 1.0, 3.0], 0.5);
        let m = acc.finish(0, &machine(), 0.5);
        assert_eq!((m.fn_min, m.fn_max, m.fn_mean), (1.0, 3.0, 1.5));
        assert!((m.fn_rms - 3f64.sqrt()).abs() < 1e-15);
        assert_eq!((m.ft_max, m.impulse, m.removal), (1.5, 1.5, Some(3.0)));
    }

    #[test]
    fn the_force_at_the_segments_start_counts_for_the_extremes() {
        // Fn = 5 at the start, then 2 and 4: the largest is the start's,
        // the smallest a step end's; a start below every step end is the minimum.
        // Its weight in the time means is half a step: mean (5/2 + 2 + 4/2)/2
        // = 3.25 N, mean square (25/2 + 4 + 16/2)/2 = 12.25 N², rms 3.5 N.
        let mut acc = Accumulator::<f64>::new();
        record_all(&mut acc, &[5.0, 2.0, 4.0], 0.1);
        let m = acc.finish(0, &machine(), 0.1);
        assert_eq!((m.fn_min, m.fn_max, m.ft_max), (2.0, 5.0, 2.5));
        assert_eq!((m.fn_mean, m.fn_rms), (3.25, 3.5));
        assert!((m.impulse - 0.65).abs() < 1e-15, "{}", m.impulse);
        let mut acc = Accumulator::<f64>::new();
        record_all(&mut acc, &[0.5, 2.0, 4.0], 0.1);
        assert_eq!(acc.finish(0, &machine(), 0.1).fn_min, 0.5);
    }
}
