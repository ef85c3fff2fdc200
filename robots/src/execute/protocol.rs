//! The grasp trial protocol over a [`GraspPhysics`] backend, and its outcomes.
//!
//! [`execute_grasp`] plans (see [`super::planning`]), loads the trial world into the backend
//! and runs settle, approach, close, lift and hold; [`pick_and_place`] runs the same pick
//! and then carry, lower, release, retreat and settle. The protocol only talks to the
//! backend through [`GraspPhysics`]: it commands flange poses and pad targets and reads
//! poses, centres of mass and pad travel; scoring is its own (from poses, with parry for the
//! between-the-pads test). The `*_on` variants take the [`PhysicsBackend`]; the others use
//! the default (rapier).

use std::time::Instant;

use glam::{DMat4, DVec3, Mat4, Vec2, Vec3};
use grasp::Grasp;
use scenes::{Catalogue, Scene};
use serde::{Deserialize, Serialize};

use super::ExecConfig;
use super::keyframe::{Keyframe, TrialPhase};
use super::planning::plan_grasp;
use crate::collision::{Obstacles, pose_from_dmat4};
use crate::gripper;
use crate::ik::Joints;
use crate::model::{ModelError, RobotModel};
use crate::physics::{GraspPhysics, PhysicsBackend, RapierPhysics, TrialObject, TrialSetup};
use crate::plan::{self, PlanFailure};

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
    /// The physics engine's simulation went unstable (non-finite state or a solver warning,
    /// see [`GraspPhysics::instability`]); the trial says nothing about the grasp.
    Unstable,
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
    /// Snapshots at the end of each simulated phase, protocol order (see
    /// [`super::keyframe`]): pre-grasp, closed, lifted, hold end, as far as the trial got;
    /// empty when it failed before the simulation (planning) or was not executed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub keyframes: Vec<Keyframe>,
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
    /// A physics engine could not be used (library missing or of the wrong version, a model it
    /// refused).
    #[error("physics engine {engine}: {problem}")]
    Engine {
        /// The engine's name (`rapier`, `mujoco`).
        engine: &'static str,
        /// What is wrong.
        problem: String,
    },
}

/// The trial's objects resolved from the catalogue, scene order: hulls, per-piece masses
/// (the catalogue's fractions when there is one per hull, else by hull volume) and friction.
fn trial_objects(scene: &Scene, catalogue: &Catalogue) -> Result<Vec<TrialObject>, ExecError> {
    scene
        .objects
        .iter()
        .map(|o| {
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
            let by_fraction = fractions.len() == hulls.len();
            let volumes: Vec<f32> = hulls
                .iter()
                .map(|h| scenes::shapes::hull_volume_m3(h))
                .collect();
            let total_volume: f32 = volumes.iter().sum();
            let piece_masses_kg = (0..hulls.len())
                .map(|k| {
                    if by_fraction {
                        ty.mass_kg * fractions[k]
                    } else if total_volume > 0.0 {
                        ty.mass_kg * volumes[k] / total_volume
                    } else {
                        0.0
                    }
                })
                .collect();
            Ok(TrialObject {
                instance_id: o.instance_id,
                type_name: o.type_name.clone(),
                hulls,
                piece_masses_kg,
                friction: ty.friction,
                world_from_object: o.world_from_object,
            })
        })
        .collect()
}

/// Whether object `index`'s convex pieces (`hulls`, object frame) overlap the space between
/// the pad faces.
fn between_pads<B: GraspPhysics>(phys: &B, index: usize, hulls: &[Vec<Vec3>]) -> bool {
    let palm = phys.world_from_gripper();
    let opening = phys.opening_m();
    // The closing region: along x the pad faces, along y between the faces (+1 mm), along
    // z the pad width.
    let centre = palm * DMat4::from_translation(DVec3::new(gripper::TCP_M, 0.0, 0.0));
    let region = parry3d::shape::Cuboid::new(Vec3::new(
        (0.5 * gripper::PAD_LENGTH_M) as f32,
        (0.5 * opening + 0.001) as f32,
        (0.5 * gripper::PAD_WIDTH_M) as f32,
    ));
    let rpose = pose_from_dmat4(centre);
    let opose = pose_from_dmat4(phys.world_from_object(index));
    hulls.iter().any(|h| {
        parry3d::shape::ConvexPolyhedron::from_convex_hull(h).is_some_and(|poly| {
            parry3d::query::intersection_test(&rpose, &region, &opose, &poly)
                .is_ok_and(|r| r.intersecting)
        })
    })
}

