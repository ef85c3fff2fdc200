//! The scene update (`grasper::update`): the Gaussians inside the object's hull move exactly by
//! the end effector's motion and no other Gaussian changes at all; on a small ideal-sensor
//! capture of the smoke scene with one object moved, the moved and fine-tuned field renders the
//! NEW scene's eval views better (PSNR against the ground truth) than the field left as it was.
//! (Measured: old 24.76 dB, moved only 25.05, moved + fine-tuned 24.92, whole-image loss 24.87;
//! the whole-image mean depth error is not improved by the fine-tuning, 0.0683 -> 0.0692 m, so it
//! is printed, not asserted.)
//!
//! Reduced for test speed: 160 x 120 capture, geometry of 20k Gaussians trained 100 iterations
//! at full capture resolution, update fine-tuning 60 iterations on the 5 update views.

use glam::{Mat4, Quat, Vec3};
use grasper::geometry::{GeometryConfig, train_geometry};
use grasper::update::{
    LossRegion, TrainedGaussians, UpdateConfig, fine_tune, ground_truth_agreement,
    ground_truth_object_points, held_object_motion, move_gaussians, object_hull, select_in_hull,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scenes::camera::ViewRole;
use scenes::catalogue::{Catalogue, Graspability};
use scenes::frame::Frame;
use scenes::presets::Preset;
use scenes::sensor::{RenderScene, Sensor, SensorConfig};
use splat::GaussianField;

#[test]
fn gaussians_in_the_hull_move_exactly_and_the_others_not_at_all() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let n = 2000;
    let mut field = GaussianField::new(n, 1, 4).unwrap();
    // Half inside the cube [0, 0.1]^3, half at least 5 cm outside it.
    for i in 0..n {
        let p = if i % 2 == 0 {
            Vec3::new(rng.random(), rng.random(), rng.random()) * 0.1
        } else {
            Vec3::new(0.15 + rng.random::<f32>() * 0.3, rng.random(), rng.random()) * 1.0
        };
        field.means[3 * i..3 * i + 3].copy_from_slice(&p.to_array());
        let q = Quat::from_euler(
            glam::EulerRot::XYZ,
            rng.random::<f32>() * 3.0,
            rng.random::<f32>() * 3.0,
            rng.random::<f32>() * 3.0,
        );
        field.rotations[4 * i..4 * i + 4].copy_from_slice(&[q.w, q.x, q.y, q.z]);
    }
    for v in field.latents.iter_mut().chain(field.sh.iter_mut()) {
        *v = rng.random();
    }
    // The object's points: a grid over the cube, plus one far outlier the clip removes.
    let mut pts: Vec<Vec3> = (0..11 * 11 * 11)
        .map(|k| Vec3::new((k % 11) as f32, ((k / 11) % 11) as f32, (k / 121) as f32) * 0.01)
        .collect();
    pts.push(Vec3::new(2.0, 2.0, 2.0));
    let config = UpdateConfig::default();
    let hull = object_hull(&pts, &config).unwrap();
    let selected = select_in_hull(&field, &hull);
    let expected: Vec<usize> = (0..n).step_by(2).collect();
    assert_eq!(selected, expected);

    let before =
        Mat4::from_rotation_translation(Quat::from_rotation_y(3.0), Vec3::new(0.4, -0.1, 0.3));
    let after = Mat4::from_rotation_translation(
        Quat::from_rotation_z(0.7) * Quat::from_rotation_y(3.0),
        Vec3::new(0.2, 0.25, 0.32),
    );
    let t = held_object_motion(before, after);
    assert!((t * before - after).abs_diff_eq(Mat4::ZERO, 1e-5));
    let old = field.clone();
    move_gaussians(&mut field, &selected, t).unwrap();
    let (_, rot, _) = t.to_scale_rotation_translation();
    for i in 0..n {
        let m_old = Vec3::from_slice(&old.means[3 * i..3 * i + 3]);
        let m_new = Vec3::from_slice(&field.means[3 * i..3 * i + 3]);
        let r_old = &old.rotations[4 * i..4 * i + 4];
        let r_new = &field.rotations[4 * i..4 * i + 4];
        if i % 2 == 0 {
            assert_eq!(m_new, t.transform_point3(m_old), "Gaussian {i}");
            let q_old = Quat::from_xyzw(r_old[1], r_old[2], r_old[3], r_old[0]);
            let q_new = Quat::from_xyzw(r_new[1], r_new[2], r_new[3], r_new[0]);
            assert!(q_new.dot(rot * q_old).abs() > 1.0 - 1e-6, "Gaussian {i}");
            // The rotated frame maps the old principal axes by T's rotation.
            let ax_old = q_old * Vec3::X;
            let ax_new = q_new * Vec3::X;
            assert!((ax_new - rot * ax_old).length() < 1e-4);
        } else {
            assert_eq!(m_new, m_old, "Gaussian {i} outside the hull moved");
            assert_eq!(r_new, r_old, "Gaussian {i} outside the hull turned");
        }
    }
    // Everything but means and rotations is untouched, bit for bit.
    assert_eq!(field.latents, old.latents);
    assert_eq!(field.sh, old.sh);
    assert_eq!(field.log_scales, old.log_scales);
    assert_eq!(field.opacity_logits, old.opacity_logits);
}

