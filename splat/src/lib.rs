//! Gaussian field core: a differentiable tile rasterizer on the CPU (issue 3).
//!
//! - [`field`]: the Gaussian field in structure-of-arrays layout and its gradient.
//! - [`raster`]: projection, 16 x 16 tile binning, compositing and the exact backward pass,
//!   full images and sparse pixel lists.
//! - [`backend`]: the [`backend::Rasterizer`] trait callers use, with the CPU implementation.
//! - `gpu` (cargo feature `wgpu`): the same rasterizer as WGSL compute kernels on wgpu.
//! - [`loss`]: L1, SSIM, depth L1 and the normal loss, each with its gradient.
//! - [`optim`]: Adam with parameter groups and schedules; densification.
//! - [`converge`]: the plateau rule every training loop stops by, and its record.
//! - [`sparse_adam`]: row-sparse (lazy) Adam for latents on frozen geometry.
//! - [`init`]: initialisation from posed RGB-D.
//! - [`ply`]: standard 3DGS PLY with latent channels.
//! - [`contrib`]: latent-only rendering and gradients on frozen geometry (per-pixel
//!   contributor lists).
//! - [`reference`](mod@reference): the naive f64 renderer used as the test oracle.
//! - [`camera`], [`channels`], [`sh`], [`error`]: shared types.

pub mod backend;
pub mod camera;
pub mod channels;
pub mod contrib;
pub mod converge;
pub mod error;
mod fastmath;
pub mod field;
#[cfg(feature = "wgpu")]
pub mod gpu;
pub mod init;
pub mod loss;
pub mod optim;
pub mod ply;
pub mod progress;
mod project;
pub mod raster;
pub mod reference;
pub mod sh;
pub mod sparse_adam;

pub use backend::{
    Backend, BackendChoice, BackendState, CpuRasterizer, DeviceFailure, Rasterizer,
    ResidentTraining,
};
pub use camera::Camera;
pub use channels::{Channel, ChannelSet, RenderOutput};
pub use contrib::{Contributions, FrozenView, RowGrad};
pub use converge::{Convergence, FitRecord, Monitor, Verdict};
pub use error::SplatError;
pub use field::{FieldGrad, GaussianField, Param};
pub use raster::{CheckMode, ForwardState, Pixels, RasterConfig};
