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
    return max(elastic_term(m, p) + m.dt * p_dot, 0.0);
}

// The cover's elastic force kt·p^n for p >= 0.
fn elastic_term(m: Machine, p: f32) -> f32 {
    if (m.exponent == 1.0) {
        return m.kt * p;
    }
    return m.kt * pow(p, m.exponent);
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

// Contact loss between step ends (docs/model.md §9; the host's twin is
// src/model/loss.rs): the loss measures of one segment, in steps.
struct LossRuns {
    loss: f32,
    run: f32,
    longest: f32,
    first: f32,
}

// min(kt·p, kt·max(p, 0)^n + dt·p_dot): Fn = 0 exactly where it is <= 0.
fn contact_margin(m: Machine, p: f32, p_dot: f32) -> f32 {
    return min(m.kt * p, elastic_term(m, max(p, 0.0)) + m.dt * p_dot);
}

// Bounds (lo, hi) of the margin of the step's cubic Hermite interpolant of
// the penetration from its ends e0, e1 = (p, p_dot).
fn margin_bounds(m: Machine, e0: vec2<f32>, e1: vec2<f32>, h: f32) -> vec2<f32> {
    let dp = e1.x - e0.x;
    let a = h * e0.y - dp;
    let b = h * e1.y - dp;
    let p_dev = 0.25 * max(abs(a), abs(b));
    let v_dev = (0.75 / h) * abs(a + b);
    let lo = contact_margin(m, min(e0.x, e1.x) - p_dev, min(e0.y, e1.y) - v_dev);
    let hi = contact_margin(m, max(e0.x, e1.x) + p_dev, max(e0.y, e1.y) + v_dev);
    return vec2<f32>(lo, hi);
}

// The margin of the interpolant at s in [0, 1] of the step.
fn margin_at(m: Machine, e0: vec2<f32>, e1: vec2<f32>, h: f32, s: f32) -> f32 {
    let s2 = s * s;
    let s3 = s2 * s;
    let p = (2.0 * s3 - 3.0 * s2 + 1.0) * e0.x + (s3 - 2.0 * s2 + s) * h * e0.y
        + (3.0 * s2 - 2.0 * s3) * e1.x + (s3 - s2) * h * e1.y;
    let p_dot = (6.0 * s2 - 6.0 * s) * (e0.x - e1.x) / h + (3.0 * s2 - 4.0 * s + 1.0) * e0.y
        + (3.0 * s2 - 2.0 * s) * e1.y;
    return contact_margin(m, p, p_dot);
}

// Loss of length len that began at start (or earlier, when a run is open).
fn loss_lose(r: LossRuns, start: f32, len: f32) -> LossRuns {
    var o = r;
    if (o.first < 0.0) {
        o.first = start;
    }
    o.loss += len;
    o.run += len;
    o.longest = max(o.longest, o.run);
    return o;
}

// The stretch from k + a to k + b whose margin goes linearly from ma to mb.
fn loss_piece(r: LossRuns, k: f32, a: f32, b: f32, ma: f32, mb: f32) -> LossRuns {
    let lost_a = ma <= 0.0;
    let lost_b = mb <= 0.0;
    if (lost_a && lost_b) {
        return loss_lose(r, k + a, b - a);
    }
    if (!lost_a && !lost_b) {
        var o = r;
        o.run = 0.0;
        return o;
    }
    let x = a + (b - a) * (ma / (ma - mb));
    if (lost_a) {
        var o = loss_lose(r, k + a, x - a);
        o.run = 0.0;
        return o;
    }
    return loss_lose(r, k + x, b - x);
}

// Step k on SUB_STEPS = 8 pieces, unrolled: llvmpipe counts loop iterations.
fn loss_pieces(r: LossRuns, m: Machine, k: f32, e0: vec2<f32>, e1: vec2<f32>, h: f32, m0: f32, m8: f32) -> LossRuns {
    let m1 = margin_at(m, e0, e1, h, 0.125);
    let m2 = margin_at(m, e0, e1, h, 0.25);
    let m3 = margin_at(m, e0, e1, h, 0.375);
    let m4 = margin_at(m, e0, e1, h, 0.5);
    let m5 = margin_at(m, e0, e1, h, 0.625);
    let m6 = margin_at(m, e0, e1, h, 0.75);
    let m7 = margin_at(m, e0, e1, h, 0.875);
    var o = loss_piece(r, k, 0.0, 0.125, m0, m1);
    o = loss_piece(o, k, 0.125, 0.25, m1, m2);
    o = loss_piece(o, k, 0.25, 0.375, m2, m3);
    o = loss_piece(o, k, 0.375, 0.5, m3, m4);
    o = loss_piece(o, k, 0.5, 0.625, m4, m5);
    o = loss_piece(o, k, 0.625, 0.75, m5, m6);
    o = loss_piece(o, k, 0.75, 0.875, m6, m7);
    return loss_piece(o, k, 0.875, 1.0, m7, m8);
}

// One recorded step k from its ends e0, e1: whole where the margin keeps
// one sign, else on pieces.
fn loss_step(r: LossRuns, m: Machine, k: f32, e0: vec2<f32>, e1: vec2<f32>, h: f32) -> LossRuns {
    let bounds = margin_bounds(m, e0, e1, h);
    if (bounds.x > 0.0) {
        var o = r;
        o.run = 0.0;
        return o;
    }
    if (bounds.y <= 0.0) {
        return loss_lose(r, k, 1.0);
    }
    return loss_pieces(r, m, k, e0, e1, h, contact_margin(m, e0.x, e0.y), contact_margin(m, e1.x, e1.y));
}
