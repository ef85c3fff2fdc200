//! Dataset folders: round trip, atomic writes, and clear errors for every kind of damage.

use std::fs;
use std::path::Path;

use glam::{Mat4, Vec2, Vec3};
use scenes::camera::Intrinsics;
use scenes::catalogue::{Closure, SurfaceKind, Texture};
use scenes::dataset::{
    CAMERAS_FILE, DatasetError, SCENE_FILE, WriteMode, decode_normal, encode_normal, read_scene,
    write_scene,
};
use scenes::frame::Frame;
use scenes::rig::standard_views;
use scenes::scene::{PlacedObject, Scene, Table};
use scenes::sensor::{Albedo, Material, RenderObject, RenderScene, Sensor, SensorConfig, box_mesh};

fn fixture() -> (Scene, Vec<Frame>) {
    let scene = Scene {
        name: "fixture-00".into(),
        seed: 1,
        table: Table {
            top_centre_world: Vec3::new(0.4, 0.0, 0.0),
            size_m: Vec2::new(0.7, 1.4),
            thickness_m: 0.03,
        },
        objects: vec![
            PlacedObject {
                instance_id: 1,
                type_name: "test box".into(),
                world_from_object: Mat4::from_translation(Vec3::new(0.45, 0.05, 0.0)),
            },
            PlacedObject {
                instance_id: 2,
                type_name: "test box".into(),
                world_from_object: Mat4::from_translation(Vec3::new(0.40, -0.12, 0.0)),
            },
        ],
    };
    let material = Material {
        albedo: Albedo::Textured {
            base_colour: [0.8, 0.3, 0.1],
            texture: Texture::Checker {
                cells: 4,
                colour: [0.1, 0.1, 0.1],
            },
        },
        specular: 0.2,
        surface: SurfaceKind::Diffuse,
    };
    let mesh = box_mesh(Vec3::new(0.06, 0.08, 0.1));
    let mut render = RenderScene::new(0, vec![]);
    for o in &scene.objects {
        render.objects.push(
            RenderObject::new(
                o.instance_id,
                &mesh,
                o.world_from_object,
                material,
                Closure::Watertight,
            )
            .unwrap(),
        );
    }
    let table = RenderObject::new(
        0,
        &box_mesh(Vec3::new(0.7, 1.4, 0.03)),
        Mat4::from_translation(Vec3::new(0.4, 0.0, -0.03)),
        scenes::sensor::table_material(),
        Closure::Watertight,
    )
    .unwrap();
    render.objects.push(table);
    let mut views: Vec<_> = standard_views(Intrinsics::d455_640x480().scaled_to(160, 120), 0)
        .unwrap()
        .into_iter()
        .take(4)
        .collect();
    // Two views as the arm took them (joints recorded), two without.
    views[1].wrist_joints_rad = Some([0.1, -1.2, 1.3, -1.6, -1.45, 0.25]);
    views[2].wrist_joints_rad = Some([-0.3, -1.0, 1.1, -1.7, -1.5, 3.0]);
    let frames = Sensor::new(SensorConfig::d455())
        .unwrap()
        .capture_all(&render, &views, 3)
        .unwrap();
    (scene, frames)
}

fn written() -> (tempfile::TempDir, std::path::PathBuf, Scene, Vec<Frame>) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("fixture-00");
    let (scene, frames) = fixture();
    write_scene(&dir, &scene, &frames, WriteMode::CreateNew).unwrap();
    (tmp, dir, scene, frames)
}

