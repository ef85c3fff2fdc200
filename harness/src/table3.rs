//! The Table III stage: scene update after a pick-and-place against full rebuilds (paper
//! Sec. III-C-4, Table III).
//!
//! Per scene:
//!
//! 1. **Pick and place.** The receptacle is the scene's plate, else its bowl, else none. The
//!    target is the first graspable object in scene order (the receptacle excluded) that `ours`
//!    picks: its query on the Table I `ours` field (Table I's product, built with the run seed
//!    when absent, as Table II does) gives the object cloud, the one proposal generator and the
//!    normal-guided filter order the proposals, and the first that plans is executed by
//!    `robots::pick_and_place`. With a receptacle, the place target is named by language
//!    ("put the X on the plate": the centre of the field's 3D box of `plate`, released 1 cm
//!    above its top); otherwise the free spot of a 2 cm table grid, at least 10 cm from the
//!    object, clear of every other object's footprint by 3 cm, nearest to the object first. A
//!    pick that lifts nothing, or an object that did not move 2 cm, tries the next plannable
//!    proposal (at most [`GRASPS_PER_OBJECT`] per object), then the next object (at most
//!    [`MAX_PICKS`] executions in all); when none moves, the scene records a `table3` failure
//!    naming each object's outcome.
//! 2. **New scene.** The target at `world_from_object_final`, captured with the run's sensor
//!    from the same cameras (all roles, new noise), the 2D models run on its scan views.
//! 3. **Rows**, by each method's `UpdateRole`: a full-rebuild row (`ours-full`, `lerf-full`)
//!    trains its field on one geometry from the 16 new scan views (`grasper::pipeline`; its
//!    time is geometry + features); an update row (`ours-update`) is the old `ours` field moved
//!    and fine-tuned on the 5 update views (`grasper::update`), with its quality against the
//!    full rebuild's geometry on the eval views (PSNR, mean absolute depth difference). Every
//!    row has the moved object's mask IoU on the eval views, and a second grasp of the moved
//!    object on the new scene when the method grasps (builds an object cloud: `ours-full` and
//!    `ours-update`, not `lerf-full`), in the method's own proposal ordering.
//! 4. **Fig. 6.** One eval view rendered from the field before the update, after it, from the
//!    full rebuild, and the ground truth, side by side; the caption gives each one's PSNR and
//!    depth error against the ground truth.
//!
//! The pick-and-place and the second grasps are simulated by the run's first physics engine
//! (`--physics`: rapier by default, MuJoCo with `mujoco`; rapier with `both`, since the new
//! scene is built from one engine's outcome). With `both`, the same plans are replayed in
//! MuJoCo: the pick-and-place that moved the object (same grasp, same place target) and each
//! row's second grasp (the proposal rapier executed); each record's `cross_check` says how
//! they went there, and `tables.md` sums them up.

use std::sync::Arc;

use anyhow::Context as _;
use glam::{Mat4, Vec2, Vec3};
use grasper::clouds::{FieldClouds, ObjectCloud};
use grasper::eval::Table1Config;
use grasper::features::{FeatureField, FeatureVariant};
use grasper::frames::TrainView;
use grasper::method::MethodRegistry;
use grasper::method::{GraspInputs, GraspOrdering, Method, UpdateRole};
use grasper::pipeline::{Capture, Request, SceneFields, Step, reconstruct};
use grasper::query::{QueryEngine, canonical_embeddings, encode_query};
use grasper::update::{
    ground_truth_agreement, moved_object_iou, render_agreement, render_rgb_depth, update_field,
};
use metrics::{UpdateCrossCheck, UpdateRecord};
use perception::{Embedding, ViewOutput2d};
use robots::{
    FailureReason, PhysicsBackend, PlaceTarget, RobotModel, check_grasp, execute_first_feasible_on,
    execute_grasp_on, pick_and_place_on,
};
use scenes::camera::ViewRole;
use scenes::frame::Frame;
use scenes::rng::derive_seed;
use scenes::scene::Scene;
use scenes::sensor::RenderScene;

use crate::config::BenchConfig;
use crate::grasping::{cloud_cameras, cloud_proposals, filter_order, is_graspable};
use crate::registry::TableId;
use crate::stages::{FigureKind, SceneInput, SceneResult, SceneStage, Table1Reads};

