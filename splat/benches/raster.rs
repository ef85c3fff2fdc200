//! Rasterizer throughput: forward and backward at 640 x 480 with 100k Gaussians (splat-pixel
//! evaluations per second; criterion reports time per frame and elements per second), and sparse
//! mode against the number of sampled pixels.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use glam::{Mat4, Vec3};
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use splat::raster::{self, Pixels};
use splat::{Camera, ChannelSet, GaussianField, RasterConfig, RenderOutput};

/// A tabletop-like camera: 640 x 480 D455 intrinsics, identity pose looking along +z.
fn camera() -> Camera {
    Camera::from_world_from_camera(
        640,
        480,
        [385.86, 385.38, 325.68, 243.56],
        Mat4::from_translation(Vec3::ZERO),
    )
}

/// The shared throughput workload ([`splat::field::throughput_field`]).
fn field(n: usize, latent_dim: usize, cam: &Camera) -> GaussianField {
    splat::field::throughput_field(n, latent_dim, cam).expect("field")
}

fn full_frame(c: &mut Criterion) {
    let cam = camera();
    let config = RasterConfig::default();
    let f = field(100_000, 0, &cam);
    let channels = ChannelSet::NONE
        .with(splat::Channel::Rgb)
        .with(splat::Channel::Depth);
    let (_, state) = raster::forward(&f, &cam, channels, Pixels::Full, &config).expect("forward");
    let evaluations = state.evaluations();
    eprintln!(
        "100k Gaussians at 640x480: {} visible, {} intersections, {evaluations} splat-px evaluations",
        state.visible_count(),
        state.intersection_count()
    );
    let mut group = c.benchmark_group("raster_640x480_100k");
    group.sample_size(10);
    group.throughput(Throughput::Elements(evaluations));
    group.bench_function("forward_rgb_depth", |b| {
        b.iter(|| raster::forward(&f, &cam, channels, Pixels::Full, &config).expect("forward"));
    });
    let grad = RenderOutput {
        rgb: vec![1e-3; 3 * cam.pixel_count()],
        depth: vec![1e-3; cam.pixel_count()],
        ..RenderOutput::zeros(cam.pixel_count(), channels, 0)
    };
    group.bench_function("backward_rgb_depth", |b| {
        b.iter(|| raster::backward(&f, &state, &grad).expect("backward"));
    });
    group.finish();
}

fn sparse(c: &mut Criterion) {
    let cam = camera();
    let config = RasterConfig::default();
    let f = field(100_000, 32, &cam);
    let channels = ChannelSet::NONE.with(splat::Channel::Latent);
    let mut group = c.benchmark_group("sparse_latent32_100k");
    group.sample_size(10);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for count in [256usize, 1024, 4096, 16384] {
        let samples: Vec<[u32; 2]> = (0..count)
            .map(|_| {
                [
                    rng.random_range(0..cam.width),
                    rng.random_range(0..cam.height),
                ]
            })
            .collect();
        group.throughput(Throughput::Elements(count as u64));
        group.bench_with_input(BenchmarkId::new("forward", count), &samples, |b, s| {
            b.iter(|| {
                raster::forward(&f, &cam, channels, Pixels::Sparse(s), &config).expect("forward")
            });
        });
    }
    group.finish();
}

criterion_group!(benches, full_frame, sparse);
criterion_main!(benches);
