//! Importance sampling with a proposal found by cross-entropy
//! (docs/model.md §15.1): one shifted normal per failure region, fitted by
//! multilevel cross-entropy on a shared pool of draws (Rubinstein &
//! Kroese 2004; Kurtz & Song 2013 for mixtures), then a defensive mixture
//! of them ([`Proposal`]) sampled afresh for the estimate.

use rand_chacha::ChaCha12Rng;

use super::proposal::Proposal;
use super::tails::{lower_quantile, TailQuantile};
use super::zero_hit_bound;
use super::{estimator_stream, Event, LimitStates, Margins, RareEstimate, Status, MIN_EFFECTIVE_HITS};
use crate::stats::Z95;

/// How the importance sampler spends its variants.
#[derive(Clone, Debug, PartialEq)]
pub struct ImportanceSettings {
    /// Draws per cross-entropy stage.
    pub stage_size: usize,
    /// The share of each stage kept as elite per region (ρ).
    pub elite_share: f64,
    /// Stages at most before a region counts as not reached.
    pub max_stages: usize,
    /// Draws per batch of the estimate (the stop rule looks after each).
    pub batch_size: usize,
    /// Variants in all, the stages' and the estimate's.
    pub budget: usize,
    /// The regions whose components the estimate's mixture keeps (`None`:
    /// every region's): the regions of the shares a stop rule names, so
    /// that the draws go where the answer is asked for.
    pub focus: Option<Vec<usize>>,
}

impl ImportanceSettings {
    /// The settings for `variants` variants in all: stages of 1000 draws
    /// (about 100 elite per region: enough for a mean shift in tens of
    /// dimensions), ten stages at most (ρ¹⁰ = 1e-10) and at most half the
    /// budget, the estimate the rest.
    pub fn for_budget(variants: u64) -> ImportanceSettings {
        let stage_size = 1000;
        ImportanceSettings {
            stage_size,
            elite_share: 0.1,
            max_stages: (variants as usize / (2 * stage_size)).clamp(1, 10),
            batch_size: 4 * stage_size,
            budget: variants as usize,
            focus: None,
        }
    }
}

/// The fitted proposal and what the stages found.
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    pub proposal: Proposal,
    /// Per region: its fitted shift (`None`: no component, the region
    /// fails often under the nominal density or no stage saw it).
    pub shifts: Vec<Option<Vec<f64>>>,
    /// Per region: its stages reached failure.
    pub reached: Vec<bool>,
    pub stages: usize,
    /// Variants integrated by the stages.
    pub evaluations: u64,
}

/// The weighted estimate of every event with its interval.
#[derive(Clone, Debug, PartialEq)]
pub struct ImportanceResult {
    pub fit: Fit,
    pub estimates: Vec<RareEstimate>,
    /// Draws of the estimate (after the stages).
    pub draws: u64,
    /// Of them, failed numerically (left out).
    pub failed: u64,
    /// The estimate's draws that did not fail numerically: their margins
    /// (one per region) and weights, for the tails' quantiles.
    pub kept: Vec<(Vec<f64>, f64)>,
}

impl ImportanceResult {
    /// Region `r`'s margin at its lower `level`-quantile, from the
    /// estimate's weighted draws ([`lower_quantile`]).
    pub fn margin_quantile(&self, r: usize, level: f64) -> TailQuantile {
        let draws: Vec<(f64, f64)> = self.kept.iter().map(|(m, w)| (m[r], *w)).collect();
        lower_quantile(&draws, level)
    }
}

/// Draws with their log weights and margins.
#[derive(Clone, Debug, Default)]
pub struct Weighted {
    pub points: Vec<Vec<f64>>,
    pub log_weights: Vec<f64>,
    pub margins: Vec<Margins>,
}

fn draw_and_evaluate<L: LimitStates>(
    model: &mut L,
    proposal: &Proposal,
    n: usize,
    rng: &mut ChaCha12Rng,
) -> Result<Weighted, L::Error> {
    let points: Vec<Vec<f64>> = (0..n).map(|_| proposal.draw(rng)).collect();
    let log_weights = points.iter().map(|z| proposal.log_weight(z)).collect();
    let margins = model.evaluate(&points)?;
    Ok(Weighted {
        points,
        log_weights,
        margins,
    })
}

