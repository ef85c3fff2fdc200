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

    /// A full render (outputs row-major) that must be exact only at the pixels `active`
    /// (`[H * W]`) marks; the others are unspecified. The CPU composites only the 4 x 2 pixel
    /// blocks that hold an active pixel (bit for bit a full render's values there) and leaves
    /// the rest at zero; the default renders every pixel. Its gradient is [`Self::backward`],
    /// which needs d loss / d outputs to be zero outside `active`.
    fn forward_masked(
        &self,
        field: &GaussianField,
        camera: &Camera,
        channels: ChannelSet,
        active: &[bool],
    ) -> Result<(RenderOutput, Self::State), SplatError> {
        raster::check_active(camera, active)?;
        self.forward(field, camera, channels)
    }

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

    fn forward_masked(
        &self,
        field: &GaussianField,
        camera: &Camera,
        channels: ChannelSet,
        active: &[bool],
    ) -> Result<(RenderOutput, ForwardState), SplatError> {
        raster::forward_masked(field, camera, channels, active, &self.config)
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
    /// The wgpu backend (needs the `wgpu` cargo feature).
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

/// What the wgpu backend does when its device fails during a run: the device is lost (a
/// driver reset, a removed card, a watchdog), an allocation runs out of device memory, or the
/// driver reports an error outside a call (`--device-failure`, TOML `device_failure`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DeviceFailure {
    /// The call fails with the reason (default): the field or stage that rendered fails on
    /// that scene, and the run records why. After a loss every later call fails at once with
    /// the loss's reason (`bench run` leaves the later scenes unfinished, for a rerun); after
    /// an out-of-memory error the next call tries again.
    #[default]
    Fail,
    /// The call is redone on the CPU rasterizer and the device is not used again in the run;
    /// a training whose device-resident field was lost restarts on the CPU from its start.
    Cpu,
}

impl DeviceFailure {
    /// Every policy, in `--device-failure` order.
    pub const ALL: [DeviceFailure; 2] = [Self::Fail, Self::Cpu];

    /// The command-line name (`fail`, `cpu`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Fail => "fail",
            Self::Cpu => "cpu",
        }
    }

    /// Parses a command-line name.
    pub fn from_name(name: &str) -> Result<Self, SplatError> {
        Self::ALL
            .into_iter()
            .find(|c| c.name() == name.trim())
            .ok_or_else(|| SplatError::InvalidConfig {
                name: "device_failure",
                problem: format!("unknown policy {name:?}; valid policies: fail, cpu"),
            })
    }
}

/// The rasterizer a run renders and trains with: chosen once ([`Backend::select`]) and passed
/// down to every stage. A new backend is one more variant here (and in [`BackendState`]) plus
/// its [`Rasterizer`] implementation in its own module.
#[derive(Clone, Debug)]
pub enum Backend {
    /// The CPU tile rasterizer.
    Cpu(CpuRasterizer),
    /// The wgpu rasterizer (cargo feature `wgpu`).
    #[cfg(feature = "wgpu")]
    Wgpu(crate::gpu::WgpuRasterizer),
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
    /// The wgpu rasterizer's state (its buffers stay on the device).
    #[cfg(feature = "wgpu")]
    Wgpu(crate::gpu::GpuState),
}

impl Backend {
    /// The CPU rasterizer with default settings, as a constant (`&Backend::CPU` is a
    /// `&'static Backend`, handy in tests and examples).
    pub const CPU: Backend = Backend::Cpu(CpuRasterizer {
        config: RasterConfig::DEFAULT,
    });

