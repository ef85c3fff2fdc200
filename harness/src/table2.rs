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
//! Per capture, the field methods' fields are built once by `grasper::pipeline::reconstruct`
//! (geometry, then each method's features on it, as Table I does; trial 0 takes Table I's when
//! they cover the methods). Per object and method, the method's own object cloud
//! (`grasper::method::Method::object_cloud`; built in: `lseg+depth` the LSeg-like mask of
//! every scan view back-projected with the measured depth, `lerf+grasp` the LERF-style
//! field's mask (relevance at least 0.85) of every scan view with rendered depth, `ours-no-normal-filter` and `ours` the
//! EFD field's mask with rendered depth and normals), then the same proposal generator
//! (`grasp::propose`, restricted to the object's box, the scene cloud for collisions) for every
//! method, ordered by the method's `grasp_ordering` (`ours`: the normal-guided filter, passing
//! ones by score, then the others as `filter.fallback` ranks them, by default by score; the
//! others by score). The robot executes the first proposal of that order that plans (IK
//! within limits, no collision of arm or gripper), the same rule for every method
//! (`robots::execute_first_feasible`). A filter ordering records in each trial how many
//! proposals passed and whether the executed one did (`TrialRecord::normal_filter`; Table
//! II's `filter` column counts the trials where none passed). Outcome reasons: `success` or one of the failure reasons
//! of `robots::FailureReason`; `no_target_found` when the query leaves no object point.
//! With `--physics both` every trial runs in rapier and in MuJoCo from the identical plan: the
//! first proposal that plans is found once (planning is kinematic, engine-free) and executed
//! in each engine; each engine's outcome is its own trial record (with `engine` set) and its
//! own Table II row, and `physics_agreement` pairs them (`metrics::agreement`). With
//! `--physics mujoco` MuJoCo alone simulates. `--ablate normal-filter` runs `ours` without the
//! filter. The first trial's proposals on the
//! `ours` field are kept for Fig. 5, which this stage draws (see `crate::figures::fig5`).
//! It also draws the grasp keyframe strips (`crate::figures::grasps`): per method, the first
//! successful trial and the first trial of each failure reason that has keyframes (reached the
//! simulation), the first engine's outcome only; an error drawing one is a failure of stage
//! `figures`.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use anyhow::Context as _;
use grasp::Grasp;
use grasper::clouds::{FieldClouds, ObjectCloud};
use grasper::eval::Table1Config;
use grasper::features::FeatureVariant;
use grasper::method::MethodRegistry;
use grasper::method::{GraspInputs, GraspOrdering, Method};
use grasper::pipeline::{Capture, Request, SceneFields, Step, reconstruct};
use grasper::query::{QueryEngine, canonical_embeddings, encode_query};
use metrics::{FilterUse, TrialRecord};
use perception::SimModels2d;
use robots::{
    FailureReason, PhysicsBackend, RobotModel, execute_first_feasible_on, execute_grasp_on,
};
use scenes::frame::Frame;
use scenes::rng::derive_seed;
use scenes::sensor::RenderScene;

use crate::config::BenchConfig;
use crate::config::TrialVariation;
use crate::figures::{
    NO_EVAL_VIEW, NO_PROPOSALS, STAGE_NAME as FIGURES_STAGE, chosen_eval_view, fig5, grasps,
    no_ours_note, ours_field, table2_draws_fig5,
};
use crate::grasping::reason_name;
use crate::grasping::{
    CloudProposals, TargetProposals, cloud_cameras, cloud_proposals, filter_order_with, filter_use,
    graspable_objects, proposal_seed,
};
use crate::registry::TableId;
use crate::stages::{FigureKind, SceneInput, SceneResult, SceneStage, Table1Reads};

/// The Table II stage.
pub struct Table2Stage;

/// One engine's outcome of a grasp attempt.
struct EngineOutcome {
    engine: PhysicsBackend,
    success: bool,
    reason: String,
    lift_m: f64,
}

/// What one grasp attempt gives.
struct Attempt {
    /// Per engine of the run (`--physics`), the run's first engine first.
    outcomes: Vec<EngineOutcome>,
    /// The proposals on the cloud, or why there are none.
    proposals: Result<CloudProposals, FailureReason>,
    /// The normal filter's output, when the ordering ran it.
    filter: Option<grasp::FilterOutcome>,
    /// The filter's part in the trial, when the ordering ran it.
    normal_filter: Option<FilterUse>,
    /// The first engine's full outcome (with its keyframes), when there were proposals.
    first_outcome: Option<robots::TrialOutcome>,
}

