//! Results leave the program here, and are read back only through here.
//!
//! * [`files`]: the name of every file and folder grindmc writes.
//! * One module per table, each owning its schema, its writer and a typed
//!   reader: [`segments`], [`variants`], [`samples`], [`part`],
//!   [`sensitivity`], [`sweep`], [`tune`], [`compare`], [`trace`].
//! * [`columns`]: a field with its unit and description, statistic columns
//!   bound to a statistics struct; [`parquet`]: the Parquet file layer they
//!   all write and read through (run metadata, encodings, atomic writes).
//! * [`path_segments`]: what the tables need of a path (segment names,
//!   windows, targets) and the shares a target bounds.
//! * [`metadata`]: a file's key-value metadata as stored; [`description`]:
//!   the run's metadata, typed; [`checksums`]: the
//!   results manifest; [`store`]: the working state of a run in progress;
//!   [`atomic`]: write-to-temporary, fsync, rename.
//! * [`reference`]: the column reference (docs/columns.md) generated from
//!   the schemas. Terminal text is `present`'s.
//! * [`error`]: [`OutputError`], the layer's one error.

pub mod atomic;
pub mod belt_life;
pub mod checksums;
pub mod columns;
pub mod compare;
pub mod description;
pub mod error;
pub mod estimates;
pub mod files;
pub mod metadata;
pub mod parquet;
pub mod part;
pub mod path_segments;
pub mod profile;
pub mod reference;
pub mod safe_file;
pub mod samples;
pub mod segments;
pub mod sensitivity;
pub mod shard_summary;
pub mod store;
pub mod sweep;
pub mod trace;
pub mod tune;
pub mod variants;

pub use error::OutputError;
