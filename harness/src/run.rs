//! `bench run` (and bare `bench`): the per-scene pipeline, resume, shards and merge.
//!
//! For each scene of the run (preset order, `--scenes` subset, `--shard I/N` subset) the
//! pipeline captures every rig view (dataset folder `OUT/scenes/SCENE/`, as `bench scenes`),
//! runs the built-in 2D-model statistics stage, then every registered table stage
//! ([`table_stages`]) of a requested table, and writes
//! `OUT/per_scene/SCENE.json` ([`SceneResult`]) atomically. A failing stage is recorded in
//! the scene's `failures` and the run goes on.
//!
//! Resume: `OUT/config.json` holds the hash of the resolved configuration and stage list; a
//! run into a folder with the same hash skips every scene whose per-scene file exists; a
//! different hash is refused unless `--force`, which deletes the run's files and starts over.
//!
//! Aggregation ([`aggregate`]) always reads the per-scene files and writes `results.json`,
//! `tables.md` and `report.html`; [`merge`] combines shard folders and aggregates.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context as _, bail};
use grasper::method::MethodRegistry;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use perception::stats::{ConfigStats, default_band_px};
use perception::{SceneContext, SimModels2d, ViewInput, Vocabulary};
use scenes::camera::{Intrinsics, ViewRole};
use scenes::catalogue::Catalogue;
use scenes::dataset::{WriteMode, write_scene};
use scenes::frame::Frame;
use scenes::rig::{EVAL_VIEWS, SCAN_VIEWS, UPDATE_VIEWS};
use scenes::scene::Scene;
use scenes::sensor::Sensor;
use serde::{Deserialize, Serialize};
use splat::Backend;

use crate::config::{BenchConfig, Shard};
use crate::registry::TableId;
pub use crate::results::*;
use crate::scene_check::Unfinished;
use crate::scenes_cmd::{
    ScenesOptions, capture_scene, check_unique_names, write_atomic, write_manifest,
};
use crate::stages::{
    SceneInput, SceneProducts, SceneResult, SceneStage, Table1Reads, built_tables,
};

/// Bytes written (and removed) at start to prove the output folder is writable and the
/// disk is not (nearly) full: 16 MiB.
pub const PROBE_BYTES: usize = 16 << 20;

/// What to do with an existing run folder.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutMode {
    /// Continue a run with the same configuration (default); refuse anything else.
    Resume,
    /// Delete the run's files and start over (`--force`).
    StartOver,
}

/// The stages that fill Tables I-III, in run order. THE registration point of stages: a
/// table with no stage here is reported "not built".
pub fn table_stages() -> Vec<Box<dyn SceneStage>> {
    vec![
        Box::new(crate::table1::Table1Stage),
        Box::new(crate::figures::FiguresStage),
        Box::new(crate::table2::Table2Stage),
        Box::new(crate::table3::Table3Stage),
    ]
}

/// Everything a run needs besides the stages.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The resolved configuration (resolved against [`Self::registry`]).
    pub config: BenchConfig,
    /// The methods the run may use (default: [`MethodRegistry::builtin`]).
    pub registry: MethodRegistry,
    /// Output folder.
    pub out: PathBuf,
    /// Subset of scenes (`--shard I/N`), or all.
    pub shard: Option<Shard>,
    /// Resume or start over.
    pub mode: OutMode,
    /// What besides the results is written (report images, field files).
    pub outputs: RunOutputs,
}

/// Whether `bench run --save-fields` writes the trained fields.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FieldFiles {
    /// Nothing but the results (default).
    #[default]
    None,
    /// Each scene's trained fields as 3DGS PLY under `fields/SCENE/` (`--save-fields`).
    Ply,
}

/// The run's optional outputs (none of them changes a result or the configuration hash).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunOutputs {
    /// How `report.html` refers to its images (`--self-contained`: embedded).
    pub report_images: ReportImages,
    /// Whether the trained fields are written (`--save-fields`).
    pub field_files: FieldFiles,
}

/// The git revision of the checkout this binary was built from (embedded at build time by the
/// build script), or "unknown".
pub fn git_revision() -> String {
    option_env!("GGBENCH_GIT_REVISION")
        .unwrap_or("unknown")
        .to_owned()
}

/// A progress bar over scenes with ETA, added to `multi`.
pub fn stage_bar(multi: &MultiProgress, stage: &str, len: u64) -> ProgressBar {
    let bar = multi.add(ProgressBar::new(len));
    if let Ok(style) = ProgressStyle::with_template(
        "{prefix:>14} {bar:30} {pos}/{len} scenes  {elapsed} ETA {eta}  {msg}",
    ) {
        bar.set_style(style);
    }
    bar.set_prefix(stage.to_owned());
    bar
}

/// Reads a JSON file, naming it when it cannot be read or parsed.
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> anyhow::Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is corrupt", path.display()))
}

/// Writes pretty JSON atomically.
pub fn write_json(path: &Path, value: &impl Serialize) -> anyhow::Result<()> {
    write_atomic(
        path,
        (serde_json::to_string_pretty(value)? + "\n").as_bytes(),
    )
}

/// Entries of a run folder that `--force` deletes.
const RUN_ENTRIES: [&str; 8] = [
    CONFIG_FILE,
    RESULTS_FILE,
    TABLES_FILE,
    REPORT_FILE,
    COMPARE_FILE,
    SCENES_DIR,
    PER_SCENE_DIR,
    FIGURES_DIR,
];

