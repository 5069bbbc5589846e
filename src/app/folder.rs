//! The one check of a results folder before `run`, `merge` or `sweep`
//! writes into it: results already there must come from the same study
//! file (SHA-256) and seed, or the command refuses (unless `--force`).

use std::path::Path;

use super::DurableError;
use crate::output::description::RunDescription;
use crate::output::parquet::open_reader;

/// Refuses when `dir/file` exists and holds results of another study file
/// or seed than `study_sha256` and `seed`, or cannot be read as grindmc
/// results at all.
pub(crate) fn check_results_folder(
    dir: &Path,
    file: &str,
    study_name: &str,
    study_sha256: &str,
    seed: u64,
) -> Result<(), DurableError> {
    let path = dir.join(file);
    if !path.exists() {
        return Ok(());
    }
    let existing = open_reader(&path)
        .ok()
        .and_then(|(meta, _, _)| RunDescription::from_metadata(&meta).ok());
    let what = match &existing {
        Some(d) if d.study_sha256 == study_sha256 && d.seed == seed => return Ok(()),
        Some(d) => format!("results of {}", d.identity()),
        None => format!("a {file} that grindmc cannot read"),
    };
    Err(DurableError::Conflict(format!(
        "{}: holds {what}, not of {study_name} (sha256 {study_sha256}) with seed {seed}; use --force to replace them, or another --out",
        dir.display()
    )))
}

/// The lock file of a results folder. It is never deleted: the lock is the
/// OS's advisory lock on it, released when the holder exits or dies, so a
/// SIGKILLed run can be resumed at once.
pub const LOCK_FILE: &str = ".grindmc.lock";

/// An exclusive lock on a results folder, held while a command writes into
/// it; dropped (unlocked) with the value.
#[derive(Debug)]
pub struct FolderLock {
    _file: std::fs::File,
}

/// Creates `dir` if needed and locks it for this process, or refuses: when
/// `dir` is a file (bad input), cannot be created (a write failure), or
/// another process holds the lock (naming it).
pub fn lock_results_folder(dir: &Path) -> Result<FolderLock, DurableError> {
    use std::io::{Read, Seek, Write};
    if dir.exists() && !dir.is_dir() {
        return Err(DurableError::BadFolder(format!(
            "{}: is a file, not a folder; give --out a folder (it is created if missing)",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir).map_err(|source| crate::app::RunError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    let path = dir.join(LOCK_FILE);
    let io = |source| {
        crate::app::RunError::Output(crate::output::parquet::OutputError::Io {
            path: path.clone(),
            source,
        })
    };
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(io)?;
    match file.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = holder.trim();
            return Err(DurableError::Locked(format!(
                "{}: another grindmc process ({}) is writing into this folder; wait for it to end, or use another --out",
                dir.display(),
                if holder.is_empty() { "pid unknown".to_string() } else { holder.to_string() }
            )));
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(io(e).into()),
    }
    let holder = format!(
        "pid {} ({})",
        std::process::id(),
        std::env::args().collect::<Vec<_>>().join(" ")
    );
    file.set_len(0).map_err(io)?;
    file.rewind().map_err(io)?;
    file.write_all(holder.as_bytes()).map_err(io)?;
    Ok(FolderLock { _file: file })
}
