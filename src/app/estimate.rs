//! The work of a run before it starts: variant-steps, the time this machine
//! needs for them (from a short calibration on the run's own engine), and
//! the disk the results take, so that a night that cannot finish is refused
//! at 18:00, not found out at 06:00.

use std::time::Instant;

use super::progress::format_duration;
use super::{simulate, RunError};
use crate::engine::Engine;
use crate::model::{SegmentMetrics, VariantOutcome};
use crate::sampling::Sample;
use crate::study::Study;

/// Steps of each calibration variant: long enough to time, short enough to
/// cost well under a second.
const CALIBRATION_STEPS: usize = 2_000;
/// Variants of the calibration: enough to fill the CPU engine's lanes and threads.
const CALIBRATION_VARIANTS: u64 = 256;
/// Above these a run needs `--yes`.
pub const MAX_HOURS: f64 = 24.0;
pub const MAX_BYTES: f64 = 200e9;

/// What a run will cost.
#[derive(Clone, Debug)]
pub struct WorkEstimate {
    pub variants: u64,
    pub variant_steps: f64,
    /// Measured on the run's engine, variant-steps/s.
    pub rate: f64,
    pub seconds: f64,
    /// Peak disk use: the batches and the final files side by side.
    pub bytes: f64,
    /// Seconds the calibration took.
    pub calibration_seconds: f64,
}

impl WorkEstimate {
    /// One line for the terminal.
    pub fn describe(&self) -> String {
        let disk = if self.bytes > 0.0 {
            format!(", about {} of disk at the peak", bytes_text(self.bytes))
        } else {
            String::new()
        };
        format!(
            "work: {} variants, {:.3e} variant-steps, about {} on this machine ({:.3e} variant-steps/s measured){disk}",
            self.variants,
            self.variant_steps,
            format_duration(self.seconds),
            self.rate,
        )
    }

    /// The same work run in memory (`sweep`, `tune`): no batch files on disk.
    pub fn in_memory(self) -> Self {
        WorkEstimate { bytes: 0.0, ..self }
    }

    /// Why the run needs `--yes`, if it does.
    pub fn excess(&self) -> Option<String> {
        let mut why = Vec::new();
        if self.seconds > MAX_HOURS * 3600.0 {
            why.push(format!("more than {MAX_HOURS} h"));
        }
        if self.bytes > MAX_BYTES {
            why.push(format!("more than {} of disk", bytes_text(MAX_BYTES)));
        }
        (!why.is_empty()).then(|| why.join(" and "))
    }
}

/// Bytes per variant of the result files, uncompressed (an upper bound):
/// a row of 8-byte values per segment in variants.parquet, one per input in
/// samples.parquet.
fn bytes_per_variant(study: &Study) -> f64 {
    let columns = crate::output::variants::variants_schema().fields().len() as f64;
    let rows = study.segments.len() as f64 * columns * 8.0;
    let samples = (study.inputs.len() as f64 + 1.0) * 8.0;
    rows + samples
}

/// The study shortened to about [`CALIBRATION_STEPS`] steps per variant,
/// every segment kept (each one step at least), so that the calibration
/// exercises the same model as the run.
fn calibration_study(study: &Study) -> Study {
    let mut short = study.clone();
    let total = study.steps_per_variant().max(1) as f64;
    let scale = (CALIBRATION_STEPS as f64 / total).min(1.0);
    short.solver.warmup_steps = (study.solver.warmup_steps as f64 * scale) as usize;
    for seg in &mut short.segments {
        seg.steps = ((seg.steps as f64 * scale) as usize).max(1);
    }
    short
}

/// Measures the engine on a shortened copy of the study and scales to
/// `variants` variants.
pub fn estimate_work(study: &Study, engine: &dyn Engine, seed: u64, variants: u64) -> Result<WorkEstimate, RunError> {
    let short = calibration_study(study);
    let started = Instant::now();
    let results = simulate(&short, engine, seed, CALIBRATION_VARIANTS.min(variants.max(1)), false)?;
    let calibration_seconds = started.elapsed().as_secs_f64();
    let rate = results.variant_steps_per_second(&short);
    let variant_steps = variants as f64 * study.steps_per_variant() as f64;
    Ok(WorkEstimate {
        variants,
        variant_steps,
        rate,
        seconds: variant_steps / rate.max(1e-9),
        bytes: 2.0 * variants as f64 * bytes_per_variant(study),
        calibration_seconds,
    })
}

/// Bytes a run holds in memory at the peak for batches of `batch`
/// variants: three batches alive at once (one integrating, one queued for
/// the writer, one being written), each as its samples and outcomes and as
/// the Arrow columns they are encoded into.
pub fn batch_memory(study: &Study, batch: u64) -> f64 {
    use std::mem::size_of;
    let outcome = size_of::<VariantOutcome>() + study.segments.len() * size_of::<SegmentMetrics>();
    let sample = size_of::<Sample>() + study.inputs.len() * size_of::<f64>();
    3.0 * batch as f64 * ((outcome + sample) as f64 + bytes_per_variant(study))
}

/// The memory this machine has available for a new process, bytes
/// (Linux's `MemAvailable`); `None` where it cannot be read.
pub fn available_memory() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024.0)
}

/// The available memory when `needed` bytes are more than half of it
/// (the engine's, the reader's and the system's own buffers come on top):
/// the one rule for sizes that would otherwise abort the process.
pub fn beyond_memory(needed: f64) -> Option<f64> {
    available_memory().filter(|&available| needed > available / 2.0)
}

/// Free bytes for an unprivileged writer on the file system that holds
/// `path` (or the nearest folder above it that exists); `None` where it
/// cannot be asked.
pub fn free_disk(path: &std::path::Path) -> Option<f64> {
    let existing = path
        .ancestors()
        .find(|p| p.exists() && !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    free_disk_of(existing)
}

#[cfg(unix)]
fn free_disk_of(path: &std::path::Path) -> Option<f64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).ok()?;
    let mut stat = std::mem::MaybeUninit::<libc::statvfs>::zeroed();
    // SAFETY: `c` is a NUL-terminated path and `stat` a buffer of the
    // struct statvfs fills; it is read only when the call succeeded.
    let stat = unsafe {
        if libc::statvfs(c.as_ptr(), stat.as_mut_ptr()) != 0 {
            return None;
        }
        stat.assume_init()
    };
    Some(stat.f_bavail as f64 * stat.f_frsize as f64)
}

#[cfg(not(unix))]
fn free_disk_of(_: &std::path::Path) -> Option<f64> {
    None
}

pub(crate) fn bytes_text(bytes: f64) -> String {
    match bytes {
        b if b < 1e6 => format!("{:.0} kB", b / 1e3),
        b if b < 1e9 => format!("{:.0} MB", b / 1e6),
        b if b < 1e12 => format!("{:.1} GB", b / 1e9),
        b => format!("{:.3e} TB", b / 1e12),
    }
}

#[cfg(test)]
mod tests {
    use super::bytes_text;

    #[test]
    fn sizes_read_as_people_write_them() {
        assert_eq!(bytes_text(2.5e8), "250 MB");
        assert_eq!(bytes_text(3e10), "30.0 GB");
    }
}
