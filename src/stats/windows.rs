//! Order-statistic windows: what a shard keeps of a quantile column so
//! that `merge` finds the merged run's order statistics exactly without
//! the shard's rows (docs/overnight.md, "Shards that keep flagged rows").
//!
//! Around the ranks a quantile of the shard's own values interpolates
//! between, a window keeps every distinct value (as its order key) with
//! how often it occurs, and how many values lie below the first. Within
//! the span of its keys a window therefore knows exactly how many of the
//! shard's values lie below or at any value. The merged run's value at
//! rank r is the one value v with fewer than r + 1 values below it and at
//! least r + 1 at or below it, over all shards: found among the windows'
//! keys where every shard's count is known there, and otherwise refused.
//! Shards of one run are samples of one distribution, so a shard's rank of
//! the merged quantile lies within a few standard deviations of binomial
//! rank noise (√(n·p·(1 − p))) of its own: a window of
//! [`WINDOW_SIGMAS`] of them on each side misses with a probability far
//! below any other risk of a run.

use serde::{Deserialize, Serialize};

use super::order::{from_key, key};

/// Ranks a window reaches beyond its quantile's ranks on each side, in
/// standard deviations of the shard's rank of that quantile.
pub(crate) const WINDOW_SIGMAS: f64 = 6.0;

/// Ranks added to each side besides [`WINDOW_SIGMAS`], for short shards
/// and quantiles near 0 or 1, where the binomial spread is under a rank.
pub(crate) const WINDOW_SLACK: u64 = 16;

/// A shard's values of one column around one quantile's ranks.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RankWindow {
    /// Values of the column in the shard.
    pub n: u64,
    /// Values below the first key's.
    pub below: u64,
    /// Ascending distinct order keys ([`super::order::key`]): every value of
    /// the shard between the first and the last is one of them.
    pub keys: Vec<u64>,
    /// How many of the shard's values have each key.
    pub counts: Vec<u64>,
}

/// The ranks (from 0) a window of quantile `p` of `n ≥ 1` values spans:
/// the quantile's two interpolation ranks widened by
/// [`WINDOW_SIGMAS`]·√(n·p·(1 − p)) + [`WINDOW_SLACK`] on each side.
pub(crate) fn window_ranks(n: u64, p: f64) -> [u64; 2] {
    let [lo, hi] = super::quantile_ranks(n, p);
    let p = p.clamp(0.0, 1.0);
    let spread = (WINDOW_SIGMAS * (n as f64 * p * (1.0 - p)).sqrt()).ceil() as u64 + WINDOW_SLACK;
    [lo.saturating_sub(spread), (hi + spread).min(n - 1)]
}

/// Gathers one window in a pass over the column, once the values at its
/// two end ranks are known: the values strictly between them are held
/// (at most the ranks between), the ends' ties and the values below only
/// counted.
#[derive(Clone, Debug)]
pub(crate) struct WindowBuilder {
    lo: u64,
    hi: u64,
    below: u64,
    at_lo: u64,
    at_hi: u64,
    inside: Vec<u64>,
}

impl WindowBuilder {
    /// A window from the value `first` at its lowest rank to `last` at its highest.
    pub(crate) fn new(first: f64, last: f64) -> Self {
        WindowBuilder {
            lo: key(first),
            hi: key(last),
            below: 0,
            at_lo: 0,
            at_hi: 0,
            inside: Vec::new(),
        }
    }

    pub(crate) fn visit(&mut self, x: f64) {
        let k = key(x);
        if k < self.lo {
            self.below += 1;
        } else if k == self.lo {
            self.at_lo += 1;
        } else if k == self.hi {
            self.at_hi += 1;
        } else if k < self.hi {
            self.inside.push(k);
        }
    }

    /// The window over the `n` values the pass visited.
    pub(crate) fn finish(mut self, n: u64) -> RankWindow {
        self.inside.sort_unstable();
        let mut keys = vec![self.lo];
        let mut counts = vec![self.at_lo];
        for k in self.inside {
            match keys.last() {
                Some(&last) if last == k => *counts.last_mut().expect("a key has a count") += 1,
                _ => {
                    keys.push(k);
                    counts.push(1);
                }
            }
        }
        if self.hi != self.lo {
            keys.push(self.hi);
            counts.push(self.at_hi);
        }
        RankWindow {
            n,
            below: self.below,
            keys,
            counts,
        }
    }
}

