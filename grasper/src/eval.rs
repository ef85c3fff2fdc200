//! Table I per scene: every object queried by its canonical name (the catalogue type name),
//! evaluated on the Eval views where it is visible, for each method.
//!
//! Per (method, query, eval view): IoU of the >= 0.85 relevance mask against the ground-truth
//! instance mask, hit = the highest-relevance pixel lies on the target (LERF's localisation
//! rule), and the query seconds (text to the 640 x 480 relevance map plus the 3D box). Per
//! method: training seconds, peak memory bytes (an exact byte account of the training state,
//! see [`crate::geometry::GeometryStats::peak_memory_bytes`] and
//! [`crate::features::FeatureStats::peak_memory_bytes`], plus the per-camera query cache; for
//! the per-view baselines the bytes of the evaluated views' 2D features) and the Gaussian
//! count. A method whose training fails (NaN, bad input) is recorded as failed with the reason
//! and the others go on.

use std::time::Instant;

use perception::{PatchFeatures, SceneContext, SimModels2d, ViewInput, ViewOutput2d, run_views};
use scenes::camera::ViewRole;
use scenes::frame::Frame;
use scenes::scene::Scene;
use serde::{Deserialize, Serialize};

use crate::baselines::{back_project_measured, lseg_relevance, sam_clip_relevance};
use crate::error::{GrasperError, Result};
use crate::features::{
    FeatureConfig, FeatureField, FeatureStats, FeatureVariant, Supervision, ViewSupervision,
    train_features,
};
use crate::frames::camera_of;
use crate::geometry::{GeometryConfig, GeometryStats, evaluate_geometry, train_geometry};
use crate::query::{
    QueryConfig, QueryEngine, RelevanceMap, canonical_embeddings, encode_query, localise_points,
};

/// A Table I method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// GaussianGrasper (EFD).
    Ours,
    /// EFD without the contrastive loss.
    OursNoContrastive,
    /// EFD without the distillation module.
    OursNoDistillModule,
    /// LERF-style multi-scale patch field.
    Lerf,
    /// Per-view LSeg-like dense features.
    Lseg,
    /// Per-view SAM + CLIP pseudo-labels.
    SamClip,
}

impl Method {
    /// The method id used in results.
    pub fn id(self) -> &'static str {
        match self {
            Self::Ours => "ours",
            Self::OursNoContrastive => "ours-no-contrastive",
            Self::OursNoDistillModule => "ours-no-distill-module",
            Self::Lerf => "lerf",
            Self::Lseg => "lseg",
            Self::SamClip => "sam-clip",
        }
    }

    /// Every Table I method, in table order.
    pub fn all() -> [Self; 6] {
        [
            Self::Ours,
            Self::Lerf,
            Self::Lseg,
            Self::SamClip,
            Self::OursNoContrastive,
            Self::OursNoDistillModule,
        ]
    }

    /// The method with this id.
    pub fn from_id(id: &str) -> Option<Self> {
        Self::all().into_iter().find(|m| m.id() == id)
    }

    /// The feature variant of a field method (`None` for the per-view baselines).
    pub fn feature_variant(self) -> Option<FeatureVariant> {
        match self {
            Self::Ours => Some(FeatureVariant::Ours),
            Self::OursNoContrastive => Some(FeatureVariant::OursNoContrastive),
            Self::OursNoDistillModule => Some(FeatureVariant::OursNoDistillModule),
            Self::Lerf => Some(FeatureVariant::Lerf),
            Self::Lseg | Self::SamClip => None,
        }
    }
}

/// Table I settings.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Table1Config {
    /// Geometry stage.
    pub geometry: GeometryConfig,
    /// Feature stage.
    pub features: FeatureConfig,
    /// Query.
    pub query: QueryConfig,
    /// An object counts as visible in an eval view with at least this many ground-truth pixels
    /// (default: 0 means 100 px).
    pub min_visible_px: u32,
    /// The feature variant that trains the `ours` row (default: `ours`; the harness sets
    /// `ours-no-distill-module` for `--ablate distill-module`). Any EFD variant; not `lerf`.
    pub ours_variant: FeatureVariant,
}

