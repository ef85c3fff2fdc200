//! Scene update after a pick-and-place (paper Sec. III-C-4, official `update.py`).
//!
//! 1. The moved object's Gaussians: means inside the convex hull (parry) of the object's
//!    points from the query, after the official outlier clip of each axis to
//!    `[P0 - k IQR, P80 + k IQR]` with `IQR = P80 - P0` (k = 1), grown by a small margin
//!    ([`UpdateConfig::hull_margin_m`]).
//! 2. `T = world_from_ee_after * world_from_ee_before^-1` (the end effector's rigid motion,
//!    the object being rigidly held) applied to their means; their quaternions are rotated by
//!    T's rotation. Latents travel with the Gaussians unchanged. SH bands above 0 are not
//!    rotated (the recipe transforms means and quaternions only).
//! 3. Fine-tuning on the 5 Update views of the new scene with the geometry losses
//!    ([`crate::geometry`]: colour 0.8 L1 + 0.2 D-SSIM, depth L1, normal loss), the official
//!    densification thresholds scaled to the CPU iteration count (see [`UpdateConfig`]); the
//!    latents are not optimised (no latent group in Adam), and Gaussians the densifier adds copy
//!    their parent's latent. The loss covers the whole image (the official masks restrict it to
//!    the object's 2D hulls at the start and target poses; not implemented here).
//!
//! Quality ([`render_agreement`], [`moved_object_iou`]): PSNR and mean absolute depth error of
//! the eval-view renders against a reference field (a full reconstruction of the new scene),
//! and the moved object's mask IoU (relevance >= threshold against the ground-truth instance
//! mask) on the eval views.

use std::time::Instant;

use glam::{Mat4, Quat, Vec3, Vec4};
use parry3d::query::PointQuery;
use parry3d::shape::ConvexPolyhedron;
use scenes::frame::Frame;
use serde::{Deserialize, Serialize};
use splat::optim::{AdamConfig, DensifyConfig};
use splat::{Backend, Camera, Channel, ChannelSet, GaussianField, Param, Rasterizer};

use crate::error::{GrasperError, Result};
use crate::features::FeatureField;
use crate::frames::{TrainView, camera_downsampled};
use crate::geometry::{
    GeometryConfig, Residency, Trainer, ViewLoss, composite, field_bytes, view_loss,
};
use crate::query::QueryEngine;

/// Which pixels of the update views the fine-tuning loss covers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LossRegion {
    /// The union of the object's 2D convex hulls at the start and target poses, grown by
    /// [`UpdateConfig::region_margin_px`] (default; the official masks: "fine-tuning only
    /// occurs in the initial place and the target place"). The rest of the field keeps what the
    /// 16 scan views taught it; with whole images, 5 views over-fit it (measured in the issue 8
    /// note).
    #[default]
    Affected,
    /// Every pixel of the update views.
    Whole,
}

/// Which Gaussians the fine-tune renders and steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainedGaussians {
    /// Those the affected-region loss can reach (whose screen box holds a pixel its gradient
    /// reads, in some update view), when refinement only clones and splits (default): the same
    /// field as [`Self::All`] bit for bit, at a cost that follows the moved object's
    /// footprint. With the whole-image loss, or a refinement that culls or resets opacities,
    /// every Gaussian.
    #[default]
    Reached,
    /// Every Gaussian of the field (the reference the default is checked against).
    All,
}

impl TrainedGaussians {
    fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// Scene-update settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct UpdateConfig {
    /// A fixed fine-tuning count, one update view each, instead of the convergence rule
    /// (default: none: `convergence` decides; the official code runs 580 on a GPU).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iterations: Option<u32>,
    /// When fine-tuning stops (default: windows of 10 iterations, two passes over the 5 update
    /// views; stop once a window's mean loss improves by less than 0.5 %; at most 600).
    pub convergence: splat::Convergence,
    /// Iterations over which the learning rates decay (default: 300), constant after.
    pub schedule_iterations: u32,
    /// The update frames are box-downsampled by this integer factor for fine-tuning
    /// (default: 4, i.e. 160 x 120 from 640 x 480, as the geometry stage).
    pub train_downsample: u32,
    /// Densification warm-up (iterations) (default: 31 = the official 300 of 580 scaled to
    /// the default 60 iterations).
    pub densify_warmup_steps: u32,
    /// Densification runs every this many iterations after the warm-up (default: 21 = the
    /// official 200 of 580 scaled to 60; with the defaults it runs once, at iteration 42, as
    /// the official schedule runs once, at 400).
    pub refine_every: u32,
    /// Densification threshold on the mean screen-space gradient (default: 0.001, official).
    pub densify_grad_thresh: f32,
    /// Densification culls Gaussians below this opacity, and Gaussians larger than 15 % of the
    /// view on screen when above 0 (default: 0 = no culling; official 0.1 and 0.15. The short
    /// CPU geometry stage leaves many faint Gaussians; the official cull removes them from
    /// parts of the scene no update view sees: measured on the update test, eval PSNR 1 dB
    /// below the field before fine-tuning).
    pub cull_alpha_thresh: f32,
    /// Multiplies every learning rate of the official schedules (default: 1).
    pub lr_scale: f32,
    /// Per-axis outlier clip of the object points: `[P0 - k IQR, P_hi + k IQR]`, this is k
    /// (default: 1.0, official).
    pub iqr_factor: f32,
    /// The upper percentile of the clip, in (0, 100] (default: 80, official).
    pub upper_percentile: f32,
    /// A Gaussian is selected when its mean lies within this distance of the hull (m)
    /// (default: 0.01: the hull of the Gaussian centres above the relevance threshold lies
    /// just inside the object's surface).
    pub hull_margin_m: f32,
    /// Quality renders (PSNR, depth error, IoU) are made at the frame resolution divided by
    /// this (default: 2).
    pub eval_downsample: u32,
    /// Which pixels the fine-tuning loss covers (default: the affected regions).
    pub loss_region: LossRegion,
    /// The affected regions are grown by this many pixels at the training resolution
    /// (default: 3).
    pub region_margin_px: f32,
    /// Which Gaussians the fine-tune renders and steps (default: those the loss reaches; the
    /// result is the same either way). Not recorded at its default.
    #[serde(skip_serializing_if = "TrainedGaussians::is_default")]
    pub trained_gaussians: TrainedGaussians,
}

