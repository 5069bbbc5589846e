//! Input sensitivity: per segment, the Spearman rank correlation of every
//! sampled input with `lost`, `loss_time`, `fn_min` and `fn_max`, with a
//! two-sided significance test at 5 % (t-test of the rank correlation,
//! n − 2 degrees of freedom), and the first-order variance-based (Sobol')
//! index of each input from the same samples (docs/model.md §10). Failed
//! variants are left out; a run (or shard) of more than
//! [`SENSITIVITY_VARIANTS`] variants estimates them from its first ones.

use statrs::distribution::{ContinuousCDF, StudentsT};
use std::collections::HashMap;

/// The variants a run's (or shard's) sensitivity is estimated from by
/// default: its first 1 048 576. The estimates' sampling error is then
/// about 1/√n ≈ 0.001 on ρ, far below what sets an input's importance,
/// and what the sensitivity holds (10 bytes per input and variant) stays
/// bounded for runs of 10⁸ variants. The statistics of `segments.parquet`
/// and `part.parquet` are over every variant.
pub const SENSITIVITY_VARIANTS: usize = 1 << 20;

/// Mid-ranks (ties share the mean of their ranks), from 1.
pub fn ranks(values: &[f64]) -> Vec<f64> {
    if let Some(ranks) = indicator_ranks(values) {
        return ranks;
    }
    // (order key, index) pairs sort faster than indices compared through
    // the values; the total order's key puts -0 just before +0, so equal
    // values (by `==`) stay adjacent and the mid-ranks are those of a sort
    // by `total_cmp`.
    let mut order: Vec<(u64, u32)> = values
        .iter()
        .enumerate()
        .map(|(i, v)| (super::order::key(*v), i as u32))
        .collect();
    order.sort_unstable();
    let mut ranks = vec![0.0; values.len()];
    let mut i = 0;
    while i < order.len() {
        let first = values[order[i].1 as usize];
        let mut j = i;
        while j + 1 < order.len() && values[order[j + 1].1 as usize] == first {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &(_, k) in &order[i..=j] {
            ranks[k as usize] = rank;
        }
        i = j + 1;
    }
    ranks
}

/// The mid-ranks of a column of only 0 and 1 (an indicator such as `lost`)
/// by counting: the zeros share the mean of ranks 1 ..= n₀, the ones that
/// of n₀ + 1 ..= n. `None` for any other column.
fn indicator_ranks(values: &[f64]) -> Option<Vec<f64>> {
    let (zero, one) = (0f64.to_bits(), 1f64.to_bits());
    let mut ones = 0usize;
    for v in values {
        match v.to_bits() {
            b if b == one => ones += 1,
            b if b == zero => {}
            _ => return None,
        }
    }
    let n = values.len();
    let zeros = n - ones;
    // As the sort's ties give them: (first + last index) / 2 + 1.
    let zero_rank = zeros.saturating_sub(1) as f64 / 2.0 + 1.0;
    let one_rank = (zeros + n.saturating_sub(1)) as f64 / 2.0 + 1.0;
    Some(
        values
            .iter()
            .map(|v| if v.to_bits() == one { one_rank } else { zero_rank })
            .collect(),
    )
}

/// Pearson correlation of two rank vectors: Spearman's ρ. `None` when either
/// is constant or there are fewer than 3 values.
pub fn correlation(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.len() < 3 || b.len() != a.len() {
        return None;
    }
    Centred::of(a).correlation(&Centred::of(b))
}

/// A column with its mean and sum of squared deviations, kept to correlate
/// it with many others: each pair then costs one pass.
#[derive(Clone, Debug)]
struct Centred<'a> {
    values: &'a [f64],
    mean: f64,
    squares: f64,
}

impl<'a> Centred<'a> {
    fn of(values: &'a [f64]) -> Self {
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let squares = values.iter().map(|x| (x - mean) * (x - mean)).fold(0.0, |s, d| s + d);
        Centred { values, mean, squares }
    }

    /// Pearson's correlation with `other` (same length, at least 3 values).
    fn correlation(&self, other: &Centred<'_>) -> Option<f64> {
        let (ma, mb) = (self.mean, other.mean);
        let products = self
            .values
            .iter()
            .zip(other.values)
            .map(|(x, y)| (x - ma) * (y - mb))
            .fold(0.0, |s, d| s + d);
        (self.squares > 0.0 && other.squares > 0.0)
            .then(|| (products / (self.squares * other.squares).sqrt()).clamp(-1.0, 1.0))
    }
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
    if input_ranks.len() != y.len() {
        return None;
    }
    Cells::of(input_ranks).first_order_index(y)
}

/// Each value's cell of the first-order estimate (its jackknife group and
/// its bin over the input's ranks), found once per input and reused for
/// every outcome and segment.
#[derive(Clone, Debug)]
pub(crate) struct Cells {
    bins: usize,
    cell: Vec<u16>,
}

