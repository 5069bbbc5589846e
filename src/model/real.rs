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
    /// Whether any lane is set.
    fn any(m: Self::Mask) -> bool;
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

    /// `self` to the power `n`, lane by lane (libm's `pow`).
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
    fn any(m: bool) -> bool {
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
        f64::powf(self, n)
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        f64::mul_add(self, a, b)
    }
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
    fn any(m: [bool; N]) -> bool {
        m.iter().fold(false, |acc, &x| acc | x)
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
        Pack(std::array::from_fn(|i| self.0[i].powf(n.0[i])))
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
    fn any(m: bool) -> bool {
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
        Counted(self.0.powf(n.0))
    }
    fn mul_add(self, a: Self, b: Self) -> Self {
        count(|c| c.fma += 1);
        Counted(self.0.mul_add(a.0, b.0))
    }
}
