//! The Table I stage: open-vocabulary localisation of every object of a scene, queried by its
//! canonical name, on the held-out eval views (see `grasper::eval`).
//!
//! Methods: `ours`, `lerf`, `lseg`, `sam-clip`, `ours-no-contrastive`,
//! `ours-no-distill-module` (whichever `--methods` keeps). The field methods share one
//! geometry per capture (`grasper` trains features on the frozen geometry). Ablations change
//! the configuration before anything runs (`crate::config::BenchConfig::grasper_config`): `depth-loss` and `normal-loss`
//! switch off the reconstruction's depth or normal term (for every field method, since the
//! geometry is shared); `contrastive` the contrastive term (and its pairs) of the EFD
//! variants; `sam-prior` replaces the SAM-mask supervision of the EFD variants by CLIP
//! features of a fixed grid of patches (`grasper::features::Supervision::FixedPatches`);
//! `distill-module` makes the `ours` row train the 512-d-per-Gaussian variant
//! (`crate::config::BenchConfig::ours_variant`). Every field method's cost record carries its
//! [`metrics::TrainingDiagnostics`] (variant, supervision, feature size, loss weights used,
//! final losses, geometry quality), which is how a run shows what an ablation changed. The
//! capture's fields (geometry and every field method's features) are left in
//! [`crate::stages::SceneProducts::table1`] for the later stages.

use std::sync::Arc;

use anyhow::Context as _;
use grasper::eval::{FieldTraining, MethodOutcome, table1_with_fields};
use grasper::features::Supervision;
use grasper::method::Method;
use metrics::{Fit, GeometryErrors, MedianMean, MethodCost, QueryRecord, TrainingDiagnostics};

use crate::registry::TableId;
use crate::stages::{SceneInput, SceneResult, SceneStage, Table1Products, Table1Reads};

/// The Table I stage.
pub struct Table1Stage;

/// The diagnostics record of a field method's training.
pub fn diagnostics(t: &FieldTraining) -> TrainingDiagnostics {
    TrainingDiagnostics {
        feature_variant: t.variant.id().to_owned(),
        supervision: t
            .supervision
            .map_or(
                if t.variant == grasper::features::FeatureVariant::OursNoEfd {
                    "dense-maskclip"
                } else {
                    "multi-scale-patches"
                },
                Supervision::name,
            )
            .to_owned(),
        feature_dim: t.feature_dim as u64,
        decoder_parameters: t.decoder_parameters as u64,
        contrastive_weight: f64::from(t.contrastive_weight),
        final_distill_loss: f64::from(t.features.final_distill_loss),
        final_contrastive_loss: f64::from(t.features.final_contrastive_loss),
        feature_samples_seen: t.features.samples_seen,
        depth_weight: f64::from(t.depth_weight),
        normal_weight: f64::from(t.normal_weight),
        geometry_final_loss: f64::from(t.geometry.final_loss),
        geometry_psnr_db: t.geometry_quality.psnr_db,
        geometry_depth_error_m: t.geometry_quality.depth_error_m(),
        geometry: Some(fit(&t.geometry.fit)),
        features: Some(fit(&t.features.fit)),
        geometry_errors: (t.geometry_quality.resolution != [0, 0]).then(|| {
            let q = &t.geometry_quality;
            let mm = |e: &grasper::eval::ErrorSummary| MedianMean {
                median: e.median,
                mean: e.mean,
            };
            GeometryErrors {
                resolution: q.resolution,
                depth_surface_m: mm(&q.depth_surface_m),
                depth_floor_m: mm(&q.depth_floor_m),
                normal_object_deg: mm(&q.normal_object_deg),
                normal_table_deg: mm(&q.normal_table_deg),
                normal_floor_deg: mm(&q.normal_floor_deg),
            }
        }),
    }
}

/// The results record of one training.
pub fn fit(f: &splat::FitRecord) -> Fit {
    Fit {
        iterations: u64::from(f.iterations),
        loss_curve: f.loss_curve.clone(),
        converged: f.converged,
        window: u64::from(f.window),
    }
}

impl SceneStage for Table1Stage {
    fn name(&self) -> &'static str {
        "table1"
    }

    fn table(&self) -> Option<TableId> {
        Some(TableId::Table1)
    }

    fn table1_reads(
        &self,
        _: &crate::config::BenchConfig,
        _: &grasper::method::MethodRegistry,
        _: &grasper::eval::Table1Config,
    ) -> Table1Reads {
        Table1Reads::NOTHING
    }

    fn run(&self, input: &SceneInput<'_, '_>, out: &mut SceneResult) -> anyhow::Result<()> {
        let methods: Vec<Arc<dyn Method>> = input
            .methods(TableId::Table1)
            .into_iter()
            .cloned()
            .collect();
        if methods.is_empty() {
            return Ok(());
        }
        input.progress.set_length(methods.len() as u64);
        input
            .progress
            .set_message(format!("table1 {}", input.scene.name));
        let evals = input.eval();
        let run = table1_with_fields(
            input.scene,
            u64::from(input.index),
            input.scan(),
            &evals,
            input.models,
            &methods,
            &input.method_context(),
            input.seed,
            input.backend,
        )
        .with_context(|| format!("Table I on scene {}", input.scene.name))?;
        let scene = &input.scene.name;
        let mut ran = Vec::new();
        for outcome in run.table.methods {
            input.progress.inc(1);
            match outcome {
                MethodOutcome::Done(r) => {
                    let method = r.method.as_str();
                    ran.push(method.to_owned());
                    out.method_costs.push(MethodCost {
                        scene: scene.clone(),
                        method: method.to_owned(),
                        train_seconds: r.train_seconds,
                        peak_memory_bytes: r.peak_memory_bytes as u64,
                        gaussians: r.gaussians as u64,
                        training: r.training.as_deref().map(diagnostics),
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
                            found: q.intersection_px > 0,
                            query_seconds: q.query_seconds,
                        });
                    }
                }
                MethodOutcome::Failed { method, reason } => {
                    out.fail("table1", Some(&method), reason);
                }
            }
        }
        // Set once per scene (a fresh product set per scene); a second set cannot happen.
        let _ = input.products.table1.set(Table1Products {
            fields: run.fields,
            eval_2d: run.eval_2d,
            ran,
        });
        Ok(())
    }
}
