//! Grasp execution: plan with the UR5 kinematics, check the arm kinematically with parry,
//! simulate the gripper and the scene in rapier, and score the trial.
//!
//! Model (see `reference/grasp-sim.md` sections 4, 5, 9):
//! - The arm is kinematic and is not simulated: its links are checked against the table and
//!   the objects with parry along the whole path (home -> pre-grasp -> grasp), and the gripper
//!   follows the arm's forward kinematics. The gripper body (palm) is a dynamic body welded by
//!   an impulse fixed joint to a kinematic "mocap" body that is moved to the flange pose of the
//!   joint trajectory every step (a kinematic multibody root ignores its kinematic target in
//!   rapier 0.36, section 5).
//! - The two pads are dynamic links of a multibody rooted at the palm, on prismatic joints
//!   along the closing axis with force-based position motors (max force = the grip force) and
//!   a DoF coupling q_right = q_left (the 2F-85 linkage keeps the fingers symmetric).
//! - Objects are dynamic, one body each with their catalogue convex pieces, mass (spread as in
//!   `scenes::physics::settle`) and friction; the table is a fixed cuboid.
//! - Friction is rapier's Coulomb model; the catalogue friction is the object-pad coefficient,
//!   so pad colliders combine with `Min` (which overrides the objects' `Average`).
//! - Time step 1/240 s, 4 substeps, contact softness 120 Hz: the settings of section 5 under
//!   which a held 0.2 kg box shows <= 0.01 mm slip in 3 s (default 30 Hz lets 40 N pads sink
//!   centimetres into light objects).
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

use std::time::Instant;

use glam::{DMat4, DVec3, Mat4, Vec2, Vec3};
use grasp::Grasp;
use rapier3d::prelude::{
    CoefficientCombineRule, ColliderBuilder, FixedJointBuilder, FrictionModel, ImpulseJointHandle,
    JointAxis, MotorModel, MultibodyDofCoupling, MultibodyJointHandle, PhysicsWorld,
    PrismaticJointBuilder, RigidBodyBuilder, RigidBodyHandle, SpringCoefficients,
};
use scenes::{Catalogue, Scene};
use serde::{Deserialize, Serialize};

use crate::collision::{LinkSet, Obstacle, Obstacles, pose_from_dmat4};
use crate::gripper;
use crate::ik::{self, Joints};
use crate::model::{ModelError, RobotModel, Shape};
use crate::plan::{self, JointPath, PlanFailure};

/// Why a trial failed. The serde names are the `table2` failure keys.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureReason {
    /// The query found no target (produced upstream).
    NoTargetFound,
    /// No grasp proposal survived (produced upstream).
    NoProposal,
    /// A waypoint has no IK solution within the joint limits, or the pose is NaN / not rigid.
    IkUnreachable,
    /// The arm or gripper would hit the table or an object on the way to the grasp.
    ArmCollision,
    /// The pads closed without lifting the target.
    Missed,
    /// The target was lifted but fell below the success height before the hold ended.
    Slipped,
    /// Another object was lifted instead of the target.
    WrongObject,
}

/// The result of one grasp trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialOutcome {
    /// Whether the target was held at least `success_height_m` up for the whole hold.
    pub success: bool,
    /// Why not, when not.
    pub failure: Option<FailureReason>,
    /// Human-readable detail of the failure (which waypoint, which link hit what), empty on success.
    pub detail: String,
    /// Lowest height of the target's centre of mass above its resting height during the hold
    /// (m); when the trial ends earlier, its height at the end.
    pub lift_height_m: f32,
    /// Displacement of the target relative to the gripper from the start to the end of the
    /// hold (m); 0 when there was no hold.
    pub slip_m: f32,
    /// Opening between the pad faces at the end (m).
    pub final_opening_m: f32,
    /// Inward travel of the left and right pad from fully open at the end (m); equal when
    /// the coupling holds.
    pub final_pad_travel_m: [f32; 2],
    /// Arm joints at the grasp pose (rad), when reachable.
    pub grasp_joints_rad: Option<[f64; 6]>,
    /// Duration of the planned trajectory, free motion from home included (s).
    pub planned_secs: f64,
    /// Simulated time (s).
    pub simulated_secs: f32,
    /// Wall-clock time of planning and simulation (s); the only field that differs between
    /// runs of the same inputs.
    pub wall_secs: f64,
}

/// Errors of bad input (a bad grasp pose is a recorded failure, not an error).
#[derive(Debug, thiserror::Error)]
pub enum ExecError {
    /// A configuration value is out of range.
    #[error("exec config: {field} = {value}: {reason}")]
    BadConfig {
        /// Field name.
        field: &'static str,
        /// Value given.
        value: f64,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// The target instance is not in the scene.
    #[error("scene {scene:?} has no object with instance id {instance_id}")]
    NoSuchTarget {
        /// Scene name.
        scene: String,
        /// The id asked for.
        instance_id: u16,
    },
    /// An object's type is not in the catalogue or has no usable collider.
    #[error("scene {scene:?} object {instance_id} ({type_name:?}): {problem}")]
    BadObject {
        /// Scene name.
        scene: String,
        /// Instance id.
        instance_id: u16,
        /// Its type name.
        type_name: String,
        /// What is wrong.
        problem: String,
    },
    /// The robot description failed to load.
    #[error(transparent)]
    Model(#[from] ModelError),
}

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
        Ok(())
    }
}

/// Seed of the home IK: shoulder turned towards +x (the table), elbow up, wrist down.
const HOME_SEED: Joints = [
    std::f64::consts::PI,
    -std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_2,
    -std::f64::consts::FRAC_PI_2,
    -std::f64::consts::FRAC_PI_2,
    0.0,
];

