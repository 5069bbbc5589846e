//! Input sensitivity: per segment, the Spearman rank correlation of every
//! sampled input with `lost`, `loss_time`, `fn_min` and `fn_max`, with a
//! two-sided significance test at 5 % (t-test of the rank correlation,
//! n − 2 degrees of freedom), and the first-order variance-based (Sobol')
//! index of each input from the same samples (docs/model.md §10). Failed
//! variants are left out.

use statrs::distribution::{ContinuousCDF, StudentsT};

/// Mid-ranks (ties share the mean of their ranks), from 1.
pub fn ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut ranks = vec![0.0; values.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && values[order[j + 1]] == values[order[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            ranks[k] = rank;
        }
        i = j + 1;
    }
    ranks
}

/// Pearson correlation of two rank vectors: Spearman's ρ. `None` when either
/// is constant or there are fewer than 3 values.
pub fn correlation(a: &[f64], b: &[f64]) -> Option<f64> {
    let n = a.len();
    if n < 3 || b.len() != n {
        return None;
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / n as f64;
    let (ma, mb) = (mean(a), mean(b));
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    (saa > 0.0 && sbb > 0.0).then(|| (sab / (saa * sbb).sqrt()).clamp(-1.0, 1.0))
}

/// Two-sided p-value of a rank correlation `rho` over `n` values.
pub fn p_value(rho: f64, n: usize) -> f64 {
    if n < 3 {
        return 1.0;
    }
    if rho.abs() >= 1.0 {
        return 0.0;
    }
    let dof = (n - 2) as f64;
    let t = rho * (dof / (1.0 - rho * rho)).sqrt();
    match StudentsT::new(0.0, 1.0, dof) {
        Ok(dist) => 2.0 * (1.0 - dist.cdf(t.abs())),
        Err(_) => 1.0,
    }
}

/// One input's effect on one outcome of one segment (or of the part).
#[derive(Clone, Debug, PartialEq)]
pub struct Sensitivity {
    /// The segment; `None` for the part.
    pub segment: Option<usize>,
    pub input: String,
    pub outcome: String,
    pub rho: Option<f64>,
    pub p_value: Option<f64>,
    pub significant: bool,
    pub n: u64,
    /// The first-order index with its 95 % interval (`None` below
    /// [`MIN_FIRST_ORDER_VALUES`] values or for a constant outcome).
    pub first_order: Option<FirstOrder>,
}

/// The fewest values a first-order index is estimated from.
pub const MIN_FIRST_ORDER_VALUES: usize = 100;
/// Groups of the delete-a-group jackknife behind the interval.
const JACKKNIFE_GROUPS: usize = 20;

/// A first-order index estimate: the share of the outcome's variance that
/// the input explains alone, with its 95 % interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FirstOrder {
    pub index: f64,
    pub lo: f64,
    pub hi: f64,
}

/// Equal-count bins over the input's ranks: √n, at most 200.
fn bin_count(n: usize) -> usize {
    ((n as f64).sqrt().ceil() as usize).clamp(2, 200)
}

/// Sums of one bin (and group): count, Σ y, Σ y² of the centred outcome.
#[derive(Clone, Copy, Default)]
struct Sums {
    n: f64,
    s: f64,
    q: f64,
}

impl Sums {
    fn add(&mut self, y: f64) {
        self.n += 1.0;
        self.s += y;
        self.q += y * y;
    }

    fn minus(self, o: Sums) -> Sums {
        Sums {
            n: self.n - o.n,
            s: self.s - o.s,
            q: self.q - o.q,
        }
    }
}

/// The bias-corrected correlation ratio over bins (ANOVA's ω²):
/// (SSB − (M − 1)·MSW) / (SST + MSW), M the occupied bins.
fn omega_squared(bins: &[Sums]) -> Option<f64> {
    let (mut n, mut s, mut q, mut between, mut m) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for b in bins.iter().filter(|b| b.n > 0.0) {
        n += b.n;
        s += b.s;
        q += b.q;
        between += b.s * b.s / b.n;
        m += 1.0;
    }
    let sst = q - s * s / n;
    let ssb = between - s * s / n;
    // A constant outcome (up to rounding: the sums are of values centred on
    // the whole sample's mean, not this subsample's) has no variance to share.
    if sst.is_nan() || sst <= 1e-9 * q || n <= m {
        return None;
    }
    let msw = (sst - ssb).max(0.0) / (n - m);
    Some((ssb - (m - 1.0) * msw) / (sst + msw))
}

