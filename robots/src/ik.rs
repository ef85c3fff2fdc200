//! UR5 kinematics from the published standard-DH table: forward kinematics and the
//! closed-form inverse (up to 8 solutions).
//!
//! Written for ggbench from the geometry of the UR wrist (joints 2-4 parallel, a spherical-free
//! wrist with offsets d4, d5, d6), following the structure of the published analytic solution
//! (Hawkins 2013, `ur_kinematics/ur_kin.cpp`): q1 from the wrist centre, q5 from the flange
//! position, q6 from the orientation, q2-q4 from the planar 3R chain. Angles are radians, lengths
//! metres, frames: DH frame 0 = robot base = world (z up), the returned pose is the flange
//! (`tool0`) pose `world_from_flange`.

use glam::{DMat3, DMat4, DVec3};

/// UR5 (CB3) standard-DH parameter d1 (m).
pub const D1: f64 = 0.089159;
/// UR5 DH parameter a2 (m).
pub const A2: f64 = -0.425;
/// UR5 DH parameter a3 (m).
pub const A3: f64 = -0.39225;
/// UR5 DH parameter d4 (m).
pub const D4: f64 = 0.10915;
/// UR5 DH parameter d5 (m).
pub const D5: f64 = 0.09465;
/// UR5 DH parameter d6 (m).
pub const D6: f64 = 0.0823;
/// Standard-DH twist angles alpha_i (rad).
pub const ALPHA: [f64; 6] = [
    std::f64::consts::FRAC_PI_2,
    0.0,
    0.0,
    std::f64::consts::FRAC_PI_2,
    -std::f64::consts::FRAC_PI_2,
    0.0,
];
/// Standard-DH link lengths a_i (m).
pub const A: [f64; 6] = [0.0, A2, A3, 0.0, 0.0, 0.0];
/// Standard-DH offsets d_i (m).
pub const D: [f64; 6] = [D1, 0.0, 0.0, D4, D5, D6];

/// Published joint position limits (rad): +-2 pi, the elbow +-pi.
pub const JOINT_LIMITS_RAD: [(f64, f64); 6] = [
    (-std::f64::consts::TAU, std::f64::consts::TAU),
    (-std::f64::consts::TAU, std::f64::consts::TAU),
    (-std::f64::consts::PI, std::f64::consts::PI),
    (-std::f64::consts::TAU, std::f64::consts::TAU),
    (-std::f64::consts::TAU, std::f64::consts::TAU),
    (-std::f64::consts::TAU, std::f64::consts::TAU),
];
/// Published joint speed limit (rad/s): 180 deg/s on every joint.
pub const JOINT_SPEED_LIMIT_RADPS: f64 = std::f64::consts::PI;

/// A UR5 joint configuration (rad), shoulder pan first.
pub type Joints = [f64; 6];

/// One standard-DH link transform Rz(theta) Tz(d) Tx(a) Rx(alpha).
pub fn dh_transform(theta: f64, d: f64, a: f64, alpha: f64) -> DMat4 {
    let (st, ct) = theta.sin_cos();
    let (sa, ca) = alpha.sin_cos();
    DMat4::from_cols_array(&[
        ct,
        st,
        0.0,
        0.0,
        -st * ca,
        ct * ca,
        sa,
        0.0,
        st * sa,
        -ct * sa,
        ca,
        0.0,
        a * ct,
        a * st,
        d,
        1.0,
    ])
}

/// Flange pose `world_from_flange` from the DH table (the reference forward kinematics).
pub fn dh_forward(q: &Joints) -> DMat4 {
    (0..6).fold(DMat4::IDENTITY, |t, i| {
        t * dh_transform(q[i], D[i], A[i], ALPHA[i])
    })
}

/// Wraps an angle to (-pi, pi].
fn wrap_pi(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + std::f64::consts::TAU
    } else {
        w
    }
}

