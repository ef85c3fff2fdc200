//! Initialisation from posed RGB-D (paper Sec. III-A-1): back-project valid depth of every view
//! into coloured world points, voxel-downsample (to a given voxel edge, or to a target count),
//! set scales from the mean distance to the 3 nearest neighbours (k-d tree).
//!
//! Two shapes ([`InitShape`]): the official isotropic Gaussians with uniformly random rotations,
//! or flat discs oriented by the measured-depth normal of their voxel (short axis = the normal,
//! in-plane scales = the neighbour spacing), so that the rendered normal (the shortest axis) is
//! right at iteration 0 wherever the depth says so. Points whose voxel has no valid normal stay
//! isotropic with a random rotation.

use std::num::NonZero;

use glam::{Mat4, Vec3};
use kiddo::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::SplatError;
use crate::field::GaussianField;
use crate::sh::rgb_to_dc;

/// One posed RGB-D image as plain data. Pixel (u, v) at index `v * width + u`, centre at
/// `(u + 0.5, v + 0.5)`, OpenCV camera axes.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbdView {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Intrinsics `[fx, fy, cx, cy]` (px).
    pub intrinsics: [f32; 4],
    /// Camera-to-world rigid transform.
    pub world_from_camera: Mat4,
    /// `[H * W]` colour bytes.
    pub rgb: Vec<[u8; 3]>,
    /// `[H * W]` depth along camera z (m); 0 or non-finite = invalid.
    pub depth_m: Vec<f32>,
    /// `[H * W]` world-frame unit normal of the measured depth per pixel, zero where unknown;
    /// empty when the view has none (needed only by [`InitShape::Disc`]).
    pub normal_world: Vec<Vec3>,
}

/// Shape of the initial Gaussians.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InitShape {
    /// Isotropic, uniformly random rotation (the official code; default of [`InitConfig`]).
    #[default]
    Isotropic,
    /// A disc: short axis along the voxel's mean measured-depth normal, its scale
    /// `thickness` times the in-plane scale (the neighbour spacing).
    Disc {
        /// Short-axis scale over in-plane scale, in (0, 1).
        thickness: f32,
    },
}

/// Edge of the voxel grid the back-projected points are averaged on.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VoxelSize {
    /// Searched so that the count is at most `target_count` (the official behaviour; default).
    #[default]
    FromTargetCount,
    /// A fixed edge (m); `target_count` still caps the count (the edge grows until it fits).
    Metres(f32),
}

/// Initialisation settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct InitConfig {
    /// Number of Gaussians to aim for; the voxel size is searched so the count is at most this
    /// (default: 300000, the paper's "about 300 k").
    pub target_count: usize,
    /// Depth below this is invalid (m) (default: 0.001, as the official capture script).
    pub min_depth_m: f32,
    /// Depth above this is invalid (m) (default: 1.2, as the official capture script).
    pub max_depth_m: f32,
    /// Initial opacity (default: 0.1).
    pub initial_opacity: f32,
    /// SH degree of the field (default: 3).
    pub sh_degree: u32,
    /// Latent dimension D (default: 32).
    pub latent_dim: usize,
    /// Latents start uniform in `[-latent_init_range, latent_init_range]` (default: 1, official).
    pub latent_init_range: f32,
    /// Seed for rotations and latents (default: 0).
    pub seed: u64,
    /// Shape of the initial Gaussians (default: isotropic, official).
    pub shape: InitShape,
    /// Voxel edge of the downsampling (default: searched from `target_count`, official).
    pub voxel: VoxelSize,
}

impl Default for InitConfig {
    fn default() -> Self {
        Self {
            target_count: 300_000,
            min_depth_m: 0.001,
            max_depth_m: 1.2,
            initial_opacity: 0.1,
            sh_degree: 3,
            latent_dim: 32,
            latent_init_range: 1.0,
            seed: 0,
            shape: InitShape::Isotropic,
            voxel: VoxelSize::FromTargetCount,
        }
    }
}

