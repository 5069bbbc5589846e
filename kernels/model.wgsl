// The physics of docs/model.md in f32: the mirror of src/model/mod.rs,
// function by function, same names, same order, same equations as its
// one-variant f64 functions (normal_force, penetration, wheel_excitation,
// acceleration, rk4_step, which call the generic CPU code there). Only the
// rounding differs: here plain f32 operations and divisions by the masses,
// there f64 with explicit fused multiply-adds, multiplications by 1/m, a
// polynomial pow and (in the CPU engine) rotation-updated phases where this
// kernel uses fixed-point phases. tests/gpu.rs checks every function against
// its f64 twin at random inputs and the engines against each other.
// Host-side twins of the structs live in src/engine/gpu/layout.rs (checked
// against naga's reflection).

// One variant's machine parameters (src/model: Machine). 12 words.
struct Machine {
    ms: f32,            // wheel mass, kg
    ks: f32,            // suspension stiffness, N/m
    ds: f32,            // suspension damping, N*s/m
    kt: f32,            // cover stiffness, N/m^n
    dt: f32,            // cover damping, N*s/m
    exponent: f32,      // contact exponent n
    s0: f32,            // belt pretension, N
    eccentricity: f32,  // e, m
    kappa: f32,         // runout factor
    _pad0: f32,
    _pad1: f32,
    _pad2: f32,
}

// One segment of one variant (src/model: Segment with Robot and Geometry). 20 words.
struct Segment {
    m1: f32, m2: f32,           // kg
    k1: f32, k2: f32,           // N/m
    d1: f32, d2: f32,           // N*s/m
    g0: f32, g1: f32, g2: f32,  // projection on the contact normal
    h0: f32, h1: f32, h2: f32,  // direction of the resultant
    s: f32,                     // sqrt(1 + mu^2)
    omega: f32,                 // wheel angular speed, rad/s
    delta_start: f32,           // static part of delta_eff at the segment start, m
    delta_rate: f32,            // its rate, m/s
    phase_step_lo: u32,         // wheel-angle advance per step, 64-bit fixed point turns
    phase_step_hi: u32,
    phase_half_lo: u32,         // ... per half step
    phase_half_hi: u32,
}

// The excitation at one instant (src/model: Excitation).
struct Excitation {
    sin_phi: f32,
    cos_phi: f32,
    harmonic: f32,   // sum of residual harmonics, N
}

// Position and velocity of the three DOFs.
struct Motion {
    q: vec3<f32>,
    v: vec3<f32>,
}

// docs/model.md §4: unilateral contact, no adhesion.
fn normal_force(m: Machine, p: f32, p_dot: f32) -> f32 {
    if (p <= 0.0) {
        return 0.0;
    }
    var elastic: f32;
    if (m.exponent == 1.0) {
        elastic = m.kt * p;
    } else {
        elastic = m.kt * pow(p, m.exponent);
    }
    return max(elastic + m.dt * p_dot, 0.0);
}

// docs/model.md §4-5: penetration p and its rate at local time tau.
fn penetration(m: Machine, seg: Segment, tau: f32, ex: Excitation, q: vec3<f32>, v: vec3<f32>) -> vec2<f32> {
    let g = vec3<f32>(seg.g0, seg.g1, seg.g2);
    let runout = m.kappa * m.eccentricity;
    let delta = seg.delta_start + seg.delta_rate * tau + runout * ex.sin_phi;
    let delta_dot = seg.delta_rate + runout * seg.omega * ex.cos_phi;
    return vec2<f32>(delta - dot(g, q), delta_dot - dot(g, v));
}

// docs/model.md §6: centrifugal force, belt pretension and residual harmonics on the wheel.
fn wheel_excitation(m: Machine, seg: Segment, ex: Excitation) -> f32 {
    return m.ms * m.eccentricity * seg.omega * seg.omega * ex.sin_phi + m.s0 + ex.harmonic;
}

// docs/model.md §3: accelerations for the state (q, v).
fn acceleration(m: Machine, seg: Segment, tau: f32, ex: Excitation, q: vec3<f32>, v: vec3<f32>) -> vec3<f32> {
    let pen = penetration(m, seg, tau, ex, q, v);
    let resultant = seg.s * normal_force(m, pen.x, pen.y);
    let wheel = wheel_excitation(m, seg, ex);
    let f1 = resultant * seg.h0 - (seg.d1 + seg.d2) * v.x + seg.d2 * v.y - (seg.k1 + seg.k2) * q.x + seg.k2 * q.y;
    let f2 = resultant * seg.h1 + seg.d2 * v.x - seg.d2 * v.y + seg.k2 * q.x - seg.k2 * q.y;
    let f3 = resultant * seg.h2 + wheel - m.ds * v.z - m.ks * q.z;
    return vec3<f32>(f1 / seg.m1, f2 / seg.m2, f3 / m.ms);
}

// docs/model.md §8: one classic RK4 step, excitation at the start, middle and end.
fn rk4_step(m: Machine, seg: Segment, tau: f32, time_step: f32, ex0: Excitation, ex_half: Excitation, ex1: Excitation, state: Motion) -> Motion {
    let half = 0.5 * time_step;
    let q = state.q;
    let v = state.v;
    let k1q = v;
    let k1v = acceleration(m, seg, tau, ex0, q, v);
    let q2 = q + half * k1q;
    let v2 = v + half * k1v;
    let k2q = v2;
    let k2v = acceleration(m, seg, tau + half, ex_half, q2, v2);
    let q3 = q + half * k2q;
    let v3 = v + half * k2v;
    let k3q = v3;
    let k3v = acceleration(m, seg, tau + half, ex_half, q3, v3);
    let q4 = q + time_step * k3q;
    let v4 = v + time_step * k3v;
    let k4q = v4;
    let k4v = acceleration(m, seg, tau + time_step, ex1, q4, v4);
    let sixth = time_step / 6.0;
    return Motion(q + sixth * (k1q + 2.0 * k2q + 2.0 * k3q + k4q), v + sixth * (k1v + 2.0 * k2v + 2.0 * k3v + k4v));
}

// ---- GPU-only helpers (no f64 twin: they replace f64 arithmetic) ----

// Angles are 64-bit fixed-point fractions of a turn, vec2(lo, hi): integer
// addition is exact and wraps at a full turn, so a phase stays accurate over
// any path length in f32 (no sin of a large absolute time).
fn phase_add(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    let lo = a.x + b.x;
    let carry = select(0u, 1u, lo < a.x);
    return vec2<u32>(lo, a.y + b.y + carry);
}

// The angle in radians in [-pi, pi) of a fixed-point phase.
fn phase_radians(a: vec2<u32>) -> f32 {
    // Signed high word: 2^-32 turn resolution before rounding to f32.
    return f32(bitcast<i32>(a.y)) * 1.4629180792671596e-9;  // 2*pi / 2^32
}

// Kahan-compensated addition of x to (sum, compensation). `one` is a
// uniform equal to 1.0 that the shader compiler cannot see through, so it
// cannot reassociate the compensation away (the engine tests check this).
fn kahan_add(acc: vec2<f32>, x: f32, one: f32) -> vec2<f32> {
    let y = x - acc.y;
    let t = acc.x + y;
    let c = (t * one - acc.x) - y;
    return vec2<f32>(t, c);
}

// True when x is NaN or infinite, tested on the bits (shader compilers may
// assume float comparisons never see NaN).
fn not_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) == 0x7f800000u;
}
