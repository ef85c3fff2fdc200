//! The robot description: the UR5 + 2F-85 URDF loaded with urdf-rs into a kinematic tree,
//! validated, with forward kinematics of every link.

use std::path::Path;

use glam::{DMat3, DMat4, DQuat, DVec3};

use crate::ik::Joints;

/// The bundled description (`robots/urdf/ur5_2f85.urdf`).
pub const UR5_2F85_URDF: &str = include_str!("../urdf/ur5_2f85.urdf");

/// Names of the six arm joints, shoulder pan first.
pub const ARM_JOINTS: [&str; 6] = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
];
/// Names of the two pad joints (left, right).
pub const PAD_JOINTS: [&str; 2] = ["left_pad_joint", "right_pad_joint"];
/// The flange link.
pub const FLANGE_LINK: &str = "tool0";
/// The gripper body link (GraspNet grasp frame axes, origin at the flange).
pub const GRIPPER_LINK: &str = "robotiq_base";
/// The link at the centre between the pad faces.
pub const TCP_LINK: &str = "tcp";
/// The wrist camera's optical frame (OpenCV axes).
pub const CAMERA_LINK: &str = "camera_color_optical_frame";

/// Errors loading a robot description; each names the element that is wrong.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file could not be read.
    #[error("cannot read URDF {path}: {source}")]
    Read {
        /// The path given.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// urdf-rs refused the XML.
    #[error("malformed URDF: {0}")]
    Parse(String),
    /// An element is present but wrong.
    #[error("URDF {element}: {problem}")]
    BadElement {
        /// The element, e.g. `joint "elbow_joint"` or `link "tool0" collision 0`.
        element: String,
        /// What is wrong with it.
        problem: String,
    },
}

fn bad(element: impl Into<String>, problem: impl Into<String>) -> ModelError {
    ModelError::BadElement {
        element: element.into(),
        problem: problem.into(),
    }
}

/// Kind of a joint of the tree.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis (rad).
    Revolute,
    /// Translation along the axis (m).
    Prismatic,
    /// Rigid.
    Fixed,
}

/// One joint of the tree.
#[derive(Clone, Debug, PartialEq)]
pub struct JointModel {
    /// Joint name.
    pub name: String,
    /// Kind.
    pub kind: JointKind,
    /// Parent link index.
    pub parent: usize,
    /// Child link index.
    pub child: usize,
    /// Pose of the joint frame in the parent link frame (the URDF `origin`).
    pub parent_from_joint: DMat4,
    /// Unit axis in the joint frame.
    pub axis: DVec3,
    /// Position limits (rad or m); infinite for fixed joints.
    pub limits: (f64, f64),
    /// Speed limit (rad/s or m/s).
    pub velocity_limit: f64,
}

/// Collision geometry of a link, in its own frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// A box with half extents (m).
    Box {
        /// Half extents along x, y, z (m).
        half_extents_m: DVec3,
    },
    /// A cylinder along the shape frame's z axis.
    Cylinder {
        /// Radius (m).
        radius_m: f64,
        /// Half of the length (m).
        half_length_m: f64,
    },
    /// A sphere.
    Sphere {
        /// Radius (m).
        radius_m: f64,
    },
}

/// One collision element of a link.
#[derive(Clone, Debug, PartialEq)]
pub struct CollisionModel {
    /// Name of the element (or `link#index`).
    pub name: String,
    /// Pose of the shape in the link frame.
    pub link_from_shape: DMat4,
    /// The geometry.
    pub shape: Shape,
}

/// One link of the tree.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkModel {
    /// Link name.
    pub name: String,
    /// Mass (kg), 0 for frame-only links.
    pub mass_kg: f64,
    /// Collision elements.
    pub collisions: Vec<CollisionModel>,
}

/// The loaded, validated description: links, joints in topological order and the
/// indices of the UR5 + 2F-85 parts.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotModel {
    /// Links, in URDF order.
    pub links: Vec<LinkModel>,
    /// Joints, parents before children.
    pub joints: Vec<JointModel>,
    /// Index of the root link.
    pub root: usize,
    /// Indices (into `joints`) of the arm joints, [`ARM_JOINTS`] order.
    pub arm_joints: [usize; 6],
    /// Indices of the pad joints (left, right).
    pub pad_joints: [usize; 2],
    /// Link index of [`FLANGE_LINK`].
    pub flange_link: usize,
    /// Link index of [`GRIPPER_LINK`].
    pub gripper_link: usize,
    /// Link index of [`TCP_LINK`].
    pub tcp_link: usize,
    /// Link index of [`CAMERA_LINK`].
    pub camera_link: usize,
}