/// Back-projected points: positions (m), colours in [0, 1] and world normals (zero where the
/// view has none), one entry per valid depth pixel of every view.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Points {
    /// World positions (m).
    pub positions: Vec<Vec3>,
    /// Colours in [0, 1].
    pub colours: Vec<Vec3>,
    /// World unit normals, zero where unknown.
    pub normals: Vec<Vec3>,
}

/// Coloured world points back-projected from every valid depth pixel of every view
/// (positions in m, colours in [0, 1]).
pub fn back_project(
    views: &[RgbdView],
    config: &InitConfig,
) -> Result<(Vec<Vec3>, Vec<Vec3>), SplatError> {
    let p = back_project_points(views, config)?;
    Ok((p.positions, p.colours))
}

/// [`back_project`] with the per-pixel normals of the views.
pub fn back_project_points(views: &[RgbdView], config: &InitConfig) -> Result<Points, SplatError> {
    let mut points = Vec::new();
    let mut colours = Vec::new();
    let mut normals = Vec::new();
    for view in views {
        let n = view.width as usize * view.height as usize;
        if view.rgb.len() != n {
            return Err(SplatError::Shape {
                name: "rgb",
                expected: n,
                actual: view.rgb.len(),
            });
        }
        if view.depth_m.len() != n {
            return Err(SplatError::Shape {
                name: "depth_m",
                expected: n,
                actual: view.depth_m.len(),
            });
        }
        if !view.normal_world.is_empty() && view.normal_world.len() != n {
            return Err(SplatError::Shape {
                name: "normal_world",
                expected: n,
                actual: view.normal_world.len(),
            });
        }
        let [fx, fy, cx, cy] = view.intrinsics;
        for v in 0..view.height {
            for u in 0..view.width {
                let k = (v * view.width + u) as usize;
                let z = view.depth_m[k];
                if !z.is_finite() || z <= config.min_depth_m || z > config.max_depth_m {
                    continue;
                }
                let p_cam = Vec3::new(
                    (u as f32 + 0.5 - cx) / fx * z,
                    (v as f32 + 0.5 - cy) / fy * z,
                    z,
                );
                points.push(view.world_from_camera.transform_point3(p_cam));
                let c = view.rgb[k];
                colours.push(Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32) / 255.0);
                normals.push(view.normal_world.get(k).copied().unwrap_or(Vec3::ZERO));
            }
        }
    }
    Ok(Points {
        positions: points,
        colours,
        normals,
    })
}

/// Averages points and colours per cubic voxel of edge `voxel_m`; output sorted by voxel key.
pub fn voxel_downsample(points: &[Vec3], colours: &[Vec3], voxel_m: f32) -> (Vec<Vec3>, Vec<Vec3>) {
    let p = voxel_average(points, colours, &[], voxel_m);
    (p.positions, p.colours)
}

/// Averages positions, colours and normals per cubic voxel of edge `voxel_m` (output sorted by
/// voxel key). A voxel's normal is the normalised sum of its known normals, zero when none is
/// known or they disagree (sum shorter than half their count: an edge or a thin part).
pub fn voxel_downsample_points(points: &Points, voxel_m: f32) -> Points {
    voxel_average(&points.positions, &points.colours, &points.normals, voxel_m)
}

