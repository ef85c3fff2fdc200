// Exclusive prefix sum of the per-tile splat counts into tile offsets (T + 1 entries, the last
// the total), by one workgroup: each invocation sums a contiguous chunk, the chunk sums are
// scanned in workgroup memory, then each chunk is written out.

@group(0) @binding(1) var<storage, read> tile_counts: array<u32>;
@group(0) @binding(2) var<storage, read_write> tile_offsets: array<u32>;

var<workgroup> chunk_sums: array<u32, 256>;

@compute @workgroup_size(256)
fn scan(@builtin(local_invocation_index) local: u32) {
    let t_count = tile_count();
    let per = (t_count + 255u) / 256u;
    let start = min(local * per, t_count);
    let end = min(start + per, t_count);
    var sum = 0u;
    for (var t = start; t < end; t++) {
        sum += tile_counts[t];
    }
    chunk_sums[local] = sum;
    workgroupBarrier();
    if local == 0u {
        var running = 0u;
        for (var k = 0u; k < 256u; k++) {
            let s = chunk_sums[k];
            chunk_sums[k] = running;
            running += s;
        }
        tile_offsets[t_count] = running;
    }
    workgroupBarrier();
    var running = chunk_sums[local];
    for (var t = start; t < end; t++) {
        tile_offsets[t] = running;
        running += tile_counts[t];
    }
}
