//! A results file's key-value metadata as stored, in order: what the
//! Parquet layer writes into every file and reads back, and what
//! [`RunDescription`](super::description::RunDescription) types.

/// A results file's key-value metadata as stored, in order. Typed by
/// [`RunDescription`](super::description::RunDescription).
#[derive(Clone, Debug, PartialEq)]
pub struct RunMetadata {
    pub entries: Vec<(String, String)>,
}

impl RunMetadata {
    /// The value of `key`; [`RunDescription`](super::description::RunDescription) reads them all.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.entries.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }
}
