//! Golden bit-identity check of the grasp protocol and the settling simulation.
//!
//! A seeded generated scene (settled with `scenes::physics::settle`), top-down grasps of every
//! object, `check_grasp`, `execute_first_feasible` and two `pick_and_place` runs; every
//! outcome field that the simulation determines (success, failure reason, lift height, slip,
//! pad travels, simulated time, planned time, final object and end-effector poses) is
//! recorded with its exact f32 / f64 bit pattern.
//!
//! Where the values came from: `GOLDEN` (`tests/golden/protocol.txt`) was printed by this test (run with
//! `GOLDEN_PRINT=1 cargo test --release -p robots --test protocol_golden -- --nocapture`)
//! on the code before issue 14's refactor (commit `e82ec51`, `robots/src/execute.rs` as one
//! file with a private rapier `Sim`, `scenes::physics::settle` building its own bodies). The
//! refactor onto the physics backend trait and the shared body builders must reproduce them
//! bit for bit: same steps, same body and collider insertion order, same floats. A change
//! that alters the simulation on purpose must re-capture them and say so in its commit.

use std::fmt::Write as _;

use glam::{Mat3, Mat4, Vec2, Vec3};
use grasp::Grasp;
use robots::execute::{
    ExecConfig, PlaceOutcome, PlaceTarget, TrialOutcome, check_grasp, execute_first_feasible,
    execute_grasp_with, pick_and_place,
};
use robots::model::RobotModel;
use scenes::generate::{SceneGenConfig, generate_scene, random_request};
use scenes::{Catalogue, PlacedObject, Scene};

/// Run seeds of the generated scenes (4 objects each; chosen for a mix of outcomes:
/// successes, a miss, arm collisions).
const SEEDS: [u64; 2] = [4, 8];

fn mat_bits(m: &Mat4) -> String {
    m.to_cols_array()
        .iter()
        .map(|v| format!("{:08x}", v.to_bits()))
        .collect::<Vec<_>>()
        .join(",")
}

fn trial_line(label: &str, o: &TrialOutcome) -> String {
    format!(
        "{label}: success={} failure={:?} lift={:08x} slip={:08x} opening={:08x} pads={:08x},{:08x} sim={:08x} planned={:016x} joints={}",
        o.success,
        o.failure,
        o.lift_height_m.to_bits(),
        o.slip_m.to_bits(),
        o.final_opening_m.to_bits(),
        o.final_pad_travel_m[0].to_bits(),
        o.final_pad_travel_m[1].to_bits(),
        o.simulated_secs.to_bits(),
        o.planned_secs.to_bits(),
        o.grasp_joints_rad.map_or("none".into(), |q| q
            .iter()
            .map(|v| format!("{:016x}", v.to_bits()))
            .collect::<Vec<_>>()
            .join(",")),
    )
}

fn place_lines(label: &str, o: &PlaceOutcome) -> String {
    format!(
        "{}\n{label} placed={} error={:08x}\n{label} ee_before={}\n{label} ee_after={}\n{label} object_final={}",
        trial_line(&format!("{label} pick"), &o.pick),
        o.placed,
        o.place_error_m.to_bits(),
        mat_bits(&o.world_from_ee_before),
        mat_bits(&o.world_from_ee_after),
        mat_bits(&o.world_from_object_final),
    )
}

/// A top-down grasp (approach -z, closing along world y) of an object: centred on its
/// world bounding box in x, y, 2 cm below its top, as wide as the box along y.
fn top_down(scene: &Scene, catalogue: &Catalogue, id: u16) -> Grasp {
    let o = scene.object(id).expect("object");
    let ty = catalogue.get(&o.type_name).expect("type");
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for p in ty.collision_hulls().iter().flatten() {
        let w = o.world_from_object.transform_point3(*p);
        lo = lo.min(w);
        hi = hi.max(w);
    }
    let centre = 0.5 * (lo + hi);
    Grasp {
        score: 1.0,
        width_m: (hi.y - lo.y).min(0.085),
        height_m: 0.022,
        depth_m: 0.02,
        rotation: Mat3::from_cols(Vec3::NEG_Z, Vec3::Y, Vec3::X),
        translation: Vec3::new(centre.x, centre.y, (hi.z - 0.02).max(0.5 * hi.z)),
        object_id: i32::from(id),
    }
}

/// The 0.2 kg block scene of `tests/physics.rs`: (catalogue, scene with blocks at `at`).
fn block_scene(at: &[Vec3]) -> (Catalogue, Scene) {
    let mut heavy = Catalogue::standard();
    if let Some(block) = heavy.types.iter_mut().find(|t| t.name == "toy block") {
        block.mass_kg = 0.2;
    }
    let objects = at
        .iter()
        .zip(1..)
        .map(|(p, id)| PlacedObject {
            instance_id: id,
            type_name: "toy block".into(),
            world_from_object: Mat4::from_translation(*p),
        })
        .collect();
    let scene = Scene {
        name: "golden-block".into(),
        seed: 0,
        table: scenes::generate::standard_table(),
        objects,
    };
    (heavy, scene)
}