/// [`voxel_downsample_points`] on the arrays (`normals` empty: none averaged).
fn voxel_average(positions: &[Vec3], colours: &[Vec3], normals: &[Vec3], voxel_m: f32) -> Points {
    let mut keyed: Vec<([i32; 3], u32)> = positions
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let q = (*p / voxel_m).floor();
            ([q.x as i32, q.y as i32, q.z as i32], i as u32)
        })
        .collect();
    keyed.sort_unstable();
    let mut out = Points::default();
    let with_normals = !normals.is_empty();
    let mut start = 0;
    while start < keyed.len() {
        let mut end = start;
        let (mut sp, mut sc, mut sn) = (Vec3::ZERO, Vec3::ZERO, Vec3::ZERO);
        let mut known = 0usize;
        while end < keyed.len() && keyed[end].0 == keyed[start].0 {
            let i = keyed[end].1 as usize;
            sp += positions[i];
            sc += colours[i];
            if with_normals && normals[i] != Vec3::ZERO {
                sn += normals[i];
                known += 1;
            }
            end += 1;
        }
        let n = (end - start) as f32;
        out.positions.push(sp / n);
        out.colours.push(sc / n);
        if with_normals {
            let normal = if known > 0 && sn.length() >= 0.5 * known as f32 {
                sn.normalize()
            } else {
                Vec3::ZERO
            };
            out.normals.push(normal);
        }
        start = end;
    }
    out
}

fn occupied_voxels(points: &[Vec3], voxel_m: f32) -> usize {
    let mut keys: Vec<[i32; 3]> = points
        .iter()
        .map(|p| {
            let q = (*p / voxel_m).floor();
            [q.x as i32, q.y as i32, q.z as i32]
        })
        .collect();
    keys.sort_unstable();
    keys.dedup();
    keys.len()
}

