//! [`MujocoPhysics`]: the grasp simulation in MuJoCo 3.17.0 through `mujoco-rs` 7.0 (cargo
//! feature `mujoco`; `scripts/install-mujoco.sh` installs the library).
//!
//! The world is written as an MJCF document from the same [`TrialSetup`] the rapier backend
//! builds from (the robot model's gripper links and pad joints, the table, the catalogue hulls,
//! masses and friction), compiled with `MjModel::from_xml_string`, and stepped with `mj_step`.
//!
//! Model (see `reference/grasp-sim.md` sections 6, 9, 11), mirroring [`super::RapierPhysics`]:
//! - The gripper body (palm) has a free joint and is held to a mocap body by a `weld`
//!   equality; the mocap body is moved to the commanded flange pose before every step (the
//!   palm follows through the weld, as rapier's dynamic palm follows its kinematic body).
//! - The two pads are child bodies of the palm on slide joints along the closing axis, range
//!   [0, `gripper::PAD_TRAVEL_M`], each driven by a `position` actuator with the configured
//!   stiffness (`kp` = `pad_stiffness_npm`), damping (`kv` = `pad_damping_nspm`) and force
//!   limit (± `grip_force_n`), and coupled by a joint equality q_right = q_left. The pads do not
//!   collide with each other (a `contact exclude`), nor with the palm (MuJoCo filters
//!   parent-child contacts).
//! - Objects are bodies with a free joint and one `mesh` geom per convex piece: the piece's
//!   convex hull (the same hull rapier builds; a piece from which no hull can be built is
//!   skipped, as in rapier), its mass from the catalogue (`mass` attribute, at least 1e-6 kg).
//!   The table is a fixed `box` geom of the world body.
//! - Friction: MuJoCo has no averaging rule. Objects have contact `priority` 1, so an
//!   object-pad and an object-table contact both use the object's catalogue coefficient
//!   (rapier: the object's against the pads, the average of object and `table_friction`
//!   against the table); object-object contacts (equal priority) use the larger of the two
//!   (rapier: the average). Torsional and rolling coefficients are MuJoCo's defaults (0.005,
//!   0.0001); pads and objects use `condim` = [`MujocoSettings::condim`](crate::execute::MujocoSettings::condim).
//! - Contacts and the weld use `solref` = ([`MujocoSettings::contact_timeconst_steps`](crate::execute::MujocoSettings::contact_timeconst_steps) x the
//!   time step, damping ratio 1) and MuJoCo's default `solimp`; the cone, `impratio`, the
//!   solver iterations, `noslip_iterations` and multi-point convex collisions (`multiccd`)
//!   come from [`MujocoSettings`](crate::execute::MujocoSettings); the integrator is `implicitfast`.
//! - Not modelled: rapier's object velocity damping (`object_linear_damping`,
//!   `object_angular_damping`): a MuJoCo free joint has one damping coefficient in force per
//!   velocity for all six degrees of freedom, not a rate, so the objects are undamped here.
//!   Pad travel is read from the slide joints' positions (rapier: from the pad poses relative
//!   to the palm, which is the same quantity).
//! - Readings: after every step the backend recomputes the kinematics from the new positions
//!   (`mj_step` leaves the poses at the state before its integration), so poses, centres of
//!   mass, pad travel and speeds all describe the state after the step, as rapier's do; an
//!   object's speed is its centre of mass's. A hull piece without volume (< 1 mm^3) is skipped
//!   (MuJoCo refuses flat meshes; rapier keeps it, so its mass is missing here).
//! - Instability: after every step the backend checks that positions and velocities are
//!   finite and that MuJoCo raised none of its warnings (bad qpos/qvel/qacc, which make MuJoCo
//!   reset the state, full contact or constraint buffers, bad inertia); the first one is kept
//!   and reported by [`GraspPhysics::instability`], and the protocol fails the trial with
//!   `unstable`. MuJoCo's own log file and console messages are off; an error MuJoCo cannot
//!   recover from (it ends the process) is printed to stderr first.
//!
//! Determinism: one `MjData` per trial, stepped on one thread; MuJoCo's step is deterministic
//! for the same model and calls. Model compilation is serialised by a lock (the XML parser's
//! thread safety is not documented for every version).

use std::fmt::Write as _;
use std::sync::{Mutex, Once, OnceLock};

use glam::{DMat4, DQuat, DVec3, Vec3};
use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};
use rapier3d::prelude::ColliderBuilder;
use scenes::physics::GRAVITY_WORLD_MPS2;

