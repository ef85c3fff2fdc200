//! The AnyGrasp stand-in: GPD-like candidate sampling on the object cloud, collision and fit
//! checks against the scene cloud, a score that never reads surface normals, grasp NMS.
//!
//! Steps ([`propose`]):
//! 1. Validate inputs; keep the object points inside the object box (inflated by
//!    `box_margin_m`); voxel-downsample object and scene clouds.
//! 2. Draw, on one seeded ChaCha stream, `num_samples` surface points; per point
//!    `approaches_per_sample` approach directions over the hemisphere (tilt from straight down
//!    |N(0, `tilt_sigma_rad`)|, at most `max_tilt_rad`, azimuth uniform), per approach
//!    `rotations_per_approach` closing directions evenly spaced over a half turn from a random
//!    phase, and per rotation each of `centre_offsets_m` (grasp centre that far past the
//!    surface point along the approach) with a lateral jitter along the pad height axis,
//!    uniform in +-`lateral_jitter_m`. All random numbers are drawn before any evaluation, so
//!    the parallel evaluation (rayon, order-preserving) gives the same bytes for any thread count.
//! 3. Per candidate: object points in the pad slab give the extent along the closing axis;
//!    the centre moves to the middle of that extent (as GPD keeps the middle of the free
//!    finger placements) and, along the approach, to the middle of the held part with the
//!    fingertips kept in place (so the row's depth is the tip's distance past the centre and
//!    the closing line runs through the object); the opening is the extent plus
//!    `width_margin_m` per side. A
//!    candidate is rejected when the opening exceeds the stroke, fewer than
//!    `min_points_between` object points lie between the pads, or more than
//!    `max_collision_points` points lie inside a finger or the palm (object points near the
//!    pads, and the scene cloud, which must contain the object as Gaussian centres do).
//! 4. Score in [0, 1] without normals: support (the pads' contact patches: the fraction of
//!    the cells of a `support_grid` x `support_grid` grid on both pad faces where the object's
//!    outermost point lies within `flush_tolerance_m` of the pad's first contact, so the
//!    closed pad touches there; read from point positions only), centring (the object
//!    centroid's distance d from the closing line, `exp(-(d / centring_scale_m)^2)`), clearance
//!    (smallest distance of any scene point outside the closing region to the fingers, saturating at
//!    `clearance_full_m`) and approach preference (cosine of the approach with straight down,
//!    floored at 0), weighted by `weights`.
//! 5. Grasp NMS (GraspNet: 3 cm and 30 degrees; the 2-finger half-turn symmetry counts as the
//!    same orientation), top `top_k` by score.

use std::f32::consts::{FRAC_PI_2, PI};

use glam::{Mat3, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::Grasp;
use crate::cloud::{Aabb, PointCloud, PointIndex, voxel_downsample};
use crate::gripper::GripperGeometry;

/// Weights of the score terms (unitless, normalised by their sum).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScoreWeights {
    /// Pad contact patches (default 0.35).
    pub support: f32,
    /// Closing line near the object centroid (default 0.25).
    pub centring: f32,
    /// Clearance of the gripper volumes (default 0.15).
    pub clearance: f32,
    /// Top-down approach preference (default 0.25).
    pub approach: f32,
}

impl Default for ScoreWeights {
    fn default() -> Self {
        Self {
            support: 0.35,
            centring: 0.25,
            clearance: 0.15,
            approach: 0.25,
        }
    }
}

