//! Physics: grasps of a 0.2 kg box executed in rapier, failure reasons, determinism,
//! bad input, pick-and-place, the keyframes a trial records.

use glam::{Mat3, Mat4, Vec2, Vec3};
use grasp::Grasp;
use robots::execute::{
    ExecConfig, ExecError, FailureReason, Keyframe, PlaceTarget, TrialPhase, execute_grasp,
    pick_and_place,
};
use scenes::{Catalogue, PlacedObject, Scene};

/// The catalogue with the 5 cm "toy block" made 0.2 kg.
fn catalogue() -> Catalogue {
    let mut catalogue = Catalogue::standard();
    let block = catalogue
        .types
        .iter_mut()
        .find(|t| t.name == "toy block")
        .unwrap();
    block.mass_kg = 0.2;
    catalogue
}

fn object(id: u16, type_name: &str, at: Vec3) -> PlacedObject {
    PlacedObject {
        instance_id: id,
        type_name: type_name.into(),
        world_from_object: Mat4::from_translation(at),
    }
}

fn scene(objects: Vec<PlacedObject>) -> Scene {
    Scene {
        name: "box-test".into(),
        seed: 0,
        table: scenes::generate::standard_table(),
        objects,
    }
}

const BOX_AT: Vec3 = Vec3::new(0.45, 0.0, 0.0);

/// A top-down grasp (approach -z, closing y) of the 5 cm block at `centre`.
fn top_down(centre: Vec3) -> Grasp {
    Grasp {
        score: 1.0,
        width_m: 0.05,
        height_m: 0.022,
        depth_m: 0.02,
        rotation: Mat3::from_cols(Vec3::NEG_Z, Vec3::Y, Vec3::X),
        translation: centre,
        object_id: 1,
    }
}

#[test]
fn box_grasped_at_its_centre_is_held_for_3_s_with_under_5_mm_slip() {
    let s = scene(vec![object(1, "toy block", BOX_AT)]);
    let cfg = ExecConfig::default();
    let o = execute_grasp(
        &s,
        &catalogue(),
        1,
        &top_down(BOX_AT + Vec3::Z * 0.025),
        &cfg,
    )
    .unwrap();
    println!("{o:?}");
    assert!(o.success, "{o:?}");
    assert_eq!(o.failure, None);
    assert!(o.lift_height_m >= 0.10, "{o:?}");
    assert!(o.slip_m < 0.005, "slip {} m", o.slip_m);
    assert!(o.simulated_secs as f64 >= cfg.hold_secs, "{o:?}");
    // The pads squeeze the 50 mm block: opening just under 50 mm (penetration ~1 mm).
    assert!(
        (o.final_opening_m - 0.05).abs() < 0.003,
        "opening {}",
        o.final_opening_m
    );
}

#[test]
fn box_grasped_at_its_edge_fails() {
    // Grasp centre moved along the pad width (world x) so the pads catch only the outer 2 mm
    // of the block: the block pivots out of the pads.
    let s = scene(vec![object(1, "toy block", BOX_AT)]);
    let edge = BOX_AT + Vec3::new(0.025 + 0.011 - 0.002, 0.0, 0.025);
    let o = execute_grasp(&s, &catalogue(), 1, &top_down(edge), &ExecConfig::default()).unwrap();
    println!("{o:?}");
    assert!(!o.success, "{o:?}");
    assert!(
        matches!(
            o.failure,
            Some(FailureReason::Slipped | FailureReason::Missed)
        ),
        "{o:?}"
    );
}

