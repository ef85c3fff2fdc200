// Front-to-back compositing: one invocation per pixel (full images: one workgroup per tile;
// sparse lists: one invocation per listed pixel). Mirrors `splat::raster::forward_job`:
// alpha = min(0.99, o exp(-sigma)); a splat with sigma < 0 or alpha < 1/255 is skipped; the
// pixel stops (exclusively) before the splat that would bring its transmittance to <= 1e-4.

@group(0) @binding(1) var<storage, read> proj: array<f32>;
@group(0) @binding(2) var<storage, read> feats: array<f32>;
@group(0) @binding(3) var<storage, read> tile_offsets: array<u32>;
@group(0) @binding(4) var<storage, read> entries: array<vec2<u32>>;
// Sparse mode: the (u, v) of each listed pixel.
@group(0) @binding(5) var<storage, read> pixels: array<vec2<u32>>;
// [P, F] composited features.
@group(0) @binding(6) var<storage, read_write> out_feats: array<f32>;
// Per pixel: final transmittance (bits) and the contributor count (index of the last
// composited splat in its tile list, plus one).
@group(0) @binding(7) var<storage, read_write> pixel_state: array<vec2<u32>>;

@compute @workgroup_size(256)
fn forward(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) local: u32,
) {
    let group = wg.x + wg.y * 65535u;
    var su = 0u;
    var sv = 0u;
    if params.misc.y == 1u {
        let p = group * 256u + local;
        if p < pixel_count() {
            su = pixels[p].x;
            sv = pixels[p].y;
        }
    }
    let pix = pixel_of(group, local, su, sv);
    if pix.x == NONE {
        return;
    }
    let px = f32(pix.x) + 0.5;
    let py = f32(pix.y) + 0.5;
    let tile = tile_of(pix.x, pix.y);
    let start = tile_offsets[tile];
    let end = tile_offsets[tile + 1u];
    var acc: array<f32, F_ARRAY>;
    var t = 1.0;
    var n = 0u;
    for (var k = start; k < end; k++) {
        let s = entries[k].y;
        let po = PROJ * s;
        let dx = proj[po] - px;
        let dy = proj[po + 1u] - py;
        let sigma = 0.5 * proj[po + 2u] * dx * dx + 0.5 * proj[po + 4u] * dy * dy
            + proj[po + 3u] * dx * dy;
        let alpha = min(proj[po + 5u] * exp_nonpositive(-sigma), MAX_ALPHA);
        if sigma < 0.0 || alpha < ALPHA_THRESHOLD {
            continue;
        }
        let next = t * (1.0 - alpha);
        if next <= TRANSMITTANCE_THRESHOLD {
            break;
        }
        let w = alpha * t;
        let fo = F * s;
        for (var f = 0u; f < F; f++) {
            acc[f] += w * feats[fo + f];
        }
        t = next;
        n = k - start + 1u;
    }
    let o = pix.z;
    for (var f = 0u; f < F; f++) {
        out_feats[F * o + f] = acc[f];
    }
    pixel_state[o] = vec2<u32>(bitcast<u32>(t), n);
}
