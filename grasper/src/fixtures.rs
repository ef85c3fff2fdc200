//! Scene capture for tests, examples and benches: a preset scene, the rig aimed at its objects
//! (`RigConfig::for_objects`, as `bench scenes` does) and every view rendered by the sensor.
//!
//! The views are the rig's nominal poses (`RigConfig::views`): this crate sits below
//! `robots`, so it cannot ask the arm which poses it reaches. `bench` captures with
//! `RigConfig::reachable_views` instead, which moves the scan and update views the UR5
//! cannot take (on the smoke scene 4 of 21, on the paper preset 46 of 210), so a fixture's
//! capture of such a scene differs from the run's in those views.

use scenes::camera::Intrinsics;
use scenes::catalogue::Catalogue;
use scenes::frame::Frame;
use scenes::generate::SceneGenConfig;
use scenes::presets::Preset;
use scenes::rig::{RigConfig, fov_y_rad};
use scenes::scene::Scene;
use scenes::sensor::{RenderScene, Sensor, SensorConfig};

use crate::error::{GrasperError, Result};

/// Scene `index` of `preset` for `seed`, captured at `width x height` with `sensor` (all 27
/// views: 16 Scan, 5 Update, 6 Eval, in rig order).
pub fn capture_preset_scene(
    preset: Preset,
    index: usize,
    seed: u64,
    (width, height): (u32, u32),
    sensor: SensorConfig,
    catalogue: &Catalogue,
) -> Result<(Scene, Vec<Frame>)> {
    let fail = |what: &str, e: String| GrasperError::InvalidInput {
        input: format!("{} scene {index}", preset.name()),
        problem: format!("{what}: {e}"),
    };
    let scenes = preset
        .generate(seed, &SceneGenConfig::default(), catalogue)
        .map_err(|e| fail("generate", e.to_string()))?;
    let scene = scenes
        .into_iter()
        .nth(index)
        .ok_or_else(|| fail("generate", "no such scene".into()))?;
    let intrinsics = Intrinsics::d455_640x480().scaled_to(width, height);
    let positions: Vec<_> = scene
        .objects
        .iter()
        .map(|o| o.world_from_object.w_axis.truncate())
        .collect();
    let views = RigConfig::for_objects(&positions, fov_y_rad(&intrinsics))
        .views(intrinsics, seed)
        .map_err(|e| fail("rig", e.to_string()))?;
    let sensor = Sensor::new(sensor).map_err(|e| fail("sensor", e.to_string()))?;
    let render =
        RenderScene::from_scene(&scene, catalogue).map_err(|e| fail("render", e.to_string()))?;
    let frames = sensor
        .capture_all(&render, &views, seed)
        .map_err(|e| fail("capture", e.to_string()))?;
    Ok((scene, frames))
}

/// How faithful the simulated sensor and 2D models of an example run are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fidelity {
    /// The ideal sensor and ideal 2D models.
    Ideal,
    /// The D455 noise model and the default 2D models' error models.
    Realistic,
}

/// [`capture_preset_scene`] with the sensor of `fidelity`, and the simulated 2D models of
/// that fidelity over the catalogue's vocabulary (models seeded with `seed`).
pub fn capture_with_models(
    preset: Preset,
    index: usize,
    seed: u64,
    size: (u32, u32),
    fidelity: Fidelity,
    catalogue: &Catalogue,
) -> Result<(Scene, Vec<Frame>, perception::SimModels2d)> {
    let (sensor, models) = match fidelity {
        Fidelity::Ideal => (SensorConfig::ideal(), perception::Models2dConfig::ideal()),
        Fidelity::Realistic => (SensorConfig::d455(), perception::Models2dConfig::default()),
    };
    let (scene, frames) = capture_preset_scene(preset, index, seed, size, sensor, catalogue)?;
    let models = perception::SimModels2d::new(
        perception::Vocabulary::from_catalogue(catalogue),
        &models,
        seed,
    )?;
    Ok((scene, frames, models))
}
