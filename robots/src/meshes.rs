//! World-frame triangle meshes of the UR5 and the 2F-85 for pictures: every collision element
//! of the robot description (boxes, cylinders, spheres; the same geometry the collision checks
//! use) as a closed [`TriMesh`] at the link poses of a configuration.
//!
//! The arm links are placed by forward kinematics of the arm joints. The gripper links (the
//! [`GRIPPER_LINK`](crate::model::GRIPPER_LINK) body and its descendants, the pads) are placed
//! relative to a given gripper pose, so that a picture of a simulated trial shows the gripper
//! where the physics engine has it (it follows the commanded flange closely, not exactly), with
//! each pad at its own simulated travel.

use glam::{DMat4, DVec3, Vec3};
use scenes::TriMesh;
use scenes::sensor::{box_mesh, cylinder_mesh, sphere_mesh};

use crate::ik::Joints;
use crate::model::{RobotModel, Shape};

/// Segments around a cylinder's axis.
const CYLINDER_SEGMENTS: u32 = 24;
/// Rings and segments of a sphere.
const SPHERE_RINGS: u32 = 10;
/// Segments around a sphere's axis.
const SPHERE_SEGMENTS: u32 = 16;

/// Which part of the robot a mesh belongs to (for its material).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RobotPart {
    /// A UR5 link (base to wrist 3).
    Arm,
    /// The gripper body (`robotiq_base`).
    GripperBody,
    /// A finger with its pad (`left_pad`, `right_pad`).
    Pad,
}

/// One collision element of the robot as a world-frame mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotPartMesh {
    /// The link's name.
    pub link: String,
    /// The collision element's name.
    pub element: String,
    /// The part of the robot.
    pub part: RobotPart,
    /// The closed mesh, world frame (m), unit normals.
    pub mesh_world: TriMesh,
}

/// A shape as a closed mesh in its own frame (centred on the shape frame's origin, cylinders
/// along its z axis, as in the URDF).
pub fn shape_mesh(shape: &Shape) -> TriMesh {
    let (mut mesh, base_z) = match *shape {
        Shape::Box { half_extents_m } => (
            box_mesh((2.0 * half_extents_m).as_vec3()),
            half_extents_m.z as f32,
        ),
        Shape::Cylinder {
            radius_m,
            half_length_m,
        } => (
            cylinder_mesh(
                radius_m as f32,
                (2.0 * half_length_m) as f32,
                CYLINDER_SEGMENTS,
            ),
            half_length_m as f32,
        ),
        Shape::Sphere { radius_m } => (
            sphere_mesh(radius_m as f32, SPHERE_RINGS, SPHERE_SEGMENTS),
            radius_m as f32,
        ),
    };
    // The scenes meshes rest on z = 0; the URDF shapes are centred.
    for p in &mut mesh.positions {
        p.z -= base_z;
    }
    mesh
}

/// `mesh` moved by the rigid transform `world_from_mesh`.
fn transformed(mesh: &TriMesh, world_from_mesh: DMat4) -> TriMesh {
    let m = world_from_mesh;
    TriMesh {
        positions: mesh
            .positions
            .iter()
            .map(|p| m.transform_point3(p.as_dvec3()).as_vec3())
            .collect(),
        normals: mesh
            .normals
            .iter()
            .map(|n| {
                m.transform_vector3(n.as_dvec3())
                    .try_normalize()
                    .unwrap_or(DVec3::Z)
                    .as_vec3()
            })
            .collect(),
        uvs: mesh.uvs.clone(),
        triangles: mesh.triangles.clone(),
    }
}

/// Whether each link is the gripper body or one of its descendants, indexed like `links`.
fn gripper_links(model: &RobotModel) -> Vec<bool> {
    let mut in_gripper = vec![false; model.links.len()];
    in_gripper[model.gripper_link] = true;
    // Joints are in topological order: parents are marked before their children.
    for j in &model.joints {
        if in_gripper[j.parent] {
            in_gripper[j.child] = true;
        }
    }
    in_gripper
}