impl Table1Config {
    /// The feature variant of `method` under this configuration (`ours` trains
    /// [`Table1Config::ours_variant`]); `None` for the per-view baselines.
    pub fn variant_of(&self, method: Method) -> Option<FeatureVariant> {
        match method {
            Method::Ours => Some(self.ours_variant),
            m => m.feature_variant(),
        }
    }

    /// Whether any of `methods` needs the scan views' patch features (`lerf`, or an EFD
    /// variant under [`Supervision::FixedPatches`]).
    pub fn needs_patches(&self, methods: &[Method]) -> bool {
        methods.iter().any(|m| match self.variant_of(*m) {
            Some(FeatureVariant::Lerf) => true,
            Some(_) => self.features.supervision == Supervision::FixedPatches,
            None => false,
        })
    }

    /// The fewest ground-truth pixels for an object to be queried on an eval view
    /// (`min_visible_px`, 0 meaning 100).
    pub fn min_visible(&self) -> usize {
        if self.min_visible_px == 0 {
            100
        } else {
            self.min_visible_px as usize
        }
    }
}

/// One query on one eval view.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QueryRecord {
    /// Query text (the canonical type name).
    pub query: String,
    /// Target instance id.
    pub target_instance: u16,
    /// Eval view index (rig index).
    pub view_index: u32,
    /// IoU of the >= threshold mask with the ground-truth instance mask, in [0, 1].
    pub iou: f32,
    /// Whether the highest-relevance pixel lies on the target.
    pub hit: bool,
    /// Pixels of the predicted mask.
    pub predicted_px: u32,
    /// Pixels of the ground-truth mask.
    pub target_px: u32,
    /// Pixels in both.
    pub intersection_px: u32,
    /// Highest relevance in the view.
    pub max_relevance: f32,
    /// Seconds from text to relevance map plus 3D box.
    pub query_seconds: f64,
    /// Why the 3D localisation is empty, if it is.
    pub empty_reason: Option<String>,
}

impl QueryRecord {
    /// The record of relevance map `map` for `query` on `frame`, scored against the
    /// ground-truth pixels of instance `target` at threshold `threshold`.
    pub fn scored(
        query: &str,
        target: u16,
        frame: &Frame,
        map: &RelevanceMap,
        threshold: f32,
        query_seconds: f64,
        empty_reason: Option<String>,
    ) -> Self {
        let (counts, hit) = score(map, frame, target, threshold);
        Self {
            query: query.to_owned(),
            target_instance: target,
            view_index: frame.camera.index,
            iou: counts.iou(),
            hit,
            predicted_px: counts.predicted,
            target_px: counts.target,
            intersection_px: counts.intersection,
            max_relevance: map.max(),
            query_seconds,
            empty_reason,
        }
    }
}

/// Quality of the trained geometry on the eval views (see
/// [`crate::geometry::evaluate_geometry`], at the training resolution).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeometryQuality {
    /// Mean PSNR of the composited colour against the eval frames (dB).
    pub psnr_db: f64,
    /// Median absolute error of the rendered depth against the ground-truth depth (m).
    pub depth_error_m: f64,
}

/// How a field method was trained: what it used and what its losses ended at.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FieldTraining {
    /// The feature variant that trained the field.
    pub variant: FeatureVariant,
    /// The 2D supervision (`lerf` records its multi-scale patches as `None`).
    pub supervision: Option<Supervision>,
    /// Feature dimension per Gaussian (32 latent, or 512 without the distillation module).
    pub feature_dim: usize,
    /// Decoder parameters (0 without the distillation module).
    pub decoder_parameters: usize,
    /// Contrastive weight the feature stage used.
    pub contrastive_weight: f32,
    /// Depth loss weight the geometry stage used.
    pub depth_weight: f32,
    /// Normal loss weight the geometry stage used.
    pub normal_weight: f32,
    /// The geometry stage's statistics.
    pub geometry: GeometryStats,
    /// The geometry's quality on the eval views.
    pub geometry_quality: GeometryQuality,
    /// The feature stage's statistics.
    pub features: FeatureStats,
}

