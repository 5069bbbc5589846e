//! The number types the physics is written over: one `f64` (the scalar
//! engine, the trace, the model's own functions) or a [`Pack`] of `N` f64
//! lanes (the lane engine), with [`Counted`] to count the floating-point
//! operations of one step from the code itself.
//!
//! A pack is a plain array with element-wise operations: after inlining,
//! LLVM turns them into vector instructions of the width the enclosing
//! function was compiled for (see `engine::cpu` for the run-time dispatch).
//! Every operation is the same IEEE operation per lane as on one `f64`,
//! nothing is reassociated, and fused multiply-adds are written out as
//! [`Real::mul_add`] (correctly rounded on every path), so lane `i` of a
//! pack is bit-identical to the same computation on `f64`.

use std::cell::Cell;
use std::ops::{Add, AddAssign, Mul, Neg, Sub};

/// A real number, or a pack of lanes of them, as the physics needs it.
pub trait Real:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Neg<Output = Self> + AddAssign
{
    /// One flag per lane.
    type Mask: Copy;
    /// Number of lanes.
    const LANES: usize;

    fn splat(x: f64) -> Self;
    /// Lane `i` of the value built from `f(i)`.
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self;
    fn lane(self, i: usize) -> f64;

    fn le(self, other: Self) -> Self::Mask;
    fn lt(self, other: Self) -> Self::Mask;
    fn eq(self, other: Self) -> Self::Mask;
    fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    fn mask_lane(m: Self::Mask, i: usize) -> bool;
    /// `a` where the mask is set, `b` elsewhere, lane by lane.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;

    /// `self > other ? self : other` (the x86 `max` instruction's rule).
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        Self::select(other.lt(self), self, other)
    }

    /// `self < other ? self : other`.
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        Self::select(self.lt(other), self, other)
    }

    /// `self` to the power `n` for `self > 0`, lane by lane ([`pow_positive`]).
    fn powf(self, n: Self) -> Self;

    /// `self·a + b` with one rounding (IEEE fused multiply-add), lane by
    /// lane: one instruction where the kernel is compiled with FMA, a
    /// correctly rounded library call elsewhere, the same bits either way.
    fn mul_add(self, a: Self, b: Self) -> Self;
}

