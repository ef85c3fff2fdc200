//! GaussianGrasper (issue 5) and its Table I baselines.
//!
//! - [`geometry`]: stage 1, the field's geometry from the 16 Scan frames (depth init, colour +
//!   depth + normal losses, official schedules and densification).
//! - [`features`]: stage 2 on the frozen geometry: EFD (`ours`), its ablations and the
//!   LERF-style field; [`decoder`] is the hand-written MLP Psi.
//! - [`query`]: LERF relevance per pixel and per Gaussian with text-independent caches, the
//!   0.85 mask, 3D localisation (box, parry hull).
//! - [`baselines`]: the per-view `lseg` and `sam-clip` methods.
//! - [`method`]: the method trait, one file per method, the one registry of methods.
//! - [`pipeline`]: [`pipeline::reconstruct`], a capture's fields built once (geometry, then
//!   each method's features) for every table, figure and `bench reconstruct`.
//! - [`eval`]: Table I per scene ([`eval::table1_scene`]).
//! - [`clouds`]: object and scene clouds for grasping (Table II).
//! - [`dataset`]: [`dataset::reconstruct_dataset`] from a captured folder.
//! - [`update`]: the scene update after a pick-and-place (move the object's Gaussians, fine-tune
//!   on the 5 update views) and its quality measures.
//! - [`frames`], [`fixtures`]: frame helpers and scene capture for tests and benches.

pub mod baselines;
pub mod clouds;
pub mod dataset;
pub mod decoder;
pub mod error;
pub mod eval;
pub mod feature_init;
pub mod features;
pub mod fixtures;
pub mod frames;
pub mod geometry;
pub mod method;
pub mod pipeline;
pub mod query;
pub mod update;

pub use error::{GrasperError, Result};