/// A top-down grasp of the 5 cm block of `tests/physics.rs` centred at `centre`.
fn block_grasp(centre: Vec3) -> Grasp {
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

fn golden_text() -> String {
    let catalogue = Catalogue::standard();
    let model = RobotModel::ur5_2f85().expect("bundled URDF");
    let cfg = ExecConfig::default();
    let mut out = String::new();
    for seed in SEEDS {
        let request = random_request("golden", seed, 0, 4, &catalogue).expect("request");
        let scene = generate_scene(&request, seed, &SceneGenConfig::default(), &catalogue)
            .expect("generated scene");
        for o in &scene.objects {
            writeln!(
                out,
                "seed {seed} scene {} {:?}: {}",
                o.instance_id,
                o.type_name,
                mat_bits(&o.world_from_object)
            )
            .ok();
        }
        for o in &scene.objects {
            let g = top_down(&scene, &catalogue, o.instance_id);
            let check = check_grasp(&model, &scene, &catalogue, o.instance_id, &g, &cfg)
                .expect("check")
                .map(|c| c.0);
            writeln!(out, "seed {seed} check {}: {check:?}", o.instance_id).ok();
            let t = execute_grasp_with(&model, &scene, &catalogue, o.instance_id, &g, &cfg)
                .expect("trial");
            let label = format!("seed {seed} grasp {}", o.instance_id);
            writeln!(out, "{}", trial_line(&label, &t)).ok();
        }
        // First feasible: an unreachable grasp, then the last object's.
        let last = scene.objects[scene.objects.len() - 1].instance_id;
        let mut far = top_down(&scene, &catalogue, last);
        far.translation = Vec3::new(1.5, 0.0, 0.025);
        let good = top_down(&scene, &catalogue, last);
        let (index, t) =
            execute_first_feasible(&model, &scene, &catalogue, last, &[far, good], &cfg)
                .expect("first feasible");
        let label = format!("seed {seed} first-feasible {index:?}");
        writeln!(out, "{}", trial_line(&label, &t)).ok();
        // Pick-and-place of every object to a free spot.
        let place = PlaceTarget {
            xy_world: Vec2::new(0.35, 0.45),
            release_height_m: 0.01,
        };
        for o in &scene.objects {
            let g = top_down(&scene, &catalogue, o.instance_id);
            let p = pick_and_place(&scene, &catalogue, o.instance_id, &g, &place, &cfg)
                .expect("pick and place");
            let label = format!("seed {seed} place {}", o.instance_id);
            writeln!(out, "{}", place_lines(&label, &p)).ok();
        }
    }
    // The block scenes of `tests/physics.rs`: centred, off-centre, at the edge (slips or
    // misses), the wrong object, and a pick-and-place.
    let block_at = Vec3::new(0.45, 0.0, 0.0);
    let (heavy, one) = block_scene(&[block_at]);
    for (label, offset) in [
        ("centre", Vec3::new(0.0, 0.0, 0.025)),
        ("off-centre", Vec3::new(0.0, 0.008, 0.025)),
        ("edge", Vec3::new(0.025 + 0.011 - 0.002, 0.0, 0.025)),
    ] {
        let t = execute_grasp_with(
            &model,
            &one,
            &heavy,
            1,
            &block_grasp(block_at + offset),
            &cfg,
        )
        .expect("block trial");
        writeln!(out, "{}", trial_line(&format!("block {label}"), &t)).ok();
    }
    let (heavy, two) = block_scene(&[block_at, block_at + Vec3::new(0.0, 0.20, 0.0)]);
    let wrong = block_grasp(block_at + Vec3::new(0.0, 0.20, 0.025));
    let t = execute_grasp_with(&model, &two, &heavy, 1, &wrong, &cfg).expect("wrong object");
    writeln!(out, "{}", trial_line("block wrong-object", &t)).ok();
    let place = PlaceTarget {
        xy_world: Vec2::new(0.40, 0.15),
        release_height_m: 0.01,
    };
    let g = block_grasp(block_at + Vec3::Z * 0.025);
    let p = pick_and_place(&one, &heavy, 1, &g, &place, &cfg).expect("block place");
    writeln!(out, "{}", place_lines("block place", &p)).ok();
    out
}

/// Captured on the code before the refactor (see the file's doc comment).
const GOLDEN: &str = include_str!("golden/protocol.txt");

#[test]
fn protocol_outcomes_are_bit_identical_to_the_pre_refactor_capture() {
    let text = golden_text();
    if std::env::var_os("GOLDEN_PRINT").is_some() {
        println!("----- golden -----\n{text}----- end -----");
    }
    if text != GOLDEN {
        for (i, (got, want)) in text.lines().zip(GOLDEN.lines()).enumerate() {
            if got != want {
                panic!("line {i} differs:\n got  {got}\n want {want}");
            }
        }
        panic!(
            "line counts differ: got {}, want {}\n{text}",
            text.lines().count(),
            GOLDEN.lines().count()
        );
    }
}