#[test]
fn round_trip_preserves_everything_up_to_the_png_encoding() {
    let (_tmp, dir, scene, frames) = written();
    for f in [
        "scene.json",
        "cameras.json",
        "rgb/000.png",
        "depth/003.png",
        "instance/001.png",
        "normal/002.png",
        "gt_depth/000.png",
    ] {
        assert!(dir.join(f).is_file(), "{f} written");
    }
    let back = read_scene(&dir).unwrap();
    assert_eq!(back.scene, scene);
    assert_eq!(back.frames.len(), frames.len());
    let mut object_pixels = 0;
    for (a, b) in frames.iter().zip(&back.frames) {
        assert_eq!(a.camera.index, b.camera.index);
        assert_eq!(a.camera.role, b.camera.role);
        assert_eq!(a.camera.intrinsics, b.camera.intrinsics);
        assert_eq!(
            a.camera.wrist_joints_rad, b.camera.wrist_joints_rad,
            "joints of view {} are read back exactly",
            a.camera.index
        );
        assert!(
            a.camera
                .world_from_camera
                .abs_diff_eq(b.camera.world_from_camera, 1e-6)
        );
        assert_eq!(a.rgb, b.rgb);
        assert_eq!(a.instance, b.instance);
        object_pixels += a.instance.iter().filter(|&&i| i != 0).count();
        for (x, y) in a.depth_m.iter().zip(&b.depth_m) {
            assert!(
                (x - y).abs() < 1e-6,
                "measured depth is whole mm: {x} vs {y}"
            );
        }
        for (x, y) in a.gt_depth_m.iter().zip(&b.gt_depth_m) {
            assert!(
                (x - y).abs() <= 0.5e-4 + 1e-6,
                "gt depth to 0.1 mm: {x} vs {y}"
            );
        }
        for (x, y) in a.normal_world.iter().zip(&b.normal_world) {
            assert!((*x - *y).length() < 0.01, "normal {x} vs {y}");
        }
    }
    assert!(object_pixels > 100, "the fixture shows its objects");
    // Writing the same frames again gives the same bytes.
    let again = dir.with_file_name("again");
    write_scene(&again, &scene, &frames, WriteMode::CreateNew).unwrap();
    for f in [
        "cameras.json",
        "rgb/001.png",
        "depth/001.png",
        "normal/001.png",
    ] {
        assert_eq!(
            fs::read(dir.join(f)).unwrap(),
            fs::read(again.join(f)).unwrap(),
            "{f}"
        );
    }
}

#[test]
fn normal_encoding_round_trips_and_reserves_zero() {
    for n in [Vec3::Z, -Vec3::X, Vec3::new(0.6, -0.48, 0.64).normalize()] {
        assert!((decode_normal(encode_normal(n)) - n).length() < 0.01);
    }
    assert_eq!(encode_normal(Vec3::ZERO), [0, 0, 0]);
    assert_eq!(decode_normal([0, 0, 0]), Vec3::ZERO);
}

