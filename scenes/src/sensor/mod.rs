//! The synthetic RGB-D sensor: a CPU rasterizer and a RealSense-D455-like noise model.
//!
//! [`Sensor::capture`] renders one [`CameraView`] of a [`RenderScene`] into a [`Frame`]:
//! - visibility with a z-buffer rasterizer over row bands (see [`raster`]): perspective-correct
//!   barycentrics, back-face culling for closed meshes only, near-plane clipping;
//! - ground truth: camera-z depth of the visible surface (`gt_depth_m`), instance ids
//!   (0 = table, floor and background), unit world normals (interpolated vertex normals, turned
//!   towards the camera on open meshes);
//! - colour: Lambert + ambient + Blinn-Phong specular (strength = the material's `specular`)
//!   under one directional key light, sRGB-encoded to 8 bits, plus Gaussian RGB noise;
//! - measured depth (`depth_m`, 0 = invalid), in this order:
//!   1. no surface, or outside `[min_range_m, max_range_m]` -> invalid;
//!   2. depth discontinuities: a pixel whose 4-neighbour differs by more than
//!      `edge_jump_fraction * z` (or has no surface) is invalid, dilated to `edge_band_px`;
//!   3. grazing angles: angle between normal and line of sight above `grazing_limit_deg` -> invalid;
//!   4. specular surfaces: invalid in blobs covering `specular_dropout_fraction` of their pixels
//!      and wherever the highlight term exceeds `specular_highlight_threshold`;
//!      transparent surfaces: invalid in blobs covering `transparent_dropout_fraction`; the rest
//!      is measured at the (front) surface with `transparent_noise_scale` times the noise
//!      (see-through depth is not modelled);
//!   5. random isolated dropouts with probability `random_dropout_fraction`;
//!   6. stereo noise: sigma_z = z^2 * sigma_d / (fx * B), a mix of white noise and a spatially
//!      correlated field (`correlated_fraction` of the variance, correlation length
//!      `correlation_length_px`);
//!   7. quantisation to `depth_quantum_m`.
//!
//! All randomness of one view comes from `rng_for(seed, "sensor", &[scene.key, view.index])`,
//! drawn in a fixed order on one thread, so a frame's bytes depend only on (config, scene,
//! view, seed), never on the thread count.

mod geometry;
mod noise;
pub mod raster;
mod shading;

pub use geometry::{
    Albedo, FLOOR_BELOW_TABLE_TOP_M, FLOOR_SIZE_M, Material, RenderObject, RenderScene, box_mesh,
    cylinder_mesh, floor_material, sphere_mesh, table_material,
};

use glam::{Vec2, Vec3};
use rand::Rng as _;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::CameraView;
use crate::catalogue::{Closure, SurfaceKind};
use crate::frame::{BACKGROUND_INSTANCE, Frame};
use crate::rng::rng_for;

