//! The error type of the metrics crate.

/// What can go wrong computing, rendering or comparing metrics.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    /// Two inputs that must have the same length do not.
    #[error("{what}: lengths differ ({left} vs {right})")]
    LengthMismatch {
        /// What was compared.
        what: &'static str,
        /// Length of the first input.
        left: usize,
        /// Length of the second input.
        right: usize,
    },
    /// An input that must not be empty is.
    #[error("{0}: no data")]
    Empty(&'static str),
    /// A parameter is outside its valid range.
    #[error("invalid {name}: {problem}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// What is wrong with it.
        problem: String,
    },
    /// A value is NaN or infinite.
    #[error("{0}: value is not finite")]
    NotFinite(&'static str),
    /// Drawing a plot failed.
    #[error("plot {title:?}: {problem}")]
    Plot {
        /// Plot title.
        title: String,
        /// The backend's error.
        problem: String,
    },
    /// A results file could not be parsed.
    #[error("{path}: not a ggbench results file: {problem}")]
    BadResults {
        /// The file.
        path: String,
        /// The parse error.
        problem: String,
    },
}