#[test]
fn existing_folders_are_refused_or_replaced_whole() {
    let (_tmp, dir, scene, frames) = written();
    let err = write_scene(&dir, &scene, &frames, WriteMode::CreateNew).unwrap_err();
    assert!(matches!(err, DatasetError::AlreadyExists { .. }), "{err}");
    fs::write(dir.join("stray.txt"), "old").unwrap();
    write_scene(&dir, &scene, &frames[..2], WriteMode::Replace).unwrap();
    assert!(!dir.join("stray.txt").exists(), "the old folder is gone");
    assert_eq!(read_scene(&dir).unwrap().frames.len(), 2);
    // No hidden partial or old folders are left behind.
    let leftovers: Vec<_> = fs::read_dir(dir.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // An empty existing folder is fine for CreateNew.
    let empty = dir.with_file_name("empty");
    fs::create_dir(&empty).unwrap();
    write_scene(&empty, &scene, &frames, WriteMode::CreateNew).unwrap();
}

/// Damages a fresh copy of the dataset with `damage`, reads it and returns the error text.
fn damaged(damage: impl FnOnce(&Path)) -> (DatasetError, String) {
    let (_tmp, dir, _, _) = written();
    damage(&dir);
    let err = read_scene(&dir).expect_err("damaged dataset must not read");
    let text = err.to_string();
    (err, text)
}

#[test]
fn missing_files_are_named() {
    let (e, t) = damaged(|d| fs::remove_file(d.join("depth/002.png")).unwrap());
    assert!(matches!(e, DatasetError::ViewCountMismatch { .. }), "{t}");
    assert!(t.contains("depth"), "{t}");
    let (e, t) = damaged(|d| {
        fs::rename(d.join("rgb/001.png"), d.join("rgb/099.png")).unwrap();
    });
    assert!(
        matches!(e, DatasetError::Missing { .. }) && t.contains("rgb/001.png"),
        "{t}"
    );
    let (e, t) = damaged(|d| fs::remove_file(d.join(SCENE_FILE)).unwrap());
    assert!(
        matches!(e, DatasetError::Missing { .. }) && t.contains("scene.json"),
        "{t}"
    );
    let (e, t) = damaged(|d| fs::remove_dir_all(d.join("normal")).unwrap());
    assert!(
        matches!(e, DatasetError::Missing { .. }) && t.contains("normal"),
        "{t}"
    );
    let tmp = tempfile::tempdir().unwrap();
    assert!(matches!(
        read_scene(&tmp.path().join("nope")),
        Err(DatasetError::Missing { .. })
    ));
}

#[test]
fn corrupt_png_and_bad_json_are_named() {
    let (e, t) = damaged(|d| {
        let p = d.join("rgb/002.png");
        let mut bytes = fs::read(&p).unwrap();
        bytes.truncate(bytes.len() / 2);
        fs::write(&p, bytes).unwrap();
    });
    assert!(
        matches!(e, DatasetError::Png { .. }) && t.contains("rgb/002.png"),
        "{t}"
    );
    let (e, t) = damaged(|d| fs::write(d.join("instance/000.png"), b"not a png").unwrap());
    assert!(
        matches!(e, DatasetError::Png { .. }) && t.contains("instance/000.png"),
        "{t}"
    );
    let (e, t) = damaged(|d| fs::write(d.join(CAMERAS_FILE), "{ \"format\": ").unwrap());
    assert!(
        matches!(e, DatasetError::Json { .. }) && t.contains("cameras.json"),
        "{t}"
    );
    let (e, t) = damaged(|d| fs::write(d.join(SCENE_FILE), "[1, 2]").unwrap());
    assert!(
        matches!(e, DatasetError::Json { .. }) && t.contains("scene.json"),
        "{t}"
    );
}

#[test]
fn wrong_bit_depth_size_and_content_are_named() {
    // 8-bit depth instead of 16-bit.
    let (e, t) = damaged(|d| {
        image::GrayImage::new(160, 120)
            .save(d.join("depth/001.png"))
            .unwrap();
    });
    assert!(
        matches!(e, DatasetError::WrongFormat { .. }) && t.contains("16-bit"),
        "{t}"
    );
    // Wrong size.
    let (e, t) = damaged(|d| {
        image::RgbImage::new(80, 60)
            .save(d.join("normal/003.png"))
            .unwrap();
    });
    assert!(
        matches!(e, DatasetError::WrongSize { .. }) && t.contains("160x120"),
        "{t}"
    );
    // An instance id that is not in the scene.
    let (e, t) = damaged(|d| {
        let img =
            image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(160, 120, image::Luma([42u16]));
        img.save(d.join("instance/002.png")).unwrap();
    });
    assert!(
        matches!(e, DatasetError::Invalid { .. }) && t.contains("instance id 42"),
        "{t}"
    );
    // cameras.json lists fewer views than there are images.
    let (e, t) = damaged(|d| {
        let p = d.join(CAMERAS_FILE);
        let mut v: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(&p).unwrap()).unwrap();
        v["views"].as_array_mut().unwrap().pop();
        fs::write(&p, v.to_string()).unwrap();
    });
    assert!(matches!(e, DatasetError::ViewCountMismatch { .. }), "{t}");
    // A pose that is not rigid.
    let (e, t) = damaged(|d| {
        let p = d.join(CAMERAS_FILE);
        let mut v: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(&p).unwrap()).unwrap();
        v["views"][1]["world_from_camera"][0][0] = serde_json::json!(3.0);
        fs::write(&p, v.to_string()).unwrap();
    });
    assert!(
        matches!(e, DatasetError::Invalid { .. }) && t.contains("rigid"),
        "{t}"
    );
    // Joint angles that are not angles.
    let (e, t) = damaged(|d| {
        let p = d.join(CAMERAS_FILE);
        let mut v: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(&p).unwrap()).unwrap();
        v["views"][2]["wrist_joints_rad"][3] = serde_json::json!(1.0e9);
        fs::write(&p, v.to_string()).unwrap();
    });
    assert!(
        matches!(e, DatasetError::Invalid { .. })
            && t.contains("view 2")
            && t.contains("wrist_joints_rad"),
        "{t}"
    );
}

#[test]
fn inconsistent_frames_are_refused_on_write() {
    let tmp = tempfile::tempdir().unwrap();
    let (scene, mut frames) = fixture();
    frames[1].depth_m.pop();
    let dir = tmp.path().join("bad");
    let err = write_scene(&dir, &scene, &frames, WriteMode::CreateNew).unwrap_err();
    assert!(err.to_string().contains("frame 1"), "{err}");
    assert!(!dir.exists(), "nothing written");
}
