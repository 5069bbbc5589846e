//! The work of a run before it starts: variant-steps, the time this machine
//! needs for them (from a short calibration on the run's own engine), and
//! the disk the results take, so that a night that cannot finish is refused
//! at 18:00, not found out at 06:00.

use std::time::Instant;

use super::progress::format_duration;
use super::{simulate, RunError};
use crate::engine::Engine;
use crate::model::{SegmentMetrics, VariantOutcome};
use crate::numbers::count;
use crate::output::path_segments::PathSegments;
use crate::output::OutputError;
use crate::sampling::Sample;
use crate::stats::sensitivity::{segment_sensitivity, RankedInput, Sensitivity};
use crate::study::Study;

/// Steps of each calibration variant: long enough to time, short enough to
/// cost well under a second.
const CALIBRATION_STEPS: usize = 2_000;
/// Variants of the calibration: enough to fill the CPU engine's lanes and threads.
const CALIBRATION_VARIANTS: u64 = 256;
/// Inputs, variants and rows of the assembly's calibration: enough to time,
/// a few milliseconds to run.
const ASSEMBLY_CALIBRATION_INPUTS: usize = 32;
const ASSEMBLY_CALIBRATION_VARIANTS: usize = 8_192;
const ASSEMBLY_CALIBRATION_ROWS: usize = 32_768;
/// Outcomes each segment's sensitivity is computed for (lost, loss_time,
/// fn_min, fn_max: `app::sensitivity`).
const SENSITIVITY_OUTCOMES: usize = 4;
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
    /// Integration and assembly together.
    pub seconds: f64,
    /// Peak disk use: the batches and the final files side by side.
    pub bytes: f64,
    /// What assembling the results costs (zero for work in memory).
    pub assembly: AssemblyCost,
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
        let assembly = if self.assembly.seconds >= 1.0 {
            format!(" (assembly about {})", format_duration(self.assembly.seconds))
        } else {
            String::new()
        };
        let memory = if self.assembly.bytes >= 1e8 {
            format!(", about {} of memory to assemble", bytes_text(self.assembly.bytes))
        } else {
            String::new()
        };
        format!(
            "work: {} variants, {:.3e} variant-steps, about {}{assembly} on this machine ({:.3e} variant-steps/s measured){disk}{memory}",
            count(self.variants),
            self.variant_steps,
            format_duration(self.seconds),
            self.rate,
        )
    }

    /// The same work run in memory (`sweep`, `tune`): no batch files on
    /// disk, no assembly of them.
    pub fn in_memory(self) -> Self {
        WorkEstimate {
            bytes: 0.0,
            seconds: self.seconds - self.assembly.seconds,
            assembly: AssemblyCost::default(),
            ..self
        }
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
/// samples.parquet, and with `[surface]` a 4-byte error per station in
/// the stations files.
fn bytes_per_variant(study: &Study) -> f64 {
    let columns = crate::output::variants::variants_schema().fields().len() as f64;
    let rows = study.segments.len() as f64 * columns * 8.0;
    let samples = (study.inputs.len() as f64 + 1.0) * 8.0;
    rows + samples + 4.0 * stations(study) as f64
}

/// The study's finished-surface stations (0 without `[surface]`).
fn stations(study: &Study) -> usize {
    study.surface_layout().map_or(0, |l| l.stations.len())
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
    let assembly = assembly_cost(study, variants)?;
    Ok(WorkEstimate {
        variants,
        variant_steps,
        rate,
        seconds: variant_steps / rate.max(1e-9) + assembly.seconds,
        bytes: 2.0 * variants as f64 * bytes_per_variant(study),
        assembly,
        calibration_seconds,
    })
}

/// What assembling a durable run's results costs beyond reading and
/// writing its per-variant files: the sensitivity of every input for every
/// segment and outcome (docs/model.md §10), over the first
/// [`sensitivity_variants`](super::assemble::sensitivity_variants)
/// variants, and its rows in memory and in `sensitivity.parquet`. A study
/// of 1000 segments and 1000 inputs has 4 million rows: the assembly, not
/// the integration, is then most of the run.
#[derive(Clone, Copy, Debug, Default)]
pub struct AssemblyCost {
    pub seconds: f64,
    /// Peak memory: the inputs and outcomes kept for the sensitivity, and
    /// its rows with their Arrow columns.
    pub bytes: f64,
}

/// [`AssemblyCost`] of `variants` variants of `study`: the sensitivity of
/// a few synthetic inputs over synthetic outcomes of the run's variant
/// count (up to [`ASSEMBLY_CALIBRATION_VARIANTS`]), and the encoding of
/// their rows, each timed here and scaled to the run's inputs, segments,
/// variants and rows.
pub fn assembly_cost(study: &Study, variants: u64) -> Result<AssemblyCost, OutputError> {
    let n = usize::try_from(variants)
        .unwrap_or(usize::MAX)
        .min(super::assemble::sensitivity_variants())
        .max(1);
    let n_cal = n.min(ASSEMBLY_CALIBRATION_VARIANTS);
    let inputs = study.inputs.len().max(1);
    let k = inputs.min(ASSEMBLY_CALIBRATION_INPUTS);
    let segments = study.segments.len() + 1; // and the part
    let rows = (segments * inputs * SENSITIVITY_OUTCOMES) as f64;

    let ranked: Vec<RankedInput> = (0..k)
        .map(|i| RankedInput::new(format!("input-{i}"), &scatter(n_cal, i as u64 + 1)))
        .collect();
    let lost: Vec<f64> = scatter(n_cal, 0).iter().map(|x| (*x < 0.3) as u8 as f64).collect();
    let outcomes = [
        ("lost", lost),
        ("loss_time", scatter(n_cal, 101)),
        ("fn_min", scatter(n_cal, 102)),
        ("fn_max", scatter(n_cal, 103)),
    ];
    let timed = Instant::now();
    let calibration_rows = segment_sensitivity(Some(0), &ranked, &outcomes);
    let per_segment = timed.elapsed().as_secs_f64() * (inputs as f64 / k as f64) * (n as f64 / n_cal as f64);

    let many: Vec<Sensitivity> = calibration_rows
        .iter()
        .cycle()
        .take((rows as usize).clamp(1, ASSEMBLY_CALIBRATION_ROWS))
        .cloned()
        .collect();
    let timed = Instant::now();
    crate::output::sensitivity::encoded_size(&PathSegments::of(study), &many)?;
    let per_row = timed.elapsed().as_secs_f64() / many.len() as f64;

    // The profile's statistics hold at most the budget's values at a time
    // (a group of stations' columns, or one station's streamed): 4 bytes a
    // value read, 8 more as they are sorted.
    let profile = 12.0 * (stations(study) as f64 * variants as f64).min(super::assemble::PROFILE_BUDGET as f64);
    Ok(AssemblyCost {
        seconds: per_segment * segments as f64 + per_row * rows,
        bytes: sensitivity_memory(study, n, rows).max(profile),
    })
}

/// Bytes the assembly holds for the sensitivity at its peak: every input's
/// values and ranks over `n` variants, each segment's outcomes and flags,
/// and the `rows` rows (each with its input's name) twice, as rows and as
/// Arrow columns.
fn sensitivity_memory(study: &Study, n: usize, rows: f64) -> f64 {
    use std::mem::size_of;
    let n = n as f64;
    let inputs = study.inputs.len() as f64 * n * 2.0 * size_of::<f64>() as f64;
    let outcomes = study.segments.len() as f64 * n * (SENSITIVITY_OUTCOMES * size_of::<f64>() + 2) as f64;
    // A row's two strings are heap allocations of at least 16 bytes each.
    let row = size_of::<Sensitivity>() as f64 + 2.0 * 32.0;
    inputs + outcomes + 2.0 * rows * row
}

/// `n` numbers spread over [0, 1) in an order that differs for each `seed`
/// (a multiplicative hash of the index): columns to rank that are neither
/// sorted nor tied.
fn scatter(n: usize, seed: u64) -> Vec<f64> {
    (0..n as u64)
        .map(|i| {
            let h = (i ^ seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            (h >> 11) as f64 / (1u64 << 53) as f64
        })
        .collect()
}

/// Bytes a run holds in memory at the peak for batches of `batch`
/// variants: three batches alive at once (one integrating, one queued for
/// the writer, one being written), each as its samples and outcomes and as
/// the Arrow columns they are encoded into.
pub fn batch_memory(study: &Study, batch: u64) -> f64 {
    3.0 * (run_memory(study, batch) + batch as f64 * bytes_per_variant(study))
}

/// Bytes that `variants` variants' samples and outcomes hold in memory: a
/// batch, or the whole of a run kept in memory (`sweep`'s grid points,
/// `tune`'s evaluations and verification, rare-event runs).
pub fn run_memory(study: &Study, variants: u64) -> f64 {
    use std::mem::size_of;
    // With [surface], two impulses per station (the probes) and an error per station.
    let surface = 3 * stations(study) * size_of::<f64>();
    let outcome = size_of::<VariantOutcome>() + study.segments.len() * size_of::<SegmentMetrics>() + surface;
    let sample = size_of::<Sample>() + study.inputs.len() * size_of::<f64>();
    variants as f64 * (outcome + sample) as f64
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