/// State after a simulated pick (close + lift), shared by grasp execution and pick-and-place.
struct Picked<B> {
    phys: B,
    /// The trial's objects, the backend's index order.
    objects: Vec<TrialObject>,
    /// Index of the target in `objects`.
    target: usize,
    /// Joints at the end of the lift.
    q_lifted: Joints,
    q_grasp: Joints,
    rest_com: DVec3,
    /// Centre-of-mass heights of every object after the settle (m), `objects` order.
    start_z: Vec<f64>,
    /// Set when the trial already failed.
    failure: Option<(FailureReason, String)>,
    lift_height_m: f64,
    planned_secs: f64,
    /// Keyframes so far (pre-grasp, closed, lifted).
    keyframes: Vec<Keyframe>,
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
        keyframes: Vec::new(),
    }
}

/// Plans and simulates approach, close and lift. `Err(outcome)` for failures before any
/// simulation (unreachable, collision).
fn pick<B: GraspPhysics>(
    model: &RobotModel,
    scene: &Scene,
    catalogue: &Catalogue,
    target: u16,
    grasp: &Grasp,
    cfg: &ExecConfig,
    start: Instant,
) -> Result<Result<Picked<B>, TrialOutcome>, ExecError> {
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
    let objects = trial_objects(scene, catalogue)?;
    let target_index = objects
        .iter()
        .position(|o| o.instance_id == target)
        .ok_or_else(|| ExecError::NoSuchTarget {
            scene: scene.name.clone(),
            instance_id: target,
        })?;
    let mut phys = B::load(
        &TrialSetup {
            scene_name: &scene.name,
            model,
            table: &scene.table,
            objects: &objects,
            world_from_flange: model.flange_pose(&q_pre),
            pad_travel_m: plan.open_travel_m,
        },
        cfg,
    )?;
    phys.set_pad_target_m(plan.open_travel_m);
    phys.hold(model, &q_pre, cfg.settle_secs, |_| true);
    let mut keyframes = vec![Keyframe::record(
        &phys,
        TrialPhase::PreGrasp,
        &q_pre,
        &objects,
    )];
    let rest_com = phys.object_com_world_m(target_index);
    let start_z: Vec<f64> = (0..objects.len())
        .map(|i| phys.object_com_world_m(i).z)
        .collect();
    // Approach.
    let q_grasp = phys.follow_path(model, &plan.approach, |_| true);
    // Close: pad targets ramp from the opening to fully closed at the closing speed.
    let ramp_secs = (gripper::PAD_TRAVEL_M - plan.open_travel_m) / cfg.closing_speed_mps;
    let ramp_steps = (ramp_secs / cfg.timestep_secs).ceil() as usize;
    let flange = model.flange_pose(&q_grasp);
    for k in 1..=ramp_steps {
        let s = k as f64 / ramp_steps as f64;
        phys.set_pad_target_m(
            plan.open_travel_m + s * (gripper::PAD_TRAVEL_M - plan.open_travel_m),
        );
        phys.step(flange);
    }
    phys.hold(model, &q_grasp, cfg.close_settle_secs, |_| true);
    keyframes.push(Keyframe::record(
        &phys,
        TrialPhase::Closed,
        &q_grasp,
        &objects,
    ));
    let planned_secs = plan.free.duration_secs()
        + plan.approach.duration_secs()
        + ramp_secs
        + cfg.close_settle_secs
        + plan.lift.duration_secs()
        + cfg.hold_secs;
    let travel = phys.pad_travel_m();
    if travel[0].min(travel[1]) > gripper::PAD_TRAVEL_M - 0.0015 {
        let h = phys.object_com_world_m(target_index).z - rest_com.z;
        return Ok(Ok(Picked {
            phys,
            objects,
            target: target_index,
            q_lifted: q_grasp,
            q_grasp,
            rest_com,
            start_z,
            failure: Some((FailureReason::Missed, "pads closed on nothing".into())),
            lift_height_m: h,
            planned_secs,
            keyframes,
        }));
    }
    // Lift.
    let q_lifted = phys.follow_path(model, &plan.lift, |_| true);
    keyframes.push(Keyframe::record(
        &phys,
        TrialPhase::Lifted,
        &q_lifted,
        &objects,
    ));
    let h = phys.object_com_world_m(target_index).z - rest_com.z;
    Ok(Ok(Picked {
        phys,
        objects,
        target: target_index,
        q_lifted,
        q_grasp,
        rest_com,
        start_z,
        failure: None,
        lift_height_m: h,
        planned_secs,
        keyframes,
    }))
}