/// Creates the output folder, proves it writable with room to spare ([`PROBE_BYTES`]), and
/// decides between a fresh start and a resume. Returns whether it resumes.
fn prepare_out(out: &Path, hash: &str, mode: OutMode) -> anyhow::Result<bool> {
    if out.exists() && !out.is_dir() {
        bail!("output {} exists and is not a folder", out.display());
    }
    crate::capture::refuse_dangling_link(out)?;
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create output folder {}", out.display()))?;
    probe_write(out)?;
    let config_path = out.join(CONFIG_FILE);
    let mut resume = false;
    if mode == OutMode::StartOver {
        remove_entries(out, &RUN_ENTRIES)?;
    } else if config_path.exists() {
        let old: serde_json::Value = read_json(&config_path)?;
        let old_hash = old["config_hash"].as_str().unwrap_or("");
        if old_hash != hash {
            bail!(
                "output folder {} holds a run with another configuration (config_hash {old_hash} vs {hash}); \
                 pass --force to start over",
                out.display()
            );
        }
        resume = true;
    } else if std::fs::read_dir(out)
        .with_context(|| format!("cannot read output folder {}", out.display()))?
        .any(|e| !e.is_ok_and(|e| e.file_name() == crate::lock::LOCK_FILE))
    {
        bail!(
            "output folder {} exists and is not empty and holds no run (pass --force to overwrite)",
            out.display()
        );
    }
    Ok(resume)
}

/// `--force`: removes the named files and folders of `dir` (those that exist).
pub fn remove_entries(dir: &Path, entries: &[&str]) -> anyhow::Result<()> {
    for e in entries {
        let p = dir.join(e);
        if p.is_dir() {
            std::fs::remove_dir_all(&p)
                .with_context(|| format!("--force: cannot remove {}", p.display()))?;
        } else if p.exists() {
            std::fs::remove_file(&p)
                .with_context(|| format!("--force: cannot remove {}", p.display()))?;
        }
    }
    Ok(())
}

fn probe_write(out: &Path) -> anyhow::Result<()> {
    let probe = out.join(".write-probe");
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&probe)?;
        f.write_all(&vec![0u8; PROBE_BYTES])?;
        f.sync_all()
    })();
    let _ = std::fs::remove_file(&probe);
    result.with_context(|| {
        format!(
            "output folder {} is not writable or the disk is (nearly) full: a {} MiB probe write failed",
            out.display(),
            PROBE_BYTES >> 20
        )
    })
}

/// Summary of one `bench run`.
#[derive(Clone, Debug)]
pub struct RunSummary {
    /// Scenes computed by this invocation.
    pub computed: Vec<String>,
    /// Scenes skipped because their per-scene file existed (resume).
    pub skipped: Vec<String>,
    /// The aggregated results.
    pub results: RunResults,
}

/// The `config_hash` a run of `config` with `stages` records (the configuration and the
/// stage names, the 2D-model stage first).
pub fn run_hash(config: &BenchConfig, stages: &[Box<dyn SceneStage>]) -> anyhow::Result<String> {
    config.hash(&stage_names(stages))
}

/// The stage names a run records, the 2D-model stage first.
fn stage_names(stages: &[Box<dyn SceneStage>]) -> Vec<String> {
    std::iter::once(PERCEPTION_STAGE.to_owned())
        .chain(stages.iter().map(|s| s.name().to_owned()))
        .collect()
}

