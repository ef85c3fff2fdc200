// Float adds of the backward kernels without native float atomics: compare-and-swap loops on
// the bit patterns of `rows` and `acc` (`array<atomic<u32>>`); `backward_tile` stages a chunk
// of rows in workgroup memory and flushes each entry once per tile (`STAGED`). The host puts
// the part above `@shared` into every backward kernel, the rest into `backward_tile`.

fn add_global(index: u32, value: f32) {
    if value == 0.0 {
        return;
    }
    var old = atomicLoad(&rows[index]);
    loop {
        let sum = bitcast<u32>(bitcast<f32>(old) + value);
        let swap = atomicCompareExchangeWeak(&rows[index], old, sum);
        if swap.exchanged {
            break;
        }
        old = swap.old_value;
    }
}

// @shared

const STAGED: bool = true;

// Adds `value` to entry `k` of the staged chunk (`global`: the entry of `rows` it is flushed
// to, once per tile).
fn add_tile(k: u32, global: u32, value: f32) {
    add_shared(k, value);
}

fn add_shared(index: u32, value: f32) {
    if value == 0.0 {
        return;
    }
    var old = atomicLoad(&acc[index]);
    loop {
        let sum = bitcast<u32>(bitcast<f32>(old) + value);
        let swap = atomicCompareExchangeWeak(&acc[index], old, sum);
        if swap.exchanged {
            break;
        }
        old = swap.old_value;
    }
}

fn clear_shared(index: u32) {
    atomicStore(&acc[index], 0u);
}

fn load_shared(index: u32) -> f32 {
    return bitcast<f32>(atomicLoad(&acc[index]));
}