/// The home configuration: tool at `home_tcp_world_m` pointing down (approach -z, closing
/// along world y), the IK solution nearest an elbow-up seed facing the table.
pub fn home_joints(model: &RobotModel, cfg: &ExecConfig) -> Option<Joints> {
    let t = DVec3::from_array(cfg.home_tcp_world_m);
    let pose = ik::pose_from_axes(DVec3::NEG_Z, DVec3::Y, DVec3::NEG_Z.cross(DVec3::Y), t);
    plan::ik_tcp(model, &pose, &HOME_SEED)
}

/// A fully planned grasp.
struct GraspPlan {
    /// home -> pre-grasp (free motion, not simulated).
    free: JointPath,
    /// pre-grasp -> grasp.
    approach: JointPath,
    /// grasp -> lifted.
    lift: JointPath,
    /// Pad travel of the pre-grasp opening (m).
    open_travel_m: f64,
}

fn plan_grasp(
    model: &RobotModel,
    obstacles: &Obstacles,
    target: u16,
    grasp: &Grasp,
    cfg: &ExecConfig,
) -> Result<GraspPlan, PlanFailure> {
    let Some(tcp) = plan::world_from_tcp(grasp) else {
        return Err(PlanFailure::Unreachable(
            "grasp pose is not finite or its rotation is not a rotation".into(),
        ));
    };
    let home = home_joints(model, cfg).ok_or_else(|| {
        PlanFailure::Unreachable(format!("home tool position {:?}", cfg.home_tcp_world_m))
    })?;
    let opening =
        gripper::pre_grasp_opening_m(f64::from(grasp.width_m).max(0.0), cfg.opening_margin_m);
    let open_travel_m = 0.5 * (gripper::STROKE_M - opening);
    let approach = tcp.x_axis.truncate();
    let mut ik_failure = None;
    let mut first_failure = None;
    // The grasp and its half turn about the approach are the same parallel grasp; take the
    // first that plans, nearest home first.
    let mut candidates: Vec<(f64, DMat4, Joints)> = Vec::new();
    for pose in [tcp, plan::flipped(&tcp)] {
        let pre = DMat4::from_translation(-approach * cfg.pregrasp_offset_m) * pose;
        match plan::ik_tcp(model, &pre, &home) {
            Some(q) => candidates.push((ik::joint_distance(&q, &home), pose, q)),
            None => {
                ik_failure = Some(PlanFailure::Unreachable(
                    "pre-grasp pose has no IK solution".into(),
                ));
            }
        }
    }
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (_, pose, q_pre) in candidates {
        let attempt = (|| {
            let free = plan::joint_move(&home, &q_pre, cfg.joint_speed_radps, 8);
            let approach_path = plan::straight_path(
                model,
                &q_pre,
                &pose,
                cfg.approach_speed_mps,
                cfg.joint_speed_radps,
                0.01,
                "approach",
            )?;
            let q_grasp = approach_path.knots.last().map(|k| k.1).unwrap_or(q_pre);
            let lifted = DMat4::from_translation(DVec3::Z * cfg.lift_m) * pose;
            let lift = plan::straight_path(
                model,
                &q_grasp,
                &lifted,
                cfg.lift_speed_mps,
                cfg.joint_speed_radps,
                0.01,
                "lift",
            )?;
            let clearance = cfg.clearance_m as f32;
            let not_target = |o: Obstacle| o == Obstacle::Object(target);
            let only_target = |o: Obstacle| o != Obstacle::Object(target);
            // Free motion: everything against everything (target included).
            plan::check_path(
                model,
                obstacles,
                &free,
                open_travel_m,
                LinkSet::All,
                clearance,
                &|_| false,
                0.05,
                "free motion",
            )?;
            // Approach: arm against everything, gripper against the table and neighbours...
            plan::check_path(
                model,
                obstacles,
                &approach_path,
                open_travel_m,
                LinkSet::ArmOnly,
                clearance,
                &|_| false,
                0.02,
                "approach",
            )?;
            plan::check_path(
                model,
                obstacles,
                &approach_path,
                open_travel_m,
                LinkSet::GripperOnly,
                clearance,
                &not_target,
                0.02,
                "approach",
            )?;
            // ... and against the target only beyond the tolerance.
            let tol = -(cfg.target_penetration_tolerance_m as f32);
            plan::check_path(
                model,
                obstacles,
                &approach_path,
                open_travel_m,
                LinkSet::GripperOnly,
                tol,
                &only_target,
                0.02,
                "approach (target)",
            )?;
            Ok(GraspPlan {
                free,
                approach: approach_path,
                lift,
                open_travel_m,
            })
        })();
        match attempt {
            Ok(p) => return Ok(p),
            Err(e) => {
                first_failure.get_or_insert(e);
            }
        }
    }
    // Report the failure of the preferred candidate (the one nearest home).
    Err(first_failure
        .or(ik_failure)
        .unwrap_or_else(|| PlanFailure::Unreachable("no candidate".into())))
}

/// The rapier world of a trial.
struct Sim {
    world: PhysicsWorld,
    mocap: RigidBodyHandle,
    palm: RigidBodyHandle,
    pads: [RigidBodyHandle; 2],
    pad_joints: [MultibodyJointHandle; 2],
    _palm_joint: ImpulseJointHandle,
    /// (instance id, body) of every object, scene order.
    objects: Vec<(u16, RigidBodyHandle)>,
    /// Index of the target in `objects`.
    target: usize,
    /// Gripper frame in the flange frame.
    flange_from_gripper: DMat4,
    /// Pad link frame in the gripper frame at zero travel (left, right), and the inward axis.
    gripper_from_pad0: [DMat4; 2],
    pad_axis: [DVec3; 2],
    cfg: ExecConfig,
    steps: u64,
    /// Object collider shapes (world) for the between-pads test: (hull points object frame).
    target_hulls: Vec<Vec<Vec3>>,
}