use super::{GraspPhysics, TrialSetup};
use crate::execute::{ExecConfig, ExecError, MujocoCone};
use crate::gripper;
use crate::model::Shape;

/// The MuJoCo version `mujoco-rs` 7.0 binds (and [`check_library`] expects).
pub const EXPECTED_VERSION: &str = "3.17.0";

/// Serialises MJCF compilation.
static COMPILE: Mutex<()> = Mutex::new(());

/// Replaces MuJoCo's own log handler once, before the first model exists: the default one
/// appends every warning to `MUJOCO_LOG.TXT` in the working directory and prints it, while this
/// backend reports warnings through [`GraspPhysics::instability`] (the trial's `detail`). Errors
/// (which MuJoCo follows by ending the process) are printed to stderr, one line.
static QUIET: Once = Once::new();

fn log_errors_only(message: &mujoco_rs::prelude::MjLogMessage) {
    if message.level() == mujoco_rs::prelude::MjtLogLevel::mjLOG_ERROR {
        eprintln!(
            "error: MuJoCo {EXPECTED_VERSION} stopped the run: {}",
            message.subject()
        );
    }
}

#[allow(unsafe_code)]
fn quiet_mujoco_logging() {
    QUIET.call_once(|| {
        // SAFETY: `set_log_handler` must not run while another thread uses MuJoCo. Every MuJoCo
        // object of this crate is made by `MujocoPhysics::load`, which calls this first; the
        // `Once` holds every other caller until the handler is installed, so no model or data
        // exists anywhere while it runs (`check_library` only reads the version string). The
        // handler cannot panic (it only formats and prints).
        unsafe { mujoco_rs::prelude::set_log_handler(log_errors_only) };
    });
}

/// Checks that the MuJoCo library loaded at run time is [`EXPECTED_VERSION`]; the error is one
/// line naming the expected version, the one found and where the build looked.
pub fn check_library() -> Result<(), String> {
    let found = mujoco_rs::mujoco_version();
    if found == EXPECTED_VERSION {
        return Ok(());
    }
    Err(format!(
        "MuJoCo {found} is loaded but this build needs MuJoCo {EXPECTED_VERSION} (link directory {}; run scripts/install-mujoco.sh and rebuild)",
        link_dir()
    ))
}

/// The link directory the build used (`MUJOCO_DYNAMIC_LINK_DIR` at build time).
pub fn link_dir() -> &'static str {
    option_env!("MUJOCO_DYNAMIC_LINK_DIR").unwrap_or("(MUJOCO_DYNAMIC_LINK_DIR unset)")
}

/// The MuJoCo world of one trial (see the module doc for the model).
pub struct MujocoPhysics {
    data: MjData<Box<MjModel>>,
    /// Body id of the palm.
    palm_body: usize,
    /// Body id of each object, [`TrialSetup::objects`] order (an object without a usable
    /// piece fails the load).
    object_bodies: Vec<usize>,
    /// `qvel` address of each object's free joint.
    object_qvel: Vec<usize>,
    /// `qpos` address of each pad's slide joint.
    pad_qpos: [usize; 2],
    /// Gripper frame in the flange frame.
    flange_from_gripper: DMat4,
    timestep_secs: f64,
    steps: u64,
    /// The first instability seen, with the simulated time.
    instability: Option<String>,
}

fn fmt_vec(v: DVec3) -> String {
    format!("{} {} {}", v.x, v.y, v.z)
}

/// MJCF `pos` and `quat` (w x y z) attributes of a rigid pose.
fn pose_attrs(m: DMat4) -> String {
    let (_, r, t) = m.to_scale_rotation_translation();
    let q = r.normalize();
    format!(
        "pos=\"{}\" quat=\"{} {} {} {}\"",
        fmt_vec(t),
        q.w,
        q.x,
        q.y,
        q.z
    )
}

/// An MJCF geom element for a URDF collision shape (MuJoCo cylinders run along z, as URDF's).
fn shape_geom(shape: &Shape, link_from_shape: DMat4, extra: &str) -> String {
    let (kind, size) = match *shape {
        Shape::Box { half_extents_m } => ("box", fmt_vec(half_extents_m)),
        Shape::Cylinder {
            radius_m,
            half_length_m,
        } => ("cylinder", format!("{radius_m} {half_length_m}")),
        Shape::Sphere { radius_m } => ("sphere", format!("{radius_m}")),
    };
    format!(
        "<geom type=\"{kind}\" size=\"{size}\" {} {extra}/>",
        pose_attrs(link_from_shape)
    )
}