/// The voxel edge (m) that leaves at most `target` occupied voxels, searched on a strided
/// subsample (at most 4x the target) and never below `floor_m`.
fn voxel_for_count(points: &[Vec3], target: usize, floor_m: f32) -> f32 {
    let stride = (points.len() / (4 * target)).max(1);
    let probe: Vec<Vec3> = points.iter().step_by(stride).copied().collect();
    let (lo_p, hi_p) = probe.iter().fold(
        (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    );
    let mut lo = floor_m.max(1e-5);
    let mut hi = (hi_p - lo_p).max_element().max(lo * 2.0).max(1e-4);
    if occupied_voxels(&probe, lo) <= target {
        return lo;
    }
    for _ in 0..24 {
        let mid = (lo * hi).sqrt();
        if occupied_voxels(&probe, mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}

/// The unit quaternion `(w, x, y, z)` turning the local z axis onto `normal`.
fn quat_z_to(normal: Vec3) -> [f32; 4] {
    let q = glam::Quat::from_rotation_arc(Vec3::Z, normal);
    [q.w, q.x, q.y, q.z]
}

/// Builds the initial field from posed RGB-D views.
pub fn from_rgbd(views: &[RgbdView], config: &InitConfig) -> Result<GaussianField, SplatError> {
    if config.target_count == 0 {
        return Err(SplatError::InvalidConfig {
            name: "target_count",
            problem: "must be positive".into(),
        });
    }
    if !(config.initial_opacity > 0.0 && config.initial_opacity < 1.0) {
        return Err(SplatError::InvalidConfig {
            name: "initial_opacity",
            problem: format!("must be in (0, 1), got {}", config.initial_opacity),
        });
    }
    if let InitShape::Disc { thickness } = config.shape
        && !(thickness > 0.0 && thickness < 1.0)
    {
        return Err(SplatError::InvalidConfig {
            name: "shape.thickness",
            problem: format!("must be in (0, 1), got {thickness}"),
        });
    }
    if let VoxelSize::Metres(v) = config.voxel
        && !(v.is_finite() && v > 0.0)
    {
        return Err(SplatError::InvalidConfig {
            name: "voxel",
            problem: format!("edge must be positive, got {v}"),
        });
    }
    let raw = back_project_points(views, config)?;
    if raw.positions.is_empty() {
        return Err(SplatError::InvalidConfig {
            name: "views",
            problem: "no valid depth pixel in any view".into(),
        });
    }
    let points = match config.voxel {
        VoxelSize::FromTargetCount if raw.positions.len() <= config.target_count => raw,
        VoxelSize::FromTargetCount => {
            let edge = voxel_for_count(&raw.positions, config.target_count, 1e-5);
            downsample_to_count(&raw, edge, config.target_count)
        }
        VoxelSize::Metres(edge) => {
            let edge = if occupied_voxels(&raw.positions, edge) > config.target_count {
                voxel_for_count(&raw.positions, config.target_count, edge)
            } else {
                edge
            };
            downsample_to_count(&raw, edge, config.target_count)
        }
    };
    let n = points.positions.len();
    let mut field = GaussianField::new(n, config.sh_degree, config.latent_dim)?;
    let coords: Vec<[f32; 3]> = points.positions.iter().map(|p| p.to_array()).collect();
    let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&coords);
    let k = NonZero::new(4.min(n)).unwrap_or(NonZero::<usize>::MIN);
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let logit = (config.initial_opacity / (1.0 - config.initial_opacity)).ln();
    let coeffs = field.sh_coeffs();
    for (i, coord) in coords.iter().enumerate() {
        let nearest = tree.nearest_n::<SquaredEuclidean>(coord, k);
        let dists: Vec<f32> = nearest
            .iter()
            .filter(|nn| nn.item as usize != i)
            .map(|nn| nn.distance.sqrt())
            .take(3)
            .collect();
        let mean_dist = if dists.is_empty() {
            0.01
        } else {
            (dists.iter().sum::<f32>() / dists.len() as f32).max(1e-7)
        };
        field.means[3 * i..3 * i + 3].copy_from_slice(coord);
        field.log_scales[3 * i..3 * i + 3].fill(mean_dist.ln());
        // Uniform random rotation (Shoemake), drawn for every Gaussian so that the random
        // stream (and the latents after it) does not depend on the shape.
        let (u1, u2, u3): (f32, f32, f32) = (rng.random(), rng.random(), rng.random());
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        let tau = std::f32::consts::TAU;
        let mut q = [
            b * (tau * u3).cos(),
            a * (tau * u2).sin(),
            a * (tau * u2).cos(),
            b * (tau * u3).sin(),
        ];
        if let InitShape::Disc { thickness } = config.shape
            && let Some(normal) = points.normals.get(i).copied()
            && normal != Vec3::ZERO
        {
            q = quat_z_to(normal);
            field.log_scales[3 * i + 2] = (mean_dist * thickness).ln();
        }
        field.rotations[4 * i..4 * i + 4].copy_from_slice(&q);
        field.opacity_logits[i] = logit;
        let c = points.colours[i];
        for ch in 0..3 {
            field.sh[3 * coeffs * i + ch] = rgb_to_dc(c[ch]);
        }
        for d in 0..config.latent_dim {
            field.latents[config.latent_dim * i + d] =
                rng.random_range(-config.latent_init_range..=config.latent_init_range);
        }
    }
    Ok(field)
}

/// Downsamples at `edge`, growing it by 2 % until at most `target` voxels are left.
fn downsample_to_count(raw: &Points, edge: f32, target: usize) -> Points {
    let mut voxel = edge;
    let mut p = voxel_downsample_points(raw, voxel);
    while p.positions.len() > target {
        voxel *= 1.02;
        p = voxel_downsample_points(raw, voxel);
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat_view(depth: f32) -> RgbdView {
        let (w, h) = (40, 30);
        RgbdView {
            width: w,
            height: h,
            intrinsics: [30.0, 30.0, 20.0, 15.0],
            world_from_camera: Mat4::IDENTITY,
            rgb: vec![[255, 0, 128]; (w * h) as usize],
            depth_m: (0..w * h)
                .map(|k| if k % 10 == 0 { 0.0 } else { depth })
                .collect(),
            normal_world: Vec::new(),
        }
    }

    #[test]
    fn back_projects_valid_pixels_and_downsamples_to_target() {
        let views = [flat_view(0.5)];
        let cfg = InitConfig {
            target_count: 200,
            latent_dim: 8,
            sh_degree: 1,
            ..InitConfig::default()
        };
        let (pts, _) = back_project(&views, &cfg).expect("points");
        assert_eq!(pts.len(), 40 * 30 - 120, "invalid pixels are dropped");
        assert!(
            pts.iter().all(|p| (p.z - 0.5).abs() < 1e-6),
            "points lie on the plane z = 0.5"
        );
        let field = from_rgbd(&views, &cfg).expect("init");
        assert!(
            field.len() <= 200 && field.len() > 100,
            "count {} near the target",
            field.len()
        );
        field.validate().expect("shapes");
        let opacity = 1.0 / (1.0 + (-field.opacity_logits[0]).exp());
        assert!((opacity - 0.1).abs() < 1e-6, "initial opacity {opacity}");
        // Pixel pitch at 0.5 m is 0.5 / 30 m; voxel averaging spaces points about twice that.
        let s = field.log_scales[0].exp();
        assert!(s > 0.01 && s < 0.1, "scale {s} from neighbour spacing");
        let dc = field.sh[0] * crate::sh::SH_C0 + 0.5;
        assert!((dc - 1.0).abs() < 1e-5, "red channel colour {dc}");
        let again = from_rgbd(&views, &cfg).expect("init");
        assert_eq!(field, again, "same seed, same field");
    }

    #[test]
    fn discs_lie_along_the_measured_normal_and_keep_the_random_stream() {
        let mut view = flat_view(0.5);
        let facing = Vec3::new(0.0, 0.6, -0.8);
        view.normal_world = vec![facing; view.depth_m.len()];
        let iso = InitConfig {
            target_count: 200,
            latent_dim: 4,
            sh_degree: 1,
            ..InitConfig::default()
        };
        let disc = InitConfig {
            shape: InitShape::Disc { thickness: 0.1 },
            ..iso
        };
        let a = from_rgbd(std::slice::from_ref(&view), &iso).expect("isotropic");
        let b = from_rgbd(std::slice::from_ref(&view), &disc).expect("disc");
        assert_eq!(a.means, b.means, "same points");
        assert_eq!(a.latents, b.latents, "same random stream");
        for i in 0..b.len() {
            let q: [f32; 4] = b.rotations[4 * i..4 * i + 4].try_into().expect("4");
            let r = crate::project::rotation_matrix(q);
            let s = Vec3::from_slice(&b.log_scales[3 * i..3 * i + 3]).exp();
            let axis = r.col(crate::project::shortest_axis(s));
            assert!(
                axis.dot(facing).abs() > 0.999,
                "Gaussian {i}: short axis {axis} is the normal"
            );
            assert!((s.z / s.x - 0.1).abs() < 1e-4, "thickness {}", s.z / s.x);
        }
        let bad = InitConfig {
            shape: InitShape::Disc { thickness: 1.5 },
            ..iso
        };
        assert!(from_rgbd(&[view], &bad).is_err(), "thickness out of range");
    }

    #[test]
    fn a_fixed_voxel_sets_the_spacing_and_the_target_still_caps() {
        let view = flat_view(0.5);
        let cfg = |voxel_m: f32, target_count: usize| InitConfig {
            target_count,
            latent_dim: 0,
            sh_degree: 0,
            voxel: VoxelSize::Metres(voxel_m),
            ..InitConfig::default()
        };
        let coarse = from_rgbd(std::slice::from_ref(&view), &cfg(0.05, 100_000)).expect("coarse");
        let fine = from_rgbd(std::slice::from_ref(&view), &cfg(0.02, 100_000)).expect("fine");
        assert!(
            fine.len() > 3 * coarse.len(),
            "{} vs {}",
            fine.len(),
            coarse.len()
        );
        let capped = from_rgbd(&[view], &cfg(0.002, 50)).expect("capped");
        assert!(capped.len() <= 50 && capped.len() > 20, "{}", capped.len());
    }

    #[test]
    fn no_valid_depth_is_an_error() {
        assert!(
            from_rgbd(&[flat_view(5.0)], &InitConfig::default()).is_err(),
            "depth beyond max"
        );
    }
}
