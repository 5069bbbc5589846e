//! The application layer: what the commands do, built from the layers below.
//!
//! ```text
//! cli, report  →  app (simulate, durable runs, assembly, merge, sweep, sensitivity, trace)
//!              →  output (results files), engine (CPU, GPU), stats
//!              →  model, study, sampling
//! ```
//!
//! [`simulate`] runs a study in memory (tests, `bench`); [`durable`] runs
//! it in checksummed batches that survive interrupts, and [`assemble`]
//! streams the batches into the final files; [`merge`] joins shards;
//! [`sensitivity`] ranks the inputs; [`sweep`] runs parameter grids;
//! [`trace`] follows one variant step by step; [`auto_step`] chooses the
//! time step of `time_step = "auto"`.

pub mod assemble;
pub mod auto_step;
pub mod compare;
pub mod durable;
pub mod estimate;
pub mod folder;
pub mod merge;
mod progress;
pub mod sensitivity;
pub mod simulate;
pub mod sweep;
pub mod trace;
pub mod tune;

use std::path::PathBuf;

use crate::engine::EngineError;
use crate::output::OutputError;

pub use durable::{run_durable, shard_range, RunOptions, RunReport, StopReason};
pub use merge::{merge, MergeReport};
pub use progress::ProgressMode;
pub use simulate::{sample_variants, simulate, RunResults};

/// Errors of a run after the study was validated.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error("{path}: cannot create the output folder: {source}")]
    CreateDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The study at another time step is invalid (`time_step = "auto"`).
    #[error(transparent)]
    Study(#[from] crate::study::StudyError),
}

/// Errors of a batched run that are not engine or I/O failures.
#[derive(Debug, thiserror::Error)]
pub enum DurableError {
    #[error(transparent)]
    Run(#[from] RunError),
    /// The output folder (or its run manifest at `dir`) holds another
    /// study's results or unfinished run.
    #[error("{}: {why}", dir.display())]
    Conflict { dir: PathBuf, why: String },
    /// `merge` was given folders that are not one run's complete, disjoint
    /// shards; `dirs` are the folders concerned (none: the set as a whole).
    #[error("{}{why}", folders_prefix(dirs))]
    NotShards { dirs: Vec<PathBuf>, why: String },
    /// Another process (`holder`: its pid and command line, as its lock
    /// file says) holds the results folder's lock.
    #[error(
        "{}: another grindmc process ({}) is writing into this folder; wait for it to end, or use another --out",
        dir.display(),
        holder.as_deref().unwrap_or("pid unknown")
    )]
    Locked { dir: PathBuf, holder: Option<String> },
    /// A results folder's files do not match its results manifest.
    #[error(transparent)]
    Unverified(#[from] crate::output::checksums::VerifyError),
    /// The output folder cannot be one (a file, an input of the merge).
    #[error("{}: {why}", path.display())]
    BadFolder { path: PathBuf, why: String },
    /// A results folder's files contradict each other (damaged or edited).
    #[error("{}: {why}", path.display())]
    CorruptResults { path: PathBuf, why: String },
    /// The output folder already holds the finished results of exactly this
    /// run (not a failure: nothing is recomputed; `--force` recomputes).
    #[error("already complete")]
    AlreadyComplete(Box<crate::output::description::RunDescription>),
    /// Interrupted by Ctrl-C or SIGTERM; completed batches are kept.
    #[error("interrupted after {done} of {total} variants; run the same command again to resume")]
    Interrupted { done: u64, total: u64 },
}

/// `A: ` or `A and B: ` before a message about folders.
fn folders_prefix(dirs: &[PathBuf]) -> String {
    match dirs {
        [] => String::new(),
        dirs => {
            let names: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
            format!("{}: ", names.join(" and "))
        }
    }
}

impl From<OutputError> for DurableError {
    fn from(e: OutputError) -> Self {
        DurableError::Run(RunError::Output(e))
    }
}

impl From<EngineError> for DurableError {
    fn from(e: EngineError) -> Self {
        match e {
            EngineError::Interrupted => DurableError::Interrupted { done: 0, total: 0 },
            e => DurableError::Run(RunError::Engine(e)),
        }
    }
}
