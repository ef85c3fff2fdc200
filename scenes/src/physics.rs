//! Settling dropped objects on the table with rapier, and checking resting scenes.
//!
//! The table is a fixed cuboid collider whose top face is the table top; every object is
//! a dynamic body made of its convex collision pieces, with the catalogue mass spread over
//! them by volume (rapier's default density of 1 kg/m^3 is never used) and the catalogue
//! friction. The world is stepped single-threaded with a fixed time step, so the same
//! inputs give the same poses bit for bit.
//!
//! [`insert_table`] and [`insert_object`] build those bodies in a rapier world; they are shared
//! with the grasp simulation in `robots` (its rapier backend), so that settling and grasping
//! see the same table and the same objects.

use glam::{Mat4, Quat, Vec3};
use rapier3d::prelude::{
    ColliderBuilder, ColliderHandle, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle,
};
use serde::{Deserialize, Serialize};

use crate::scene::Table;
use crate::shapes::hull_volume_m3;

/// Parameters of the settling simulation. Every field has a documented default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SettleConfig {
    /// Simulation time step (s) (default: 1/120).
    pub timestep_secs: f32,
    /// Longest simulated time before a scene that is still moving is rejected (s) (default: 6.0).
    pub settle_max_secs: f32,
    /// An object is at rest below this linear speed (m/s) (default: 0.002).
    pub rest_linear_mps: f32,
    /// An object is at rest below this angular speed (rad/s) (default: 0.02).
    pub rest_angular_radps: f32,
    /// Every object must stay at rest this long before the scene counts as settled (s)
    /// (default: 0.25).
    pub rest_hold_secs: f32,
    /// Linear velocity damping (1/s), standing in for air drag (default: 0.2).
    pub linear_damping: f32,
    /// Angular velocity damping (1/s), standing in for rolling resistance, which rapier
    /// does not model (default: 1.0).
    pub angular_damping: f32,
    /// Friction coefficient of the table top (default: 0.6); rapier averages it with the
    /// object's.
    pub table_friction: f32,
    /// Velocity solver iterations per step (default: 8).
    pub solver_iterations: usize,
}

impl Default for SettleConfig {
    fn default() -> Self {
        Self {
            timestep_secs: 1.0 / 120.0,
            settle_max_secs: 6.0,
            rest_linear_mps: 0.002,
            rest_angular_radps: 0.02,
            rest_hold_secs: 0.25,
            linear_damping: 0.2,
            angular_damping: 1.0,
            table_friction: 0.6,
            solver_iterations: 8,
        }
    }
}

/// One object to drop: its convex pieces (object frame), mass, friction and start pose.
#[derive(Clone, Debug)]
pub struct DropObject<'a> {
    /// Convex collision pieces as hull vertices (object frame, m).
    pub hulls: &'a [Vec<Vec3>],
    /// Fraction of the mass carried by each hull, `[hulls]`; if the length differs from
    /// `hulls` (e.g. empty), the mass is spread by hull volume.
    pub mass_fractions: &'a [f32],
    /// Mass (kg).
    pub mass_kg: f32,
    /// Friction coefficient.
    pub friction: f32,
    /// Pose at the start of the drop.
    pub world_from_object: Mat4,
}

/// The result of a settling run.
#[derive(Clone, Debug, PartialEq)]
pub struct SettleOutcome {
    /// Final object poses, in input order.
    pub world_from_object: Vec<Mat4>,
    /// Whether every object came to rest within the time limit.
    pub at_rest: bool,
    /// Simulated time (s).
    pub simulated_secs: f32,
    /// Final (linear m/s, angular rad/s) speed of every object, in input order.
    pub final_speeds: Vec<(f32, f32)>,
}

/// Problems with the input of [`settle`].
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SettleError {
    /// An object has no usable convex piece.
    #[error("object {index}: no convex collision piece could be built from its hulls")]
    NoCollider {
        /// Index of the object in the input.
        index: usize,
    },
    /// An object's mass is not a positive finite number.
    #[error("object {index}: mass {mass_kg} kg is not positive and finite")]
    BadMass {
        /// Index of the object in the input.
        index: usize,
        /// The mass given.
        mass_kg: f32,
    },
    /// The configuration is unusable.
    #[error("settle config: {field} = {value} is invalid ({reason})")]
    BadConfig {
        /// Field name.
        field: &'static str,
        /// Value given.
        value: f32,
        /// Why it is invalid.
        reason: &'static str,
    },
}

