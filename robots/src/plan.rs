//! Grasp planning: from a GraspNet grasp to arm waypoints, IK along straight tool paths,
//! joint-space timing within the speed limits, and the kinematic collision check.

use glam::{DMat3, DMat4, DVec3};
use grasp::Grasp;

use crate::collision::{self, LinkSet, Obstacle, Obstacles};
use crate::gripper;
use crate::ik::{self, Joints};
use crate::model::RobotModel;

/// A timed joint-space path: knots (time s, joints rad), linear between knots.
#[derive(Clone, Debug, PartialEq)]
pub struct JointPath {
    /// Knots, times increasing from 0.
    pub knots: Vec<(f64, Joints)>,
}

impl JointPath {
    /// Duration (s).
    pub fn duration_secs(&self) -> f64 {
        self.knots.last().map_or(0.0, |k| k.0)
    }

    /// Joints at time `t` (clamped to the path).
    pub fn at(&self, t: f64) -> Joints {
        let Some(first) = self.knots.first() else {
            return [0.0; 6];
        };
        if t <= first.0 {
            return first.1;
        }
        for w in self.knots.windows(2) {
            let (t0, q0) = w[0];
            let (t1, q1) = w[1];
            if t <= t1 {
                let s = if t1 > t0 { (t - t0) / (t1 - t0) } else { 1.0 };
                let mut q = q0;
                for j in 0..6 {
                    q[j] = q0[j] + s * (q1[j] - q0[j]);
                }
                return q;
            }
        }
        self.knots[self.knots.len() - 1].1
    }

    /// Largest joint speed along the path (rad/s).
    pub fn max_joint_speed_radps(&self) -> f64 {
        self.knots
            .windows(2)
            .map(|w| {
                let dt = w[1].0 - w[0].0;
                if dt > 0.0 {
                    ik::joint_distance(&w[0].1, &w[1].1) / dt
                } else {
                    0.0
                }
            })
            .fold(0.0, f64::max)
    }
}

/// Why a plan failed.
#[derive(Clone, Debug, PartialEq)]
pub enum PlanFailure {
    /// A waypoint (named) has no IK solution within the limits, or the pose is not finite.
    Unreachable(String),
    /// A robot element comes too close to an obstacle.
    Collision(String),
}

