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
/// for results above 1e-300 (tests/lanes.rs). `x ≤ 0` or NaN give
/// a meaningless finite value: the contact law selects 0 there.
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
    #[inline(always)]
    fn powf(self, n: Self) -> Self {
        Pack(std::array::from_fn(|i| pow_positive(self.0[i], n.0[i])))
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        Pack(std::array::from_fn(|i| self.0[i].mul_add(a.0[i], b.0[i])))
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