/// Runs the pipeline (see the module docs) with the given table stages.
pub fn run_benchmark(
    opts: &RunOptions,
    stages: &[Box<dyn SceneStage>],
    multi: &MultiProgress,
) -> anyhow::Result<RunSummary> {
    let config = &opts.config;
    let hash = run_hash(config, stages)?;
    // First, so that a backend that cannot open fails before any folder is touched.
    let backend = Backend::select(config.backend)
        .context("rasterizer backend")?
        .with_device_failure(config.device_failure);
    crate::memory::check_run(config, &opts.registry)?;
    crate::capture::refuse_dangling_link(&opts.out)?;
    let _lock = crate::lock::RunLock::acquire(&opts.out)?;
    let resume = prepare_out(&opts.out, &hash, opts.mode)?;

    let grasper = config.grasper_config();
    let catalogue = Catalogue::standard();
    let sensor = Sensor::new(config.effective_sensor()).context("invalid sensor config")?;
    let intrinsics =
        Intrinsics::d455_640x480().scaled_to(config.resolution.width, config.resolution.height);
    let all = crate::presets::scenes(&config.preset, config.seed, config.clutter, &catalogue)?;
    check_unique_names(&all, &config.preset)?;
    for s in &config.scenes {
        if !all.iter().any(|x| &x.name == s) {
            bail!(
                "unknown scene {s:?} in preset {}; valid scenes: {}",
                config.preset,
                all.iter()
                    .map(|x| x.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
    }
    let selected: Vec<&Scene> = all
        .iter()
        .filter(|s| config.scenes.is_empty() || config.scenes.contains(&s.name))
        .collect();
    let scene_order: Vec<String> = selected.iter().map(|s| s.name.clone()).collect();
    let mine: Vec<(u32, &Scene)> = all
        .iter()
        .enumerate()
        .filter(|(_, s)| scene_order.contains(&s.name))
        .enumerate()
        .filter(|(p, _)| opts.shard.is_none_or(|sh| sh.contains(*p)))
        .map(|(_, (i, s))| (i as u32, s))
        .collect();

    let vocabulary = Vocabulary::from_catalogue(&catalogue);
    let models = SimModels2d::new(
        vocabulary.clone(),
        &config.effective_models_2d(),
        config.seed,
    )
    .context("invalid 2D-model config")?;
    let band_px = default_band_px(config.resolution.width, config.resolution.height);
    let run_config = RunConfig {
        config: config.clone(),
        report_images: opts.outputs.report_images,
        stages: stage_names(stages),
        tables_built: built_tables(stages),
        config_hash: hash,
        scene_order,
        shard: opts.shard,
        boundary_band_px: band_px,
        threads: rayon::current_num_threads(),
        git_revision: git_revision(),
        machine: Machine::this(),
        backend: backend.name().to_owned(),
        backend_device: backend.device_name(),
        method_rows: TableId::ALL
            .into_iter()
            .map(|t| {
                let ids = opts.registry.row_ids(t);
                (t, ids.into_iter().map(str::to_owned).collect())
            })
            .collect(),
        method_descriptions: opts
            .registry
            .ids()
            .into_iter()
            .filter_map(|id| {
                let m = opts.registry.check(id).ok()?;
                Some((id.to_owned(), m.description().to_owned()))
            })
            .collect(),
    };
    write_json(&opts.out.join(CONFIG_FILE), &run_config)?;
    let per_scene_dir = opts.out.join(PER_SCENE_DIR);
    let scenes_dir = opts.out.join(SCENES_DIR);
    for d in [&per_scene_dir, &scenes_dir] {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }

    let active: Vec<&dyn SceneStage> = stages
        .iter()
        .map(|s| s.as_ref())
        .filter(|s| s.table().is_none_or(|t| config.tables.contains(&t)))
        .collect();
    let n = mine.len() as u64;
    let scenes_bar = multi.add(ProgressBar::new(n));
    if let Ok(style) =
        ProgressStyle::with_template("{prefix:>14} {bar:30} {pos}/{len} scenes  {elapsed}  {msg}")
    {
        scenes_bar.set_style(style);
    }
    scenes_bar.set_prefix("scenes");
    scenes_bar.enable_steady_tick(std::time::Duration::from_millis(500));
    let capture_bar = stage_bar(multi, "capture", n);
    let perception_bar = stage_bar(multi, PERCEPTION_STAGE, n);
    let bars: Vec<ProgressBar> = active
        .iter()
        .map(|s| stage_bar(multi, s.name(), n))
        .collect();
    let detail = multi.add(ProgressBar::new(0));
    if let Ok(style) =
        ProgressStyle::with_template("{prefix:>14} {bar:30} {pos}/{len} {spinner} {elapsed}  {msg}")
    {
        detail.set_style(style);
    }
    detail.set_prefix("step");
    detail.enable_steady_tick(std::time::Duration::from_millis(250));
    // The training in progress: its label, iteration and last window's loss, from the
    // convergence monitors (`splat::progress`).
    let training = multi.add(ProgressBar::new_spinner());
    if let Ok(style) = ProgressStyle::with_template("{prefix:>14} {spinner} {msg}") {
        training.set_style(style);
    }
    training.set_prefix("training");
    training.enable_steady_tick(std::time::Duration::from_millis(250));
    let sink_bar = training.clone();
    splat::progress::set_sink(Some(Box::new(move |t| {
        sink_bar.set_message(format!(
            "{}: iteration {} (at most {}), loss {:.4} over the last window",
            t.label, t.iteration, t.max_iterations, t.window_loss
        ));
    })));
    let mut eta = Eta::new(
        mine.len(),
        std::iter::once("capture")
            .chain(std::iter::once(PERCEPTION_STAGE))
            .chain(active.iter().map(|s| s.name()))
            .map(str::to_owned)
            .collect(),
    );

    if resume {
        // A resumed scene's file must be valid before any work: refused naming file and field.
        for (_, scene) in &mine {
            let file = per_scene_dir.join(format!("{}.json", scene.name));
            if file.exists() {
                crate::scene_check::read_checked(&file, &scene.name)?;
            }
        }
    }
    let arm = crate::capture::Arm::ur5(&config.execution)?;
    let (mut computed, mut skipped) = (Vec::new(), Vec::new());
    let mut unfinished = Vec::new();
    // A scene not run here (resumed, or left for a rerun) moves every bar on.
    let skip_bars = || {
        for b in [&scenes_bar, &capture_bar, &perception_bar]
            .into_iter()
            .chain(&bars)
        {
            b.inc(1);
        }
    };
    for (index, scene) in &mine {
        let file = per_scene_dir.join(format!("{}.json", scene.name));
        if resume && file.exists() {
            skipped.push(scene.name.clone());
            skip_bars();
            continue;
        }
        // Under `device_failure = fail`, a scene after the device was lost is not run but left
        // unfinished, so that a rerun on a working device computes it (the scene where the
        // device failed keeps its failures and the note).
        if backend.device_failure_policy() == splat::DeviceFailure::Fail
            && let Some(reason) = backend.device_failure()
        {
            unfinished.push(Unfinished {
                scene: scene.name.clone(),
                stage: "start".into(),
                reason: format!(
                    "not run: the rasterizer device {} is out of use ({reason})",
                    backend.device_name()
                ),
            });
            skip_bars();
            continue;
        }
        scenes_bar.set_message(format!("{}  {}", scene.name, eta.message()));
        let ctx = SceneCtx {
            index: *index,
            scene,
            catalogue: &catalogue,
            sensor: &sensor,
            intrinsics,
            models: &models,
            vocabulary: &vocabulary,
            config,
            grasper: &grasper,
            registry: &opts.registry,
            backend: &backend,
            band_px,
            out: &opts.out,
            arm: &arm,
            field_files: opts.outputs.field_files,
        };
        let stage_done = |eta: &mut Eta, stage: &str, secs: f64| {
            eta.stage_done(stage, secs);
            scenes_bar.set_message(format!("{}  {}", scene.name, eta.message()));
        };
        match run_scene(
            &ctx,
            &active,
            &capture_bar,
            &perception_bar,
            &bars,
            &detail,
            &mut |stage, secs| stage_done(&mut eta, stage, secs),
        ) {
            Ok(result) => {
                write_json(&file, &result)?;
                computed.push(scene.name.clone());
                eta.scene_done();
            }
            // Not recorded as done: a resume retries the scene.
            Err(u) => unfinished.push(u),
        }
        scenes_bar.inc(1);
    }
    if let Some((renders, backwards)) = backend.cpu_fallbacks()
        && renders + backwards > 0
    {
        let message = format!(
            "bench: on {} (a software adapter), {renders} renders and {backwards} backwards ran \
             on the CPU rasterizer instead: their loop count passed the adapter's bound (README, \
             The GPU backend)",
            backend.device_name()
        );
        // A hidden bar (stderr not a terminal) prints nothing of its own.
        if multi.is_hidden() {
            eprintln!("{message}");
        } else {
            multi.println(message).ok();
        }
    }
    if let Some(reason) = backend.device_failure() {
        let (renders, backwards) = backend.device_failovers().unwrap_or_default();
        let message = match backend.device_failure_policy() {
            splat::DeviceFailure::Fail => format!(
                "bench: the rasterizer device {} failed: {reason}; on that scene the fields and \
                 stages that needed it failed (its failures say why), later scenes are left \
                 unfinished for a rerun (--device-failure cpu redoes such calls on the CPU \
                 instead)",
                backend.device_name()
            ),
            splat::DeviceFailure::Cpu => format!(
                "bench: the rasterizer device {} failed: {reason}; {renders} renders and \
                 {backwards} backwards were redone on the CPU rasterizer (device_failure = cpu)",
                backend.device_name()
            ),
        };
        if multi.is_hidden() {
            eprintln!("{message}");
        } else {
            multi.println(message).ok();
        }
    }
    if !unfinished.is_empty() {
        for b in [&scenes_bar, &capture_bar, &perception_bar]
            .into_iter()
            .chain(&bars)
        {
            b.abandon();
        }
        detail.finish_and_clear();
        training.finish_and_clear();
        splat::progress::set_sink(None);
        bail!(
            "{} of {} scenes not finished for an I/O or environment reason, not recorded as done: \
             {}; fix the cause and rerun the same command to retry them",
            unfinished.len(),
            mine.len(),
            unfinished
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join("; ")
        );
    }
    write_manifest(
        &mine.iter().map(|(_, s)| (*s).clone()).collect::<Vec<_>>(),
        &ScenesOptions {
            preset: config.preset.clone(),
            out: scenes_dir,
            seed: config.seed,
            resolution: config.resolution,
            sensor: config.effective_sensor(),
            mode: WriteMode::Replace,
        },
    )?;
    for b in [&scenes_bar, &capture_bar, &perception_bar]
        .into_iter()
        .chain(&bars)
    {
        b.finish();
    }
    detail.finish_and_clear();
    training.finish_and_clear();
    splat::progress::set_sink(None);
    let results = aggregate(&opts.out)?;
    Ok(RunSummary {
        computed,
        skipped,
        results,
    })
}

struct SceneCtx<'a> {
    index: u32,
    scene: &'a Scene,
    catalogue: &'a Catalogue,
    sensor: &'a Sensor,
    intrinsics: Intrinsics,
    models: &'a SimModels2d,
    vocabulary: &'a Vocabulary,
    config: &'a BenchConfig,
    grasper: &'a grasper::eval::Table1Config,
    registry: &'a MethodRegistry,
    backend: &'a Backend,
    band_px: u32,
    out: &'a Path,
    arm: &'a crate::capture::Arm,
    field_files: FieldFiles,
}

/// Writes the scene's geometry and feature fields as PLY under `fields/SCENE/` (each through
/// a temporary file and a rename); a field that cannot be written is a failure of stage
/// `fields` with the reason, and the others are still written.
fn save_fields(
    ctx: &SceneCtx<'_>,
    fields: &grasper::pipeline::SceneFields<'_>,
    out: &mut SceneResult,
) {
    let dir = ctx.out.join("fields").join(&ctx.scene.name);
    if let Err(e) = std::fs::create_dir_all(&dir) {
        out.fail(
            "fields",
            None,
            format!("cannot create {}: {e}", dir.display()),
        );
        return;
    }
    let mut list: Vec<(String, &splat::GaussianField)> = Vec::new();
    if let Some(Ok(g)) = &fields.geometry {
        list.push(("geometry".to_owned(), &g.geometry.field));
    }
    for f in &fields.features {
        if let Ok((ff, _)) = &f.outcome {
            list.push((f.variant.id().to_owned(), &ff.field));
        }
    }
    for (name, field) in list {
        let rel = format!("fields/{}/{name}.ply", ctx.scene.name);
        let written = splat::ply::to_bytes(field)
            .map_err(anyhow::Error::from)
            .and_then(|bytes| write_atomic(&ctx.out.join(&rel), &bytes));
        match written {
            Ok(()) => out.fields.push(SavedField {
                scene: ctx.scene.name.clone(),
                field: name,
                path: rel,
                gaussians: field.len() as u64,
                latent_dim: if field.latents.is_empty() {
                    0
                } else {
                    field.latent_dim as u64
                },
            }),
            Err(e) => out.fail("fields", Some(&name), format!("{e:#}")),
        }
    }
}

/// Captures every view and writes the scene's dataset folder; `Err(Ok(e))`: rendering failed
/// (recorded as the scene's `capture` failure), `Err(Err(e))`: writing failed (the
/// environment's: the scene is not finished).
fn capture(
    ctx: &SceneCtx<'_>,
    detail: &ProgressBar,
) -> Result<Vec<Frame>, Result<anyhow::Error, anyhow::Error>> {
    detail.reset();
    detail.set_length((SCAN_VIEWS + UPDATE_VIEWS + EVAL_VIEWS) as u64);
    detail.set_message(format!("capture {}", ctx.scene.name));
    let frames = capture_scene(
        ctx.scene,
        ctx.catalogue,
        ctx.sensor,
        ctx.intrinsics,
        ctx.config.seed,
        ctx.arm,
        detail,
    )
    .map_err(Ok)?;
    write_scene(
        &ctx.out.join(SCENES_DIR).join(&ctx.scene.name),
        ctx.scene,
        &frames,
        WriteMode::Replace,
    )
    .map_err(|e| Err(e.into()))?;
    Ok(frames)
}

fn perception_stage(
    ctx: &SceneCtx<'_>,
    frames: &[Frame],
    out: &mut SceneResult,
) -> anyhow::Result<()> {
    let t = Instant::now();
    let context = SceneContext::from_scene(u64::from(ctx.index), ctx.scene, ctx.vocabulary)?;
    let views = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Scan)
        .take(ctx.config.views as usize)
        .map(|f| ViewInput::new(f, &context))
        .collect::<Result<Vec<_>, _>>()?;
    let stats = ConfigStats::of_scene(&views, ctx.models, ctx.band_px)?;
    out.perception = Some(PerceptionRow::new(
        ctx.scene.name.clone(),
        views.len() as u32,
        &stats,
        t.elapsed().as_secs_f64(),
    ));
    out.perception_stats = Some(stats);
    Ok(())
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// Runs one stage into a fresh result; merges it on success, records the failure otherwise.
/// A failure for an environment reason ([`crate::scene_check::is_environment_failure`]) is
/// not recorded but returned: the scene is then not finished.
fn guarded(
    result: &mut SceneResult,
    name: &str,
    f: impl FnOnce(&SceneResult, &mut SceneResult) -> anyhow::Result<()>,
) -> Result<(), Unfinished> {
    let t = Instant::now();
    let mut fresh = SceneResult::new(&result.scene, result.index);
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f(result, &mut fresh)));
    result
        .stage_seconds
        .insert(name.to_owned(), t.elapsed().as_secs_f64());
    match outcome {
        Ok(Ok(())) if fresh.non_finite().is_some() => {
            let what = fresh.non_finite().unwrap_or_default();
            result.fail(name, None, format!("non-finite value: {what}"));
        }
        Ok(Ok(())) => {
            result.absorb(fresh);
            result.stages_completed.push(name.to_owned());
        }
        Ok(Err(e)) if crate::scene_check::is_environment_failure(&e) => {
            return Err(Unfinished {
                scene: result.scene.clone(),
                stage: name.to_owned(),
                reason: format!("{e:#}").replace('\n', " "),
            });
        }
        Ok(Err(e)) => result.fail(name, None, format!("{e:#}")),
        Err(p) => result.fail(name, None, format!("panic: {}", panic_message(p.as_ref()))),
    }
    Ok(())
}