impl SettleConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), SettleError> {
        let positive = [
            ("timestep_secs", self.timestep_secs),
            ("settle_max_secs", self.settle_max_secs),
            ("rest_linear_mps", self.rest_linear_mps),
            ("rest_angular_radps", self.rest_angular_radps),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(SettleError::BadConfig {
                    field,
                    value,
                    reason: "must be positive and finite",
                });
            }
        }
        let non_negative = [
            ("rest_hold_secs", self.rest_hold_secs),
            ("linear_damping", self.linear_damping),
            ("angular_damping", self.angular_damping),
            ("table_friction", self.table_friction),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SettleError::BadConfig {
                    field,
                    value,
                    reason: "must be non-negative and finite",
                });
            }
        }
        if self.solver_iterations == 0 {
            return Err(SettleError::BadConfig {
                field: "solver_iterations",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        Ok(())
    }
}

/// Gravity, world frame (m/s^2): 9.81 down world z.
pub const GRAVITY_WORLD_MPS2: Vec3 = Vec3::new(0.0, 0.0, -9.81);

/// Inserts the table as a fixed cuboid whose top face is the table top, with friction
/// coefficient `friction` (rapier averages it with the other collider's). Returns the body
/// and its collider.
pub fn insert_table(
    world: &mut PhysicsWorld,
    table: &Table,
    friction: f32,
) -> (RigidBodyHandle, ColliderHandle) {
    let half = Vec3::new(
        0.5 * table.size_m.x,
        0.5 * table.size_m.y,
        0.5 * table.thickness_m,
    );
    let table_centre = table.top_centre_world - Vec3::new(0.0, 0.0, half.z);
    world.insert(
        RigidBodyBuilder::fixed().translation(table_centre),
        ColliderBuilder::cuboid(half.x, half.y, half.z).friction(friction),
    )
}

/// One dynamic object for [`insert_object`]: its convex pieces with the mass each carries,
/// its friction, velocity damping and pose.
#[derive(Clone, Debug)]
pub struct RigidObject<'a> {
    /// Convex collision pieces as hull vertices (object frame, m).
    pub hulls: &'a [Vec<Vec3>],
    /// Mass carried by each piece (kg), `[hulls]`; a piece gets at least 1e-6 kg (rapier's
    /// default density of 1 kg/m^3 is never used).
    pub piece_masses_kg: &'a [f32],
    /// Friction coefficient of every piece (rapier's default `Average` combination).
    pub friction: f32,
    /// Linear velocity damping (1/s).
    pub linear_damping: f32,
    /// Angular velocity damping (1/s).
    pub angular_damping: f32,
    /// Pose of the object frame (rigid; a scale is ignored).
    pub world_from_object: Mat4,
}

/// Inserts a dynamic body for `object` and one convex-hull collider per piece, in piece
/// order. Pieces from which rapier builds no convex hull are skipped; `None` when none could
/// be built (the body stays in the world, without colliders).
pub fn insert_object(
    world: &mut PhysicsWorld,
    object: &RigidObject<'_>,
) -> Option<RigidBodyHandle> {
    let (_, rotation, translation) = object.world_from_object.to_scale_rotation_translation();
    let body = world.bodies.insert(
        RigidBodyBuilder::dynamic()
            .translation(translation)
            .rotation(rotation.to_scaled_axis())
            .linear_damping(object.linear_damping)
            .angular_damping(object.angular_damping),
    );
    let mut any = false;
    for (hull, mass) in object.hulls.iter().zip(object.piece_masses_kg) {
        if let Some(collider) = ColliderBuilder::convex_hull(hull) {
            world.colliders.insert_with_parent(
                collider.mass(mass.max(1e-6)).friction(object.friction),
                body,
                &mut world.bodies,
            );
            any = true;
        }
    }
    any.then_some(body)
}