/// All closed-form IK solutions (up to 8, angles in (-pi, pi]) of a flange pose.
///
/// `q6_hint` is used for q6 where the wrist is singular (sin q5 ~ 0, q6 is then free).
/// Returns an empty list for unreachable or non-finite poses.
pub fn inverse_all(world_from_flange: &DMat4, q6_hint: f64) -> Vec<Joints> {
    let m = world_from_flange;
    if !m.to_cols_array().iter().all(|v| v.is_finite()) {
        return Vec::new();
    }
    let r = DMat3::from_mat4(*m);
    let p = m.w_axis.truncate();
    let z6 = r.z_axis;
    let p05 = p - D6 * z6;
    let rho = (p05.x * p05.x + p05.y * p05.y).sqrt();
    if rho < D4 {
        return Vec::new();
    }
    let phi = p05.y.atan2(p05.x);
    let psi = (D4 / rho).clamp(-1.0, 1.0).asin();
    let mut out = Vec::with_capacity(8);
    for q1 in [phi + psi, phi + std::f64::consts::PI - psi] {
        let (s1, c1) = q1.sin_cos();
        let c5 = (p.x * s1 - p.y * c1 - D4) / D6;
        if c5.abs() > 1.0 + 1e-9 {
            continue;
        }
        let base5 = c5.clamp(-1.0, 1.0).acos();
        for q5 in [base5, -base5] {
            let s5 = q5.sin();
            // Row 2 of R16 = (s5 c6, -s5 s6, c5); R16[2][j] = s1 R06[0][j] - c1 R06[1][j].
            let q6 = if s5.abs() < 1e-9 {
                q6_hint
            } else {
                let xr = s1 * r.x_axis.x - c1 * r.x_axis.y;
                let yr = s1 * r.y_axis.x - c1 * r.y_axis.y;
                (-yr / s5).atan2(xr / s5)
            };
            let t01 = dh_transform(q1, D[0], A[0], ALPHA[0]);
            let t45 = dh_transform(q5, D[4], A[4], ALPHA[4]);
            let t56 = dh_transform(q6, D[5], A[5], ALPHA[5]);
            let t14 = t01.inverse() * *m * t56.inverse() * t45.inverse();
            // Frame 3 origin in frame 1 is frame 4's minus d4 along z1.
            let px = t14.w_axis.x;
            let py = t14.w_axis.y;
            let c3 = (px * px + py * py - A2 * A2 - A3 * A3) / (2.0 * A2 * A3);
            if c3.abs() > 1.0 + 1e-9 {
                continue;
            }
            let base3 = c3.clamp(-1.0, 1.0).acos();
            for q3 in [base3, -base3] {
                let s3 = q3.sin();
                let q2 = py.atan2(px) - (A3 * s3).atan2(A2 + A3 * c3);
                let theta234 = t14.x_axis.y.atan2(t14.x_axis.x);
                let q4 = theta234 - q2 - q3;
                out.push([q1, q2, q3, q4, q5, q6].map(wrap_pi));
            }
        }
    }
    out
}

/// Shifts every angle of `q` by multiples of 2 pi to the value nearest `near` within the
/// joint limits; `None` when some joint has no such value.
pub fn nearest_within_limits(q: &Joints, near: &Joints) -> Option<Joints> {
    let mut out = *q;
    for j in 0..6 {
        let (lo, hi) = JOINT_LIMITS_RAD[j];
        let k = ((near[j] - q[j]) / std::f64::consts::TAU).round();
        let mut best: Option<f64> = None;
        for dk in [-1.0, 0.0, 1.0] {
            let v = q[j] + (k + dk) * std::f64::consts::TAU;
            if v >= lo - 1e-12 && v <= hi + 1e-12 {
                let better = best.is_none_or(|b| (v - near[j]).abs() < (b - near[j]).abs());
                if better {
                    best = Some(v);
                }
            }
        }
        out[j] = best?;
    }
    Some(out)
}

/// Joint-space distance used to pick among IK solutions: the largest per-joint difference
/// (rad), i.e. the time-optimal measure when every joint has the same speed limit.
pub fn joint_distance(a: &Joints, b: &Joints) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Every IK solution within the joint limits whose forward kinematics reproduce the pose
/// within `tolerance_m` (position and rotation matrix entries), nearest `current` (in
/// [`joint_distance`]) first, ties in [`inverse_all`]'s order; empty when the pose is
/// unreachable.
pub fn inverse_sorted(
    world_from_flange: &DMat4,
    current: &Joints,
    tolerance_m: f64,
) -> Vec<Joints> {
    let mut solutions: Vec<(f64, Joints)> = inverse_all(world_from_flange, current[5])
        .iter()
        .filter_map(|q| nearest_within_limits(q, current))
        .filter(|q| pose_error(&dh_forward(q), world_from_flange) <= tolerance_m)
        .map(|q| (joint_distance(&q, current), q))
        .collect();
    solutions.sort_by(|a, b| a.0.total_cmp(&b.0));
    solutions.into_iter().map(|(_, q)| q).collect()
}

/// The IK solution nearest `current` (in [`joint_distance`]) within the joint limits whose
/// forward kinematics reproduce the pose within `tolerance_m` (position) and `tolerance_m`
/// (rotation matrix entries); `None` when the pose is unreachable.
pub fn inverse_nearest(
    world_from_flange: &DMat4,
    current: &Joints,
    tolerance_m: f64,
) -> Option<Joints> {
    inverse_sorted(world_from_flange, current, tolerance_m)
        .into_iter()
        .next()
}

/// Largest absolute difference of the position (m) and rotation entries of two poses.
pub fn pose_error(a: &DMat4, b: &DMat4) -> f64 {
    let pa = a.w_axis.truncate();
    let pb = b.w_axis.truncate();
    let pos = (pa - pb).abs().max_element();
    let ra = DMat3::from_mat4(*a);
    let rb = DMat3::from_mat4(*b);
    let rot = (ra - rb)
        .to_cols_array()
        .iter()
        .fold(0.0_f64, |m, v| m.max(v.abs()));
    pos.max(rot)
}

/// A rigid pose from a rotation whose columns are `x`, `y`, `z` and a translation.
pub fn pose_from_axes(x: DVec3, y: DVec3, z: DVec3, t: DVec3) -> DMat4 {
    DMat4::from_cols(x.extend(0.0), y.extend(0.0), z.extend(0.0), t.extend(1.0))
}
