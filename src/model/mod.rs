//! The physics of `docs/model.md` in f64, with no I/O: contact geometry,
//! the unilateral contact law, the equations of motion, one RK4 step, the
//! static equilibrium and the in-contact linearisation.
//!
//! Everything here works on variants whose uncertain inputs are already
//! resolved ([`VariantModel`]). The equations are written once over
//! [`Real`] (`normal_force_law`, `penetration_of`, `wheel_force`, `rhs`, `rk4`)
//! on per-segment [`Coefficients`]; the CPU engine runs them on one `f64` or
//! a pack of lanes. The one-variant functions `normal_force`, `penetration`,
//! `wheel_excitation`, `acceleration` and `rk4_step` call them on `f64`:
//! they are the twins that kernels/model.wgsl mirrors function by function
//! (tests/gpu.rs compares the two at random inputs).

pub mod loss;
pub mod metrics;
pub mod real;
pub mod surface;

use nalgebra::{Complex, Matrix3, Matrix6, Vector3};

pub use metrics::{Failure, SegmentMetrics, StepEnd, StepReduction, VariantOutcome};
pub use real::{Counted, OpCounts, Pack, Real};

/// Generalised coordinates or velocities `[x1, x2, xs]` (m or m/s).
pub(crate) type Vec3 = [f64; 3];

/// One residual harmonic of the wheel force, docs/model.md §6 (paper eq. 24).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Harmonic {
    /// Amplitude λi, N.
    pub amplitude: f64,
    /// Angular frequency 2π·fi, rad/s.
    pub omega: f64,
    /// Phase ψi, rad.
    pub phase: f64,
}

/// Robot parameters that may change with the pose (per segment), docs/model.md §3.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Robot {
    /// Reduced masses m1, m2, kg.
    pub m1: f64,
    pub m2: f64,
    /// Joint stiffnesses k1, k2 (translational via `a`), N/m.
    pub k1: f64,
    pub k2: f64,
    /// Joint damping d1, d2, N·s/m.
    pub d1: f64,
    pub d2: f64,
}

/// Machine (contact wheel, cover, belt) parameters of one variant, docs/model.md §3–6.
#[derive(Clone, Debug, PartialEq)]
pub struct Machine {
    /// Wheel mass ms, kg.
    pub ms: f64,
    /// Suspension stiffness ks, N/m.
    pub ks: f64,
    /// Suspension damping ds, N·s/m.
    pub ds: f64,
    /// Cover stiffness kt, N/mⁿ.
    pub kt: f64,
    /// Cover damping dt, N·s/m.
    pub dt: f64,
    /// Contact exponent n (1 = the paper's linear law).
    pub exponent: f64,
    /// Belt pretension S0, N.
    pub s0: f64,
    /// Wheel eccentricity e, m.
    pub eccentricity: f64,
    /// Runout factor κ (0 = centrifugal force only, 1 = full geometric runout).
    pub kappa: f64,
    /// Friction coefficient μ = Ft/Fn.
    pub mu: f64,
    /// Residual harmonics of the wheel force.
    pub harmonics: Vec<Harmonic>,
    /// Preston coefficient times belt speed, Kp·v_belt (m²/N · m/s); `None`
    /// when the study gives no Preston coefficient.
    pub removal_rate: Option<f64>,
}

/// Geometry of the contact for one pose and friction, docs/model.md §4.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Geometry {
    /// Projection of `q` on the contact normal.
    pub g: Vec3,
    /// Direction of the resultant contact force S.
    pub h: Vec3,
    /// s = √(1 + μ²), the ratio S / Fn.
    pub s: f64,
}

/// Contact geometry from the contact-normal angle `alpha`, the link angles
/// `theta1`, `theta2` (rad) and the friction coefficient `mu`, docs/model.md §4.
pub fn contact_geometry(alpha: f64, theta1: f64, theta2: f64, mu: f64) -> Geometry {
    let theta3 = alpha + mu.atan();
    Geometry {
        g: [(theta1 - alpha).sin(), (theta2 - alpha).sin(), alpha.cos()],
        h: [(theta1 - theta3).sin(), (theta2 - theta3).sin(), theta3.cos()],
        s: (1.0 + mu * mu).sqrt(),
    }
}

