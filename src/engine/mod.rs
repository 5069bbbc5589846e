//! Engines integrate sampled variants over the whole path and reduce each
//! variant to per-segment metrics (MODEL.md §9). Every engine implements
//! [`Engine`]; [`cpu::CpuEngine`] is the f64 reference.

pub mod cpu;

use crate::sampling::Sample;
use crate::study::Study;

/// The metrics of one variant on one segment, MODEL.md §9. SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentMetrics {
    /// Any recorded step end with Fn = 0.
    pub lost: bool,
    /// Steps with Fn = 0 times Δt, s.
    pub loss_time: f64,
    /// Longest run of consecutive step ends with Fn = 0, times Δt, s.
    pub longest_loss: f64,
    /// Time from the segment's start to the first step end with Fn = 0, s.
    pub first_loss: Option<f64>,
    /// N.
    pub fn_min: f64,
    pub fn_max: f64,
    pub fn_mean: f64,
    pub fn_rms: f64,
    /// Max of μ·Fn, N.
    pub ft_max: f64,
    /// Σ Fn·Δt, N·s.
    pub impulse: f64,
    /// Kp·v_belt·impulse, m³ (None without a Preston coefficient).
    pub removal: Option<f64>,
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
#[derive(Clone, Debug, PartialEq)]
pub struct VariantOutcome {
    pub index: u64,
    /// Metrics per segment; empty when the variant failed.
    pub segments: Vec<SegmentMetrics>,
    pub failure: Option<Failure>,
}

/// Which engine (and device) ran a study, for metadata and summaries.
#[derive(Clone, Debug, PartialEq)]
pub struct BackendInfo {
    /// "cpu" or "gpu".
    pub backend: String,
    /// A human-readable description of the device.
    pub device: String,
}

/// An engine failed as a whole (not one variant).
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error("cannot start the CPU thread pool: {0}")]
    ThreadPool(String),
}

/// One interface for every engine.
pub trait Engine {
    /// Which backend and device this engine runs on.
    fn info(&self) -> BackendInfo;

    /// Integrates each sample's variant; `progress` is called with the number
    /// of variants finished since its last call. Outcomes are in sample order.
    fn integrate(
        &self,
        study: &Study,
        samples: &[Sample],
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<Vec<VariantOutcome>, EngineError>;
}
