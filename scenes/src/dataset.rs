//! Captured scenes on disk: a folder of JSON and PNG files anyone can open.
//!
//! Layout of one scene folder (`NNN` = the view index, three digits, from 000):
//!
//! | file | content |
//! | --- | --- |
//! | `scene.json` | the [`Scene`] (table, objects with type name, instance id, `world_from_object`) |
//! | `cameras.json` | [`CamerasFile`]: format version, depth scales, one [`ViewRecord`] per view |
//! | `rgb/NNN.png` | 8-bit RGB, sRGB-encoded colour |
//! | `depth/NNN.png` | 16-bit grey, measured depth along the camera z axis in millimetres, 0 = invalid |
//! | `gt_depth/NNN.png` | 16-bit grey, ground-truth depth in units of 0.1 mm, 0 = nothing hit (max 6.5535 m) |
//! | `instance/NNN.png` | 16-bit grey, ground-truth instance id, 0 = table / floor / background |
//! | `normal/NNN.png` | 8-bit RGB, ground-truth world normal n encoded as round(255 (n + 1) / 2); (0, 0, 0) = none |
//!
//! `world_from_camera` in `cameras.json` is written row-major as four rows of four numbers
//! (OpenCV camera axes: x right, y down, z forward; world = robot base frame, z up, metres).
//! Views the arm took (scan and update views of a `bench` capture) also carry
//! `wrist_joints_rad`: the six UR5 joint angles (rad, base to wrist 3) that put the wrist
//! camera at that pose without collision; other views leave it out.
//!
//! [`write_scene`] writes into a hidden sibling folder and renames it into place at the end,
//! so a folder with the final name is always complete. [`read_scene`] validates everything
//! (missing files, bad JSON, corrupt PNGs, wrong bit depth or size, view count mismatches,
//! unknown instance ids) and fails with a [`DatasetError`] naming the file and the problem.

use std::fs;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use glam::{Mat4, Vec3};
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ColorType, DynamicImage, ExtendedColorType, ImageEncoder as _, ImageFormat};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::{CameraView, Intrinsics, ViewRole};
use crate::frame::{BACKGROUND_INSTANCE, Frame};
use crate::scene::Scene;

/// Name of the scene file.
pub const SCENE_FILE: &str = "scene.json";
/// Name of the cameras file.
pub const CAMERAS_FILE: &str = "cameras.json";
/// Value of [`CamerasFile::format`].
pub const FORMAT_NAME: &str = "ggbench-rgbd";
/// Current [`CamerasFile::version`].
pub const FORMAT_VERSION: u32 = 1;
/// Metres per unit of `depth/NNN.png` (1 mm).
pub const DEPTH_SCALE_M: f32 = 0.001;
/// Metres per unit of `gt_depth/NNN.png` (0.1 mm).
pub const GT_DEPTH_SCALE_M: f32 = 0.0001;

/// The image kinds of a view, with their folder names.
const IMAGE_DIRS: [&str; 5] = ["rgb", "depth", "gt_depth", "instance", "normal"];