/// One segment of the path as the integrator sees it: everything constant
/// over the segment, with time measured from the segment's start.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    /// Number of integration steps nj ≥ 1.
    pub steps: usize,
    /// Path time at the segment's start, s.
    pub t_start: f64,
    pub robot: Robot,
    pub geometry: Geometry,
    /// Wheel angular speed ω = 2π·f, rad/s.
    pub omega: f64,
    /// Wheel angle φ at the segment's start, rad.
    pub phase_start: f64,
    /// Static part of δeff at the segment's start: δplan + c + cr·f², m.
    pub delta_start: f64,
    /// Its time derivative within the segment, m/s.
    pub delta_rate: f64,
}

/// Everything one variant needs to be integrated over the whole path.
#[derive(Clone, Debug, PartialEq)]
pub struct VariantModel {
    pub machine: Machine,
    pub segments: Vec<Segment>,
    /// Warm-up segment: segment 0's conditions with δ frozen, ending at t = 0.
    pub warmup: Segment,
}

impl VariantModel {
    /// The static start of docs/model.md §7: `(q, v)` at the equilibrium of
    /// segment 0, at rest.
    pub fn initial_state(&self) -> (Vec3, Vec3) {
        let first = &self.segments[0];
        let q = static_equilibrium(&self.machine, &first.robot, &first.geometry, first.delta_start);
        (q, [0.0; 3])
    }
}

/// Everything the right-hand side needs of one segment of one variant (or of
/// one lane of a pack of variants), precomputed once per segment: the
/// robot's and the wheel's coefficients, the contact law, the geometry and
/// the planned intersection, docs/model.md §3–6. The physics below is written
/// once over [`Real`]; `f64` gives the scalar path, a [`Pack`] the lanes.
#[derive(Clone, Copy, Debug)]
pub struct Coefficients<L> {
    /// 1/m1, 1/m2, 1/ms, 1/kg.
    pub inv_mass: [L; 3],
    /// k1 + k2, k2, d1 + d2, d2.
    pub k12: L,
    pub k2: L,
    pub d12: L,
    pub d2: L,
    /// Suspension stiffness and damping.
    pub ks: L,
    pub ds: L,
    /// Cover stiffness kt, damping dt and contact exponent n.
    pub kt: L,
    pub dt: L,
    pub exponent: L,
    /// Every lane has n = 1 (the linear law, no `pow`).
    pub linear: bool,
    pub g: [L; 3],
    pub h: [L; 3],
    pub s: L,
    /// δ at the segment's start and its rate, m and m/s.
    pub delta_start: L,
    pub delta_rate: L,
    /// κ·e and κ·e·ω.
    pub runout: L,
    pub runout_rate: L,
    /// ms·e·ω², the centrifugal force amplitude, N.
    pub centrifugal: L,
    /// Belt pretension S0, N.
    pub s0: L,
}

impl<L: Real> Coefficients<L> {
    /// The contact law of these lanes (docs/model.md §4).
    #[inline(always)]
    pub fn contact_law(&self) -> loss::ContactLaw<L> {
        loss::ContactLaw {
            kt: self.kt,
            dt: self.dt,
            exponent: self.exponent,
            linear: self.linear,
        }
    }

    /// Lane `i` from `parts[i]`; lanes past the end repeat the last part.
    pub fn gather(parts: &[(&Machine, &Segment)]) -> Self {
        let last = parts.len() - 1;
        let f = |get: &dyn Fn(&Machine, &Segment) -> f64| {
            L::from_fn(|i| {
                let (m, s) = parts[i.min(last)];
                get(m, s)
            })
        };
        Coefficients {
            inv_mass: [
                f(&|_, s| 1.0 / s.robot.m1),
                f(&|_, s| 1.0 / s.robot.m2),
                f(&|m, _| 1.0 / m.ms),
            ],
            k12: f(&|_, s| s.robot.k1 + s.robot.k2),
            k2: f(&|_, s| s.robot.k2),
            d12: f(&|_, s| s.robot.d1 + s.robot.d2),
            d2: f(&|_, s| s.robot.d2),
            ks: f(&|m, _| m.ks),
            ds: f(&|m, _| m.ds),
            kt: f(&|m, _| m.kt),
            dt: f(&|m, _| m.dt),
            exponent: f(&|m, _| m.exponent),
            linear: parts.iter().all(|(m, _)| m.exponent == 1.0),
            g: [
                f(&|_, s| s.geometry.g[0]),
                f(&|_, s| s.geometry.g[1]),
                f(&|_, s| s.geometry.g[2]),
            ],
            h: [
                f(&|_, s| s.geometry.h[0]),
                f(&|_, s| s.geometry.h[1]),
                f(&|_, s| s.geometry.h[2]),
            ],
            s: f(&|_, s| s.geometry.s),
            delta_start: f(&|_, s| s.delta_start),
            delta_rate: f(&|_, s| s.delta_rate),
            runout: f(&|m, _| m.kappa * m.eccentricity),
            runout_rate: f(&|m, s| m.kappa * m.eccentricity * s.omega),
            centrifugal: f(&|m, s| m.ms * m.eccentricity * s.omega * s.omega),
            s0: f(&|m, _| m.s0),
        }
    }
}

