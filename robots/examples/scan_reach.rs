//! Which of the 16 scan views of every scene of a preset (the rig aimed at the scene's
//! objects, `RigConfig::for_objects`, as `bench scenes` builds it) the UR5 can reach as
//! wrist-camera poses without touching the table or an object.
//! `cargo run --release -p robots --example scan_reach [paper|quick|smoke] [max_reach_m]`
//! (the optional second argument overrides the rig's `max_reach_m`, default 0.85).
//! Then the same for the views `bench` captures (`RigConfig::reachable_views`): how many scan
//! and update views kept their nominal pose, how far the others moved, and whether every view
//! found a reachable pose.

use robots::execute::ExecConfig;
use robots::model::RobotModel;
use robots::reach::{WristReach, view_reachability};
use scenes::generate::SceneGenConfig;
use scenes::presets::Preset;
use scenes::rig::{RigConfig, fov_y_rad};
use scenes::{Catalogue, Intrinsics, ViewRole};

fn main() {
    let name = std::env::args().nth(1).unwrap_or_else(|| "paper".into());
    let preset = Preset::from_name(&name).expect("preset");
    let max_reach_m: Option<f32> = std::env::args().nth(2).and_then(|s| s.parse().ok());
    let catalogue = Catalogue::standard();
    let scenes = preset
        .generate(0, &SceneGenConfig::default(), &catalogue)
        .expect("scenes");
    let model = RobotModel::ur5_2f85().expect("urdf");
    let cfg = ExecConfig::default();
    let intrinsics = Intrinsics::d455_640x480();
    let (mut total, mut reachable) = (0, 0);
    let (mut arm_views, mut kept, mut moved_m, mut failed) = (0usize, 0usize, Vec::new(), 0usize);
    for scene in &scenes {
        let positions: Vec<_> = scene
            .objects
            .iter()
            .map(|o| o.world_from_object.w_axis.truncate())
            .collect();
        let mut rig = RigConfig::for_objects(&positions, fov_y_rad(&intrinsics));
        if let Some(r) = max_reach_m {
            rig.max_reach_m = r;
        }
        let views = match rig.views(intrinsics, scene.seed) {
            Ok(v) => v,
            Err(e) => {
                println!("{}: rig refused: {e}", scene.name);
                continue;
            }
        };
        let wrist = WristReach::new(&model, scene, &catalogue, &cfg);
        match rig.reachable_views(intrinsics, scene.seed, &|v| wrist.joints(v)) {
            Ok(placed) => {
                for (p, v) in placed.iter().zip(&views) {
                    if p.role == ViewRole::Eval {
                        continue;
                    }
                    arm_views += 1;
                    let d = (p.centre_world() - v.centre_world()).length();
                    if d == 0.0 {
                        kept += 1;
                    } else {
                        moved_m.push(d);
                    }
                }
            }
            Err(e) => {
                failed += 1;
                println!("{}: no reachable views: {e}", scene.name);
            }
        }
        let views: Vec<_> = views
            .into_iter()
            .filter(|v| v.role == ViewRole::Scan)
            .collect();
        let reach = view_reachability(&model, scene, &catalogue, &views, &cfg);
        let bad: Vec<String> = reach
            .iter()
            .filter(|r| !r.is_reachable())
            .map(|r| {
                format!(
                    "{}: {}",
                    r.view,
                    r.collision
                        .clone()
                        .unwrap_or_else(|| "no IK solution".into())
                )
            })
            .collect();
        if std::env::var_os("SCAN_REACH_DEBUG").is_some() {
            for (r, v) in reach.iter().zip(&views) {
                if !r.is_reachable() {
                    let m = v.world_from_camera;
                    println!(
                        "  view {} eye {:?} looking {:?}",
                        r.view,
                        m.w_axis.truncate(),
                        m.z_axis.truncate()
                    );
                }
            }
        }
        total += reach.len();
        reachable += reach.len() - bad.len();
        println!(
            "{}: {}/{} reachable {:?}",
            scene.name,
            reach.len() - bad.len(),
            reach.len(),
            bad
        );
    }
    println!(
        "{name} (max_reach_m {max_reach_m:?}): {reachable}/{total} scan views reachable as wrist-camera poses"
    );
    moved_m.sort_by(f32::total_cmp);
    let median = moved_m.get(moved_m.len() / 2).copied().unwrap_or(0.0);
    let max = moved_m.last().copied().unwrap_or(0.0);
    println!(
        "reachable_views: {kept}/{arm_views} scan+update views at their nominal pose, {} moved \
         (camera moved median {:.3} m, max {:.3} m); {failed} scenes without a reachable pose \
         for some view",
        moved_m.len(),
        median,
        max
    );
}
