//! Stage 1: the geometry of the field from the 16 Scan frames.
//!
//! Depth-initialised field (`splat::init::from_rgbd` on the measured depth), then full-image
//! training at a reduced resolution with the paper's losses: colour `0.8 L1 + 0.2 (1 - SSIM)`
//! over the composited image, depth L1 on valid measured depth (the expected depth
//! `sum d alpha T`, not divided by alpha, paper eq. 6), and the normal loss of paper eq. 9
//! against central-difference normals of the MEASURED depth rotated into the world frame
//! ([`crate::frames::depth_normals`]). Learning rates, schedules and densification are the
//! official ones (`AdamConfig::official`, `DensifyConfig::default()`), with the departures each
//! documented on its [`GeometryConfig`] field.
//!
//! Each iteration goes through [`Trainer`]: on the host (the CPU backend, or any training that
//! densifies) the field is rendered through [`Rasterizer`] and stepped by the host's Adam; on a
//! backend with device-resident training (wgpu) the field, its gradient and the Adam state stay
//! on the device and only images and image gradients cross ([`GeometryStats::residency`]).

use std::time::Instant;

use scenes::frame::Frame;
use serde::{Deserialize, Serialize};
use splat::init::{InitConfig, InitShape, RgbdView, VoxelSize, from_rgbd};
use splat::loss::{NormalLossForm, SsimConfig, depth_l1, l1, normal_loss, ssim_within};
use splat::optim::{Adam, AdamConfig, Densifier, DensifyConfig, DensifyStats};
use splat::{
    Backend, BackendState, Camera, Channel, ChannelSet, Convergence, FitRecord, GaussianField,
    Monitor, Rasterizer, RenderOutput, Verdict,
};

use crate::error::{GrasperError, Result};
use crate::eval::{ErrorSummary, GeometryQuality};
use crate::frames::{TrainView, check_frame, rgb_f32};

/// How often the means, colours (and latents) take an optimiser step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Accumulation {
    /// Every parameter group steps every iteration (default: with a few hundred CPU iterations,
    /// the official 10-step accumulation would leave the means only a few dozen updates).
    #[default]
    EveryStep,
    /// The official code: means, SH and latents accumulate 10 iterations per step.
    Official,
}

/// Geometry training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GeometryConfig {
    /// A fixed iteration count, one scan view each, instead of the convergence rule (default:
    /// none: `convergence` decides; the official code runs 30 000 on a GPU). Set for tests
    /// that need seconds, not a converged field; the record still says whether the rule's
    /// plateau was reached within the count.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iterations: Option<u32>,
    /// When training stops (default: windows of 32 iterations, two passes over 16 views; stop
    /// once a window's mean loss improves by less than 1 % on the previous one; at most 1500
    /// iterations).
    pub convergence: Convergence,
    /// Iterations over which the learning rates decay from their initial to their final value,
    /// constant after (default: 300). Independent of the stopping rule, so that a larger
    /// maximum does not change the path of a training that converges before it.
    pub schedule_iterations: u32,
    /// Frames are box-downsampled by this integer factor for training (default: 4, i.e.
    /// 160 x 120 from 640 x 480 input).
    pub train_downsample: u32,
    /// Most Gaussians the depth initialisation keeps (default: 100 000; the paper: about
    /// 300 k). With `voxel_footprint_px` > 0 the count follows from the data and this only caps
    /// it.
    pub target_gaussians: usize,
    /// Voxel edge of the initialisation in training pixels: the edge is this many times the
    /// footprint of one training pixel at the median measured depth (`median depth / fx` at
    /// the training resolution), so the field has about one Gaussian per resolvable surface
    /// patch (default: 1.5, measured on the smoke scene: 1.0 gives 70k Gaussians and the same
    /// mIoU at twice the time; 0 = search the edge that gives `target_gaussians`, the official
    /// behaviour).
    pub voxel_footprint_px: f32,
    /// Shape of the initial Gaussians (default: discs of thickness 0.1 oriented by the
    /// measured-depth normals; the official code: isotropic with random rotations).
    pub init_shape: InitShape,
    /// Initial opacity (default: 0.8, so that a grazing view does not see through a layer of
    /// discs; official 0.1 needs thousands of steps to become opaque).
    pub initial_opacity: f32,
    /// Depth beyond this is not used to initialise or supervise (m) (default: 3.0, so the floor
    /// around the table is initialised too; official 1.2).
    pub max_depth_m: f32,
    /// Multiplies the initial scales (the mean distance to the 3 nearest neighbours, official)
    /// (default: 1).
    pub init_scale_factor: f32,
    /// SH degree (default: 1; the official code grows to degree 3 over 3000 steps).
    pub sh_degree: u32,
    /// Weight of the colour loss (default: 1, official).
    pub colour_weight: f32,
    /// Weight of the depth L1 loss (default: 3; official 1 over 30k steps; the short schedule
    /// needs the geometry to settle sooner).
    pub depth_weight: f32,
    /// Weight of the normal loss (default: 0.1; official 1).
    pub normal_weight: f32,
    /// Form of the normal loss (default: paper eq. 9).
    pub normal_form: NormalLossForm,
    /// Densification (default: the official constants with the warm-up at `u32::MAX`, i.e.
    /// off: the initialisation is sized to the data, and the official 500-step warm-up fell in
    /// the middle of a converging training, where every refinement every 100 steps restarted
    /// the plateau rule: on the smoke scene with the ideal sensor it never converged within
    /// 1500 iterations. Set `warmup_steps = 500` for the official schedule).
    pub densify: DensifyConfig,
    /// Optimiser step grouping (default: every step).
    pub accumulation: Accumulation,
    /// Multiplies every learning rate (default: 1).
    pub lr_scale: f32,
    /// Background colour composited behind the field, linear RGB (default: the sensor's
    /// (0.55, 0.6, 0.65)).
    pub background_rgb: [f32; 3],
    /// Seed of the initialisation (default: 0).
    pub seed: u64,
}