/// Region `r`'s next shift from one stage: the likelihood-ratio weighted
/// mean of its elite draws (its failures, once at least ρ·n fail; else the
/// ρ·n draws of least margin), and whether it reached failure.
fn cross_entropy_update(stage: &Weighted, r: usize, elite_share: f64, components: usize) -> Option<(Vec<f64>, bool)> {
    let mut ranked: Vec<(f64, usize)> = stage
        .margins
        .iter()
        .enumerate()
        .filter_map(|(i, m)| m.as_ref().map(|m| (m[r], i)))
        .collect();
    if ranked.is_empty() {
        return None;
    }
    ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
    // ρ of the draws a region's own component contributes (the pool is
    // shared by `components`), at least MIN_ELITE for a stable mean.
    let own = stage.points.len() as f64 / components.max(1) as f64;
    let elite = ((elite_share * own).ceil() as usize)
        .max(MIN_ELITE)
        .clamp(1, ranked.len());
    let failing = ranked.iter().take_while(|(g, _)| *g < 0.0).count();
    // Reached once ρ·n fail, or once enough do for a mean shift: with
    // many components a region's share of the pool is small.
    let reached = failing >= elite.min(REACHED_HITS);
    let chosen = if reached { &ranked[..failing] } else { &ranked[..elite] };
    let top = chosen
        .iter()
        .map(|&(_, i)| stage.log_weights[i])
        .fold(f64::NEG_INFINITY, f64::max);
    let dim = stage.points[0].len();
    let mut mean = vec![0.0; dim];
    let mut total = 0.0;
    for &(_, i) in chosen {
        let w = (stage.log_weights[i] - top).exp();
        total += w;
        for (m, x) in mean.iter_mut().zip(&stage.points[i]) {
            *m += w * x;
        }
    }
    mean.iter_mut().for_each(|m| *m /= total);
    Some((mean, reached))
}

/// The fewest elite draws a region's shift is the mean of.
const MIN_ELITE: usize = 50;

/// Failing draws of a stage that make a region reached.
const REACHED_HITS: usize = 50;

/// Shifts closer than this (in the normal space's units) share one component.
const SAME_COMPONENT: f64 = 0.25;

/// The distinct shifts among the regions': one component per failure
/// region, regions whose shifts nearly coincide (a segment's contact loss
/// and under-force) sharing one.
fn components(shifts: &[Option<Vec<f64>>]) -> Vec<Vec<f64>> {
    let mut kept: Vec<Vec<f64>> = Vec::new();
    for mu in shifts.iter().flatten() {
        let near = kept.iter().any(|k| {
            let d2: f64 = k.iter().zip(mu).map(|(a, b)| (a - b).powi(2)).sum();
            d2.sqrt() < SAME_COMPONENT
        });
        if !near {
            kept.push(mu.clone());
        }
    }
    kept
}

/// Multilevel cross-entropy on a shared pool: each stage draws from the
/// mixture of the shifts so far, and every region not yet reached moves its
/// shift to the weighted mean of its elite draws, until every region fails
/// in at least ρ of a stage (or 50 draws) or the stages run out. A region
/// reached in the first stage (drawn from the nominal density: it fails in
/// 5 % or more) gets no component of its own.
pub fn fit_proposal<L: LimitStates>(
    model: &mut L,
    settings: &ImportanceSettings,
    rng: &mut ChaCha12Rng,
) -> Result<Fit, L::Error> {
    let (dim, regions) = (model.dimension(), model.regions());
    let mut shifts: Vec<Option<Vec<f64>>> = vec![None; regions];
    let mut reached = vec![false; regions];
    let mut evaluations = 0u64;
    let mut stages = 0;
    let mut proposal = Proposal::nominal(dim);
    while stages < settings.max_stages && reached.iter().any(|r| !r) {
        let stage = draw_and_evaluate(model, &proposal, settings.stage_size, rng)?;
        evaluations += stage.points.len() as u64;
        stages += 1;
        let open: Vec<usize> = (0..regions).filter(|&r| !reached[r]).collect();
        let active = proposal.shifts.len();
        for r in open {
            if let Some((mu, got_there)) = cross_entropy_update(&stage, r, settings.elite_share, active) {
                // A region that fails often under the nominal density needs no
                // component: the defensive share samples it.
                let frequent = got_there && stages == 1;
                shifts[r] = (!frequent).then_some(mu);
                reached[r] = got_there;
            }
        }
        proposal = Proposal::defensive_mixture(dim, components(&shifts));
    }
    Ok(Fit {
        proposal,
        shifts,
        reached,
        stages,
        evaluations,
    })
}

/// What the weighted estimate of one event needs of the draws so far: the
/// draws that did not fail numerically, and the failing weights' sum, sum
/// of squares and count; kept as the batches come.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WeightedSums {
    pub n: f64,
    pub sum: f64,
    pub sum_sq: f64,
    pub hits: u64,
}

impl WeightedSums {
    /// One draw of weight `w` that fails the event or not.
    pub fn push(&mut self, w: f64, fails: bool) {
        self.n += 1.0;
        if fails {
            self.sum += w;
            self.sum_sq += w * w;
            self.hits += 1;
        }
    }

