//! Reconstruction time of one paper-preset scene at 640 x 480 (16 scan views, D455 noise,
//! default 2D models): geometry and `ours` features at the default settings, repeated;
//! prints each run and the medians.
//!
//! `cargo run --release -p grasper --example reconstruct_paper -- [RUNS]`

use std::time::Instant;

use grasper::features::{FeatureConfig, FeatureVariant, ViewSupervision, train_features};
use grasper::geometry::{GeometryConfig, train_geometry};
use perception::{Models2dConfig, SceneContext, SimModels2d, Vocabulary};
use scenes::camera::ViewRole;
use scenes::catalogue::Catalogue;
use scenes::frame::Frame;
use scenes::presets::Preset;
use scenes::sensor::SensorConfig;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let runs: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(3);
    let catalogue = Catalogue::standard();
    let (scene, frames) = grasper::fixtures::capture_preset_scene(
        Preset::Paper,
        0,
        0,
        (640, 480),
        SensorConfig::d455(),
        &catalogue,
    )?;
    let models = SimModels2d::new(
        Vocabulary::from_catalogue(&catalogue),
        &Models2dConfig::default(),
        0,
    )?;
    let scans: Vec<&Frame> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Scan)
        .collect();
    let ctx = SceneContext::from_scene(0, &scene, models.text.vocabulary())?;
    let t2d = Instant::now();
    let outs = grasper::eval::perceive(&scans, &ctx, &models)?;
    println!(
        "2D pass (simulated SAM + CLIP + LSeg) {:.2} s",
        t2d.elapsed().as_secs_f64()
    );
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
    let (mut geo_s, mut feat_s) = (Vec::new(), Vec::new());
    for run in 0..runs {
        let geo = train_geometry(&scans, &GeometryConfig::default(), &splat::Backend::CPU)?;
        let (_, fs) = train_features(
            &geo.field,
            &sup,
            FeatureVariant::Ours,
            &FeatureConfig::default(),
            &splat::Backend::CPU,
        )?;
        println!(
            "run {run}: geometry {:.2} s ({} Gaussians, {:.0} MB), features {:.2} s ({:.0} MB)",
            geo.stats.seconds,
            geo.stats.gaussians,
            geo.stats.peak_memory_bytes as f64 / 1e6,
            fs.seconds,
            fs.peak_memory_bytes as f64 / 1e6
        );
        geo_s.push(geo.stats.seconds);
        feat_s.push(fs.seconds);
    }
    let (g, f) = (median(geo_s), median(feat_s));
    println!(
        "median over {runs}: geometry {g:.2} s + features {f:.2} s = {:.2} s",
        g + f
    );
    Ok(())
}