impl Default for GeometryConfig {
    fn default() -> Self {
        Self {
            iterations: None,
            convergence: Convergence::new(32, 0.01, 1500),
            schedule_iterations: 300,
            train_downsample: 4,
            target_gaussians: 100_000,
            voxel_footprint_px: 1.5,
            init_shape: InitShape::Disc { thickness: 0.1 },
            initial_opacity: 0.8,
            max_depth_m: 3.0,
            init_scale_factor: 1.0,
            sh_degree: 1,
            colour_weight: 1.0,
            depth_weight: 3.0,
            normal_weight: 0.1,
            normal_form: NormalLossForm::Paper,
            densify: DensifyConfig {
                warmup_steps: u32::MAX,
                ..DensifyConfig::default()
            },
            accumulation: Accumulation::EveryStep,
            lr_scale: 1.0,
            background_rgb: [0.55, 0.6, 0.65],
            seed: 0,
        }
    }
}

impl GeometryConfig {
    /// Checks every value against its documented range.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, problem: String| {
            Err(GrasperError::InvalidConfig { name, problem })
        };
        if self.train_downsample == 0 {
            return bad("train_downsample", "must be at least 1".into());
        }
        if self.target_gaussians == 0 {
            return bad("target_gaussians", "must be positive".into());
        }
        self.convergence.validate("convergence")?;
        if self.iterations == Some(0) {
            return bad("iterations", "a fixed count must be at least 1".into());
        }
        if self.schedule_iterations == 0 {
            return bad("schedule_iterations", "must be at least 1".into());
        }
        if let InitShape::Disc { thickness } = self.init_shape
            && !(thickness > 0.0 && thickness < 1.0)
        {
            return bad(
                "init_shape",
                format!("thickness {thickness} is not in (0, 1)"),
            );
        }
        if !(self.initial_opacity > 0.0 && self.initial_opacity < 1.0) {
            return bad(
                "initial_opacity",
                format!("{} is not in (0, 1)", self.initial_opacity),
            );
        }
        for (name, v) in [
            ("colour_weight", self.colour_weight),
            ("depth_weight", self.depth_weight),
            ("normal_weight", self.normal_weight),
            ("max_depth_m", self.max_depth_m),
            ("lr_scale", self.lr_scale),
            ("init_scale_factor", self.init_scale_factor),
            ("voxel_footprint_px", self.voxel_footprint_px),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, format!("{v} is not finite and >= 0"));
            }
        }
        Ok(())
    }
}

/// Where a training kept its field, gradient and optimiser state between iterations.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Residency {
    /// In host memory, stepped by the host's Adam (the CPU backend; any backend when the
    /// training densifies) (default).
    #[default]
    Host,
    /// On the backend's device ([`splat::ResidentTraining`]), stepped there.
    Device,
}

