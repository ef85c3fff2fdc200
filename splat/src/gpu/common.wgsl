// Shared by every kernel of the wgpu backend: the per-render constants and the math the CPU
// rasterizer (`splat::project`, `splat::raster`) uses, with the same conventions.
//
// Prepended to each kernel's source; `FEATURE_DIM` is replaced by the packed feature length F
// of the render (`[rgb 3 | depth 1 | normal 3 | latent D]`, absent channels take no room) and
// `SLICE_MAX` by the widest slice of it one compositing pass handles (`FS`).

const F: u32 = FEATURE_DIMu;
// The compositing kernels handle the packed features in slices, one dispatch each: the values
// `[slice_offset(), slice_offset() + slice_width())` with `slice_width() <= FS`. Feature,
// output and gradient-row buffers keep the full stride F.
const FS: u32 = SLICE_MAXu;
// Array length for per-pixel feature registers (at least 1: WGSL has no zero-length arrays).
const FS_ARRAY: u32 = SLICE_ARRAYu;
const NONE: u32 = 0xffffffffu;
const TILE: u32 = 16u;
const ALPHA_THRESHOLD: f32 = 0.003921569; // 1 / 255
const MAX_ALPHA: f32 = 0.99;
const TRANSMITTANCE_THRESHOLD: f32 = 1e-4;
// Floats per Gaussian in the projected buffer: x, y, conic a, b, c, opacity, depth, radius x,
// radius y, used (1 when binned into a requested tile).
const PROJ: u32 = 10u;
// Per-splat gradient row: d x, d y, d conic a, b, c, d opacity, then d features (F).
const GEOM: u32 = 6u;

struct Params {
    // Rows of the camera-from-world rotation (xyz).
    rot0: vec4<f32>,
    rot1: vec4<f32>,
    rot2: vec4<f32>,
    // Camera-from-world translation (xyz), near plane (m) in w.
    trans: vec4<f32>,
    // fx, fy, cx, cy (px).
    intr: vec4<f32>,
    // Jacobian clamps: lim_x_pos, lim_x_neg, lim_y_pos, lim_y_neg.
    lim: vec4<f32>,
    // Camera centre in the world (xyz), blur (px^2) in w.
    centre: vec4<f32>,
    // width, height, tiles_x, tiles_y.
    image: vec4<u32>,
    // Gaussian count N, SH degree, latent dimension D, pixel count P.
    sizes: vec4<u32>,
    // Offsets of rgb, depth, normal, latent in the packed features (NONE when absent).
    offsets: vec4<u32>,
    // SH coefficients per colour K, the slice's first packed value, tile count, the slice's
    // width (compositing kernels only).
    misc: vec4<u32>,
}

@group(0) @binding(0) var<uniform> params: Params;

fn gaussian_count() -> u32 { return params.sizes.x; }
fn sh_degree() -> u32 { return params.sizes.y; }
fn latent_dim() -> u32 { return params.sizes.z; }
fn pixel_count() -> u32 { return params.sizes.w; }
fn sh_coeffs() -> u32 { return params.misc.x; }
fn tile_count() -> u32 { return params.misc.z; }
fn slice_offset() -> u32 { return params.misc.y; }
fn slice_width() -> u32 { return params.misc.w; }

// Software rasterizers may bound the loop iterations of one invocation: Mesa's llvmpipe ends
// every loop of a shader once 65,535 iterations (of all its loops together, per SIMD vector of
// invocations) have run, silently. The compositing kernels count an upper bound of theirs (as
// if every lane of a vector took every inner loop) and raise `status[0]` past LOOP_BUDGET; the
// host then renders on the CPU instead, on a software adapter (hardware has no such bound).
const LOOP_BUDGET: u32 = LOOP_BUDGETu;

// Offsets of the field arrays in the packed field buffer:
// means 3N | log_scales 3N | rotations 4N | opacity logits N | sh 3KN | latents DN.
fn off_means() -> u32 { return 0u; }
fn off_log_scales() -> u32 { return 3u * gaussian_count(); }
fn off_rotations() -> u32 { return 6u * gaussian_count(); }
fn off_opacity() -> u32 { return 10u * gaussian_count(); }
fn off_sh() -> u32 { return 11u * gaussian_count(); }
fn off_latents() -> u32 { return (11u + 3u * sh_coeffs()) * gaussian_count(); }