    /// The weighted estimate p̂ = (1/n)·Σ wᵢ·1ᵢ over the `n` draws that did
    /// not fail numerically, with its CLT interval p̂ ± z·s/√n (s the sample
    /// sd of w·1), the failing weights' effective sample size, and a bound
    /// where no draw failed: q ≥ α·φ, so p ≤ P_q(fail)/α, and P_q(fail) <
    /// the exact binomial bound of n draws without a hit.
    pub fn estimate(&self, defensive: f64) -> RareEstimate {
        let WeightedSums { n, sum, sum_sq, hits } = *self;
        if hits == 0 || n < 2.0 {
            return RareEstimate {
                p: 0.0,
                lo: 0.0,
                hi: (zero_hit_bound(n) / defensive).min(1.0),
                cov: f64::INFINITY,
                hits: 0,
                ess: 0.0,
                status: Status::Bound,
            };
        }
        let mean = sum / n;
        let variance = ((sum_sq / n - mean * mean) * n / (n - 1.0)).max(0.0);
        // A weighted mean can pass 1 for a share near 1 (its weights are not
        // normalised); the share cannot.
        let p = mean.min(1.0);
        let se = (variance / n).sqrt();
        let ess = sum * sum / sum_sq;
        let status = if ess < MIN_EFFECTIVE_HITS {
            Status::Untrusted(format!(
                "effective sample size {ess:.1} of the failing weights is below {MIN_EFFECTIVE_HITS}"
            ))
        } else {
            Status::Resolved
        };
        RareEstimate {
            p,
            lo: (p - Z95 * se).max(0.0),
            hi: (p + Z95 * se).min(1.0),
            cov: se / p,
            hits,
            ess,
            status,
        }
    }
}

/// The weighted estimate of draws given as (weight, fails) pairs
/// ([`WeightedSums::estimate`]).
pub fn weighted_estimate(terms: &[(f64, bool)], defensive: f64) -> RareEstimate {
    let mut sums = WeightedSums::default();
    for &(w, fails) in terms {
        sums.push(w, fails);
    }
    sums.estimate(defensive)
}

/// Importance sampling of `events`: the proposal fitted by cross-entropy,
/// then batches of fresh draws from it until `stop` says so after a batch
/// (`--rel-error`, `--until-decided`) or the budget is used. A region the stages did not reach is estimated all
/// the same (its failures may still come from the mixture), but its
/// estimate is marked untrusted if no stage reached it and it has hits.
pub fn importance_sampling<L: LimitStates>(
    model: &mut L,
    events: &[Event],
    settings: &ImportanceSettings,
    seed: u64,
    stop: &dyn Fn(&[RareEstimate]) -> bool,
) -> Result<ImportanceResult, L::Error> {
    let mut rng = estimator_stream(seed, 1);
    let mut fit = fit_proposal(model, settings, &mut rng)?;
    if let Some(focus) = &settings.focus {
        let kept: Vec<Option<Vec<f64>>> = (0..fit.shifts.len())
            .map(|r| {
                if focus.contains(&r) {
                    fit.shifts[r].clone()
                } else {
                    None
                }
            })
            .collect();
        fit.proposal = Proposal::defensive_mixture(fit.proposal.dimension, components(&kept));
    }
    let max_draws = settings.budget.saturating_sub(fit.evaluations as usize).max(1);
    let mut sums = vec![WeightedSums::default(); events.len()];
    let (mut drawn, mut failed) = (0usize, 0u64);
    let mut kept = Vec::new();
    let mut current;
    loop {
        let n = settings.batch_size.min(max_draws - drawn).max(1);
        let batch = draw_and_evaluate(model, &fit.proposal, n, &mut rng)?;
        drawn += n;
        for (margins, lw) in batch.margins.iter().zip(&batch.log_weights) {
            let Some(m) = margins else {
                failed += 1;
                continue;
            };
            let w = lw.exp();
            for (s, event) in sums.iter_mut().zip(events) {
                s.push(w, event.fails(m));
            }
            kept.push((m.clone(), w));
        }
        current = sums
            .iter()
            .map(|s| s.estimate(fit.proposal.defensive))
            .collect::<Vec<_>>();
        if stop(&current) || drawn >= max_draws {
            break;
        }
    }
    flag_unreached(&mut current, events, &fit.reached);
    Ok(ImportanceResult {
        fit,
        estimates: current,
        draws: drawn as u64,
        failed,
        kept,
    })
}

/// An event whose regions no stage reached, but with hits in the estimate,
/// rests on few draws far out in the proposal's tails: marked untrusted
/// unless its effective sample size is large.
fn flag_unreached(estimates: &mut [RareEstimate], events: &[Event], reached: &[bool]) {
    for (e, event) in estimates.iter_mut().zip(events) {
        let unreached = event.regions.iter().all(|&r| !reached[r]);
        if unreached && e.status == Status::Resolved && e.ess < 10.0 * MIN_EFFECTIVE_HITS {
            e.status = Status::Untrusted(format!(
                "no cross-entropy stage reached this failure region and only {:.0} effective failing samples back it",
                e.ess
            ));
        }
    }
}
