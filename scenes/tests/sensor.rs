//! The sensor: analytic depth, instance ids, normals, the D455 noise statistics, determinism.

use glam::{Mat4, Vec2, Vec3};
use scenes::camera::{CameraView, Intrinsics, ViewRole};
use scenes::catalogue::{Closure, SurfaceKind, Texture};
use scenes::mesh::TriMesh;
use scenes::rig::look_at;
use scenes::sensor::{
    Albedo, Material, RenderObject, RenderScene, Sensor, SensorConfig, box_mesh, sphere_mesh,
};

fn matte(colour: [f32; 3]) -> Material {
    Material {
        albedo: Albedo::Textured {
            base_colour: colour,
            texture: Texture::Plain,
        },
        specular: 0.1,
        surface: SurfaceKind::Diffuse,
    }
}

/// A camera looking straight along world -z from height `h` above the origin... expressed
/// via a pose matrix directly (look_at refuses vertical views): x right = world x,
/// y down = world -y, z forward = world -z.
fn top_down(height_m: f32, intr: Intrinsics) -> CameraView {
    CameraView {
        index: 0,
        role: ViewRole::Eval,
        intrinsics: intr,
        world_from_camera: Mat4::from_cols(
            Vec3::X.extend(0.0),
            (-Vec3::Y).extend(0.0),
            (-Vec3::Z).extend(0.0),
            Vec3::new(0.0, 0.0, height_m).extend(1.0),
        ),
        wrist_joints_rad: None,
    }
}

/// A large open quad in the plane z = 0 (world), facing +z.
fn plane(size_m: f32, material: Material, instance_id: u16) -> RenderObject {
    let h = size_m / 2.0;
    let mesh = TriMesh {
        positions: vec![
            Vec3::new(-h, -h, 0.0),
            Vec3::new(h, -h, 0.0),
            Vec3::new(h, h, 0.0),
            Vec3::new(-h, h, 0.0),
        ],
        normals: vec![Vec3::Z; 4],
        uvs: vec![Vec2::ZERO, Vec2::X, Vec2::ONE, Vec2::Y],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
    };
    RenderObject::new(instance_id, &mesh, Mat4::IDENTITY, material, Closure::Open).unwrap()
}

#[test]
fn ideal_depth_of_a_box_matches_the_analytic_depth() {
    // A 0.2 x 0.3 x 0.1 m box on the plane z = 0, yawed by 30 deg, seen from 0.6 m above
    // and from an oblique pose; every pixel's depth equals the ray-plane intersection.
    let size = Vec3::new(0.2, 0.3, 0.1);
    let world_from_box = Mat4::from_rotation_z(30f32.to_radians());
    let boxed = RenderObject::new(
        7,
        &box_mesh(size),
        world_from_box,
        matte([0.8, 0.2, 0.2]),
        Closure::Watertight,
    )
    .unwrap();
    let scene = RenderScene::new(1, vec![plane(40.0, matte([0.5, 0.5, 0.5]), 0), boxed]);
    let intr = Intrinsics::d455_640x480();
    let eye = Vec3::new(-0.35, 0.25, 0.45);
    let oblique = CameraView {
        world_from_camera: look_at(eye, Vec3::new(0.0, 0.0, 0.05)).unwrap(),
        ..top_down(0.6, intr)
    };
    let sensor = Sensor::new(SensorConfig::ideal()).unwrap();
    let box_from_world = world_from_box.inverse();
    for view in [top_down(0.6, intr), oblique] {
        let frame = sensor.capture(&scene, &view, 0).unwrap();
        let world_from_camera = view.world_from_camera;
        let origin = view.centre_world();
        let (mut box_pixels, mut checked) = (0, 0);
        for v in 0..intr.height {
            for u in 0..intr.width {
                let i = frame.index(u, v);
                let ray_cam = intr.unproject(u as f32 + 0.5, v as f32 + 0.5, 1.0);
                let dir = world_from_camera.transform_vector3(ray_cam);
                // Analytic: nearest hit of the box (slab test in the box frame) or the plane.
                let o = box_from_world.transform_point3(origin);
                let d = box_from_world.transform_vector3(dir);
                let lo = Vec3::new(-size.x / 2.0, -size.y / 2.0, 0.0);
                let hi = Vec3::new(size.x / 2.0, size.y / 2.0, size.z);
                let t1 = (lo - o) / d;
                let t2 = (hi - o) / d;
                let t_near = t1.min(t2).max_element();
                let t_far = t1.max(t2).min_element();
                let t_plane = -origin.z / dir.z;
                let (t, on_box) = if t_near <= t_far && t_near > 0.0 {
                    (t_near, true)
                } else {
                    (t_plane, false)
                };
                // Depth along the camera z axis = t for a ray with unit camera-z component.
                let expected = t;
                // Skip pixels straddling a silhouette (the pixel centre may be within 1e-4 m of an edge).
                let near_edge = on_box && (t_far - t_near) < 2e-3;
                if near_edge {
                    continue;
                }
                checked += 1;
                if on_box {
                    box_pixels += 1;
                    assert_eq!(frame.instance[i], 7, "pixel ({u}, {v}) should see the box");
                }
                let got = frame.depth_m[i];
                assert!(
                    (got - expected).abs() < 1e-3,
                    "pixel ({u}, {v}): depth {got} vs analytic {expected}"
                );
                assert_eq!(
                    frame.gt_depth_m[i], got,
                    "the ideal sensor measures gt depth"
                );
            }
        }
        assert!(box_pixels > 5000, "the box covers {box_pixels} pixels");
        assert!(checked > 300_000);
    }
}