fn is_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

fn is_finite3(v: vec3<f32>) -> bool {
    return is_finite(v.x) && is_finite(v.y) && is_finite(v.z);
}

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

// e^x for x <= 0: `fastmath::exp_nonpositive`'s Cephes-style polynomial (x = n ln 2 + r,
// degree 6 for e^r, 2^n through the exponent bits), so that alphas near the 1/255 skip and the
// transmittance stop fall on the same side as on the CPU far more often than with the GPU's own
// `exp` (whose accuracy WGSL leaves to the implementation).
fn exp_nonpositive(x_in: f32) -> f32 {
    let x = clamp(x_in, -87.0, 0.0);
    // Round half to even, like the CPU's 1.5 * 2^23 trick.
    let n = round(x * 1.442695);
    let r = x - n * 0.6933594 - n * -2.1219444e-4;
    var p = 1.9875691e-4;
    p = p * r + 1.3981999e-3;
    p = p * r + 8.333452e-3;
    p = p * r + 4.1665796e-2;
    p = p * r + 1.6666665e-1;
    p = p * r + 0.5;
    let e = p * r * r + r + 1.0;
    return e * bitcast<f32>(u32(i32(n) + 127) << 23u);
}

fn cam_rot() -> mat3x3<f32> {
    // Columns of the matrix whose rows are rot0..rot2.
    return transpose(mat3x3<f32>(params.rot0.xyz, params.rot1.xyz, params.rot2.xyz));
}

// Rotation matrix of a unit quaternion (w, x, y, z); columns are the local axes in the world.
fn rotation_matrix(q: vec4<f32>) -> mat3x3<f32> {
    let w = q.x;
    let x = q.y;
    let y = q.z;
    let z = q.w;
    return mat3x3<f32>(
        vec3<f32>(1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)),
        vec3<f32>(2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x)),
        vec3<f32>(2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)),
    );
}

// Index of the shortest scale axis (lowest on ties).
fn shortest_axis(s: vec3<f32>) -> u32 {
    if s.x <= s.y && s.x <= s.z {
        return 0u;
    }
    if s.y <= s.z {
        return 1u;
    }
    return 2u;
}

const SH_C0: f32 = 0.2820948;
const SH_C1: f32 = 0.4886025;
const SH_C2_0: f32 = 1.0925484;
const SH_C2_1: f32 = -1.0925484;
const SH_C2_2: f32 = 0.31539157;
const SH_C2_3: f32 = -1.0925484;
const SH_C2_4: f32 = 0.5462742;
const SH_C3_0: f32 = -0.5900436;
const SH_C3_1: f32 = 2.8906114;
const SH_C3_2: f32 = -0.4570458;
const SH_C3_3: f32 = 0.37317633;
const SH_C3_4: f32 = -0.4570458;
const SH_C3_5: f32 = 1.4453057;
const SH_C3_6: f32 = -0.5900436;

// The first (degree + 1)^2 real SH basis functions at unit direction d (3DGS convention).
fn sh_basis(degree: u32, d: vec3<f32>) -> array<f32, 16> {
    var out: array<f32, 16>;
    let x = d.x;
    let y = d.y;
    let z = d.z;
    out[0] = SH_C0;
    if degree == 0u {
        return out;
    }
    out[1] = -SH_C1 * y;
    out[2] = SH_C1 * z;
    out[3] = -SH_C1 * x;
    if degree == 1u {
        return out;
    }
    let xx = x * x;
    let yy = y * y;
    let zz = z * z;
    out[4] = SH_C2_0 * x * y;
    out[5] = SH_C2_1 * y * z;
    out[6] = SH_C2_2 * (2.0 * zz - xx - yy);
    out[7] = SH_C2_3 * x * z;
    out[8] = SH_C2_4 * (xx - yy);
    if degree == 2u {
        return out;
    }
    out[9] = SH_C3_0 * y * (3.0 * xx - yy);
    out[10] = SH_C3_1 * x * y * z;
    out[11] = SH_C3_2 * y * (4.0 * zz - xx - yy);
    out[12] = SH_C3_3 * z * (2.0 * zz - 3.0 * xx - 3.0 * yy);
    out[13] = SH_C3_4 * x * (4.0 * zz - xx - yy);
    out[14] = SH_C3_5 * z * (xx - yy);
    out[15] = SH_C3_6 * x * (xx - 3.0 * yy);
    return out;
}