impl Residency {
    /// Whether this is [`Residency::Host`] (records leave the default out).
    pub fn is_host(&self) -> bool {
        *self == Self::Host
    }
}

/// What geometry training did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeometryStats {
    /// Wall-clock seconds (initialisation + training).
    pub seconds: f64,
    /// Iterations run.
    pub iterations: u32,
    /// The loss curve and whether the convergence rule was met.
    pub fit: FitRecord,
    /// Gaussians after initialisation.
    pub initial_gaussians: usize,
    /// Gaussians after training.
    pub gaussians: usize,
    /// Total loss of the last iteration.
    pub final_loss: f32,
    /// Bytes of the training state at its largest: field, gradient, Adam moments and
    /// accumulators, densifier statistics, per-view targets and render buffers (an exact
    /// account of the arrays this stage allocates; the rasterizer's own per-call scratch is
    /// not included).
    pub peak_memory_bytes: usize,
    /// Where the field and Adam state lived (default host; not recorded at its default).
    #[serde(default, skip_serializing_if = "Residency::is_host")]
    pub residency: Residency,
}

/// A trained geometry field (latent dimension 0) and its statistics.
#[derive(Clone, Debug)]
pub struct Geometry {
    /// The field.
    pub field: GaussianField,
    /// Training statistics.
    pub stats: GeometryStats,
}

/// Bytes of a field's arrays.
pub fn field_bytes(field: &GaussianField) -> usize {
    4 * (field.means.len()
        + field.log_scales.len()
        + field.rotations.len()
        + field.opacity_logits.len()
        + field.sh.len()
        + field.latents.len())
}

/// Checks that the scan frames are usable: at least one, equal sizes, matching buffers.
pub fn check_scans(scans: &[&Frame]) -> Result<()> {
    let first = scans.first().ok_or_else(|| GrasperError::InvalidInput {
        input: "scan frames".into(),
        problem: "no scan view".into(),
    })?;
    for f in scans {
        check_frame(f)?;
        if (f.width(), f.height()) != (first.width(), first.height()) {
            return Err(GrasperError::InvalidInput {
                input: format!("view {}", f.camera.index),
                problem: format!(
                    "{} x {} differs from view {}'s {} x {}",
                    f.width(),
                    f.height(),
                    first.camera.index,
                    first.width(),
                    first.height()
                ),
            });
        }
    }
    Ok(())
}

/// The channels a geometry training renders (and [`view_loss`] differentiates).
pub(crate) const GEOMETRY_CHANNELS: ChannelSet = ChannelSet::NONE
    .with(Channel::Rgb)
    .with(Channel::Depth)
    .with(Channel::Normal);

/// One training render's loss against its view (colour `0.8 L1 + 0.2 (1 - SSIM)` over the
/// composited image, depth L1, the normal loss, weighted by `config`) and d loss / d render.
pub(crate) struct ViewLoss {
    /// The weighted loss (with a mask, its SSIM term is the part of the mean from around the
    /// mask: [`splat::loss::ssim_within`]; the gradient on the mask is the whole loss's).
    pub loss: f32,
    /// The render composited over the background, `[P, 3]`.
    pub pred: Vec<f32>,
    /// d loss / d render (zero outside `mask`).
    pub grad: RenderOutput,
}

/// The bounding box `[x0, y0, x1, y1]` of `mask`'s pixels grown by `grow` and clipped to the
/// `width` x `height` image (empty for an empty mask).
fn mask_box(mask: &[bool], width: usize, height: usize, grow: usize) -> [usize; 4] {
    let (mut lo, mut hi) = ([usize::MAX; 2], [0usize; 2]);
    for (p, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
        let (x, y) = (p % width, p / width);
        lo = [lo[0].min(x), lo[1].min(y)];
        hi = [hi[0].max(x + 1), hi[1].max(y + 1)];
    }
    if lo[0] == usize::MAX {
        return [0, 0, 0, 0];
    }
    [
        lo[0].saturating_sub(grow),
        lo[1].saturating_sub(grow),
        (hi[0] + grow).min(width),
        (hi[1] + grow).min(height),
    ]
}