#[test]
fn grasp_whose_approach_crosses_a_neighbour_fails_with_arm_collision() {
    // A 12 cm can 7.5 cm beside the block: the open pads and the palm come down on it.
    let s = scene(vec![
        object(1, "toy block", BOX_AT),
        object(2, "can", BOX_AT + Vec3::new(0.0, 0.075, 0.0)),
    ]);
    let o = execute_grasp(
        &s,
        &catalogue(),
        1,
        &top_down(BOX_AT + Vec3::Z * 0.025),
        &ExecConfig::default(),
    )
    .unwrap();
    println!("{o:?}");
    assert_eq!(o.failure, Some(FailureReason::ArmCollision), "{o:?}");
    assert!(o.detail.contains("Object(2)"), "{}", o.detail);
    // Without the neighbour the same grasp succeeds.
    let alone = scene(vec![object(1, "toy block", BOX_AT)]);
    let o = execute_grasp(
        &alone,
        &catalogue(),
        1,
        &top_down(BOX_AT + Vec3::Z * 0.025),
        &ExecConfig::default(),
    )
    .unwrap();
    assert!(o.success, "{o:?}");
}

#[test]
fn execution_is_deterministic() {
    let s = scene(vec![
        object(1, "toy block", BOX_AT),
        object(2, "can", Vec3::new(0.45, -0.15, 0.0)),
    ]);
    let g = top_down(BOX_AT + Vec3::new(0.005, 0.004, 0.025));
    let run = || {
        let mut o = execute_grasp(&s, &catalogue(), 1, &g, &ExecConfig::default()).unwrap();
        o.wall_secs = 0.0;
        serde_json::to_vec(&o).unwrap()
    };
    let a = run();
    let b = run();
    assert_eq!(a, b);
}

#[test]
fn unreachable_and_nan_grasps_are_recorded_failures() {
    let s = scene(vec![object(1, "toy block", BOX_AT)]);
    let cfg = ExecConfig::default();
    let mut nan = top_down(BOX_AT);
    nan.translation.x = f32::NAN;
    let o = execute_grasp(&s, &catalogue(), 1, &nan, &cfg).unwrap();
    assert_eq!(o.failure, Some(FailureReason::IkUnreachable), "{o:?}");
    let mut bad_rotation = top_down(BOX_AT);
    bad_rotation.rotation = Mat3::from_diagonal(Vec3::new(2.0, 1.0, 1.0));
    let o = execute_grasp(&s, &catalogue(), 1, &bad_rotation, &cfg).unwrap();
    assert_eq!(o.failure, Some(FailureReason::IkUnreachable), "{o:?}");
    let far = top_down(Vec3::new(1.5, 0.0, 0.025));
    let o = execute_grasp(&s, &catalogue(), 1, &far, &cfg).unwrap();
    assert_eq!(o.failure, Some(FailureReason::IkUnreachable), "{o:?}");
}

#[test]
fn bad_input_is_an_error_naming_it() {
    let s = scene(vec![object(1, "toy block", BOX_AT)]);
    let g = top_down(BOX_AT + Vec3::Z * 0.025);
    let err = execute_grasp(&s, &catalogue(), 9, &g, &ExecConfig::default()).unwrap_err();
    assert!(
        matches!(err, ExecError::NoSuchTarget { instance_id: 9, .. }),
        "{err}"
    );
    let cfg = ExecConfig {
        grip_force_n: 500.0,
        ..ExecConfig::default()
    };
    let err = execute_grasp(&s, &catalogue(), 1, &g, &cfg).unwrap_err();
    assert!(err.to_string().contains("grip_force_n"), "{err}");
    let odd = scene(vec![object(1, "no such thing", BOX_AT)]);
    let err = execute_grasp(&odd, &catalogue(), 1, &g, &ExecConfig::default()).unwrap_err();
    assert!(err.to_string().contains("no such thing"), "{err}");
}

#[test]
fn failure_reasons_serialise_to_the_table2_keys() {
    let names: Vec<String> = [
        FailureReason::NoTargetFound,
        FailureReason::NoProposal,
        FailureReason::IkUnreachable,
        FailureReason::ArmCollision,
        FailureReason::Missed,
        FailureReason::Slipped,
        FailureReason::WrongObject,
    ]
    .iter()
    .map(|r| serde_json::to_string(r).unwrap())
    .collect();
    assert_eq!(
        names,
        [
            "\"no_target_found\"",
            "\"no_proposal\"",
            "\"ik_unreachable\"",
            "\"arm_collision\"",
            "\"missed\"",
            "\"slipped\"",
            "\"wrong_object\""
        ]
    );
}

