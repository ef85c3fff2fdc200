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

#[cfg(test)]
mod tests {
    use glam::{Mat3, Vec3};
    use grasp::Grasp;
    use scenes::{Catalogue, PlacedObject, Scene};

    use super::*;
    use crate::execute::{ExecConfig, FailureReason, execute_grasp};
    use crate::gripper;

    const BLOCK_AT: Vec3 = Vec3::new(0.45, 0.0, 0.0);

    /// The 5 cm toy block made 0.2 kg (as `tests/physics.rs`), alone on the standard table,
    /// with a second block beside it.
    fn block_scene() -> (Catalogue, Scene) {
        let mut catalogue = Catalogue::standard();
        if let Some(b) = catalogue.types.iter_mut().find(|t| t.name == "toy block") {
            b.mass_kg = 0.2;
        }
        let objects = [BLOCK_AT, BLOCK_AT + Vec3::new(0.0, 0.15, 0.0)]
            .iter()
            .zip(1..)
            .map(|(p, id)| PlacedObject {
                instance_id: id,
                type_name: "toy block".into(),
                world_from_object: Mat4::from_translation(*p),
            })
            .collect();
        let scene = Scene {
            name: "keyframe-block".into(),
            seed: 0,
            table: scenes::generate::standard_table(),
            objects,
        };
        (catalogue, scene)
    }

    /// A top-down grasp (approach -z, closing along y) centred at `centre`.
    fn top_down(centre: Vec3) -> Grasp {
        Grasp {
            score: 1.0,
            width_m: 0.05,
            height_m: 0.022,
            depth_m: 0.02,
            rotation: Mat3::from_cols(Vec3::NEG_Z, Vec3::Y, Vec3::X),
            translation: centre,
            object_id: 1,
        }
    }

    #[test]
    fn keyframes_of_a_success_come_in_phase_order_with_the_block_lifted() {
        let (catalogue, scene) = block_scene();
        let cfg = ExecConfig::default();
        let g = top_down(BLOCK_AT + Vec3::Z * 0.025);
        let o = execute_grasp(&scene, &catalogue, 1, &g, &cfg).unwrap();
        assert!(o.success, "{o:?}");
        let phases: Vec<TrialPhase> = o.keyframes.iter().map(|k| k.phase).collect();
        assert_eq!(phases, TrialPhase::ALL);
        for w in o.keyframes.windows(2) {
            assert!(w[0].simulated_secs <= w[1].simulated_secs, "{w:?}");
        }
        let [pre, closed, lifted, end] = [0, 1, 2, 3].map(|i| &o.keyframes[i]);
        assert!(pre.simulated_secs >= cfg.settle_secs - 1e-9);
        assert_eq!(end.simulated_secs as f32, o.simulated_secs);
        // Every object, scene order; the target up by the lift, the other one in place.
        for k in &o.keyframes {
            let ids: Vec<u16> = k.objects.iter().map(|x| x.instance_id).collect();
            assert_eq!(ids, [1, 2]);
            assert_eq!(k.objects[1].scene_index, 1);
        }
        let z = |k: &Keyframe, id| k.world_from_object(id).unwrap().w_axis.z;
        assert!(
            z(lifted, 1) - z(pre, 1) > 0.1,
            "{} {}",
            z(pre, 1),
            z(lifted, 1)
        );
        assert!((z(end, 2) - z(pre, 2)).abs() < 1e-3);
        // The pads closed on the 5 cm block, the gripper went up with it.
        assert!(pre.pad_travel_m[0] < closed.pad_travel_m[0]);
        assert!(closed.pad_travel_m[0] < gripper::PAD_TRAVEL_M - 0.0015);
        assert!(lifted.world_from_gripper.w_axis.z - closed.world_from_gripper.w_axis.z > 0.1);
        assert_eq!(end.arm_joints_rad, lifted.arm_joints_rad);
        assert_eq!(Some(closed.arm_joints_rad), o.grasp_joints_rad);
        // Deterministic, keyframes included (wall time aside).
        let again = execute_grasp(&scene, &catalogue, 1, &g, &cfg).unwrap();
        assert_eq!(again.keyframes, o.keyframes);
    }

    #[test]
    fn keyframes_stop_where_the_trial_ended() {
        let (catalogue, scene) = block_scene();
        let cfg = ExecConfig::default();
        // Closing on air above the block: a miss after the close, no lift.
        let air = top_down(BLOCK_AT + Vec3::Z * 0.2);
        let o = execute_grasp(&scene, &catalogue, 1, &air, &cfg).unwrap();
        assert_eq!(o.failure, Some(FailureReason::Missed), "{o:?}");
        let phases: Vec<TrialPhase> = o.keyframes.iter().map(|k| k.phase).collect();
        assert_eq!(phases, [TrialPhase::PreGrasp, TrialPhase::Closed]);
        // Out of reach: a planning failure, nothing simulated, no keyframes.
        let far = top_down(Vec3::new(1.5, 0.0, 0.025));
        let o = execute_grasp(&scene, &catalogue, 1, &far, &cfg).unwrap();
        assert_eq!(o.failure, Some(FailureReason::IkUnreachable), "{o:?}");
        assert!(o.keyframes.is_empty());
    }
}
