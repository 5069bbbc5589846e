//! Validation of a parsed study file, table by table: every check names the
//! file, the key path, the value and what is allowed. Units are converted
//! to SI here and only here. TOML errors are explained in `diagnose`, the
//! time-step rules live in `time_step`.

use std::path::Path;

use super::diagnose::{deserialize_error, format_bound, format_number, line_column, nearest, unit_suffix_hint};
use super::keys::{self, Fallback, Quantity, Rule};
use super::names::{self, quoted_name};
use super::raw::{RawCorrelation, RawDist, RawParam, RawSegment, RawStudy, RawTimeStep};
use super::time_step::{
    auto_top, check_step_count, check_step_size, check_time_step_range, restep, MAX_TIME_STEP, MIN_TIME_STEP,
};
use super::{normal_cdf, Distribution};
use super::{
    CastingSpec, HarmonicSpec, Input, InputCopula, InputKind, MachineSpec, Param, RobotSpec, SegmentSpec,
    SegmentTargets, Solver, StepRule, Study, StudyError, DEFAULT_ACCURACY,
};

fn format_raw(raw: &RawParam) -> String {
    match raw {
        RawParam::Number(x) => format_number(*x),
        RawParam::Dist(d) => {
            let mut parts = vec![format!("dist = \"{}\"", d.dist)];
            for (name, v) in dist_fields(d) {
                if let Some(v) = v {
                    parts.push(format!("{name} = {v}"));
                }
            }
            format!("{{ {} }}", parts.join(", "))
        }
    }
}

