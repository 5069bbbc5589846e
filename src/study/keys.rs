//! The study file's quantities: every key that takes a number or a
//! distribution, with its unit in the file and in SI, the factor between
//! them, the values every sample must respect, its default and what it is.
//! Validation reads each key's rule from here ([`QUANTITIES`]), and the
//! key reference `docs/study-keys.md` is generated from the same list, so
//! the two cannot drift.

use super::diagnose::format_bound;

const DEG: f64 = std::f64::consts::PI / 180.0;

/// Bounds a parameter's every possible sample must respect: a sign rule that
/// the model needs, and a plausible range (`lo ..= hi`, in the file's unit)
/// outside of which a value is a typo or a unit mistake, not a machine.
#[derive(Clone, Copy, Debug)]
pub(super) enum Rule {
    /// `0 < x <= hi`.
    Positive(f64),
    /// `lo <= x <= hi` (lo >= 0 for quantities that cannot be negative).
    Between(f64, f64),
}

impl Rule {
    pub(super) fn bounds(&self) -> (f64, f64) {
        match *self {
            Rule::Positive(hi) => (0.0, hi),
            Rule::Between(lo, hi) => (lo, hi),
        }
    }

    /// True when every sample of a distribution reaching `support` (and,
    /// short of one in a billion, `reach`) respects the rule: the sign of a
    /// quantity that cannot be negative holds over the whole support, the
    /// plausible range over the reach.
    pub(super) fn admits(&self, support: (f64, f64), reach: (f64, f64)) -> bool {
        let (a, b) = self.bounds();
        let sign = match *self {
            Rule::Positive(_) => support.0 > 0.0,
            Rule::Between(lo, _) if lo > 0.0 => support.0 > 0.0,
            Rule::Between(0.0, _) => support.0 >= 0.0,
            Rule::Between(..) => true,
        };
        sign && reach.0 >= a && reach.1 <= b
    }

    pub(super) fn describe(&self, unit: &str) -> String {
        let unit = if unit.is_empty() {
            String::new()
        } else {
            format!(" {unit}")
        };
        match *self {
            Rule::Positive(hi) => format!("must be > 0 and <= {}{unit}", format_bound(hi)),
            Rule::Between(a, b) => format!("must lie in [{}, {}]{unit}", format_bound(a), format_bound(b)),
        }
    }

    /// A hint when the values would be allowed in metres after dividing by
    /// 1000: they were probably written in millimetres.
    pub(super) fn unit_hint(&self, unit: &str, support: (f64, f64), reach: (f64, f64)) -> &'static str {
        let milli = |(lo, hi): (f64, f64)| (lo / 1000.0, hi / 1000.0);
        if unit == "m" && self.admits(milli(support), milli(reach)) {
            "; this looks like millimetres: lengths in a study file are in metres"
        } else {
            ""
        }
    }
}

/// The plausible ranges of docs/model.md's quantities, in the study file's
/// units (docs/study-file.md, "Value ranges").
mod range {
    use super::Rule;
    /// kg: a reduced robot mass or the wheel's.
    pub const MASS: Rule = Rule::Between(1e-3, 1e4);
    /// N/m: a link's or the suspension's stiffness.
    pub const STIFFNESS: Rule = Rule::Between(1.0, 1e10);
    /// N/m^n: the cover law's stiffness (an exponent up to 3 makes it large).
    pub const COVER_STIFFNESS: Rule = Rule::Between(1.0, 1e16);
    /// N*s/m.
    pub const DAMPING: Rule = Rule::Between(0.0, 1e7);
    /// N: pretension and harmonic amplitudes.
    pub const FORCE: Rule = Rule::Between(0.0, 1e5);
    /// m: the wheel's eccentricity.
    pub const ECCENTRICITY: Rule = Rule::Between(0.0, 0.01);
    /// m: planned intersections and the placement offset, either sign.
    pub const OFFSET: Rule = Rule::Between(-0.05, 0.05);
    /// m/Hz^2: the cover's radius growth, either sign.
    pub const RADIUS_GROWTH: Rule = Rule::Between(-1e-5, 1e-5);
    /// Hz: wheel speed.
    pub const WHEEL_SPEED: Rule = Rule::Between(0.0, 1e3);
    /// Hz: a residual harmonic.
    pub const FREQUENCY: Rule = Rule::Positive(1e4);
    /// m/s.
    pub const BELT_SPEED: Rule = Rule::Positive(200.0);
    /// m^2/N.
    pub const PRESTON: Rule = Rule::Between(0.0, 1e-6);
    /// deg: pose angles, either sign.
    pub const ANGLE: Rule = Rule::Between(-360.0, 360.0);
    /// m/s: the robot's feed along the part's surface.
    pub const FEED_SPEED: Rule = Rule::Positive(5.0);
    /// m: a segment's path length along the part's surface.
    pub const PATH_LENGTH: Rule = Rule::Between(0.0, 10.0);
    /// m: the spacing of the surface stations, the contact patch's size.
    pub const PATCH: Rule = Rule::Positive(0.5);
    /// m: the machining stock and the tolerance band of the finished surface.
    pub const STOCK: Rule = Rule::Between(0.0, 0.01);
    pub const TOLERANCE: Rule = Rule::Positive(0.01);
}

