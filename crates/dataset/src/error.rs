//! The crate's one error type.

use std::path::{Path, PathBuf};

/// Everything that can go wrong writing or reading a dataset. Each variant names the file at fault
/// and, where it applies, the column and the row (0-based, counted from the start of that file).
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The operating system refused a read, write, rename or sync.
    #[error("{}: I/O error: {source}", file.display())]
    Io {
        /// The file or directory.
        file: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is not a readable Parquet file: truncated, corrupt, or not Parquet at all.
    #[error("{}: truncated or corrupt Parquet file{}: {reason}", file.display(), at_row(*row))]
    Corrupt {
        /// The file.
        file: PathBuf,
        /// The first row of the batch being decoded when the damage showed, if it showed there.
        row: Option<u64>,
        /// What the Parquet decoder said.
        reason: String,
    },
    /// A `causarm.*` key is absent from the file's key-value metadata.
    #[error("{}: metadata key `{key}` is missing (not a causarm dataset file?)", file.display())]
    MissingMetadata {
        /// The file.
        file: PathBuf,
        /// The key.
        key: String,
    },
    /// A metadata value (in a Parquet file or the manifest) does not parse or is not allowed.
    #[error("{}: metadata `{key}` is invalid: {reason}", file.display())]
    BadMetadata {
        /// The file.
        file: PathBuf,
        /// The key or manifest field.
        key: String,
        /// Why.
        reason: String,
    },
    /// A column the layout names is not in the file.
    #[error("{}: column `{column}` is missing", file.display())]
    MissingColumn {
        /// The file.
        file: PathBuf,
        /// The column.
        column: String,
    },
    /// A column has another Arrow type than the format prescribes.
    #[error("{}: column `{column}` has type {found}, expected {expected}", file.display())]
    WrongType {
        /// The file.
        file: PathBuf,
        /// The column.
        column: String,
        /// The prescribed type.
        expected: String,
        /// The type in the file.
        found: String,
    },
    /// A NaN or an infinity where a finite number is required (any state, action or command value).
    #[error("{}: column `{column}`, row {row} (episode {episode}, step {step}): value {value} is not finite", file.display())]
    NonFinite {
        /// The file.
        file: PathBuf,
        /// The column.
        column: String,
        /// The row in the file.
        row: u64,
        /// The row's episode.
        episode: u64,
        /// The row's step.
        step: u32,
        /// The value.
        value: f64,
    },
    /// A null in a column that never holds one (`episode`, `step`, any state column).
    #[error("{}: column `{column}`, row {row}: null in a column that must not have nulls", file.display())]
    UnexpectedNull {
        /// The file.
        file: PathBuf,
        /// The column.
        column: String,
        /// The row in the file.
        row: u64,
    },
    /// An action or command is null on a row that is not its episode's last.
    #[error("{}: column `{column}`, row {row} (episode {episode}, step {step}): null action on a row that is not the episode's last", file.display())]
    NullAction {
        /// The file.
        file: PathBuf,
        /// The (first) null column.
        column: String,
        /// The row in the file.
        row: u64,
        /// The row's episode.
        episode: u64,
        /// The row's step.
        step: u32,
    },
    /// An episode's last row carries an action (so its next state is missing), or only some of a
    /// row's action and command columns are null.
    #[error("{}: column `{column}`, row {row} (episode {episode}, step {step}): {reason}", file.display())]
    ActionMismatch {
        /// The file.
        file: PathBuf,
        /// The column.
        column: String,
        /// The row in the file.
        row: u64,
        /// The row's episode.
        episode: u64,
        /// The row's step.
        step: u32,
        /// What is wrong.
        reason: String,
    },
    /// The `step` column does not count 0, 1, 2, ... within an episode.
    #[error("{}: column `step`, row {row} (episode {episode}): step is {found}, expected {expected}", file.display())]
    BadStep {
        /// The file.
        file: PathBuf,
        /// The row in the file.
        row: u64,
        /// The row's episode.
        episode: u64,
        /// The step the sequence requires.
        expected: u32,
        /// The step in the file.
        found: u32,
    },
    /// Episode ids do not strictly increase (an episode is split, repeated or out of order), or an
    /// episode lies outside the range its shard covers.
    #[error("{}: column `episode`, row {row}: {reason}", file.display())]
    BadEpisode {
        /// The file.
        file: PathBuf,
        /// The row in the file.
        row: u64,
        /// Why.
        reason: String,
    },
    /// Data handed to the writer has the wrong shape, or the writer is used out of order.
    #[error("{}: episode {episode}: {reason}", file.display())]
    BadInput {
        /// The shard being written.
        file: PathBuf,
        /// The episode.
        episode: u64,
        /// Why.
        reason: String,
    },
    /// The manifest (or a shard) disagrees with the dataset: another run's metadata or plan, a
    /// shard's metadata or row count. (A shard whose bytes changed is [`DatasetError::ShardChanged`].)
    #[error("{}: {reason}", file.display())]
    Mismatch {
        /// The file.
        file: PathBuf,
        /// What disagrees.
        reason: String,
    },
    /// A shard the manifest lists is missing, or its size or SHA-256 differs from what the manifest
    /// recorded when the shard was written: the file was damaged (a disk or copy fault, a bit flip)
    /// or replaced after it was committed. It is refused before any of it is decoded, with how to
    /// regenerate it.
    #[error("{}: the shard differs from the manifest ({what}: expected {expected}, found {found}), so it was damaged or replaced after it was written and is not read. {regenerate}", file.display())]
    ShardChanged {
        /// The shard.
        file: PathBuf,
        /// What differs: `size` or `SHA-256`.
        what: &'static str,
        /// What the manifest recorded (`1234 bytes`, or the lower-case hex digest).
        expected: String,
        /// What the file has (`1230 bytes`, `no file`, or the digest).
        found: String,
        /// How to regenerate the shard (delete it and rerun the data generation that wrote it).
        regenerate: String,
    },
    /// A caller's argument is out of range (fold counts and the like).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
}