fn dist_fields(d: &RawDist) -> [(&'static str, Option<f64>); 8] {
    [
        ("value", d.value),
        ("mean", d.mean),
        ("sd", d.sd),
        ("min", d.min),
        ("max", d.max),
        ("mode", d.mode),
        ("median", d.median),
        ("sigma", d.sigma),
    ]
}

const DISTRIBUTIONS: [(&str, &[&str]); 6] = [
    ("fixed", &["value"]),
    ("normal", &["mean", "sd"]),
    ("truncated_normal", &["mean", "sd", "min", "max"]),
    ("uniform", &["min", "max"]),
    ("triangular", &["min", "mode", "max"]),
    ("lognormal", &["median", "sigma"]),
];

/// The range a parameter's samples reach: the support of a bounded
/// distribution; of a normal or lognormal (unbounded) the quantiles
/// 1e-9 and 1 - 1e-9 (one sample in a billion lies outside), with a
/// lognormal's support kept open at 0.
fn plausible_range(dist: &Distribution) -> (f64, f64) {
    const TAIL: f64 = 1e-9;
    let (lo, hi) = dist.support();
    match dist {
        Distribution::Normal { .. } | Distribution::LogNormal { .. } => {
            (lo.max(dist.quantile(TAIL)), hi.min(dist.quantile(1.0 - TAIL)))
        }
        _ => (lo, hi),
    }
}

struct Builder<'a> {
    file: &'a Path,
    inputs: Vec<Input>,
    /// Every key read with a unit, and that unit as the file states it.
    units: Vec<(String, &'static str)>,
}

impl Builder<'_> {
    fn invalid(&self, key: &str, value: String, allowed: String) -> StudyError {
        StudyError::Invalid {
            file: self.file.to_path_buf(),
            key: key.to_string(),
            value,
            allowed,
        }
    }

    /// Converts a raw scalar into a distribution in file units, checking its parameters.
    // `!(a < b)` on purpose: NaN limits must fail these checks too.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    fn distribution(&self, key: &str, raw: &RawParam) -> Result<Distribution, StudyError> {
        let shown = format_raw(raw);
        let d = match raw {
            RawParam::Number(x) => {
                if !x.is_finite() {
                    return Err(self.invalid(key, shown, "must be a finite number".into()));
                }
                return Ok(Distribution::Fixed(*x));
            }
            RawParam::Dist(d) => d,
        };
        let names: Vec<&str> = DISTRIBUTIONS.iter().map(|(n, _)| *n).collect();
        let Some((_, needed)) = DISTRIBUTIONS.iter().find(|(n, _)| *n == d.dist) else {
            let hint = nearest(&d.dist, names.iter().copied())
                .map(|n| format!(" (did you mean \"{n}\"?)"))
                .unwrap_or_default();
            return Err(self.invalid(
                &format!("{key}.dist"),
                format!("\"{}\"", d.dist),
                format!("unknown distribution{hint}; allowed: {}", names.join(", ")),
            ));
        };
        for (name, value) in dist_fields(d) {
            match (needed.contains(&name), value) {
                (true, None) => {
                    return Err(self.invalid(
                        key,
                        shown,
                        format!("a {} distribution needs {}", d.dist, needed.join(", ")),
                    ))
                }
                (false, Some(_)) => {
                    return Err(self.invalid(
                        key,
                        shown,
                        format!(
                            "`{name}` does not belong to a {} distribution, which takes {}",
                            d.dist,
                            needed.join(", ")
                        ),
                    ))
                }
                (_, Some(v)) if !v.is_finite() => {
                    return Err(self.invalid(
                        &format!("{key}.{name}"),
                        format_number(v),
                        "must be a finite number".into(),
                    ))
                }
                _ => {}
            }
        }
        let get = |v: Option<f64>| v.unwrap_or(f64::NAN);
        let bad = |allowed: &str| Err(self.invalid(key, shown.clone(), allowed.to_string()));
        match d.dist.as_str() {
            "fixed" => Ok(Distribution::Fixed(get(d.value))),
            "normal" => {
                let (mean, sd) = (get(d.mean), get(d.sd));
                if sd <= 0.0 {
                    return bad("sd must be > 0");
                }
                Ok(Distribution::Normal { mean, sd })
            }
            "truncated_normal" => {
                let (mean, sd, min, max) = (get(d.mean), get(d.sd), get(d.min), get(d.max));
                if sd <= 0.0 {
                    return bad("sd must be > 0");
                }
                if !(min < max) {
                    return bad("min must be < max");
                }
                if !(min <= mean && mean <= max) {
                    return bad("the limits must lie around the nominal: min <= mean <= max");
                }
                if normal_cdf((max - mean) / sd) - normal_cdf((min - mean) / sd) < 1e-9 {
                    return bad("the limits leave almost no probability between them: widen them or raise sd");
                }
                Ok(Distribution::TruncatedNormal { mean, sd, min, max })
            }
            "uniform" => {
                let (min, max) = (get(d.min), get(d.max));
                if !(min < max) {
                    return bad("min must be < max");
                }
                Ok(Distribution::Uniform { min, max })
            }
            "triangular" => {
                let (min, mode, max) = (get(d.min), get(d.mode), get(d.max));
                if !(min < max) {
                    return bad("min must be < max");
                }
                if !(min <= mode && mode <= max) {
                    return bad("the limits must lie around the nominal: min <= mode <= max");
                }
                Ok(Distribution::Triangular { min, mode, max })
            }
            "lognormal" => {
                let (median, sigma) = (get(d.median), get(d.sigma));
                if median <= 0.0 {
                    return bad("median must be > 0");
                }
                if sigma <= 0.0 {
                    return bad("sigma (the sd of ln x) must be > 0");
                }
                Ok(Distribution::LogNormal { median, sigma })
            }
            _ => unreachable!("checked against DISTRIBUTIONS above"),
        }
    }

    /// Validates the quantity `q` (at `key`: `q.key` with its index) against
    /// its rule (in file units), converts it to SI, and registers it as an
    /// input when it is uncertain.
    fn param_at(&mut self, q: &Quantity, key: &str, raw: &RawParam) -> Result<Param, StudyError> {
        let (unit, si_unit, factor, rule) = (q.unit, q.si, q.factor, q.rule);
        let dist = self.distribution(key, raw)?;
        self.units.push((key.to_string(), unit));
        let (support, reach) = (dist.support(), plausible_range(&dist));
        if !rule.admits(support, reach) {
            let why = if dist.is_fixed() {
                rule.describe(unit)
            } else {
                format!(
                    "{} for every sample, and this distribution's support is [{}, {}] (reaching [{}, {}] short of one sample in a billion); use limits inside the allowed range (truncated_normal, uniform, triangular{})",
                    rule.describe(unit),
                    format_bound(support.0),
                    format_bound(support.1),
                    format_bound(reach.0),
                    format_bound(reach.1),
                    if rule.bounds().0 > 0.0 || matches!(rule, Rule::Positive(_)) { ", lognormal" } else { "" }
                )
            };
            let hint = rule.unit_hint(unit, support, reach);
            return Err(self.invalid(key, format_raw(raw), format!("{why}{hint}")));
        }
        let stated = (dist.clone(), unit);
        let dist = dist.scaled(factor);
        Ok(match dist {
            Distribution::Fixed(v) => Param::Fixed(v),
            dist => {
                let param = self.push(key, si_unit, InputKind::Scalar(dist));
                if let Some(input) = self.inputs.last_mut() {
                    input.stated = Some(stated);
                }
                param
            }
        })
    }

    /// [`Builder::param_at`] of a key without an index.
    fn param(&mut self, q: &Quantity, raw: &RawParam) -> Result<Param, StudyError> {
        self.param_at(q, q.key, raw)
    }

    /// A quantity with a default value, where the file leaves it out.
    fn optional(&mut self, q: &Quantity, raw: Option<&RawParam>) -> Result<Param, StudyError> {
        match (raw, q.fallback) {
            (Some(raw), _) => self.param(q, raw),
            (None, Fallback::Value(default)) => Ok(Param::Fixed(default)),
            (None, _) => Err(StudyError::Missing {
                file: self.file.to_path_buf(),
                key: q.key.to_string(),
                allowed: "this key is required (docs/study-keys.md)".to_string(),
            }),
        }
    }

    fn push(&mut self, key: &str, unit: &'static str, kind: InputKind) -> Param {
        let stated = match &kind {
            InputKind::Scalar(d) | InputKind::CastingNode(d) => Some((d.clone(), unit)),
            InputKind::Phase => None,
        };
        self.inputs.push(Input {
            key: key.to_string(),
            unit,
            kind,
            stated,
        });
        Param::Input(self.inputs.len() - 1)
    }
}

