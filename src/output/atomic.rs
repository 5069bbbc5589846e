//! The one way grindmc writes a file: into a temporary file in the target's
//! folder, fsynced, renamed over the target (`tempfile`'s `persist`), then
//! the folder fsynced. A reader sees the old file or the new one, never part
//! of one; after a failure or an interrupt the temporary file is removed
//! (by the OS's cleanup of an unpersisted temporary file on drop).

use std::fs::File;
use std::path::{Path, PathBuf};

use super::OutputError;

/// The prefix and suffix of a temporary file's name (`.grindmc-XXXXXX.tmp`).
pub(crate) const TEMPORARY_NAME: (&str, &str) = (".grindmc-", ".tmp");

/// Writes `path` atomically with `write`, which fills the open file.
pub(crate) fn write_atomically<T>(
    path: &Path,
    write: impl FnOnce(&mut File) -> Result<T, OutputError>,
) -> Result<T, OutputError> {
    let dir = folder_of(path);
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| OutputError::Io { path, source }
    };
    let mut builder = tempfile::Builder::new();
    builder.prefix(TEMPORARY_NAME.0).suffix(TEMPORARY_NAME.1);
    // Created as any file the user makes (0666 less the umask: 0644 by
    // default), so that colleagues on a shared drive can read the results;
    // tempfile's own default, 0600, would keep them to their owner.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let mut tmp = builder.tempfile_in(&dir).map_err(io(&dir))?;
    let value = write(tmp.as_file_mut())?;
    tmp.as_file().sync_all().map_err(io(tmp.path()))?;
    tmp.persist(path).map_err(|e| OutputError::Io {
        path: path.to_path_buf(),
        source: e.error,
    })?;
    sync_dir(&dir);
    Ok(value)
}

/// Writes `text` to `path` atomically.
pub(crate) fn write_text_atomic(path: &Path, text: &str) -> Result<(), OutputError> {
    use std::io::Write;
    write_atomically(path, |f| {
        f.write_all(text.as_bytes()).map_err(|source| OutputError::Io {
            path: path.to_path_buf(),
            source,
        })
    })
}

/// The folder a file lives in (`.` for a bare file name).
fn folder_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Makes renames in `dir` durable; not every platform can fsync a folder.
pub(crate) fn sync_dir(dir: &Path) {
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
}
