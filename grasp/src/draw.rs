//! Pictures of proposals (the paper's Fig. 5): gripper outlines coloured by score, rejected
//! proposals dashed with a magenta cross at the centre, the chosen one thick, and contact normals.

use std::path::Path;

use glam::{Mat4, Vec2, Vec3};
use image::{Rgb, RgbImage};
use thiserror::Error;

use crate::Grasp;
use crate::filter::FilterVerdict;
use crate::gripper::GripperGeometry;

/// Pinhole camera with OpenCV axes (x right, y down, z forward).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pinhole {
    /// Focal length along x (px).
    pub fx: f32,
    /// Focal length along y (px).
    pub fy: f32,
    /// Principal point x (px).
    pub cx: f32,
    /// Principal point y (px).
    pub cy: f32,
    /// World to camera transform.
    pub camera_from_world: Mat4,
}

impl Pinhole {
    /// Pixel coordinates of a world point, `None` behind or on the camera plane.
    pub fn project(&self, p_world: Vec3) -> Option<Vec2> {
        let c = self.camera_from_world.transform_point3(p_world);
        (c.z > 1e-4)
            .then(|| Vec2::new(self.fx * c.x / c.z + self.cx, self.fy * c.y / c.z + self.cy))
    }
}

/// Drawing failed.
#[derive(Debug, Error)]
pub enum DrawError {
    /// Writing the PNG failed.
    #[error("{path}: {source}")]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: image::ImageError,
    },
}

/// Colour of the cross on a rejected proposal (magenta).
pub const REJECTED_COLOUR: Rgb<u8> = Rgb([255, 0, 255]);

/// Colour of the contact normals (blue).
pub const CONTACT_NORMAL_COLOUR: Rgb<u8> = Rgb([40, 120, 255]);

/// Score colour: red (low) through yellow to green (high), `t` in [0, 1].
pub fn score_colour(t: f32) -> Rgb<u8> {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let r = (2.0 * (1.0 - t)).min(1.0);
    let g = (2.0 * t).min(1.0);
    Rgb([(255.0 * r) as u8, (255.0 * g) as u8, 0])
}

/// Line style.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stroke {
    /// Solid, one pixel.
    Solid,
    /// Solid, three pixels.
    Thick,
    /// Dashed (4 on, 4 off), one pixel.
    Dashed,
}

/// Draws a 2D segment (pixel coordinates), clipped to the image.
pub fn draw_segment(image: &mut RgbImage, a: Vec2, b: Vec2, colour: Rgb<u8>, stroke: Stroke) {
    let len = a.distance(b);
    if !len.is_finite() || len > 1e5 {
        return;
    }
    let steps = len.ceil().max(1.0) as usize;
    let half = if stroke == Stroke::Thick { 1 } else { 0 };
    for s in 0..=steps {
        if stroke == Stroke::Dashed && (s / 4) % 2 == 1 {
            continue;
        }
        let p = a.lerp(b, s as f32 / steps as f32);
        for dy in -half..=half {
            for dx in -half..=half {
                let (x, y) = (p.x.round() as i64 + dx, p.y.round() as i64 + dy);
                if x >= 0 && y >= 0 && (x as u32) < image.width() && (y as u32) < image.height() {
                    image.put_pixel(x as u32, y as u32, colour);
                }
            }
        }
    }
}

fn draw_3d(
    image: &mut RgbImage,
    camera: &Pinhole,
    a: Vec3,
    b: Vec3,
    colour: Rgb<u8>,
    stroke: Stroke,
) {
    if let (Some(pa), Some(pb)) = (camera.project(a), camera.project(b)) {
        draw_segment(image, pa, pb, colour, stroke);
    }
}

/// Draws one grasp as the GraspNet-style outline: two fingers from the palm face to the
/// fingertips, the palm bar and an approach stub behind it, in the grasp's mid plane (z = 0).
pub fn draw_grasp(
    image: &mut RgbImage,
    camera: &Pinhole,
    grasp: &Grasp,
    geometry: &GripperGeometry,
    colour: Rgb<u8>,
    stroke: Stroke,
) {
    let half_w = 0.5 * grasp.width_m;
    let x_tip = grasp.depth_m;
    let x_palm = grasp.depth_m - geometry.finger_length_m;
    let p = |x: f32, y: f32| grasp.to_world(Vec3::new(x, y, 0.0));
    for side in [-1.0f32, 1.0] {
        draw_3d(
            image,
            camera,
            p(x_palm, side * half_w),
            p(x_tip, side * half_w),
            colour,
            stroke,
        );
    }
    draw_3d(
        image,
        camera,
        p(x_palm, -half_w),
        p(x_palm, half_w),
        colour,
        stroke,
    );
    draw_3d(
        image,
        camera,
        p(x_palm, 0.0),
        p(x_palm - 0.04, 0.0),
        colour,
        stroke,
    );
}