/// `world_from_tcp` for a grasp: the grasp rotation (x approach, y closing), the fingertips
/// `depth_m` past the grasp translation along the approach, so the pad-face centre (the
/// URDF `tcp`) lies `depth_m - PAD_LENGTH_M / 2` past it. `None` when the grasp is not finite
/// or its rotation is not a proper rotation (within 1e-3).
pub fn world_from_tcp(grasp: &Grasp) -> Option<DMat4> {
    let r = grasp.rotation;
    let vals = r.to_cols_array();
    let finite = vals.iter().all(|v| v.is_finite())
        && grasp.translation.is_finite()
        && grasp.depth_m.is_finite()
        && grasp.width_m.is_finite();
    if !finite {
        return None;
    }
    let r = DMat3::from_cols(
        r.x_axis.as_dvec3(),
        r.y_axis.as_dvec3(),
        r.z_axis.as_dvec3(),
    );
    let orthonormal = (r.transpose() * r - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .all(|v| v.abs() < 1e-3)
        && (r.determinant() - 1.0).abs() < 1e-3;
    if !orthonormal {
        return None;
    }
    let x = r.x_axis.normalize();
    let y = (r.y_axis - x * x.dot(r.y_axis)).normalize();
    let z = x.cross(y);
    let t =
        grasp.translation.as_dvec3() + x * (f64::from(grasp.depth_m) - 0.5 * gripper::PAD_LENGTH_M);
    Some(ik::pose_from_axes(x, y, z, t))
}

/// Same tool pose turned half a turn about the approach (the pads swap sides; a parallel
/// grasp is symmetric under it).
pub fn flipped(world_from_tcp: &DMat4) -> DMat4 {
    *world_from_tcp * DMat4::from_rotation_x(std::f64::consts::PI)
}

/// IK of a tool pose nearest `current`.
pub fn ik_tcp(model: &RobotModel, world_from_tcp: &DMat4, current: &Joints) -> Option<Joints> {
    let world_from_flange = *world_from_tcp * model.flange_from_tcp().inverse();
    ik::inverse_nearest(&world_from_flange, current, 1e-6)
}

/// Tool pose at joints `q`.
pub fn tcp_at(model: &RobotModel, q: &Joints) -> DMat4 {
    model.flange_pose(q) * model.flange_from_tcp()
}

/// Smooth (cubic, zero end speeds) time scaling s(u) on [0, 1].
fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// A straight tool path from `from` (joints `q_from`) to tool pose `to`, rotation kept,
/// sampled every `step_m` with IK nearest the previous sample; timed with a smooth profile
/// whose peak tool speed is `speed_mps` and no joint exceeds `max_joint_speed_radps`.
/// Fails when a sample has no solution or the solution jumps (branch change, > 0.3 rad).
pub fn straight_path(
    model: &RobotModel,
    q_from: &Joints,
    to: &DMat4,
    speed_mps: f64,
    max_joint_speed_radps: f64,
    step_m: f64,
    label: &str,
) -> Result<JointPath, PlanFailure> {
    let from = tcp_at(model, q_from);
    let p0 = from.w_axis.truncate();
    let p1 = to.w_axis.truncate();
    let rot = DMat3::from_mat4(*to);
    let length = (p1 - p0).length();
    let n = ((length / step_m).ceil() as usize).max(1);
    // Smoothstep peaks at 1.5x the mean speed.
    let mut duration = 1.5 * length / speed_mps;
    let mut qs = Vec::with_capacity(n + 1);
    qs.push(*q_from);
    let mut us = Vec::with_capacity(n + 1);
    us.push(0.0);
    for k in 1..=n {
        let u = k as f64 / n as f64;
        let p = p0 + (p1 - p0) * smoothstep(u);
        let pose = DMat4::from_cols(
            rot.x_axis.extend(0.0),
            rot.y_axis.extend(0.0),
            rot.z_axis.extend(0.0),
            p.extend(1.0),
        );
        let prev = qs[qs.len() - 1];
        let q = ik_tcp(model, &pose, &prev)
            .ok_or_else(|| PlanFailure::Unreachable(format!("{label}: sample {k}/{n} at {p:?}")))?;
        if ik::joint_distance(&q, &prev) > 0.3 {
            return Err(PlanFailure::Unreachable(format!(
                "{label}: IK branch change at sample {k}/{n}"
            )));
        }
        qs.push(q);
        us.push(u);
    }
    // Stretch the duration until every joint is within its speed limit.
    for w in qs.windows(2).zip(us.windows(2)) {
        let dq = ik::joint_distance(&w.0[0], &w.0[1]);
        // Over the segment, time = duration * du and the joint moves dq: speed = dq / (duration du).
        let du = w.1[1] - w.1[0];
        duration = duration.max(dq / (max_joint_speed_radps * du));
    }
    let duration = duration.max(1e-3);
    Ok(JointPath {
        knots: qs
            .into_iter()
            .zip(us)
            .map(|(q, u)| (u * duration, q))
            .collect(),
    })
}

/// A joint-space move from `q0` to `q1` timed with the smooth profile so that no joint
/// exceeds `max_joint_speed_radps`, sampled in `samples` knots.
pub fn joint_move(
    q0: &Joints,
    q1: &Joints,
    max_joint_speed_radps: f64,
    samples: usize,
) -> JointPath {
    let dq = ik::joint_distance(q0, q1);
    let duration = (1.5 * dq / max_joint_speed_radps).max(1e-3);
    let n = samples.max(1);
    let knots = (0..=n)
        .map(|k| {
            let u = k as f64 / n as f64;
            let s = smoothstep(u);
            let mut q = *q0;
            for j in 0..6 {
                q[j] = q0[j] + s * (q1[j] - q0[j]);
            }
            (u * duration, q)
        })
        .collect();
    JointPath { knots }
}

/// Concatenates paths, shifting times.
pub fn concat(paths: &[&JointPath]) -> JointPath {
    let mut knots: Vec<(f64, Joints)> = Vec::new();
    let mut t0 = 0.0;
    for p in paths {
        for (k, (t, q)) in p.knots.iter().enumerate() {
            if k == 0 && !knots.is_empty() {
                continue;
            }
            knots.push((t0 + t, *q));
        }
        t0 += p.duration_secs();
    }
    JointPath { knots }
}

/// Checks a path kinematically: at every knot (and midpoints where joints move more than
/// `max_step_rad`), the links of `links` must stay `clearance_m` from every obstacle except
/// those `ignore` names. A negative `clearance_m` allows that much penetration.
#[allow(clippy::too_many_arguments)]
pub fn check_path(
    model: &RobotModel,
    obstacles: &Obstacles,
    path: &JointPath,
    pad_travel_m: f64,
    links: LinkSet,
    clearance_m: f32,
    ignore: &dyn Fn(Obstacle) -> bool,
    max_step_rad: f64,
    label: &str,
) -> Result<(), PlanFailure> {
    let mut samples: Vec<Joints> = Vec::new();
    for w in path.knots.windows(2) {
        let (q0, q1) = (w[0].1, w[1].1);
        let n = ((ik::joint_distance(&q0, &q1) / max_step_rad).ceil() as usize).max(1);
        for k in 0..n {
            let s = k as f64 / n as f64;
            let mut q = q0;
            for j in 0..6 {
                q[j] = q0[j] + s * (q1[j] - q0[j]);
            }
            samples.push(q);
        }
    }
    if let Some(last) = path.knots.last() {
        samples.push(last.1);
    }
    for q in &samples {
        let hits = collision::contacts(
            model,
            obstacles,
            q,
            pad_travel_m,
            links,
            clearance_m,
            ignore,
        );
        if let Some(c) = hits.first() {
            return Err(PlanFailure::Collision(format!(
                "{label}: {} ({}) against {:?} at distance {:.4} m",
                c.link, c.element, c.obstacle, c.distance_m
            )));
        }
    }
    Ok(())
}

/// World position of the tool at joints `q` (convenience).
pub fn tcp_position(model: &RobotModel, q: &Joints) -> DVec3 {
    tcp_at(model, q).w_axis.truncate()
}
