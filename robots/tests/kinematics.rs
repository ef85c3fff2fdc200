//! Kinematics: URDF forward kinematics against the published DH table, closed-form IK
//! round trips, URDF validation.

use glam::DMat4;
use robots::gripper;
use robots::ik::{self, Joints};
use robots::model::{ModelError, RobotModel};

/// Deterministic uniform draws in [0, 1) (splitmix64).
struct Draws(u64);

impl Draws {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }

    fn joints(&mut self) -> Joints {
        let mut q = [0.0; 6];
        for (j, v) in q.iter_mut().enumerate() {
            let (lo, hi) = ik::JOINT_LIMITS_RAD[j];
            // Keep away from the +-2 pi ends so the nearest solution is unambiguous.
            let (lo, hi) = (lo.max(-3.0), hi.min(3.0));
            *v = lo + (hi - lo) * self.next();
        }
        q
    }
}

#[test]
fn urdf_fk_matches_published_dh_at_many_configurations() {
    let model = RobotModel::ur5_2f85().unwrap();
    let mut configs: Vec<Joints> = vec![
        [0.0; 6],
        [
            0.0,
            -std::f64::consts::FRAC_PI_2,
            0.0,
            -std::f64::consts::FRAC_PI_2,
            0.0,
            0.0,
        ],
        [0.3, -1.2, 1.5, -1.9, -1.57, 0.4],
        [-2.5, -0.4, -2.0, 3.1, 1.0, -5.0],
        [1.0, 1.0, 1.0, 1.0, 1.0, 1.0],
        [6.0, -6.0, 3.0, -6.0, 6.0, -6.0],
    ];
    let mut draws = Draws(7);
    configs.extend((0..20).map(|_| draws.joints()));
    for q in &configs {
        let urdf = model.flange_pose(q);
        let dh = ik::dh_forward(q);
        let err = ik::pose_error(&urdf, &dh);
        assert!(err < 1e-6, "q = {q:?}: URDF vs DH pose error {err}");
    }
}

#[test]
fn dh_forward_matches_hand_computed_zero_pose() {
    // At q = 0 the UR5 DH arm lies along -x: flange at (a2 + a3, -(d4 + d6), d1 - d5)
    // with the flange z axis along -y.
    let t = ik::dh_forward(&[0.0; 6]);
    let p = t.w_axis.truncate();
    let want = glam::DVec3::new(ik::A2 + ik::A3, -(ik::D4 + ik::D6), ik::D1 - ik::D5);
    assert!((p - want).length() < 1e-12, "{p:?} vs {want:?}");
    assert!((t.z_axis.truncate() - glam::DVec3::new(0.0, -1.0, 0.0)).length() < 1e-12);
}

#[test]
fn ik_round_trip_on_1000_random_reachable_poses() {
    let mut draws = Draws(42);
    let mut nearest_recovered = 0;
    let mut max_err = 0.0_f64;
    let mut total_solutions = 0;
    for _ in 0..1000 {
        let q = draws.joints();
        let pose = ik::dh_forward(&q);
        let all = ik::inverse_all(&pose, q[5]);
        assert!(
            !all.is_empty(),
            "no IK solution for a reachable pose at q = {q:?}"
        );
        total_solutions += all.len();
        for s in &all {
            let err = ik::pose_error(&ik::dh_forward(s), &pose);
            max_err = max_err.max(err);
            assert!(
                err < 1e-8,
                "solution {s:?} of q = {q:?} misses the pose by {err}"
            );
        }
        // The nearest solution to q itself is q (same branch), unless the wrist is singular.
        let near = ik::inverse_nearest(&pose, &q, 1e-8).expect("nearest solution");
        if ik::joint_distance(&near, &q) < 1e-6 {
            nearest_recovered += 1;
        } else {
            assert!(q[4].sin().abs() < 1e-3, "q = {q:?} not recovered: {near:?}");
        }
    }
    assert!(
        nearest_recovered >= 995,
        "recovered {nearest_recovered}/1000"
    );
    // Up to 8 solutions each; the second shoulder branch is out of the elbow's reach for some.
    assert!(total_solutions <= 8000 && total_solutions > 1000);
    println!(
        "IK round trip: max pose error {max_err:.2e}, {total_solutions} solutions, {nearest_recovered}/1000 recovered"
    );
}

#[test]
fn unreachable_and_nan_poses_give_no_solution() {
    let far = DMat4::from_translation(glam::DVec3::new(2.0, 0.0, 0.5));
    assert!(ik::inverse_all(&far, 0.0).is_empty());
    assert!(ik::inverse_nearest(&far, &[0.0; 6], 1e-6).is_none());
    let nan = DMat4::from_translation(glam::DVec3::new(f64::NAN, 0.0, 0.5));
    assert!(ik::inverse_all(&nan, 0.0).is_empty());
}