#[test]
fn instance_ids_and_normals_match_the_visible_objects() {
    // Two spheres and a box side by side on a plane, seen from above.
    let sphere = sphere_mesh(0.05, 24, 48);
    let objects = vec![
        plane(4.0, matte([0.5, 0.5, 0.5]), 0),
        RenderObject::new(
            3,
            &sphere,
            Mat4::from_translation(Vec3::new(-0.15, 0.0, 0.0)),
            matte([0.1, 0.8, 0.1]),
            Closure::Watertight,
        )
        .unwrap(),
        RenderObject::new(
            5,
            &box_mesh(Vec3::new(0.08, 0.08, 0.12)),
            Mat4::from_translation(Vec3::new(0.15, 0.0, 0.0)),
            matte([0.1, 0.1, 0.8]),
            Closure::Watertight,
        )
        .unwrap(),
    ];
    let scene = RenderScene::new(2, objects);
    let intr = Intrinsics::d455_640x480();
    let view = top_down(0.7, intr);
    let frame = Sensor::new(SensorConfig::ideal())
        .unwrap()
        .capture(&scene, &view, 0)
        .unwrap();
    let camera_from_world = view.camera_from_world();
    let pixel_of = |p: Vec3| {
        let (u, v) = intr.project(camera_from_world.transform_point3(p)).unwrap();
        frame.index(u as u32, v as u32)
    };
    // Centres of the objects' tops see the objects, with upward normals.
    let i_sphere = pixel_of(Vec3::new(-0.15, 0.0, 0.1));
    let i_box = pixel_of(Vec3::new(0.15, 0.0, 0.12));
    let i_plane = pixel_of(Vec3::new(0.0, 0.2, 0.0));
    assert_eq!(frame.instance[i_sphere], 3);
    assert_eq!(frame.instance[i_box], 5);
    assert_eq!(frame.instance[i_plane], 0);
    for i in [i_sphere, i_box, i_plane] {
        assert!(
            frame.normal_world[i].dot(Vec3::Z) > 0.99,
            "{:?}",
            frame.normal_world[i]
        );
    }
    // Pixel counts: the sphere's disc and the box's top match their projected areas.
    let count = |id| frame.instance.iter().filter(|&&x| x == id).count() as f32;
    let f = intr.fx * intr.fy;
    let sphere_area = std::f32::consts::PI * 0.05f32.powi(2) * f / (0.7 - 0.05f32).powi(2);
    assert!(
        (count(3) / sphere_area - 1.0).abs() < 0.1,
        "sphere pixels {} vs {sphere_area}",
        count(3)
    );
    // The box also shows a sliver of its sides (perspective): at least its top area.
    let box_top = 0.08 * 0.08 * f / (0.7 - 0.12f32).powi(2);
    assert!(
        count(5) >= 0.97 * box_top && count(5) < 1.5 * box_top,
        "box pixels {}",
        count(5)
    );
    // Every normal is unit length where something was hit, and faces the camera.
    for (i, n) in frame.normal_world.iter().enumerate() {
        assert!((n.length() - 1.0).abs() < 1e-3, "pixel {i}");
    }
    // Sphere normals point away from the sphere centre (0.05 m up).
    let centre = Vec3::new(-0.15, 0.0, 0.05);
    let world_from_camera = view.world_from_camera;
    for (i, &id) in frame.instance.iter().enumerate() {
        if id != 3 {
            continue;
        }
        let (u, v) = (
            (i as u32 % intr.width) as f32 + 0.5,
            (i as u32 / intr.width) as f32 + 0.5,
        );
        let p = world_from_camera.transform_point3(intr.unproject(u, v, frame.gt_depth_m[i]));
        let radial = (p - centre).normalize();
        assert!(radial.dot(frame.normal_world[i]) > 0.98, "pixel {i}");
        assert!(
            ((p - centre).length() - 0.05).abs() < 1.5e-3,
            "surface point on sphere"
        );
    }
}

