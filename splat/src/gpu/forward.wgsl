// Front-to-back compositing of a sparse pixel list: one invocation per listed pixel, reading
// its tile's splats from global memory (full images use `forward_tile`). Mirrors `splat::raster::forward_job`:
// alpha = min(0.99, o exp(-sigma)); a splat with sigma < 0 or alpha < 1/255 is skipped; the
// pixel stops (exclusively) before the splat that would bring its transmittance to <= 1e-4.
// One dispatch composites one slice of the packed features (common.wgsl); the transmittance
// and contributor count do not depend on the slice.

@group(0) @binding(1) var<storage, read> proj: array<f32>;
@group(0) @binding(2) var<storage, read> feats: array<f32>;
@group(0) @binding(3) var<storage, read> tile_offsets: array<u32>;
@group(0) @binding(4) var<storage, read> entries: array<vec2<u32>>;
// [P, F] composited features.
@group(0) @binding(5) var<storage, read_write> out_feats: array<f32>;
// Per pixel: final transmittance (bits) and the contributor count (index of the last
// composited splat in its tile list, plus one).
@group(0) @binding(6) var<storage, read_write> pixel_state: array<vec2<u32>>;
// The (u, v) of each listed pixel.
@group(0) @binding(7) var<storage, read> pixels: array<vec2<u32>>;
// [0]: raised when an invocation's loop bound passed LOOP_BUDGET (common.wgsl).
@group(0) @binding(8) var<storage, read_write> status: array<atomic<u32>>;

@compute @workgroup_size(256)
fn forward(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) local: u32,
) {
    // Output index: the position in the pixel list.
    let o = (wg.x + wg.y * 65535u) * 256u + local;
    if o >= pixel_count() {
        return;
    }
    let off = slice_offset();
    let width = slice_width();
    let pix = pixels[o];
    let px = f32(pix.x) + 0.5;
    let py = f32(pix.y) + 0.5;
    let tile = tile_of(pix.x, pix.y);
    let start = tile_offsets[tile];
    let end = tile_offsets[tile + 1u];
    var acc: array<f32, FS_ARRAY>;
    var t = 1.0;
    var n = 0u;
    var k = start;
    for (; k < end; k++) {
        let s = entries[k].y;
        let po = PROJ * s;
        let dx = proj[po] - px;
        let dy = proj[po + 1u] - py;
        let sigma = splat_sigma(dx, dy, proj[po + 2u], proj[po + 3u], proj[po + 4u]);
        let alpha = min(proj[po + 5u] * exp_nonpositive(-sigma), MAX_ALPHA);
        if sigma < 0.0 || alpha < ALPHA_THRESHOLD {
            continue;
        }
        let next = t * (1.0 - alpha);
        if next <= TRANSMITTANCE_THRESHOLD {
            break;
        }
        let w = alpha * t;
        let fo = F * s + off;
        for (var f = 0u; f < width; f++) {
            acc[f] += w * feats[fo + f];
        }
        t = next;
        n = k - start + 1u;
    }
    // Every splat visited may have taken the inner loop in some lane of this vector.
    if (k - start + 1u) * (width + 1u) + width > LOOP_BUDGET {
        atomicMax(&status[0], 1u);
    }
    for (var f = 0u; f < width; f++) {
        out_feats[F * o + off + f] = acc[f];
    }
    pixel_state[o] = vec2<u32>(bitcast<u32>(t), n);
}