/// Errors of dataset reading and writing. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file or folder could not be read, written or renamed.
    #[error("{}: {cause}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The OS error (part of the message, so not also exposed as `source()`).
        cause: std::io::Error,
    },
    /// A required file or folder does not exist.
    #[error("{}: missing", path.display())]
    Missing {
        /// The missing path.
        path: PathBuf,
    },
    /// A JSON file does not parse as what it should hold.
    #[error("{}: invalid JSON: {cause}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The parse error (part of the message).
        cause: serde_json::Error,
    },
    /// A PNG file is corrupt or cannot be encoded.
    #[error("{}: bad PNG: {cause}", path.display())]
    Png {
        /// The file.
        path: PathBuf,
        /// The codec error (part of the message).
        cause: image::ImageError,
    },
    /// A PNG has the wrong colour type or bit depth.
    #[error("{}: expected a {expected} PNG, found {found}", path.display())]
    WrongFormat {
        /// The file.
        path: PathBuf,
        /// What the format requires.
        expected: &'static str,
        /// What the file holds.
        found: String,
    },
    /// A PNG has the wrong size.
    #[error("{}: expected {}x{} px, found {}x{}", path.display(), expected.0, expected.1, found.0, found.1)]
    WrongSize {
        /// The file.
        path: PathBuf,
        /// (width, height) required by `cameras.json`.
        expected: (u32, u32),
        /// (width, height) of the file.
        found: (u32, u32),
    },
    /// A folder holds a different number of views than `cameras.json` lists.
    #[error("{}: {found} PNG files but cameras.json lists {expected} views", path.display())]
    ViewCountMismatch {
        /// The folder.
        path: PathBuf,
        /// Views in `cameras.json`.
        expected: usize,
        /// PNG files found.
        found: usize,
    },
    /// The content is well-formed but inconsistent.
    #[error("{}: {reason}", path.display())]
    Invalid {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The output folder exists and [`WriteMode::CreateNew`] was asked for.
    #[error("{}: already exists and is not empty", path.display())]
    AlreadyExists {
        /// The folder.
        path: PathBuf,
    },
}

/// What [`write_scene`] does when the folder already exists.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WriteMode {
    /// Fail with [`DatasetError::AlreadyExists`] unless the folder is missing or empty.
    CreateNew,
    /// Replace the folder (the old one is removed only after the new one is complete).
    Replace,
}

/// `cameras.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CamerasFile {
    /// Always [`FORMAT_NAME`].
    pub format: String,
    /// Format version, [`FORMAT_VERSION`].
    pub version: u32,
    /// Metres per unit of the depth PNGs ([`DEPTH_SCALE_M`]).
    pub depth_scale_m: f32,
    /// Metres per unit of the ground-truth depth PNGs ([`GT_DEPTH_SCALE_M`]).
    pub gt_depth_scale_m: f32,
    /// One record per view, in index order.
    pub views: Vec<ViewRecord>,
}

/// One view in `cameras.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewRecord {
    /// View index, equal to the position in the list.
    pub index: u32,
    /// scan / update / eval.
    pub role: ViewRole,
    /// Pinhole intrinsics (px).
    pub intrinsics: Intrinsics,
    /// Camera-to-world transform, row-major 4 x 4 (m).
    pub world_from_camera: [[f32; 4]; 4],
    /// Relative path of the colour image.
    pub rgb: String,
    /// Relative path of the measured depth image.
    pub depth: String,
    /// Relative path of the ground-truth depth image.
    pub gt_depth: String,
    /// Relative path of the instance image.
    pub instance: String,
    /// Relative path of the normal image.
    pub normal: String,
    /// UR5 joint angles (rad) that put the wrist camera at this pose, for views the arm takes
    /// (scan and update views of a `bench` capture); absent for the others.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wrist_joints_rad: Option<[f64; 6]>,
}

/// A scene with its captured frames, as read back from disk.
#[derive(Clone, Debug, PartialEq)]
pub struct CapturedScene {
    /// The scene.
    pub scene: Scene,
    /// One frame per view, in index order. Depths are quantised by the PNG encoding
    /// (1 mm measured, 0.1 mm ground truth) and normals to 8 bits per component.
    pub frames: Vec<Frame>,
}

fn image_path(kind: &str, index: u32) -> String {
    format!("{kind}/{index:03}.png")
}

fn row_major(m: Mat4) -> [[f32; 4]; 4] {
    let c = m.to_cols_array_2d();
    std::array::from_fn(|r| std::array::from_fn(|k| c[k][r]))
}

fn from_row_major(rows: [[f32; 4]; 4]) -> Mat4 {
    Mat4::from_cols_array_2d(&std::array::from_fn(|k| {
        std::array::from_fn(|r| rows[r][k])
    }))
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |cause| DatasetError::Io {
        path: path.to_path_buf(),
        cause,
    }
}

