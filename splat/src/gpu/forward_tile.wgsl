// Front-to-back compositing of full images: one workgroup per 16 x 16 tile, one invocation per
// pixel, the same per-pixel arithmetic as `forward` (and `splat::raster::forward_job`). The
// tile's splats are loaded into workgroup memory in batches, so every pixel reads them from
// there; the tile stops once every pixel has stopped. One dispatch composites one slice of
// the packed features (common.wgsl).

@group(0) @binding(1) var<storage, read> proj: array<f32>;
@group(0) @binding(2) var<storage, read> feats: array<f32>;
@group(0) @binding(3) var<storage, read> tile_offsets: array<u32>;
@group(0) @binding(4) var<storage, read> entries: array<vec2<u32>>;
@group(0) @binding(5) var<storage, read_write> out_feats: array<f32>;
@group(0) @binding(6) var<storage, read_write> pixel_state: array<vec2<u32>>;
// [0]: raised when the loop bound passed LOOP_BUDGET (common.wgsl).
@group(0) @binding(7) var<storage, read_write> status: array<atomic<u32>>;

// Splats per batch: as many as fit in about 14 KiB of workgroup memory, at most 256.
const BATCH: u32 = max(1u, min(256u, 3584u / (FS + 6u)));
var<workgroup> sh_xy: array<vec2<f32>, BATCH>;
// conic a, b, c and opacity.
var<workgroup> sh_conic: array<vec4<f32>, BATCH>;
var<workgroup> sh_feat: array<f32, BATCH * FS_ARRAY>;
var<workgroup> segment: vec2<u32>;
var<workgroup> done_count: atomic<u32>;
var<workgroup> all_done: u32;

@compute @workgroup_size(256)
fn forward_tile(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) local: u32,
) {
    let tile = wg.x + wg.y * 65535u;
    if tile >= tile_count() {
        return;
    }
    if local == 0u {
        segment = vec2<u32>(tile_offsets[tile], tile_offsets[tile + 1u] - tile_offsets[tile]);
    }
    let seg = workgroupUniformLoad(&segment);
    let start = seg.x;
    let len = seg.y;
    let off = slice_offset();
    let width = slice_width();
    let u = (tile % params.image.z) * TILE + local % TILE;
    let v = (tile / params.image.z) * TILE + local / TILE;
    let inside = u < params.image.x && v < params.image.y;
    let px = f32(u) + 0.5;
    let py = f32(v) + 0.5;
    var acc: array<f32, FS_ARRAY>;
    var t = 1.0;
    var n = 0u;
    var done = !inside;
    // Loop iterations so far, counted as if every lane took every inner loop (uniform).
    var bound = width;
    for (var b0 = 0u; b0 < len; b0 += BATCH) {
        let count = min(BATCH, len - b0);
        if local == 0u {
            atomicStore(&done_count, 0u);
        }
        if local < count {
            let s = entries[start + b0 + local].y;
            let po = PROJ * s;
            sh_xy[local] = vec2<f32>(proj[po], proj[po + 1u]);
            sh_conic[local] = vec4<f32>(proj[po + 2u], proj[po + 3u], proj[po + 4u], proj[po + 5u]);
            for (var f = 0u; f < width; f++) {
                sh_feat[local * FS + f] = feats[F * s + off + f];
            }
        }
        bound += 1u + width + count * (width + 1u);
        workgroupBarrier();
        if !done {
            for (var jj = 0u; jj < count; jj++) {
                let dx = sh_xy[jj].x - px;
                let dy = sh_xy[jj].y - py;
                let q = sh_conic[jj];
                let sigma = splat_sigma(dx, dy, q.x, q.y, q.z);
                let alpha = min(q.w * exp_nonpositive(-sigma), MAX_ALPHA);
                if sigma < 0.0 || alpha < ALPHA_THRESHOLD {
                    continue;
                }
                let next = t * (1.0 - alpha);
                if next <= TRANSMITTANCE_THRESHOLD {
                    done = true;
                    break;
                }
                let w = alpha * t;
                for (var f = 0u; f < width; f++) {
                    acc[f] += w * sh_feat[jj * FS + f];
                }
                t = next;
                n = b0 + jj + 1u;
            }
        }
        if done {
            atomicAdd(&done_count, 1u);
        }
        workgroupBarrier();
        if local == 0u {
            all_done = atomicLoad(&done_count);
        }
        if workgroupUniformLoad(&all_done) == 256u {
            break;
        }
    }
    if local == 0u && bound > LOOP_BUDGET {
        atomicMax(&status[0], 1u);
    }
    if inside {
        let o = v * params.image.x + u;
        for (var f = 0u; f < width; f++) {
            out_feats[F * o + off + f] = acc[f];
        }
        pixel_state[o] = vec2<u32>(bitcast<u32>(t), n);
    }
}
