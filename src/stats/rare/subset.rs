//! Subset simulation (Au & Beck 2001; docs/model.md §15.2): the failure
//! probability as a product of conditional probabilities of nested events
//! {m ≤ b₁} ⊃ {m ≤ b₂} ⊃ … ⊃ {m < 0}, each level's thresholds placed so
//! that a share p₀ of its samples lies below, and the next level's samples
//! drawn by the modified Metropolis algorithm from the level's seeds.
//!
//! One run drives on the margin of one event (the part's scrap: the least
//! of its regions' margins); every event inside it (each segment's shares,
//! the part's) is estimated from the same levels as
//! P(A) = P(F_{L−1}) · (share of A in the last level), and an event outside
//! it (contact loss in an air move) from the first level, plain Monte Carlo.

use rand_chacha::ChaCha12Rng;

use super::{estimator_stream, standard_normal, Event, LimitStates, Margins, RareEstimate, Status};
use super::{zero_hit_bound, MIN_EFFECTIVE_HITS};
use crate::sampling::open_uniform;
use crate::stats::{wilson_interval, Z95};

/// How subset simulation spends its variants.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SubsetSettings {
    /// Samples per level (N).
    pub level_size: usize,
    /// The conditional probability of each level (p₀).
    pub p0: f64,
    /// Levels at most below the first (p₀^levels is the smallest share resolved).
    pub max_levels: usize,
    /// The modified Metropolis proposal's spread per coordinate.
    pub spread: f64,
    /// Variants in all at most: a level that would pass it is not run.
    pub budget: usize,
}

impl SubsetSettings {
    /// N = 1000 at p₀ = 0.1 (100 chains of 10), down to 1e-12.
    pub fn standard() -> SubsetSettings {
        SubsetSettings {
            level_size: 1000,
            p0: 0.1,
            max_levels: 12,
            spread: 1.0,
            budget: usize::MAX,
        }
    }

    /// For `variants` in all: N an eighth of them (at least 500), so that
    /// seven levels, down to about 1e-7, fit.
    pub fn for_budget(variants: u64) -> SubsetSettings {
        SubsetSettings {
            level_size: (variants as usize / 8).max(500),
            budget: variants as usize,
            ..SubsetSettings::standard()
        }
    }
}

/// One level's samples: chains of states, each state with its margins.
#[derive(Clone, Debug)]
struct Level {
    /// `chains[j][i]`: state i of chain j (state 0 the seed).
    chains: Vec<Vec<State>>,
}

#[derive(Clone, Debug)]
struct State {
    z: Vec<f64>,
    margins: Margins,
    /// The driving event's margin (infinite where the variant failed).
    m: f64,
}

/// What a subset simulation found.
#[derive(Clone, Debug, PartialEq)]
pub struct SubsetResult {
    pub estimates: Vec<RareEstimate>,
    /// Intermediate thresholds b₁, b₂, … of the driving margin.
    pub thresholds: Vec<f64>,
    /// Variants integrated in all.
    pub evaluations: u64,
    /// The least acceptance rate of a level's Metropolis moves.
    pub min_acceptance: f64,
    /// The least share of distinct seeds of a level.
    pub min_distinct_seeds: f64,
    /// The driving margin's failure region was reached within the levels.
    pub reached: bool,
}

fn state(z: Vec<f64>, margins: Margins, drive: &Event) -> State {
    let m = margins.as_ref().map_or(f64::INFINITY, |mg| drive.margin(mg));
    State { z, margins, m }
}

/// The autocorrelation factor γ of an indicator along `chains` (Au & Beck
/// 2001, eq. 29): γ = 2·Σ_{k=1}^{Ns−1} (1 − k/Ns)·ρ(k), with ρ(k) the
/// indicator's correlation at lag k estimated over all chains.
fn chain_correlation(indicator: &[Vec<bool>], p: f64) -> f64 {
    let nc = indicator.len();
    let ns = indicator.first().map_or(0, Vec::len);
    let n = (nc * ns) as f64;
    let r0 = p * (1.0 - p);
    if r0 <= 0.0 || ns < 2 {
        return 0.0;
    }
    let mut gamma = 0.0;
    for k in 1..ns {
        let pairs = n - (k * nc) as f64;
        let sum: f64 = indicator
            .iter()
            .map(|c| (0..ns - k).filter(|&i| c[i] && c[i + k]).count() as f64)
            .sum();
        let rk = sum / pairs - p * p;
        gamma += 2.0 * (1.0 - k as f64 / ns as f64) * rk / r0;
    }
    gamma.max(0.0)
}

impl Level {
    fn states(&self) -> impl Iterator<Item = &State> {
        self.chains.iter().flatten()
    }

    fn len(&self) -> usize {
        self.chains.iter().map(Vec::len).sum()
    }

