//! The physics of `shared/MODEL.md` in f64, with no I/O: contact geometry,
//! the unilateral contact law, the equations of motion, one RK4 step, the
//! static equilibrium and the in-contact linearisation.
//!
//! Everything here works on one variant whose uncertain inputs are already
//! resolved ([`VariantModel`]); the engines call these functions in their
//! integration loops, and the GPU kernels mirror them function by function.

use nalgebra::{Complex, Matrix3, Matrix6, Vector3};

/// Generalised coordinates or velocities `[x1, x2, xs]` (m or m/s).
pub type Vec3 = [f64; 3];

/// One residual harmonic of the wheel force, MODEL.md §6 (paper eq. 24).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Harmonic {
    /// Amplitude λi, N.
    pub amplitude: f64,
    /// Angular frequency 2π·fi, rad/s.
    pub omega: f64,
    /// Phase ψi, rad.
    pub phase: f64,
}

/// Robot parameters that may change with the pose (per segment), MODEL.md §3.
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

/// Machine (contact wheel, cover, belt) parameters of one variant, MODEL.md §3–6.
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

/// Geometry of the contact for one pose and friction, MODEL.md §4.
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
/// `theta1`, `theta2` (rad) and the friction coefficient `mu`, MODEL.md §4.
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

/// Normal force of the unilateral contact law, MODEL.md §4: zero when the
/// part is not pressed in, never adhesive.
#[inline]
pub fn normal_force(machine: &Machine, p: f64, p_dot: f64) -> f64 {
    if p <= 0.0 {
        return 0.0;
    }
    let elastic = if machine.exponent == 1.0 {
        machine.kt * p
    } else {
        machine.kt * p.powf(machine.exponent)
    };
    (elastic + machine.dt * p_dot).max(0.0)
}

#[inline]
fn dot(a: &Vec3, b: &Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The time-dependent excitation at one instant: the wheel angle φ as
/// `(sin φ, cos φ)` and the summed residual harmonics Σ λi cos(ωi t + ψi).
///
/// The CPU computes it from the time; the GPU kernel from fixed-point phase
/// accumulators (kernels/integrate.wgsl). Everything after it is shared.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Excitation {
    pub sin_phi: f64,
    pub cos_phi: f64,
    /// N.
    pub harmonic: f64,
}

/// Σ λi cos(ωi t + ψi) at path time `t`, MODEL.md §6 (eq. 24).
#[inline]
pub fn harmonic_force(machine: &Machine, t: f64) -> f64 {
    machine
        .harmonics
        .iter()
        .map(|h| h.amplitude * (h.omega * t + h.phase).cos())
        .sum()
}

/// The excitation at local time `tau` (s from the segment's start).
#[inline]
pub fn excitation(machine: &Machine, seg: &Segment, tau: f64) -> Excitation {
    let (sin_phi, cos_phi) = (seg.phase_start + seg.omega * tau).sin_cos();
    Excitation {
        sin_phi,
        cos_phi,
        harmonic: harmonic_force(machine, seg.t_start + tau),
    }
}

/// Penetration `p` and its rate `ṗ` at local time `tau`, MODEL.md §4–5.
#[inline]
pub fn penetration(machine: &Machine, seg: &Segment, tau: f64, ex: &Excitation, q: &Vec3, v: &Vec3) -> (f64, f64) {
    let runout = machine.kappa * machine.eccentricity;
    let delta = seg.delta_start + seg.delta_rate * tau + runout * ex.sin_phi;
    let delta_dot = seg.delta_rate + runout * seg.omega * ex.cos_phi;
    (delta - dot(&seg.geometry.g, q), delta_dot - dot(&seg.geometry.g, v))
}

/// Normal force at local time `tau` for the state `(q, v)`.
#[inline]
pub fn segment_normal_force(machine: &Machine, seg: &Segment, tau: f64, q: &Vec3, v: &Vec3) -> f64 {
    let (p, p_dot) = penetration(machine, seg, tau, &excitation(machine, seg, tau), q, v);
    normal_force(machine, p, p_dot)
}

/// External force on the wheel DOF besides the contact: centrifugal force of
/// the eccentricity, belt pretension and residual harmonics, MODEL.md §6.
#[inline]
pub fn wheel_excitation(machine: &Machine, seg: &Segment, ex: &Excitation) -> f64 {
    machine.ms * machine.eccentricity * seg.omega * seg.omega * ex.sin_phi + machine.s0 + ex.harmonic
}

