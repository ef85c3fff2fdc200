//! The camera rig: counts, roles, geometry, reach and determinism.

use glam::Vec3;
use scenes::camera::{Intrinsics, ViewRole};
use scenes::rig::{EVAL_VIEWS, RigConfig, SCAN_VIEWS, UPDATE_VIEWS, look_at, standard_views};

#[test]
fn rig_has_16_scan_5_update_and_held_out_eval_views() {
    let views = standard_views(Intrinsics::d455_640x480(), 0).unwrap();
    let count = |r| views.iter().filter(|v| v.role == r).count();
    assert_eq!(count(ViewRole::Scan), SCAN_VIEWS);
    assert_eq!(count(ViewRole::Update), UPDATE_VIEWS);
    assert!(count(ViewRole::Eval) >= 4);
    assert_eq!(count(ViewRole::Eval), EVAL_VIEWS);
    for (i, v) in views.iter().enumerate() {
        assert_eq!(v.index as usize, i, "views are indexed in order");
    }
}

#[test]
fn every_view_looks_at_the_target_upright_within_reach() {
    let cfg = RigConfig::default();
    let views = cfg.views(Intrinsics::d455_640x480(), 11).unwrap();
    for v in &views {
        let m = v.world_from_camera;
        let (x, y, z) = (
            m.x_axis.truncate(),
            m.y_axis.truncate(),
            m.z_axis.truncate(),
        );
        // Orthonormal, right-handed (OpenCV: x right, y down, z forward).
        assert!((x.length() - 1.0).abs() < 1e-5 && (y.length() - 1.0).abs() < 1e-5);
        assert!(x.dot(y).abs() < 1e-5 && x.dot(z).abs() < 1e-5 && y.dot(z).abs() < 1e-5);
        assert!((x.cross(y) - z).length() < 1e-5, "right-handed");
        let eye = v.centre_world();
        let to_target = (cfg.target_world - eye).normalize();
        assert!(
            z.dot(to_target) > 0.9999,
            "view {} looks at the target",
            v.index
        );
        assert!(x.z.abs() < 1e-5, "no roll: image x is horizontal");
        assert!(
            y.z < -0.2,
            "image down points down in the world (view {})",
            v.index
        );
        let d = eye.distance(cfg.target_world);
        assert!(
            (0.4 - 1e-4..=0.8).contains(&d),
            "view {} at {d} m from the target",
            v.index
        );
        assert!(
            eye.length() <= 0.85 + 1e-3,
            "view {} within UR5 reach",
            v.index
        );
        assert!(
            eye.z >= cfg.min_height_m,
            "view {} above the table",
            v.index
        );
        // The target projects near the image centre.
        let p = v.camera_from_world().transform_point3(cfg.target_world);
        let (u, w) = v.intrinsics.project(p).unwrap();
        assert!((u - v.intrinsics.cx).abs() < 1.0 && (w - v.intrinsics.cy).abs() < 1.0);
    }
}

#[test]
fn scan_views_vary_and_eval_views_are_not_scan_views() {
    let cfg = RigConfig::default();
    let views = cfg.views(Intrinsics::d455_640x480(), 5).unwrap();
    let dir = |i: usize| (views[i].centre_world() - cfg.target_world).normalize();
    let scans: Vec<usize> = (0..views.len())
        .filter(|&i| views[i].role == ViewRole::Scan)
        .collect();
    let elevations: Vec<f32> = scans
        .iter()
        .map(|&i| dir(i).z.asin().to_degrees())
        .collect();
    let (lo, hi) = elevations
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &e| (a.min(e), b.max(e)));
    assert!(hi - lo > 30.0, "elevations span {lo}..{hi}");
    let azimuths: Vec<f32> = scans
        .iter()
        .map(|&i| dir(i).y.atan2(dir(i).x).to_degrees())
        .collect();
    let span = azimuths.iter().fold(f32::MIN, |a, &b| a.max(b))
        - azimuths.iter().fold(f32::MAX, |a, &b| a.min(b));
    assert!(span > 180.0, "azimuths span {span} deg");
    for e in (0..views.len()).filter(|&i| views[i].role != ViewRole::Scan) {
        for &s in &scans {
            let angle = dir(e).dot(dir(s)).clamp(-1.0, 1.0).acos().to_degrees();
            assert!(angle > 5.0, "view {e} is {angle} deg from scan view {s}");
        }
    }
}

#[test]
fn rig_is_deterministic_and_seeded() {
    let i = Intrinsics::d455_640x480();
    let a = standard_views(i, 3).unwrap();
    let b = standard_views(i, 3).unwrap();
    let c = standard_views(i, 4).unwrap();
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
    assert_ne!(a, c, "the jitter depends on the seed");
}

#[test]
fn intrinsics_scale_with_resolution() {
    let d = Intrinsics::d455_640x480();
    let s = d.scaled_to(320, 240);
    assert_eq!((s.width, s.height), (320, 240));
    assert!((s.fx - d.fx / 2.0).abs() < 1e-4 && (s.cy - d.cy / 2.0).abs() < 1e-4);
    let views = standard_views(s, 0).unwrap();
    assert!(views.iter().all(|v| v.intrinsics == s));
}