/// A flat plane of the given surface, perpendicular to the camera at `z_m`.
fn capture_plane(
    config: SensorConfig,
    surface: SurfaceKind,
    z_m: f32,
    seed: u64,
) -> (Vec<f32>, f32) {
    let material = Material {
        surface,
        specular: 0.0,
        ..matte([0.5, 0.5, 0.5])
    };
    let scene = RenderScene::new(9, vec![plane(40.0, material, 0)]);
    let intr = Intrinsics::d455_640x480();
    let frame = Sensor::new(config)
        .unwrap()
        .capture(&scene, &top_down(z_m, intr), seed)
        .unwrap();
    (frame.depth_m, intr.fx)
}

fn mean_std(values: impl Iterator<Item = f32>) -> (f64, f64, usize) {
    let v: Vec<f64> = values.map(f64::from).collect();
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt(), v.len())
}

#[test]
fn depth_noise_follows_the_stereo_model() {
    // At 2.0 m: sigma_z = 4 * 0.08 / (385.86 * 0.095) = 8.73 mm.
    let config = SensorConfig {
        depth_quantum_m: 0.0,
        ..SensorConfig::d455()
    };
    for z in [1.0f32, 2.0] {
        let (depth, fx) = capture_plane(config.clone(), SurfaceKind::Diffuse, z, 1);
        let expected = config.depth_sigma_m(z, fx);
        let (mean, std, n) = mean_std(depth.iter().copied().filter(|&d| d > 0.0));
        assert!(
            (mean - f64::from(z)).abs() < 0.1 * f64::from(expected),
            "mean {mean} at {z} m"
        );
        let rel = std / f64::from(expected);
        assert!(
            (rel - 1.0).abs() < 0.05,
            "std {std} vs sigma_z {expected} at {z} m"
        );
        // Only the random dropouts are missing on a flat, facing plane.
        let invalid = 1.0 - n as f64 / depth.len() as f64;
        assert!(
            (invalid - f64::from(config.random_dropout_fraction)).abs() < 0.001,
            "invalid fraction {invalid}"
        );
    }
    // Doubling the distance quadruples the noise.
    let s1 = mean_std(
        capture_plane(config.clone(), SurfaceKind::Diffuse, 1.0, 2)
            .0
            .into_iter()
            .filter(|&d| d > 0.0),
    )
    .1;
    let s2 = mean_std(
        capture_plane(config, SurfaceKind::Diffuse, 2.0, 2)
            .0
            .into_iter()
            .filter(|&d| d > 0.0),
    )
    .1;
    assert!((s2 / s1 - 4.0).abs() < 0.3, "ratio {}", s2 / s1);
}

