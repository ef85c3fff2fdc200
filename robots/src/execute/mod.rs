//! Grasp execution: plan with the UR5 kinematics, check the arm kinematically with parry,
//! simulate the gripper and the scene through a physics backend ([`crate::physics`]; rapier
//! by default), and score the trial.
//!
//! - [`config`]: [`ExecConfig`], the physics and protocol parameters (one flat set; its
//!   serde keys are the harness's `[execution]` section).
//! - [`planning`]: [`home_joints`] and the grasp plan (home -> pre-grasp -> approach -> lift).
//! - [`keyframe`]: [`Keyframe`], the snapshots of a trial at its phase boundaries.
//! - [`protocol`]: the trial protocol over [`GraspPhysics`](crate::physics::GraspPhysics)
//!   ([`execute_grasp`], [`check_grasp`], [`execute_first_feasible`], [`pick_and_place`]) and
//!   its outcomes ([`TrialOutcome`], [`FailureReason`], [`PlaceOutcome`]).
//!
//! Model (see `reference/grasp-sim.md` sections 4, 5, 9; the simulated gripper and scene are
//! described in [`crate::physics::rapier`]):
//! - The arm is kinematic and is not simulated: its links are checked against the table and
//!   the objects with parry along the whole path (home -> pre-grasp -> grasp), and the gripper
//!   follows the arm's forward kinematics (the backend moves it to the commanded flange pose
//!   every step).
//! - Objects are dynamic, one body each with their catalogue convex pieces, mass (spread
//!   over the pieces by the catalogue's fractions, else by volume) and friction; the table is
//!   fixed.
//!
//! The free motion home -> pre-grasp is planned, timed and collision-checked (every link,
//! target included) but not simulated: the simulation starts with the gripper at the
//! pre-grasp pose. The approach is checked for the arm against everything, for the gripper
//! against the table and the neighbours, and for the gripper against the target beyond
//! `target_penetration_tolerance_m`. The lift and the hold are not checked kinematically (the
//! gripper's contacts there are simulated; the arm moves up, away from the table).
//!
//! Phases: settle (pads open to the pre-grasp opening at the pre-grasp pose), approach along
//! the grasp's approach axis (straight tool line), close (pad targets ramp at the closing
//! speed), lift straight up, hold. Success: the target's centre of mass stays at least
//! `success_height_m` above its resting height for the whole hold and the target overlaps the
//! space between the pads at the end. Scored from body poses, never from raw contacts.

pub mod config;
pub mod keyframe;
pub mod planning;
pub mod protocol;

pub use config::{ExecConfig, MujocoCone, MujocoSettings};
pub use keyframe::{Keyframe, KeyframeObject, TrialPhase};
pub use planning::home_joints;
pub use protocol::{
    ExecError, FailureReason, PlaceOutcome, PlaceTarget, TrialOutcome, check_grasp,
    execute_first_feasible, execute_first_feasible_on, execute_grasp, execute_grasp_on,
    execute_grasp_with, pick_and_place, pick_and_place_on,
};