fn rapier_shape(shape: &Shape, link_from_shape: DMat4) -> ColliderBuilder {
    let builder = match *shape {
        Shape::Box { half_extents_m } => {
            let h = half_extents_m.as_vec3();
            ColliderBuilder::cuboid(h.x, h.y, h.z)
        }
        Shape::Cylinder {
            radius_m,
            half_length_m,
        } => ColliderBuilder::cylinder(half_length_m as f32, radius_m as f32),
        Shape::Sphere { radius_m } => ColliderBuilder::ball(radius_m as f32),
    };
    let local = match shape {
        Shape::Cylinder { .. } => {
            link_from_shape * DMat4::from_rotation_x(std::f64::consts::FRAC_PI_2)
        }
        _ => link_from_shape,
    };
    builder.position(pose_from_dmat4(local))
}

impl Sim {
    fn new(
        model: &RobotModel,
        scene: &Scene,
        catalogue: &Catalogue,
        target_id: u16,
        world_from_flange: DMat4,
        pad_travel_m: f64,
        cfg: &ExecConfig,
    ) -> Result<Self, ExecError> {
        let mut world = PhysicsWorld::new();
        world.gravity = Vec3::new(0.0, 0.0, -9.81);
        let ip = &mut world.integration_parameters;
        ip.dt = cfg.timestep_secs as f32;
        ip.num_solver_iterations = cfg.substeps;
        ip.contact_softness = SpringCoefficients::new(
            cfg.contact_frequency_hz as f32,
            cfg.contact_damping_ratio as f32,
        );
        ip.friction_model = FrictionModel::Coulomb;

        // Table.
        let t = &scene.table;
        let half = Vec3::new(0.5 * t.size_m.x, 0.5 * t.size_m.y, 0.5 * t.thickness_m);
        world.insert(
            RigidBodyBuilder::fixed().translation(t.top_centre_world - Vec3::new(0.0, 0.0, half.z)),
            ColliderBuilder::cuboid(half.x, half.y, half.z).friction(cfg.table_friction as f32),
        );

        // Objects.
        let mut objects = Vec::with_capacity(scene.objects.len());
        let mut target = None;
        let mut target_hulls = Vec::new();
        for o in &scene.objects {
            let bad_object = |problem: String| ExecError::BadObject {
                scene: scene.name.clone(),
                instance_id: o.instance_id,
                type_name: o.type_name.clone(),
                problem,
            };
            let ty = catalogue
                .get(&o.type_name)
                .ok_or_else(|| bad_object("type not in the catalogue".into()))?;
            if !(ty.mass_kg.is_finite() && ty.mass_kg > 0.0) {
                return Err(bad_object(format!(
                    "mass {} kg is not positive",
                    ty.mass_kg
                )));
            }
            let hulls = ty.collision_hulls();
            let fractions = ty.collision_mass_fractions();
            let (_, rot, tr) = o.world_from_object.to_scale_rotation_translation();
            let body = world.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .translation(tr)
                    .rotation(rot.to_scaled_axis())
                    .linear_damping(cfg.object_linear_damping as f32)
                    .angular_damping(cfg.object_angular_damping as f32),
            );
            let by_fraction = fractions.len() == hulls.len();
            let volumes: Vec<f32> = hulls
                .iter()
                .map(|h| scenes::shapes::hull_volume_m3(h))
                .collect();
            let total_volume: f32 = volumes.iter().sum();
            let mut any = false;
            for (k, hull) in hulls.iter().enumerate() {
                let mass = if by_fraction {
                    ty.mass_kg * fractions[k]
                } else if total_volume > 0.0 {
                    ty.mass_kg * volumes[k] / total_volume
                } else {
                    0.0
                };
                if let Some(c) = ColliderBuilder::convex_hull(hull) {
                    world.colliders.insert_with_parent(
                        c.mass(mass.max(1e-6)).friction(ty.friction),
                        body,
                        &mut world.bodies,
                    );
                    any = true;
                }
            }
            if !any {
                return Err(bad_object("no convex collision piece".into()));
            }
            if o.instance_id == target_id {
                target = Some(objects.len());
                target_hulls = hulls;
            }
            objects.push((o.instance_id, body));
        }
        let target = target.ok_or_else(|| ExecError::NoSuchTarget {
            scene: scene.name.clone(),
            instance_id: target_id,
        })?;

        // Gripper: mocap (kinematic, no collider) + dynamic palm welded to it.
        let flange_from_gripper = model.flange_from_gripper();
        let world_from_gripper = world_from_flange * flange_from_gripper;
        let gpose = pose_from_dmat4(world_from_gripper);
        let mocap = world
            .bodies
            .insert(RigidBodyBuilder::kinematic_position_based().pose(gpose));
        let palm = world
            .bodies
            .insert(RigidBodyBuilder::dynamic().pose(gpose).can_sleep(false));
        for c in &model.links[model.gripper_link].collisions {
            world.colliders.insert_with_parent(
                rapier_shape(&c.shape, c.link_from_shape).mass(gripper::PALM_MASS_KG as f32),
                palm,
                &mut world.bodies,
            );
        }
        let palm_joint = world
            .impulse_joints
            .insert(mocap, palm, FixedJointBuilder::new(), true);

