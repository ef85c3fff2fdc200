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
//!
//! Memory: the supervision that only one kind of field reads (the multi-scale patch features
//! of `lerf` and of an EFD variant under fixed patches, the dense MaskCLIP-like features of
//! `ours-no-efd`) is computed just before the first variant that reads it and freed after the
//! last one, and is not kept in the result; each view's values come from its own random
//! streams, so when they are computed does not change them.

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
    let mut fields = SceneFields {
        scans,
        ctx,
        scan_2d,
        geometry,
        features: Vec::new(),
    };
    let mut fc = config.features.clone();
    fc.seed = request.seed;
    let reads_patches = |v: &FeatureVariant| needs_patches(config, std::slice::from_ref(v));
    let reads_dense = |v: &FeatureVariant| *v == FeatureVariant::OursNoEfd;
    let mut patches: Vec<PatchFeatures> = Vec::new();
    let mut dense_clip: Vec<DenseFeatures> = Vec::new();
    let mut trained = Vec::with_capacity(variants.len());
    for (i, variant) in variants.iter().copied().enumerate() {
        let outcome = match &fields.geometry {
            Some(Ok(g)) => {
                if reads_patches(&variant) && patches.is_empty() {
                    patches = patch_features(&fields.scans, &fields.ctx, capture.models)?;
                }
                if reads_dense(&variant) && dense_clip.is_empty() {
                    dense_clip = dense_clip_features(&fields.scans, &fields.ctx, capture.models)?;
                }
                let sup = ViewSupervision::of_views(
                    &fields.scans,
                    &fields.scan_2d,
                    &patches,
                    &dense_clip,
                );
                crate::features::train_features(&g.geometry.field, &sup, variant, &fc, backend)
                    .map_err(|e| e.to_string())
            }
            Some(Err(reason)) => Err(format!("geometry: {reason}")),
            None => Err("no geometry".to_owned()),
        };
        trained.push(TrainedFeatures { variant, outcome });
        let later = &variants[i + 1..];
        if !later.iter().any(reads_patches) {
            patches = Vec::new();
        }
        if !later.iter().any(reads_dense) {
            dense_clip = Vec::new();
        }
    }
    fields.features = trained;
    Ok(fields)
}