// Gradients of the basis polynomials with respect to (x, y, z) at d.
fn sh_basis_grad(degree: u32, d: vec3<f32>) -> array<vec3<f32>, 16> {
    var out: array<vec3<f32>, 16>;
    let x = d.x;
    let y = d.y;
    let z = d.z;
    if degree == 0u {
        return out;
    }
    out[1] = vec3<f32>(0.0, -SH_C1, 0.0);
    out[2] = vec3<f32>(0.0, 0.0, SH_C1);
    out[3] = vec3<f32>(-SH_C1, 0.0, 0.0);
    if degree == 1u {
        return out;
    }
    let xx = x * x;
    let yy = y * y;
    let zz = z * z;
    out[4] = SH_C2_0 * vec3<f32>(y, x, 0.0);
    out[5] = SH_C2_1 * vec3<f32>(0.0, z, y);
    out[6] = SH_C2_2 * vec3<f32>(-2.0 * x, -2.0 * y, 4.0 * z);
    out[7] = SH_C2_3 * vec3<f32>(z, 0.0, x);
    out[8] = SH_C2_4 * vec3<f32>(2.0 * x, -2.0 * y, 0.0);
    if degree == 2u {
        return out;
    }
    out[9] = SH_C3_0 * vec3<f32>(6.0 * x * y, 3.0 * xx - 3.0 * yy, 0.0);
    out[10] = SH_C3_1 * vec3<f32>(y * z, x * z, x * y);
    out[11] = SH_C3_2 * vec3<f32>(-2.0 * x * y, 4.0 * zz - xx - 3.0 * yy, 8.0 * y * z);
    out[12] = SH_C3_3 * vec3<f32>(-6.0 * x * z, -6.0 * y * z, 6.0 * zz - 3.0 * xx - 3.0 * yy);
    out[13] = SH_C3_4 * vec3<f32>(4.0 * zz - 3.0 * xx - yy, -2.0 * x * y, 8.0 * x * z);
    out[14] = SH_C3_5 * vec3<f32>(2.0 * x * z, -2.0 * y * z, xx - yy);
    out[15] = SH_C3_6 * vec3<f32>(3.0 * xx - 3.0 * yy, -6.0 * x * y, 0.0);
    return out;
}

// The exponent of a splat at a pixel centre, `dx` = splat centre - pixel centre:
// 0.5 (a dx^2 + c dy^2) + b dx dy.
fn splat_sigma(dx: f32, dy: f32, a: f32, b: f32, c: f32) -> f32 {
    return 0.5 * a * dx * dx + 0.5 * c * dy * dy + b * dx * dy;
}

// A splat's share at one pixel of d loss / d (x, y, conic a, b, c, opacity), given
// d loss / d alpha (`ga`), the unclamped alpha `raw` = o e and the Gaussian factor `e`; the
// caller skips it where alpha is clamped at 0.99 (zero gradient there).
fn splat_geom_grad(dx: f32, dy: f32, a: f32, b: f32, c: f32, raw: f32, e: f32, ga: f32)
    -> array<f32, 6> {
    let g_sigma = -raw * ga;
    return array<f32, 6>(
        g_sigma * (a * dx + b * dy),
        g_sigma * (c * dy + b * dx),
        g_sigma * 0.5 * dx * dx,
        g_sigma * dx * dy,
        g_sigma * 0.5 * dy * dy,
        e * ga,
    );
}

fn tile_of(u: u32, v: u32) -> u32 {
    return (v / TILE) * params.image.z + u / TILE;
}