/// Drops the objects onto the table and steps until all are at rest (or the time limit).
pub fn settle(
    objects: &[DropObject<'_>],
    table: &Table,
    config: &SettleConfig,
) -> Result<SettleOutcome, SettleError> {
    config.validate()?;
    let mut world = PhysicsWorld::new();
    world.gravity = GRAVITY_WORLD_MPS2;
    world.integration_parameters.dt = config.timestep_secs;
    world.integration_parameters.num_solver_iterations = config.solver_iterations;

    insert_table(&mut world, table, config.table_friction);

    let mut handles: Vec<RigidBodyHandle> = Vec::with_capacity(objects.len());
    for (index, object) in objects.iter().enumerate() {
        if !(object.mass_kg.is_finite() && object.mass_kg > 0.0) {
            return Err(SettleError::BadMass {
                index,
                mass_kg: object.mass_kg,
            });
        }
        let volume: f32 = object.hulls.iter().map(|h| hull_volume_m3(h)).sum();
        if !(volume.is_finite() && volume > 0.0) {
            return Err(SettleError::NoCollider { index });
        }
        let density = object.mass_kg / volume;
        let by_fraction = object.mass_fractions.len() == object.hulls.len();
        let piece_masses_kg: Vec<f32> = object
            .hulls
            .iter()
            .enumerate()
            .map(|(k, hull)| {
                if by_fraction {
                    object.mass_kg * object.mass_fractions[k]
                } else {
                    density * hull_volume_m3(hull)
                }
            })
            .collect();
        let body = insert_object(
            &mut world,
            &RigidObject {
                hulls: object.hulls,
                piece_masses_kg: &piece_masses_kg,
                friction: object.friction,
                linear_damping: config.linear_damping,
                angular_damping: config.angular_damping,
                world_from_object: object.world_from_object,
            },
        )
        .ok_or(SettleError::NoCollider { index })?;
        handles.push(body);
    }

    let max_steps = (config.settle_max_secs / config.timestep_secs).ceil() as usize;
    let hold_steps = (config.rest_hold_secs / config.timestep_secs).ceil() as usize;
    let mut rest_steps = 0;
    let mut steps = 0;
    while steps < max_steps {
        world.step();
        steps += 1;
        let all_rest = handles.iter().all(|h| {
            world.bodies.get(*h).is_none_or(|b| {
                b.is_sleeping()
                    || (b.linvel().length() < config.rest_linear_mps
                        && b.angvel().length() < config.rest_angular_radps)
            })
        });
        rest_steps = if all_rest { rest_steps + 1 } else { 0 };
        if rest_steps > hold_steps {
            break;
        }
    }
    let poses = handles
        .iter()
        .map(|h| {
            world.bodies.get(*h).map_or(Mat4::IDENTITY, |b| {
                let pose = b.position();
                Mat4::from_rotation_translation(pose.rotation, pose.translation)
            })
        })
        .collect();
    let final_speeds = handles
        .iter()
        .map(|h| {
            world
                .bodies
                .get(*h)
                .map_or((0.0, 0.0), |b| (b.linvel().length(), b.angvel().length()))
        })
        .collect();
    Ok(SettleOutcome {
        world_from_object: poses,
        final_speeds,
        at_rest: rest_steps > hold_steps,
        simulated_secs: steps as f32 * config.timestep_secs,
    })
}

/// Deepest penetration (m, >= 0) between the convex pieces of two placed objects, via
/// parry's contact query; 0 when they do not touch.
pub fn penetration_depth_m(
    hulls_a: &[Vec<Vec3>],
    world_from_a: Mat4,
    hulls_b: &[Vec<Vec3>],
    world_from_b: Mat4,
) -> f32 {
    use parry3d::math::Pose;
    use parry3d::shape::ConvexPolyhedron;
    let pose = |m: Mat4| {
        let (_, r, t) = m.to_scale_rotation_translation();
        Pose::from_parts(t, r)
    };
    let (pa, pb) = (pose(world_from_a), pose(world_from_b));
    let shapes_b: Vec<ConvexPolyhedron> = hulls_b
        .iter()
        .filter_map(|h| ConvexPolyhedron::from_convex_hull(h))
        .collect();
    let mut deepest = 0.0_f32;
    for ha in hulls_a {
        let Some(sa) = ConvexPolyhedron::from_convex_hull(ha) else {
            continue;
        };
        for sb in &shapes_b {
            if let Ok(Some(c)) = parry3d::query::contact(&pa, &sa, &pb, sb, 0.0) {
                deepest = deepest.max(-c.dist);
            }
        }
    }
    deepest
}

/// Lowest point (world z, m) of an object's convex pieces at a pose.
pub fn lowest_point_z_m(hulls: &[Vec<Vec3>], world_from_object: Mat4) -> f32 {
    hulls
        .iter()
        .flatten()
        .map(|p| world_from_object.transform_point3(*p).z)
        .fold(f32::INFINITY, f32::min)
}

/// Angle (rad) between an object's z axis and world +z.
pub fn tilt_rad(world_from_object: Mat4) -> f32 {
    let z = world_from_object
        .transform_vector3(Vec3::Z)
        .normalize_or_zero();
    z.dot(Vec3::Z).clamp(-1.0, 1.0).acos()
}

/// A rigid pose from yaw about world z and a translation.
pub fn yaw_pose(yaw_rad: f32, translation_m: Vec3) -> Mat4 {
    Mat4::from_rotation_translation(Quat::from_rotation_z(yaw_rad), translation_m)
}