/// The first-order index of an input (given by its ranks, from 1, as
/// [`ranks`] gives them) on outcome `y`, from the same samples: the
/// correlation ratio of `y` over √n equal-count bins of the input with
/// ANOVA's bias correction, and a 95 % interval from a delete-a-group
/// jackknife over 20 groups (value `i` in group `i mod 20`).
pub fn first_order_index(input_ranks: &[f64], y: &[f64]) -> Option<FirstOrder> {
    let n = y.len();
    if n < MIN_FIRST_ORDER_VALUES || input_ranks.len() != n {
        return None;
    }
    let bins = bin_count(n);
    let mean = y.iter().sum::<f64>() / n as f64;
    // Sums per group and bin; the full sample's per bin.
    let mut cells = vec![Sums::default(); JACKKNIFE_GROUPS * bins];
    for (i, (&r, &v)) in input_ranks.iter().zip(y).enumerate() {
        let bin = (((r - 1.0) * bins as f64 / n as f64) as usize).min(bins - 1);
        cells[(i % JACKKNIFE_GROUPS) * bins + bin].add(v - mean);
    }
    let mut total = vec![Sums::default(); bins];
    for group in cells.chunks(bins) {
        for (t, c) in total.iter_mut().zip(group) {
            *t = Sums {
                n: t.n + c.n,
                s: t.s + c.s,
                q: t.q + c.q,
            };
        }
    }
    let index = omega_squared(&total)?;
    let leave_out: Vec<f64> = cells
        .chunks(bins)
        .map(|group| {
            let rest: Vec<Sums> = total.iter().zip(group).map(|(t, g)| t.minus(*g)).collect();
            omega_squared(&rest)
        })
        .collect::<Option<_>>()?;
    let k = JACKKNIFE_GROUPS as f64;
    let centre = leave_out.iter().sum::<f64>() / k;
    let variance = (k - 1.0) / k * leave_out.iter().map(|x| (x - centre).powi(2)).sum::<f64>();
    let half = super::Z95 * variance.sqrt();
    Some(FirstOrder {
        index,
        lo: index - half,
        hi: index + half,
    })
}

/// Correlations and first-order indices of every input (already ranked)
/// with each outcome column of one segment (`None`: of the part).
pub(crate) fn segment_sensitivity(
    segment: Option<usize>,
    inputs: &[(String, Vec<f64>)],
    outcomes: &[(&'static str, Vec<f64>)],
) -> Vec<Sensitivity> {
    let mut out = Vec::new();
    use rayon::prelude::*;
    for (outcome, values) in outcomes {
        let ranked = ranks(values);
        // Inputs in parallel; collect keeps their order.
        let rows: Vec<Sensitivity> = inputs
            .par_iter()
            .map(|(name, input_ranks)| {
                let rho = correlation(input_ranks, &ranked);
                let p = rho.map(|r| p_value(r, values.len()));
                Sensitivity {
                    segment,
                    input: name.clone(),
                    outcome: outcome.to_string(),
                    rho,
                    p_value: p,
                    significant: p.is_some_and(|p| p < 0.05),
                    n: values.len() as u64,
                    first_order: first_order_index(input_ranks, values),
                }
            })
            .collect();
        out.extend(rows);
    }
    out
}

/// The rows of `segment` and `outcome` with a correlation, strongest |ρ|
/// first (the first of equals kept first); only significant ones if asked.
pub(crate) fn strongest<'a>(
    rows: &'a [Sensitivity],
    segment: Option<usize>,
    outcome: &str,
    significant_only: bool,
) -> Vec<&'a Sensitivity> {
    let mut out: Vec<&Sensitivity> = rows
        .iter()
        .filter(|r| r.segment == segment && r.outcome == outcome && r.rho.is_some())
        .filter(|r| r.significant || !significant_only)
        .collect();
    out.sort_by(|a, b| b.rho.unwrap_or(0.0).abs().total_cmp(&a.rho.unwrap_or(0.0).abs()));
    out
}

/// The input with the largest significant |ρ| with `outcome` on `segment`.
pub(crate) fn top_driver<'a>(rows: &'a [Sensitivity], outcome: &str, segment: usize) -> Option<&'a Sensitivity> {
    strongest(rows, Some(segment), outcome, true).into_iter().next()
}

/// The rows of `segment` (`None`: the part) and `outcome` with a
/// first-order index, largest first: the Pareto of contributions.
pub(crate) fn largest_contributions<'a>(
    rows: &'a [Sensitivity],
    segment: Option<usize>,
    outcome: &str,
) -> Vec<&'a Sensitivity> {
    let mut out: Vec<&Sensitivity> = rows
        .iter()
        .filter(|r| r.segment == segment && r.outcome == outcome && r.first_order.is_some())
        .collect();
    let index = |r: &Sensitivity| r.first_order.map_or(0.0, |f| f.index);
    out.sort_by(|a, b| index(b).total_cmp(&index(a)));
    out
}
