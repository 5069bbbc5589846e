//! The finished surface along the path (docs/model.md §16): the statistics
//! of one station's error across variants, exact (every value held).

use serde::{Deserialize, Serialize};

use super::windows::{merged_quantile, window_ranks, RankWindow, WindowBuilder};
use super::{order, quantile_at, quantile_ranks, share, Moments, SurfaceBand};

/// One station's finished-surface error across the variants that did not
/// fail, m; shares of variants out of the band with Wilson 95 % intervals
/// (`None` where the station is not judged or no variant succeeded).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StationStats {
    pub n_variants: u64,
    pub n_failed: u64,
    pub error_p01: Option<f64>,
    pub error_p50: Option<f64>,
    pub error_p99: Option<f64>,
    pub error_mean: Option<f64>,
    pub error_sd: Option<f64>,
    pub band_min: Option<f64>,
    pub band_max: Option<f64>,
    /// Below the band: too much removed (undersize).
    pub p_below: Option<f64>,
    pub p_below_lo: Option<f64>,
    pub p_below_hi: Option<f64>,
    /// Above the band: too little removed (casting skin left, oversize).
    pub p_above: Option<f64>,
    pub p_above_lo: Option<f64>,
    pub p_above_hi: Option<f64>,
}

/// The statistics of one station from every variant's error there (NaN:
/// the variant failed), judged against `band` where the station is judged.
pub fn station_statistics(errors: &[f32], band: Option<SurfaceBand>) -> StationStats {
    // Every value held: one pass counts, one collects and selects the ranks.
    station_statistics_streamed(band, usize::MAX, &mut |visit| {
        errors.iter().for_each(|&e| visit(e));
        Ok(())
    })
    .expect("a pass over values in memory cannot fail")
}

/// A pass over one station's errors (NaN: a failed variant), the same
/// values each time, in any order.
pub type StationPass<'a> = &'a mut dyn FnMut(&mut dyn FnMut(f32)) -> Result<(), String>;

/// The statistics of one station from passes over its errors: counts and
/// moments in one pass, the quantiles exact by passes of
/// [`order::order_statistics`] holding at most about `budget` values (all
/// of them, in one collecting pass, when they fit).
pub fn station_statistics_streamed(
    band: Option<SurfaceBand>,
    budget: usize,
    pass: StationPass<'_>,
) -> Result<StationStats, String> {
    let counts = StationCounts::of(band, pass)?;
    let n_ok = counts.moments.n;
    let q = match n_ok {
        0 => [None; 3],
        n_ok => {
            let ranks: Vec<u64> = STATION_QUANTILES
                .iter()
                .flat_map(|&p| quantile_ranks(n_ok, p))
                .collect();
            let wanted = [ranks];
            let [at] = order::order_statistics::<1>(n_ok, &wanted, budget, &mut successful(&mut *pass))?;
            let ranks = &wanted[0];
            let mut k = 0;
            STATION_QUANTILES.map(|p| {
                let (lo, hi) = (at[k], at[k + 1]);
                let rank_lo = ranks[k];
                k += 2;
                quantile_at(n_ok, p, |r| if r == rank_lo { lo } else { hi })
            })
        }
    };
    Ok(counts.statistics(band, q))
}

/// The quantiles of a station's error in profile.parquet.
const STATION_QUANTILES: [f64; 3] = [0.01, 0.50, 0.99];

/// A pass over the successful variants' errors of `pass`, as f64.
fn successful<'a>(pass: StationPass<'a>) -> impl FnMut(&mut dyn FnMut([f64; 1])) -> Result<(), String> + 'a {
    move |visit| {
        pass(&mut |e| {
            if !e.is_nan() {
                visit([e as f64])
            }
        })
    }
}

/// One station's counts and moments (the moments' `n`: the variants that
/// did not fail).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
struct StationCounts {
    n: u64,
    moments: Moments,
    below: u64,
    above: u64,
}

