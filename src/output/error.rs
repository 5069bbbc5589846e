//! The one error type of the results layer: every failure to write or read
//! a results file, naming the file.

use std::io;
use std::path::PathBuf;

use arrow_schema::ArrowError;
use parquet::errors::ParquetError;

/// Writing or reading results failed.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("{path}: {source}")]
    Parquet {
        path: PathBuf,
        #[source]
        source: ParquetError,
    },
    /// Copying encoded row groups from `from` into `to` failed: reading
    /// the one or writing the other.
    #[error("{to}: while copying the row groups of {from} into it: {source}")]
    Copy {
        to: PathBuf,
        from: PathBuf,
        #[source]
        source: ParquetError,
    },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("{path}: {source}")]
    Arrow {
        path: PathBuf,
        #[source]
        source: ArrowError,
    },
}