fn run_scene(
    ctx: &SceneCtx<'_>,
    stages: &[&dyn SceneStage],
    capture_bar: &ProgressBar,
    perception_bar: &ProgressBar,
    bars: &[ProgressBar],
    detail: &ProgressBar,
    stage_done: &mut dyn FnMut(&str, f64),
) -> Result<SceneResult, Unfinished> {
    let started = Instant::now();
    let mut result = SceneResult::new(&ctx.scene.name, ctx.index);
    let t = Instant::now();
    let frames = capture(ctx, detail);
    result
        .stage_seconds
        .insert("capture".into(), t.elapsed().as_secs_f64());
    stage_done("capture", t.elapsed().as_secs_f64());
    capture_bar.inc(1);
    let frames = match frames {
        Ok(f) => f,
        Err(Err(e)) => {
            return Err(Unfinished {
                scene: ctx.scene.name.clone(),
                stage: "capture".into(),
                reason: format!("{e:#}").replace('\n', " "),
            });
        }
        Err(Ok(e)) => {
            result.fail("capture", None, format!("{e:#}"));
            perception_bar.inc(1);
            bars.iter().for_each(|b| b.inc(1));
            result.seconds = started.elapsed().as_secs_f64();
            return Ok(result);
        }
    };
    let t = Instant::now();
    guarded(&mut result, PERCEPTION_STAGE, |_, out| {
        perception_stage(ctx, &frames, out)
    })?;
    stage_done(PERCEPTION_STAGE, t.elapsed().as_secs_f64());
    perception_bar.inc(1);
    let figures_dir = ctx.out.join(FIGURES_DIR).join(&ctx.scene.name);
    let mut products = SceneProducts::default();
    let mut fields_saved = false;
    let mut device_failed = ctx.backend.device_failure().is_some();
    for (i, (stage, bar)) in stages.iter().zip(bars).enumerate() {
        let t = Instant::now();
        bar.set_message(ctx.scene.name.clone());
        detail.reset();
        detail.set_message(format!("{} {}", stage.name(), ctx.scene.name));
        guarded(&mut result, stage.name(), |earlier, out| {
            std::fs::create_dir_all(&figures_dir)
                .with_context(|| format!("cannot create {}", figures_dir.display()))?;
            let input = SceneInput {
                index: ctx.index,
                scene: ctx.scene,
                frames: &frames,
                catalogue: ctx.catalogue,
                sensor: ctx.sensor,
                intrinsics: ctx.intrinsics,
                models: ctx.models,
                vocabulary: ctx.vocabulary,
                config: ctx.config,
                seed: ctx.config.seed,
                grasper: ctx.grasper,
                registry: ctx.registry,
                backend: ctx.backend,
                out_dir: ctx.out,
                figures_dir: &figures_dir,
                progress: detail,
                products: &products,
                earlier,
            };
            stage.run(&input, out)
        })?;
        note_device_failure(ctx.backend, stage.name(), &mut device_failed, &mut result);
        stage_done(stage.name(), t.elapsed().as_secs_f64());
        bar.inc(1);
        // `--save-fields`: every field, as soon as Table I built them (before they are freed).
        if ctx.field_files == FieldFiles::Ply
            && !fields_saved
            && let Some(table1) = products.table1.get()
        {
            save_fields(ctx, &table1.fields, &mut result);
            fields_saved = true;
        }
        // Keep only what the stages still to run read of Table I's products.
        let reads = stages[i + 1..]
            .iter()
            .map(|s| s.table1_reads(ctx.config, ctx.registry, ctx.grasper))
            .fold(Table1Reads::NOTHING, Table1Reads::union);
        if reads.is_nothing() {
            drop(products.table1.take());
        } else if let Some(table1) = products.table1.get_mut() {
            table1.retain(&reads);
        }
    }
    result.seconds = started.elapsed().as_secs_f64();
    Ok(result)
}

