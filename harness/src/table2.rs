//! The Table II stage: language-guided grasping on the simulated UR5 (paper protocol).
//!
//! Every graspable object of the scene is queried by its canonical name and grasped
//! `grasp_trials` times (default 3). The object stays in its original place: every trial
//! executes on the scene as generated. What differs between trials is `trial_variation`:
//! by default (`proposal-seed`) every trial uses the run's capture, 2D models and fields (Table
//! I's, when that stage ran) and samples the grasp proposals with a seed derived from the run
//! seed, the scene, the trial and the object; with `recapture`, trial t > 0 re-renders the same
//! scan cameras with new sensor noise and new 2D-model noise and retrains the field methods.
//!
//! Per capture, the field methods train once (geometry, then `ours` and `lerf` features on it,
//! as Table I does). Per object and method:
//!
//! - `lseg+depth`: the LSeg-like mask of every scan view back-projected with the measured depth;
//! - `lerf+grasp`: the LERF-style field's >= 0.85 mask of every scan view with rendered depth;
//! - `ours-no-normal-filter` and `ours`: the EFD field's mask with rendered depth and normals.
//!
//! Then the same proposal generator (`grasp::propose`, restricted to the object's box, the scene
//! cloud for collisions) for every method. `ours` orders the proposals by the normal-guided
//! filter (feasible ones by score, then the infeasible ones by their angle sum); the others by
//! score. The robot executes the first proposal of that order that plans (IK within limits, no
//! collision of arm or gripper), the same rule for every method
//! (`robots::execute_first_feasible`). Outcome reasons: `success` or one of the failure reasons
//! of `robots::FailureReason`; `no_target_found` when the query leaves no object point.
//! `--ablate normal-filter` runs `ours` without the filter.

use anyhow::Context as _;
use grasper::clouds::{
    CloudView, ObjectCloud, cloud_views, field_object_cloud_cached, lseg_object_cloud,
};
use grasper::eval::{Method, patch_features, perceive};
use grasper::features::{FeatureVariant, ViewSupervision, train_features};
use grasper::geometry::train_geometry;
use grasper::query::{QueryEngine, canonical_embeddings, encode_query};
use metrics::TrialRecord;
use perception::{PatchFeatures, SceneContext, SimModels2d};
use robots::{FailureReason, RobotModel, execute_first_feasible};
use scenes::frame::Frame;
use scenes::rng::derive_seed;
use scenes::sensor::RenderScene;

use crate::config::TrialVariation;
use crate::grasping::{
    cloud_cameras, cloud_proposals, filter_order, graspable_objects, proposal_seed,
};
use crate::registry::{Ablation, TableId};
use crate::stages::{SceneInput, SceneResult, SceneStage};
use crate::table1::{grasper_config, stashed_field};

/// The Table II stage.
pub struct Table2Stage;

/// The serde name of a failure reason (`ik_unreachable`, ...).
fn reason_name(r: FailureReason) -> String {
    serde_json::to_value(r)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_else(|| format!("{r:?}"))
}

/// How a method picks among its proposals.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Ordering {
    /// By proposal score.
    Score,
    /// The normal-guided filter first.
    NormalFilter,
}

/// What one grasp attempt gives: (success, reason, lift height m).
struct Attempt {
    success: bool,
    reason: String,
    lift_m: f64,
}

impl Attempt {
    fn failed(reason: FailureReason) -> Self {
        Self {
            success: false,
            reason: reason_name(reason),
            lift_m: 0.0,
        }
    }
}

/// Proposals on `cloud`, ordered by `ordering`, executed on the scene.
fn attempt(
    input: &SceneInput<'_>,
    model: &RobotModel,
    cloud: &ObjectCloud,
    target: u16,
    ordering: Ordering,
    seed: u64,
) -> anyhow::Result<Attempt> {
    let proposals = match cloud_proposals(input, cloud, target, seed) {
        Ok(p) => p,
        Err(reason) => return Ok(Attempt::failed(reason)),
    };
    let ordered = match ordering {
        Ordering::NormalFilter => filter_order(input, &proposals)?,
        Ordering::Score => proposals.grasps,
    };
    let (_, outcome) = execute_first_feasible(
        model,
        input.scene,
        input.catalogue,
        target,
        &ordered,
        &input.config.execution,
    )
    .context("grasp execution")?;
    Ok(Attempt {
        success: outcome.success,
        reason: outcome
            .failure
            .map_or_else(|| "success".to_owned(), reason_name),
        lift_m: f64::from(outcome.lift_height_m),
    })
}

