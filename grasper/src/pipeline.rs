//! The one reconstruction pipeline: a capture's fields, built once.
//!
//! [`reconstruct`] runs, for one capture (a scene's scan views and the run's 2D models): the
//! 2D models on the scan views, the multi-scale patch features where a requested field needs
//! them, the geometry (depth-initialised, colour/depth/normal losses, `crate::geometry`), its
//! quality on held-out views when asked, then the features of each requested variant on that
//! one frozen geometry (`crate::features`), each with the rasterizer backend the run chose.
//! Table I, Table II (per capture), Table III (the moved scene and the field before the move),
//! the figures and `bench reconstruct` all build their fields here.
//!
//! A failing geometry or feature training is recorded in the result (with its reason), not
//! returned as an error, so that a caller can fail one method and go on; the 2D models and
//! patch features are inputs, and their errors are returned.

use perception::{DenseFeatures, PatchFeatures, SceneContext, SimModels2d, ViewOutput2d};
use scenes::frame::Frame;
use scenes::scene::Scene;
use serde::{Deserialize, Serialize};
use splat::Backend;

use crate::error::{GrasperError, Result};
use crate::eval::{GeometryQuality, Table1Config, dense_clip_features, patch_features, perceive};
use crate::features::{FeatureField, FeatureStats, FeatureVariant, Supervision, ViewSupervision};
use crate::geometry::{Geometry, evaluate_geometry, train_geometry};

/// One capture of a scene: what the fields are built from (`'f`: the frames' lifetime, which
/// the built [`SceneFields`] keep).
pub struct Capture<'c, 'f> {
    /// The scene (for the 2D models' scene context: object names and instance ids).
    pub scene: &'c Scene,
    /// Index of the scene in its preset (seeds the 2D models' streams).
    pub scene_index: u64,
    /// The scan views the fields are trained on.
    pub scans: Vec<&'f Frame>,
    /// The 2D models that supervise the features.
    pub models: &'c SimModels2d,
}

/// Whether a step runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Step {
    /// It runs.
    Run,
    /// It does not run unless something else needs it (default).
    #[default]
    IfNeeded,
}

/// What to build for a capture.
#[derive(Clone, Debug, Default)]
pub struct Request<'r> {
    /// The feature fields to train on the shared geometry, in order (duplicates train once).
    pub variants: Vec<FeatureVariant>,
    /// The 2D models on the scan views: always with [`Step::Run`], else only when a feature
    /// field is requested.
    pub scan_2d: Step,
    /// The geometry: always with [`Step::Run`], else only when a feature field is requested.
    pub geometry: Step,
    /// Held-out views to measure the geometry's quality on (PSNR and median depth error at
    /// the training resolution); none: no measurement.
    pub quality_views: &'r [&'r Frame],
    /// Seed of the geometry and feature training.
    pub seed: u64,
}

/// A trained geometry and its quality on the held-out views, if measured.
#[derive(Clone, Debug)]
pub struct TrainedGeometry {
    /// The geometry (field and statistics).
    pub geometry: Geometry,
    /// Its quality on [`Request::quality_views`], when any were given.
    pub quality: Option<GeometryQuality>,
}

/// One trained feature field, or why its training failed.
#[derive(Clone, Debug)]
pub struct TrainedFeatures {
    /// The variant.
    pub variant: FeatureVariant,
    /// The field and its training statistics, or the reason it failed.
    pub outcome: std::result::Result<(FeatureField, FeatureStats), String>,
}

/// Everything [`reconstruct`] built for one capture.
pub struct SceneFields<'f> {
    /// The scan views the fields were trained on.
    pub scans: Vec<&'f Frame>,
    /// The 2D models' scene context.
    pub ctx: SceneContext,
    /// The 2D-model outputs of the scan views (empty when not run).
    pub scan_2d: Vec<ViewOutput2d>,
    /// The scan views' multi-scale patch features (empty unless a field needs them).
    pub patches: Vec<PatchFeatures>,
    /// The scan views' dense MaskCLIP-like features (empty unless `ours-no-efd` is trained).
    pub dense_clip: Vec<DenseFeatures>,
    /// The geometry (`None` when not requested), or why it failed.
    pub geometry: Option<std::result::Result<TrainedGeometry, String>>,
    /// The feature fields, in request order.
    pub features: Vec<TrainedFeatures>,
}

