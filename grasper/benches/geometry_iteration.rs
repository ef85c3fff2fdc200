//! Where one geometry iteration's time goes, before and after issue 15: the forward pass (RGB,
//! depth, normal) and the backward pass of one 160 x 120 scan view of the paper preset's first
//! scene, on the initial field of the old defaults (100k isotropic Gaussians from the
//! target-count voxel search) and of the new ones (discs on a voxel of 1.5 training-pixel
//! footprints, the count from the data).

use criterion::{Criterion, criterion_group, criterion_main};
use grasper::frames::TrainView;
use grasper::geometry::{GeometryConfig, initial_field};
use scenes::camera::ViewRole;
use scenes::catalogue::Catalogue;
use scenes::frame::Frame;
use scenes::presets::Preset;
use scenes::sensor::SensorConfig;
use splat::init::InitShape;
use splat::{Backend, Channel, ChannelSet, Rasterizer as _, RenderOutput};

fn bench_iteration(c: &mut Criterion) {
    let catalogue = Catalogue::standard();
    let (_, frames) = grasper::fixtures::capture_preset_scene(
        Preset::Paper,
        0,
        0,
        (640, 480),
        SensorConfig::d455(),
        &catalogue,
    )
    .expect("scene");
    let scans: Vec<&Frame> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Scan)
        .collect();
    let old = GeometryConfig {
        voxel_footprint_px: 0.0,
        init_shape: InitShape::Isotropic,
        initial_opacity: 0.4,
        ..GeometryConfig::default()
    };
    let new = GeometryConfig::default();
    let view = TrainView::new(scans[0], new.train_downsample, new.max_depth_m).expect("view");
    let channels = ChannelSet::of(&[Channel::Rgb, Channel::Depth, Channel::Normal]);
    let backend = Backend::CPU;
    let mut group = c.benchmark_group("geometry_iteration_160x120");
    group.sample_size(10);
    for (name, cfg) in [("before", &old), ("after", &new)] {
        let field = initial_field(&scans, cfg).expect("field");
        println!("{name}: {} Gaussians", field.len());
        group.bench_function(format!("{name}_forward"), |b| {
            b.iter(|| {
                backend
                    .forward(&field, &view.camera, channels)
                    .expect("forward")
            })
        });
        let (out, state) = backend
            .forward(&field, &view.camera, channels)
            .expect("forward");
        let mut grad = RenderOutput::zeros(out.pixel_count, channels, 0);
        grad.rgb.fill(1e-3);
        grad.depth.fill(1e-3);
        grad.normal.fill(1e-3);
        grad.alpha.fill(1e-3);
        group.bench_function(format!("{name}_backward"), |b| {
            b.iter(|| backend.backward(&field, &state, &grad).expect("backward"))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_iteration);
criterion_main!(benches);
