// Float adds of the backward kernels with native f32 atomics (wgpu `SHADER_FLOAT32_ATOMIC`,
// Vulkan `VK_EXT_shader_atomic_float`; storage buffers only: naga has no float atomics in
// workgroup memory): `rows` is `array<atomic<f32>>`, and `backward_tile` adds straight to it
// instead of staging a chunk of rows in workgroup memory (`STAGED`). The host puts the part
// above `@shared` into every backward kernel, the rest into `backward_tile`.

fn add_global(index: u32, value: f32) {
    if value != 0.0 {
        atomicAdd(&rows[index], value);
    }
}

// @shared

const STAGED: bool = false;

// Adds `value` to entry `global` of `rows` (`k`: its place in the staged chunk, unused here).
fn add_tile(k: u32, global: u32, value: f32) {
    add_global(global, value);
}

// The staged chunk's clear and read (not called when `STAGED` is false).
fn clear_shared(index: u32) {
    atomicStore(&acc[index], 0u);
}

fn load_shared(index: u32) -> f32 {
    return bitcast<f32>(atomicLoad(&acc[index]));
}