/// The scan frames of trial `trial`: the run's capture for 0, a re-render with new noise else.
fn trial_scans(input: &SceneInput<'_>, trial: u32) -> anyhow::Result<Vec<Frame>> {
    let scans = input.scan();
    if trial == 0 || input.config.trial_variation == TrialVariation::ProposalSeed {
        return Ok(scans.into_iter().cloned().collect());
    }
    let render = RenderScene::from_scene(input.scene, input.catalogue)
        .with_context(|| format!("scene {}", input.scene.name))?;
    let seed = derive_seed(
        input.seed,
        "table2-capture",
        &[u64::from(input.index), u64::from(trial)],
    );
    use rayon::prelude::*;
    scans
        .par_iter()
        .map(|f| input.sensor.capture(&render, &f.camera, seed))
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("re-capturing scene {} for trial {trial}", input.scene.name))
}

impl SceneStage for Table2Stage {
    fn name(&self) -> &'static str {
        "table2"
    }

    fn table(&self) -> Option<TableId> {
        Some(TableId::Table2)
    }

    fn run(&self, input: &SceneInput<'_>, out: &mut SceneResult) -> anyhow::Result<()> {
        let methods: Vec<&str> = input.methods(TableId::Table2);
        if methods.is_empty() {
            return Ok(());
        }
        let scene = input.scene;
        let targets = graspable_objects(input);
        if targets.is_empty() {
            return Ok(());
        }
        let config = grasper_config(input.config);
        let model = RobotModel::ur5_2f85().context("loading the UR5 + 2F-85 description")?;
        let need_ours = methods
            .iter()
            .any(|m| *m == "ours" || *m == "ours-no-normal-filter");
        let need_lerf = methods.contains(&"lerf+grasp");
        let filter_on = !input.config.is_ablated(Ablation::NormalFilter);
        let trials = input.config.grasp_trials;
        let recapture = input.config.trial_variation == TrialVariation::Recapture;
        input
            .progress
            .set_length(u64::from(trials) * (targets.len() * methods.len()) as u64);
        // One capture per trial with `recapture`; one capture (the run's) for every trial with
        // `proposal-seed`.
        let captures: Vec<(u32, Vec<u32>)> = if recapture {
            (0..trials).map(|t| (t, vec![t])).collect()
        } else {
            vec![(0, (0..trials).collect())]
        };
        for (capture, capture_trials) in captures {
            input
                .progress
                .set_message(format!("table2 {} capture {}", scene.name, capture + 1));
            let scans_owned = trial_scans(input, capture)?;
            let scans: Vec<&Frame> = scans_owned.iter().collect();
            let capture_models;
            let models: &SimModels2d = if capture == 0 {
                input.models
            } else {
                capture_models = SimModels2d::new(
                    input.vocabulary.clone(),
                    &input.config.models_2d,
                    derive_seed(input.seed, "table2-models", &[u64::from(capture)]),
                )
                .context("2D models of a grasp capture")?;
                &capture_models
            };
            let ctx = SceneContext::from_scene(u64::from(input.index), scene, input.vocabulary)?;
            let outs2d = perceive(&scans, &ctx, models)?;
            let canonical = canonical_embeddings(&models.text)?;
            let field_methods: Vec<Method> = [(need_ours, Method::Ours), (need_lerf, Method::Lerf)]
                .into_iter()
                .filter_map(|(needed, m)| needed.then_some(m))
                .collect();
            let patches: Vec<PatchFeatures> = if config.needs_patches(&field_methods) {
                patch_features(&scans, &ctx, models)?
            } else {
                Vec::new()
            };
            let capture_seed = derive_seed(
                input.seed,
                "table2-fields",
                &[u64::from(input.index), u64::from(capture)],
            );
            // Trial 0 trains with the run seed, exactly as Table I does, and reuses Table I's
            // fields when that stage ran: the results do not depend on `--tables`.
            let field_seed = if capture == 0 {
                input.seed
            } else {
                capture_seed
            };
            let from_stash = |v: FeatureVariant| {
                if capture == 0 {
                    stashed_field(input, v)
                } else {
                    None
                }
            };
            let mut ours_ff = if need_ours {
                from_stash(config.ours_variant)
            } else {
                None
            };
            let mut lerf_ff = if need_lerf {
                from_stash(FeatureVariant::Lerf)
            } else {
                None
            };
            if (need_ours && ours_ff.is_none()) || (need_lerf && lerf_ff.is_none()) {
                let mut g = config.geometry.clone();
                g.seed = field_seed;
                let geo = train_geometry(&scans, &g).context("geometry of a grasp capture")?;
                let sup = ViewSupervision::of_views(&scans, &outs2d, &patches);
                let mut fc = config.features.clone();
                fc.seed = field_seed;
                if need_ours && ours_ff.is_none() {
                    ours_ff = Some(train_features(&geo.field, &sup, config.ours_variant, &fc)?.0);
                }
                if need_lerf && lerf_ff.is_none() {
                    lerf_ff = Some(train_features(&geo.field, &sup, FeatureVariant::Lerf, &fc)?.0);
                }
            }
            let ours_engine = ours_ff
                .as_ref()
                .map(|ff| QueryEngine::new(ff, &models.text, config.query.clone()))
                .transpose()?;
            let lerf_engine = lerf_ff
                .as_ref()
                .map(|ff| QueryEngine::new(ff, &models.text, config.query.clone()))
                .transpose()?;
            // Object clouds are rendered at half resolution (the proposals voxelise at 4 mm).
            let cameras = cloud_cameras(&scans);
            let ours_views: Option<Vec<CloudView>> = ours_engine
                .as_ref()
                .map(|e| cloud_views(e, &cameras))
                .transpose()?;
            let lerf_views: Option<Vec<CloudView>> = lerf_engine
                .as_ref()
                .map(|e| cloud_views(e, &cameras))
                .transpose()?;
            let dense_pairs: Vec<(&Frame, &perception::DenseFeatures)> = scans
                .iter()
                .zip(&outs2d)
                .map(|(f, o)| (*f, &o.dense))
                .collect();
            for (target, type_name) in &targets {
                let q = encode_query(&models.text, type_name)?;
                let ours_cloud = match (&ours_engine, &ours_views) {
                    (Some(e), Some(v)) => Some(field_object_cloud_cached(e, v, &q)?),
                    _ => None,
                };
                for (&trial, method) in capture_trials
                    .iter()
                    .flat_map(|t| methods.iter().map(move |m| (t, m)))
                {
                    let seed = proposal_seed(input, trial, *target);
                    let started = std::time::Instant::now();
                    let a = match *method {
                        "lseg+depth" => {
                            let cloud =
                                lseg_object_cloud(&dense_pairs, &q, &canonical, &config.query);
                            attempt(input, &model, &cloud, *target, Ordering::Score, seed)?
                        }
                        "lerf+grasp" => {
                            let engine = lerf_engine.as_ref().context("lerf field")?;
                            let views = lerf_views.as_ref().context("lerf views")?;
                            let cloud = field_object_cloud_cached(engine, views, &q)?;
                            attempt(input, &model, &cloud, *target, Ordering::Score, seed)?
                        }
                        "ours-no-normal-filter" | "ours" => {
                            let cloud = ours_cloud.as_ref().context("ours field")?;
                            let ordering = if *method == "ours" && filter_on {
                                Ordering::NormalFilter
                            } else {
                                Ordering::Score
                            };
                            attempt(input, &model, cloud, *target, ordering, seed)?
                        }
                        other => anyhow::bail!("unknown Table II method {other}"),
                    };
                    out.trial_records.push(TrialRecord {
                        scene: scene.name.clone(),
                        method: (*method).to_owned(),
                        target_type: (*type_name).to_owned(),
                        target_instance: *target,
                        trial,
                        success: a.success,
                        reason: a.reason,
                        lift_m: a.lift_m,
                        seconds: started.elapsed().as_secs_f64(),
                    });
                    input.progress.inc(1);
                }
            }
        }
        Ok(())
    }
}
