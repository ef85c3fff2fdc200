//! Grasps for a parallel-jaw gripper: the GraspNet / AnyGrasp grasp type, the Robotiq 2F-85
//! geometry, GraspGroup I/O, an AnyGrasp stand-in proposal generator that never reads surface
//! normals, and the normal-guided force-closure filter of GaussianGrasper (Sec. III-C-3).
//!
//! Frame convention (graspnetAPI): the grasp frame's x axis is the approach direction,
//! its y axis the closing direction (fingers at y = +-width/2), z = x cross y. The
//! translation is the centre between the finger pads.
//!
//! - [`gripper`]: 2F-85 collision volumes in the grasp frame.
//! - [`io`]: GraspGroup `.npy` and text files (17 floats per row).
//! - [`cloud`]: point clouds, boxes, voxel downsampling.
//! - [`mod@propose`]: the proposal generator (GPD-like sampling, collision and fit checks,
//!   normal-free scoring, grasp NMS).
//! - [`filter`]: contact estimation and the normal-guided filter.
//! - [`analytic`]: two-contact force closure with friction and contacts on a true mesh.
//! - [`draw`]: the paper's Fig. 5 style pictures.

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

pub mod analytic;
pub mod cloud;
pub mod draw;
pub mod filter;
pub mod gripper;
pub mod io;
pub mod propose;

pub use analytic::{Contact, force_closure};
pub use cloud::{Aabb, PointCloud};
pub use filter::{FilterConfig, FilterOutcome, NormalSource, Selection, normal_filter};
pub use gripper::GripperGeometry;
pub use io::{GraspIoError, NpyFloat, read_grasps, read_npy, read_text, write_npy, write_text};
pub use propose::{ProposalConfig, ProposalError, Proposals, propose};

/// Number of floats in one GraspNet `GraspGroup` row.
pub const GRASP_ROW_LEN: usize = 17;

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

    /// Grasp-frame coordinates of a world point (`grasp_from_world * p`).
    #[inline]
    pub fn to_grasp_frame(&self, p_world: Vec3) -> Vec3 {
        self.rotation.transpose() * (p_world - self.translation)
    }

    /// World coordinates of a grasp-frame point (`world_from_grasp * p`).
    #[inline]
    pub fn to_world(&self, p_grasp: Vec3) -> Vec3 {
        self.rotation * p_grasp + self.translation
    }

    /// The GraspNet row: score, width, height, depth, rotation row-major, translation,
    /// object id (as a float, exact for |id| < 2^24).
    pub fn to_row(&self) -> [f32; GRASP_ROW_LEN] {
        let r = self.rotation.transpose().to_cols_array(); // rows of `rotation`
        let t = self.translation;
        [
            self.score,
            self.width_m,
            self.height_m,
            self.depth_m,
            r[0],
            r[1],
            r[2],
            r[3],
            r[4],
            r[5],
            r[6],
            r[7],
            r[8],
            t.x,
            t.y,
            t.z,
            self.object_id as f32,
        ]
    }

    /// The grasp of a GraspNet row, without validation (see [`io::validate_row`]).
    pub fn from_row(row: &[f32; GRASP_ROW_LEN]) -> Self {
        let rows: [f32; 9] = std::array::from_fn(|i| row[4 + i]);
        Self {
            score: row[0],
            width_m: row[1],
            height_m: row[2],
            depth_m: row[3],
            rotation: Mat3::from_cols_array(&rows).transpose(),
            translation: Vec3::new(row[13], row[14], row[15]),
            object_id: row[16] as i32,
        }
    }

    /// Angle between two grasp orientations (rad), taking the 2-finger symmetry (a half
    /// turn about the approach) into account.
    pub fn rotation_distance_rad(&self, other: &Grasp) -> f32 {
        let angle = |a: Mat3, b: Mat3| {
            let m = a.transpose() * b;
            let trace = m.x_axis.x + m.y_axis.y + m.z_axis.z;
            ((trace - 1.0) * 0.5).clamp(-1.0, 1.0).acos()
        };
        let flipped = Mat3::from_cols(
            other.rotation.x_axis,
            -other.rotation.y_axis,
            -other.rotation.z_axis,
        );
        angle(self.rotation, other.rotation).min(angle(self.rotation, flipped))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_is_graspnet_row_major() {
        let rotation = Mat3::from_cols(Vec3::Z, Vec3::X, Vec3::Y);
        let g = Grasp {
            score: 0.5,
            width_m: 0.04,
            height_m: 0.02,
            depth_m: 0.02,
            rotation,
            translation: Vec3::new(1.0, 2.0, 3.0),
            object_id: 7,
        };
        let row = g.to_row();
        // Row-major: the first three are rotation row 0 = (x_axis.x, y_axis.x, z_axis.x).
        assert_eq!(&row[4..7], &[0.0, 1.0, 0.0]);
        assert_eq!(&row[7..10], &[0.0, 0.0, 1.0]);
        assert_eq!(&row[10..13], &[1.0, 0.0, 0.0]);
        assert_eq!(Grasp::from_row(&row), g);
        assert_eq!(g.approach(), Vec3::Z);
        let p = Vec3::new(0.3, -0.2, 0.1);
        assert!((g.to_world(g.to_grasp_frame(p)) - p).length() < 1e-6);
    }

    #[test]
    fn rotation_distance_is_symmetric_under_half_turn() {
        let g = Grasp {
            score: 1.0,
            width_m: 0.04,
            height_m: 0.02,
            depth_m: 0.02,
            rotation: Mat3::IDENTITY,
            translation: Vec3::ZERO,
            object_id: -1,
        };
        let mut h = g;
        h.rotation = Mat3::from_rotation_x(std::f32::consts::PI);
        assert!(g.rotation_distance_rad(&h) < 1e-3);
        h.rotation = Mat3::from_rotation_x(0.5);
        assert!((g.rotation_distance_rad(&h) - 0.5).abs() < 1e-4);
    }
}
