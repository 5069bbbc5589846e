//! The search of `grindmc tune` on one segment: the feasible window of an
//! infeed shift and the shift with the largest margin, by bisection on a
//! grid of shifts (k · resolution, |k| ≤ K).
//!
//! Contact loss and under-force fall, over-force rises with the infeed, so
//! "the low side holds" (loss and under-force demonstrated under their
//! targets) is false below some shift and true above it, and "the high
//! side holds" (over-force under its target) is true below some shift and
//! false above it. Each edge is found by bisection in about log2(2K)
//! evaluations.

/// One segment's outcome at one candidate: counts among the variants that
/// did not fail numerically.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Counts {
    /// Variants that did not fail.
    pub n: u64,
    pub lost: u64,
    pub over: u64,
    pub under: u64,
}

/// A segment's targets (largest acceptable shares; `None`: no target).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SideTargets {
    pub p_loss: Option<f64>,
    pub p_over: Option<f64>,
    pub p_under: Option<f64>,
}

/// The z of the search's bounds when it claims `edges` window edges (two
/// per tuned segment): Bonferroni over the claims, Φ⁻¹(1 − 0.025/edges),
/// so that all of them hold at once with 97.5 % confidence (each one-sided).
///
/// One claim per edge, not one per shift examined: if every variant's
/// outcome is monotone in the shift (common random numbers), the counts
/// are too, and the bisection's edge lies below the true edge only if the
/// bound at the single grid shift just below the true edge passes, one
/// fixed test. Without the correction, a segment tuned to its window's
/// middle on seven segments would miss some target in about a third of
/// the verification runs when the windows are narrow.
pub fn search_z(edges: u64) -> f64 {
    crate::stats::verdict::sequential_z(edges)
}

impl SideTargets {
    /// True when both sides of the window have a target: contact loss or
    /// under-force below, over-force above. A one-sided window has no
    /// middle, so `tune` only tunes segments with both.
    pub fn two_sided(&self) -> bool {
        (self.p_loss.is_some() || self.p_under.is_some()) && self.p_over.is_some()
    }

    /// The targets as constraints on segment `segment`'s counts.
    pub fn constraints_of(&self, segment: usize) -> impl Iterator<Item = Constraint> + '_ {
        [
            (Share::Loss, self.p_loss),
            (Share::Over, self.p_over),
            (Share::Under, self.p_under),
        ]
        .into_iter()
        .filter_map(move |(share, t)| t.map(|target| Constraint { segment, share, target }))
    }
}

/// A share the search bounds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Share {
    Loss,
    Over,
    Under,
}

/// The two sides of a segment's window.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// Holds above some shift: contact loss and under-force fall with the infeed.
    Low,
    /// Holds below some shift: over-force rises with the infeed.
    High,
}

impl Share {
    pub fn name(self) -> &'static str {
        match self {
            Share::Loss => "p_loss",
            Share::Over => "p_over",
            Share::Under => "p_under",
        }
    }

    fn count(self, c: &Counts) -> u64 {
        match self {
            Share::Loss => c.lost,
            Share::Over => c.over,
            Share::Under => c.under,
        }
    }

    pub fn side(self) -> Side {
        match self {
            Share::Over => Side::High,
            Share::Loss | Share::Under => Side::Low,
        }
    }
}

/// One target the search must keep: `share` of `segment` at most `target`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Constraint {
    pub segment: usize,
    pub share: Share,
    pub target: f64,
}

/// The margin of `k` of `n` against `target` in the Wilson bound's own z:
/// the score statistic `(t − k/n)·√n / √(t(1 − t))`. The Wilson upper
/// bound at `z` lies at or below `t` exactly when this margin is at least
/// `z` (the bound solves `(t − p̂)² = z²·t(1 − t)/n` for `t ≥ p̂`), so it
/// is the largest z at which the target is still demonstrated, negative
/// when the share is above it. `−∞` when no variant is left; `+∞` for a
/// target of 1 (always met).
pub fn score_margin(k: u64, n: u64, target: f64) -> f64 {
    if n == 0 {
        return f64::NEG_INFINITY;
    }
    if target >= 1.0 {
        return f64::INFINITY;
    }
    let p = k as f64 / n as f64;
    (target - p) * (n as f64).sqrt() / (target * (1.0 - target)).sqrt()
}

