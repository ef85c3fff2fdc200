//! Planning a grasp: the home configuration, the tool poses of a GraspNet grasp, straight
//! tool paths by IK and their kinematic collision checks (`GraspPlan`, `plan_grasp`).

use glam::{DMat4, DVec3};
use grasp::Grasp;

use super::ExecConfig;
use crate::collision::{LinkSet, Obstacle, Obstacles};
use crate::gripper;
use crate::ik::{self, Joints};
use crate::model::RobotModel;
use crate::plan::{self, JointPath, PlanFailure};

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
pub(crate) struct GraspPlan {
    /// home -> pre-grasp (free motion, not simulated).
    pub(crate) free: JointPath,
    /// pre-grasp -> grasp.
    pub(crate) approach: JointPath,
    /// grasp -> lifted.
    pub(crate) lift: JointPath,
    /// Pad travel of the pre-grasp opening (m).
    pub(crate) open_travel_m: f64,
}

/// Plans `grasp` of object `target`: IK of the pre-grasp nearest home (the grasp or its half
/// turn about the approach), straight approach and lift, and the collision checks of the
/// free motion and the approach. The failure of the candidate nearest home when none plans.
pub(crate) fn plan_grasp(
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