/// The convex hull rapier would build from `points` (its vertices), or `None` when none can
/// be built (the piece is skipped, as [`scenes::physics::insert_object`] does).
fn hull_vertices(points: &[Vec3]) -> Option<Vec<Vec3>> {
    let collider = ColliderBuilder::convex_hull(points)?.build();
    // A flat hull (no volume) has a rapier collider but no MuJoCo mesh ("mesh volume is too
    // small"): it is skipped here, so such a piece's mass is missing from the MuJoCo object.
    if collider.shape().mass_properties(1.0).mass() < MIN_HULL_VOLUME_M3 {
        return None;
    }
    let poly = collider.shape().as_convex_polyhedron()?;
    let v: Vec<Vec3> = poly.points().to_vec();
    (v.len() >= 4).then_some(v)
}

/// Smallest piece volume given to MuJoCo as a mesh (m^3): 1 mm^3.
const MIN_HULL_VOLUME_M3: f32 = 1e-9;

/// The MJCF document of one trial (an object without a usable piece is an error).
fn mjcf(setup: &TrialSetup<'_>, cfg: &ExecConfig) -> Result<String, ExecError> {
    let s = &cfg.mujoco;
    let model = setup.model;
    let dt = cfg.timestep_secs;
    let solref = format!("{} 1", s.contact_timeconst_steps * dt);
    let mut assets = String::new();
    let mut bodies = String::new();
    for (i, o) in setup.objects.iter().enumerate() {
        let mut geoms = String::new();
        for (j, (hull, mass)) in o.hulls.iter().zip(&o.piece_masses_kg).enumerate() {
            let Some(vertices) = hull_vertices(hull) else {
                continue;
            };
            let mut list = String::new();
            for v in &vertices {
                let _ = write!(list, "{} {} {} ", v.x, v.y, v.z);
            }
            let _ = writeln!(
                assets,
                "    <mesh name=\"o{i}p{j}\" vertex=\"{}\"/>",
                list.trim_end()
            );
            let _ = writeln!(
                geoms,
                "      <geom type=\"mesh\" mesh=\"o{i}p{j}\" mass=\"{}\" friction=\"{} 0.005 0.0001\" condim=\"{}\" priority=\"1\" solref=\"{solref}\"/>",
                f64::from(mass.max(1e-6)),
                o.friction,
                s.condim
            );
        }
        if geoms.is_empty() {
            return Err(ExecError::BadObject {
                scene: setup.scene_name.to_owned(),
                instance_id: o.instance_id,
                type_name: o.type_name.clone(),
                problem: "no convex collision piece".into(),
            });
        }
        let _ = writeln!(
            bodies,
            "    <body name=\"object{i}\" {}>\n      <freejoint name=\"object{i}\"/>\n{geoms}    </body>",
            pose_attrs(o.world_from_object.as_dmat4())
        );
    }

    // The table: a fixed box whose top face is the table top.
    let t = setup.table;
    let half = DVec3::new(
        0.5 * f64::from(t.size_m.x),
        0.5 * f64::from(t.size_m.y),
        0.5 * f64::from(t.thickness_m),
    );
    let table_centre = t.top_centre_world.as_dvec3() - DVec3::Z * half.z;

    // The gripper.
    let flange_from_gripper = model.flange_from_gripper();
    let world_from_gripper = setup.world_from_flange * flange_from_gripper;
    let zero_travel = model.link_poses(&[0.0; 6], 0.0);
    let g0 = zero_travel[model.gripper_link].inverse();
    let mut palm = String::new();
    for c in &model.links[model.gripper_link].collisions {
        let _ = writeln!(
            palm,
            "      {}",
            shape_geom(
                &c.shape,
                c.link_from_shape,
                &format!("mass=\"{}\" solref=\"{solref}\"", gripper::PALM_MASS_KG)
            )
        );
    }
    let mut pads = String::new();
    for side in 0..2 {
        let joint = &model.joints[model.pad_joints[side]];
        let link = &model.links[joint.child];
        let gripper_from_pad0 = g0 * zero_travel[joint.child];
        let per = link.mass_kg / link.collisions.len().max(1) as f64;
        let _ = writeln!(
            pads,
            "      <body name=\"pad{side}\" {}>\n        <joint name=\"pad{side}\" type=\"slide\" axis=\"{}\" range=\"0 {}\"/>",
            pose_attrs(gripper_from_pad0),
            fmt_vec(joint.axis),
            gripper::PAD_TRAVEL_M
        );
        for c in &link.collisions {
            let _ = writeln!(
                pads,
                "        {}",
                shape_geom(
                    &c.shape,
                    c.link_from_shape,
                    &format!("mass=\"{per}\" condim=\"{}\" solref=\"{solref}\"", s.condim)
                )
            );
        }
        pads.push_str("      </body>\n");
    }
    let cone = match s.cone {
        MujocoCone::Elliptic => "elliptic",
        MujocoCone::Pyramidal => "pyramidal",
    };
    let multiccd = if s.multiccd { "enable" } else { "disable" };
    let g = GRAVITY_WORLD_MPS2;
    let f = cfg.grip_force_n;
    let (k, d) = (cfg.pad_stiffness_npm, cfg.pad_damping_nspm);
    let travel = gripper::PAD_TRAVEL_M;
    Ok(format!(
        r#"<mujoco model="ggbench-trial">
  <compiler angle="radian" autolimits="true" boundmass="1e-6" boundinertia="1e-12"/>
  <option timestep="{dt}" gravity="{gx} {gy} {gz}" integrator="implicitfast" cone="{cone}" impratio="{impratio}" iterations="{iterations}" noslip_iterations="{noslip}">
    <flag multiccd="{multiccd}"/>
  </option>
  <asset>
{assets}  </asset>
  <worldbody>
    <geom name="table" type="box" size="{table_size}" pos="{table_pos}" friction="{table_friction} 0.005 0.0001" solref="{solref}"/>
{bodies}    <body name="mocap" mocap="true" {gpose}/>
    <body name="palm" {gpose}>
      <freejoint name="palm"/>
{palm}{pads}    </body>
  </worldbody>
  <contact>
    <exclude body1="pad0" body2="pad1"/>
  </contact>
  <equality>
    <weld body1="mocap" body2="palm" solref="{solref}"/>
    <joint joint1="pad1" joint2="pad0" polycoef="0 1 0 0 0" solref="{solref}"/>
  </equality>
  <actuator>
    <position name="pad0" joint="pad0" kp="{k}" kv="{d}" forcerange="{fneg} {f}" ctrlrange="0 {travel}"/>
    <position name="pad1" joint="pad1" kp="{k}" kv="{d}" forcerange="{fneg} {f}" ctrlrange="0 {travel}"/>
  </actuator>
</mujoco>
"#,
        gx = g.x,
        gy = g.y,
        gz = g.z,
        impratio = s.impratio,
        iterations = s.solver_iterations,
        noslip = s.noslip_iterations,
        table_size = fmt_vec(half),
        table_pos = fmt_vec(table_centre),
        table_friction = cfg.table_friction,
        gpose = pose_attrs(world_from_gripper),
        fneg = -f,
    ))
}

