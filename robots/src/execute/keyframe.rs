//! Keyframes of a simulated grasp trial: snapshots of the robot and the scene at the phase
//! boundaries of the protocol, for pictures of the trial.
//!
//! The protocol ([`super::protocol`]) records one [`Keyframe`] at the end of each phase it
//! simulates: [`TrialPhase::PreGrasp`] (simulation start, after the settle, gripper at the
//! pre-grasp pose), [`TrialPhase::Closed`] (end of the closing phase, after the close settle),
//! [`TrialPhase::Lifted`] (end of the lift) and [`TrialPhase::HoldEnd`] (end of the hold, or the
//! step the hold stopped at because the target fell). A trial that ends earlier (the pads closed
//! on nothing, the target was not lifted) simply lacks the later keyframes; a trial that fails
//! before the simulation (unreachable, colliding) has none. A pick-and-place's pick records
//! pre-grasp, closed and lifted (it has no hold). Recording only reads the backend
//! (`&self` queries), so it changes no simulated result.

use glam::{DMat4, Mat4};
use serde::{Deserialize, Serialize};

use crate::ik::Joints;
use crate::physics::{GraspPhysics, TrialObject};

/// The protocol phase a keyframe closes, in protocol order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialPhase {
    /// Simulation start: the settle at the pre-grasp pose with the pads at the pre-grasp
    /// opening is done.
    PreGrasp,
    /// The pads closed (end of the closing ramp and the close settle).
    Closed,
    /// End of the straight lift.
    Lifted,
    /// End of the hold (or the step it stopped at, when the target fell below the success height).
    HoldEnd,
}

impl TrialPhase {
    /// Every phase, protocol order.
    pub const ALL: [TrialPhase; 4] = [
        TrialPhase::PreGrasp,
        TrialPhase::Closed,
        TrialPhase::Lifted,
        TrialPhase::HoldEnd,
    ];

    /// A short label for pictures (`pre-grasp`, `closed`, `lifted`, `hold end`).
    pub fn label(self) -> &'static str {
        match self {
            TrialPhase::PreGrasp => "pre-grasp",
            TrialPhase::Closed => "closed",
            TrialPhase::Lifted => "lifted",
            TrialPhase::HoldEnd => "hold end",
        }
    }
}

/// One simulated object's pose in a keyframe.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct KeyframeObject {
    /// The scene's instance id of the object.
    pub instance_id: u16,
    /// Index of the object in the scene's object list (`Scene::objects`).
    pub scene_index: usize,
    /// The object's simulated frame, world (its `PlacedObject::world_from_object` at rest).
    pub world_from_object: Mat4,
}

/// A snapshot of a trial at the end of a phase.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Keyframe {
    /// The phase this keyframe ends.
    pub phase: TrialPhase,
    /// Simulated time since the trial world was loaded (s).
    pub simulated_secs: f64,
    /// Arm joints (rad, shoulder pan first) last commanded: the planned path the kinematic
    /// arm follows, at this time.
    pub arm_joints_rad: Joints,
    /// The simulated gripper (palm) frame, world (the `robotiq_base` link).
    pub world_from_gripper: DMat4,
    /// Simulated inward travel of the left and right pad from fully open (m).
    pub pad_travel_m: [f64; 2],
    /// Every simulated object at this time, scene order.
    pub objects: Vec<KeyframeObject>,
}

impl Keyframe {
    /// Reads a keyframe from the backend's current state; `objects` are the trial's objects
    /// in the backend's index order (the scene's order).
    pub(crate) fn record<B: GraspPhysics>(
        phys: &B,
        phase: TrialPhase,
        arm_joints_rad: &Joints,
        objects: &[TrialObject],
    ) -> Self {
        Self {
            phase,
            simulated_secs: phys.simulated_secs(),
            arm_joints_rad: *arm_joints_rad,
            world_from_gripper: phys.world_from_gripper(),
            pad_travel_m: phys.pad_travel_m(),
            objects: objects
                .iter()
                .enumerate()
                .map(|(i, o)| KeyframeObject {
                    instance_id: o.instance_id,
                    scene_index: i,
                    world_from_object: phys.world_from_object(i).as_mat4(),
                })
                .collect(),
        }
    }

    /// The pose of object `instance_id` in this keyframe, if it was simulated.
    pub fn world_from_object(&self, instance_id: u16) -> Option<Mat4> {
        self.objects
            .iter()
            .find(|o| o.instance_id == instance_id)
            .map(|o| o.world_from_object)
    }
}