impl RankWindow {
    /// The window of ranks `ranks` of `values` (the ends found by
    /// selection, then one pass); `values` is left reordered.
    pub(crate) fn of_values(values: &mut [f64], ranks: [u64; 2]) -> RankWindow {
        let ends = super::order::select_ranks(values, &ranks);
        let mut builder = WindowBuilder::new(ends[0], ends[1]);
        values.iter().for_each(|&x| builder.visit(x));
        builder.finish(values.len() as u64)
    }

    /// The span of keys over which the shard's counts below and at a key
    /// are known: the keys' span, open below where no value lies below the
    /// first key, open above where none lies above the last.
    fn known_span(&self) -> (u64, u64) {
        let (Some(&first), Some(&last)) = (self.keys.first(), self.keys.last()) else {
            return (0, u64::MAX);
        };
        let total: u64 = self.below + self.counts.iter().sum::<u64>();
        let lo = if self.below == 0 { 0 } else { first };
        let hi = if total == self.n { u64::MAX } else { last };
        (lo, hi)
    }

    /// The keys are ascending and distinct, one count each, and the counts
    /// no more than the values: what a window read from a file must be.
    pub(crate) fn check(&self) -> Result<(), String> {
        let ascending = self.keys.windows(2).all(|w| w[0] < w[1]);
        let counted = self.counts.iter().try_fold(self.below, |s, &c| s.checked_add(c));
        if !ascending || self.keys.len() != self.counts.len() || counted.is_none_or(|c| c > self.n) {
            return Err(format!(
                "an order-statistic window of {} values is malformed ({} keys, {} counts, ascending: {ascending})",
                self.n,
                self.keys.len(),
                self.counts.len()
            ));
        }
        Ok(())
    }
}

/// The value at rank `rank` (from 0) of the union of the shards' columns
/// whose windows are `windows`, exactly as a sort of all of their values
/// would place it; an error where the windows do not reach it.
pub(crate) fn merged_rank(windows: &[&RankWindow], rank: u64) -> Result<f64, String> {
    let n: u64 = windows.iter().map(|w| w.n).sum();
    if rank >= n {
        return Err(format!("rank {rank} of {n} values"));
    }
    // Where every shard's counts are known.
    let (lo, hi) = windows
        .iter()
        .map(|w| w.known_span())
        .fold((0, u64::MAX), |(lo, hi), (a, b)| (lo.max(a), hi.min(b)));
    let mut candidates: Vec<u64> = windows
        .iter()
        .flat_map(|w| w.keys.iter().copied())
        .filter(|&k| lo <= k && k <= hi)
        .collect();
    candidates.sort_unstable();
    candidates.dedup();
    // Each window's values below each of its keys (and in all).
    let cumulative: Vec<Vec<u64>> = windows
        .iter()
        .map(|w| {
            std::iter::once(w.below)
                .chain(w.counts.iter().scan(w.below, |sum, &c| {
                    *sum += c;
                    Some(*sum)
                }))
                .collect()
        })
        .collect();
    // The values of all shards below `k`, and at or below it.
    let counts = |k: u64| {
        windows
            .iter()
            .zip(&cumulative)
            .fold((0u64, 0u64), |(less, at_most), (w, c)| {
                let below_k = w.keys.partition_point(|&x| x < k);
                let at_most_k = w.keys.partition_point(|&x| x <= k);
                (less + c[below_k], at_most + c[at_most_k])
            })
    };
    // The first candidate with more than `rank` values at or below it.
    let first = candidates.partition_point(|&k| counts(k).1 <= rank);
    match candidates.get(first) {
        Some(&k) if counts(k).0 <= rank => Ok(from_key(k)),
        _ => Err(format!(
            "the shards' order-statistic windows do not reach rank {rank} of the merged {n} values"
        )),
    }
}