impl StationCounts {
    fn of(band: Option<SurfaceBand>, pass: StationPass<'_>) -> Result<StationCounts, String> {
        let mut c = StationCounts::default();
        pass(&mut |e| {
            c.n += 1;
            if e.is_nan() {
                return;
            }
            let e = e as f64;
            c.moments.push(e);
            if let Some(b) = band {
                c.below += (e < b.min) as u64;
                c.above += (e > b.max) as u64;
            }
        })?;
        Ok(c)
    }

    fn combine(self, other: StationCounts) -> StationCounts {
        StationCounts {
            n: self.n + other.n,
            moments: self.moments.combine(other.moments),
            below: self.below + other.below,
            above: self.above + other.above,
        }
    }

    /// The station's statistics, its quantiles `q` (of [`STATION_QUANTILES`]) given.
    fn statistics(self, band: Option<SurfaceBand>, q: [Option<f64>; 3]) -> StationStats {
        let n_ok = self.moments.n;
        let (error_mean, error_sd) = self.moments.mean_sd();
        let below = band.map(|_| share(self.below, n_ok));
        let above = band.map(|_| share(self.above, n_ok));
        StationStats {
            n_variants: self.n,
            n_failed: self.n - n_ok,
            error_p01: q[0],
            error_p50: q[1],
            error_p99: q[2],
            error_mean,
            error_sd,
            band_min: band.map(|b| b.min),
            band_max: band.map(|b| b.max),
            p_below: below.and_then(|s| s.0),
            p_below_lo: below.and_then(|s| s.1),
            p_below_hi: below.and_then(|s| s.2),
            p_above: above.and_then(|s| s.0),
            p_above_lo: above.and_then(|s| s.1),
            p_above_hi: above.and_then(|s| s.2),
        }
    }
}

/// What a shard keeps of one station for a merge without its errors: the
/// counts and moments, and a window around each quantile's ranks
/// ([`super::windows`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct StationSummary {
    counts: StationCounts,
    windows: Vec<RankWindow>,
}

impl StationSummary {
    /// One station's summary from passes over its errors (`budget` as in
    /// [`station_statistics_streamed`]).
    pub(crate) fn streamed(
        band: Option<SurfaceBand>,
        budget: usize,
        pass: StationPass<'_>,
    ) -> Result<StationSummary, String> {
        let counts = StationCounts::of(band, pass)?;
        let n_ok = counts.moments.n;
        if n_ok == 0 {
            let windows = vec![RankWindow::default(); STATION_QUANTILES.len()];
            return Ok(StationSummary { counts, windows });
        }
        let ends = [STATION_QUANTILES.iter().flat_map(|&p| window_ranks(n_ok, p)).collect()];
        let [at] = order::order_statistics::<1>(n_ok, &ends, budget, &mut successful(&mut *pass))?;
        let mut builders: Vec<WindowBuilder> = at.chunks(2).map(|e| WindowBuilder::new(e[0], e[1])).collect();
        successful(pass)(&mut |[e]| builders.iter_mut().for_each(|b| b.visit(e)))?;
        let windows = builders.into_iter().map(|b| b.finish(n_ok)).collect();
        Ok(StationSummary { counts, windows })
    }

    /// One well-formed window per quantile, each of the station's successful errors.
    pub(crate) fn check(&self) -> Result<(), String> {
        let n_ok = self.counts.moments.n;
        if self.windows.len() != STATION_QUANTILES.len() || self.counts.n < n_ok {
            return Err("a station summary of another layout".into());
        }
        for w in &self.windows {
            w.check()?;
            if w.n != n_ok {
                return Err(format!("a station window of {} values for {n_ok} errors", w.n));
            }
        }
        Ok(())
    }