/// Records on `result` that the backend's device failed during `stage` (the first stage after
/// which [`Backend::device_failure`] is set; `failed` tracks that), with what the run did.
fn note_device_failure(
    backend: &Backend,
    stage: &str,
    failed: &mut bool,
    result: &mut SceneResult,
) {
    if *failed {
        return;
    }
    let Some(reason) = backend.device_failure() else {
        return;
    };
    *failed = true;
    let then = match backend.device_failure_policy() {
        splat::DeviceFailure::Fail => {
            "the call that hit it failed (see failures); every later call of the run fails at once"
        }
        splat::DeviceFailure::Cpu => {
            "device_failure = cpu: the call was redone on the CPU rasterizer (a training from its \
             start) and the rest of the run renders there"
        }
    };
    result.backend_notes.push(BackendNote {
        scene: result.scene.clone(),
        stage: stage.to_owned(),
        note: format!("{} failed: {reason}; {then}", backend.device_name()),
    });
}

/// The run's remaining time, from the stage times this invocation measured: for the scene in
/// progress, the mean time of each stage it has not finished, then the mean scene time for
/// every scene after it (a resumed scene costs nothing). Unknown until a scene is done.
struct Eta {
    scenes_left: usize,
    stages: Vec<String>,
    stage_secs: BTreeMap<String, (f64, u32)>,
    done_in_scene: usize,
    scene_started: Instant,
    scene_secs: Vec<f64>,
}