/// The coefficients of one variant's segment.
pub(crate) fn coefficients(machine: &Machine, seg: &Segment) -> Coefficients<f64> {
    Coefficients::gather(&[(machine, seg)])
}

/// The unilateral contact law, docs/model.md §4, for a segment's coefficients.
#[inline(always)]
pub(crate) fn normal_force_of<L: Real>(c: &Coefficients<L>, p: L, p_dot: L) -> L {
    normal_force_law(c.kt, c.dt, c.exponent, c.linear, p, p_dot)
}

/// [`contact_terms`] with a segment's coefficients.
#[inline(always)]
pub(crate) fn contact_terms_of<L: Real>(c: &Coefficients<L>, p: L, p_dot: L) -> (L, L) {
    contact_terms(c.kt, c.dt, c.exponent, c.linear, p, p_dot)
}

/// The unilateral contact law, docs/model.md §4: `kt·pⁿ + dt·ṗ`, clipped at zero
/// (never adhesive) and zero when the part is not pressed in. `linear`: every
/// lane has n = 1 (no `pow`).
#[inline(always)]
pub fn normal_force_law<L: Real>(kt: L, dt: L, exponent: L, linear: bool, p: L, p_dot: L) -> L {
    contact_terms(kt, dt, exponent, linear, p, p_dot).1
}

/// The elastic term `kt·pⁿ` (meaningful only where `p > 0`) and the
/// normal force of [`normal_force_law`], the elastic term computed once for
/// both (the loss measure of docs/model.md §9 bounds the contact margin
/// with it).
#[inline(always)]
pub fn contact_terms<L: Real>(kt: L, dt: L, exponent: L, linear: bool, p: L, p_dot: L) -> (L, L) {
    let zero = L::splat(0.0);
    let elastic = elastic_term(kt, exponent, linear, p);
    (
        elastic,
        L::select(p.le(zero), zero, dt.mul_add(p_dot, elastic).max(zero)),
    )
}

/// The cover's elastic force `kt·pⁿ` for `p >= 0` (docs/model.md §4).
/// `linear`: every lane has n = 1 (no `pow`); lanes with n = 1 keep the
/// linear law exactly.
#[inline(always)]
pub fn elastic_term<L: Real>(kt: L, exponent: L, linear: bool, p: L) -> L {
    if linear {
        kt * p
    } else {
        L::select(exponent.eq(L::splat(1.0)), kt * p, kt * p.powf(exponent))
    }
}

/// Normal force of one variant's contact, docs/model.md §4.
pub fn normal_force(machine: &Machine, p: f64, p_dot: f64) -> f64 {
    normal_force_law(
        machine.kt,
        machine.dt,
        machine.exponent,
        machine.exponent == 1.0,
        p,
        p_dot,
    )
}

#[inline(always)]
fn dot<L: Real>(a: &[L; 3], b: &[L; 3]) -> L {
    a[2].mul_add(b[2], a[1].mul_add(b[1], a[0] * b[0]))
}

/// The time-dependent excitation at one instant: the wheel angle φ as
/// `(sin φ, cos φ)` and the summed residual harmonics Σ λi cos(ωi t + ψi).
///
/// The CPU engine advances it by exact rotations ([`PhaseClock`]), the
/// direct reference computes it from the time ([`excitation`]), the GPU
/// kernel from fixed-point phase accumulators (kernels/integrate.wgsl).
/// Everything after it is shared.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Excitation<L = f64> {
    pub sin_phi: L,
    pub cos_phi: L,
    /// N.
    pub harmonic: L,
}

/// Σ λi cos(ωi t + ψi) at path time `t`, docs/model.md §6 (eq. 24).
#[inline]
pub(crate) fn harmonic_force(machine: &Machine, t: f64) -> f64 {
    machine
        .harmonics
        .iter()
        .map(|h| h.amplitude * (h.omega * t + h.phase).cos())
        .sum()
}