impl Real for f64 {
    type Mask = bool;
    const LANES: usize = 1;

    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        f(0)
    }
    #[inline(always)]
    fn lane(self, _: usize) -> f64 {
        self
    }
    #[inline(always)]
    fn le(self, other: Self) -> bool {
        self <= other
    }
    #[inline(always)]
    fn lt(self, other: Self) -> bool {
        self < other
    }
    #[inline(always)]
    fn eq(self, other: Self) -> bool {
        self == other
    }
    #[inline(always)]
    fn and(a: bool, b: bool) -> bool {
        a & b
    }
    #[inline(always)]
    fn mask_lane(m: bool, _: usize) -> bool {
        m
    }
    #[inline(always)]
    fn select(m: bool, a: Self, b: Self) -> Self {
        if m {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn powf(self, n: Self) -> Self {
        pow_positive(self, n)
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        f64::mul_add(self, a, b)
    }
}

/// `x` to the power `n` for `x > 0` as exp(n·ln x), without branches, so
/// that a loop over lanes becomes vector code (libm's `pow` is a call per
/// lane). Relative error below 1e-14 against `f64::powf` (the rounding of
/// n·ln x, ~|n·ln x|·2⁻⁵³, dominates; ~1e-15 at penetrations of 0.1–1 mm),
/// for results above 1e-300 (the tests below). Results saturate at
/// e^−700 and e^700 (n·ln x is clamped to ±700, so the power of two stays a
/// normal number), and `x` below the smallest normal number, `x ≤ 0` and
/// NaN are taken as that number: finite values the contact law discards
/// (it selects 0 there).
#[inline(always)]
// The split ln 2 constants are written as fdlibm prints them.
#[allow(clippy::excessive_precision)]
pub fn pow_positive(x: f64, n: f64) -> f64 {
    const LN2_HI: f64 = 6.931_471_803_691_238_16e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_70e-10;
    const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5·2⁵², rounds to an integer in the low bits
    let x = if x > f64::MIN_POSITIVE { x } else { f64::MIN_POSITIVE };
    let bits = x.to_bits();
    // x = m·2^e with m in [1, 2); then m in [√½, √2).
    let exponent_bits = (bits >> 52) & 0x7ff;
    let e = f64::from_bits(0x4330_0000_0000_0000 | exponent_bits) - (4_503_599_627_370_496.0 + 1023.0);
    let m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let big = m > std::f64::consts::SQRT_2;
    let m = if big { m * 0.5 } else { m };
    let e = if big { e + 1.0 } else { e };
    // ln m = 2·atanh(f), f = (m − 1)/(m + 1), |f| ≤ 0.172: odd series to f²¹.
    let f = (m - 1.0) / (m + 1.0);
    let f2 = f * f;
    const ATANH: [f64; 12] = [
        1.0,
        1.0 / 3.0,
        1.0 / 5.0,
        1.0 / 7.0,
        1.0 / 9.0,
        1.0 / 11.0,
        1.0 / 13.0,
        1.0 / 15.0,
        1.0 / 17.0,
        1.0 / 19.0,
        1.0 / 21.0,
        1.0 / 23.0,
    ];
    let mut series = ATANH[11];
    for c in ATANH[..11].iter().rev() {
        series = series.mul_add(f2, *c);
    }
    let ln_hi = e * LN2_HI;
    let ln_lo = (2.0 * f).mul_add(series, e * LN2_LO);
    // exp(y) = 2^k·exp(r), |r| ≤ ln2/2: Taylor series to r¹⁴.
    let y = n.mul_add(ln_hi, n * ln_lo);
    // Written out rather than `clamp`: the scalar kernel of the nonlinear
    // cover law ran 16 % slower with `f64::clamp` (BENCHMARKS.md).
    #[allow(clippy::manual_clamp)]
    let y = if y < -700.0 {
        -700.0
    } else if y > 700.0 {
        700.0
    } else {
        y
    };
    let t = y.mul_add(std::f64::consts::LOG2_E, MAGIC);
    let k = t - MAGIC;
    let r = (-k).mul_add(LN2_HI, y);
    let r = (-k).mul_add(LN2_LO, r);
    const INV_FACTORIAL: [f64; 15] = [
        1.0,
        1.0,
        1.0 / 2.0,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5_040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
        1.0 / 87_178_291_200.0,
    ];
    let mut taylor = INV_FACTORIAL[14];
    for c in INV_FACTORIAL[..14].iter().rev() {
        taylor = taylor.mul_add(r, *c);
    }
    // 2^k from the integer in t's low bits.
    let scale = f64::from_bits((t.to_bits().wrapping_add(1023)) << 52);
    taylor * scale
}

/// `N` f64 lanes, structure of arrays.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub struct Pack<const N: usize>(pub [f64; N]);

macro_rules! pack_binop {
    ($trait:ident, $method:ident, $op:tt) => {
        impl<const N: usize> $trait for Pack<N> {
            type Output = Self;
            #[inline(always)]
            fn $method(self, o: Self) -> Self {
                Pack(std::array::from_fn(|i| self.0[i] $op o.0[i]))
            }
        }
    };
}

pack_binop!(Add, add, +);
pack_binop!(Sub, sub, -);
pack_binop!(Mul, mul, *);

impl<const N: usize> Neg for Pack<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Pack(std::array::from_fn(|i| -self.0[i]))
    }
}

impl<const N: usize> AddAssign for Pack<N> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

impl<const N: usize> Real for Pack<N> {
    type Mask = [bool; N];
    const LANES: usize = N;

    #[inline(always)]
    fn splat(x: f64) -> Self {
        Pack([x; N])
    }
    #[inline(always)]
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self {
        Pack(std::array::from_fn(f))
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        self.0[i]
    }
    #[inline(always)]
    fn le(self, o: Self) -> [bool; N] {
        std::array::from_fn(|i| self.0[i] <= o.0[i])
    }
    #[inline(always)]
    fn lt(self, o: Self) -> [bool; N] {
        std::array::from_fn(|i| self.0[i] < o.0[i])
    }
    #[inline(always)]
    fn eq(self, o: Self) -> [bool; N] {
        std::array::from_fn(|i| self.0[i] == o.0[i])
    }
    #[inline(always)]
    fn and(a: [bool; N], b: [bool; N]) -> [bool; N] {
        std::array::from_fn(|i| a[i] & b[i])
    }
    #[inline(always)]
    fn mask_lane(m: [bool; N], i: usize) -> bool {
        m[i]
    }
    #[inline(always)]
    fn select(m: [bool; N], a: Self, b: Self) -> Self {
        let mut r = b.0;
        for i in 0..N {
            if m[i] {
                r[i] = a.0[i];
            }
        }
        Pack(r)
    }
    // `powf` and `mul_add` are plain loops, not `array::from_fn`: its
    // closure was not always inlined into the `#[target_feature]` kernels,
    // so `f64::mul_add` there was compiled without FMA, a library call per
    // lane (the kitchen spout's nonlinear cover ran 20× slower than a
    // linear one on the avx512 kernel, slower than the scalar kernel;
    // BENCHMARKS.md, "The lane kernels' pow").
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // the index loop is the form the kernels vectorise
    fn powf(self, n: Self) -> Self {
        let mut r = [0.0; N];
        for i in 0..N {
            r[i] = pow_positive(self.0[i], n.0[i]);
        }
        Pack(r)
    }
    #[inline(always)]
    #[allow(clippy::needless_range_loop)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        let mut r = [0.0; N];
        for i in 0..N {
            r[i] = self.0[i].mul_add(a.0[i], b.0[i]);
        }
        Pack(r)
    }
}

