//! Grasp keyframe strips ([`FigureKind::GraspKeyframes`]): a Table II trial rendered by the
//! scene's own renderer at each keyframe the protocol recorded ([`robots::Keyframe`]:
//! pre-grasp, closed, lifted, hold end, as far as the trial got), with the UR5 and the 2F-85
//! drawn, one panel per keyframe.
//!
//! - **Scene.** The table, the floor and every object at its keyframe pose (an object the
//!   trial did not simulate stays at its scene pose), plus the robot's collision elements as
//!   meshes ([`robots::meshes::robot_meshes`]): the arm at the keyframe's joints (the planned
//!   path the kinematic arm follows), the gripper at its simulated pose with each pad at its
//!   simulated travel. Robot meshes have instance id 0 (background) and their own materials:
//!   light grey arm, near-black gripper body, dark grey fingers.
//! - **Camera.** Fixed per trial: it looks at a point [`LOOK_ABOVE_TARGET_M`] above the
//!   target's scene position from [`CAMERA_DISTANCE_M`] away at [`CAMERA_ELEVATION_DEG`]
//!   elevation, from the side away from the robot base: its horizontal direction from the
//!   target is the base-to-target direction turned by [`CAMERA_AZIMUTH_OFFSET_DEG`], so the
//!   arm reaches in from behind and to one side and does not hide the gripper. D455 colour
//!   intrinsics scaled to [`PANEL_WIDTH_PX`] x [`PANEL_HEIGHT_PX`]; the ideal sensor (no noise).
//! - **Which trials** (chosen by the Table II stage): per scene and method, the first successful
//!   trial and the first trial of each failure reason that has keyframes, in the stage's order
//!   (objects in scene order, then trials); with several engines, the first engine's trials
//!   only. A trial that failed before the simulation (no target, no proposal, unreachable,
//!   colliding) has no keyframes and gets no strip.

use anyhow::Context as _;
use glam::{Mat4, Vec3};
use image::{Rgb, RgbImage};
use robots::meshes::{RobotPart, robot_meshes};
use robots::{Keyframe, PhysicsBackend, RobotModel, TrialOutcome};
use scenes::camera::{CameraView, Intrinsics, ViewRole};
use scenes::catalogue::{Closure, SurfaceKind, Texture};
use scenes::sensor::{Albedo, Material, RenderObject, RenderScene, Sensor, SensorConfig};
use scenes::{Catalogue, Scene};

use super::draw::{Panel, slug, strip, write_figure};
use crate::stages::{Figure, FigureKind, SceneInput};

/// Panel width (px).
pub const PANEL_WIDTH_PX: u32 = 320;
/// Panel height (px).
pub const PANEL_HEIGHT_PX: u32 = 240;
/// The overview camera's focal length over the scaled D455's (a narrower view, so that the
/// gripper and the object fill the panel; the camera is a figure's, not a sensor's).
pub const CAMERA_ZOOM: f32 = 1.8;

/// Distance of the overview camera from the point it looks at (m).
pub const CAMERA_DISTANCE_M: f32 = 0.8;
/// Elevation of the overview camera above the horizontal through that point (deg).
pub const CAMERA_ELEVATION_DEG: f32 = 40.0;
/// Turn of the camera's horizontal direction from the base-to-target direction,
/// counter-clockwise seen from above (deg).
pub const CAMERA_AZIMUTH_OFFSET_DEG: f32 = 45.0;
/// Height of the camera's look-at point above the target's scene origin (the base of the
/// object) (m): about half way up a lifted object.
pub const LOOK_ABOVE_TARGET_M: f32 = 0.1;

/// A Table II trial to draw.
#[derive(Clone, Debug)]
pub struct StripTrial {
    /// Method id.
    pub method: String,
    /// Target instance id.
    pub target: u16,
    /// Target type name.
    pub type_name: String,
    /// Trial index (0-based).
    pub trial: u32,
    /// The engine that simulated it.
    pub engine: PhysicsBackend,
    /// Its outcome, with keyframes.
    pub outcome: TrialOutcome,
}

