//! Reading: a checked streaming reader per shard, and the dataset over the manifest.
//!
//! This module holds the types the readers hand out ([`RowBlock`], [`ShardReader`]); opening a
//! shard and checking its footer and schema is in `shard`, decoding and checking its rows in
//! `rows`, the dataset over the manifest in `dataset`, and the streamed views (transitions,
//! episodes) in `stream`.

use crate::manifest::MANIFEST_FILE;
use crate::meta::DatasetMeta;
use parquet::arrow::arrow_reader::ParquetRecordBatchReader;
use std::ops::Range;
use std::path::{Path, PathBuf};

mod dataset;
mod rows;
mod shard;
mod stream;

pub use dataset::{Blocks, Dataset};
pub use stream::{Episodes, TransitionBatches};

/// A checked block of consecutive rows of one shard (at most 8192), converted to row-major `f64`.
///
/// Every check that one row can fail has passed; whether the block's *last* row really ends its
/// episode (null action) or not (an action) is only known from the next row, so a violation there
/// is reported by the next call to the iterator that produced the block.
#[derive(Debug, Clone, PartialEq)]
pub struct RowBlock {
    /// The file row of the block's first row.
    pub first_row: u64,
    /// Each row's episode id.
    pub episode: Vec<u64>,
    /// Each row's step.
    pub step: Vec<u32>,
    /// `n x state_dim` states.
    pub states: Vec<f64>,
    /// `n x action_dim` actions; zeros on rows without an action.
    pub actions: Vec<f64>,
    /// `n x command_dim` commands; zeros on rows without an action.
    pub commands: Vec<f64>,
    /// Whether each row has an action, i.e. is not its episode's last.
    pub has_action: Vec<bool>,
}

impl RowBlock {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.episode.len()
    }

    /// Whether the block has no row.
    pub fn is_empty(&self) -> bool {
        self.episode.is_empty()
    }
}

/// What the checker remembers of the previous row.
#[derive(Debug, Clone, Copy)]
struct PrevRow {
    row: u64,
    episode: u64,
    step: u32,
    has_action: bool,
}

/// Streams one shard as checked [`RowBlock`]s, in constant memory.
///
/// Opening checks the file is Parquet, reads the metadata ([`DatasetMeta`]) and checks every column
/// the layout names is present with the prescribed type. Iterating checks every row: no NaN or
/// infinity, `step` counting 0, 1, 2, ... within an episode, episode ids increasing, and actions
/// (and commands) null exactly on each episode's last row. The first failure is returned as an
/// error naming the file, column and row, and ends the iteration.
#[derive(Debug)]
pub struct ShardReader {
    path: PathBuf,
    meta: DatasetMeta,
    rows: u64,
    reader: ParquetRecordBatchReader,
    state_cols: Vec<String>,
    action_cols: Vec<String>,
    command_cols: Vec<String>,
    episodes: Option<Range<u64>>,
    next_row: u64,
    prev: Option<PrevRow>,
    done: bool,
}

/// Whether `dir` holds a dataset (has a manifest).
pub fn is_dataset(dir: impl AsRef<Path>) -> bool {
    dir.as_ref().join(MANIFEST_FILE).is_file()
}
