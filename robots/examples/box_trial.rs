//! Runs the box grasps of the physics tests and prints their outcomes (centre, edge,
//! neighbour), with wall times.

use glam::{Mat3, Mat4, Vec3};
use grasp::Grasp;
use robots::execute::{ExecConfig, execute_grasp};
use scenes::{Catalogue, PlacedObject, Scene};

fn main() {
    let mut catalogue = Catalogue::standard();
    for t in &mut catalogue.types {
        if t.name == "toy block" {
            t.mass_kg = 0.2;
        }
    }
    let scene = |objects: Vec<PlacedObject>| Scene {
        name: "box".into(),
        seed: 0,
        table: scenes::generate::standard_table(),
        objects,
    };
    let block = |id: u16, p: Vec3, name: &str| PlacedObject {
        instance_id: id,
        type_name: name.into(),
        world_from_object: Mat4::from_translation(p),
    };
    let down = Mat3::from_cols(Vec3::NEG_Z, Vec3::Y, Vec3::X);
    let grasp = |t: Vec3| Grasp {
        score: 1.0,
        width_m: 0.05,
        height_m: 0.022,
        depth_m: 0.02,
        rotation: down,
        translation: t,
        object_id: 1,
    };
    let cfg = ExecConfig::default();
    let single = scene(vec![block(1, Vec3::new(0.45, 0.0, 0.0), "toy block")]);
    for (label, s, g) in [
        ("centre", &single, grasp(Vec3::new(0.45, 0.0, 0.025))),
        ("edge", &single, grasp(Vec3::new(0.45 + 0.034, 0.0, 0.025))),
        ("edge2", &single, grasp(Vec3::new(0.45 + 0.030, 0.0, 0.025))),
        ("edge3", &single, grasp(Vec3::new(0.45 + 0.036, 0.0, 0.025))),
        ("edge-y", &single, grasp(Vec3::new(0.45, 0.025, 0.025))),
        (
            "neighbour",
            &scene(vec![
                block(1, Vec3::new(0.45, 0.0, 0.0), "toy block"),
                block(2, Vec3::new(0.45, 0.075, 0.0), "can"),
            ]),
            grasp(Vec3::new(0.45, 0.0, 0.025)),
        ),
    ] {
        let o = execute_grasp(s, &catalogue, 1, &g, &cfg).unwrap();
        println!("{label}: {}", serde_json::to_string(&o).unwrap());
    }
}
