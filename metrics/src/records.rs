//! Per-scene record types: what the stages of a run produce, one record per measurement.
//!
//! Every record names its scene and method so that records from several scenes, shards or
//! runs can be pooled. Fractions are in \[0, 1\], times in seconds, memory in bytes.

use serde::{Deserialize, Serialize};

/// One language query of one method, scored on one held-out eval view (Table I).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QueryRecord {
    /// Scene name.
    pub scene: String,
    /// Method id (Table I ids: `ours`, `lerf`, `lseg`, `sam-clip`, ablation rows).
    pub method: String,
    /// Query text (the target's canonical name, or a synonym).
    pub query: String,
    /// Catalogue type of the target object.
    pub target_type: String,
    /// Instance id of the target object in the scene (as in the instance maps).
    pub target_instance: u16,
    /// Index of the eval view the query was scored on.
    pub view: u32,
    /// IoU of the predicted mask (relevance >= threshold) with the ground-truth mask, in \[0, 1\].
    pub iou: f64,
    /// Whether the highest-relevance pixel lies inside the ground-truth object (LERF's
    /// localisation accuracy).
    pub hit: bool,
    /// Whether some pixel of the target reaches the relevance threshold, i.e. the predicted
    /// mask touches it (the target is found; false in records written before this was
    /// recorded).
    #[serde(default)]
    pub found: bool,
    /// Wall time of the query (text to relevance map plus 3D box) (s).
    pub query_seconds: f64,
}

/// Training cost of one method on one scene (Table I cost columns).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodCost {
    /// Scene name.
    pub scene: String,
    /// Method id.
    pub method: String,
    /// Wall time of building the method's representation for the scene (s).
    pub train_seconds: f64,
    /// Peak memory of the method's state while training (bytes).
    pub peak_memory_bytes: u64,
    /// Gaussians in the final field (0 for methods without a field).
    pub gaussians: u64,
    /// How a field method was trained (absent for methods without a field, and in records
    /// written before this field existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training: Option<TrainingDiagnostics>,
}

/// What a field method's training used and where its losses ended: the record that shows an
/// ablation reached the stage it names.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingDiagnostics {
    /// Feature variant that trained the field (`ours`, `ours-no-contrastive`,
    /// `ours-no-distill-module`, `lerf`, `ours-no-efd`).
    pub feature_variant: String,
    /// 2D supervision of the features: `sam-masks`, `fixed-patches` (no SAM prior),
    /// `multi-scale-patches` (LERF) or `dense-maskclip` (`ours-no-efd`).
    pub supervision: String,
    /// Feature dimension per Gaussian (32 with the distillation module, 512 without).
    pub feature_dim: u64,
    /// Parameters of the decoder (0 without the distillation module).
    pub decoder_parameters: u64,
    /// Contrastive loss weight the feature stage used.
    pub contrastive_weight: f64,
    /// Mean distillation loss over the last 10% of feature iterations.
    pub final_distill_loss: f64,
    /// Mean contrastive loss over the last 10% of feature iterations (0 when unused).
    pub final_contrastive_loss: f64,
    /// Pixels rendered and supervised by the feature training (its sample budget; 0 in
    /// records written before it was recorded).
    #[serde(default)]
    pub feature_samples_seen: u64,
    /// Depth L1 loss weight the geometry stage used.
    pub depth_weight: f64,
    /// Normal loss weight the geometry stage used.
    pub normal_weight: f64,
    /// Total geometry loss of the last iteration.
    pub geometry_final_loss: f64,
    /// Mean PSNR of the geometry's colour on the eval views (dB).
    pub geometry_psnr_db: f64,
    /// Median absolute rendered-depth error on the eval views against ground truth (m).
    pub geometry_depth_error_m: f64,
    /// How the geometry trained: iterations, loss curve, whether it converged (absent in
    /// records written before convergence was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geometry: Option<Fit>,
    /// How the features trained (as `geometry`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub features: Option<Fit>,
    /// The geometry's depth and normal errors on the eval views per pixel class.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geometry_errors: Option<GeometryErrors>,
}

/// One training's record: iterations run, its loss curve and whether it converged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fit {
    /// Iterations run.
    pub iterations: u64,
    /// Mean loss of each window of `window` iterations, in order (the downsampled curve).
    pub loss_curve: Vec<f64>,
    /// Whether the plateau rule stopped the training; false: it hit the maximum (flagged in
    /// the report) or ran a fixed count without reaching the plateau.
    pub converged: bool,
    /// Iterations per loss-curve point.
    pub window: u64,
}

/// Median and mean of one error over one pixel class (NaN, written `null`, without pixels).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MedianMean {
    /// Median.
    pub median: f64,
    /// Mean.
    pub mean: f64,
}

