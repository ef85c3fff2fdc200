// Sorts each tile's segment of (depth bits, Gaussian index) pairs front to back: one workgroup
// per tile, a bitonic network in the form whose every comparator puts the smaller key at the
// lower index, so a segment of any length sorts as if padded with +infinity keys (a comparator
// whose partner lies past the end is skipped). Keys are unique (the index breaks depth ties),
// so the order is that of the CPU's sort.

@group(0) @binding(1) var<storage, read> tile_offsets: array<u32>;
@group(0) @binding(2) var<storage, read_write> entries: array<vec2<u32>>;

var<workgroup> segment: vec2<u32>;

fn less(a: vec2<u32>, b: vec2<u32>) -> bool {
    return a.x < b.x || (a.x == b.x && a.y < b.y);
}

@compute @workgroup_size(256)
fn sort_tiles(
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
    // Uniform across the workgroup, so the barriers below sit in uniform control flow.
    let seg = workgroupUniformLoad(&segment);
    let base = seg.x;
    let len = seg.y;
    if len < 2u {
        return;
    }
    var size = 1u;
    while size < len {
        size *= 2u;
    }
    // Merge blocks of k: first the flip stage, then half-cleaners of decreasing span.
    for (var k = 2u; k <= size; k *= 2u) {
        for (var j = k / 2u; j > 0u; j /= 2u) {
            for (var p = local; p < size / 2u; p += 256u) {
                // The p-th comparator of this stage: lower element lo, partner hi.
                let lo = (p / j) * 2u * j + p % j;
                var hi = lo + j;
                if j == k / 2u {
                    // Flip: pair lo with its mirror inside the block of k.
                    hi = (lo / k) * k + (k - 1u - lo % k);
                }
                if hi < len {
                    let a = entries[base + lo];
                    let b = entries[base + hi];
                    if less(b, a) {
                        entries[base + lo] = b;
                        entries[base + hi] = a;
                    }
                }
            }
            storageBarrier();
            workgroupBarrier();
        }
    }
}
