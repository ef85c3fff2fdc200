//! Collision checks of the arm and gripper against the table and the scene objects (parry).
//!
//! Robot geometry is the URDF's collision elements (boxes, cylinders, spheres) at the link
//! poses of a configuration; obstacles are the table board (a cuboid whose top face is the
//! table top) and every scene object as its catalogue convex pieces at its pose. A pair
//! collides when its parry distance is below the clearance. The base and shoulder links
//! stand on the table and are not checked against it. There is no self-collision check (the
//! trajectories are short moves between IK solutions of one branch).

use glam::{DMat4, Mat4, Quat, Vec3};
use parry3d::bounding_volume::{Aabb, BoundingVolume as _};
use parry3d::math::Pose;
use parry3d::shape::{Ball, ConvexPolyhedron, Cuboid, Cylinder, Shape as ParryShape};
use scenes::{Catalogue, Scene};

use crate::ik::Joints;
use crate::model::{RobotModel, Shape};

/// What an obstacle is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Obstacle {
    /// The table board.
    Table,
    /// A scene object, by instance id.
    Object(u16),
}

/// One robot collision element that touches an obstacle.
#[derive(Clone, Debug, PartialEq)]
pub struct Contact {
    /// Robot link name.
    pub link: String,
    /// Collision element name.
    pub element: String,
    /// The obstacle.
    pub obstacle: Obstacle,
    /// Signed distance (m, negative = penetration depth), below the clearance.
    pub distance_m: f32,
}

struct ObstacleShape {
    obstacle: Obstacle,
    pose: Pose,
    shape: Box<dyn ParryShape>,
    aabb: Aabb,
}

/// The obstacles of a scene, ready for queries.
pub struct Obstacles {
    shapes: Vec<ObstacleShape>,
}

/// A rigid glam `Mat4` (f32) as a parry pose.
pub fn pose_from_mat4(m: Mat4) -> Pose {
    let (_, r, t) = m.to_scale_rotation_translation();
    Pose::from_parts(t, r)
}

/// A rigid glam `DMat4` (f64) as a parry pose.
pub fn pose_from_dmat4(m: DMat4) -> Pose {
    let (_, r, t) = m.to_scale_rotation_translation();
    Pose::from_parts(t.as_vec3(), r.as_quat().normalize())
}

impl Obstacles {
    /// The table and all objects of a scene. Objects whose type is not in the catalogue, or
    /// whose hulls give no convex piece, are left out (execution reports them earlier).
    pub fn from_scene(scene: &Scene, catalogue: &Catalogue) -> Self {
        let mut shapes = Vec::new();
        let t = &scene.table;
        let half = Vec3::new(0.5 * t.size_m.x, 0.5 * t.size_m.y, 0.5 * t.thickness_m);
        let pose = Pose::from_parts(
            t.top_centre_world - Vec3::new(0.0, 0.0, half.z),
            Quat::IDENTITY,
        );
        let cuboid = Cuboid::new(half);
        shapes.push(ObstacleShape {
            obstacle: Obstacle::Table,
            aabb: cuboid.compute_aabb(&pose),
            pose,
            shape: Box::new(cuboid),
        });
        for o in &scene.objects {
            let Some(ty) = catalogue.get(&o.type_name) else {
                continue;
            };
            let pose = pose_from_mat4(o.world_from_object);
            for hull in ty.collision_hulls() {
                if let Some(poly) = ConvexPolyhedron::from_convex_hull(&hull) {
                    shapes.push(ObstacleShape {
                        obstacle: Obstacle::Object(o.instance_id),
                        aabb: poly.compute_aabb(&pose),
                        pose,
                        shape: Box::new(poly),
                    });
                }
            }
        }
        Self { shapes }
    }
}

/// Which robot links a check covers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkSet {
    /// Every link.
    All,
    /// The arm links only (up to and including the flange, not the gripper).
    ArmOnly,
    /// The gripper only (body and pads).
    GripperOnly,
}

/// A robot collision element at a world pose.
struct PlacedElement<'a> {
    link: &'a str,
    element: &'a str,
    pose: Pose,
    shape: Box<dyn ParryShape>,
}

fn placed_elements<'a>(
    model: &'a RobotModel,
    q: &Joints,
    pad_travel_m: f64,
    links: LinkSet,
) -> Vec<PlacedElement<'a>> {
    let poses = model.link_poses(q, pad_travel_m);
    let gripper_links = gripper_link_indices(model);
    let mut out = Vec::new();
    for (li, link) in model.links.iter().enumerate() {
        let is_gripper = gripper_links.contains(&li);
        let keep = match links {
            LinkSet::All => true,
            LinkSet::ArmOnly => !is_gripper,
            LinkSet::GripperOnly => is_gripper,
        };
        if !keep {
            continue;
        }
        for c in &link.collisions {
            let world = poses[li] * c.link_from_shape;
            let (shape, pose): (Box<dyn ParryShape>, DMat4) = match c.shape {
                Shape::Box { half_extents_m } => {
                    (Box::new(Cuboid::new(half_extents_m.as_vec3())), world)
                }
                // parry cylinders are along y; URDF cylinders along z.
                Shape::Cylinder {
                    radius_m,
                    half_length_m,
                } => (
                    Box::new(Cylinder::new(half_length_m as f32, radius_m as f32)),
                    world * DMat4::from_rotation_x(std::f64::consts::FRAC_PI_2),
                ),
                Shape::Sphere { radius_m } => (Box::new(Ball::new(radius_m as f32)), world),
            };
            out.push(PlacedElement {
                link: &link.name,
                element: &c.name,
                pose: pose_from_dmat4(pose),
                shape,
            });
        }
    }
    out
}

/// Links of the gripper: the gripper body and every link below it.
pub fn gripper_link_indices(model: &RobotModel) -> Vec<usize> {
    let mut out = vec![model.gripper_link];
    for j in &model.joints {
        if out.contains(&j.parent) && !out.contains(&j.child) {
            out.push(j.child);
        }
    }
    out
}

/// Links that stand on the table and are never checked against it.
const MOUNTED_LINKS: [&str; 2] = ["base_link", "shoulder_link"];

/// Every robot element closer than `clearance_m` (negative: deeper than `-clearance_m`) to an obstacle at configuration `q` with
/// pad travel `pad_travel_m`, over the links of `links`, skipping obstacles for which
/// `ignore` is true. Sorted by link, element and obstacle order.
pub fn contacts(
    model: &RobotModel,
    obstacles: &Obstacles,
    q: &Joints,
    pad_travel_m: f64,
    links: LinkSet,
    clearance_m: f32,
    ignore: &dyn Fn(Obstacle) -> bool,
) -> Vec<Contact> {
    let mut out = Vec::new();
    for e in placed_elements(model, q, pad_travel_m, links) {
        let aabb = e.shape.compute_aabb(&e.pose).loosened(clearance_m.max(0.0));
        for o in &obstacles.shapes {
            if ignore(o.obstacle) {
                continue;
            }
            if o.obstacle == Obstacle::Table && MOUNTED_LINKS.contains(&e.link) {
                continue;
            }
            if !aabb.intersects(&o.aabb) {
                continue;
            }
            let Ok(Some(c)) = parry3d::query::contact(
                &e.pose,
                e.shape.as_ref(),
                &o.pose,
                o.shape.as_ref(),
                clearance_m.max(0.0),
            ) else {
                continue;
            };
            if c.dist < clearance_m {
                out.push(Contact {
                    link: e.link.to_string(),
                    element: e.element.to_string(),
                    obstacle: o.obstacle,
                    distance_m: c.dist,
                });
            }
        }
    }
    out
}