/// Parses TOML text into a validated study.
pub(super) fn parse_and_validate(file: &Path, text: &str, hash: String) -> Result<Study, StudyError> {
    let de = toml::Deserializer::parse(text).map_err(|e| {
        let (line, column) = e.span().map_or((1, 1), |s| line_column(text, s.start));
        let mut message = e.message().trim().to_string();
        if let Some(hint) = e.span().and_then(|s| unit_suffix_hint(text, s.start)) {
            message = hint;
        }
        StudyError::Syntax {
            file: file.to_path_buf(),
            line,
            column,
            message,
        }
    })?;
    let raw: RawStudy = serde_path_to_error::deserialize(de).map_err(|e| deserialize_error(file, text, e))?;
    let content_hash = super::content_sha256(text).unwrap_or_else(|| hash.clone());
    build(file, raw, hash, content_hash, text)
}

fn build(file: &Path, raw: RawStudy, hash: String, content_hash: String, text: &str) -> Result<Study, StudyError> {
    let mut b = Builder {
        file,
        inputs: Vec::new(),
        units: Vec::new(),
    };
    // The order of the tables is the order of the sampled inputs: keep it.
    let (name, variants) = study_table(&b, &raw)?;
    let solver = solver_table(&b, &raw)?;
    let robot = robot_table(&mut b, &raw)?;
    let mut machine = machine_table(&mut b, &raw)?;
    let segments = path_table(&mut b, &raw, solver.time_step, &robot)?;
    let casting = tolerances_table(&mut b, &raw, segments.len())?;
    let mut keys = super::surface::Keys {
        file,
        units: &mut b.units,
    };
    let surface = super::surface::surface_table(&mut keys, &raw, &machine, &segments)?;
    let belt_life = super::belt_life::belt_life_table(&keys, &raw)?;
    let part_band_target = match (share_target(&b, "targets.part_band", raw.targets.part_band)?, &surface) {
        (Some(t), None) => {
            return Err(b.invalid(
                "targets.part_band",
                format_number(t),
                "the finished surface's band is judged only with a [surface] table (docs/study-file.md)".into(),
            ))
        }
        (t, _) => t,
    };
    push_phases(&mut b, &mut machine);
    let mut study = Study {
        file: file.to_path_buf(),
        hash,
        content_hash,
        text: text.to_string(),
        name,
        description: raw.study.description.clone(),
        seed: raw.study.seed.unwrap_or(1),
        variants,
        sampling: raw.study.sampling.unwrap_or_default(),
        estimator: raw.study.estimator.unwrap_or_default(),
        solver,
        machine,
        segments,
        casting,
        surface,
        belt_life,
        wear: Default::default(),
        copula: None,
        inputs: Vec::new(),
        part_scrap_target: share_target(&b, "targets.part_scrap", raw.targets.part_scrap)?,
        part_band_target,
        key_units: Vec::new(),
        warnings: Vec::new(),
    };
    study.copula = input_copula(&b, &raw.correlation)?;
    study.inputs = b.inputs;
    study.key_units = b.units;
    study.warnings.extend(super::plausibility::warnings(&study));
    if matches!(study.solver.step_rule, StepRule::Auto { .. }) {
        let top = auto_top(&study)?;
        return restep(&study, top);
    }
    check_step_count(&study)?;
    check_step_size(&mut study)?;
    Ok(study)
}

/// `[study]`: the name (it names the default output folder) and the variant count.
fn study_table(b: &Builder<'_>, raw: &RawStudy) -> Result<(String, u64), StudyError> {
    let name = raw.study.name.trim().to_string();
    if let Some(allowed) = names::study_name_problem(&name) {
        return Err(b.invalid("study.name", quoted_name(&raw.study.name), allowed));
    }
    let variants = raw.study.variants.unwrap_or(10_000);
    if variants == 0 {
        return Err(b.invalid("study.variants", "0".into(), "must be >= 1".into()));
    }

    Ok((name, variants))
}

/// The longest warm-up and segment, s.
const MAX_WARMUP: f64 = 600.0;
const MAX_SEGMENT_DURATION: f64 = 3600.0;
/// The most segments of one path: memory and the result tables grow with
/// the segment count (one row per variant and segment).
const MAX_SEGMENTS: usize = 1000;

