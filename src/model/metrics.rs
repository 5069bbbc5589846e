//! What integration produces, docs/model.md §9: the metrics of one variant
//! on one segment, why a variant failed, and the state at one step end.
//! Engines produce these; statistics, results files and reports read them.

use super::loss::LossRuns;
use super::Vec3;

/// The metrics of one variant on one segment, docs/model.md §9. SI units.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SegmentMetrics {
    /// The normal force was zero somewhere in the segment (between step
    /// ends included, §9).
    pub lost: bool,
    /// Time with Fn = 0, s.
    pub loss_time: f64,
    /// Longest stretch with Fn = 0, s; cut at the segment's ends.
    pub longest_loss: f64,
    /// Time from the segment's start to the first instant with Fn = 0, s.
    pub first_loss: Option<f64>,
    /// Smallest and largest Fn at the segment's start and step ends, N.
    pub fn_min: f64,
    pub fn_max: f64,
    /// Time mean of Fn, N: `impulse` over the segment's integrated
    /// duration (steps · Δt), so that it is derivable exactly from
    /// `impulse` (docs/model.md §9).
    pub fn_mean: f64,
    /// Root mean square of Fn (trapezoidal rule), N.
    pub fn_rms: f64,
    /// Max of μ·Fn, N.
    pub ft_max: f64,
    /// ∫ Fn dt (trapezoidal rule), N·s.
    pub impulse: f64,
    /// Kp·v_belt·impulse, m³ (None without a Preston coefficient).
    pub removal: Option<f64>,
    /// The smallest and largest finished-surface error over the segment's
    /// judged stations, m (docs/model.md §16; None without `[surface]`, on
    /// an air move and on a segment without stations).
    pub error_min: Option<f64>,
    pub error_max: Option<f64>,
}

/// One segment's steps reduced as every engine keeps them: the step count,
/// the loss measures in steps ([`LossRuns`]), the step-end force extremes
/// and sums, and the forces at the segment's start and end. [`StepReduction::metrics`] turns it into the metrics of
/// docs/model.md §9, the same way for every engine.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepReduction {
    pub steps: f64,
    pub loss: LossRuns,
    /// Over the step ends, N.
    pub fn_min: f64,
    pub fn_max: f64,
    /// Σ Fn and Σ Fn² over the step ends, N and N².
    pub sum: f64,
    pub sum_sq: f64,
    /// Fn at the segment's start and at its last step end, N.
    pub fn_start: f64,
    pub fn_end: f64,
}

impl StepReduction {
    /// The metrics with time step `time_step` (s), friction `mu` and the
    /// Preston rate Kp·v_belt, if any.
    pub fn metrics(&self, time_step: f64, mu: f64, removal_rate: Option<f64>) -> SegmentMetrics {
        let steps = self.steps.max(1.0);
        // The trapezoidal rule over the segment's start and step ends.
        let (start, end) = (self.fn_start, self.fn_end);
        let sum = self.sum + 0.5 * (start - end);
        let sum_sq = self.sum_sq + 0.5 * (start * start - end * end);
        let impulse = sum * time_step;
        let duration = steps * time_step;
        let lost = self.loss.first >= 0.0;
        let fn_max = self.fn_max.max(start);
        SegmentMetrics {
            lost,
            loss_time: self.loss.loss * time_step,
            longest_loss: self.loss.longest * time_step,
            first_loss: lost.then_some(self.loss.first * time_step),
            fn_min: self.fn_min.min(start),
            fn_max,
            fn_rms: (sum_sq.max(0.0) / steps).sqrt(),
            ft_max: mu * fn_max,
            impulse,
            ..SegmentMetrics::default()
        }
        .with_derived_from_impulse(duration, removal_rate)
    }
}

impl SegmentMetrics {
    /// `fn_mean` (`impulse` over the segment's integrated `duration`, s)
    /// and `removal` (Preston's rate Kp·v_belt times `impulse`) from
    /// `impulse`: the one definition of both, which engines and the
    /// readers of `variants.parquet` (which does not store them) share,
    /// docs/model.md §9.
    pub fn with_derived_from_impulse(mut self, duration: f64, removal_rate: Option<f64>) -> Self {
        self.fn_mean = self.impulse / duration;
        self.removal = removal_rate.map(|rate| rate * self.impulse);
        self
    }
}

/// Why a variant's integration was abandoned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Failure {
    /// The state became NaN or infinite at path time `time` (s).
    NonFinite { time: f64 },
    /// |q| exceeded `solver.max_displacement` at path time `time` (s).
    Diverged { time: f64, displacement: f64 },
}

impl Failure {
    /// A short reason for summaries.
    pub fn reason(&self) -> &'static str {
        match self {
            Failure::NonFinite { .. } => "non-finite state",
            Failure::Diverged { .. } => "displacement bound exceeded",
        }
    }

    /// Path time of the failure, s.
    pub fn time(&self) -> f64 {
        match *self {
            Failure::NonFinite { time } | Failure::Diverged { time, .. } => time,
        }
    }
}

/// The outcome of one variant: its metrics per segment, or its failure.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VariantOutcome {
    pub index: u64,
    /// Metrics per segment; empty when the variant failed.
    pub segments: Vec<SegmentMetrics>,
    pub failure: Option<Failure>,
    /// The cumulative impulse at the surface layout's probes, N·s
    /// (docs/model.md §16); empty without `[surface]` or when it failed.
    pub probes: Vec<f64>,
}

/// The state at one recorded step end, as an engine's step-by-step walk reports it (`grindmc trace`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepEnd {
    /// Segment index.
    pub segment: usize,
    /// Path time, s.
    pub t: f64,
    pub q: Vec3,
    pub v: Vec3,
    /// Penetration, m, and its rate, m/s.
    pub p: f64,
    pub p_dot: f64,
    /// Both at the step's start (with this segment's coefficients: at a
    /// segment's first step they differ from the last step end's).
    pub p_start: f64,
    pub p_dot_start: f64,
    /// Normal force, N.
    pub fn_: f64,
}