impl Eta {
    fn new(scenes: usize, stages: Vec<String>) -> Self {
        Self {
            scenes_left: scenes,
            stages,
            stage_secs: BTreeMap::new(),
            done_in_scene: 0,
            scene_started: Instant::now(),
            scene_secs: Vec::new(),
        }
    }

    fn stage_done(&mut self, stage: &str, secs: f64) {
        let e = self.stage_secs.entry(stage.to_owned()).or_default();
        e.0 += secs;
        e.1 += 1;
        self.done_in_scene = self
            .stages
            .iter()
            .position(|s| s == stage)
            .map_or(self.done_in_scene, |i| i + 1);
    }

    fn scene_done(&mut self) {
        self.scene_secs
            .push(self.scene_started.elapsed().as_secs_f64());
        self.scenes_left = self.scenes_left.saturating_sub(1);
        self.done_in_scene = 0;
        self.scene_started = Instant::now();
    }

    /// Seconds left, when a scene has been measured.
    fn remaining_secs(&self) -> Option<f64> {
        if self.scene_secs.is_empty() {
            return None;
        }
        let mean = |s: &str| {
            self.stage_secs
                .get(s)
                .map_or(0.0, |(t, n)| t / f64::from(*n))
        };
        let this_scene: f64 = self.stages[self.done_in_scene.min(self.stages.len())..]
            .iter()
            .map(|s| mean(s))
            .sum();
        let scene_mean = self.scene_secs.iter().sum::<f64>() / self.scene_secs.len() as f64;
        Some(this_scene + scene_mean * self.scenes_left.saturating_sub(1) as f64)
    }

    fn message(&self) -> String {
        match self.remaining_secs() {
            Some(s) => {
                let s = s.round() as u64;
                format!(
                    "ETA {} min {:02} s (from measured stage times)",
                    s / 60,
                    s % 60
                )
            }
            None => "ETA known after the first scene".to_owned(),
        }
    }
}

/// Reads the per-scene files of a run folder (in `scene_order`, those present).
pub fn read_scene_results(out: &Path, config: &RunConfig) -> anyhow::Result<Vec<SceneResult>> {
    let mut v = Vec::new();
    for s in &config.scene_order {
        let p = out.join(PER_SCENE_DIR).join(format!("{s}.json"));
        if p.exists() {
            v.push(crate::scene_check::read_checked(&p, s)?);
        }
    }
    Ok(v)
}