/// Errors of the sensor.
#[derive(Debug, thiserror::Error)]
pub enum SensorError {
    /// A configuration value is out of range.
    #[error("invalid sensor config: {field} = {value}: {reason}")]
    InvalidConfig {
        /// The offending field.
        field: &'static str,
        /// Its value.
        value: f32,
        /// The accepted range.
        reason: &'static str,
    },
    /// The camera cannot be rendered (zero size, non-finite intrinsics or pose).
    #[error("invalid camera view {view}: {reason}")]
    InvalidView {
        /// The view index.
        view: u32,
        /// What is wrong.
        reason: String,
    },
    /// A mesh is malformed.
    #[error("invalid mesh of {name}: {reason}")]
    InvalidMesh {
        /// Object type or instance.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// A scene object names a type that is not in the catalogue.
    #[error("scene {scene}: object type {type_name:?} is not in the catalogue")]
    UnknownType {
        /// Scene name.
        scene: String,
        /// The unknown type name.
        type_name: String,
    },
}

/// Every parameter of the sensor. Defaults ([`SensorConfig::d455`]) model an Intel RealSense
/// D455 at 640 x 480; [`SensorConfig::ideal`] switches every imperfection off.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Stereo baseline B (m) (default: 0.095, the D455's 95 mm).
    pub baseline_m: f32,
    /// Sub-pixel disparity noise sigma_d (px) (default: 0.08; 0 = no depth noise).
    pub subpixel_sigma_px: f32,
    /// Fraction of the depth-noise variance that is spatially correlated, in [0, 1] (default: 0.5).
    pub correlated_fraction: f32,
    /// Correlation length of the correlated depth noise and of dropout blobs (px) (default: 8).
    pub correlation_length_px: f32,
    /// Depth quantisation step (m) (default: 0.001; 0 = none).
    pub depth_quantum_m: f32,
    /// Nearest measurable depth (m) (default: 0.2; nearer is invalid).
    pub min_range_m: f32,
    /// Farthest measurable depth (m) (default: 6.0; farther is invalid).
    pub max_range_m: f32,
    /// Relative depth jump between 4-neighbours that counts as a discontinuity (default: 0.03 = 3 %).
    pub edge_jump_fraction: f32,
    /// Width of the invalid band around discontinuities (px) (default: 1; 0 = off).
    pub edge_band_px: u32,
    /// Largest angle between surface normal and line of sight with valid depth (deg)
    /// (default: 80; 90 = off).
    pub grazing_limit_deg: f32,
    /// Fraction of a specular surface's pixels with invalid depth, in correlated blobs, in [0, 1]
    /// (default: 0.5).
    pub specular_dropout_fraction: f32,
    /// Highlight term (Blinn-Phong, in [0, 1]) above which a specular surface has no depth
    /// (default: 0.3; 1 = off).
    pub specular_highlight_threshold: f32,
    /// Fraction of a transparent surface's pixels with invalid depth, in blobs, in [0, 1] (default: 0.85).
    pub transparent_dropout_fraction: f32,
    /// Depth-noise multiplier on the remaining transparent pixels (default: 4).
    pub transparent_noise_scale: f32,
    /// Probability of an isolated invalid pixel anywhere (default: 0.002).
    pub random_dropout_fraction: f32,
    /// Standard deviation of the additive RGB noise (8-bit levels) (default: 2.0).
    pub rgb_noise_std: f32,
    /// Ambient light intensity (default: 0.35).
    pub ambient: f32,
    /// Key light intensity (default: 0.75).
    pub key_light: f32,
    /// Direction towards the key light, world frame, normalised on use (default: (-0.3, 0.4, 1.0)).
    pub key_light_dir_world: [f32; 3],
    /// Blinn-Phong exponent of the specular lobe (default: 40).
    pub shininess: f32,
    /// Colour where nothing is hit, linear RGB in [0, 1] (default: (0.55, 0.6, 0.65)).
    pub background_rgb: [f32; 3],
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self::d455()
    }
}

impl SensorConfig {
    /// The RealSense D455-like default.
    pub fn d455() -> Self {
        Self {
            baseline_m: 0.095,
            subpixel_sigma_px: 0.08,
            correlated_fraction: 0.5,
            correlation_length_px: 8.0,
            depth_quantum_m: 0.001,
            min_range_m: 0.2,
            max_range_m: 6.0,
            edge_jump_fraction: 0.03,
            edge_band_px: 1,
            grazing_limit_deg: 80.0,
            specular_dropout_fraction: 0.5,
            specular_highlight_threshold: 0.3,
            transparent_dropout_fraction: 0.85,
            transparent_noise_scale: 4.0,
            random_dropout_fraction: 0.002,
            rgb_noise_std: 2.0,
            ambient: 0.35,
            key_light: 0.75,
            key_light_dir_world: [-0.3, 0.4, 1.0],
            shininess: 40.0,
            background_rgb: [0.55, 0.6, 0.65],
        }
    }

