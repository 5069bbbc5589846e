//! Engines integrate sampled variants over the whole path and reduce each
//! variant to per-segment metrics (docs/model.md §9). Every engine implements
//! [`Engine`]; [`cpu::CpuEngine`] is the f64 reference.

pub mod cpu;
pub mod gpu;

use crate::sampling::Sample;
use crate::study::Study;

/// The metrics of one variant on one segment, docs/model.md §9. SI units.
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
    /// Ctrl-C or SIGTERM: the batch in flight was abandoned.
    #[error("interrupted")]
    Interrupted,
    /// No adapter that the requested backend may use.
    #[error("{0}")]
    NoAdapter(String),
    /// The study needs something this engine does not support.
    #[error("{0}")]
    Unsupported(String),
    /// The device failed (validation, out of memory, device lost); the
    /// outcomes of the variants finished before it, in sample order.
    #[error("GPU failure: {message}")]
    Device {
        message: String,
        completed: Vec<VariantOutcome>,
    },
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

/// `--backend auto` once a hardware GPU was found: the GPU engine, with the
/// CPU engine finishing whatever the GPU could not (device lost, out of
/// memory, unsupported study), and saying so in its [`BackendInfo`].
pub struct FallbackEngine {
    pub gpu: gpu::GpuEngine,
    pub cpu: cpu::CpuEngine,
    fallback: std::sync::Mutex<Option<(usize, String)>>,
}

impl FallbackEngine {
    pub fn new(gpu: gpu::GpuEngine, cpu: cpu::CpuEngine) -> Self {
        FallbackEngine {
            gpu,
            cpu,
            fallback: std::sync::Mutex::new(None),
        }
    }

    /// Variants the GPU finished and why the CPU took over, if it did.
    pub fn fallback(&self) -> Option<(usize, String)> {
        self.fallback.lock().ok().and_then(|f| f.clone())
    }
}

impl Engine for FallbackEngine {
    fn info(&self) -> BackendInfo {
        let gpu = self.gpu.info();
        match self.fallback() {
            None => gpu,
            Some((done, why)) => BackendInfo {
                backend: "gpu+cpu".into(),
                device: format!(
                    "{} for {done} variants, then {} ({why})",
                    gpu.device,
                    self.cpu.info().device
                ),
            },
        }
    }

    fn integrate(
        &self,
        study: &Study,
        samples: &[Sample],
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<Vec<VariantOutcome>, EngineError> {
        let (mut done, why) = match self.gpu.integrate(study, samples, progress) {
            Ok(all) => return Ok(all),
            Err(EngineError::Device { message, completed }) => (completed, message),
            Err(EngineError::Unsupported(message)) => (Vec::new(), message),
            Err(e) => return Err(e),
        };
        if crate::interrupt::requested() {
            return Err(EngineError::Interrupted);
        }
        eprintln!(
            "warning: the GPU stopped after {} of {} variants ({why}); the CPU engine finishes the rest",
            done.len(),
            samples.len()
        );
        if let Ok(mut f) = self.fallback.lock() {
            *f = Some((done.len(), why));
        }
        let rest = self.cpu.integrate(study, &samples[done.len()..], progress)?;
        done.extend(rest);
        Ok(done)
    }
}