/// Draws the top `top_n` proposals (best first; colour by score relative to the drawn
/// range), marks rejected ones (verdict infeasible: dashed, with a magenta cross at the centre), the
/// chosen one thick, and the contact normals (blue, 2 cm) of the drawn proposals.
pub fn draw_proposals(
    image: &mut RgbImage,
    camera: &Pinhole,
    proposals: &[Grasp],
    verdicts: Option<&[FilterVerdict]>,
    chosen: Option<usize>,
    top_n: usize,
    geometry: &GripperGeometry,
) {
    let mut order: Vec<usize> = (0..proposals.len()).collect();
    order.sort_by(|a, b| {
        proposals[*b]
            .score
            .total_cmp(&proposals[*a].score)
            .then(a.cmp(b))
    });
    order.truncate(top_n);
    if let Some(c) = chosen.filter(|c| *c < proposals.len() && !order.contains(c)) {
        order.push(c);
    }
    let (lo, hi) = order
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), i| {
            (lo.min(proposals[*i].score), hi.max(proposals[*i].score))
        });
    // Draw worst first so the best lies on top.
    for &i in order.iter().rev() {
        let g = &proposals[i];
        let t = if hi > lo {
            (g.score - lo) / (hi - lo)
        } else {
            1.0
        };
        let verdict = verdicts.and_then(|v| v.get(i));
        let rejected = verdict.is_some_and(|v| !v.feasible);
        let stroke = if Some(i) == chosen {
            Stroke::Thick
        } else if rejected {
            Stroke::Dashed
        } else {
            Stroke::Solid
        };
        draw_grasp(image, camera, g, geometry, score_colour(t), stroke);
        if rejected && let Some(c) = camera.project(g.translation) {
            let magenta = REJECTED_COLOUR;
            draw_segment(
                image,
                c - Vec2::splat(4.0),
                c + Vec2::splat(4.0),
                magenta,
                Stroke::Solid,
            );
            draw_segment(
                image,
                c + Vec2::new(-4.0, 4.0),
                c + Vec2::new(4.0, -4.0),
                magenta,
                Stroke::Solid,
            );
        }
        if let Some(contacts) = verdict.and_then(|v| v.contacts) {
            for c in contacts {
                draw_3d(
                    image,
                    camera,
                    c.point,
                    c.point + 0.02 * c.normal,
                    CONTACT_NORMAL_COLOUR,
                    Stroke::Solid,
                );
            }
        }
    }
}

/// Writes an image as PNG.
pub fn save_png(image: &RgbImage, path: &Path) -> Result<(), DrawError> {
    image
        .save_with_format(path, image::ImageFormat::Png)
        .map_err(|source| DrawError::Write {
            path: path.to_path_buf(),
            source,
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::FilterVerdict;
    use glam::Mat3;

    /// A camera 0.5 m above the origin looking straight down (OpenCV: z forward = world -z,
    /// x right = world x, y down = world -y).
    fn down_camera() -> Pinhole {
        let world_from_camera = Mat4::from_cols(
            Vec3::X.extend(0.0),
            (-Vec3::Y).extend(0.0),
            (-Vec3::Z).extend(0.0),
            Vec3::new(0.0, 0.0, 0.5).extend(1.0),
        );
        Pinhole {
            fx: 400.0,
            fy: 400.0,
            cx: 160.0,
            cy: 120.0,
            camera_from_world: world_from_camera.inverse(),
        }
    }

    fn grasp_at(x: f32, score: f32) -> Grasp {
        let a = -Vec3::Z;
        let y = Vec3::X;
        Grasp {
            score,
            width_m: 0.05,
            height_m: 0.022,
            depth_m: 0.02,
            rotation: Mat3::from_cols(a, y, a.cross(y)),
            translation: Vec3::new(x, 0.0, 0.05),
            object_id: 0,
        }
    }

    #[test]
    fn projection_follows_opencv_axes() {
        let cam = down_camera();
        let p = cam.project(Vec3::new(0.0, 0.0, 0.0)).unwrap();
        assert!((p - Vec2::new(160.0, 120.0)).length() < 1e-3);
        // World +x is image right; world +y is image up (smaller v).
        let px = cam.project(Vec3::new(0.05, 0.0, 0.0)).unwrap();
        assert!((px.x - 200.0).abs() < 1e-3 && (px.y - 120.0).abs() < 1e-3);
        let py = cam.project(Vec3::new(0.0, 0.05, 0.0)).unwrap();
        assert!(py.y < 120.0);
        assert!(cam.project(Vec3::new(0.0, 0.0, 1.0)).is_none());
    }

    #[test]
    fn proposals_are_drawn_coloured_marked_and_saved() {
        let cam = down_camera();
        let geometry = GripperGeometry::ROBOTIQ_2F85;
        let grasps = [grasp_at(0.0, 0.9), grasp_at(-0.1, 0.1)];
        let verdicts = [
            FilterVerdict {
                contacts: None,
                angle_sum_rad: Some(0.1),
                feasible: true,
            },
            FilterVerdict {
                contacts: None,
                angle_sum_rad: Some(2.0),
                feasible: false,
            },
        ];
        let mut image = RgbImage::new(320, 240);
        draw_proposals(
            &mut image,
            &cam,
            &grasps,
            Some(&verdicts),
            Some(0),
            5,
            &geometry,
        );
        // A point on the best grasp's +y finger (x = depth, the fingertip).
        let tip = cam
            .project(grasps[0].to_world(Vec3::new(0.02, 0.025, 0.0)))
            .unwrap();
        let px = image.get_pixel(tip.x.round() as u32, tip.y.round() as u32);
        assert_eq!(*px, score_colour(1.0), "best grasp drawn green");
        // The rejected grasp has a magenta cross at its centre.
        let c = cam.project(grasps[1].translation).unwrap();
        assert_eq!(
            *image.get_pixel(c.x.round() as u32, c.y.round() as u32),
            Rgb([255, 0, 255])
        );
        let drawn = image.pixels().filter(|p| p.0 != [0, 0, 0]).count();
        assert!(drawn > 100, "{drawn} pixels drawn");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fig5.png");
        save_png(&image, &path).unwrap();
        let back = image::open(&path).unwrap().to_rgb8();
        assert_eq!(back, image);
        assert!(save_png(&image, &dir.path().join("missing/dir/x.png")).is_err());
    }
}