/// `[solver]`: time step, warm-up and the displacement bound.
fn solver_table(b: &Builder<'_>, raw: &RawStudy) -> Result<Solver, StudyError> {
    let step_rule = step_rule(b, raw)?;
    let time_step = match (&raw.solver.time_step, &step_rule) {
        (RawTimeStep::Seconds(dt), StepRule::Fixed) => *dt,
        // Until the ladder is known (it needs the path): a step that gives
        // every valid segment at least one step.
        _ => raw
            .path
            .segment
            .iter()
            .map(|s| s.duration)
            .filter(|d| *d > 0.0)
            .fold(MAX_TIME_STEP, f64::min),
    };
    check_time_step_range(b.file, time_step)?;
    let warmup = raw.solver.warmup.unwrap_or(0.0);
    if !(0.0..=MAX_WARMUP).contains(&warmup) {
        return Err(b.invalid(
            "solver.warmup",
            format_number(warmup),
            format!("must lie in [0, {MAX_WARMUP}] s"),
        ));
    }
    let max_displacement = raw.solver.max_displacement.unwrap_or(0.01);
    if !(max_displacement > 0.0 && max_displacement.is_finite()) {
        return Err(b.invalid(
            "solver.max_displacement",
            format_number(max_displacement),
            "must be > 0 m".into(),
        ));
    }
    Ok(Solver {
        time_step,
        warmup_steps: (warmup / time_step).round() as usize,
        warmup,
        max_displacement,
        step_rule,
    })
}

/// `solver.time_step` as a rule: seconds, or `"auto"` with `solver.accuracy`.
fn step_rule(b: &Builder<'_>, raw: &RawStudy) -> Result<StepRule, StudyError> {
    let accuracy = raw.solver.accuracy;
    match &raw.solver.time_step {
        RawTimeStep::Word(w) if w == "auto" => {
            let accuracy = accuracy.unwrap_or(DEFAULT_ACCURACY);
            if !(accuracy > 0.0 && accuracy <= 1.0) {
                return Err(b.invalid(
                    "solver.accuracy",
                    format_number(accuracy),
                    "must lie in (0, 1]: the largest discretisation error as a share of the Monte Carlo half-width"
                        .into(),
                ));
            }
            Ok(StepRule::Auto { accuracy, chosen: None })
        }
        RawTimeStep::Word(w) => Err(b.invalid(
            "solver.time_step",
            format!("\"{w}\""),
            format!("must be a time step in seconds in [{MIN_TIME_STEP:e}, {MAX_TIME_STEP}] or \"auto\""),
        )),
        RawTimeStep::Seconds(_) if accuracy.is_some() => Err(b.invalid(
            "solver.accuracy",
            format_number(accuracy.unwrap_or_default()),
            "applies only with time_step = \"auto\"; remove it or set time_step = \"auto\"".into(),
        )),
        RawTimeStep::Seconds(_) => Ok(StepRule::Fixed),
    }
}

/// `[robot]`: the path-wide robot parameters.
fn robot_table(b: &mut Builder<'_>, raw: &RawStudy) -> Result<RobotSpec, StudyError> {
    let r = &raw.robot;
    Ok(RobotSpec {
        m1: b.param(&keys::ROBOT_M1, &r.m1)?,
        m2: b.param(&keys::ROBOT_M2, &r.m2)?,
        k1: b.param(&keys::ROBOT_K1, &r.k1)?,
        k2: b.param(&keys::ROBOT_K2, &r.k2)?,
        d1: b.param(&keys::ROBOT_D1, &r.d1)?,
        d2: b.param(&keys::ROBOT_D2, &r.d2)?,
    })
}

/// `[machine]`: wheel, cover, belt and residual harmonics. The phases are
/// pushed last of all inputs ([`push_phases`]), so they are fixed here.
fn machine_table(b: &mut Builder<'_>, raw: &RawStudy) -> Result<MachineSpec, StudyError> {
    let file = b.file;
    let m = &raw.machine;
    let ms = b.param(&keys::MACHINE_MS, &m.ms)?;
    let ks = b.param(&keys::MACHINE_KS, &m.ks)?;
    let ds = b.param(&keys::MACHINE_DS, &m.ds)?;
    let kt = b.param(&keys::MACHINE_KT, &m.kt)?;
    let dt = b.param(&keys::MACHINE_DT, &m.dt)?;
    let contact_exponent = b.optional(&keys::MACHINE_CONTACT_EXPONENT, m.contact_exponent.as_ref())?;
    let s0 = b.optional(&keys::MACHINE_S0, m.s0.as_ref())?;
    let eccentricity = b.optional(&keys::MACHINE_ECCENTRICITY, m.eccentricity.as_ref())?;
    let kappa = b.optional(&keys::MACHINE_KAPPA, m.kappa.as_ref())?;
    let radius_growth = b.optional(&keys::MACHINE_RADIUS_GROWTH, m.radius_growth.as_ref())?;
    let mu = b.param(&keys::MACHINE_MU, &m.mu)?;
    let belt_speed = match &m.belt_speed {
        Some(raw) => Some(b.param(&keys::MACHINE_BELT_SPEED, raw)?),
        None => None,
    };
    let preston = match &m.preston {
        Some(raw) => {
            if belt_speed.is_none() {
                return Err(StudyError::Missing {
                    file: file.to_path_buf(),
                    key: "machine.belt_speed".into(),
                    allowed: "removal by Preston's law (machine.preston) needs the belt speed in m/s".into(),
                });
            }
            Some(b.param(&keys::MACHINE_PRESTON, raw)?)
        }
        None => None,
    };
    let mut harmonics = Vec::new();
    for (i, h) in m.harmonics.iter().enumerate() {
        let amplitude = b.param_at(
            &keys::HARMONIC_AMPLITUDE,
            &format!("machine.harmonics[{i}].amplitude"),
            &h.amplitude,
        )?;
        let frequency = b.param_at(
            &keys::HARMONIC_FREQUENCY,
            &format!("machine.harmonics[{i}].frequency"),
            &h.frequency,
        )?;
        harmonics.push(HarmonicSpec {
            amplitude,
            frequency,
            phase: Param::Fixed(0.0),
        });
    }

    Ok(MachineSpec {
        ms,
        ks,
        ds,
        kt,
        dt,
        contact_exponent,
        s0,
        eccentricity,
        eccentricity_phase: Param::Fixed(0.0),
        kappa,
        radius_growth,
        mu,
        belt_speed,
        preston,
        harmonics,
    })
}

