//! [`ExecConfig`]: the execution parameters, physics (time step, solver, contacts, pad motor,
//! damping) and protocol (offsets, speeds, durations, success height, clearances) in one flat
//! struct whose serde keys are the harness's `[execution]` TOML section and `config.json`.

use serde::{Deserialize, Serialize};

use super::ExecError;
use crate::{gripper, ik};

/// Execution parameters; one set for every method (nothing is tuned per method).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ExecConfig {
    /// Physics time step (s) (default: 1/240; section 5: dt <= 1/240 holds without creep).
    pub timestep_secs: f64,
    /// Solver substeps per step, rapier `num_solver_iterations` (default: 4).
    pub substeps: usize,
    /// Contact softness natural frequency (Hz) (default: 120; rapier's 30 lets pads sink in).
    pub contact_frequency_hz: f64,
    /// Contact softness damping ratio (default: 10, rapier's).
    pub contact_damping_ratio: f64,
    /// Squeezing force of each pad, the motor force limit (N) (default: 40; the 2F-85 range is
    /// 20-235).
    pub grip_force_n: f64,
    /// Closing speed of each pad (m/s) (default: 0.05; the 2F-85 range is 0.02-0.15).
    pub closing_speed_mps: f64,
    /// Pad motor stiffness (N/m) (default: 1e4).
    pub pad_stiffness_npm: f64,
    /// Pad motor damping (N s/m) (default: 200).
    pub pad_damping_nspm: f64,
    /// Table-top friction coefficient, averaged with the object's (default: 0.6, as settling).
    pub table_friction: f64,
    /// Linear velocity damping of objects (1/s) (default: 0.2, as settling).
    pub object_linear_damping: f64,
    /// Angular velocity damping of objects (1/s) (default: 1.0, as settling).
    pub object_angular_damping: f64,
    /// Pre-grasp distance back along the approach (m) (default: 0.10).
    pub pregrasp_offset_m: f64,
    /// Extra opening beyond the grasp width before the approach (m) (default: 0.02; clamped to
    /// the 85 mm stroke).
    pub opening_margin_m: f64,
    /// Tool speed on the approach (m/s, peak) (default: 0.10).
    pub approach_speed_mps: f64,
    /// Lift height (m) (default: 0.12: the success criterion is 0.10 above rest, so a held
    /// object may sag 2 cm).
    pub lift_m: f64,
    /// Tool speed on the lift and other tool moves (m/s, peak) (default: 0.10).
    pub lift_speed_mps: f64,
    /// Hold time after the lift (s) (default: 3.0).
    pub hold_secs: f64,
    /// Time the scene settles before the approach (s) (default: 0.25).
    pub settle_secs: f64,
    /// Time after the pad targets reach closed before the lift (s) (default: 0.3).
    pub close_settle_secs: f64,
    /// Required height of the target's centre of mass above rest during the hold (m) (default: 0.10).
    pub success_height_m: f64,
    /// Clearance of arm and gripper from the table and non-target objects (m) (default: 0.0).
    pub clearance_m: f64,
    /// Allowed penetration of the open gripper into the target on the approach (m) (default:
    /// 0.003): deeper means the pads land on the object.
    pub target_penetration_tolerance_m: f64,
    /// Tool position of the home configuration, world (m) (default: (0.30, 0, 0.45)), tool
    /// pointing down; the trajectory starts there.
    pub home_tcp_world_m: [f64; 3],
    /// Joint speed limit used for timing (rad/s) (default: pi/2, half the UR5's 180 deg/s).
    pub joint_speed_radps: f64,
    /// Settings only the MuJoCo backend reads (`[execution.mujoco]`; default: see
    /// [`MujocoSettings`]). Recorded in `config.json` only when not the default, so the default
    /// leaves a run's `config_hash` as it was before the MuJoCo backend existed.
    #[serde(default, skip_serializing_if = "MujocoSettings::is_default")]
    pub mujoco: MujocoSettings,
}

/// The friction cone of MuJoCo's contacts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MujocoCone {
    /// Elliptic cones (default; `reference/grasp-sim.md` section 6: a high `impratio` needs
    /// them, mujoco#786).
    #[default]
    Elliptic,
    /// Pyramidal cones (MuJoCo's own default).
    Pyramidal,
}

/// MuJoCo settings of the grasp simulation (`reference/grasp-sim.md` sections 6 and 11: elliptic
/// cones, `impratio` 10, optional `noslip_iterations`). The time step, the pad motor, the grip
/// force and the table friction are the shared [`ExecConfig`] fields.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MujocoSettings {
    /// Friction cone (default: `elliptic`).
    pub cone: MujocoCone,
    /// Ratio of frictional to normal constraint impedance, MuJoCo `impratio` (dimensionless,
    /// default: 10, the Menagerie 2F-85's; MuJoCo's own is 1).
    pub impratio: f64,
    /// Main solver iterations per step, MuJoCo `iterations` (default: 100, MuJoCo's).
    pub solver_iterations: u32,
    /// No-slip solver iterations per step, MuJoCo `noslip_iterations` (default: 0, off; 1-3
    /// "entirely prevent slip", which would favour MuJoCo over rapier's model).
    pub noslip_iterations: u32,
    /// Contact dimensionality of pads and objects, MuJoCo `condim`: 3 (sliding friction), 4
    /// (plus torsional) or 6 (plus rolling) (default: 4, section 6's advice against slip).
    pub condim: u32,
    /// Contact and weld stiffness as the `solref` time constant in time steps (default: 2, the
    /// smallest MuJoCo accepts; damping ratio 1).
    pub contact_timeconst_steps: f64,
    /// Multi-point contacts between convex shapes, MuJoCo's `multiccd` flag (default: true: a
    /// pad face on a flat side touches at several points, as rapier's contact manifolds do).
    pub multiccd: bool,
}