impl MujocoPhysics {
    fn body_pose(&self, body: usize) -> DMat4 {
        let p = self.data.xpos()[body];
        let q = self.data.xquat()[body];
        DMat4::from_rotation_translation(
            DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize(),
            DVec3::from_array(p),
        )
    }

    /// The first sign of an unstable simulation in the current state, if any.
    fn check_state(&self) -> Option<String> {
        let names = [
            "bad inertia",
            "contact buffer full",
            "constraint buffer full",
            "bad qpos (MuJoCo reset the state)",
            "bad qvel (MuJoCo reset the state)",
            "bad qacc (MuJoCo reset the state)",
            "bad ctrl",
        ];
        for (name, w) in names.iter().zip(self.data.warning().iter()) {
            if w.number > 0 {
                return Some(format!("MuJoCo warning: {name}"));
            }
        }
        if !self.data.qpos().iter().all(|v| v.is_finite())
            || !self.data.qvel().iter().all(|v| v.is_finite())
        {
            return Some("non-finite position or velocity".into());
        }
        None
    }
}

impl GraspPhysics for MujocoPhysics {
    fn load(setup: &TrialSetup<'_>, cfg: &ExecConfig) -> Result<Self, ExecError> {
        quiet_mujoco_logging();
        // The loaded library does not change during a run: checked once.
        static LIBRARY: OnceLock<Result<(), String>> = OnceLock::new();
        LIBRARY
            .get_or_init(check_library)
            .clone()
            .map_err(|problem| ExecError::Engine {
                engine: "mujoco",
                problem,
            })?;
        let xml = mjcf(setup, cfg)?;
        let model = {
            let _guard = COMPILE
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            MjModel::from_xml_string(&xml).map_err(|e| ExecError::Engine {
                engine: "mujoco",
                problem: format!(
                    "scene {:?}: the MJCF model did not compile: {e}",
                    setup.scene_name
                ),
            })?
        };
        let model = Box::new(model);
        let id = |kind: MjtObjBase, name: &str| {
            model
                .name_to_id(kind, name)
                .ok_or_else(|| ExecError::Engine {
                    engine: "mujoco",
                    problem: format!("the compiled model has no {name:?}"),
                })
        };
        let palm_body = id(MjtObjBase::mjOBJ_BODY, "palm")?;
        let mut object_bodies = Vec::with_capacity(setup.objects.len());
        let mut object_qvel = Vec::with_capacity(setup.objects.len());
        for i in 0..setup.objects.len() {
            object_bodies.push(id(MjtObjBase::mjOBJ_BODY, &format!("object{i}"))?);
            let j = id(MjtObjBase::mjOBJ_JOINT, &format!("object{i}"))?;
            object_qvel.push(model.jnt_dofadr()[j] as usize);
        }
        let pad_joint = [
            id(MjtObjBase::mjOBJ_JOINT, "pad0")?,
            id(MjtObjBase::mjOBJ_JOINT, "pad1")?,
        ];
        let pad_qpos = pad_joint.map(|j| model.jnt_qposadr()[j] as usize);
        let mut data = MjData::new(model);
        for a in pad_qpos {
            data.qpos_mut()[a] = setup.pad_travel_m;
        }
        for c in data.ctrl_mut() {
            *c = setup.pad_travel_m;
        }
        data.forward();
        let mut physics = Self {
            data,
            palm_body,
            object_bodies,
            object_qvel,
            pad_qpos,
            flange_from_gripper: setup.model.flange_from_gripper(),
            timestep_secs: cfg.timestep_secs,
            steps: 0,
            instability: None,
        };
        physics.instability = physics.check_state();
        Ok(physics)
    }

