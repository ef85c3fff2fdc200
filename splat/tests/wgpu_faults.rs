//! A failing device on the wgpu backend (cargo feature `wgpu`, issue 22): a lost device or an
//! out-of-memory error is an error of the call that hit it, never a panic; under
//! `DeviceFailure::Cpu` the call is redone on the CPU rasterizer and a training that lost its
//! device-resident field restarts there.
//!
//! The faults are injected ([`Fault`]): `LoseAfter` destroys the device at a queue submission
//! (a real loss: wgpu's device-lost callback fires and every later use of the device fails),
//! `OomAfter` fails one submission as out of memory. Each test opens its adapter as the
//! parity tests do and passes with a message where there is none.
#![cfg(feature = "wgpu")]

mod common;

use splat::gpu::Fault;
use splat::optim::{Adam, AdamConfig};
use splat::{
    Backend, Camera, Channel, ChannelSet, CpuRasterizer, DeviceFailure, GaussianField, Rasterizer,
    RenderOutput, SplatError,
};

const FIT: ChannelSet = ChannelSet::NONE.with(Channel::Rgb).with(Channel::Depth);

fn backend(fault: Fault, policy: DeviceFailure) -> Option<Backend> {
    common::open_gpu(Some(fault)).map(|r| Backend::Wgpu(r).with_device_failure(policy))
}

fn message(e: &SplatError) -> String {
    e.to_string()
}

/// A small colour + depth fit on `backend`: device-resident where it offers that, else host
/// Adam through the rasterizer. Returns the last loss.
fn fit(
    backend: &Backend,
    start: &GaussianField,
    cam: &Camera,
    target: &RenderOutput,
    steps: u32,
) -> Result<f32, SplatError> {
    let adam = AdamConfig::default();
    let loss_of = |out: &RenderOutput| -> Result<(f32, RenderOutput), SplatError> {
        let rgb = splat::loss::l1(&out.rgb, &target.rgb)?;
        let depth = splat::loss::l1(&out.depth, &target.depth)?;
        let mut grad = RenderOutput::zeros(out.pixel_count, FIT, start.latent_dim);
        grad.rgb = rgb.grad;
        grad.depth = depth.grad;
        Ok((rgb.value + depth.value, grad))
    };
    let mut last = f32::NAN;
    if let Some(mut resident) = backend.resident_training(start, &adam)? {
        for step in 0..steps {
            let (out, state) = resident.forward(cam, FIT)?;
            let (loss, grad) = loss_of(&out)?;
            last = loss;
            resident.backward(&state, &grad)?;
            resident.step(step)?;
        }
        resident.field()?;
        return Ok(last);
    }
    let mut field = start.clone();
    let mut adam = Adam::new(adam, &field);
    for step in 0..steps {
        let (out, state) = backend.forward(&field, cam, FIT)?;
        let (loss, grad) = loss_of(&out)?;
        last = loss;
        let g = backend.backward(&field, &state, &grad)?;
        adam.step(&mut field, &g, step)?;
    }
    Ok(last)
}

fn scene() -> (Camera, GaussianField, RenderOutput) {
    let cam = common::camera(64, 48);
    let (target, _) = CpuRasterizer::default()
        .forward(&common::random_field(21, 200, 1, 0, &cam), &cam, FIT)
        .expect("target");
    (cam, common::random_field(22, 200, 1, 0, &cam), target)
}

#[test]
fn a_lost_device_fails_the_call_and_every_later_one_with_the_reason() {
    let Some(gpu) = backend(Fault::LoseAfter(3), DeviceFailure::Fail) else {
        return;
    };
    let (cam, start, target) = scene();
    // A forward is two submissions: the first render passes, the second loses the device.
    gpu.forward(&start, &cam, FIT).expect("before the loss");
    let lost = gpu
        .forward(&start, &cam, FIT)
        .expect_err("the device is lost");
    println!("lost: {}", message(&lost));
    assert!(matches!(lost, SplatError::Gpu { .. }), "{lost}");
    assert!(message(&lost).contains("device lost"), "{lost}");
    let reason = gpu.device_failure().expect("the loss is recorded");
    assert!(reason.contains("device lost"), "{reason}");
    // Later calls fail at once, with the same reason; so does a device-resident training.
    let later = gpu.forward(&start, &cam, FIT).expect_err("out of use");
    assert!(message(&later).contains("out of use") && message(&later).contains(&reason));
    let training = fit(&gpu, &start, &cam, &target, 4).expect_err("no training on a lost device");
    assert!(message(&training).contains(&reason), "{training}");
    // Nothing was redone on the CPU under the `fail` policy.
    assert_eq!(gpu.device_failovers(), Some((0, 0)));
}

