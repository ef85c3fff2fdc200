//! Fit test: a field initialised from the depth of the 16 scan views of the `smoke` preset scene
//! (generated and settled by `scenes::presets`, rig aimed at its objects by
//! `RigConfig::for_objects`, rendered by the `scenes` sensor with the ideal model: exact depth, no
//! noise) and trained for a few hundred steps reproduces the 6 held-out eval views: PSNR above
//! 25 dB and median depth error below 5 mm. Runs at 160 x 120 with 100k Gaussians to stay fast;
//! prints the eval PSNR / depth curve every 50 steps (`--nocapture`).
//!
//! Departures from the official defaults, each measured on this scene (300 steps):
//! - [`INITIAL_OPACITY`] 0.4 instead of 0.1 and [`DEPTH_WEIGHT`] 3 instead of 1: see their docs.
//! - [`GAUSSIANS`] 100k instead of ~300k and `max_depth_m` 3 m instead of 1.2 m: the test runs
//!   at 160 x 120, and the far floor beyond the table must be initialised too or the eval views
//!   lose ~3 dB there (measured: 1.2 m gives 23.9 dB). Count matters for depth: the initial
//!   scales (mean 3-NN distance) shrink with density, and 300 steps do not flatten large
//!   Gaussians on grazing table views (measured: 50k -> 6.5 mm, 80k -> 4.4 mm, 100k -> 3.8 mm).
//! - `AdamConfig::official` (every group steps every iteration), not the official 10-step
//!   gradient accumulation of means, colours and latents: 300 steps would give them 30 updates.
//! - Everything else is official: learning rates and exponential schedules (over the 300 steps),
//!   loss 0.8 L1 + 0.2 (1 - SSIM), no densification (300 steps end before the official
//!   500-step warm-up).

use scenes::camera::{CameraView, Intrinsics, ViewRole};
use scenes::catalogue::Catalogue;
use scenes::frame::Frame;
use scenes::generate::SceneGenConfig;
use scenes::presets::Preset;
use scenes::rig::{RigConfig, fov_y_rad};
use scenes::scene::Scene;
use scenes::sensor::{RenderScene, Sensor, SensorConfig};
use splat::init::{InitConfig, RgbdView, from_rgbd};
use splat::loss::{SsimConfig, depth_l1, l1, ssim};
use splat::optim::{Adam, AdamConfig};
use splat::{Camera, Channel, ChannelSet, CpuRasterizer, Rasterizer, RenderOutput};

/// Training steps (one scan view each, in turn).
const STEPS: u32 = 300;
/// Run seed of the scene, the rig jitter and the sensor.
const SCENE_SEED: u64 = 11;
/// Number of Gaussians the depth initialisation aims for.
const GAUSSIANS: usize = 100_000;
/// Depth L1 weight. The official weight is 1 over 30k steps; this 300-step schedule needs the
/// geometry to settle 100x sooner (measured on the earlier hand-placed scene: weight 1 leaves
/// ~6-7 mm median error).
const DEPTH_WEIGHT: f32 = 3.0;
/// Initial opacity. The official 0.1 needs thousands of steps to reach opaque surfaces; with 300
/// steps the un-normalised depth `sum d alpha T` stays short of the surface (measured: 0.1 gives
/// 29 dB at 80k Gaussians but 6.7 mm median depth error on the earlier hand-placed scene).
const INITIAL_OPACITY: f32 = 0.4;

/// The smoke preset's scene for seed [`SCENE_SEED`], generated and settled by `scenes`.
fn scene(catalogue: &Catalogue) -> Scene {
    let mut scenes = Preset::Smoke
        .generate(SCENE_SEED, &SceneGenConfig::default(), catalogue)
        .expect("smoke preset");
    assert_eq!(scenes.len(), 1, "the smoke preset has one scene");
    scenes.remove(0)
}