/// The excitation at local time `tau` (s from the segment's start), from
/// `sin`/`cos` of the angles themselves.
#[inline]
pub fn excitation(machine: &Machine, seg: &Segment, tau: f64) -> Excitation {
    let (sin_phi, cos_phi) = (seg.phase_start + seg.omega * tau).sin_cos();
    Excitation {
        sin_phi,
        cos_phi,
        harmonic: harmonic_force(machine, seg.t_start + tau),
    }
}

/// A rotation by a fixed angle: its cosine and sine.
#[derive(Clone, Copy, Debug)]
struct Rotation<L> {
    cos: L,
    sin: L,
}

impl<L: Real> Rotation<L> {
    /// `(cos, sin)` of an angle advanced by this rotation: 4 multiplications
    /// and 2 additions instead of a `sin`/`cos` pair.
    #[inline(always)]
    fn apply(&self, (c, s): (L, L)) -> (L, L) {
        (c.mul_add(self.cos, -(s * self.sin)), s.mul_add(self.cos, c * self.sin))
    }
}

/// One residual harmonic in a [`PhaseClock`].
#[derive(Clone, Debug)]
struct HarmonicClock<L> {
    amplitude: L,
    /// `(cos, sin)` of ωi·t + ψi at the current step's start.
    now: (L, L),
    half_step: Rotation<L>,
}

/// The wheel angle and the harmonic phases of one segment, advanced by exact
/// rotations per half step (docs/model.md §8 needs them at each step's start,
/// middle and end) instead of `sin`/`cos` in every RK4 stage. Every
/// [`PhaseClock::RESYNC`] steps the angles are recomputed from the time, so
/// the rounding of the rotations cannot accumulate (and |(cos, sin)| = 1 is
/// restored).
#[derive(Clone, Debug)]
pub struct PhaseClock<'a, L> {
    parts: &'a [(&'a Machine, &'a Segment)],
    time_step: f64,
    wheel: (L, L),
    wheel_half_step: Rotation<L>,
    harmonics: Vec<HarmonicClock<L>>,
    /// The excitation at the current step's start (the previous step's end).
    start: Excitation<L>,
}

impl<'a, L: Real> PhaseClock<'a, L> {
    /// Steps between re-synchronisations with the exact angles.
    pub(crate) const RESYNC: usize = 256;

    /// The clock at the segment's start; lanes as in [`Coefficients::gather`].
    pub fn new(parts: &'a [(&'a Machine, &'a Segment)], time_step: f64) -> Self {
        let last = parts.len() - 1;
        let part = |i: usize| parts[i.min(last)];
        let rotation = |omega: &dyn Fn(usize) -> f64| {
            let half = |i: usize| (omega(i) * (0.5 * time_step)).sin_cos();
            Rotation {
                cos: L::from_fn(|i| half(i).1),
                sin: L::from_fn(|i| half(i).0),
            }
        };
        let count = parts[0].0.harmonics.len();
        debug_assert!(parts.iter().all(|(m, _)| m.harmonics.len() == count));
        let harmonics = (0..count)
            .map(|k| HarmonicClock {
                amplitude: L::from_fn(|i| part(i).0.harmonics[k].amplitude),
                now: (L::splat(1.0), L::splat(0.0)),
                half_step: rotation(&|i| part(i).0.harmonics[k].omega),
            })
            .collect();
        let mut clock = PhaseClock {
            parts,
            time_step,
            wheel: (L::splat(1.0), L::splat(0.0)),
            wheel_half_step: rotation(&|i| part(i).1.omega),
            harmonics,
            start: Excitation {
                sin_phi: L::splat(0.0),
                cos_phi: L::splat(1.0),
                harmonic: L::splat(0.0),
            },
        };
        clock.sync(0.0);
        clock
    }

    /// Sets the angles from the local time `tau`, as [`excitation`] does.
    fn sync(&mut self, tau: f64) {
        let last = self.parts.len() - 1;
        let parts = self.parts;
        let part = |i: usize| parts[i.min(last)];
        let wheel: Vec<(f64, f64)> = (0..L::LANES)
            .map(|i| (part(i).1.phase_start + part(i).1.omega * tau).sin_cos())
            .collect();
        self.wheel = (L::from_fn(|i| wheel[i].1), L::from_fn(|i| wheel[i].0));
        for (k, h) in self.harmonics.iter_mut().enumerate() {
            let angle: Vec<(f64, f64)> = (0..L::LANES)
                .map(|i| {
                    let (m, seg) = part(i);
                    let hk = &m.harmonics[k];
                    (hk.omega * (seg.t_start + tau) + hk.phase).sin_cos()
                })
                .collect();
            h.now = (L::from_fn(|i| angle[i].1), L::from_fn(|i| angle[i].0));
        }
        self.start = self.evaluate();
    }