/// How far (px, in both axes) the gradient [`view_loss`] gives one pixel reaches for
/// predictions: the SSIM term's gradient at a pixel sums the windows around it, each of which
/// reads the window around its centre, so two window radii. Every other term is per pixel.
pub(crate) fn view_loss_reach_px() -> usize {
    2 * (SsimConfig::default().window / 2)
}

/// `mask` (`[height * width]`) grown by `reach` pixels in both axes (a square neighbourhood):
/// the pixels whose predictions [`view_loss`]'s gradient on `mask` reads when `reach` is
/// [`view_loss_reach_px`].
pub(crate) fn grow_mask(mask: &[bool], width: usize, height: usize, reach: usize) -> Vec<bool> {
    // Rows, then columns: a square grows separably.
    let mut rows = vec![false; mask.len()];
    for y in 0..height {
        for x in (0..width).filter(|&x| mask[y * width + x]) {
            let (x0, x1) = (x.saturating_sub(reach), (x + reach + 1).min(width));
            rows[y * width + x0..y * width + x1].fill(true);
        }
    }
    let mut out = vec![false; mask.len()];
    for y in 0..height {
        for x in (0..width).filter(|&x| rows[y * width + x]) {
            for yy in y.saturating_sub(reach)..(y + reach + 1).min(height) {
                out[yy * width + x] = true;
            }
        }
    }
    out
}

/// [`ViewLoss`] of the full render `out` of `view`; pixels outside `mask` (when given) take no
/// gradient. A non-finite loss is a [`GrasperError::NonFinite`] of `stage` at `step`.
pub(crate) fn view_loss(
    out: &RenderOutput,
    view: &TrainView,
    config: &GeometryConfig,
    mask: Option<&[bool]>,
    (stage, step): (&str, u32),
) -> Result<ViewLoss> {
    let bg = config.background_rgb;
    let pred = composite(out, bg);
    let (w, h) = (view.camera.width as usize, view.camera.height as usize);
    let g_l1 = l1(&pred, &view.rgb)?;
    // With a mask, the SSIM term is computed on the mask's bounding box grown by the reach of
    // its gradient: the same gradient on the mask, bit for bit, at the cost of the region.
    let rect = match mask {
        Some(m) => mask_box(m, w, h, view_loss_reach_px()),
        None => [0, 0, w, h],
    };
    let g_ssim = ssim_within(&pred, &view.rgb, w, h, 3, &SsimConfig::default(), rect)?;
    let g_depth = depth_l1(&out.depth, &view.depth_m, 0.05)?;
    let g_normal = normal_loss(
        &out.normal,
        &view.normal_world,
        &view.normal_valid,
        config.normal_form,
    )?;
    let cw = config.colour_weight;
    let loss = cw * (0.8 * g_l1.value + 0.2 * (1.0 - g_ssim.value))
        + config.depth_weight * g_depth.value
        + config.normal_weight * g_normal.value;
    if !loss.is_finite() {
        return Err(GrasperError::NonFinite {
            stage: stage.into(),
            step,
            detail: format!("loss {loss}"),
        });
    }
    let mut grad = RenderOutput::zeros(out.pixel_count, GEOMETRY_CHANNELS, 0);
    for p in 0..out.pixel_count {
        if mask.is_some_and(|m| !m[p]) {
            continue;
        }
        let mut g_alpha = 0.0;
        for (c, bg_c) in bg.iter().enumerate() {
            let g = cw * (0.8 * g_l1.grad[3 * p + c] - 0.2 * g_ssim.grad[3 * p + c]);
            grad.rgb[3 * p + c] = g;
            g_alpha -= g * bg_c;
        }
        grad.alpha[p] = g_alpha;
        grad.depth[p] = config.depth_weight * g_depth.grad[p];
        for c in 0..3 {
            grad.normal[3 * p + c] = config.normal_weight * g_normal.grad[3 * p + c];
        }
    }
    Ok(ViewLoss { loss, pred, grad })
}

/// The host side of a [`Trainer`].
pub(crate) struct HostTraining<'b> {
    backend: &'b Backend,
    adam: Adam,
    densifier: Densifier,
}

/// Where a geometry training (stage 1, the scene update's fine-tune) keeps its field and
/// optimiser.
pub(crate) enum Trainer<'b> {
    /// The host field through [`Rasterizer`], host Adam and densification.
    Host(Box<HostTraining<'b>>),
    /// The backend's device-resident field, gradient and Adam ([`splat::ResidentTraining`]);
    /// the host field is stale until [`Trainer::finish`].
    Device(Box<splat::ResidentTraining>),
}

