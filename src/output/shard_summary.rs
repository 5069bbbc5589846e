//! `shard_summary.json`: what a shard that keeps only flagged rows (or
//! none) leaves for `merge`, so that the merged statistics are a single
//! run's without every variant's rows: per segment the counts, extremes,
//! moments and order-statistic windows ([`crate::stats::windows`]), the
//! part's counts, and beside it `shard_rows.parquet`, the shard's rows of
//! the variants the sensitivity is estimated from. An internal file of the
//! shard's results folder (listed in its results manifest), not a table to
//! analyse: its format may change with the results revision.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::atomic::write_text_atomic;
use super::files::SHARD_SUMMARY_FILE;
use super::safe_file::read_text_limited;
use super::OutputError;
use crate::stats::profile::StationSummary;
use crate::stats::{PartCounts, SegmentSummary};

/// The most bytes a shard summary may have when read: windows grow with
/// the square root of a shard's variants (about 0.5 MB per segment at
/// 1.5 million variants), so this is far beyond any real shard's.
pub(crate) const MAX_SHARD_SUMMARY_BYTES: u64 = 1 << 30;

/// The layout of [`ShardSummary`]; a summary of another is refused.
pub(crate) const SHARD_SUMMARY_FORMAT: u32 = 1;

/// One shard's summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct ShardSummary {
    /// [`SHARD_SUMMARY_FORMAT`].
    #[serde(default)]
    pub format: u32,
    /// The study the shard ran (as its results record it).
    pub study_sha256: String,
    /// The shard's variants `start..end` of the study.
    pub variant_range: (u64, u64),
    /// `shard_rows.parquet` holds the shard's rows of every variant below this.
    pub rows_below: u64,
    pub part: PartCounts,
    /// One per segment, in path order.
    pub segments: Vec<SegmentSummary>,
    /// One per finished-surface station, in path order (none without `[surface]`).
    pub stations: Vec<StationSummary>,
}

impl ShardSummary {
    /// Writes `DIR/shard_summary.json` atomically.
    pub(crate) fn write(&self, dir: &Path) -> Result<(), OutputError> {
        let path = dir.join(SHARD_SUMMARY_FILE);
        let text = serde_json::to_string(self).map_err(|e| OutputError::Invalid {
            path: path.clone(),
            message: format!("cannot be written: {e}"),
        })?;
        write_text_atomic(&path, &text)
    }

    /// Reads `DIR/shard_summary.json`, refusing a file of another format.
    pub(crate) fn read(dir: &Path) -> Result<ShardSummary, OutputError> {
        let path = dir.join(SHARD_SUMMARY_FILE);
        let invalid = |message: String| OutputError::Invalid {
            path: path.clone(),
            message,
        };
        let text = read_text_limited(&path, MAX_SHARD_SUMMARY_BYTES).map_err(|source| OutputError::Io {
            path: path.clone(),
            source,
        })?;
        let summary: ShardSummary =
            serde_json::from_str(&text).map_err(|e| invalid(format!("not a grindmc shard summary: {e}")))?;
        if summary.format != SHARD_SUMMARY_FORMAT {
            return Err(invalid(format!(
                "a shard summary of format {}, this grindmc reads format {SHARD_SUMMARY_FORMAT}: merge with the grindmc that wrote the shard",
                summary.format
            )));
        }
        summary.check().map_err(invalid)?;
        Ok(summary)
    }

    /// Every segment's and station's windows well formed and of its counts.
    fn check(&self) -> Result<(), String> {
        for (j, segment) in self.segments.iter().enumerate() {
            segment.check().map_err(|e| format!("segment {j}: {e}"))?;
        }
        for (i, station) in self.stations.iter().enumerate() {
            station.check().map_err(|e| format!("station {i}: {e}"))?;
        }
        Ok(())
    }
}
