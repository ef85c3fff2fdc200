//! The same grasps in every physics engine compiled in (rapier; MuJoCo with the `mujoco`
//! feature): a box between the pads is held, pads that miss fail, a box heavier than the
//! pads' friction can carry slips, an unstable simulation is a recorded failure.

use glam::{Mat3, Mat4, Vec3};
use grasp::Grasp;
use robots::execute::{ExecConfig, FailureReason, execute_grasp_on};
use robots::{PhysicsBackend, RobotModel};
use scenes::{Catalogue, PlacedObject, Scene};

const BOX_AT: Vec3 = Vec3::new(0.45, 0.0, 0.0);
/// Edge of the 5 cm toy block (m).
const BOX_SIDE_M: f32 = 0.05;

fn catalogue(mass_kg: f32) -> Catalogue {
    let mut catalogue = Catalogue::standard();
    let block = catalogue
        .types
        .iter_mut()
        .find(|t| t.name == "toy block")
        .unwrap();
    block.mass_kg = mass_kg;
    catalogue
}

fn block_friction() -> f64 {
    let c = Catalogue::standard();
    f64::from(
        c.types
            .iter()
            .find(|t| t.name == "toy block")
            .unwrap()
            .friction,
    )
}

fn scene() -> Scene {
    Scene {
        name: "engines".into(),
        seed: 0,
        table: scenes::generate::standard_table(),
        objects: vec![PlacedObject {
            instance_id: 1,
            type_name: "toy block".into(),
            world_from_object: Mat4::from_translation(BOX_AT),
        }],
    }
}

/// A top-down grasp (approach -z, closing along y) centred at `centre`.
fn top_down(centre: Vec3) -> Grasp {
    Grasp {
        score: 1.0,
        width_m: BOX_SIDE_M,
        height_m: 0.022,
        depth_m: 0.02,
        rotation: Mat3::from_cols(Vec3::NEG_Z, Vec3::Y, Vec3::X),
        translation: centre,
        object_id: 1,
    }
}

fn centre() -> Vec3 {
    BOX_AT + Vec3::Z * (0.5 * BOX_SIDE_M)
}

#[test]
fn every_engine_compiled_in_is_available() {
    for engine in PhysicsBackend::ALL {
        engine.check_available().unwrap();
    }
}

#[test]
fn a_box_between_the_pads_is_lifted_and_held_in_every_engine() {
    let model = RobotModel::ur5_2f85().unwrap();
    let cfg = ExecConfig::default();
    for engine in PhysicsBackend::ALL {
        let o = execute_grasp_on(
            engine,
            &model,
            &scene(),
            &catalogue(0.2),
            1,
            &top_down(centre()),
            &cfg,
        )
        .unwrap();
        println!("{}: {o:?}", engine.name());
        assert!(o.success, "{}: {o:?}", engine.name());
        assert!(o.lift_height_m >= 0.10, "{}: {o:?}", engine.name());
        assert!(o.slip_m < 0.005, "{}: slip {} m", engine.name(), o.slip_m);
        // The pads squeeze the 50 mm block: opening within 3 mm of it.
        assert!(
            (f64::from(o.final_opening_m) - f64::from(BOX_SIDE_M)).abs() < 0.003,
            "{}: opening {}",
            engine.name(),
            o.final_opening_m
        );
        // The coupling keeps the pads symmetric.
        let [l, r] = o.final_pad_travel_m;
        assert!((l - r).abs() < 1e-3, "{}: pads {l} {r}", engine.name());
    }
}

#[test]
fn pads_that_close_beside_the_box_miss_in_every_engine() {
    // The grasp centre 9 cm beside the block along the approach-normal axis x: the open pads
    // come down on the table next to it and close on nothing.
    let model = RobotModel::ur5_2f85().unwrap();
    let cfg = ExecConfig::default();
    for engine in PhysicsBackend::ALL {
        let o = execute_grasp_on(
            engine,
            &model,
            &scene(),
            &catalogue(0.2),
            1,
            &top_down(centre() + Vec3::X * 0.09),
            &cfg,
        )
        .unwrap();
        println!("{}: {o:?}", engine.name());
        assert!(!o.success, "{}: {o:?}", engine.name());
        assert_eq!(
            o.failure,
            Some(FailureReason::Missed),
            "{}: {o:?}",
            engine.name()
        );
        assert!(o.lift_height_m.abs() < 0.01, "{}: {o:?}", engine.name());
    }
}

