//! Engines integrate sampled variants over the whole path and reduce each
//! variant to per-segment metrics (docs/model.md §9). Every engine implements
//! [`Engine`]; [`cpu::CpuEngine`] is the f64 reference. Engines read no
//! global state: progress reporting and the request to stop come with each
//! call, in a [`Control`].

pub mod cpu;
pub mod gpu;

use std::sync::atomic::{AtomicBool, Ordering};

use crate::model::VariantOutcome;
use crate::sampling::Sample;
use crate::study::Study;

/// What the caller hands an engine along with the work: where to report
/// progress, and a flag that asks the engine to abandon the batch in flight
/// (set by Ctrl-C or SIGTERM in the command line).
#[derive(Clone, Copy)]
pub struct Control<'a> {
    /// Called with the number of variants finished since its last call.
    pub progress: &'a (dyn Fn(u64) + Sync),
    /// True: stop at the next safe point and return [`EngineError::Interrupted`].
    pub stop: &'a AtomicBool,
}

impl Control<'_> {
    /// Reports `variants` more variants finished.
    #[inline]
    pub fn report(&self, variants: u64) {
        (self.progress)(variants)
    }

    /// True once the caller asked the engine to stop.
    #[inline]
    pub(crate) fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

impl Control<'static> {
    /// No progress display and no request to stop: tests and benchmarks.
    pub fn unattended() -> Self {
        Control {
            progress: &ignore_progress,
            stop: &NEVER_STOP,
        }
    }
}

pub(crate) static NEVER_STOP: AtomicBool = AtomicBool::new(false);

fn ignore_progress(_: u64) {}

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

    /// Integrates each sample's variant, reporting progress and watching for
    /// a request to stop through `control`. Outcomes are in sample order.
    fn integrate(
        &self,
        study: &Study,
        samples: &[Sample],
        control: Control<'_>,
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
                    "{} for {} variants, then {} ({why})",
                    gpu.device,
                    crate::numbers::count(done as u64),
                    self.cpu.info().device
                ),
            },
        }
    }

    fn integrate(
        &self,
        study: &Study,
        samples: &[Sample],
        control: Control<'_>,
    ) -> Result<Vec<VariantOutcome>, EngineError> {
        let (mut done, why) = match self.gpu.integrate(study, samples, control) {
            Ok(all) => return Ok(all),
            Err(EngineError::Device { message, completed }) => (completed, message),
            Err(EngineError::Unsupported(message)) => (Vec::new(), message),
            Err(e) => return Err(e),
        };
        if control.stop_requested() {
            return Err(EngineError::Interrupted);
        }
        eprintln!(
            "warning: the GPU stopped after {} of {} variants ({why}); the CPU engine finishes the rest",
            crate::numbers::count(done.len() as u64),
            crate::numbers::count(samples.len() as u64)
        );
        if let Ok(mut f) = self.fallback.lock() {
            *f = Some((done.len(), why));
        }
        let rest = self.cpu.integrate(study, &samples[done.len()..], control)?;
        done.extend(rest);
        Ok(done)
    }
}