fn camera(view: &CameraView) -> Camera {
    let i = view.intrinsics;
    Camera::from_world_from_camera(
        i.width,
        i.height,
        [i.fx, i.fy, i.cx, i.cy],
        view.world_from_camera,
    )
}

fn rgb_f32(frame: &Frame) -> Vec<f32> {
    frame
        .rgb
        .iter()
        .flat_map(|c| c.iter().map(|v| f32::from(*v) / 255.0))
        .collect()
}

fn composite(out: &RenderOutput, bg: [f32; 3]) -> Vec<f32> {
    (0..out.pixel_count)
        .flat_map(|p| (0..3).map(move |c| (p, c)))
        .map(|(p, c)| out.rgb[3 * p + c] + (1.0 - out.alpha[p]) * bg[c])
        .collect()
}

fn psnr(a: &[f32], b: &[f32]) -> f64 {
    let mse = a
        .iter()
        .zip(b)
        .map(|(x, y)| f64::from(x.clamp(0.0, 1.0) - y).powi(2))
        .sum::<f64>()
        / a.len() as f64;
    -10.0 * mse.log10()
}

fn evaluate(
    rast: &CpuRasterizer,
    field: &splat::GaussianField,
    evals: &[(Camera, Frame)],
    bg: [f32; 3],
) -> (f64, f64, f64) {
    let channels = ChannelSet::NONE.with(Channel::Rgb).with(Channel::Depth);
    let mut psnrs = Vec::new();
    let mut errors = Vec::new();
    let mut errors_norm = Vec::new();
    for (cam, frame) in evals {
        let (out, _) = rast
            .forward(field, cam, channels)
            .expect("render eval view");
        psnrs.push(psnr(&composite(&out, bg), &rgb_f32(frame)));
        for ((d, gt), a) in out.depth.iter().zip(&frame.gt_depth_m).zip(&out.alpha) {
            if *gt > 0.05 {
                errors.push((d - gt).abs());
                errors_norm.push((d / a.max(1e-6) - gt).abs());
            }
        }
    }
    errors.sort_by(f32::total_cmp);
    errors_norm.sort_by(f32::total_cmp);
    let median = errors
        .get(errors.len() / 2)
        .copied()
        .unwrap_or(f32::INFINITY);
    let median_norm = errors_norm
        .get(errors_norm.len() / 2)
        .copied()
        .unwrap_or(f32::INFINITY);
    (
        psnrs.iter().sum::<f64>() / psnrs.len() as f64,
        f64::from(median),
        f64::from(median_norm),
    )
}