/// The Table III stage.
pub struct Table3Stage;

/// At most this many pick-and-place executions per scene.
pub const MAX_PICKS: usize = 4;
/// At most this many plannable proposals of one object are executed.
pub const GRASPS_PER_OBJECT: usize = 2;
/// An object counts as moved when its origin moved at least this far (m).
const MIN_MOVE_M: f32 = 0.02;

/// The proposals of `cloud` in `ordering` (the normal filter: feasible by score, then the
/// rest by angle sum), or why there are none.
fn ordered_proposals(
    input: &SceneInput<'_, '_>,
    cloud: &ObjectCloud,
    target: u16,
    seed: u64,
    ordering: GraspOrdering,
) -> anyhow::Result<Result<Vec<grasp::Grasp>, FailureReason>> {
    match cloud_proposals(input, cloud, target, seed) {
        Ok(p) => Ok(Ok(match ordering {
            GraspOrdering::NormalFilter => filter_order(input, &p)?,
            GraspOrdering::Score => p.grasps,
        })),
        Err(reason) => Ok(Err(reason)),
    }
}

/// Footprint radius of an object type (half the diagonal of its box's xy) (m).
fn footprint_m(input: &SceneInput<'_, '_>, type_name: &str) -> f32 {
    input
        .catalogue
        .get(type_name)
        .map_or(0.05, |t| 0.5 * Vec2::new(t.size_m.x, t.size_m.y).length())
}

/// Free table spots for `target`, nearest to it first (see the module docs).
fn free_spots(input: &SceneInput<'_, '_>, scene: &Scene, target: u16) -> Vec<Vec2> {
    let Some(obj) = scene.object(target) else {
        return Vec::new();
    };
    let here = obj.world_from_object.w_axis.truncate().truncate();
    let r = footprint_m(input, &obj.type_name);
    let t = &scene.table;
    let half = t.size_m * 0.5 - Vec2::splat(r + 0.03);
    let centre = t.top_centre_world.truncate();
    let mut spots = Vec::new();
    let step = 0.02;
    let (nx, ny) = (
        (2.0 * half.x / step).max(0.0) as i32,
        (2.0 * half.y / step).max(0.0) as i32,
    );
    for i in 0..=nx {
        for j in 0..=ny {
            let p = centre - half + Vec2::new(i as f32, j as f32) * step;
            if p.distance(here) < 0.10 {
                continue;
            }
            let clear = scene
                .objects
                .iter()
                .filter(|o| o.instance_id != target)
                .all(|o| {
                    let q = o.world_from_object.w_axis.truncate().truncate();
                    p.distance(q) >= r + footprint_m(input, &o.type_name) + 0.03
                });
            if clear {
                spots.push(p);
            }
        }
    }
    spots.sort_by(|a, b| a.distance(here).total_cmp(&b.distance(here)));
    spots
}

/// What the pick-and-place gave.
struct Moved {
    target: u16,
    type_name: String,
    ee_before: Mat4,
    ee_after: Mat4,
    object_final: Mat4,
    object_points: Vec<Vec3>,
    place_phrase: String,
    /// With a second physics engine (`--physics both`): its name and whether the same
    /// pick-and-place moved the object there too.
    cross_check: Option<(PhysicsBackend, bool)>,
}