fn pose_of(p: &urdf_rs::Pose) -> DMat4 {
    let [r, pi, y] = p.rpy.0;
    // URDF rpy: fixed-axis roll about x, then pitch about y, then yaw about z = Rz Ry Rx.
    let rot = DQuat::from_rotation_z(y) * DQuat::from_rotation_y(pi) * DQuat::from_rotation_x(r);
    DMat4::from_rotation_translation(rot, DVec3::from_array(p.xyz.0))
}

fn finite_pose(p: &urdf_rs::Pose) -> bool {
    p.xyz.0.iter().chain(p.rpy.0.iter()).all(|v| v.is_finite())
}

impl RobotModel {
    /// The bundled UR5 + 2F-85 description.
    pub fn ur5_2f85() -> Result<Self, ModelError> {
        Self::from_urdf_str(UR5_2F85_URDF)
    }

    /// Loads and validates a URDF file.
    pub fn from_urdf_file(path: &Path) -> Result<Self, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_urdf_str(&text)
    }

    /// Loads and validates URDF text: every joint names existing links, the links form one
    /// tree, axes are non-zero, limits ordered, geometry positive and finite, and the UR5 arm
    /// joints, pad joints, flange, gripper, tcp and camera links are present.
    pub fn from_urdf_str(text: &str) -> Result<Self, ModelError> {
        let robot =
            urdf_rs::read_from_string(text).map_err(|e| ModelError::Parse(e.to_string()))?;
        let mut links = Vec::with_capacity(robot.links.len());
        for link in &robot.links {
            let element = format!("link {:?}", link.name);
            if links.iter().any(|l: &LinkModel| l.name == link.name) {
                return Err(bad(element, "duplicate link name"));
            }
            let mass_kg = link.inertial.mass.value;
            if !(mass_kg.is_finite() && mass_kg >= 0.0) {
                return Err(bad(
                    element,
                    format!("mass {mass_kg} is not finite and >= 0"),
                ));
            }
            let mut collisions = Vec::with_capacity(link.collision.len());
            for (k, c) in link.collision.iter().enumerate() {
                let name = c
                    .name
                    .clone()
                    .unwrap_or_else(|| format!("{}#{k}", link.name));
                let element = format!("link {:?} collision {:?}", link.name, name);
                if !finite_pose(&c.origin) {
                    return Err(bad(element, "origin is not finite"));
                }
                let positive = |v: f64| v.is_finite() && v > 0.0;
                let shape = match &c.geometry {
                    urdf_rs::Geometry::Box { size } => {
                        if !size.0.iter().all(|v| positive(*v)) {
                            return Err(bad(
                                element,
                                format!("box size {:?} must be positive", size.0),
                            ));
                        }
                        Shape::Box {
                            half_extents_m: DVec3::from_array(size.0) * 0.5,
                        }
                    }
                    urdf_rs::Geometry::Cylinder { radius, length }
                    | urdf_rs::Geometry::Capsule { radius, length } => {
                        if !(positive(*radius) && positive(*length)) {
                            return Err(bad(
                                element,
                                format!(
                                    "cylinder radius {radius} / length {length} must be positive"
                                ),
                            ));
                        }
                        Shape::Cylinder {
                            radius_m: *radius,
                            half_length_m: 0.5 * length,
                        }
                    }
                    urdf_rs::Geometry::Sphere { radius } => {
                        if !positive(*radius) {
                            return Err(bad(
                                element,
                                format!("sphere radius {radius} must be positive"),
                            ));
                        }
                        Shape::Sphere { radius_m: *radius }
                    }
                    urdf_rs::Geometry::Mesh { filename, .. } => {
                        return Err(bad(
                            element,
                            format!(
                                "mesh {filename:?}: only box, cylinder and sphere collisions are supported"
                            ),
                        ));
                    }
                };
                collisions.push(CollisionModel {
                    name,
                    link_from_shape: pose_of(&c.origin),
                    shape,
                });
            }
            links.push(LinkModel {
                name: link.name.clone(),
                mass_kg,
                collisions,
            });
        }
        let link_index = |name: &str, element: &str| {
            links.iter().position(|l| l.name == name).ok_or_else(|| {
                bad(
                    element,
                    format!("names link {name:?}, which does not exist"),
                )
            })
        };
        let mut joints = Vec::with_capacity(robot.joints.len());
        let mut has_parent = vec![false; links.len()];
        for j in &robot.joints {
            let element = format!("joint {:?}", j.name);
            if joints.iter().any(|x: &JointModel| x.name == j.name) {
                return Err(bad(element, "duplicate joint name"));
            }
            let parent = link_index(&j.parent.link, &element)?;
            let child = link_index(&j.child.link, &element)?;
            if parent == child {
                return Err(bad(element, "parent and child are the same link"));
            }
            if has_parent[child] {
                return Err(bad(
                    element,
                    format!("link {:?} has a second parent", j.child.link),
                ));
            }
            has_parent[child] = true;
            if !finite_pose(&j.origin) {
                return Err(bad(element, "origin is not finite"));
            }
            let kind = match j.joint_type {
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    JointKind::Revolute
                }
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                ref other => {
                    return Err(bad(
                        element,
                        format!("joint type {other:?} is not supported"),
                    ));
                }
            };
            let axis = DVec3::from_array(j.axis.xyz.0);
            let axis = if kind == JointKind::Fixed {
                DVec3::Z
            } else {
                axis.try_normalize().ok_or_else(|| {
                    bad(
                        element.clone(),
                        format!("axis {:?} is zero or not finite", j.axis.xyz.0),
                    )
                })?
            };
            let limits = match (kind, &j.joint_type) {
                (JointKind::Fixed, _) => (f64::NEG_INFINITY, f64::INFINITY),
                (_, urdf_rs::JointType::Continuous) => (f64::NEG_INFINITY, f64::INFINITY),
                _ => {
                    let (lo, hi) = (j.limit.lower, j.limit.upper);
                    if lo.is_nan() || hi.is_nan() || lo > hi {
                        return Err(bad(element, format!("limit lower {lo} > upper {hi}")));
                    }
                    (lo, hi)
                }
            };
            let velocity_limit = j.limit.velocity;
            if kind != JointKind::Fixed && !(velocity_limit.is_finite() && velocity_limit > 0.0) {
                return Err(bad(
                    element,
                    format!("limit velocity {velocity_limit} must be positive"),
                ));
            }
            joints.push(JointModel {
                name: j.name.clone(),
                kind,
                parent,
                child,
                parent_from_joint: pose_of(&j.origin),
                axis,
                limits,
                velocity_limit,
            });
        }
        let roots: Vec<usize> = (0..links.len()).filter(|i| !has_parent[*i]).collect();
        if roots.len() != 1 {
            let names: Vec<&str> = roots.iter().map(|i| links[*i].name.as_str()).collect();
            return Err(bad(
                "robot",
                format!("links must form one tree; roots: {names:?}"),
            ));
        }
        let root = roots[0];
        // Topological order: a joint after the joint whose child is its parent.
        let mut ordered = Vec::with_capacity(joints.len());
        let mut placed = vec![false; links.len()];
        placed[root] = true;
        let mut remaining: Vec<JointModel> = joints;
        while !remaining.is_empty() {
            let before = remaining.len();
            let mut rest = Vec::with_capacity(remaining.len());
            for j in remaining {
                if placed[j.parent] {
                    placed[j.child] = true;
                    ordered.push(j);
                } else {
                    rest.push(j);
                }
            }
            if rest.len() == before {
                return Err(bad(
                    format!("joint {:?}", rest[0].name),
                    "is part of a cycle",
                ));
            }
            remaining = rest;
        }
        let joints = ordered;
        let find_joint = |name: &str, kind: JointKind| {
            let j = joints
                .iter()
                .position(|j| j.name == name)
                .ok_or_else(|| bad(format!("joint {name:?}"), "is missing"))?;
            if joints[j].kind != kind {
                return Err(bad(format!("joint {name:?}"), format!("must be {kind:?}")));
            }
            Ok(j)
        };
        let mut arm_joints = [0; 6];
        for (k, name) in ARM_JOINTS.iter().enumerate() {
            arm_joints[k] = find_joint(name, JointKind::Revolute)?;
        }
        let pad_joints = [
            find_joint(PAD_JOINTS[0], JointKind::Prismatic)?,
            find_joint(PAD_JOINTS[1], JointKind::Prismatic)?,
        ];
        let find_link = |name: &str| {
            links
                .iter()
                .position(|l| l.name == name)
                .ok_or_else(|| bad(format!("link {name:?}"), "is missing"))
        };
        Ok(Self {
            flange_link: find_link(FLANGE_LINK)?,
            gripper_link: find_link(GRIPPER_LINK)?,
            tcp_link: find_link(TCP_LINK)?,
            camera_link: find_link(CAMERA_LINK)?,
            links,
            joints,
            root,
            arm_joints,
            pad_joints,
        })
    }

    /// World pose of every link (`world_from_link`, indexed like `links`) at arm joints `q`
    /// and pad travel `pad_travel_m` (each pad's inward travel from fully open, m). The root
    /// link is at the world origin.
    pub fn link_poses(&self, q: &Joints, pad_travel_m: f64) -> Vec<DMat4> {
        self.link_poses_with_pads(q, [pad_travel_m; 2])
    }

    /// [`Self::link_poses`] with each pad at its own travel: `pad_travel_m` = inward travel of
    /// the left and the right pad from fully open (m), [`PAD_JOINTS`] order.
    pub fn link_poses_with_pads(&self, q: &Joints, pad_travel_m: [f64; 2]) -> Vec<DMat4> {
        let mut poses = vec![DMat4::IDENTITY; self.links.len()];
        for (ji, j) in self.joints.iter().enumerate() {
            let value = if let Some(k) = self.arm_joints.iter().position(|a| *a == ji) {
                q[k]
            } else if let Some(side) = self.pad_joints.iter().position(|p| *p == ji) {
                pad_travel_m[side]
            } else {
                0.0
            };
            let motion = match j.kind {
                JointKind::Revolute => DMat4::from_axis_angle(j.axis, value),
                JointKind::Prismatic => DMat4::from_translation(j.axis * value),
                JointKind::Fixed => DMat4::IDENTITY,
            };
            poses[j.child] = poses[j.parent] * j.parent_from_joint * motion;
        }
        poses
    }

    /// Flange pose `world_from_flange` at `q`.
    pub fn flange_pose(&self, q: &Joints) -> DMat4 {
        self.link_poses(q, 0.0)[self.flange_link]
    }

    /// Constant transform from a link (a descendant of the flange through fixed joints) to
    /// the flange: `flange_from_link`.
    pub fn flange_from_link(&self, link: usize) -> DMat4 {
        let poses = self.link_poses(&[0.0; 6], 0.0);
        poses[self.flange_link].inverse() * poses[link]
    }

    /// `flange_from_tcp`: the centre between the pad faces in the flange frame.
    pub fn flange_from_tcp(&self) -> DMat4 {
        self.flange_from_link(self.tcp_link)
    }

    /// `flange_from_camera`: the wrist camera's optical frame in the flange frame.
    pub fn flange_from_camera(&self) -> DMat4 {
        self.flange_from_link(self.camera_link)
    }

    /// `flange_from_gripper`: the gripper body frame in the flange frame.
    pub fn flange_from_gripper(&self) -> DMat4 {
        self.flange_from_link(self.gripper_link)
    }

    /// Index of a link by name.
    pub fn link(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }
}

/// Orthonormalises the rotation of a pose (Gram-Schmidt on x then y), for poses that went
/// through f32.
pub fn orthonormalised(m: DMat4) -> DMat4 {
    let r = DMat3::from_mat4(m);
    let x = r.x_axis.normalize_or_zero();
    let y = (r.y_axis - x * x.dot(r.y_axis)).normalize_or_zero();
    let z = x.cross(y);
    DMat4::from_cols(x.extend(0.0), y.extend(0.0), z.extend(0.0), m.w_axis)
}