#[test]
fn gripper_constants_agree_with_the_urdf() {
    let model = RobotModel::ur5_2f85().unwrap();
    let tcp = model.flange_from_tcp();
    // tcp lies TCP_M along the flange z axis.
    let p = tcp.w_axis.truncate();
    assert!(
        (p - glam::DVec3::new(0.0, 0.0, gripper::TCP_M)).length() < 1e-12,
        "{p:?}"
    );
    // Pads: at zero travel the faces are STROKE_M apart; at full travel they meet.
    let left = model.link("left_pad").unwrap();
    let right = model.link("right_pad").unwrap();
    for (travel, opening) in [(0.0, gripper::STROKE_M), (gripper::PAD_TRAVEL_M, 0.0)] {
        let poses = model.link_poses(&[0.0; 6], travel);
        let g = poses[model.gripper_link].inverse();
        let yl = (g * poses[left]).w_axis.y - 0.5 * gripper::PAD_THICKNESS_M;
        let yr = (g * poses[right]).w_axis.y + 0.5 * gripper::PAD_THICKNESS_M;
        assert!(
            ((yl - yr) - opening).abs() < 1e-12,
            "travel {travel}: faces {yl} {yr}"
        );
    }
    // Palm box.
    let palm = &model.links[model.gripper_link].collisions[0];
    match palm.shape {
        robots::model::Shape::Box { half_extents_m } => {
            let want = glam::DVec3::new(
                gripper::PALM_DEPTH_M,
                gripper::PALM_WIDTH_M,
                gripper::PALM_HEIGHT_M,
            );
            assert!(
                (half_extents_m * 2.0 - want).length() < 1e-12,
                "{half_extents_m:?}"
            );
            assert!((palm.link_from_shape.w_axis.x - 0.5 * gripper::PALM_DEPTH_M).abs() < 1e-12);
        }
        other => panic!("palm is {other:?}"),
    }
    let mass: f64 = ["robotiq_base", "left_pad", "right_pad"]
        .iter()
        .map(|n| model.links[model.link(n).unwrap()].mass_kg)
        .sum();
    assert!((mass - (gripper::PALM_MASS_KG + 2.0 * gripper::FINGER_MASS_KG)).abs() < 1e-12);
}

#[test]
fn malformed_urdf_is_refused_naming_the_element() {
    let good = robots::model::UR5_2F85_URDF;
    let cases = [
        (
            good.replacen(
                "<parent link=\"forearm_link\"/>",
                "<parent link=\"forearm\"/>",
                1,
            ),
            "wrist_1_joint",
        ),
        (
            good.replacen(
                "<cylinder radius=\"0.04\" length=\"0.30\"/>",
                "<cylinder radius=\"-0.04\" length=\"0.30\"/>",
                1,
            ),
            "forearm_tube",
        ),
        (
            good.replacen(
                "lower=\"-3.141592653589793\" upper=\"3.141592653589793\"",
                "lower=\"1\" upper=\"-1\"",
                1,
            ),
            "elbow_joint",
        ),
        (
            good.replacen("name=\"tcp_joint\"", "name=\"shoulder_pan_joint\"", 1),
            "shoulder_pan_joint",
        ),
        (good.replacen("<link name=\"tcp\"/>", "", 1), "tcp"),
    ];
    for (text, element) in cases {
        match RobotModel::from_urdf_str(&text) {
            Err(e @ ModelError::BadElement { .. }) => {
                let msg = e.to_string();
                assert!(msg.contains(element), "{msg:?} does not name {element}");
            }
            other => panic!("expected a BadElement naming {element}, got {other:?}"),
        }
    }
    assert!(matches!(
        RobotModel::from_urdf_str("<robot name=\"x\"><link name=\"a\"></robot>"),
        Err(ModelError::Parse(_))
    ));
}

#[test]
fn bundled_urdf_passes_check_urdf_when_installed() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("urdf/ur5_2f85.urdf");
    match std::process::Command::new("check_urdf").arg(&path).output() {
        Err(_) => println!("SKIPPED: check_urdf (Debian liburdfdom-tools) is not installed"),
        Ok(out) => {
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert!(
                out.status.success(),
                "check_urdf failed: {stdout}{}",
                String::from_utf8_lossy(&out.stderr)
            );
            assert!(stdout.contains("Successfully Parsed XML"), "{stdout}");
            assert!(stdout.contains("root Link: base_link"), "{stdout}");
            println!("check_urdf passed");
        }
    }
}

