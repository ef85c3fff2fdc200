//! [`RapierPhysics`]: the grasp simulation in rapier 0.36 (the default backend).
//!
//! Model (see `reference/grasp-sim.md` sections 4, 5, 9):
//! - The gripper body (palm) is a dynamic body welded by an impulse fixed joint to a
//!   kinematic "mocap" body that is moved to the commanded flange pose every step (a
//!   kinematic multibody root ignores its kinematic target in rapier 0.36, section 5).
//! - The two pads are dynamic links of a multibody rooted at the palm, on prismatic joints
//!   along the closing axis with force-based position motors (max force = the grip force) and
//!   a DoF coupling q_right = q_left (the 2F-85 linkage keeps the fingers symmetric).
//! - Objects are dynamic, one body each with their convex pieces, per-piece masses and
//!   friction; the table is a fixed cuboid. Both are built by `scenes::physics`
//!   ([`scenes::physics::insert_table`], [`scenes::physics::insert_object`]), the builders
//!   scene settling uses.
//! - Friction is rapier's Coulomb model; the catalogue friction is the object-pad coefficient,
//!   so pad colliders combine with `Min` (which overrides the objects' `Average`).
//! - Time step, substeps and contact softness come from the `ExecConfig` (defaults 1/240 s,
//!   4, 120 Hz: the settings of section 5 under which a held 0.2 kg box shows <= 0.01 mm slip
//!   in 3 s; rapier's default 30 Hz lets 40 N pads sink centimetres into light objects).
//!
//! Insertion order (rapier's results depend on handle order): table, objects in scene order
//! (each body, then its pieces), mocap, palm, palm colliders, the palm weld, then per pad
//! (left, right) its body, colliders and prismatic joint, then the coupling.

use glam::{DMat4, DVec3, Vec3};
use rapier3d::prelude::{
    CoefficientCombineRule, ColliderBuilder, FixedJointBuilder, FrictionModel, ImpulseJointHandle,
    JointAxis, MotorModel, MultibodyDofCoupling, MultibodyJointHandle, PhysicsWorld,
    PrismaticJointBuilder, RigidBodyBuilder, RigidBodyHandle, SpringCoefficients,
};
use scenes::physics::{GRAVITY_WORLD_MPS2, RigidObject, insert_object, insert_table};

use super::{GraspPhysics, TrialSetup};
use crate::collision::pose_from_dmat4;
use crate::execute::{ExecConfig, ExecError};
use crate::gripper;
use crate::model::Shape;

/// The rapier world of one trial (see the module doc for the model).
pub struct RapierPhysics {
    world: PhysicsWorld,
    mocap: RigidBodyHandle,
    palm: RigidBodyHandle,
    pads: [RigidBodyHandle; 2],
    pad_joints: [MultibodyJointHandle; 2],
    _palm_joint: ImpulseJointHandle,
    /// Body of every object, [`TrialSetup::objects`] order.
    objects: Vec<RigidBodyHandle>,
    /// Gripper frame in the flange frame.
    flange_from_gripper: DMat4,
    /// Pad link frame in the gripper frame at zero travel (left, right).
    gripper_from_pad0: [DMat4; 2],
    /// Inward axis of each pad (gripper frame).
    pad_axis: [DVec3; 2],
    /// Pad motor stiffness (N/m) and damping (N s/m).
    pad_motor: (f32, f32),
    timestep_secs: f64,
    steps: u64,
}

/// A rapier collider for a URDF collision shape (rapier cylinders run along y, URDF ones
/// along z).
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

impl RapierPhysics {
    fn body_pose(&self, h: RigidBodyHandle) -> DMat4 {
        self.world.bodies.get(h).map_or(DMat4::IDENTITY, |b| {
            let p = b.position();
            DMat4::from_rotation_translation(p.rotation.as_dquat(), p.translation.as_dvec3())
        })
    }

    fn object(&self, index: usize) -> Option<&rapier3d::prelude::RigidBody> {
        self.objects
            .get(index)
            .and_then(|h| self.world.bodies.get(*h))
    }
}

impl GraspPhysics for RapierPhysics {
    fn load(setup: &TrialSetup<'_>, cfg: &ExecConfig) -> Result<Self, ExecError> {
        let model = setup.model;
        let mut world = PhysicsWorld::new();
        world.gravity = GRAVITY_WORLD_MPS2;
        let ip = &mut world.integration_parameters;
        ip.dt = cfg.timestep_secs as f32;
        ip.num_solver_iterations = cfg.substeps;
        ip.contact_softness = SpringCoefficients::new(
            cfg.contact_frequency_hz as f32,
            cfg.contact_damping_ratio as f32,
        );
        ip.friction_model = FrictionModel::Coulomb;

        insert_table(&mut world, setup.table, cfg.table_friction as f32);

        let mut objects = Vec::with_capacity(setup.objects.len());
        for o in setup.objects {
            let body = insert_object(
                &mut world,
                &RigidObject {
                    hulls: &o.hulls,
                    piece_masses_kg: &o.piece_masses_kg,
                    friction: o.friction,
                    linear_damping: cfg.object_linear_damping as f32,
                    angular_damping: cfg.object_angular_damping as f32,
                    world_from_object: o.world_from_object,
                },
            )
            .ok_or_else(|| ExecError::BadObject {
                scene: setup.scene_name.to_owned(),
                instance_id: o.instance_id,
                type_name: o.type_name.clone(),
                problem: "no convex collision piece".into(),
            })?;
            objects.push(body);
        }

        // Gripper: mocap (kinematic, no collider) + dynamic palm welded to it.
        let flange_from_gripper = model.flange_from_gripper();
        let world_from_gripper = setup.world_from_flange * flange_from_gripper;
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
        let pad_travel_m = setup.pad_travel_m;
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
            flange_from_gripper,
            gripper_from_pad0,
            pad_axis,
            pad_motor: (cfg.pad_stiffness_npm as f32, cfg.pad_damping_nspm as f32),
            timestep_secs: cfg.timestep_secs,
            steps: 0,
        })
    }

    fn timestep_secs(&self) -> f64 {
        self.timestep_secs
    }

    fn simulated_secs(&self) -> f64 {
        self.steps as f64 * self.timestep_secs
    }

    fn set_pad_target_m(&mut self, travel_m: f64) {
        let (k, d) = self.pad_motor;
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

    fn step(&mut self, world_from_flange: DMat4) {
        let pose = pose_from_dmat4(world_from_flange * self.flange_from_gripper);
        if let Some(b) = self.world.bodies.get_mut(self.mocap) {
            b.set_next_kinematic_position(pose);
        }
        self.world.step();
        self.steps += 1;
    }

    fn world_from_gripper(&self) -> DMat4 {
        self.body_pose(self.palm)
    }

    fn world_from_object(&self, index: usize) -> DMat4 {
        self.objects
            .get(index)
            .map_or(DMat4::IDENTITY, |h| self.body_pose(*h))
    }

    fn object_com_world_m(&self, index: usize) -> DVec3 {
        self.object(index)
            .map_or(DVec3::ZERO, |b| b.center_of_mass().as_dvec3())
    }

    fn object_speed_mps(&self, index: usize) -> f32 {
        self.object(index)
            .map_or(f32::INFINITY, |b| b.linvel().length())
    }

    fn pad_travel_m(&self) -> [f64; 2] {
        let g = self.body_pose(self.palm).inverse();
        std::array::from_fn(|side| {
            let rel = self.gripper_from_pad0[side].inverse() * g * self.body_pose(self.pads[side]);
            rel.w_axis.truncate().dot(self.pad_axis[side])
        })
    }
}
