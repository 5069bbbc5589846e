//! Distributions of uncertain inputs, the Gaussian copula of the casting
//! offset field, and the per-variant random streams.
//!
//! Variant `i` draws from its own ChaCha stream (seed, stream `i`), so its
//! inputs depend only on the seed and `i`: any subset of variants, any thread
//! count and any later split into batches or shards reproduce the same values.
//! Every input is drawn as a uniform in (0, 1) and mapped through its inverse
//! CDF, in one fixed order (see [`crate::study::Study::inputs`]).

use rand::RngCore;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha12Rng;
use statrs::distribution::{ContinuousCDF, Normal};

use crate::study::{InputKind, Study};

/// A marginal distribution of one scalar input, in SI units.
#[derive(Clone, Debug, PartialEq)]
pub enum Distribution {
    Fixed(f64),
    Normal {
        mean: f64,
        sd: f64,
    },
    /// Normal with mean and sd of the parent, truncated to `[min, max]`.
    TruncatedNormal {
        mean: f64,
        sd: f64,
        min: f64,
        max: f64,
    },
    Uniform {
        min: f64,
        max: f64,
    },
    Triangular {
        min: f64,
        mode: f64,
        max: f64,
    },
    /// `ln X ~ N(ln median, sigma²)`.
    LogNormal {
        median: f64,
        sigma: f64,
    },
}

fn standard_normal() -> Normal {
    // Infallible: mean 0 and sd 1 are valid parameters.
    Normal::new(0.0, 1.0).unwrap_or_else(|_| unreachable!())
}

/// Standard normal CDF Φ.
pub fn normal_cdf(z: f64) -> f64 {
    standard_normal().cdf(z)
}

/// Standard normal quantile Φ⁻¹ for `u` in (0, 1).
pub fn normal_quantile(u: f64) -> f64 {
    standard_normal().inverse_cdf(u)
}

impl Distribution {
    /// The nominal value: the value, mean, midpoint, mode or median.
    pub fn nominal(&self) -> f64 {
        match *self {
            Distribution::Fixed(v) => v,
            Distribution::Normal { mean, .. } | Distribution::TruncatedNormal { mean, .. } => mean,
            Distribution::Uniform { min, max } => 0.5 * (min + max),
            Distribution::Triangular { mode, .. } => mode,
            Distribution::LogNormal { median, .. } => median,
        }
    }

    /// Closed support `[lo, hi]` (infinite ends for unbounded distributions).
    pub fn support(&self) -> (f64, f64) {
        match *self {
            Distribution::Fixed(v) => (v, v),
            Distribution::Normal { .. } => (f64::NEG_INFINITY, f64::INFINITY),
            Distribution::TruncatedNormal { min, max, .. }
            | Distribution::Uniform { min, max }
            | Distribution::Triangular { min, max, .. } => (min, max),
            // Open at 0: every sample is > 0.
            Distribution::LogNormal { .. } => (f64::MIN_POSITIVE, f64::INFINITY),
        }
    }

    /// True for a fixed value (nothing is sampled).
    pub fn is_fixed(&self) -> bool {
        matches!(self, Distribution::Fixed(_))
    }

    /// Multiplies every location and scale parameter by `factor > 0`
    /// (unit conversion at load time).
    pub fn scaled(&self, factor: f64) -> Distribution {
        match *self {
            Distribution::Fixed(v) => Distribution::Fixed(v * factor),
            Distribution::Normal { mean, sd } => Distribution::Normal {
                mean: mean * factor,
                sd: sd * factor,
            },
            Distribution::TruncatedNormal { mean, sd, min, max } => Distribution::TruncatedNormal {
                mean: mean * factor,
                sd: sd * factor,
                min: min * factor,
                max: max * factor,
            },
            Distribution::Uniform { min, max } => Distribution::Uniform {
                min: min * factor,
                max: max * factor,
            },
            Distribution::Triangular { min, mode, max } => Distribution::Triangular {
                min: min * factor,
                mode: mode * factor,
                max: max * factor,
            },
            Distribution::LogNormal { median, sigma } => Distribution::LogNormal {
                median: median * factor,
                sigma,
            },
        }
    }

    /// Inverse CDF at `u` in (0, 1).
    pub fn quantile(&self, u: f64) -> f64 {
        match *self {
            Distribution::Fixed(v) => v,
            Distribution::Normal { mean, sd } => mean + sd * normal_quantile(u),
            Distribution::TruncatedNormal { mean, sd, min, max } => {
                let lo = normal_cdf((min - mean) / sd);
                let hi = normal_cdf((max - mean) / sd);
                let x = mean + sd * normal_quantile(lo + u * (hi - lo));
                // Far in a tail Φ saturates; the clamp keeps the limits exact.
                x.clamp(min, max)
            }
            Distribution::Uniform { min, max } => min + u * (max - min),
            Distribution::Triangular { min, mode, max } => {
                let width = max - min;
                let split = (mode - min) / width;
                if u < split {
                    min + (u * width * (mode - min)).sqrt()
                } else {
                    max - ((1.0 - u) * width * (max - mode)).sqrt()
                }
            }
            Distribution::LogNormal { median, sigma } => median * (sigma * normal_quantile(u)).exp(),
        }
    }
}

/// The random stream of variant `index` under `seed`.
pub fn variant_stream(seed: u64, index: u64) -> ChaCha12Rng {
    let mut rng = ChaCha12Rng::seed_from_u64(seed);
    rng.set_stream(index);
    rng
}

/// A uniform in the open interval (0, 1), 53 random bits.
pub fn open_uniform(rng: &mut impl RngCore) -> f64 {
    ((rng.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
}

/// The sampled inputs of one variant, in the order of `Study::inputs`, SI units.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub index: u64,
    pub values: Vec<f64>,
}

/// Draws the inputs of variant `index`.
///
/// Scalar inputs map one uniform each through their inverse CDF. The casting
/// offset nodes share an AR(1) Gaussian field (neighbour correlation ρ); each
/// node's standard normal goes through Φ and then that node's inverse CDF,
/// so every node keeps the marginal the study states (Gaussian copula).
/// Phases are uniform on [0, 2π).
pub fn sample_variant(study: &Study, seed: u64, index: u64) -> Sample {
    let mut rng = variant_stream(seed, index);
    let rho = study.casting.correlation;
    let innovation = (1.0 - rho * rho).max(0.0).sqrt();
    let mut field: Option<f64> = None;
    let values = study
        .inputs
        .iter()
        .map(|input| match &input.kind {
            InputKind::Scalar(dist) => dist.quantile(open_uniform(&mut rng)),
            InputKind::CastingNode(dist) => {
                let n = normal_quantile(open_uniform(&mut rng));
                let z = match field {
                    None => n,
                    Some(prev) => rho * prev + innovation * n,
                };
                field = Some(z);
                dist.quantile(normal_cdf(z).clamp(f64::MIN_POSITIVE, 1.0 - f64::EPSILON / 2.0))
            }
            InputKind::Phase => std::f64::consts::TAU * open_uniform(&mut rng),
        })
        .collect();
    Sample { index, values }
}
