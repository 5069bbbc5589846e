//! The errors of the application layer: a run's ([`RunError`]) and a
//! durable run's or merge's ([`DurableError`]), each variant carrying the
//! folder or file it is about and the reason as fields.

use std::path::PathBuf;

use crate::engine::EngineError;
use crate::output::OutputError;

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
    #[error("interrupted after {} of {} variants; run the same command again to resume", crate::numbers::count(*done), crate::numbers::count(*total))]
    Interrupted { done: u64, total: u64 },
    /// Interrupted while the final files were assembled: nothing was
    /// published (no results manifest); the batches or shards are kept.
    #[error("interrupted while assembling the final files: no results were published, the batches or shards they come from are kept; run the same command again to assemble them")]
    InterruptedAssembly,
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