/// The heaviest block two pads can hold: each presses with the grip force F, friction gives
/// at most mu F per pad along the faces, so m_max = 2 mu F / g (the lift's acceleration and
/// the torsional friction are second order at these speeds).
fn holdable_mass_kg(cfg: &ExecConfig) -> f64 {
    2.0 * block_friction() * cfg.grip_force_n / 9.81
}

#[test]
fn a_box_heavier_than_the_pads_friction_can_carry_slips_in_every_engine() {
    // Tolerance: a block at 0.7 m_max is held, one at 1.4 m_max is not, in every engine. The
    // grip force is the 2F-85's smallest (20 N) so that m_max stays a realistic ~2.4 kg.
    let model = RobotModel::ur5_2f85().unwrap();
    let cfg = ExecConfig {
        grip_force_n: 20.0,
        ..ExecConfig::default()
    };
    let m_max = holdable_mass_kg(&cfg);
    println!(
        "m_max = {m_max:.3} kg (mu {}, F {} N)",
        block_friction(),
        cfg.grip_force_n
    );
    for engine in PhysicsBackend::ALL {
        let run = |mass: f64| {
            execute_grasp_on(
                engine,
                &model,
                &scene(),
                &catalogue(mass as f32),
                1,
                &top_down(centre()),
                &cfg,
            )
            .unwrap()
        };
        let light = run(0.7 * m_max);
        println!("{} at 0.7 m_max: {light:?}", engine.name());
        assert!(light.success, "{} at 0.7 m_max: {light:?}", engine.name());
        let heavy = run(1.4 * m_max);
        println!("{} at 1.4 m_max: {heavy:?}", engine.name());
        assert!(!heavy.success, "{} at 1.4 m_max: {heavy:?}", engine.name());
        assert!(
            matches!(
                heavy.failure,
                Some(FailureReason::Slipped | FailureReason::Missed)
            ),
            "{} at 1.4 m_max: {heavy:?}",
            engine.name()
        );
    }
}

#[test]
fn the_same_grasp_gives_the_same_outcome_twice_in_every_engine() {
    let model = RobotModel::ur5_2f85().unwrap();
    let cfg = ExecConfig::default();
    let g = top_down(centre() + Vec3::new(0.004, 0.003, 0.0));
    for engine in PhysicsBackend::ALL {
        let run = || {
            let mut o =
                execute_grasp_on(engine, &model, &scene(), &catalogue(0.2), 1, &g, &cfg).unwrap();
            o.wall_secs = 0.0;
            serde_json::to_vec(&o).unwrap()
        };
        assert_eq!(run(), run(), "{}", engine.name());
    }
}

/// A 10 mg block squeezed by the 2F-85's largest force at the largest time step: MuJoCo's
/// solver blows up (it reports a bad acceleration and resets its state); the trial is recorded
/// as `unstable` with MuJoCo's warning and time, not scored from the reset poses, and MuJoCo
/// writes no log file into the working directory.
#[cfg(feature = "mujoco")]
#[test]
fn an_unstable_mujoco_simulation_fails_the_trial_with_the_reason() {
    let model = RobotModel::ur5_2f85().unwrap();
    let cfg = ExecConfig {
        grip_force_n: 235.0,
        timestep_secs: 1.0 / 60.0,
        pad_damping_nspm: 0.0,
        ..ExecConfig::default()
    };
    let o = execute_grasp_on(
        PhysicsBackend::Mujoco,
        &model,
        &scene(),
        &catalogue(1e-5),
        1,
        &top_down(centre()),
        &cfg,
    )
    .unwrap();
    println!("{o:?}");
    assert!(!o.success);
    assert_eq!(o.failure, Some(FailureReason::Unstable), "{o:?}");
    assert!(
        o.detail.starts_with("MuJoCo warning: bad qacc"),
        "{}",
        o.detail
    );
    assert!(o.detail.contains(" at t = "), "{}", o.detail);
    assert!(!std::path::Path::new("MUJOCO_LOG.TXT").exists());
}