        // Pads on prismatic multibody joints with force-based motors.
        let zero_travel = model.link_poses(&[0.0; 6], 0.0);
        let g0 = zero_travel[model.gripper_link].inverse();
        let mut pads = [palm; 2];
        let mut pad_joints = Vec::with_capacity(2);
        let mut gripper_from_pad0 = [DMat4::IDENTITY; 2];
        let mut pad_axis = [DVec3::ZERO; 2];
        for side in 0..2 {
            let joint = &model.joints[model.pad_joints[side]];
            let link = &model.links[joint.child];
            gripper_from_pad0[side] = g0 * zero_travel[joint.child];
            pad_axis[side] = joint.axis;
            let start = world_from_gripper
                * gripper_from_pad0[side]
                * DMat4::from_translation(joint.axis * pad_travel_m);
            let body = world.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .pose(pose_from_dmat4(start))
                    .can_sleep(false),
            );
            let per = (link.mass_kg / link.collisions.len().max(1) as f64) as f32;
            for c in &link.collisions {
                world.colliders.insert_with_parent(
                    rapier_shape(&c.shape, c.link_from_shape)
                        .mass(per)
                        .friction(10.0)
                        .friction_combine_rule(CoefficientCombineRule::Min)
                        .contact_skin(0.0),
                    body,
                    &mut world.bodies,
                );
            }
            let anchor = joint.parent_from_joint.w_axis.truncate().as_vec3();
            let axis = joint.axis.as_vec3();
            let prismatic = PrismaticJointBuilder::new(axis)
                .local_anchor1(anchor)
                .local_anchor2(Vec3::ZERO)
                .limits([0.0, gripper::PAD_TRAVEL_M as f32])
                .motor_model(MotorModel::ForceBased)
                .motor_position(
                    pad_travel_m as f32,
                    cfg.pad_stiffness_npm as f32,
                    cfg.pad_damping_nspm as f32,
                )
                .motor_max_force(cfg.grip_force_n as f32);
            let handle = world
                .multibody_joints
                .insert(palm, body, prismatic, true)
                .ok_or(ExecError::BadConfig {
                    field: "pad joint",
                    value: side as f64,
                    reason: "rapier refused the multibody pad joint",
                })?;
            pads[side] = body;
            pad_joints.push(handle);
        }
        // Couple the pads: q_right = q_left.
        let links = (
            world.multibody_joints.rigid_body_link(pads[0]).copied(),
            world.multibody_joints.rigid_body_link(pads[1]).copied(),
        );
        let (Some(l), Some(r)) = links else {
            return Err(ExecError::BadConfig {
                field: "pad joint",
                value: 0.0,
                reason: "the pads are not links of the gripper multibody",
            });
        };
        if let Some(mb) = world.multibody_joints.get_multibody_mut(l.multibody) {
            mb.add_dof_coupling(MultibodyDofCoupling {
                link1: l.id,
                dof1: 0,
                axis1: 0,
                link2: r.id,
                dof2: 0,
                axis2: 0,
                coeff: 1.0,
                offset: 0.0,
            });
        }
        Ok(Self {
            world,
            mocap,
            palm,
            pads,
            pad_joints: [pad_joints[0], pad_joints[1]],
            _palm_joint: palm_joint,
            objects,
            target,
            flange_from_gripper,
            gripper_from_pad0,
            pad_axis,
            cfg: cfg.clone(),
            steps: 0,
            target_hulls,
        })
    }

    fn set_pad_target(&mut self, travel_m: f64) {
        let (k, d) = (
            self.cfg.pad_stiffness_npm as f32,
            self.cfg.pad_damping_nspm as f32,
        );
        for h in self.pad_joints {
            if let Some((mb, id)) = self.world.multibody_joints.get_mut(h)
                && let Some(link) = mb.link_mut(id)
            {
                link.joint
                    .data
                    .set_motor_position(JointAxis::LinX, travel_m as f32, k, d);
            }
        }
    }

    /// One physics step with the flange commanded to `world_from_flange`.
    fn step(&mut self, world_from_flange: DMat4) {
        let pose = pose_from_dmat4(world_from_flange * self.flange_from_gripper);
        if let Some(b) = self.world.bodies.get_mut(self.mocap) {
            b.set_next_kinematic_position(pose);
        }
        self.world.step();
        self.steps += 1;
    }

    fn secs(&self) -> f64 {
        self.steps as f64 * self.cfg.timestep_secs
    }

    fn body_pose(&self, h: RigidBodyHandle) -> DMat4 {
        self.world.bodies.get(h).map_or(DMat4::IDENTITY, |b| {
            let p = b.position();
            DMat4::from_rotation_translation(p.rotation.as_dquat(), p.translation.as_dvec3())
        })
    }

    /// World position of an object's centre of mass.
    fn com(&self, index: usize) -> DVec3 {
        self.world
            .bodies
            .get(self.objects[index].1)
            .map_or(DVec3::ZERO, |b| b.center_of_mass().as_dvec3())
    }

    /// Current inward travel of each pad (m), from body poses.
    fn pad_travel(&self) -> [f64; 2] {
        let g = self.body_pose(self.palm).inverse();
        std::array::from_fn(|side| {
            let rel = self.gripper_from_pad0[side].inverse() * g * self.body_pose(self.pads[side]);
            rel.w_axis.truncate().dot(self.pad_axis[side])
        })
    }

    /// Opening between the pad faces (m).
    fn opening_m(&self) -> f64 {
        let t = self.pad_travel();
        (gripper::STROKE_M - t[0] - t[1]).max(0.0)
    }

    /// Whether an object's convex pieces overlap the space between the pad faces.
    fn between_pads(&self, index: usize, hulls: &[Vec<Vec3>]) -> bool {
        let palm = self.body_pose(self.palm);
        let opening = self.opening_m();
        // The closing region: along x the pad faces, along y between the faces (+1 mm), along
        // z the pad width.
        let centre = palm * DMat4::from_translation(DVec3::new(gripper::TCP_M, 0.0, 0.0));
        let region = parry3d::shape::Cuboid::new(Vec3::new(
            (0.5 * gripper::PAD_LENGTH_M) as f32,
            (0.5 * opening + 0.001) as f32,
            (0.5 * gripper::PAD_WIDTH_M) as f32,
        ));
        let rpose = pose_from_dmat4(centre);
        let opose = pose_from_dmat4(self.body_pose(self.objects[index].1));
        hulls.iter().any(|h| {
            parry3d::shape::ConvexPolyhedron::from_convex_hull(h).is_some_and(|poly| {
                parry3d::query::intersection_test(&rpose, &region, &opose, &poly)
                    .is_ok_and(|r| r.intersecting)
            })
        })
    }

    /// Runs a joint path in the simulation (each step commands FK at the step's end time),
    /// calling `each` after every step; stops early when `each` returns false.
    fn run_path(
        &mut self,
        model: &RobotModel,
        path: &JointPath,
        mut each: impl FnMut(&mut Self) -> bool,
    ) -> Joints {
        let steps = (path.duration_secs() / self.cfg.timestep_secs).ceil() as usize;
        let mut q = path.at(0.0);
        for k in 1..=steps {
            q = path.at(k as f64 * self.cfg.timestep_secs);
            self.step(model.flange_pose(&q));
            if !each(self) {
                break;
            }
        }
        q
    }

    /// Holds the arm at `q` for `secs`, calling `each` after every step.
    fn hold(
        &mut self,
        model: &RobotModel,
        q: &Joints,
        secs: f64,
        mut each: impl FnMut(&mut Self) -> bool,
    ) {
        let flange = model.flange_pose(q);
        let steps = (secs / self.cfg.timestep_secs).ceil() as usize;
        for _ in 0..steps {
            self.step(flange);
            if !each(self) {
                break;
            }
        }
    }
}