/// Which object other than `target` has its centre of mass at least `height` above its
/// start (`start_z`) and overlaps the space between the pads, if any.
fn lifted_other<B: GraspPhysics>(
    phys: &B,
    objects: &[TrialObject],
    target: usize,
    start_z: &[f64],
    height: f64,
) -> Option<u16> {
    for (i, o) in objects.iter().enumerate() {
        if i == target {
            continue;
        }
        if phys.object_com_world_m(i).z - start_z[i] < height {
            continue;
        }
        if between_pads(phys, i, &o.hulls) {
            return Some(o.instance_id);
        }
    }
    None
}

/// Executes one grasp of `target_instance` on `scene`: plan (IK nearest the home
/// configuration, straight approach and lift), kinematic collision check of the arm, then
/// the simulation (rapier) of approach, close, lift and hold; scored from poses.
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
    execute_grasp_on(
        PhysicsBackend::default(),
        model,
        scene,
        catalogue,
        target_instance,
        grasp,
        cfg,
    )
}

/// [`execute_grasp_with`] simulated by `backend`.
pub fn execute_grasp_on(
    backend: PhysicsBackend,
    model: &RobotModel,
    scene: &Scene,
    catalogue: &Catalogue,
    target_instance: u16,
    grasp: &Grasp,
    cfg: &ExecConfig,
) -> Result<TrialOutcome, ExecError> {
    match backend {
        PhysicsBackend::Rapier => {
            execute_grasp_in::<RapierPhysics>(model, scene, catalogue, target_instance, grasp, cfg)
        }
        #[cfg(feature = "mujoco")]
        PhysicsBackend::Mujoco => execute_grasp_in::<crate::physics::MujocoPhysics>(
            model,
            scene,
            catalogue,
            target_instance,
            grasp,
            cfg,
        ),
    }
}