/// A method's results on a scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodRecord {
    /// The method.
    pub method: Method,
    /// Training seconds: geometry + features for field methods, 0 for per-view baselines.
    pub train_seconds: f64,
    /// Feature-stage seconds alone (0 for per-view baselines).
    pub feature_seconds: f64,
    /// Peak memory bytes (see the module docs for what is counted).
    pub peak_memory_bytes: usize,
    /// Gaussians in the field (0 for per-view baselines).
    pub gaussians: usize,
    /// How the field was trained (`None` for per-view baselines).
    pub training: Option<FieldTraining>,
    /// Per query and eval view.
    pub queries: Vec<QueryRecord>,
}

/// A method's outcome: results, or why it failed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MethodOutcome {
    /// It ran.
    Done(MethodRecord),
    /// It failed (the reason is the error's message).
    Failed {
        /// The method.
        method: Method,
        /// The reason.
        reason: String,
    },
}

impl MethodOutcome {
    /// The method.
    pub fn method(&self) -> Method {
        match self {
            Self::Done(r) => r.method,
            Self::Failed { method, .. } => *method,
        }
    }
}

/// Table I results of one scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table1Scene {
    /// Scene name.
    pub scene: String,
    /// Geometry statistics (`None` when no field method ran or geometry failed).
    pub geometry: Option<GeometryStats>,
    /// Per method, in the order asked.
    pub methods: Vec<MethodOutcome>,
}

/// Pixel counts of a predicted mask against the instance's ground-truth mask.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct MaskCounts {
    /// Predicted pixels.
    pub predicted: u32,
    /// Ground-truth pixels.
    pub target: u32,
    /// Pixels in both.
    pub intersection: u32,
}

impl MaskCounts {
    /// Counts `pred` against the pixels of `instance` equal to `target`.
    pub fn new(pred: &[bool], instance: &[u16], target: u16) -> Self {
        let mut c = Self::default();
        for (p, id) in pred.iter().zip(instance) {
            let g = *id == target;
            c.predicted += u32::from(*p);
            c.target += u32::from(g);
            c.intersection += u32::from(*p && g);
        }
        c
    }

    /// Intersection over union (0 when both are empty).
    pub fn iou(&self) -> f32 {
        let union = self.predicted + self.target - self.intersection;
        if union == 0 {
            0.0
        } else {
            self.intersection as f32 / union as f32
        }
    }
}

/// IoU of a predicted mask with the instance's ground-truth mask.
pub fn mask_iou(pred: &[bool], instance: &[u16], target: u16) -> f32 {
    MaskCounts::new(pred, instance, target).iou()
}

fn score(map: &RelevanceMap, frame: &Frame, target: u16, threshold: f32) -> (MaskCounts, bool) {
    let counts = MaskCounts::new(&map.mask(threshold), &frame.instance, target);
    let hit = map
        .argmax()
        .is_some_and(|i| frame.instance.get(i) == Some(&target));
    (counts, hit)
}

/// The 2D pass (SAM + CLIP feature maps and LSeg features) over `frames`.
pub fn perceive(
    frames: &[&Frame],
    ctx: &SceneContext,
    models: &SimModels2d,
) -> Result<Vec<ViewOutput2d>> {
    let inputs = frames
        .iter()
        .map(|f| ViewInput::new(f, ctx))
        .collect::<perception::Result<Vec<_>>>()?;
    Ok(run_views(&inputs, &models.sam, &models.clip, &models.lseg)?)
}

/// The multi-scale patch features (LERF supervision) of `frames`.
pub fn patch_features(
    frames: &[&Frame],
    ctx: &SceneContext,
    models: &SimModels2d,
) -> Result<Vec<PatchFeatures>> {
    Ok(frames
        .iter()
        .map(|f| ViewInput::new(f, ctx).map(|v| models.patch.prepare(&v)))
        .collect::<perception::Result<_>>()?)
}

/// Runs Table I on one scene. `frames` holds every captured view (Scan and Eval are used);
/// `scene_index` seeds the 2D models' streams (as in `perception::SceneContext`).
pub fn table1_scene(
    scene: &Scene,
    scene_index: u64,
    frames: &[Frame],
    models: &SimModels2d,
    methods: &[Method],
    config: &Table1Config,
    seed: u64,
) -> Result<Table1Scene> {
    table1_scene_with_fields(scene, scene_index, frames, models, methods, config, seed)
        .map(|(t, _)| t)
}

