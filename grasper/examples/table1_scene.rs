//! Table I on one preset scene, printed per method (mIoU, accuracy, median query time, train
//! seconds, peak memory).
//!
//! `cargo run --release -p grasper --example table1_scene -- PRESET SCENE WIDTH HEIGHT
//!  GEOMETRY_ITERS DOWNSAMPLE GAUSSIANS FEATURE_ITERS IDEAL(0|1) [METHODS,...] [NEGATIVE_WEIGHT] [INIT_SCALE] [MAX_DEPTH_M] [DECODER_LR]`
//!
//! Feature settings from the environment: `DISTILL_PX` (default 1000), `PAIRS` (800), `CW`
//! (contrastive weight, 1), `LATENT_LR` (start; the end is a tenth, 2.5e-2), `LB=contrib` (the
//! contribution latent path).

use std::sync::Arc;

use grasper::eval::{MethodOutcome, Table1Config, table1_scene};
use grasper::features::FeatureConfig;
use grasper::fixtures::{Fidelity, capture_with_models};
use grasper::geometry::GeometryConfig;
use grasper::method::{Method, MethodRegistry};
use scenes::catalogue::Catalogue;
use scenes::presets::Preset;

/// An environment override of a feature setting (for sweeps).
fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let get = |i: usize, d: &str| a.get(i).cloned().unwrap_or_else(|| d.to_owned());
    let preset = Preset::from_name(&get(0, "smoke"))?;
    let scene_i: usize = get(1, "0").parse()?;
    let (w, h): (u32, u32) = (get(2, "640").parse()?, get(3, "480").parse()?);
    let ideal = get(8, "0") == "1";
    let registry = MethodRegistry::builtin();
    let methods: Vec<Arc<dyn Method>> = get(
        9,
        "ours,lerf,lseg,sam-clip,ours-no-contrastive,ours-no-distill-module",
    )
    .split(',')
    .map(|m| registry.check(m).cloned().map_err(|e| e.to_string()))
    .collect::<Result<_, _>>()?;
    let seed = 11;
    let catalogue = Catalogue::standard();
    let fidelity = if ideal {
        Fidelity::Ideal
    } else {
        Fidelity::Realistic
    };
    let (scene, frames, models) =
        capture_with_models(preset, scene_i, seed, (w, h), fidelity, &catalogue)?;
    let config = Table1Config {
        geometry: GeometryConfig {
            iterations: Some(get(4, "200").parse()?),
            train_downsample: get(5, "4").parse()?,
            target_gaussians: get(6, "100000").parse()?,
            init_scale_factor: get(11, "1").parse()?,
            max_depth_m: get(12, "3").parse()?,
            ..GeometryConfig::default()
        },
        features: FeatureConfig {
            iterations: Some(get(7, "300").parse()?),
            negative: match get(10, "0").parse::<f32>()? {
                w if w > 0.0 => grasper::features::NegativeTerm::PushApart {
                    weight: w,
                    pairs: 512,
                },
                _ => grasper::features::NegativeTerm::Off,
            },
            decoder_lr: {
                let lr: f32 = get(13, "1e-2").parse()?;
                [lr, lr / 20.0]
            },
            distill_pixels: env_or("DISTILL_PX", 1000),
            contrastive_pairs: env_or("PAIRS", 800),
            contrastive_weight: env_or("CW", 1.0),
            latent_lr: [
                env_or("LATENT_LR", 2.5e-2),
                env_or("LATENT_LR", 2.5e-2) / 10.0,
            ],
            latent_backward: if std::env::var("LB").as_deref() == Ok("contrib") {
                grasper::features::LatentBackward::Contributions
            } else {
                grasper::features::LatentBackward::FullRasterizer
            },
            ..FeatureConfig::default()
        },
        ..Table1Config::default()
    };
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
    println!("scene {} geometry {:?}", t.scene, t.geometry);
    println!("| method | mIoU | accuracy | median query ms | train s | peak MB | queries |");
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for m in &t.methods {
        match m {
            MethodOutcome::Done(r) => {
                let n = r.queries.len().max(1) as f64;
                let miou = r.queries.iter().map(|q| f64::from(q.iou)).sum::<f64>() / n;
                let acc = r.queries.iter().filter(|q| q.hit).count() as f64 / n;
                let mut qs: Vec<f64> = r.queries.iter().map(|q| q.query_seconds).collect();
                qs.sort_by(f64::total_cmp);
                let med = qs.get(qs.len() / 2).copied().unwrap_or(f64::NAN);
                println!(
                    "| {} | {miou:.3} | {acc:.3} | {:.1} | {:.1} | {:.0} | {} |",
                    r.method,
                    med * 1e3,
                    r.train_seconds,
                    r.peak_memory_bytes as f64 / 1e6,
                    r.queries.len()
                );
            }
            MethodOutcome::Failed { method, reason } => {
                println!("| {} | failed: {reason} |", method);
            }
        }
    }
    Ok(())
}