    /// The share of states inside `inside`, and its squared coefficient of
    /// variation corrected for the chains' correlation (γ = 0 for level 0's
    /// independent samples, which are one state per chain).
    fn share(&self, inside: &dyn Fn(&State) -> bool) -> (f64, f64, u64) {
        let indicator: Vec<Vec<bool>> = self.chains.iter().map(|c| c.iter().map(inside).collect()).collect();
        let n = self.len() as f64;
        let hits = indicator.iter().flatten().filter(|&&b| b).count() as u64;
        let p = hits as f64 / n;
        let gamma = chain_correlation(&indicator, p);
        let cov2 = if p > 0.0 {
            (1.0 - p) / (n * p) * (1.0 + gamma)
        } else {
            f64::INFINITY
        };
        (p, cov2, hits)
    }
}

/// One modified Metropolis move of `x` (Au & Beck 2001, §4): each
/// coordinate's candidate x + s·ε accepted with min(1, φ(ξ)/φ(x)); `None`
/// when no coordinate moved.
fn candidate(x: &[f64], spread: f64, rng: &mut ChaCha12Rng) -> Option<Vec<f64>> {
    let mut moved = false;
    let xi = x
        .iter()
        .map(|&xk| {
            let y = xk + spread * standard_normal(rng);
            let ratio = (-0.5 * (y * y - xk * xk)).exp();
            if open_uniform(rng) < ratio {
                moved = true;
                y
            } else {
                xk
            }
        })
        .collect();
    moved.then_some(xi)
}

/// Subset simulation of `events`, driven by the margin of `drive`.
pub fn subset_simulation<L: LimitStates>(
    model: &mut L,
    drive: &Event,
    events: &[Event],
    settings: &SubsetSettings,
    seed: u64,
) -> Result<SubsetResult, L::Error> {
    let mut rng = estimator_stream(seed, 2);
    let n = settings.level_size;
    let seeds_per_level = ((settings.p0 * n as f64).round() as usize).max(1);
    let chain_length = n.div_ceil(seeds_per_level);
    let dim = model.dimension();
    let first: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..dim).map(|_| standard_normal(&mut rng)).collect())
        .collect();
    let margins = model.evaluate(&first)?;
    let level0 = Level {
        chains: first
            .into_iter()
            .zip(margins)
            .map(|(z, m)| vec![state(z, m, drive)])
            .collect(),
    };
    let mut evaluations = n as u64;
    let mut levels = vec![level0.clone()];
    let mut thresholds = Vec::new();
    let (mut min_acceptance, mut min_distinct) = (1.0f64, 1.0f64);
    let mut reached = false;
    loop {
        let level = levels.last().unwrap_or(&level0);
        let mut ranked: Vec<&State> = level.states().collect();
        ranked.sort_by(|a, b| a.m.total_cmp(&b.m));
        let failing = ranked.iter().filter(|s| s.m < 0.0).count();
        if failing >= seeds_per_level {
            reached = true;
            break;
        }
        let next_cost = (seeds_per_level * (chain_length - 1)) as u64;
        if thresholds.len() >= settings.max_levels || evaluations + next_cost > settings.budget as u64 {
            break;
        }
        let b = 0.5 * (ranked[seeds_per_level - 1].m + ranked[seeds_per_level].m);
        if !b.is_finite() {
            break;
        }
        let seeds: Vec<State> = ranked[..seeds_per_level].iter().map(|s| (*s).clone()).collect();
        min_distinct = min_distinct.min(distinct_share(&seeds));
        thresholds.push(b);
        let (next, accepted, moves) = grow_chains(model, seeds, chain_length, b, drive, settings.spread, &mut rng)?;
        evaluations += moves;
        min_acceptance = min_acceptance.min(accepted as f64 / (seeds_per_level * (chain_length - 1)) as f64);
        levels.push(next);
    }
    let trust = levels_trust(reached, levels.len(), min_distinct);
    let estimates = events
        .iter()
        .map(|e| {
            let inside_drive = e.regions.iter().all(|r| drive.regions.contains(r));
            if inside_drive {
                level_estimate(&levels, &thresholds, settings.p0, e, &trust)
            } else {
                first_level_estimate(&levels[0], e)
            }
        })
        .collect();
    Ok(SubsetResult {
        estimates,
        thresholds,
        evaluations,
        min_acceptance,
        min_distinct_seeds: min_distinct,
        reached,
    })
}

/// The share of distinct points among a level's seeds.
fn distinct_share(seeds: &[State]) -> f64 {
    let mut distinct: Vec<&[f64]> = Vec::new();
    for s in seeds {
        if !distinct.contains(&s.z.as_slice()) {
            distinct.push(&s.z);
        }
    }
    distinct.len() as f64 / seeds.len().max(1) as f64
}

