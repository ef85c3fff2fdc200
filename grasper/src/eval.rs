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

use std::sync::Arc;

use perception::{
    DenseFeatures, PatchFeatures, SceneContext, SimModels2d, ViewInput, ViewOutput2d, run_views,
};
use scenes::camera::ViewRole;
use scenes::frame::Frame;
use scenes::scene::Scene;
use serde::{Deserialize, Serialize};
use splat::Backend;

use crate::error::{GrasperError, Result};
use crate::features::{FeatureConfig, FeatureStats, FeatureVariant, Supervision};
use crate::geometry::{GeometryConfig, GeometryStats};
use crate::method::{ComponentState, EvalInputs, Method, MethodContext};
use crate::pipeline::{Capture, Request, SceneFields, reconstruct};
use crate::query::{QueryConfig, QueryEngine, RelevanceMap, canonical_embeddings};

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

/// Median and mean of an error over one class of pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ErrorSummary {
    /// Median (NaN without pixels).
    pub median: f64,
    /// Mean (NaN without pixels).
    pub mean: f64,
    /// Pixels summarised.
    pub pixels: u64,
}

impl ErrorSummary {
    /// No pixels.
    pub const NONE: Self = Self {
        median: f64::NAN,
        mean: f64::NAN,
        pixels: 0,
    };
}

/// Quality of the trained geometry on the eval views (see
/// [`crate::geometry::evaluate_geometry`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeometryQuality {
    /// Mean PSNR of the composited colour against the eval frames (dB).
    pub psnr_db: f64,
    /// Width and height the eval views were rendered at (px).
    pub resolution: [u32; 2],
    /// Absolute depth error on table and object pixels (m).
    pub depth_surface_m: ErrorSummary,
    /// Absolute depth error on floor and background pixels (m).
    pub depth_floor_m: ErrorSummary,
    /// Rendered-normal angle error on object pixels (degrees).
    pub normal_object_deg: ErrorSummary,
    /// Rendered-normal angle error on table-top pixels (degrees).
    pub normal_table_deg: ErrorSummary,
    /// Rendered-normal angle error on floor and background pixels (degrees).
    pub normal_floor_deg: ErrorSummary,
}

impl GeometryQuality {
    /// Median absolute rendered-depth error on table and object pixels (m).
    pub fn depth_error_m(&self) -> f64 {
        self.depth_surface_m.median
    }

    /// Not measured (no eval view).
    pub const UNKNOWN: Self = Self {
        psnr_db: f64::NAN,
        resolution: [0, 0],
        depth_surface_m: ErrorSummary::NONE,
        depth_floor_m: ErrorSummary::NONE,
        normal_object_deg: ErrorSummary::NONE,
        normal_table_deg: ErrorSummary::NONE,
        normal_floor_deg: ErrorSummary::NONE,
    };
}

/// How a field method was trained: what it used and what its losses ended at.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FieldTraining {
    /// The feature variant that trained the field.
    pub variant: FeatureVariant,
    /// The 2D supervision (`None` for the per-pixel variants: `lerf`'s multi-scale patches,
    /// `ours-no-efd`'s dense features).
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
    /// The method id.
    pub method: String,
    /// Training seconds: geometry + features for field methods, 0 for per-view baselines.
    pub train_seconds: f64,
    /// Feature-stage seconds alone (0 for per-view baselines).
    pub feature_seconds: f64,
    /// Peak memory bytes (see the module docs for what is counted).
    pub peak_memory_bytes: usize,
    /// Gaussians in the field (0 for per-view baselines).
    pub gaussians: usize,
    /// How the field was trained (`None` for per-view baselines).
    pub training: Option<Box<FieldTraining>>,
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
        /// The method id.
        method: String,
        /// The reason.
        reason: String,
    },
}