/// Proposals on `cloud`, ordered by `ordering`, executed on the scene in every engine of
/// `engines`: the first engine picks the first proposal that plans (planning is kinematic and
/// engine-free), every other engine executes that same proposal (or records the same planning
/// failure), so all engines run the identical plan.
fn attempt(
    input: &SceneInput<'_, '_>,
    model: &RobotModel,
    cloud: &ObjectCloud,
    target: u16,
    ordering: GraspOrdering,
    seed: u64,
    engines: &[PhysicsBackend],
) -> anyhow::Result<Attempt> {
    let proposals = match cloud_proposals(input, cloud, target, seed) {
        Ok(p) => p,
        Err(reason) => {
            return Ok(Attempt {
                outcomes: engines
                    .iter()
                    .map(|&engine| EngineOutcome {
                        engine,
                        success: false,
                        reason: reason_name(reason),
                        lift_m: 0.0,
                    })
                    .collect(),
                proposals: Err(reason),
                filter: None,
                normal_filter: None,
                first_outcome: None,
            });
        }
    };
    let (order, filter) = match ordering {
        GraspOrdering::NormalFilter => filter_order_with(&proposals, &input.config.filter)?,
        GraspOrdering::Score => ((0..proposals.grasps.len()).collect(), None),
    };
    let ordered: Vec<Grasp> = order.iter().map(|&i| proposals.grasps[i]).collect();
    let (first, others) = engines.split_first().context("no physics engine")?;
    let exec = &input.config.execution;
    let (executed, outcome) = execute_first_feasible_on(
        *first,
        model,
        input.scene,
        input.catalogue,
        target,
        &ordered,
        exec,
    )
    .with_context(|| format!("grasp execution ({})", first.name()))?;
    let of = |engine: PhysicsBackend, o: &robots::TrialOutcome| EngineOutcome {
        engine,
        success: o.success,
        reason: o.failure.map_or_else(|| "success".to_owned(), reason_name),
        lift_m: f64::from(o.lift_height_m),
    };
    let mut outcomes = vec![of(*first, &outcome)];
    for &engine in others {
        let o = match executed {
            Some(k) => execute_grasp_on(
                engine,
                model,
                input.scene,
                input.catalogue,
                target,
                &ordered[k],
                exec,
            )
            .with_context(|| format!("grasp execution ({})", engine.name()))?,
            // Nothing planned, nothing simulated: the same planning failure in every engine.
            None => outcome.clone(),
        };
        outcomes.push(of(engine, &o));
    }
    // `None`: no proposal was reachable, the trial is a planning failure (nothing executed).
    let normal_filter = filter
        .as_ref()
        .map(|f| filter_use(f, executed.map(|k| order[k])));
    Ok(Attempt {
        normal_filter,
        outcomes,
        proposals: Ok(proposals),
        filter,
        first_outcome: Some(outcome),
    })
}

