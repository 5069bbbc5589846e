//! Contact loss between step ends, docs/model.md §9: over each step the
//! penetration is the cubic Hermite interpolant of its values and rates at
//! the two step ends, the normal force is zero wherever the contact margin
//! of that interpolant is at most zero, and the loss measures (`loss_time`,
//! `longest_loss`, `first_loss`) are the lengths and start of those
//! stretches. A step whose margin provably keeps one sign (bounds of the
//! interpolant) is resolved whole; any other is split into
//! [`SUB_STEPS`] pieces, on each of which the margin is taken as linear.
//! Every engine runs this logic (the WGSL kernel in f32, its own copy).

use super::Real;

/// Pieces a step is split into where its margin may change sign.
pub const SUB_STEPS: usize = 8;

/// The contact margin `min(kt·p, kt·max(p, 0)ⁿ + dt·ṗ)`: the normal force
/// of §4 is zero exactly where it is `<= 0`, and it is continuous in `p`
/// and `ṗ` (the force law itself jumps where `p` passes zero with `ṗ ≠ 0`).
/// Non-decreasing in both (`kt > 0`, `dt >= 0`). `linear`: every lane has
/// n = 1.
#[inline(always)]
pub fn contact_margin<L: Real>(kt: L, dt: L, exponent: L, linear: bool, p: L, p_dot: L) -> L {
    let elastic = super::elastic_term(kt, exponent, linear, p.max(L::splat(0.0)));
    (kt * p).min(dt.mul_add(p_dot, elastic))
}

/// The penetration, its rate and the elastic term `kt·pⁿ` (used only
/// where `p > 0`) at the start (`0`) and end (`1`) of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepEnds<L> {
    pub p0: L,
    pub p_dot0: L,
    pub elastic0: L,
    pub p1: L,
    pub p_dot1: L,
    pub elastic1: L,
}

impl<L: Real> StepEnds<L> {
    /// Bounds `(lo, hi)` of the contact margin of the step's interpolant.
    /// With `A = h·ṗ0 − Δp` and `B = h·ṗ1 − Δp` the interpolant differs
    /// from the chord by `s(1−s)·((1−s)A − sB)`, at most `d = max(|A|, |B|)/4`,
    /// and its rate from the chord of the rates by `−(6/h)·s(1−s)·(A+B)/2`,
    /// at most `0.75·|A+B|/h`; the margin is monotone in both. For n ≠ 1
    /// the elastic term is bounded without `pow`: below by the tangent at
    /// the smaller end y, `kt·y^n − n·d·kt·y^(n−1) >= kt·y^n − n·d·kt`
    /// (t^n is convex for n >= 1, and y^(n−1) <= 1 for y < 1 m), above by
    /// `kt·P` (t^n <= t for 0 < t < 1 m).
    #[inline(always)]
    pub fn margin_bounds(&self, law: &ContactLaw<L>, h: f64) -> (L, L) {
        let zero = L::splat(0.0);
        let hh = L::splat(h);
        let dp = self.p1 - self.p0;
        let a = hh * self.p_dot0 - dp;
        let b = hh * self.p_dot1 - dp;
        let abs = |x: L| x.max(zero - x);
        let p_dev = L::splat(0.25) * abs(a).max(abs(b));
        let v_dev = L::splat(0.75 / h) * abs(a + b);
        let y = self.p0.min(self.p1);
        let p_lo = y - p_dev;
        let p_hi = self.p0.max(self.p1) + p_dev;
        let v_lo = self.p_dot0.min(self.p_dot1) - v_dev;
        let v_hi = self.p_dot0.max(self.p_dot1) + v_dev;
        if law.linear {
            return (law.margin(p_lo, v_lo), law.margin(p_hi, v_hi));
        }
        let pressed_hi = p_hi.max(zero);
        // The tangent at y, with kt·y^(n−1) <= kt for y < 1 m (0 where it
        // would go below zero, where p_lo <= 0 or y >= 1 m).
        let one = L::splat(1.0);
        let tangent = (law.exponent * p_dev).mul_add(zero - law.kt, self.elastic0.min(self.elastic1));
        let elastic_lo = L::select(L::and(zero.lt(p_lo), y.lt(one)), tangent.max(zero), zero);
        let elastic_hi = L::select(
            pressed_hi.lt(L::splat(1.0)),
            law.kt * pressed_hi,
            L::splat(f64::INFINITY),
        );
        let lo = (law.kt * p_lo).min(law.dt.mul_add(v_lo, elastic_lo));
        let hi = (law.kt * p_hi).min(law.dt.mul_add(v_hi, elastic_hi));
        (lo, hi)
    }
}