impl Default for UpdateConfig {
    fn default() -> Self {
        Self {
            iterations: None,
            convergence: splat::Convergence::new(10, 0.005, 600),
            schedule_iterations: 300,
            train_downsample: 4,
            densify_warmup_steps: 31,
            refine_every: 21,
            densify_grad_thresh: 0.001,
            cull_alpha_thresh: 0.0,
            lr_scale: 1.0,
            iqr_factor: 1.0,
            upper_percentile: 80.0,
            hull_margin_m: 0.01,
            eval_downsample: 2,
            loss_region: LossRegion::Affected,
            region_margin_px: 3.0,
            trained_gaussians: TrainedGaussians::Reached,
        }
    }
}

impl UpdateConfig {
    /// Checks every value against its documented range.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, problem: String| {
            Err(GrasperError::InvalidConfig { name, problem })
        };
        if self.train_downsample == 0 {
            return bad("update.train_downsample", "must be at least 1".into());
        }
        self.convergence.validate("update.convergence")?;
        if self.iterations == Some(0) {
            return bad(
                "update.iterations",
                "a fixed count must be at least 1".into(),
            );
        }
        if self.schedule_iterations == 0 {
            return bad("update.schedule_iterations", "must be at least 1".into());
        }
        if self.eval_downsample == 0 {
            return bad("update.eval_downsample", "must be at least 1".into());
        }
        if !(self.upper_percentile > 0.0 && self.upper_percentile <= 100.0) {
            return bad(
                "update.upper_percentile",
                format!("{} is not in (0, 100]", self.upper_percentile),
            );
        }
        for (name, v) in [
            ("update.densify_grad_thresh", self.densify_grad_thresh),
            ("update.lr_scale", self.lr_scale),
            ("update.cull_alpha_thresh", self.cull_alpha_thresh),
            ("update.iqr_factor", self.iqr_factor),
            ("update.hull_margin_m", self.hull_margin_m),
            ("update.region_margin_px", self.region_margin_px),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, format!("{v} is not finite and >= 0"));
            }
        }
        Ok(())
    }

    fn densify(&self) -> DensifyConfig {
        DensifyConfig {
            warmup_steps: self.densify_warmup_steps,
            refine_every: self.refine_every,
            densify_grad_thresh: self.densify_grad_thresh,
            cull_alpha_thresh: self.cull_alpha_thresh,
            cull_screen_size: if self.cull_alpha_thresh > 0.0 {
                0.15
            } else {
                f32::INFINITY
            },
            ..DensifyConfig::default()
        }
    }
}

/// What an update did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Wall-clock seconds: selection, move and fine-tuning.
    pub seconds: f64,
    /// Seconds of the fine-tuning alone.
    pub fine_tune_seconds: f64,
    /// Gaussians selected and moved.
    pub moved: usize,
    /// Fine-tuning iterations run.
    pub iterations: u32,
    /// The loss curve and whether the convergence rule was met (empty without fine-tuning).
    #[serde(default)]
    pub fit: splat::FitRecord,
    /// Update views used.
    pub views: usize,
    /// Gaussians after fine-tuning.
    pub gaussians: usize,
    /// Gaussians the fine-tune rendered and stepped at its start (see [`TrainedGaussians`]).
    #[serde(default)]
    pub trained: usize,
    /// The loss the convergence rule watched at the last iteration (0 with no iteration):
    /// with an affected-region mask, the colour and depth L1 terms over the mask (the render
    /// outside what the mask's gradient reads is not made, so a whole-image loss is not
    /// known); without one, the total loss.
    pub final_loss: f32,
    /// Bytes of the update's state at its largest: field, gradient, Adam moments and
    /// accumulators (latents excluded, they are not optimised), densifier statistics, the
    /// update views' targets and render buffers (an exact account of the arrays this stage
    /// allocates, as [`crate::geometry::GeometryStats::peak_memory_bytes`]; the decoder and
    /// the rasterizer's per-call scratch are not included).
    pub peak_memory_bytes: usize,
    /// Where the field and Adam state lived during the fine-tune (default host; not recorded
    /// at its default).
    #[serde(default, skip_serializing_if = "Residency::is_host")]
    pub residency: Residency,
}