/// Finds the target and moves it (module docs, step 1); `Err(reason)` when nothing moved.
fn pick_and_move(
    input: &SceneInput<'_, '_>,
    model: &RobotModel,
    physics: &[PhysicsBackend],
    engine: &QueryEngine<'_>,
    scan_cameras: &[splat::Camera],
) -> anyhow::Result<Result<Moved, String>> {
    let scene = input.scene;
    let graspable = |name: &str| is_graspable(input, name);
    let receptacle = ["plate", "bowl"]
        .into_iter()
        .find(|name| scene.objects.iter().any(|o| o.type_name == *name));
    // Every candidate's cloud in one pass over the cameras (one camera's cache held at a time).
    let candidates = scene
        .objects
        .iter()
        .filter(|o| Some(o.type_name.as_str()) != receptacle && graspable(&o.type_name))
        .map(|o| engine.encode(&o.type_name))
        .collect::<Result<Vec<_>, _>>()?;
    let clouds = FieldClouds::build(engine, scan_cameras, &candidates)?;
    // The place target named by language: the field's box of the receptacle.
    let named_place = match receptacle {
        Some(name) => {
            let q = engine.encode(name)?;
            engine.localise(&q).aabb.map(|b| {
                let c = (b.min_world + b.max_world) * 0.5;
                (
                    PlaceTarget {
                        xy_world: c.truncate(),
                        release_height_m: (b.max_world.z - scene.table.top_z_m()).max(0.0) + 0.01,
                    },
                    format!("on the {name}"),
                )
            })
        }
        None => None,
    };
    let mut reasons = Vec::new();
    let mut picks = 0;
    for obj in &scene.objects {
        if Some(obj.type_name.as_str()) == receptacle || !graspable(&obj.type_name) {
            continue;
        }
        if picks >= MAX_PICKS {
            break;
        }
        let q = engine.encode(&obj.type_name)?;
        let cloud = clouds.cloud(&q)?;
        let seed = derive_seed(
            input.seed,
            "table3-proposals",
            &[u64::from(input.index), u64::from(obj.instance_id)],
        );
        let ordering = GraspOrdering::NormalFilter;
        let ordered = match ordered_proposals(input, &cloud, obj.instance_id, seed, ordering)? {
            Ok(o) => o,
            Err(r) => {
                reasons.push(format!("{}: {r:?}", obj.type_name));
                continue;
            }
        };
        let place = match &named_place {
            Some(p) => Some(p.clone()),
            None => free_spots(input, scene, obj.instance_id).first().map(|xy| {
                (
                    PlaceTarget {
                        xy_world: *xy,
                        release_height_m: 0.01,
                    },
                    format!("at ({:.2}, {:.2}) m on the table", xy.x, xy.y),
                )
            }),
        };
        let Some((place, phrase)) = place else {
            reasons.push(format!("{}: no free spot", obj.type_name));
            continue;
        };
        // The plannable proposals in order, at most GRASPS_PER_OBJECT executed.
        let mut tried = 0;
        let mut done = None;
        for g in &ordered {
            if picks >= MAX_PICKS || tried >= GRASPS_PER_OBJECT {
                break;
            }
            if check_grasp(
                model,
                scene,
                input.catalogue,
                obj.instance_id,
                g,
                &input.config.execution,
            )?
            .is_some()
            {
                continue;
            }
            picks += 1;
            tried += 1;
            let moved = |engine: PhysicsBackend| -> anyhow::Result<_> {
                let outcome = pick_and_place_on(
                    engine,
                    scene,
                    input.catalogue,
                    obj.instance_id,
                    g,
                    &place,
                    &input.config.execution,
                )
                .with_context(|| format!("pick and place ({})", engine.name()))?;
                let moved_m = (outcome.world_from_object_final.w_axis
                    - obj.world_from_object.w_axis)
                    .truncate()
                    .length();
                let ok = outcome.pick.success && moved_m >= MIN_MOVE_M;
                Ok((outcome, moved_m, ok))
            };
            let (outcome, moved_m, ok) = moved(physics[0])?;
            if ok {
                let cross_check = match physics.get(1) {
                    Some(&e) => Some((e, moved(e)?.2)),
                    None => None,
                };
                done = Some((outcome, cross_check));
                break;
            }
            let why = outcome
                .pick
                .failure
                .map_or_else(|| format!("moved {moved_m:.3} m"), |f| format!("{f:?}"));
            reasons.push(format!("{}: {why}", obj.type_name));
        }
        if tried == 0 {
            reasons.push(format!("{}: no plannable proposal", obj.type_name));
        }
        let Some((outcome, cross_check)) = done else {
            continue;
        };
        let mut object_points = engine.localise(&q).points_world;
        if object_points.len() < 4 {
            object_points = cloud.localisation.points_world.clone();
        }
        return Ok(Ok(Moved {
            target: obj.instance_id,
            type_name: obj.type_name.clone(),
            ee_before: outcome.world_from_ee_before,
            ee_after: outcome.world_from_ee_after,
            object_final: outcome.world_from_object_final,
            object_points,
            place_phrase: format!("put the {} {phrase}", obj.type_name),
            cross_check,
        }));
    }
    Ok(Err(if reasons.is_empty() {
        "no graspable object to move".to_owned()
    } else {
        format!("nothing was moved: {}", reasons.join("; "))
    }))
}