/// What a key falls back on when the file leaves it out.
#[derive(Clone, Copy, Debug)]
pub(super) enum Fallback {
    /// The file must give it.
    Required,
    /// This value, in the file's unit.
    Value(f64),
    /// Another key's value (a segment's pose falls back on the path's).
    Key(&'static str),
    /// Nothing: the feature it belongs to is off.
    Off(&'static str),
}

/// A key that takes a number or a distribution (docs/study-file.md,
/// "Uncertain parameters").
#[derive(Clone, Copy, Debug)]
pub(super) struct Quantity {
    /// The key, `[]` standing for an index (`path.segment[].delta_start`).
    pub key: &'static str,
    /// Unit in the study file.
    pub unit: &'static str,
    /// Unit in the results (SI); the file's value times `factor`.
    pub si: &'static str,
    pub factor: f64,
    pub rule: Rule,
    pub fallback: Fallback,
    pub doc: &'static str,
}

/// A quantity whose file unit is its SI unit.
const fn si(key: &'static str, unit: &'static str, rule: Rule, fallback: Fallback, doc: &'static str) -> Quantity {
    Quantity {
        key,
        unit,
        si: unit,
        factor: 1.0,
        rule,
        fallback,
        doc,
    }
}

/// A dimensionless quantity.
const fn ratio(key: &'static str, rule: Rule, fallback: Fallback, doc: &'static str) -> Quantity {
    Quantity {
        key,
        unit: "",
        si: "1",
        factor: 1.0,
        rule,
        fallback,
        doc,
    }
}

/// An angle, written in degrees, in radians in the results.
const fn angle(key: &'static str, fallback: Fallback, doc: &'static str) -> Quantity {
    Quantity {
        key,
        unit: "deg",
        si: "rad",
        factor: DEG,
        rule: range::ANGLE,
        fallback,
        doc,
    }
}

use Fallback::{Key, Off, Required, Value};

pub(super) const ROBOT_M1: Quantity = si(
    "robot.m1",
    "kg",
    range::MASS,
    Required,
    "reduced mass of the first elastic DOF (docs/model.md §2)",
);
pub(super) const ROBOT_M2: Quantity = si(
    "robot.m2",
    "kg",
    range::MASS,
    Required,
    "reduced mass of the second elastic DOF",
);
pub(super) const ROBOT_K1: Quantity = si(
    "robot.k1",
    "N/m",
    range::STIFFNESS,
    Required,
    "stiffness of the first elastic DOF",
);
pub(super) const ROBOT_K2: Quantity = si(
    "robot.k2",
    "N/m",
    range::STIFFNESS,
    Required,
    "stiffness of the second elastic DOF",
);
pub(super) const ROBOT_D1: Quantity = si(
    "robot.d1",
    "N*s/m",
    range::DAMPING,
    Required,
    "damping of the first elastic DOF",
);
pub(super) const ROBOT_D2: Quantity = si(
    "robot.d2",
    "N*s/m",
    range::DAMPING,
    Required,
    "damping of the second elastic DOF",
);
pub(super) const MACHINE_MS: Quantity = si("machine.ms", "kg", range::MASS, Required, "wheel mass");
pub(super) const MACHINE_KS: Quantity = si(
    "machine.ks",
    "N/m",
    range::STIFFNESS,
    Required,
    "wheel suspension stiffness",
);
pub(super) const MACHINE_DS: Quantity = si(
    "machine.ds",
    "N*s/m",
    range::DAMPING,
    Required,
    "wheel suspension damping",
);
pub(super) const MACHINE_KT: Quantity = si(
    "machine.kt",
    "N/m^n",
    range::COVER_STIFFNESS,
    Required,
    "cover stiffness kt in Fn = kt·pⁿ + dt·ṗ",
);
pub(super) const MACHINE_DT: Quantity = si("machine.dt", "N*s/m", range::DAMPING, Required, "cover damping");
pub(super) const MACHINE_CONTACT_EXPONENT: Quantity = ratio(
    "machine.contact_exponent",
    Rule::Between(1.0, 3.0),
    Value(1.0),
    "the cover law's exponent n",
);
pub(super) const MACHINE_S0: Quantity = si(
    "machine.s0",
    "N",
    range::FORCE,
    Value(0.0),
    "belt pretension on the wheel (it pushes the wheel back by s0/ks)",
);
pub(super) const MACHINE_ECCENTRICITY: Quantity = si(
    "machine.eccentricity",
    "m",
    range::ECCENTRICITY,
    Value(0.0),
    "wheel eccentricity e",
);
pub(super) const MACHINE_KAPPA: Quantity = ratio(
    "machine.kappa",
    Rule::Between(0.0, 1.0),
    Value(0.0),
    "runout factor κ: 0 centrifugal force only, 1 full geometric runout",
);
pub(super) const MACHINE_RADIUS_GROWTH: Quantity = si(
    "machine.radius_growth",
    "m/Hz^2",
    range::RADIUS_GROWTH,
    Value(0.0),
    "cr in the cover's radius growth cr·f²",
);
pub(super) const MACHINE_MU: Quantity = ratio(
    "machine.mu",
    Rule::Between(0.0, 2.0),
    Required,
    "friction coefficient μ = Ft/Fn",
);
pub(super) const MACHINE_BELT_SPEED: Quantity = si(
    "machine.belt_speed",
    "m/s",
    range::BELT_SPEED,
    Off("no removal"),
    "belt speed, needed with machine.preston",
);
pub(super) const MACHINE_PRESTON: Quantity = si(
    "machine.preston",
    "m^2/N",
    range::PRESTON,
    Off("no removal"),
    "Preston coefficient Kp: removal = Kp·v_belt·impulse",
);
pub(super) const HARMONIC_AMPLITUDE: Quantity = si(
    "machine.harmonics[].amplitude",
    "N",
    range::FORCE,
    Required,
    "a residual harmonic's force amplitude (its phase is uniform per variant)",
);
pub(super) const HARMONIC_FREQUENCY: Quantity = si(
    "machine.harmonics[].frequency",
    "Hz",
    range::FREQUENCY,
    Required,
    "a residual harmonic's frequency",
);
pub(super) const PATH_ALPHA: Quantity = angle(
    "path.alpha",
    Off("each segment sets its own"),
    "contact-normal angle α for every segment",
);
pub(super) const PATH_THETA1: Quantity = angle(
    "path.theta1",
    Off("each segment sets its own"),
    "first robot link angle θ1 for every segment",
);
pub(super) const PATH_THETA2: Quantity = angle(
    "path.theta2",
    Off("each segment sets its own"),
    "second robot link angle θ2 for every segment",
);
pub(super) const PATH_WHEEL_SPEED: Quantity = si(
    "path.wheel_speed",
    "Hz",
    range::WHEEL_SPEED,
    Off("each segment sets its own"),
    "wheel rotation frequency f for every segment",
);
pub(super) const SEGMENT_DELTA_START: Quantity = si(
    "path.segment[].delta_start",
    "m",
    range::OFFSET,
    Required,
    "planned intersection at the segment's start (positive: pressed in)",
);
pub(super) const SEGMENT_DELTA_END: Quantity = si(
    "path.segment[].delta_end",
    "m",
    range::OFFSET,
    Key("path.segment[].delta_start"),
    "planned intersection at the segment's end, linear in between",
);
pub(super) const SEGMENT_ALPHA: Quantity = angle("path.segment[].alpha", Key("path.alpha"), "contact-normal angle α");
pub(super) const SEGMENT_THETA1: Quantity =
    angle("path.segment[].theta1", Key("path.theta1"), "first robot link angle θ1");
pub(super) const SEGMENT_THETA2: Quantity = angle(
    "path.segment[].theta2",
    Key("path.theta2"),
    "second robot link angle θ2",
);
pub(super) const SEGMENT_WHEEL_SPEED: Quantity = si(
    "path.segment[].wheel_speed",
    "Hz",
    range::WHEEL_SPEED,
    Key("path.wheel_speed"),
    "wheel rotation frequency f",
);
pub(super) const SEGMENT_M1: Quantity = si(
    "path.segment[].m1",
    "kg",
    range::MASS,
    Key("robot.m1"),
    "the segment's own m1 (the arm's reduced mass depends on the pose)",
);
pub(super) const SEGMENT_M2: Quantity = si(
    "path.segment[].m2",
    "kg",
    range::MASS,
    Key("robot.m2"),
    "the segment's own m2",
);
pub(super) const SEGMENT_K1: Quantity = si(
    "path.segment[].k1",
    "N/m",
    range::STIFFNESS,
    Key("robot.k1"),
    "the segment's own k1",
);
pub(super) const SEGMENT_K2: Quantity = si(
    "path.segment[].k2",
    "N/m",
    range::STIFFNESS,
    Key("robot.k2"),
    "the segment's own k2",
);
pub(super) const SEGMENT_D1: Quantity = si(
    "path.segment[].d1",
    "N*s/m",
    range::DAMPING,
    Key("robot.d1"),
    "the segment's own d1",
);
pub(super) const SEGMENT_D2: Quantity = si(
    "path.segment[].d2",
    "N*s/m",
    range::DAMPING,
    Key("robot.d2"),
    "the segment's own d2",
);
pub(super) const TOLERANCES_PLACEMENT: Quantity = si(
    "tolerances.placement",
    "m",
    range::OFFSET,
    Value(0.0),
    "the casting's placement offset in the fixture, one per part",
);

pub(super) const PATH_FEED_SPEED: Quantity = si(
    "path.feed_speed",
    "m/s",
    range::FEED_SPEED,
    Off("each segment sets its own length or feed speed"),
    "feed of the part along the wheel for every contact segment (its length is feed_speed * duration; an air move has none unless it sets its own); a number",
);
pub(super) const SEGMENT_FEED_SPEED: Quantity = si(
    "path.segment[].feed_speed",
    "m/s",
    range::FEED_SPEED,
    Key("path.feed_speed"),
    "the segment's own feed speed; a number",
);
pub(super) const SEGMENT_LENGTH: Quantity = si(
    "path.segment[].length",
    "m",
    range::PATH_LENGTH,
    Key("path.segment[].feed_speed"),
    "path length along the part's surface (feed_speed * duration where not given; 0 on an air move without its own length or feed_speed: it plunges in or lifts off in place); a number",
);
pub(super) const SURFACE_STATION_SPACING: Quantity = si(
    "surface.station_spacing",
    "m",
    range::PATCH,
    Value(1.0e-3),
    "spacing of the stations along the path where the finished surface is judged; a number",
);
pub(super) const SURFACE_PATCH_WIDTH: Quantity = si(
    "surface.patch_width",
    "m",
    range::PATCH,
    Required,
    "width w of the contact patch across the feed (the belt's width in contact); a number",
);
pub(super) const SURFACE_PATCH_LENGTH: Quantity = si(
    "surface.patch_length",
    "m",
    range::PATCH,
    Required,
    "length of the contact patch along the feed (the cover's contact length at the nominal force); a number",
);
pub(super) const SURFACE_STOCK: Quantity = si(
    "surface.stock",
    "m",
    range::STOCK,
    Required,
    "machining stock: the material of the nominal casting above the finished dimension; a number",
);
pub(super) const SURFACE_TOLERANCE_ABOVE: Quantity = si(
    "surface.tolerance_above",
    "m",
    range::TOLERANCE,
    Required,
    "material that may remain above the finished dimension (more: casting skin left, oversize); a number",
);
pub(super) const SURFACE_TOLERANCE_BELOW: Quantity = si(
    "surface.tolerance_below",
    "m",
    range::TOLERANCE,
    Required,
    "material that may be removed below the finished dimension (more: undersize); a number",
);

/// Every quantity of the study file, in the order of the reference.
pub(super) const QUANTITIES: [Quantity; 47] = [
    ROBOT_M1,
    ROBOT_M2,
    ROBOT_K1,
    ROBOT_K2,
    ROBOT_D1,
    ROBOT_D2,
    MACHINE_MS,
    MACHINE_KS,
    MACHINE_DS,
    MACHINE_KT,
    MACHINE_DT,
    MACHINE_CONTACT_EXPONENT,
    MACHINE_S0,
    MACHINE_ECCENTRICITY,
    MACHINE_KAPPA,
    MACHINE_RADIUS_GROWTH,
    MACHINE_MU,
    MACHINE_BELT_SPEED,
    MACHINE_PRESTON,
    HARMONIC_AMPLITUDE,
    HARMONIC_FREQUENCY,
    PATH_ALPHA,
    PATH_THETA1,
    PATH_THETA2,
    PATH_WHEEL_SPEED,
    SEGMENT_DELTA_START,
    SEGMENT_DELTA_END,
    SEGMENT_ALPHA,
    SEGMENT_THETA1,
    SEGMENT_THETA2,
    SEGMENT_WHEEL_SPEED,
    SEGMENT_M1,
    SEGMENT_M2,
    SEGMENT_K1,
    SEGMENT_K2,
    SEGMENT_D1,
    SEGMENT_D2,
    TOLERANCES_PLACEMENT,
    PATH_FEED_SPEED,
    SEGMENT_FEED_SPEED,
    SEGMENT_LENGTH,
    SURFACE_STATION_SPACING,
    SURFACE_PATCH_WIDTH,
    SURFACE_PATCH_LENGTH,
    SURFACE_STOCK,
    SURFACE_TOLERANCE_ABOVE,
    SURFACE_TOLERANCE_BELOW,
];

/// A table cell: `|` escaped.
fn cell(text: &str) -> String {
    text.replace('|', "\\|")
}

/// The values every sample must respect, in the file's unit.
fn allowed(q: &Quantity) -> String {
    let unit = if q.unit.is_empty() {
        String::new()
    } else {
        format!(" {}", q.unit)
    };
    match q.rule {
        Rule::Positive(hi) => format!("> 0 … {}{unit}", format_bound(hi)),
        Rule::Between(lo, hi) => format!("{} … {}{unit}", format_bound(lo), format_bound(hi)),
    }
}

fn fallback(q: &Quantity) -> String {
    match q.fallback {
        Required => "required".into(),
        Value(v) => format!("{v}"),
        Key(k) => format!("`{k}`"),
        Off(what) => format!("none ({what})"),
    }
}

/// `docs/study-keys.md` as the code defines it.
pub fn reference_markdown() -> String {
    let mut out = String::from(
        "# Study-file key reference: the quantities\n\n\
         Generated from `src/study/keys.rs`, the list validation reads its rules from; \
         `tests/docs.rs` fails when this page is stale, and `GRINDMC_BLESS_DOCS=1 cargo test docs` \
         rewrites it. Every key here takes a number or a distribution \
         ([study-file.md](study-file.md#uncertain-parameters)); a value (or a distribution's \
         support, and for a normal or lognormal the range short of one sample in a billion) \
         outside *allowed* is refused with the range in the message. `[]` stands for an index \
         (`path.segment[2].alpha`). The other keys (names, counts, the solver, targets, \
         correlations, the casting field) are in [study-file.md](study-file.md).\n\n\
         | key | unit | in the results | allowed | default | meaning |\n\
         | --- | --- | --- | --- | --- | --- |\n",
    );
    for q in &QUANTITIES {
        out.push_str(&format!(
            "| `{}` | {} | {} | {} | {} | {} |\n",
            q.key,
            if q.unit.is_empty() { "–" } else { q.unit },
            if q.factor == 1.0 {
                q.si.to_string()
            } else {
                format!("{} (× {:.6e})", q.si, q.factor)
            },
            allowed(q),
            fallback(q),
            cell(q.doc)
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every quantity defined here is in [`QUANTITIES`] (so in the
    /// reference) and read by validation, and no key is listed twice.
    #[test]
    fn every_quantity_is_listed_once_and_validated() {
        let source = include_str!("keys.rs");
        let validate = [include_str!("validate.rs"), include_str!("surface.rs")].concat();
        let defined: Vec<&str> = source
            .lines()
            .filter_map(|l| {
                l.strip_prefix("pub(super) const ")?
                    .split_once(": Quantity =")
                    .map(|(n, _)| n)
            })
            .collect();
        assert_eq!(
            defined.len(),
            QUANTITIES.len(),
            "a quantity is defined but not listed: {defined:?}"
        );
        for name in &defined {
            assert!(
                validate.contains(&format!("keys::{name}")),
                "{name} is defined but never validated"
            );
        }
        let mut keys: Vec<&str> = QUANTITIES.iter().map(|q| q.key).collect();
        keys.sort_unstable();
        keys.dedup();
        assert_eq!(keys.len(), QUANTITIES.len(), "a key is listed twice");
    }

    /// A key another falls back on exists, and the SI factor of an angle
    /// is π/180.
    #[test]
    fn fallbacks_name_keys_and_angles_convert_to_radians() {
        for q in &QUANTITIES {
            if let Fallback::Key(k) = q.fallback {
                assert!(
                    QUANTITIES.iter().any(|o| o.key == k),
                    "{} falls back on unknown {k}",
                    q.key
                );
            }
            if q.unit == "deg" {
                assert_eq!(q.si, "rad");
                assert!((q.factor - std::f64::consts::PI / 180.0).abs() < 1e-18);
            } else {
                assert_eq!(q.factor, 1.0, "{}", q.key);
            }
        }
    }
}
