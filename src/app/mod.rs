//! The application layer: what the commands do, built from the layers below.
//!
//! ```text
//! cli, report, present  →  app (simulate, durable runs, assembly, merge, sweep, tune, compare, trace)
//!              →  output (results files), engine (CPU, GPU), stats
//!              →  model, study, sampling
//! ```
//!
//! [`simulate`] runs a study in memory (tests, `bench`); [`durable`] runs
//! it in checksummed batches that survive interrupts, and [`assemble`]
//! streams the batches into the final files; [`merge`] joins shards;
//! [`sensitivity`] ranks the inputs; [`sweep`] runs parameter grids;
//! [`trace`] follows one variant step by step; [`auto_step`] chooses the
//! time step of `time_step = "auto"`. The layer's errors are in `error`
//! ([`RunError`], [`DurableError`]); a command's own (`CompareError`,
//! `SweepError`, `TuneError`) wrap them beside the command.

pub mod assemble;
pub mod auto_step;
pub mod belt_life;
pub mod check;
pub mod compare;
pub mod durable;
pub mod estimate;
pub mod folder;
pub mod merge;
mod progress;
pub(crate) use progress::format_duration;
pub mod rare;
pub mod sensitivity;
pub mod simulate;
pub mod sweep;
pub mod trace;
pub mod tune;

mod error;

pub use assemble::Profile;
pub use durable::{run_durable, shard_range, RunOptions, RunReport, StopReason};
pub use error::{DurableError, RunError};
pub use merge::{merge, MergeReport};
pub use progress::ProgressMode;
pub use simulate::{sample_variants, simulate, RunResults};