impl Cells {
    pub(crate) fn of(input_ranks: &[f64]) -> Cells {
        let n = input_ranks.len();
        let bins = bin_count(n);
        let cell = input_ranks
            .iter()
            .enumerate()
            .map(|(i, &r)| {
                let bin = (((r - 1.0) * bins as f64 / n as f64) as usize).min(bins - 1);
                ((i % JACKKNIFE_GROUPS) * bins + bin) as u16
            })
            .collect();
        Cells { bins, cell }
    }

    /// [`first_order_index`] of outcome `y` (one value per cell entry).
    pub(crate) fn first_order_index(&self, y: &[f64]) -> Option<FirstOrder> {
        self.first_order_index_about(y, y.iter().sum::<f64>() / y.len() as f64)
    }

    /// [`Self::first_order_index`] of `y` whose mean is `mean`.
    fn first_order_index_about(&self, y: &[f64], mean: f64) -> Option<FirstOrder> {
        let (n, bins) = (y.len(), self.bins);
        if n < MIN_FIRST_ORDER_VALUES || self.cell.len() != n {
            return None;
        }
        // Sums per group and bin; the full sample's per bin.
        let mut cells = vec![Sums::default(); JACKKNIFE_GROUPS * bins];
        for (&c, &v) in self.cell.iter().zip(y) {
            cells[c as usize].add(v - mean);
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
}

/// A sampled input ready for the sensitivity: its name, its ranks over the
/// variants that did not fail and their first-order cells.
#[derive(Clone, Debug)]
pub(crate) struct RankedInput {
    pub name: String,
    ranks: Vec<f64>,
    cells: Cells,
}

impl RankedInput {
    pub(crate) fn new(name: String, values: &[f64]) -> RankedInput {
        let ranks = ranks(values);
        let cells = Cells::of(&ranks);
        RankedInput { name, ranks, cells }
    }
}

/// Correlations and first-order indices of every input (already ranked)
/// with each outcome column of one segment (`None`: of the part); the rows
/// outcome by outcome, each in the inputs' order.
pub(crate) fn segment_sensitivity(
    segment: Option<usize>,
    inputs: &[RankedInput],
    outcomes: &[(&'static str, Vec<f64>)],
) -> Vec<Sensitivity> {
    use rayon::prelude::*;
    let ranked: Vec<Vec<f64>> = outcomes.par_iter().map(|(_, values)| ranks(values)).collect();
    let centred: Vec<Centred<'_>> = ranked.iter().map(|r| Centred::of(r)).collect();
    let means: Vec<f64> = outcomes
        .iter()
        .map(|(_, y)| y.iter().sum::<f64>() / y.len() as f64)
        .collect();
    // Inputs in parallel, every outcome of each; collect keeps their order.
    let per_input: Vec<Vec<Sensitivity>> = inputs
        .par_iter()
        .map(|input| {
            let input_ranks = Centred::of(&input.ranks);
            outcomes
                .iter()
                .zip(&centred)
                .zip(&means)
                .map(|(((outcome, values), ranked), &mean)| {
                    let n = values.len();
                    let rho = (n >= 3 && input.ranks.len() == n)
                        .then(|| input_ranks.correlation(ranked))
                        .flatten();
                    let p = rho.map(|r| p_value(r, n));
                    Sensitivity {
                        segment,
                        input: input.name.clone(),
                        outcome: outcome.to_string(),
                        rho,
                        p_value: p,
                        significant: p.is_some_and(|p| p < 0.05),
                        n: n as u64,
                        first_order: input.cells.first_order_index_about(values, mean),
                    }
                })
                .collect()
        })
        .collect();
    (0..outcomes.len())
        .flat_map(|k| per_input.iter().map(move |rows| rows[k].clone()))
        .collect()
}

/// Sensitivity rows grouped by (segment, outcome), each group in the rows'
/// order: built in one pass, so that looking up every segment's drivers
/// (the run's text, the report) is linear in the rows, not quadratic (a
/// study of 1000 segments and 1000 inputs has millions of rows).
pub(crate) struct Groups<'a> {
    /// By outcome, then segment.
    groups: HashMap<&'a str, HashMap<Option<usize>, Vec<&'a Sensitivity>>>,
}

impl<'a> Groups<'a> {
    pub(crate) fn of(rows: &'a [Sensitivity]) -> Self {
        let mut groups: HashMap<&'a str, HashMap<Option<usize>, Vec<&'a Sensitivity>>> = HashMap::new();
        for r in rows {
            groups
                .entry(r.outcome.as_str())
                .or_default()
                .entry(r.segment)
                .or_default()
                .push(r);
        }
        Groups { groups }
    }

    /// The rows of `segment` (`None`: the part) and `outcome`, in order.
    fn rows(&self, segment: Option<usize>, outcome: &str) -> &[&'a Sensitivity] {
        self.groups
            .get(outcome)
            .and_then(|by_segment| by_segment.get(&segment))
            .map_or(&[], Vec::as_slice)
    }
}

/// The rows of `segment` and `outcome` with a correlation, strongest |ρ|
/// first (the first of equals kept first); only significant ones if asked.
pub(crate) fn strongest<'a>(
    groups: &Groups<'a>,
    segment: Option<usize>,
    outcome: &str,
    significant_only: bool,
) -> Vec<&'a Sensitivity> {
    let mut out: Vec<&Sensitivity> = groups
        .rows(segment, outcome)
        .iter()
        .copied()
        .filter(|r| r.rho.is_some())
        .filter(|r| r.significant || !significant_only)
        .collect();
    out.sort_by(|a, b| b.rho.unwrap_or(0.0).abs().total_cmp(&a.rho.unwrap_or(0.0).abs()));
    out
}

/// The input with the largest significant |ρ| with `outcome` on `segment`.
pub(crate) fn top_driver<'a>(groups: &Groups<'a>, outcome: &str, segment: usize) -> Option<&'a Sensitivity> {
    strongest(groups, Some(segment), outcome, true).into_iter().next()
}

