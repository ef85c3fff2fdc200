//! Query time at 640 x 480: text -> relevance map of a cached camera + 3D box from the
//! Gaussians (the target: <= 50 ms on 2 cores), and the text-independent per-camera
//! cache. The field is a short-trained `ours` field of the paper preset's first scene with the
//! default (100k) Gaussian budget; query cost depends on the Gaussian count and the
//! resolution, not on how long the field trained.

use criterion::{Criterion, criterion_group, criterion_main};
use grasper::features::{FeatureConfig, FeatureVariant, ViewSupervision, train_features};
use grasper::frames::camera_of;
use grasper::geometry::{GeometryConfig, train_geometry};
use grasper::query::{QueryConfig, QueryEngine};
use perception::{Models2dConfig, SceneContext, SimModels2d, Vocabulary};
use scenes::camera::ViewRole;
use scenes::catalogue::Catalogue;
use scenes::frame::Frame;
use scenes::presets::Preset;
use scenes::sensor::SensorConfig;

fn bench_query(c: &mut Criterion) {
    let catalogue = Catalogue::standard();
    let (scene, frames) = grasper::fixtures::capture_preset_scene(
        Preset::Paper,
        0,
        0,
        (640, 480),
        SensorConfig::d455(),
        &catalogue,
    )
    .expect("scene");
    let models = SimModels2d::new(
        Vocabulary::from_catalogue(&catalogue),
        &Models2dConfig::default(),
        0,
    )
    .expect("models");
    let scans: Vec<&Frame> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Scan)
        .collect();
    let geo = train_geometry(
        &scans,
        &GeometryConfig {
            iterations: Some(30),
            ..GeometryConfig::default()
        },
        &splat::Backend::CPU,
    )
    .expect("geometry");
    let ctx = SceneContext::from_scene(0, &scene, models.text.vocabulary()).expect("ctx");
    let outs = grasper::eval::perceive(&scans, &ctx, &models).expect("2d");
    let sup: Vec<ViewSupervision<'_>> = scans
        .iter()
        .zip(&outs)
        .map(|(f, o)| ViewSupervision {
            frame: f,
            features: &o.features,
            patches: None,
            dense_clip: None,
        })
        .collect();
    let (ff, _) = train_features(
        &geo.field,
        &sup,
        FeatureVariant::Ours,
        &FeatureConfig {
            iterations: Some(30),
            ..FeatureConfig::default()
        },
        &splat::Backend::CPU,
    )
    .expect("features");
    let engine = QueryEngine::new(
        &ff,
        &models.text,
        QueryConfig::default(),
        &splat::Backend::CPU,
    )
    .expect("engine");
    let eval = frames
        .iter()
        .find(|f| f.camera.role == ViewRole::Eval)
        .expect("eval view");
    let camera = camera_of(&eval.camera);
    let cache = engine.view_cache(&camera).expect("cache");
    let name = scene.objects[0].type_name.clone();
    println!(
        "{} Gaussians, {}x{} camera, query {name:?}",
        ff.field.len(),
        camera.width,
        camera.height
    );
    let mut g = c.benchmark_group("query");
    g.sample_size(20);
    g.bench_function("text_to_map_and_box_640x480", |b| {
        b.iter(|| engine.query(&cache, &name).expect("query"))
    });
    g.bench_function("view_cache_640x480", |b| {
        b.iter(|| engine.view_cache(&camera).expect("cache"))
    });
    g.finish();
}

criterion_group!(benches, bench_query);
criterion_main!(benches);