/// The scan frames of trial `trial`: the run's capture for 0, a re-render with new noise else.
fn trial_scans(input: &SceneInput<'_, '_>, trial: u32) -> anyhow::Result<Vec<Frame>> {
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

    /// The fields of its methods and the scan views' 2D outputs, which stand in for capture
    /// 0's reconstruction.
    fn table1_reads(
        &self,
        config: &BenchConfig,
        registry: &MethodRegistry,
        grasper: &Table1Config,
    ) -> Table1Reads {
        let ctx = config.method_context(grasper);
        let methods = config.methods_of(registry, TableId::Table2);
        if methods.is_empty() {
            return Table1Reads::NOTHING;
        }
        Table1Reads::Parts {
            variants: methods.iter().filter_map(|m| m.trains(&ctx)).collect(),
            scan_2d: true,
        }
    }

    fn run(&self, input: &SceneInput<'_, '_>, out: &mut SceneResult) -> anyhow::Result<()> {
        let methods: Vec<Arc<dyn Method>> = input
            .methods(TableId::Table2)
            .into_iter()
            .cloned()
            .collect();
        if methods.is_empty() {
            return Ok(());
        }
        let scene = input.scene;
        let targets = graspable_objects(input);
        if targets.is_empty() {
            return Ok(());
        }
        let config = input.grasper;
        let ctx = input.method_context();
        let model = RobotModel::ur5_2f85().context("loading the UR5 + 2F-85 description")?;
        let trials = input.config.grasp_trials;
        let engines = input.config.physics.engines()?;
        let record_engine = input.config.physics.records_engine();
        let recapture = input.config.trial_variation == TrialVariation::Recapture;
        input
            .progress
            .set_length(u64::from(trials) * (targets.len() * methods.len()) as u64);
        let variants: Vec<FeatureVariant> = methods.iter().filter_map(|m| m.trains(&ctx)).collect();
        // Fig. 5: the trial-0 proposals on the `ours` field, one per target in scene order
        // (every method on that field draws the same ones; a filter ordering adds its verdicts).
        let mut fig5_products: Vec<TargetProposals> = Vec::new();
        // Grasp keyframe strips: per method, the outcomes already drawn (`None` = success).
        let mut strips: Vec<grasps::StripTrial> = Vec::new();
        let mut drawn: Vec<BTreeSet<Option<FailureReason>>> = vec![BTreeSet::new(); methods.len()];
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
            let capture_models;
            let models: &SimModels2d = if capture == 0 {
                input.models
            } else {
                capture_models = SimModels2d::new(
                    input.vocabulary.clone(),
                    &input.config.effective_models_2d(),
                    derive_seed(input.seed, "table2-models", &[u64::from(capture)]),
                )
                .context("2D models of a grasp capture")?;
                &capture_models
            };
            // Trial 0 trains with the run seed, exactly as Table I does, and reuses Table I's
            // fields when they cover the methods: the results do not depend on `--tables`.
            let field_seed = if capture == 0 {
                input.seed
            } else {
                derive_seed(
                    input.seed,
                    "table2-fields",
                    &[u64::from(input.index), u64::from(capture)],
                )
            };
            let from_table1 = input
                .products
                .table1
                .get()
                .filter(|p| capture == 0 && p.fields.covers(&variants));
            let built: SceneFields<'_>;
            let fields: &SceneFields<'_> = match from_table1 {
                Some(p) => &p.fields,
                None => {
                    let capture = Capture {
                        scene,
                        scene_index: u64::from(input.index),
                        scans: scans_owned.iter().collect(),
                        models,
                    };
                    let request = Request {
                        variants: variants.clone(),
                        scan_2d: Step::Run,
                        seed: field_seed,
                        ..Request::default()
                    };
                    built = reconstruct(&capture, &request, config, input.backend)
                        .context("fields of a grasp capture")?;
                    &built
                }
            };
            let canonical = canonical_embeddings(&models.text)?;
            // Object clouds are rendered at half resolution (the proposals voxelise at 4 mm).
            let cameras = cloud_cameras(&fields.scans);
            let mut query_engines: BTreeMap<FeatureVariant, QueryEngine<'_>> = BTreeMap::new();
            for v in &variants {
                if let std::collections::btree_map::Entry::Vacant(slot) = query_engines.entry(*v) {
                    slot.insert(QueryEngine::new(
                        fields.field(*v).context("a grasp capture's field")?,
                        &models.text,
                        config.query.clone(),
                        input.backend,
                    )?);
                }
            }
            let queries = targets
                .iter()
                .map(|(_, type_name)| encode_query(&models.text, type_name))
                .collect::<Result<Vec<_>, _>>()?;
            // Every target's cloud on each field in one pass over the cameras (one camera's
            // cache held at a time).
            let grasp_fields: BTreeMap<FeatureVariant, FieldClouds<'_>> = query_engines
                .iter()
                .map(|(v, engine)| Ok((*v, FieldClouds::build(engine, &cameras, &queries)?)))
                .collect::<anyhow::Result<_>>()?;
            for ((target, type_name), q) in targets.iter().zip(&queries) {
                // Each method's object cloud, once per object (its time goes to the method's
                // first trial: the lookup plus the query's own part of the field's pass).
                let mut clouds: Vec<(ObjectCloud, f64)> = Vec::with_capacity(methods.len());
                for method in &methods {
                    let started = std::time::Instant::now();
                    let field = method.trains(&ctx).and_then(|v| grasp_fields.get(&v));
                    let inputs = GraspInputs {
                        scans: &fields.scans,
                        scan_2d: &fields.scan_2d,
                        engine: field.map(FieldClouds::engine),
                        clouds: field,
                        canonical: &canonical,
                        config,
                    };
                    let cloud = method.object_cloud(&inputs, q)?.with_context(|| {
                        format!("method {} builds no object cloud", method.id())
                    })?;
                    let own = field.map_or(0.0, |f| f.query_seconds(&q.text));
                    clouds.push((cloud, started.elapsed().as_secs_f64() + own));
                }
                // The trials of the object are independent (each plans and simulates its own
                // world from its own seed): they run in parallel, and their records are written
                // in trial-then-method order as before.
                let pairs: Vec<(u32, usize)> = capture_trials
                    .iter()
                    .flat_map(|&t| (0..methods.len()).map(move |mi| (t, mi)))
                    .collect();
                let attempts: Vec<anyhow::Result<(Attempt, f64)>> = {
                    use rayon::prelude::*;
                    pairs
                        .par_iter()
                        .map(|&(trial, mi)| {
                            let started = std::time::Instant::now();
                            let seed = proposal_seed(input, trial, *target);
                            let ordering = methods[mi].grasp_ordering(&ctx);
                            let a = attempt(
                                input,
                                &model,
                                &clouds[mi].0,
                                *target,
                                ordering,
                                seed,
                                &engines,
                            )?;
                            Ok((a, started.elapsed().as_secs_f64()))
                        })
                        .collect()
                };
                let mut first_trial_of = vec![true; methods.len()];
                for (&(trial, mi), result) in pairs.iter().zip(attempts) {
                    let (mut a, attempt_secs) = result?;
                    let method = &methods[mi];
                    let (cloud, cloud_secs) = &clouds[mi];
                    let seconds = attempt_secs
                        + if std::mem::take(&mut first_trial_of[mi]) {
                            *cloud_secs
                        } else {
                            0.0
                        };
                    for o in &a.outcomes {
                        out.trial_records.push(TrialRecord {
                            scene: scene.name.clone(),
                            method: method.id().to_owned(),
                            target_type: (*type_name).to_owned(),
                            target_instance: *target,
                            trial,
                            success: o.success,
                            reason: o.reason.clone(),
                            lift_m: o.lift_m,
                            seconds,
                            normal_filter: a.normal_filter,
                            engine: record_engine.then(|| o.engine.name().to_owned()),
                        });
                    }
                    if let Some(o) = a.first_outcome.take()
                        && !o.keyframes.is_empty()
                        && drawn[mi].insert(o.failure)
                    {
                        strips.push(grasps::StripTrial {
                            method: method.id().to_owned(),
                            target: *target,
                            type_name: (*type_name).to_owned(),
                            trial,
                            engine: engines[0],
                            outcome: o,
                        });
                    }
                    if capture == 0
                        && trial == 0
                        && method.trains(&ctx) == Some(config.ours_variant)
                    {
                        match fig5_products.iter_mut().find(|p| p.target == *target) {
                            Some(p) => {
                                p.filter = p.filter.take().or(a.filter);
                            }
                            None => fig5_products.push(TargetProposals {
                                target: *target,
                                type_name: (*type_name).to_owned(),
                                cloud: cloud.clone(),
                                proposals: a.proposals,
                                filter: a.filter,
                            }),
                        }
                    }
                    input.progress.inc(1);
                }
            }
        }
        draw_fig5(input, out, &fig5_products);
        draw_keyframes(input, out, &model, &strips);
        Ok(())
    }
}

