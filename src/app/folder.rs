//! The one check of a results folder before `run`, `merge` or `sweep`
//! writes into it: results already there must come from the same study
//! file (SHA-256) and seed, or the command refuses (unless `--force`).

use std::path::Path;

use super::DurableError;
use crate::output::description::RunDescription;
use crate::output::files::{LOCK_FILE, MANIFESTED_FILES, RESULTS_MANIFEST, WORK_DIR};
use crate::output::safe_file::{check_folder, check_regular, no_follow, MAX_STATE_BYTES};

/// Which study and seed results are of: the study's content hash where
/// both sides have one (a comment edited since does not matter), else the
/// file's bytes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ResultsIdentity<'a> {
    pub study_name: &'a str,
    pub study_sha256: &'a str,
    pub content_sha256: Option<&'a str>,
    pub seed: u64,
}

impl<'a> ResultsIdentity<'a> {
    /// The identity of results of `study` with `seed`.
    pub(crate) fn of(study: &'a crate::study::Study, seed: u64) -> Self {
        ResultsIdentity {
            study_name: &study.name,
            study_sha256: &study.hash,
            content_sha256: Some(&study.content_hash),
            seed,
        }
    }

    /// The identity recorded in a results file's description.
    pub(crate) fn recorded(d: &'a RunDescription) -> Self {
        ResultsIdentity {
            study_name: &d.study_name,
            study_sha256: &d.study_sha256,
            content_sha256: d.study_content_sha256.as_deref(),
            seed: d.seed,
        }
    }

    /// True when `d` holds results of this study and seed.
    pub(crate) fn matches(&self, d: &RunDescription) -> bool {
        let same_study = match (self.content_sha256, d.study_content_sha256.as_deref()) {
            (Some(a), Some(b)) => a == b,
            _ => self.study_sha256 == d.study_sha256,
        };
        same_study && self.seed == d.seed
    }
}

/// The grindmc description of the results file `dir/file`: `None` when
/// there is none, an error naming the file when it cannot be read as one.
pub(crate) fn existing_results(dir: &Path, file: &str) -> Result<Option<RunDescription>, String> {
    let path = dir.join(file);
    if !path.exists() {
        return Ok(None);
    }
    RunDescription::read(&path)
        .ok()
        .map(Some)
        .ok_or_else(|| format!("a {file} that grindmc cannot read"))
}

/// Refuses when `dir/file` exists and holds results of another study or
/// seed than `identity`, or cannot be read as grindmc results at all.
pub(crate) fn check_results_folder(dir: &Path, file: &str, identity: ResultsIdentity<'_>) -> Result<(), DurableError> {
    refuse_what_grindmc_did_not_make(dir)?;
    let what = match existing_results(dir, file) {
        Ok(None) => return Ok(()),
        Ok(Some(d)) if identity.matches(&d) => return Ok(()),
        Ok(Some(d)) => format!("results of {}", d.identity()),
        Err(what) => what,
    };
    Err(DurableError::Conflict {
        dir: dir.to_path_buf(),
        why: format!(
            "holds {what}, not of {} (sha256 {}) with seed {}; use --force to replace them, or another --out",
            identity.study_name, identity.study_sha256, identity.seed
        ),
    })
}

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
    refuse_a_file_for_the_folder(dir)?;
    std::fs::create_dir_all(dir).map_err(|source| crate::app::RunError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    refuse_what_grindmc_did_not_make(dir)?;
    let path = dir.join(LOCK_FILE);
    let io = |source| {
        crate::app::RunError::Output(crate::output::OutputError::Io {
            path: path.clone(),
            source,
        })
    };
    let mut file = no_follow(
        std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false),
    )
    .open(&path)
    .map_err(io)?;
    if !file.metadata().map_err(io)?.is_file() {
        return Err(bad_name(&path, "is not a regular file".into()));
    }
    match file.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = Read::by_ref(&mut file)
                .take(MAX_STATE_BYTES)
                .read_to_string(&mut holder);
            let holder = holder.trim();
            return Err(DurableError::Locked {
                dir: dir.to_path_buf(),
                holder: (!holder.is_empty()).then(|| holder.to_string()),
            });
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
    let removed = remove_leftovers(dir) + remove_leftovers(&dir.join(WORK_DIR));
    if removed > 0 {
        eprintln!(
            "{}: removed {removed} temporary file(s) left by an interrupted or killed command",
            dir.display()
        );
    }
    Ok(FolderLock { _file: file })
}

/// A refusal of `path`, a name grindmc owns in a results folder, as bad input.
fn bad_name(path: &Path, why: String) -> DurableError {
    DurableError::BadFolder {
        path: path.to_path_buf(),
        why,
    }
}

/// Refuses a results folder where one of the names grindmc writes is a
/// symbolic link, or a FIFO, device or socket, or where its working folder
/// is not a folder: grindmc would otherwise write through it, outside the
/// folder, or hang reading it. (A folder in a file's place is harmless:
/// reading it fails, and so does the rename over it, each naming it.)
fn refuse_what_grindmc_did_not_make(dir: &Path) -> Result<(), DurableError> {
    refuse_a_file_for_the_folder(dir)?;
    let files = MANIFESTED_FILES.iter().chain([&LOCK_FILE, &RESULTS_MANIFEST]);
    for name in files {
        let path = dir.join(name);
        if path.symlink_metadata().is_ok_and(|m| m.is_dir()) {
            continue;
        }
        check_regular(&path).map_err(|e| bad_name(&path, e.to_string()))?;
    }
    let work = dir.join(WORK_DIR);
    check_folder(&work).map_err(|e| bad_name(&work, e.to_string()))
}

/// Refuses a results folder that exists and is not a folder (bad input).
fn refuse_a_file_for_the_folder(dir: &Path) -> Result<(), DurableError> {
    if dir.exists() && !dir.is_dir() {
        return Err(DurableError::BadFolder {
            path: dir.to_path_buf(),
            why: "is a file, not a folder; give --out a folder (it is created if missing)".into(),
        });
    }
    Ok(())
}

/// How long a temporary file goes unwritten before it counts as left by a
/// command that was killed: a write in progress touches its file far more
/// often (commands that do not lock, such as `report`, may be writing one).
const LEFTOVER_AGE: std::time::Duration = std::time::Duration::from_secs(60);

/// Removes the temporary files ([`crate::output::atomic`]'s
/// `.grindmc-*.tmp`) that a killed command left in `dir`, when they have
/// not been written for [`LEFTOVER_AGE`]; returns how many. Called under
/// the folder's lock; a link of that name is removed, never followed.
fn remove_leftovers(dir: &Path) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let (prefix, suffix) = crate::output::atomic::TEMPORARY_NAME;
    let now = std::time::SystemTime::now();
    entries
        .filter_map(Result::ok)
        .filter(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            name.starts_with(prefix) && name.ends_with(suffix)
        })
        .filter(|e| {
            e.metadata()
                .ok()
                .and_then(|m| m.modified().ok())
                .and_then(|t| now.duration_since(t).ok())
                .is_some_and(|age| age >= LEFTOVER_AGE)
        })
        .filter(|e| std::fs::remove_file(e.path()).is_ok())
        .count()
}
