//! Writes mask-vs-ground-truth images of `ours` on the smoke scene (ideal models) to /tmp:
//! green = both, red = predicted only, blue = ground truth only, grey = rendered alpha.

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
use splat::{Channel, ChannelSet, CpuRasterizer, Rasterizer};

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
            iterations: 150,
            train_downsample: 2,
            target_gaussians: 60_000,
            seed: 11,
            ..GeometryConfig::default()
        },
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
        })
        .collect();
    let (ff, _) = train_features(
        &geo.field,
        &sup,
        FeatureVariant::Ours,
        &FeatureConfig {
            iterations: 150,
            seed: 11,
            ..FeatureConfig::default()
        },
    )?;
    let engine = QueryEngine::new(&ff, &models.text, QueryConfig::default())?;
    let eval = frames
        .iter()
        .find(|f| f.camera.role == ViewRole::Eval)
        .expect("eval");
    let cam = camera_of(&eval.camera);
    let cache = engine.view_cache(&cam)?;
    let (rgb, _) =
        CpuRasterizer::default().forward(&ff.field, &cam, ChannelSet::NONE.with(Channel::Rgb))?;
    for o in &scene.objects {
        let out = engine.query(&cache, &o.type_name)?;
        let mut img = image::RgbImage::new(cam.width, cam.height);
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
