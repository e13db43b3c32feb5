//! The crate's one error type.

use std::path::PathBuf;

/// What went wrong in building, training, evaluating, saving or loading a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A configuration value is out of range; names the field and why.
    #[error("invalid configuration: `{field}` {reason}")]
    InvalidConfig {
        /// The offending field, e.g. `train.batch_size`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The data (or a checkpoint) follows another layout than the model.
    #[error("layout mismatch: the model was trained on {expected}, the data has {found}")]
    LayoutMismatch {
        /// The model's layout, summarised (group names and sizes).
        expected: String,
        /// The other layout, summarised.
        found: String,
    },
    /// The layout does not fit the model, e.g. it lacks a group the model needs (`joints` for an
    /// inverse model: the layout's error names the group and the groups present).
    #[error("{0}")]
    Layout(#[from] causarm_layout::LayoutError),
    /// An input has the wrong shape.
    #[error("{what}: expected {expected}, got {got}")]
    Shape {
        /// Which input.
        what: String,
        /// The expected size.
        expected: usize,
        /// The size given.
        got: usize,
    },
    /// There is nothing to train or evaluate on.
    #[error("no data: {0}")]
    Empty(String),
    /// Training produced a non-finite loss (diverged).
    #[error("training diverged: the loss became {loss} at epoch {epoch}")]
    Diverged {
        /// The epoch (0-based).
        epoch: usize,
        /// The loss value.
        loss: f64,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A checkpoint file is not one this crate wrote, or is damaged.
    #[error("{path}: not a valid checkpoint: {reason}")]
    BadCheckpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A checkpoint holds another kind of model than the one asked for.
    #[error("{path}: holds a {found} checkpoint, not a {expected}")]
    WrongKind {
        /// The file.
        path: PathBuf,
        /// The kind asked for.
        expected: String,
        /// The kind found.
        found: String,
    },
    /// A checkpoint's network is of another kind than the model's (e.g. recurrent, not dense).
    #[error("{path}: holds a {found} network, this model is built on a {expected} one")]
    WrongNetwork {
        /// The file.
        path: PathBuf,
        /// The network kind the model needs.
        expected: String,
        /// The network kind found.
        found: String,
    },
    /// A lookup by group name found no such group among a result's groups.
    #[error("no group `{group}` in {what} (it has: {present})")]
    NoSuchGroup {
        /// The group asked for.
        group: String,
        /// What was searched, e.g. `the metrics`.
        what: String,
        /// The groups it has, comma-separated.
        present: String,
    },
    /// Burn failed to serialise or restore weights.
    #[error("weights: {0}")]
    Weights(String),
    /// The dataset crate refused an operation (e.g. folds over too few episodes).
    #[error(transparent)]
    Dataset(#[from] causarm_dataset::DatasetError),
}

/// `Result` with [`ModelError`].
pub type Result<T, E = ModelError> = std::result::Result<T, E>;

pub(crate) fn invalid(field: &str, reason: impl Into<String>) -> ModelError {
    ModelError::InvalidConfig { field: field.to_owned(), reason: reason.into() }
}

/// [`ModelError::NoSuchGroup`] for `group`, not among the `present` names of `what`.
pub(crate) fn no_such_group<'a>(group: &str, what: &str, present: impl IntoIterator<Item = &'a str>) -> ModelError {
    ModelError::NoSuchGroup {
        group: group.to_owned(),
        what: what.to_owned(),
        present: present.into_iter().collect::<Vec<_>>().join(", "),
    }
}

pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> ModelError {
    let path = path.into();
    move |source| ModelError::Io { path, source }
}
