//! Shared fixtures for the integration tests: small random fields with edge cases.
#![allow(dead_code, missing_docs)]

use glam::{Mat4, Quat, Vec3};
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use splat::{Camera, GaussianField};

/// A 48 x 40 camera at an oblique pose.
pub fn camera(width: u32, height: u32) -> Camera {
    let world_from_camera = Mat4::from_rotation_translation(
        Quat::from_euler(glam::EulerRot::XYZ, 0.3, -0.2, 0.15),
        Vec3::new(0.2, -0.1, 0.4),
    );
    let f = 0.85 * width as f32;
    Camera::from_world_from_camera(
        width,
        height,
        [
            f,
            f * 1.02,
            width as f32 * 0.5 + 0.7,
            height as f32 * 0.5 - 0.4,
        ],
        world_from_camera,
    )
}

/// A random field of `n` Gaussians in front of `cam`, plus edge cases at indices 0..4:
/// 0 partly off-screen (left edge), 1 nearly transparent (opacity 0.02), 2 and 3 overlapping
/// at different depths (3 behind 2), 4 behind the camera, 5 centred far left of the image
/// (beyond the 1.3x field-of-view clamp of the projection Jacobian) but large enough to reach in.
pub fn random_field(
    seed: u64,
    n: usize,
    sh_degree: u32,
    latent_dim: usize,
    cam: &Camera,
) -> GaussianField {
    assert!(n >= 6, "need room for the edge cases");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut field = GaussianField::new(n, sh_degree, latent_dim).expect("valid field");
    let world_from_camera = cam.world_from_camera();
    let k = field.sh_coeffs();
    for i in 0..n {
        let z: f32 = rng.random_range(1.5..3.0);
        let mut u: f32 = rng.random_range(0.1..0.9) * cam.width as f32;
        let mut v: f32 = rng.random_range(0.1..0.9) * cam.height as f32;
        let mut z_cam = z;
        let mut opacity: f32 = rng.random_range(0.3..0.85);
        match i {
            0 => u = -2.0,
            1 => opacity = 0.02,
            2 => {
                u = 0.5 * cam.width as f32;
                v = 0.5 * cam.height as f32;
                z_cam = 1.6;
                opacity = 0.6;
            }
            3 => {
                u = 0.5 * cam.width as f32 + 1.5;
                v = 0.5 * cam.height as f32 - 1.0;
                z_cam = 2.4;
                opacity = 0.8;
            }
            4 => z_cam = -1.0,
            5 => {
                u = -0.3 * cam.width as f32;
                z_cam = 2.0;
                opacity = 0.7;
            }
            _ => {}
        }
        let p_cam = Vec3::new(
            (u - cam.cx) / cam.fx * z_cam,
            (v - cam.cy) / cam.fy * z_cam,
            z_cam,
        );
        let p = world_from_camera.transform_point3(p_cam);
        field.means[3 * i..3 * i + 3].copy_from_slice(&p.to_array());
        for a in 0..3 {
            field.log_scales[3 * i + a] = rng.random_range(-2.6..-1.4);
        }
        if i == 5 {
            field.log_scales[3 * i] = -0.9;
            field.log_scales[3 * i + 1] = -1.1;
        }
        let q = [
            rng.random_range(-1.0f32..1.0),
            rng.random_range(-1.0f32..1.0),
            rng.random_range(-1.0f32..1.0),
            rng.random_range(-1.0f32..1.0),
        ];
        field.rotations[4 * i..4 * i + 4].copy_from_slice(&q);
        field.opacity_logits[i] = (opacity / (1.0 - opacity)).ln();
        for c in 0..k {
            for ch in 0..3 {
                field.sh[3 * k * i + 3 * c + ch] = if c == 0 {
                    rng.random_range(0.2..1.2)
                } else {
                    rng.random_range(-0.15..0.15)
                };
            }
        }
        for d in 0..latent_dim {
            field.latents[latent_dim * i + d] = rng.random_range(-1.0..1.0);
        }
    }
    field
}

/// Random pixel list of `count` samples (repeats possible).
pub fn random_pixels(seed: u64, count: usize, cam: &Camera) -> Vec<[u32; 2]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            [
                rng.random_range(0..cam.width),
                rng.random_range(0..cam.height),
            ]
        })
        .collect()
}

/// Random weights in [-1, 1].
pub fn weights(seed: u64, count: usize) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// The adapter `GGBENCH_WGPU_ADAPTER` names, else a hardware one, else Mesa's software Vulkan
/// (`llvmpipe`), with `fault` injected; `None` (and a message) when there is none.
#[cfg(feature = "wgpu")]
pub fn open_gpu(fault: Option<splat::gpu::Fault>) -> Option<splat::gpu::WgpuRasterizer> {
    use splat::gpu::{AdapterRequest, WgpuRasterizer};
    let mut tries = vec![AdapterRequest::from_env()];
    if tries[0] == AdapterRequest::Hardware {
        tries.push(AdapterRequest::Named("llvmpipe".into()));
    }
    let mut last = String::new();
    for request in tries {
        match WgpuRasterizer::open_with_fault(&request, splat::RasterConfig::default(), fault) {
            Ok(r) => {
                println!(
                    "wgpu adapter: {} (f32 atomics: {}; backward on the device: {})",
                    r.context().adapter_name(),
                    r.context().has_float_atomics(),
                    r.context().backward_on_device()
                );
                return Some(r);
            }
            Err(e) => last = e.to_string(),
        }
    }
    println!("skipped: no wgpu adapter ({last})");
    None
}
