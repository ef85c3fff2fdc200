//! The physics seam of grasp execution: the [`GraspPhysics`] trait that the grasp protocol
//! (`crate::execute`) drives, the backend-neutral description of what a trial world holds
//! ([`TrialSetup`], [`TrialObject`]), and the [`PhysicsBackend`] choice.
//!
//! - [`rapier`]: [`RapierPhysics`], the default backend.
//! - `mujoco` (cargo feature `mujoco`): `MujocoPhysics`, MuJoCo 3.17.0 through `mujoco-rs`,
//!   the cross-check engine (`bench run --physics mujoco|both`).
//!
//! A backend owns the simulated world of one trial: the table, the scene's objects and the
//! gripper (palm and two pads). The arm is never simulated: the protocol commands the
//! flange pose every step and the backend makes the gripper follow it. Everything the
//! protocol scores with (object poses, centres of mass, pad travel, the gripper pose) is read
//! back through the trait, so a backend is free in how it models contacts and actuation, as
//! long as it documents its model.

#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod rapier;

use glam::{DMat4, DVec3, Mat4, Vec3};
use scenes::Table;
use serde::{Deserialize, Serialize};

use crate::execute::{ExecConfig, ExecError};
use crate::gripper;
use crate::ik::Joints;
use crate::model::RobotModel;
use crate::plan::JointPath;

#[cfg(feature = "mujoco")]
pub use mujoco::MujocoPhysics;
pub use rapier::RapierPhysics;

/// Which physics backend simulates the grasp (serde and the command line: kebab-case).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum PhysicsBackend {
    /// rapier 0.36 ([`RapierPhysics`]) (the default).
    #[default]
    Rapier,
    /// MuJoCo 3.17.0 (`MujocoPhysics`), only in a build with the `mujoco` feature.
    #[cfg(feature = "mujoco")]
    Mujoco,
}

impl PhysicsBackend {
    /// Every backend compiled in, in a fixed order.
    #[cfg(not(feature = "mujoco"))]
    pub const ALL: [PhysicsBackend; 1] = [PhysicsBackend::Rapier];
    /// Every backend compiled in, in a fixed order.
    #[cfg(feature = "mujoco")]
    pub const ALL: [PhysicsBackend; 2] = [PhysicsBackend::Rapier, PhysicsBackend::Mujoco];

    /// The kebab-case name (as serde writes it).
    pub fn name(self) -> &'static str {
        match self {
            PhysicsBackend::Rapier => "rapier",
            #[cfg(feature = "mujoco")]
            PhysicsBackend::Mujoco => "mujoco",
        }
    }

    /// Checks that the engine can run here (for MuJoCo: the library loaded at run time is
    /// the version the build binds); the error is one line.
    pub fn check_available(self) -> Result<(), String> {
        match self {
            PhysicsBackend::Rapier => Ok(()),
            #[cfg(feature = "mujoco")]
            PhysicsBackend::Mujoco => mujoco::check_library(),
        }
    }
}

/// One dynamic object of a trial, resolved from the scene and the catalogue.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialObject {
    /// The scene's instance id.
    pub instance_id: u16,
    /// Its catalogue type name (for error messages).
    pub type_name: String,
    /// Convex collision pieces as hull vertices (object frame, m).
    pub hulls: Vec<Vec<Vec3>>,
    /// Mass carried by each piece (kg), `[hulls]`.
    pub piece_masses_kg: Vec<f32>,
    /// Object-pad (and object-object) friction coefficient of the catalogue.
    pub friction: f32,
    /// Resting pose at the start of the trial.
    pub world_from_object: Mat4,
}

/// What a backend loads for one trial: the table, the objects (scene order; the backend's
/// object indices are indices into `objects`) and the gripper's start.
#[derive(Clone, Debug)]
pub struct TrialSetup<'a> {
    /// The scene's name (for error messages).
    pub scene_name: &'a str,
    /// The robot (gripper links, pad joints, flange-from-gripper transform).
    pub model: &'a RobotModel,
    /// The table (a fixed box whose top face is the table top).
    pub table: &'a Table,
    /// The objects, scene order.
    pub objects: &'a [TrialObject],
    /// Flange pose at the start (the gripper starts there, at rest).
    pub world_from_flange: DMat4,
    /// Inward travel of each pad from fully open at the start (m), also the pads' first
    /// position target.
    pub pad_travel_m: f64,
}