/// The rows of `segment` (`None`: the part) and `outcome` with a
/// first-order index, largest first: the Pareto of contributions.
pub(crate) fn largest_contributions<'a>(
    groups: &Groups<'a>,
    segment: Option<usize>,
    outcome: &str,
) -> Vec<&'a Sensitivity> {
    let mut out: Vec<&Sensitivity> = groups
        .rows(segment, outcome)
        .iter()
        .copied()
        .filter(|r| r.first_order.is_some())
        .collect();
    let index = |r: &Sensitivity| r.first_order.map_or(0.0, |f| f.index);
    out.sort_by(|a, b| index(b).total_cmp(&index(a)));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A row of segment `segment` and outcome `outcome`; `index` its
    /// first-order index (interval ± 0.01).
    fn row(
        input: &str,
        segment: Option<usize>,
        outcome: &str,
        rho: Option<f64>,
        significant: bool,
        index: Option<f64>,
    ) -> Sensitivity {
        Sensitivity {
            segment,
            input: input.to_string(),
            outcome: outcome.to_string(),
            rho,
            p_value: rho.map(|_| if significant { 0.01 } else { 0.5 }),
            significant,
            n: 1000,
            first_order: index.map(|index| FirstOrder {
                index,
                lo: index - 0.01,
                hi: index + 0.01,
            }),
        }
    }

    fn rows() -> Vec<Sensitivity> {
        vec![
            row("a", Some(1), "lost", Some(0.3), true, Some(0.05)),
            row("b", Some(1), "lost", Some(-0.7), true, Some(0.40)),
            row("c", Some(1), "lost", Some(0.9), false, None),
            row("other segment", Some(2), "lost", Some(0.95), true, Some(0.9)),
            row("other outcome", Some(1), "fn_min", Some(0.99), true, Some(0.8)),
            row("no rho", Some(1), "lost", None, false, Some(0.6)),
            row("g", Some(1), "lost", Some(-0.3), true, Some(0.05)),
            row("part", None, "lost", Some(0.5), true, Some(0.2)),
        ]
    }

    fn inputs(rows: Vec<&Sensitivity>) -> Vec<&str> {
        rows.into_iter().map(|r| r.input.as_str()).collect()
    }

    /// Strongest |ρ| first, equal |ρ| in their order, only the segment's and
    /// outcome's rows with a correlation; only significant ones if asked.
    #[test]
    fn strongest_orders_by_absolute_correlation_within_one_segment_and_outcome() {
        let rows = rows();
        let rows = Groups::of(&rows);
        assert_eq!(inputs(strongest(&rows, Some(1), "lost", false)), ["c", "b", "a", "g"]);
        assert_eq!(inputs(strongest(&rows, Some(1), "lost", true)), ["b", "a", "g"]);
        assert_eq!(inputs(strongest(&rows, None, "lost", false)), ["part"]);
        assert_eq!(inputs(strongest(&rows, Some(3), "lost", false)), Vec::<&str>::new());
        assert_eq!(top_driver(&rows, "lost", 1).map(|r| r.input.as_str()), Some("b"));
        assert_eq!(
            top_driver(&rows, "fn_min", 1).map(|r| r.input.as_str()),
            Some("other outcome")
        );
        assert_eq!(top_driver(&rows, "fn_min", 2), None);
    }

    /// Largest first-order index first, equals in their order, rows without
    /// an index left out, whether or not they have a correlation.
    #[test]
    fn largest_contributions_orders_by_first_order_index() {
        let rows = rows();
        let rows = Groups::of(&rows);
        assert_eq!(
            inputs(largest_contributions(&rows, Some(1), "lost")),
            ["no rho", "b", "a", "g"]
        );
        assert_eq!(inputs(largest_contributions(&rows, None, "lost")), ["part"]);
        assert_eq!(
            inputs(largest_contributions(&rows, Some(2), "fn_min")),
            Vec::<&str>::new()
        );
    }
}