    /// No imperfection at all: depth is the exact camera z (up to f32) wherever a surface is
    /// hit, no quantisation, no dropouts, no RGB noise. Shading is the same as [`Self::d455`].
    pub fn ideal() -> Self {
        Self {
            subpixel_sigma_px: 0.0,
            correlated_fraction: 0.0,
            depth_quantum_m: 0.0,
            min_range_m: 0.0,
            max_range_m: 1000.0,
            edge_band_px: 0,
            grazing_limit_deg: 90.0,
            specular_dropout_fraction: 0.0,
            specular_highlight_threshold: 1.0,
            transparent_dropout_fraction: 0.0,
            transparent_noise_scale: 1.0,
            random_dropout_fraction: 0.0,
            rgb_noise_std: 0.0,
            ..Self::d455()
        }
    }

    /// This configuration with every error term scaled by `scale` relative to
    /// [`Self::ideal`]: each term becomes `ideal + scale * (self - ideal)` (clamped to its valid
    /// range), so 0 gives the ideal sensor's terms, 1 this configuration, 2 twice its errors.
    /// The error terms are the disparity noise (`subpixel_sigma_px`), the depth quantum, the
    /// invalid band at discontinuities (`edge_band_px`, rounded), the grazing limit (towards
    /// 90 degrees = off), the specular and transparent dropouts and highlight threshold, the
    /// transparent noise multiplier (towards 1), the random dropouts and the RGB noise. Kept
    /// whatever the scale: the measurable range (`min_range_m`, `max_range_m`, an optical
    /// limit, not noise: at table distances of 0.3-1 m it removes nothing), the correlated
    /// share and length of the depth noise (its shape, not its size), the stereo baseline,
    /// the discontinuity threshold and the lighting. `scale` must be finite and >= 0 (the
    /// caller checks; a negative scale is treated as 0).
    pub fn with_noise_scale(&self, scale: f32) -> Self {
        let s = scale.max(0.0);
        let ideal = Self::ideal();
        let lerp = |i: f32, v: f32| i + s * (v - i);
        Self {
            subpixel_sigma_px: lerp(ideal.subpixel_sigma_px, self.subpixel_sigma_px).max(0.0),
            depth_quantum_m: lerp(ideal.depth_quantum_m, self.depth_quantum_m).max(0.0),
            edge_band_px: lerp(ideal.edge_band_px as f32, self.edge_band_px as f32)
                .round()
                .clamp(0.0, 64.0) as u32,
            grazing_limit_deg: lerp(ideal.grazing_limit_deg, self.grazing_limit_deg)
                .clamp(0.0, 90.0),
            specular_dropout_fraction: lerp(
                ideal.specular_dropout_fraction,
                self.specular_dropout_fraction,
            )
            .clamp(0.0, 1.0),
            specular_highlight_threshold: lerp(
                ideal.specular_highlight_threshold,
                self.specular_highlight_threshold,
            )
            .clamp(0.0, 1.0),
            transparent_dropout_fraction: lerp(
                ideal.transparent_dropout_fraction,
                self.transparent_dropout_fraction,
            )
            .clamp(0.0, 1.0),
            transparent_noise_scale: lerp(
                ideal.transparent_noise_scale,
                self.transparent_noise_scale,
            )
            .max(0.0),
            random_dropout_fraction: lerp(
                ideal.random_dropout_fraction,
                self.random_dropout_fraction,
            )
            .clamp(0.0, 1.0),
            rgb_noise_std: lerp(ideal.rgb_noise_std, self.rgb_noise_std).max(0.0),
            ..self.clone()
        }
    }