/// The object region: the convex hull of the clipped object points, grown by a margin.
#[derive(Clone, Debug)]
pub struct ObjectHull {
    hull: ConvexPolyhedron,
    margin_m: f32,
    /// Points kept by the percentile clip (m, world).
    pub kept_points: usize,
}

impl ObjectHull {
    /// Whether `p_world` lies inside the hull or within the margin of it.
    pub fn contains(&self, p_world: Vec3) -> bool {
        self.hull.distance_to_local_point(p_world, true) <= self.margin_m
    }
}

fn percentile(sorted: &[f32], pct: f32) -> f32 {
    // Linear interpolation between closest ranks (numpy's default).
    let pos = (pct / 100.0).clamp(0.0, 1.0) * (sorted.len() - 1) as f32;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f32)
}

/// The official outlier clip, then the parry hull of the points that survive it.
pub fn object_hull(points_world: &[Vec3], config: &UpdateConfig) -> Result<ObjectHull> {
    config.validate()?;
    let bad = |problem: String| GrasperError::InvalidInput {
        input: "object points".into(),
        problem,
    };
    if points_world.len() < 4 {
        return Err(bad(format!(
            "{} points; a hull needs at least 4",
            points_world.len()
        )));
    }
    if let Some(p) = points_world.iter().find(|p| !p.is_finite()) {
        return Err(bad(format!("non-finite point {p}")));
    }
    let mut lo = [0.0f32; 3];
    let mut hi = [0.0f32; 3];
    for axis in 0..3 {
        let mut v: Vec<f32> = points_world.iter().map(|p| p[axis]).collect();
        v.sort_by(f32::total_cmp);
        let p0 = v[0];
        let p_hi = percentile(&v, config.upper_percentile);
        let iqr = p_hi - p0;
        lo[axis] = p0 - config.iqr_factor * iqr;
        hi[axis] = p_hi + config.iqr_factor * iqr;
    }
    let kept: Vec<Vec3> = points_world
        .iter()
        .copied()
        .filter(|p| (0..3).all(|a| p[a] >= lo[a] && p[a] <= hi[a]))
        .collect();
    let hull = ConvexPolyhedron::from_convex_hull(&kept).ok_or_else(|| {
        bad(format!(
            "the {} points after the clip span no volume (flat or collinear)",
            kept.len()
        ))
    })?;
    Ok(ObjectHull {
        hull,
        margin_m: config.hull_margin_m,
        kept_points: kept.len(),
    })
}

/// Indices of the Gaussians whose means lie in `hull`, ascending.
pub fn select_in_hull(field: &GaussianField, hull: &ObjectHull) -> Vec<usize> {
    use rayon::prelude::*;
    (0..field.len())
        .into_par_iter()
        .filter(|&i| hull.contains(Vec3::from_slice(&field.means[3 * i..3 * i + 3])))
        .collect()
}

/// The object's rigid motion while held: `world_from_ee_after * world_from_ee_before^-1`.
pub fn held_object_motion(world_from_ee_before: Mat4, world_from_ee_after: Mat4) -> Mat4 {
    world_from_ee_after * world_from_ee_before.inverse()
}

/// Applies the rigid motion `transform` to the Gaussians `indices`: means by the full
/// transform, quaternions (w x y z) rotated by its rotation and renormalised. Everything else
/// (scales, opacity, colour, latents) is unchanged, and so is every other Gaussian.
pub fn move_gaussians(field: &mut GaussianField, indices: &[usize], transform: Mat4) -> Result<()> {
    let bad = |problem: String| GrasperError::InvalidInput {
        input: "object motion".into(),
        problem,
    };
    if !transform.is_finite() {
        return Err(bad("the transform is not finite".into()));
    }
    let (scale, rotation, _) = transform.to_scale_rotation_translation();
    if (scale - Vec3::ONE).abs().max_element() > 1e-3 {
        return Err(bad(format!("the transform scales by {scale}; not rigid")));
    }
    let n = field.len();
    if let Some(i) = indices.iter().find(|&&i| i >= n) {
        return Err(bad(format!("Gaussian {i} out of range (field has {n})")));
    }
    for &i in indices {
        let m = Vec3::from_slice(&field.means[3 * i..3 * i + 3]);
        let moved = transform.transform_point3(m);
        field.means[3 * i..3 * i + 3].copy_from_slice(&moved.to_array());
        let r = &field.rotations[4 * i..4 * i + 4];
        let q = Quat::from_xyzw(r[1], r[2], r[3], r[0]);
        let q = (rotation * q).normalize();
        field.rotations[4 * i..4 * i + 4].copy_from_slice(&[q.w, q.x, q.y, q.z]);
    }
    Ok(())
}

