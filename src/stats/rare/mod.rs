//! Small probabilities (docs/model.md §15): importance sampling with a
//! cross-entropy mixture proposal ([`importance`]) and subset simulation
//! ([`subset`]), both in the standard normal space of the inputs
//! ([`crate::sampling::sample_from_normals`] maps a point to a variant).
//!
//! Both ask a model for *margins*: one number per failure region (a
//! segment's contact loss, over-force or under-force), below 0 exactly where
//! the variant fails in that region. Unions of regions (the part's shares)
//! fail where any of their regions does. Every estimate comes with the
//! interval defined for its estimator and a [`Status`] that says whether
//! the diagnostics trust it, or that only a bound is known.

pub mod importance;
pub mod proposal;
pub mod subset;
pub mod tails;

use rand_chacha::ChaCha12Rng;

use crate::sampling::{open_uniform, variant_stream};
use crate::study::normal_quantile;

/// A point of the standard normal space's margins: one per region, or
/// `None` where the variant failed numerically (left out, as in plain
/// Monte Carlo).
pub type Margins = Option<Vec<f64>>;

/// The model as the estimators see it: points of the standard normal
/// space in, margins out, in order.
pub trait LimitStates {
    type Error;
    /// Coordinates of a point (the study's sampled inputs).
    fn dimension(&self) -> usize;
    /// Failure regions: the length of every margin vector.
    fn regions(&self) -> usize;
    fn evaluate(&mut self, points: &[Vec<f64>]) -> Result<Vec<Margins>, Self::Error>;
}

/// An event estimated: one region, or a union of regions (the part's shares).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Event {
    /// Indices of the regions; a point fails the event where any fails.
    pub regions: Vec<usize>,
}

impl Event {
    pub fn region(r: usize) -> Event {
        Event { regions: vec![r] }
    }

    /// True where the margins fail the event.
    pub fn fails(&self, margins: &[f64]) -> bool {
        self.regions.iter().any(|&r| margins[r] < 0.0)
    }

    /// The event's margin: the least of its regions' (all in N).
    pub fn margin(&self, margins: &[f64]) -> f64 {
        self.regions.iter().map(|&r| margins[r]).fold(f64::INFINITY, f64::min)
    }
}

/// Whether the diagnostics trust an estimate.
#[derive(Clone, Debug, PartialEq)]
pub enum Status {
    /// The interval is the estimator's own and its diagnostics hold.
    Resolved,
    /// No failing variant: only the upper end is known, `p < hi` at 97.5 %.
    Bound,
    /// The diagnostics say the interval cannot be trusted; why.
    Untrusted(String),
}

impl Status {
    /// The name in the results files.
    pub fn name(&self) -> &'static str {
        match self {
            Status::Resolved => "resolved",
            Status::Bound => "bound",
            Status::Untrusted(_) => "untrusted",
        }
    }

    /// Why an untrusted estimate is not trusted; empty otherwise.
    pub fn reason(&self) -> &str {
        match self {
            Status::Untrusted(why) => why,
            _ => "",
        }
    }
}

/// One share estimated by a rare-event estimator, with its 95 % interval.
#[derive(Clone, Debug, PartialEq)]
pub struct RareEstimate {
    pub p: f64,
    pub lo: f64,
    pub hi: f64,
    /// The estimator's coefficient of variation (standard error over p).
    pub cov: f64,
    /// Failing variants behind the estimate (the final sample or level).
    pub hits: u64,
    /// Effective failing samples: for importance sampling the failing
    /// weights' (Σw)²/Σw², for subset simulation the last level's failing
    /// samples over 1 + γ, the chains' correlation factor (Au & Beck 2001).
    pub ess: f64,
    pub status: Status,
}

impl RareEstimate {
    /// Half the interval's width over the estimate; infinite for p = 0.
    pub fn relative_half_width(&self) -> f64 {
        if self.p > 0.0 {
            0.5 * (self.hi - self.lo) / self.p
        } else {
            f64::INFINITY
        }
    }

    /// True when the estimate meets `--rel-error`: resolved and at most
    /// `limit` wide on either side relative to the estimate.
    pub fn meets(&self, limit: f64) -> bool {
        self.status == Status::Resolved && self.relative_half_width() <= limit
    }
}

/// The fewest effective failing samples behind a trusted estimate: below
/// it the weighted (or chain) mean is too far from normal for its CLT
/// interval.
pub const MIN_EFFECTIVE_HITS: f64 = 30.0;

/// The upper end at 97.5 % of a probability of which `n` independent draws
/// gave no hit (the exact binomial, Clopper–Pearson).
pub(crate) fn zero_hit_bound(n: f64) -> f64 {
    if n < 1.0 {
        return 1.0;
    }
    1.0 - 0.025f64.powf(1.0 / n)
}

/// The estimators' own random stream: `purpose` apart from every variant
/// stream of `seed` (those use stream = variant index from 0).
pub(crate) fn estimator_stream(seed: u64, purpose: u64) -> ChaCha12Rng {
    variant_stream(seed ^ 0x005e_ed0f_4a7e_e5e7, u64::MAX - purpose)
}

/// A standard normal draw.
pub(crate) fn standard_normal(rng: &mut ChaCha12Rng) -> f64 {
    normal_quantile(open_uniform(rng))
}

/// log φ(z) for the standard normal density of dimension `z.len()`.
pub(crate) fn log_normal_density(z: &[f64]) -> f64 {
    let d = z.len() as f64;
    -0.5 * z.iter().map(|x| x * x).sum::<f64>() - 0.5 * d * (std::f64::consts::TAU).ln()
}

#[cfg(test)]
mod tests;