#[test]
fn scan_views_as_wrist_camera_poses() {
    use robots::execute::ExecConfig;
    use scenes::{Catalogue, Intrinsics, ViewRole};
    let model = RobotModel::ur5_2f85().unwrap();
    let cfg = ExecConfig::default();
    assert!(
        robots::execute::home_joints(&model, &cfg).is_some(),
        "home unreachable"
    );
    let catalogue = Catalogue::standard();
    let scene = scenes::Scene {
        name: "empty".into(),
        seed: 0,
        table: scenes::generate::standard_table(),
        objects: Vec::new(),
    };
    let camera_from_flange = model.flange_from_camera().inverse();
    for seed in [0_u64, 1, 2] {
        let views: Vec<_> = scenes::rig::standard_views(Intrinsics::d455_640x480(), seed)
            .unwrap()
            .into_iter()
            .filter(|v| v.role == ViewRole::Scan)
            .collect();
        assert_eq!(views.len(), 16);
        let reach = robots::reach::view_reachability(&model, &scene, &catalogue, &views, &cfg);
        let unreachable: Vec<String> = reach
            .iter()
            .filter(|r| !r.is_reachable())
            .map(|r| {
                format!(
                    "view {}: {}",
                    r.view,
                    r.collision
                        .clone()
                        .unwrap_or_else(|| "no IK solution".into())
                )
            })
            .collect();
        println!(
            "seed {seed}: {}/16 scan views reachable as wrist-camera poses; unreachable: {unreachable:?}",
            16 - unreachable.len()
        );
        for (r, v) in reach.iter().zip(&views) {
            if let Some(q) = r.joints_rad {
                // The camera lands on the view pose.
                let cam = model.flange_pose(&q) * camera_from_flange.inverse();
                let want =
                    DMat4::from_cols_array(&v.world_from_camera.to_cols_array().map(f64::from));
                let err = ik::pose_error(&cam, &want);
                assert!(err < 1e-5, "view {}: camera pose error {err}", r.view);
            }
        }
    }
}

#[test]
fn collision_check_sees_the_table_and_objects() {
    use robots::collision::{LinkSet, Obstacle, Obstacles, contacts};
    use robots::execute::{ExecConfig, home_joints};
    let model = RobotModel::ur5_2f85().unwrap();
    let catalogue = scenes::Catalogue::standard();
    let mut scene = scenes::Scene {
        name: "one can".into(),
        seed: 0,
        table: scenes::generate::standard_table(),
        objects: vec![scenes::PlacedObject {
            instance_id: 1,
            type_name: "can".into(),
            world_from_object: glam::Mat4::from_translation(glam::Vec3::new(0.45, 0.0, 0.0)),
        }],
    };
    let obstacles = Obstacles::from_scene(&scene, &catalogue);
    let home = home_joints(&model, &ExecConfig::default()).unwrap();
    assert!(
        contacts(&model, &obstacles, &home, 0.0, LinkSet::All, 0.0, &|_| {
            false
        })
        .is_empty()
    );
    // Tool pointing down with the pad centre 1 cm below the table top, beside the can.
    let down = |x: f64, y: f64, z: f64| {
        ik::pose_from_axes(
            glam::DVec3::NEG_Z,
            glam::DVec3::Y,
            glam::DVec3::X,
            glam::DVec3::new(x, y, z),
        ) * model.flange_from_tcp().inverse()
    };
    let q = ik::inverse_nearest(&down(0.45, 0.25, -0.01), &home, 1e-6).unwrap();
    let hits = contacts(
        &model,
        &obstacles,
        &q,
        0.0,
        LinkSet::GripperOnly,
        0.0,
        &|_| false,
    );
    assert!(
        hits.iter().any(|c| c.obstacle == Obstacle::Table),
        "{hits:?}"
    );
    // Pads around the can top (palm above it): the open gripper (85 mm) clears the 66 mm can...
    let q = ik::inverse_nearest(&down(0.45, 0.0, 0.095), &home, 1e-6).unwrap();
    let open = contacts(
        &model,
        &obstacles,
        &q,
        0.0,
        LinkSet::GripperOnly,
        0.0,
        &|_| false,
    );
    assert!(open.is_empty(), "{open:?}");
    // ... a nearly closed one does not.
    let closed = contacts(
        &model,
        &obstacles,
        &q,
        0.04,
        LinkSet::GripperOnly,
        0.0,
        &|_| false,
    );
    assert!(
        closed.iter().any(|c| c.obstacle == Obstacle::Object(1)),
        "{closed:?}"
    );
    // Ignoring the can removes those contacts.
    let ignored = contacts(
        &model,
        &obstacles,
        &q,
        0.04,
        LinkSet::GripperOnly,
        0.0,
        &|o| o == Obstacle::Object(1),
    );
    assert!(ignored.is_empty(), "{ignored:?}");
    scene.objects.clear();
    let empty = Obstacles::from_scene(&scene, &catalogue);
    assert!(contacts(&model, &empty, &q, 0.04, LinkSet::All, 0.0, &|_| false).is_empty());
}

