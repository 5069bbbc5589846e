//! Statistics across variants, per segment (docs/model.md §10): exact quantiles
//! with linear interpolation, Wilson score intervals, means and sample
//! standard deviations. Failed variants are excluded and counted.

pub mod compare;
pub mod order;
pub mod part;
pub mod profile;
pub mod rare;
pub mod sensitivity;
pub mod step_error;
pub mod verdict;
pub mod windows;

use serde::{Deserialize, Serialize};

use crate::model::VariantOutcome;
pub use part::{PartColumns, PartCounts, PartStats, SegmentRule};
use windows::{merged_quantile, window_ranks, RankWindow, WindowBuilder};

/// z for a two-sided 95 % interval.
pub const Z95: f64 = 1.959964;

/// Quantile `p` in [0, 1] of ascending `sorted` values, linear interpolation
/// between closest ranks (NumPy's default, DuckDB's `quantile_cont`).
/// `None` for no values.
pub fn quantile_sorted(sorted: &[f64], p: f64) -> Option<f64> {
    quantile_at(sorted.len() as u64, p, |rank| sorted[rank as usize])
}

/// The two ranks (from 0) whose values [`quantile_sorted`] interpolates
/// between for quantile `p` of `n` values.
pub(crate) fn quantile_ranks(n: u64, p: f64) -> [u64; 2] {
    let h = (n - 1) as f64 * p.clamp(0.0, 1.0);
    let lo = h.floor() as u64;
    [lo, (lo + 1).min(n - 1)]
}

/// Quantile `p` of `n` values, the value at each rank given by `at`.
fn quantile_at(n: u64, p: f64, at: impl Fn(u64) -> f64) -> Option<f64> {
    if n == 0 {
        return None;
    }
    let h = (n - 1) as f64 * p.clamp(0.0, 1.0);
    let [lo, hi] = quantile_ranks(n, p);
    Some(at(lo) + (h - lo as f64) * (at(hi) - at(lo)))
}

/// Wilson score interval for `k` successes in `n` trials at `z`;
/// `None` for `n = 0`.
pub fn wilson_interval(k: u64, n: u64, z: f64) -> Option<(f64, f64)> {
    if n == 0 {
        return None;
    }
    let n = n as f64;
    let p = k as f64 / n;
    let z2 = z * z;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = z / denom * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // At p̂ = 0 or 1 one end is exactly 0 or 1; rounding must not move it inside.
    let lo = if k == 0 { 0.0 } else { (centre - half).max(0.0) };
    let hi = if k as f64 == n { 1.0 } else { (centre + half).min(1.0) };
    Some((lo, hi))
}

/// Mean and sample standard deviation (n − 1); the sd is `None` below two values.
pub fn mean_sd(values: &[f64]) -> (Option<f64>, Option<f64>) {
    let n = values.len();
    if n == 0 {
        return (None, None);
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return (Some(mean), None);
    }
    let ss: f64 = values.iter().map(|x| (x - mean) * (x - mean)).sum();
    (Some(mean), Some((ss / (n - 1) as f64).sqrt()))
}

pub(crate) fn sorted(mut values: Vec<f64>) -> Vec<f64> {
    values.sort_by(f64::total_cmp);
    values
}

