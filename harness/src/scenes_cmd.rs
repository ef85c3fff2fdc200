//! `bench scenes`: render every scene of a preset to dataset folders.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use indicatif::{ProgressBar, ProgressStyle};
use scenes::camera::Intrinsics;
use scenes::camera::ViewRole;
use scenes::catalogue::Catalogue;
use scenes::dataset::{WriteMode, read_scene, write_scene};
use scenes::rig::{EVAL_VIEWS, SCAN_VIEWS, UPDATE_VIEWS};
use scenes::scene::Scene;
use scenes::sensor::{Sensor, SensorConfig, SensorModel};
use serde::Serialize;

pub use crate::capture::{MAX_SIDE_PX, Resolution, capture_scene, write_atomic};

/// Name of the manifest written last into the output folder.
pub const MANIFEST_FILE: &str = "scenes.json";

/// Everything `bench scenes` needs.
#[derive(Clone, Debug)]
pub struct ScenesOptions {
    /// Preset name (see [`crate::presets::presets`]).
    pub preset: String,
    /// Output folder; one sub-folder per scene.
    pub out: PathBuf,
    /// Run seed for scene generation, rig jitter and sensor noise.
    pub seed: u64,
    /// Image size.
    pub resolution: Resolution,
    /// Sensor model.
    pub sensor: SensorConfig,
    /// What to do with an existing non-empty output folder.
    pub mode: WriteMode,
}

/// The manifest: what was rendered, with which settings.
#[derive(Debug, Serialize)]
struct Manifest<'a> {
    preset: &'a str,
    seed: u64,
    resolution: Resolution,
    views_per_scene: usize,
    sensor: &'a SensorConfig,
    scenes: Vec<&'a str>,
}

/// Reads a sensor configuration file (TOML, or JSON if the name ends in `.json`); missing
/// fields take the D455 defaults, unknown fields are errors.
pub fn read_sensor_config(path: &Path) -> anyhow::Result<SensorConfig> {
    let text = fs::read_to_string(path)
        .with_context(|| format!("cannot read sensor config {}", path.display()))?;
    let config: SensorConfig = if path.extension().is_some_and(|e| e == "json") {
        serde_json::from_str(&text)
            .with_context(|| format!("invalid sensor config {}", path.display()))?
    } else {
        toml::from_str(&text).map_err(|e| {
            anyhow::anyhow!("invalid sensor config {}: {}", path.display(), e.message())
        })?
    };
    config
        .validate()
        .with_context(|| format!("invalid sensor config {}", path.display()))?;
    Ok(config)
}

/// The sensor configuration of a model name or a config file.
pub fn sensor_config(model: SensorModel, file: Option<&Path>) -> anyhow::Result<SensorConfig> {
    match file {
        Some(path) => read_sensor_config(path),
        None => Ok(model.config()),
    }
}

/// Refuses an existing non-empty output folder unless `mode` is [`WriteMode::Replace`],
/// and a path that exists but is not a folder.
pub fn check_out_dir(out: &Path, mode: WriteMode) -> anyhow::Result<()> {
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        bail!("output {} exists and is not a folder", out.display());
    }
    let non_empty = fs::read_dir(out)
        .with_context(|| format!("cannot read output folder {}", out.display()))?
        .next()
        .is_some();
    if non_empty && mode == WriteMode::CreateNew {
        bail!(
            "output folder {} exists and is not empty (pass --force to overwrite)",
            out.display()
        );
    }
    Ok(())
}

/// Renders every scene of the preset to `out/<scene>/` and writes `out/scenes.json` last.
/// Returns the scene names.
pub fn run_scenes(opts: &ScenesOptions, progress: &ProgressBar) -> anyhow::Result<Vec<String>> {
    check_out_dir(&opts.out, opts.mode)?;
    let catalogue = Catalogue::standard();
    let scene_list = crate::presets::scenes(&opts.preset, opts.seed, 0.0, &catalogue)?;
    render_scenes(&scene_list, &catalogue, opts, progress)
}

