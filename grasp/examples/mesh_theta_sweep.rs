//! Sweep of the normal filter's `theta_thre` on training seeds (1000+), never the evaluation
//! seeds, with MESH normals: a check of the filter's geometry alone, not the source of the
//! default (that is `harness`'s `theta_sweep` example, on the pipeline's own rendered normals
//! and the simulated robot).
//!
//! For every graspable object of the quick preset's scenes at run seeds 1000..1000+N: sample a
//! noisy object cloud (1 mm position noise, normals perturbed by ~8.5 degrees, visible
//! surfaces only) and a scene cloud (all objects plus the table around them) from the
//! ground-truth meshes, run the proposal generator, then the filter at each threshold, and
//! score the chosen grasp by the analytic two-contact force-closure check on the TRUE mesh
//! (contacts where the closing line meets the mesh, face normals, mu = the type's friction).
//! That check is a proxy for execution (no arm, no dynamics): it says whether the chosen
//! grasp line is frictionally sound on the real surface.
//!
//! It also writes `mesh_theta_sweep_fig5.png` (into `out/`, ignored by git, or the folder given
//! as the second argument): one object of the first scene seen by an ideal camera, with the top
//! five proposals coloured by score, rejected ones dashed and crossed, the chosen one thick,
//! and the estimated contact normals in blue (the paper's Fig. 5).
//!
//! Run: `cargo run --release -p grasp --example mesh_theta_sweep -- [N_SEEDS] [OUT_DIR]` (default 10).

#[path = "support/mod.rs"]
mod support;

use glam::Vec3;
use grasp::analytic::grasp_force_closure_on_mesh;
use grasp::draw::{Pinhole, draw_proposals, save_png};
use grasp::filter::Fallback;
use grasp::{FilterConfig, ProposalConfig, Selection, normal_filter, propose};
use scenes::catalogue::Graspability;
use scenes::generate::SceneGenConfig;
use scenes::presets::Preset;
use scenes::sensor::{RenderScene, Sensor, SensorConfig};
use scenes::{CameraView, Catalogue, Intrinsics, ViewRole};

const THETAS_DEG: [f32; 12] = [
    5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0, 60.0, 75.0, 90.0, 180.0,
];