/// The statistics of one segment across variants. `None` where no variant
/// succeeded (or, for removal, where the study has no Preston coefficient).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SegmentStats {
    pub n_variants: u64,
    pub n_failed: u64,
    pub p_loss: Option<f64>,
    pub p_loss_lo: Option<f64>,
    pub p_loss_hi: Option<f64>,
    pub loss_time_mean: Option<f64>,
    pub longest_loss_p95: Option<f64>,
    pub fn_min: Option<f64>,
    pub fn_max: Option<f64>,
    pub fn_min_p01: Option<f64>,
    pub fn_min_p05: Option<f64>,
    pub fn_min_p50: Option<f64>,
    pub fn_max_p50: Option<f64>,
    pub fn_max_p95: Option<f64>,
    pub fn_max_p99: Option<f64>,
    pub fn_mean_mean: Option<f64>,
    pub fn_mean_sd: Option<f64>,
    pub impulse_mean: Option<f64>,
    pub impulse_sd: Option<f64>,
    pub removal_mean: Option<f64>,
    pub removal_sd: Option<f64>,
    /// The segment's `fn_max_limit`, N, and the share of variants whose
    /// `fn_max` exceeds it, with its Wilson interval (`None` without a limit).
    pub fn_max_limit: Option<f64>,
    pub p_over: Option<f64>,
    pub p_over_lo: Option<f64>,
    pub p_over_hi: Option<f64>,
    /// The segment's `fn_min_limit`, N, and the share of variants whose
    /// `fn_min` falls below it (a variant that loses contact has
    /// `fn_min = 0`, so it counts), with its Wilson interval (`None`
    /// without a limit).
    pub fn_min_limit: Option<f64>,
    pub p_under: Option<f64>,
    pub p_under_lo: Option<f64>,
    pub p_under_hi: Option<f64>,
    /// The finished surface's band on the segment, m (docs/model.md §16;
    /// `None` without `[surface]` and on air moves), the quantiles of the
    /// smallest and largest error over its stations, and the shares of
    /// variants below the band (too much removed) and above it (too little:
    /// casting skin left) somewhere on the segment, with Wilson intervals.
    pub band_min: Option<f64>,
    pub band_max: Option<f64>,
    pub error_min_p01: Option<f64>,
    pub error_min_p50: Option<f64>,
    pub error_max_p50: Option<f64>,
    pub error_max_p99: Option<f64>,
    pub p_below: Option<f64>,
    pub p_below_lo: Option<f64>,
    pub p_below_hi: Option<f64>,
    pub p_above: Option<f64>,
    pub p_above_lo: Option<f64>,
    pub p_above_hi: Option<f64>,
}

/// A segment's acceptable normal force: above `min` (enough removal) and at
/// most `max` (not pressed too hard), N; either end may be absent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ForceWindow {
    pub min: Option<f64>,
    pub max: Option<f64>,
}

impl ForceWindow {
    /// True when `fn_max` exceeds the upper limit.
    #[inline]
    pub fn over(&self, fn_max: f64) -> bool {
        self.max.is_some_and(|limit| fn_max > limit)
    }

    /// True when `fn_min` falls below the lower limit.
    #[inline]
    pub fn under(&self, fn_min: f64) -> bool {
        self.min.is_some_and(|limit| fn_min < limit)
    }
}

/// The band of the finished-surface error on a segment's stations, m
/// (docs/model.md §16): `min = -tolerance_below`, `max = tolerance_above`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SurfaceBand {
    pub min: f64,
    pub max: f64,
}

impl SurfaceBand {
    /// Too much removed somewhere on the segment: `error_min` below the band.
    #[inline]
    pub fn below(&self, m: &crate::model::SegmentMetrics) -> bool {
        m.error_min.is_some_and(|e| e < self.min)
    }

    /// Too little removed somewhere: `error_max` above the band.
    #[inline]
    pub fn above(&self, m: &crate::model::SegmentMetrics) -> bool {
        m.error_max.is_some_and(|e| e > self.max)
    }

    pub fn outside(&self, m: &crate::model::SegmentMetrics) -> bool {
        self.below(m) || self.above(m)
    }
}

/// A share `k / n` with its Wilson 95 % interval; all `None` for `n = 0`.
fn share(k: u64, n: u64) -> (Option<f64>, Option<f64>, Option<f64>) {
    let interval = wilson_interval(k, n, Z95);
    (
        (n > 0).then(|| k as f64 / n as f64),
        interval.map(|i| i.0),
        interval.map(|i| i.1),
    )
}

/// Running mean and sum of squared deviations (Welford), so that means and
/// standard deviations need no stored column.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Moments {
    pub n: u64,
    pub mean: f64,
    pub m2: f64,
}