impl MethodOutcome {
    /// The method id.
    pub fn method(&self) -> &str {
        match self {
            Self::Done(r) => &r.method,
            Self::Failed { method, .. } => method,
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

/// The dense MaskCLIP-like features (`ours-no-efd` supervision) of `frames`.
pub fn dense_clip_features(
    frames: &[&Frame],
    ctx: &SceneContext,
    models: &SimModels2d,
) -> Result<Vec<DenseFeatures>> {
    use perception::DenseEncoder;
    Ok(frames
        .iter()
        .map(|f| ViewInput::new(f, ctx).and_then(|v| models.maskclip.encode_dense(&v)))
        .collect::<perception::Result<_>>()?)
}

/// What Table I built for one scene besides its records: the capture's fields (for the
/// later stages of the same scene) and the eval views' 2D outputs (when a method read them).
pub struct Table1Run<'f> {
    /// The records.
    pub table: Table1Scene,
    /// The fields of the scene's capture ([`crate::pipeline::reconstruct`]).
    pub fields: SceneFields<'f>,
    /// The 2D-model outputs of the eval views (empty when no method read them).
    pub eval_2d: Vec<ViewOutput2d>,
}

/// A query target of Table I: an object and the eval views where it is visible.
struct Target {
    name: String,
    instance: u16,
    views: Vec<usize>,
}

/// Runs Table I on one scene with the methods `methods` (each must have a Table I row).
/// `frames` holds every captured view (Scan and Eval are used); `scene_index` seeds the 2D
/// models' streams (as in `perception::SceneContext`).
#[allow(clippy::too_many_arguments)]
pub fn table1_scene(
    scene: &Scene,
    scene_index: u64,
    frames: &[Frame],
    models: &SimModels2d,
    methods: &[Arc<dyn Method>],
    config: &Table1Config,
    seed: u64,
    backend: &Backend,
) -> Result<Table1Scene> {
    let scans: Vec<&Frame> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Scan)
        .collect();
    let evals: Vec<&Frame> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Eval)
        .collect();
    let ctx = MethodContext {
        config,
        normal_filter: ComponentState::Enabled,
    };
    table1_with_fields(
        scene,
        scene_index,
        scans,
        &evals,
        models,
        methods,
        &ctx,
        seed,
        backend,
    )
    .map(|r| r.table)
}

/// [`table1_scene`] on given scan and eval views, also returning the capture's fields and the
/// eval views' 2D outputs ([`Table1Run`]) for later stages.
///
/// Per method: a field method ([`Method::trains`]) gets its field from the one
/// [`reconstruct`] of the capture (one geometry, each variant trained once); every method
/// prepares each eval view that shows a target ([`Method::prepare_view`]) and answers every
/// visible target's canonical name there. Records are listed view by view for field methods
/// and target by target for per-view methods. A method whose training or queries fail is
/// recorded as failed with the reason; the others go on.
#[allow(clippy::too_many_arguments)]
pub fn table1_with_fields<'f>(
    scene: &Scene,
    scene_index: u64,
    scans: Vec<&'f Frame>,
    evals: &[&'f Frame],
    models: &SimModels2d,
    methods: &[Arc<dyn Method>],
    ctx: &MethodContext<'_>,
    seed: u64,
    backend: &Backend,
) -> Result<Table1Run<'f>> {
    let config = ctx.config;
    if scans.is_empty() || evals.is_empty() {
        return Err(GrasperError::InvalidInput {
            input: format!("scene {}", scene.name),
            problem: format!("{} scan and {} eval views", scans.len(), evals.len()),
        });
    }
    let scene_ctx = SceneContext::from_scene(scene_index, scene, models.text.vocabulary())?;
    let canonical = canonical_embeddings(&models.text)?;
    // Targets: every object, with the eval views where it is visible.
    let targets: Vec<Target> = scene
        .objects
        .iter()
        .map(|o| Target {
            name: o.type_name.clone(),
            instance: o.instance_id,
            views: evals
                .iter()
                .enumerate()
                .filter(|(_, f)| {
                    f.instance.iter().filter(|id| **id == o.instance_id).count()
                        >= config.min_visible()
                })
                .map(|(i, _)| i)
                .collect(),
        })
        .filter(|t| !t.views.is_empty())
        .collect();
    if config.ours_variant == FeatureVariant::Lerf {
        return Err(GrasperError::InvalidConfig {
            name: "ours_variant",
            problem: "lerf is not an EFD variant".into(),
        });
    }
    let variants: Vec<FeatureVariant> = methods.iter().filter_map(|m| m.trains(ctx)).collect();
    let capture = Capture {
        scene,
        scene_index,
        scans,
        models,
    };
    let request = Request {
        variants,
        quality_views: evals,
        seed,
        ..Request::default()
    };
    let fields = reconstruct(&capture, &request, config, backend)?;
    // After the training, so that the eval views' 2D outputs are not held through its peak
    // (each view has its own random streams: the values do not depend on when).
    let eval_2d = if methods.iter().any(|m| m.reads_eval_2d()) {
        perceive(evals, &scene_ctx, models)?
    } else {
        Vec::new()
    };
    let mut outcomes = Vec::new();
    for method in methods {
        let id = method.id().to_owned();
        let outcome = match run_method(
            method.as_ref(),
            &fields,
            evals,
            &eval_2d,
            models,
            &canonical,
            &targets,
            ctx,
            backend,
        ) {
            Ok(record) => MethodOutcome::Done(record),
            Err(reason) => MethodOutcome::Failed { method: id, reason },
        };
        outcomes.push(outcome);
    }
    Ok(Table1Run {
        table: Table1Scene {
            scene: scene.name.clone(),
            geometry: fields
                .geometry
                .as_ref()
                .and_then(|g| g.as_ref().ok().map(|g| g.geometry.stats.clone())),
            methods: outcomes,
        },
        fields,
        eval_2d,
    })
}

