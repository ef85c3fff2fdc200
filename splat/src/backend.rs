//! The rasterizer boundary: callers talk to [`Rasterizer`], so a GPU backend can replace the
//! CPU one without touching them.

use crate::camera::Camera;
use crate::channels::{ChannelSet, RenderOutput};
use crate::error::SplatError;
use crate::field::{FieldGrad, GaussianField};
use crate::raster::{self, ForwardState, Pixels, RasterConfig};

/// A differentiable Gaussian rasterizer.
///
/// `forward*` renders and returns the backend's saved state; `backward*` takes d loss / d
/// outputs (same shapes as the outputs; empty channels mean zero) and returns d loss / d every
/// field parameter. The field must not change between a forward and its backward.
pub trait Rasterizer {
    /// What a forward pass saves for its backward pass.
    type State;

    /// Renders every pixel; outputs are row-major.
    fn forward(
        &self,
        field: &GaussianField,
        camera: &Camera,
        channels: ChannelSet,
    ) -> Result<(RenderOutput, Self::State), SplatError>;

    /// Renders only `pixels` (`(u, v)` pairs), at a cost proportional to their number;
    /// outputs are in the order of `pixels`.
    fn forward_sparse(
        &self,
        field: &GaussianField,
        camera: &Camera,
        channels: ChannelSet,
        pixels: &[[u32; 2]],
    ) -> Result<(RenderOutput, Self::State), SplatError>;

    /// Gradient of a full render.
    fn backward(
        &self,
        field: &GaussianField,
        state: &Self::State,
        grad: &RenderOutput,
    ) -> Result<FieldGrad, SplatError>;

    /// Gradient of a sparse render.
    fn backward_sparse(
        &self,
        field: &GaussianField,
        state: &Self::State,
        grad: &RenderOutput,
    ) -> Result<FieldGrad, SplatError>;
}

/// The CPU tile rasterizer ([`crate::raster`]) behind the [`Rasterizer`] trait.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CpuRasterizer {
    /// Rasterizer settings.
    pub config: RasterConfig,
}

impl CpuRasterizer {
    /// A CPU rasterizer with `config`.
    pub fn new(config: RasterConfig) -> Self {
        Self { config }
    }
}

impl Rasterizer for CpuRasterizer {
    type State = ForwardState;

    fn forward(
        &self,
        field: &GaussianField,
        camera: &Camera,
        channels: ChannelSet,
    ) -> Result<(RenderOutput, ForwardState), SplatError> {
        raster::forward(field, camera, channels, Pixels::Full, &self.config)
    }

    fn forward_sparse(
        &self,
        field: &GaussianField,
        camera: &Camera,
        channels: ChannelSet,
        pixels: &[[u32; 2]],
    ) -> Result<(RenderOutput, ForwardState), SplatError> {
        raster::forward(
            field,
            camera,
            channels,
            Pixels::Sparse(pixels),
            &self.config,
        )
    }

    fn backward(
        &self,
        field: &GaussianField,
        state: &ForwardState,
        grad: &RenderOutput,
    ) -> Result<FieldGrad, SplatError> {
        raster::backward(field, state, grad)
    }

    fn backward_sparse(
        &self,
        field: &GaussianField,
        state: &ForwardState,
        grad: &RenderOutput,
    ) -> Result<FieldGrad, SplatError> {
        raster::backward(field, state, grad)
    }
}

/// Which rasterizer backend a run asks for (`--backend`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BackendChoice {
    /// The GPU backend where one is built in and an adapter is found, else the CPU (default).
    #[default]
    Auto,
    /// The CPU tile rasterizer.
    Cpu,
    /// The wgpu backend (needs the `wgpu` cargo feature; not built yet, issue 22).
    Wgpu,
}

impl BackendChoice {
    /// Every choice, in `--backend` order.
    pub const ALL: [BackendChoice; 3] = [Self::Auto, Self::Cpu, Self::Wgpu];