#[test]
fn fit_rendered_scene_from_depth_initialisation() {
    let intrinsics = Intrinsics::d455_640x480().scaled_to(160, 120);
    let catalogue = Catalogue::standard();
    let started = std::time::Instant::now();
    let scene = scene(&catalogue);
    println!(
        "scene {}: {}",
        scene.name,
        scene
            .objects
            .iter()
            .map(|o| o.type_name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let positions: Vec<_> = scene
        .objects
        .iter()
        .map(|o| o.world_from_object.w_axis.truncate())
        .collect();
    let views = RigConfig::for_objects(&positions, fov_y_rad(&intrinsics))
        .views(intrinsics, SCENE_SEED)
        .expect("rig");
    let config = SensorConfig::ideal();
    let bg = config.background_rgb;
    let sensor = Sensor::new(config).expect("sensor");
    let render_scene = RenderScene::from_scene(&scene, &catalogue).expect("render scene");
    let frames = sensor
        .capture_all(&render_scene, &views, SCENE_SEED)
        .expect("capture");
    let scans: Vec<(Camera, Frame)> = views
        .iter()
        .zip(&frames)
        .filter(|(v, _)| v.role == ViewRole::Scan)
        .map(|(v, f)| (camera(v), f.clone()))
        .collect();
    let evals: Vec<(Camera, Frame)> = views
        .iter()
        .zip(&frames)
        .filter(|(v, _)| v.role == ViewRole::Eval)
        .map(|(v, f)| (camera(v), f.clone()))
        .collect();
    assert_eq!(scans.len(), 16, "the rig has 16 scan views");
    assert!(!evals.is_empty(), "the rig has held-out eval views");

    let rgbd: Vec<RgbdView> = scans
        .iter()
        .map(|(c, f)| RgbdView {
            width: c.width,
            height: c.height,
            intrinsics: [c.fx, c.fy, c.cx, c.cy],
            world_from_camera: c.world_from_camera(),
            rgb: f.rgb.clone(),
            depth_m: f.depth_m.clone(),
            normal_world: Vec::new(),
        })
        .collect();
    let init = InitConfig {
        target_count: GAUSSIANS,
        initial_opacity: INITIAL_OPACITY,
        max_depth_m: 3.0,
        sh_degree: 1,
        latent_dim: 8,
        ..InitConfig::default()
    };
    let mut field = from_rgbd(&rgbd, &init).expect("init");
    let rast = CpuRasterizer::default();
    let mut adam = Adam::new(AdamConfig::official(STEPS), &field);
    let channels = ChannelSet::NONE.with(Channel::Rgb).with(Channel::Depth);
    let ssim_cfg = SsimConfig::default();
    let (p0, d0, n0) = evaluate(&rast, &field, &evals, bg);
    println!(
        "{} Gaussians; step 0: eval PSNR {p0:.2} dB, median depth error {:.2} mm ({:.2} mm alpha-normalised)",
        field.len(),
        d0 * 1e3,
        n0 * 1e3
    );
    let mut curve = vec![(0, p0, d0)];
    for step in 0..STEPS {
        let (cam, frame) = &scans[step as usize % scans.len()];
        let (out, state) = rast.forward(&field, cam, channels).expect("forward");
        let target = rgb_f32(frame);
        let pred = composite(&out, bg);
        let (w, h) = (cam.width as usize, cam.height as usize);
        let g_l1 = l1(&pred, &target).expect("l1");
        let g_ssim = ssim(&pred, &target, w, h, 3, &ssim_cfg).expect("ssim");
        let g_depth = depth_l1(&out.depth, &frame.depth_m, 0.05).expect("depth");
        let mut grad = RenderOutput::zeros(out.pixel_count, channels, field.latent_dim);
        for p in 0..out.pixel_count {
            let mut g_alpha = 0.0;
            for (c, bg_c) in bg.iter().enumerate() {
                let g = 0.8 * g_l1.grad[3 * p + c] - 0.2 * g_ssim.grad[3 * p + c];
                grad.rgb[3 * p + c] = g;
                g_alpha -= g * bg_c;
            }
            grad.alpha[p] = g_alpha;
        }
        for (gd, g) in grad.depth.iter_mut().zip(&g_depth.grad) {
            *gd = DEPTH_WEIGHT * g;
        }
        let g = rast.backward(&field, &state, &grad).expect("backward");
        adam.step(&mut field, &g, step).expect("adam");
        if (step + 1) % 50 == 0 {
            let (p, d, n) = evaluate(&rast, &field, &evals, bg);
            println!(
                "step {}: eval PSNR {p:.2} dB, median depth error {:.2} mm ({:.2} mm alpha-normalised)",
                step + 1,
                d * 1e3,
                n * 1e3
            );
            curve.push((step + 1, p, d));
        }
    }
    println!("total {:.1} s", started.elapsed().as_secs_f64());
    let &(_, psnr_final, depth_final) = curve.last().expect("curve");
    assert!(
        psnr_final > 25.0,
        "eval PSNR {psnr_final:.2} dB after {STEPS} steps; curve {curve:?}"
    );
    assert!(
        depth_final < 5e-3,
        "median depth error {:.2} mm; curve {curve:?}",
        depth_final * 1e3
    );
}