impl<'b> Trainer<'b> {
    /// On the device where `backend` offers it and `densify` never refines (refinement needs
    /// the field and gradients on the host), else on the host.
    pub(crate) fn new(
        backend: &'b Backend,
        field: &GaussianField,
        adam: AdamConfig,
        densify: DensifyConfig,
    ) -> Result<Self> {
        if !densify.refines()
            && let Some(resident) = backend.resident_training(field, &adam)?
        {
            return Ok(Self::Device(Box::new(resident)));
        }
        Ok(Self::Host(Box::new(HostTraining {
            backend,
            adam: Adam::new(adam, field),
            densifier: Densifier::new(densify, field.len()),
        })))
    }

    /// Renders every pixel of the field being trained.
    pub(crate) fn forward(
        &self,
        field: &GaussianField,
        camera: &Camera,
        channels: ChannelSet,
    ) -> Result<(RenderOutput, BackendState)> {
        Ok(match self {
            Self::Host(host) => host.backend.forward(field, camera, channels)?,
            Self::Device(resident) => resident.forward(camera, channels)?,
        })
    }

    /// Renders the field being trained for a loss that reads only the pixels `active` marks
    /// (every pixel for `None`): exact there, unspecified elsewhere
    /// ([`Rasterizer::forward_masked`]); the gradient given to [`Self::step`] must be zero
    /// outside `active`.
    pub(crate) fn forward_masked(
        &self,
        field: &GaussianField,
        camera: &Camera,
        channels: ChannelSet,
        active: Option<&[bool]>,
    ) -> Result<(RenderOutput, BackendState)> {
        Ok(match (self, active) {
            (Self::Host(host), Some(active)) => host
                .backend
                .forward_masked(field, camera, channels, active)?,
            _ => self.forward(field, camera, channels)?,
        })
    }

    /// Backward of the render `state` saved, one Adam step at `step`, and (on the host)
    /// densification; returns whether a refinement changed the field. On the host the field
    /// is checked finite after the step (a [`GrasperError::NonFinite`] of `stage`).
    pub(crate) fn step(
        &mut self,
        field: &mut GaussianField,
        state: &BackendState,
        grad: &RenderOutput,
        camera: &Camera,
        (stage, step): (&str, u32),
    ) -> Result<bool> {
        match self {
            Self::Host(host) => {
                let HostTraining {
                    backend,
                    adam,
                    densifier,
                } = &mut **host;
                let g = backend.backward(field, state, grad)?;
                densifier.record(&g, camera.width, camera.height);
                adam.step(field, &g, step)?;
                drop(g);
                let refined = densifier.step(step + 1, field, adam)?;
                field.check_finite().map_err(|e| GrasperError::NonFinite {
                    stage: stage.into(),
                    step,
                    detail: e.to_string(),
                })?;
                Ok(refined != DensifyStats::default())
            }
            Self::Device(resident) => {
                resident.backward(state, grad)?;
                resident.step(step)?;
                Ok(false)
            }
        }
    }

    /// The layout of the latest refinement (`None` before one, and on the device, which never
    /// refines).
    pub(crate) fn last_relayout(&self) -> Option<&splat::optim::Relayout> {
        match self {
            Self::Host(host) => host.densifier.last_relayout(),
            Self::Device(_) => None,
        }
    }

    /// Where the field and optimiser live.
    pub(crate) fn residency(&self) -> Residency {
        match self {
            Self::Host(_) => Residency::Host,
            Self::Device(_) => Residency::Device,
        }
    }

    /// Brings the trained field to the host (a read back for a device-resident training).
    pub(crate) fn finish(self, field: &mut GaussianField) -> Result<()> {
        if let Self::Device(resident) = self {
            *field = resident.field()?;
        }
        Ok(())
    }
}

/// `out`'s colour composited over the background `bg`, `[P, 3]`.
pub(crate) fn composite(out: &RenderOutput, bg: [f32; 3]) -> Vec<f32> {
    let mut c = Vec::with_capacity(out.pixel_count * 3);
    for p in 0..out.pixel_count {
        for (k, b) in bg.iter().enumerate() {
            c.push(out.rgb[3 * p + k] + (1.0 - out.alpha[p]) * b);
        }
    }
    c
}

