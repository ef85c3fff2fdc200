//! Robotiq 2F-85 parallel-jaw geometry in the GraspNet grasp frame.
//!
//! Grasp frame (graspnetAPI): origin at the grasp centre between the pads, x = approach,
//! y = closing, z = x cross y (the pad height axis). The fingertips lie at `x = depth_m`
//! (GraspNet's depth: how far the fingers reach past the centre), the pads cover
//! `x in [depth - pad_length, depth]`, the fingers run back to the palm face at
//! `x = depth - finger_length`, and the palm box lies behind that face. The inner pad
//! faces are at `y = +-width/2`.
//!
//! Numbers: stroke 0-85 mm; pads 22 x 37.5 mm face (Menagerie's two 22 x 8 x 18.75 mm
//! boxes per finger), 8 mm thick. Finger length (palm face to tip, 60 mm) and the palm
//! box (50 x 101 x 75 mm) are approximations of the 2F-85 housing, sized to cover the
//! fingers at full opening; they are collision volumes, not visuals.

use glam::Vec3;
use parry3d::math::Pose;
use parry3d::shape::Cuboid;
use serde::{Deserialize, Serialize};

/// Parallel-jaw gripper dimensions (m). [`GripperGeometry::ROBOTIQ_2F85`] is the default.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GripperGeometry {
    /// Largest opening between the pads (m; 2F-85: 0.085).
    pub max_width_m: f32,
    /// Pad and finger thickness along the closing axis y (m; 2F-85: 0.008).
    pub finger_thickness_m: f32,
    /// Pad extent along the grasp z axis, GraspNet's `height` (m; 2F-85: 0.022).
    pub pad_height_m: f32,
    /// Pad extent along the approach axis x, from the fingertip back (m; 2F-85: 0.0375).
    pub pad_length_m: f32,
    /// Finger length from the palm face to the fingertip along x (m; default 0.060).
    pub finger_length_m: f32,
    /// Palm box extent along x behind the palm face (m; default 0.050).
    pub palm_depth_m: f32,
    /// Palm box extent along the closing axis y (m; default 0.101 = 85 mm + two fingers).
    pub palm_width_m: f32,
    /// Palm box extent along z (m; default 0.075, the housing diameter).
    pub palm_height_m: f32,
}

impl Default for GripperGeometry {
    fn default() -> Self {
        Self::ROBOTIQ_2F85
    }
}

/// An axis-aligned box in the grasp frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraspBox {
    /// Box centre in the grasp frame (m).
    pub centre_grasp: Vec3,
    /// Half extents along the grasp axes (m).
    pub half_extents_m: Vec3,
}

impl GraspBox {
    /// The box from its corners in the grasp frame.
    pub fn from_corners(min: Vec3, max: Vec3) -> Self {
        Self {
            centre_grasp: 0.5 * (min + max),
            half_extents_m: 0.5 * (max - min),
        }
    }

    /// Smallest corner (grasp frame, m).
    pub fn min(&self) -> Vec3 {
        self.centre_grasp - self.half_extents_m
    }

    /// Largest corner (grasp frame, m).
    pub fn max(&self) -> Vec3 {
        self.centre_grasp + self.half_extents_m
    }

    /// Whether a grasp-frame point is inside or on the box.
    #[inline]
    pub fn contains(&self, p_grasp: Vec3) -> bool {
        let d = (p_grasp - self.centre_grasp).abs();
        d.x <= self.half_extents_m.x && d.y <= self.half_extents_m.y && d.z <= self.half_extents_m.z
    }

    /// Euclidean distance from a grasp-frame point to the box (0 inside) (m).
    #[inline]
    pub fn distance(&self, p_grasp: Vec3) -> f32 {
        ((p_grasp - self.centre_grasp).abs() - self.half_extents_m)
            .max(Vec3::ZERO)
            .length()
    }

    /// The box as a parry shape with its pose in the grasp frame (`grasp_from_box`).
    pub fn to_parry(&self) -> (Pose, Cuboid) {
        (
            Pose::from_translation(self.centre_grasp),
            Cuboid::new(self.half_extents_m),
        )
    }

    /// The eight corners (grasp frame), bit i of the index selecting max along axis i.
    pub fn corners(&self) -> [Vec3; 8] {
        let (lo, hi) = (self.min(), self.max());
        std::array::from_fn(|i| {
            Vec3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            )
        })
    }
}

/// The gripper's collision volumes at one opening, in the grasp frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GripperVolumes {
    /// Finger on the -y side (its inner pad face at y = -width/2).
    pub left_finger: GraspBox,
    /// Finger on the +y side (its inner pad face at y = +width/2).
    pub right_finger: GraspBox,
    /// Palm box behind the fingers.
    pub palm: GraspBox,
}

impl GripperVolumes {
    /// The three boxes.
    pub fn boxes(&self) -> [GraspBox; 3] {
        [self.left_finger, self.right_finger, self.palm]
    }