/// Configuration of the proposal generator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ProposalConfig {
    /// Gripper geometry (default: Robotiq 2F-85).
    pub gripper: GripperGeometry,
    /// Voxel edge for the object cloud (m; default 0.004).
    pub object_voxel_m: f32,
    /// Voxel edge for the scene cloud (m; default 0.005: finer than the 8 mm fingers, so a
    /// surface cannot slip between two voxel representatives).
    pub scene_voxel_m: f32,
    /// Margin added around the object box on every side (m; default 0.01).
    pub box_margin_m: f32,
    /// Object points needed after the box crop and voxelisation (default 20).
    pub min_object_points: usize,
    /// Sampled surface points (default 48).
    pub num_samples: usize,
    /// Approach directions per surface point (default 3).
    pub approaches_per_sample: usize,
    /// Rotations about the approach per direction, over a half turn (default 8).
    pub rotations_per_approach: usize,
    /// Grasp-centre offsets past the surface point along the approach (m; default [0.01, 0.02]).
    pub centre_offsets_m: Vec<f32>,
    /// Lateral jitter of the centre along the pad height axis, uniform +- (m; default 0.004).
    pub lateral_jitter_m: f32,
    /// Tilt spread of approaches from straight down (rad; default 0.6).
    pub tilt_sigma_rad: f32,
    /// Largest tilt from straight down (rad; default pi/2, the hemisphere).
    pub max_tilt_rad: f32,
    /// Fingertips past the sampled centre along the approach (m; default 0.02). After
    /// recentring on the held part, each grasp's `depth_m` is the tip's distance past its own
    /// centre, between 0 and the pad length.
    pub depth_m: f32,
    /// Clearance added on each side of the object's extent to get the opening (m; default 0.005).
    pub width_margin_m: f32,
    /// Object points needed between the pads (default 10, GraspNet's empty-grasp threshold).
    pub min_points_between: usize,
    /// Scene or object points tolerated inside the gripper volumes (default 2, for floaters).
    pub max_collision_points: usize,
    /// Cells per side of the pad-face support grid (default 4).
    pub support_grid: usize,
    /// Depth within which the object's surface counts as flush with a closed pad
    /// (m; default 0.003).
    pub flush_tolerance_m: f32,
    /// Centring length scale (m; default 0.03).
    pub centring_scale_m: f32,
    /// Clearance at which the clearance term saturates (m; default 0.01).
    pub clearance_full_m: f32,
    /// Score weights.
    pub weights: ScoreWeights,
    /// NMS translation threshold (m; default 0.03, GraspNet).
    pub nms_distance_m: f32,
    /// NMS rotation threshold (rad; default 30 degrees, GraspNet).
    pub nms_angle_rad: f32,
    /// Proposals returned (default 50).
    pub top_k: usize,
}

impl Default for ProposalConfig {
    fn default() -> Self {
        Self {
            gripper: GripperGeometry::ROBOTIQ_2F85,
            object_voxel_m: 0.004,
            scene_voxel_m: 0.005,
            box_margin_m: 0.01,
            min_object_points: 20,
            num_samples: 48,
            approaches_per_sample: 3,
            rotations_per_approach: 8,
            centre_offsets_m: vec![-0.01, 0.005, 0.02],
            lateral_jitter_m: 0.004,
            tilt_sigma_rad: 0.6,
            max_tilt_rad: FRAC_PI_2,
            depth_m: 0.02,
            width_margin_m: 0.005,
            min_points_between: 10,
            max_collision_points: 2,
            support_grid: 4,
            flush_tolerance_m: 0.003,
            centring_scale_m: 0.03,
            clearance_full_m: 0.01,
            weights: ScoreWeights::default(),
            nms_distance_m: 0.03,
            nms_angle_rad: 30f32.to_radians(),
            top_k: 50,
        }
    }
}

/// Counts of what happened to the candidates.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ProposalStats {
    /// Object points after the box crop and voxelisation.
    pub object_points: usize,
    /// Scene points after voxelisation.
    pub scene_points: usize,
    /// Candidates evaluated.
    pub candidates: usize,
    /// Rejected: opening over the stroke.
    pub too_wide: usize,
    /// Rejected: too few object points between the pads.
    pub too_few_points: usize,
    /// Rejected: gripper volumes hit the scene or the object.
    pub collision: usize,
    /// Candidates that passed every check.
    pub valid: usize,
    /// Proposals left after NMS (before top-K).
    pub after_nms: usize,
}

/// The generator's output: proposals sorted by descending score.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Proposals {
    /// At most `top_k` grasps, best first.
    pub grasps: Vec<Grasp>,
    /// Candidate bookkeeping.
    pub stats: ProposalStats,
}