    /// The command-line name (`auto`, `cpu`, `wgpu`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Cpu => "cpu",
            Self::Wgpu => "wgpu",
        }
    }

    /// Parses a command-line name.
    pub fn from_name(name: &str) -> Result<Self, SplatError> {
        Self::ALL
            .into_iter()
            .find(|c| c.name() == name.trim())
            .ok_or_else(|| SplatError::InvalidConfig {
                name: "backend",
                problem: format!("unknown backend {name:?}; valid backends: auto, cpu, wgpu"),
            })
    }
}

/// The rasterizer a run renders and trains with: chosen once ([`Backend::select`]) and passed
/// down to every stage. A new backend is one more variant here (and in [`BackendState`]) plus
/// its [`Rasterizer`] implementation in its own module.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Backend {
    /// The CPU tile rasterizer.
    Cpu(CpuRasterizer),
}

impl Default for Backend {
    fn default() -> Self {
        Self::CPU
    }
}

/// The saved forward state of whichever backend rendered.
#[derive(Debug)]
pub enum BackendState {
    /// The CPU rasterizer's state.
    Cpu(ForwardState),
}

impl Backend {
    /// The CPU rasterizer with default settings, as a constant (`&Backend::CPU` is a
    /// `&'static Backend`, handy in tests and examples).
    pub const CPU: Backend = Backend::Cpu(CpuRasterizer {
        config: RasterConfig::DEFAULT,
    });

    /// The backend for `choice`: `auto` and `cpu` give the CPU rasterizer (no GPU backend is
    /// built in yet); `wgpu` is refused with the reason.
    pub fn select(choice: BackendChoice) -> Result<Self, SplatError> {
        match choice {
            BackendChoice::Auto | BackendChoice::Cpu => Ok(Self::CPU),
            BackendChoice::Wgpu => Err(SplatError::InvalidConfig {
                name: "backend",
                problem: "the wgpu backend is not built into this binary (no `wgpu` feature \
                          yet); use --backend cpu or auto"
                    .into(),
            }),
        }
    }

    /// The backend's name as recorded in `config.json` (`cpu`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Cpu(_) => "cpu",
        }
    }

    /// The CPU rasterizer settings, when this is the CPU backend (the frozen-geometry latent
    /// path of [`crate::contrib`] is CPU code and uses them).
    pub fn cpu_config(&self) -> Option<&RasterConfig> {
        match self {
            Self::Cpu(c) => Some(&c.config),
        }
    }
}

impl Rasterizer for Backend {
    type State = BackendState;

    fn forward(
        &self,
        field: &GaussianField,
        camera: &Camera,
        channels: ChannelSet,
    ) -> Result<(RenderOutput, BackendState), SplatError> {
        match self {
            Self::Cpu(r) => r
                .forward(field, camera, channels)
                .map(|(o, s)| (o, BackendState::Cpu(s))),
        }
    }

    fn forward_sparse(
        &self,
        field: &GaussianField,
        camera: &Camera,
        channels: ChannelSet,
        pixels: &[[u32; 2]],
    ) -> Result<(RenderOutput, BackendState), SplatError> {
        match self {
            Self::Cpu(r) => r
                .forward_sparse(field, camera, channels, pixels)
                .map(|(o, s)| (o, BackendState::Cpu(s))),
        }
    }

    fn backward(
        &self,
        field: &GaussianField,
        state: &BackendState,
        grad: &RenderOutput,
    ) -> Result<FieldGrad, SplatError> {
        match (self, state) {
            (Self::Cpu(r), BackendState::Cpu(s)) => r.backward(field, s, grad),
        }
    }

    fn backward_sparse(
        &self,
        field: &GaussianField,
        state: &BackendState,
        grad: &RenderOutput,
    ) -> Result<FieldGrad, SplatError> {
        match (self, state) {
            (Self::Cpu(r), BackendState::Cpu(s)) => r.backward_sparse(field, s, grad),
        }
    }
}
