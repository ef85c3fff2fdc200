//! `reconstruct_dataset`: a field from a captured scene folder (`bench scenes` layout).

use std::path::Path;

use perception::{Models2dConfig, SimModels2d, Vocabulary};
use scenes::camera::ViewRole;
use scenes::catalogue::Catalogue;
use serde::{Deserialize, Serialize};
use splat::{Backend, GaussianField};

use crate::error::{GrasperError, Result};
use crate::eval::Table1Config;
use crate::features::{FeatureConfig, FeatureVariant};
use crate::geometry::{GeometryConfig, check_scans};
use crate::pipeline::{Capture, Request, Step, reconstruct};

/// Settings of [`reconstruct_dataset`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ReconstructConfig {
    /// Geometry stage.
    pub geometry: GeometryConfig,
    /// Feature stage.
    pub features: FeatureConfig,
    /// Which features to train (`None`: geometry only, latent dimension 0) (default: ours).
    pub variant: Option<FeatureVariant>,
    /// The simulated 2D models that supervise the features (default: their defaults).
    pub models2d: Models2dConfig,
    /// Scan views the folder must hold (default: 16, the rig's).
    pub scan_views: usize,
    /// Run seed of the 2D models and the training (default: 0).
    pub seed: u64,
}

impl Default for ReconstructConfig {
    fn default() -> Self {
        Self {
            geometry: GeometryConfig::default(),
            features: FeatureConfig::default(),
            variant: Some(FeatureVariant::Ours),
            models2d: Models2dConfig::default(),
            scan_views: 16,
            seed: 0,
        }
    }
}

/// Reads a captured scene folder (`scenes::dataset::read_scene`, which validates every file),
/// refuses it when it lacks scan views or their sizes differ (the error names the folder and
/// the view), and builds the geometry and (unless `variant` is `None`) the features through
/// [`crate::pipeline::reconstruct`] with `backend`. The caller writes the field with
/// `splat::ply`.
pub fn reconstruct_dataset(
    dir: &Path,
    config: &ReconstructConfig,
    backend: &Backend,
) -> Result<GaussianField> {
    let captured = scenes::dataset::read_scene(dir)?;
    let scans: Vec<_> = captured
        .frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Scan)
        .collect();
    let refuse = |problem: String| GrasperError::InvalidInput {
        input: dir.display().to_string(),
        problem,
    };
    if scans.len() != config.scan_views {
        return Err(refuse(format!(
            "{} scan views, {} expected",
            scans.len(),
            config.scan_views
        )));
    }
    check_scans(&scans).map_err(|e| refuse(e.to_string()))?;
    let catalogue = Catalogue::standard();
    let models = SimModels2d::new(
        Vocabulary::from_catalogue(&catalogue),
        &config.models2d,
        config.seed,
    )?;
    let grasper = Table1Config {
        geometry: config.geometry.clone(),
        features: config.features.clone(),
        ..Table1Config::default()
    };
    let capture = Capture {
        scene: &captured.scene,
        scene_index: 0,
        scans,
        models: &models,
    };
    let request = Request {
        variants: config.variant.into_iter().collect(),
        geometry: Step::Run,
        seed: config.seed,
        ..Request::default()
    };
    let fields = reconstruct(&capture, &request, &grasper, backend)?;
    match config.variant {
        Some(v) => Ok(fields.field(v)?.field.clone()),
        None => Ok(fields.geometry()?.geometry.field.clone()),
    }
}