impl SceneFields<'_> {
    /// The trained geometry, or an error with the reason it failed or was not requested.
    pub fn geometry(&self) -> Result<&TrainedGeometry> {
        match &self.geometry {
            Some(Ok(g)) => Ok(g),
            Some(Err(reason)) => Err(failed("geometry", reason)),
            None => Err(failed("geometry", "not built for this capture")),
        }
    }

    /// The training of `variant`, if it was requested.
    pub fn features(&self, variant: FeatureVariant) -> Option<&TrainedFeatures> {
        self.features.iter().find(|f| f.variant == variant)
    }

    /// The trained field of `variant`, or an error with the reason it failed or was not
    /// requested.
    pub fn field(&self, variant: FeatureVariant) -> Result<&FeatureField> {
        match self.features(variant).map(|f| &f.outcome) {
            Some(Ok((ff, _))) => Ok(ff),
            Some(Err(reason)) => Err(failed(&format!("features {}", variant.id()), reason)),
            None => Err(failed(
                &format!("features {}", variant.id()),
                "not trained for this capture",
            )),
        }
    }

    /// Whether every one of `variants` was requested (trained or failed) and the scan views'
    /// 2D outputs are there, i.e. whether these fields can stand in for a [`reconstruct`] of
    /// the same capture, configuration and seed with those variants.
    pub fn covers(&self, variants: &[FeatureVariant]) -> bool {
        !self.scan_2d.is_empty() && variants.iter().all(|v| self.features(*v).is_some())
    }

    /// The per-view supervision of the scan views (their frames, 2D outputs and patches).
    pub fn supervision(&self) -> Vec<ViewSupervision<'_>> {
        ViewSupervision::of_views(&self.scans, &self.scan_2d, &self.patches, &self.dense_clip)
    }
}

fn failed(what: &str, reason: &str) -> GrasperError {
    GrasperError::InvalidInput {
        input: what.to_owned(),
        problem: reason.to_owned(),
    }
}

/// Whether training `variants` under `config` needs the scan views' patch features (`lerf`,
/// or an EFD variant under [`Supervision::FixedPatches`]).
pub fn needs_patches(config: &Table1Config, variants: &[FeatureVariant]) -> bool {
    variants.iter().any(|v| match v {
        FeatureVariant::Lerf => true,
        _ => config.features.supervision == Supervision::FixedPatches,
    })
}

/// Builds a capture's fields (see the module docs).
pub fn reconstruct<'f>(
    capture: &Capture<'_, 'f>,
    request: &Request<'_>,
    config: &Table1Config,
    backend: &Backend,
) -> Result<SceneFields<'f>> {
    if config.ours_variant == FeatureVariant::Lerf {
        return Err(GrasperError::InvalidConfig {
            name: "ours_variant",
            problem: "lerf is not an EFD variant".into(),
        });
    }
    let mut variants: Vec<FeatureVariant> = Vec::new();
    for v in &request.variants {
        if !variants.contains(v) {
            variants.push(*v);
        }
    }
    let any_field = !variants.is_empty();
    let ctx = SceneContext::from_scene(
        capture.scene_index,
        capture.scene,
        capture.models.text.vocabulary(),
    )?;
    let scans = capture.scans.clone();
    let scan_2d = if any_field || request.scan_2d == Step::Run {
        perceive(&scans, &ctx, capture.models)?
    } else {
        Vec::new()
    };
    let patches = if needs_patches(config, &variants) {
        patch_features(&scans, &ctx, capture.models)?
    } else {
        Vec::new()
    };
    let geometry = (any_field || request.geometry == Step::Run).then(|| {
        let mut g = config.geometry.clone();
        g.seed = request.seed;
        train_geometry(&scans, &g, backend)
            .and_then(|geometry| {
                let quality = if request.quality_views.is_empty() {
                    None
                } else {
                    Some(evaluate_geometry(
                        &geometry.field,
                        request.quality_views,
                        1,
                        g.background_rgb,
                        backend,
                    )?)
                };
                Ok(TrainedGeometry { geometry, quality })
            })
            .map_err(|e| e.to_string())
    });
    let dense_clip = if variants.contains(&FeatureVariant::OursNoEfd) {
        dense_clip_features(&scans, &ctx, capture.models)?
    } else {
        Vec::new()
    };
    let mut fields = SceneFields {
        scans,
        ctx,
        scan_2d,
        patches,
        dense_clip,
        geometry,
        features: Vec::new(),
    };
    let mut fc = config.features.clone();
    fc.seed = request.seed;
    let mut trained = Vec::with_capacity(variants.len());
    for variant in variants {
        let outcome = match &fields.geometry {
            Some(Ok(g)) => {
                let sup = fields.supervision();
                crate::features::train_features(&g.geometry.field, &sup, variant, &fc, backend)
                    .map_err(|e| e.to_string())
            }
            Some(Err(reason)) => Err(format!("geometry: {reason}")),
            None => Err("no geometry".to_owned()),
        };
        trained.push(TrainedFeatures { variant, outcome });
    }
    fields.features = trained;
    Ok(fields)
}