/// Operation counts of [`Counted`] arithmetic on this thread.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OpCounts {
    /// Additions and subtractions.
    pub add: u64,
    /// Multiplications.
    pub mul: u64,
    /// Comparisons (each `max`/`min` is one comparison and one select).
    pub compare: u64,
    /// Lane selects (blends).
    pub select: u64,
    /// Fused multiply-adds (two floating-point operations each).
    pub fma: u64,
    /// Calls of `pow`.
    pub pow: u64,
}

impl OpCounts {
    /// Floating-point operations in the usual sense: additions,
    /// multiplications and two per FMA (the kernel has no division or square root).
    pub fn flops(&self) -> u64 {
        self.add + self.mul + 2 * self.fma
    }
}

thread_local! {
    static COUNTS: Cell<OpCounts> = Cell::new(OpCounts::default());
}

fn count(f: impl FnOnce(&mut OpCounts)) {
    COUNTS.with(|c| {
        let mut v = c.get();
        f(&mut v);
        c.set(v);
    });
}

/// An `f64` that counts every operation done on it (on this thread), to
/// count the work of one integration step from the code that does it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Counted(pub f64);

impl Counted {
    /// Resets this thread's counts.
    pub fn reset() {
        COUNTS.with(|c| c.set(OpCounts::default()));
    }

    /// This thread's counts since the last reset.
    pub fn counts() -> OpCounts {
        COUNTS.with(|c| c.get())
    }
}

impl Add for Counted {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        count(|c| c.add += 1);
        Counted(self.0 + o.0)
    }
}

#[allow(clippy::suspicious_arithmetic_impl)] // counting, not arithmetic
impl Sub for Counted {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        count(|c| c.add += 1);
        Counted(self.0 - o.0)
    }
}

#[allow(clippy::suspicious_arithmetic_impl)] // counting, not arithmetic
impl Mul for Counted {
    type Output = Self;
    fn mul(self, o: Self) -> Self {
        count(|c| c.mul += 1);
        Counted(self.0 * o.0)
    }
}

impl Neg for Counted {
    type Output = Self;
    fn neg(self) -> Self {
        // A sign flip (an XOR), not a floating-point operation.
        Counted(-self.0)
    }
}

impl AddAssign for Counted {
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

impl Real for Counted {
    type Mask = bool;
    const LANES: usize = 1;

