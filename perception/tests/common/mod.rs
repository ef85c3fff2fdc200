//! Test fixtures: hand-painted frames, a small hand-built vocabulary, and rendered scenes
//! (objects of the standard catalogue placed upright on the table, captured by the scenes
//! sensor from the standard rig).
#![allow(dead_code)]

use glam::{Mat4, Vec2, Vec3};
use perception::{ObjectInfo, SceneContext, TypeEntry, Vocabulary};
use rand::Rng as _;
use scenes::camera::{CameraView, Intrinsics, ViewRole};
use scenes::{Catalogue, Frame, PlacedObject, Scene, Table};

pub fn entry(
    name: &str,
    synonyms: &[&str],
    category: &str,
    colours: &[&str],
    materials: &[&str],
) -> TypeEntry {
    TypeEntry {
        name: name.into(),
        synonyms: synonyms.iter().map(|s| s.to_string()).collect(),
        category_word: category.into(),
        colour_words: colours.iter().map(|s| s.to_string()).collect(),
        material_words: materials.iter().map(|s| s.to_string()).collect(),
        size_m: Vec3::new(0.08, 0.08, 0.08),
    }
}

/// A ten-type vocabulary written by hand (independent of the catalogue).
pub fn small_vocabulary() -> Vocabulary {
    Vocabulary::from_entries(vec![
        entry("apple", &["red apple"], "fruit", &["red", "green"], &[]),
        entry("orange", &["mandarin"], "fruit", &["orange"], &[]),
        entry("peach", &[], "fruit", &["pink", "orange"], &[]),
        entry("banana", &[], "fruit", &["yellow"], &[]),
        entry(
            "mug",
            &["coffee mug"],
            "tableware",
            &["white"],
            &["ceramic"],
        ),
        entry("cup", &["paper cup"], "tableware", &["white"], &["paper"]),
        entry("bowl", &[], "tableware", &["blue"], &["ceramic"]),
        entry("fork", &[], "tableware", &["silver"], &["metal"]),
        entry("knife", &[], "tableware", &["silver"], &["metal"]),
        entry("stapler", &[], "office supply", &["black"], &["plastic"]),
    ])
}

/// A frame of the given size with axis-aligned painted rectangles `(instance, u0, v0, u1, v1)`
/// (later rectangles cover earlier ones). Normals zero, camera at the origin.
pub fn painted_frame(
    width: u32,
    height: u32,
    view: u32,
    rects: &[(u16, u32, u32, u32, u32)],
) -> Frame {
    let n = (width * height) as usize;
    let mut instance = vec![0u16; n];
    for &(id, u0, v0, u1, v1) in rects {
        for v in v0..v1.min(height) {
            for u in u0..u1.min(width) {
                instance[(v * width + u) as usize] = id;
            }
        }
    }
    Frame {
        camera: CameraView {
            index: view,
            role: ViewRole::Scan,
            intrinsics: Intrinsics::d455_640x480().scaled_to(width, height),
            world_from_camera: Mat4::IDENTITY,
            wrist_joints_rad: None,
        },
        rgb: vec![[128, 128, 128]; n],
        depth_m: vec![1.0; n],
        gt_depth_m: vec![1.0; n],
        instance,
        normal_world: vec![Vec3::ZERO; n],
    }
}

/// A scene context of the given `(instance, type name)` pairs (no poses: visibility 1).
pub fn context(vocabulary: &Vocabulary, scene_index: u64, objects: &[(u16, &str)]) -> SceneContext {
    SceneContext {
        scene_index,
        objects: objects
            .iter()
            .map(|&(id, name)| ObjectInfo {
                instance_id: id,
                type_index: vocabulary.index_of(name).expect("type in vocabulary"),
                world_from_object: None,
                size_m: None,
            })
            .collect(),
    }
}

