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

use std::time::Instant;

use scenes::frame::Frame;
use serde::{Deserialize, Serialize};
use splat::init::{InitConfig, RgbdView, from_rgbd};
use splat::loss::{NormalLossForm, SsimConfig, depth_l1, l1, normal_loss, ssim};
use splat::optim::{Adam, AdamConfig, Densifier, DensifyConfig};
use splat::{Backend, Camera, Channel, ChannelSet, GaussianField, Rasterizer, RenderOutput};

use crate::error::{GrasperError, Result};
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
    /// Training iterations, one scan view each (default: 150; the official code runs 30 000 on
    /// a GPU; see the README table of quality against iterations).
    pub iterations: u32,
    /// Frames are box-downsampled by this integer factor for training (default: 4, i.e.
    /// 160 x 120 from 640 x 480 input).
    pub train_downsample: u32,
    /// Gaussians the depth initialisation aims for (default: 100 000; the paper: about 300 k).
    pub target_gaussians: usize,
    /// Initial opacity (default: 0.4; official 0.1 needs thousands of steps to become opaque).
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
    /// Densification (default: the official constants; with fewer iterations than its 500-step
    /// warm-up it never triggers).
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
            iterations: 150,
            train_downsample: 4,
            target_gaussians: 100_000,
            initial_opacity: 0.4,
            max_depth_m: 3.0,
            init_scale_factor: 1.0,
            sh_degree: 1,
            colour_weight: 1.0,
            depth_weight: 3.0,
            normal_weight: 0.1,
            normal_form: NormalLossForm::Paper,
            densify: DensifyConfig::default(),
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
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, format!("{v} is not finite and >= 0"));
            }
        }
        Ok(())
    }
}

/// What geometry training did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeometryStats {
    /// Wall-clock seconds (initialisation + training).
    pub seconds: f64,
    /// Iterations run.
    pub iterations: u32,
    /// Gaussians after training.
    pub gaussians: usize,
    /// Total loss of the last iteration.
    pub final_loss: f32,
    /// Bytes of the training state at its largest: field, gradient, Adam moments and
    /// accumulators, densifier statistics, per-view targets and render buffers (an exact
    /// account of the arrays this stage allocates; the rasterizer's own per-call scratch is
    /// not included).
    pub peak_memory_bytes: usize,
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

fn composite(out: &RenderOutput, bg: [f32; 3]) -> Vec<f32> {
    let mut c = Vec::with_capacity(out.pixel_count * 3);
    for p in 0..out.pixel_count {
        for (k, b) in bg.iter().enumerate() {
            c.push(out.rgb[3 * p + k] + (1.0 - out.alpha[p]) * b);
        }
    }
    c
}

