//! Parity of the wgpu backend with the CPU rasterizer (cargo feature `wgpu`, issue 22).
//!
//! Each test opens the adapter `GGBENCH_WGPU_ADAPTER` names, else a hardware one, else Mesa's
//! software Vulkan (`llvmpipe`, Debian `mesa-vulkan-drivers`); with none, it says so and
//! passes without checking (the CPU-only build does not compile this file at all).
//!
//! # Tolerances
//!
//! - Forward: per channel, `max |gpu - cpu| <= 1e-4 max |cpu|` over every pixel but the
//!   *flips*: rendering is discontinuous where a splat's alpha crosses the 1/255 skip or a
//!   pixel's transmittance the 1e-4 stop, and a rounding difference can put the two backends
//!   on either side. A flip changes a pixel by one splat's share (below 1/255 of the pixel's
//!   transmittance, or the transmittance left at the stop), so flips must stay below 1e-2
//!   relative and number at most 1 pixel in 1,000 (and at least 1 allowed).
//! - Backward: per parameter group, `max |gpu - cpu| <= 1e-3 max |cpu|` over every component.
//! - Training: 40 Adam steps of an L1 colour + depth fit from the same start reach the same
//!   loss to 1 %.
//!
//! The GPU differs from the CPU by rounding only (GPU `exp`, `log` and division are not
//! correctly rounded, multiply-adds may be fused, gradient sums are atomics in scheduling
//! order). The largest differences found are printed (`--nocapture`).
#![cfg(feature = "wgpu")]

mod common;

use splat::gpu::WgpuRasterizer;
use splat::optim::{Adam, AdamConfig};
use splat::{
    Camera, Channel, ChannelSet, CpuRasterizer, FieldGrad, GaussianField, Param, Rasterizer,
    RenderOutput,
};

fn open() -> Option<WgpuRasterizer> {
    common::open_gpu(None)
}

/// `max |a - b| / max |b|` (0 for two empty or all-zero arrays).
fn relative(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    let diff = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    let scale = b.iter().map(|y| y.abs()).fold(0.0f32, f32::max);
    if scale == 0.0 { diff } else { diff / scale }
}

/// Per channel: the largest relative difference over the pixels that are not flips, and the
/// number of flips (pixels past 1e-4 relative), each flip checked against 1e-2.
fn forward_worst(gpu: &RenderOutput, cpu: &RenderOutput) -> Vec<(&'static str, f32)> {
    let p = cpu.pixel_count;
    let allowed = (p / 1000).max(1);
    let mut out = Vec::new();
    for (name, a, b) in [
        ("rgb", &gpu.rgb, &cpu.rgb),
        ("depth", &gpu.depth, &cpu.depth),
        ("normal", &gpu.normal, &cpu.normal),
        ("latent", &gpu.latent, &cpu.latent),
        ("alpha", &gpu.alpha, &cpu.alpha),
    ] {
        assert_eq!(a.len(), b.len(), "{name}: lengths differ");
        if b.is_empty() {
            continue;
        }
        let per = b.len() / p;
        let scale = b
            .iter()
            .map(|y| y.abs())
            .fold(0.0f32, f32::max)
            .max(f32::MIN_POSITIVE);
        let mut worst = 0.0f32;
        let mut flips = 0;
        for px in 0..p {
            let d = (px * per..(px + 1) * per)
                .map(|k| (a[k] - b[k]).abs() / scale)
                .fold(0.0f32, f32::max);
            if d > 1e-4 {
                flips += 1;
                assert!(d <= 1e-2, "{name}: pixel {px} differs by {d:.3e} relative");
            } else {
                worst = worst.max(d);
            }
        }
        if flips > 0 {
            println!("{name}: {flips} threshold flip(s) among {p} pixels");
        }
        assert!(
            flips <= allowed,
            "{name}: {flips} pixels past 1e-4 (at most {allowed})"
        );
        out.push((name, worst));
    }
    out
}