    /// Whether a grasp-frame point lies inside any volume.
    #[inline]
    pub fn contains(&self, p_grasp: Vec3) -> bool {
        self.left_finger.contains(p_grasp)
            || self.right_finger.contains(p_grasp)
            || self.palm.contains(p_grasp)
    }

    /// Distance from a grasp-frame point to the nearest volume (0 inside) (m).
    #[inline]
    pub fn distance(&self, p_grasp: Vec3) -> f32 {
        self.left_finger
            .distance(p_grasp)
            .min(self.right_finger.distance(p_grasp))
            .min(self.palm.distance(p_grasp))
    }

    /// Radius of a sphere about the grasp centre that encloses every volume (m).
    pub fn bounding_radius_m(&self) -> f32 {
        self.boxes()
            .iter()
            .flat_map(|b| b.corners())
            .map(Vec3::length)
            .fold(0.0, f32::max)
    }
}

impl GripperGeometry {
    /// Robotiq 2F-85 (see the module docs for the sources and approximations).
    pub const ROBOTIQ_2F85: Self = Self {
        max_width_m: 0.085,
        finger_thickness_m: 0.008,
        pad_height_m: 0.022,
        pad_length_m: 0.0375,
        finger_length_m: 0.060,
        palm_depth_m: 0.050,
        palm_width_m: 0.101,
        palm_height_m: 0.075,
    };

    /// Collision volumes at opening `width_m` with the fingertips at `x = depth_m`.
    /// The width is clamped to `[0, max_width_m]`.
    pub fn volumes(&self, width_m: f32, depth_m: f32) -> GripperVolumes {
        let half_w = 0.5 * width_m.clamp(0.0, self.max_width_m);
        let half_h = 0.5 * self.pad_height_m;
        let x_tip = depth_m;
        let x_palm = depth_m - self.finger_length_m;
        let t = self.finger_thickness_m;
        GripperVolumes {
            left_finger: GraspBox::from_corners(
                Vec3::new(x_palm, -half_w - t, -half_h),
                Vec3::new(x_tip, -half_w, half_h),
            ),
            right_finger: GraspBox::from_corners(
                Vec3::new(x_palm, half_w, -half_h),
                Vec3::new(x_tip, half_w + t, half_h),
            ),
            palm: GraspBox::from_corners(
                Vec3::new(
                    x_palm - self.palm_depth_m,
                    -0.5 * self.palm_width_m,
                    -0.5 * self.palm_height_m,
                ),
                Vec3::new(x_palm, 0.5 * self.palm_width_m, 0.5 * self.palm_height_m),
            ),
        }
    }

    /// The region swept by the pads while closing from `width_m` (grasp frame): the
    /// points an object must have for the pads to hold it.
    pub fn closing_region(&self, width_m: f32, depth_m: f32) -> GraspBox {
        GraspBox::from_corners(
            Vec3::new(
                depth_m - self.pad_length_m,
                -0.5 * width_m,
                -0.5 * self.pad_height_m,
            ),
            Vec3::new(depth_m, 0.5 * width_m, 0.5 * self.pad_height_m),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d::query::PointQuery;

    #[test]
    fn boxes_agree_with_parry_point_queries() {
        let g = GripperGeometry::ROBOTIQ_2F85;
        let v = g.volumes(0.05, 0.02);
        let mut checked = 0;
        for i in 0..2000 {
            let f = |k: u32| ((i * 7919 + k * 104729) % 1000) as f32 / 1000.0 - 0.5;
            let p = Vec3::new(f(1) * 0.3, f(2) * 0.15, f(3) * 0.1);
            for b in v.boxes() {
                let (pose, cuboid) = b.to_parry();
                assert_eq!(b.contains(p), cuboid.contains_point(&pose, p), "{p:?}");
                let d = cuboid.distance_to_point(&pose, p, true);
                assert!(
                    (b.distance(p) - d).abs() < 1e-5,
                    "{p:?}: {} vs {d}",
                    b.distance(p)
                );
                checked += 1;
            }
        }
        assert_eq!(checked, 6000);
    }

    #[test]
    fn pads_sit_at_the_opening_and_fingertips_at_depth() {
        let g = GripperGeometry::ROBOTIQ_2F85;
        let v = g.volumes(0.04, 0.02);
        assert!((v.left_finger.max().y + 0.02).abs() < 1e-7);
        assert!((v.right_finger.min().y - 0.02).abs() < 1e-7);
        assert!((v.right_finger.max().x - 0.02).abs() < 1e-7);
        assert!((v.right_finger.half_extents_m.y * 2.0 - 0.008).abs() < 1e-7);
        // The palm face meets the fingers' back end.
        assert!((v.palm.max().x - v.left_finger.min().x).abs() < 1e-7);
        // Clamped to the stroke.
        let wide = g.volumes(0.2, 0.02);
        assert!((wide.right_finger.min().y - 0.0425).abs() < 1e-7);
        // A point between the pads is free, one on a pad is not.
        assert!(!v.contains(Vec3::new(0.0, 0.0, 0.0)));
        assert!(v.contains(Vec3::new(0.0, 0.022, 0.0)));
        assert!(v.bounding_radius_m() > 0.1);
    }
}
