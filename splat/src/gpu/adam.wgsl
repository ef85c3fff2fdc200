// One Adam step of one parameter group of a device-resident field (`splat::gpu::DeviceTraining`),
// the arithmetic of `splat::optim::Adam::step`: the gradient is added to the group's
// accumulator; on an update step the moments take the accumulated gradient, the value moves by
// `lr m_hat / (sqrt(v_hat) + eps)` and the accumulator is cleared.

struct AdamParams {
    // First element of the group in the packed field (and gradient), its length, 1 on an update
    // step (0: accumulate only), unused.
    range: vec4<u32>,
    // beta1, beta2, eps, learning rate.
    coeffs: vec4<f32>,
    // 1 - beta1^t, 1 - beta2^t (bias corrections of the group's t-th update), unused, unused.
    bias: vec4<f32>,
}

@group(0) @binding(0) var<uniform> p: AdamParams;
@group(0) @binding(1) var<storage, read_write> values: array<f32>;
@group(0) @binding(2) var<storage, read> grad: array<f32>;
@group(0) @binding(3) var<storage, read_write> m: array<f32>;
@group(0) @binding(4) var<storage, read_write> v: array<f32>;
@group(0) @binding(5) var<storage, read_write> acc: array<f32>;

@compute @workgroup_size(256)
fn adam(@builtin(global_invocation_id) gid: vec3<u32>) {
    // Dispatches past 65,535 workgroups fold into y (`GpuContext::dispatch_pipeline`).
    let i = gid.x + gid.y * 65535u * 256u;
    if i >= p.range.y {
        return;
    }
    let k = p.range.x + i;
    let a = acc[k] + grad[k];
    if p.range.z == 0u {
        acc[k] = a;
        return;
    }
    let b1 = p.coeffs.x;
    let b2 = p.coeffs.y;
    let mk = b1 * m[k] + (1.0 - b1) * a;
    let vk = b2 * v[k] + (1.0 - b2) * a * a;
    m[k] = mk;
    v[k] = vk;
    let m_hat = mk / p.bias.x;
    let v_hat = vk / p.bias.y;
    values[k] = values[k] - p.coeffs.w * m_hat / (sqrt(v_hat) + p.coeffs.z);
    acc[k] = 0.0;
}
