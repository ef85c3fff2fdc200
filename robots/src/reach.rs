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

/// Whether and how the arm puts its wrist camera at a pose in one scene: the IK solutions
/// of `world_from_flange = world_from_camera * flange_from_camera^-1` within the joint limits,
/// nearest the home configuration first, and the first whose links (gripper open) touch
/// neither the table nor an object. Built once per scene; [`WristReach::joints`] is the
/// predicate [`scenes::rig::RigConfig::reachable_views`] takes.
pub struct WristReach<'a> {
    model: &'a RobotModel,
    obstacles: Obstacles,
    camera_from_flange: DMat4,
    home: Joints,
}

impl<'a> WristReach<'a> {
    /// The arm `model` (homed as `cfg` says) in `scene`.
    pub fn new(
        model: &'a RobotModel,
        scene: &Scene,
        catalogue: &scenes::Catalogue,
        cfg: &ExecConfig,
    ) -> Self {
        Self {
            model,
            obstacles: Obstacles::from_scene(scene, catalogue),
            camera_from_flange: model.flange_from_camera().inverse(),
            home: home_joints(model, cfg).unwrap_or([0.0; 6]),
        }
    }

    /// Joint angles (rad) that put the camera at `view`'s pose without collision, nearest
    /// home among such solutions; `None` when there is none.
    pub fn joints(&self, view: &CameraView) -> Option<[f64; 6]> {
        ik::inverse_sorted(&self.flange_pose(view), &self.home, 1e-6)
            .into_iter()
            .find(|q| self.first_contact(q).is_none())
    }

    fn flange_pose(&self, view: &CameraView) -> DMat4 {
        let c = view.world_from_camera.to_cols_array().map(f64::from);
        crate::model::orthonormalised(DMat4::from_cols_array(&c)) * self.camera_from_flange
    }

    fn first_contact(&self, q: &Joints) -> Option<String> {
        collision::contacts(
            self.model,
            &self.obstacles,
            q,
            0.0,
            LinkSet::All,
            0.0,
            &|_| false,
        )
        .first()
        .map(|c| format!("{} ({}) against {:?}", c.link, c.element, c.obstacle))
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
    let reach = WristReach::new(model, scene, catalogue, cfg);
    views
        .iter()
        .map(|v| {
            let joints = ik::inverse_nearest(&reach.flange_pose(v), &reach.home, 1e-6);
            ViewReach {
                view: v.index,
                joints_rad: joints,
                collision: joints.and_then(|q| reach.first_contact(&q)),
            }
        })
        .collect()
}
