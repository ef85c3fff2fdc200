//! Frame helpers: cameras for the rasterizer, training-resolution copies of frames, and the
//! normal-loss target computed from the MEASURED depth.

use glam::{Mat3, Vec3};
use scenes::camera::CameraView;
use scenes::frame::Frame;
use splat::Camera;

use crate::error::{GrasperError, Result};

/// The rasterizer camera of a view at its own resolution.
pub fn camera_of(view: &CameraView) -> Camera {
    let i = view.intrinsics;
    Camera::from_world_from_camera(
        i.width,
        i.height,
        [i.fx, i.fy, i.cx, i.cy],
        view.world_from_camera,
    )
}

/// The same camera with every pixel dimension divided by `factor` (intrinsics scaled).
pub fn camera_downsampled(view: &CameraView, factor: u32) -> Camera {
    let i = view.intrinsics;
    let s = i.scaled_to(i.width / factor, i.height / factor);
    Camera::from_world_from_camera(
        s.width,
        s.height,
        [s.fx, s.fy, s.cx, s.cy],
        view.world_from_camera,
    )
}

/// Checks that a frame's buffers match its intrinsics; the error names the view.
pub fn check_frame(frame: &Frame) -> Result<()> {
    let (w, h) = (frame.width(), frame.height());
    let n = w as usize * h as usize;
    let bad = |what: &str, len: usize| GrasperError::InvalidInput {
        input: format!("view {}", frame.camera.index),
        problem: format!("{what} has {len} values, the {w} x {h} image needs {n}"),
    };
    if n == 0 {
        return Err(GrasperError::InvalidInput {
            input: format!("view {}", frame.camera.index),
            problem: "empty image".into(),
        });
    }
    if frame.rgb.len() != n {
        return Err(bad("rgb", frame.rgb.len()));
    }
    if frame.depth_m.len() != n {
        return Err(bad("depth_m", frame.depth_m.len()));
    }
    if frame.instance.len() != n {
        return Err(bad("instance", frame.instance.len()));
    }
    Ok(())
}

/// A frame at training resolution: colour in [0, 1] `[P, 3]`, measured depth (m, 0 = invalid)
/// and the normal target from that depth.
#[derive(Clone, Debug)]
pub struct TrainView {
    /// The rasterizer camera at training resolution.
    pub camera: Camera,
    /// `[P, 3]` colour in [0, 1].
    pub rgb: Vec<f32>,
    /// `[P]` measured depth (m), 0 where invalid.
    pub depth_m: Vec<f32>,
    /// `[P, 3]` world-frame unit normal of the measured depth, facing the camera.
    pub normal_world: Vec<f32>,
    /// `[P]` whether the normal target is valid.
    pub normal_valid: Vec<bool>,
}

impl TrainView {
    /// Downsamples `frame` by the integer `factor` (box-filtered colour; depth averaged over a
    /// block only when every sample is valid and they span less than 2 cm, else invalid) and
    /// computes the normal target.
    pub fn new(frame: &Frame, factor: u32, max_depth_m: f32) -> Result<Self> {
        check_frame(frame)?;
        let f = factor.max(1) as usize;
        let (w, h) = (frame.width() as usize, frame.height() as usize);
        let (tw, th) = (w / f, h / f);
        if tw < 3 || th < 3 {
            return Err(GrasperError::InvalidConfig {
                name: "train_downsample",
                problem: format!("factor {factor} leaves a {tw} x {th} image"),
            });
        }
        let mut rgb = vec![0.0f32; tw * th * 3];
        let mut depth_m = vec![0.0f32; tw * th];
        let inv = 1.0 / (f * f) as f32;
        for y in 0..th {
            for x in 0..tw {
                let (mut acc, mut dsum, mut dmin, mut dmax, mut ok) =
                    ([0.0f32; 3], 0.0f32, f32::INFINITY, 0.0f32, true);
                for yy in y * f..(y + 1) * f {
                    for xx in x * f..(x + 1) * f {
                        let p = yy * w + xx;
                        for (a, c) in acc.iter_mut().zip(frame.rgb[p]) {
                            *a += f32::from(c) / 255.0;
                        }
                        let d = frame.depth_m[p];
                        if !(d.is_finite() && d > 0.0 && d <= max_depth_m) {
                            ok = false;
                        } else {
                            dsum += d;
                            dmin = dmin.min(d);
                            dmax = dmax.max(d);
                        }
                    }
                }
                let t = y * tw + x;
                for c in 0..3 {
                    rgb[3 * t + c] = acc[c] * inv;
                }
                if ok && dmax - dmin < 0.02 {
                    depth_m[t] = dsum * inv;
                }
            }
        }
        let camera = camera_downsampled(&frame.camera, factor.max(1));
        let (normal_world, normal_valid) = depth_normals(&camera, &depth_m);
        Ok(Self {
            camera,
            rgb,
            depth_m,
            normal_world,
            normal_valid,
        })
    }
}

