// Backward of the compositing for full images: one workgroup per 16 x 16 tile, one invocation
// per pixel, the same per-pixel arithmetic as `backward_pixels` (and `splat::raster::
// backward_job`). With compare-and-swap adds (`STAGED`), the tile's splat list is walked back
// to front in chunks whose gradient rows fit in workgroup memory: each pixel adds its shares
// to the chunk's rows there, then the chunk's non-zero sums go to the per-Gaussian rows in
// global memory, one atomic add per (splat, component) per tile instead of one per pixel.
// With native float atomics, every share goes straight to the global rows (one chunk). One dispatch handles one slice of the
// packed features, as `backward_pixels` does.

@group(0) @binding(1) var<storage, read> proj: array<f32>;
@group(0) @binding(2) var<storage, read> feats: array<f32>;
@group(0) @binding(3) var<storage, read> tile_offsets: array<u32>;
@group(0) @binding(4) var<storage, read> entries: array<vec2<u32>>;
// [P, 2W + 1] for the slice's width W: d loss / d its packed features, d loss / d alpha, then
// W floats of scratch for the features composited behind the current splat (kept here, not in
// per-invocation arrays, which some drivers cannot hold for CLIP-width latents).
@group(0) @binding(5) var<storage, read_write> grad_out: array<f32>;
@group(0) @binding(6) var<storage, read> pixel_state: array<vec2<u32>>;
// [N, GEOM + F] per-Gaussian gradient rows (f32, or f32 bit patterns under compare-and-swap).
@group(0) @binding(7) var<storage, read_write> rows: array<atomic<ATOMIC_SCALAR>>;
// [0]: raised when an invocation's loop bound passed LOOP_BUDGET (common.wgsl).
@group(0) @binding(8) var<storage, read_write> status: array<atomic<u32>>;

// With `segment`, just under 16 KiB of workgroup memory (WebGPU's guaranteed minimum).
const ACC: u32 = 4080u;
var<workgroup> acc: array<atomic<u32>, ACC>;
var<workgroup> segment: vec2<u32>;

ADD_GLOBAL
ADD_SHARED

@compute @workgroup_size(256)
fn backward_tile(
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

    let u = (tile % params.image.z) * TILE + local % TILE;
    let v = (tile / params.image.z) * TILE + local / TILE;
    let inside = u < params.image.x && v < params.image.y;
    let o = v * params.image.x + u;
    let px = f32(u) + 0.5;
    let py = f32(v) + 0.5;
    let off = slice_offset();
    let width = slice_width();
    // This pixel's gradient row in grad_out.
    let go = (2u * width + 1u) * o;
    var t_final = 1.0;
    var n = 0u;
    var g_alpha_out = 0.0;
    if inside {
        let state = pixel_state[o];
        t_final = bitcast<f32>(state.x);
        n = state.y;
        g_alpha_out = grad_out[go + width];
    }
    // A row of the chunk in workgroup memory (the slice's entries), and of `rows`.
    let crow = GEOM + width;
    let row = GEOM + F;
    let per_chunk = select(max(len, 1u), max(ACC / crow, 1u), STAGED);
    let chunks = (len + per_chunk - 1u) / per_chunk;
    // Per chunk, the clear and flush loops; per splat walked, its inner loops.
    let sweeps = select(0u, (min(per_chunk, len) * crow + 255u) / 256u, STAGED);
    if chunks * (2u * sweeps + 1u) + n * (width + GEOM + 1u) > LOOP_BUDGET {
        atomicMax(&status[0], 1u);
    }
    var t = t_final;
    // This pixel's next splat (exclusive), walking down from its contributor count.
    var j = n;
    for (var c = chunks; c > 0u; c--) {
        let lo = (c - 1u) * per_chunk;
        let hi = min(lo + per_chunk, len);
        let size = (hi - lo) * crow;
        if STAGED {
            for (var k = local; k < size; k += 256u) {
                clear_shared(k);
            }
        }
        workgroupBarrier();
        while j > lo {
            j -= 1u;
            let s = entries[start + j].y;
            let po = PROJ * s;
            let dx = proj[po] - px;
            let dy = proj[po + 1u] - py;
            let a = proj[po + 2u];
            let b = proj[po + 3u];
            let cc = proj[po + 4u];
            let op = proj[po + 5u];
            let sigma = splat_sigma(dx, dy, a, b, cc);
            let e = exp_nonpositive(-sigma);
            let raw = op * e;
            let alpha = min(raw, MAX_ALPHA);
            if sigma < 0.0 || alpha < ALPHA_THRESHOLD {
                continue;
            }
            let inv = 1.0 / (1.0 - alpha);
            let t_i = t * inv;
            let w = alpha * t_i;
            var ga = g_alpha_out * t_final * inv;
            let fo = F * s + off;
            let ro = crow * (j - lo);
            let go_row = row * s;
            for (var f = 0u; f < width; f++) {
                let value = feats[fo + f];
                let gf = grad_out[go + f];
                let bf = grad_out[go + width + 1u + f];
                ga += gf * (value * t_i - bf * inv);
                add_tile(ro + GEOM + f, go_row + GEOM + off + f, w * gf);
                grad_out[go + width + 1u + f] = bf + w * value;
            }
            if raw <= MAX_ALPHA {
                let geom = splat_geom_grad(dx, dy, a, b, cc, raw, e, ga);
                for (var k = 0u; k < GEOM; k++) {
                    add_tile(ro + k, go_row + k, geom[k]);
                }
            }
            t = t_i;
        }
        workgroupBarrier();
        for (var k = local; STAGED && k < size; k += 256u) {
            let sum = load_shared(k);
            if sum != 0.0 {
                let s = entries[start + lo + k / crow].y;
                let entry = k % crow;
                // The geometry entries, then the slice's feature entries.
                let at = select(GEOM + off + (entry - GEOM), entry, entry < GEOM);
                add_global(row * s + at, sum);
            }
        }
        workgroupBarrier();
    }
}
