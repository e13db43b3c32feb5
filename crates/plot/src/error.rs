//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong while drawing a figure, each variant naming what was wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// Something that must not be empty is.
    #[error("{0} is empty")]
    Empty(&'static str),
    /// A flat buffer does not have the length its declared shape needs.
    #[error("{what}: expected {expected} values for its shape, got {got}")]
    LengthMismatch {
        /// Which buffer was wrong.
        what: String,
        /// Length implied by the declared shape.
        expected: usize,
        /// Length that was given.
        got: usize,
    },
    /// A value that must be finite is NaN or infinite.
    #[error("{what} contains a non-finite value at index {index}")]
    NonFinite {
        /// Which data hold it.
        what: String,
        /// Flat index of the first offending value.
        index: usize,
    },
    /// An argument is outside the range it may take.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// The embedded font could not be registered with the plotting library.
    #[error("the embedded DejaVu Sans font did not load")]
    Font,
    /// Drawing a figure failed inside the plotting library.
    #[error("drawing {path} failed: {message}")]
    Draw {
        /// The figure being drawn.
        path: PathBuf,
        /// The plotting library's message.
        message: String,
    },
    /// Writing a file failed.
    #[error("writing {path} failed: {source}")]
    Io {
        /// The file being written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = PlotError> = std::result::Result<T, E>;

/// Returns an error naming the first non-finite value of `values`.
pub(crate) fn check_finite(what: impl FnOnce() -> String, values: impl IntoIterator<Item = f64>) -> Result<()> {
    match values.into_iter().position(|v| !v.is_finite()) {
        Some(index) => Err(PlotError::NonFinite { what: what(), index }),
        None => Ok(()),
    }
}