/// The fixed overview camera of a trial on `target` (see the module doc).
pub fn overview_camera(scene: &Scene, target: u16) -> anyhow::Result<CameraView> {
    let object = scene
        .object(target)
        .with_context(|| format!("scene {} has no object {target}", scene.name))?;
    let at = object.world_from_object.w_axis.truncate();
    let look = at + Vec3::Z * LOOK_ABOVE_TARGET_M;
    // The robot base is the world origin.
    let away = Vec3::new(at.x, at.y, 0.0)
        .try_normalize()
        .unwrap_or(Vec3::X);
    let turn = Mat4::from_rotation_z(CAMERA_AZIMUTH_OFFSET_DEG.to_radians());
    let horizontal = turn.transform_vector3(away);
    let el = CAMERA_ELEVATION_DEG.to_radians();
    let eye = look + CAMERA_DISTANCE_M * (el.cos() * horizontal + el.sin() * Vec3::Z);
    let mut intrinsics = Intrinsics::d455_640x480().scaled_to(PANEL_WIDTH_PX, PANEL_HEIGHT_PX);
    intrinsics.fx *= CAMERA_ZOOM;
    intrinsics.fy *= CAMERA_ZOOM;
    Ok(CameraView {
        index: 0,
        role: ViewRole::Eval,
        intrinsics,
        world_from_camera: scenes::rig::look_at(eye, look)?,
        wrist_joints_rad: None,
    })
}

fn plain(rgb: [f32; 3], specular: f32) -> Material {
    Material {
        albedo: Albedo::Textured {
            base_colour: rgb,
            texture: Texture::Plain,
        },
        specular,
        surface: SurfaceKind::Diffuse,
    }
}

/// The material of a robot part.
fn robot_material(part: RobotPart) -> Material {
    match part {
        RobotPart::Arm => plain([0.55, 0.57, 0.60], 0.3),
        RobotPart::GripperBody => plain([0.05, 0.05, 0.06], 0.2),
        RobotPart::Pad => plain([0.20, 0.20, 0.22], 0.2),
    }
}

/// The render scene of one keyframe: the scene with its objects at their keyframe poses and
/// the robot at the keyframe.
pub fn keyframe_scene(
    scene: &Scene,
    catalogue: &Catalogue,
    model: &RobotModel,
    keyframe: &Keyframe,
) -> anyhow::Result<RenderScene> {
    let mut posed = scene.clone();
    for o in &mut posed.objects {
        if let Some(m) = keyframe.world_from_object(o.instance_id) {
            o.world_from_object = m;
        }
    }
    let mut render = RenderScene::from_scene(&posed, catalogue)
        .with_context(|| format!("render scene of {}", scene.name))?;
    for m in robot_meshes(
        model,
        &keyframe.arm_joints_rad,
        keyframe.pad_travel_m,
        Some(keyframe.world_from_gripper),
    ) {
        let object = RenderObject::new(
            scenes::frame::BACKGROUND_INSTANCE,
            &m.mesh_world,
            Mat4::IDENTITY,
            robot_material(m.part),
            Closure::Watertight,
        )
        .with_context(|| format!("robot mesh {} {}", m.link, m.element))?;
        render.objects.push(object);
    }
    Ok(render)
}

/// The panel title of a keyframe: phase and simulated time (`closed 1.62 s`).
pub fn panel_title(keyframe: &Keyframe) -> String {
    format!(
        "{} {:.2} s",
        keyframe.phase.label(),
        keyframe.simulated_secs
    )
}

/// One titled panel per keyframe of `outcome` (protocol order), rendered from the overview
/// camera on `target`; empty when the trial has no keyframes.
pub(crate) fn keyframe_panels(
    scene: &Scene,
    catalogue: &Catalogue,
    model: &RobotModel,
    target: u16,
    outcome: &TrialOutcome,
) -> anyhow::Result<Vec<Panel>> {
    if outcome.keyframes.is_empty() {
        return Ok(Vec::new());
    }
    let camera = overview_camera(scene, target)?;
    let sensor = Sensor::new(SensorConfig::ideal())?;
    outcome
        .keyframes
        .iter()
        .map(|k| {
            let render = keyframe_scene(scene, catalogue, model, k)?;
            let frame = sensor.capture(&render, &camera, 0)?;
            let image = RgbImage::from_fn(frame.width(), frame.height(), |u, v| {
                Rgb(frame.rgb[frame.index(u, v)])
            });
            Ok(Panel::new(image, panel_title(k)))
        })
        .collect()
}