    fn splat(x: f64) -> Self {
        Counted(x)
    }
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        Counted(f(0))
    }
    fn lane(self, _: usize) -> f64 {
        self.0
    }
    fn le(self, o: Self) -> bool {
        count(|c| c.compare += 1);
        self.0 <= o.0
    }
    fn lt(self, o: Self) -> bool {
        count(|c| c.compare += 1);
        self.0 < o.0
    }
    fn eq(self, o: Self) -> bool {
        count(|c| c.compare += 1);
        self.0 == o.0
    }
    fn and(a: bool, b: bool) -> bool {
        a & b
    }
    fn mask_lane(m: bool, _: usize) -> bool {
        m
    }
    fn select(m: bool, a: Self, b: Self) -> Self {
        count(|c| c.select += 1);
        if m {
            a
        } else {
            b
        }
    }
    fn powf(self, n: Self) -> Self {
        count(|c| c.pow += 1);
        Counted(pow_positive(self.0, n.0))
    }
    fn mul_add(self, a: Self, b: Self) -> Self {
        count(|c| c.fma += 1);
        Counted(self.0.mul_add(a.0, b.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Operand pairs whose comparisons differ: smaller, equal, larger.
    const PAIRS: [(f64, f64); 3] = [(1.0, 2.0), (1.5, 1.5), (3.0, -1.0)];

    /// The lane-friendly `pow` of the contact law agrees with libm's `pow`
    /// to a few ulp over penetrations and exponents far wider than any
    /// study's.
    #[test]
    fn pow_positive_matches_libm() {
        let mut worst = 0.0f64;
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..200_000 {
            let x = 10f64.powf(-15.0 + 18.0 * next());
            let n = 1.0 + 1.5 * next();
            let exact = x.powf(n);
            let err = ((pow_positive(x, n) - exact) / exact).abs();
            worst = worst.max(err);
        }
        for (x, n) in [(1.0, 1.3), (2.0, 1.5), (0.5, 2.0), (1e-3, 1.0), (4.0, 0.5)] {
            let err = ((pow_positive(x, n) - x.powf(n)) / x.powf(n)).abs();
            worst = worst.max(err);
        }
        assert!(worst < 1e-14, "worst relative error {worst:.3e}");
        // Non-positive and NaN arguments stay finite (the contact law masks them).
        for x in [0.0, -1e-3, f64::NAN] {
            assert!(pow_positive(x, 1.3).is_finite());
        }
    }

    /// Past n·ln x = ±700 the result saturates at e^±700 (libm's values of
    /// them), and arguments the contact law discards (below the smallest
    /// normal number, zero, negative, NaN) are that smallest number, so
    /// their powers saturate too: finite, never a wrapped exponent.
    #[test]
    fn pow_positive_saturates_at_e_to_the_700() {
        let (low, high) = ((-700.0f64).exp(), 700.0f64.exp());
        let close = |a: f64, b: f64| ((a - b) / b).abs() < 1e-14;
        for (x, n) in [(1e-300, 2.5), (1e-200, 4.0), (f64::MIN_POSITIVE, 1.3)] {
            assert!(close(pow_positive(x, n), low), "{x}^{n} = {}", pow_positive(x, n));
        }
        for (x, n) in [(1e300, 2.5), (1e200, 4.0), (f64::MAX, 1.3)] {
            assert!(close(pow_positive(x, n), high), "{x}^{n} = {}", pow_positive(x, n));
        }
        for x in [0.0, -1e-3, f64::NAN, f64::MIN_POSITIVE / 4.0] {
            assert_eq!(pow_positive(x, 1.3), pow_positive(f64::MIN_POSITIVE, 1.3), "x = {x}");
        }
    }

    /// Every operation of `f64` as a [`Real`] is the plain IEEE operation:
    /// the comparisons on smaller, equal and larger operands, the masks'
    /// `and` over its truth table, `select`, `max`/`min` (the x86 rule),
    /// `powf` as [`pow_positive`] and the fused multiply-add.
    #[test]
    fn f64_is_a_real_of_one_lane() {
        for (a, b) in PAIRS {
            assert_eq!(Real::lt(a, b), a < b, "{a} < {b}");
            assert_eq!(Real::le(a, b), a <= b, "{a} <= {b}");
            assert_eq!(Real::eq(a, b), a == b, "{a} == {b}");
            assert_eq!(Real::max(a, b), if a > b { a } else { b });
            assert_eq!(Real::min(a, b), if a < b { a } else { b });
            assert_eq!(<f64 as Real>::select(true, a, b), a);
            assert_eq!(<f64 as Real>::select(false, a, b), b);
        }
        for (m, n) in [(false, false), (false, true), (true, false), (true, true)] {
            assert_eq!(<f64 as Real>::and(m, n), m && n);
            assert_eq!(<f64 as Real>::mask_lane(m, 0), m);
        }
        assert_eq!(<f64 as Real>::splat(2.5), 2.5);
        assert_eq!(<f64 as Real>::from_fn(|i| 7.0 + i as f64), 7.0);
        assert_eq!(Real::lane(-3.25, 0), -3.25);
        assert_eq!(Real::powf(4.0, 1.5), pow_positive(4.0, 1.5));
        assert_eq!(Real::mul_add(3.0, 0.1, 0.2), 3.0f64.mul_add(0.1, 0.2));
    }

    /// A pack is `f64` lane by lane: each lane of each operation on packs of
    /// different values equals the operation on that lane's values.
    #[test]
    fn a_pack_is_f64_lane_by_lane() {
        let a = Pack([PAIRS[0].0, PAIRS[1].0, PAIRS[2].0, 0.25]);
        let b = Pack([PAIRS[0].1, PAIRS[1].1, PAIRS[2].1, 0.5]);
        let c = Pack([0.1, 0.2, 0.3, 0.4]);
        let mut sum = a;
        sum += b;
        let mask = [true, false, true, false];
        let other = [true, true, false, false];
        for i in 0..4 {
            let (x, y, z) = (a.0[i], b.0[i], c.0[i]);
            assert_eq!((a + b).0[i], x + y);
            assert_eq!(sum.0[i], x + y);
            assert_eq!((a - b).0[i], x - y);
            assert_eq!((a * b).0[i], x * y);
            assert_eq!((-a).0[i], -x);
            assert_eq!(a.mul_add(b, c).0[i], x.mul_add(y, z));
            assert_eq!(c.powf(a).0[i], pow_positive(z, x));
            assert_eq!(a.lane(i), x);
            assert_eq!(Pack::<4>::mask_lane(a.lt(b), i), x < y);
            assert_eq!(Pack::<4>::mask_lane(a.le(b), i), x <= y);
            assert_eq!(Pack::<4>::mask_lane(a.eq(b), i), x == y);
            assert_eq!(
                Pack::<4>::mask_lane(Pack::<4>::and(mask, other), i),
                mask[i] && other[i]
            );
            assert_eq!(Pack::select(mask, a, b).0[i], if mask[i] { x } else { y });
            assert_eq!(a.max(b).0[i], Real::max(x, y));
            assert_eq!(a.min(b).0[i], Real::min(x, y));
            assert_eq!(Pack::<4>::splat(x).0, [x; 4]);
            assert_eq!(Pack::<4>::from_fn(|j| j as f64 * x).0[i], i as f64 * x);
        }
    }

    /// Each counted operation adds one to its own count, nothing else does,
    /// and the result is f64's: `(a + b − c·d)`, `+=`, a sign flip, each
    /// comparison (with equal operands, where `<` and `<=` differ), a
    /// select, `pow` and a fused multiply-add; `flops` weighs an FMA as two.
    #[test]
    fn counted_numbers_count_each_operation_once_and_compute_as_f64() {
        let (a, b, c, d) = (Counted(1.5), Counted(2.25), Counted(0.5), Counted(3.0));
        Counted::reset();
        let mut x = a + b - c * d;
        assert_eq!(x.0, 1.5 + 2.25 - 0.5 * 3.0);
        x += Counted(0.25);
        let y = -x;
        assert_eq!(y.0, -(1.5 + 2.25 - 0.5 * 3.0 + 0.25));
        assert_eq!(
            Counted::counts(),
            OpCounts {
                add: 3,
                mul: 1,
                ..Default::default()
            },
            "a sign flip is not an operation"
        );
        Counted::reset();
        let masks: Vec<bool> = PAIRS
            .iter()
            .flat_map(|&(p, q)| {
                let (p, q) = (Counted(p), Counted(q));
                [p.lt(q), p.le(q), p.eq(q)]
            })
            .collect();
        let expected: Vec<bool> = PAIRS.iter().flat_map(|&(p, q)| [p < q, p <= q, p == q]).collect();
        assert_eq!(masks, expected);
        for (m, n) in [(false, false), (false, true), (true, false), (true, true)] {
            assert_eq!(Counted::and(m, n), m && n);
            assert_eq!(Counted::mask_lane(m, 0), m);
        }
        assert_eq!(Counted::splat(2.5), Counted(2.5));
        assert_eq!(Counted::from_fn(|i| 7.0 + i as f64), Counted(7.0));
        assert_eq!(Counted(-3.25).lane(0), -3.25);
        let (one, two) = (Counted(1.0), Counted(2.0));
        assert_eq!(Counted::select(true, one, two), one);
        assert_eq!(Counted::select(false, one, two), two);
        assert_eq!(Counted(4.0).powf(Counted(1.5)).0, pow_positive(4.0, 1.5));
        assert_eq!(
            Counted(3.0).mul_add(Counted(0.1), Counted(0.2)).0,
            3.0f64.mul_add(0.1, 0.2)
        );
        let counts = Counted::counts();
        assert_eq!(
            counts,
            OpCounts {
                add: 0,
                mul: 0,
                compare: 9,
                select: 2,
                fma: 1,
                pow: 1,
            }
        );
        assert_eq!(counts.flops(), 2, "an FMA is two operations");
        let mixed = OpCounts {
            add: 3,
            mul: 5,
            fma: 7,
            compare: 11,
            select: 13,
            pow: 17,
        };
        assert_eq!(
            mixed.flops(),
            3 + 5 + 2 * 7,
            "comparisons, selects and pow are not flops"
        );
        Counted::reset();
        assert_eq!(Counted::counts(), OpCounts::default());
    }
}