fn at_row(row: Option<u64>) -> String {
    row.map(|r| format!(" (reading from row {r})")).unwrap_or_default()
}

impl DatasetError {
    /// The file at fault, if the error has one.
    pub fn file(&self) -> Option<&Path> {
        use DatasetError::*;
        match self {
            Io { file, .. }
            | Corrupt { file, .. }
            | MissingMetadata { file, .. }
            | BadMetadata { file, .. }
            | MissingColumn { file, .. }
            | WrongType { file, .. }
            | NonFinite { file, .. }
            | UnexpectedNull { file, .. }
            | NullAction { file, .. }
            | ActionMismatch { file, .. }
            | BadStep { file, .. }
            | BadEpisode { file, .. }
            | BadInput { file, .. }
            | Mismatch { file, .. }
            | ShardChanged { file, .. } => Some(file),
            InvalidArgument(_) => None,
        }
    }

    /// The column at fault, if the error names one.
    pub fn column(&self) -> Option<&str> {
        use DatasetError::*;
        match self {
            MissingColumn { column, .. }
            | WrongType { column, .. }
            | NonFinite { column, .. }
            | UnexpectedNull { column, .. }
            | NullAction { column, .. }
            | ActionMismatch { column, .. } => Some(column),
            BadStep { .. } => Some("step"),
            BadEpisode { .. } => Some("episode"),
            _ => None,
        }
    }

    /// The row at fault (0-based within the file), if the error names one.
    pub fn row(&self) -> Option<u64> {
        use DatasetError::*;
        match self {
            Corrupt { row, .. } => *row,
            NonFinite { row, .. }
            | UnexpectedNull { row, .. }
            | NullAction { row, .. }
            | ActionMismatch { row, .. }
            | BadStep { row, .. }
            | BadEpisode { row, .. } => Some(*row),
            _ => None,
        }
    }

    pub(crate) fn io(file: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DatasetError::Io { file: file.into(), source }
    }
}

impl From<causarm_layout::atomic::WriteError> for DatasetError {
    /// An atomic write that failed, as the I/O error of the file it names.
    fn from(e: causarm_layout::atomic::WriteError) -> Self {
        DatasetError::Io { file: e.path, source: e.source }
    }
}

/// Shorthand for this crate's results.
pub type Result<T, E = DatasetError> = std::result::Result<T, E>;
