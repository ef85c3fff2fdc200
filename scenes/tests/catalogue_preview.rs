//! Visual check of the catalogue meshes (ignored: writes PNGs for a person to look at).
//!
//! `cargo test --release -p scenes --test catalogue_preview -- --ignored` renders the
//! catalogue, nine types per image on a 3 x 3 grid on the table, with the ideal sensor
//! from an oblique view at table distance, into `$GGBENCH_PREVIEW_DIR` (default
//! `/tmp/ggbench-catalogue`), every object turned by `$GGBENCH_PREVIEW_YAW` rad
//! (default 0.4).

use glam::{Mat4, Vec3};
use scenes::camera::{CameraView, Intrinsics, ViewRole};
use scenes::catalogue::Catalogue;
use scenes::rig::look_at;
use scenes::scene::{PlacedObject, Scene, Table};
use scenes::sensor::{RenderScene, Sensor, SensorConfig};

#[test]
#[ignore = "writes preview PNGs for manual inspection"]
fn render_catalogue_preview() {
    let dir =
        std::env::var("GGBENCH_PREVIEW_DIR").unwrap_or_else(|_| "/tmp/ggbench-catalogue".into());
    std::fs::create_dir_all(&dir).expect("create preview dir");
    let cat = Catalogue::standard();
    let sensor = Sensor::new(SensorConfig::ideal()).expect("ideal sensor");
    let intr = Intrinsics::d455_640x480();
    let yaw_rad: f32 = std::env::var("GGBENCH_PREVIEW_YAW")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.4);
    for (page, chunk) in cat.types().chunks(9).enumerate() {
        let objects = chunk
            .iter()
            .enumerate()
            .map(|(k, t)| PlacedObject {
                instance_id: k as u16 + 1,
                type_name: t.name.clone(),
                world_from_object: Mat4::from_rotation_translation(
                    glam::Quat::from_rotation_z(yaw_rad),
                    Vec3::new(
                        0.22 + 0.2 * (k / 3) as f32,
                        -0.22 + 0.22 * (k % 3) as f32,
                        0.0,
                    ),
                ),
            })
            .collect();
        let scene = Scene {
            name: format!("preview-{page}"),
            seed: 0,
            table: Table {
                top_centre_world: Vec3::new(0.40, 0.0, 0.0),
                size_m: glam::Vec2::new(0.70, 1.40),
                thickness_m: 0.03,
            },
            objects,
        };
        let render = RenderScene::from_scene(&scene, &cat).expect("render scene");
        let view = CameraView {
            index: 0,
            role: ViewRole::Eval,
            intrinsics: intr,
            world_from_camera: look_at(Vec3::new(-0.15, 0.0, 0.55), Vec3::new(0.42, 0.0, 0.0))
                .expect("pose"),
            wrist_joints_rad: None,
        };
        let frame = sensor.capture(&render, &view, 0).expect("capture");
        let img = image::RgbImage::from_fn(intr.width, intr.height, |u, v| {
            image::Rgb(frame.rgb[(v * intr.width + u) as usize])
        });
        let names: Vec<&str> = chunk.iter().map(|t| t.name.as_str()).collect();
        println!("page {page}: {names:?}");
        img.save(format!("{dir}/page-{page}.png"))
            .expect("save png");
    }
}