    /// Depth-noise standard deviation (m) at depth `z_m` for focal length `fx_px`.
    pub fn depth_sigma_m(&self, z_m: f32, fx_px: f32) -> f32 {
        z_m * z_m * self.subpixel_sigma_px / (fx_px * self.baseline_m)
    }

    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), SensorError> {
        let bad = |field, value, reason| {
            Err(SensorError::InvalidConfig {
                field,
                value,
                reason,
            })
        };
        let unit = [
            ("correlated_fraction", self.correlated_fraction),
            ("specular_dropout_fraction", self.specular_dropout_fraction),
            (
                "specular_highlight_threshold",
                self.specular_highlight_threshold,
            ),
            (
                "transparent_dropout_fraction",
                self.transparent_dropout_fraction,
            ),
            ("random_dropout_fraction", self.random_dropout_fraction),
        ];
        for (field, value) in unit {
            if !(0.0..=1.0).contains(&value) {
                return bad(field, value, "must be in [0, 1]");
            }
        }
        let non_negative = [
            ("subpixel_sigma_px", self.subpixel_sigma_px),
            ("depth_quantum_m", self.depth_quantum_m),
            ("min_range_m", self.min_range_m),
            ("edge_jump_fraction", self.edge_jump_fraction),
            ("transparent_noise_scale", self.transparent_noise_scale),
            ("rgb_noise_std", self.rgb_noise_std),
            ("ambient", self.ambient),
            ("key_light", self.key_light),
            ("shininess", self.shininess),
        ];
        for (field, value) in non_negative {
            if !(value >= 0.0 && value.is_finite()) {
                return bad(field, value, "must be finite and >= 0");
            }
        }
        if !(self.baseline_m > 0.0 && self.baseline_m.is_finite()) {
            return bad("baseline_m", self.baseline_m, "must be finite and > 0");
        }
        if !(self.correlation_length_px >= 1.0 && self.correlation_length_px <= 1000.0) {
            return bad(
                "correlation_length_px",
                self.correlation_length_px,
                "must be in [1, 1000]",
            );
        }
        if !(self.max_range_m > self.min_range_m && self.max_range_m.is_finite()) {
            return bad(
                "max_range_m",
                self.max_range_m,
                "must be finite and > min_range_m",
            );
        }
        if !(0.0..=90.0).contains(&self.grazing_limit_deg) {
            return bad(
                "grazing_limit_deg",
                self.grazing_limit_deg,
                "must be in [0, 90]",
            );
        }
        if self.edge_band_px > 64 {
            return bad("edge_band_px", self.edge_band_px as f32, "must be <= 64");
        }
        let dir = Vec3::from(self.key_light_dir_world);
        if !dir.is_finite() || dir.length() < 1e-6 {
            return bad(
                "key_light_dir_world",
                dir.length(),
                "must be finite and non-zero",
            );
        }
        if self.background_rgb.iter().any(|c| !(0.0..=1.0).contains(c)) {
            return bad(
                "background_rgb",
                self.background_rgb[0],
                "components must be in [0, 1]",
            );
        }
        Ok(())
    }
}

/// Which sensor model to use (for command lines and configs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SensorModel {
    /// [`SensorConfig::ideal`].
    Ideal,
    /// [`SensorConfig::d455`].
    D455,
}

impl SensorModel {
    /// The configuration of this model.
    pub fn config(self) -> SensorConfig {
        match self {
            Self::Ideal => SensorConfig::ideal(),
            Self::D455 => SensorConfig::d455(),
        }
    }
}

/// The RGB-D sensor.
#[derive(Clone, Debug, PartialEq)]
pub struct Sensor {
    config: SensorConfig,
}

/// Largest image side the sensor renders (px).
pub const MAX_IMAGE_SIDE_PX: u32 = 8192;

/// Per-pixel result of shading, before the depth model.
#[derive(Clone, Copy, Default)]
struct Shaded {
    rgb: Vec3,
    normal: Vec3,
    instance: u16,
    surface: Option<SurfaceKind>,
    highlight: f32,
    cos_incidence: f32,
}

impl Sensor {
    /// A sensor with a validated configuration.
    pub fn new(config: SensorConfig) -> Result<Self, SensorError> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The configuration.
    pub fn config(&self) -> &SensorConfig {
        &self.config
    }

