// Test entry points (appended to kernels/model.wgsl in the tests): evaluate
// each model function the kernel uses on host-made inputs, so the tests can
// compare it with its f64 twin in src/model.

struct TwinCase {
    machine: Machine,
    seg: Segment,
    tau: f32,
    dt: f32,
    p: f32,
    p_dot: f32,
    q0: f32, q1: f32, q2: f32,
    v0: f32, v1: f32, v2: f32,
    ex0_sin: f32, ex0_cos: f32, ex0_harmonic: f32,
    exh_sin: f32, exh_cos: f32, exh_harmonic: f32,
    ex1_sin: f32, ex1_cos: f32, ex1_harmonic: f32,
    _pad: f32,
}

struct TwinResult {
    normal_force: f32,
    pen_p: f32,
    pen_p_dot: f32,
    wheel: f32,
    acc0: f32, acc1: f32, acc2: f32,
    q0: f32, q1: f32, q2: f32,
    v0: f32, v1: f32, v2: f32,
    _pad0: f32, _pad1: f32, _pad2: f32,
}

@group(0) @binding(0) var<storage, read> cases: array<TwinCase>;
@group(0) @binding(1) var<storage, read_write> results: array<TwinResult>;

@compute @workgroup_size(64)
fn twins(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= arrayLength(&cases)) {
        return;
    }
    let c = cases[i];
    let q = vec3<f32>(c.q0, c.q1, c.q2);
    let v = vec3<f32>(c.v0, c.v1, c.v2);
    let ex0 = Excitation(c.ex0_sin, c.ex0_cos, c.ex0_harmonic);
    let exh = Excitation(c.exh_sin, c.exh_cos, c.exh_harmonic);
    let ex1 = Excitation(c.ex1_sin, c.ex1_cos, c.ex1_harmonic);
    var r: TwinResult;
    r.normal_force = normal_force(c.machine, c.p, c.p_dot);
    let pen = penetration(c.machine, c.seg, c.tau, ex0, q, v);
    r.pen_p = pen.x;
    r.pen_p_dot = pen.y;
    r.wheel = wheel_excitation(c.machine, c.seg, ex0);
    let a = acceleration(c.machine, c.seg, c.tau, ex0, q, v);
    r.acc0 = a.x;
    r.acc1 = a.y;
    r.acc2 = a.z;
    let next = rk4_step(c.machine, c.seg, c.tau, c.dt, ex0, exh, ex1, Motion(q, v));
    r.q0 = next.q.x;
    r.q1 = next.q.y;
    r.q2 = next.q.z;
    r.v0 = next.v.x;
    r.v1 = next.v.y;
    r.v2 = next.v.z;
    results[i] = r;
}

// Phase accumulation: advance a fixed-point phase `n` times over repeated
// dispatches (llvmpipe ends an invocation after 65 535 loop iterations in
// all, so each dispatch does at most 60 000), then report sin and cos.
struct PhaseCase {
    step_lo: u32,
    step_hi: u32,
    n: u32,
    _pad: u32,
}

struct PhaseState {
    lo: u32,
    hi: u32,
    done: u32,
    _pad: u32,
    sin_phi: f32,
    cos_phi: f32,
    _pad1: f32,
    _pad2: f32,
}

@group(0) @binding(0) var<storage, read> phase_cases: array<PhaseCase>;
@group(0) @binding(1) var<storage, read_write> phase_states: array<PhaseState>;

@compute @workgroup_size(64)
fn phases(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= arrayLength(&phase_cases)) {
        return;
    }
    let c = phase_cases[i];
    var st = phase_states[i];
    var phase = vec2<u32>(st.lo, st.hi);
    let step = vec2<u32>(c.step_lo, c.step_hi);
    let todo = min(c.n - st.done, 60000u);
    for (var k = 0u; k < todo; k++) {
        phase = phase_add(phase, step);
    }
    let phi = phase_radians(phase);
    st.lo = phase.x;
    st.hi = phase.y;
    st.done += todo;
    st.sin_phi = sin(phi);
    st.cos_phi = cos(phi);
    phase_states[i] = st;
}

// Summation: the kernel's compensated sum and a naive f32 sum of the same
// terms, 60 000 terms per dispatch, carried over in `sum_state`.
struct SumParams {
    one: f32,
    _pad0: f32,
    _pad1: f32,
    _pad2: f32,
}

struct SumState {
    sum: f32,
    c: f32,
    naive: f32,
    cursor: u32,
}

@group(0) @binding(0) var<storage, read> terms: array<f32>;
@group(0) @binding(1) var<storage, read> sum_params: SumParams;
@group(0) @binding(2) var<storage, read_write> sum_state: SumState;

@compute @workgroup_size(1)
fn sum_terms() {
    var st = sum_state;
    var compensated = vec2<f32>(st.sum, st.c);
    let end = min(arrayLength(&terms), st.cursor + 60000u);
    for (var k = st.cursor; k < end; k++) {
        compensated = kahan_add(compensated, terms[k], sum_params.one);
        st.naive += terms[k];
    }
    st.sum = compensated.x;
    st.c = compensated.y;
    st.cursor = end;
    sum_state = st;
}