/// Trains the geometry from the scan frames with the run's rasterizer `backend`.
pub fn train_geometry(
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
            }
        })
        .collect();
    let init = InitConfig {
        target_count: config.target_gaussians,
        initial_opacity: config.initial_opacity,
        max_depth_m: config.max_depth_m,
        sh_degree: config.sh_degree,
        latent_dim: 0,
        seed: config.seed,
        ..InitConfig::default()
    };
    let mut field = from_rgbd(&rgbd, &init)?;
    if config.init_scale_factor != 1.0 {
        let ln = config.init_scale_factor.max(1e-6).ln();
        for s in &mut field.log_scales {
            *s += ln;
        }
    }
    drop(rgbd);
    let iterations = config.iterations;
    let mut adam_cfg = match config.accumulation {
        Accumulation::EveryStep => AdamConfig::official(iterations.max(1)),
        Accumulation::Official => AdamConfig::official_with_accumulation(iterations.max(1)),
    };
    for g in &mut adam_cfg.groups {
        g.lr.lr_init *= config.lr_scale;
        g.lr.lr_final *= config.lr_scale;
    }
    let mut adam = Adam::new(adam_cfg, &field);
    let mut densifier = Densifier::new(config.densify, field.len());
    let rast = backend;
    let channels = ChannelSet::of(&[Channel::Rgb, Channel::Depth, Channel::Normal]);
    let ssim_cfg = SsimConfig::default();
    let view_bytes: usize = views
        .iter()
        .map(|v| 4 * (v.rgb.len() + v.depth_m.len() + v.normal_world.len()) + v.normal_valid.len())
        .sum();
    let mut peak = 0usize;
    let mut final_loss = 0.0f32;
    let bg = config.background_rgb;
    for step in 0..iterations {
        let view = &views[(step as usize * 7) % views.len()];
        let (out, state) = rast.forward(&field, &view.camera, channels)?;
        let pred = composite(&out, bg);
        let (w, h) = (view.camera.width as usize, view.camera.height as usize);
        let g_l1 = l1(&pred, &view.rgb)?;
        let g_ssim = ssim(&pred, &view.rgb, w, h, 3, &ssim_cfg)?;
        let g_depth = depth_l1(&out.depth, &view.depth_m, 0.05)?;
        let g_normal = normal_loss(
            &out.normal,
            &view.normal_world,
            &view.normal_valid,
            config.normal_form,
        )?;
        let loss = config.colour_weight * (0.8 * g_l1.value + 0.2 * (1.0 - g_ssim.value))
            + config.depth_weight * g_depth.value
            + config.normal_weight * g_normal.value;
        if !loss.is_finite() {
            return Err(GrasperError::NonFinite {
                stage: "geometry".into(),
                step,
                detail: format!("loss {loss}"),
            });
        }
        final_loss = loss;
        let mut grad = RenderOutput::zeros(out.pixel_count, channels, 0);
        let cw = config.colour_weight;
        for p in 0..out.pixel_count {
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
        let g = rast.backward(&field, &state, &grad)?;
        densifier.record(&g, view.camera.width, view.camera.height);
        adam.step(&mut field, &g, step)?;
        let n = field.len();
        // Field + gradient + Adam (m, v, accumulator) + densifier + targets + render buffers.
        let bytes = field_bytes(&field) * 5
            + 12 * n
            + view_bytes
            + 2 * 4 * (out.rgb.len() + out.depth.len() + out.normal.len() + out.alpha.len());
        peak = peak.max(bytes);
        drop(g);
        densifier.step(step + 1, &mut field, &mut adam)?;
        {
            field.check_finite().map_err(|e| GrasperError::NonFinite {
                stage: "geometry".into(),
                step,
                detail: e.to_string(),
            })?;
        }
    }
    let stats = GeometryStats {
        seconds: started.elapsed().as_secs_f64(),
        iterations,
        gaussians: field.len(),
        final_loss,
        peak_memory_bytes: peak,
    };
    Ok(Geometry { field, stats })
}

/// Quality of a geometry on held-out frames: mean PSNR (dB) of the composited colour and the
/// median absolute error (m) of the rendered depth against the ground-truth depth, rendered at
/// the frames' resolution divided by `downsample`.
pub fn evaluate_geometry(
    field: &GaussianField,
    frames: &[&Frame],
    downsample: u32,
    background_rgb: [f32; 3],
    backend: &Backend,
) -> Result<(f64, f64)> {
    let rast = backend;
    let channels = ChannelSet::of(&[Channel::Rgb, Channel::Depth]);
    let mut psnrs = Vec::new();
    let mut errors = Vec::new();
    for f in frames {
        let view = TrainView::new(f, downsample, f32::INFINITY)?;
        let cam: Camera = view.camera;
        let (out, _) = rast.forward(field, &cam, channels)?;
        let pred = composite(&out, background_rgb);
        let mse = pred
            .iter()
            .zip(&view.rgb)
            .map(|(a, b)| f64::from(a.clamp(0.0, 1.0) - b).powi(2))
            .sum::<f64>()
            / pred.len() as f64;
        psnrs.push(-10.0 * mse.max(1e-12).log10());
        // Ground-truth depth at the training resolution: the block centre's sample.
        let d = downsample.max(1) as usize;
        let w = f.width() as usize;
        for v in 0..cam.height as usize {
            for u in 0..cam.width as usize {
                let gt = f.gt_depth_m[(v * d + d / 2) * w + u * d + d / 2];
                if gt > 0.05 {
                    errors.push((out.depth[v * cam.width as usize + u] - gt).abs());
                }
            }
        }
    }
    errors.sort_by(f32::total_cmp);
    let median = errors.get(errors.len() / 2).copied().unwrap_or(f32::NAN);
    Ok((
        psnrs.iter().sum::<f64>() / psnrs.len().max(1) as f64,
        f64::from(median),
    ))
}

/// Colour of a frame in [0, 1] (re-exported for callers that evaluate renders).
pub fn frame_rgb(frame: &Frame) -> Vec<f32> {
    rgb_f32(frame)
}