#[test]
fn pick_and_place_moves_the_box_to_the_place_position() {
    let s = scene(vec![object(1, "toy block", BOX_AT)]);
    let place = PlaceTarget {
        xy_world: Vec2::new(0.40, 0.15),
        release_height_m: 0.01,
    };
    let o = pick_and_place(
        &s,
        &catalogue(),
        1,
        &top_down(BOX_AT + Vec3::Z * 0.025),
        &place,
        &ExecConfig::default(),
    )
    .unwrap();
    println!("{o:?}");
    assert!(o.pick.success, "{o:?}");
    assert!(o.placed, "{o:?}");
    let p = o.world_from_object_final.w_axis;
    assert!(
        (Vec2::new(p.x, p.y) - place.xy_world).length() < 0.02,
        "{p:?}"
    );
    assert!(p.z.abs() < 0.005, "block not on the table: {p:?}");
    // The end-effector moved by about the block's horizontal offset (the release drop of
    // 1 cm lets the block shift by up to ~1 cm).
    let moved = o.world_from_ee_after.w_axis - o.world_from_ee_before.w_axis;
    let block_moved = p - s.objects[0].world_from_object.w_axis;
    let diff = (Vec2::new(moved.x, moved.y) - Vec2::new(block_moved.x, block_moved.y)).length();
    println!("end-effector vs block displacement: {diff:.4} m");
    assert!(diff < 0.02, "{diff}");
}

#[test]
fn lifting_a_neighbour_instead_of_the_target_is_wrong_object() {
    // The grasp is on block 2, the target is block 1.
    let s = scene(vec![
        object(1, "toy block", BOX_AT),
        object(2, "toy block", BOX_AT + Vec3::new(0.0, 0.20, 0.0)),
    ]);
    let g = top_down(BOX_AT + Vec3::new(0.0, 0.20, 0.025));
    let o = execute_grasp(&s, &catalogue(), 1, &g, &ExecConfig::default()).unwrap();
    println!("{o:?}");
    assert_eq!(o.failure, Some(FailureReason::WrongObject), "{o:?}");
}

#[test]
fn first_feasible_grasp_skips_unplannable_proposals() {
    use robots::execute::{check_grasp, execute_first_feasible};
    use robots::model::RobotModel;
    let model = RobotModel::ur5_2f85().unwrap();
    let s = scene(vec![object(1, "toy block", BOX_AT)]);
    let cfg = ExecConfig::default();
    let far = top_down(Vec3::new(1.5, 0.0, 0.025));
    let good = top_down(BOX_AT + Vec3::Z * 0.025);
    let why = check_grasp(&model, &s, &catalogue(), 1, &far, &cfg).unwrap();
    assert_eq!(why.map(|w| w.0), Some(FailureReason::IkUnreachable));
    assert_eq!(
        check_grasp(&model, &s, &catalogue(), 1, &good, &cfg).unwrap(),
        None
    );
    let (index, o) =
        execute_first_feasible(&model, &s, &catalogue(), 1, &[far, good], &cfg).unwrap();
    assert_eq!(index, Some(1));
    assert!(o.success, "{o:?}");
    let (index, o) = execute_first_feasible(&model, &s, &catalogue(), 1, &[far], &cfg).unwrap();
    assert_eq!(
        (index, o.failure),
        (None, Some(FailureReason::IkUnreachable))
    );
    let (_, o) = execute_first_feasible(&model, &s, &catalogue(), 1, &[], &cfg).unwrap();
    assert_eq!(o.failure, Some(FailureReason::NoProposal));
}

#[test]
fn coupled_pads_centre_an_off_centre_box() {
    // The grasp centre is 8 mm beside the block's centre along the closing axis: the coupled
    // pads push the block to the middle and end with equal travel.
    let s = scene(vec![object(1, "toy block", BOX_AT)]);
    let g = top_down(BOX_AT + Vec3::new(0.0, 0.008, 0.025));
    let o = execute_grasp(&s, &catalogue(), 1, &g, &ExecConfig::default()).unwrap();
    println!("{o:?}");
    assert!(o.success, "{o:?}");
    let [l, r] = o.final_pad_travel_m;
    assert!((l - r).abs() < 0.001, "pad travels {l} {r}");
    assert!((o.final_opening_m - 0.05).abs() < 0.003, "{o:?}");
}

