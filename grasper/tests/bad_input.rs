//! Bad input: NaN during training is an error naming the stage and step; a dataset folder with
//! a missing view, or scan frames of different sizes, is refused with a message naming it.

use grasper::GrasperError;
use grasper::dataset::{ReconstructConfig, reconstruct_dataset};
use grasper::features::{FeatureConfig, FeatureVariant, ViewSupervision, train_features};
use grasper::geometry::{GeometryConfig, train_geometry};
use perception::{Models2dConfig, SceneContext, SimModels2d, Vocabulary};
use scenes::camera::ViewRole;
use scenes::catalogue::Catalogue;
use scenes::dataset::{WriteMode, write_scene};
use scenes::frame::Frame;
use scenes::presets::Preset;
use scenes::scene::Scene;
use scenes::sensor::SensorConfig;

fn small_scene() -> (Scene, Vec<Frame>) {
    grasper::fixtures::capture_preset_scene(
        Preset::Smoke,
        0,
        5,
        (80, 60),
        SensorConfig::ideal(),
        &Catalogue::standard(),
    )
    .expect("scene")
}

fn tiny_geometry() -> GeometryConfig {
    GeometryConfig {
        iterations: Some(10),
        train_downsample: 1,
        target_gaussians: 3000,
        ..GeometryConfig::default()
    }
}

#[test]
fn nan_in_geometry_training_is_an_error() {
    let (_, frames) = small_scene();
    let scans: Vec<&Frame> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Scan)
        .collect();
    let cfg = GeometryConfig {
        // The weighted loss overflows to infinity at the first step.
        colour_weight: f32::MAX,
        depth_weight: f32::MAX,
        normal_weight: f32::MAX,
        ..tiny_geometry()
    };
    match train_geometry(&scans, &cfg, &splat::Backend::CPU) {
        Err(GrasperError::NonFinite { stage, step, .. }) => {
            assert_eq!(stage, "geometry");
            assert!(Some(step) < cfg.iterations);
        }
        other => panic!(
            "expected a non-finite error, got {:?}",
            other.map(|g| g.stats)
        ),
    }
}

#[test]
fn nan_in_feature_training_is_an_error() {
    let (scene, frames) = small_scene();
    let scans: Vec<&Frame> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Scan)
        .collect();
    let geo = train_geometry(&scans, &tiny_geometry(), &splat::Backend::CPU).expect("geometry");
    let catalogue = Catalogue::standard();
    let models = SimModels2d::new(
        Vocabulary::from_catalogue(&catalogue),
        &Models2dConfig::ideal(),
        5,
    )
    .expect("models");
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
    let cfg = FeatureConfig {
        iterations: Some(10),
        latent_lr: [f32::MAX / 2.0, f32::MAX / 2.0],
        ..FeatureConfig::default()
    };
    let err = train_features(
        &geo.field,
        &sup,
        FeatureVariant::Ours,
        &cfg,
        &splat::Backend::CPU,
    )
    .map(|_| ())
    .expect_err("NaN must fail");
    assert!(
        matches!(&err, GrasperError::NonFinite { stage, .. } if stage == "features ours"),
        "{err}"
    );
}

#[test]
fn dataset_with_a_missing_view_is_refused_naming_it() {
    let (scene, frames) = small_scene();
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("scene");
    write_scene(&path, &scene, &frames, WriteMode::CreateNew).expect("write");
    std::fs::remove_file(path.join("rgb/003.png")).expect("remove a view");
    let err = reconstruct_dataset(&path, &ReconstructConfig::default(), &splat::Backend::CPU)
        .map(|_| ())
        .expect_err("missing view must be refused");
    let msg = err.to_string();
    // scenes::dataset names the folder and what is missing in it.
    assert!(
        msg.contains(&path.join("rgb").display().to_string()) && msg.contains("27 views"),
        "message names the folder and the views: {msg}"
    );
}

#[test]
fn scan_frames_of_different_sizes_are_refused_naming_the_view() {
    let (_, frames) = small_scene();
    let (_, big) = grasper::fixtures::capture_preset_scene(
        Preset::Smoke,
        0,
        5,
        (96, 72),
        SensorConfig::ideal(),
        &Catalogue::standard(),
    )
    .expect("scene");
    let scans: Vec<&Frame> = vec![&frames[0], &big[1]];
    let err = train_geometry(&scans, &tiny_geometry(), &splat::Backend::CPU)
        .map(|_| ())
        .expect_err("mismatched sizes");
    let msg = err.to_string();
    assert!(msg.contains("view 1") && msg.contains("96 x 72"), "{msg}");
}