/// One method's Table I record on one scene, or the reason it failed.
#[allow(clippy::too_many_arguments)]
fn run_method(
    method: &dyn Method,
    fields: &SceneFields<'_>,
    evals: &[&Frame],
    eval_2d: &[ViewOutput2d],
    models: &SimModels2d,
    canonical: &[perception::Embedding],
    targets: &[Target],
    ctx: &MethodContext<'_>,
    backend: &Backend,
) -> std::result::Result<MethodRecord, String> {
    let config = ctx.config;
    let variant = method.trains(ctx);
    let trained = match variant {
        Some(v) => match fields.features(v).map(|f| &f.outcome) {
            Some(Ok(t)) => Some(t),
            Some(Err(reason)) => return Err(reason.clone()),
            None => return Err(format!("features {} were not trained", v.id())),
        },
        None => None,
    };
    let engine = trained
        .map(|(ff, _)| QueryEngine::new(ff, &models.text, config.query.clone(), backend))
        .transpose()
        .map_err(|e| e.to_string())?;
    let inputs = EvalInputs {
        evals,
        eval_2d,
        engine: engine.as_ref(),
        models,
        canonical,
        config,
    };
    let thr = config.query.threshold;
    // (target index, view index, record)
    let mut records: Vec<(usize, usize, QueryRecord)> = Vec::new();
    let mut view_bytes = 0usize;
    for (vi, frame) in evals.iter().enumerate() {
        let wanted: Vec<(usize, &Target)> = targets
            .iter()
            .enumerate()
            .filter(|(_, t)| t.views.contains(&vi))
            .collect();
        if wanted.is_empty() {
            continue;
        }
        let view = method
            .prepare_view(&inputs, vi, 1)
            .map_err(|e| e.to_string())?;
        view_bytes = view_bytes.max(view.memory_bytes());
        for (ti, t) in wanted {
            let out = view.locate(&t.name).map_err(|e| e.to_string())?;
            records.push((
                ti,
                vi,
                QueryRecord::scored(
                    &t.name,
                    t.instance,
                    frame,
                    &out.map,
                    thr,
                    out.seconds,
                    out.empty_reason,
                ),
            ));
        }
    }
    if variant.is_none() {
        // Per-view methods list their records target by target (stable: views ascending).
        records.sort_by_key(|(ti, vi, _)| (*ti, *vi));
    }
    let queries = records.into_iter().map(|(_, _, r)| r).collect();
    let resident = method.memory_bytes(&inputs);
    let record = match (trained, fields.geometry.as_ref()) {
        (Some((ff, fstats)), Some(Ok(geo))) => {
            let geo_stats = &geo.geometry.stats;
            let fc = &config.features;
            MethodRecord {
                method: method.id().to_owned(),
                train_seconds: geo_stats.seconds + fstats.seconds,
                feature_seconds: fstats.seconds,
                peak_memory_bytes: geo_stats
                    .peak_memory_bytes
                    .max(fstats.peak_memory_bytes)
                    .max(view_bytes)
                    .max(resident),
                gaussians: ff.field.len(),
                training: Some(Box::new(FieldTraining {
                    variant: ff.variant,
                    supervision: (!ff.variant.per_pixel()).then_some(fc.supervision),
                    feature_dim: ff.field.latent_dim,
                    decoder_parameters: ff.decoder.as_ref().map_or(0, |d| d.parameter_count()),
                    contrastive_weight: fc.contrastive_weight,
                    depth_weight: config.geometry.depth_weight,
                    normal_weight: config.geometry.normal_weight,
                    geometry: geo_stats.clone(),
                    geometry_quality: geo.quality.unwrap_or(GeometryQuality::UNKNOWN),
                    features: fstats.clone(),
                })),
                queries,
            }
        }
        _ => MethodRecord {
            method: method.id().to_owned(),
            train_seconds: 0.0,
            feature_seconds: 0.0,
            peak_memory_bytes: resident.max(view_bytes),
            gaussians: 0,
            training: None,
            queries,
        },
    };
    Ok(record)
}