/// [`table1_scene`], also returning the trained feature fields of the field methods that ran
/// (in method order), so that later stages (grasping) can reuse them.
pub fn table1_scene_with_fields(
    scene: &Scene,
    scene_index: u64,
    frames: &[Frame],
    models: &SimModels2d,
    methods: &[Method],
    config: &Table1Config,
    seed: u64,
) -> Result<(Table1Scene, Vec<FeatureField>)> {
    let scans: Vec<&Frame> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Scan)
        .collect();
    let evals: Vec<&Frame> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Eval)
        .collect();
    if scans.is_empty() || evals.is_empty() {
        return Err(GrasperError::InvalidInput {
            input: format!("scene {}", scene.name),
            problem: format!("{} scan and {} eval views", scans.len(), evals.len()),
        });
    }
    let ctx = SceneContext::from_scene(scene_index, scene, models.text.vocabulary())?;
    let canonical = canonical_embeddings(&models.text)?;
    let thr = config.query.threshold;
    // Targets: every object, with the eval views where it is visible.
    let targets: Vec<(String, u16, Vec<usize>)> = scene
        .objects
        .iter()
        .map(|o| {
            let views = evals
                .iter()
                .enumerate()
                .filter(|(_, f)| {
                    f.instance.iter().filter(|id| **id == o.instance_id).count()
                        >= config.min_visible()
                })
                .map(|(i, _)| i)
                .collect();
            (o.type_name.clone(), o.instance_id, views)
        })
        .filter(|(_, _, v): &(String, u16, Vec<usize>)| !v.is_empty())
        .collect();
    if config.ours_variant == FeatureVariant::Lerf {
        return Err(GrasperError::InvalidConfig {
            name: "ours_variant",
            problem: "lerf is not an EFD variant".into(),
        });
    }
    let needs_field = methods.iter().any(|m| m.feature_variant().is_some());
    let needs_eval_2d = methods.iter().any(|m| m.feature_variant().is_none());
    let scan_2d = if needs_field {
        perceive(&scans, &ctx, models)?
    } else {
        Vec::new()
    };
    let eval_2d = if needs_eval_2d {
        perceive(&evals, &ctx, models)?
    } else {
        Vec::new()
    };
    let patches: Vec<PatchFeatures> = if config.needs_patches(methods) {
        patch_features(&scans, &ctx, models)?
    } else {
        Vec::new()
    };
    let geometry = if needs_field {
        let mut g = config.geometry.clone();
        g.seed = seed;
        Some(
            train_geometry(&scans, &g)
                .and_then(|geo| {
                    let (psnr_db, depth_error_m) = evaluate_geometry(
                        &geo.field,
                        &evals,
                        g.train_downsample,
                        g.background_rgb,
                    )?;
                    let quality = GeometryQuality {
                        psnr_db,
                        depth_error_m,
                    };
                    Ok((geo, quality))
                })
                .map_err(|e| e.to_string()),
        )
    } else {
        None
    };
    let sup = ViewSupervision::of_views(&scans, &scan_2d, &patches);
    let mut outcomes = Vec::new();
    let mut fields = Vec::new();
    for &method in methods {
        let outcome = match config.variant_of(method) {
            Some(variant) => {
                let geo = geometry.as_ref().expect("geometry for field methods");
                match geo {
                    Err(reason) => MethodOutcome::Failed {
                        method,
                        reason: format!("geometry: {reason}"),
                    },
                    Ok((geo, quality)) => {
                        let mut fc = config.features.clone();
                        fc.seed = seed;
                        match run_field_method(
                            method, variant, geo, *quality, &sup, &fc, config, models, &evals,
                            &targets,
                        ) {
                            Ok((r, ff)) => {
                                fields.push(ff);
                                MethodOutcome::Done(r)
                            }
                            Err(e) => MethodOutcome::Failed {
                                method,
                                reason: e.to_string(),
                            },
                        }
                    }
                }
            }
            None => {
                let mut queries = Vec::new();
                // Bytes of the evaluated views' 2D features (what these methods hold).
                let bytes: usize = eval_2d
                    .iter()
                    .map(|out| match method {
                        Method::Lseg => out.dense.memory_bytes(),
                        _ => {
                            4 * (out.features.embeddings.len() * perception::EMBED_DIM
                                + out.features.segmentation.mask_of_pixel.len())
                        }
                    })
                    .sum();
                for (name, id, views) in &targets {
                    for &vi in views {
                        let frame = evals[vi];
                        let started = Instant::now();
                        let q = encode_query(&models.text, name)?;
                        let map = match method {
                            Method::Lseg => lseg_relevance(
                                &eval_2d[vi].dense,
                                &q,
                                &canonical,
                                config.query.temperature,
                            ),
                            _ => sam_clip_relevance(
                                &eval_2d[vi].features,
                                &q,
                                &canonical,
                                config.query.temperature,
                            ),
                        };
                        let pts = back_project_measured(frame, &map.mask(thr));
                        let loc = localise_points(&pts, &config.query);
                        let seconds = started.elapsed().as_secs_f64();
                        queries.push(QueryRecord::scored(
                            name,
                            *id,
                            frame,
                            &map,
                            thr,
                            seconds,
                            loc.empty_reason,
                        ));
                    }
                }
                MethodOutcome::Done(MethodRecord {
                    method,
                    train_seconds: 0.0,
                    feature_seconds: 0.0,
                    peak_memory_bytes: bytes,
                    gaussians: 0,
                    training: None,
                    queries,
                })
            }
        };
        outcomes.push(outcome);
    }
    Ok((
        Table1Scene {
            scene: scene.name.clone(),
            geometry: geometry.and_then(|g| g.ok().map(|(g, _)| g.stats)),
            methods: outcomes,
        },
        fields,
    ))
}