/// Depth and normal errors of a geometry on the eval views, per ground-truth pixel class.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeometryErrors {
    /// Width and height the eval views were rendered at (px).
    pub resolution: [u32; 2],
    /// Absolute depth error on table and object pixels (m).
    pub depth_surface_m: MedianMean,
    /// Absolute depth error on floor and background pixels (m).
    pub depth_floor_m: MedianMean,
    /// Normal angle error on object pixels (degrees).
    pub normal_object_deg: MedianMean,
    /// Normal angle error on table-top pixels (degrees).
    pub normal_table_deg: MedianMean,
    /// Normal angle error on floor and background pixels (degrees).
    pub normal_floor_deg: MedianMean,
}

/// One grasp trial (Table II): the named object grasped by one method on a fresh capture.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    /// Scene name.
    pub scene: String,
    /// Method id (Table II ids: `lseg+depth`, `lerf+grasp`, `ours-no-normal-filter`, `ours`).
    pub method: String,
    /// Catalogue type of the target object.
    pub target_type: String,
    /// Instance id of the target object.
    pub target_instance: u16,
    /// Trial index for this object (0-based).
    pub trial: u32,
    /// Whether the object was lifted at least 10 cm and held for the whole hold time.
    pub success: bool,
    /// `"success"` or the failure reason (`no_target_found`, `no_proposal`,
    /// `ik_unreachable`, `arm_collision`, `missed`, `slipped`, `wrong_object`, ...).
    pub reason: String,
    /// Height the target reached above its resting height (m).
    pub lift_m: f64,
    /// Wall time of the trial (plan and simulate) (s); the trials of one object run in
    /// parallel, each timed on its own thread, and the first trial of a method includes
    /// building its object cloud.
    pub seconds: f64,
    /// What the normal filter decided, for methods that order their proposals by it (absent
    /// for the others and when the trial had no proposals).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normal_filter: Option<FilterUse>,
    /// The physics engine that simulated the trial (`rapier`, `mujoco`), recorded only by runs
    /// whose physics is not the default rapier alone (`--physics mujoco|both`); with `both`
    /// every trial has one record per engine, from the identical plan.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engine: Option<String>,
}

impl TrialRecord {
    /// The Table II row the record belongs to: the method id, with the engine in brackets when
    /// one is recorded (`ours [mujoco]`).
    pub fn row_label(&self) -> String {
        row_label(&self.method, self.engine.as_deref())
    }
}

/// A Table II row label: `method`, or `method [engine]`.
pub fn row_label(method: &str, engine: Option<&str>) -> String {
    match engine {
        Some(e) => format!("{method} [{e}]"),
        None => method.to_owned(),
    }
}

/// The normal filter's part in one grasp trial.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FilterUse {
    /// Proposals the filter judged.
    pub proposals: u32,
    /// Proposals that passed (contact angle sum at most `theta_thre_rad`); 0 means the
    /// robot fell back on the proposal score order.
    pub passed: u32,
    /// Whether the executed grasp was one that passed (false when none passed, when none
    /// that passed was reachable and the robot went on down the fallback order, and when no
    /// proposal was reachable at all, a planning failure).
    pub executed_passed: bool,
}

/// One scene update measurement (Table III): a full rebuild or an update after a move.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UpdateRecord {
    /// Scene name.
    pub scene: String,
    /// Method id: `ours-full`, `ours-update` or `lerf-full`.
    pub method: String,
    /// Views used to build or update the field.
    pub viewpoints: u32,
    /// Wall time of the build or update (s).
    pub time_s: f64,
    /// Peak memory during the build or update (bytes).
    pub peak_memory_bytes: u64,
    /// PSNR of the eval-view renders against a full reconstruction of the new scene (dB), if
    /// measured.
    pub psnr_db: Option<f64>,
    /// Mean absolute depth error on the eval views against the same reference (m), if measured.
    pub depth_error_m: Option<f64>,
    /// IoU of the moved object's mask after the update, in \[0, 1\], if measured.
    pub moved_object_iou: Option<f64>,
    /// Whether grasping the moved object again succeeded, if tried.
    pub second_grasp_success: Option<bool>,
    /// The same grasps in the cross-check engine (`--physics both` only; absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cross_check: Option<UpdateCrossCheck>,
}

/// Table III's grasps replayed in the cross-check physics engine (`--physics both`): the run
/// builds the new scene from the first engine's pick-and-place, and simulates the same plans
/// in the second engine.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct UpdateCrossCheck {
    /// The cross-check engine (`mujoco`).
    pub engine: String,
    /// Whether the scene's pick-and-place (the same grasp and place target) also lifted the
    /// object and moved it at least 2 cm in that engine.
    pub pick_and_place_moved: bool,
    /// Whether the same second grasp (the proposal the first engine executed) succeeded in
    /// that engine, if tried.
    pub second_grasp_success: Option<bool>,
}

/// A stage that failed on a scene; the run records it and goes on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneFailure {
    /// Scene name.
    pub scene: String,
    /// Stage that failed (e.g. `table1`).
    pub stage: String,
    /// Method the failure belongs to, if it is one method's.
    pub method: Option<String>,
    /// The error, in one line.
    pub reason: String,
}
