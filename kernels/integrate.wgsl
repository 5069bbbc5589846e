// The integration kernel: one invocation integrates one variant through
// `n_steps` RK4 steps of one segment record, reducing the per-segment
// metrics of docs/model.md §9 in registers. State and metrics stay in storage
// buffers between dispatches; the host splits a path into short dispatches.
// Prepended on the host: model.wgsl.

const WORKGROUP: u32 = 64u;
const MAX_HARMONICS: u32 = 4u;

// Per-dispatch parameters (host: DispatchParams). 12 words.
struct Dispatch {
    n_variants: u32,     // variants in this batch
    n_records: u32,      // segment records per variant (segments + warm-up)
    n_harmonics: u32,
    record: u32,         // the segment record integrated now
    k_start: u32,        // first local step of this dispatch within the record
    n_steps: u32,        // steps in this dispatch
    metric_slot: u32,    // metrics slot of this segment; 0xffffffff: warm-up, not recorded
    n_slots: u32,        // metrics slots per variant (segments)
    grid_width: u32,     // workgroups along x (2-D grid past 65 535 workgroups)
    dt: f32,             // time step, s
    bound: f32,          // divergence bound on |q|, m
    one: f32,            // 1.0, opaque to the compiler (see kahan_add)
}

// One residual harmonic of one variant (host: HarmonicParams). 8 words.
struct Harmonic {
    amplitude: f32,      // N
    step_lo: u32,        // phase advance per step, fixed-point turns
    step_hi: u32,
    half_lo: u32,        // ... per half step
    half_hi: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// Integration state of one variant (host: VariantState). 16 words.
struct VariantState {
    q0: f32, q1: f32, q2: f32,
    v0: f32, v1: f32, v2: f32,
    wheel_lo: u32,       // wheel angle, fixed-point turns
    wheel_hi: u32,
    run: u32,            // current run of step ends with Fn = 0
    failed: u32,         // 0 running, 1 non-finite state, 2 displacement bound exceeded
    fail_record: u32,    // where it failed: record and local step (1-based)
    fail_step: u32,
    steps_done: u32,     // steps integrated so far, warm-up included (the host checks it)
    _pad1: u32,
    _pad2: u32,
    _pad3: u32,
}

// Running metrics of one variant on one segment (host: SegmentAccum). 12 words.
struct SegmentAccum {
    steps: u32,          // recorded step ends
    zero_steps: u32,     // step ends with Fn = 0
    longest: u32,        // longest run of Fn = 0
    first: u32,          // 1-based step of the first Fn = 0; 0 if none
    fn_min: f32,
    fn_max: f32,
    sum: f32,            // Kahan sum of Fn and its compensation
    sum_c: f32,
    sum_sq: f32,         // Kahan sum of Fn^2 and its compensation
    sum_sq_c: f32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: Dispatch;
@group(0) @binding(1) var<storage, read> machines: array<Machine>;
@group(0) @binding(2) var<storage, read> segments: array<Segment>;
@group(0) @binding(3) var<storage, read> harmonics: array<Harmonic>;
@group(0) @binding(4) var<storage, read_write> states: array<VariantState>;
@group(0) @binding(5) var<storage, read_write> harmonic_phases: array<vec2<u32>>;
@group(0) @binding(6) var<storage, read_write> accums: array<SegmentAccum>;

fn excitation_at(wheel: vec2<u32>, harmonic: f32) -> Excitation {
    let phi = phase_radians(wheel);
    return Excitation(sin(phi), cos(phi), harmonic);
}

// One residual harmonic held in registers during a dispatch.
struct HarmonicRegs {
    amplitude: f32,
    phase: vec2<u32>,
    step: vec2<u32>,
    half: vec2<u32>,
}

// Harmonic `slot` of variant i (amplitude 0 past the study's harmonics).
fn load_harmonic(i: u32, slot: u32) -> HarmonicRegs {
    if (slot >= params.n_harmonics) {
        return HarmonicRegs(0.0, vec2<u32>(0u), vec2<u32>(0u), vec2<u32>(0u));
    }
    let k = i * params.n_harmonics + slot;
    let h = harmonics[k];
    return HarmonicRegs(h.amplitude, harmonic_phases[k], vec2<u32>(h.step_lo, h.step_hi), vec2<u32>(h.half_lo, h.half_hi));
}

fn store_harmonic(i: u32, slot: u32, h: HarmonicRegs) {
    if (slot < params.n_harmonics) {
        harmonic_phases[i * params.n_harmonics + slot] = h.phase;
    }
}

// Force of a harmonic at its current phase, N.
fn harmonic_force(h: HarmonicRegs) -> f32 {
    return h.amplitude * cos(phase_radians(h.phase));
}

// Force at the half step ahead, N.
fn harmonic_force_half(h: HarmonicRegs) -> f32 {
    return h.amplitude * cos(phase_radians(phase_add(h.phase, h.half)));
}

fn harmonic_advance(h: HarmonicRegs) -> HarmonicRegs {
    return HarmonicRegs(h.amplitude, phase_add(h.phase, h.step), h.step, h.half);
}

@compute @workgroup_size(64)
fn integrate(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.y * params.grid_width * WORKGROUP + gid.x;
    if (i >= params.n_variants) {
        return;
    }
    var st = states[i];
    if (st.failed != 0u) {
        return;
    }
    if (params.k_start == 0u) {
        st.run = 0u;  // a loss run never spans two segments
    }
    let m = machines[i];
    let seg = segments[i * params.n_records + params.record];
    let nh = params.n_harmonics;
    let dt = params.dt;
    let recording = params.metric_slot != 0xffffffffu;
    let slot = i * params.n_slots + min(params.metric_slot, params.n_slots - 1u);

    // Up to MAX_HARMONICS harmonics in registers, without loops: llvmpipe
    // ends an invocation after 65 535 loop iterations in all, so the step
    // loop is the only loop.
    var h0 = load_harmonic(i, 0u);
    var h1 = load_harmonic(i, 1u);
    var h2 = load_harmonic(i, 2u);
    var h3 = load_harmonic(i, 3u);
    let harmonic_start = harmonic_force(h0) + harmonic_force(h1) + harmonic_force(h2) + harmonic_force(h3);
    var acc: SegmentAccum;
    if (recording) {
        acc = accums[slot];
    }
    var sum = vec2<f32>(acc.sum, acc.sum_c);
    var sum_sq = vec2<f32>(acc.sum_sq, acc.sum_sq_c);

    var motion = Motion(vec3<f32>(st.q0, st.q1, st.q2), vec3<f32>(st.v0, st.v1, st.v2));
    var wheel = vec2<u32>(st.wheel_lo, st.wheel_hi);
    let wheel_step = vec2<u32>(seg.phase_step_lo, seg.phase_step_hi);
    let wheel_half = vec2<u32>(seg.phase_half_lo, seg.phase_half_hi);
    var ex0 = excitation_at(wheel, harmonic_start);

    for (var s = 0u; s < params.n_steps; s++) {
        let k = params.k_start + s;
        let tau = f32(k) * dt;
        var harmonic_half = 0.0;
        var harmonic_end = 0.0;
        if (nh > 0u) {
            harmonic_half += harmonic_force_half(h0);
            h0 = harmonic_advance(h0);
            harmonic_end += harmonic_force(h0);
        }
        if (nh > 1u) {
            harmonic_half += harmonic_force_half(h1);
            h1 = harmonic_advance(h1);
            harmonic_end += harmonic_force(h1);
        }
        if (nh > 2u) {
            harmonic_half += harmonic_force_half(h2);
            h2 = harmonic_advance(h2);
            harmonic_end += harmonic_force(h2);
        }
        if (nh > 3u) {
            harmonic_half += harmonic_force_half(h3);
            h3 = harmonic_advance(h3);
            harmonic_end += harmonic_force(h3);
        }
        let ex_half = excitation_at(phase_add(wheel, wheel_half), harmonic_half);
        wheel = phase_add(wheel, wheel_step);
        let ex1 = excitation_at(wheel, harmonic_end);
        motion = rk4_step(m, seg, tau, dt, ex0, ex_half, ex1, motion);
        ex0 = ex1;
        st.steps_done += 1u;

        let q = motion.q;
        let v = motion.v;
        if (not_finite(q.x) || not_finite(q.y) || not_finite(q.z) || not_finite(v.x) || not_finite(v.y) || not_finite(v.z)) {
            st.failed = 1u;
        } else if (length(q) > params.bound) {
            st.failed = 2u;
        }
        if (st.failed != 0u) {
            st.fail_record = params.record;
            st.fail_step = k + 1u;
            break;
        }
        if (recording) {
            let tau_end = f32(k + 1u) * dt;
            let pen = penetration(m, seg, tau_end, ex1, q, v);
            let f = normal_force(m, pen.x, pen.y);
            acc.steps += 1u;
            if (f == 0.0) {
                acc.zero_steps += 1u;
                st.run += 1u;
                acc.longest = max(acc.longest, st.run);
                if (acc.first == 0u) {
                    acc.first = k + 1u;
                }
            } else {
                st.run = 0u;
            }
            acc.fn_min = min(acc.fn_min, f);
            acc.fn_max = max(acc.fn_max, f);
            sum = kahan_add(sum, f, params.one);
            sum_sq = kahan_add(sum_sq, f * f, params.one);
        }
    }

    st.q0 = motion.q.x;
    st.q1 = motion.q.y;
    st.q2 = motion.q.z;
    st.v0 = motion.v.x;
    st.v1 = motion.v.y;
    st.v2 = motion.v.z;
    st.wheel_lo = wheel.x;
    st.wheel_hi = wheel.y;
    states[i] = st;
    store_harmonic(i, 0u, h0);
    store_harmonic(i, 1u, h1);
    store_harmonic(i, 2u, h2);
    store_harmonic(i, 3u, h3);
    if (recording) {
        acc.sum = sum.x;
        acc.sum_c = sum.y;
        acc.sum_sq = sum_sq.x;
        acc.sum_sq_c = sum_sq.y;
        accums[slot] = acc;
    }
}