/// Encodes a depth in metres into a 16-bit value of `scale_m` units; 0 for invalid or
/// out-of-range depths.
fn encode_depth(depth_m: f32, scale_m: f32) -> u16 {
    let v = (depth_m / scale_m).round();
    if depth_m > 0.0 && v.is_finite() && v <= f32::from(u16::MAX) {
        v as u16
    } else {
        0
    }
}

/// Encodes a unit normal as 8-bit RGB, (0, 0, 0) for a zero normal.
pub fn encode_normal(n: Vec3) -> [u8; 3] {
    if n.length_squared() < 0.25 {
        return [0, 0, 0];
    }
    let e = |c: f32| (((c + 1.0) * 0.5).clamp(0.0, 1.0) * 255.0).round() as u8;
    let out = [e(n.x), e(n.y), e(n.z)];
    // (0, 0, 0) is reserved for "none"; n = (-1, -1, -1) cannot be a unit normal anyway.
    if out == [0, 0, 0] { [1, 0, 0] } else { out }
}

/// Decodes [`encode_normal`]: a unit normal, or zero for (0, 0, 0).
pub fn decode_normal(c: [u8; 3]) -> Vec3 {
    if c == [0, 0, 0] {
        return Vec3::ZERO;
    }
    let d = |v: u8| f32::from(v) / 255.0 * 2.0 - 1.0;
    Vec3::new(d(c[0]), d(c[1]), d(c[2]))
        .try_normalize()
        .unwrap_or(Vec3::ZERO)
}

fn write_png(
    path: &Path,
    bytes: &[u8],
    w: u32,
    h: u32,
    color: ExtendedColorType,
) -> Result<(), DatasetError> {
    let file = fs::File::create(path).map_err(io_err(path))?;
    PngEncoder::new_with_quality(
        BufWriter::new(file),
        CompressionType::Fast,
        FilterType::Adaptive,
    )
    .write_image(bytes, w, h, color)
    .map_err(|cause| DatasetError::Png {
        path: path.to_path_buf(),
        cause,
    })
}

fn u16_bytes(values: impl Iterator<Item = u16>) -> Vec<u8> {
    // The encoder takes 16-bit samples in native byte order.
    values.flat_map(u16::to_ne_bytes).collect()
}

fn check_frames(dir: &Path, frames: &[Frame]) -> Result<(), DatasetError> {
    for (i, f) in frames.iter().enumerate() {
        let n = f.width() as usize * f.height() as usize;
        let invalid = |reason: String| {
            Err(DatasetError::Invalid {
                path: dir.to_path_buf(),
                reason: format!("frame {i}: {reason}"),
            })
        };
        if f.camera.index as usize != i {
            return invalid(format!("view index {} is not its position", f.camera.index));
        }
        let lens = [
            f.rgb.len(),
            f.depth_m.len(),
            f.gt_depth_m.len(),
            f.instance.len(),
            f.normal_world.len(),
        ];
        if lens.iter().any(|&l| l != n) || n == 0 {
            return invalid(format!(
                "image arrays {lens:?} do not match {}x{}",
                f.width(),
                f.height()
            ));
        }
    }
    Ok(())
}

fn write_frame(root: &Path, f: &Frame) -> Result<(), DatasetError> {
    let (w, h) = (f.width(), f.height());
    let i = f.camera.index;
    let rgb: Vec<u8> = f.rgb.iter().flatten().copied().collect();
    write_png(
        &root.join(image_path("rgb", i)),
        &rgb,
        w,
        h,
        ExtendedColorType::Rgb8,
    )?;
    let depth = u16_bytes(f.depth_m.iter().map(|&d| encode_depth(d, DEPTH_SCALE_M)));
    write_png(
        &root.join(image_path("depth", i)),
        &depth,
        w,
        h,
        ExtendedColorType::L16,
    )?;
    let gt = u16_bytes(
        f.gt_depth_m
            .iter()
            .map(|&d| encode_depth(d, GT_DEPTH_SCALE_M)),
    );
    write_png(
        &root.join(image_path("gt_depth", i)),
        &gt,
        w,
        h,
        ExtendedColorType::L16,
    )?;
    let inst = u16_bytes(f.instance.iter().copied());
    write_png(
        &root.join(image_path("instance", i)),
        &inst,
        w,
        h,
        ExtendedColorType::L16,
    )?;
    let normal: Vec<u8> = f
        .normal_world
        .iter()
        .flat_map(|n| encode_normal(*n))
        .collect();
    write_png(
        &root.join(image_path("normal", i)),
        &normal,
        w,
        h,
        ExtendedColorType::Rgb8,
    )
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), DatasetError> {
    let text = serde_json::to_string_pretty(value).map_err(|cause| DatasetError::Json {
        path: path.to_path_buf(),
        cause,
    })?;
    fs::write(path, text + "\n").map_err(io_err(path))
}