impl Constraint {
    /// The constraint's margin on a candidate's counts (one per segment).
    pub fn margin(&self, counts: &[Counts]) -> f64 {
        let c = counts.get(self.segment).copied().unwrap_or_default();
        score_margin(self.share.count(&c), c.n, self.target)
    }
}

/// Everything the search of one segment must keep, and the z at which
/// each constraint must be demonstrated.
#[derive(Clone, Debug, PartialEq)]
pub struct Constraints {
    pub list: Vec<Constraint>,
    pub z: f64,
}

impl Constraints {
    /// The smallest margin on one side (`+∞` without constraints there), and
    /// the constraint that has it.
    pub fn side_margin(&self, side: Side, counts: &[Counts]) -> (f64, Option<Constraint>) {
        self.list
            .iter()
            .filter(|c| c.share.side() == side)
            .map(|c| (c.margin(counts), Some(*c)))
            .fold((f64::INFINITY, None), |best, m| if m.0 < best.0 { m } else { best })
    }

    fn low(&self, counts: &[Counts]) -> f64 {
        self.side_margin(Side::Low, counts).0
    }

    fn high(&self, counts: &[Counts]) -> f64 {
        self.side_margin(Side::High, counts).0
    }

    /// The low side holds: every low-side constraint demonstrated at `z`.
    pub fn low_holds(&self, counts: &[Counts]) -> bool {
        self.low(counts) >= self.z
    }

    /// The high side holds: every over-force constraint demonstrated at `z`.
    pub fn high_holds(&self, counts: &[Counts]) -> bool {
        self.high(counts) >= self.z
    }

    /// The smallest margin of all.
    pub fn margin(&self, counts: &[Counts]) -> f64 {
        self.low(counts).min(self.high(counts))
    }
}

/// A candidate's counts, one per segment up to the last one constrained.
pub type Eval<'a> = dyn FnMut(i64) -> Vec<Counts> + 'a;

/// What the search found on one segment, in grid steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    /// The smallest shift where the low side holds, if any in range.
    pub lo: Option<i64>,
    /// The largest shift where the high side holds, if any in range.
    pub hi: Option<i64>,
    /// The shift with the largest margin (see [`largest_margin`]), searched
    /// inside the window when it is not empty and over the whole range
    /// otherwise.
    pub chosen: i64,
}

impl Window {
    /// A shift exists where both sides hold.
    pub fn feasible(&self) -> bool {
        matches!((self.lo, self.hi), (Some(lo), Some(hi)) if lo <= hi)
    }

    /// The low side already holds at the range's lower end: the true edge
    /// may lie beyond `--max-shift`.
    pub fn lo_open(&self, k_max: i64) -> bool {
        self.lo == Some(-k_max)
    }

    /// The high side still holds at the range's upper end.
    pub fn hi_open(&self, k_max: i64) -> bool {
        self.hi == Some(k_max)
    }
}

