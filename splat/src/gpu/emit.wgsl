// Writes every (tile, splat) pair into its tile's segment as (depth bits, Gaussian index): one
// invocation per Gaussian. The order inside a segment depends on scheduling; the per-tile sort
// that follows makes it that of the CPU (camera depth, then index).

@group(0) @binding(1) var<storage, read> proj: array<f32>;
@group(0) @binding(2) var<storage, read> rects: array<vec4<u32>>;
@group(0) @binding(3) var<storage, read> needed: array<u32>;
@group(0) @binding(4) var<storage, read> tile_offsets: array<u32>;
@group(0) @binding(5) var<storage, read_write> cursors: array<atomic<u32>>;
@group(0) @binding(6) var<storage, read_write> entries: array<vec2<u32>>;

@compute @workgroup_size(256)
fn emit(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= gaussian_count() {
        return;
    }
    let rect = rects[i];
    // Depth is positive (>= near), so its bit pattern orders like the value.
    let key = bitcast<u32>(proj[PROJ * i + 6u]);
    for (var ty = rect.y; ty < rect.w; ty++) {
        for (var tx = rect.x; tx < rect.z; tx++) {
            let tile = ty * params.image.z + tx;
            if needed[tile] != 0u {
                let slot = tile_offsets[tile] + atomicAdd(&cursors[tile], 1u);
                entries[slot] = vec2<u32>(key, i);
            }
        }
    }
}
