//! Reachability of camera views as wrist-camera poses.

use glam::DMat4;
use scenes::{CameraView, Scene};
use serde::{Deserialize, Serialize};

use crate::collision::{self, LinkSet, Obstacles};
use crate::execute::{ExecConfig, home_joints};
use crate::ik::{self, Joints};
use crate::model::RobotModel;

/// Whether the arm can put its wrist camera at a view's pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViewReach {
    /// The view's index in its rig.
    pub view: u32,
    /// Joints (rad) that place the camera there, nearest the home configuration, within the
    /// limits; `None` when no IK solution exists.
    pub joints_rad: Option<[f64; 6]>,
    /// The first robot element that touches the table or an object there, if any.
    pub collision: Option<String>,
}

impl ViewReach {
    /// Reachable and collision-free.
    pub fn is_reachable(&self) -> bool {
        self.joints_rad.is_some() && self.collision.is_none()
    }
}

/// For each view: the IK solution of `world_from_flange = world_from_camera *
/// flange_from_camera^-1` nearest home, and a collision check of every link (gripper open)
/// against the scene's table and objects.
pub fn view_reachability(
    model: &RobotModel,
    scene: &Scene,
    catalogue: &scenes::Catalogue,
    views: &[CameraView],
    cfg: &ExecConfig,
) -> Vec<ViewReach> {
    let obstacles = Obstacles::from_scene(scene, catalogue);
    let camera_from_flange = model.flange_from_camera().inverse();
    let home: Joints = home_joints(model, cfg).unwrap_or([0.0; 6]);
    views
        .iter()
        .map(|v| {
            let c = v.world_from_camera.to_cols_array().map(f64::from);
            let world_from_camera = crate::model::orthonormalised(DMat4::from_cols_array(&c));
            let flange = world_from_camera * camera_from_flange;
            let joints = ik::inverse_nearest(&flange, &home, 1e-6);
            let collision = joints.and_then(|q| {
                collision::contacts(model, &obstacles, &q, 0.0, LinkSet::All, 0.0, &|_| false)
                    .first()
                    .map(|c| format!("{} ({}) against {:?}", c.link, c.element, c.obstacle))
            });
            ViewReach {
                view: v.index,
                joints_rad: joints,
                collision,
            }
        })
        .collect()
}