/// The smallest k in (lo, hi] where `holds` is true, given that it is false
/// at lo and true at hi.
fn bisect(holds: &mut dyn FnMut(i64) -> bool, mut lo: i64, mut hi: i64) -> i64 {
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if holds(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

/// The smallest k in [a, b] where `holds` (false then true) is true, given
/// that it is true at b. With a `hint` (last round's edge) it gallops from
/// there, 1, 2, 4, … steps, to bracket the edge before bisecting: a few
/// evaluations when the edge barely moved, never more than about twice
/// the plain bisection's.
fn first_true(holds: &mut dyn FnMut(i64) -> bool, a: i64, b: i64, hint: Option<i64>) -> i64 {
    let Some(h) = hint.map(|h| h.clamp(a, b)) else {
        return if holds(a) { a } else { bisect(holds, a, b) };
    };
    let mut step = 1;
    if holds(h) {
        let mut hi = h;
        while hi > a {
            let lo = (hi - step).max(a);
            if !holds(lo) {
                return bisect(holds, lo, hi);
            }
            hi = lo;
            step *= 2;
        }
        a
    } else {
        let mut lo = h;
        loop {
            let hi = (lo + step).min(b);
            if hi == b || holds(hi) {
                return bisect(holds, lo, hi);
            }
            lo = hi;
            step *= 2;
        }
    }
}

/// The largest k in [a, b] where `holds` (true then false) is true, given
/// that it is true at a; `hint` as for [`first_true`].
fn last_true(holds: &mut dyn FnMut(i64) -> bool, a: i64, b: i64, hint: Option<i64>) -> i64 {
    if holds(b) {
        return b;
    }
    // The first k where it fails lies in (a, b].
    first_true(&mut |k| !holds(k), a + 1, b, hint.map(|h| h + 1)) - 1
}

/// Searches the shifts −K..=K of one segment; `eval` gives the counts at a
/// shift (every call on the same variants: common random numbers), and is
/// called O(log K) times. `hint` is the previous round's window of the
/// segment, where the search starts looking.
pub fn search(eval: &mut Eval<'_>, c: &Constraints, k_max: i64, hint: Option<&Window>) -> Window {
    let (a, b) = (-k_max, k_max);
    let lo = c
        .low_holds(&eval(b))
        .then(|| first_true(&mut |k| c.low_holds(&eval(k)), a, b, hint.and_then(|w| w.lo)));
    let hi = c
        .high_holds(&eval(a))
        .then(|| last_true(&mut |k| c.high_holds(&eval(k)), a, b, hint.and_then(|w| w.hi)));
    let (from, to) = match (lo, hi) {
        (Some(lo), Some(hi)) if lo <= hi => (lo, hi),
        _ => (a, b),
    };
    Window {
        lo,
        hi,
        chosen: largest_margin(eval, c, from, to, hint.map(|w| w.chosen)),
    }
}

/// Splits `c` into the constraints segment `own`'s shift can meet somewhere
/// in −K..=K and the other segments' it cannot: a high-side one that fails
/// even at the smallest shift, a low-side one that fails even at the
/// largest. A segment's own targets are always kept (its window is then
/// empty and says so); a neighbour's target its shift cannot fix would
/// only drag it away from its own.
pub fn reachable(eval: &mut Eval<'_>, c: &Constraints, own: usize, k_max: i64) -> (Constraints, Vec<Constraint>) {
    let (smallest, largest) = (eval(-k_max), eval(k_max));
    let (kept, lost): (Vec<Constraint>, Vec<Constraint>) = c.list.iter().partition(|x| {
        let at = match x.share.side() {
            Side::High => &smallest,
            Side::Low => &largest,
        };
        x.segment == own || x.margin(at) >= c.z
    });
    (Constraints { list: kept, z: c.z }, lost)
}

/// The constraint that sets a window edge: the one with the smallest margin
/// on its side just outside the edge (below `lo`, above `hi`).
pub fn edge_limits(
    eval: &mut Eval<'_>,
    c: &Constraints,
    w: &Window,
    k_max: i64,
) -> (Option<Constraint>, Option<Constraint>) {
    let lo =
        w.lo.filter(|&k| k > -k_max)
            .and_then(|k| c.side_margin(Side::Low, &eval(k - 1)).1);
    let hi =
        w.hi.filter(|&k| k < k_max)
            .and_then(|k| c.side_margin(Side::High, &eval(k + 1)).1);
    (lo, hi)
}

/// True when some shift in −K..=K meets both sides: the low side holds
/// somewhere, and the high side still holds at its first such shift.
/// Also returns that first shift (a hint for the next call).
pub fn feasible(eval: &mut Eval<'_>, c: &Constraints, k_max: i64, hint: Option<i64>) -> (bool, Option<i64>) {
    let (a, b) = (-k_max, k_max);
    if !c.low_holds(&eval(b)) {
        return (false, None);
    }
    let lo = first_true(&mut |k| c.low_holds(&eval(k)), a, b, hint);
    (c.high_holds(&eval(lo)), Some(lo))
}

/// The shift in [a, b] with the largest margin, a choice that does not
/// depend on the range as long as it lies inside it.
///
/// The low side's margin (the smallest of its constraints' score margins)
/// rises with the shift and the high side's falls, so the smaller of the
/// two, `m(k)`, rises to a largest value `v` and falls after it; the
/// shifts with `m(k) = v` form one stretch. Inside it one side is at `v`
/// and the other at or above it; the choice is the one with the larger
/// other margin (lexicographic max-min: no target gains without another
/// losing), and among equals the smallest shift: the least infeed, the
/// least wheel and belt wear. With the counts at zero on both sides this
/// is the smallest shift where the low side's margin is at its largest.
fn largest_margin(eval: &mut Eval<'_>, c: &Constraints, a: i64, b: i64, hint: Option<i64>) -> i64 {
    let low = |eval: &mut Eval<'_>, k: i64| c.low(&eval(k));
    let high = |eval: &mut Eval<'_>, k: i64| c.high(&eval(k));
    let low_ahead = |eval: &mut Eval<'_>, k: i64| {
        let x = eval(k);
        c.low(&x) >= c.high(&x)
    };
    // The crossing: the first shift where the low side's margin is at or
    // above the high side's; m(k) is the low side's before it and the high
    // side's from it on.
    let crossing = low_ahead(eval, b).then(|| first_true(&mut |k| low_ahead(eval, k), a, b, hint));
    let (v, upto) = match crossing {
        None => (low(eval, b), b),
        Some(k) if k == a => (high(eval, a), a),
        Some(k) => {
            let (left, right) = (low(eval, k - 1), high(eval, k));
            if left >= right {
                (left, k - 1)
            } else {
                (right, k)
            }
        }
    };
    let at_v = |eval: &mut Eval<'_>, k: i64| c.margin(&eval(k)) >= v;
    let k1 = first_true(&mut |k| at_v(eval, k), a, upto, hint);
    let k2 = last_true(&mut |k| at_v(eval, k), k1, b, hint);
    // The stretch's other margin is largest at k1 on its left part (the
    // low side at v, the high side falling) and at k2 on its right part
    // (the high side at v, the low side rising), where the first shift
    // that reaches k2's low margin has it too.
    let low_k2 = low(eval, k2);
    let k_right = first_true(&mut |k| low(eval, k) >= low_k2, k1, k2, hint);
    let other = |eval: &mut Eval<'_>, k: i64| {
        let x = eval(k);
        c.low(&x).max(c.high(&x))
    };
    if other(eval, k1) >= other(eval, k_right) {
        k1
    } else {
        k_right
    }
}