/// The outcome in words: `success (lift 0.118 m, slip 1.4 mm)` or `missed: pads closed on
/// nothing`.
pub fn outcome_text(outcome: &TrialOutcome) -> String {
    match outcome.failure {
        None => format!(
            "success (lift {:.3} m, slip {:.1} mm)",
            outcome.lift_height_m,
            1e3 * outcome.slip_m
        ),
        Some(reason) => {
            let name = crate::grasping::reason_name(reason);
            if outcome.detail.is_empty() {
                name
            } else {
                format!("{name}: {}", outcome.detail)
            }
        }
    }
}

/// The caption of a trial's strip; `titles` are the panels' titles, left to right.
pub fn caption(scene: &str, t: &StripTrial, titles: &[String]) -> String {
    format!(
        "Grasp keyframes, {scene}, {method}, {type_name} (instance {target}), trial {trial}, \
         {engine}: {outcome}. Panels: {panels} (simulated time). Overview camera {dist:.2} m \
         from a point {above:.2} m above the target at {el:.0} deg elevation, away from the \
         robot base; arm at the planned joints, gripper and objects at their simulated poses.",
        method = t.method,
        type_name = t.type_name,
        target = t.target,
        trial = t.trial,
        engine = t.engine.name(),
        outcome = outcome_text(&t.outcome),
        panels = titles.join(" | "),
        dist = CAMERA_DISTANCE_M,
        above = LOOK_ABOVE_TARGET_M,
        el = CAMERA_ELEVATION_DEG,
    )
}

/// The strip's file name: `grasp_<method>_<type>-<instance>_t<trial>_<outcome>.png`.
pub fn file_name(t: &StripTrial) -> String {
    let outcome = t
        .outcome
        .failure
        .map_or_else(|| "success".to_owned(), crate::grasping::reason_name);
    format!(
        "grasp_{}_{}-{}_t{}_{}.png",
        slug(&t.method),
        slug(&t.type_name),
        t.target,
        t.trial,
        slug(&outcome)
    )
}

/// The figure of one trial; `None` when it has no keyframes.
pub(crate) fn trial_figure(
    input: &SceneInput<'_, '_>,
    model: &RobotModel,
    t: &StripTrial,
) -> anyhow::Result<Option<Figure>> {
    let panels = keyframe_panels(input.scene, input.catalogue, model, t.target, &t.outcome)?;
    if panels.is_empty() {
        return Ok(None);
    }
    let titles: Vec<String> = panels.iter().map(|p| p.title.clone()).collect();
    let caption = caption(&input.scene.name, t, &titles);
    write_figure(
        input,
        &file_name(t),
        &caption,
        FigureKind::GraspKeyframes,
        &strip(&panels)?,
    )
    .map(Some)
}

#[cfg(test)]
mod tests {
    use glam::{Mat3, Vec3};
    use grasp::Grasp;
    use robots::{ExecConfig, TrialPhase, execute_grasp_with};
    use scenes::PlacedObject;

    use super::*;

    const BLOCK_AT: Vec3 = Vec3::new(0.45, 0.05, 0.0);

    /// A 0.2 kg 5 cm toy block on the standard table, and a successful top-down grasp of it.
    fn block_trial() -> (Catalogue, Scene, RobotModel, TrialOutcome) {
        let mut catalogue = Catalogue::standard();
        if let Some(b) = catalogue.types.iter_mut().find(|t| t.name == "toy block") {
            b.mass_kg = 0.2;
        }
        let scene = Scene {
            name: "keyframe-picture".into(),
            seed: 0,
            table: scenes::generate::standard_table(),
            objects: vec![PlacedObject {
                instance_id: 1,
                type_name: "toy block".into(),
                world_from_object: Mat4::from_translation(BLOCK_AT),
            }],
        };
        let grasp = Grasp {
            score: 1.0,
            width_m: 0.05,
            height_m: 0.022,
            depth_m: 0.02,
            rotation: Mat3::from_cols(Vec3::NEG_Z, Vec3::Y, Vec3::X),
            translation: BLOCK_AT + Vec3::Z * 0.025,
            object_id: 1,
        };
        let model = RobotModel::ur5_2f85().unwrap();
        let o = execute_grasp_with(
            &model,
            &scene,
            &catalogue,
            1,
            &grasp,
            &ExecConfig::default(),
        )
        .unwrap();
        assert!(o.success, "{o:?}");
        (catalogue, scene, model, o)
    }