    /// Renders one view. Deterministic in (config, scene, view, seed).
    pub fn capture(
        &self,
        scene: &RenderScene,
        view: &CameraView,
        seed: u64,
    ) -> Result<Frame, SensorError> {
        validate_view(view)?;
        let intr = view.intrinsics;
        let (w, h) = (intr.width as usize, intr.height as usize);
        let camera_from_world = view.camera_from_world();
        let eye = view.centre_world();
        let vis = raster::rasterize(&scene.objects, camera_from_world, &intr);

        let cfg = &self.config;
        let light = shading::Light {
            to_light: Vec3::from(cfg.key_light_dir_world)
                .try_normalize()
                .unwrap_or(Vec3::Z),
            key: cfg.key_light,
            ambient: cfg.ambient,
            shininess: cfg.shininess,
        };
        let background = Vec3::from(cfg.background_rgb);
        let shaded: Vec<Shaded> = (0..w * h)
            .into_par_iter()
            .map(|i| {
                let ti = vis.tri[i];
                if ti == raster::NO_HIT {
                    return Shaded {
                        rgb: background,
                        ..Shaded::default()
                    };
                }
                let st = &vis.tris[ti as usize];
                let obj = &scene.objects[st.object as usize];
                let mesh = &obj.mesh_world;
                let t = mesh.triangles[st.triangle as usize].map(|k| k as usize);
                let b = vis.bary[i];
                let pos = b.x * mesh.positions[t[0]]
                    + b.y * mesh.positions[t[1]]
                    + b.z * mesh.positions[t[2]];
                let uv: Vec2 = b.x * mesh.uvs[t[0]] + b.y * mesh.uvs[t[1]] + b.z * mesh.uvs[t[2]];
                let to_eye = (eye - pos).try_normalize().unwrap_or(Vec3::Z);
                let mut n = (b.x * mesh.normals[t[0]]
                    + b.y * mesh.normals[t[1]]
                    + b.z * mesh.normals[t[2]])
                    .try_normalize()
                    .unwrap_or_else(|| {
                        (mesh.positions[t[1]] - mesh.positions[t[0]])
                            .cross(mesh.positions[t[2]] - mesh.positions[t[0]])
                            .try_normalize()
                            .unwrap_or(to_eye)
                    });
                if obj.closure == Closure::Open && n.dot(to_eye) < 0.0 {
                    n = -n;
                }
                let albedo = shading::albedo(&obj.material.albedo, uv);
                let (rgb, highlight) =
                    shading::shade(&light, albedo, obj.material.specular, n, to_eye);
                Shaded {
                    rgb,
                    normal: n,
                    instance: obj.instance_id,
                    surface: Some(obj.material.surface),
                    highlight,
                    cos_incidence: n.dot(to_eye).abs(),
                }
            })
            .collect();

        // Random draws: fixed order, one thread.
        let mut rng = rng_for(seed, "sensor", &[scene.key, u64::from(view.index)]);
        let depth_noise = cfg.subpixel_sigma_px > 0.0;
        let white = if depth_noise {
            noise::white_field(&mut rng, w * h)
        } else {
            Vec::new()
        };
        let correlated = if depth_noise && cfg.correlated_fraction > 0.0 {
            noise::correlated_field(&mut rng, w, h, cfg.correlation_length_px)
        } else {
            Vec::new()
        };
        let needs_blobs =
            cfg.specular_dropout_fraction > 0.0 || cfg.transparent_dropout_fraction > 0.0;
        let blobs: Vec<f32> = if needs_blobs {
            noise::correlated_field(&mut rng, w, h, cfg.correlation_length_px)
                .into_iter()
                .map(noise::normal_cdf)
                .collect()
        } else {
            Vec::new()
        };
        let speckle: Vec<bool> = if cfg.random_dropout_fraction > 0.0 {
            (0..w * h)
                .map(|_| rng.random::<f32>() < cfg.random_dropout_fraction)
                .collect()
        } else {
            Vec::new()
        };
        let rgb_noise = if cfg.rgb_noise_std > 0.0 {
            noise::white_field(&mut rng, 3 * w * h)
        } else {
            Vec::new()
        };

        let gt_depth_m: Vec<f32> = vis
            .z
            .iter()
            .map(|&z| if z.is_finite() { z } else { 0.0 })
            .collect();
        let edges = edge_mask(&gt_depth_m, w, h, cfg.edge_jump_fraction, cfg.edge_band_px);
        let cos_grazing = cfg.grazing_limit_deg.to_radians().cos();
        let (a_white, a_corr) = (
            (1.0 - cfg.correlated_fraction).sqrt(),
            cfg.correlated_fraction.sqrt(),
        );
        let fx = intr.fx;
        let depth_m: Vec<f32> = (0..w * h)
            .into_par_iter()
            .map(|i| {
                let z = gt_depth_m[i];
                let s = &shaded[i];
                let Some(surface) = s.surface else {
                    return 0.0;
                };
                if z < cfg.min_range_m || z > cfg.max_range_m {
                    return 0.0;
                }
                if edges.as_ref().is_some_and(|e| e[i]) {
                    return 0.0;
                }
                if cfg.grazing_limit_deg < 90.0 && s.cos_incidence < cos_grazing {
                    return 0.0;
                }
                let mut noise_scale = 1.0;
                match surface {
                    SurfaceKind::Diffuse => {}
                    SurfaceKind::Specular => {
                        if (needs_blobs && blobs[i] < cfg.specular_dropout_fraction)
                            || s.highlight > cfg.specular_highlight_threshold
                        {
                            return 0.0;
                        }
                    }
                    SurfaceKind::Transparent => {
                        if needs_blobs && blobs[i] < cfg.transparent_dropout_fraction {
                            return 0.0;
                        }
                        noise_scale = cfg.transparent_noise_scale;
                    }
                }
                if !speckle.is_empty() && speckle[i] {
                    return 0.0;
                }
                let mut d = z;
                if depth_noise {
                    let mut n = a_white * white[i];
                    if !correlated.is_empty() {
                        n += a_corr * correlated[i];
                    }
                    d += noise_scale * cfg.depth_sigma_m(z, fx) * n;
                }
                if cfg.depth_quantum_m > 0.0 {
                    d = (d / cfg.depth_quantum_m).round() * cfg.depth_quantum_m;
                }
                if d > 0.0 { d } else { 0.0 }
            })
            .collect();

        let lut = shading::SrgbLut::new();
        let rgb: Vec<[u8; 3]> = (0..w * h)
            .into_par_iter()
            .map(|i| {
                let c = shaded[i].rgb;
                let mut out = [0u8; 3];
                for (k, lin) in [c.x, c.y, c.z].into_iter().enumerate() {
                    let mut v = lut.encode(lin);
                    if !rgb_noise.is_empty() {
                        v += cfg.rgb_noise_std * rgb_noise[3 * i + k];
                    }
                    out[k] = v.round().clamp(0.0, 255.0) as u8;
                }
                out
            })
            .collect();

        Ok(Frame {
            camera: view.clone(),
            rgb,
            depth_m,
            gt_depth_m,
            instance: shaded
                .iter()
                .map(|s| {
                    if s.surface.is_some() {
                        s.instance
                    } else {
                        BACKGROUND_INSTANCE
                    }
                })
                .collect(),
            normal_world: shaded.iter().map(|s| s.normal).collect(),
        })
    }