/// The 2D convex hull (counter-clockwise in image coordinates, Andrew's monotone chain) of
/// `points`.
fn convex_hull_2d(mut points: Vec<[f32; 2]>) -> Vec<[f32; 2]> {
    points.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    points.dedup();
    if points.len() < 3 {
        return points;
    }
    let cross = |o: [f32; 2], a: [f32; 2], b: [f32; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f32; 2]> = Vec::with_capacity(2 * points.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f32; 2]>> = if pass == 0 {
            Box::new(points.iter())
        } else {
            Box::new(points.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Marks the pixels of `mask` (`camera`'s size) whose centres lie inside the convex polygon
/// `hull` (counter-clockwise) grown by `margin_px`.
fn fill_polygon(mask: &mut [bool], camera: &Camera, hull: &[[f32; 2]], margin_px: f32) {
    if hull.is_empty() {
        return;
    }
    let (w, h) = (camera.width as usize, camera.height as usize);
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for p in hull {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let x0 = (lo[0] - margin_px).floor().max(0.0) as usize;
    let y0 = (lo[1] - margin_px).floor().max(0.0) as usize;
    let x1 = ((hi[0] + margin_px).ceil().max(0.0) as usize).min(w);
    let y1 = ((hi[1] + margin_px).ceil().max(0.0) as usize).min(h);
    for y in y0..y1 {
        for x in x0..x1 {
            let c = [x as f32 + 0.5, y as f32 + 0.5];
            let inside = if hull.len() < 3 {
                hull.iter()
                    .any(|p| (p[0] - c[0]).hypot(p[1] - c[1]) <= margin_px)
            } else {
                (0..hull.len()).all(|i| {
                    let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
                    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
                    let len = ex.hypot(ey).max(1e-9);
                    // Signed distance to the edge's line, positive inside (CCW in y-down
                    // image coordinates means the interior is on the left of each edge).
                    (ex * (c[1] - a[1]) - ey * (c[0] - a[0])) / len >= -margin_px
                })
            };
            mask[y * w + x] |= inside;
        }
    }
}

/// The affected-region mask of one camera: the union of the 2D convex hulls of each point set
/// in `regions_world` projected into `camera` (points behind the camera skipped), grown by
/// `margin_px`.
pub fn region_mask(camera: &Camera, regions_world: &[&[Vec3]], margin_px: f32) -> Vec<bool> {
    let mut mask = vec![false; camera.width as usize * camera.height as usize];
    for pts in regions_world {
        let projected: Vec<[f32; 2]> = pts
            .iter()
            .filter_map(|p| {
                let c = camera.camera_from_world.transform_point3(*p);
                (c.z > 0.01).then(|| {
                    [
                        camera.fx * c.x / c.z + camera.cx,
                        camera.fy * c.y / c.z + camera.cy,
                    ]
                })
            })
            .collect();
        fill_polygon(&mut mask, camera, &convex_hull_2d(projected), margin_px);
    }
    mask
}

/// Fine-tunes `field` on `frames` (the update views) with the geometry losses and weights of
/// `geometry` (colour, depth, normal weights, normal form, depth range, background) and the
/// schedule of `config`. With [`LossRegion::Affected`], the loss gradient is kept only on the
/// pixels of [`region_mask`] of `regions_world` (the object's points at the start and target
/// poses); with no region given, the whole image. Returns the stats with `seconds` =
/// fine-tuning seconds and `moved` 0. When the backend's device fails during the fine-tune and
/// its policy is [`splat::DeviceFailure::Cpu`], the fine-tune starts again on the CPU from the
/// field as it was given ([`Backend::retry_on_cpu`]).
pub fn fine_tune(
    field: &mut GaussianField,
    frames: &[&Frame],
    regions_world: &[&[Vec3]],
    config: &UpdateConfig,
    geometry: &GeometryConfig,
    backend: &Backend,
) -> Result<UpdateStats> {
    if !backend.may_retry_on_cpu() {
        return fine_tune_once(field, frames, regions_world, config, geometry, backend);
    }
    let start = field.clone();
    let mut attempts = 0;
    backend.retry_on_cpu(|| {
        attempts += 1;
        if attempts > 1 {
            *field = start.clone();
        }
        fine_tune_once(field, frames, regions_world, config, geometry, backend)
    })
}

fn fine_tune_once(
    field: &mut GaussianField,
    frames: &[&Frame],
    regions_world: &[&[Vec3]],
    config: &UpdateConfig,
    geometry: &GeometryConfig,
    backend: &Backend,
) -> Result<UpdateStats> {
    config.validate()?;
    geometry.validate()?;
    crate::geometry::check_scans(frames).map_err(|e| match e {
        GrasperError::InvalidInput { input, problem } => GrasperError::InvalidInput {
            input: format!("update {input}"),
            problem,
        },
        e => e,
    })?;
    let started = Instant::now();
    let views = frames
        .iter()
        .map(|f| TrainView::new(f, config.train_downsample, geometry.max_depth_m))
        .collect::<Result<Vec<_>>>()?;
    let masks: Vec<Option<Vec<bool>>> = views
        .iter()
        .map(|v| {
            (config.loss_region == LossRegion::Affected && !regions_world.is_empty())
                .then(|| region_mask(&v.camera, regions_world, config.region_margin_px))
        })
        .collect();
    // What each view renders: the pixels whose predictions the masked loss's gradient reads
    // (the rest of the image is neither composited nor differentiated; the gradient is the
    // same bit for bit, see `Rasterizer::forward_masked`).
    let reads: Vec<Option<Vec<bool>>> = views
        .iter()
        .zip(&masks)
        .map(|(v, m)| {
            m.as_ref().map(|m| {
                crate::geometry::grow_mask(
                    m,
                    v.camera.width as usize,
                    v.camera.height as usize,
                    crate::geometry::view_loss_reach_px(),
                )
            })
        })
        .collect();
    let mut monitor = config
        .convergence
        .monitor_for(config.iterations)
        .labelled("update");
    let densify = config.densify();
    // The Gaussians the masked loss's gradient can reach: those whose screen box holds a
    // pixel it reads, in some view. The fine-tune trains them alone, in their order; every other
    // Gaussian has a zero gradient throughout, so Adam leaves it as it is, and so does
    // refinement when it only clones and splits. The result is the whole field's training bit
    // for bit, at a cost that follows the moved object's footprint.
    let part_rows: Option<Vec<usize>> = if config.trained_gaussians == TrainedGaussians::Reached
        && !views.is_empty()
        && reads.iter().all(Option::is_some)
        && densify.only_densifies(monitor.max_iterations())
    {
        let raster = backend.cpu_config().copied().unwrap_or_default();
        let mut reached = vec![false; field.len()];
        for (view, read) in views.iter().zip(reads.iter().flatten()) {
            let hit = splat::raster::reaches_active_pixels(field, &view.camera, read, &raster)?;
            for (r, h) in reached.iter_mut().zip(hit) {
                *r |= h;
            }
        }
        Some((0..field.len()).filter(|&i| reached[i]).collect::<Vec<_>>())
            .filter(|rows| !rows.is_empty())
    } else {
        None
    };
    let mut layout = part_rows
        .as_ref()
        .map(|rows| PartLayout::new(field.len(), rows));
    let fixed_bytes = if part_rows.is_some() {
        field_bytes(field)
    } else {
        0
    };
    let trained = part_rows.as_ref().map_or(field.len(), Vec::len);
    let mut part = part_rows.as_ref().map(|rows| field.select(rows));
    let whole: &mut GaussianField = field;
    let field: &mut GaussianField = match part.as_mut() {
        Some(p) => p,
        None => &mut *whole,
    };
    let mut adam_cfg = AdamConfig::official(config.schedule_iterations.max(1));
    adam_cfg.groups.retain(|g| g.param != Param::Latent);
    for g in &mut adam_cfg.groups {
        g.lr.lr_init *= config.lr_scale;
        g.lr.lr_final *= config.lr_scale;
    }
    let channels = crate::geometry::GEOMETRY_CHANNELS;
    let mut trainer = Trainer::new(backend, field, adam_cfg, densify)?;
    let view_bytes: usize = views
        .iter()
        .map(|v| 4 * (v.rgb.len() + v.depth_m.len() + v.normal_world.len()) + v.normal_valid.len())
        .sum();
    let cw = geometry.colour_weight;
    let mut peak = 0usize;
    let mut final_loss = 0.0f32;
    for step in 0..monitor.max_iterations() {
        let vi = (step as usize * 3) % views.len();
        let view = &views[vi];
        let (out, state) =
            trainer.forward_masked(field, &view.camera, channels, reads[vi].as_deref())?;
        let ViewLoss { loss, pred, grad } =
            view_loss(&out, view, geometry, masks[vi].as_deref(), ("update", step))?;
        let n = field.len();
        let all = field_bytes(field);
        let optimised = all - 4 * field.latents.len();
        // Field + gradient (+ radii) + Adam (m, v, accumulator over the optimised arrays) +
        // densifier (3 per Gaussian) + targets + render output and its gradient.
        let mask_bytes: usize = masks.iter().chain(&reads).flatten().map(Vec::len).sum();
        let bytes = 2 * all
            + fixed_bytes
            + mask_bytes
            + 4 * n
            + 3 * optimised
            + 12 * n
            + view_bytes
            + 2 * 4 * (out.rgb.len() + out.depth.len() + out.normal.len() + out.alpha.len());
        peak = peak.max(bytes);
        let stepped = trainer.step(field, &state, &grad, &view.camera, ("update", step))?;
        if stepped {
            monitor.field_changed();
            if let (Some(layout), Some(relayout)) = (layout.as_mut(), trainer.last_relayout()) {
                layout.follow(relayout);
            }
        }
        // The rule watches the loss where the fine-tune trains: with an affected-region mask,
        // the per-pixel colour L1 and depth L1 terms over the mask (the whole-image loss
        // barely moves when only the object's region changes).
        let watched = match &masks[vi] {
            Some(mask) => region_loss(
                &pred,
                &view.rgb,
                &out.depth,
                &view.depth_m,
                mask,
                cw,
                geometry.depth_weight,
            ),
            None => loss,
        };
        final_loss = watched;
        if crate::geometry::stop_after(&mut monitor, watched, "update")? {
            break;
        }
    }
    let residency = trainer.residency();
    trainer.finish(field)?;
    if let (Some(layout), Some(trained)) = (layout, part) {
        // The untouched Gaussians and the trained ones, in the whole training's order.
        let n = whole.len();
        whole.append(&trained)?;
        *whole = whole.select(&layout.order(n));
    }
    let field = whole;
    Ok(UpdateStats {
        seconds: started.elapsed().as_secs_f64(),
        fine_tune_seconds: started.elapsed().as_secs_f64(),
        moved: 0,
        iterations: monitor.iterations(),
        fit: monitor.record(),
        views: views.len(),
        gaussians: field.len(),
        trained,
        final_loss,
        peak_memory_bytes: peak,
        residency,
    })
}

/// Where each Gaussian of the whole field is while part of it trains alone: a row of the
/// untouched field, or a row of the trained part. Follows the part's refinements as the whole
/// field's own training would lay it out (kept Gaussians in their order, then the new ones).
struct PartLayout {
    rows: Vec<PartRow>,
}

#[derive(Clone, Copy)]
enum PartRow {
    Untouched(usize),
    Trained(usize),
}

impl PartLayout {
    /// The whole field of `n` Gaussians, the part being its rows `part` (ascending).
    fn new(n: usize, part: &[usize]) -> Self {
        let mut position = vec![None; n];
        for (k, &i) in part.iter().enumerate() {
            position[i] = Some(k);
        }
        Self {
            rows: (0..n)
                .map(|i| position[i].map_or(PartRow::Untouched(i), PartRow::Trained))
                .collect(),
        }
    }

    /// A refinement of the part: its kept rows move to their new places, split ones go, and
    /// the new Gaussians follow everything else.
    fn follow(&mut self, relayout: &splat::optim::Relayout) {
        let old_len = relayout.rows.iter().copied().max().map_or(0, |m| m + 1);
        let mut new_of_old = vec![None; old_len];
        for (r, &old) in relayout.rows[..relayout.kept].iter().enumerate() {
            new_of_old[old] = Some(r);
        }
        let mut rows: Vec<PartRow> = self
            .rows
            .iter()
            .filter_map(|row| match *row {
                PartRow::Untouched(i) => Some(PartRow::Untouched(i)),
                PartRow::Trained(j) => new_of_old.get(j).copied().flatten().map(PartRow::Trained),
            })
            .collect();
        rows.extend((relayout.kept..relayout.rows.len()).map(PartRow::Trained));
        self.rows = rows;
    }

    /// Indices into the untouched field with the trained part appended after its `n` rows.
    fn order(&self, n: usize) -> Vec<usize> {
        self.rows
            .iter()
            .map(|row| match *row {
                PartRow::Untouched(i) => i,
                PartRow::Trained(j) => n + j,
            })
            .collect()
    }
}

/// The mean of `cw * 0.8 |colour error|` (over channels) plus `dw |depth error|` (valid target
/// depth) over the pixels of `mask`; 0 for an empty mask.
fn region_loss(
    pred: &[f32],
    rgb: &[f32],
    depth: &[f32],
    target_depth: &[f32],
    mask: &[bool],
    cw: f32,
    dw: f32,
) -> f32 {
    let (mut sum, mut count) = (0.0f64, 0usize);
    for (p, inside) in mask.iter().enumerate() {
        if !inside {
            continue;
        }
        let colour: f32 = (0..3)
            .map(|c| (pred[3 * p + c] - rgb[3 * p + c]).abs())
            .sum::<f32>()
            / 3.0;
        let mut l = cw * 0.8 * colour;
        if target_depth[p] > 0.0 {
            l += dw * (depth[p] - target_depth[p]).abs();
        }
        sum += f64::from(l);
        count += 1;
    }
    if count == 0 {
        0.0
    } else {
        (sum / count as f64) as f32
    }
}

/// The whole update of a feature field: hull of `object_points_world`, selection, move by
/// [`held_object_motion`], fine-tuning on `update_frames`. The decoder and variant are kept.
#[allow(clippy::too_many_arguments)] // the update's inputs, each from a different place
pub fn update_field(
    field: &FeatureField,
    object_points_world: &[Vec3],
    world_from_ee_before: Mat4,
    world_from_ee_after: Mat4,
    update_frames: &[&Frame],
    config: &UpdateConfig,
    geometry: &GeometryConfig,
    backend: &Backend,
) -> Result<(FeatureField, UpdateStats)> {
    let started = Instant::now();
    let hull = object_hull(object_points_world, config)?;
    let mut updated = field.clone();
    let selected = select_in_hull(&updated.field, &hull);
    move_gaussians(
        &mut updated.field,
        &selected,
        held_object_motion(world_from_ee_before, world_from_ee_after),
    )?;
    // The affected regions: the object's points at the start and at the target pose.
    let motion = held_object_motion(world_from_ee_before, world_from_ee_after);
    let after: Vec<Vec3> = object_points_world
        .iter()
        .map(|p| motion.transform_point3(*p))
        .collect();
    let mut stats = fine_tune(
        &mut updated.field,
        update_frames,
        &[object_points_world, &after],
        config,
        geometry,
        backend,
    )?;
    stats.moved = selected.len();
    stats.seconds = started.elapsed().as_secs_f64();
    // The copy of the incoming field is part of the update's state.
    stats.peak_memory_bytes = stats.peak_memory_bytes.max(2 * field_bytes(&field.field));
    Ok((updated, stats))
}

/// Composited colour `[P, 3]` and expected depth `[P]` of `field` at `camera`.
pub fn render_rgb_depth(
    field: &GaussianField,
    camera: &Camera,
    background_rgb: [f32; 3],
    backend: &Backend,
) -> Result<(Vec<f32>, Vec<f32>)> {
    let (out, _) = backend.forward(
        field,
        camera,
        ChannelSet::of(&[Channel::Rgb, Channel::Depth]),
    )?;
    let rgb = composite(&out, background_rgb);
    Ok((rgb, out.depth))
}

/// Agreement of `field` with `reference` on the cameras of `frames` at their resolution
/// divided by `downsample`: mean PSNR (dB) of the composited colours (reference clamped to
/// [0, 1] as the signal) and mean absolute difference (m) of the expected depths over the
/// pixels where the reference is opaque (alpha >= 0.5 is approximated by reference depth >
/// 5 cm). Returns `(psnr_db, depth_error_m)`.
pub fn render_agreement(
    field: &GaussianField,
    reference: &GaussianField,
    frames: &[&Frame],
    downsample: u32,
    background_rgb: [f32; 3],
    backend: &Backend,
) -> Result<(f64, f64)> {
    if frames.is_empty() {
        return Err(GrasperError::InvalidInput {
            input: "agreement frames".into(),
            problem: "no frame".into(),
        });
    }
    let mut psnr = 0.0;
    let (mut depth_sum, mut depth_n) = (0.0f64, 0usize);
    for f in frames {
        let cam = camera_downsampled(&f.camera, downsample);
        let (a_rgb, a_d) = render_rgb_depth(field, &cam, background_rgb, backend)?;
        let (b_rgb, b_d) = render_rgb_depth(reference, &cam, background_rgb, backend)?;
        let mse = a_rgb
            .iter()
            .zip(&b_rgb)
            .map(|(a, b)| f64::from(a.clamp(0.0, 1.0) - b.clamp(0.0, 1.0)).powi(2))
            .sum::<f64>()
            / a_rgb.len().max(1) as f64;
        psnr += -10.0 * mse.max(1e-12).log10();
        for (a, b) in a_d.iter().zip(&b_d) {
            if *b > 0.05 {
                depth_sum += f64::from((a - b).abs());
                depth_n += 1;
            }
        }
    }
    Ok((
        psnr / frames.len() as f64,
        depth_sum / depth_n.max(1) as f64,
    ))
}

/// Mean PSNR (dB) and mean absolute depth error (m, over pixels with ground truth) of `field`
/// against the frames' own ground truth (colour and `gt_depth_m`), at the frames' resolution
/// divided by `downsample` (ground truth sampled at each block's centre pixel for depth,
/// box-filtered for colour).
pub fn ground_truth_agreement(
    field: &GaussianField,
    frames: &[&Frame],
    downsample: u32,
    background_rgb: [f32; 3],
    backend: &Backend,
) -> Result<(f64, f64)> {
    if frames.is_empty() {
        return Err(GrasperError::InvalidInput {
            input: "agreement frames".into(),
            problem: "no frame".into(),
        });
    }
    let d = downsample.max(1) as usize;
    let mut psnr = 0.0;
    let (mut depth_sum, mut depth_n) = (0.0f64, 0usize);
    for f in frames {
        let view = TrainView::new(f, downsample, f32::INFINITY)?;
        let (rgb, depth) = render_rgb_depth(field, &view.camera, background_rgb, backend)?;
        let mse = rgb
            .iter()
            .zip(&view.rgb)
            .map(|(a, b)| f64::from(a.clamp(0.0, 1.0) - b).powi(2))
            .sum::<f64>()
            / rgb.len().max(1) as f64;
        psnr += -10.0 * mse.max(1e-12).log10();
        let w = f.width() as usize;
        let tw = view.camera.width as usize;
        for (p, pred) in depth.iter().enumerate() {
            let (u, v) = (p % tw, p / tw);
            let gt = f.gt_depth_m[(v * d + d / 2) * w + u * d + d / 2];
            if gt > 0.05 {
                depth_sum += f64::from((pred - gt).abs());
                depth_n += 1;
            }
        }
    }
    Ok((
        psnr / frames.len() as f64,
        depth_sum / depth_n.max(1) as f64,
    ))
}

/// Mean IoU of the `text` query's mask (relevance >= the engine's threshold) with the
/// ground-truth mask of instance `target` over the `frames` where the target covers at least
/// one pixel at the resolution divided by `downsample` (ground-truth instance ids sampled at
/// each block's centre). `None` when the target is visible in no frame.
pub fn moved_object_iou(
    engine: &QueryEngine<'_>,
    text: &str,
    target: u16,
    frames: &[&Frame],
    downsample: u32,
) -> Result<Option<f64>> {
    let q = engine.encode(text)?;
    let d = downsample.max(1) as usize;
    let thr = engine.config.threshold;
    let mut ious = Vec::new();
    for f in frames {
        let cam = camera_downsampled(&f.camera, downsample);
        let w = f.width() as usize;
        let tw = cam.width as usize;
        let gt: Vec<u16> = (0..cam.width as usize * cam.height as usize)
            .map(|p| f.instance[((p / tw) * d + d / 2) * w + (p % tw) * d + d / 2])
            .collect();
        if !gt.contains(&target) {
            continue;
        }
        let cache = engine.view_cache(&cam)?;
        let map = engine.relevance_map(&cache, &q)?;
        ious.push(f64::from(crate::eval::mask_iou(
            &map.mask(thr),
            &gt,
            target,
        )));
    }
    Ok((!ious.is_empty()).then(|| ious.iter().sum::<f64>() / ious.len() as f64))
}

/// The world points of the pixels of `frames` showing instance `target`, back-projected with
/// the ground-truth depth, every `stride`-th pixel in each direction (a ground-truth stand-in
/// for the query's object points, for tests and diagnostics).
pub fn ground_truth_object_points(frames: &[&Frame], target: u16, stride: u32) -> Vec<Vec3> {
    let s = stride.max(1) as usize;
    let mut pts = Vec::new();
    for f in frames {
        let i = f.camera.intrinsics;
        let (w, h) = (f.width() as usize, f.height() as usize);
        for v in (0..h).step_by(s) {
            for u in (0..w).step_by(s) {
                let p = v * w + u;
                let z = f.gt_depth_m[p];
                if f.instance[p] == target && z > 0.0 {
                    let c = Vec4::new(
                        (u as f32 + 0.5 - i.cx) / i.fx * z,
                        (v as f32 + 0.5 - i.cy) / i.fy * z,
                        z,
                        1.0,
                    );
                    pts.push((f.camera.world_from_camera * c).truncate());
                }
            }
        }
    }
    pts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_interpolates_like_numpy() {
        let v = [0.0, 1.0, 2.0, 3.0, 4.0];
        assert_eq!(percentile(&v, 0.0), 0.0);
        assert_eq!(percentile(&v, 80.0), 3.2);
        assert_eq!(percentile(&v, 100.0), 4.0);
    }

    #[test]
    fn hull_clip_drops_a_far_outlier_and_margin_grows_it() {
        let mut pts: Vec<Vec3> = (0..1000)
            .map(|k| {
                let (a, b, c) = (k % 10, (k / 10) % 10, k / 100);
                Vec3::new(a as f32, b as f32, c as f32) * 0.01
            })
            .collect();
        pts.push(Vec3::new(1.0, 0.0, 0.0));
        let cfg = UpdateConfig::default();
        let hull = object_hull(&pts, &cfg).unwrap();
        assert_eq!(hull.kept_points, 1000);
        assert!(hull.contains(Vec3::splat(0.045)));
        assert!(hull.contains(Vec3::new(0.099, 0.045, 0.045)));
        assert!(!hull.contains(Vec3::new(0.2, 0.045, 0.045)));
        assert!(!hull.contains(Vec3::new(1.0, 0.0, 0.0)));
        assert!(object_hull(&pts[..3], &cfg).is_err());
        let flat: Vec<Vec3> = (0..10).map(|k| Vec3::new(k as f32, 0.0, 0.0)).collect();
        assert!(object_hull(&flat, &cfg).is_err());
    }

    #[test]
    fn region_mask_covers_the_projected_square_and_its_margin() {
        let cam = Camera {
            width: 40,
            height: 30,
            fx: 20.0,
            fy: 20.0,
            cx: 20.0,
            cy: 15.0,
            camera_from_world: Mat4::IDENTITY,
        };
        // A square 10 px wide centred on the image, 1 m in front.
        let sq: Vec<Vec3> = [
            (-0.25, -0.25),
            (0.25, -0.25),
            (0.25, 0.25),
            (-0.25, 0.25),
            (0.0, 0.0),
        ]
        .iter()
        .map(|(x, y)| Vec3::new(*x, *y, 1.0))
        .collect();
        let m = region_mask(&cam, &[&sq], 0.0);
        assert_eq!(m.iter().filter(|b| **b).count(), 100);
        assert!(m[15 * 40 + 20] && !m[15 * 40 + 26] && !m[0]);
        let grown = region_mask(&cam, &[&sq], 2.0);
        assert!(grown[15 * 40 + 26] && !grown[15 * 40 + 28]);
        let behind: Vec<Vec3> = sq.iter().map(|p| -*p).collect();
        assert!(!region_mask(&cam, &[&behind], 0.0).iter().any(|b| *b));
    }

    #[test]
    fn bad_config_and_transform_are_refused() {
        let cfg = UpdateConfig {
            upper_percentile: 0.0,
            ..UpdateConfig::default()
        };
        assert!(cfg.validate().is_err());
        let mut f = GaussianField::new(2, 0, 0).unwrap();
        assert!(move_gaussians(&mut f, &[2], Mat4::IDENTITY).is_err());
        assert!(move_gaussians(&mut f, &[0], Mat4::from_scale(Vec3::splat(2.0))).is_err());
        assert!(move_gaussians(&mut f, &[0], Mat4::IDENTITY).is_ok());
    }
}