    #[test]
    fn keyframe_panels_show_the_gripper_moving_with_one_titled_panel_per_keyframe() {
        let (catalogue, scene, model, o) = block_trial();
        let panels = keyframe_panels(&scene, &catalogue, &model, 1, &o).unwrap();
        assert_eq!(panels.len(), o.keyframes.len());
        assert_eq!(panels.len(), TrialPhase::ALL.len());
        for (Panel { image, title }, k) in panels.iter().zip(&o.keyframes) {
            assert_eq!(
                (image.width(), image.height()),
                (PANEL_WIDTH_PX, PANEL_HEIGHT_PX)
            );
            assert!(title.starts_with(k.phase.label()), "{title}");
        }
        // The gripper went up between pre-grasp and lift: pixels change, around where the
        // lifted gripper is seen.
        let (pre, lifted) = (&panels[0].image, &panels[2].image);
        let changed: Vec<(u32, u32)> = pre
            .enumerate_pixels()
            .filter(|(u, v, p)| *p != lifted.get_pixel(*u, *v))
            .map(|(u, v, _)| (u, v))
            .collect();
        assert!(changed.len() > 500, "{} pixels changed", changed.len());
        let camera = overview_camera(&scene, 1).unwrap();
        let g = o.keyframes[2]
            .world_from_gripper
            .w_axis
            .truncate()
            .as_vec3();
        let (gu, gv) = camera
            .intrinsics
            .project(camera.camera_from_world().transform_point3(g))
            .expect("the gripper is in front of the camera");
        assert!(
            (0.0..PANEL_WIDTH_PX as f32).contains(&gu)
                && (0.0..PANEL_HEIGHT_PX as f32).contains(&gv),
            "gripper at ({gu}, {gv}) is in view"
        );
        let near = changed
            .iter()
            .filter(|(u, v)| (*u as f32 - gu).abs() < 30.0 && (*v as f32 - gv).abs() < 30.0)
            .count();
        assert!(near > 50, "{near} changed pixels near the gripper");
        // The robot is drawn: the pre-grasp panel differs from the scene without it.
        let bare = RenderScene::from_scene(&scene, &catalogue).unwrap();
        let frame = Sensor::new(SensorConfig::ideal())
            .unwrap()
            .capture(&bare, &camera, 0)
            .unwrap();
        let robot_px = pre
            .enumerate_pixels()
            .filter(|(u, v, p)| p.0 != frame.rgb[frame.index(*u, *v)])
            .count();
        assert!(robot_px > 1000, "{robot_px} robot pixels");
    }

    #[test]
    fn captions_and_file_names_name_the_trial_and_its_outcome() {
        let (_, _, _, o) = block_trial();
        let t = StripTrial {
            method: "ours".into(),
            target: 1,
            type_name: "toy block".into(),
            trial: 2,
            engine: PhysicsBackend::Rapier,
            outcome: o,
        };
        let titles: Vec<String> = t.outcome.keyframes.iter().map(panel_title).collect();
        let c = caption("s", &t, &titles);
        for part in [
            "ours",
            "toy block",
            "trial 2",
            "rapier",
            "success",
            "hold end",
        ] {
            assert!(c.contains(part), "{part:?} in {c}");
        }
        assert_eq!(file_name(&t), "grasp_ours_toy-block-1_t2_success.png");
        let mut failed = t.clone();
        failed.outcome.success = false;
        failed.outcome.failure = Some(robots::FailureReason::WrongObject);
        failed.outcome.detail = "lifted object 2 instead of 1".into();
        assert!(caption("s", &failed, &titles).contains("wrong_object: lifted object 2"));
        assert_eq!(
            file_name(&failed),
            "grasp_ours_toy-block-1_t2_wrong-object.png"
        );
    }
}
