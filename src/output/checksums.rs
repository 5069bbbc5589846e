//! The results manifest: the SHA-256 of every final file of a results
//! folder, written last (atomically) in `sha256sum`'s format, so that
//! `sha256sum -c results.sha256` checks it too. Commands that read results
//! verify it first and refuse a folder whose files were changed or whose
//! manifest is missing.

use std::fs::File;
use std::io::Read;
use std::path::Path;

use sha2::{Digest, Sha256};

use super::atomic::write_text_atomic;
use super::files::{MANIFESTED_FILES, RESULTS_MANIFEST};
use super::safe_file::{check_regular, open_regular, read_text_limited, MAX_MANIFEST_BYTES};
use super::OutputError;

/// The SHA-256 of a regular file's contents, lower-case hex (a link, FIFO
/// or device is refused: reading one may never end).
pub(crate) fn sha256_file(path: &Path) -> std::io::Result<String> {
    let mut file: File = open_regular(path)?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = file.read(&mut buf)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(format!("{:x}", hasher.finalize()))
}

/// One line of a manifest in `sha256sum`'s format: 64 hex digits, a
/// space, then a space (text mode) or `*` (binary mode), then the name.
/// The digest is returned in lower case, as [`sha256_file`] gives it.
fn parse_line(line: &str) -> Option<(String, &str)> {
    let (sum, rest) = line.split_at_checked(64)?;
    let name = rest.strip_prefix("  ").or_else(|| rest.strip_prefix(" *"))?;
    sum.bytes()
        .all(|b| b.is_ascii_hexdigit())
        .then(|| (sum.to_ascii_lowercase(), name))
}

/// The entries (file name, SHA-256) of the manifest grindmc wrote: only
/// well-formed lines naming one of grindmc's files that is there (a
/// regular file), the first line of each name. Lines it did not write (or
/// a manifest it cannot read, a link among them) are dropped: the
/// rewritten manifest lists what grindmc wrote.
fn entries(dir: &Path) -> Vec<(String, String)> {
    let text = read_text_limited(&dir.join(RESULTS_MANIFEST), MAX_MANIFEST_BYTES).unwrap_or_default();
    let mut entries: Vec<(String, String)> = Vec::new();
    for (sum, name) in text.lines().filter_map(parse_line) {
        let listed = entries.iter().any(|(n, _)| n == name);
        let present = || check_regular(&dir.join(name)).unwrap_or(false);
        if MANIFESTED_FILES.contains(&name) && !listed && present() {
            entries.push((name.to_string(), sum));
        }
    }
    entries
}

fn write_entries(dir: &Path, entries: &[(String, String)]) -> Result<(), OutputError> {
    let path = dir.join(RESULTS_MANIFEST);
    if entries.is_empty() {
        return match std::fs::remove_file(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(OutputError::Io { path, source: e }),
            _ => Ok(()),
        };
    }
    let text: String = entries.iter().map(|(name, sum)| format!("{sum}  {name}\n")).collect();
    write_text_atomic(&path, &text)
}

/// Records the SHA-256 of `files` (names in `dir`) in `dir/results.sha256`,
/// atomically, keeping the entries of the folder's other files (a sweep's
/// file beside a run's).
pub(crate) fn record_in_manifest(dir: &Path, files: &[&str]) -> Result<(), OutputError> {
    let mut kept: Vec<(String, String)> = entries(dir)
        .into_iter()
        .filter(|(name, _)| !files.contains(&name.as_str()))
        .collect();
    // The files in parallel: hashing is most of the time a run's last step takes.
    use rayon::prelude::*;
    let sums: Vec<(String, String)> = files
        .par_iter()
        .map(|name| {
            let path = dir.join(name);
            let sum = sha256_file(&path).map_err(|source| OutputError::Io { path, source })?;
            Ok((name.to_string(), sum))
        })
        .collect::<Result<_, OutputError>>()?;
    kept.extend(sums);
    write_entries(dir, &kept)
}

/// Removes the entries of `files` before they are replaced, so that the
/// manifest never vouches for a file being rewritten.
pub(crate) fn forget_in_manifest(dir: &Path, files: &[&str]) -> Result<(), OutputError> {
    let all = entries(dir);
    let kept: Vec<(String, String)> = all
        .iter()
        .filter(|(name, _)| !files.contains(&name.as_str()))
        .cloned()
        .collect();
    if kept.len() == all.len() {
        return Ok(());
    }
    write_entries(dir, &kept)
}

/// Why a results folder failed verification.
#[derive(Debug, thiserror::Error)]
pub enum VerifyError {
    #[error("{0}: no {RESULTS_MANIFEST}: not complete grindmc results, or written before manifests existed; pass --no-verify to read it anyway")]
    Missing(std::path::PathBuf),
    #[error("{path}: {message}")]
    Unreadable { path: std::path::PathBuf, message: String },
    #[error("{path}: its SHA-256 differs from the one in {RESULTS_MANIFEST}: the file was changed after grindmc wrote it; pass --no-verify if that was on purpose")]
    Changed { path: std::path::PathBuf },
}

/// Checks every file listed in `dir/results.sha256`, and that each of
/// `required` is listed.
pub fn verify_results(dir: &Path, required: &[&str]) -> Result<(), VerifyError> {
    let manifest = dir.join(RESULTS_MANIFEST);
    let text = match read_text_limited(&manifest, MAX_MANIFEST_BYTES) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(VerifyError::Missing(dir.to_path_buf())),
        Err(e) => {
            return Err(VerifyError::Unreadable {
                path: manifest,
                message: e.to_string(),
            })
        }
    };
    let unreadable = |message: String| VerifyError::Unreadable {
        path: manifest.clone(),
        message,
    };
    let mut listed = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let Some((sum, name)) = parse_line(line) else {
            return Err(unreadable(format!(
                "line {}: not `SHA256  FILE` (64 hex digits, two spaces or a space and `*`, a file name)",
                k + 1
            )));
        };
        if name.contains('/') || name.contains('\\') || name.starts_with('.') {
            return Err(unreadable(format!(
                "line {}: `{name}` is not a file of this folder",
                k + 1
            )));
        }
        let path = dir.join(name);
        let actual = sha256_file(&path).map_err(|e| VerifyError::Unreadable {
            path: path.clone(),
            message: e.to_string(),
        })?;
        if actual != sum {
            return Err(VerifyError::Changed { path });
        }
        listed.push(name);
    }
    if let Some(name) = required.iter().find(|r| !listed.contains(r)) {
        return Err(unreadable(format!("does not list {name}")));
    }
    Ok(())
}
