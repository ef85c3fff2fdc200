//! The crate's error type.

use thiserror::Error;

/// Everything that can go wrong in `grasper`. Each variant names the input and the problem.
#[derive(Debug, Error)]
pub enum GrasperError {
    /// A configuration value is outside its documented range.
    #[error("invalid config `{name}`: {problem}")]
    InvalidConfig {
        /// Which parameter.
        name: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// The input frames cannot be used.
    #[error("invalid input `{input}`: {problem}")]
    InvalidInput {
        /// Which input (a view, a folder, a buffer).
        input: String,
        /// What is wrong.
        problem: String,
    },
    /// Training produced a NaN or an infinity.
    #[error("non-finite value during {stage} training at step {step}: {detail}")]
    NonFinite {
        /// Which stage ("geometry", "features ours", ...).
        stage: String,
        /// Iteration at which it was found.
        step: u32,
        /// What was non-finite.
        detail: String,
    },
    /// Training diverged: a window's mean loss rose past the convergence rule's factor.
    #[error(
        "{stage} training diverged at iteration {step}: window mean loss {window_mean:.4} is \
         above {factor} x the best window mean {best:.4}"
    )]
    Diverged {
        /// Which stage.
        stage: String,
        /// Iteration at which the diverging window ended.
        step: u32,
        /// The diverging window's mean loss.
        window_mean: f64,
        /// The best window mean before it.
        best: f64,
        /// The rule's divergence factor.
        factor: f32,
    },
    /// An error from the Gaussian field core.
    #[error("splat: {0}")]
    Splat(#[from] splat::SplatError),
    /// An error from the simulated 2D models.
    #[error("perception: {0}")]
    Perception(#[from] perception::PerceptionError),
    /// An error reading a captured scene folder.
    #[error("dataset: {0}")]
    Dataset(#[from] scenes::dataset::DatasetError),
}

/// Result with [`GrasperError`].
pub type Result<T> = std::result::Result<T, GrasperError>;