fn grad_worst(gpu: &FieldGrad, cpu: &FieldGrad) -> Vec<(&'static str, f32)> {
    let mut out: Vec<(&'static str, f32)> = Param::ALL
        .into_iter()
        .map(|p| (p.grad_name(), relative(gpu.param(p), cpu.param(p))))
        .collect();
    out.push(("mean2d_norm", relative(&gpu.mean2d_norm, &cpu.mean2d_norm)));
    out.push(("radius_px", relative(&gpu.radius_px, &cpu.radius_px)));
    out
}

fn check(what: &str, worst: &[(&str, f32)], tolerance: f32) {
    for (name, w) in worst {
        println!("{what}: {name} largest relative difference {w:.2e}");
        assert!(
            *w <= tolerance,
            "{what}: {name} differs by {w:.3e} relative (tolerance {tolerance:.0e})"
        );
    }
}

/// A field dense enough that pixels saturate (early stops) and tiles hold hundreds of splats.
fn dense_field(cam: &Camera) -> GaussianField {
    let mut f = common::random_field(11, 1500, 3, 16, cam);
    for l in f.opacity_logits.iter_mut().skip(6) {
        *l += 2.0;
    }
    f
}

fn gradient_for(out: &RenderOutput, seed: u64) -> RenderOutput {
    let w = common::weights(seed, out.pixel_count * (8 + out.latent_dim));
    let mut g = out.clone();
    for (k, v) in g.rgb.iter_mut().enumerate() {
        *v = w[k];
    }
    for (k, v) in g.depth.iter_mut().enumerate() {
        *v = w[k + 1];
    }
    for (k, v) in g.normal.iter_mut().enumerate() {
        *v = w[k + 2];
    }
    for (k, v) in g.latent.iter_mut().enumerate() {
        *v = w[k + 3];
    }
    for (k, v) in g.alpha.iter_mut().enumerate() {
        *v = w[k + 4];
    }
    g
}

fn compare(gpu: &WgpuRasterizer, what: &str, field: &GaussianField, cam: &Camera, sparse: bool) {
    let cpu = CpuRasterizer::default();
    for channels in [
        ChannelSet::ALL,
        ChannelSet::NONE.with(Channel::Rgb),
        ChannelSet::NONE.with(Channel::Latent),
        ChannelSet::NONE,
    ] {
        let label = format!("{what} {channels:?}{}", if sparse { " sparse" } else { "" });
        let (gpu_out, gpu_state, cpu_out, cpu_state) = if sparse {
            let pixels = common::random_pixels(5, 700, cam);
            let (g, gs) = gpu
                .forward_sparse(field, cam, channels, &pixels)
                .expect("gpu");
            let (c, cs) = cpu
                .forward_sparse(field, cam, channels, &pixels)
                .expect("cpu");
            (g, gs, c, cs)
        } else {
            let (g, gs) = gpu.forward(field, cam, channels).expect("gpu");
            let (c, cs) = cpu.forward(field, cam, channels).expect("cpu");
            (g, gs, c, cs)
        };
        assert_eq!(
            gpu_state.intersection_count(),
            cpu_state.intersection_count(),
            "{label}: binned pairs"
        );
        println!(
            "{label}: composited on the {}",
            if gpu_state.on_device() {
                "device"
            } else {
                "CPU"
            }
        );
        check(
            &format!("{label} forward"),
            &forward_worst(&gpu_out, &cpu_out),
            1e-4,
        );
        let grad = gradient_for(&cpu_out, 3);
        let before = gpu.context().cpu_fallbacks().1;
        let g = gpu
            .backward(field, &gpu_state, &grad)
            .expect("gpu backward");
        if gpu_state.on_device() {
            assert_eq!(
                gpu.context().cpu_fallbacks().1,
                before,
                "{label}: the backward of a device render stays on the device"
            );
        }
        let c = cpu
            .backward(field, &cpu_state, &grad)
            .expect("cpu backward");
        check(&format!("{label} backward"), &grad_worst(&g, &c), 1e-3);
    }
}

#[test]
fn random_fields_render_and_differentiate_like_the_cpu() {
    let Some(gpu) = open() else { return };
    let cam = common::camera(96, 80);
    for seed in [1, 2] {
        let field = common::random_field(seed, 300, 3, 8, &cam);
        compare(&gpu, &format!("random {seed}"), &field, &cam, false);
        compare(&gpu, &format!("random {seed}"), &field, &cam, true);
    }
    for degree in [0, 1, 2] {
        let field = common::random_field(7, 200, degree, 4, &cam);
        compare(&gpu, &format!("sh degree {degree}"), &field, &cam, false);
    }
}

#[test]
fn dense_fields_that_saturate_render_like_the_cpu() {
    let Some(gpu) = open() else { return };
    let cam = common::camera(80, 64);
    let field = dense_field(&cam);
    compare(&gpu, "dense", &field, &cam, false);
    compare(&gpu, "dense", &field, &cam, true);
}

/// The channels of the test fits.
const FIT: ChannelSet = ChannelSet::NONE.with(Channel::Rgb).with(Channel::Depth);

/// The test fits' loss (L1 on colour and depth) of `out` against `target`, and d loss / d
/// render.
fn fit_loss(out: &RenderOutput, target: &RenderOutput, latent_dim: usize) -> (f32, RenderOutput) {
    let rgb = splat::loss::l1(&out.rgb, &target.rgb).expect("rgb loss");
    let depth = splat::loss::l1(&out.depth, &target.depth).expect("depth loss");
    let mut grad = RenderOutput::zeros(out.pixel_count, FIT, latent_dim);
    grad.rgb = rgb.grad;
    grad.depth = depth.grad;
    (rgb.value + depth.value, grad)
}

/// Trains a field on `rast` for `steps` steps of host Adam `adam` towards `target` (L1 on
/// colour and depth); returns the field and the last loss.
fn train<R: Rasterizer>(
    rast: &R,
    start: &GaussianField,
    adam: &AdamConfig,
    cam: &Camera,
    target: &RenderOutput,
    steps: u32,
) -> (GaussianField, f32) {
    let mut field = start.clone();
    let mut adam = Adam::new(adam.clone(), &field);
    let mut last = f32::NAN;
    for step in 0..steps {
        let (out, state) = rast.forward(&field, cam, FIT).expect("forward");
        let (loss, grad) = fit_loss(&out, target, field.latent_dim);
        last = loss;
        let g = rast.backward(&field, &state, &grad).expect("backward");
        adam.step(&mut field, &g, step).expect("adam");
    }
    (field, last)
}

#[test]
fn training_reaches_the_cpu_loss_and_the_trained_field_renders_alike() {
    let Some(gpu) = open() else { return };
    let cpu = CpuRasterizer::default();
    let cam = common::camera(64, 48);
    let target_field = common::random_field(21, 200, 1, 4, &cam);
    let (target, _) = cpu
        .forward(&target_field, &cam, ChannelSet::ALL)
        .expect("target");
    let start = common::random_field(22, 200, 1, 4, &cam);
    let adam = AdamConfig::default();
    let (cpu_field, cpu_loss) = train(&cpu, &start, &adam, &cam, &target, 40);
    let (gpu_field, gpu_loss) = train(&gpu, &start, &adam, &cam, &target, 40);
    let (start_out, _) = cpu.forward(&start, &cam, ChannelSet::ALL).expect("start");
    let start_loss = splat::loss::l1(&start_out.rgb, &target.rgb)
        .expect("l1")
        .value
        + splat::loss::l1(&start_out.depth, &target.depth)
            .expect("l1")
            .value;
    println!("training: start loss {start_loss:.5}, cpu {cpu_loss:.5}, gpu {gpu_loss:.5}");
    assert!(cpu_loss < 0.9 * start_loss, "the fit must make progress");
    let gap = (gpu_loss - cpu_loss).abs() / cpu_loss;
    println!("training: final losses differ by {:.3} %", 100.0 * gap);
    assert!(gap <= 0.01, "final losses differ by {:.3} %", 100.0 * gap);
    // The trained field (CPU-trained) renders alike on both.
    compare(&gpu, "trained", &cpu_field, &cam, false);
    drop(gpu_field);
}

#[test]
fn a_backward_with_a_mismatched_gradient_is_refused() {
    let Some(gpu) = open() else { return };
    let cam = common::camera(32, 32);
    let field = common::random_field(3, 20, 0, 0, &cam);
    let (_, state) = gpu.forward(&field, &cam, ChannelSet::ALL).expect("forward");
    let wrong = RenderOutput::zeros(10, ChannelSet::ALL, 0);
    let err = gpu.backward(&field, &state, &wrong).expect_err("refused");
    assert!(err.to_string().contains("pixels"), "{err}");
    let empty = GaussianField::new(0, 0, 0).expect("empty");
    let (out, _) = gpu
        .forward(&empty, &cam, ChannelSet::ALL)
        .expect("empty field renders");
    assert!(out.alpha.iter().all(|a| *a == 0.0));
}

#[test]
fn wide_latents_are_composited_on_the_device_in_slices() {
    // Methods without the distillation module composite CLIP-width latents: 3 + 1 + 3 + 512
    // values, four slices of at most SLICE_FEATURES, each a dispatch of its own.
    let Some(gpu) = open() else { return };
    let cam = common::camera(64, 48);
    let wide = common::random_field(9, 120, 0, 512, &cam);
    let (_, state) = gpu.forward(&wide, &cam, ChannelSet::ALL).expect("forward");
    assert!(state.on_device(), "519 values are composited on the device");
    compare(&gpu, "512-d latents", &wide, &cam, false);
    compare(&gpu, "512-d latents", &wide, &cam, true);
    // 128-d latents with every channel: the widest single slice.
    let widest = common::random_field(9, 120, 0, 128, &cam);
    compare(&gpu, "128-d latents", &widest, &cam, false);
    compare(&gpu, "128-d latents", &widest, &cam, true);
}

#[test]
fn many_pixels_adding_to_the_same_gaussians_agree_with_the_cpu() {
    // Every invocation of a workgroup adds to the same gradient rows at once: one pixel listed
    // 256 times, and a field dense enough that each pixel has hundreds of contributors. (With
    // compare-and-swap adds on llvmpipe, the retries alone used to pass its loop bound here.)
    let Some(gpu) = open() else { return };
    let cpu = CpuRasterizer::default();
    let cam = common::camera(64, 48);
    let field = common::random_field(9, 240, 0, 128, &cam);
    let channels = ChannelSet::NONE.with(Channel::Latent);
    for pixels in [
        vec![[32u32, 16u32]; 256],
        common::random_pixels(5, 700, &cam),
    ] {
        let (g, gs) = gpu
            .forward_sparse(&field, &cam, channels, &pixels)
            .expect("gpu");
        let (c, cs) = cpu
            .forward_sparse(&field, &cam, channels, &pixels)
            .expect("cpu");
        check("shared rows forward", &forward_worst(&g, &c), 1e-4);
        let grad = gradient_for(&c, 3);
        let before = gpu.context().cpu_fallbacks();
        let gg = gpu.backward(&field, &gs, &grad).expect("gpu backward");
        let cg = cpu.backward(&field, &cs, &grad).expect("cpu backward");
        assert!(
            gs.on_device(),
            "{} pixels composited on the device",
            pixels.len()
        );
        assert_eq!(
            gpu.context().cpu_fallbacks(),
            before,
            "differentiated on the device"
        );
        check("shared rows backward", &grad_worst(&gg, &cg), 1e-3);
    }
}

#[test]
fn walks_past_a_software_loop_bound_are_rendered_on_the_cpu_there() {
    // llvmpipe ends a shader invocation's loops after 65,535 iterations: a tile of thousands
    // of faint splats (every one walked, none saturating) with 128-d latents passes that. On a
    // software adapter the backend renders such a call on the CPU; on hardware, on the device.
    // Either way the images and gradients are the CPU's.
    let Some(gpu) = open() else { return };
    let cam = common::camera(32, 32);
    let mut field = common::random_field(13, 2000, 0, 128, &cam);
    for l in &mut field.opacity_logits {
        *l = -4.0;
    }
    let (_, state) = gpu.forward(&field, &cam, ChannelSet::ALL).expect("forward");
    let software = gpu.context().is_software();
    println!(
        "adapter {}: dense faint field composited on the {}",
        gpu.context().adapter_name(),
        if state.on_device() { "device" } else { "CPU" }
    );
    assert_eq!(
        state.on_device(),
        !software,
        "software adapters fall back to the CPU"
    );
    compare(&gpu, "faint dense", &field, &cam, false);
    compare(&gpu, "faint dense", &field, &cam, true);
}

#[test]
fn a_resident_training_past_a_software_loop_bound_follows_the_host_training() {
    // One tile walked through about 14,000 faint splats: past llvmpipe's loop bound even for
    // colour and depth. There the resident training renders and differentiates on the CPU
    // (reading its field back, uploading the gradient) and still steps Adam on the device.
    let Some(gpu) = open() else { return };
    let cpu = CpuRasterizer::default();
    let cam = common::camera(16, 16);
    let faint = |seed| {
        let mut f = common::random_field(seed, 14_000, 0, 0, &cam);
        for l in &mut f.opacity_logits {
            *l = -5.0;
        }
        f
    };
    let (target, _) = cpu.forward(&faint(31), &cam, FIT).expect("target");
    let start = faint(32);
    let adam = AdamConfig::default();
    let before = gpu.context().cpu_fallbacks();
    let (_, host_loss) = train(&cpu, &start, &adam, &cam, &target, 6);
    let (_, resident_loss) = train_resident(&gpu, &start, &adam, &cam, &target, 6);
    let after = gpu.context().cpu_fallbacks();
    println!(
        "resident past the bound: cpu {host_loss:.5}, resident {resident_loss:.5}; CPU renders {}, \
         backwards {}",
        after.0 - before.0,
        after.1 - before.1
    );
    if gpu.context().is_software() {
        assert!(after.0 > before.0, "the renders fell back to the CPU");
    }
    let gap = (resident_loss - host_loss).abs() / host_loss;
    assert!(gap <= 0.01, "final losses differ by {:.3} %", 100.0 * gap);
}

/// [`train`] with the field, its gradient and Adam on the device
/// ([`splat::Backend::resident_training`]).
fn train_resident(
    gpu: &WgpuRasterizer,
    start: &GaussianField,
    adam: &AdamConfig,
    cam: &Camera,
    target: &RenderOutput,
    steps: u32,
) -> (GaussianField, f32) {
    let backend = splat::Backend::Wgpu(gpu.clone());
    let mut resident = backend
        .resident_training(start, adam)
        .expect("resident training")
        .expect("colour and depth fit on the device");
    let mut last = f32::NAN;
    for step in 0..steps {
        let (out, state) = resident.forward(cam, FIT).expect("forward");
        let (loss, grad) = fit_loss(&out, target, start.latent_dim);
        last = loss;
        resident.backward(&state, &grad).expect("backward");
        resident.step(step).expect("adam");
    }
    (resident.field().expect("read back"), last)
}

#[test]
fn a_device_resident_training_follows_the_host_training() {
    let Some(gpu) = open() else { return };
    let cpu = CpuRasterizer::default();
    let cam = common::camera(64, 48);
    let target_field = common::random_field(21, 200, 1, 4, &cam);
    let (target, _) = cpu
        .forward(&target_field, &cam, ChannelSet::ALL)
        .expect("target");
    let start = common::random_field(22, 200, 1, 4, &cam);
    let adam = AdamConfig::default();
    let (cpu_field, cpu_loss) = train(&cpu, &start, &adam, &cam, &target, 40);
    let (gpu_field, gpu_loss) = train_resident(&gpu, &start, &adam, &cam, &target, 40);
    let gap = (gpu_loss - cpu_loss).abs() / cpu_loss;
    println!(
        "resident training: cpu {cpu_loss:.5}, resident {gpu_loss:.5}, differ by {:.3} %",
        100.0 * gap
    );
    assert!(gap <= 0.01, "final losses differ by {:.3} %", 100.0 * gap);
    // Every parameter moved, and by what the host moved it (trajectories part by rounding).
    for param in Param::ALL {
        let moved = |f: &GaussianField| -> Vec<f32> {
            f.param(param)
                .iter()
                .zip(start.param(param))
                .map(|(a, b)| a - b)
                .collect()
        };
        let (host, device) = (moved(&cpu_field), moved(&gpu_field));
        let worst = relative(&device, &host);
        println!("resident training: {param:?} moved {worst:.2e} relative off the host's");
        if host.iter().any(|d| *d != 0.0) {
            assert!(worst <= 1e-2, "{param:?}: {worst}");
        }
    }

    // Gradient accumulation (the official schedule: means, SH and latents every 10 steps).
    let accumulating = AdamConfig::official_with_accumulation(30_000);
    let (_, host_loss) = train(&cpu, &start, &accumulating, &cam, &target, 40);
    let (_, resident_loss) = train_resident(&gpu, &start, &accumulating, &cam, &target, 40);
    let gap = (resident_loss - host_loss).abs() / host_loss;
    println!(
        "resident training with accumulation: cpu {host_loss:.5}, resident {resident_loss:.5}, \
         differ by {:.3} %",
        100.0 * gap
    );
    assert!(gap <= 0.01, "final losses differ by {:.3} %", 100.0 * gap);
}

#[test]
fn a_resident_training_refuses_steps_out_of_order() {
    let Some(gpu) = open() else { return };
    let cam = common::camera(32, 32);
    let field = common::random_field(3, 20, 0, 0, &cam);
    let channels = ChannelSet::ALL;
    let backend = splat::Backend::Wgpu(gpu.clone());
    let mut resident = backend
        .resident_training(&field, &AdamConfig::default())
        .expect("resident")
        .expect("on the device");
    let err = resident.step(0).expect_err("no gradient yet");
    assert!(err.to_string().contains("backward first"), "{err}");
    let (out, state) = resident.forward(&cam, channels).expect("forward");
    let grad = RenderOutput::zeros(out.pixel_count, channels, 0);
    resident.backward(&state, &grad).expect("backward");
    let err = resident.backward(&state, &grad).expect_err("not stepped");
    assert!(err.to_string().contains("not been stepped"), "{err}");
    resident.step(0).expect("step");
    let wrong = RenderOutput::zeros(10, channels, 0);
    let err = resident.backward(&state, &wrong).expect_err("wrong size");
    assert!(err.to_string().contains("pixels"), "{err}");
    // A state of the host path (another field) is refused.
    let (_, other) = backend
        .forward(&field, &cam, channels)
        .expect("host forward");
    let err = resident.backward(&other, &grad).expect_err("another field");
    assert!(err.to_string().contains("another field"), "{err}");
    // A field of zero gradient is unchanged by the step; the read back is the upload.
    let back = resident.field().expect("read back");
    assert_eq!(back, field, "a zero gradient moves nothing");
}