/// World-frame normals of a depth map by central differences of the back-projected points
/// (`(P(u, v+1) - P(u, v-1)) x (P(u+1, v) - P(u-1, v))`, oriented toward the camera), valid
/// where the pixel and its four neighbours have depth and the neighbours lie within 5 % of its
/// depth (no differences across depth edges).
pub fn depth_normals(camera: &Camera, depth_m: &[f32]) -> (Vec<f32>, Vec<bool>) {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut normals = vec![0.0f32; w * h * 3];
    let mut valid = vec![false; w * h];
    let rot: Mat3 = Mat3::from_mat4(camera.world_from_camera());
    let point = |u: usize, v: usize, z: f32| {
        Vec3::new(
            (u as f32 + 0.5 - camera.cx) / camera.fx * z,
            (v as f32 + 0.5 - camera.cy) / camera.fy * z,
            z,
        )
    };
    for v in 1..h.saturating_sub(1) {
        for u in 1..w.saturating_sub(1) {
            let p = v * w + u;
            let z = depth_m[p];
            if z <= 0.0 {
                continue;
            }
            let nb = [p - 1, p + 1, p - w, p + w];
            if nb
                .iter()
                .any(|&q| depth_m[q] <= 0.0 || (depth_m[q] - z).abs() > 0.05 * z)
            {
                continue;
            }
            let dx = point(u + 1, v, depth_m[p + 1]) - point(u - 1, v, depth_m[p - 1]);
            let dy = point(u, v + 1, depth_m[p + w]) - point(u, v - 1, depth_m[p - w]);
            let Some(mut n) = dy.cross(dx).try_normalize() else {
                continue;
            };
            if n.dot(point(u, v, z)) > 0.0 {
                n = -n;
            }
            let nw = rot * n;
            normals[3 * p..3 * p + 3].copy_from_slice(&nw.to_array());
            valid[p] = true;
        }
    }
    (normals, valid)
}

/// Colour of a frame as `[P, 3]` floats in [0, 1].
pub fn rgb_f32(frame: &Frame) -> Vec<f32> {
    frame
        .rgb
        .iter()
        .flat_map(|c| c.iter().map(|v| f32::from(*v) / 255.0))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Mat4;

    #[test]
    fn normals_of_a_tilted_plane_face_the_camera() {
        // Camera at the origin looking along +z (identity pose); plane z = 1 + 0.2 x.
        let cam = Camera::from_world_from_camera(40, 30, [30.0, 30.0, 20.0, 15.0], Mat4::IDENTITY);
        let mut depth = vec![0.0f32; 40 * 30];
        for v in 0..30 {
            for u in 0..40 {
                // Ray (a, b, 1) hits z = 1 + 0.2 x with x = a z: z = 1 / (1 - 0.2 a).
                let a = (u as f32 + 0.5 - 20.0) / 30.0;
                depth[v * 40 + u] = 1.0 / (1.0 - 0.2 * a);
            }
        }
        let (n, valid) = depth_normals(&cam, &depth);
        let expect = Vec3::new(0.2, 0.0, -1.0).normalize();
        let p = 15 * 40 + 20;
        assert!(valid[p]);
        let got = Vec3::from_slice(&n[3 * p..3 * p + 3]);
        assert!(
            got.dot(expect) > 0.999,
            "normal {got:?}, expected {expect:?}"
        );
        assert!(!valid[0], "border pixels have no central difference");
    }
}