/// Right-hand side of the equations of motion, MODEL.md §3: returns the
/// accelerations for the state `(q, v)` at local time `tau` with excitation `ex`.
#[inline]
pub fn acceleration(machine: &Machine, seg: &Segment, tau: f64, ex: &Excitation, q: &Vec3, v: &Vec3) -> Vec3 {
    let r = &seg.robot;
    let geo = &seg.geometry;
    let (p, p_dot) = penetration(machine, seg, tau, ex, q, v);
    let resultant = geo.s * normal_force(machine, p, p_dot);
    let wheel = wheel_excitation(machine, seg, ex);
    let f1 = resultant * geo.h[0] - (r.d1 + r.d2) * v[0] + r.d2 * v[1] - (r.k1 + r.k2) * q[0] + r.k2 * q[1];
    let f2 = resultant * geo.h[1] + r.d2 * v[0] - r.d2 * v[1] + r.k2 * q[0] - r.k2 * q[1];
    let f3 = resultant * geo.h[2] + wheel - machine.ds * v[2] - machine.ks * q[2];
    [f1 / r.m1, f2 / r.m2, f3 / machine.ms]
}

/// One classic RK4 step of length `dt` from local time `tau`, MODEL.md §8,
/// given the excitation at the step's start, middle and end (`ex`). The
/// segment's data holds for all four stages.
#[inline]
pub fn rk4_step(machine: &Machine, seg: &Segment, tau: f64, dt: f64, ex: &[Excitation; 3], q: &mut Vec3, v: &mut Vec3) {
    let half = 0.5 * dt;
    let axpy = |x: &Vec3, a: f64, y: &Vec3| [x[0] + a * y[0], x[1] + a * y[1], x[2] + a * y[2]];

    let k1q = *v;
    let k1v = acceleration(machine, seg, tau, &ex[0], q, v);
    let q2 = axpy(q, half, &k1q);
    let v2 = axpy(v, half, &k1v);
    let k2q = v2;
    let k2v = acceleration(machine, seg, tau + half, &ex[1], &q2, &v2);
    let q3 = axpy(q, half, &k2q);
    let v3 = axpy(v, half, &k2v);
    let k3q = v3;
    let k3v = acceleration(machine, seg, tau + half, &ex[1], &q3, &v3);
    let q4 = axpy(q, dt, &k3q);
    let v4 = axpy(v, dt, &k3v);
    let k4q = v4;
    let k4v = acceleration(machine, seg, tau + dt, &ex[2], &q4, &v4);

    let sixth = dt / 6.0;
    for i in 0..3 {
        q[i] += sixth * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]);
        v[i] += sixth * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
    }
}

/// Stiffness matrix K of MODEL.md §3.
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

/// Damping matrix D of MODEL.md §3.
pub fn damping_matrix(robot: &Robot, ds: f64) -> Matrix3<f64> {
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

/// Mass matrix M of MODEL.md §3.
pub fn mass_matrix(robot: &Robot, ms: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(robot.m1, robot.m2, ms))
}

fn outer(a: &Vec3, b: &Vec3) -> Matrix3<f64> {
    Vector3::from(*a) * Vector3::from(*b).transpose()
}

/// Static equilibrium of MODEL.md §7 for a static intersection `delta0` (m):
/// returns `q` (m). Solves the linear balance, then Newton's method for a
/// contact exponent `n ≠ 1`; without contact, `K q = S0·e3`.
pub fn static_equilibrium(machine: &Machine, robot: &Robot, geo: &Geometry, delta0: f64) -> Vec3 {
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
pub fn contact_tangent_stiffness(machine: &Machine, p: f64) -> f64 {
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
    /// √|λ| of the eigenvalues of `M⁻¹(K + s·k·h gᵀ)`, rad/s, ascending.
    pub natural_omega: [f64; 3],
    /// Eigenvalues of the 6×6 first-order system with damping and friction.
    pub state_eigenvalues: Vec<Complex<f64>>,
}

impl Linearisation {
    /// Largest real part of the state eigenvalues, 1/s (> 0: friction-induced chatter).
    pub fn max_growth_rate(&self) -> f64 {
        self.state_eigenvalues
            .iter()
            .map(|l| l.re)
            .fold(f64::NEG_INFINITY, f64::max)
    }
}

/// Linearises one pose in contact about its static point, MODEL.md §8.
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
    let mut natural_omega = [0.0; 3];
    for (slot, lambda) in natural_omega
        .iter_mut()
        .zip((m_inv * stiff).complex_eigenvalues().iter())
    {
        *slot = lambda.norm().sqrt();
    }
    natural_omega.sort_by(f64::total_cmp);
    let mut a = Matrix6::<f64>::zeros();
    a.fixed_view_mut::<3, 3>(0, 3).copy_from(&Matrix3::identity());
    a.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-m_inv * stiff));
    a.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-m_inv * damp));
    let state_eigenvalues = a.complex_eigenvalues().iter().copied().collect();
    Linearisation {
        q_static,
        fn_static,
        natural_omega,
        state_eigenvalues,
    }
}

/// Steady-state normal-force amplitude per metre of eccentricity of the
/// linear in-contact system at wheel speed `omega` (rad/s), MODEL.md §11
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
/// MODEL.md §11 case 4.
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