/// The grasp keyframe strips of the chosen trials (their errors are failures of stage
/// `figures`, with the method).
fn draw_keyframes(
    input: &SceneInput<'_, '_>,
    out: &mut SceneResult,
    model: &RobotModel,
    strips: &[grasps::StripTrial],
) {
    input
        .progress
        .set_message(format!("table2 {} keyframe strips", input.scene.name));
    for t in strips {
        match grasps::trial_figure(input, model, t) {
            Ok(f) => out.figures.extend(f),
            Err(e) => out.fail(
                FIGURES_STAGE,
                Some(&t.method),
                format!(
                    "grasp keyframes ({} instance {} trial {}): {e:#}",
                    t.type_name, t.target, t.trial
                ),
            ),
        }
    }
}

/// Fig. 5 from this stage's trial-0 proposals on the `ours` field, when the figures stage
/// runs and left it to Table II (its errors are failures of stage `figures`).
fn draw_fig5(input: &SceneInput<'_, '_>, out: &mut SceneResult, products: &[TargetProposals]) {
    if !table2_draws_fig5(input) {
        return;
    }
    let Some(field) = input
        .products
        .table1
        .get()
        .and_then(|table1| ours_field(input, table1))
    else {
        out.no_figure(FigureKind::GraspProposals, no_ours_note(input));
        return;
    };
    let evals = input.eval();
    let Some(view) = chosen_eval_view(&evals, input) else {
        out.no_figure(FigureKind::GraspProposals, NO_EVAL_VIEW);
        return;
    };
    let figs = QueryEngine::new(
        field,
        &input.models.text,
        input.grasper.query.clone(),
        input.backend,
    )
    .map_err(anyhow::Error::from)
    .and_then(|engine| fig5::from_products(input, &view, &engine, products));
    match figs {
        Ok(f) if f.is_empty() => out.no_figure(FigureKind::GraspProposals, NO_PROPOSALS),
        Ok(f) => out.figures.extend(f),
        Err(e) => out.fail(
            FIGURES_STAGE,
            None,
            format!("Fig. 5 (grasp proposals): {e:#}"),
        ),
    }
}