/// `[path]` and its `[[path.segment]]`s: pose, speed and intersection per
/// segment, with the path-wide values as defaults.
fn path_table(
    b: &mut Builder<'_>,
    raw: &RawStudy,
    time_step: f64,
    robot: &RobotSpec,
) -> Result<Vec<SegmentSpec>, StudyError> {
    let file = b.file;
    let segments_raw: &[RawSegment] = &raw.path.segment;
    if segments_raw.is_empty() {
        return Err(StudyError::Missing {
            file: file.to_path_buf(),
            key: "path.segment".into(),
            allowed: "a path needs at least one [[path.segment]]".into(),
        });
    }
    let path_level = |b: &mut Builder, q: &Quantity, raw: Option<&RawParam>| -> Result<Option<Param>, StudyError> {
        raw.map(|r| b.param(q, r)).transpose()
    };
    let path_alpha = path_level(b, &keys::PATH_ALPHA, raw.path.alpha.as_ref())?;
    let path_theta1 = path_level(b, &keys::PATH_THETA1, raw.path.theta1.as_ref())?;
    let path_theta2 = path_level(b, &keys::PATH_THETA2, raw.path.theta2.as_ref())?;
    let path_speed = path_level(b, &keys::PATH_WHEEL_SPEED, raw.path.wheel_speed.as_ref())?;

    let defaults = PathDefaults {
        alpha: path_alpha,
        theta1: path_theta1,
        theta2: path_theta2,
        wheel_speed: path_speed,
    };
    if segments_raw.len() > MAX_SEGMENTS {
        return Err(b.invalid(
            "path.segment",
            format!("{} segments", segments_raw.len()),
            format!("at most {MAX_SEGMENTS}: every variant keeps one result row per segment, so memory and the result files grow with the segment count"),
        ));
    }
    let mut segments = Vec::with_capacity(segments_raw.len());
    let mut names: Vec<&str> = Vec::new();
    for (j, s) in segments_raw.iter().enumerate() {
        if names.contains(&s.name.as_str()) {
            return Err(b.invalid(
                &format!("path.segment[{j}].name"),
                format!("\"{}\"", s.name),
                "segment names must be unique along the path".into(),
            ));
        }
        names.push(&s.name);
        segments.push(segment_spec(b, raw, j, s, time_step, robot, &defaults)?);
    }
    Ok(segments)
}

/// The path-wide pose and speed a segment falls back on.
struct PathDefaults {
    alpha: Option<Param>,
    theta1: Option<Param>,
    theta2: Option<Param>,
    wheel_speed: Option<Param>,
}

