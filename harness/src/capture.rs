//! What every part of a run shares to capture scenes and write files: the image size, the
//! capture of a scene's rig views, and atomic file writes.

use std::fs;
use std::path::Path;
use std::str::FromStr;

use anyhow::Context as _;
use indicatif::ProgressBar;
use rayon::prelude::*;
use robots::execute::ExecConfig;
use robots::model::RobotModel;
use robots::reach::WristReach;
use scenes::camera::{CameraView, Intrinsics};
use scenes::catalogue::Catalogue;
use scenes::frame::Frame;
use scenes::rig::{RigConfig, fov_y_rad};
use scenes::scene::Scene;
use scenes::sensor::{RenderScene, Sensor};
use serde::{Deserialize, Serialize};

/// Image size `WIDTH x HEIGHT` in pixels, parsed from "640x480".
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Resolution {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
}

impl Default for Resolution {
    fn default() -> Self {
        Self {
            width: 640,
            height: 480,
        }
    }
}

impl std::fmt::Display for Resolution {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.width, self.height)
    }
}

/// Largest accepted image side (px).
pub const MAX_SIDE_PX: u32 = scenes::sensor::MAX_IMAGE_SIDE_PX;

impl FromStr for Resolution {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = || {
            format!("expected WIDTHxHEIGHT like 640x480 (each 16..={MAX_SIDE_PX} px), got {s:?}")
        };
        let (w, h) = s.split_once(['x', 'X']).ok_or_else(err)?;
        let w: u32 = w.trim().parse().map_err(|_| err())?;
        let h: u32 = h.trim().parse().map_err(|_| err())?;
        if !(16..=MAX_SIDE_PX).contains(&w) || !(16..=MAX_SIDE_PX).contains(&h) {
            return Err(err());
        }
        Ok(Self {
            width: w,
            height: h,
        })
    }
}

/// The arm that carries the wrist camera: the UR5 + 2F-85 description and its execution
/// settings (the home configuration IK solutions are taken nearest to).
pub struct Arm {
    /// The robot description.
    pub model: RobotModel,
    /// Execution settings (home pose).
    pub exec: ExecConfig,
}

impl Arm {
    /// The built-in UR5 + 2F-85 with `exec`.
    pub fn ur5(exec: &ExecConfig) -> anyhow::Result<Self> {
        Ok(Self {
            model: RobotModel::ur5_2f85().context("loading the UR5 + 2F-85 description")?,
            exec: exec.clone(),
        })
    }
}

/// The camera views of a scene: the rig aimed at `rig_scene`'s objects
/// ([`RigConfig::for_objects`]), with every scan and update view posed where the arm
/// (`model`, homed as `exec` says) reaches
/// it without touching `reach_scene`'s table or objects, joints recorded
/// ([`RigConfig::reachable_views`]). `rig_scene` and `reach_scene` differ after a
/// pick-and-place (the rig stays, the obstacles move).
pub fn scene_views(
    rig_scene: &Scene,
    reach_scene: &Scene,
    catalogue: &Catalogue,
    intrinsics: Intrinsics,
    seed: u64,
    model: &RobotModel,
    exec: &ExecConfig,
) -> anyhow::Result<Vec<CameraView>> {
    let positions: Vec<_> = rig_scene
        .objects
        .iter()
        .map(|o| o.world_from_object.w_axis.truncate())
        .collect();
    let reach = WristReach::new(model, reach_scene, catalogue, exec);
    RigConfig::for_objects(&positions, fov_y_rad(&intrinsics))
        .reachable_views(intrinsics, seed, &|v| reach.joints(v))
        .with_context(|| format!("camera rig of scene {}", reach_scene.name))
}

/// Captures every rig view of one scene (scan, update, eval; in rig order; [`scene_views`])
/// with the sensor, in parallel, advancing `progress` by one per view.
pub fn capture_scene(
    scene: &Scene,
    catalogue: &Catalogue,
    sensor: &Sensor,
    intrinsics: Intrinsics,
    seed: u64,
    arm: &Arm,
    progress: &ProgressBar,
) -> anyhow::Result<Vec<Frame>> {
    let views = scene_views(
        scene, scene, catalogue, intrinsics, seed, &arm.model, &arm.exec,
    )?;
    let render = RenderScene::from_scene(scene, catalogue)
        .with_context(|| format!("scene {}", scene.name))?;
    views
        .par_iter()
        .map(|v| {
            let f = sensor.capture(&render, v, seed);
            progress.inc(1);
            f
        })
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("rendering scene {}", scene.name))
}

/// Writes a file atomically: into a hidden `.NAME.partial` beside it, then renamed over it,
/// so a reader sees either no file or the whole file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let name = path
        .file_name()
        .with_context(|| format!("cannot write {}: no file name", path.display()))?;
    let tmp = path.with_file_name(format!(".{}.partial", name.to_string_lossy()));
    let written = fs::write(&tmp, bytes)
        .with_context(|| format!("cannot write {}", tmp.display()))
        .and_then(|()| {
            fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
        });
    if written.is_err() {
        // A full disk leaves part of the file: nothing half-written stays behind.
        let _ = fs::remove_file(&tmp);
    }
    written
}

/// Refuses an output path that is a symbolic link to nothing (which `create_dir_all` would
/// report as "File exists"), naming the link and its target.
pub fn refuse_dangling_link(path: &Path) -> anyhow::Result<()> {
    let is_link = fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink());
    if is_link && !path.exists() {
        let target = fs::read_link(path)
            .map(|t| t.display().to_string())
            .unwrap_or_else(|_| "?".into());
        anyhow::bail!(
            "output {} is a symbolic link to {target}, which does not exist: create the target \
             or remove the link",
            path.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_atomic_write_leaves_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        // The rename fails: the target is a non-empty folder.
        let target = dir.path().join("field.ply");
        fs::create_dir_all(target.join("x")).unwrap();
        let e = write_atomic(&target, b"ply\n").unwrap_err();
        assert!(format!("{e:#}").contains("field.ply"), "{e:#}");
        let left: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(left, ["field.ply"], "only the folder that was there");
        // A good write replaces nothing half-written.
        let ok = dir.path().join("ok.ply");
        write_atomic(&ok, b"ply\n").unwrap();
        assert_eq!(fs::read(&ok).unwrap(), b"ply\n");
    }
}