#[test]
fn a_loss_during_resident_training_fails_it_and_the_cpu_policy_retrains_on_the_cpu() {
    let (cam, start, target) = scene();
    let cpu_loss = fit(&Backend::CPU, &start, &cam, &target, 12).expect("cpu training");
    // Fail: the training stops with the loss's reason.
    if let Some(gpu) = backend(Fault::LoseAfter(12), DeviceFailure::Fail) {
        let retried = gpu.retry_on_cpu(|| fit(&gpu, &start, &cam, &target, 12));
        let e = retried.expect_err("the fail policy does not retry");
        println!("fail policy: {e}");
        assert!(message(&e).contains("device lost"), "{e}");
    }
    // Cpu: the training restarts on the CPU and is the CPU's training bit for bit.
    let Some(gpu) = backend(Fault::LoseAfter(12), DeviceFailure::Cpu) else {
        return;
    };
    let attempts = std::cell::Cell::new(0);
    let loss = gpu
        .retry_on_cpu(|| {
            attempts.set(attempts.get() + 1);
            fit(&gpu, &start, &cam, &target, 12)
        })
        .expect("retrained on the CPU");
    println!(
        "cpu policy: {} attempts, loss {loss} (cpu {cpu_loss}), failovers {:?}, reason {:?}",
        attempts.get(),
        gpu.device_failovers(),
        gpu.device_failure()
    );
    assert_eq!(attempts.get(), 2, "one device attempt, one CPU attempt");
    assert_eq!(loss.to_bits(), cpu_loss.to_bits());
    assert!(
        gpu.device_failure()
            .is_some_and(|r| r.contains("device lost"))
    );
    // Every render of the retry was redone on the CPU (their backwards are the CPU's own).
    let (forwards, _) = gpu.device_failovers().expect("a wgpu backend");
    assert!(forwards >= 12, "{forwards}");
    // A work that fails for another reason on a usable device is not run twice.
    let fresh = backend(Fault::LoseAfter(1000), DeviceFailure::Cpu).expect("adapter");
    let attempts = std::cell::Cell::new(0);
    let refused = fresh.retry_on_cpu(|| {
        attempts.set(attempts.get() + 1);
        fresh.forward(&start, &Camera { width: 0, ..cam }, FIT)
    });
    assert!(refused.is_err());
    assert_eq!(attempts.get(), 1);
}

#[test]
fn out_of_memory_fails_one_call_or_is_redone_on_the_cpu() {
    let (cam, start, _) = scene();
    let (want, _) = CpuRasterizer::default()
        .forward(&start, &cam, FIT)
        .expect("cpu");
    // Fail: that call fails as out of memory; the device stays usable for the next.
    if let Some(gpu) = backend(Fault::OomAfter(1), DeviceFailure::Fail) {
        let e = gpu.forward(&start, &cam, FIT).expect_err("out of memory");
        println!("fail policy: {e}");
        assert!(message(&e).contains("out of device memory"), "{e}");
        assert_eq!(gpu.device_failure(), None);
        let (out, _) = gpu
            .forward(&start, &cam, FIT)
            .expect("the next call renders");
        let diff = out
            .rgb
            .iter()
            .zip(&want.rgb)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(diff < 1e-4, "{diff}");
    }
    // Cpu: the call is the CPU's render, bit for bit, and the device is given up.
    let Some(gpu) = backend(Fault::OomAfter(1), DeviceFailure::Cpu) else {
        return;
    };
    let (out, state) = gpu.forward(&start, &cam, FIT).expect("redone on the CPU");
    assert_eq!(out.rgb, want.rgb);
    assert_eq!(out.depth, want.depth);
    let reason = gpu.device_failure().expect("given up");
    println!("cpu policy: {reason}");
    assert!(reason.contains("out of device memory"), "{reason}");
    let grad = RenderOutput::zeros(out.pixel_count, FIT, 0);
    gpu.backward(&start, &state, &grad).expect("its backward");
    assert_eq!(gpu.device_failovers(), Some((1, 0)));
}

#[test]
fn a_malformed_fault_is_refused_with_its_text() {
    for text in ["lose-after", "lose-after:0", "explode:3", "oom-after:x"] {
        let e = Fault::parse(text).expect_err(text);
        assert!(message(&e).contains(text), "{e}");
    }
    assert_eq!(
        Fault::parse(" oom-after: 7 ").ok(),
        Some(Fault::OomAfter(7))
    );
}
