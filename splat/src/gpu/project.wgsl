// Projection (EWA splatting), packed features and tile counting: one invocation per Gaussian.
// Mirrors `splat::project::project_one` and `features_one`: the same culling (near plane,
// opacity below 1/255, degenerate quaternion or covariance, non-finite values, off-screen), the
// same Jacobian clamp at 1.3x the field of view and the same tile rectangle.

// binding 1: `field` (geometry.wgsl).
// Per tile: 1 when some requested pixel lies in it.
@group(0) @binding(2) var<storage, read> needed: array<u32>;
@group(0) @binding(3) var<storage, read_write> proj: array<f32>;
// Per Gaussian: tile rectangle [x0, y0, x1, y1), empty when culled.
@group(0) @binding(4) var<storage, read_write> rects: array<vec4<u32>>;
@group(0) @binding(5) var<storage, read_write> feats: array<f32>;
// Per tile: number of splats binned into it.
@group(0) @binding(6) var<storage, read_write> tile_counts: array<atomic<u32>>;

fn tile_lo(centre: f32, half: f32) -> f32 {
    return max(floor((centre - half - 0.5) / f32(TILE)), 0.0);
}

fn tile_hi(centre: f32, half: f32, count: u32) -> f32 {
    return min(floor((centre + half - 0.5) / f32(TILE)) + 1.0, f32(count));
}

fn cull(i: u32) {
    rects[i] = vec4<u32>(0u, 0u, 0u, 0u);
    proj[PROJ * i + 9u] = 0.0;
}

@compute @workgroup_size(256)
fn project(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let n = gaussian_count();
    if i >= n {
        return;
    }
    let p = projection(i);
    let t = p.t;
    if !is_finite3(t) || t.z < params.trans.w {
        cull(i);
        return;
    }
    let opacity = sigmoid(field[off_opacity() + i]);
    if !is_finite(opacity) || opacity < ALPHA_THRESHOLD {
        cull(i);
        return;
    }
    if !(is_finite(p.qnorm) && p.qnorm > 1e-12) {
        cull(i);
        return;
    }
    let c00 = p.c00;
    let c01 = p.c01;
    let c11 = p.c11;
    let det = c00 * c11 - c01 * c01;
    if !is_finite(det) || det <= 0.0 {
        cull(i);
        return;
    }
    let conic = vec3<f32>(c11 / det, -c01 / det, c00 / det);
    let xy = vec2<f32>(
        params.intr.x * t.x / t.z + params.intr.z,
        params.intr.y * t.y / t.z + params.intr.w,
    );
    let extent = sqrt(max(2.0 * log(255.0 * opacity), 0.0));
    let radius = vec2<f32>(extent * sqrt(c00), extent * sqrt(c11));
    if !(is_finite3(conic) && is_finite(xy.x) && is_finite(xy.y)) {
        cull(i);
        return;
    }
    let x0 = tile_lo(xy.x, radius.x);
    let x1 = tile_hi(xy.x, radius.x, params.image.z);
    let y0 = tile_lo(xy.y, radius.y);
    let y1 = tile_hi(xy.y, radius.y, params.image.w);
    if !(x1 > x0 && y1 > y0) {
        cull(i);
        return;
    }
    let rect = vec4<u32>(u32(x0), u32(y0), u32(x1), u32(y1));
    rects[i] = rect;
    let po = PROJ * i;
    proj[po] = xy.x;
    proj[po + 1u] = xy.y;
    proj[po + 2u] = conic.x;
    proj[po + 3u] = conic.y;
    proj[po + 4u] = conic.z;
    proj[po + 5u] = opacity;
    proj[po + 6u] = t.z;
    proj[po + 7u] = radius.x;
    proj[po + 8u] = radius.y;

    var used = 0u;
    for (var ty = rect.y; ty < rect.w; ty++) {
        for (var tx = rect.x; tx < rect.z; tx++) {
            let tile = ty * params.image.z + tx;
            if needed[tile] != 0u {
                atomicAdd(&tile_counts[tile], 1u);
                used = 1u;
            }
        }
    }
    proj[po + 9u] = f32(used);
    if used == 0u || F == 0u {
        return;
    }

    // Packed features.
    let fo = F * i;
    let rgb_at = params.offsets.x;
    if rgb_at != NONE {
        let colour = max(sh_colour(i, sh_basis(sh_degree(), view_direction(p.mu).xyz)), vec3(0.0));
        feats[fo + rgb_at] = colour.x;
        feats[fo + rgb_at + 1u] = colour.y;
        feats[fo + rgb_at + 2u] = colour.z;
    }
    let depth_at = params.offsets.y;
    if depth_at != NONE {
        feats[fo + depth_at] = t.z;
    }
    let normal_at = params.offsets.z;
    if normal_at != NONE {
        let axis = normal_axis(p).xyz;
        feats[fo + normal_at] = axis.x;
        feats[fo + normal_at + 1u] = axis.y;
        feats[fo + normal_at + 2u] = axis.z;
    }
    let latent_at = params.offsets.w;
    if latent_at != NONE {
        let d = latent_dim();
        let lo = off_latents() + d * i;
        for (var k = 0u; k < d; k++) {
            feats[fo + latent_at + k] = field[lo + k];
        }
    }
}