#[test]
fn planned_paths_respect_the_joint_speed_limit_and_stay_straight() {
    use robots::execute::{ExecConfig, home_joints};
    use robots::plan;
    let model = RobotModel::ur5_2f85().unwrap();
    let cfg = ExecConfig::default();
    let home = home_joints(&model, &cfg).unwrap();
    let start = plan::tcp_at(&model, &home);
    let goal = DMat4::from_translation(glam::DVec3::new(0.15, -0.10, -0.30)) * start;
    for limit in [ik::JOINT_SPEED_LIMIT_RADPS, 0.2] {
        let path = plan::straight_path(&model, &home, &goal, 0.10, limit, 0.01, "test").unwrap();
        let top = path.max_joint_speed_radps();
        assert!(top <= limit * (1.0 + 1e-9), "joint speed {top} > {limit}");
        // Peak tool speed 0.10 m/s on a 0.37 m line: at least 1.5 * 0.37 / 0.10 s.
        let length = (goal.w_axis - start.w_axis).truncate().length();
        assert!(path.duration_secs() >= 1.5 * length / 0.10 - 1e-9);
        let (p0, p1) = (start.w_axis.truncate(), goal.w_axis.truncate());
        for (_, q) in &path.knots {
            let p = plan::tcp_position(&model, q);
            let along = (p - p0).dot((p1 - p0).normalize());
            let off = ((p - p0) - (p1 - p0).normalize() * along).length();
            assert!(off < 1e-6, "knot {p:?} is {off} m off the line");
        }
        let end = path.knots.last().unwrap().1;
        assert!(ik::pose_error(&plan::tcp_at(&model, &end), &goal) < 1e-6);
    }
    let far = [home[0] + 2.0, home[1], home[2], home[3], home[4], home[5]];
    let mv = plan::joint_move(&home, &far, 0.5, 16);
    assert!(
        mv.max_joint_speed_radps() <= 0.5 * (1.0 + 1e-9),
        "{}",
        mv.max_joint_speed_radps()
    );
}

#[test]
fn reachable_scan_and_update_views_put_the_camera_on_the_pose_without_collision() {
    use robots::collision::{LinkSet, Obstacles, contacts};
    use robots::execute::ExecConfig;
    use robots::reach::WristReach;
    use scenes::generate::SceneGenConfig;
    use scenes::presets::Preset;
    use scenes::rig::{RigConfig, fov_y_rad};
    use scenes::{Catalogue, Intrinsics, ViewRole};
    let model = RobotModel::ur5_2f85().unwrap();
    let cfg = ExecConfig::default();
    let catalogue = Catalogue::standard();
    let scene = Preset::Smoke
        .generate(0, &SceneGenConfig::default(), &catalogue)
        .unwrap()
        .remove(0);
    let intr = Intrinsics::d455_640x480();
    let positions: Vec<_> = scene
        .objects
        .iter()
        .map(|o| o.world_from_object.w_axis.truncate())
        .collect();
    let rig = RigConfig::for_objects(&positions, fov_y_rad(&intr));
    let wrist = WristReach::new(&model, &scene, &catalogue, &cfg);
    let nominal = rig.views(intr, 0).unwrap();
    let placed = rig.reachable_views(intr, 0, &|v| wrist.joints(v)).unwrap();
    let obstacles = Obstacles::from_scene(&scene, &catalogue);
    let camera_from_flange = model.flange_from_camera().inverse();
    let mut moved = 0;
    for (p, n) in placed.iter().zip(&nominal) {
        if p.role == ViewRole::Eval {
            assert!(p.wrist_joints_rad.is_none());
            continue;
        }
        let q = p.wrist_joints_rad.expect("arm views carry joints");
        let cam = model.flange_pose(&q) * camera_from_flange.inverse();
        let want = DMat4::from_cols_array(&p.world_from_camera.to_cols_array().map(f64::from));
        let err = ik::pose_error(&cam, &want);
        assert!(err < 1e-5, "view {}: camera pose error {err}", p.index);
        let touching = contacts(&model, &obstacles, &q, 0.0, LinkSet::All, 0.0, &|_| false);
        assert!(
            touching.is_empty(),
            "view {} collides: {}",
            p.index,
            touching.len()
        );
        for (j, (v, (lo, hi))) in q.iter().zip(ik::JOINT_LIMITS_RAD).enumerate() {
            assert!((lo..=hi).contains(v), "view {} joint {j} = {v}", p.index);
        }
        if p.world_from_camera != n.world_from_camera {
            moved += 1;
            assert!(
                wrist.joints(n).is_none(),
                "view {} moved though its nominal pose is reachable",
                p.index
            );
        }
    }
    // The smoke scene's rig has views the arm cannot take at their nominal pose.
    assert!(moved > 0);
}