/// Quantile `p` (interpolated as [`super::quantile_sorted`]) of the union
/// of the shards' `n ≥ 1` values whose windows of `p` are `windows`.
pub(crate) fn merged_quantile(windows: &[&RankWindow], n: u64, p: f64) -> Result<Option<f64>, String> {
    let [lo, hi] = super::quantile_ranks(n, p);
    let (v_lo, v_hi) = (merged_rank(windows, lo)?, merged_rank(windows, hi)?);
    Ok(super::quantile_at(n, p, |rank| if rank == lo { v_lo } else { v_hi }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// One value of a test column from the generator.
    type Draw = dyn Fn(&mut rand_chacha::ChaCha8Rng) -> f64;

    /// The value at `rank` of all `columns` together, by a full sort.
    fn sorted_rank(columns: &[Vec<f64>], rank: u64) -> f64 {
        let mut all: Vec<f64> = columns.concat();
        all.sort_by(f64::total_cmp);
        all[rank as usize]
    }

    /// Each column's window of quantile `p`.
    fn windows_of(columns: &[Vec<f64>], p: f64) -> Vec<RankWindow> {
        columns
            .iter()
            .filter(|c| !c.is_empty())
            .map(|c| RankWindow::of_values(&mut c.clone(), window_ranks(c.len() as u64, p)))
            .collect()
    }

    /// Columns of one distribution split unevenly into shards: the merged
    /// run's value at each quantile's two ranks, from the windows alone,
    /// is the full sort's, bit for bit, whatever the ties (a mass of exact
    /// zeros as `fn_min` has where contact is lost, a discrete column, a
    /// continuous one, negative values and -0.0).
    #[test]
    fn the_merged_ranks_are_the_full_sorts_whatever_the_split_and_ties() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let draws: [Box<Draw>; 4] = [
            Box::new(|r| {
                if r.random::<f64>() < 0.3 {
                    0.0
                } else {
                    r.random::<f64>() * 50.0
                }
            }),
            Box::new(|r| (r.random::<f64>() * 5.0).floor()),
            Box::new(|r| r.random::<f64>() - 0.5),
            Box::new(|r| if r.random::<bool>() { -0.0 } else { 0.0 }),
        ];
        for draw in &draws {
            for sizes in [vec![1, 2, 3], vec![5_000, 17, 12_000, 0, 800], vec![40_000, 40_000]] {
                let columns: Vec<Vec<f64>> = sizes
                    .iter()
                    .map(|&m| (0..m).map(|_| draw(&mut rng)).collect())
                    .collect();
                let n: u64 = sizes.iter().sum::<usize>() as u64;
                for p in [0.01, 0.05, 0.5, 0.95, 0.99] {
                    let windows = windows_of(&columns, p);
                    let refs: Vec<&RankWindow> = windows.iter().collect();
                    for rank in super::super::quantile_ranks(n, p) {
                        let merged = merged_rank(&refs, rank).unwrap();
                        let expected = sorted_rank(&columns, rank);
                        assert_eq!(
                            merged.to_bits(),
                            expected.to_bits(),
                            "p {p} rank {rank} sizes {sizes:?}"
                        );
                    }
                }
            }
        }
    }

    /// Shards whose values do not overlap (one far above the other) place
    /// the merged median outside what either window kept: refused, never
    /// answered with a neighbouring value.
    #[test]
    fn windows_that_do_not_reach_the_rank_are_refused() {
        let low: Vec<f64> = (0..10_000).map(|i| i as f64).collect();
        let high: Vec<f64> = (0..10_000).map(|i| 1e6 + i as f64).collect();
        let columns = [low, high];
        let windows = windows_of(&columns, 0.25);
        let refs: Vec<&RankWindow> = windows.iter().collect();
        // The merged 25 % rank is the low shard's median: far outside its 25 % window.
        let rank = super::super::quantile_ranks(20_000, 0.25)[0];
        assert_eq!(sorted_rank(&columns, rank), 4_999.0);
        let err = merged_rank(&refs, rank).unwrap_err();
        assert!(err.contains("do not reach rank 4999"), "{err}");
        // A candidate the windows know, but not the rank's value: shard A
        // holds 0, 1, …, 9 and kept only its value 5 (5 values below it);
        // shard B all of 100, …, 109. The merged rank 3 is A's 3, which no
        // window kept: the first candidate with more than 3 values at or
        // below it, 5, has 5 below it, so it is not the answer.
        let a = RankWindow {
            n: 10,
            below: 5,
            keys: vec![key(5.0)],
            counts: vec![1],
        };
        let b = RankWindow {
            n: 10,
            below: 0,
            keys: (100..110).map(|v| key(v as f64)).collect(),
            counts: vec![1; 10],
        };
        assert_eq!(merged_rank(&[&a, &b], 5), Ok(5.0));
        assert!(merged_rank(&[&a, &b], 3).is_err());
    }

    /// The window's span is the documented one (docs/overnight.md): the
    /// quantile's interpolation ranks widened by ⌈6·√(n·p·(1 − p))⌉ + 16
    /// on each side, clamped to the column. By hand: n = 10 000, p = 0.5:
    /// ranks 4 999 and 5 000, ⌈6·50⌉ + 16 = 316; n = 100, p = 0.99: ranks
    /// 98 and 99, ⌈6·0.995⌉ + 16 = 22; n = 400, p = 0.05: ranks 19 and
    /// 20, ⌈6·√19⌉ + 16 = 43.
    #[test]
    fn a_windows_span_is_six_binomial_deviations_and_sixteen_ranks() {
        assert_eq!(window_ranks(10_000, 0.5), [4_999 - 316, 5_000 + 316]);
        assert_eq!(window_ranks(100, 0.99), [98 - 22, 99]);
        assert_eq!(window_ranks(400, 0.05), [0, 20 + 43]);
        assert_eq!(window_ranks(1_000_000, 0.01), [9_999 - 613, 10_000 + 613]);
        assert_eq!(window_ranks(1, 0.5), [0, 0]);
    }

    /// Windows whose inside has ties (short discrete columns: the window is
    /// the whole column, each value many times): one key per distinct
    /// value with its count, well formed, and every rank of the merged
    /// columns, not only the quantiles', is the full sort's.
    #[test]
    fn ties_inside_a_window_are_one_key_counted_and_every_merged_rank_is_exact() {
        let columns: Vec<Vec<f64>> = [(50u64, 3u64), (80, 7), (64, 9)]
            .iter()
            .map(|&(m, step)| (0..m).map(|i| ((i * step) % 10) as f64).collect())
            .collect();
        let windows = windows_of(&columns, 0.5);
        for (w, c) in windows.iter().zip(&columns) {
            w.check().unwrap();
            assert_eq!(w.keys.len(), 10, "one key per distinct value: {w:?}");
            assert_eq!(w.counts.iter().sum::<u64>(), c.len() as u64, "every value counted");
        }
        let refs: Vec<&RankWindow> = windows.iter().collect();
        for rank in 0..194 {
            assert_eq!(
                merged_rank(&refs, rank).unwrap(),
                sorted_rank(&columns, rank),
                "rank {rank}"
            );
        }
    }

    /// A window keeps the ties at its ends as counts, not values: a column
    /// of a million zeros and a few ones is a window of two keys.
    #[test]
    fn ties_at_a_windows_ends_are_counted_not_held() {
        let mut values = vec![0.0; 1_000_000];
        values.extend([1.0; 10]);
        let w = RankWindow::of_values(&mut values, window_ranks(1_000_010, 0.95));
        assert_eq!((w.below, w.keys.len(), w.counts.clone()), (0, 1, vec![1_000_000]));
        let w = RankWindow::of_values(&mut values, [999_990, 1_000_009]);
        assert_eq!((w.below, w.counts.clone()), (0, vec![1_000_000, 10]));
        w.check().unwrap();
    }

    /// A window read from a file is checked: keys out of order or
    /// repeated, a count missing, or more values counted than the column has.
    #[test]
    fn malformed_windows_are_refused() {
        let good = RankWindow {
            n: 10,
            below: 2,
            keys: vec![key(1.0), key(2.0)],
            counts: vec![3, 4],
        };
        good.check().unwrap();
        let unordered = RankWindow {
            keys: vec![key(2.0), key(1.0)],
            ..good.clone()
        };
        let short = RankWindow {
            counts: vec![3],
            ..good.clone()
        };
        let repeated = RankWindow {
            keys: vec![key(1.0), key(1.0)],
            ..good.clone()
        };
        let too_many = RankWindow { n: 8, ..good.clone() };
        for bad in [unordered, repeated, short, too_many] {
            assert!(bad.check().is_err(), "{bad:?}");
        }
    }
}