#[test]
fn depth_is_quantised_to_millimetres() {
    let (depth, _) = capture_plane(SensorConfig::d455(), SurfaceKind::Diffuse, 0.8, 3);
    for &d in depth.iter().filter(|&&d| d > 0.0) {
        let mm = d * 1000.0;
        assert!(
            (mm - mm.round()).abs() < 1e-3,
            "depth {d} is not a whole millimetre"
        );
    }
    // Quantisation adds variance 1/12 mm^2: sigma_z at 0.8 m is 1.4 mm.
    let cfg = SensorConfig::d455();
    let sigma = f64::from(cfg.depth_sigma_m(0.8, Intrinsics::d455_640x480().fx));
    let (_, std, _) = mean_std(depth.into_iter().filter(|&d| d > 0.0));
    let expected = (sigma * sigma + 1e-6 / 12.0).sqrt();
    assert!(
        (std / expected - 1.0).abs() < 0.08,
        "std {std} vs {expected}"
    );
}

#[test]
fn specular_and_transparent_surfaces_lose_depth_as_configured() {
    let cfg = SensorConfig {
        random_dropout_fraction: 0.0,
        ..SensorConfig::d455()
    };
    let invalid =
        |depth: &[f32]| depth.iter().filter(|&&d| d == 0.0).count() as f64 / depth.len() as f64;
    let (d, _) = capture_plane(cfg.clone(), SurfaceKind::Transparent, 1.0, 4);
    let f = invalid(&d);
    assert!(
        (f - f64::from(cfg.transparent_dropout_fraction)).abs() < 0.05,
        "transparent {f}"
    );
    let (d, _) = capture_plane(cfg.clone(), SurfaceKind::Specular, 1.0, 4);
    let f = invalid(&d);
    assert!(
        f >= f64::from(cfg.specular_dropout_fraction) - 0.05 && f < 0.75,
        "specular {f}"
    );
    let (d, _) = capture_plane(cfg, SurfaceKind::Diffuse, 1.0, 4);
    assert_eq!(invalid(&d), 0.0, "a facing diffuse plane has full depth");
}

#[test]
fn depth_is_missing_at_grazing_angles_and_discontinuities() {
    // A plane seen nearly edge-on: the far part is beyond the grazing limit.
    let cfg = SensorConfig {
        random_dropout_fraction: 0.0,
        ..SensorConfig::d455()
    };
    let scene = RenderScene::new(3, vec![plane(40.0, matte([0.5; 3]), 0)]);
    let intr = Intrinsics::d455_640x480();
    let view = CameraView {
        world_from_camera: look_at(Vec3::new(0.0, 0.0, 0.3), Vec3::new(3.0, 0.0, 0.0)).unwrap(),
        ..top_down(1.0, intr)
    };
    let frame = Sensor::new(cfg.clone())
        .unwrap()
        .capture(&scene, &view, 0)
        .unwrap();
    let world_from_camera = view.world_from_camera;
    let cos_limit = cfg.grazing_limit_deg.to_radians().cos();
    let (mut graze_total, mut graze_invalid) = (0, 0);
    for (i, &gt) in frame.gt_depth_m.iter().enumerate() {
        if gt <= 0.0 || gt > 5.0 {
            continue;
        }
        let (u, v) = (
            (i as u32 % intr.width) as f32 + 0.5,
            (i as u32 / intr.width) as f32 + 0.5,
        );
        let ray = world_from_camera
            .transform_vector3(intr.unproject(u, v, 1.0))
            .normalize();
        let cos = ray.z.abs();
        if cos < cos_limit * 0.95 {
            graze_total += 1;
            graze_invalid += usize::from(frame.depth_m[i] == 0.0);
        } else if cos > cos_limit * 1.05 {
            assert!(
                frame.depth_m[i] > 0.0,
                "pixel {i} at cos {cos} should be valid"
            );
        }
    }
    assert!(graze_total > 1000 && graze_invalid == graze_total);

    // A box on a plane: its outline has no depth, its interior has.
    let boxed = RenderObject::new(
        1,
        &box_mesh(Vec3::new(0.2, 0.2, 0.2)),
        Mat4::IDENTITY,
        matte([0.7; 3]),
        Closure::Watertight,
    )
    .unwrap();
    let scene = RenderScene::new(4, vec![plane(4.0, matte([0.5; 3]), 0), boxed]);
    let frame = Sensor::new(cfg)
        .unwrap()
        .capture(&scene, &top_down(0.8, intr), 0)
        .unwrap();
    let w = intr.width as usize;
    let mut outline = 0;
    for i in w..frame.instance.len() - w {
        if frame.instance[i] == 1 && frame.instance[i + 1] == 0 {
            outline += 1;
            assert_eq!(frame.depth_m[i], 0.0, "edge pixel {i} has no depth");
            assert_eq!(
                frame.depth_m[i + 1],
                0.0,
                "edge pixel {} has no depth",
                i + 1
            );
        }
    }
    assert!(outline > 50);
    let centre = frame.index(intr.width / 2, intr.height / 2);
    assert_eq!(frame.instance[centre], 1);
}

