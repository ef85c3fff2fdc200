//! UR5 (CB3) with a Robotiq 2F-85: descriptions, kinematics and grasp execution in rapier.
//!
//! - [`model`]: the URDF (`urdf/ur5_2f85.urdf`) loaded with urdf-rs, validated, forward kinematics.
//! - [`ik`]: the DH table, reference DH forward kinematics and the closed-form inverse.
//! - [`gripper`]: the 2F-85 geometry and actuation limits.

pub mod collision;
pub mod execute;
pub mod gripper;
pub mod ik;
pub mod model;
pub mod plan;
pub mod reach;