    /// Renders every view (in parallel); frames in the order of `views`.
    pub fn capture_all(
        &self,
        scene: &RenderScene,
        views: &[CameraView],
        seed: u64,
    ) -> Result<Vec<Frame>, SensorError> {
        views
            .par_iter()
            .map(|v| self.capture(scene, v, seed))
            .collect()
    }
}

fn validate_view(view: &CameraView) -> Result<(), SensorError> {
    let i = view.intrinsics;
    let bad = |reason: String| {
        Err(SensorError::InvalidView {
            view: view.index,
            reason,
        })
    };
    if i.width == 0 || i.height == 0 || i.width > MAX_IMAGE_SIDE_PX || i.height > MAX_IMAGE_SIDE_PX
    {
        return bad(format!(
            "image size {}x{} outside 1..={MAX_IMAGE_SIDE_PX}",
            i.width, i.height
        ));
    }
    let focal_ok = i.fx > 0.0 && i.fy > 0.0 && i.fx.is_finite() && i.fy.is_finite();
    if !focal_ok || !i.cx.is_finite() || !i.cy.is_finite() {
        return bad(format!("bad intrinsics {i:?}"));
    }
    let m = view.world_from_camera;
    if !m.is_finite() || m.determinant().abs() < 1e-6 {
        return bad("world_from_camera is not a finite invertible transform".into());
    }
    Ok(())
}