/// The chains of the next level: from each seed, `length − 1` modified
/// Metropolis steps kept inside {m ≤ b}, all chains' candidates evaluated
/// as one batch per step. Returns the level, the accepted moves and the
/// variants integrated.
fn grow_chains<L: LimitStates>(
    model: &mut L,
    seeds: Vec<State>,
    length: usize,
    b: f64,
    drive: &Event,
    spread: f64,
    rng: &mut ChaCha12Rng,
) -> Result<(Level, u64, u64), L::Error> {
    let mut chains: Vec<Vec<State>> = seeds.into_iter().map(|s| vec![s]).collect();
    let (mut accepted, mut evaluated) = (0u64, 0u64);
    for _ in 1..length {
        let proposals: Vec<Option<Vec<f64>>> = chains
            .iter()
            .map(|c| candidate(&c[c.len() - 1].z, spread, rng))
            .collect();
        let points: Vec<Vec<f64>> = proposals.iter().flatten().cloned().collect();
        let mut margins = model.evaluate(&points)?.into_iter();
        evaluated += points.len() as u64;
        for (chain, proposal) in chains.iter_mut().zip(proposals) {
            let last = chain[chain.len() - 1].clone();
            let next = match proposal {
                None => last,
                Some(z) => {
                    let s = state(z, margins.next().flatten(), drive);
                    if s.m <= b {
                        accepted += 1;
                        s
                    } else {
                        last
                    }
                }
            };
            chain.push(next);
        }
    }
    Ok((Level { chains }, accepted, evaluated))
}

/// P(A) as the product of the levels' shares: p₀ for every level but the
/// last (exactly, by the thresholds' placement) and A's share of the last.
/// The levels' estimates are correlated (each level's seeds are the last
/// one's samples), and Au & Beck (2001, eq. 30) bound the coefficient of
/// variation between √Σδₗ² (uncorrelated levels) and Σδₗ (fully
/// correlated); the upper bound is used: by simulation the lower one
/// covers in 92 % of runs where 95 % is stated (docs/model.md §15.2). The interval is
/// log-normal, p̂·exp(±z·√ln(1 + δ²)): the estimate is a product, and its
/// logarithm a sum. Without a failing sample in the last level, the bound
/// counts the last level's chains as its only independent samples (the
/// chains' correlation at its worst).
fn level_estimate(levels: &[Level], thresholds: &[f64], p0: f64, event: &Event, trust: &Status) -> RareEstimate {
    let last = &levels[levels.len() - 1];
    let prefix = p0.powi(thresholds.len() as i32);
    let levels_cov: f64 = thresholds
        .iter()
        .enumerate()
        .map(|(l, &b)| levels[l].share(&|s| s.m <= b).1.sqrt())
        .sum();
    let (share, last_cov2, hits) = last.share(&|s| s.margins.as_ref().is_some_and(|m| event.fails(m)));
    if hits == 0 {
        return RareEstimate {
            p: 0.0,
            lo: 0.0,
            hi: prefix * zero_hit_bound(last.chains.len() as f64),
            cov: f64::INFINITY,
            hits: 0,
            ess: 0.0,
            status: Status::Bound,
        };
    }
    let cov2 = (levels_cov + last_cov2.sqrt()).powi(2);
    let p = prefix * share;
    let ess = if share < 1.0 {
        (1.0 - share) / last_cov2
    } else {
        hits as f64
    };
    let spread = Z95 * (1.0 + cov2).ln().sqrt();
    let status = match trust {
        Status::Resolved if ess < MIN_EFFECTIVE_HITS => Status::Untrusted(format!(
            "{ess:.1} effective failing samples in the last level, below {MIN_EFFECTIVE_HITS}"
        )),
        other => other.clone(),
    };
    RareEstimate {
        p,
        lo: p * (-spread).exp(),
        hi: (p * spread.exp()).min(1.0),
        cov: cov2.sqrt(),
        hits,
        ess,
        status,
    }
}

/// What the whole run's diagnostics say of every estimate from its levels.
fn levels_trust(reached: bool, levels: usize, min_distinct: f64) -> Status {
    if !reached {
        Status::Untrusted(format!("the failure region was not reached in {} levels", levels - 1))
    } else if min_distinct < MIN_DISTINCT_SEEDS {
        Status::Untrusted(format!(
            "a level's seeds were only {:.0} % distinct points: the chains hardly moved",
            100.0 * min_distinct
        ))
    } else {
        Status::Resolved
    }
}

/// The least share of distinct seeds of a level that is trusted: fewer,
/// and the level's samples come from a handful of chains that did not mix.
pub const MIN_DISTINCT_SEEDS: f64 = 0.25;

/// An event outside the driving one, from the first level's independent
/// samples: plain Monte Carlo with its Wilson interval.
fn first_level_estimate(level: &Level, event: &Event) -> RareEstimate {
    let ok: Vec<&State> = level.states().filter(|s| s.margins.is_some()).collect();
    let n = ok.len() as u64;
    let hits = ok
        .iter()
        .filter(|s| s.margins.as_ref().is_some_and(|m| event.fails(m)))
        .count() as u64;
    let (lo, hi) = wilson_interval(hits, n, Z95).unwrap_or((0.0, 1.0));
    let p = hits as f64 / n.max(1) as f64;
    let status = if hits == 0 { Status::Bound } else { Status::Resolved };
    RareEstimate {
        p,
        lo,
        hi,
        cov: if p > 0.0 {
            ((1.0 - p) / (n as f64 * p)).sqrt()
        } else {
            f64::INFINITY
        },
        hits,
        ess: n as f64,
        status,
    }
}

#[cfg(test)]
pub(super) fn chain_correlation_for_tests(indicator: &[Vec<bool>], p: f64) -> f64 {
    chain_correlation(indicator, p)
}
