//! The crate's one error type.

/// Everything that can go wrong in this crate, each variant naming what was wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExplainError {
    /// Rows handed to an explainer (or a model) have the wrong number of features.
    #[error("{what} has {got} features per row, but the model takes {expected}")]
    FeatureCountMismatch {
        /// Which argument was wrong (`"rows"`, `"background"`, ...).
        what: &'static str,
        /// The feature count the model expects.
        expected: usize,
        /// The feature count that was given.
        got: usize,
    },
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
    /// Two objects that must have the same shape do not.
    #[error("{what}: shapes differ ({left} vs {right})")]
    ShapeMismatch {
        /// What was compared.
        what: &'static str,
        /// Shape of the first object, e.g. `"31 x 23"`.
        left: String,
        /// Shape of the second object.
        right: String,
    },
    /// The background sample has no rows, so no expectation can be taken over it.
    #[error("the background sample is empty: at least one background row is needed")]
    EmptyBackground,
    /// Something that must not be empty is.
    #[error("{0} is empty")]
    Empty(&'static str),
    /// Two consecutive layers of a chain do not fit together.
    #[error("layer {layer} takes {inputs} inputs but the previous layer gives {previous_outputs}")]
    LayerMismatch {
        /// Index of the layer that does not fit.
        layer: usize,
        /// Inputs that layer takes.
        inputs: usize,
        /// Outputs of the layer before it (or the chain's input count).
        previous_outputs: usize,
    },
    /// A value that must be finite (weight, input, background value) is NaN or infinite.
    #[error("{what} contains a non-finite value at index {index}")]
    NonFinite {
        /// Which buffer holds it.
        what: String,
        /// Flat index of the first offending value.
        index: usize,
    },
    /// Exact enumeration was asked for more features than it can enumerate.
    #[error("exact Shapley values enumerate 2^{features} coalitions; at most {max} varying features are allowed")]
    TooManyFeatures {
        /// Number of varying features of the row.
        features: usize,
        /// The limit ([`crate::MAX_EXACT_FEATURES`]).
        max: usize,
    },
    /// An index (feature, row, output) is out of range.
    #[error("{what} index {index} is out of range (there are {len})")]
    IndexOutOfRange {
        /// Which kind of index.
        what: &'static str,
        /// The index given.
        index: usize,
        /// How many there are.
        len: usize,
    },
    /// An argument is outside the range it may take.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
}

/// Shorthand for results of this crate.
pub type Result<T, E = ExplainError> = std::result::Result<T, E>;

/// Returns an error naming the first non-finite value of `values`.
pub(crate) fn check_finite(what: impl FnOnce() -> String, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(ExplainError::NonFinite { what: what(), index }),
        None => Ok(()),
    }
}