/// Places `n` distinct catalogue types upright, with random yaw, without overlap, in the
/// region the rig looks at. Light clutter: footprints may come within 5 mm.
pub fn fixture_scene(catalogue: &Catalogue, seed: u64, scene_index: u64, n: usize) -> Scene {
    let mut rng = scenes::rng::rng_for(seed, "perception-fixture", &[scene_index]);
    let types = catalogue.types();
    let mut chosen: Vec<usize> = Vec::new();
    while chosen.len() < n.min(types.len()) {
        let i = rng.random_range(0..types.len());
        if !chosen.contains(&i) {
            chosen.push(i);
        }
    }
    let mut placed: Vec<(Vec2, f32)> = Vec::new();
    let mut objects = Vec::new();
    for (k, &ti) in chosen.iter().enumerate() {
        let t = &types[ti];
        let radius = 0.5
            * t.size_m
                .x
                .hypot(t.size_m.y)
                .min(t.size_m.x.max(t.size_m.y) * 1.2);
        for _ in 0..400 {
            let p = Vec2::new(rng.random_range(0.28..0.62), rng.random_range(-0.22..0.22));
            if placed
                .iter()
                .all(|(q, r)| p.distance(*q) > radius + r + 0.005)
            {
                placed.push((p, radius));
                let yaw: f32 = rng.random_range(0.0..std::f32::consts::TAU);
                objects.push(PlacedObject {
                    instance_id: k as u16 + 1,
                    type_name: t.name.clone(),
                    world_from_object: Mat4::from_translation(p.extend(0.0))
                        * Mat4::from_rotation_z(yaw),
                });
                break;
            }
        }
    }
    Scene {
        name: format!("perception-fixture-{scene_index:02}"),
        seed,
        table: Table {
            top_centre_world: Vec3::new(0.40, 0.0, 0.0),
            size_m: Vec2::new(0.70, 1.40),
            thickness_m: 0.03,
        },
        objects,
    }
}

/// Renders the first `views` scan views of a scene with the ideal sensor.
pub fn render(
    scene: &Scene,
    catalogue: &Catalogue,
    width: u32,
    height: u32,
    views: usize,
    seed: u64,
) -> Vec<Frame> {
    let intr = Intrinsics::d455_640x480().scaled_to(width, height);
    let cams: Vec<CameraView> = scenes::rig::standard_views(intr, seed)
        .expect("standard rig")
        .into_iter()
        .filter(|v| v.role == ViewRole::Scan)
        .take(views)
        .collect();
    let render_scene =
        scenes::sensor::RenderScene::from_scene(scene, catalogue).expect("render scene");
    let sensor =
        scenes::sensor::Sensor::new(scenes::sensor::SensorConfig::ideal()).expect("sensor");
    sensor
        .capture_all(&render_scene, &cams, seed)
        .expect("capture")
}

/// Renders a scene's scan views as the benchmark harness captures them: the rig aimed at the
/// scene's objects (`RigConfig::for_objects`), the ideal sensor.
pub fn render_for_objects(
    scene: &Scene,
    catalogue: &Catalogue,
    width: u32,
    height: u32,
    seed: u64,
) -> Vec<Frame> {
    let intr = Intrinsics::d455_640x480().scaled_to(width, height);
    let positions: Vec<Vec3> = scene
        .objects
        .iter()
        .map(|o| o.world_from_object.w_axis.truncate())
        .collect();
    let cams: Vec<CameraView> =
        scenes::rig::RigConfig::for_objects(&positions, scenes::rig::fov_y_rad(&intr))
            .views(intr, seed)
            .expect("rig aimed at the objects")
            .into_iter()
            .filter(|v| v.role == ViewRole::Scan)
            .collect();
    let render_scene =
        scenes::sensor::RenderScene::from_scene(scene, catalogue).expect("render scene");
    let sensor =
        scenes::sensor::Sensor::new(scenes::sensor::SensorConfig::ideal()).expect("sensor");
    sensor
        .capture_all(&render_scene, &cams, seed)
        .expect("capture")
}