fn is_empty_dir(dir: &Path) -> Result<bool, DatasetError> {
    Ok(fs::read_dir(dir).map_err(io_err(dir))?.next().is_none())
}

/// A hidden sibling of `dir` with the given tag (".NAME.TAG-PID").
fn sibling(dir: &Path, tag: &str) -> Result<PathBuf, DatasetError> {
    let name = dir.file_name().ok_or_else(|| DatasetError::Invalid {
        path: dir.to_path_buf(),
        reason: "the output folder has no name".into(),
    })?;
    let hidden = format!(".{}.{tag}-{}", name.to_string_lossy(), std::process::id());
    Ok(dir.with_file_name(hidden))
}

/// Writes a scene and its frames to the folder `dir` (see the module docs for the layout).
///
/// The files go to a hidden sibling folder first, which is renamed to `dir` only when
/// everything is written. Frames must be in view-index order (frame i has index i).
pub fn write_scene(
    dir: &Path,
    scene: &Scene,
    frames: &[Frame],
    mode: WriteMode,
) -> Result<(), DatasetError> {
    check_frames(dir, frames)?;
    let exists = dir.exists();
    if exists && mode == WriteMode::CreateNew && !is_empty_dir(dir)? {
        return Err(DatasetError::AlreadyExists {
            path: dir.to_path_buf(),
        });
    }
    if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).map_err(io_err(parent))?;
    }
    let tmp = sibling(dir, "partial")?;
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(io_err(&tmp))?;
    }
    let result = write_into(&tmp, scene, frames);
    if let Err(e) = result {
        fs::remove_dir_all(&tmp).ok();
        return Err(e);
    }
    if exists {
        // Move the old folder aside, put the new one in place, then delete the old one.
        let old = sibling(dir, "old")?;
        if old.exists() {
            fs::remove_dir_all(&old).map_err(io_err(&old))?;
        }
        fs::rename(dir, &old).map_err(io_err(dir))?;
        fs::rename(&tmp, dir).map_err(io_err(dir))?;
        fs::remove_dir_all(&old).map_err(io_err(&old))?;
    } else {
        fs::rename(&tmp, dir).map_err(io_err(dir))?;
    }
    Ok(())
}

fn write_into(root: &Path, scene: &Scene, frames: &[Frame]) -> Result<(), DatasetError> {
    for kind in IMAGE_DIRS {
        let d = root.join(kind);
        fs::create_dir_all(&d).map_err(io_err(&d))?;
    }
    write_json(&root.join(SCENE_FILE), scene)?;
    let cameras = CamerasFile {
        format: FORMAT_NAME.into(),
        version: FORMAT_VERSION,
        depth_scale_m: DEPTH_SCALE_M,
        gt_depth_scale_m: GT_DEPTH_SCALE_M,
        views: frames
            .iter()
            .map(|f| ViewRecord {
                index: f.camera.index,
                role: f.camera.role,
                intrinsics: f.camera.intrinsics,
                world_from_camera: row_major(f.camera.world_from_camera),
                rgb: image_path("rgb", f.camera.index),
                depth: image_path("depth", f.camera.index),
                gt_depth: image_path("gt_depth", f.camera.index),
                instance: image_path("instance", f.camera.index),
                normal: image_path("normal", f.camera.index),
                wrist_joints_rad: f.camera.wrist_joints_rad,
            })
            .collect(),
    };
    write_json(&root.join(CAMERAS_FILE), &cameras)?;
    frames.par_iter().try_for_each(|f| write_frame(root, f))
}

