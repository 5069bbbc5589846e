//! Input sensitivity: per segment, the Spearman rank correlation of every
//! sampled input with `lost`, `loss_time` and `fn_min`, with a two-sided
//! significance test at 5 % (t-test of the rank correlation, n − 2 degrees
//! of freedom). Failed variants are left out.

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

/// One correlation of one input with one outcome on one segment.
#[derive(Clone, Debug, PartialEq)]
pub struct Sensitivity {
    pub segment: usize,
    pub input: String,
    pub outcome: String,
    pub rho: Option<f64>,
    pub p_value: Option<f64>,
    pub significant: bool,
    pub n: u64,
}

/// Correlations of every input (already ranked) with each outcome column of
/// one segment.
pub(crate) fn segment_sensitivity(
    segment: usize,
    inputs: &[(String, Vec<f64>)],
    outcomes: &[(&'static str, Vec<f64>)],
) -> Vec<Sensitivity> {
    let mut out = Vec::new();
    for (outcome, values) in outcomes {
        let ranked = ranks(values);
        for (name, input_ranks) in inputs {
            let rho = correlation(input_ranks, &ranked);
            let p = rho.map(|r| p_value(r, values.len()));
            out.push(Sensitivity {
                segment,
                input: name.clone(),
                outcome: outcome.to_string(),
                rho,
                p_value: p,
                significant: p.is_some_and(|p| p < 0.05),
                n: values.len() as u64,
            });
        }
    }
    out
}

/// The rows of `segment` and `outcome` with a correlation, strongest |ρ|
/// first (the first of equals kept first); only significant ones if asked.
pub(crate) fn strongest<'a>(
    rows: &'a [Sensitivity],
    segment: usize,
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
    strongest(rows, segment, outcome, true).into_iter().next()
}