/// State after a simulated pick (close + lift), shared by grasp execution and pick-and-place.
struct Picked {
    sim: Sim,
    /// Joints at the end of the lift.
    q_lifted: Joints,
    q_grasp: Joints,
    rest_com: DVec3,
    /// Centre-of-mass heights of every object after the settle (m), `Sim::objects` order.
    start_z: Vec<f64>,
    /// Set when the trial already failed.
    failure: Option<(FailureReason, String)>,
    lift_height_m: f64,
    planned_secs: f64,
}

fn fail_outcome(reason: FailureReason, detail: String, start: Instant) -> TrialOutcome {
    TrialOutcome {
        success: false,
        failure: Some(reason),
        detail,
        lift_height_m: 0.0,
        slip_m: 0.0,
        final_opening_m: 0.0,
        final_pad_travel_m: [0.0; 2],
        grasp_joints_rad: None,
        planned_secs: 0.0,
        simulated_secs: 0.0,
        wall_secs: start.elapsed().as_secs_f64(),
    }
}

/// Plans and simulates approach, close and lift. `Err(outcome)` for failures before any
/// simulation (unreachable, collision).
fn pick(
    model: &RobotModel,
    scene: &Scene,
    catalogue: &Catalogue,
    target: u16,
    grasp: &Grasp,
    cfg: &ExecConfig,
    start: Instant,
) -> Result<Result<Picked, TrialOutcome>, ExecError> {
    cfg.validate()?;
    if scene.object(target).is_none() {
        return Err(ExecError::NoSuchTarget {
            scene: scene.name.clone(),
            instance_id: target,
        });
    }
    let obstacles = Obstacles::from_scene(scene, catalogue);
    let plan = match plan_grasp(model, &obstacles, target, grasp, cfg) {
        Ok(p) => p,
        Err(PlanFailure::Unreachable(d)) => {
            return Ok(Err(fail_outcome(FailureReason::IkUnreachable, d, start)));
        }
        Err(PlanFailure::Collision(d)) => {
            return Ok(Err(fail_outcome(FailureReason::ArmCollision, d, start)));
        }
    };
    let q_pre = plan.approach.at(0.0);
    let mut sim = Sim::new(
        model,
        scene,
        catalogue,
        target,
        model.flange_pose(&q_pre),
        plan.open_travel_m,
        cfg,
    )?;
    sim.set_pad_target(plan.open_travel_m);
    sim.hold(model, &q_pre, cfg.settle_secs, |_| true);
    let rest_com = sim.com(sim.target);
    let start_z: Vec<f64> = (0..sim.objects.len()).map(|i| sim.com(i).z).collect();
    // Approach.
    let q_grasp = sim.run_path(model, &plan.approach, |_| true);
    // Close: pad targets ramp from the opening to fully closed at the closing speed.
    let ramp_secs = (gripper::PAD_TRAVEL_M - plan.open_travel_m) / cfg.closing_speed_mps;
    let ramp_steps = (ramp_secs / cfg.timestep_secs).ceil() as usize;
    let flange = model.flange_pose(&q_grasp);
    for k in 1..=ramp_steps {
        let s = k as f64 / ramp_steps as f64;
        sim.set_pad_target(plan.open_travel_m + s * (gripper::PAD_TRAVEL_M - plan.open_travel_m));
        sim.step(flange);
    }
    sim.hold(model, &q_grasp, cfg.close_settle_secs, |_| true);
    let planned_secs = plan.free.duration_secs()
        + plan.approach.duration_secs()
        + ramp_secs
        + cfg.close_settle_secs
        + plan.lift.duration_secs()
        + cfg.hold_secs;
    let travel = sim.pad_travel();
    if travel[0].min(travel[1]) > gripper::PAD_TRAVEL_M - 0.0015 {
        let h = sim.com(sim.target).z - rest_com.z;
        return Ok(Ok(Picked {
            q_lifted: q_grasp,
            q_grasp,
            rest_com,
            start_z,
            failure: Some((FailureReason::Missed, "pads closed on nothing".into())),
            lift_height_m: h,
            planned_secs,
            sim,
        }));
    }
    // Lift.
    let q_lifted = sim.run_path(model, &plan.lift, |_| true);
    let h = sim.com(sim.target).z - rest_com.z;
    Ok(Ok(Picked {
        sim,
        q_lifted,
        q_grasp,
        rest_com,
        start_z,
        failure: None,
        lift_height_m: h,
        planned_secs,
    }))
}

