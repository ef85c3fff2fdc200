//! `bench scenes` rendering: hand-placed catalogue scenes through the library, and the
//! smoke preset through the binary, read back with the validating dataset reader.

use std::process::Command;

use glam::{Mat4, Quat, Vec3};
use harness::scenes_cmd::{MANIFEST_FILE, Resolution, ScenesOptions, render_scenes};
use indicatif::ProgressBar;
use scenes::camera::ViewRole;
use scenes::catalogue::Catalogue;
use scenes::dataset::{WriteMode, read_scene};
use scenes::generate::standard_table;
use scenes::scene::{PlacedObject, Scene};
use scenes::sensor::SensorConfig;

fn hand_placed(name: &str, types: &[&str]) -> Scene {
    Scene {
        name: name.into(),
        seed: 0,
        table: standard_table(),
        objects: types
            .iter()
            .enumerate()
            .map(|(k, t)| PlacedObject {
                instance_id: k as u16 + 1,
                type_name: (*t).into(),
                world_from_object: Mat4::from_rotation_translation(
                    Quat::from_rotation_z(0.3 * k as f32),
                    Vec3::new(0.40 + 0.08 * k as f32, -0.12 + 0.12 * k as f32, 0.0),
                ),
            })
            .collect(),
    }
}

#[test]
fn rendered_scene_folders_read_back_with_every_view() {
    let cat = Catalogue::standard();
    let names: Vec<&str> = cat
        .types()
        .iter()
        .take(3)
        .map(|t| t.name.as_str())
        .collect();
    let list = [
        hand_placed("hand-00", &names),
        hand_placed("hand-01", &names[..1]),
    ];
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let opts = ScenesOptions {
        preset: "hand".into(),
        out: out.clone(),
        seed: 4,
        resolution: Resolution {
            width: 160,
            height: 120,
        },
        sensor: SensorConfig::d455(),
        mode: WriteMode::CreateNew,
    };
    let written = render_scenes(&list, &cat, &opts, &ProgressBar::hidden()).unwrap();
    assert_eq!(written, ["hand-00", "hand-01"]);
    assert!(out.join(MANIFEST_FILE).is_file());
    for scene in &list {
        let back = read_scene(&out.join(&scene.name)).unwrap();
        assert_eq!(&back.scene, scene);
        let count = |r| back.frames.iter().filter(|f| f.camera.role == r).count();
        assert_eq!((count(ViewRole::Scan), count(ViewRole::Update)), (16, 5));
        assert!(count(ViewRole::Eval) >= 4);
        // Scan and update views are wrist-camera poses the UR5 reaches: their joints are in
        // the dataset; eval views are not arm poses.
        for f in &back.frames {
            let arm_view = f.camera.role != ViewRole::Eval;
            assert_eq!(
                f.camera.wrist_joints_rad.is_some(),
                arm_view,
                "view {} ({:?})",
                f.camera.index,
                f.camera.role
            );
        }
        // Every object is seen by most scan views.
        for o in &scene.objects {
            let seen = back
                .frames
                .iter()
                .filter(|f| f.camera.role == ViewRole::Scan)
                .filter(|f| f.instance.contains(&o.instance_id))
                .count();
            assert!(
                seen >= 12,
                "{} seen in {seen} of 16 scan views",
                o.type_name
            );
        }
        assert_eq!(back.frames[0].width(), 160);
    }
    // A second run into the same folder is refused; --force replaces.
    assert!(render_scenes(&list, &cat, &opts, &ProgressBar::hidden()).is_err());
    let force = ScenesOptions {
        mode: WriteMode::Replace,
        ..opts
    };
    render_scenes(&list[..1], &cat, &force, &ProgressBar::hidden()).unwrap();
}

#[test]
fn unknown_type_in_a_scene_is_an_error() {
    let cat = Catalogue::standard();
    let tmp = tempfile::tempdir().unwrap();
    let opts = ScenesOptions {
        preset: "hand".into(),
        out: tmp.path().join("out"),
        seed: 0,
        resolution: Resolution {
            width: 64,
            height: 48,
        },
        sensor: SensorConfig::ideal(),
        mode: WriteMode::CreateNew,
    };
    let err = render_scenes(
        &[hand_placed("bad", &["no such thing"])],
        &cat,
        &opts,
        &ProgressBar::hidden(),
    )
    .unwrap_err();
    assert!(format!("{err:#}").contains("no such thing"), "{err:#}");
    assert!(!tmp.path().join("out/bad").exists());
}

#[test]
fn smoke_preset_end_to_end_through_the_binary() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("smoke");
    let status = Command::new(env!("CARGO_BIN_EXE_bench"))
        .args([
            "scenes",
            "--preset",
            "smoke",
            "--resolution",
            "160x120",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let back = read_scene(&out.join("smoke-00")).unwrap();
    assert!(back.frames.len() >= 25);
    assert!(!back.scene.objects.is_empty());
    // `bench inspect` validates it; a corrupt PNG gives one error line naming the file.
    let inspect = |dir: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_bench"))
            .arg("inspect")
            .arg(dir)
            .output()
            .unwrap()
    };
    let ok = inspect(&out);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let stdout = String::from_utf8_lossy(&ok.stdout);
    assert!(
        stdout.starts_with("smoke-00: 27 views (16 scan, 5 update, 6 eval)"),
        "{stdout}"
    );
    std::fs::write(out.join("smoke-00/depth/004.png"), b"garbage").unwrap();
    let bad = inspect(&out);
    assert!(!bad.status.success());
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("error:") && stderr.contains("depth/004.png"),
        "{stderr}"
    );
}

/// All files under `dir`, as (relative path, bytes), sorted by path.
fn tree(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn same_seed_same_bytes_for_any_thread_count() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |name: &str, threads: &str| {
        let out = tmp.path().join(name);
        let status = Command::new(env!("CARGO_BIN_EXE_bench"))
            .env("RAYON_NUM_THREADS", threads)
            .args([
                "scenes",
                "--preset",
                "smoke",
                "--seed",
                "5",
                "--resolution",
                "128x96",
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap();
        assert!(
            status.status.success(),
            "{}",
            String::from_utf8_lossy(&status.stderr)
        );
        tree(&out)
    };
    let a = run("a", "1");
    let b = run("b", "3");
    assert!(a.len() > 100, "{} files", a.len());
    assert!(a == b, "outputs differ between 1 and 3 threads");
}