/// The initial field of a geometry training, before any iteration (for the iteration-0
/// quality).
pub fn initial_field(scans: &[&Frame], config: &GeometryConfig) -> Result<GaussianField> {
    config.validate()?;
    check_scans(scans)?;
    let views = scans
        .iter()
        .map(|f| TrainView::new(f, config.train_downsample, config.max_depth_m))
        .collect::<Result<Vec<_>>>()?;
    init_from_views(&views, config)
}

fn init_from_views(views: &[TrainView], config: &GeometryConfig) -> Result<GaussianField> {
    // Initialise from the training-resolution views: the voxel search over full 640 x 480
    // frames costs seconds and the voxel grid keeps at most `target_gaussians` anyway.
    let rgbd: Vec<RgbdView> = views
        .iter()
        .map(|v| {
            let c = v.camera;
            RgbdView {
                width: c.width,
                height: c.height,
                intrinsics: [c.fx, c.fy, c.cx, c.cy],
                world_from_camera: c.world_from_camera(),
                rgb: v
                    .rgb
                    .chunks_exact(3)
                    .map(|p| {
                        std::array::from_fn(|k| (p[k] * 255.0).round().clamp(0.0, 255.0) as u8)
                    })
                    .collect(),
                depth_m: v.depth_m.clone(),
                normal_world: v
                    .normal_world
                    .chunks_exact(3)
                    .zip(&v.normal_valid)
                    .map(|(n, ok)| {
                        if *ok {
                            glam::Vec3::new(n[0], n[1], n[2])
                        } else {
                            glam::Vec3::ZERO
                        }
                    })
                    .collect(),
            }
        })
        .collect();
    let voxel = if config.voxel_footprint_px > 0.0 {
        VoxelSize::Metres(config.voxel_footprint_px * pixel_footprint_m(views))
    } else {
        VoxelSize::FromTargetCount
    };
    let init = InitConfig {
        target_count: config.target_gaussians,
        initial_opacity: config.initial_opacity,
        max_depth_m: config.max_depth_m,
        sh_degree: config.sh_degree,
        latent_dim: 0,
        seed: config.seed,
        shape: config.init_shape,
        voxel,
        ..InitConfig::default()
    };
    let mut field = from_rgbd(&rgbd, &init)?;
    if config.init_scale_factor != 1.0 {
        let ln = config.init_scale_factor.max(1e-6).ln();
        for s in &mut field.log_scales {
            *s += ln;
        }
    }
    Ok(field)
}

/// Trains the geometry from the scan frames with the run's rasterizer `backend`. When the
/// backend's device fails during the training and its policy is [`splat::DeviceFailure::Cpu`],
/// the training starts again on the CPU ([`Backend::retry_on_cpu`]).
pub fn train_geometry(
    scans: &[&Frame],
    config: &GeometryConfig,
    backend: &Backend,
) -> Result<Geometry> {
    backend.retry_on_cpu(|| train_geometry_once(scans, config, backend))
}

