//! How well the feature stage fits in a CPU budget: one geometry, several feature settings,
//! each printed with its final distillation loss and Table I numbers on the eval views.
//!
//! `cargo run --release -p grasper --example feature_fit -- PRESET SCENE W H IDEAL(0|1) GEO_ITERS`
//! then one line per setting on stdin: `ITERS LATENT_LR DECODER_LR CONTRASTIVE_WEIGHT VARIANT [LATENT_INIT] [DISTILL_PIXELS] [area|fixed] [full|contrib|lazy]`.
//!
//! The last field picks the latent gradient path (`FeatureConfig::latent_backward`,
//! `latent_optimizer`): `full` (default) the full rasterizer, `contrib` the contribution path with
//! dense Adam, `lazy` the contribution path with row-sparse Adam.

use std::io::BufRead as _;

use grasper::eval::{MethodOutcome, Table1Config, table1_scene};
use grasper::features::{FeatureConfig, LatentBackward, LatentOptimizer};
use grasper::fixtures::{Fidelity, capture_with_models};
use grasper::geometry::GeometryConfig;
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
    let seed = 11;
    let catalogue = Catalogue::standard();
    let fidelity = if ideal {
        Fidelity::Ideal
    } else {
        Fidelity::Realistic
    };
    let (scene, frames, models) =
        capture_with_models(preset, scene_i, seed, (w, h), fidelity, &catalogue)?;
    let geometry = GeometryConfig {
        iterations: Some(get(5, "150").parse()?),
        train_downsample: 2,
        target_gaussians: 60_000,
        ..GeometryConfig::default()
    };
    for line in std::io::stdin().lock().lines() {
        let line = line?;
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() < 5 {
            continue;
        }
        let latent_lr: f32 = f[1].parse()?;
        let decoder_lr: f32 = f[2].parse()?;
        let features = FeatureConfig {
            iterations: Some(f[0].parse()?),
            latent_lr: [latent_lr, latent_lr / 10.0],
            decoder_lr: [decoder_lr, decoder_lr / 20.0],
            contrastive_weight: f[3].parse()?,
            latent_init: f.get(5).map_or(Ok(0.05), |x| x.parse())?,
            distill_pixels: f.get(6).map_or(Ok(1000), |x| x.parse())?,
            pair_sampling: match f.get(7).copied() {
                Some("fixed") => grasper::features::PairSampling::FixedPerMask,
                _ => grasper::features::PairSampling::AreaProportional,
            },
            latent_backward: match f.get(8).copied() {
                Some("contrib" | "lazy") => LatentBackward::Contributions,
                _ => LatentBackward::FullRasterizer,
            },
            latent_optimizer: match f.get(8).copied() {
                Some("lazy") => LatentOptimizer::RowSparseAdam,
                _ => LatentOptimizer::DenseAdam,
            },
            ..FeatureConfig::default()
        };
        let method = MethodRegistry::builtin()
            .check(f[4])
            .map_err(|e| e.to_string())?
            .clone();
        let config = Table1Config {
            geometry: geometry.clone(),
            features,
            ..Table1Config::default()
        };
        let t = table1_scene(
            &scene,
            scene_i as u64,
            &frames,
            &models,
            &[method],
            &config,
            seed,
            &splat::Backend::CPU,
        )?;
        for m in &t.methods {
            if let MethodOutcome::Done(r) = m {
                let n = r.queries.len().max(1) as f64;
                let miou = r.queries.iter().map(|q| f64::from(q.iou)).sum::<f64>() / n;
                let acc = r.queries.iter().filter(|q| q.hit).count() as f64 / n;
                let maxrel = r
                    .queries
                    .iter()
                    .map(|q| f64::from(q.max_relevance))
                    .sum::<f64>()
                    / n;
                println!(
                    "{line} | mIoU {miou:.3} acc {acc:.3} mean max relevance {maxrel:.3} feat s {:.1} | {:?}",
                    r.feature_seconds, r.training
                );
            }
        }
    }
    Ok(())
}
