//! The crate's error type.

use thiserror::Error;

/// Everything that can go wrong in `splat`. Each variant names the input and the problem.
#[derive(Debug, Error)]
pub enum SplatError {
    /// An array does not have the length its documented shape requires.
    #[error("shape mismatch in `{name}`: expected {expected} values, got {actual}")]
    Shape {
        /// Which array.
        name: &'static str,
        /// Expected number of values.
        expected: usize,
        /// Actual number of values.
        actual: usize,
    },
    /// A configuration value is outside its documented range.
    #[error("invalid value for `{name}`: {problem}")]
    InvalidConfig {
        /// Which parameter.
        name: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// The camera cannot be rendered with.
    #[error("invalid camera: {problem}")]
    InvalidCamera {
        /// What is wrong.
        problem: String,
    },
    /// A sampled pixel lies outside the image.
    #[error("sample {index} at pixel ({u}, {v}) is outside the {width} x {height} image")]
    PixelOutOfRange {
        /// Index of the sample in the list.
        index: usize,
        /// Column.
        u: u32,
        /// Row.
        v: u32,
        /// Image width (px).
        width: u32,
        /// Image height (px).
        height: u32,
    },
    /// Checked mode found a NaN or infinity.
    #[error("non-finite value in `{parameter}` at Gaussian {index} (component {component})")]
    NonFinite {
        /// Which parameter or gradient array (e.g. `means`, `grad.log_scales`).
        parameter: &'static str,
        /// Index of the Gaussian (or pixel, for images).
        index: usize,
        /// Component within that Gaussian's row.
        component: usize,
    },
    /// A gradient/state passed to a backward pass does not belong to the forward it claims.
    #[error("backward input mismatch: {problem}")]
    StateMismatch {
        /// What does not match.
        problem: String,
    },
    /// A PLY file could not be parsed.
    #[error("malformed PLY: {problem}")]
    Ply {
        /// What is wrong with the file.
        problem: String,
    },
    /// The GPU backend failed: no adapter, a kernel that does not compile, a device lost or
    /// out of memory.
    #[error("wgpu backend: {problem}")]
    Gpu {
        /// What went wrong.
        problem: String,
    },
    /// An I/O error while reading or writing a file.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The path involved.
        path: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}
