// Backward of the projection and the packed features, one invocation per Gaussian: from its
// splat gradient row to d loss / d every field parameter. Mirrors
// `splat::project::backward_one` and the scatter of `splat::raster::backward`; a Gaussian not
// binned into any requested tile gets zeros.

// binding 1: `field` (geometry.wgsl).
@group(0) @binding(2) var<storage, read> proj: array<f32>;
@group(0) @binding(3) var<storage, read> rows: array<f32>;
// means 3N | log_scales 3N | rotations 4N | opacity N | sh 3KN | latents DN | mean2d norm N |
// radius N.
@group(0) @binding(4) var<storage, read_write> grad: array<f32>;

@compute @workgroup_size(256)
fn backward_gaussians(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let n = gaussian_count();
    if i >= n {
        return;
    }
    let k = sh_coeffs();
    let d = latent_dim();
    let o_means = 0u;
    let o_scales = 3u * n;
    let o_rot = 6u * n;
    let o_op = 10u * n;
    let o_sh = 11u * n;
    let o_lat = (11u + 3u * k) * n;
    let o_m2d = o_lat + d * n;
    let o_rad = o_m2d + n;
    let po = PROJ * i;
    if proj[po + 9u] == 0.0 {
        // Not used (or culled): every entry stays zero (the buffer is cleared).
        return;
    }
    let row = GEOM + F;
    let ro = row * i;
    let g_xy = vec2<f32>(rows[ro], rows[ro + 1u]);
    let ga = rows[ro + 2u];
    let gb = rows[ro + 3u];
    let gc = rows[ro + 4u];
    let g_opacity = rows[ro + 5u];

    let p = projection(i);
    let mu = p.mu;
    let rot = cam_rot();
    let t = p.t;
    let q = p.q;
    let qnorm = p.qnorm;
    let r = p.r;
    let s = p.s;
    let fx = params.intr.x;
    let fy = params.intr.y;
    let ux = p.ux;
    let uy = p.uy;
    let w0 = params.rot0.xyz;
    let w1 = params.rot1.xyz;
    let w2 = params.rot2.xyz;
    let t0 = p.t0;
    let t1 = p.t1;
    let u0 = p.u0;
    let u1 = p.u1;
    let c00 = p.c00;
    let c01 = p.c01;
    let c11 = p.c11;
    let det = c00 * c11 - c01 * c01;
    let a = c11 / det;
    let b = -c01 / det;
    let c = c00 / det;

    // conic -> cov2d: dCov = -Q dQ Q with dQ = [[ga, gb/2], [gb/2, gc]].
    let p00 = ga * a + 0.5 * gb * b;
    let p01 = ga * b + 0.5 * gb * c;
    let p10 = 0.5 * gb * a + gc * b;
    let p11 = 0.5 * gb * b + gc * c;
    let g00 = -(a * p00 + b * p10);
    let g01 = -2.0 * (a * p01 + b * p11);
    let g11 = -(b * p01 + c * p11);
    // cov2d -> u0, u1.
    let gu0 = 2.0 * g00 * u0 + g01 * u1;
    let gu1 = g01 * u0 + 2.0 * g11 * u1;
    // u -> scales, rotation columns, T rows.
    var g_cols: array<vec3<f32>, 3>;
    var g_t0 = vec3<f32>(0.0);
    var g_t1 = vec3<f32>(0.0);
    for (var kk = 0u; kk < 3u; kk++) {
        let col = r[kk];
        let gs = gu0[kk] * dot(col, t0) + gu1[kk] * dot(col, t1);
        grad[o_scales + 3u * i + kk] = gs * s[kk];
        g_cols[kk] = s[kk] * (gu0[kk] * t0 + gu1[kk] * t1);
        g_t0 += s[kk] * gu0[kk] * col;
        g_t1 += s[kk] * gu1[kk] * col;
    }
    // T rows -> Jacobian entries -> t.
    let gj00 = dot(g_t0, w0);
    let gj02 = dot(g_t0, w2);
    let gj11 = dot(g_t1, w1);
    let gj12 = dot(g_t1, w2);
    let tz = t.z;
    let tz2 = tz * tz;
    var g_t = vec3<f32>(0.0);
    g_t.z += -fx / tz2 * gj00 - fy / tz2 * gj11;
    if ux != p.rx {
        g_t.z += fx * ux / tz2 * gj02;
    } else {
        g_t.x += -fx / tz2 * gj02;
        g_t.z += 2.0 * fx * t.x / (tz2 * tz) * gj02;
    }
    if uy != p.ry {
        g_t.z += fy * uy / tz2 * gj12;
    } else {
        g_t.y += -fy / tz2 * gj12;
        g_t.z += 2.0 * fy * t.y / (tz2 * tz) * gj12;
    }
    // mean2d -> t.
    g_t.x += g_xy.x * fx / tz;
    g_t.y += g_xy.y * fy / tz;
    g_t.z += -g_xy.x * fx * t.x / tz2 - g_xy.y * fy * t.y / tz2;
    let depth_at = params.offsets.y;
    if depth_at != NONE {
        g_t.z += rows[ro + GEOM + depth_at];
    }
    // rot^T g_t.
    var g_mu = transpose(rot) * g_t;

    // Colour through SH, including the view direction.
    let rgb_at = params.offsets.x;
    if rgb_at != NONE {
        let view = view_direction(mu);
        let dir = view.xyz;
        let len = view.w;
        let basis = sh_basis(sh_degree(), dir);
        let co = off_sh() + 3u * k * i;
        let raw = sh_colour(i, basis);
        var rgb_grad = vec3<f32>(0.0);
        for (var ch = 0u; ch < 3u; ch++) {
            if raw[ch] > 0.0 {
                rgb_grad[ch] = rows[ro + GEOM + rgb_at + ch];
            }
        }
        for (var bk = 0u; bk < k; bk++) {
            for (var ch = 0u; ch < 3u; ch++) {
                grad[o_sh + 3u * k * i + 3u * bk + ch] = basis[bk] * rgb_grad[ch];
            }
        }
        if sh_degree() > 0u && len > 0.0 {
            let grads = sh_basis_grad(sh_degree(), dir);
            var g_dir = vec3<f32>(0.0);
            for (var bk = 0u; bk < k; bk++) {
                let cf = vec3<f32>(field[co + 3u * bk], field[co + 3u * bk + 1u],
                    field[co + 3u * bk + 2u]);
                g_dir += dot(cf, rgb_grad) * grads[bk];
            }
            g_mu += (g_dir - dir * dot(dir, g_dir)) / len;
        }
    }
    // Normal: the shortest axis column, sign fixed (piecewise constant).
    let normal_at = params.offsets.z;
    if normal_at != NONE {
        let sign = normal_axis(p).w;
        g_cols[shortest_axis(s)] += sign * vec3<f32>(rows[ro + GEOM + normal_at],
            rows[ro + GEOM + normal_at + 1u], rows[ro + GEOM + normal_at + 2u]);
    }
    grad[o_means + 3u * i] = g_mu.x;
    grad[o_means + 3u * i + 1u] = g_mu.y;
    grad[o_means + 3u * i + 2u] = g_mu.z;

    // Rotation matrix -> unit quaternion -> raw quaternion; gm(row, col) = g_cols[col][row].
    let w = q.x;
    let x = q.y;
    let y = q.z;
    let z = q.w;
    let m00 = g_cols[0].x;
    let m10 = g_cols[0].y;
    let m20 = g_cols[0].z;
    let m01 = g_cols[1].x;
    let m11 = g_cols[1].y;
    let m21 = g_cols[1].z;
    let m02 = g_cols[2].x;
    let m12 = g_cols[2].y;
    let m22 = g_cols[2].z;
    let gw = 2.0 * (-z * m01 + y * m02 + z * m10 - x * m12 - y * m20 + x * m21);
    let gx = 2.0 * (y * m01 + z * m02 + y * m10 - 2.0 * x * m11 - w * m12 + z * m20 + w * m21
        - 2.0 * x * m22);
    let gy = 2.0 * (-2.0 * y * m00 + x * m01 + w * m02 + x * m10 + z * m12 - w * m20 + z * m21
        - 2.0 * y * m22);
    let gz = 2.0 * (-2.0 * z * m00 - w * m01 + x * m02 + w * m10 - 2.0 * z * m11 + y * m12
        + x * m20 + y * m21);
    let gq = vec4<f32>(gw, gx, gy, gz);
    let gq_raw = (gq - q * dot(q, gq)) / qnorm;
    for (var kk = 0u; kk < 4u; kk++) {
        grad[o_rot + 4u * i + kk] = gq_raw[kk];
    }
    let op = sigmoid(field[off_opacity() + i]);
    grad[o_op + i] = g_opacity * op * (1.0 - op);
    let latent_at = params.offsets.w;
    if latent_at != NONE {
        for (var kk = 0u; kk < d; kk++) {
            grad[o_lat + d * i + kk] = rows[ro + GEOM + latent_at + kk];
        }
    }
    grad[o_m2d + i] = sqrt(g_xy.x * g_xy.x + g_xy.y * g_xy.y);
    grad[o_rad + i] = max(proj[po + 7u], proj[po + 8u]);
}