/// The k in [a, b] with the least `f(k)`, for `f` falling then rising (a
/// count of variants failing on either side, as the part's scrap count):
/// nine evenly spaced shifts, then nine around the best of them, and so
/// on down to single steps, about 9·log₄((b − a)/8) evaluations. Among
/// equal values `keep` wins (the shift a segment has), then the smallest.
pub fn least_on_grid(f: &mut dyn FnMut(i64) -> u64, a: i64, b: i64, keep: i64) -> i64 {
    let mut best = keep.clamp(a, b);
    let mut best_value = f(best);
    let (mut from, mut to) = (a, b);
    loop {
        let span = to - from;
        let step = (span / 8).max(1);
        let mut k = from;
        while k <= to {
            let value = f(k);
            if value < best_value || (value == best_value && best != keep && k < best) {
                best = k;
                best_value = value;
            }
            k += step;
        }
        if step == 1 {
            return best;
        }
        from = (best - step).max(a);
        to = (best + step).min(b);
    }
}

/// The largest factor in [0, 1] (to 1/2^steps) at which `feasible` holds,
/// by bisection, assuming a smaller spread is never less feasible; `None`
/// when it does not hold even at 0 (no spread at all).
pub fn largest_feasible_factor(feasible: &mut dyn FnMut(f64) -> bool, steps: u32) -> Option<f64> {
    if feasible(1.0) {
        return Some(1.0);
    }
    if !feasible(0.0) {
        return None;
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..steps {
        let mid = 0.5 * (lo + hi);
        if feasible(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(lo)
}

#[cfg(test)]
mod tests {
    use super::*;

    const N: u64 = 1000;

    /// A population of N variants: variant i loses contact below shift
    /// `loss_edge + i/spread_div` and is over-pressed above `over_edge + i/spread_div`
    /// (in grid steps), so the counts are monotone step functions.
    fn counts(k: i64, loss_edge: i64, over_edge: i64, spread: i64) -> Counts {
        let lost = (0..N as i64).filter(|i| k < loss_edge + i * spread / N as i64).count() as u64;
        let over = (0..N as i64).filter(|i| k > over_edge + i * spread / N as i64).count() as u64;
        Counts {
            n: N,
            lost,
            over,
            under: 0,
        }
    }

    fn own(p_loss: f64, p_over: f64) -> SideTargets {
        SideTargets {
            p_loss: Some(p_loss),
            p_over: Some(p_over),
            p_under: None,
        }
    }

    fn on_segment_0(t: SideTargets, z: f64) -> Constraints {
        Constraints {
            list: t.constraints_of(0).collect(),
            z,
        }
    }

    fn targets() -> Constraints {
        on_segment_0(own(0.01, 0.01), crate::stats::Z95)
    }

    /// The choice by a scan of every shift in [a, b]: the largest smaller
    /// margin, then the largest larger one, then the smallest shift.
    fn scanned_choice(c: &Constraints, f: &dyn Fn(i64) -> Vec<Counts>, a: i64, b: i64) -> i64 {
        let key = |k: i64| {
            let x = f(k);
            let (lo, hi) = (c.low(&x), c.high(&x));
            (lo.min(hi), lo.max(hi))
        };
        let mut best = a;
        for k in a..=b {
            let (m, o) = key(k);
            let (bm, bo) = key(best);
            if m > bm || (m == bm && o > bo) {
                best = k;
            }
        }
        best
    }

    #[test]
    fn the_score_margin_is_the_z_at_which_the_wilson_bound_meets_the_target() {
        use crate::stats::wilson_interval;
        for (k, n, t) in [(0u64, 400u64, 0.05), (11, 2000, 0.01), (3, 100, 0.2), (40, 1000, 0.05)] {
            let z = score_margin(k, n, t);
            let (_, hi) = wilson_interval(k, n, z).expect("bound");
            assert!((hi - t).abs() < 1e-12, "{k}/{n} against {t}: bound {hi} at z {z}");
            // Just below that z the target is demonstrated, just above it is not.
            assert!(wilson_interval(k, n, z * 0.999).unwrap().1 < t);
            assert!(wilson_interval(k, n, z * 1.001).unwrap().1 > t);
        }
        // 0 of 400 against 5 %: √(400·0.05/0.95) = 4.588.
        assert!((score_margin(0, 400, 0.05) - 4.5883).abs() < 1e-4);
        // Above the target the margin is negative; nothing left, −∞; a target of 1, +∞.
        assert!(score_margin(60, 1000, 0.05) < 0.0);
        assert_eq!(score_margin(0, 0, 0.05), f64::NEG_INFINITY);
        assert_eq!(score_margin(5, 10, 1.0), f64::INFINITY);
    }

    #[test]
    fn the_window_edges_are_those_a_scan_of_every_shift_finds() {
        for (loss_edge, over_edge, spread) in [(-300, 100, 200), (-50, 40, 60), (0, 500, 300)] {
            let t = targets();
            let f = |k| vec![counts(k, loss_edge, over_edge, spread)];
            let k_max = 500;
            let mut calls = 0;
            let w = search(
                &mut |k| {
                    calls += 1;
                    f(k)
                },
                &t,
                k_max,
                None,
            );
            let all: Vec<i64> = (-k_max..=k_max).collect();
            let lo = all.iter().copied().find(|&k| t.low_holds(&f(k)));
            let hi = all.iter().copied().rev().find(|&k| t.high_holds(&f(k)));
            assert_eq!((w.lo, w.hi), (lo, hi), "edges {loss_edge} {over_edge} {spread}");
            assert!(w.feasible());
            let (lo, hi) = (lo.unwrap(), hi.unwrap());
            assert_eq!(
                w.chosen,
                scanned_choice(&t, &f, lo, hi),
                "{loss_edge} {over_edge} {spread}"
            );
            // Equal targets and a stretch free of both: the smallest shift
            // without contact loss, where both margins are as large as 1000
            // variants can show.
            let first_clear = (lo..=hi).find(|&k| f(k)[0].lost == 0).unwrap();
            if f(first_clear)[0].over == 0 {
                assert_eq!(w.chosen, first_clear);
            }
            assert!(calls <= 8 * 12, "{calls} evaluations");
        }
    }

    #[test]
    fn the_choice_does_not_depend_on_the_search_range() {
        // Over-force never starts in range: the window is open at the top,
        // and the choice stays where it is however far the range reaches.
        let t = targets();
        let f = |k| vec![counts(k, -100, 10_000, 200)];
        let chosen: Vec<i64> = [300, 500, 1000, 4000]
            .iter()
            .map(|&k_max| {
                let w = search(&mut |k| f(k), &t, k_max, None);
                assert!(w.hi_open(k_max) && !w.lo_open(k_max), "{w:?}");
                w.chosen
            })
            .collect();
        assert!(chosen.windows(2).all(|p| p[0] == p[1]), "{chosen:?}");
        assert_eq!(chosen[0], (-200..).find(|&k| f(k)[0].lost == 0).unwrap());
    }

    #[test]
    fn unequal_targets_keep_going_until_neither_margin_can_grow() {
        // A 5 % loss target and a 1 % over-force target: 1000 variants show
        // the over-force one at most at z = √(1000·0.01/0.99) = 3.18, reached
        // long before the loss count is 0. The largest smaller margin is 3.18
        // over a stretch; inside it the loss margin still grows to its own
        // largest (no loss at all), and that shift is chosen.
        let t = on_segment_0(own(0.05, 0.01), crate::stats::Z95);
        let f = |k| vec![counts(k, -200, 300, 200)];
        let w = search(&mut |k| f(k), &t, 600, None);
        assert_eq!(w.chosen, scanned_choice(&t, &f, w.lo.unwrap(), w.hi.unwrap()));
        assert_eq!(f(w.chosen)[0].lost, 0);
        assert_ne!(f(w.chosen - 1)[0].lost, 0);
    }

    #[test]
    fn without_a_zero_risk_stretch_the_choice_maximises_the_smaller_margin() {
        // The loss and over-force populations overlap: no shift is free of both.
        let t = on_segment_0(own(0.5, 0.5), crate::stats::Z95);
        let f = |k| vec![counts(k, -100, -150, 300)];
        let w = search(&mut |k| f(k), &t, 400, None);
        let (from, to) = if w.feasible() {
            (w.lo.unwrap(), w.hi.unwrap())
        } else {
            (-400, 400)
        };
        assert_eq!(w.chosen, scanned_choice(&t, &f, from, to));
    }

    #[test]
    fn disjoint_sides_are_infeasible_and_the_choice_is_still_the_best_compromise() {
        // Loss needs more than +200 steps, over-force starts at +100.
        let t = targets();
        let f = |k| vec![counts(k, 200, 100, 50)];
        let w = search(&mut |k| f(k), &t, 400, None);
        assert!(!w.feasible());
        let (lo, hi) = (
            w.lo.expect("loss can be avoided"),
            w.hi.expect("over-force can be avoided"),
        );
        assert!(lo > hi, "{lo} {hi}");
        assert_eq!(w.chosen, scanned_choice(&t, &f, -400, 400));
        // Every variant failed: nothing holds.
        let none = search(&mut |_| vec![Counts::default()], &t, 10, None);
        assert_eq!((none.lo, none.hi, none.feasible()), (None, None, false));
    }

    #[test]
    fn a_neighbours_target_bounds_the_window_and_one_it_cannot_meet_is_left_out() {
        // Segment 0 is searched; its shift also presses segment 1 (an air
        // move's touch-down) harder: over-force there from +50 steps.
        let touch_down = |k: i64| counts(k, -10_000, 50, 100);
        let f = |k| vec![counts(k, -300, 300, 100), touch_down(k)];
        let mut c = targets();
        c.list.push(Constraint {
            segment: 1,
            share: Share::Over,
            target: 0.01,
        });
        let (kept, lost) = reachable(&mut |k| f(k), &c, 0, 500);
        assert!(lost.is_empty());
        let w = search(&mut |k| f(k), &kept, 500, None);
        let own_only = search(&mut |k| f(k), &targets(), 500, None);
        let hi = (-500..=500).rev().find(|&k| kept.high_holds(&f(k))).unwrap();
        assert_eq!(w.hi, Some(hi));
        assert!(hi < own_only.hi.unwrap(), "the neighbour lowers the upper edge");
        assert!(w.chosen <= hi);
        let (_, hi_by) = edge_limits(&mut |k| f(k), &kept, &w, 500);
        assert_eq!(hi_by.map(|x| x.segment), Some(1));
        // A neighbour over-pressed at every shift is left out, the segment's
        // own target never.
        let always = |k| vec![counts(k, -300, 300, 100), counts(k, -10_000, -10_000, 1)];
        let (kept, lost) = reachable(&mut |k| always(k), &c, 0, 500);
        assert_eq!(lost.iter().map(|x| x.segment).collect::<Vec<_>>(), [1]);
        assert_eq!(kept.list, targets().list);
        let doomed = |k| vec![counts(k, 10_000, 300, 1)];
        let (kept, lost) = reachable(&mut |k| doomed(k), &targets(), 0, 500);
        assert!(lost.is_empty() && kept.list.len() == 2);
    }

    #[test]
    fn the_edge_is_set_by_the_target_failing_just_outside_it_and_an_edge_at_the_bound_is_open() {
        // Segment 0 loses contact in every variant below -100 steps and in
        // none from there; segment 1 always loses 3 of 1000 (margin 2.22
        // against 1 %, demonstrated at 1.96 but smaller than segment 0's
        // 3.18 at the edge): the edge is segment 0's.
        let f = |k| {
            vec![
                counts(k, -100, 10_000, 1),
                Counts {
                    n: N,
                    lost: 3,
                    over: 0,
                    under: 0,
                },
            ]
        };
        let mut c = targets();
        c.list.push(Constraint {
            segment: 1,
            share: Share::Loss,
            target: 0.01,
        });
        let w = search(&mut |k| f(k), &c, 500, None);
        assert_eq!(w.lo, Some(-100));
        let (lo_by, hi_by) = edge_limits(&mut |k| f(k), &c, &w, 500);
        assert_eq!(lo_by.map(|x| x.segment), Some(0));
        // No over-force in range: the upper edge is the bound, open, set by nothing.
        assert_eq!((w.hi, hi_by), (Some(500), None));
        assert!(w.hi_open(500) && !w.lo_open(500));
        // No contact loss in range: the lower edge is the bound.
        let g = |k| vec![counts(k, -10_000, 100, 50)];
        let w = search(&mut |k| g(k), &targets(), 500, None);
        assert!(w.lo_open(500) && !w.hi_open(500), "{w:?}");
        assert_eq!(edge_limits(&mut |k| g(k), &targets(), &w, 500).0, None);
    }

    #[test]
    fn a_hint_finds_the_same_window_in_fewer_evaluations() {
        use std::collections::HashSet;
        let t = targets();
        let f = |k| vec![counts(k, -120, 90, 150)];
        // Distinct shifts evaluated: the tune's evaluator remembers each.
        let mut plain_calls = HashSet::new();
        let plain = search(
            &mut |k| {
                plain_calls.insert(k);
                f(k)
            },
            &t,
            500,
            None,
        );
        // Hints near, far and outside the range all give the same window.
        for offset in [0, 1, -3, 17, -250, 900, -900] {
            let hint = Window {
                lo: plain.lo.map(|k| k + offset),
                hi: plain.hi.map(|k| k - offset),
                chosen: plain.chosen + offset,
            };
            let mut calls = HashSet::new();
            let w = search(
                &mut |k| {
                    calls.insert(k);
                    f(k)
                },
                &t,
                500,
                Some(&hint),
            );
            assert_eq!(w, plain, "offset {offset}");
            if offset == 0 {
                assert!(
                    calls.len() * 3 <= plain_calls.len() * 2,
                    "{} with the exact hint, {} without",
                    calls.len(),
                    plain_calls.len()
                );
            }
        }
        // The feasibility check agrees with the window, with or without a hint.
        for (edges, hint) in [((-120, 90), None), ((200, 100), Some(3)), ((-50, -40), Some(-400))] {
            let g = |k| vec![counts(k, edges.0, edges.1, 150)];
            let w = search(&mut |k| g(k), &t, 500, None);
            let (ok, lo) = feasible(&mut |k| g(k), &t, 500, hint);
            assert_eq!(ok, w.feasible(), "{edges:?}");
            assert_eq!(lo, w.lo);
        }
    }

    #[test]
    fn the_least_value_on_the_grid_is_found_with_ties_to_the_kept_shift() {
        // Falling then rising counts, with a flat bottom over [20, 60].
        let f = |k: i64| ((20 - k).max(0) * 3 + (k - 60).max(0) * 2) as u64;
        let mut calls = 0;
        let at = least_on_grid(
            &mut |k| {
                calls += 1;
                f(k)
            },
            -500,
            500,
            -400,
        );
        assert_eq!(at, 20, "the smallest of the bottom when the kept shift is not on it");
        assert!(calls <= 60, "{calls} evaluations");
        assert_eq!(
            least_on_grid(&mut |k| f(k), -500, 500, 33),
            33,
            "a kept shift on the bottom stays"
        );
        // A sharp minimum anywhere in range, found exactly (a scan agrees).
        for m in [-499i64, -123, 0, 7, 311, 500] {
            let g = |k: i64| (k - m).unsigned_abs();
            let scan = (-500..=500).min_by_key(|&k| g(k)).unwrap();
            assert_eq!(least_on_grid(&mut |k| g(k), -500, 500, 0), scan, "minimum at {m}");
        }
    }

    #[test]
    fn the_needed_factor_is_bracketed_to_the_bisection_step() {
        for edge in [0.3, 0.77, 0.999, 0.01] {
            let f = largest_feasible_factor(&mut |x| x <= edge, 6).expect("feasible at 0");
            assert!(f <= edge && edge - f <= 1.0 / 64.0, "{edge}: {f}");
        }
        assert_eq!(largest_feasible_factor(&mut |_| true, 6), Some(1.0));
        assert_eq!(largest_feasible_factor(&mut |x| x < 0.0, 6), None);
    }

    #[test]
    fn the_search_bound_covers_every_claimed_edge_at_once() {
        // Φ⁻¹(1 − 0.025/12) = 2.86526 (SciPy: norm.ppf(1 - 0.025/12)); one edge: 1.96.
        assert!((search_z(12) - 2.86526).abs() < 1e-4, "{}", search_z(12));
        assert!((search_z(1) - 1.959964).abs() < 1e-5);
        // The wider bound demonstrates less: 11 of 2000 pass 1 % at one
        // edge's 95 % (upper bound 0.982 %), not over twelve (1.266 %).
        let wide = Constraints {
            z: search_z(12),
            ..targets()
        };
        let c = Counts {
            n: 2000,
            lost: 11,
            over: 0,
            under: 0,
        };
        assert!(targets().low_holds(&[c]));
        assert!(!wide.low_holds(&[c]));
        let five = Counts { lost: 5, ..c };
        assert!(wide.low_holds(&[five]), "5 of 2000: upper bound 0.832 %");
    }

    #[test]
    fn a_segment_needs_targets_on_both_sides() {
        assert!(own(0.01, 0.01).two_sided());
        let under_only = SideTargets {
            p_under: Some(0.01),
            p_loss: None,
            ..own(0.01, 0.01)
        };
        assert!(under_only.two_sided());
        assert!(!SideTargets {
            p_over: None,
            ..own(0.01, 0.01)
        }
        .two_sided());
        assert!(!SideTargets {
            p_loss: None,
            ..own(0.01, 0.01)
        }
        .two_sided());
    }
}