impl Moments {
    pub fn push(&mut self, x: f64) {
        self.n += 1;
        let delta = x - self.mean;
        self.mean += delta / self.n as f64;
        self.m2 += delta * (x - self.mean);
    }

    /// The moments of `self`'s values and `other`'s together (Chan,
    /// Golub and LeVeque's pairwise update): equal to pushing both to
    /// rounding.
    pub fn combine(self, other: Moments) -> Moments {
        if other.n == 0 {
            return self;
        }
        if self.n == 0 {
            return other;
        }
        let n = self.n + other.n;
        let delta = other.mean - self.mean;
        Moments {
            n,
            mean: self.mean + delta * (other.n as f64 / n as f64),
            m2: self.m2 + other.m2 + delta * delta * (self.n as f64 * (other.n as f64 / n as f64)),
        }
    }

    /// Mean and sample standard deviation (n − 1), as [`mean_sd`].
    pub fn mean_sd(&self) -> (Option<f64>, Option<f64>) {
        match self.n {
            0 => (None, None),
            1 => (Some(self.mean), None),
            n => (Some(self.mean), Some((self.m2.max(0.0) / (n - 1) as f64).sqrt())),
        }
    }
}

/// Values of the three quantile columns held in memory per segment by
/// default (8 bytes each, about 100 MB in all): past it the quantiles come
/// from passes over the files ([`order::order_statistics`]).
pub const QUANTILE_BUDGET: usize = 4 << 20;

/// The quantiles of `segments.parquet`: (column, p), the columns being
/// `longest_loss`, `fn_min`, `fn_max`, `error_min`, `error_max` in
/// [`SegmentColumns`]' order (the last two only on a segment with a band).
const QUANTILES: [(usize, f64); 11] = [
    (0, 0.95),
    (1, 0.01),
    (1, 0.05),
    (1, 0.50),
    (2, 0.50),
    (2, 0.95),
    (2, 0.99),
    (3, 0.01),
    (3, 0.50),
    (4, 0.50),
    (4, 0.99),
];

/// The quantile columns of a segment's successful rows.
const QUANTILE_COLUMNS: usize = 5;

/// The quantile columns of a segment's successful rows (the errors NaN
/// where the segment has none).
fn quantile_columns(m: &crate::model::SegmentMetrics) -> [f64; QUANTILE_COLUMNS] {
    let nan = f64::NAN;
    [
        m.longest_loss,
        m.fn_min,
        m.fn_max,
        m.error_min.unwrap_or(nan),
        m.error_max.unwrap_or(nan),
    ]
}

/// A pass over a segment's successful rows again (the files still hold
/// them), for quantiles past the memory budget.
pub(crate) type Reread<'a> = &'a mut dyn FnMut(&mut dyn FnMut(&crate::model::SegmentMetrics)) -> Result<(), String>;

/// One segment's metrics across variants, failed variants left out:
/// counts, extremes and running moments, and the three columns its exact
/// quantiles need while they fit the budget (8 bytes per variant each).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct SegmentColumns {
    pub n_variants: u64,
    pub n_failed: u64,
    pub lost: u64,
    window: ForceWindow,
    over: u64,
    under: u64,
    band: Option<SurfaceBand>,
    below: u64,
    above: u64,
    /// The smallest fn_min and largest fn_max (total order).
    lowest: Option<f64>,
    highest: Option<f64>,
    pub loss_time: Moments,
    pub fn_mean: Moments,
    pub impulse: Moments,
    /// `None` once any variant has no removal (no Preston coefficient).
    pub removal: Option<Moments>,
    /// The [`quantile_columns`] (the errors only with a band); `None` past
    /// `budget` values. Never part of a [`SegmentSummary`].
    #[serde(skip)]
    held: Option<[Vec<f64>; QUANTILE_COLUMNS]>,
    budget: usize,
}