    fn timestep_secs(&self) -> f64 {
        self.timestep_secs
    }

    fn simulated_secs(&self) -> f64 {
        self.steps as f64 * self.timestep_secs
    }

    fn set_pad_target_m(&mut self, travel_m: f64) {
        for c in self.data.ctrl_mut() {
            *c = travel_m;
        }
    }

    fn step(&mut self, world_from_flange: DMat4) {
        let g = world_from_flange * self.flange_from_gripper;
        let (_, r, t) = g.to_scale_rotation_translation();
        let r = r.normalize();
        self.data.mocap_pos_mut()[0] = t.to_array();
        self.data.mocap_quat_mut()[0] = [r.w, r.x, r.y, r.z];
        self.data.step();
        // `mj_step` leaves the poses (xpos, xquat, xipos) at the state before its integration;
        // recompute them from the new qpos, so every reading is of the state after the step,
        // as rapier's are.
        self.data.forward_kinematics();
        self.steps += 1;
        if self.instability.is_none()
            && let Some(why) = self.check_state()
        {
            self.instability = Some(format!("{why} at t = {:.3} s", self.simulated_secs()));
        }
    }

    fn world_from_gripper(&self) -> DMat4 {
        self.body_pose(self.palm_body)
    }

    fn world_from_object(&self, index: usize) -> DMat4 {
        self.object_bodies
            .get(index)
            .map_or(DMat4::IDENTITY, |b| self.body_pose(*b))
    }

    fn object_com_world_m(&self, index: usize) -> DVec3 {
        self.object_bodies
            .get(index)
            .map_or(DVec3::ZERO, |b| DVec3::from_array(self.data.xipos()[*b]))
    }

    fn object_speed_mps(&self, index: usize) -> f32 {
        // A free joint's qvel: the body origin's linear velocity (world frame), then the angular
        // velocity (body frame). The speed is that of the centre of mass, as rapier's `linvel`.
        let (Some(&a), Some(&body)) = (self.object_qvel.get(index), self.object_bodies.get(index))
        else {
            return f32::INFINITY;
        };
        let qvel = self.data.qvel();
        let v = DVec3::new(qvel[a], qvel[a + 1], qvel[a + 2]);
        let omega_body = DVec3::new(qvel[a + 3], qvel[a + 4], qvel[a + 5]);
        let omega = self.body_pose(body).transform_vector3(omega_body);
        let r =
            DVec3::from_array(self.data.xipos()[body]) - DVec3::from_array(self.data.xpos()[body]);
        (v + omega.cross(r)).length() as f32
    }

    fn pad_travel_m(&self) -> [f64; 2] {
        self.pad_qpos.map(|a| self.data.qpos()[a])
    }

    fn instability(&self) -> Option<String> {
        self.instability.clone()
    }
}