/// Which object other than the target has its centre of mass at least `height` above its
/// start (`start_z`) and overlaps the space between the pads, if any.
fn lifted_other(
    sim: &Sim,
    scene: &Scene,
    catalogue: &Catalogue,
    start_z: &[f64],
    height: f64,
) -> Option<u16> {
    for (i, (id, _)) in sim.objects.iter().enumerate() {
        if i == sim.target {
            continue;
        }
        if sim.com(i).z - start_z[i] < height {
            continue;
        }
        let hulls = scene
            .object(*id)
            .and_then(|o| catalogue.get(&o.type_name))
            .map(|t| t.collision_hulls())
            .unwrap_or_default();
        if sim.between_pads(i, &hulls) {
            return Some(*id);
        }
    }
    None
}

/// Executes one grasp of `target_instance` on `scene`: plan (IK nearest the home
/// configuration, straight approach and lift), kinematic collision check of the arm, then
/// the rapier simulation of approach, close, lift and hold; scored from poses.
///
/// Bad input (unknown target, bad config, objects missing from the catalogue) is an error; an
/// unreachable, NaN or colliding grasp is a recorded failure. Deterministic: same inputs, same
/// outcome (except `wall_secs`).
pub fn execute_grasp(
    scene: &Scene,
    catalogue: &Catalogue,
    target_instance: u16,
    grasp: &Grasp,
    cfg: &ExecConfig,
) -> Result<TrialOutcome, ExecError> {
    let model = RobotModel::ur5_2f85()?;
    execute_grasp_with(&model, scene, catalogue, target_instance, grasp, cfg)
}

/// [`execute_grasp`] with an already loaded robot model.
pub fn execute_grasp_with(
    model: &RobotModel,
    scene: &Scene,
    catalogue: &Catalogue,
    target_instance: u16,
    grasp: &Grasp,
    cfg: &ExecConfig,
) -> Result<TrialOutcome, ExecError> {
    let start = Instant::now();
    let picked = match pick(model, scene, catalogue, target_instance, grasp, cfg, start)? {
        Ok(p) => p,
        Err(outcome) => return Ok(outcome),
    };
    let Picked {
        mut sim,
        q_lifted,
        q_grasp,
        rest_com,
        start_z,
        failure,
        lift_height_m,
        planned_secs,
    } = picked;
    let finish =
        |sim: &Sim, success: bool, failure: Option<(FailureReason, String)>, h: f64, slip: f64| {
            let (failure, detail) = match failure {
                Some((r, d)) => (Some(r), d),
                None => (None, String::new()),
            };
            TrialOutcome {
                success,
                failure,
                detail,
                lift_height_m: h as f32,
                slip_m: slip as f32,
                final_opening_m: sim.opening_m() as f32,
                final_pad_travel_m: sim.pad_travel().map(|t| t as f32),
                grasp_joints_rad: Some(q_grasp),
                planned_secs,
                simulated_secs: sim.secs() as f32,
                wall_secs: start.elapsed().as_secs_f64(),
            }
        };
    if let Some(f) = failure {
        return Ok(finish(&sim, false, Some(f), lift_height_m, 0.0));
    }
    let target = sim.target;
    let hulls = sim.target_hulls.clone();
    if lift_height_m < cfg.success_height_m {
        // Not lifted: another object raised and in the pads is the wrong object.
        let other = lifted_other(&sim, scene, catalogue, &start_z, 0.5 * cfg.success_height_m);
        let reason = match other {
            Some(id) => (
                FailureReason::WrongObject,
                format!("lifted object {id} instead of {target_instance}"),
            ),
            None if lift_height_m > 0.02 => (
                FailureReason::Slipped,
                format!(
                    "target rose {lift_height_m:.3} m, below {:.3} m after the lift",
                    cfg.success_height_m
                ),
            ),
            None => (
                FailureReason::Missed,
                format!("target rose {lift_height_m:.3} m"),
            ),
        };
        return Ok(finish(&sim, false, Some(reason), lift_height_m, 0.0));
    }
    // Hold.
    let gripper_from_target =
        |sim: &Sim| sim.body_pose(sim.palm).inverse() * sim.body_pose(sim.objects[target].1);
    let held_at_start = gripper_from_target(&sim);
    let mut lowest = lift_height_m;
    let success_height = cfg.success_height_m;
    sim.hold(model, &q_lifted, cfg.hold_secs, |s| {
        let h = s.com(target).z - rest_com.z;
        lowest = lowest.min(h);
        h >= success_height
    });
    let slip =
        (gripper_from_target(&sim).w_axis.truncate() - held_at_start.w_axis.truncate()).length();
    let between = sim.between_pads(target, &hulls);
    if lowest < cfg.success_height_m {
        return Ok(finish(
            &sim,
            false,
            Some((
                FailureReason::Slipped,
                format!("target fell to {lowest:.3} m above rest during the hold"),
            )),
            lowest,
            slip,
        ));
    }
    if !between {
        return Ok(finish(
            &sim,
            false,
            Some((
                FailureReason::Slipped,
                "target no longer between the pads".into(),
            )),
            lowest,
            slip,
        ));
    }
    Ok(finish(&sim, true, None, lowest, slip))
}