/// Why no proposal came out.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum ProposalError {
    /// The object cloud has no point.
    #[error("object cloud is empty: no proposal")]
    EmptyObjectCloud,
    /// The object cloud is too small to grasp from.
    #[error(
        "object cloud has {got} points after the box crop and voxelisation, need {need}: no proposal"
    )]
    TooFewObjectPoints {
        /// Points left.
        got: usize,
        /// Points needed (`min_object_points`).
        need: usize,
    },
    /// A point is NaN or infinite.
    #[error("{cloud} cloud point {index} is not finite")]
    NonFinitePoint {
        /// `"object"` or `"scene"`.
        cloud: &'static str,
        /// Index of the point.
        index: usize,
    },
    /// The object box has min > max or a non-finite corner.
    #[error("object box {min:?}..{max:?} is invalid")]
    InvalidBox {
        /// Smallest corner.
        min: Vec3,
        /// Largest corner.
        max: Vec3,
    },
    /// A configuration value is out of range.
    #[error("proposal config: {0}")]
    InvalidConfig(String),
    /// Every candidate was rejected.
    #[error("all {} candidates rejected (too wide {}, too few points {}, collision {}): no proposal", .0.candidates, .0.too_wide, .0.too_few_points, .0.collision)]
    NoValidCandidate(ProposalStats),
}

impl ProposalConfig {
    /// Checks ranges; `Err` names the field.
    pub fn validate(&self) -> Result<(), ProposalError> {
        let bad = |m: &str| Err(ProposalError::InvalidConfig(m.to_string()));
        if self.num_samples == 0
            || self.approaches_per_sample == 0
            || self.rotations_per_approach == 0
        {
            return bad(
                "num_samples, approaches_per_sample and rotations_per_approach must be >= 1",
            );
        }
        if self.centre_offsets_m.is_empty() || self.centre_offsets_m.iter().any(|v| !v.is_finite())
        {
            return bad("centre_offsets_m must hold at least one finite value");
        }
        if self.support_grid == 0 || self.top_k == 0 {
            return bad("support_grid and top_k must be >= 1");
        }
        let positive = [
            ("gripper.max_width_m", self.gripper.max_width_m),
            ("gripper.pad_height_m", self.gripper.pad_height_m),
            ("gripper.pad_length_m", self.gripper.pad_length_m),
            ("centring_scale_m", self.centring_scale_m),
            ("clearance_full_m", self.clearance_full_m),
        ];
        for (name, v) in positive {
            if !(v > 0.0 && v.is_finite()) {
                return bad(&format!("{name} must be positive and finite (is {v})"));
            }
        }
        let non_negative = [
            ("object_voxel_m", self.object_voxel_m),
            ("scene_voxel_m", self.scene_voxel_m),
            ("box_margin_m", self.box_margin_m),
            ("lateral_jitter_m", self.lateral_jitter_m),
            ("tilt_sigma_rad", self.tilt_sigma_rad),
            ("max_tilt_rad", self.max_tilt_rad),
            ("width_margin_m", self.width_margin_m),
            ("flush_tolerance_m", self.flush_tolerance_m),
            ("nms_distance_m", self.nms_distance_m),
            ("nms_angle_rad", self.nms_angle_rad),
            ("depth_m", self.depth_m),
        ];
        for (name, v) in non_negative {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(&format!("{name} must be >= 0 and finite (is {v})"));
            }
        }
        let w = self.weights;
        let ws = [w.support, w.centring, w.clearance, w.approach];
        if ws.iter().any(|v| !(*v >= 0.0 && v.is_finite())) || ws.iter().sum::<f32>() <= 0.0 {
            return bad("weights must be >= 0 with a positive sum");
        }
        Ok(())
    }
}

/// One sampled candidate before evaluation.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    rotation: Mat3,
    centre: Vec3,
}

/// Outcome of evaluating one candidate.
#[derive(Clone, Copy, Debug)]
enum Evaluated {
    Valid(Grasp),
    TooWide,
    TooFewPoints,
    Collision,
}

/// A unit vector perpendicular to `a`.
fn any_perpendicular(a: Vec3) -> Vec3 {
    let helper = if a.x.abs() < 0.9 { Vec3::X } else { Vec3::Y };
    a.cross(helper).normalize()
}