    /// The station's statistics over the shards' variants together, as
    /// [`super::SegmentSummary::merged`]: exact but for the moments'
    /// rounding; an error where the windows do not reach a rank.
    pub(crate) fn merged(shards: &[&StationSummary], band: Option<SurfaceBand>) -> Result<StationStats, String> {
        for s in shards {
            s.check()?;
        }
        let counts = shards
            .iter()
            .fold(StationCounts::default(), |all, s| all.combine(s.counts));
        let n_ok = counts.moments.n;
        let mut q = [None; 3];
        if n_ok > 0 {
            for (i, &p) in STATION_QUANTILES.iter().enumerate() {
                let windows: Vec<&RankWindow> = shards.iter().map(|s| &s.windows[i]).collect();
                q[i] = merged_quantile(&windows, n_ok, p)?;
            }
        }
        Ok(counts.statistics(band, q))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::{wilson_interval, Z95};

    /// Errors 0, 1, …, 100 µm (and one failed variant): the linear
    /// quantiles of 101 consecutive values are 1, 50 and 99 µm, the mean
    /// 50 µm, the sd √(101·102/12) µm; with the band [9.5, 95.5] µm, 10 values
    /// are below it and 5 above, each with its Wilson interval.
    #[test]
    fn consecutive_errors_give_the_statistics_by_hand() {
        let mut errors: Vec<f32> = (0..=100).rev().map(|k| k as f32 * 1e-6).collect();
        errors.insert(40, f32::NAN);
        let band = SurfaceBand {
            min: 9.5e-6,
            max: 95.5e-6,
        };
        let s = station_statistics(&errors, Some(band));
        assert_eq!((s.n_variants, s.n_failed), (102, 1));
        let close = |a: Option<f64>, b: f64| (a.unwrap() - b).abs() < 1e-11;
        assert!(
            close(s.error_p01, 1e-6) && close(s.error_p50, 50e-6) && close(s.error_p99, 99e-6),
            "{s:?}"
        );
        assert!(close(s.error_mean, 50e-6));
        assert!(close(s.error_sd, (101.0f64 * 102.0 / 12.0).sqrt() * 1e-6));
        let wilson = |k| wilson_interval(k, 101, Z95).unwrap();
        assert_eq!(s.p_below, Some(10.0 / 101.0));
        assert_eq!((s.p_below_lo, s.p_below_hi), (Some(wilson(10).0), Some(wilson(10).1)));
        assert_eq!(s.p_above, Some(5.0 / 101.0));
        assert_eq!((s.p_above_lo, s.p_above_hi), (Some(wilson(5).0), Some(wilson(5).1)));
        let unjudged = station_statistics(&errors, None);
        assert_eq!((unjudged.p_below, unjudged.band_max), (None, None));
        assert_eq!(station_statistics(&[f32::NAN], Some(band)).error_p50, None);
    }

    /// The streamed statistics of a column past the budget equal those of
    /// the column held, for a budget far below the column's length.
    #[test]
    fn streamed_statistics_equal_the_held_ones() {
        let errors: Vec<f32> = (0..5000u64)
            .map(|i| match i % 97 {
                0 => f32::NAN,
                _ => (((i * 7919) % 1009) as f32 - 500.0) * 1e-6,
            })
            .collect();
        let band = Some(SurfaceBand {
            min: -400e-6,
            max: 450e-6,
        });
        let held = station_statistics(&errors, band);
        for budget in [16, 300, 1 << 20] {
            let mut passes = 0;
            let streamed = station_statistics_streamed(band, budget, &mut |visit| {
                passes += 1;
                errors.iter().for_each(|&e| visit(e));
                Ok(())
            })
            .unwrap();
            assert_eq!(streamed.error_p01, held.error_p01, "budget {budget}");
            assert_eq!(streamed.error_p50, held.error_p50, "budget {budget}");
            assert_eq!(streamed.error_p99, held.error_p99, "budget {budget}");
            assert_eq!(
                (streamed.n_variants, streamed.n_failed),
                (held.n_variants, held.n_failed)
            );
            assert_eq!((streamed.p_below, streamed.p_above), (held.p_below, held.p_above));
            assert!((streamed.error_mean.unwrap() - held.error_mean.unwrap()).abs() < 1e-15);
            assert!(
                budget > 5000 || passes > 2,
                "past the budget the column is read again: {passes}"
            );
        }
    }
}
