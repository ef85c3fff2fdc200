//! Quality of the geometry stage against the iteration count on one paper-preset scene
//! (640 x 480 capture, D455 noise, 16 scan views): eval-view PSNR and median depth error.
//!
//! `cargo run --release -p grasper --example geometry_iterations -- 100 200 400 800`

use scenes::camera::ViewRole;
use scenes::catalogue::Catalogue;
use scenes::presets::Preset;
use scenes::sensor::SensorConfig;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let iterations: Vec<u32> = std::env::args()
        .skip(1)
        .map(|a| a.parse())
        .collect::<Result<_, _>>()?;
    let iterations = if iterations.is_empty() {
        vec![100, 200, 400, 800]
    } else {
        iterations
    };
    let catalogue = Catalogue::standard();
    let (scene, frames) = grasper::fixtures::capture_preset_scene(
        Preset::Paper,
        0,
        0,
        (640, 480),
        SensorConfig::d455(),
        &catalogue,
    )?;
    let scans: Vec<_> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Scan)
        .collect();
    let evals: Vec<_> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Eval)
        .collect();
    println!(
        "scene {} ({} objects), {} scan / {} eval views",
        scene.name,
        scene.objects.len(),
        scans.len(),
        evals.len()
    );
    println!("| iterations | seconds | Gaussians | eval PSNR (dB) | median depth error (mm) |");
    println!("| --- | --- | --- | --- | --- |");
    for it in iterations {
        let cfg = grasper::geometry::GeometryConfig {
            iterations: it,
            ..Default::default()
        };
        let geo = grasper::geometry::train_geometry(&scans, &cfg, &splat::Backend::CPU)?;
        let (psnr, depth) = grasper::geometry::evaluate_geometry(
            &geo.field,
            &evals,
            cfg.train_downsample,
            cfg.background_rgb,
            &splat::Backend::CPU,
        )?;
        println!(
            "| {it} | {:.1} | {} | {psnr:.2} | {:.2} |",
            geo.stats.seconds,
            geo.stats.gaussians,
            depth * 1e3
        );
    }
    Ok(())
}
