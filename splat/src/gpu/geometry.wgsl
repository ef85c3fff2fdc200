// Shared by `project` and `backward_gaussians` (prepended after common.wgsl): the field
// binding and one Gaussian's projection terms, the steps `splat::project::project_one` and
// `backward_one` both take.

@group(0) @binding(1) var<storage, read> field: array<f32>;

struct Projection {
    // World-frame centre and camera-frame centre (m).
    mu: vec3<f32>,
    t: vec3<f32>,
    // The raw quaternion's norm and the unit quaternion (w, x, y, z).
    qnorm: f32,
    q: vec4<f32>,
    // Rotation (columns: local axes in the world) and standard deviations (m).
    r: mat3x3<f32>,
    s: vec3<f32>,
    // t.x / t.z, t.y / t.z before and after the Jacobian clamp.
    rx: f32,
    ry: f32,
    ux: f32,
    uy: f32,
    // Rows of J W, and u_k = s_k (R_k . t_k): cov2d = [u0.u0, u0.u1; u0.u1, u1.u1] + blur.
    t0: vec3<f32>,
    t1: vec3<f32>,
    u0: vec3<f32>,
    u1: vec3<f32>,
    c00: f32,
    c01: f32,
    c11: f32,
}

// Gaussian i's projection terms. Values are meaningless (NaN or infinite) where `project`
// culls, so callers check before use.
fn projection(i: u32) -> Projection {
    var p: Projection;
    p.mu = vec3<f32>(field[3u * i], field[3u * i + 1u], field[3u * i + 2u]);
    p.t = cam_rot() * p.mu + params.trans.xyz;
    let qo = off_rotations() + 4u * i;
    let q_raw = vec4<f32>(field[qo], field[qo + 1u], field[qo + 2u], field[qo + 3u]);
    p.qnorm = sqrt(dot(q_raw, q_raw));
    p.q = q_raw / p.qnorm;
    p.r = rotation_matrix(p.q);
    let so = off_log_scales() + 3u * i;
    p.s = vec3<f32>(exp(field[so]), exp(field[so + 1u]), exp(field[so + 2u]));
    p.rx = p.t.x / p.t.z;
    p.ry = p.t.y / p.t.z;
    p.ux = clamp(p.rx, -params.lim.y, params.lim.x);
    p.uy = clamp(p.ry, -params.lim.w, params.lim.z);
    let fx = params.intr.x;
    let fy = params.intr.y;
    let j00 = fx / p.t.z;
    let j02 = -fx * p.ux / p.t.z;
    let j11 = fy / p.t.z;
    let j12 = -fy * p.uy / p.t.z;
    p.t0 = j00 * params.rot0.xyz + j02 * params.rot2.xyz;
    p.t1 = j11 * params.rot1.xyz + j12 * params.rot2.xyz;
    let s = p.s;
    let r = p.r;
    p.u0 = vec3<f32>(s.x * dot(r[0], p.t0), s.y * dot(r[1], p.t0), s.z * dot(r[2], p.t0));
    p.u1 = vec3<f32>(s.x * dot(r[0], p.t1), s.y * dot(r[1], p.t1), s.z * dot(r[2], p.t1));
    let blur = params.centre.w;
    p.c00 = dot(p.u0, p.u0) + blur;
    p.c01 = dot(p.u0, p.u1);
    p.c11 = dot(p.u1, p.u1) + blur;
    return p;
}

// The unit view direction from the camera centre to `mu` and the distance (zero direction at
// distance 0 or non-finite).
fn view_direction(mu: vec3<f32>) -> vec4<f32> {
    let v = mu - params.centre.xyz;
    let len = length(v);
    if len > 0.0 && is_finite(len) {
        return vec4<f32>(v / len, len);
    }
    return vec4<f32>(0.0, 0.0, 0.0, len);
}

// Gaussian i's colour before the clamp at 0: 0.5 + sum_k basis_k sh_k.
fn sh_colour(i: u32, basis: array<f32, 16>) -> vec3<f32> {
    let k = sh_coeffs();
    let co = off_sh() + 3u * k * i;
    var raw = vec3<f32>(0.5);
    for (var b = 0u; b < k; b++) {
        raw += basis[b] * vec3<f32>(field[co + 3u * b], field[co + 3u * b + 1u],
            field[co + 3u * b + 2u]);
    }
    return raw;
}

// The normal of Gaussian `p`: its shortest axis, flipped toward the camera, and that flip.
fn normal_axis(p: Projection) -> vec4<f32> {
    let axis = p.r[shortest_axis(p.s)];
    if dot(axis, params.centre.xyz - p.mu) < 0.0 {
        return vec4<f32>(-axis, -1.0);
    }
    return vec4<f32>(axis, 1.0);
}