/// Aggregates the per-scene files of a run folder into `results.json`, `tables.md` and
/// `report.html` (written atomically) and returns the results.
pub fn aggregate(out: &Path) -> anyhow::Result<RunResults> {
    let config: RunConfig = read_json(&out.join(CONFIG_FILE))?;
    let scenes = read_scene_results(out, &config)?;
    let c = &config.config;
    let mut detail = Detail::default();
    let mut failures = Vec::new();
    let mut figures = Vec::new();
    let mut figure_notes = Vec::new();
    let mut backend_notes = Vec::new();
    let mut saved_fields = Vec::new();
    let mut timings = Timings::default();
    let mut per_scene = Vec::new();
    let mut pooled = ConfigStats::default();
    let mut pooled_views = 0;
    let mut pooled_seconds = 0.0;
    for r in &scenes {
        detail.query_records.extend(r.query_records.iter().cloned());
        detail.method_costs.extend(r.method_costs.iter().cloned());
        detail.trial_records.extend(r.trial_records.iter().cloned());
        detail
            .update_records
            .extend(r.update_records.iter().cloned());
        failures.extend(r.failures.iter().cloned());
        figures.extend(r.figures.iter().cloned());
        figure_notes.extend(r.figure_notes.iter().cloned());
        backend_notes.extend(r.backend_notes.iter().cloned());
        saved_fields.extend(r.fields.iter().cloned());
        timings.total_seconds += r.seconds;
        timings.per_scene.insert(r.scene.clone(), r.seconds);
        for (k, v) in &r.stage_seconds {
            *timings.per_stage.entry(k.clone()).or_default() += v;
        }
        if let (Some(row), Some(stats)) = (&r.perception, &r.perception_stats) {
            per_scene.push(row.clone());
            pooled.merge(stats);
            pooled_views += row.views;
            pooled_seconds += row.seconds;
        }
    }
    // Row order: the registry's rows of each table as config.json recorded them (the
    // built-in registry's for folders written before they were recorded), requested ones only.
    let builtin = MethodRegistry::builtin();
    let order = |t: TableId| -> Vec<String> {
        if !c.tables.contains(&t) {
            return Vec::new();
        }
        let rows: Vec<String> = config
            .method_rows
            .get(&t)
            .cloned()
            .unwrap_or_else(|| builtin.row_ids(t).into_iter().map(str::to_owned).collect());
        rows.into_iter()
            .filter(|m| c.methods.iter().any(|x| x == m))
            .collect()
    };
    let b = &c.bootstrap;
    let built = &config.tables_built;
    let results = RunResults {
        schema: RESULTS_SCHEMA.into(),
        config_hash: config.config_hash.clone(),
        preset: c.preset.clone(),
        seed: c.seed,
        scenes: scenes.iter().map(|s| s.scene.clone()).collect(),
        stages_built: config.stages.clone(),
        stages_not_built: c
            .tables
            .iter()
            .filter(|t| !built.contains(t))
            .map(|t| t.key().to_owned())
            .collect(),
        table1: metrics::tables::table1(
            &detail.query_records,
            &detail.method_costs,
            &order(TableId::Table1),
            b,
        )?,
        table2: metrics::tables::table2(&detail.trial_records, &order(TableId::Table2), b)?,
        table3: metrics::tables::table3(&detail.update_records, &order(TableId::Table3))?,
        physics_agreement: metrics::physics_agreement(
            &detail.trial_records,
            &order(TableId::Table2),
            b,
        )?,
        perception: PerceptionResults {
            overall: (!per_scene.is_empty()).then(|| {
                PerceptionRow::new("overall".into(), pooled_views, &pooled, pooled_seconds)
            }),
            per_scene,
        },
        failures,
        figures,
        figure_notes,
        backend_notes,
        fields: saved_fields,
        detail,
        timings,
    };
    write_json(&out.join(RESULTS_FILE), &results)?;
    write_atomic(
        &out.join(TABLES_FILE),
        crate::report::tables_markdown(&config, &results).as_bytes(),
    )?;
    write_atomic(
        &out.join(REPORT_FILE),
        crate::report::report_html(&config, &results, out).as_bytes(),
    )?;
    Ok(results)
}

/// Rewrites `OUT/report.html` of an aggregated run with a section comparing it with a
/// baseline (`(baseline path, HTML section)`), atomically.
pub fn rewrite_report(
    out: &Path,
    results: &RunResults,
    comparison: (&str, &str),
) -> anyhow::Result<()> {
    let config: RunConfig = read_json(&out.join(CONFIG_FILE))?;
    write_atomic(
        &out.join(REPORT_FILE),
        crate::report::report_html_with(&config, results, out, Some(comparison)).as_bytes(),
    )
}

fn copy_dir(from: &Path, to: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(to).with_context(|| format!("cannot create {}", to.display()))?;
    for e in std::fs::read_dir(from).with_context(|| format!("cannot read {}", from.display()))? {
        let e = e?;
        let target = to.join(e.file_name());
        if e.file_type()?.is_dir() {
            copy_dir(&e.path(), &target)?;
        } else {
            std::fs::copy(e.path(), &target).with_context(|| {
                format!("cannot copy {} to {}", e.path().display(), target.display())
            })?;
        }
    }
    Ok(())
}