fn standard_normal(rng: &mut ChaCha8Rng) -> f32 {
    // Box-Muller; u1 in (0, 1] keeps the log finite.
    let u1: f32 = 1.0 - rng.random::<f32>();
    let u2: f32 = rng.random::<f32>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

fn sample_candidates(points: &[Vec3], config: &ProposalConfig, seed: u64) -> Vec<Candidate> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(
        config.num_samples
            * config.approaches_per_sample
            * config.rotations_per_approach
            * config.centre_offsets_m.len(),
    );
    for _ in 0..config.num_samples {
        let p = points[rng.random_range(0..points.len())];
        for _ in 0..config.approaches_per_sample {
            // Half-normal tilt truncated at `max_tilt_rad` (rejection, then a clamp after 16
            // tries so a tiny `max_tilt_rad` cannot stall the stream).
            let mut tilt = config.max_tilt_rad;
            for _ in 0..16 {
                let t = (standard_normal(&mut rng) * config.tilt_sigma_rad).abs();
                if t <= config.max_tilt_rad {
                    tilt = t;
                    break;
                }
            }
            let azimuth = rng.random::<f32>() * 2.0 * PI;
            let approach = Vec3::new(
                tilt.sin() * azimuth.cos(),
                tilt.sin() * azimuth.sin(),
                -tilt.cos(),
            );
            let u = any_perpendicular(approach);
            let v = approach.cross(u);
            let phase = rng.random::<f32>() * PI;
            for k in 0..config.rotations_per_approach {
                let phi = phase + PI * k as f32 / config.rotations_per_approach as f32;
                let closing = u * phi.cos() + v * phi.sin();
                let height_axis = approach.cross(closing);
                let rotation = Mat3::from_cols(approach, closing, height_axis);
                for offset in &config.centre_offsets_m {
                    let jitter = (rng.random::<f32>() * 2.0 - 1.0) * config.lateral_jitter_m;
                    out.push(Candidate {
                        rotation,
                        centre: p + approach * *offset + height_axis * jitter,
                    });
                }
            }
        }
    }
    out
}

/// Read-only data shared by the candidate evaluations.
struct Context<'a> {
    config: &'a ProposalConfig,
    object: &'a [Vec3],
    object_index: PointIndex,
    object_centroid: Vec3,
    scene: &'a [Vec3],
    scene_index: PointIndex,
    slab_radius_m: f32,
}