    /// The excitation at the current step's start.
    #[inline(always)]
    pub fn now(&self) -> Excitation<L> {
        self.start
    }

    /// The excitation of the current angles.
    #[inline(always)]
    fn evaluate(&self) -> Excitation<L> {
        let mut harmonic = L::splat(0.0);
        for h in &self.harmonics {
            harmonic = h.amplitude.mul_add(h.now.0, harmonic);
        }
        Excitation {
            sin_phi: self.wheel.1,
            cos_phi: self.wheel.0,
            harmonic,
        }
    }

    #[inline(always)]
    fn rotate_half_step(&mut self) {
        self.wheel = self.wheel_half_step.apply(self.wheel);
        for h in &mut self.harmonics {
            h.now = h.half_step.apply(h.now);
        }
    }

    /// The excitation at the start, middle and end of step `k` (which must
    /// follow step `k − 1`); the clock moves to the step's end.
    #[inline(always)]
    pub fn step(&mut self, k: usize) -> [Excitation<L>; 3] {
        let start = self.start;
        self.rotate_half_step();
        let middle = self.evaluate();
        if (k + 1).is_multiple_of(Self::RESYNC) {
            self.sync((k + 1) as f64 * self.time_step);
        } else {
            self.rotate_half_step();
            self.start = self.evaluate();
        }
        [start, middle, self.start]
    }
}

/// Penetration `p` and its rate `ṗ` at local time `tau`, docs/model.md §4–5.
#[inline(always)]
pub(crate) fn penetration_of<L: Real>(
    c: &Coefficients<L>,
    tau: L,
    ex: &Excitation<L>,
    q: &[L; 3],
    v: &[L; 3],
) -> (L, L) {
    let delta = c.runout.mul_add(ex.sin_phi, c.delta_rate.mul_add(tau, c.delta_start));
    let delta_dot = c.runout_rate.mul_add(ex.cos_phi, c.delta_rate);
    (delta - dot(&c.g, q), delta_dot - dot(&c.g, v))
}

/// Penetration `p` and its rate `ṗ` of one variant at local time `tau`.
pub fn penetration(machine: &Machine, seg: &Segment, tau: f64, ex: &Excitation, q: &Vec3, v: &Vec3) -> (f64, f64) {
    penetration_of(&coefficients(machine, seg), tau, ex, q, v)
}

/// External force on the wheel DOF besides the contact: centrifugal force of
/// the eccentricity, belt pretension and residual harmonics, docs/model.md §6.
#[inline(always)]
pub(crate) fn wheel_force<L: Real>(c: &Coefficients<L>, ex: &Excitation<L>) -> L {
    c.centrifugal.mul_add(ex.sin_phi, c.s0) + ex.harmonic
}

/// [`wheel_force`] of one variant.
pub fn wheel_excitation(machine: &Machine, seg: &Segment, ex: &Excitation) -> f64 {
    wheel_force(&coefficients(machine, seg), ex)
}

/// Right-hand side of the equations of motion, docs/model.md §3: the
/// accelerations for the state `(q, v)` at local time `tau` with excitation `ex`.
#[inline(always)]
pub(crate) fn rhs<L: Real>(c: &Coefficients<L>, tau: L, ex: &Excitation<L>, q: &[L; 3], v: &[L; 3]) -> [L; 3] {
    rhs_with_force(c, ex, normal_force_at(c, tau, ex, q, v), q, v)
}

/// The normal force at local time `tau` for the state `(q, v)`.
#[inline(always)]
pub fn normal_force_at<L: Real>(c: &Coefficients<L>, tau: L, ex: &Excitation<L>, q: &[L; 3], v: &[L; 3]) -> L {
    let (p, p_dot) = penetration_of(c, tau, ex, q, v);
    normal_force_of(c, p, p_dot)
}

