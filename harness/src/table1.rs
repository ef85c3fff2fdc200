//! The Table I stage: open-vocabulary localisation of every object of a scene, queried by its
//! canonical name, on the held-out eval views (see `grasper::eval`).
//!
//! Methods: `ours`, `lerf`, `lseg`, `sam-clip`, `ours-no-contrastive`,
//! `ours-no-distill-module` (whichever `--methods` keeps). The field methods share one
//! geometry per capture (`grasper` trains features on the frozen geometry). Ablations change
//! the configuration before anything runs ([`grasper_config`]): `depth-loss` and `normal-loss`
//! switch off the reconstruction's depth or normal term (for every field method, since the
//! geometry is shared); `contrastive` the contrastive term (and its pairs) of the EFD
//! variants; `sam-prior` replaces the SAM-mask supervision of the EFD variants by CLIP
//! features of a fixed grid of patches (`grasper::features::Supervision::FixedPatches`);
//! `distill-module` makes the `ours` row train the 512-d-per-Gaussian variant
//! ([`ours_variant`]). Every field method's cost record carries its
//! [`metrics::TrainingDiagnostics`] (variant, supervision, feature size, loss weights used,
//! final losses, geometry quality), which is how a run shows what an ablation changed. The
//! trained fields of `ours` and `lerf` are left in the stash under [`FIELDS_KEY`] for the
//! grasping stage.

use anyhow::Context as _;
use grasper::eval::{FieldTraining, Method, MethodOutcome, Table1Config, table1_scene_with_fields};
use grasper::features::{FeatureField, FeatureVariant, Supervision};
use metrics::{MethodCost, QueryRecord, TrainingDiagnostics};

use crate::config::BenchConfig;
use crate::registry::{Ablation, TableId};
use crate::stages::{SceneInput, SceneResult, SceneStage};

/// Stash key under which Table I leaves its trained feature fields (`Vec<FeatureField>`).
pub const FIELDS_KEY: &str = "table1.fields";

/// The field of `variant` Table I stashed for this scene, if that stage ran and trained it.
pub fn stashed_field(input: &SceneInput<'_>, variant: FeatureVariant) -> Option<FeatureField> {
    input
        .stash
        .get::<Vec<FeatureField>>(FIELDS_KEY)
        .and_then(|f| f.iter().find(|ff| ff.variant == variant).cloned())
}

/// The Table I stage.
pub struct Table1Stage;

/// The grasper configuration of a run: `config.grasper` with the ablations applied.
pub fn grasper_config(config: &BenchConfig) -> Table1Config {
    let mut c = config.grasper.clone();
    if config.is_ablated(Ablation::DepthLoss) {
        c.geometry.depth_weight = 0.0;
    }
    if config.is_ablated(Ablation::NormalLoss) {
        c.geometry.normal_weight = 0.0;
    }
    if config.is_ablated(Ablation::Contrastive) {
        // No pairs are drawn at all, so the recorded contrastive loss is 0 (the distillation
        // pixels stay as configured; the `ours-no-contrastive` row gives it the pair pixels).
        c.features.contrastive_weight = 0.0;
        c.features.contrastive_pairs = 0;
    }
    if config.is_ablated(Ablation::SamPrior) {
        c.features.supervision = Supervision::FixedPatches;
    }
    c.ours_variant = ours_variant(config);
    c
}

/// The feature variant that trains the `ours` rows of every table: `ours`, or
/// `ours-no-distill-module` when `distill-module` is ablated (otherwise the configured
/// `grasper.ours_variant`).
pub fn ours_variant(config: &BenchConfig) -> FeatureVariant {
    if config.is_ablated(Ablation::DistillModule) {
        FeatureVariant::OursNoDistillModule
    } else {
        config.grasper.ours_variant
    }
}

/// The diagnostics record of a field method's training.
pub fn diagnostics(t: &FieldTraining) -> TrainingDiagnostics {
    TrainingDiagnostics {
        feature_variant: t.variant.id().to_owned(),
        supervision: t
            .supervision
            .map_or("multi-scale-patches", Supervision::name)
            .to_owned(),
        feature_dim: t.feature_dim as u64,
        decoder_parameters: t.decoder_parameters as u64,
        contrastive_weight: f64::from(t.contrastive_weight),
        final_distill_loss: f64::from(t.features.final_distill_loss),
        final_contrastive_loss: f64::from(t.features.final_contrastive_loss),
        depth_weight: f64::from(t.depth_weight),
        normal_weight: f64::from(t.normal_weight),
        geometry_final_loss: f64::from(t.geometry.final_loss),
        geometry_psnr_db: t.geometry_quality.psnr_db,
        geometry_depth_error_m: t.geometry_quality.depth_error_m,
    }
}

/// The Table I methods of the run, in row order.
pub fn table1_methods(input: &SceneInput<'_>) -> anyhow::Result<Vec<Method>> {
    input
        .methods(TableId::Table1)
        .into_iter()
        .map(|id| Method::from_id(id).with_context(|| format!("unknown Table I method {id}")))
        .collect()
}

impl SceneStage for Table1Stage {
    fn name(&self) -> &'static str {
        "table1"
    }

    fn table(&self) -> Option<TableId> {
        Some(TableId::Table1)
    }

    fn run(&self, input: &SceneInput<'_>, out: &mut SceneResult) -> anyhow::Result<()> {
        let methods = table1_methods(input)?;
        if methods.is_empty() {
            return Ok(());
        }
        let config = grasper_config(input.config);
        let frames: Vec<scenes::frame::Frame> = input
            .scan()
            .into_iter()
            .chain(input.eval())
            .cloned()
            .collect();
        input.progress.set_length(methods.len() as u64);
        input
            .progress
            .set_message(format!("table1 {}", input.scene.name));
        let (result, fields) = table1_scene_with_fields(
            input.scene,
            u64::from(input.index),
            &frames,
            input.models,
            &methods,
            &config,
            input.seed,
        )
        .with_context(|| format!("Table I on scene {}", input.scene.name))?;
        input.stash.insert::<Vec<FeatureField>>(FIELDS_KEY, fields);
        let scene = &input.scene.name;
        for outcome in result.methods {
            input.progress.inc(1);
            match outcome {
                MethodOutcome::Done(r) => {
                    let method = r.method.id();
                    out.method_costs.push(MethodCost {
                        scene: scene.clone(),
                        method: method.to_owned(),
                        train_seconds: r.train_seconds,
                        peak_memory_bytes: r.peak_memory_bytes as u64,
                        gaussians: r.gaussians as u64,
                        training: r.training.as_ref().map(diagnostics),
                    });
                    for q in r.queries {
                        let target_type = input
                            .scene
                            .objects
                            .iter()
                            .find(|o| o.instance_id == q.target_instance)
                            .map_or_else(|| q.query.clone(), |o| o.type_name.clone());
                        out.query_records.push(QueryRecord {
                            scene: scene.clone(),
                            method: method.to_owned(),
                            query: q.query,
                            target_type,
                            target_instance: q.target_instance,
                            view: q.view_index,
                            iou: f64::from(q.iou),
                            hit: q.hit,
                            query_seconds: q.query_seconds,
                        });
                    }
                }
                MethodOutcome::Failed { method, reason } => {
                    out.fail("table1", Some(method.id()), reason);
                }
            }
        }
        Ok(())
    }
}