/// World-frame meshes of every collision element of the robot at arm joints `arm_joints_rad`
/// with the pads at `pad_travel_m` (left, right inward travel from fully open, m). The gripper
/// body and pads are placed at `world_from_gripper` when given (e.g. the simulated gripper of a
/// [`Keyframe`](crate::execute::Keyframe)), else where the arm's forward kinematics puts them.
/// The robot base is at the world origin (the description's root link). Link order of the
/// description, elements in their order.
pub fn robot_meshes(
    model: &RobotModel,
    arm_joints_rad: &Joints,
    pad_travel_m: [f64; 2],
    world_from_gripper: Option<DMat4>,
) -> Vec<RobotPartMesh> {
    let poses = model.link_poses_with_pads(arm_joints_rad, pad_travel_m);
    let in_gripper = gripper_links(model);
    // Gripper links: the given gripper pose times the link's pose in the gripper frame.
    let gripper_correction =
        world_from_gripper.map_or(DMat4::IDENTITY, |g| g * poses[model.gripper_link].inverse());
    let mut out = Vec::new();
    for (li, link) in model.links.iter().enumerate() {
        let world_from_link = if in_gripper[li] {
            gripper_correction * poses[li]
        } else {
            poses[li]
        };
        let part = if !in_gripper[li] {
            RobotPart::Arm
        } else if model
            .pad_joints
            .iter()
            .any(|j| model.joints[*j].child == li)
        {
            RobotPart::Pad
        } else {
            RobotPart::GripperBody
        };
        for c in &link.collisions {
            out.push(RobotPartMesh {
                link: link.name.clone(),
                element: c.name.clone(),
                part,
                mesh_world: transformed(&shape_mesh(&c.shape), world_from_link * c.link_from_shape),
            });
        }
    }
    out
}