/// Plans a grasp without simulating it: `None` when it is reachable within the joint limits
/// and its path is collision-free (the checks of [`execute_grasp`]), otherwise the failure it
/// would be recorded with (`IkUnreachable` or `ArmCollision`) and its detail. Takes about a
/// millisecond.
pub fn check_grasp(
    model: &RobotModel,
    scene: &Scene,
    catalogue: &Catalogue,
    target_instance: u16,
    grasp: &Grasp,
    cfg: &ExecConfig,
) -> Result<Option<(FailureReason, String)>, ExecError> {
    cfg.validate()?;
    if scene.object(target_instance).is_none() {
        return Err(ExecError::NoSuchTarget {
            scene: scene.name.clone(),
            instance_id: target_instance,
        });
    }
    let obstacles = Obstacles::from_scene(scene, catalogue);
    Ok(
        match plan_grasp(model, &obstacles, target_instance, grasp, cfg) {
            Ok(_) => None,
            Err(PlanFailure::Unreachable(d)) => Some((FailureReason::IkUnreachable, d)),
            Err(PlanFailure::Collision(d)) => Some((FailureReason::ArmCollision, d)),
        },
    )
}

/// Executes the first grasp of `grasps` (in the given order, e.g. by descending score) that
/// passes [`check_grasp`], as a robot system that filters proposals by motion planning
/// would. Returns its index and outcome; when none passes, `None` and the outcome of the
/// first grasp (its planning failure). An empty list is a `NoProposal` failure.
pub fn execute_first_feasible(
    model: &RobotModel,
    scene: &Scene,
    catalogue: &Catalogue,
    target_instance: u16,
    grasps: &[Grasp],
    cfg: &ExecConfig,
) -> Result<(Option<usize>, TrialOutcome), ExecError> {
    let start = Instant::now();
    for (i, g) in grasps.iter().enumerate() {
        if check_grasp(model, scene, catalogue, target_instance, g, cfg)?.is_none() {
            let mut out = execute_grasp_with(model, scene, catalogue, target_instance, g, cfg)?;
            out.wall_secs = start.elapsed().as_secs_f64();
            return Ok((Some(i), out));
        }
    }
    match grasps.first() {
        Some(g) => {
            let mut out = execute_grasp_with(model, scene, catalogue, target_instance, g, cfg)?;
            out.wall_secs = start.elapsed().as_secs_f64();
            Ok((None, out))
        }
        None => Ok((
            None,
            fail_outcome(
                FailureReason::NoProposal,
                "no grasp proposals".into(),
                start,
            ),
        )),
    }
}

/// Where to put a picked object.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlaceTarget {
    /// Target position of the object's origin on the table, world x, y (m); the object keeps
    /// its orientation relative to the gripper, the gripper keeps its orientation.
    pub xy_world: Vec2,
    /// Height above the table top at which the object's lowest point is released (m) (e.g. 0.01).
    pub release_height_m: f32,
}

/// The result of a pick-and-place.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlaceOutcome {
    /// The pick (success = lifted to the success height; no hold), or why it failed.
    pub pick: TrialOutcome,
    /// Whether the object was released and came to rest on the table near the target.
    pub placed: bool,
    /// Tool (`tcp`) world pose when the pads closed on the object.
    pub world_from_ee_before: Mat4,
    /// Tool world pose when the pads opened at the place pose.
    pub world_from_ee_after: Mat4,
    /// The object's world pose after release and settling (a new `PlacedObject` pose).
    pub world_from_object_final: Mat4,
    /// Horizontal distance of the final object origin from `xy_world` (m).
    pub place_error_m: f32,
}

