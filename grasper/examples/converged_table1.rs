//! Table I on one preset scene with every field trained to its plateau (the default
//! convergence rules): per method mIoU, localisation accuracy, the share of targets found
//! (best relevance >= 0.85), iterations and convergence of geometry and features, seconds.
//!
//! `cargo run --release -p grasper --example converged_table1 -- PRESET SCENE W H IDEAL(0|1) SEED [METHODS...]`

use grasper::eval::{MethodOutcome, Table1Config, table1_scene};
use grasper::fixtures::{Fidelity, capture_with_models};
use grasper::method::MethodRegistry;
use scenes::catalogue::Catalogue;
use scenes::presets::Preset;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let get = |i: usize, d: &str| a.get(i).cloned().unwrap_or_else(|| d.to_owned());
    let preset = Preset::from_name(&get(0, "smoke"))?;
    let scene_i: usize = get(1, "0").parse()?;
    let (w, h): (u32, u32) = (get(2, "320").parse()?, get(3, "240").parse()?);
    let ideal = get(4, "0") == "1";
    let seed: u64 = get(5, "0").parse()?;
    let ids: Vec<String> = if a.len() > 6 {
        a[6..].to_vec()
    } else {
        vec!["ours".into()]
    };
    let catalogue = Catalogue::standard();
    let fidelity = if ideal {
        Fidelity::Ideal
    } else {
        Fidelity::Realistic
    };
    let (scene, frames, models) =
        capture_with_models(preset, scene_i, seed, (w, h), fidelity, &catalogue)?;
    let mut config = Table1Config::default();
    config.geometry.train_downsample = (w / 160).max(1);
    // Optional overrides for experiments: fixed counts and learning rates.
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f32>().ok());
    if let Some(n) = env("GEO_IT") {
        config.geometry.iterations = Some(n as u32);
    }
    if let Some(n) = env("FEAT_IT") {
        config.features.iterations = Some(n as u32);
    }
    if let Some(lr) = env("LATENT_LR") {
        config.features.latent_lr = [lr, lr / 10.0];
    }
    if let Some(lr) = env("DECODER_LR") {
        config.features.decoder_lr = [lr, lr / 20.0];
    }
    if let Some(v) = env("VOXEL_PX") {
        config.geometry.voxel_footprint_px = v;
    }
    if let Some(v) = env("GEO_SCHEDULE") {
        config.geometry.schedule_iterations = v as u32;
    }
    if let Some(v) = env("GEO_TOL") {
        config.geometry.convergence.rel_tol = v;
    }
    if let Some(v) = env("FEAT_TOL") {
        config.features.convergence.rel_tol = v;
    }
    if let Some(v) = env("DISTILL") {
        config.features.distill_pixels = v as usize;
        config.features.contrastive_pairs = (v * 0.8) as usize;
    }
    if let Some(v) = env("INIT_PASSES") {
        config.features.init_refine_passes = v as u32;
    }
    if env("RANDOM_START").is_some() {
        config.features.latent_start = grasper::features::LatentStart::Random;
    }
    if env("CONTRIB").is_some() {
        config.features.latent_backward = grasper::features::LatentBackward::Contributions;
    }
    let registry = MethodRegistry::builtin();
    let methods = ids
        .iter()
        .map(|id| registry.check(id).cloned().map_err(|e| e.to_string()))
        .collect::<Result<Vec<_>, _>>()?;
    let started = std::time::Instant::now();
    let t = table1_scene(
        &scene,
        scene_i as u64,
        &frames,
        &models,
        &methods,
        &config,
        seed,
        &splat::Backend::CPU,
    )?;
    println!(
        "scene {} ({} objects), {w} x {h}, ideal {ideal}, {:.1} s in all",
        scene.name,
        scene.objects.len(),
        started.elapsed().as_secs_f64()
    );
    for m in &t.methods {
        match m {
            MethodOutcome::Done(r) => {
                let n = r.queries.len().max(1) as f64;
                let miou = r.queries.iter().map(|q| f64::from(q.iou)).sum::<f64>() / n;
                let acc = r.queries.iter().filter(|q| q.hit).count() as f64 / n;
                let found = r.queries.iter().filter(|q| q.max_relevance >= 0.85).count() as f64 / n;
                print!(
                    "{}: mIoU {miou:.3} acc {acc:.3} found {found:.3} ({} queries), train {:.1} s (features {:.1} s)",
                    r.method,
                    r.queries.len(),
                    r.train_seconds,
                    r.feature_seconds
                );
                if let Some(tr) = &r.training {
                    let q = &tr.geometry_quality;
                    print!(
                        " | geometry {} it converged {} ({} Gaussians), features {} it converged {} (init {} Gaussians, {:.1} s), distill {:.3} | PSNR {:.2} depth {:.1}/{:.1} mm normal obj {:.1}/{:.1} deg",
                        tr.geometry.iterations,
                        tr.geometry.fit.converged,
                        tr.geometry.gaussians,
                        tr.features.iterations,
                        tr.features.fit.converged,
                        tr.features.initialised_gaussians,
                        tr.features.init_seconds,
                        tr.features.final_distill_loss,
                        q.psnr_db,
                        q.depth_surface_m.median * 1e3,
                        q.depth_surface_m.mean * 1e3,
                        q.normal_object_deg.median,
                        q.normal_object_deg.mean
                    );
                    let curve: Vec<String> = tr
                        .features
                        .fit
                        .loss_curve
                        .iter()
                        .map(|l| format!("{l:.3}"))
                        .collect();
                    print!(" | feature curve {}", curve.join(" "));
                }
                println!();
            }
            MethodOutcome::Failed { method, reason } => println!("{method}: FAILED {reason}"),
        }
    }
    Ok(())
}