/// [`rhs`] given the normal force `fn_` of that state.
#[inline(always)]
pub(crate) fn rhs_with_force<L: Real>(
    c: &Coefficients<L>,
    ex: &Excitation<L>,
    fn_: L,
    q: &[L; 3],
    v: &[L; 3],
) -> [L; 3] {
    let resultant = c.s * fn_;
    let wheel = wheel_force(c, ex);
    // Each force as a chain of fused multiply-adds, term by term as in docs/model.md §3.
    let f1 = c.k2.mul_add(
        q[1],
        (-c.k12).mul_add(q[0], c.d2.mul_add(v[1], (-c.d12).mul_add(v[0], resultant * c.h[0]))),
    );
    let f2 = (-c.k2).mul_add(
        q[1],
        c.k2.mul_add(q[0], (-c.d2).mul_add(v[1], c.d2.mul_add(v[0], resultant * c.h[1]))),
    );
    let f3 = (-c.ks).mul_add(q[2], (-c.ds).mul_add(v[2], resultant.mul_add(c.h[2], wheel)));
    [f1 * c.inv_mass[0], f2 * c.inv_mass[1], f3 * c.inv_mass[2]]
}

/// [`rhs`] of one variant.
pub fn acceleration(machine: &Machine, seg: &Segment, tau: f64, ex: &Excitation, q: &Vec3, v: &Vec3) -> Vec3 {
    rhs(&coefficients(machine, seg), tau, ex, q, v)
}

/// One classic RK4 step of length `time_step` from local time `tau`, docs/model.md §8,
/// given the excitation at the step's start, middle and end (`ex`) and the
/// normal force at the step's start (`fn_start`, the previous step's end
/// force, which the engines compute for their metrics anyway). The
/// segment's coefficients hold for all four stages.
#[inline(always)]
pub fn rk4<L: Real>(
    c: &Coefficients<L>,
    tau: L,
    time_step: f64,
    ex: &[Excitation<L>; 3],
    fn_start: L,
    q: &mut [L; 3],
    v: &mut [L; 3],
) {
    let half = L::splat(0.5 * time_step);
    let full = L::splat(time_step);
    let axpy = |x: &[L; 3], a: L, y: &[L; 3]| [a.mul_add(y[0], x[0]), a.mul_add(y[1], x[1]), a.mul_add(y[2], x[2])];

    let k1q = *v;
    let k1v = rhs_with_force(c, &ex[0], fn_start, q, v);
    let q2 = axpy(q, half, &k1q);
    let v2 = axpy(v, half, &k1v);
    let k2q = v2;
    let k2v = rhs(c, tau + half, &ex[1], &q2, &v2);
    let q3 = axpy(q, half, &k2q);
    let v3 = axpy(v, half, &k2v);
    let k3q = v3;
    let k3v = rhs(c, tau + half, &ex[1], &q3, &v3);
    let q4 = axpy(q, full, &k3q);
    let v4 = axpy(v, full, &k3v);
    let k4q = v4;
    let k4v = rhs(c, tau + full, &ex[2], &q4, &v4);

    let sixth = L::splat(time_step / 6.0);
    let two = L::splat(2.0);
    for i in 0..3 {
        q[i] = sixth.mul_add(two.mul_add(k3q[i], two.mul_add(k2q[i], k1q[i])) + k4q[i], q[i]);
        v[i] = sixth.mul_add(two.mul_add(k3v[i], two.mul_add(k2v[i], k1v[i])) + k4v[i], v[i]);
    }
}

/// [`rk4`] of one variant.
pub fn rk4_step(
    machine: &Machine,
    seg: &Segment,
    tau: f64,
    time_step: f64,
    ex: &[Excitation; 3],
    q: &mut Vec3,
    v: &mut Vec3,
) {
    let c = coefficients(machine, seg);
    let fn_start = normal_force_at(&c, tau, &ex[0], q, v);
    rk4(&c, tau, time_step, ex, fn_start, q, v);
}

/// Stiffness matrix K of docs/model.md §3.
pub fn stiffness_matrix(robot: &Robot, ks: f64) -> Matrix3<f64> {
    Matrix3::new(
        robot.k1 + robot.k2,
        -robot.k2,
        0.0,
        -robot.k2,
        robot.k2,
        0.0,
        0.0,
        0.0,
        ks,
    )
}

/// Damping matrix D of docs/model.md §3.
pub(crate) fn damping_matrix(robot: &Robot, ds: f64) -> Matrix3<f64> {
    Matrix3::new(
        robot.d1 + robot.d2,
        -robot.d2,
        0.0,
        -robot.d2,
        robot.d2,
        0.0,
        0.0,
        0.0,
        ds,
    )
}

/// Mass matrix M of docs/model.md §3.
pub(crate) fn mass_matrix(robot: &Robot, ms: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(robot.m1, robot.m2, ms))
}