impl SegmentColumns {
    pub fn new(window: ForceWindow, budget: usize) -> Self {
        SegmentColumns {
            n_variants: 0,
            n_failed: 0,
            lost: 0,
            window,
            over: 0,
            under: 0,
            band: None,
            below: 0,
            above: 0,
            lowest: None,
            highest: None,
            loss_time: Moments::default(),
            fn_mean: Moments::default(),
            impulse: Moments::default(),
            removal: Some(Moments::default()),
            held: Some(Default::default()),
            budget,
        }
    }

    /// The same, judging the finished surface against `band` (docs/model.md §16).
    pub fn with_band(mut self, band: Option<SurfaceBand>) -> Self {
        self.band = band;
        self
    }

    /// The quantile columns held: the errors' only with a band.
    fn quantile_columns_used(&self) -> usize {
        if self.band.is_some() {
            QUANTILE_COLUMNS
        } else {
            3
        }
    }

    /// Adds one variant's metrics on this segment (`None`: the variant failed).
    pub fn push(&mut self, metrics: Option<&crate::model::SegmentMetrics>) {
        self.n_variants += 1;
        let Some(m) = metrics else {
            self.n_failed += 1;
            return;
        };
        self.lost += m.lost as u64;
        self.over += self.window.over(m.fn_max) as u64;
        self.under += self.window.under(m.fn_min) as u64;
        if let Some(band) = self.band {
            self.below += band.below(m) as u64;
            self.above += band.above(m) as u64;
        }
        self.lowest = Some(self.lowest.map_or(m.fn_min, |x| x.min_by_total(m.fn_min)));
        self.highest = Some(self.highest.map_or(m.fn_max, |x| x.max_by_total(m.fn_max)));
        self.loss_time.push(m.loss_time);
        self.fn_mean.push(m.fn_mean);
        self.impulse.push(m.impulse);
        match (&mut self.removal, m.removal) {
            (Some(r), Some(x)) => r.push(x),
            (r, _) => *r = None,
        }
        let used = self.quantile_columns_used();
        if let Some(held) = &mut self.held {
            if held[0].len() < self.budget {
                for (column, x) in held.iter_mut().zip(quantile_columns(m)).take(used) {
                    column.push(x);
                }
            } else {
                self.held = None;
            }
        }
    }

    /// The quantiles of [`QUANTILES`] over the successful rows: from the
    /// held columns, or past the budget by passes of `reread`.
    fn quantiles(&mut self, n_ok: u64, reread: Reread<'_>) -> Result<[Option<f64>; QUANTILES.len()], String> {
        let used = self.quantile_columns_used();
        let mut ranks: [Vec<u64>; QUANTILE_COLUMNS] = Default::default();
        for (c, p) in QUANTILES.into_iter().filter(|(c, _)| *c < used) {
            ranks[c].extend(quantile_ranks(n_ok, p));
        }
        let values = match self.held.take() {
            Some(mut held) => {
                let mut values: [Vec<f64>; QUANTILE_COLUMNS] = Default::default();
                for ((column, ranks), values) in held.iter_mut().zip(&ranks).zip(&mut values) {
                    *values = order::select_ranks(column, ranks);
                }
                values
            }
            None => order::order_statistics(n_ok, &ranks, self.budget, &mut |visit| {
                reread(&mut |m| visit(quantile_columns(m)))
            })?,
        };
        let mut next = [0usize; QUANTILE_COLUMNS];
        Ok(QUANTILES.map(|(c, p)| {
            if c >= used {
                return None;
            }
            let [lo, hi] = [values[c][next[c]], values[c][next[c] + 1]];
            next[c] += 2;
            let [rank_lo, _] = quantile_ranks(n_ok, p);
            quantile_at(n_ok, p, |rank| if rank == rank_lo { lo } else { hi })
        }))
    }

    /// The statistics of docs/model.md §10, and the shares outside the
    /// segment's force window where it has limits. `reread` is called only
    /// past the budget.
    pub fn statistics(mut self, reread: Reread<'_>) -> Result<SegmentStats, String> {
        let n_ok = self.n_variants - self.n_failed;
        let q = if n_ok == 0 {
            [None; QUANTILES.len()]
        } else {
            self.quantiles(n_ok, reread)?
        };
        Ok(self.statistics_with(q))
    }