impl StepEnds<f64> {
    /// The ends of a step from penetrations and rates, the elastic terms by `law`.
    pub fn of(law: &ContactLaw<f64>, (p0, p_dot0): (f64, f64), (p1, p_dot1): (f64, f64)) -> Self {
        let elastic = |p: f64| super::elastic_term(law.kt, law.exponent, law.linear, p);
        StepEnds {
            p0,
            p_dot0,
            elastic0: elastic(p0),
            p1,
            p_dot1,
            elastic1: elastic(p1),
        }
    }

    /// The interpolant's penetration and rate at `s` in [0, 1] of a step of `h` s.
    pub fn at(&self, h: f64, s: f64) -> (f64, f64) {
        let s2 = s * s;
        let s3 = s2 * s;
        let p = (2.0 * s3 - 3.0 * s2 + 1.0) * self.p0
            + (s3 - 2.0 * s2 + s) * h * self.p_dot0
            + (3.0 * s2 - 2.0 * s3) * self.p1
            + (s3 - s2) * h * self.p_dot1;
        let p_dot = (6.0 * s2 - 6.0 * s) * (self.p0 - self.p1) / h
            + (3.0 * s2 - 4.0 * s + 1.0) * self.p_dot0
            + (3.0 * s2 - 2.0 * s) * self.p_dot1;
        (p, p_dot)
    }
}

/// The contact law's coefficients of a pack of variants.
#[derive(Clone, Copy, Debug)]
pub struct ContactLaw<L> {
    pub kt: L,
    pub dt: L,
    pub exponent: L,
    /// Every lane has n = 1 (no `pow`).
    pub linear: bool,
}

impl<L: Real> ContactLaw<L> {
    #[inline(always)]
    pub fn margin(&self, p: L, p_dot: L) -> L {
        contact_margin(self.kt, self.dt, self.exponent, self.linear, p, p_dot)
    }

    /// Lane `i`'s law, scalar.
    pub fn lane(&self, i: usize) -> ContactLaw<f64> {
        ContactLaw {
            kt: self.kt.lane(i),
            dt: self.dt.lane(i),
            exponent: self.exponent.lane(i),
            linear: self.linear,
        }
    }
}

/// Running loss measures of one variant on one segment, in steps (with
/// fractions) from the segment's start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossRuns {
    /// Total length in loss.
    pub loss: f64,
    /// The loss run now open (0 when in contact).
    pub run: f64,
    pub longest: f64,
    /// Where the first loss began; [`LossRuns::NONE`] if none yet.
    pub first: f64,
}

impl Default for LossRuns {
    fn default() -> Self {
        LossRuns {
            loss: 0.0,
            run: 0.0,
            longest: 0.0,
            first: Self::NONE,
        }
    }
}

impl LossRuns {
    /// `first` before any loss.
    pub const NONE: f64 = -1.0;

    /// A stretch from `a` to `b` (steps from the segment's start) whose
    /// margin goes linearly from `ma` to `mb`.
    pub fn piece(&mut self, a: f64, b: f64, ma: f64, mb: f64) {
        let (lost_a, lost_b) = (ma <= 0.0, mb <= 0.0);
        // Where the margin crosses zero, when it changes sign.
        let crossing = || a + (b - a) * (ma / (ma - mb));
        match (lost_a, lost_b) {
            (true, true) => self.lose(a, a, b),
            (true, false) => {
                let x = crossing();
                self.lose(a, a, x);
                self.run = 0.0;
            }
            (false, true) => {
                let x = crossing();
                self.lose(x, x, b);
            }
            (false, false) => self.run = 0.0,
        }
    }

    /// Loss from `from` to `to`, a run that began at `start` (or earlier).
    fn lose(&mut self, start: f64, from: f64, to: f64) {
        if self.first < 0.0 {
            self.first = start;
        }
        self.loss += to - from;
        self.run += to - from;
        self.longest = self.longest.max(self.run);
    }

    /// Step `k` (from 0) resolved on [`SUB_STEPS`] pieces of its interpolant.
    pub fn sub_stepped(&mut self, k: f64, ends: &StepEnds<f64>, law: &ContactLaw<f64>, h: f64) {
        let m1 = law.margin(ends.p1, ends.p_dot1);
        let mut ma = law.margin(ends.p0, ends.p_dot0);
        for i in 1..=SUB_STEPS {
            let s = i as f64 / SUB_STEPS as f64;
            let mb = if i == SUB_STEPS {
                m1
            } else {
                let (p, p_dot) = ends.at(h, s);
                law.margin(p, p_dot)
            };
            let a = k + (i - 1) as f64 / SUB_STEPS as f64;
            self.piece(a, k + s, ma, mb);
            ma = mb;
        }
    }

