//! The marginal distributions of a study's uncertain inputs (with their
//! inverse CDFs) and the sampling design a study asks for. Sampling draws
//! from them; validation checks them.

use statrs::distribution::{ContinuousCDF, Normal};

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
    pub(crate) fn is_fixed(&self) -> bool {
        matches!(self, Distribution::Fixed(_))
    }

    /// Multiplies every location and scale parameter by `factor > 0`
    /// (unit conversion at load time).
    pub(crate) fn scaled(&self, factor: f64) -> Distribution {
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

/// How the variants' uniforms are laid out in the unit hypercube.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Design {
    /// Plain Monte Carlo: independent uniforms per variant (the default).
    #[default]
    Mc,
    /// Latin hypercube over the study's variant count: in every input, the
    /// variants fall one in each of `n` equal-probability strata.
    Lhs,
    /// Owen-scrambled Sobol' points (Burley's hash-based scrambling), in
    /// blocks of 65 536 points with independent scrambles.
    Sobol,
}

impl Distribution {
    /// The law with its parameters, as a study file would state it:
    /// `normal(mean 0, sd 4e-5)`.
    pub fn describe(&self) -> String {
        let g = |x: f64| format!("{x}");
        match *self {
            Distribution::Fixed(v) => g(v),
            Distribution::Normal { mean, sd } => format!("normal(mean {}, sd {})", g(mean), g(sd)),
            Distribution::TruncatedNormal { mean, sd, min, max } => format!(
                "truncated_normal(mean {}, sd {}, min {}, max {})",
                g(mean),
                g(sd),
                g(min),
                g(max)
            ),
            Distribution::Uniform { min, max } => format!("uniform(min {}, max {})", g(min), g(max)),
            Distribution::Triangular { min, mode, max } => {
                format!("triangular(min {}, mode {}, max {})", g(min), g(mode), g(max))
            }
            Distribution::LogNormal { median, sigma } => format!("lognormal(median {}, sigma {})", g(median), g(sigma)),
        }
    }
}

/// Which estimator turns the variants into shares (docs/model.md §15).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Estimator {
    /// Plain Monte Carlo: every variant drawn from the study's
    /// distributions, shares as counts with Wilson intervals (the default).
    #[default]
    Mc,
    /// Importance sampling from a cross-entropy mixture proposal, weighted.
    Importance,
    /// Subset simulation: nested failure levels, modified Metropolis chains.
    Subset,
}

impl Estimator {
    pub fn name(&self) -> &'static str {
        match self {
            Estimator::Mc => "mc",
            Estimator::Importance => "importance",
            Estimator::Subset => "subset",
        }
    }
}

impl Design {
    pub fn name(&self) -> &'static str {
        match self {
            Design::Mc => "mc",
            Design::Lhs => "lhs",
            Design::Sobol => "sobol",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One law of each kind, with parameters that are all different, so
    /// that a parameter taken for another shows.
    fn laws() -> [Distribution; 6] {
        [
            Distribution::Fixed(2.0),
            Distribution::Normal { mean: 3.0, sd: 0.5 },
            Distribution::TruncatedNormal {
                mean: 3.0,
                sd: 0.5,
                min: 2.5,
                max: 4.0,
            },
            Distribution::Uniform { min: 1.0, max: 4.0 },
            Distribution::Triangular {
                min: 1.0,
                mode: 1.5,
                max: 4.0,
            },
            Distribution::LogNormal {
                median: 2.0,
                sigma: 0.25,
            },
        ]
    }

    #[test]
    fn nominal_values_and_supports_are_each_laws_own() {
        let nominal: Vec<f64> = laws().iter().map(Distribution::nominal).collect();
        assert_eq!(nominal, [2.0, 3.0, 3.0, 2.5, 1.5, 2.0]);
        let support: Vec<(f64, f64)> = laws().iter().map(Distribution::support).collect();
        let inf = f64::INFINITY;
        assert_eq!(
            support,
            [
                (2.0, 2.0),
                (-inf, inf),
                (2.5, 4.0),
                (1.0, 4.0),
                (1.0, 4.0),
                (f64::MIN_POSITIVE, inf)
            ]
        );
        let fixed: Vec<bool> = laws().iter().map(Distribution::is_fixed).collect();
        assert_eq!(fixed, [true, false, false, false, false, false]);
    }

    /// A unit factor scales locations and scales (so the quantile at every
    /// u scales with it) and leaves the lognormal's σ (a ratio) alone.
    #[test]
    fn scaling_multiplies_locations_and_scales_but_not_the_lognormal_sigma() {
        let scaled: Vec<Distribution> = laws().iter().map(|d| d.scaled(1e-3)).collect();
        assert_eq!(
            scaled,
            [
                Distribution::Fixed(2e-3),
                Distribution::Normal { mean: 3e-3, sd: 5e-4 },
                Distribution::TruncatedNormal {
                    mean: 3e-3,
                    sd: 5e-4,
                    min: 2.5e-3,
                    max: 4e-3,
                },
                Distribution::Uniform { min: 1e-3, max: 4e-3 },
                Distribution::Triangular {
                    min: 1e-3,
                    mode: 1.5e-3,
                    max: 4e-3,
                },
                Distribution::LogNormal {
                    median: 2e-3,
                    sigma: 0.25,
                },
            ]
        );
        for (law, scaled) in laws().iter().zip(&scaled) {
            for u in [0.01, 0.3, 0.9] {
                let (a, b) = (law.quantile(u) * 1e-3, scaled.quantile(u));
                assert!((a - b).abs() <= 1e-15 * a.abs(), "{law:?} at {u}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn descriptions_name_the_law_and_its_parameters_as_a_study_states_them() {
        let described: Vec<String> = laws().iter().map(Distribution::describe).collect();
        assert_eq!(
            described,
            [
                "2",
                "normal(mean 3, sd 0.5)",
                "truncated_normal(mean 3, sd 0.5, min 2.5, max 4)",
                "uniform(min 1, max 4)",
                "triangular(min 1, mode 1.5, max 4)",
                "lognormal(median 2, sigma 0.25)",
            ]
        );
    }
}