    /// What a shard keeps of this segment for a merge without its rows:
    /// these counts and moments, and a window around each of
    /// [`QUANTILES`]' ranks ([`windows`]). `reread` is called only past the budget.
    pub fn summary(&mut self, reread: Reread<'_>) -> Result<SegmentSummary, String> {
        let n_ok = self.n_variants - self.n_failed;
        let used = self.quantile_columns_used();
        let mut windows = vec![RankWindow::default(); QUANTILES.len()];
        let wanted: Vec<usize> = (0..QUANTILES.len()).filter(|&i| QUANTILES[i].0 < used).collect();
        if n_ok > 0 {
            let ranks = |i: usize| window_ranks(n_ok, QUANTILES[i].1);
            match &mut self.held {
                Some(held) => {
                    for &i in &wanted {
                        windows[i] = RankWindow::of_values(&mut held[QUANTILES[i].0], ranks(i));
                    }
                }
                None => {
                    let mut end_ranks: [Vec<u64>; QUANTILE_COLUMNS] = Default::default();
                    for &i in &wanted {
                        end_ranks[QUANTILES[i].0].extend(ranks(i));
                    }
                    let ends = order::order_statistics(n_ok, &end_ranks, self.budget, &mut |visit| {
                        reread(&mut |m| visit(quantile_columns(m)))
                    })?;
                    let mut next = [0usize; QUANTILE_COLUMNS];
                    let mut builders: Vec<(usize, usize, WindowBuilder)> = Vec::new();
                    for &i in &wanted {
                        let c = QUANTILES[i].0;
                        builders.push((i, c, WindowBuilder::new(ends[c][next[c]], ends[c][next[c] + 1])));
                        next[c] += 2;
                    }
                    reread(&mut |m| {
                        let row = quantile_columns(m);
                        builders.iter_mut().for_each(|(_, c, b)| b.visit(row[*c]));
                    })?;
                    for (i, _, builder) in builders {
                        windows[i] = builder.finish(n_ok);
                    }
                }
            }
        }
        let mut columns = self.clone();
        columns.held = None;
        Ok(SegmentSummary { columns, windows })
    }

    /// The counts, extremes and moments of `self`'s variants and `other`'s
    /// together (the quantile columns are not combined: `held` goes).
    fn combine(mut self, other: &SegmentColumns) -> SegmentColumns {
        self.n_variants += other.n_variants;
        self.n_failed += other.n_failed;
        self.lost += other.lost;
        self.over += other.over;
        self.under += other.under;
        self.below += other.below;
        self.above += other.above;
        self.lowest = match (self.lowest, other.lowest) {
            (Some(a), Some(b)) => Some(a.min_by_total(b)),
            (a, b) => a.or(b),
        };
        self.highest = match (self.highest, other.highest) {
            (Some(a), Some(b)) => Some(a.max_by_total(b)),
            (a, b) => a.or(b),
        };
        self.loss_time = self.loss_time.combine(other.loss_time);
        self.fn_mean = self.fn_mean.combine(other.fn_mean);
        self.impulse = self.impulse.combine(other.impulse);
        self.removal = match (self.removal, other.removal) {
            (Some(a), Some(b)) => Some(a.combine(b)),
            _ => None,
        };
        self.held = None;
        self
    }

