//! The study file as it is written: serde structs that mirror the TOML, with
//! unknown keys rejected. Nothing here is validated or converted yet.

use std::fmt;

use serde::de::{self, MapAccess, Visitor};
use serde::{Deserialize, Deserializer};

/// A scalar that is either a plain number or a distribution table.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum RawParam {
    Number(f64),
    Dist(RawDist),
}

/// `{ dist = "...", ... }`: which keys are needed depends on `dist`.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawDist {
    pub dist: String,
    pub value: Option<f64>,
    pub mean: Option<f64>,
    pub sd: Option<f64>,
    pub min: Option<f64>,
    pub max: Option<f64>,
    pub mode: Option<f64>,
    pub median: Option<f64>,
    pub sigma: Option<f64>,
}

impl<'de> Deserialize<'de> for RawParam {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct ParamVisitor;
        impl<'de> Visitor<'de> for ParamVisitor {
            type Value = RawParam;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number or a distribution table such as { dist = \"normal\", mean = 1.0, sd = 0.1 }")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<RawParam, E> {
                Ok(RawParam::Number(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<RawParam, E> {
                Ok(RawParam::Number(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<RawParam, E> {
                Ok(RawParam::Number(v as f64))
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<RawParam, A::Error> {
                RawDist::deserialize(de::value::MapAccessDeserializer::new(map)).map(RawParam::Dist)
            }
        }
        deserializer.deserialize_any(ParamVisitor)
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawStudy {
    pub study: RawHeader,
    pub solver: RawSolver,
    pub robot: RawRobot,
    pub machine: RawMachine,
    pub path: RawPath,
    #[serde(default)]
    pub tolerances: RawTolerances,
    /// `[targets]`: the plant's targets, judged at 95 %.
    #[serde(default)]
    pub targets: RawTargets,
    /// `[[correlation]]`: rank correlations between named sampled inputs.
    #[serde(default)]
    pub correlation: Vec<RawCorrelation>,
    /// `[surface]`: the finished surface along the path (docs/model.md §16).
    pub surface: Option<RawSurface>,
    /// `[belt_life]`: the belt's wear with the parts ground (docs/model.md §17).
    pub belt_life: Option<RawBeltLife>,
}

/// `[belt_life]`: stage part counts and the changes per part.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawBeltLife {
    pub parts: Vec<u64>,
    pub preston_change: Option<f64>,
    pub thickness_loss: Option<f64>,
    pub kt_change: Option<f64>,
}

/// `[surface]`: stations, contact patch, stock and tolerance band, in m.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawSurface {
    pub station_spacing: Option<f64>,
    pub patch_width: Option<f64>,
    pub patch_length: Option<f64>,
    pub stock: Option<f64>,
    pub tolerance_above: Option<f64>,
    pub tolerance_below: Option<f64>,
}

/// One `[[correlation]]` entry: two sampled inputs and their Spearman rank correlation.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawCorrelation {
    pub inputs: Vec<String>,
    pub rank: f64,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawHeader {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub seed: Option<u64>,
    pub variants: Option<u64>,
    pub sampling: Option<super::Design>,
    pub estimator: Option<super::Estimator>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawSolver {
    pub time_step: RawTimeStep,
    /// The largest discretisation error of `time_step = "auto"`, as a share
    /// of the Monte Carlo half-width.
    pub accuracy: Option<f64>,
    pub warmup: Option<f64>,
    pub max_displacement: Option<f64>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawRobot {
    pub m1: RawParam,
    pub m2: RawParam,
    pub k1: RawParam,
    pub k2: RawParam,
    pub d1: RawParam,
    pub d2: RawParam,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawMachine {
    pub ms: RawParam,
    pub ks: RawParam,
    pub ds: RawParam,
    pub kt: RawParam,
    pub dt: RawParam,
    pub contact_exponent: Option<RawParam>,
    pub s0: Option<RawParam>,
    pub eccentricity: Option<RawParam>,
    pub kappa: Option<RawParam>,
    pub radius_growth: Option<RawParam>,
    pub mu: RawParam,
    pub belt_speed: Option<RawParam>,
    pub preston: Option<RawParam>,
    #[serde(default)]
    pub harmonics: Vec<RawHarmonic>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawHarmonic {
    pub amplitude: RawParam,
    pub frequency: RawParam,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawPath {
    pub alpha: Option<RawParam>,
    pub theta1: Option<RawParam>,
    pub theta2: Option<RawParam>,
    pub wheel_speed: Option<RawParam>,
    pub fn_max_limit: Option<f64>,
    pub fn_min_limit: Option<f64>,
    pub feed_speed: Option<f64>,
    #[serde(default)]
    pub segment: Vec<RawSegment>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawSegment {
    pub name: String,
    pub duration: f64,
    pub delta_start: RawParam,
    pub delta_end: Option<RawParam>,
    pub alpha: Option<RawParam>,
    pub theta1: Option<RawParam>,
    pub theta2: Option<RawParam>,
    pub wheel_speed: Option<RawParam>,
    pub expect_contact: Option<bool>,
    pub fn_max_limit: Option<f64>,
    pub fn_min_limit: Option<f64>,
    pub target_p_loss: Option<f64>,
    pub target_p_over: Option<f64>,
    pub target_p_under: Option<f64>,
    pub length: Option<f64>,
    pub feed_speed: Option<f64>,
    pub m1: Option<RawParam>,
    pub m2: Option<RawParam>,
    pub k1: Option<RawParam>,
    pub k2: Option<RawParam>,
    pub d1: Option<RawParam>,
    pub d2: Option<RawParam>,
}

#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawTargets {
    pub segment_p_loss: Option<f64>,
    pub segment_p_over: Option<f64>,
    pub segment_p_under: Option<f64>,
    pub part_scrap: Option<f64>,
    /// The part's share with its finished surface out of the band (`[surface]`).
    pub part_band: Option<f64>,
}

#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawTolerances {
    pub placement: Option<RawParam>,
    pub casting: Option<RawCasting>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawCasting {
    pub marginal: Option<RawParam>,
    pub nodes: Option<Vec<RawParam>>,
    pub correlation: Option<f64>,
}

/// `solver.time_step`: seconds, or a word (only `"auto"` is valid; the
/// validation says so with the file and key).
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum RawTimeStep {
    Seconds(f64),
    Word(String),
}

impl<'de> Deserialize<'de> for RawTimeStep {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct TimeStepVisitor;
        impl Visitor<'_> for TimeStepVisitor {
            type Value = RawTimeStep;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a time step in seconds (for example 1.0e-4) or \"auto\"")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<RawTimeStep, E> {
                Ok(RawTimeStep::Seconds(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<RawTimeStep, E> {
                Ok(RawTimeStep::Seconds(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<RawTimeStep, E> {
                Ok(RawTimeStep::Seconds(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<RawTimeStep, E> {
                Ok(RawTimeStep::Word(v.to_string()))
            }
        }
        d.deserialize_any(TimeStepVisitor)
    }
}