/// Axis-aligned bounds `(min, max)` of a set of meshes (m); `None` when they have no vertex.
pub fn bounds_of(meshes: &[RobotPartMesh]) -> Option<(Vec3, Vec3)> {
    meshes
        .iter()
        .filter_map(|m| m.mesh_world.bounds())
        .reduce(|(lo, hi), (l, h)| (lo.min(l), hi.max(h)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::execute::{ExecConfig, home_joints};
    use crate::gripper;

    fn valid(mesh: &TriMesh) -> bool {
        let v = mesh.positions.len();
        !mesh.triangles.is_empty()
            && mesh.normals.len() == v
            && mesh.uvs.len() == v
            && mesh.positions.iter().all(|p| p.is_finite())
            && mesh
                .normals
                .iter()
                .all(|n| n.is_finite() && (n.length() - 1.0).abs() < 1e-4)
            && mesh.triangles.iter().flatten().all(|i| (*i as usize) < v)
    }

    #[test]
    fn robot_meshes_are_finite_valid_and_cover_every_collision_element() {
        let model = RobotModel::ur5_2f85().unwrap();
        let q = home_joints(&model, &ExecConfig::default()).unwrap();
        let meshes = robot_meshes(&model, &q, [0.01, 0.02], None);
        let elements: usize = model.links.iter().map(|l| l.collisions.len()).sum();
        assert_eq!(meshes.len(), elements);
        for m in &meshes {
            assert!(valid(&m.mesh_world), "{} {}", m.link, m.element);
        }
        for part in [RobotPart::Arm, RobotPart::GripperBody, RobotPart::Pad] {
            assert!(meshes.iter().any(|m| m.part == part), "{part:?}");
        }
    }

    #[test]
    fn shape_meshes_are_centred_and_outward_facing() {
        for shape in [
            Shape::Box {
                half_extents_m: DVec3::new(0.1, 0.2, 0.3),
            },
            Shape::Cylinder {
                radius_m: 0.05,
                half_length_m: 0.1,
            },
            Shape::Sphere { radius_m: 0.04 },
        ] {
            let m = shape_mesh(&shape);
            let (lo, hi) = m.bounds().unwrap();
            assert!((lo + hi).length() < 1e-5, "{shape:?}: {lo} {hi}");
            // Every face normal points away from the centre (convex, centred).
            for t in &m.triangles {
                let [a, b, c] = t.map(|i| m.positions[i as usize]);
                let n = (b - a).cross(c - a);
                assert!(n.dot(a + b + c) > 0.0, "{shape:?}: inward triangle {t:?}");
            }
        }
    }

    fn fk_gripper_pose(model: &RobotModel, q: &Joints) -> DMat4 {
        model.link_poses(q, 0.0)[model.gripper_link]
    }

    #[test]
    fn the_first_arm_link_stands_at_the_base_and_the_gripper_at_its_pose() {
        let model = RobotModel::ur5_2f85().unwrap();
        let q = home_joints(&model, &ExecConfig::default()).unwrap();
        let fk = robot_meshes(&model, &q, [0.0; 2], None);
        let base = fk.iter().find(|m| m.part == RobotPart::Arm).unwrap();
        assert_eq!(base.link, model.links[model.root].name);
        let (lo, hi) = base.mesh_world.bounds().unwrap();
        assert!(
            lo.x < 0.0 && hi.x > 0.0 && lo.y < 0.0 && hi.y > 0.0,
            "{lo} {hi}"
        );
        assert!(lo.z.abs() < 1e-4, "the base stands on z = 0: {lo}");
        // A gripper pose away from the arm's: the gripper meshes go there, the arm stays.
        let world_from_gripper =
            DMat4::from_translation(DVec3::new(0.5, -0.2, 0.3)) * DMat4::from_rotation_y(0.7);
        let moved = robot_meshes(
            &model,
            &q,
            [gripper::PAD_TRAVEL_M; 2],
            Some(world_from_gripper),
        );
        let gripper: Vec<RobotPartMesh> = moved
            .iter()
            .filter(|m| m.part != RobotPart::Arm)
            .cloned()
            .collect();
        let origin = world_from_gripper.w_axis.truncate();
        let reach = gripper::FINGERTIP_M + 0.06;
        let fk_gripper_from_world = fk_gripper_pose(&model, &q).inverse();
        let fk_gripper = fk.iter().filter(|m| m.part != RobotPart::Arm);
        for (m, f) in gripper.iter().zip(fk_gripper) {
            for (p, pf) in m.mesh_world.positions.iter().zip(&f.mesh_world.positions) {
                let p = p.as_dvec3();
                assert!(
                    (p - origin).length() < reach,
                    "{} {p} vs {origin}",
                    m.element
                );
                // The same point of the gripper frame as in the FK placement (open pads
                // there: compare the body only).
                if m.part == RobotPart::GripperBody {
                    let local = world_from_gripper.inverse().transform_point3(p);
                    let local_fk = fk_gripper_from_world.transform_point3(pf.as_dvec3());
                    assert!((local - local_fk).length() < 1e-5, "{local} vs {local_fk}");
                }
            }
        }
        let arm = |ms: &[RobotPartMesh]| {
            ms.iter()
                .filter(|m| m.part == RobotPart::Arm)
                .map(|m| m.mesh_world.clone())
                .collect::<Vec<_>>()
        };
        assert_eq!(arm(&fk), arm(&moved));
        // Closed pads are nearer each other than open ones.
        let pad_gap = |ms: &[RobotPartMesh]| {
            let pads: Vec<Vec3> = ms
                .iter()
                .filter(|m| m.part == RobotPart::Pad)
                .map(|m| {
                    let (l, h) = m.mesh_world.bounds().unwrap();
                    0.5 * (l + h)
                })
                .collect();
            pads.windows(2)
                .map(|w| (w[0] - w[1]).length())
                .fold(0.0, f32::max)
        };
        assert!(pad_gap(&moved) + 0.05 < pad_gap(&fk));
    }
}