#[test]
fn same_seed_same_bytes_and_seed_matters() {
    let scene = RenderScene::new(
        5,
        vec![
            plane(4.0, matte([0.5; 3]), 0),
            RenderObject::new(
                2,
                &sphere_mesh(0.06, 16, 32),
                Mat4::IDENTITY,
                matte([0.9, 0.6, 0.1]),
                Closure::Watertight,
            )
            .unwrap(),
        ],
    );
    let intr = Intrinsics::d455_640x480().scaled_to(160, 120);
    let view = top_down(0.5, intr);
    let sensor = Sensor::new(SensorConfig::d455()).unwrap();
    let a = sensor.capture(&scene, &view, 7).unwrap();
    let b = sensor.capture(&scene, &view, 7).unwrap();
    let c = sensor.capture(&scene, &view, 8).unwrap();
    assert_eq!(a, b);
    assert_ne!(a.depth_m, c.depth_m);
    assert_eq!(
        a.gt_depth_m, c.gt_depth_m,
        "ground truth does not depend on the seed"
    );
    // One rayon thread gives the same bytes as many.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let single = pool.install(|| sensor.capture(&scene, &view, 7).unwrap());
    assert_eq!(a, single);
    // Ideal RGB has no noise: a uniform plane under a directional light is uniform.
    let ideal = Sensor::new(SensorConfig::ideal()).unwrap();
    let no_highlight = Material {
        specular: 0.0,
        ..matte([0.5; 3])
    };
    let flat = RenderScene::new(6, vec![plane(40.0, no_highlight, 0)]);
    let f = ideal.capture(&flat, &view, 1).unwrap();
    assert!(
        f.rgb.iter().all(|p| *p == f.rgb[0]),
        "no RGB noise in the ideal sensor"
    );
    let n = sensor.capture(&flat, &view, 1).unwrap();
    assert!(
        n.rgb.iter().any(|p| *p != n.rgb[0]),
        "the D455 sensor adds RGB noise"
    );
}

#[test]
fn bad_inputs_are_errors() {
    let bad = SensorConfig {
        correlated_fraction: 1.5,
        ..SensorConfig::d455()
    };
    let err = Sensor::new(bad).unwrap_err();
    assert!(err.to_string().contains("correlated_fraction"), "{err}");
    let mesh = TriMesh {
        triangles: vec![[0, 1, 2]],
        ..TriMesh::default()
    };
    let err =
        RenderObject::new(1, &mesh, Mat4::IDENTITY, matte([0.5; 3]), Closure::Open).unwrap_err();
    assert!(err.to_string().contains("instance 1"), "{err}");
    let mut view = top_down(1.0, Intrinsics::d455_640x480());
    view.intrinsics.width = 0;
    let scene = RenderScene::new(0, vec![]);
    assert!(
        Sensor::new(SensorConfig::ideal())
            .unwrap()
            .capture(&scene, &view, 0)
            .is_err()
    );
    let toml_like = serde_json::json!({ "baseline_m": 0.05, "no_such_field": 1 });
    assert!(serde_json::from_value::<SensorConfig>(toml_like).is_err());
}
