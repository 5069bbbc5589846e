//! The importance sampler's proposal: a defensive mixture of the nominal
//! standard normal density φ and unit-covariance normals shifted to the
//! failure regions,
//!
//! q(z) = α·φ(z) + (1 − α)/K · Σₖ φ(z − μₖ),
//!
//! so that the likelihood ratio w = φ/q is at most 1/α everywhere: no
//! weight is unbounded, and the weighted estimator's variance is finite
//! whatever the shifts (Hesterberg 1995, defensive importance sampling).

use rand_chacha::ChaCha12Rng;

use super::{log_normal_density, standard_normal};
use crate::sampling::open_uniform;

/// The share of draws from the nominal density.
pub const DEFENSIVE_SHARE: f64 = 0.1;

/// A defensive mixture of shifted standard normals.
#[derive(Clone, Debug, PartialEq)]
pub struct Proposal {
    pub dimension: usize,
    /// α, the nominal density's share.
    pub defensive: f64,
    /// μₖ, one shift per component.
    pub shifts: Vec<Vec<f64>>,
}

impl Proposal {
    /// The nominal density alone (plain Monte Carlo in normal space).
    pub fn nominal(dimension: usize) -> Proposal {
        Proposal {
            dimension,
            defensive: 1.0,
            shifts: Vec::new(),
        }
    }

    /// α·φ + (1 − α)·(mean of the shifted components); the nominal alone
    /// without shifts.
    pub fn defensive_mixture(dimension: usize, shifts: Vec<Vec<f64>>) -> Proposal {
        let defensive = if shifts.is_empty() { 1.0 } else { DEFENSIVE_SHARE };
        Proposal {
            dimension,
            defensive,
            shifts,
        }
    }

    /// One draw: a component chosen by its share, then a standard normal
    /// shifted by its μ.
    pub fn draw(&self, rng: &mut ChaCha12Rng) -> Vec<f64> {
        let pick = open_uniform(rng);
        let shift = if pick < self.defensive || self.shifts.is_empty() {
            None
        } else {
            let k = ((pick - self.defensive) / (1.0 - self.defensive) * self.shifts.len() as f64) as usize;
            Some(&self.shifts[k.min(self.shifts.len() - 1)])
        };
        (0..self.dimension)
            .map(|d| standard_normal(rng) + shift.map_or(0.0, |mu| mu[d]))
            .collect()
    }

    /// log(φ(z)/q(z)), the log likelihood ratio of a draw: with
    /// φ(z − μ)/φ(z) = exp(μ·z − |μ|²/2), it is
    /// −log(α + (1 − α)/K · Σₖ exp(μₖ·z − |μₖ|²/2)), summed in log space.
    pub fn log_weight(&self, z: &[f64]) -> f64 {
        if self.shifts.is_empty() {
            return 0.0;
        }
        let k = self.shifts.len() as f64;
        let mut terms: Vec<f64> = self
            .shifts
            .iter()
            .map(|mu| {
                let dot: f64 = mu.iter().zip(z).map(|(m, x)| m * x).sum();
                let norm2: f64 = mu.iter().map(|m| m * m).sum();
                ((1.0 - self.defensive) / k).ln() + dot - 0.5 * norm2
            })
            .collect();
        terms.push(self.defensive.ln());
        -log_sum_exp(&terms)
    }

    /// log q(z) (for tests and diagnostics).
    pub fn log_density(&self, z: &[f64]) -> f64 {
        log_normal_density(z) - self.log_weight(z)
    }
}

/// log Σ exp(xᵢ), without overflow.
pub(crate) fn log_sum_exp(x: &[f64]) -> f64 {
    let top = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !top.is_finite() {
        return top;
    }
    top + x.iter().map(|v| (v - top).exp()).sum::<f64>().ln()
}

#[cfg(test)]
mod tests {
    use super::super::estimator_stream;
    use super::*;

    /// The weight is φ/q computed from the densities written out
    /// directly, and never above 1/α.
    #[test]
    fn weights_are_the_density_ratio_and_bounded_by_the_defensive_share() {
        let q = Proposal::defensive_mixture(2, vec![vec![3.0, 0.0], vec![0.0, -4.0]]);
        let phi = |x: f64, y: f64| (-(x * x + y * y) / 2.0).exp() / std::f64::consts::TAU;
        for (x, y) in [(0.0, 0.0), (3.0, 0.5), (-1.0, -4.0), (10.0, 10.0)] {
            let density = 0.1 * phi(x, y) + 0.45 * phi(x - 3.0, y) + 0.45 * phi(x, y + 4.0);
            let w = q.log_weight(&[x, y]).exp();
            assert!((w - phi(x, y) / density).abs() <= 1e-12 * w, "at ({x}, {y}): {w}");
            assert!(w <= 10.0 + 1e-12);
        }
    }

    /// The draws follow q: the mean weight E_q[φ/q] is 1, and each
    /// component's share of draws is its mixture share.
    #[test]
    fn draws_follow_the_mixture() {
        let q = Proposal::defensive_mixture(3, vec![vec![4.0, 0.0, 0.0], vec![-4.0, 0.0, 0.0]]);
        let mut rng = estimator_stream(7, 0);
        let n = 200_000;
        let draws: Vec<Vec<f64>> = (0..n).map(|_| q.draw(&mut rng)).collect();
        let mean_w = draws.iter().map(|z| q.log_weight(z).exp()).sum::<f64>() / n as f64;
        // w ≤ 10, so its sd is at most 10: 5 sd of the mean is 0.11; the
        // actual sd is near 1.
        assert!((mean_w - 1.0).abs() < 0.02, "E_q[w] = {mean_w}");
        let right = draws.iter().filter(|z| z[0] > 2.0).count() as f64 / n as f64;
        // 0.45 of the draws near +4 (all but 2.3 % of them beyond 2) and
        // 2.3 % of the nominal 0.1.
        let expected = 0.45 * (1.0 - 0.02275) + 0.1 * 0.02275;
        assert!((right - expected).abs() < 0.005, "{right} vs {expected}");
    }
}
