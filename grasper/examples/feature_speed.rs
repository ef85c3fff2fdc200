//! Feature-stage time, full rasterizer against the latent-only contribution path (and the
//! row-sparse Adam on top), for `ours` and `ours-no-distill-module` on one scene. Runs are
//! interleaved (path inside run), so both paths see the same machine load; prints medians.
//!
//! `cargo run --release -p grasper --example feature_speed -- PRESET SCENE W H GEO_ITERS FEAT_ITERS RUNS`
//! (defaults: smoke 0 640 480 150 100 3; geometry is `GeometryConfig::default()`, training at
//! 1/4 resolution, with GEO_ITERS iterations). Also prints the decoder's share of an `ours`
//! iteration (RUNS = 0: only that).

use std::time::Instant;

use grasper::decoder::{Decoder, DecoderAdam};
use grasper::eval::{patch_features, perceive};
use grasper::features::{
    FeatureConfig, FeatureVariant, LatentBackward, LatentOptimizer, ViewSupervision, train_features,
};
use grasper::geometry::{GeometryConfig, train_geometry};
use perception::{Models2dConfig, SceneContext, SimModels2d, Vocabulary};
use scenes::camera::ViewRole;
use scenes::catalogue::Catalogue;
use scenes::frame::Frame;
use scenes::presets::Preset;
use scenes::sensor::SensorConfig;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let get = |i: usize, d: &str| a.get(i).cloned().unwrap_or_else(|| d.to_owned());
    let preset = Preset::from_name(&get(0, "smoke"))?;
    let scene_i: usize = get(1, "0").parse()?;
    let (w, h): (u32, u32) = (get(2, "640").parse()?, get(3, "480").parse()?);
    let geo_iters: u32 = get(4, "150").parse()?;
    let feat_iters: u32 = get(5, "100").parse()?;
    let runs: usize = get(6, "3").parse()?;
    // What the decoder costs per iteration (ours: 1000 distillation pixels, D = 32): forward,
    // backward and Adam step, median of 20.
    {
        let config = FeatureConfig::default();
        let mut rng = scenes::rng::rng_for(0, "feature-speed", &[]);
        let mut dec = Decoder::new(
            config.latent_dim,
            config.hidden_dim,
            perception::EMBED_DIM,
            &mut rng,
        );
        let mut adam = DecoderAdam::new(&dec);
        let x: Vec<f32> = (0..config.distill_pixels * config.latent_dim)
            .map(|k| (k as f32 * 0.37).sin() * 0.05)
            .collect();
        let mut times = Vec::new();
        for _ in 0..20 {
            let t = Instant::now();
            let (hid, f) = dec.forward(&x);
            let gf: Vec<f32> = f.iter().map(|v| 1e-3 * v).collect();
            let (g, _) = dec.backward(&x, &hid, &gf);
            adam.step(&mut dec, &g, 1e-3);
            times.push(t.elapsed().as_secs_f64());
        }
        println!(
            "decoder forward + backward + Adam on {} x {}: median {:.1} ms",
            config.distill_pixels,
            config.latent_dim,
            1e3 * median(&mut times)
        );
    }
    if runs == 0 {
        return Ok(());
    }
    let seed = 11;
    let catalogue = Catalogue::standard();
    let (scene, frames) = grasper::fixtures::capture_preset_scene(
        preset,
        scene_i,
        seed,
        (w, h),
        SensorConfig::d455(),
        &catalogue,
    )?;
    let scans: Vec<&Frame> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Scan)
        .collect();
    let models = SimModels2d::new(
        Vocabulary::from_catalogue(&catalogue),
        &Models2dConfig::default(),
        seed,
    )?;
    let ctx = SceneContext::from_scene(scene_i as u64, &scene, models.text.vocabulary())?;
    let outs = perceive(&scans, &ctx, &models)?;
    let patches = patch_features(&scans, &ctx, &models)?;
    let t0 = Instant::now();
    let geo = train_geometry(
        &scans,
        &GeometryConfig {
            iterations: Some(geo_iters),
            ..GeometryConfig::default()
        },
        &splat::Backend::CPU,
    )?;
    println!(
        "{} scene {scene_i} {w}x{h}: {} Gaussians, geometry {:.1} s; {feat_iters} feature iterations, {runs} runs",
        preset.name(),
        geo.field.len(),
        t0.elapsed().as_secs_f64()
    );
    let sup = ViewSupervision::of_views(&scans, &outs, &patches, &[]);
    let paths = [
        (
            "full",
            LatentBackward::FullRasterizer,
            LatentOptimizer::DenseAdam,
        ),
        (
            "contributions",
            LatentBackward::Contributions,
            LatentOptimizer::DenseAdam,
        ),
        (
            "contributions+lazy-adam",
            LatentBackward::Contributions,
            LatentOptimizer::RowSparseAdam,
        ),
    ];
    for variant in [FeatureVariant::Ours, FeatureVariant::OursNoDistillModule] {
        let mut secs = vec![Vec::new(); paths.len()];
        let mut last = vec![(0.0f32, 0usize); paths.len()];
        for _ in 0..runs {
            for (k, (_, backward, optimizer)) in paths.iter().enumerate() {
                let config = FeatureConfig {
                    iterations: Some(feat_iters),
                    latent_backward: *backward,
                    latent_optimizer: *optimizer,
                    ..FeatureConfig::default()
                };
                let (_, stats) =
                    train_features(&geo.field, &sup, variant, &config, &splat::Backend::CPU)?;
                secs[k].push(stats.seconds);
                last[k] = (stats.final_distill_loss, stats.peak_memory_bytes);
            }
        }
        let base = median(&mut secs[0].clone());
        for (k, (name, _, _)) in paths.iter().enumerate() {
            let all = secs[k].clone();
            let m = median(&mut secs[k]);
            println!(
                "{:<24} {:<24} stage median {m:7.2} s  per iteration {:7.1} ms  speed-up {:5.2}x  runs {:?}  final distill {:.4}  peak {:.1} MB",
                variant.id(),
                name,
                1e3 * m / f64::from(feat_iters.max(1)),
                base / m,
                all.iter()
                    .map(|s| (s * 100.0).round() / 100.0)
                    .collect::<Vec<_>>(),
                last[k].0,
                last[k].1 as f64 / 1e6
            );
        }
    }
    Ok(())
}