/// A simulated trial world: scene bodies plus the gripper, stepped at a fixed time step.
///
/// Object indices are indices into [`TrialSetup::objects`]. Every query reads the state after
/// the last [`GraspPhysics::step`]. Implementations must be deterministic: the same setup and
/// the same calls give the same results bit for bit.
pub trait GraspPhysics: Sized {
    /// Builds the world of one trial with the physics settings of `cfg` (time step, solver,
    /// contact softness, pad motor, grip force, table friction, object damping).
    ///
    /// Errors: [`ExecError::BadObject`] when an object has no usable collision piece.
    fn load(setup: &TrialSetup<'_>, cfg: &ExecConfig) -> Result<Self, ExecError>;

    /// The fixed time step (s).
    fn timestep_secs(&self) -> f64;

    /// Simulated time since [`GraspPhysics::load`] (s).
    fn simulated_secs(&self) -> f64;

    /// Sets the position target of both pads: inward travel from fully open (m), in
    /// [0, `gripper::PAD_TRAVEL_M`]. The pads move there with the configured stiffness,
    /// damping and force limit (the grip force); they stop on what they squeeze.
    fn set_pad_target_m(&mut self, travel_m: f64);

    /// Advances one time step with the gripper following the flange, commanded to
    /// `world_from_flange` at the end of the step.
    fn step(&mut self, world_from_flange: DMat4);

    /// The gripper (palm) frame, world.
    fn world_from_gripper(&self) -> DMat4;

    /// An object's frame, world.
    fn world_from_object(&self, index: usize) -> DMat4;

    /// An object's centre of mass, world (m).
    fn object_com_world_m(&self, index: usize) -> DVec3;

    /// An object's linear speed (m/s); infinite for an index out of range.
    fn object_speed_mps(&self, index: usize) -> f32;

    /// Current inward travel of the left and right pad from fully open (m), from the
    /// simulated pad poses.
    fn pad_travel_m(&self) -> [f64; 2];

    /// Why the simulation can no longer be trusted (non-finite state, a solver warning), the
    /// first time it happened; `None` while it is sound (always, for a backend that cannot
    /// tell). The protocol fails a trial with an instability as `unstable`.
    fn instability(&self) -> Option<String> {
        None
    }

    /// Opening between the pad faces (m), from [`GraspPhysics::pad_travel_m`].
    fn opening_m(&self) -> f64 {
        let t = self.pad_travel_m();
        (gripper::STROKE_M - t[0] - t[1]).max(0.0)
    }

    /// Follows a joint path (each step commands the flange pose of the path at the step's
    /// end time), calling `each` after every step; stops early when `each` returns false.
    /// Returns the joints last commanded.
    fn follow_path(
        &mut self,
        model: &RobotModel,
        path: &JointPath,
        mut each: impl FnMut(&mut Self) -> bool,
    ) -> Joints {
        let dt = self.timestep_secs();
        let steps = (path.duration_secs() / dt).ceil() as usize;
        let mut q = path.at(0.0);
        for k in 1..=steps {
            q = path.at(k as f64 * dt);
            self.step(model.flange_pose(&q));
            if !each(self) {
                break;
            }
        }
        q
    }

    /// Holds the arm at `q` for `secs` (rounded up to whole steps), calling `each` after
    /// every step; stops early when `each` returns false.
    fn hold(
        &mut self,
        model: &RobotModel,
        q: &Joints,
        secs: f64,
        mut each: impl FnMut(&mut Self) -> bool,
    ) {
        let flange = model.flange_pose(q);
        let steps = (secs / self.timestep_secs()).ceil() as usize;
        for _ in 0..steps {
            self.step(flange);
            if !each(self) {
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::PhysicsBackend;

    #[test]
    fn backend_names_are_kebab_case_and_rapier_is_the_default() {
        assert_eq!(PhysicsBackend::default(), PhysicsBackend::Rapier);
        for b in PhysicsBackend::ALL {
            let json = serde_json::to_string(&b).unwrap();
            assert_eq!(json, format!("\"{}\"", b.name()));
            assert_eq!(serde_json::from_str::<PhysicsBackend>(&json).unwrap(), b);
        }
    }
}