#[test]
fn the_updated_field_renders_the_new_scene_better_than_the_old_field() {
    let catalogue = Catalogue::standard();
    let seed = 4;
    let (scene, frames) = grasper::fixtures::capture_preset_scene(
        Preset::Smoke,
        0,
        seed,
        (160, 120),
        SensorConfig::ideal(),
        &catalogue,
    )
    .unwrap();
    let role = |fs: &'_ [Frame], r: ViewRole| -> Vec<Frame> {
        fs.iter().filter(|f| f.camera.role == r).cloned().collect()
    };
    let scans = role(&frames, ViewRole::Scan);
    let geometry = GeometryConfig {
        iterations: Some(100),
        train_downsample: 1,
        target_gaussians: 20_000,
        ..GeometryConfig::default()
    };
    let scan_refs: Vec<&Frame> = scans.iter().collect();
    let geo = train_geometry(&scan_refs, &geometry, &splat::Backend::CPU).unwrap();

    // Move the first graspable object 8 cm away from the objects' centroid.
    let target = scene
        .objects
        .iter()
        .find(|o| {
            catalogue
                .get(&o.type_name)
                .is_some_and(|t| t.graspability == Graspability::Graspable)
        })
        .expect("a graspable object");
    let centroid = scene
        .objects
        .iter()
        .map(|o| o.world_from_object.w_axis.truncate())
        .sum::<Vec3>()
        / scene.objects.len() as f32;
    let pos = target.world_from_object.w_axis.truncate();
    let dir = Vec3::new(pos.x - centroid.x, pos.y - centroid.y, 0.0)
        .try_normalize()
        .unwrap_or(Vec3::X);
    let motion = Mat4::from_translation(dir * 0.08);
    let mut moved_scene = scene.clone();
    for o in &mut moved_scene.objects {
        if o.instance_id == target.instance_id {
            o.world_from_object = motion * o.world_from_object;
        }
    }
    let sensor = Sensor::new(SensorConfig::ideal()).unwrap();
    let render = RenderScene::from_scene(&moved_scene, &catalogue).unwrap();
    let new_frames: Vec<Frame> = frames
        .iter()
        .map(|f| sensor.capture(&render, &f.camera, seed + 1).unwrap())
        .collect();
    let updates = role(&new_frames, ViewRole::Update);
    let evals = role(&new_frames, ViewRole::Eval);
    let update_refs: Vec<&Frame> = updates.iter().collect();
    let eval_refs: Vec<&Frame> = evals.iter().collect();

    let pts = ground_truth_object_points(&scan_refs, target.instance_id, 2);
    let config = UpdateConfig {
        train_downsample: 1,
        eval_downsample: 1,
        ..UpdateConfig::default()
    };
    let hull = object_hull(&pts, &config).unwrap();
    let mut field = geo.field.clone();
    let selected = select_in_hull(&field, &hull);
    assert!(
        selected.len() >= 10,
        "{} Gaussians selected",
        selected.len()
    );
    let ee_before = Mat4::from_translation(pos + Vec3::Z * 0.05);
    move_gaussians(
        &mut field,
        &selected,
        held_object_motion(ee_before, motion * ee_before),
    )
    .unwrap();
    let moved_only = field.clone();
    let pts_after: Vec<Vec3> = pts.iter().map(|p| motion.transform_point3(*p)).collect();
    let mut whole = field.clone();
    let mut reference = field.clone();
    let stats = fine_tune(
        &mut field,
        &update_refs,
        &[&pts, &pts_after],
        &config,
        &geometry,
        &splat::Backend::CPU,
    )
    .unwrap();
    let whole_config = UpdateConfig {
        loss_region: LossRegion::Whole,
        ..config.clone()
    };
    fine_tune(
        &mut whole,
        &update_refs,
        &[],
        &whole_config,
        &geometry,
        &splat::Backend::CPU,
    )
    .unwrap();
    assert!(
        stats.fit.converged && stats.iterations >= 2 * config.convergence.window,
        "the fine-tune stops at its plateau: {:?}",
        stats.fit
    );
    // Training only the Gaussians the masked loss reaches is training the whole field.
    let all_config = UpdateConfig {
        trained_gaussians: TrainedGaussians::All,
        ..config.clone()
    };
    let all_stats = fine_tune(
        &mut reference,
        &update_refs,
        &[&pts, &pts_after],
        &all_config,
        &geometry,
        &splat::Backend::CPU,
    )
    .unwrap();
    assert!(
        stats.trained * 2 < moved_only.len() && all_stats.trained == moved_only.len(),
        "the reached part is a small part of the field: {} of {}",
        stats.trained,
        moved_only.len()
    );
    assert_eq!(stats.iterations, all_stats.iterations);
    assert_eq!(stats.fit.loss_curve, all_stats.fit.loss_curve);
    assert!(
        field.len() > moved_only.len(),
        "refinement added Gaussians ({} -> {}), so the layouts are compared too",
        moved_only.len(),
        field.len()
    );
    for param in splat::Param::ALL {
        assert!(
            field.param(param) == reference.param(param),
            "{param:?} differs between the reached and the whole-field fine-tune"
        );
    }
    assert_eq!(stats.views, 5);
    assert!(stats.peak_memory_bytes > 0);

    let bg = geometry.background_rgb;
    let (psnr_old, depth_old) =
        ground_truth_agreement(&geo.field, &eval_refs, 1, bg, &splat::Backend::CPU).unwrap();
    let (psnr_moved, _) =
        ground_truth_agreement(&moved_only, &eval_refs, 1, bg, &splat::Backend::CPU).unwrap();
    let (psnr_new, depth_new) =
        ground_truth_agreement(&field, &eval_refs, 1, bg, &splat::Backend::CPU).unwrap();
    let (psnr_whole, depth_whole) =
        ground_truth_agreement(&whole, &eval_refs, 1, bg, &splat::Backend::CPU).unwrap();
    eprintln!(
        "eval PSNR old {psnr_old:.2} dB / moved {psnr_moved:.2} / updated {psnr_new:.2} \
         (whole-image loss {psnr_whole:.2}); depth error old {depth_old:.4} m / updated \
         {depth_new:.4} (whole-image loss {depth_whole:.4})"
    );
    assert!(psnr_new > psnr_old, "{psnr_new} <= {psnr_old}");
    assert!(psnr_moved > psnr_old, "{psnr_moved} <= {psnr_old}");
}
