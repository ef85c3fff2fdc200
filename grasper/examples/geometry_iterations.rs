//! Geometry quality at iteration 0 and at convergence on one paper-preset scene (640 x 480
//! capture, 16 scan views), with the D455 noise model and the ideal sensor: iterations, the
//! loss curve, eval-view PSNR and depth / normal error per pixel class.
//!
//! `cargo run --release -p grasper --example geometry_iterations -- [scene index] [max iterations]`

use grasper::eval::GeometryQuality;
use grasper::geometry::{GeometryConfig, evaluate_geometry, initial_field, train_geometry};
use scenes::camera::ViewRole;
use scenes::catalogue::Catalogue;
use scenes::presets::Preset;
use scenes::sensor::SensorConfig;

fn line(label: &str, q: &GeometryQuality) {
    println!(
        "| {label} | {:.2} | {:.1} / {:.1} | {:.1} / {:.1} | {:.1} / {:.1} | {:.1} / {:.1} | {:.1} / {:.1} |",
        q.psnr_db,
        q.depth_surface_m.median * 1e3,
        q.depth_surface_m.mean * 1e3,
        q.depth_floor_m.median * 1e3,
        q.depth_floor_m.mean * 1e3,
        q.normal_object_deg.median,
        q.normal_object_deg.mean,
        q.normal_table_deg.median,
        q.normal_table_deg.mean,
        q.normal_floor_deg.median,
        q.normal_floor_deg.mean,
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<u32> = std::env::args()
        .skip(1)
        .map(|a| a.parse())
        .collect::<Result<_, _>>()?;
    let scene_index = args.first().copied().unwrap_or(0);
    let mut cfg = GeometryConfig::default();
    if let Some(max) = args.get(1) {
        cfg.convergence.max_iterations = *max;
    }
    let catalogue = Catalogue::standard();
    for (sensor_name, sensor) in [
        ("d455", SensorConfig::d455()),
        ("ideal", SensorConfig::ideal()),
    ] {
        let (scene, frames) = grasper::fixtures::capture_preset_scene(
            Preset::Paper,
            scene_index as usize,
            0,
            (640, 480),
            sensor,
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
            "\nscene {} ({} objects), sensor {sensor_name}, {} scan / {} eval views",
            scene.name,
            scene.objects.len(),
            scans.len(),
            evals.len()
        );
        println!(
            "| field | PSNR (dB) | depth table+obj median / mean (mm) | depth floor (mm) | normal obj median / mean (deg) | normal table (deg) | normal floor (deg) |"
        );
        println!("| --- | --- | --- | --- | --- | --- | --- |");
        let backend = splat::Backend::CPU;
        let init = initial_field(&scans, &cfg)?;
        line(
            &format!("iteration 0 ({} Gaussians)", init.len()),
            &evaluate_geometry(&init, &evals, 1, cfg.background_rgb, &backend)?,
        );
        let geo = train_geometry(&scans, &cfg, &backend)?;
        line(
            &format!(
                "{} iterations, converged {} ({:.1} s)",
                geo.stats.iterations, geo.stats.fit.converged, geo.stats.seconds
            ),
            &evaluate_geometry(&geo.field, &evals, 1, cfg.background_rgb, &backend)?,
        );
        let curve: Vec<String> = geo
            .stats
            .fit
            .loss_curve
            .iter()
            .map(|l| format!("{l:.4}"))
            .collect();
        println!(
            "loss curve (window {}): {}",
            geo.stats.fit.window,
            curve.join(" ")
        );
    }
    Ok(())
}