fn train_geometry_once(
    scans: &[&Frame],
    config: &GeometryConfig,
    backend: &Backend,
) -> Result<Geometry> {
    config.validate()?;
    check_scans(scans)?;
    let started = Instant::now();
    let views = scans
        .iter()
        .map(|f| TrainView::new(f, config.train_downsample, config.max_depth_m))
        .collect::<Result<Vec<_>>>()?;
    let mut field = init_from_views(&views, config)?;
    let initial_gaussians = field.len();
    let horizon = config.schedule_iterations.max(1);
    let mut adam_cfg = match config.accumulation {
        Accumulation::EveryStep => AdamConfig::official(horizon),
        Accumulation::Official => AdamConfig::official_with_accumulation(horizon),
    };
    for g in &mut adam_cfg.groups {
        g.lr.lr_init *= config.lr_scale;
        g.lr.lr_final *= config.lr_scale;
    }
    let channels = GEOMETRY_CHANNELS;
    let mut trainer = Trainer::new(backend, &field, adam_cfg, config.densify)?;
    let view_bytes: usize = views
        .iter()
        .map(|v| 4 * (v.rgb.len() + v.depth_m.len() + v.normal_world.len()) + v.normal_valid.len())
        .sum();
    let mut peak = 0usize;
    let mut final_loss = 0.0f32;
    let mut monitor = config
        .convergence
        .monitor_for(config.iterations)
        .labelled("geometry");
    for step in 0..monitor.max_iterations() {
        let view = &views[(step as usize * 7) % views.len()];
        let (out, state) = trainer.forward(&field, &view.camera, channels)?;
        let ViewLoss { loss, grad, .. } = view_loss(&out, view, config, None, ("geometry", step))?;
        final_loss = loss;
        let n = field.len();
        // Field + gradient + Adam (m, v, accumulator) + densifier + targets + render buffers.
        let bytes = field_bytes(&field) * 5
            + 12 * n
            + view_bytes
            + 2 * 4 * (out.rgb.len() + out.depth.len() + out.normal.len() + out.alpha.len());
        peak = peak.max(bytes);
        if trainer.step(&mut field, &state, &grad, &view.camera, ("geometry", step))? {
            monitor.field_changed();
        }
        if stop_after(&mut monitor, loss, "geometry")? {
            break;
        }
    }
    let residency = trainer.residency();
    trainer.finish(&mut field)?;
    let stats = GeometryStats {
        seconds: started.elapsed().as_secs_f64(),
        iterations: monitor.iterations(),
        fit: monitor.record(),
        initial_gaussians,
        gaussians: field.len(),
        final_loss,
        peak_memory_bytes: peak,
        residency,
    };
    Ok(Geometry { field, stats })
}

/// Records one iteration's `loss` of `stage` with `monitor`: whether the training stops here
/// (plateau, or maximum or fixed count reached), or the error of a diverged one.
pub(crate) fn stop_after(monitor: &mut Monitor, loss: f32, stage: &str) -> Result<bool> {
    match monitor.push(loss) {
        Verdict::Continue => Ok(false),
        Verdict::Converged | Verdict::Exhausted => Ok(true),
        Verdict::Diverged { window_mean, best } => Err(GrasperError::Diverged {
            stage: stage.to_owned(),
            step: monitor.iterations(),
            window_mean,
            best,
            factor: monitor.rule().divergence_factor,
        }),
    }
}

/// The footprint of one training pixel at the median valid measured depth of the views (m):
/// `median depth / fx`.
fn pixel_footprint_m(views: &[TrainView]) -> f32 {
    let mut depths: Vec<f32> = views
        .iter()
        .flat_map(|v| v.depth_m.iter().copied().filter(|d| *d > 0.0))
        .collect();
    if depths.is_empty() {
        return 0.01;
    }
    let mid = depths.len() / 2;
    let (_, median, _) = depths.select_nth_unstable_by(mid, f32::total_cmp);
    let fx = views[0].camera.fx.max(1e-6);
    *median / fx
}

/// Pixels of one class whose error is summarised, and their errors.
fn summarise(mut errors: Vec<f32>) -> ErrorSummary {
    if errors.is_empty() {
        return ErrorSummary {
            median: f64::NAN,
            mean: f64::NAN,
            pixels: 0,
        };
    }
    let mean = errors.iter().map(|e| f64::from(*e)).sum::<f64>() / errors.len() as f64;
    let mid = errors.len() / 2;
    let (_, median, _) = errors.select_nth_unstable_by(mid, f32::total_cmp);
    ErrorSummary {
        median: f64::from(*median),
        mean,
        pixels: errors.len() as u64,
    }
}

/// Height below the table top (m) under which a table/background pixel counts as floor.
const FLOOR_BELOW_TOP_M: f32 = 0.01;

