//! Top-down grasps of every graspable object of the quick preset's scenes (closing along
//! the narrower horizontal extent of the object's bounds, pads over its upper 4.5 cm), with
//! outcome, reason and wall time per trial. `cargo run --release -p robots --example
//! preset_trials [quick|smoke|paper] [max_scenes]`.

use glam::{Mat3, Vec3};
use grasp::Grasp;
use robots::execute::{ExecConfig, execute_grasp_with};
use robots::model::RobotModel;
use scenes::Catalogue;
use scenes::catalogue::Graspability;
use scenes::generate::SceneGenConfig;
use scenes::presets::Preset;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let preset = Preset::from_name(args.get(1).map_or("quick", String::as_str)).expect("preset");
    let max_scenes: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(4);
    let catalogue = Catalogue::standard();
    let scenes = preset
        .generate(0, &SceneGenConfig::default(), &catalogue)
        .expect("scenes");
    let model = RobotModel::ur5_2f85().expect("urdf");
    let cfg = ExecConfig::default();
    let mut walls = Vec::new();
    let mut successes = 0;
    let mut trials = 0;
    for scene in scenes.iter().take(max_scenes) {
        for o in &scene.objects {
            let Some(ty) = catalogue.get(&o.type_name) else {
                continue;
            };
            if ty.graspability != Graspability::Graspable {
                continue;
            }
            let pts: Vec<Vec3> = ty
                .collision_hulls()
                .iter()
                .flatten()
                .map(|p| o.world_from_object.transform_point3(*p))
                .collect();
            let lo = pts
                .iter()
                .fold(Vec3::splat(f32::INFINITY), |a, p| a.min(*p));
            let hi = pts
                .iter()
                .fold(Vec3::splat(f32::NEG_INFINITY), |a, p| a.max(*p));
            let ext = hi - lo;
            let (closing, width) = if ext.x < ext.y {
                (Vec3::X, ext.x)
            } else {
                (Vec3::Y, ext.y)
            };
            let depth = 0.02;
            let tip_z = (hi.z - 0.045).max(lo.z + 0.005);
            let c = 0.5 * (lo + hi);
            let grasp = Grasp {
                score: 1.0,
                width_m: width,
                height_m: 0.022,
                depth_m: depth,
                rotation: Mat3::from_cols(Vec3::NEG_Z, closing, Vec3::NEG_Z.cross(closing)),
                translation: Vec3::new(c.x, c.y, tip_z + depth),
                object_id: i32::from(o.instance_id),
            };
            let out = execute_grasp_with(&model, scene, &catalogue, o.instance_id, &grasp, &cfg)
                .expect("trial");
            trials += 1;
            successes += usize::from(out.success);
            walls.push(out.wall_secs);
            println!(
                "{} #{:<2} {:<18} width {:.3} -> {:<5} {:<14} lift {:.3} slip {:.5} wall {:.3}s {}",
                scene.name,
                o.instance_id,
                o.type_name,
                width,
                out.success,
                out.failure.map(|f| format!("{f:?}")).unwrap_or_default(),
                out.lift_height_m,
                out.slip_m,
                out.wall_secs,
                out.detail
            );
        }
    }
    walls.sort_by(f64::total_cmp);
    if !walls.is_empty() {
        println!(
            "{successes}/{trials} successes; wall median {:.3} s, max {:.3} s",
            walls[walls.len() / 2],
            walls[walls.len() - 1]
        );
    }
}
