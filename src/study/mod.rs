//! Study files: TOML → raw structs ([`raw`]) → a validated [`Study`] with every
//! unit converted to SI once, here. Also turns one variant's sampled inputs
//! into the [`VariantModel`] the engines integrate.

mod diagnose;
mod names;
pub(crate) use diagnose::format_number;
pub use names::holds_unprintable;
pub mod belt_life;
mod distribution;
pub mod edit;
mod error;
pub mod keys;
mod plausibility;
mod raw;
pub mod surface;
mod time_step;
mod validate;

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::model::{self, Geometry, Harmonic, Machine, Robot, Segment, VariantModel};

pub use distribution::{normal_cdf, normal_quantile, Design, Distribution, Estimator};
pub use error::StudyError;
pub use time_step::{SegmentLinearisation, StepSizeReport, AUTO_STEP_LIMIT, STEP_WARNING_MARK};

/// The largest study file read, bytes: a study is a few kilobytes of TOML.
pub const MAX_STUDY_BYTES: u64 = 1 << 20;

/// The bytes of a study file: a regular file of at most [`MAX_STUDY_BYTES`]
/// (never a device, a FIFO or a folder; never more than that limit read).
fn read_study_bytes(path: &Path) -> Result<Vec<u8>, StudyError> {
    use std::io::Read;
    let read_err = |source| StudyError::Read {
        file: path.to_path_buf(),
        source,
    };
    let refuse = |why: String| read_err(std::io::Error::new(std::io::ErrorKind::InvalidInput, why));
    let meta = std::fs::metadata(path).map_err(read_err)?;
    if !meta.is_file() {
        return Err(refuse("not a regular file".into()));
    }
    if meta.len() > MAX_STUDY_BYTES {
        return Err(refuse(format!(
            "{} bytes, more than the {MAX_STUDY_BYTES} a study file may have",
            meta.len()
        )));
    }
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_STUDY_BYTES + 1).read_to_end(&mut bytes))
        .map_err(read_err)?;
    if bytes.len() as u64 > MAX_STUDY_BYTES {
        return Err(refuse(format!("grew past {MAX_STUDY_BYTES} bytes while read")));
    }
    Ok(bytes)
}

/// A model parameter: a fixed value or an index into [`Study::inputs`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Param {
    Fixed(f64),
    Input(usize),
}

impl Param {
    /// Its value for one variant's sampled inputs.
    #[inline]
    pub fn value(&self, sample: &[f64]) -> f64 {
        match *self {
            Param::Fixed(v) => v,
            Param::Input(i) => sample[i],
        }
    }
}

/// What kind of sampled input a column of the sample is.
#[derive(Clone, Debug, PartialEq)]
pub enum InputKind {
    /// An uncertain scalar with its own marginal.
    Scalar(Distribution),
    /// One node of the casting-offset field (copula-correlated with its neighbours).
    CastingNode(Distribution),
    /// A phase, uniform on [0, 2π), rad.
    Phase,
}

/// A Gaussian copula over some scalar inputs: their standard normal scores
/// are mixed by the Cholesky factor of the normal correlation matrix that
/// gives the requested Spearman rank correlations (r = 2·sin(π·ρs/6)), then
/// mapped back through Φ and each input's own inverse CDF, so every
/// marginal stays the one the study states.
#[derive(Clone, Debug, PartialEq)]
pub struct InputCopula {
    /// Indices into `Study::inputs` of the correlated inputs.
    pub dims: Vec<usize>,
    /// Lower-triangular Cholesky factor, row-major, `dims.len()` squared.
    pub cholesky: Vec<f64>,
    /// The requested rank correlations: (input a, input b, ρs).
    pub pairs: Vec<(usize, usize, f64)>,
}