fn execute_grasp_in<B: GraspPhysics>(
    model: &RobotModel,
    scene: &Scene,
    catalogue: &Catalogue,
    target_instance: u16,
    grasp: &Grasp,
    cfg: &ExecConfig,
) -> Result<TrialOutcome, ExecError> {
    let start = Instant::now();
    let picked = match pick::<B>(model, scene, catalogue, target_instance, grasp, cfg, start)? {
        Ok(p) => p,
        Err(outcome) => return Ok(outcome),
    };
    let Picked {
        mut phys,
        objects,
        target,
        q_lifted,
        q_grasp,
        rest_com,
        start_z,
        failure,
        lift_height_m,
        planned_secs,
        mut keyframes,
    } = picked;
    let finish = |phys: &B,
                  success: bool,
                  failure: Option<(FailureReason, String)>,
                  h: f64,
                  slip: f64,
                  keyframes: Vec<Keyframe>| {
        // An unstable simulation voids whatever the poses say.
        let (success, failure) = match phys.instability() {
            Some(why) => (false, Some((FailureReason::Unstable, why))),
            None => (success, failure),
        };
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
            final_opening_m: phys.opening_m() as f32,
            final_pad_travel_m: phys.pad_travel_m().map(|t| t as f32),
            grasp_joints_rad: Some(q_grasp),
            planned_secs,
            simulated_secs: phys.simulated_secs() as f32,
            wall_secs: start.elapsed().as_secs_f64(),
            keyframes,
        }
    };
    if let Some(f) = failure {
        return Ok(finish(&phys, false, Some(f), lift_height_m, 0.0, keyframes));
    }
    if lift_height_m < cfg.success_height_m {
        // Not lifted: another object raised and in the pads is the wrong object.
        let other = lifted_other(
            &phys,
            &objects,
            target,
            &start_z,
            0.5 * cfg.success_height_m,
        );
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
        return Ok(finish(
            &phys,
            false,
            Some(reason),
            lift_height_m,
            0.0,
            keyframes,
        ));
    }
    // Hold.
    let gripper_from_target =
        |phys: &B| phys.world_from_gripper().inverse() * phys.world_from_object(target);
    let held_at_start = gripper_from_target(&phys);
    let mut lowest = lift_height_m;
    let success_height = cfg.success_height_m;
    phys.hold(model, &q_lifted, cfg.hold_secs, |s| {
        let h = s.object_com_world_m(target).z - rest_com.z;
        lowest = lowest.min(h);
        h >= success_height
    });
    keyframes.push(Keyframe::record(
        &phys,
        TrialPhase::HoldEnd,
        &q_lifted,
        &objects,
    ));
    let slip =
        (gripper_from_target(&phys).w_axis.truncate() - held_at_start.w_axis.truncate()).length();
    let between = between_pads(&phys, target, &objects[target].hulls);
    if lowest < cfg.success_height_m {
        return Ok(finish(
            &phys,
            false,
            Some((
                FailureReason::Slipped,
                format!("target fell to {lowest:.3} m above rest during the hold"),
            )),
            lowest,
            slip,
            keyframes,
        ));
    }
    if !between {
        return Ok(finish(
            &phys,
            false,
            Some((
                FailureReason::Slipped,
                "target no longer between the pads".into(),
            )),
            lowest,
            slip,
            keyframes,
        ));
    }
    Ok(finish(&phys, true, None, lowest, slip, keyframes))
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
    execute_first_feasible_on(
        PhysicsBackend::default(),
        model,
        scene,
        catalogue,
        target_instance,
        grasps,
        cfg,
    )
}