/// The new scene's scan views as a grasping method sees them.
struct NewScans<'a> {
    scans: &'a [&'a Frame],
    scan_2d: &'a [ViewOutput2d],
    cameras: &'a [splat::Camera],
    canonical: &'a [Embedding],
}

/// A second grasp's success in the first physics engine, and in the second one when the run
/// has two (`--physics both`).
type SecondGrasp = (bool, Option<bool>);

/// Second grasp of `target` on `scene` by `method` with its field's `engine`: its object
/// cloud on the new scan views, proposals, its ordering, the first plannable executed. `None`
/// when the method builds no object cloud; else the first physics engine's success and, with a
/// second engine, that engine's success with the same executed proposal.
#[allow(clippy::too_many_arguments)]
fn second_grasp(
    input: &SceneInput<'_, '_>,
    model: &RobotModel,
    physics: &[PhysicsBackend],
    method: &dyn Method,
    engine: &QueryEngine<'_>,
    scene: &Scene,
    new: &NewScans<'_>,
    target: u16,
    type_name: &str,
) -> anyhow::Result<Option<SecondGrasp>> {
    let q = encode_query(&input.models.text, type_name)?;
    let clouds = FieldClouds::build(engine, new.cameras, std::slice::from_ref(&q))?;
    let inputs = GraspInputs {
        scans: new.scans,
        scan_2d: new.scan_2d,
        engine: Some(engine),
        clouds: Some(&clouds),
        canonical: new.canonical,
        config: input.grasper,
    };
    let Some(cloud) = method.object_cloud(&inputs, &q)? else {
        return Ok(None);
    };
    let seed = derive_seed(
        input.seed,
        "table3-second-grasp",
        &[u64::from(input.index), u64::from(target)],
    );
    let ordering = method.grasp_ordering(&input.method_context());
    let cross = physics.get(1).copied();
    let Ok(ordered) = ordered_proposals(input, &cloud, target, seed, ordering)? else {
        return Ok(Some((false, cross.map(|_| false))));
    };
    let (executed, outcome) = execute_first_feasible_on(
        physics[0],
        model,
        scene,
        input.catalogue,
        target,
        &ordered,
        &input.config.execution,
    )
    .context("second grasp")?;
    let cross_success = match (cross, executed) {
        (Some(e), Some(k)) => Some(
            execute_grasp_on(
                e,
                model,
                scene,
                input.catalogue,
                target,
                &ordered[k],
                &input.config.execution,
            )
            .with_context(|| format!("second grasp ({})", e.name()))?
            .success,
        ),
        // Nothing planned: the same planning failure in the second engine.
        (Some(_), None) => Some(outcome.success),
        (None, _) => None,
    };
    Ok(Some((outcome.success, cross_success)))
}

/// `[P, 3]` colour in [0, 1] to an RGB image.
fn to_image(rgb: &[f32], width: u32, height: u32) -> image::RgbImage {
    image::RgbImage::from_fn(width, height, |x, y| {
        let p = 3 * (y * width + x) as usize;
        image::Rgb(std::array::from_fn(|k| {
            (rgb[p + k].clamp(0.0, 1.0) * 255.0).round() as u8
        }))
    })
}