/// Renders the given scenes to `out/<scene>/` and writes `out/scenes.json` last
/// (`opts.preset` is only recorded in the manifest). Returns the scene names.
pub fn render_scenes(
    scene_list: &[Scene],
    catalogue: &Catalogue,
    opts: &ScenesOptions,
    progress: &ProgressBar,
) -> anyhow::Result<Vec<String>> {
    check_out_dir(&opts.out, opts.mode)?;
    let sensor = Sensor::new(opts.sensor.clone()).context("invalid sensor config")?;
    check_unique_names(scene_list, &opts.preset)?;
    let intrinsics =
        Intrinsics::d455_640x480().scaled_to(opts.resolution.width, opts.resolution.height);
    fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create output folder {}", opts.out.display()))?;
    let views_per_scene = SCAN_VIEWS + UPDATE_VIEWS + EVAL_VIEWS;
    progress.set_length((scene_list.len() * views_per_scene) as u64);
    let arm = crate::capture::Arm::ur5(&robots::ExecConfig::default())?;
    for scene in scene_list {
        progress.set_message(scene.name.clone());
        let frames = capture_scene(
            scene, catalogue, &sensor, intrinsics, opts.seed, &arm, progress,
        )?;
        write_scene(&opts.out.join(&scene.name), scene, &frames, opts.mode)?;
    }
    write_manifest(scene_list, opts)?;
    progress.finish_with_message("done");
    Ok(scene_list.iter().map(|s| s.name.clone()).collect())
}

/// Validates the scene list of a run: scene names must be unique (they name the folders).
pub fn check_unique_names(scene_list: &[Scene], preset: &str) -> anyhow::Result<()> {
    let mut names: Vec<&str> = scene_list.iter().map(|s| s.name.as_str()).collect();
    names.sort_unstable();
    if names.windows(2).any(|w| w[0] == w[1]) {
        bail!("preset {preset}: scene names are not unique");
    }
    Ok(())
}

/// Writes `opts.out/scenes.json` (atomically) listing the scenes and the capture settings.
pub fn write_manifest(scene_list: &[Scene], opts: &ScenesOptions) -> anyhow::Result<()> {
    let manifest = Manifest {
        preset: &opts.preset,
        seed: opts.seed,
        resolution: opts.resolution,
        views_per_scene: SCAN_VIEWS + UPDATE_VIEWS + EVAL_VIEWS,
        sensor: &opts.sensor,
        scenes: scene_list.iter().map(|s| s.name.as_str()).collect(),
    };
    write_atomic(
        &opts.out.join(MANIFEST_FILE),
        (serde_json::to_string_pretty(&manifest)? + "\n").as_bytes(),
    )
}

/// The progress bar style of `bench scenes`.
pub fn progress_bar() -> ProgressBar {
    let bar = ProgressBar::new(0);
    if let Ok(style) = ProgressStyle::with_template("{bar:40} {pos}/{len} views  {elapsed}  {msg}")
    {
        bar.set_style(style);
    }
    bar
}

/// One line of `bench inspect` for a scene folder read back with [`read_scene`].
pub fn describe_scene(dir: &Path) -> anyhow::Result<String> {
    let captured = read_scene(dir)?;
    let count = |role| {
        captured
            .frames
            .iter()
            .filter(|f| f.camera.role == role)
            .count()
    };
    let (mut valid, mut total) = (0usize, 0usize);
    for f in &captured.frames {
        valid += f.depth_m.iter().filter(|&&d| d > 0.0).count();
        total += f.depth_m.len();
    }
    let size = captured
        .frames
        .first()
        .map(|f| format!("{}x{}", f.width(), f.height()))
        .unwrap_or_default();
    Ok(format!(
        "{}: {} views ({} scan, {} update, {} eval), {} objects, {size}, valid depth {:.1} %",
        captured.scene.name,
        captured.frames.len(),
        count(ViewRole::Scan),
        count(ViewRole::Update),
        count(ViewRole::Eval),
        captured.scene.objects.len(),
        100.0 * valid as f64 / total.max(1) as f64
    ))
}

/// `bench inspect DIR`: validates one scene folder, or every scene folder listed by the
/// `scenes.json` manifest of an output folder, and describes each in one line.
pub fn inspect(dir: &Path) -> anyhow::Result<Vec<String>> {
    if dir.join(scenes::dataset::CAMERAS_FILE).exists() {
        return Ok(vec![describe_scene(dir)?]);
    }
    let manifest_path = dir.join(MANIFEST_FILE);
    let text = fs::read_to_string(&manifest_path).with_context(|| {
        format!(
            "{} is neither a scene folder nor a `bench scenes` output folder",
            dir.display()
        )
    })?;
    let manifest: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("invalid JSON in {}", manifest_path.display()))?;
    let Some(names) = manifest["scenes"].as_array() else {
        bail!("{}: no scenes list", manifest_path.display());
    };
    names
        .iter()
        .map(|n| {
            let Some(name) = n.as_str() else {
                bail!("{}: scene names must be strings", manifest_path.display());
            };
            describe_scene(&dir.join(name))
        })
        .collect()
}