fn outer(a: &Vec3, b: &Vec3) -> Matrix3<f64> {
    Vector3::from(*a) * Vector3::from(*b).transpose()
}

/// Static equilibrium of docs/model.md §7 for a static intersection `delta0` (m):
/// returns `q` (m). Solves the linear balance, then Newton's method for a
/// contact exponent `n ≠ 1`; without contact, `K q = S0·e3`.
pub(crate) fn static_equilibrium(machine: &Machine, robot: &Robot, geo: &Geometry, delta0: f64) -> Vec3 {
    let k = stiffness_matrix(robot, machine.ks);
    let g = Vector3::from(geo.g);
    let h = Vector3::from(geo.h);
    let e3 = Vector3::new(0.0, 0.0, 1.0);
    let free = || {
        let q = k.lu().solve(&(machine.s0 * e3)).unwrap_or_else(Vector3::zeros);
        [q[0], q[1], q[2]]
    };
    let a = k + geo.s * machine.kt * outer(&geo.h, &geo.g);
    let rhs = geo.s * machine.kt * delta0 * h + machine.s0 * e3;
    let Some(mut q) = a.lu().solve(&rhs) else {
        return free();
    };
    if delta0 - g.dot(&q) <= 0.0 {
        return free();
    }
    if machine.exponent != 1.0 {
        // Newton on K q − s·kt·pⁿ·h − S0·e3 = 0, halving steps that leave contact.
        for _ in 0..100 {
            let p = delta0 - g.dot(&q);
            let residual = k * q - geo.s * machine.kt * p.powf(machine.exponent) * h - machine.s0 * e3;
            let tangent = machine.exponent * machine.kt * p.powf(machine.exponent - 1.0);
            let jac = k + geo.s * tangent * h * g.transpose();
            let Some(step) = jac.lu().solve(&residual) else {
                break;
            };
            let mut lambda = 1.0;
            let mut next = q - step;
            while delta0 - g.dot(&next) <= 0.0 && lambda > 1e-12 {
                lambda *= 0.5;
                next = q - lambda * step;
            }
            let converged = step.norm() <= 1e-15 + 1e-13 * q.norm();
            q = next;
            if converged {
                break;
            }
        }
    }
    [q[0], q[1], q[2]]
}

/// Tangent contact stiffness at penetration `p`: `n·kt·pⁿ⁻¹` (kt for n = 1).
pub(crate) fn contact_tangent_stiffness(machine: &Machine, p: f64) -> f64 {
    if machine.exponent == 1.0 {
        machine.kt
    } else {
        machine.exponent * machine.kt * p.max(0.0).powf(machine.exponent - 1.0)
    }
}

/// The in-contact linearisation of one pose about its static point.
#[derive(Clone, Debug)]
pub struct Linearisation {
    /// Static state, m.
    pub q_static: Vec3,
    /// Static normal force, N (0 when the static point is out of contact).
    pub fn_static: f64,
    /// √|λ| of the eigenvalues of `M⁻¹(K + s·k·h gᵀ)`, rad/s, ascending;
    /// NaN where they could not be computed (non-finite or degenerate input).
    pub natural_omega: [f64; 3],
    /// Eigenvalues of the 6×6 first-order system with damping and friction
    /// (empty where they could not be computed).
    pub state_eigenvalues: Vec<Complex<f64>>,
}

impl Linearisation {
    /// Largest real part of the state eigenvalues, 1/s (> 0: friction-induced chatter).
    pub(crate) fn max_growth_rate(&self) -> f64 {
        self.state_eigenvalues
            .iter()
            .map(|l| l.re)
            .fold(f64::NEG_INFINITY, f64::max)
    }
}