/// A failed read of `path`: [`DatasetError::Missing`] when it does not exist, else I/O.
fn read_error(path: &Path, cause: std::io::Error) -> DatasetError {
    if cause.kind() == std::io::ErrorKind::NotFound {
        DatasetError::Missing {
            path: path.to_path_buf(),
        }
    } else {
        DatasetError::Io {
            path: path.to_path_buf(),
            cause,
        }
    }
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, DatasetError> {
    let text = fs::read_to_string(path).map_err(|e| read_error(path, e))?;
    serde_json::from_str(&text).map_err(|cause| DatasetError::Json {
        path: path.to_path_buf(),
        cause,
    })
}

/// Reads and decodes a PNG, checking colour type and size.
fn read_png(
    path: &Path,
    expected: ColorType,
    size: (u32, u32),
) -> Result<DynamicImage, DatasetError> {
    let bytes = fs::read(path).map_err(|e| read_error(path, e))?;
    let img = image::load_from_memory_with_format(&bytes, ImageFormat::Png).map_err(|cause| {
        DatasetError::Png {
            path: path.to_path_buf(),
            cause,
        }
    })?;
    if img.color() != expected {
        let name = |c: ColorType| match c {
            ColorType::Rgb8 => "8-bit RGB".to_string(),
            ColorType::L16 => "16-bit grey".to_string(),
            other => format!("{other:?}"),
        };
        return Err(DatasetError::WrongFormat {
            path: path.to_path_buf(),
            expected: if expected == ColorType::Rgb8 {
                "8-bit RGB"
            } else {
                "16-bit grey"
            },
            found: name(img.color()),
        });
    }
    let found = (img.width(), img.height());
    if found != size {
        return Err(DatasetError::WrongSize {
            path: path.to_path_buf(),
            expected: size,
            found,
        });
    }
    Ok(img)
}

fn check_record(path: &Path, position: usize, v: &ViewRecord) -> Result<(), DatasetError> {
    let invalid = |reason: String| {
        Err(DatasetError::Invalid {
            path: path.to_path_buf(),
            reason: format!("view {position}: {reason}"),
        })
    };
    if v.index as usize != position {
        return invalid(format!("index {} is not its position", v.index));
    }
    let i = v.intrinsics;
    if i.width == 0
        || i.height == 0
        || !(i.fx > 0.0 && i.fy > 0.0)
        || !i.cx.is_finite()
        || !i.cy.is_finite()
    {
        return invalid(format!("bad intrinsics {i:?}"));
    }
    let m = from_row_major(v.world_from_camera);
    let r = glam::Mat3::from_mat4(m);
    let orthonormal = (r.transpose() * r - glam::Mat3::IDENTITY)
        .to_cols_array()
        .iter()
        .all(|e| e.abs() < 1e-3);
    if !m.is_finite()
        || !orthonormal
        || (r.determinant() - 1.0).abs() > 1e-3
        || m.row(3) != glam::Vec4::W
    {
        return invalid("world_from_camera is not a rigid transform".into());
    }
    if let Some(q) = v.wrist_joints_rad
        && q.iter()
            .any(|a| !(a.is_finite() && a.abs() <= 4.0 * std::f64::consts::PI))
    {
        return invalid(format!(
            "wrist_joints_rad {q:?} must be finite angles within +-4 pi rad"
        ));
    }
    let names = [&v.rgb, &v.depth, &v.gt_depth, &v.instance, &v.normal];
    for (kind, name) in IMAGE_DIRS.iter().zip(names) {
        if *name != image_path(kind, v.index) {
            return invalid(format!(
                "{kind} file {name:?} should be {:?}",
                image_path(kind, v.index)
            ));
        }
    }
    Ok(())
}

/// Reads a scene folder written by [`write_scene`], validating every file.
pub fn read_scene(dir: &Path) -> Result<CapturedScene, DatasetError> {
    if !dir.is_dir() {
        return Err(DatasetError::Missing {
            path: dir.to_path_buf(),
        });
    }
    let scene: Scene = read_json(&dir.join(SCENE_FILE))?;
    let cameras_path = dir.join(CAMERAS_FILE);
    let cameras: CamerasFile = read_json(&cameras_path)?;
    let bad = |reason: String| DatasetError::Invalid {
        path: cameras_path.clone(),
        reason,
    };
    if cameras.format != FORMAT_NAME || cameras.version != FORMAT_VERSION {
        return Err(bad(format!(
            "format {:?} version {} is not {FORMAT_NAME:?} version {FORMAT_VERSION}",
            cameras.format, cameras.version
        )));
    }
    let scales = [cameras.depth_scale_m, cameras.gt_depth_scale_m];
    if scales.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(bad(format!(
            "depth scales {scales:?} must be finite and > 0"
        )));
    }
    if cameras.views.is_empty() {
        return Err(bad("no views".into()));
    }
    for (i, v) in cameras.views.iter().enumerate() {
        check_record(&cameras_path, i, v)?;
    }
    for kind in IMAGE_DIRS {
        let sub = dir.join(kind);
        let entries = match fs::read_dir(&sub) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(DatasetError::Missing { path: sub });
            }
            Err(cause) => return Err(DatasetError::Io { path: sub, cause }),
        };
        let mut found = 0;
        for entry in entries {
            let entry = entry.map_err(io_err(&sub))?;
            if entry.path().extension().is_some_and(|e| e == "png") {
                found += 1;
            }
        }
        if found != cameras.views.len() {
            return Err(DatasetError::ViewCountMismatch {
                path: sub,
                expected: cameras.views.len(),
                found,
            });
        }
    }
    let known: Vec<u16> = scene.objects.iter().map(|o| o.instance_id).collect();
    let frames = cameras
        .views
        .par_iter()
        .map(|v| read_frame(dir, v, &known, scales))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(CapturedScene { scene, frames })
}