#[derive(Default, Clone, Copy)]
struct Row {
    objects: usize,
    feasible_found: usize,
    chosen_closes: usize,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n_seeds: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(10);
    let catalogue = Catalogue::standard();
    let gen_config = SceneGenConfig::default();
    let proposal_config = ProposalConfig::default();
    let noise = support::CloudNoise::default();
    let mut rows = [Row::default(); THETAS_DEG.len()];
    let mut no_filter = Row::default();
    let mut any_closes = 0usize;
    let mut no_proposal = 0usize;
    let mut objects_seen = 0usize;
    let mut figure_done = false;
    let out_dir = std::path::PathBuf::from(std::env::args().nth(2).unwrap_or_else(|| "out".into()));
    std::fs::create_dir_all(&out_dir)?;
    let start = std::time::Instant::now();
    for run_seed in 1000..1000 + n_seeds {
        let scenes = Preset::Quick.generate(run_seed, &gen_config, &catalogue)?;
        for (si, scene) in scenes.iter().enumerate() {
            let (objects, scene_points) =
                support::scene_clouds(scene, &catalogue, &noise, run_seed * 100 + si as u64);
            for obj in &objects {
                let graspable = catalogue
                    .get(&obj.type_name)
                    .is_some_and(|t| t.graspability == Graspability::Graspable);
                if !graspable {
                    continue;
                }
                objects_seen += 1;
                let seed = run_seed * 10_000 + si as u64 * 100 + obj.instance_id as u64;
                let props = match propose(
                    &obj.object,
                    &scene_points,
                    &obj.object_box,
                    obj.instance_id as i32,
                    &proposal_config,
                    seed,
                ) {
                    Ok(p) => p,
                    Err(e) => {
                        println!(
                            "no proposal: seed {run_seed} scene {si} {}: {e}",
                            obj.type_name
                        );
                        no_proposal += 1;
                        continue;
                    }
                };
                let closes: Vec<bool> = props
                    .grasps
                    .iter()
                    .map(|g| grasp_force_closure_on_mesh(&obj.mesh, g, obj.friction))
                    .collect();
                any_closes += closes.iter().any(|c| *c) as usize;
                no_filter.objects += 1;
                no_filter.chosen_closes += closes[0] as usize;
                if !figure_done {
                    let cfg = FilterConfig::default();
                    let out = normal_filter(&props.grasps, &obj.object.points, &obj.object, &cfg)?;
                    let target = 0.5 * (obj.object_box.min + obj.object_box.max);
                    let eye = target + Vec3::new(-0.16, 0.09, 0.2);
                    let view = CameraView {
                        index: 0,
                        role: ViewRole::Eval,
                        intrinsics: Intrinsics::d455_640x480(),
                        world_from_camera: scenes::rig::look_at(eye, target)?,
                        wrist_joints_rad: None,
                    };
                    let frame = Sensor::new(SensorConfig::ideal())?.capture(
                        &RenderScene::from_scene(scene, &catalogue)?,
                        &view,
                        0,
                    )?;
                    let (w, h) = (view.intrinsics.width, view.intrinsics.height);
                    let mut image = image::RgbImage::from_fn(w, h, |x, y| {
                        image::Rgb(frame.rgb[(y * w + x) as usize])
                    });
                    let camera = Pinhole {
                        fx: view.intrinsics.fx,
                        fy: view.intrinsics.fy,
                        cx: view.intrinsics.cx,
                        cy: view.intrinsics.cy,
                        camera_from_world: view.camera_from_world(),
                    };
                    draw_proposals(
                        &mut image,
                        &camera,
                        &props.grasps,
                        Some(&out.verdicts),
                        out.selection.index(),
                        5,
                        &proposal_config.gripper,
                    );
                    let path = out_dir.join("mesh_theta_sweep_fig5.png");
                    save_png(&image, &path)?;
                    println!(
                        "wrote {} ({}, {:?})",
                        path.display(),
                        obj.type_name,
                        out.selection
                    );
                    figure_done = true;
                }
                for (row, theta) in rows.iter_mut().zip(THETAS_DEG) {
                    let cfg = FilterConfig {
                        theta_thre_rad: theta.to_radians(),
                        fallback: Fallback::BestScore,
                        ..FilterConfig::default()
                    };
                    let out = normal_filter(&props.grasps, &obj.object.points, &obj.object, &cfg)?;
                    row.objects += 1;
                    row.feasible_found +=
                        matches!(out.selection, Selection::Feasible { .. }) as usize;
                    if let Some(i) = out.selection.index() {
                        row.chosen_closes += closes[i] as usize;
                    }
                }
            }
        }
    }
    let pct = |a: usize, b: usize| {
        if b == 0 {
            0.0
        } else {
            100.0 * a as f64 / b as f64
        }
    };
    println!(
        "training seeds 1000..{} (quick preset): {objects_seen} graspable objects, {no_proposal} without proposals, \
         {any_closes} with at least one force-closure proposal; {:.1} s",
        1000 + n_seeds - 1,
        start.elapsed().as_secs_f64()
    );
    println!(
        "| theta_thre (deg) | objects | feasible proposal found | chosen grasp in force closure (true mesh) |"
    );
    println!("| --- | --- | --- | --- |");
    println!(
        "| no filter (top score) | {} | - | {:.1}% |",
        no_filter.objects,
        pct(no_filter.chosen_closes, no_filter.objects)
    );
    let mut best = (0usize, f64::MIN);
    for (i, (row, theta)) in rows.iter().zip(THETAS_DEG).enumerate() {
        let rate = pct(row.chosen_closes, row.objects);
        println!(
            "| {theta:.0} | {} | {:.1}% | {rate:.1}% |",
            row.objects,
            pct(row.feasible_found, row.objects)
        );
        // Ties go to the larger threshold (fewer fallbacks).
        if rate >= best.1 - 1e-9 {
            best = (i, rate);
        }
    }
    println!(
        "best theta_thre: {:.0} degrees ({:.1}%)",
        THETAS_DEG[best.0], best.1
    );
    Ok(())
}