/// Quality of a geometry on held-out frames, rendered at the frames' resolution divided by
/// `downsample` (1: the eval resolution): mean PSNR (dB) of the composited colour, and the
/// absolute rendered-depth error and the angle between the rendered normal (the shortest axis
/// of the Gaussians, composited) and the ground-truth normal, each as median and mean over the
/// pixel classes of the ground truth: objects, the table top (instance 0 with its world point
/// at most 1 cm below the top, z = 0) and the floor and background (the rest of instance 0
/// with a ground-truth hit). A pixel where the render has no normal counts 90 degrees.
pub fn evaluate_geometry(
    field: &GaussianField,
    frames: &[&Frame],
    downsample: u32,
    background_rgb: [f32; 3],
    backend: &Backend,
) -> Result<GeometryQuality> {
    let rast = backend;
    let channels = ChannelSet::of(&[Channel::Rgb, Channel::Depth, Channel::Normal]);
    let mut psnrs = Vec::new();
    let (mut depth_surface, mut depth_floor) = (Vec::new(), Vec::new());
    let (mut normal_obj, mut normal_table, mut normal_floor) = (Vec::new(), Vec::new(), Vec::new());
    let mut resolution = [0u32; 2];
    for f in frames {
        let view = TrainView::new(f, downsample, f32::INFINITY)?;
        let cam: Camera = view.camera;
        resolution = [cam.width, cam.height];
        let (out, _) = rast.forward(field, &cam, channels)?;
        let pred = composite(&out, background_rgb);
        let mse = pred
            .iter()
            .zip(&view.rgb)
            .map(|(a, b)| f64::from(a.clamp(0.0, 1.0) - b).powi(2))
            .sum::<f64>()
            / pred.len() as f64;
        psnrs.push(-10.0 * mse.max(1e-12).log10());
        // Ground truth at the evaluated resolution: the block centre's sample.
        let d = downsample.max(1) as usize;
        let w = f.width() as usize;
        let world_from_camera = cam.world_from_camera();
        for v in 0..cam.height as usize {
            for u in 0..cam.width as usize {
                let src = (v * d + d / 2) * w + u * d + d / 2;
                let gt = f.gt_depth_m[src];
                if gt <= 0.05 {
                    continue;
                }
                let p = v * cam.width as usize + u;
                let depth_error = (out.depth[p] - gt).abs();
                let rendered = glam::Vec3::from_slice(&out.normal[3 * p..3 * p + 3]);
                let gt_normal = f.normal_world[src];
                let angle_deg = match rendered.try_normalize() {
                    Some(n) if gt_normal != glam::Vec3::ZERO => n
                        .dot(gt_normal.normalize())
                        .clamp(-1.0, 1.0)
                        .acos()
                        .to_degrees(),
                    _ => 90.0,
                };
                if f.instance[src] != scenes::frame::BACKGROUND_INSTANCE {
                    depth_surface.push(depth_error);
                    normal_obj.push(angle_deg);
                    continue;
                }
                let ray = glam::Vec3::new(
                    (u as f32 + 0.5 - cam.cx) / cam.fx,
                    (v as f32 + 0.5 - cam.cy) / cam.fy,
                    1.0,
                );
                let world = world_from_camera.transform_point3(ray * gt);
                if world.z >= -FLOOR_BELOW_TOP_M {
                    depth_surface.push(depth_error);
                    normal_table.push(angle_deg);
                } else {
                    depth_floor.push(depth_error);
                    normal_floor.push(angle_deg);
                }
            }
        }
    }
    Ok(GeometryQuality {
        psnr_db: psnrs.iter().sum::<f64>() / psnrs.len().max(1) as f64,
        resolution,
        depth_surface_m: summarise(depth_surface),
        depth_floor_m: summarise(depth_floor),
        normal_object_deg: summarise(normal_obj),
        normal_table_deg: summarise(normal_table),
        normal_floor_deg: summarise(normal_floor),
    })
}

/// Colour of a frame in [0, 1] (re-exported for callers that evaluate renders).
pub fn frame_rgb(frame: &Frame) -> Vec<f32> {
    rgb_f32(frame)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mask_grows_by_a_square_and_its_box_by_the_same_reach() {
        let (w, h) = (12, 9);
        let mut mask = vec![false; w * h];
        mask[4 * w + 5] = true;
        mask[8 * w + 11] = true;
        let grown = grow_mask(&mask, w, h, 2);
        for y in 0..h {
            for x in 0..w {
                let near = |cx: usize, cy: usize| x.abs_diff(cx) <= 2 && y.abs_diff(cy) <= 2;
                assert_eq!(grown[y * w + x], near(5, 4) || near(11, 8), "({x}, {y})");
            }
        }
        assert_eq!(mask_box(&mask, w, h, 2), [3, 2, 12, 9]);
        assert_eq!(mask_box(&mask, w, h, 0), [5, 4, 12, 9]);
        assert_eq!(mask_box(&vec![false; w * h], w, h, 2), [0, 0, 0, 0]);
        assert_eq!(
            view_loss_reach_px(),
            10,
            "two radii of the 11 px SSIM window"
        );
    }
}