    /// The backend for `choice`. `cpu` is the CPU rasterizer. `wgpu` opens a hardware GPU
    /// adapter, or the adapter `GGBENCH_WGPU_ADAPTER` names (software ones such as lavapipe
    /// only so), and fails with the adapters tried when there is none, or when this binary was
    /// built without the `wgpu` feature. `auto` is `wgpu` where that succeeds and `cpu`
    /// otherwise.
    pub fn select(choice: BackendChoice) -> Result<Self, SplatError> {
        #[cfg(feature = "wgpu")]
        if choice != BackendChoice::Cpu {
            // A malformed fault is refused, not taken for a missing adapter under `auto`.
            crate::gpu::Fault::from_env()?;
        }
        match choice {
            BackendChoice::Cpu => Ok(Self::CPU),
            BackendChoice::Auto => Ok(Self::open_wgpu().unwrap_or(Self::CPU)),
            BackendChoice::Wgpu => Self::open_wgpu(),
        }
    }

    #[cfg(feature = "wgpu")]
    fn open_wgpu() -> Result<Self, SplatError> {
        crate::gpu::WgpuRasterizer::open_with_fault(
            &crate::gpu::AdapterRequest::from_env(),
            RasterConfig::DEFAULT,
            crate::gpu::Fault::from_env()?,
        )
        .map(Self::Wgpu)
    }

    #[cfg(not(feature = "wgpu"))]
    fn open_wgpu() -> Result<Self, SplatError> {
        Err(SplatError::InvalidConfig {
            name: "backend",
            problem: "the wgpu backend is not built into this binary; rebuild with `--features harness/wgpu` (or splat/wgpu), or use --backend cpu or auto"
                .into(),
        })
    }

    /// The backend's name as recorded in `config.json` (`cpu` or `wgpu`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Cpu(_) => "cpu",
            #[cfg(feature = "wgpu")]
            Self::Wgpu(_) => "wgpu",
        }
    }

    /// The device that renders: `cpu`, or the wgpu adapter as `name (API, device type)`.
    pub fn device_name(&self) -> String {
        match self {
            Self::Cpu(_) => "cpu".to_owned(),
            #[cfg(feature = "wgpu")]
            Self::Wgpu(r) => r.context().adapter_name(),
        }
    }

    /// The wgpu backend's count of renders and backwards that ran on the CPU rasterizer
    /// instead, because a software adapter's loop bound would have cut them short
    /// ([`crate::gpu`] module docs); `None` for the CPU backend.
    pub fn cpu_fallbacks(&self) -> Option<(usize, usize)> {
        match self {
            Self::Cpu(_) => None,
            #[cfg(feature = "wgpu")]
            Self::Wgpu(r) => Some(r.context().cpu_fallbacks()),
        }
    }

    /// The backend with `policy` for a failing device ([`DeviceFailure`]); the CPU backend
    /// has no device and is returned as it is.
    pub fn with_device_failure(self, policy: DeviceFailure) -> Self {
        match self {
            Self::Cpu(c) => {
                let _ = policy;
                Self::Cpu(c)
            }
            #[cfg(feature = "wgpu")]
            Self::Wgpu(mut r) => {
                r.on_failure = policy;
                Self::Wgpu(r)
            }
        }
    }

    /// The backend's policy for a failing device (`fail` for the CPU backend, which has none).
    pub fn device_failure_policy(&self) -> DeviceFailure {
        match self {
            Self::Cpu(_) => DeviceFailure::Fail,
            #[cfg(feature = "wgpu")]
            Self::Wgpu(r) => r.on_failure,
        }
    }

    /// Why the backend's device is out of use (lost, or given up after an error under
    /// [`DeviceFailure::Cpu`]); `None` while it is usable and for the CPU backend.
    pub fn device_failure(&self) -> Option<String> {
        match self {
            Self::Cpu(_) => None,
            #[cfg(feature = "wgpu")]
            Self::Wgpu(r) => r.context().failure(),
        }
    }

    /// The wgpu backend's count of renders and backwards redone on the CPU rasterizer because
    /// the device had failed ([`DeviceFailure::Cpu`]); `None` for the CPU backend.
    pub fn device_failovers(&self) -> Option<(usize, usize)> {
        match self {
            Self::Cpu(_) => None,
            #[cfg(feature = "wgpu")]
            Self::Wgpu(r) => Some(r.context().failovers()),
        }
    }

    /// Runs `work` (a training on this backend) and, when it failed because the device failed
    /// during it and the policy is [`DeviceFailure::Cpu`], runs it once more: the backend now
    /// renders on the CPU and [`Backend::resident_training`] gives `None`, so the second run
    /// is a whole training on the CPU. Otherwise returns `work`'s result as it is.
    pub fn retry_on_cpu<T, E>(&self, mut work: impl FnMut() -> Result<T, E>) -> Result<T, E>
    where
        E: std::error::Error + 'static,
    {
        let may_retry = self.may_retry_on_cpu();
        let first = work();
        if let Err(e) = &first
            && may_retry
            && self.device_failure().is_some()
            && is_device_error(e)
        {
            return work();
        }
        first
    }

    /// Whether a training started now could be run again by [`Self::retry_on_cpu`]: the
    /// policy is [`DeviceFailure::Cpu`] and the device is still in use (so a caller that must
    /// keep its input for a second run knows whether to).
    pub fn may_retry_on_cpu(&self) -> bool {
        self.device_failure_policy() == DeviceFailure::Cpu && self.device_failure().is_none()
    }

    /// The rasterizer settings (culling, low-pass, checks). Every backend has them; the
    /// frozen-geometry latent path of [`crate::contrib`], which is CPU code whatever the
    /// backend, composites with them.
    pub fn cpu_config(&self) -> Option<&RasterConfig> {
        match self {
            Self::Cpu(c) => Some(&c.config),
            #[cfg(feature = "wgpu")]
            Self::Wgpu(r) => Some(&r.config),
        }
    }
}

