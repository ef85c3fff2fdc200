//! Pinhole cameras (OpenCV convention: x right, y down, z forward) and view roles.

use glam::{Mat4, Vec3};
use serde::{Deserialize, Serialize};

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length along x (px).
    pub fx: f32,
    /// Focal length along y (px).
    pub fy: f32,
    /// Principal point x (px).
    pub cx: f32,
    /// Principal point y (px).
    pub cy: f32,
}

impl Intrinsics {
    /// The RealSense D455 colour intrinsics at 640 x 480 used by the paper's capture:
    /// fx 385.86, fy 385.38, cx 325.68, cy 243.56 (px).
    pub fn d455_640x480() -> Self {
        Self {
            width: 640,
            height: 480,
            fx: 385.86,
            fy: 385.38,
            cx: 325.68,
            cy: 243.56,
        }
    }

    /// The same camera at another resolution: focal lengths and principal point scale
    /// with width and height independently.
    pub fn scaled_to(&self, width: u32, height: u32) -> Self {
        let sx = width as f32 / self.width as f32;
        let sy = height as f32 / self.height as f32;
        Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
        }
    }

    /// Projects a camera-frame point to pixel coordinates `(u, v)`; `None` behind the camera.
    pub fn project(&self, point_in_camera: Vec3) -> Option<(f32, f32)> {
        if point_in_camera.z <= 0.0 {
            return None;
        }
        Some((
            self.fx * point_in_camera.x / point_in_camera.z + self.cx,
            self.fy * point_in_camera.y / point_in_camera.z + self.cy,
        ))
    }

    /// Back-projects pixel (u, v) (continuous, pixel centres at +0.5) at depth z (m) into the camera frame.
    pub fn unproject(&self, u: f32, v: f32, depth_m: f32) -> Vec3 {
        Vec3::new(
            (u - self.cx) / self.fx * depth_m,
            (v - self.cy) / self.fy * depth_m,
            depth_m,
        )
    }
}

/// What a view is used for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ViewRole {
    /// One of the 16 wrist-camera scan views the field is reconstructed from.
    Scan,
    /// One of the 5 views captured after a pick-and-place for the scene update.
    Update,
    /// A held-out evaluation view (never used for training).
    Eval,
}

/// A posed camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraView {
    /// Index of this view within its scene's rig (0-based, over all roles).
    pub index: u32,
    /// What the view is for.
    pub role: ViewRole,
    /// Pinhole intrinsics.
    pub intrinsics: Intrinsics,
    /// Camera-to-world rigid transform (OpenCV camera axes), 4 x 4.
    pub world_from_camera: Mat4,
    /// The UR5 joint angles (rad, base to wrist 3) that put the wrist camera at this pose
    /// without touching the table or an object, for views the arm takes
    /// ([`crate::rig::RigConfig::reachable_views`]: scan and update views); `None` for views
    /// placed without the arm (held-out eval views, test cameras). Default: `None`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wrist_joints_rad: Option<[f64; 6]>,
}

impl CameraView {
    /// World-to-camera rigid transform.
    pub fn camera_from_world(&self) -> Mat4 {
        self.world_from_camera.inverse()
    }

    /// Camera centre in the world frame (m).
    pub fn centre_world(&self) -> Vec3 {
        self.world_from_camera.w_axis.truncate()
    }
}
