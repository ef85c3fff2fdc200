//! Writes mask-vs-ground-truth images of `ours` on the smoke scene (ideal models) to /tmp:
//! green = both, red = predicted only, blue = ground truth only, grey = rendered alpha; and
//! prints, per object on the first eval view: the relevance along a latent mix from the
//! object's interior to its surroundings, predicted-only and ground-truth-only pixels by their
//! distance to the other mask, their mean relevance, and the rendered coverage of the object's
//! own Gaussians (centre on the object's ground-truth pixels at its depth) there.
//!
//! `GEO_IT=500 DS=2 cargo run --release -p grasper --example debug_mask` (geometry iterations,
//! training downsample; defaults 150 and 2).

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
use splat::{Backend, Channel, ChannelSet, Rasterizer};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let catalogue = Catalogue::standard();
    let (scene, frames) = grasper::fixtures::capture_preset_scene(
        Preset::Smoke,
        0,
        11,
        (320, 240),
        SensorConfig::ideal(),
        &catalogue,
    )?;
    let models = SimModels2d::new(
        Vocabulary::from_catalogue(&catalogue),
        &Models2dConfig::ideal(),
        11,
    )?;
    let scans: Vec<&Frame> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Scan)
        .collect();
    let geo = train_geometry(
        &scans,
        &GeometryConfig {
            iterations: std::env::var("GEO_IT").ok().and_then(|v| v.parse().ok()),
            train_downsample: std::env::var("DS")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(2),
            target_gaussians: 60_000,
            seed: 11,
            ..GeometryConfig::default()
        },
        &Backend::CPU,
    )?;
    let ctx = SceneContext::from_scene(0, &scene, models.text.vocabulary())?;
    let outs = grasper::eval::perceive(&scans, &ctx, &models)?;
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
            iterations: Some(150),
            seed: 11,
            ..FeatureConfig::default()
        },
        &Backend::CPU,
    )?;
    let engine = QueryEngine::new(&ff, &models.text, QueryConfig::default(), &Backend::CPU)?;
    let eval = frames
        .iter()
        .find(|f| f.camera.role == ViewRole::Eval)
        .expect("eval");
    let cam = camera_of(&eval.camera);
    let cache = engine.view_cache(&cam)?;
    let (rgb, _) = Backend::CPU.forward(&ff.field, &cam, ChannelSet::NONE.with(Channel::Rgb))?;
    for o in &scene.objects {
        let out = engine.query(&cache, &o.type_name)?;
        let mut img = image::RgbImage::new(cam.width, cam.height);
        // Object coverage: render an indicator of Gaussians whose centre projects onto the
        // object's ground-truth pixels at the ground-truth depth.
        let cov = {
            let f = &ff.field;
            let n = f.means.len() / 3;
            let mut ind = vec![0f32; n];
            let mut table_near = (0usize, 0usize);
            let (grel, _) = engine.relevance_gaussians(&engine.encode(&o.type_name)?);
            for i in 0..n {
                let p = cam
                    .camera_from_world
                    .transform_point3(glam::Vec3::from_slice(&f.means[3 * i..3 * i + 3]));
                if p.z <= 0.0 {
                    continue;
                }
                let u = (cam.fx * p.x / p.z + cam.cx) as i64;
                let v = (cam.fy * p.y / p.z + cam.cy) as i64;
                if u < 0 || v < 0 || u >= cam.width as i64 || v >= cam.height as i64 {
                    continue;
                }
                let k = (v * cam.width as i64 + u) as usize;
                if (p.z - eval.depth_m[k]).abs() > 0.01 {
                    continue;
                }
                if eval.instance[k] == o.instance_id {
                    ind[i] = 1.0;
                } else {
                    let near = (-2i64..=2).any(|dy| {
                        (-2i64..=2).any(|dx| {
                            let (x, y) = (u + dx, v + dy);
                            x >= 0
                                && y >= 0
                                && x < cam.width as i64
                                && y < cam.height as i64
                                && eval.instance[(y * cam.width as i64 + x) as usize]
                                    == o.instance_id
                        })
                    });
                    if near {
                        table_near.0 += 1;
                        if grel[i] >= 0.85 {
                            table_near.1 += 1;
                        }
                    }
                }
            }
            println!(
                "{:>14} non-object Gaussians within 2 px: {} of which relevance>=0.85: {}",
                o.type_name, table_near.0, table_near.1
            );
            let scalar = splat::GaussianField {
                latents: ind,
                latent_dim: 1,
                sh_degree: f.sh_degree,
                means: f.means.clone(),
                log_scales: f.log_scales.clone(),
                rotations: f.rotations.clone(),
                opacity_logits: f.opacity_logits.clone(),
                sh: f.sh.clone(),
            };
            let (o2, _) =
                Backend::CPU.forward(&scalar, &cam, ChannelSet::NONE.with(Channel::Latent))?;
            o2.latent
        };
        if let Some(dec) = &ff.decoder {
            let (lat_img, _) =
                Backend::CPU.forward(&ff.field, &cam, ChannelSet::NONE.with(Channel::Latent))?;
            let d = ff.field.latent_dim;
            let (w, h) = (cam.width as i64, cam.height as i64);
            let inst = |x: i64, y: i64| {
                if x >= 0 && y >= 0 && x < w && y < h {
                    Some(eval.instance[(y * w + x) as usize])
                } else {
                    None
                }
            };
            let mut lo = vec![0f32; d];
            let mut lt = vec![0f32; d];
            let (mut no, mut nt) = (0f32, 0f32);
            for y in 0..h {
                for x in 0..w {
                    let k = (y * w + x) as usize;
                    let l = &lat_img.latent[k * d..(k + 1) * d];
                    let ring = |r: i64, id: u16| {
                        (-r..=r).all(|dy| {
                            (-r..=r).all(|dx| inst(x + dx, y + dy).is_none_or(|i| i == id))
                        })
                    };
                    if eval.instance[k] == o.instance_id && ring(1, o.instance_id) {
                        for j in 0..d {
                            lo[j] += l[j];
                        }
                        no += 1.0;
                    } else if eval.instance[k] != o.instance_id
                        && ring(2, eval.instance[k])
                        && !ring(5, eval.instance[k])
                        && (-5i64..=5).any(|dy| {
                            (-5i64..=5).any(|dx| inst(x + dx, y + dy) == Some(o.instance_id))
                        })
                    {
                        for j in 0..d {
                            lt[j] += l[j];
                        }
                        nt += 1.0;
                    }
                }
            }
            for j in 0..d {
                lo[j] /= no.max(1.0);
                lt[j] /= nt.max(1.0);
            }
            let q = engine.encode(&o.type_name)?;
            let canon: Vec<_> = perception::CANONICAL_PHRASES
                .iter()
                .map(|c| engine.encode(c).map(|e| e.embedding))
                .collect::<Result<_, _>>()?;
            let cosv = |a: &[f32], b: &[f32]| {
                a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>()
                    / (a.iter().map(|x| x * x).sum::<f32>().sqrt()
                        * b.iter().map(|x| x * x).sum::<f32>().sqrt())
            };
            let mut line = String::new();
            for step in 0..=10 {
                let a = step as f32 / 10.0;
                let mix: Vec<f32> = (0..d).map(|j| a * lo[j] + (1.0 - a) * lt[j]).collect();
                let (_, y) = dec.forward(&mix);
                let qc = cosv(&y, &q.embedding);
                let cc: Vec<f32> = canon.iter().map(|c| cosv(&y, c)).collect();
                line += &format!(" {a:.1}:{:.2}", grasper::query::relevance(qc, &cc, 10.0));
            }
            println!(
                "{:>14} ({no} obj px, {nt} near px) relevance along object->surround mix:{line}",
                o.type_name
            );
        }
        {
            let (w, h) = (cam.width as i64, cam.height as i64);
            let gt = |x: i64, y: i64| {
                x >= 0
                    && y >= 0
                    && x < w
                    && y < h
                    && eval.instance[(y * w + x) as usize] == o.instance_id
            };
            let pr = |x: i64, y: i64| {
                x >= 0
                    && y >= 0
                    && x < w
                    && y < h
                    && out.map.relevance[(y * w + x) as usize] >= 0.85
            };
            let (mut po, mut go, mut both) = ([0usize; 5], [0usize; 5], 0usize);
            let mut rs = [0f32; 5];
            let mut cs = [0f32; 5];
            let mut alpha_ring = [0f32; 5];
            for y in 0..h {
                for x in 0..w {
                    let (p, g) = (pr(x, y), gt(x, y));
                    if p && g {
                        both += 1;
                    }
                    let dist = |f: &dyn Fn(i64, i64) -> bool| {
                        (1..4)
                            .find(|&r| (-r..=r).any(|dy| (-r..=r).any(|dx| f(x + dx, y + dy))))
                            .unwrap_or(4)
                    };
                    if p && !g {
                        let d = dist(&gt) as usize;
                        po[d] += 1;
                        rs[d] += out.map.relevance[(y * w + x) as usize];
                        cs[d] += cov[(y * w + x) as usize];
                    }
                    if !g {
                        let d = dist(&gt) as usize;
                        if d <= 2 {
                            alpha_ring[d] += out.map.relevance[(y * w + x) as usize];
                            alpha_ring[d + 2] += 1.0;
                        }
                    }
                    if g && !p {
                        go[dist(&pr) as usize] += 1;
                    }
                }
            }
            println!(
                "{:>14} both {both:5} pred-only by dist {:?} gt-only by dist {:?} mean rel of pred-only {:?} mean rel of all non-gt at d1 {:.3} d2 {:.3}",
                o.type_name,
                &po[1..],
                &go[1..],
                (1..5)
                    .map(|d| rs[d] / po[d].max(1) as f32)
                    .collect::<Vec<_>>(),
                alpha_ring[1] / alpha_ring[3],
                alpha_ring[2] / alpha_ring[4]
            );
            println!(
                "   mean object coverage of pred-only by dist {:?}",
                (1..5)
                    .map(|d| cs[d] / po[d].max(1) as f32)
                    .collect::<Vec<_>>()
            );
        }
        for (i, r) in out.map.relevance.iter().enumerate() {
            let g = eval.instance[i] == o.instance_id;
            let p = *r >= 0.85;
            let a = (rgb.alpha[i] * 80.0) as u8;
            let c = match (p, g) {
                (true, true) => [0, 200, 0],
                (true, false) => [255, 0, 0],
                (false, true) => [0, 0, 255],
                _ => [a, a, a],
            };
            img.put_pixel(i as u32 % cam.width, i as u32 / cam.width, image::Rgb(c));
        }
        img.save(format!("/tmp/a_mask_{}.png", o.type_name.replace(' ', "_")))?;
        let mut rel = image::GrayImage::new(cam.width, cam.height);
        for (i, r) in out.map.relevance.iter().enumerate() {
            rel.put_pixel(
                i as u32 % cam.width,
                i as u32 / cam.width,
                image::Luma([(r * 255.0) as u8]),
            );
        }
        rel.save(format!("/tmp/a_rel_{}.png", o.type_name.replace(' ', "_")))?;
    }
    let mut im = image::RgbImage::new(cam.width, cam.height);
    for (i, c) in rgb.rgb.chunks(3).enumerate() {
        im.put_pixel(
            i as u32 % cam.width,
            i as u32 / cam.width,
            image::Rgb(std::array::from_fn(|k| {
                (c[k].clamp(0.0, 1.0) * 255.0) as u8
            })),
        );
    }
    im.save("/tmp/a_render.png")?;
    Ok(())
}