    /// [`Self::statistics`] with the quantiles `q` (of [`QUANTILES`]) given.
    fn statistics_with(self, q: [Option<f64>; QUANTILES.len()]) -> SegmentStats {
        let n_ok = self.n_variants - self.n_failed;
        let window = self.window;
        let over = window.max.map(|_| share(self.over, n_ok));
        let under = window.min.map(|_| share(self.under, n_ok));
        let (p_loss, p_loss_lo, p_loss_hi) = share(self.lost, n_ok);
        let band = self.band;
        let below = band.map(|_| share(self.below, n_ok));
        let above = band.map(|_| share(self.above, n_ok));
        let (loss_time_mean, _) = self.loss_time.mean_sd();
        let (fn_mean_mean, fn_mean_sd) = self.fn_mean.mean_sd();
        let (impulse_mean, impulse_sd) = self.impulse.mean_sd();
        let (removal_mean, removal_sd) = self.removal.map_or((None, None), |r| r.mean_sd());
        SegmentStats {
            n_variants: self.n_variants,
            n_failed: self.n_failed,
            p_loss,
            p_loss_lo,
            p_loss_hi,
            loss_time_mean,
            longest_loss_p95: q[0],
            fn_min: self.lowest,
            fn_max: self.highest,
            fn_min_p01: q[1],
            fn_min_p05: q[2],
            fn_min_p50: q[3],
            fn_max_p50: q[4],
            fn_max_p95: q[5],
            fn_max_p99: q[6],
            fn_mean_mean,
            fn_mean_sd,
            impulse_mean,
            impulse_sd,
            removal_mean,
            removal_sd,
            fn_max_limit: window.max,
            p_over: over.and_then(|o| o.0),
            p_over_lo: over.and_then(|o| o.1),
            p_over_hi: over.and_then(|o| o.2),
            fn_min_limit: window.min,
            p_under: under.and_then(|u| u.0),
            p_under_lo: under.and_then(|u| u.1),
            p_under_hi: under.and_then(|u| u.2),
            band_min: band.map(|b| b.min),
            band_max: band.map(|b| b.max),
            error_min_p01: q[7],
            error_min_p50: q[8],
            error_max_p50: q[9],
            error_max_p99: q[10],
            p_below: below.and_then(|s| s.0),
            p_below_lo: below.and_then(|s| s.1),
            p_below_hi: below.and_then(|s| s.2),
            p_above: above.and_then(|s| s.0),
            p_above_lo: above.and_then(|s| s.1),
            p_above_hi: above.and_then(|s| s.2),
        }
    }
}

/// What a shard keeps of one segment so that `merge` computes the merged
/// run's statistics without the shard's rows: the segment's counts,
/// extremes and moments, and a window of the quantile column around each
/// of [`QUANTILES`]' ranks (empty where the segment has no such column).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct SegmentSummary {
    columns: SegmentColumns,
    windows: Vec<RankWindow>,
}

impl SegmentSummary {
    /// The statistics of the shards' variants together, shards in variant
    /// order: counts, extremes and shares exactly a single run's, the
    /// quantiles too (bit for bit; an error where the windows do not reach
    /// a rank), means and standard deviations to rounding.
    pub(crate) fn merged(shards: &[&SegmentSummary]) -> Result<SegmentStats, String> {
        let (first, rest) = shards.split_first().ok_or("no shards to merge")?;
        for s in shards {
            s.check()?;
        }
        let columns = rest
            .iter()
            .fold(first.columns.clone(), |all, s| all.combine(&s.columns));
        let n_ok = columns.n_variants - columns.n_failed;
        let used = columns.quantile_columns_used();
        let mut q = [None; QUANTILES.len()];
        for (i, &(c, p)) in QUANTILES.iter().enumerate() {
            if c >= used || n_ok == 0 {
                continue;
            }
            let windows: Vec<&RankWindow> = shards.iter().map(|s| &s.windows[i]).collect();
            q[i] = merged_quantile(&windows, n_ok, p)?;
        }
        Ok(columns.statistics_with(q))
    }

    /// One window per quantile, each as many values as the segment's
    /// successful variants (or none), each well formed.
    pub(crate) fn check(&self) -> Result<(), String> {
        let n_ok = self.columns.n_variants.checked_sub(self.columns.n_failed);
        let used = self.columns.quantile_columns_used();
        if self.windows.len() != QUANTILES.len() || n_ok.is_none() {
            return Err(format!(
                "a segment summary with {} order-statistic windows (expected {}) or more failed variants than variants",
                self.windows.len(),
                QUANTILES.len()
            ));
        }
        for (w, (c, _)) in self.windows.iter().zip(QUANTILES) {
            w.check()?;
            let expected = if c < used { n_ok.unwrap_or(0) } else { 0 };
            if w.n != expected {
                return Err(format!(
                    "an order-statistic window of {} values on a segment of {expected} successful variants",
                    w.n
                ));
            }
        }
        Ok(())
    }
}