#[test]
fn bad_config_and_degenerate_look_at_are_errors() {
    let cfg = RigConfig {
        min_distance_m: -1.0,
        ..RigConfig::default()
    };
    let err = cfg.views(Intrinsics::d455_640x480(), 0).unwrap_err();
    assert!(err.to_string().contains("min_distance_m"), "{err}");
    let unreachable = RigConfig {
        max_reach_m: 0.3,
        ..RigConfig::default()
    };
    assert!(unreachable.views(Intrinsics::d455_640x480(), 0).is_err());
    assert!(look_at(Vec3::ONE, Vec3::ONE).is_err());
    assert!(look_at(Vec3::new(0.0, 0.0, 1.0), Vec3::ZERO).is_err());
}

#[test]
fn rig_aimed_at_spread_objects_stays_plausible() {
    let intr = Intrinsics::d455_640x480();
    let fov = scenes::rig::fov_y_rad(&intr);
    assert!(
        (fov.to_degrees() - 63.8).abs() < 0.5,
        "D455 colour vertical FOV {}",
        fov.to_degrees()
    );
    // Object layouts like the generator's: an annulus 0.3-0.7 m from the base, x >= 0.15,
    // with the scan views each object centre must project into: the 1.2 m wide layout
    // cannot fit in a 64 deg field of view from 0.8 m, so it only needs 6.
    let layouts: [(&[Vec3], usize); 4] = [
        (&[Vec3::new(0.45, 0.0, 0.0)], 16),
        (
            &[
                Vec3::new(0.15, -0.6, 0.0),
                Vec3::new(0.68, 0.1, 0.0),
                Vec3::new(0.2, 0.56, 0.0),
            ],
            6,
        ),
        (&[Vec3::new(0.2, 0.3, 0.0), Vec3::new(0.3, 0.6, 0.0)], 12),
        (
            &[
                Vec3::new(0.6, -0.2, 0.0),
                Vec3::new(0.65, -0.3, 0.0),
                Vec3::new(0.5, -0.35, 0.0),
            ],
            12,
        ),
    ];
    for (positions, min_views) in layouts {
        let cfg = RigConfig::for_objects(positions, fov);
        let views = cfg.views(intr, 1).unwrap();
        for v in &views {
            let eye = v.centre_world();
            let d = eye.distance(cfg.target_world);
            assert!(
                (0.4 - 1e-3..=0.8 + 1e-3).contains(&d),
                "{positions:?}: distance {d}"
            );
            assert!(
                eye.length() <= 0.85 + 1e-3 && eye.z >= 0.15,
                "{positions:?}: eye {eye}"
            );
        }
        // Every object centre projects into most scan views.
        for p in positions {
            let inside = views
                .iter()
                .filter(|v| v.role == ViewRole::Scan)
                .filter(|v| {
                    let q = v.camera_from_world().transform_point3(*p);
                    v.intrinsics.project(q).is_some_and(|(u, w)| {
                        (0.0..v.intrinsics.width as f32).contains(&u)
                            && (0.0..v.intrinsics.height as f32).contains(&w)
                    })
                })
                .count();
            assert!(inside >= min_views, "{p} in {inside} of 16 scan views");
        }
    }
    assert_eq!(RigConfig::for_objects(&[], fov), RigConfig::default());
}

#[test]
fn reachable_views_keep_reachable_poses_and_search_the_others() {
    let intr = Intrinsics::d455_640x480();
    let rig = RigConfig::default();
    let nominal = rig.views(intr, 4).unwrap();
    // An "arm" that reaches every camera below 0.55 m and records its height as a joint.
    let limit_m = 0.55;
    let arm = |v: &scenes::camera::CameraView| {
        let z = v.centre_world().z;
        (z < limit_m).then_some([f64::from(z), 0.0, 0.0, 0.0, 0.0, 0.0])
    };
    let placed = rig.reachable_views(intr, 4, &arm).unwrap();
    assert_eq!(placed.len(), nominal.len());
    let mut moved = 0;
    for (p, n) in placed.iter().zip(&nominal) {
        assert_eq!((p.index, p.role), (n.index, n.role));
        if p.role == ViewRole::Eval {
            assert_eq!(p, n, "eval view {} is not an arm pose", p.index);
            assert!(p.wrist_joints_rad.is_none());
            continue;
        }
        let joints = p.wrist_joints_rad.expect("every arm view has its joints");
        assert_eq!(
            joints[0],
            f64::from(p.centre_world().z),
            "the arm's own solution"
        );
        assert!(p.centre_world().z < limit_m);
        if n.centre_world().z < limit_m {
            assert_eq!(
                p.world_from_camera, n.world_from_camera,
                "view {} kept",
                p.index
            );
        } else {
            moved += 1;
            // Still looking at the target, from no closer than the search allows.
            let to_target = rig.target_world - p.centre_world();
            let forward = p.world_from_camera.z_axis.truncate();
            assert!(
                forward.dot(to_target.normalize()) > 0.9999,
                "view {}",
                p.index
            );
            assert!(to_target.length() >= scenes::rig::SEARCH_MIN_DISTANCE_M - 1e-4);
        }
    }
    assert!(moved > 0, "some nominal views are above {limit_m} m");
    // Deterministic.
    assert_eq!(rig.reachable_views(intr, 4, &arm).unwrap(), placed);
    // An arm that reaches nothing: refused, naming the first arm view.
    let err = rig
        .reachable_views(intr, 4, &|_| None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("view 0") && err.contains("reachable"), "{err}");
}