fn evaluate(ctx: &Context<'_>, cand: &Candidate, object_id: i32) -> Evaluated {
    let cfg = ctx.config;
    let g = &cfg.gripper;
    let rot_t = cand.rotation.transpose();
    let slab_x = (cfg.depth_m - g.pad_length_m, cfg.depth_m);
    let half_h = 0.5 * g.pad_height_m;
    let reach_y = 0.5 * g.max_width_m + g.finger_thickness_m;

    // Object points near the pad slab, in the candidate frame.
    let near: Vec<Vec3> = ctx
        .object_index
        .within_unsorted(cand.centre, ctx.slab_radius_m)
        .map(|i| rot_t * (ctx.object[i] - cand.centre))
        .collect();
    let in_slab = |q: &Vec3| {
        q.x >= slab_x.0 && q.x <= slab_x.1 && q.z.abs() <= half_h && q.y.abs() <= reach_y
    };
    let (mut y_min, mut y_max, mut count) = (f32::INFINITY, f32::NEG_INFINITY, 0usize);
    let (mut x_min, mut x_max) = (f32::INFINITY, f32::NEG_INFINITY);
    for q in near.iter().filter(|q| in_slab(q)) {
        y_min = y_min.min(q.y);
        y_max = y_max.max(q.y);
        x_min = x_min.min(q.x);
        x_max = x_max.max(q.x);
        count += 1;
    }
    if count < cfg.min_points_between {
        return Evaluated::TooFewPoints;
    }
    let width = (y_max - y_min) + 2.0 * cfg.width_margin_m;
    if width > g.max_width_m {
        return Evaluated::TooWide;
    }
    // Recentre on the object between the pads: along the closing axis to the middle of the
    // extent, along the approach to the middle of the held part, keeping the fingertips in
    // place (the GraspNet depth becomes the tip's distance past the new centre).
    let mid = 0.5 * (y_min + y_max);
    let x_mid = 0.5 * (x_min + x_max);
    let shift = Vec3::new(x_mid, mid, 0.0);
    let depth = cfg.depth_m - x_mid;
    let centre = cand.centre + cand.rotation * shift;
    let volumes = g.volumes(width, depth);
    let region = g.closing_region(width, depth);

    // Pad contact patches: per cell of a grid on each pad face, the object's outermost point
    // towards that pad; the cell supports the grasp when that point lies within
    // `flush_tolerance_m` of the pad's first contact (the side's extreme), i.e. the closed
    // pad would touch there. The closing region lies inside the slab, so `near` holds it.
    let cells = cfg.support_grid;
    let mut outer_lo = vec![f32::INFINITY; cells * cells];
    let mut outer_hi = vec![f32::NEG_INFINITY; cells * cells];
    for q in near
        .iter()
        .map(|q| *q - shift)
        .filter(|q| region.contains(*q))
    {
        let cx = ((q.x - region.min().x) / g.pad_length_m * cells as f32) as usize;
        let cz = ((q.z + half_h) / g.pad_height_m * cells as f32) as usize;
        let cell = cz.min(cells - 1) * cells + cx.min(cells - 1);
        outer_lo[cell] = outer_lo[cell].min(q.y);
        outer_hi[cell] = outer_hi[cell].max(q.y);
    }

    // Collisions: first the object points near the pads (`near`, already in this frame),
    // then the scene cloud, which contains the object too (as Gaussian centres do), from one
    // sphere query per volume grown by the clearance horizon (early exit). A point is counted
    // for the first volume that contains it; points in the closing region are what the pads
    // grasp, not collisions.
    let mut hits = near
        .iter()
        .map(|q| *q - shift)
        .filter(|q| !region.contains(*q) && volumes.contains(*q))
        .count();
    if hits > cfg.max_collision_points {
        return Evaluated::Collision;
    }
    let boxes = volumes.boxes();
    let mut clearance = f32::INFINITY;
    for (k, b) in boxes.iter().enumerate() {
        // Clearance is measured for the fingers (boxes 0 and 1); the palm is only tested
        // for collisions, so its sphere needs no clearance horizon.
        let horizon = if k < 2 { cfg.clearance_full_m } else { 0.0 };
        let radius = b.half_extents_m.length() + horizon;
        for i in ctx
            .scene_index
            .within_unsorted(cand.rotation * b.centre_grasp + centre, radius)
        {
            let q = rot_t * (ctx.scene[i] - centre);
            if boxes[k].contains(q) {
                if !boxes[..k].iter().any(|o| o.contains(q)) {
                    hits += 1;
                    if hits > cfg.max_collision_points {
                        return Evaluated::Collision;
                    }
                }
            } else if k < 2 && !region.contains(q) {
                clearance = clearance.min(boxes[0].distance(q).min(boxes[1].distance(q)));
            }
        }
    }
    let half_extent = 0.5 * (y_max - y_min);
    let flush_lo = outer_lo
        .iter()
        .filter(|v| **v <= -half_extent + cfg.flush_tolerance_m)
        .count();
    let flush_hi = outer_hi
        .iter()
        .filter(|v| **v >= half_extent - cfg.flush_tolerance_m)
        .count();
    let support = (flush_lo + flush_hi) as f32 / (2 * cells * cells) as f32;
    let to_centroid = ctx.object_centroid - centre;
    let off_line =
        (to_centroid - cand.rotation.y_axis * to_centroid.dot(cand.rotation.y_axis)).length();
    let centring = (-(off_line / cfg.centring_scale_m).powi(2)).exp();
    let clear = (clearance / cfg.clearance_full_m).min(1.0);
    let approach = (-cand.rotation.x_axis.z).max(0.0);
    let w = cfg.weights;
    let score =
        (w.support * support + w.centring * centring + w.clearance * clear + w.approach * approach)
            / (w.support + w.centring + w.clearance + w.approach);
    Evaluated::Valid(Grasp {
        score,
        width_m: width,
        height_m: g.pad_height_m,
        depth_m: depth,
        rotation: cand.rotation,
        translation: centre,
        object_id,
    })
}

/// Radius about a candidate centre that holds its whole pad slab (see `evaluate`).
fn slab_radius(config: &ProposalConfig) -> f32 {
    let g = &config.gripper;
    let x = config
        .depth_m
        .abs()
        .max((config.depth_m - g.pad_length_m).abs());
    let y = 0.5 * g.max_width_m + g.finger_thickness_m;
    Vec3::new(x, y, 0.5 * g.pad_height_m).length() + 1e-4
}