/// `f64::min`/`max` by total order (as sorting with `total_cmp` picks the ends).
trait TotalExtremes {
    fn min_by_total(self, other: f64) -> f64;
    fn max_by_total(self, other: f64) -> f64;
}

impl TotalExtremes for f64 {
    fn min_by_total(self, other: f64) -> f64 {
        if other.total_cmp(&self).is_lt() {
            other
        } else {
            self
        }
    }

    fn max_by_total(self, other: f64) -> f64 {
        if other.total_cmp(&self).is_gt() {
            other
        } else {
            self
        }
    }
}

/// Per-segment statistics over all outcomes; `rules` holds each
/// segment's force window and surface band, one per segment.
pub fn segment_statistics(outcomes: &[VariantOutcome], rules: &[SegmentRule]) -> Vec<SegmentStats> {
    (0..rules.len())
        .map(|j| {
            let successful = || {
                outcomes
                    .iter()
                    .filter(|o| o.failure.is_none())
                    .filter_map(|o| o.segments.get(j))
            };
            let mut columns = SegmentColumns::new(rules[j].window, QUANTILE_BUDGET).with_band(rules[j].band);
            for o in outcomes {
                columns.push(if o.failure.is_some() { None } else { o.segments.get(j) });
            }
            columns
                .statistics(&mut |visit| {
                    successful().for_each(&mut *visit);
                    Ok(())
                })
                .expect("the outcomes in memory are the same on every pass")
        })
        .collect()
}