impl SceneStage for Table3Stage {
    fn name(&self) -> &'static str {
        "table3"
    }

    fn table(&self) -> Option<TableId> {
        Some(TableId::Table3)
    }

    /// The `ours` field the pick runs on.
    fn table1_reads(
        &self,
        config: &BenchConfig,
        registry: &MethodRegistry,
        grasper: &Table1Config,
    ) -> Table1Reads {
        if config.methods_of(registry, TableId::Table3).is_empty() {
            return Table1Reads::NOTHING;
        }
        Table1Reads::Parts {
            variants: vec![grasper.ours_variant],
            scan_2d: false,
        }
    }

    fn run(&self, input: &SceneInput<'_, '_>, out: &mut SceneResult) -> anyhow::Result<()> {
        let methods: Vec<Arc<dyn Method>> = input
            .methods(TableId::Table3)
            .into_iter()
            .cloned()
            .collect();
        if methods.is_empty() {
            return Ok(());
        }
        let scene = input.scene;
        let config = input.grasper;
        let ctx = input.method_context();
        let backend = input.backend;
        let update_cfg = &input.config.update;
        update_cfg.validate().context("update config")?;
        let bg = config.geometry.background_rgb;
        let progress = input.progress;
        progress.set_length(8);
        progress.set_message(format!("table3 {} pick", scene.name));
        let model = RobotModel::ur5_2f85().context("loading the UR5 + 2F-85 description")?;
        // The physics engines of the grasps (`--physics`), the first driving the new scene.
        let physics = input.config.physics.engines()?;
        let scans = input.scan();
        // The field the pick runs on: Table I's `ours` field, else built as Table I would.
        let built_old: SceneFields<'_>;
        let old_fields: &SceneFields<'_> = match input
            .products
            .table1
            .get()
            .filter(|p| p.fields.features(config.ours_variant).is_some())
        {
            Some(p) => &p.fields,
            None => {
                let capture = Capture {
                    scene,
                    scene_index: u64::from(input.index),
                    scans: scans.clone(),
                    models: input.models,
                };
                let request = Request {
                    variants: vec![config.ours_variant],
                    seed: input.seed,
                    ..Request::default()
                };
                built_old = reconstruct(&capture, &request, config, backend)
                    .context("fields before the move")?;
                &built_old
            }
        };
        let old_ours = old_fields
            .field(config.ours_variant)
            .context("the field before the move")?;
        let old_engine =
            QueryEngine::new(old_ours, &input.models.text, config.query.clone(), backend)?;
        let scan_cameras = cloud_cameras(&scans);
        let moved = match pick_and_move(input, &model, &physics, &old_engine, &scan_cameras)? {
            Ok(m) => m,
            Err(reason) => {
                out.fail("table3", None, reason);
                return Ok(());
            }
        };
        progress.inc(1);

        // The new scene and its capture.
        progress.set_message(format!("table3 {} capture", scene.name));
        let mut new_scene = scene.clone();
        for o in &mut new_scene.objects {
            if o.instance_id == moved.target {
                o.world_from_object = moved.object_final;
            }
        }
        let render = RenderScene::from_scene(&new_scene, input.catalogue)
            .with_context(|| format!("moved scene {}", scene.name))?;
        let capture_seed = derive_seed(input.seed, "table3-capture", &[u64::from(input.index)]);
        // The same rig, every scan and update view re-checked against the moved scene (a
        // view whose arm pose now touches the moved object is searched anew).
        let new_views = crate::capture::scene_views(
            scene,
            &new_scene,
            input.catalogue,
            input.intrinsics,
            input.seed,
            &model,
            &input.config.execution,
        )
        .with_context(|| format!("views of the moved scene {}", scene.name))?;
        let new_frames: Vec<Frame> = {
            use rayon::prelude::*;
            new_views
                .par_iter()
                .map(|v| input.sensor.capture(&render, v, capture_seed))
                .collect::<Result<Vec<_>, _>>()
                .with_context(|| format!("capturing the moved scene {}", scene.name))?
        };
        let role = |r: ViewRole| -> Vec<&Frame> {
            new_frames.iter().filter(|f| f.camera.role == r).collect()
        };
        let new_scans: Vec<&Frame> = role(ViewRole::Scan)
            .into_iter()
            .take(input.config.views as usize)
            .collect();
        let new_updates = role(ViewRole::Update);
        let new_evals = role(ViewRole::Eval);
        progress.inc(1);

        // Full rebuilds of the new scene: one geometry from the new scan views (with the 2D
        // models on them), each full-rebuild row's features on it.
        progress.set_message(format!("table3 {} full rebuild", scene.name));
        let rebuilt: Vec<FeatureVariant> = methods
            .iter()
            .filter(|m| m.update_role() == Some(UpdateRole::FullRebuild))
            .filter_map(|m| m.trains(&ctx))
            .collect();
        let capture = Capture {
            scene: &new_scene,
            scene_index: u64::from(input.index),
            scans: new_scans.clone(),
            models: input.models,
        };
        let request = Request {
            variants: rebuilt,
            scan_2d: Step::Run,
            geometry: Step::Run,
            seed: derive_seed(input.seed, "table3-full", &[u64::from(input.index)]),
            ..Request::default()
        };
        let full = reconstruct(&capture, &request, config, backend)
            .context("fields of the moved scene")?;
        let full_geo = &full
            .geometry()
            .context("geometry of the moved scene")?
            .geometry;
        progress.inc(2);

        // The update.
        progress.set_message(format!("table3 {} update", scene.name));
        let (updated, ustats) = update_field(
            old_ours,
            &moved.object_points,
            moved.ee_before,
            moved.ee_after,
            &new_updates,
            update_cfg,
            &config.geometry,
            backend,
        )
        .context("scene update")?;
        progress.inc(1);

        // Quality and second grasps.
        progress.set_message(format!("table3 {} quality", scene.name));
        let ds = update_cfg.eval_downsample;
        let new_scan_cameras = cloud_cameras(&new_scans);
        let canonical = canonical_embeddings(&input.models.text)?;
        let new = NewScans {
            scans: &new_scans,
            scan_2d: &full.scan_2d,
            cameras: &new_scan_cameras,
            canonical: &canonical,
        };
        // A row's field answers both: the moved object's IoU on the eval views and the second
        // grasp (one query engine per field).
        let iou_and_grasp = |method: &dyn Method,
                             ff: &FeatureField|
         -> anyhow::Result<(Option<f64>, Option<SecondGrasp>)> {
            let e = QueryEngine::new(ff, &input.models.text, config.query.clone(), backend)?;
            let iou = moved_object_iou(&e, &moved.type_name, moved.target, &new_evals, ds)?;
            let grasp = second_grasp(
                input,
                &model,
                &physics,
                method,
                &e,
                &new_scene,
                &new,
                moved.target,
                &moved.type_name,
            )?;
            Ok((iou, grasp))
        };
        let gt_full = ground_truth_agreement(&full_geo.field, &new_evals, ds, bg, backend)?;
        let gt_updated = ground_truth_agreement(&updated.field, &new_evals, ds, bg, backend)?;
        let gt_old = ground_truth_agreement(&old_ours.field, &new_evals, ds, bg, backend)?;
        let ref_old = render_agreement(
            &old_ours.field,
            &full_geo.field,
            &new_evals,
            ds,
            bg,
            backend,
        )?;
        progress.inc(1);
        for method in &methods {
            let record = |viewpoints: usize, time_s: f64, bytes: usize| UpdateRecord {
                scene: scene.name.clone(),
                method: method.id().to_owned(),
                viewpoints: viewpoints as u32,
                time_s,
                peak_memory_bytes: bytes as u64,
                psnr_db: None,
                depth_error_m: None,
                moved_object_iou: None,
                second_grasp_success: None,
                cross_check: None,
            };
            // The record's grasps: the first engine's second grasp, and the cross-check.
            let grasps = |grasp: Option<SecondGrasp>| {
                let cross_check = moved.cross_check.map(|(e, moved)| UpdateCrossCheck {
                    engine: e.name().to_owned(),
                    pick_and_place_moved: moved,
                    second_grasp_success: grasp.and_then(|g| g.1),
                });
                (grasp.map(|g| g.0), cross_check)
            };
            let r = match method.update_role() {
                Some(UpdateRole::FullRebuild) => {
                    let variant = method.trains(&ctx).with_context(|| {
                        format!("full-rebuild method {} trains no field", method.id())
                    })?;
                    let trained = full.features(variant).map(|f| &f.outcome);
                    let (ff, st) = match trained {
                        Some(Ok(t)) => t,
                        Some(Err(reason)) => {
                            anyhow::bail!("{} features of the moved scene: {reason}", method.id())
                        }
                        None => anyhow::bail!("{} field was not rebuilt", method.id()),
                    };
                    let (iou, grasp) = iou_and_grasp(method.as_ref(), ff)?;
                    let (second_grasp_success, cross_check) = grasps(grasp);
                    UpdateRecord {
                        moved_object_iou: iou,
                        second_grasp_success,
                        cross_check,
                        ..record(
                            new_scans.len(),
                            full_geo.stats.seconds + st.seconds,
                            full_geo.stats.peak_memory_bytes.max(st.peak_memory_bytes),
                        )
                    }
                }
                Some(UpdateRole::Update) => {
                    let (psnr, depth) = render_agreement(
                        &updated.field,
                        &full_geo.field,
                        &new_evals,
                        ds,
                        bg,
                        backend,
                    )?;
                    let (iou, grasp) = iou_and_grasp(method.as_ref(), &updated)?;
                    let (second_grasp_success, cross_check) = grasps(grasp);
                    UpdateRecord {
                        psnr_db: Some(psnr),
                        depth_error_m: Some(depth),
                        moved_object_iou: iou,
                        second_grasp_success,
                        cross_check,
                        ..record(new_updates.len(), ustats.seconds, ustats.peak_memory_bytes)
                    }
                }
                None => anyhow::bail!("method {} has no Table III role", method.id()),
            };
            out.update_records.push(r);
        }
        progress.inc(1);

        // Fig. 6: the first eval view showing the moved object.
        let Some(view) = new_evals
            .iter()
            .find(|f| f.instance.contains(&moved.target))
            .or(new_evals.first())
        else {
            return Ok(());
        };
        // At the report's panel size (the view box-averaged to at most 320 px wide), not
        // the training resolution, so that the move is visible.
        let display = crate::figures::draw::Display::of_frame(view);
        let gt = TrainView::new(view, display.factor, f32::INFINITY)?;
        let cam = gt.camera;
        let (w, h) = (cam.width, cam.height);
        let before = render_rgb_depth(&old_ours.field, &cam, bg, backend)?.0;
        let after = render_rgb_depth(&updated.field, &cam, bg, backend)?.0;
        let rebuilt = render_rgb_depth(&full_geo.field, &cam, bg, backend)?.0;
        // |before - after|, the mean over the colour channels, coloured up to its 99th
        // percentile (at least 0.05).
        let diff: Vec<f32> = before
            .chunks_exact(3)
            .zip(after.chunks_exact(3))
            .map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f32>() / 3.0)
            .collect();
        let mut sorted = diff.clone();
        sorted.sort_by(f32::total_cmp);
        let diff_max = crate::figures::fig4::percentile(&sorted, 99)
            .unwrap_or(0.0)
            .max(0.05);
        let diff_rgb: Vec<f32> = diff
            .iter()
            .flat_map(|d| crate::figures::draw::colour_map(d / diff_max))
            .collect();
        use crate::figures::draw::Panel;
        let panels = [
            Panel::new(to_image(&before, w, h), "ours before the update"),
            Panel::new(
                to_image(&after, w, h),
                format!("ours-update ({} views)", ustats.views),
            ),
            Panel::new(to_image(&diff_rgb, w, h), "|before - after|"),
            Panel::colour_bar(h, "0", &format!("{diff_max:.2}"), "RGB diff"),
            Panel::new(
                to_image(&rebuilt, w, h),
                format!("full rebuild ({} views)", new_scans.len()),
            ),
            Panel::new(to_image(&gt.rgb, w, h), "captured RGB"),
        ];
        let strip = crate::figures::draw::strip(&panels)?;
        let caption = format!(
            "\"{}\", eval view {}: before the update (PSNR {:.1} dB, depth error {:.3} m against \
             the ground truth; {:.1} dB against the full rebuild), after the {}-view update \
             ({} Gaussians moved, {:.1} s; {:.1} dB, {:.3} m), their per-pixel colour \
             difference (mean over R, G, B), full {}-view rebuild ({:.1} dB, {:.3} m), and the \
             captured image of the new scene",
            moved.place_phrase,
            view.camera.index,
            gt_old.0,
            gt_old.1,
            ref_old.0,
            ustats.views,
            ustats.moved,
            ustats.seconds,
            gt_updated.0,
            gt_updated.1,
            new_scans.len(),
            gt_full.0,
            gt_full.1,
        );
        let figure = crate::figures::draw::write_figure(
            input,
            "update_before_after.png",
            &caption,
            FigureKind::UpdateBeforeAfter,
            &strip,
        )?;
        out.figures.push(figure);
        Ok(())
    }
}