#[allow(clippy::too_many_arguments)]
fn run_field_method(
    method: Method,
    variant: FeatureVariant,
    geo: &crate::geometry::Geometry,
    geometry_quality: GeometryQuality,
    sup: &[ViewSupervision<'_>],
    fc: &FeatureConfig,
    config: &Table1Config,
    models: &SimModels2d,
    evals: &[&Frame],
    targets: &[(String, u16, Vec<usize>)],
) -> Result<(MethodRecord, FeatureField)> {
    let (ff, fstats) = train_features(&geo.field, sup, variant, fc)?;
    let geo_stats = &geo.stats;
    let engine = QueryEngine::new(&ff, &models.text, config.query.clone())?;
    let thr = config.query.threshold;
    let mut queries = Vec::new();
    let mut cache_bytes = 0usize;
    for (vi, frame) in evals.iter().enumerate() {
        let wanted: Vec<&(String, u16, Vec<usize>)> =
            targets.iter().filter(|t| t.2.contains(&vi)).collect();
        if wanted.is_empty() {
            continue;
        }
        let cache = engine.view_cache(&camera_of(&frame.camera))?;
        cache_bytes = cache_bytes.max(cache.memory_bytes());
        for (name, id, _) in wanted {
            let out = engine.query(&cache, name)?;
            queries.push(QueryRecord::scored(
                name,
                *id,
                frame,
                &out.map,
                thr,
                out.seconds,
                out.localisation.empty_reason,
            ));
        }
    }
    let record = MethodRecord {
        method,
        train_seconds: geo_stats.seconds + fstats.seconds,
        feature_seconds: fstats.seconds,
        peak_memory_bytes: geo_stats
            .peak_memory_bytes
            .max(fstats.peak_memory_bytes)
            .max(cache_bytes),
        gaussians: ff.field.len(),
        training: Some(FieldTraining {
            variant,
            supervision: (variant != FeatureVariant::Lerf).then_some(fc.supervision),
            feature_dim: ff.field.latent_dim,
            decoder_parameters: ff.decoder.as_ref().map_or(0, |d| d.parameter_count()),
            contrastive_weight: fc.contrastive_weight,
            depth_weight: config.geometry.depth_weight,
            normal_weight: config.geometry.normal_weight,
            geometry: geo_stats.clone(),
            geometry_quality,
            features: fstats,
        }),
        queries,
    };
    Ok((record, ff))
}