/// One `[[path.segment]]`, index `j`.
fn segment_spec(
    b: &mut Builder<'_>,
    raw: &RawStudy,
    j: usize,
    s: &RawSegment,
    time_step: f64,
    robot: &RobotSpec,
    defaults: &PathDefaults,
) -> Result<SegmentSpec, StudyError> {
    let file = b.file;
    let key = |field: &str| format!("path.segment[{j}].{field}");
    if let Some(allowed) = names::segment_name_problem(&s.name) {
        return Err(b.invalid(&key("name"), quoted_name(&s.name), allowed));
    }
    if !(s.duration > 0.0 && s.duration <= MAX_SEGMENT_DURATION) {
        return Err(b.invalid(
            &key("duration"),
            format_number(s.duration),
            format!("must be > 0 and <= {MAX_SEGMENT_DURATION} s"),
        ));
    }
    b.units.push((key("duration"), "s"));
    let steps = (s.duration / time_step).round();
    if steps < 1.0 {
        return Err(b.invalid(
            &key("duration"),
            format_number(s.duration),
            format!("must be at least one time step (solver.time_step = {time_step} s)"),
        ));
    }
    let delta_start = b.param_at(&keys::SEGMENT_DELTA_START, &key("delta_start"), &s.delta_start)?;
    let delta_end = match &s.delta_end {
        Some(raw) => b.param_at(&keys::SEGMENT_DELTA_END, &key("delta_end"), raw)?,
        None => delta_start,
    };
    let pose = |b: &mut Builder,
                q: &Quantity,
                field: &str,
                raw: Option<&RawParam>,
                shared: Option<Param>|
     -> Result<Param, StudyError> {
        match (raw, shared) {
            (Some(raw), _) => b.param_at(q, &key(field), raw),
            (None, Some(p)) => Ok(p),
            (None, None) => Err(StudyError::Missing {
                file: file.to_path_buf(),
                key: key(field),
                allowed: format!("set it in the segment or once for the whole path as path.{field}"),
            }),
        }
    };
    let alpha = pose(b, &keys::SEGMENT_ALPHA, "alpha", s.alpha.as_ref(), defaults.alpha)?;
    let theta1 = pose(b, &keys::SEGMENT_THETA1, "theta1", s.theta1.as_ref(), defaults.theta1)?;
    let theta2 = pose(b, &keys::SEGMENT_THETA2, "theta2", s.theta2.as_ref(), defaults.theta2)?;
    let wheel_speed = pose(
        b,
        &keys::SEGMENT_WHEEL_SPEED,
        "wheel_speed",
        s.wheel_speed.as_ref(),
        defaults.wheel_speed,
    )?;
    let over = |b: &mut Builder, q: &Quantity, field: &str, raw: Option<&RawParam>, default: Param| match raw {
        Some(raw) => b.param_at(q, &key(field), raw),
        None => Ok(default),
    };
    let seg_robot = RobotSpec {
        m1: over(b, &keys::SEGMENT_M1, "m1", s.m1.as_ref(), robot.m1)?,
        m2: over(b, &keys::SEGMENT_M2, "m2", s.m2.as_ref(), robot.m2)?,
        k1: over(b, &keys::SEGMENT_K1, "k1", s.k1.as_ref(), robot.k1)?,
        k2: over(b, &keys::SEGMENT_K2, "k2", s.k2.as_ref(), robot.k2)?,
        d1: over(b, &keys::SEGMENT_D1, "d1", s.d1.as_ref(), robot.d1)?,
        d2: over(b, &keys::SEGMENT_D2, "d2", s.d2.as_ref(), robot.d2)?,
    };
    let expect_contact = s.expect_contact.unwrap_or(true);
    let fn_max_limit = force_limit(b, raw, j, s)?;
    let fn_min_limit = lower_force_limit(b, raw, j, s, expect_contact, fn_max_limit)?;
    let targets = segment_targets(b, raw, j, s, expect_contact, fn_max_limit, fn_min_limit)?;
    Ok(SegmentSpec {
        name: s.name.clone(),
        duration: s.duration,
        steps: steps as usize,
        delta_start,
        delta_end,
        alpha,
        theta1,
        theta2,
        wheel_speed,
        expect_contact,
        fn_max_limit,
        fn_min_limit,
        targets,
        robot: seg_robot,
    })
}

/// The segment's `fn_max_limit`, else the path's, checked to be > 0 N.
fn force_limit(b: &Builder<'_>, raw: &RawStudy, j: usize, s: &RawSegment) -> Result<Option<f64>, StudyError> {
    match s.fn_max_limit.or(raw.path.fn_max_limit) {
        Some(limit) if !(limit > 0.0 && limit.is_finite()) => {
            let key = if s.fn_max_limit.is_some() {
                format!("path.segment[{j}].fn_max_limit")
            } else {
                "path.fn_max_limit".to_string()
            };
            Err(b.invalid(&key, format_number(limit), "must be > 0 N".into()))
        }
        limit => Ok(limit),
    }
}

/// The segment's `fn_min_limit`, else the path's on a contact segment:
/// positive and below the segment's `fn_max_limit`. An air move has none
/// (its force is zero by design); a segment that sets one on an air move
/// is refused.
fn lower_force_limit(
    b: &Builder<'_>,
    raw: &RawStudy,
    j: usize,
    s: &RawSegment,
    expect_contact: bool,
    fn_max_limit: Option<f64>,
) -> Result<Option<f64>, StudyError> {
    let (key, limit) = match (s.fn_min_limit, raw.path.fn_min_limit) {
        (Some(limit), _) => (format!("path.segment[{j}].fn_min_limit"), limit),
        (None, Some(limit)) => ("path.fn_min_limit".to_string(), limit),
        (None, None) => return Ok(None),
    };
    if !(limit > 0.0 && limit.is_finite()) {
        return Err(b.invalid(&key, format_number(limit), "must be > 0 N".into()));
    }
    if !expect_contact {
        if s.fn_min_limit.is_some() {
            return Err(b.invalid(
                &key,
                format_number(limit),
                "an air move (expect_contact = false) has no force to keep above a limit; remove it or set expect_contact = true".into(),
            ));
        }
        return Ok(None);
    }
    if let Some(max) = fn_max_limit.filter(|&max| limit >= max) {
        return Err(b.invalid(
            &key,
            format_number(limit),
            format!(
                "must be below the segment's fn_max_limit = {} N (the force window is fn_min_limit < Fn <= fn_max_limit)",
                format_number(max)
            ),
        ));
    }
    Ok(Some(limit))
}