/// The 0.2 kg block at [`BOX_AT`] (instance 1) with a second one 15 cm beside it.
fn two_blocks() -> Scene {
    scene(vec![
        object(1, "toy block", BOX_AT),
        object(2, "toy block", BOX_AT + Vec3::new(0.0, 0.15, 0.0)),
    ])
}

#[test]
fn keyframes_of_a_success_come_in_phase_order_with_the_block_lifted() {
    let (catalogue, scene) = (catalogue(), two_blocks());
    let cfg = ExecConfig::default();
    let g = top_down(BOX_AT + Vec3::Z * 0.025);
    let o = execute_grasp(&scene, &catalogue, 1, &g, &cfg).unwrap();
    assert!(o.success, "{o:?}");
    let phases: Vec<TrialPhase> = o.keyframes.iter().map(|k| k.phase).collect();
    assert_eq!(phases, TrialPhase::ALL);
    for w in o.keyframes.windows(2) {
        assert!(w[0].simulated_secs <= w[1].simulated_secs, "{w:?}");
    }
    let [pre, closed, lifted, end] = [0, 1, 2, 3].map(|i| &o.keyframes[i]);
    assert!(pre.simulated_secs >= cfg.settle_secs - 1e-9);
    assert_eq!(end.simulated_secs as f32, o.simulated_secs);
    // Every object, scene order; the target up by the lift, the other one in place.
    for k in &o.keyframes {
        let ids: Vec<u16> = k.objects.iter().map(|x| x.instance_id).collect();
        assert_eq!(ids, [1, 2]);
        assert_eq!(k.objects[1].scene_index, 1);
    }
    let z = |k: &Keyframe, id| k.world_from_object(id).unwrap().w_axis.z;
    assert!(
        z(lifted, 1) - z(pre, 1) > 0.1,
        "{} {}",
        z(pre, 1),
        z(lifted, 1)
    );
    assert!((z(end, 2) - z(pre, 2)).abs() < 1e-3);
    // The pads closed on the 5 cm block, the gripper went up with it.
    assert!(pre.pad_travel_m[0] < closed.pad_travel_m[0]);
    assert!(closed.pad_travel_m[0] < robots::gripper::PAD_TRAVEL_M - 0.0015);
    assert!(lifted.world_from_gripper.w_axis.z - closed.world_from_gripper.w_axis.z > 0.1);
    assert_eq!(end.arm_joints_rad, lifted.arm_joints_rad);
    assert_eq!(Some(closed.arm_joints_rad), o.grasp_joints_rad);
    // Deterministic, keyframes included (wall time aside).
    let again = execute_grasp(&scene, &catalogue, 1, &g, &cfg).unwrap();
    assert_eq!(again.keyframes, o.keyframes);
}

#[test]
fn keyframes_stop_where_the_trial_ended() {
    let (catalogue, scene) = (catalogue(), two_blocks());
    let cfg = ExecConfig::default();
    // Closing on air above the block: a miss after the close, no lift.
    let air = top_down(BOX_AT + Vec3::Z * 0.2);
    let o = execute_grasp(&scene, &catalogue, 1, &air, &cfg).unwrap();
    assert_eq!(o.failure, Some(FailureReason::Missed), "{o:?}");
    let phases: Vec<TrialPhase> = o.keyframes.iter().map(|k| k.phase).collect();
    assert_eq!(phases, [TrialPhase::PreGrasp, TrialPhase::Closed]);
    // Out of reach: a planning failure, nothing simulated, no keyframes.
    let far = top_down(Vec3::new(1.5, 0.0, 0.025));
    let o = execute_grasp(&scene, &catalogue, 1, &far, &cfg).unwrap();
    assert_eq!(o.failure, Some(FailureReason::IkUnreachable), "{o:?}");
    assert!(o.keyframes.is_empty());
}
