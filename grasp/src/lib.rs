//! Grasps for a parallel-jaw gripper: the GraspNet / AnyGrasp grasp type.
//!
//! Frame convention (graspnetAPI): the grasp frame's x axis is the approach direction,
//! its y axis the closing direction (fingers at y = +-width/2), z = x cross y. The
//! translation is the centre between the finger pads.

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

/// One grasp, as a GraspNet `GraspGroup` row of 17 floats
/// (score, width, height, depth, rotation 3 x 3 row-major, translation, object id).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Grasp {
    /// Quality score, higher is better (unitless).
    pub score: f32,
    /// Opening width between the pads (m).
    pub width_m: f32,
    /// Finger height, the pad extent along the grasp z axis (m).
    pub height_m: f32,
    /// Insertion depth of the fingers past the translation along the approach (m).
    pub depth_m: f32,
    /// `world_from_grasp` rotation: column 0 approach (x), column 1 closing (y).
    pub rotation: Mat3,
    /// Grasp centre in the world frame (m).
    pub translation: Vec3,
    /// Object id the grasp is for (GraspNet: -1 when unknown).
    pub object_id: i32,
}

impl Grasp {
    /// Unit approach direction (world frame).
    pub fn approach(&self) -> Vec3 {
        self.rotation.x_axis
    }

    /// Unit closing direction (world frame), the line the pads move along.
    pub fn closing(&self) -> Vec3 {
        self.rotation.y_axis
    }
}