/// A target share: in (0, 1).
fn share_target(b: &Builder<'_>, key: &str, value: Option<f64>) -> Result<Option<f64>, StudyError> {
    match value {
        Some(t) if !(t > 0.0 && t < 1.0) => Err(b.invalid(
            key,
            format_number(t),
            "a target is a share in (0, 1): 0.01 for 1 %, 1e-4 for 100 ppm".into(),
        )),
        t => Ok(t),
    }
}

/// Segment `j`'s targets: its own (`target_p_*`), else `[targets]`'s
/// `segment_p_*` on a contact segment that can produce the share (over- and
/// under-force need the segment's limit).
/// A segment's own target for a share it cannot produce is refused.
fn segment_targets(
    b: &Builder<'_>,
    raw: &RawStudy,
    j: usize,
    s: &RawSegment,
    expect_contact: bool,
    fn_max_limit: Option<f64>,
    fn_min_limit: Option<f64>,
) -> Result<SegmentTargets, StudyError> {
    let t = &raw.targets;
    let pick = |field: &str, own: Option<f64>, path: Option<f64>, applies: bool, needs: &str| {
        let own_key = format!("path.segment[{j}].{field}");
        if let Some(value) = own {
            share_target(b, &own_key, Some(value))?;
            if !applies {
                return Err(b.invalid(&own_key, format_number(value), needs.into()));
            }
            return Ok(Some(value));
        }
        // The path's targets hold wherever the segment can produce the
        // share: an air move has no p_loss or p_under, but its touch-down
        // can press the casting onto the wheel (p_over).
        let path_key = format!("targets.segment_{}", &field["target_".len()..]);
        Ok(share_target(b, &path_key, path)?.filter(|_| applies))
    };
    Ok(SegmentTargets {
        p_loss: pick(
            "target_p_loss",
            s.target_p_loss,
            t.segment_p_loss,
            expect_contact,
            "an air move (expect_contact = false) loses contact by design: no p_loss target there",
        )?,
        p_over: pick(
            "target_p_over",
            s.target_p_over,
            t.segment_p_over,
            fn_max_limit.is_some(),
            "p_over needs the segment's fn_max_limit (or path.fn_max_limit)",
        )?,
        p_under: pick(
            "target_p_under",
            s.target_p_under,
            t.segment_p_under,
            fn_min_limit.is_some(),
            "p_under needs the segment's fn_min_limit (or path.fn_min_limit)",
        )?,
    })
}

/// `[tolerances]`: the placement offset and the casting-offset field at the
/// `n_nodes` segment boundaries.
fn tolerances_table(b: &mut Builder<'_>, raw: &RawStudy, n_segments: usize) -> Result<CastingSpec, StudyError> {
    let fixed = |x: f64| RawParam::Number(x);
    let n_nodes = n_segments + 1;
    let placement = b.optional(&keys::TOLERANCES_PLACEMENT, raw.tolerances.placement.as_ref())?;
    let (nodes, correlation) = match &raw.tolerances.casting {
        None => (vec![Param::Fixed(0.0); n_nodes], 0.0),
        Some(c) => {
            let correlation = c.correlation.unwrap_or(0.0);
            if !(-1.0..=1.0).contains(&correlation) {
                return Err(b.invalid(
                    "tolerances.casting.correlation",
                    format_number(correlation),
                    "must lie in [-1, 1]".into(),
                ));
            }
            let marginals: Vec<(String, RawParam)> = match (&c.nodes, &c.marginal) {
                (Some(_), Some(_)) => {
                    return Err(b.invalid(
                        "tolerances.casting",
                        "both `marginal` and `nodes`".into(),
                        "give either one marginal for every node or a `nodes` list, not both".into(),
                    ))
                }
                (Some(list), None) => {
                    if list.len() != n_nodes {
                        return Err(b.invalid(
                            "tolerances.casting.nodes",
                            format!("a list of {}", list.len()),
                            format!(
                                "needs one entry per segment boundary: {} segments, so {n_nodes} nodes",
                                n_segments
                            ),
                        ));
                    }
                    list.iter()
                        .enumerate()
                        .map(|(k, r)| (format!("tolerances.casting.nodes[{k}]"), r.clone()))
                        .collect()
                }
                (None, Some(m)) => (0..n_nodes)
                    .map(|_| ("tolerances.casting.marginal".to_string(), m.clone()))
                    .collect(),
                (None, None) => (0..n_nodes)
                    .map(|_| ("tolerances.casting.marginal".to_string(), fixed(0.0)))
                    .collect(),
            };
            let mut dists = Vec::with_capacity(n_nodes);
            for (key, raw) in &marginals {
                dists.push(b.distribution(key, raw)?);
            }
            if dists.iter().all(Distribution::is_fixed) {
                (dists.iter().map(|d| Param::Fixed(d.nominal())).collect(), correlation)
            } else {
                let nodes = dists
                    .into_iter()
                    .enumerate()
                    .map(|(k, d)| b.push(&super::casting_node_key(k), "m", InputKind::CastingNode(d)))
                    .collect();
                (nodes, correlation)
            }
        }
    };

    Ok(CastingSpec {
        nodes,
        correlation,
        placement,
    })
}

