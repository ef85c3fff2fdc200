// Backward of the compositing of a sparse pixel list (full images use `backward_tile`): one
// invocation per listed pixel walks its splats back to front from
// its last contributor and adds its share of every splat's gradient row
// `[d x, d y, d conic a, b, c, d opacity, d features F]` to that Gaussian's row. Mirrors
// `splat::raster::backward_job`. The adds are float atomics (`add_global`: native where the
// adapter has them, else compare-and-swap loops on the bit patterns); their order depends on
// scheduling, so sums agree with the CPU's to float rounding, not bit for bit. One dispatch
// handles one slice of the packed features (common.wgsl): its feature entries, and its share
// of the geometry entries (the alpha gradient is linear in the per-feature terms; d loss / d
// alpha of the pixel is packed with the first slice only).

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

// The (u, v) of each listed pixel.
@group(0) @binding(8) var<storage, read> pixels: array<vec2<u32>>;
// [0]: raised when an invocation's loop bound passed LOOP_BUDGET (common.wgsl).
@group(0) @binding(9) var<storage, read_write> status: array<atomic<u32>>;

ADD_GLOBAL

@compute @workgroup_size(256)
fn backward_pixels(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) local: u32,
) {
    // Output index: the position in the pixel list.
    let o = (wg.x + wg.y * 65535u) * 256u + local;
    if o >= pixel_count() {
        return;
    }
    let pix = pixels[o];
    let px = f32(pix.x) + 0.5;
    let py = f32(pix.y) + 0.5;
    let tile = tile_of(pix.x, pix.y);
    let start = tile_offsets[tile];
    let state = pixel_state[o];
    let t_final = bitcast<f32>(state.x);
    let n = state.y;
    let off = slice_offset();
    let width = slice_width();
    // This pixel's gradient row in grad_out.
    let go = (2u * width + 1u) * o;
    let g_alpha_out = grad_out[go + width];
    let row = GEOM + F;
    if n * (width + GEOM + 1u) + GEOM > LOOP_BUDGET {
        atomicMax(&status[0], 1u);
    }
    var t = t_final;
    for (var j = n; j > 0u; j--) {
        let s = entries[start + j - 1u].y;
        let po = PROJ * s;
        let dx = proj[po] - px;
        let dy = proj[po + 1u] - py;
        let a = proj[po + 2u];
        let b = proj[po + 3u];
        let c = proj[po + 4u];
        let op = proj[po + 5u];
        let sigma = splat_sigma(dx, dy, a, b, c);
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
        let ro = row * s;
        for (var f = 0u; f < width; f++) {
            let v = feats[fo + f];
            let gf = grad_out[go + f];
            let bf = grad_out[go + width + 1u + f];
            ga += gf * (v * t_i - bf * inv);
            add_global(ro + GEOM + off + f, w * gf);
            grad_out[go + width + 1u + f] = bf + w * v;
        }
        if raw <= MAX_ALPHA {
            let geom = splat_geom_grad(dx, dy, a, b, c, raw, e, ga);
            for (var k = 0u; k < GEOM; k++) {
                add_global(ro + k, geom[k]);
            }
        }
        t = t_i;
    }
}