/// `bench merge OUT SHARD...`: checks the shard folders hold the same configuration, copies
/// their per-scene files, figures and scene datasets into `out` and aggregates. Every scene
/// of the run must be present in exactly one shard.
pub fn merge(out: &Path, shards: &[PathBuf]) -> anyhow::Result<RunResults> {
    if shards.is_empty() {
        bail!("bench merge needs at least one shard folder");
    }
    let configs: Vec<RunConfig> = shards
        .iter()
        .map(|s| read_json(&s.join(CONFIG_FILE)))
        .collect::<anyhow::Result<_>>()?;
    let first = &configs[0];
    for (c, dir) in configs.iter().zip(shards).skip(1) {
        if c.config_hash != first.config_hash || c.scene_order != first.scene_order {
            bail!(
                "shard {} has another configuration (config_hash {} vs {} of {})",
                dir.display(),
                c.config_hash,
                first.config_hash,
                shards[0].display()
            );
        }
    }
    let mut source: BTreeMap<&str, &Path> = BTreeMap::new();
    for (c, dir) in configs.iter().zip(shards) {
        for s in &c.scene_order {
            if dir.join(PER_SCENE_DIR).join(format!("{s}.json")).exists()
                && let Some(prev) = source.insert(s, dir)
            {
                bail!(
                    "scene {s} is in two shards: {} and {}",
                    prev.display(),
                    dir.display()
                );
            }
        }
    }
    let missing: Vec<&str> = first
        .scene_order
        .iter()
        .map(String::as_str)
        .filter(|s| !source.contains_key(s))
        .collect();
    if !missing.is_empty() {
        bail!("the shards lack scenes: {}", missing.join(", "));
    }
    // Every shard file is read and checked before anything is written (errors name the
    // shard's file), then OUT is built in a hidden sibling folder and renamed into place, so
    // a failed merge leaves OUT as it was.
    for s in &first.scene_order {
        let dir = source[s.as_str()];
        crate::scene_check::read_checked(&dir.join(PER_SCENE_DIR).join(format!("{s}.json")), s)?;
    }
    let mut manifest: Option<serde_json::Value> = None;
    for s in &first.scene_order {
        let m = source[s.as_str()]
            .join(SCENES_DIR)
            .join(crate::scenes_cmd::MANIFEST_FILE);
        if manifest.is_none() && m.exists() {
            manifest = Some(read_json(&m)?);
        }
    }
    crate::capture::refuse_dangling_link(out)?;
    if out.exists() {
        if !out.is_dir() {
            bail!("merge output {} exists and is not a folder", out.display());
        }
        if out.join(CONFIG_FILE).exists() {
            bail!("merge output {} already holds a run", out.display());
        }
        if std::fs::read_dir(out)
            .with_context(|| format!("cannot read merge output {}", out.display()))?
            .next()
            .is_some()
        {
            bail!("merge output {} exists and is not empty", out.display());
        }
    }
    let name = out
        .file_name()
        .with_context(|| format!("merge output {} has no folder name", out.display()))?;
    let tmp = out.with_file_name(format!(
        ".{}.merge-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    if let Some(parent) = tmp.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)
            .with_context(|| format!("cannot remove {}", tmp.display()))?;
    }
    let built = merge_into(&tmp, first, &source, manifest).and_then(|results| {
        if out.exists() {
            std::fs::remove_dir(out)
                .with_context(|| format!("cannot replace {}", out.display()))?;
        }
        std::fs::rename(&tmp, out)
            .with_context(|| format!("cannot rename {} to {}", tmp.display(), out.display()))?;
        Ok(results)
    });
    if built.is_err() {
        std::fs::remove_dir_all(&tmp).ok();
    }
    built
}

/// Writes the merged run into the fresh folder `out` (see [`merge`]) and aggregates it.
fn merge_into(
    out: &Path,
    first: &RunConfig,
    source: &BTreeMap<&str, &Path>,
    manifest: Option<serde_json::Value>,
) -> anyhow::Result<RunResults> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    probe_write(out)?;
    for d in [PER_SCENE_DIR, SCENES_DIR] {
        std::fs::create_dir_all(out.join(d))?;
    }
    let mut manifest_scenes = Vec::new();
    for s in &first.scene_order {
        let dir = source[s.as_str()];
        let name = format!("{s}.json");
        std::fs::copy(
            dir.join(PER_SCENE_DIR).join(&name),
            out.join(PER_SCENE_DIR).join(&name),
        )
        .with_context(|| format!("cannot copy scene {s} from {}", dir.display()))?;
        for sub in [FIGURES_DIR, SCENES_DIR] {
            let from = dir.join(sub).join(s);
            if from.is_dir() {
                copy_dir(&from, &out.join(sub).join(s))?;
            }
        }
        manifest_scenes.push(serde_json::Value::from(s.as_str()));
    }
    if let Some(mut m) = manifest {
        m["scenes"] = serde_json::Value::Array(manifest_scenes);
        write_json(
            &out.join(SCENES_DIR).join(crate::scenes_cmd::MANIFEST_FILE),
            &m,
        )?;
    }
    let merged = RunConfig {
        shard: None,
        ..first.clone()
    };
    write_json(&out.join(CONFIG_FILE), &merged)?;
    aggregate(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_eta_sums_the_unfinished_stages_and_the_scenes_after_this_one() {
        let stages = ["capture", "table1", "table2"].map(str::to_owned).to_vec();
        let mut eta = Eta::new(3, stages);
        assert_eq!(eta.remaining_secs(), None, "nothing measured yet");
        assert_eq!(eta.message(), "ETA known after the first scene");
        eta.stage_done("capture", 1.0);
        eta.stage_done("table1", 10.0);
        eta.stage_done("table2", 5.0);
        eta.scene_done();
        let scene = eta.scene_secs[0];
        // Scene 2 of 3 just began: all three stages of it, then one more scene.
        let left = eta.remaining_secs().unwrap();
        assert!((left - (16.0 + scene)).abs() < 1e-9, "{left}");
        // Capture and Table I of scene 2 done (at other times): Table II's mean is left.
        eta.stage_done("capture", 3.0);
        eta.stage_done("table1", 20.0);
        let left = eta.remaining_secs().unwrap();
        assert!((left - (5.0 + scene)).abs() < 1e-9, "{left}");
    }
}
