//! UR5 (CB3) with a Robotiq 2F-85: descriptions, kinematics and grasp execution over a
//! physics backend (rapier by default).
//!
//! - [`model`]: the URDF (`urdf/ur5_2f85.urdf`) loaded with urdf-rs, validated, forward kinematics.
//! - [`ik`]: the DH table, reference DH forward kinematics and the closed-form inverse.
//! - [`gripper`]: the 2F-85 geometry and actuation limits.
//! - [`collision`]: parry checks of the arm and gripper against the table and the objects.
//! - [`plan`]: grasp -> tool poses, straight tool paths by IK, timing within the speed limits.
//! - [`execute`]: [`execute::execute_grasp`] and [`execute::pick_and_place`]: config, planning,
//!   the trial protocol and its outcomes.
//! - [`physics`]: the physics seam, [`physics::GraspPhysics`], and its rapier backend
//!   [`physics::RapierPhysics`]; [`PhysicsBackend`] picks one.
//! - [`meshes`]: world-frame triangle meshes of the arm and gripper links, for pictures.
//! - [`reach`]: reachability of camera views as wrist-camera poses.

pub mod collision;
pub mod execute;
pub mod gripper;
pub mod ik;
pub mod meshes;
pub mod model;
pub mod physics;
pub mod plan;
pub mod reach;

pub use execute::{
    ExecConfig, ExecError, FailureReason, Keyframe, KeyframeObject, MujocoCone, MujocoSettings,
    PlaceOutcome, PlaceTarget, TrialOutcome, TrialPhase, check_grasp, execute_first_feasible,
    execute_first_feasible_on, execute_grasp, execute_grasp_on, execute_grasp_with, pick_and_place,
    pick_and_place_on,
};
pub use model::RobotModel;
pub use physics::PhysicsBackend;