/// One sampled input: its key path in the study, its SI unit and its law.
#[derive(Clone, Debug, PartialEq)]
pub struct Input {
    pub key: String,
    pub unit: &'static str,
    pub kind: InputKind,
    /// The law as the study file states it, in the file's unit (deg, Hz,
    /// m, ...), for reports; `None` for phases.
    pub stated: Option<(Distribution, &'static str)>,
}

impl Input {
    /// The value used for nominal (deterministic) evaluations; phases are 0.
    pub fn nominal(&self) -> f64 {
        match &self.kind {
            InputKind::Scalar(d) | InputKind::CastingNode(d) => d.nominal(),
            InputKind::Phase => 0.0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotSpec {
    pub m1: Param,
    pub m2: Param,
    pub k1: Param,
    pub k2: Param,
    pub d1: Param,
    pub d2: Param,
}

#[derive(Clone, Debug, PartialEq)]
pub struct HarmonicSpec {
    /// λi, N.
    pub amplitude: Param,
    /// fi, Hz.
    pub frequency: Param,
    /// ψi, rad (an input of kind Phase).
    pub phase: Param,
}

#[derive(Clone, Debug, PartialEq)]
pub struct MachineSpec {
    pub ms: Param,
    pub ks: Param,
    pub ds: Param,
    pub kt: Param,
    pub dt: Param,
    pub contact_exponent: Param,
    pub s0: Param,
    pub eccentricity: Param,
    /// φ0, rad (an input of kind Phase).
    pub eccentricity_phase: Param,
    pub kappa: Param,
    /// cr, m/Hz².
    pub radius_growth: Param,
    pub mu: Param,
    /// m/s.
    pub belt_speed: Option<Param>,
    /// Kp, m²/N.
    pub preston: Option<Param>,
    pub harmonics: Vec<HarmonicSpec>,
}

impl MachineSpec {
    /// Preston's rate Kp·v_belt for one variant's sampled inputs (m²/N ·
    /// m/s), `None` without a Preston coefficient: `removal` is it times
    /// `impulse` (docs/model.md §9).
    pub fn removal_rate(&self, sample: &[f64]) -> Option<f64> {
        match (self.preston, self.belt_speed) {
            (Some(kp), Some(v)) => Some(kp.value(sample) * v.value(sample)),
            _ => None,
        }
    }

    /// The sampled inputs (indices into a sample) that
    /// [`MachineSpec::removal_rate`] reads.
    pub fn removal_rate_inputs(&self) -> Vec<usize> {
        [self.preston, self.belt_speed]
            .into_iter()
            .flatten()
            .filter_map(|p| match p {
                Param::Input(i) => Some(i),
                Param::Fixed(_) => None,
            })
            .collect()
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct SegmentSpec {
    pub name: String,
    /// The file's duration Tj, s.
    pub duration: f64,
    /// Integration steps nj = round(Tj/Δt) ≥ 1.
    pub steps: usize,
    /// m.
    pub delta_start: Param,
    /// m.
    pub delta_end: Param,
    /// rad.
    pub alpha: Param,
    pub theta1: Param,
    pub theta2: Param,
    /// f, Hz.
    pub wheel_speed: Param,
    pub expect_contact: bool,
    /// Largest acceptable normal force, N (`p_over` is the share above it).
    pub fn_max_limit: Option<f64>,
    /// Smallest acceptable normal force, N (`p_under` is the share below
    /// it); only on contact segments.
    pub fn_min_limit: Option<f64>,
    /// The plant's largest acceptable shares on this segment.
    pub targets: SegmentTargets,
    pub robot: RobotSpec,
}

/// A segment's targets: the largest acceptable share of variants that lose
/// contact, exceed `fn_max_limit` or fall below `fn_min_limit` there
/// (`None`: no target).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SegmentTargets {
    pub p_loss: Option<f64>,
    pub p_over: Option<f64>,
    pub p_under: Option<f64>,
}

/// The sampled input key of casting node `k`: `tolerances.casting.node[k]`.
pub fn casting_node_key(k: usize) -> String {
    format!("{CASTING_NODE_PREFIX}{k}]")
}

/// The casting node a sampled input key names (the inverse of
/// [`casting_node_key`]); `None` for every other input.
pub fn casting_node_of(key: &str) -> Option<usize> {
    key.strip_prefix(CASTING_NODE_PREFIX)?.strip_suffix(']')?.parse().ok()
}

const CASTING_NODE_PREFIX: &str = "tolerances.casting.node[";

/// The casting offset field: one parameter per segment-boundary node (m),
/// plus the global placement offset (m). Node `k` sits at the start of
/// segment `k` (the end of segment `k − 1`); the last at the path's end.
#[derive(Clone, Debug, PartialEq)]
pub struct CastingSpec {
    pub nodes: Vec<Param>,
    /// Copula correlation between neighbouring nodes.
    pub correlation: f64,
    pub placement: Param,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Solver {
    /// Δt, s.
    pub time_step: f64,
    /// Warm-up steps before segment 0.
    pub warmup_steps: usize,
    /// The file's warm-up time, s (its steps follow from the time step).
    pub warmup: f64,
    /// Divergence bound on |q|, m.
    pub max_displacement: f64,
    /// How the time step is set.
    pub step_rule: StepRule,
}

/// How a study's time step is set, docs/model.md §8.
#[derive(Clone, Debug, PartialEq)]
pub enum StepRule {
    /// By the study file or the command line.
    Fixed,
    /// `time_step = "auto"`: the largest step of [`Study::auto_ladder`]
    /// whose estimated discretisation error of every reported statistic is
    /// at most `accuracy` times its Monte Carlo half-width. Until a pilot
    /// has chosen (`chosen`), `time_step` holds the ladder's top.
    Auto { accuracy: f64, chosen: Option<ChosenStep> },
}

/// What the pilot of `time_step = "auto"` measured and chose.
#[derive(Clone, Debug, PartialEq)]
pub struct ChosenStep {
    /// Variants of the pilot (the run's first ones, same seed).
    pub pilot_variants: u64,
    /// Variant-steps the pilot integrated, and its wall-clock seconds.
    pub pilot_variant_steps: u64,
    pub pilot_seconds: f64,
    /// The variant count the half-widths were computed for.
    pub run_variants: u64,
    /// Every time step the pilot judged, coarsest first, with its worst
    /// error as a share of the half-width.
    pub levels: Vec<StepLevel>,
    /// False when no step of the ladder met the accuracy (the finest judged
    /// is used).
    pub reached: bool,
}

/// One time step judged by the pilot (against its half).
#[derive(Clone, Debug, PartialEq)]
pub struct StepLevel {
    /// s.
    pub time_step: f64,
    /// The largest estimated error over the statistics, as a share of its
    /// expected Monte Carlo half-width.
    pub worst_ratio: f64,
    /// The statistic with that error, for example "p_loss of 'front-face'".
    pub worst: String,
}

/// The SHA-256 of `bytes` if it is the `recorded` one, else the error that
/// the study `file` changed since the run.
fn recorded_hash(file: &Path, bytes: &[u8], recorded: &str) -> Result<String, StudyError> {
    let hash = format!("{:x}", Sha256::digest(bytes));
    if hash != recorded {
        return Err(StudyError::Changed {
            file: file.to_path_buf(),
            recorded: recorded.to_string(),
        });
    }
    Ok(hash)
}

/// SHA-256 of a canonical rendering of TOML text's values: tables with
/// their keys sorted, every value typed and exact (floats by their bits), so
/// that comments, blank lines, key order and number spelling (`1e-3`,
/// `0.001`) do not change it. `None` when the text is not TOML.
pub fn content_sha256(text: &str) -> Option<String> {
    let value: toml::Table = toml::from_str(text).ok()?;
    let mut canonical = String::new();
    canonical_table(&value, &mut canonical);
    Some(format!("{:x}", Sha256::digest(canonical.as_bytes())))
}

fn canonical_table(table: &toml::Table, out: &mut String) {
    let mut keys: Vec<&String> = table.keys().collect();
    keys.sort();
    out.push('{');
    for key in keys {
        out.push_str(&format!("{key:?}="));
        canonical_value(&table[key.as_str()], out);
        out.push(',');
    }
    out.push('}');
}

fn canonical_value(value: &toml::Value, out: &mut String) {
    use toml::Value;
    match value {
        Value::String(s) => out.push_str(&format!("s{s:?}")),
        Value::Integer(i) => out.push_str(&format!("i{i}")),
        Value::Float(f) => out.push_str(&format!("f{:016x}", f.to_bits())),
        Value::Boolean(b) => out.push_str(&format!("b{b}")),
        Value::Datetime(d) => out.push_str(&format!("d{d}")),
        Value::Array(items) => {
            out.push('[');
            for item in items {
                canonical_value(item, out);
                out.push(',');
            }
            out.push(']');
        }
        Value::Table(t) => canonical_table(t, out),
    }
}

/// `solver.accuracy` when `time_step = "auto"` does not give it.
pub const DEFAULT_ACCURACY: f64 = 0.1;

/// A validated study, SI units throughout.
#[derive(Clone, Debug, PartialEq)]
pub struct Study {
    pub file: PathBuf,
    /// SHA-256 of the study file's bytes, hex.
    pub hash: String,
    /// SHA-256 of the study's content: every key and value, comments and
    /// layout aside ([`content_sha256`]). What protects finished results.
    pub content_hash: String,
    /// The study file's text, embedded in every results file.
    pub text: String,
    pub name: String,
    pub description: String,
    pub seed: u64,
    pub variants: u64,
    /// Sampling design (`--sampling` overrides it).
    pub sampling: Design,
    /// Estimator of the shares (`--estimator` overrides it).
    pub estimator: Estimator,
    pub solver: Solver,
    pub machine: MachineSpec,
    pub segments: Vec<SegmentSpec>,
    pub casting: CastingSpec,
    /// `[surface]`: the finished surface along the path (docs/model.md §16).
    pub surface: Option<surface::SurfaceSpec>,
    /// `[belt_life]`: the belt's wear with the parts ground (docs/model.md §17).
    pub belt_life: Option<belt_life::BeltLifeSpec>,
    /// The wear of the belt-life stage this study is at (none: a new belt).
    pub wear: belt_life::Wear,
    /// Every sampled input, in draw order.
    pub inputs: Vec<Input>,
    /// Rank correlations between named scalar inputs (Gaussian copula).
    pub copula: Option<InputCopula>,
    /// The plant's largest acceptable share of scrap parts (`[targets]`).
    pub part_scrap_target: Option<f64>,
    /// `targets.part_band`: the part's share out of the finished surface's band.
    pub part_band_target: Option<f64>,
    /// Every key the file gave with a unit, and that unit as the file
    /// states it (deg, Hz, m, s, ...): for axes and tables in those units.
    pub key_units: Vec<(String, &'static str)>,
    /// Warnings found at load (for example a step size close to the limit).
    pub warnings: Vec<String>,
}

impl Study {
    /// Reads and validates a study file.
    pub fn load(path: &Path) -> Result<Study, StudyError> {
        let bytes = read_study_bytes(path)?;
        let hash = format!("{:x}", Sha256::digest(&bytes));
        Self::from_bytes(path, bytes, hash)
    }

    /// Loads `path` only if its SHA-256 is `sha256`, checked before the
    /// text is parsed (a results folder names its study file; whatever that
    /// names, nothing but the recorded study is read as one).
    pub fn load_recorded(path: &Path, sha256: &str) -> Result<Study, StudyError> {
        let bytes = read_study_bytes(path)?;
        let hash = recorded_hash(path, &bytes, sha256)?;
        Self::from_bytes(path, bytes, hash)
    }

    /// The study a results file embeds (`grindmc.study_toml`), only if its
    /// SHA-256 is the recorded `sha256`; `file` names it in messages.
    pub fn from_recorded_text(file: &Path, text: &str, sha256: &str) -> Result<Study, StudyError> {
        let hash = recorded_hash(file, text.as_bytes(), sha256)?;
        Self::parse(file, text, hash)
    }

    /// Validates a study file's bytes whose SHA-256 is `hash`.
    fn from_bytes(path: &Path, bytes: Vec<u8>, hash: String) -> Result<Study, StudyError> {
        let text = String::from_utf8(bytes).map_err(|e| StudyError::Syntax {
            file: path.to_path_buf(),
            line: 1,
            column: 1,
            message: format!("the file is not UTF-8 text: {e}"),
        })?;
        Self::parse(path, &text, hash)
    }

    /// Validates study text; `file` is used in messages.
    pub fn parse(file: &Path, text: &str, hash: String) -> Result<Study, StudyError> {
        validate::parse_and_validate(file, text, hash)
    }

    /// The unit of `key` as the study file states it, where the key was read.
    pub fn unit_of(&self, key: &str) -> Option<&'static str> {
        self.key_units.iter().find(|(k, _)| k == key).map(|(_, u)| *u)
    }

    /// True when the study sets any target (`[targets]` or a segment's own).
    pub fn has_targets(&self) -> bool {
        self.part_scrap_target.is_some()
            || self.part_band_target.is_some()
            || self
                .segments
                .iter()
                .any(|s| s.targets.p_loss.or(s.targets.p_over).or(s.targets.p_under).is_some())
    }

    /// The same study integrated with time step `time_step` (s): every
    /// segment's steps and the warm-up's follow, and the step is checked as
    /// the file's would be. The step rule is kept.
    pub fn at_time_step(&self, time_step: f64) -> Result<Study, StudyError> {
        time_step::restep(self, time_step)
    }

    /// The study with a fixed time step (`--time-step SECONDS`).
    pub fn with_fixed_time_step(&self, time_step: f64) -> Result<Study, StudyError> {
        let mut fixed = self.at_time_step(time_step)?;
        fixed.solver.step_rule = StepRule::Fixed;
        Ok(fixed)
    }

    /// The study with `time_step = "auto"` at `accuracy` (`--time-step auto`),
    /// at the top of its ladder until a pilot chooses.
    pub fn with_auto_time_step(&self, accuracy: Option<f64>) -> Result<Study, StudyError> {
        let accuracy = match (&self.solver.step_rule, accuracy) {
            (_, Some(a)) => a,
            (StepRule::Auto { accuracy, .. }, None) => *accuracy,
            (StepRule::Fixed, None) => DEFAULT_ACCURACY,
        };
        let mut auto = self.at_time_step(self.auto_top()?)?;
        auto.solver.step_rule = StepRule::Auto { accuracy, chosen: None };
        Ok(auto)
    }

    /// The time steps `time_step = "auto"` chooses from, coarsest first:
    /// `Δt0 / 2^k`, where `Δt0 = g/m` is the largest whole fraction of `g`,
    /// the greatest common divisor of the segment durations (to 1 µs), that
    /// keeps `ωmax·Δt0 <= 0.3` (docs/model.md §8). Every step divides every
    /// segment's duration.
    pub fn auto_ladder(&self) -> Vec<f64> {
        time_step::auto_ladder(self)
    }

    /// The ladder's top, or the error that there is none (the coarsest
    /// stable step gives more steps per variant than allowed).
    pub fn auto_top(&self) -> Result<f64, StudyError> {
        time_step::auto_top(self)
    }

    /// Integration steps per variant, warm-up included.
    pub fn steps_per_variant(&self) -> u64 {
        self.solver.warmup_steps as u64 + self.recorded_steps()
    }

    /// Recorded steps over the whole path.
    pub(crate) fn recorded_steps(&self) -> u64 {
        self.segments.iter().map(|s| s.steps as u64).sum()
    }

    /// The nominal inputs: every distribution at its nominal value, phases 0.
    pub fn nominal_sample(&self) -> Vec<f64> {
        self.inputs.iter().map(Input::nominal).collect()
    }

    /// Path time at the start of each segment and at the path's end, s.
    pub(crate) fn segment_times(&self) -> Vec<f64> {
        let mut steps = 0u64;
        let mut times = vec![0.0];
        for seg in &self.segments {
            steps += seg.steps as u64;
            times.push(steps as f64 * self.solver.time_step);
        }
        times
    }

    /// The robot parameters of segment `j` for one variant.
    pub fn robot(&self, j: usize, sample: &[f64]) -> Robot {
        let r = &self.segments[j].robot;
        Robot {
            m1: r.m1.value(sample),
            m2: r.m2.value(sample),
            k1: r.k1.value(sample),
            k2: r.k2.value(sample),
            d1: r.d1.value(sample),
            d2: r.d2.value(sample),
        }
    }

    /// The machine parameters of one variant.
    pub fn machine(&self, sample: &[f64]) -> Machine {
        let m = &self.machine;
        Machine {
            ms: m.ms.value(sample),
            ks: m.ks.value(sample),
            ds: m.ds.value(sample),
            kt: m.kt.value(sample) * self.wear.kt_factor,
            dt: m.dt.value(sample),
            exponent: m.contact_exponent.value(sample),
            s0: m.s0.value(sample),
            eccentricity: m.eccentricity.value(sample),
            kappa: m.kappa.value(sample),
            mu: m.mu.value(sample),
            harmonics: m
                .harmonics
                .iter()
                .map(|h| Harmonic {
                    amplitude: h.amplitude.value(sample),
                    omega: std::f64::consts::TAU * h.frequency.value(sample),
                    phase: h.phase.value(sample),
                })
                .collect(),
            removal_rate: self.removal_rate(sample),
        }
    }

    /// Kp·v_belt of one variant at the study's belt-life stage, m³/(N·s)
    /// (`None` without a Preston coefficient).
    pub fn removal_rate(&self, sample: &[f64]) -> Option<f64> {
        self.machine.removal_rate(sample).map(|r| r * self.wear.preston_factor)
    }

    /// Contact geometry of segment `j` for one variant.
    pub fn geometry(&self, j: usize, sample: &[f64]) -> Geometry {
        let s = &self.segments[j];
        model::contact_geometry(
            s.alpha.value(sample),
            s.theta1.value(sample),
            s.theta2.value(sample),
            self.machine.mu.value(sample),
        )
    }

    /// Casting offset c at boundary node `k` including the placement offset, m.
    fn casting_offset(&self, k: usize, sample: &[f64]) -> f64 {
        self.casting.nodes[k].value(sample) + self.casting.placement.value(sample)
    }

    /// Static part of δeff at the start of segment `j`, and at its end, m.
    pub fn delta_static(&self, j: usize, sample: &[f64]) -> (f64, f64) {
        let s = &self.segments[j];
        let f = s.wheel_speed.value(sample);
        let growth = self.machine.radius_growth.value(sample) * f * f;
        // A worn belt is thinner: the wheel's surface recedes by the shift;
        // a compensated program adds its infeed.
        let infeed = self.wear.infeed.get(j).copied().unwrap_or(0.0);
        let worn = growth - self.wear.delta_shift + infeed;
        (
            s.delta_start.value(sample) + self.casting_offset(j, sample) + worn,
            s.delta_end.value(sample) + self.casting_offset(j + 1, sample) + worn,
        )
    }

    /// Everything one variant needs for the integration, docs/model.md §5–7.
    pub fn variant_model(&self, sample: &[f64]) -> VariantModel {
        let time_step = self.solver.time_step;
        let machine = self.machine(sample);
        let phi0 = self.machine.eccentricity_phase.value(sample);
        let mut segments = Vec::with_capacity(self.segments.len());
        let mut steps_done = 0u64;
        let mut phase = phi0;
        for (j, spec) in self.segments.iter().enumerate() {
            let omega = std::f64::consts::TAU * spec.wheel_speed.value(sample);
            let (d0, d1) = self.delta_static(j, sample);
            let duration = spec.steps as f64 * time_step;
            segments.push(Segment {
                steps: spec.steps,
                t_start: steps_done as f64 * time_step,
                robot: self.robot(j, sample),
                geometry: self.geometry(j, sample),
                omega,
                phase_start: phase,
                delta_start: d0,
                delta_rate: (d1 - d0) / duration,
            });
            // Accumulated modulo 2π so the angle stays small over long paths.
            phase = (phase + omega * duration).rem_euclid(std::f64::consts::TAU);
            steps_done += spec.steps as u64;
        }
        let first = &segments[0];
        let warmup_time = self.solver.warmup_steps as f64 * time_step;
        let warmup = Segment {
            steps: self.solver.warmup_steps,
            t_start: -warmup_time,
            phase_start: phi0 - first.omega * warmup_time,
            delta_rate: 0.0,
            ..first.clone()
        };
        VariantModel {
            machine,
            segments,
            warmup,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::content_sha256;

    #[test]
    fn the_content_hash_ignores_comments_layout_order_and_number_spelling() {
        let a = content_sha256("[study]\nname = \"x\"\nseed = 1\n[solver]\ntime_step = 1e-4\n").unwrap();
        let same = "# a comment\n[solver]\ntime_step   = 0.0001 # s\n\n[study]\nseed = 1\nname = 'x'\n";
        assert_eq!(content_sha256(same).unwrap(), a);
        for changed in [
            "[study]\nname = \"x\"\nseed = 2\n[solver]\ntime_step = 1e-4\n",
            "[study]\nname = \"x\"\nseed = 1\n[solver]\ntime_step = 2e-4\n",
            "[study]\nname = \"y\"\nseed = 1\n[solver]\ntime_step = 1e-4\n",
            "[study]\nname = \"x\"\nseed = 1\n[solver]\ntime_step = 1e-4\nwarmup = 0.0\n",
            // A string is not the number it spells.
            "[study]\nname = \"x\"\nseed = \"1\"\n[solver]\ntime_step = 1e-4\n",
        ] {
            assert_ne!(content_sha256(changed).unwrap(), a, "{changed}");
        }
        // Arrays keep their order: the segments are a sequence.
        assert_ne!(
            content_sha256("a = [1, 2]").unwrap(),
            content_sha256("a = [2, 1]").unwrap()
        );
        assert!(content_sha256("not = = toml").is_none());
    }
}