fn read_frame(
    dir: &Path,
    v: &ViewRecord,
    known: &[u16],
    [depth_scale_m, gt_depth_scale_m]: [f32; 2],
) -> Result<Frame, DatasetError> {
    let size = (v.intrinsics.width, v.intrinsics.height);
    let path = |name: &str| dir.join(name);
    let rgb = read_png(&path(&v.rgb), ColorType::Rgb8, size)?.into_rgb8();
    let depth = read_png(&path(&v.depth), ColorType::L16, size)?.into_luma16();
    let gt = read_png(&path(&v.gt_depth), ColorType::L16, size)?.into_luma16();
    let inst_path = path(&v.instance);
    let inst = read_png(&inst_path, ColorType::L16, size)?.into_luma16();
    let normal = read_png(&path(&v.normal), ColorType::Rgb8, size)?.into_rgb8();
    let instance: Vec<u16> = inst.into_raw();
    if let Some(bad) = instance
        .iter()
        .find(|&&id| id != BACKGROUND_INSTANCE && !known.contains(&id))
    {
        return Err(DatasetError::Invalid {
            path: inst_path,
            reason: format!("instance id {bad} is not an object of scene.json"),
        });
    }
    Ok(Frame {
        camera: CameraView {
            index: v.index,
            role: v.role,
            intrinsics: v.intrinsics,
            world_from_camera: from_row_major(v.world_from_camera),
            wrist_joints_rad: v.wrist_joints_rad,
        },
        rgb: rgb.pixels().map(|p| p.0).collect(),
        depth_m: depth
            .into_raw()
            .into_iter()
            .map(|d| f32::from(d) * depth_scale_m)
            .collect(),
        gt_depth_m: gt
            .into_raw()
            .into_iter()
            .map(|d| f32::from(d) * gt_depth_scale_m)
            .collect(),
        instance,
        normal_world: normal.pixels().map(|p| decode_normal(p.0)).collect(),
    })
}