/// The part's statistics over all outcomes, one rule per segment.
pub fn part_statistics(outcomes: &[VariantOutcome], rules: &[SegmentRule]) -> PartStats {
    PartColumns::of_variants(
        rules.to_vec(),
        outcomes
            .iter()
            .map(|o| o.failure.is_none().then_some(o.segments.as_slice())),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::SegmentMetrics;

    /// Moments combined from uneven parts (one of them empty) equal those
    /// of every value pushed at once, and the two-pass mean and sample sd
    /// of the values: 1, 2, …, 1000 shifted by 1e6 (where a naive sum of
    /// squares loses digits) have mean 1e6 + 500.5 and sd √(1000·1001/12).
    #[test]
    fn combined_moments_are_those_of_all_values() {
        let values: Vec<f64> = (1..=1000).map(|i| 1e6 + i as f64).collect();
        let of = |xs: &[f64]| {
            let mut m = Moments::default();
            xs.iter().for_each(|&x| m.push(x));
            m
        };
        let all = of(&values);
        for cuts in [[0, 0, 1000], [1, 500, 999], [300, 300, 1000]] {
            let parts = [
                &values[..cuts[0]],
                &values[cuts[0]..cuts[1]],
                &values[cuts[1]..cuts[2]],
                &values[cuts[2]..],
            ];
            let combined = parts.iter().fold(Moments::default(), |m, p| m.combine(of(p)));
            assert_eq!(combined.n, 1000);
            let (mean, sd) = combined.mean_sd();
            assert!((mean.unwrap() - (1e6 + 500.5)).abs() < 1e-9, "{cuts:?}: {mean:?}");
            let exact_sd = (1000.0f64 * 1001.0 / 12.0).sqrt();
            assert!((sd.unwrap() - exact_sd).abs() < 1e-9 * exact_sd, "{cuts:?}: {sd:?}");
            assert!((combined.m2 - all.m2).abs() < 1e-12 * all.m2, "{cuts:?}");
        }
    }

    /// A row whose quantile columns are `x`, `10 + x` and `20 + x`, whose
    /// removal is `x` (`None`: no Preston coefficient) and which keeps
    /// contact.
    fn row(x: f64, removal: Option<f64>) -> SegmentMetrics {
        SegmentMetrics {
            longest_loss: x,
            fn_min: 10.0 + x,
            fn_max: 20.0 + x,
            removal,
            ..SegmentMetrics::default()
        }
    }

    /// The statistics of rows `x = 0, 1, …, n − 1` by hand: the linear
    /// quantile at p of consecutive integers is (n − 1)·p above the first,
    /// the extremes are the first and last rows, and their mean and sample
    /// variance are (n − 1)/2 and n(n + 1)/12. Within the budget the
    /// quantile columns are held and the batch files never read again; one
    /// value past it they are, and every statistic is the same.
    #[test]
    fn consecutive_rows_give_the_statistics_by_hand_within_and_past_the_budget() {
        for (n, budget, reread) in [(5, 5, false), (5, 64, false), (6, 5, true), (6, 0, true)] {
            let rows: Vec<SegmentMetrics> = (0..n).map(|i| row(i as f64, Some(i as f64))).collect();
            let mut columns = SegmentColumns::new(ForceWindow::default(), budget);
            for r in &rows {
                columns.push(Some(r));
            }
            let mut passes = 0;
            let stats = columns
                .statistics(&mut |visit| {
                    passes += 1;
                    rows.iter().for_each(&mut *visit);
                    Ok(())
                })
                .expect("statistics");
            let case = format!("{n} rows, budget {budget}");
            assert_eq!(passes > 0, reread, "{case}: {passes} passes");
            let last = (n - 1) as f64;
            let quantiles = [
                (stats.longest_loss_p95, 0.0, 0.95),
                (stats.fn_min_p01, 10.0, 0.01),
                (stats.fn_min_p05, 10.0, 0.05),
                (stats.fn_min_p50, 10.0, 0.50),
                (stats.fn_max_p50, 20.0, 0.50),
                (stats.fn_max_p95, 20.0, 0.95),
                (stats.fn_max_p99, 20.0, 0.99),
            ];
            for (k, (got, first, p)) in quantiles.into_iter().enumerate() {
                let want = first + last * p;
                assert!(
                    got.is_some_and(|q| (q - want).abs() < 1e-12),
                    "{case}: quantile {k}: {got:?}, want {want}"
                );
            }
            assert_eq!((stats.fn_min, stats.fn_max), (Some(10.0), Some(20.0 + last)), "{case}");
            let sd = (n as f64 * (n + 1) as f64 / 12.0).sqrt();
            assert_eq!(stats.removal_mean, Some(last / 2.0), "{case}");
            assert!(
                stats.removal_sd.is_some_and(|s| (s - sd).abs() < 1e-12),
                "{case}: {:?}",
                stats.removal_sd
            );
        }
    }

    /// One row without a removal (no Preston coefficient) leaves the
    /// segment's removal statistics empty; no rows at all leave every
    /// statistic empty but the counts.
    #[test]
    fn removal_needs_every_row_and_no_rows_give_no_statistics() {
        let mut columns = SegmentColumns::new(ForceWindow::default(), 8);
        columns.push(Some(&row(1.0, Some(1.0))));
        columns.push(Some(&row(2.0, None)));
        let stats = columns
            .statistics(&mut |_| unreachable!("within the budget"))
            .expect("statistics");
        assert_eq!((stats.removal_mean, stats.removal_sd), (None, None));
        assert_eq!(stats.fn_min_p50, Some(11.5));
        let mut failed = SegmentColumns::new(ForceWindow::default(), 8);
        failed.push(None);
        let stats = failed.statistics(&mut |_| unreachable!("no rows")).expect("statistics");
        assert_eq!((stats.n_variants, stats.n_failed), (1, 1));
        assert_eq!(
            (stats.p_loss, stats.fn_min, stats.fn_min_p50, stats.removal_mean),
            (None, None, None, None)
        );
    }
}