/// Pixels within `band_px` of a depth discontinuity; `None` when `band_px` is 0.
fn edge_mask(
    gt_depth_m: &[f32],
    w: usize,
    h: usize,
    jump_fraction: f32,
    band_px: u32,
) -> Option<Vec<bool>> {
    if band_px == 0 {
        return None;
    }
    let jump = |a: f32, b: f32| {
        // A hit next to a miss, or a relative jump.
        (a > 0.0) != (b > 0.0) || (a > 0.0 && (a - b).abs() > jump_fraction * a.min(b))
    };
    let mut mask = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let z = gt_depth_m[i];
            if z <= 0.0 {
                continue;
            }
            let right = x + 1 < w && jump(z, gt_depth_m[i + 1]);
            let down = y + 1 < h && jump(z, gt_depth_m[i + w]);
            let left = x > 0 && jump(z, gt_depth_m[i - 1]);
            let up = y > 0 && jump(z, gt_depth_m[i - w]);
            mask[i] = right || down || left || up;
        }
    }
    // Dilate (Chebyshev) to the band width.
    for _ in 1..band_px {
        let prev = mask.clone();
        for y in 0..h {
            for x in 0..w {
                if prev[y * w + x] {
                    continue;
                }
                let y0 = y.saturating_sub(1);
                let y1 = (y + 1).min(h - 1);
                let x0 = x.saturating_sub(1);
                let x1 = (x + 1).min(w - 1);
                mask[y * w + x] = (y0..=y1).any(|yy| (x0..=x1).any(|xx| prev[yy * w + xx]));
            }
        }
    }
    Some(mask)
}

#[cfg(test)]
mod noise_scale_tests {
    use super::SensorConfig;

    #[test]
    fn scale_one_is_the_configuration_and_zero_has_the_ideal_error_terms() {
        let d455 = SensorConfig::d455();
        assert_eq!(d455.with_noise_scale(1.0), d455);
        let zero = d455.with_noise_scale(0.0);
        let ideal = SensorConfig::ideal();
        assert_eq!(zero.subpixel_sigma_px, 0.0);
        assert_eq!(zero.depth_quantum_m, 0.0);
        assert_eq!(zero.edge_band_px, 0);
        assert_eq!(zero.grazing_limit_deg, 90.0);
        assert_eq!(zero.specular_dropout_fraction, 0.0);
        assert_eq!(zero.specular_highlight_threshold, 1.0);
        assert_eq!(zero.transparent_dropout_fraction, 0.0);
        assert_eq!(zero.transparent_noise_scale, 1.0);
        assert_eq!(zero.random_dropout_fraction, 0.0);
        assert_eq!(zero.rgb_noise_std, 0.0);
        // The measurable range is a device limit, kept.
        assert_eq!(zero.min_range_m, d455.min_range_m);
        assert_ne!(zero.min_range_m, ideal.min_range_m);
        zero.validate().unwrap();
    }

    #[test]
    fn larger_scales_multiply_the_noise_and_clamp_the_fractions() {
        let d455 = SensorConfig::d455();
        let four = d455.with_noise_scale(4.0);
        assert!((four.subpixel_sigma_px - 4.0 * d455.subpixel_sigma_px).abs() < 1e-6);
        assert!((four.rgb_noise_std - 4.0 * d455.rgb_noise_std).abs() < 1e-5);
        assert_eq!(four.edge_band_px, 4);
        assert!((four.grazing_limit_deg - 50.0).abs() < 1e-4);
        assert_eq!(four.specular_dropout_fraction, 1.0);
        assert_eq!(four.transparent_dropout_fraction, 1.0);
        assert_eq!(four.specular_highlight_threshold, 0.0);
        four.validate().unwrap();
        d455.with_noise_scale(8.0).validate().unwrap();
    }
}
