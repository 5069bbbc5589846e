//! Host twins of the WGSL structs in `kernels/`: `#[repr(C)]`, `Pod`, only
//! 4-byte scalars, explicit padding, sizes asserted here and offsets checked
//! against naga's reflection of the WGSL source in the tests.

use bytemuck::{Pod, Zeroable};

/// `Machine` in kernels/model.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct MachineParams {
    pub ms: f32,
    pub ks: f32,
    pub ds: f32,
    pub kt: f32,
    pub dt: f32,
    pub exponent: f32,
    pub s0: f32,
    pub eccentricity: f32,
    pub kappa: f32,
    pub _pad0: f32,
    pub _pad1: f32,
    pub _pad2: f32,
}

/// `Segment` in kernels/model.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SegmentParams {
    pub m1: f32,
    pub m2: f32,
    pub k1: f32,
    pub k2: f32,
    pub d1: f32,
    pub d2: f32,
    pub g0: f32,
    pub g1: f32,
    pub g2: f32,
    pub h0: f32,
    pub h1: f32,
    pub h2: f32,
    pub s: f32,
    pub omega: f32,
    pub delta_start: f32,
    pub delta_rate: f32,
    pub phase_step_lo: u32,
    pub phase_step_hi: u32,
    pub phase_half_lo: u32,
    pub phase_half_hi: u32,
}

/// `Harmonic` in kernels/integrate.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct HarmonicParams {
    pub amplitude: f32,
    pub step_lo: u32,
    pub step_hi: u32,
    pub half_lo: u32,
    pub half_hi: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}

/// `VariantState` in kernels/integrate.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct VariantState {
    pub q0: f32,
    pub q1: f32,
    pub q2: f32,
    pub v0: f32,
    pub v1: f32,
    pub v2: f32,
    pub wheel_lo: u32,
    pub wheel_hi: u32,
    /// The loss run now open, steps.
    pub run: f32,
    pub failed: u32,
    pub fail_record: u32,
    pub fail_step: u32,
    pub steps_done: u32,
    /// The next surface probe to record (docs/model.md §16).
    pub probe_next: u32,
    /// Kahan sum of the impulse over the path so far and its compensation, N·s.
    pub impulse: f32,
    pub impulse_c: f32,
}

/// `Probe` in kernels/integrate.wgsl: where the patch centre passes a
/// surface probe (segment, local step, fraction of the step's advance); the
/// table ends with a probe at segment `NO_SLOT`, which is never reached.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ProbeParams {
    pub segment: u32,
    pub step: u32,
    pub fraction: f32,
    pub _pad0: u32,
}

/// `SegmentAccum` in kernels/integrate.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SegmentAccum {
    pub steps: u32,
    /// Loss measures in steps (docs/model.md §9; `NO_LOSS` before a loss).
    pub loss: f32,
    pub longest: f32,
    pub first: f32,
    pub fn_min: f32,
    pub fn_max: f32,
    pub sum: f32,
    pub sum_c: f32,
    pub sum_sq: f32,
    pub sum_sq_c: f32,
    /// Fn at the segment's start and at the last step end so far.
    pub fn_start: f32,
    pub fn_end: f32,
}

impl SegmentAccum {
    /// An empty accumulator (min/max at the f32 extremes, not infinities).
    pub fn empty() -> Self {
        SegmentAccum {
            first: super::shared::NO_LOSS,
            fn_min: f32::MAX,
            fn_max: -f32::MAX,
            ..Self::default()
        }
    }
}

/// `Dispatch` in kernels/integrate.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct DispatchParams {
    pub n_variants: u32,
    pub n_records: u32,
    pub n_harmonics: u32,
    pub record: u32,
    pub k_start: u32,
    pub n_steps: u32,
    pub metric_slot: u32,
    pub n_slots: u32,
    pub grid_width: u32,
    pub time_step: f32,
    pub bound: f32,
    pub one: f32,
}

const _: () = assert!(size_of::<MachineParams>() == 48);
const _: () = assert!(size_of::<SegmentParams>() == 80);
const _: () = assert!(size_of::<HarmonicParams>() == 32);
const _: () = assert!(size_of::<VariantState>() == 64);
const _: () = assert!(size_of::<SegmentAccum>() == 48);
const _: () = assert!(size_of::<DispatchParams>() == 48);

/// A phase in radians as a 64-bit fixed-point fraction of a turn `(lo, hi)`.
pub fn fixed_phase(radians: f64) -> (u32, u32) {
    let turns = (radians / std::f64::consts::TAU).rem_euclid(1.0);
    // 2^64 · turns, exact to f64's 53 bits; wraps at a full turn.
    let fixed = (turns * 18_446_744_073_709_551_616.0) as u128 as u64;
    (fixed as u32, (fixed >> 32) as u32)
}