/// [`execute_first_feasible`] simulated by `backend`.
pub fn execute_first_feasible_on(
    backend: PhysicsBackend,
    model: &RobotModel,
    scene: &Scene,
    catalogue: &Catalogue,
    target_instance: u16,
    grasps: &[Grasp],
    cfg: &ExecConfig,
) -> Result<(Option<usize>, TrialOutcome), ExecError> {
    let start = Instant::now();
    let run =
        |g: &Grasp| execute_grasp_on(backend, model, scene, catalogue, target_instance, g, cfg);
    for (i, g) in grasps.iter().enumerate() {
        if check_grasp(model, scene, catalogue, target_instance, g, cfg)?.is_none() {
            let mut out = run(g)?;
            out.wall_secs = start.elapsed().as_secs_f64();
            return Ok((Some(i), out));
        }
    }
    match grasps.first() {
        Some(g) => {
            let mut out = run(g)?;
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
    pick_and_place_on(
        PhysicsBackend::default(),
        scene,
        catalogue,
        target_instance,
        grasp,
        place,
        cfg,
    )
}

/// [`pick_and_place`] simulated by `backend`.
pub fn pick_and_place_on(
    backend: PhysicsBackend,
    scene: &Scene,
    catalogue: &Catalogue,
    target_instance: u16,
    grasp: &Grasp,
    place: &PlaceTarget,
    cfg: &ExecConfig,
) -> Result<PlaceOutcome, ExecError> {
    match backend {
        PhysicsBackend::Rapier => {
            pick_and_place_in::<RapierPhysics>(scene, catalogue, target_instance, grasp, place, cfg)
        }
        #[cfg(feature = "mujoco")]
        PhysicsBackend::Mujoco => pick_and_place_in::<crate::physics::MujocoPhysics>(
            scene,
            catalogue,
            target_instance,
            grasp,
            place,
            cfg,
        ),
    }
}

fn pick_and_place_in<B: GraspPhysics>(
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
    let picked = match pick::<B>(&model, scene, catalogue, target_instance, grasp, cfg, start)? {
        Ok(p) => p,
        Err(outcome) => return Ok(unplaced(outcome)),
    };
    let Picked {
        mut phys,
        objects,
        target,
        q_lifted,
        q_grasp,
        failure,
        lift_height_m,
        planned_secs,
        keyframes,
        ..
    } = picked;
    let mk_pick = |phys: &B, f: Option<(FailureReason, String)>, h: f64| {
        let f = phys
            .instability()
            .map(|why| (FailureReason::Unstable, why))
            .or(f);
        let (failure, detail) = f.map_or((None, String::new()), |(r, d)| (Some(r), d));
        TrialOutcome {
            success: failure.is_none(),
            failure,
            detail,
            lift_height_m: h as f32,
            slip_m: 0.0,
            final_opening_m: phys.opening_m() as f32,
            final_pad_travel_m: phys.pad_travel_m().map(|t| t as f32),
            grasp_joints_rad: Some(q_grasp),
            planned_secs,
            simulated_secs: phys.simulated_secs() as f32,
            wall_secs: start.elapsed().as_secs_f64(),
            keyframes: keyframes.clone(),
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
        let mut out = unplaced(mk_pick(&phys, failure, lift_height_m));
        out.world_from_object_final = phys.world_from_object(target).as_mat4();
        return Ok(out);
    }
    // Carry: tool translated so the object's origin goes over the place xy.
    let obj_now = phys.world_from_object(target);
    let tcp_lifted = plan::tcp_at(&model, &q_lifted);
    let dxy = DVec3::new(
        f64::from(place.xy_world.x) - obj_now.w_axis.x,
        f64::from(place.xy_world.y) - obj_now.w_axis.y,
        0.0,
    );
    let carry_to = DMat4::from_translation(dxy) * tcp_lifted;
    let hulls = &objects[target].hulls;
    let lowest_point = |phys: &B| {
        let m = phys.world_from_object(target).as_mat4();
        scenes::physics::lowest_point_z_m(hulls, m)
    };
    // A carry or lower path that cannot be planned: the object stays where the lift left it.
    let unplannable = |phys: &B, d: String| {
        let mut out = unplaced(mk_pick(
            phys,
            Some((FailureReason::IkUnreachable, d)),
            lift_height_m,
        ));
        out.world_from_object_final = phys.world_from_object(target).as_mat4();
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
            return Ok(unplannable(&phys, d));
        }
    };
    let q_carried = phys.follow_path(&model, &carry, |_| true);
    let drop =
        f64::from(lowest_point(&phys) - scene.table.top_z_m() - place.release_height_m).max(0.0);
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
            return Ok(unplannable(&phys, d));
        }
    };
    let q_release = phys.follow_path(&model, &lower, |_| true);
    let ee_after = plan::tcp_at(&model, &q_release);
    // Open.
    let open_steps =
        (gripper::PAD_TRAVEL_M / cfg.closing_speed_mps / cfg.timestep_secs).ceil() as usize;
    let flange = model.flange_pose(&q_release);
    let from = phys.pad_travel_m()[0];
    for k in 1..=open_steps {
        let s = k as f64 / open_steps as f64;
        phys.set_pad_target_m(from * (1.0 - s));
        phys.step(flange);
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
        let q_end = phys.follow_path(&model, &retreat, |_| true);
        phys.hold(&model, &q_end, 1.0, |_| true);
    } else {
        phys.hold(&model, &q_release, 1.0, |_| true);
    }
    let final_pose = phys.world_from_object(target);
    let on_table = f64::from(lowest_point(&phys)) - f64::from(scene.table.top_z_m()) < 0.01;
    let err = ((final_pose.w_axis.x - f64::from(place.xy_world.x)).powi(2)
        + (final_pose.w_axis.y - f64::from(place.xy_world.y)).powi(2))
    .sqrt();
    let still = phys.object_speed_mps(target) < 0.02;
    Ok(PlaceOutcome {
        pick: mk_pick(&phys, None, lift_height_m),
        placed: on_table && still && err < 0.03 && phys.instability().is_none(),
        world_from_ee_before: ee_before.as_mat4(),
        world_from_ee_after: ee_after.as_mat4(),
        world_from_object_final: final_pose.as_mat4(),
        place_error_m: err as f32,
    })
}