/// The uniform phases, pushed after every other input so that adding a
/// harmonic leaves the draws of the other inputs alone.
fn push_phases(b: &mut Builder<'_>, machine: &mut MachineSpec) {
    machine.eccentricity_phase = b.push("machine.eccentricity_phase", "rad", InputKind::Phase);
    for (i, h) in machine.harmonics.iter_mut().enumerate() {
        h.phase = b.push(&format!("machine.harmonics[{i}].phase"), "rad", InputKind::Phase);
    }
}

/// The `[[correlation]]` entries as a Gaussian copula over the named inputs.
fn input_copula(b: &Builder<'_>, raw: &[RawCorrelation]) -> Result<Option<InputCopula>, StudyError> {
    if raw.is_empty() {
        return Ok(None);
    }
    let scalar_names = || {
        b.inputs
            .iter()
            .filter(|i| matches!(i.kind, InputKind::Scalar(_)))
            .map(|i| i.key.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut dims: Vec<usize> = Vec::new();
    let mut pairs: Vec<(usize, usize, f64)> = Vec::new();
    for (k, c) in raw.iter().enumerate() {
        let key = format!("correlation[{k}]");
        if c.inputs.len() != 2 || c.inputs[0] == c.inputs[1] {
            return Err(b.invalid(
                &format!("{key}.inputs"),
                format!("{:?}", c.inputs),
                "must name two different sampled inputs, for example [\"machine.kt\", \"machine.dt\"]".into(),
            ));
        }
        let mut idx = [0usize; 2];
        for (n, name) in c.inputs.iter().enumerate() {
            let found = b.inputs.iter().position(|i| &i.key == name);
            match found {
                Some(i) if matches!(b.inputs[i].kind, InputKind::Scalar(_)) => idx[n] = i,
                Some(_) => return Err(b.invalid(
                    &format!("{key}.inputs"),
                    format!("\"{name}\""),
                    "casting nodes and phases cannot be correlated here (the casting field has its own correlation)"
                        .into(),
                )),
                None => {
                    return Err(b.invalid(
                        &format!("{key}.inputs"),
                        format!("\"{name}\""),
                        format!(
                            "must be an uncertain (sampled) scalar input of this study: {}",
                            scalar_names()
                        ),
                    ))
                }
            }
        }
        if !(c.rank > -1.0 && c.rank < 1.0) {
            return Err(b.invalid(
                &format!("{key}.rank"),
                format_number(c.rank),
                "must lie strictly between -1 and 1 (Spearman rank correlation)".into(),
            ));
        }
        let (a, z) = (idx[0].min(idx[1]), idx[0].max(idx[1]));
        if pairs.iter().any(|&(p, q, _)| (p, q) == (a, z)) {
            return Err(b.invalid(
                &format!("{key}.inputs"),
                format!("{:?}", c.inputs),
                "this pair is already correlated by an earlier [[correlation]]".into(),
            ));
        }
        pairs.push((a, z, c.rank));
        for i in [a, z] {
            if !dims.contains(&i) {
                dims.push(i);
            }
        }
    }
    dims.sort_unstable();
    let n = dims.len();
    let pos = |i: usize| dims.iter().position(|&d| d == i).unwrap_or(0);
    let mut r = nalgebra::DMatrix::<f64>::identity(n, n);
    for &(a, z, rho) in &pairs {
        let normal = 2.0 * (std::f64::consts::PI * rho / 6.0).sin();
        r[(pos(a), pos(z))] = normal;
        r[(pos(z), pos(a))] = normal;
    }
    let Some(chol) = r.clone().cholesky() else {
        return Err(b.invalid(
            "correlation",
            format!("{} pairs over {n} inputs", pairs.len()),
            "the rank correlations contradict each other: no joint distribution has them (the correlation matrix is not positive definite)".into(),
        ));
    };
    let l = chol.l();
    let cholesky = (0..n)
        .flat_map(|i| (0..n).map(move |j| (i, j)))
        .map(|(i, j)| l[(i, j)])
        .collect();
    Ok(Some(InputCopula { dims, cholesky, pairs }))
}