/// Whether `e`, or an error it wraps, is a device error ([`SplatError::Gpu`]).
fn is_device_error(e: &(dyn std::error::Error + 'static)) -> bool {
    let mut next = Some(e);
    while let Some(e) = next {
        if let Some(SplatError::Gpu { .. }) = e.downcast_ref::<SplatError>() {
            return true;
        }
        next = e.source();
    }
    false
}

/// A field trained where the backend keeps it: its values, gradient and Adam state stay on the
/// device between iterations ([`Backend::resident_training`]). Backends whose memory is the
/// host's (the CPU) have none: their callers train the host field with
/// [`crate::optim::Adam`] directly. Without a GPU backend built in, this type has no value.
#[derive(Debug)]
pub enum ResidentTraining {
    /// The wgpu backend's device buffers.
    #[cfg(feature = "wgpu")]
    Wgpu(crate::gpu::DeviceTraining),
}

impl Backend {
    /// A device-resident training of `field` with Adam `config`: `None` for the CPU backend
    /// (its callers step the host field with [`crate::optim::Adam`]), and for a wgpu device
    /// out of use under [`DeviceFailure::Cpu`].
    pub fn resident_training(
        &self,
        field: &GaussianField,
        config: &crate::optim::AdamConfig,
    ) -> Result<Option<ResidentTraining>, SplatError> {
        match self {
            Self::Cpu(_) => {
                let _ = (field, config);
                Ok(None)
            }
            // A device out of use: the host under the CPU policy, else the reason.
            #[cfg(feature = "wgpu")]
            Self::Wgpu(r) => match crate::gpu::DeviceTraining::new(r, field, config) {
                Ok(t) => Ok(Some(ResidentTraining::Wgpu(t))),
                Err(SplatError::Gpu { .. })
                    if r.on_failure == DeviceFailure::Cpu && r.context().failure().is_some() =>
                {
                    Ok(None)
                }
                Err(e) => Err(e),
            },
        }
    }
}

impl ResidentTraining {
    /// Renders every pixel of the resident field.
    pub fn forward(
        &self,
        camera: &Camera,
        channels: ChannelSet,
    ) -> Result<(RenderOutput, BackendState), SplatError> {
        match self {
            #[cfg(feature = "wgpu")]
            Self::Wgpu(t) => t
                .forward(camera, channels)
                .map(|(o, s)| (o, BackendState::Wgpu(s))),
            #[cfg(not(feature = "wgpu"))]
            _ => {
                let _ = (camera, channels);
                match *self {}
            }
        }
    }

    /// Renders only `pixels` of the resident field.
    pub fn forward_sparse(
        &self,
        camera: &Camera,
        channels: ChannelSet,
        pixels: &[[u32; 2]],
    ) -> Result<(RenderOutput, BackendState), SplatError> {
        match self {
            #[cfg(feature = "wgpu")]
            Self::Wgpu(t) => t
                .forward_sparse(camera, channels, pixels)
                .map(|(o, s)| (o, BackendState::Wgpu(s))),
            #[cfg(not(feature = "wgpu"))]
            _ => {
                let _ = (camera, channels, pixels);
                match *self {}
            }
        }
    }

    /// d loss / d field of the render `state` saved, kept for the next [`Self::step`].
    pub fn backward(
        &mut self,
        state: &BackendState,
        grad: &RenderOutput,
    ) -> Result<(), SplatError> {
        match (self, state) {
            #[cfg(feature = "wgpu")]
            (Self::Wgpu(t), BackendState::Wgpu(s)) => t.backward(s, grad),
            #[cfg(feature = "wgpu")]
            _ => Err(state_mismatch()),
            #[cfg(not(feature = "wgpu"))]
            (this, _) => {
                let _ = grad;
                match *this {}
            }
        }
    }

    /// One Adam step at iteration `step` with the last backward's gradient.
    pub fn step(&mut self, step: u32) -> Result<(), SplatError> {
        match self {
            #[cfg(feature = "wgpu")]
            Self::Wgpu(t) => t.step(step),
            #[cfg(not(feature = "wgpu"))]
            _ => {
                let _ = step;
                match *self {}
            }
        }
    }

    /// The trained field, read back to the host.
    pub fn field(&self) -> Result<GaussianField, SplatError> {
        match self {
            #[cfg(feature = "wgpu")]
            Self::Wgpu(t) => t.field(),
            #[cfg(not(feature = "wgpu"))]
            _ => match *self {},
        }
    }
}

macro_rules! each_backend {
    ($self:ident, $r:ident => $body:expr) => {
        match $self {
            Self::Cpu($r) => $body.map(|(o, s)| (o, BackendState::Cpu(s))),
            #[cfg(feature = "wgpu")]
            Self::Wgpu($r) => $body.map(|(o, s)| (o, BackendState::Wgpu(s))),
        }
    };
}

#[cfg(feature = "wgpu")]
fn state_mismatch() -> SplatError {
    SplatError::StateMismatch {
        problem: "the forward state comes from another backend".into(),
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
        each_backend!(self, r => r.forward(field, camera, channels))
    }

    fn forward_masked(
        &self,
        field: &GaussianField,
        camera: &Camera,
        channels: ChannelSet,
        active: &[bool],
    ) -> Result<(RenderOutput, BackendState), SplatError> {
        each_backend!(self, r => r.forward_masked(field, camera, channels, active))
    }

    fn forward_sparse(
        &self,
        field: &GaussianField,
        camera: &Camera,
        channels: ChannelSet,
        pixels: &[[u32; 2]],
    ) -> Result<(RenderOutput, BackendState), SplatError> {
        each_backend!(self, r => r.forward_sparse(field, camera, channels, pixels))
    }

    fn backward(
        &self,
        field: &GaussianField,
        state: &BackendState,
        grad: &RenderOutput,
    ) -> Result<FieldGrad, SplatError> {
        match (self, state) {
            (Self::Cpu(r), BackendState::Cpu(s)) => r.backward(field, s, grad),
            #[cfg(feature = "wgpu")]
            (Self::Wgpu(r), BackendState::Wgpu(s)) => r.backward(field, s, grad),
            #[cfg(feature = "wgpu")]
            _ => Err(state_mismatch()),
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
            #[cfg(feature = "wgpu")]
            (Self::Wgpu(r), BackendState::Wgpu(s)) => r.backward_sparse(field, s, grad),
            #[cfg(feature = "wgpu")]
            _ => Err(state_mismatch()),
        }
    }
}