/// Linearises one pose in contact about its static point, docs/model.md §13.
pub fn linearise(machine: &Machine, robot: &Robot, geo: &Geometry, delta0: f64) -> Linearisation {
    let q_static = static_equilibrium(machine, robot, geo, delta0);
    let p = delta0 - dot(&geo.g, &q_static);
    let fn_static = normal_force(machine, p, 0.0);
    let tangent = if p > 0.0 {
        contact_tangent_stiffness(machine, p)
    } else {
        machine.kt
    };
    let m_inv = Matrix3::from_diagonal(&Vector3::new(1.0 / robot.m1, 1.0 / robot.m2, 1.0 / machine.ms));
    let hg = outer(&geo.h, &geo.g);
    let stiff = stiffness_matrix(robot, machine.ks) + geo.s * tangent * hg;
    let damp = damping_matrix(robot, machine.ds) + geo.s * machine.dt * hg;
    let mut natural_omega = [f64::NAN; 3];
    for (slot, lambda) in natural_omega
        .iter_mut()
        .zip(bounded_eigenvalues(dynamic(&(m_inv * stiff))))
    {
        *slot = lambda.norm().sqrt();
    }
    natural_omega.sort_by(f64::total_cmp);
    let mut a = Matrix6::<f64>::zeros();
    a.fixed_view_mut::<3, 3>(0, 3).copy_from(&Matrix3::identity());
    a.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-m_inv * stiff));
    a.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-m_inv * damp));
    let state_eigenvalues = bounded_eigenvalues(dynamic(&a));
    Linearisation {
        q_static,
        fn_static,
        natural_omega,
        state_eigenvalues,
    }
}

/// A fixed-size square matrix as a dynamic one (for the bounded Schur form).
fn dynamic<const N: usize>(m: &nalgebra::SMatrix<f64, N, N>) -> nalgebra::DMatrix<f64> {
    nalgebra::DMatrix::from_column_slice(N, N, m.as_slice())
}

/// The most QR iterations of an eigenvalue computation: a 6×6 matrix needs
/// a few dozen; subnormal or non-finite entries may never converge.
const MAX_EIGEN_ITERATIONS: usize = 10_000;

/// The eigenvalues of `m`, or none when its entries are not finite or the
/// iteration does not converge within [`MAX_EIGEN_ITERATIONS`]: always ends.
fn bounded_eigenvalues(m: nalgebra::DMatrix<f64>) -> Vec<Complex<f64>> {
    if !m.iter().all(|x| x.is_finite()) {
        return Vec::new();
    }
    m.try_schur(f64::EPSILON, MAX_EIGEN_ITERATIONS)
        .map(|schur| schur.complex_eigenvalues().iter().copied().collect())
        .unwrap_or_default()
}

/// Steady-state normal-force amplitude per metre of eccentricity of the
/// linear in-contact system at wheel speed `omega` (rad/s), docs/model.md §11
/// case 1: `|(kt + iω dt)(κ − g·q̂)|` for `e = 1`.
pub fn force_amplitude_per_eccentricity(machine: &Machine, robot: &Robot, geo: &Geometry, omega: f64) -> f64 {
    let c = |x: f64| Complex::new(x, 0.0);
    let iw = Complex::new(0.0, omega);
    let hg = outer(&geo.h, &geo.g);
    let m = mass_matrix(robot, machine.ms);
    let d = damping_matrix(robot, machine.ds) + geo.s * machine.dt * hg;
    let k = stiffness_matrix(robot, machine.ks) + geo.s * machine.kt * hg;
    let z = m.map(|x| c(-omega * omega * x)) + d.map(|x| iw * x) + k.map(c);
    let cover = c(machine.kt) + iw * machine.dt;
    let h = Vector3::from(geo.h).map(c);
    let g = Vector3::from(geo.g).map(c);
    let rhs = h * (c(geo.s) * cover * c(machine.kappa)) + Vector3::new(c(0.0), c(0.0), c(machine.ms * omega * omega));
    let Some(q_hat) = z.lu().solve(&rhs) else {
        return f64::INFINITY;
    };
    (cover * (c(machine.kappa) - g.dot(&q_hat))).norm()
}

/// Mechanical energy of the conservative system (D = 0, dt = 0, μ = 0):
/// kinetic + springs + cover − work potential of S0, J. Used to check
/// docs/model.md §11 case 4.
pub fn mechanical_energy(machine: &Machine, seg: &Segment, tau: f64, q: &Vec3, v: &Vec3) -> f64 {
    let r = &seg.robot;
    let kinetic = 0.5 * (r.m1 * v[0] * v[0] + r.m2 * v[1] * v[1] + machine.ms * v[2] * v[2]);
    let springs = 0.5 * (r.k1 * q[0] * q[0] + r.k2 * (q[1] - q[0]).powi(2) + machine.ks * q[2] * q[2]);
    let (p, _) = penetration(machine, seg, tau, &excitation(machine, seg, tau), q, v);
    let n = machine.exponent;
    let cover = if p > 0.0 {
        machine.kt * p.powf(n + 1.0) / (n + 1.0)
    } else {
        0.0
    };
    kinetic + springs + cover - machine.s0 * q[2]
}
