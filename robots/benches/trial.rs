//! One grasp trial, planning and simulation: a top-down grasp of a 0.2 kg block among four
//! other objects, executed through approach, close, lift and the 3 s hold, in every physics
//! engine compiled in (`trial/plan_and_simulate_box_grasp` is rapier, for continuity with
//! earlier reports; `trial/mujoco` needs `--features mujoco`).

use criterion::{Criterion, criterion_group, criterion_main};
use glam::{Mat3, Mat4, Vec3};
use grasp::Grasp;
use robots::PhysicsBackend;
use robots::execute::{ExecConfig, execute_grasp_on};
use robots::model::RobotModel;
use scenes::{Catalogue, PlacedObject, Scene};

fn trial(c: &mut Criterion) {
    let mut catalogue = Catalogue::standard();
    if let Some(block) = catalogue.types.iter_mut().find(|t| t.name == "toy block") {
        block.mass_kg = 0.2;
    }
    let object = |id: u16, name: &str, at: Vec3| PlacedObject {
        instance_id: id,
        type_name: name.into(),
        world_from_object: Mat4::from_translation(at),
    };
    let scene = Scene {
        name: "bench".into(),
        seed: 0,
        table: scenes::generate::standard_table(),
        objects: vec![
            object(1, "toy block", Vec3::new(0.45, 0.0, 0.0)),
            object(2, "can", Vec3::new(0.45, -0.18, 0.0)),
            object(3, "can", Vec3::new(0.30, 0.20, 0.0)),
            object(4, "toy block", Vec3::new(0.60, 0.15, 0.0)),
            object(5, "toy block", Vec3::new(0.62, -0.25, 0.0)),
        ],
    };
    let grasp = Grasp {
        score: 1.0,
        width_m: 0.05,
        height_m: 0.022,
        depth_m: 0.02,
        rotation: Mat3::from_cols(Vec3::NEG_Z, Vec3::Y, Vec3::X),
        translation: Vec3::new(0.45, 0.0, 0.025),
        object_id: 1,
    };
    let model = RobotModel::ur5_2f85().expect("bundled URDF");
    let cfg = ExecConfig::default();
    let mut group = c.benchmark_group("trial");
    group.sample_size(20);
    for engine in PhysicsBackend::ALL {
        let run = || {
            execute_grasp_on(engine, &model, &scene, &catalogue, 1, &grasp, &cfg).expect("trial")
        };
        let check = run();
        assert!(
            check.success,
            "bench trial must be a full (successful) trial in {}: {check:?}",
            engine.name()
        );
        let name = match engine {
            PhysicsBackend::Rapier => "plan_and_simulate_box_grasp",
            #[allow(unreachable_patterns)]
            other => other.name(),
        };
        group.bench_function(name, |b| b.iter(run));
    }
    group.finish();
}

criterion_group!(benches, trial);
criterion_main!(benches);