impl Default for MujocoSettings {
    fn default() -> Self {
        Self {
            cone: MujocoCone::Elliptic,
            impratio: 10.0,
            solver_iterations: 100,
            noslip_iterations: 0,
            condim: 4,
            contact_timeconst_steps: 2.0,
            multiccd: true,
        }
    }
}

impl MujocoSettings {
    /// Whether every field is the default (then `config.json` leaves the section out).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), ExecError> {
        let bad = |field, value, reason| {
            Err(ExecError::BadConfig {
                field,
                value,
                reason,
            })
        };
        if !(self.impratio.is_finite() && self.impratio >= 1.0) {
            return bad("mujoco.impratio", self.impratio, "must be at least 1");
        }
        if self.solver_iterations == 0 {
            return bad("mujoco.solver_iterations", 0.0, "must be at least 1");
        }
        if ![3, 4, 6].contains(&self.condim) {
            return bad("mujoco.condim", f64::from(self.condim), "must be 3, 4 or 6");
        }
        if !(self.contact_timeconst_steps.is_finite() && self.contact_timeconst_steps >= 2.0) {
            return bad(
                "mujoco.contact_timeconst_steps",
                self.contact_timeconst_steps,
                "must be at least 2 (MuJoCo's smallest stable time constant)",
            );
        }
        Ok(())
    }
}

impl Default for ExecConfig {
    fn default() -> Self {
        Self {
            timestep_secs: 1.0 / 240.0,
            substeps: 4,
            contact_frequency_hz: 120.0,
            contact_damping_ratio: 10.0,
            grip_force_n: 40.0,
            closing_speed_mps: 0.05,
            pad_stiffness_npm: 1e4,
            pad_damping_nspm: 200.0,
            table_friction: 0.6,
            object_linear_damping: 0.2,
            object_angular_damping: 1.0,
            pregrasp_offset_m: 0.10,
            opening_margin_m: 0.02,
            approach_speed_mps: 0.10,
            lift_m: 0.12,
            lift_speed_mps: 0.10,
            hold_secs: 3.0,
            settle_secs: 0.25,
            close_settle_secs: 0.3,
            success_height_m: 0.10,
            clearance_m: 0.0,
            target_penetration_tolerance_m: 0.003,
            home_tcp_world_m: [0.30, 0.0, 0.45],
            joint_speed_radps: std::f64::consts::FRAC_PI_2,
            mujoco: MujocoSettings::default(),
        }
    }
}

impl ExecConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ExecError> {
        let bad = |field, value, reason| {
            Err(ExecError::BadConfig {
                field,
                value,
                reason,
            })
        };
        let positive = [
            ("timestep_secs", self.timestep_secs),
            ("contact_frequency_hz", self.contact_frequency_hz),
            ("contact_damping_ratio", self.contact_damping_ratio),
            ("pad_stiffness_npm", self.pad_stiffness_npm),
            ("approach_speed_mps", self.approach_speed_mps),
            ("lift_speed_mps", self.lift_speed_mps),
            ("lift_m", self.lift_m),
            ("joint_speed_radps", self.joint_speed_radps),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return bad(field, value, "must be positive and finite");
            }
        }
        let non_negative = [
            ("pad_damping_nspm", self.pad_damping_nspm),
            ("table_friction", self.table_friction),
            ("object_linear_damping", self.object_linear_damping),
            ("object_angular_damping", self.object_angular_damping),
            ("pregrasp_offset_m", self.pregrasp_offset_m),
            ("opening_margin_m", self.opening_margin_m),
            ("hold_secs", self.hold_secs),
            ("settle_secs", self.settle_secs),
            ("close_settle_secs", self.close_settle_secs),
            ("success_height_m", self.success_height_m),
            ("clearance_m", self.clearance_m),
            (
                "target_penetration_tolerance_m",
                self.target_penetration_tolerance_m,
            ),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return bad(field, value, "must be non-negative and finite");
            }
        }
        if self.timestep_secs > 1.0 / 60.0 {
            return bad(
                "timestep_secs",
                self.timestep_secs,
                "must be at most 1/60 s",
            );
        }
        if self.substeps == 0 {
            return bad("substeps", 0.0, "must be at least 1");
        }
        if !(gripper::GRIP_FORCE_MIN_N..=gripper::GRIP_FORCE_MAX_N).contains(&self.grip_force_n) {
            return bad(
                "grip_force_n",
                self.grip_force_n,
                "must be within the 2F-85's 20-235 N",
            );
        }
        if !(gripper::CLOSING_SPEED_MIN_MPS..=gripper::CLOSING_SPEED_MAX_MPS)
            .contains(&self.closing_speed_mps)
        {
            return bad(
                "closing_speed_mps",
                self.closing_speed_mps,
                "must be within the 2F-85's 0.02-0.15 m/s",
            );
        }
        if self.joint_speed_radps > ik::JOINT_SPEED_LIMIT_RADPS {
            return bad(
                "joint_speed_radps",
                self.joint_speed_radps,
                "exceeds the UR5's pi rad/s",
            );
        }
        if !self.home_tcp_world_m.iter().all(|v| v.is_finite()) {
            return bad("home_tcp_world_m", f64::NAN, "must be finite");
        }
        self.mujoco.validate()
    }
}
