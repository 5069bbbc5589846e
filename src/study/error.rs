//! The study layer's one error: what is wrong in a study file, naming the
//! file, the key path (or line and column) and the value, and what is
//! allowed.

use std::path::PathBuf;

/// An error in a study file, with the file, the key path and the value.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error("{file}: cannot read the study file: {source}")]
    Read {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Not the file the results were made from. Its own SHA-256 is not
    /// said: the name may come from a results file, not from the user, and
    /// the message would hand out a digest of any file grindmc can read.
    #[error("{file}: changed since the run (its SHA-256 is not the {recorded} the results record): not read")]
    Changed { file: PathBuf, recorded: String },
    #[error("{file}:{line}:{column}: {message}")]
    Syntax {
        file: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{file}:{line}:{column}: {table}: unknown key `{unknown}`{hint}")]
    UnknownKey {
        file: PathBuf,
        line: usize,
        column: usize,
        table: String,
        unknown: String,
        hint: String,
    },
    #[error("{file}: {key} = {value}: {allowed}")]
    Invalid {
        file: PathBuf,
        key: String,
        value: String,
        allowed: String,
    },
    #[error("{file}: {key}: missing: {allowed}")]
    Missing {
        file: PathBuf,
        key: String,
        allowed: String,
    },
}