/// Greedy grasp NMS on grasps sorted by descending score: a grasp is dropped when a kept one
/// is within `distance_m` and `angle_rad` of it.
pub fn grasp_nms(sorted: &[Grasp], distance_m: f32, angle_rad: f32) -> Vec<Grasp> {
    let mut kept: Vec<Grasp> = Vec::new();
    for g in sorted {
        let dup = kept.iter().any(|k| {
            k.translation.distance(g.translation) < distance_m
                && k.rotation_distance_rad(g) < angle_rad
        });
        if !dup {
            kept.push(*g);
        }
    }
    kept
}

/// Proposes grasps for one object.
///
/// `object` is the queried object's cloud (only its points are read, never its normals),
/// `scene_points` the scene cloud (Gaussian centres, table included), `object_box` the
/// object's box (world frame), `object_id` is written into every grasp, `seed` drives every
/// random draw. Deterministic for a seed, whatever the rayon thread count.
pub fn propose(
    object: &PointCloud,
    scene_points: &[Vec3],
    object_box: &Aabb,
    object_id: i32,
    config: &ProposalConfig,
    seed: u64,
) -> Result<Proposals, ProposalError> {
    config.validate()?;
    if object.points.is_empty() {
        return Err(ProposalError::EmptyObjectCloud);
    }
    if let Some(index) = object.points.iter().position(|p| !p.is_finite()) {
        return Err(ProposalError::NonFinitePoint {
            cloud: "object",
            index,
        });
    }
    if let Some(index) = scene_points.iter().position(|p| !p.is_finite()) {
        return Err(ProposalError::NonFinitePoint {
            cloud: "scene",
            index,
        });
    }
    if !object_box.is_valid() {
        return Err(ProposalError::InvalidBox {
            min: object_box.min,
            max: object_box.max,
        });
    }
    let crop = object_box.inflated(config.box_margin_m);
    let cropped: Vec<Vec3> = object
        .points
        .iter()
        .copied()
        .filter(|p| crop.contains(*p))
        .collect();
    let object_pts: Vec<Vec3> = voxel_downsample(&cropped, config.object_voxel_m)
        .into_iter()
        .map(|i| cropped[i])
        .collect();
    if object_pts.len() < config.min_object_points.max(1) {
        return Err(ProposalError::TooFewObjectPoints {
            got: object_pts.len(),
            need: config.min_object_points,
        });
    }
    let scene_pts: Vec<Vec3> = voxel_downsample(scene_points, config.scene_voxel_m)
        .into_iter()
        .map(|i| scene_points[i])
        .collect();
    let centroid = object_pts.iter().fold(Vec3::ZERO, |s, p| s + *p) / object_pts.len() as f32;
    let ctx = Context {
        config,
        object: &object_pts,
        object_index: PointIndex::new(&object_pts),
        object_centroid: centroid,
        scene: &scene_pts,
        scene_index: PointIndex::new(&scene_pts),
        slab_radius_m: slab_radius(config),
    };
    let candidates = sample_candidates(&object_pts, config, seed);
    let evaluated: Vec<Evaluated> = candidates
        .par_iter()
        .map(|c| evaluate(&ctx, c, object_id))
        .collect();
    let mut stats = ProposalStats {
        object_points: object_pts.len(),
        scene_points: scene_pts.len(),
        candidates: candidates.len(),
        ..ProposalStats::default()
    };
    let mut valid = Vec::new();
    for e in evaluated {
        match e {
            Evaluated::Valid(g) => valid.push(g),
            Evaluated::TooWide => stats.too_wide += 1,
            Evaluated::TooFewPoints => stats.too_few_points += 1,
            Evaluated::Collision => stats.collision += 1,
        }
    }
    stats.valid = valid.len();
    if valid.is_empty() {
        return Err(ProposalError::NoValidCandidate(stats));
    }
    // Stable sort: equal scores keep the sampling order.
    valid.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept = grasp_nms(&valid, config.nms_distance_m, config.nms_angle_rad);
    stats.after_nms = kept.len();
    kept.truncate(config.top_k);
    Ok(Proposals {
        grasps: kept,
        stats,
    })
}