    /// Step `k` (from 0): whole when its margin keeps one sign, else on pieces.
    pub fn step(&mut self, k: f64, ends: &StepEnds<f64>, law: &ContactLaw<f64>, h: f64) {
        let (lo, hi) = ends.margin_bounds(law, h);
        if lo > 0.0 {
            self.run = 0.0;
        } else if hi <= 0.0 {
            self.lose(k, k, k + 1.0);
        } else {
            self.sub_stepped(k, ends, law, h);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn linear_law() -> ContactLaw<f64> {
        ContactLaw {
            kt: 1e5,
            dt: 0.0,
            exponent: 1.0,
            linear: true,
        }
    }

    #[test]
    fn the_interpolant_matches_its_ends_and_a_cubic() {
        // p(t) = 1 - 3t + t^3 over a step of h = 0.5 from t0 = 0.2: a cubic is reproduced exactly.
        let p = |t: f64| 1.0 - 3.0 * t + t * t * t;
        let v = |t: f64| -3.0 + 3.0 * t * t;
        let (t0, h) = (0.2, 0.5);
        let ends = StepEnds::of(&linear_law(), (p(t0), v(t0)), (p(t0 + h), v(t0 + h)));
        for s in [0.0, 0.1, 0.37, 0.5, 0.9, 1.0] {
            let (pi, vi) = ends.at(h, s);
            assert!((pi - p(t0 + s * h)).abs() < 1e-14, "p at {s}");
            assert!((vi - v(t0 + s * h)).abs() < 1e-13, "p_dot at {s}");
        }
    }

    #[test]
    fn the_margin_is_zero_force_exactly_where_the_law_gives_zero() {
        let law = ContactLaw {
            kt: 2e5,
            dt: 300.0,
            exponent: 1.5,
            linear: false,
        };
        for (p, v) in [
            (1e-4, -0.01),
            (1e-4, 1.0),
            (-1e-5, 5.0),
            (0.0, 1.0),
            (2e-5, -1e-3),
            (3e-4, 0.0),
        ] {
            let force = if p <= 0.0 {
                0.0
            } else {
                (law.kt * f64::powf(p, 1.5) + law.dt * v).max(0.0)
            };
            assert_eq!(law.margin(p, v) <= 0.0, force == 0.0, "p {p}, p_dot {v}");
        }
    }

    #[test]
    fn a_dip_inside_one_step_is_found_and_measured() {
        // p(t) = a·(t − t0)² − c, negative for |t − t0| < √(c/a): a loss of
        // 2√(c/a) = 0.4 steps centred in a step whose ends are in contact.
        let h = 1e-4;
        let (a, t0) = (1.0, 0.5 * h);
        let half = 0.2 * h;
        let c = a * half * half;
        let p = |t: f64| a * (t - t0) * (t - t0) - c + 1e-12;
        let v = |t: f64| 2.0 * a * (t - t0);
        let ends = StepEnds::of(&linear_law(), (p(0.0), v(0.0)), (p(h), v(h)));
        assert!(ends.p0 > 0.0 && ends.p1 > 0.0);
        let mut runs = LossRuns::default();
        runs.step(3.0, &ends, &linear_law(), h);
        // The roots lie at 0.3 and 0.7 of the step; a piece's chord moves a
        // root by at most f''·(1/8)²/(8·|f'|) = 0.0098 of a step here (the
        // chord over [0.25, 0.375] crosses at 0.31).
        assert!((runs.loss - 0.4).abs() < 0.021, "loss {} steps", runs.loss);
        assert!((runs.first - 3.3).abs() < 0.011, "first {}", runs.first);
        assert!((runs.longest - runs.loss).abs() < 1e-15);
        assert_eq!(runs.run, 0.0, "the run closed inside the step");
    }

    #[test]
    fn runs_continue_across_steps_and_close_at_the_crossing() {
        let mut r = LossRuns::default();
        // Contact, then a crossing into loss at 1.75, two whole steps, out at 4.25.
        r.piece(0.0, 1.0, 5.0, 4.0);
        r.piece(1.0, 2.0, 1.0, -3.0);
        r.piece(2.0, 3.0, -3.0, -1.0);
        r.piece(3.0, 4.0, -1.0, -1.0);
        r.piece(4.0, 5.0, -1.0, 3.0);
        assert_eq!(r.first, 1.25);
        assert!((r.loss - 3.0).abs() < 1e-15, "{}", r.loss);
        assert!((r.longest - 3.0).abs() < 1e-15);
        assert_eq!(r.run, 0.0);
        // A second, shorter run (5.75 to 6.5) leaves the longest alone and adds to the total.
        r.piece(5.0, 6.0, 3.0, -1.0);
        r.piece(6.0, 7.0, -1.0, 1.0);
        assert!((r.loss - 3.75).abs() < 1e-15, "{}", r.loss);
        assert!((r.longest - 3.0).abs() < 1e-15);
        assert_eq!(r.first, 1.25);
    }

    /// The bounds are as tight as the interpolant's ranges of `p` and `ṗ`
    /// allow, up to slack of second order in the step: without that, a
    /// step in steady contact would be split into pieces (the same result,
    /// eight times the work) or a step in clear loss measured piece by piece.
    #[test]
    fn bounds_are_as_tight_as_the_interpolants_ranges() {
        // p(t) = p̄ + a·sin(ωt) at 200 Hz, 50 steps a period: the margin
        // kt·p + dt·ṗ swings through zero, so the path has steps in
        // contact, in loss and across. Over one step the interpolant's p
        // departs from its ends by at most h²·max|p̈|/8 and its ṗ by a term
        // of the same order, h²·max|p⃛|/8 (docs/model.md §9); the slack
        // allowed, h²·a·ω²/4 and h²·a·ω³/4, is twice that, and the range
        // of p over a step is of first order, h·a·ω.
        let (p_mean, a, omega, h) = (5e-5, 2e-5, 2.0 * std::f64::consts::PI * 200.0, 1e-4);
        let p = |t: f64| p_mean + a * (omega * t).sin();
        let v = |t: f64| a * omega * (omega * t).cos();
        let (eps_p, eps_v) = (0.25 * h * h * a * omega * omega, 0.25 * h * h * a * omega.powi(3));
        let laws = [
            ContactLaw {
                kt: 1e5,
                dt: 300.0,
                exponent: 1.0,
                linear: true,
            },
            ContactLaw {
                kt: 1e7,
                dt: 3000.0,
                exponent: 1.5,
                linear: false,
            },
        ];
        let mut sign_kept = [0, 0];
        for law in &laws {
            for k in 0..200 {
                let t0 = k as f64 * h;
                let ends = StepEnds::of(law, (p(t0), v(t0)), (p(t0 + h), v(t0 + h)));
                let (lo, hi) = ends.margin_bounds(law, h);
                let samples: Vec<(f64, f64)> = (0..=100).map(|i| ends.at(h, i as f64 / 100.0)).collect();
                let (p_min, p_max, v_min, v_max) = samples.iter().fold(
                    (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY),
                    |(a, b, c, d), &(p, v)| (a.min(p), b.max(p), c.min(v), d.max(v)),
                );
                // Below: the margin at the smallest p and ṗ; for n ≠ 1 the
                // elastic term is bounded by its tangent with slope n·kt
                // (y^(n−1) <= 1), loose by at most n·kt·eps_p more.
                let lo_allowed = law.margin(p_min - eps_p, v_min - eps_v) - law.exponent * law.kt * eps_p;
                // Above: for n ≠ 1 the elastic term is bounded by kt·p
                // (p^n <= p below 1 m), so the linear law's margin there.
                let linear = ContactLaw {
                    exponent: 1.0,
                    linear: true,
                    ..*law
                };
                let hi_allowed = linear.margin(p_max + eps_p, v_max + eps_v);
                let slack = 1e-9 * lo_allowed.abs().max(hi_allowed.abs());
                assert!(lo >= lo_allowed - slack, "{law:?} step {k}: lo {lo} below {lo_allowed}");
                assert!(hi <= hi_allowed + slack, "{law:?} step {k}: hi {hi} above {hi_allowed}");
                sign_kept[0] += (lo > 0.0) as usize;
                sign_kept[1] += (hi <= 0.0) as usize;
            }
        }
        // The path has steps resolved whole both ways.
        assert!(sign_kept[0] > 100 && sign_kept[1] > 20, "{sign_kept:?}");
    }

    #[test]
    fn bounds_hold_the_interpolants_margin() {
        // Linear and nonlinear laws (n = 1.3 and 3, with damping), ends drawn
        // around contact: every margin of the interpolant lies in the bounds.
        let laws = [
            linear_law(),
            ContactLaw {
                kt: 2e5,
                dt: 300.0,
                exponent: 1.3,
                linear: false,
            },
            ContactLaw {
                kt: 1e9,
                dt: 50.0,
                exponent: 3.0,
                linear: false,
            },
        ];
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut draw = |scale: f64| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            scale * ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5)
        };
        let h = 1e-4;
        for law in &laws {
            for _ in 0..2000 {
                let ends = StepEnds::of(law, (draw(4e-5), draw(0.4)), (draw(4e-5), draw(0.4)));
                let (lo, hi) = ends.margin_bounds(law, h);
                for i in 0..=200 {
                    let (p, v) = ends.at(h, i as f64 / 200.0);
                    let m = law.margin(p, v);
                    let slack = 1e-9 * m.abs().max(1e-12);
                    assert!(
                        lo <= m + slack && m <= hi + slack,
                        "{law:?} {ends:?}: {lo} <= {m} <= {hi}"
                    );
                }
            }
        }
    }
}