/// Picks `target_instance` with `grasp` (approach, close, lift), carries it at the lift
/// height to above `place.xy_world`, lowers it until its lowest point is
/// `place.release_height_m` above the table, opens the pads, retreats along the approach and
/// lets the scene settle for 1 s. Returns the tool poses at grasp and at release and the
/// object's final pose, so that a new `Scene` can be built and the field updated with
/// `world_from_ee_after * world_from_ee_before.inverse()`.
pub fn pick_and_place(
    scene: &Scene,
    catalogue: &Catalogue,
    target_instance: u16,
    grasp: &Grasp,
    place: &PlaceTarget,
    cfg: &ExecConfig,
) -> Result<PlaceOutcome, ExecError> {
    let model = RobotModel::ur5_2f85()?;
    let start = Instant::now();
    let target_pose = scene
        .object(target_instance)
        .map(|o| o.world_from_object)
        .ok_or_else(|| ExecError::NoSuchTarget {
            scene: scene.name.clone(),
            instance_id: target_instance,
        })?;
    let unplaced = |pick: TrialOutcome| PlaceOutcome {
        pick,
        placed: false,
        world_from_ee_before: Mat4::IDENTITY,
        world_from_ee_after: Mat4::IDENTITY,
        world_from_object_final: target_pose,
        place_error_m: f32::INFINITY,
    };
    if !(place.xy_world.is_finite()
        && place.release_height_m.is_finite()
        && place.release_height_m >= 0.0)
    {
        return Err(ExecError::BadConfig {
            field: "place target",
            value: f64::from(place.xy_world.x),
            reason: "xy and release height must be finite, release height >= 0",
        });
    }
    let picked = match pick(&model, scene, catalogue, target_instance, grasp, cfg, start)? {
        Ok(p) => p,
        Err(outcome) => return Ok(unplaced(outcome)),
    };
    let Picked {
        mut sim,
        q_lifted,
        q_grasp,
        failure,
        lift_height_m,
        planned_secs,
        ..
    } = picked;
    let target = sim.target;
    let mk_pick = |sim: &Sim, f: Option<(FailureReason, String)>, h: f64| {
        let (failure, detail) = f.map_or((None, String::new()), |(r, d)| (Some(r), d));
        TrialOutcome {
            success: failure.is_none(),
            failure,
            detail,
            lift_height_m: h as f32,
            slip_m: 0.0,
            final_opening_m: sim.opening_m() as f32,
            final_pad_travel_m: sim.pad_travel().map(|t| t as f32),
            grasp_joints_rad: Some(q_grasp),
            planned_secs,
            simulated_secs: sim.secs() as f32,
            wall_secs: start.elapsed().as_secs_f64(),
        }
    };
    let failure = failure.or_else(|| {
        (lift_height_m < cfg.success_height_m).then(|| {
            (
                FailureReason::Missed,
                format!(
                    "target rose {lift_height_m:.3} m, below {:.3} m",
                    cfg.success_height_m
                ),
            )
        })
    });
    let ee_before = plan::tcp_at(&model, &q_grasp);
    if failure.is_some() {
        let mut out = unplaced(mk_pick(&sim, failure, lift_height_m));
        out.world_from_object_final = sim.body_pose(sim.objects[target].1).as_mat4();
        return Ok(out);
    }
    // Carry: tool translated so the object's origin goes over the place xy.
    let obj_now = sim.body_pose(sim.objects[target].1);
    let tcp_lifted = plan::tcp_at(&model, &q_lifted);
    let dxy = DVec3::new(
        f64::from(place.xy_world.x) - obj_now.w_axis.x,
        f64::from(place.xy_world.y) - obj_now.w_axis.y,
        0.0,
    );
    let carry_to = DMat4::from_translation(dxy) * tcp_lifted;
    let hulls = sim.target_hulls.clone();
    let lowest_point = |sim: &Sim| {
        let m = sim.body_pose(sim.objects[target].1).as_mat4();
        scenes::physics::lowest_point_z_m(&hulls, m)
    };
    // A carry or lower path that cannot be planned: the object stays where the lift left it.
    let unplannable = |sim: &Sim, d: String| {
        let mut out = unplaced(mk_pick(
            sim,
            Some((FailureReason::IkUnreachable, d)),
            lift_height_m,
        ));
        out.world_from_object_final = sim.body_pose(sim.objects[target].1).as_mat4();
        out
    };
    let carry = match plan::straight_path(
        &model,
        &q_lifted,
        &carry_to,
        cfg.lift_speed_mps,
        cfg.joint_speed_radps,
        0.01,
        "carry",
    ) {
        Ok(p) => p,
        Err(PlanFailure::Unreachable(d)) | Err(PlanFailure::Collision(d)) => {
            return Ok(unplannable(&sim, d));
        }
    };
    let q_carried = sim.run_path(&model, &carry, |_| true);
    let drop =
        f64::from(lowest_point(&sim) - scene.table.top_z_m() - place.release_height_m).max(0.0);
    let lower_to =
        DMat4::from_translation(DVec3::new(0.0, 0.0, -drop)) * plan::tcp_at(&model, &q_carried);
    let lower = match plan::straight_path(
        &model,
        &q_carried,
        &lower_to,
        cfg.lift_speed_mps,
        cfg.joint_speed_radps,
        0.01,
        "lower",
    ) {
        Ok(p) => p,
        Err(PlanFailure::Unreachable(d)) | Err(PlanFailure::Collision(d)) => {
            return Ok(unplannable(&sim, d));
        }
    };
    let q_release = sim.run_path(&model, &lower, |_| true);
    let ee_after = plan::tcp_at(&model, &q_release);
    // Open.
    let open_steps =
        (gripper::PAD_TRAVEL_M / cfg.closing_speed_mps / cfg.timestep_secs).ceil() as usize;
    let flange = model.flange_pose(&q_release);
    let from = sim.pad_travel()[0];
    for k in 1..=open_steps {
        let s = k as f64 / open_steps as f64;
        sim.set_pad_target(from * (1.0 - s));
        sim.step(flange);
    }
    // Retreat back along the approach.
    let approach = ee_after.x_axis.truncate();
    let retreat_to = DMat4::from_translation(-approach * cfg.pregrasp_offset_m) * ee_after;
    if let Ok(retreat) = plan::straight_path(
        &model,
        &q_release,
        &retreat_to,
        cfg.lift_speed_mps,
        cfg.joint_speed_radps,
        0.01,
        "retreat",
    ) {
        let q_end = sim.run_path(&model, &retreat, |_| true);
        sim.hold(&model, &q_end, 1.0, |_| true);
    } else {
        sim.hold(&model, &q_release, 1.0, |_| true);
    }
    let final_pose = sim.body_pose(sim.objects[target].1);
    let on_table = f64::from(lowest_point(&sim)) - f64::from(scene.table.top_z_m()) < 0.01;
    let err = ((final_pose.w_axis.x - f64::from(place.xy_world.x)).powi(2)
        + (final_pose.w_axis.y - f64::from(place.xy_world.y)).powi(2))
    .sqrt();
    let still = sim
        .world
        .bodies
        .get(sim.objects[target].1)
        .is_some_and(|b| b.linvel().length() < 0.02);
    Ok(PlaceOutcome {
        pick: mk_pick(&sim, None, lift_height_m),
        placed: on_table && still && err < 0.03,
        world_from_ee_before: ee_before.as_mat4(),
        world_from_ee_after: ee_after.as_mat4(),
        world_from_object_final: final_pose.as_mat4(),
        place_error_m: err as f32,
    })
}
