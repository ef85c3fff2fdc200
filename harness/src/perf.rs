//! `bench perf`: what the protocol's parts cost on this machine, as medians over repeats with
//! the process CPU time beside the wall time, written as `OUT/perf.json` (schema
//! [`PERF_SCHEMA`]) and `OUT/perf.md`; `bench compare` compares two `perf.json` files
//! ([`compare_perf`]).
//!
//! Parts (each can be left out with `--skip PART,...`), every time in seconds under the keys
//! below (a key plus its label names one measurement):
//!
//! - `raster`: `raster_forward_s`, `raster_backward_s` per backend and channel set (labels
//!   `cpu rgb+depth`, `cpu rgb+depth+normal`, `cpu latent-32`): a synthetic field of
//!   `--gaussians` (default 100k) random Gaussians in front of a 640 x 480 D455 camera
//!   ([`splat::field::throughput_field`]); with the throughput in G splat-pixel evaluations per
//!   second, counted as the CPU backend's binned tile-splat x tile-pixel pairs (the same work for
//!   every backend).
//! - `iterations`: `geometry_iteration_s` and `feature_iteration_s` (labels `ours`,
//!   `ours-no-distill-module`, `lerf`) at the preset's settings (`BenchConfig::apply_budget`) on
//!   the preset's first scene: the marginal cost of an iteration, `(t(b) - t(a)) / (b - a)` for
//!   trainings of a fixed `a` = 16 and `b` = 48 iterations, so one-off work (the initial field,
//!   the feature start, the first visit of each view) is not counted; the feature trainings run
//!   on the converged geometry of `reconstruction` (or, with it skipped, on a 48-iteration one).
//! - `reconstruction`: `reconstruction_s` (geometry plus `ours` features, both trained to their
//!   plateau as in `bench run`), and its parts `reconstruction_geometry_s` and
//!   `reconstruction_features_s`; the 2D models' pass and the capture are not included.
//! - `query`: `view_cache_s` (the text-independent per-camera cache of an eval view at the
//!   capture resolution) and `query_s` (text to relevance map plus 3D box with the cache built;
//!   every object of the scene is queried in each repeat), on the `ours` field of
//!   `reconstruction` (the part is left out with it); its profile: `query_map_s` (text to the
//!   relevance map) and `query_box_s` (the 3D box from the per-Gaussian relevance), and
//!   `query_read_floor_s`, one parallel read of as many bytes as the query reads (the view
//!   cache and the per-Gaussian cache): the floor the machine's memory bandwidth puts under it.
//! - `stages`: `bench run --tables 2,3 --methods ours,ours-update` on the preset's first scene in
//!   a child process per repeat: `trial_s` per engine (every Table II trial of the runs: plan and
//!   simulate; rapier, and MuJoCo in a build with the `mujoco` feature) and `update_s` (the
//!   5-view scene update: selection, move and fine-tune), plus `stages_process_s` (the child as
//!   a whole).
//! - `memory`: per Table I method, `bench run --tables 1 --methods M` on the first scene in a
//!   child process: the exact training-array account of the method's record
//!   (`peak_memory_bytes`) and the child's peak resident set (`VmHWM` on Linux, getrusage
//!   `ru_maxrss` elsewhere: capture, 2D outputs, geometry and the method together).
//!
//! - `protocol`: `bench run` with every method and every table on the first scene in a child
//!   process, once: `protocol_scene_s` (the child's wall and CPU time) and a row `bench run`
//!   of the memory table (the largest training-array account among its records and the
//!   child's peak resident set, the number the paper run's memory target is about; scenes run
//!   one after another, so one scene's peak is the run's).
//!
//! A child run that the memory check refuses (the machine is too small for the preset) is
//! recorded under `not_measured` with its one-line reason, and the rest is measured. Times are
//! wall-clock on whatever else the machine runs; a wgpu time includes the transfers the backend
//! makes at every call.

use std::collections::BTreeMap;
use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::Context as _;
use clap::{Args, ValueEnum};
use glam::Mat4;
use grasper::features::{FeatureConfig, FeatureVariant, ViewSupervision, train_features};
use grasper::geometry::{GeometryConfig, train_geometry};
use serde::{Deserialize, Serialize};
use splat::{
    Backend, BackendChoice, BackendState, Camera, Channel, ChannelSet, GaussianField, Rasterizer,
    RenderOutput,
};

use crate::config::BenchConfig;

/// The schema of `perf.json`.
pub const PERF_SCHEMA: &str = "ggbench-perf/v1";
/// File name of the numbers in the output folder.
pub const PERF_FILE: &str = "perf.json";
/// File name of the markdown table in the output folder.
pub const PERF_TABLE_FILE: &str = "perf.md";

/// Iteration counts of the marginal iteration cost (see the module docs).
const MARGINAL_ITERATIONS: (u32, u32) = (16, 48);

/// A part of `bench perf` (`--skip`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Part {
    /// Rasterizer throughput per backend and channel set.
    Raster,
    /// One geometry and one feature iteration at the preset's settings.
    Iterations,
    /// One scene reconstructed (geometry and `ours` features, converged).
    Reconstruction,
    /// The per-camera cache and the text query.
    Query,
    /// Table II trials and the Table III update (child processes).
    Stages,
    /// Training arrays and process peak memory per Table I method (child processes).
    Memory,
    /// The whole protocol on the first scene: `bench run` with every method and table (a
    /// child process).
    Protocol,
}

/// Arguments of `bench perf`.
#[derive(Debug, Args, Clone)]
pub struct PerfArgs {
    /// Preset whose settings and first scene are measured (the raster part does not depend
    /// on it).
    #[arg(long, default_value = "paper", value_parser = ["paper", "quick", "smoke"])]
    pub preset: String,
    /// Run seed of the scene, sensor noise and 2D models (as `bench run --seed`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Backends to time: all (the CPU, and wgpu where built in and an adapter opens), cpu or
    /// wgpu. The child-process parts use `bench run --backend auto` with `all`.
    #[arg(long, default_value = "all", value_parser = ["all", "cpu", "wgpu"])]
    pub backend: String,
    /// Gaussians of the synthetic throughput field.
    #[arg(long, default_value_t = 100_000)]
    pub gaussians: usize,
    /// Timed repeats of every measurement (the median is reported; raster and query also run
    /// one warm-up); at least 1. The memory part runs each method once.
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Table I methods of the memory part (comma-separated ids; default: every Table I
    /// method).
    #[arg(long, value_delimiter = ',', value_name = "M,...")]
    pub methods: Vec<String>,
    /// Parts to leave out (comma-separated).
    #[arg(long, value_enum, value_delimiter = ',', value_name = "PART,...")]
    pub skip: Vec<Part>,
    /// Output folder: OUT/perf.json and OUT/perf.md (written atomically); without it the
    /// table is printed only.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Minimum, median and maximum of a set of measurements.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Median (the lower middle value of an even count).
    pub median: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
}

impl Spread {
    /// The spread of `values` (none when empty).
    pub fn of(values: &[f64]) -> Option<Self> {
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        Some(Self {
            median: *v.get((v.len().checked_sub(1)?) / 2)?,
            min: *v.first()?,
            max: *v.last()?,
        })
    }
}

/// One timed measurement.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// The documented key (module docs), e.g. `query_s`.
    pub key: String,
    /// What exactly was measured (backend, channel set, variant, engine).
    pub label: String,
    /// Wall time (s).
    pub wall_s: Spread,
    /// Process CPU time, user plus system, over the same interval (s); absent where it cannot
    /// be read (not Unix) or was not measured per sample (trials inside a run).
    pub cpu_s: Option<Spread>,
    /// Samples behind the spread.
    pub samples: usize,
    /// Throughput in G splat-pixel evaluations per second at the median (raster only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gevals_per_s: Option<f64>,
    /// Splat-pixel evaluations of the frame (raster only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub evaluations: Option<u64>,
}

/// The memory of one Table I method.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodMemory {
    /// Method id.
    pub method: String,
    /// The exact training-array account of the method's record (bytes).
    pub training_arrays_bytes: u64,
    /// Peak resident set of a `bench run` of this method alone on the first scene (bytes),
    /// where the OS reports it.
    pub peak_rss_bytes: Option<u64>,
    /// The method's training time in that run (s).
    pub train_s: f64,
}

/// Everything `bench perf` measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PerfReport {
    /// [`PERF_SCHEMA`].
    pub schema: String,
    /// The git revision of the binary.
    pub revision: String,
    /// Preset measured.
    pub preset: String,
    /// Run seed.
    pub seed: u64,
    /// The preset's first scene (the scene of every scene part).
    pub scene: String,
    /// CPU threads of the rayon pool.
    pub threads: usize,
    /// Timed repeats per measurement.
    pub repeats: usize,
    /// Backends timed (`name (device)`).
    pub backends: Vec<String>,
    /// Gaussians of the throughput field.
    pub gaussians: usize,
    /// Splat-pixel evaluations of one throughput frame.
    pub evaluations: u64,
    /// Every timing, in measurement order.
    pub timings: Vec<Timing>,
    /// Per Table I method.
    pub memory: Vec<MethodMemory>,
    /// What was asked for but not measured, with the reason (skipped parts, backends that do
    /// not open, child runs refused).
    pub not_measured: Vec<String>,
}

impl PerfReport {
    /// The timing of `key` with `label`.
    pub fn timing(&self, key: &str, label: &str) -> Option<&Timing> {
        self.timings
            .iter()
            .find(|t| t.key == key && t.label == label)
    }
}

/// Process CPU time so far (user plus system, s), where the OS reports it.
fn cpu_seconds() -> Option<f64> {
    #[cfg(unix)]
    {
        use nix::sys::resource::{UsageWho, getrusage};
        let u = getrusage(UsageWho::RUSAGE_SELF).ok()?;
        let s = |t: nix::sys::time::TimeVal| t.tv_sec() as f64 + t.tv_usec() as f64 * 1e-6;
        Some(s(u.user_time()) + s(u.system_time()))
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// Peak resident set of this process so far (bytes), where the OS reports it: `VmHWM` of
/// `/proc/self/status` on Linux (the high-water mark of this program's own address space;
/// getrusage's `ru_maxrss` there also counts the forked parent's pages from before `exec`),
/// getrusage's `ru_maxrss` on the other Unixes.
fn peak_rss_bytes() -> Option<u64> {
    if cfg!(target_os = "linux") {
        return crate::memory::proc_kib_bytes("/proc/self/status", "VmHWM:");
    }
    #[cfg(unix)]
    {
        use nix::sys::resource::{UsageWho, getrusage};
        let max = u64::try_from(getrusage(UsageWho::RUSAGE_SELF).ok()?.max_rss()).ok()?;
        // The BSDs report KiB, macOS bytes.
        Some(if cfg!(target_os = "macos") {
            max
        } else {
            max * 1024
        })
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// Wall and CPU seconds of `f`, with its value.
fn timed<T>(f: impl FnOnce() -> anyhow::Result<T>) -> anyhow::Result<(T, f64, Option<f64>)> {
    let cpu0 = cpu_seconds();
    let t = Instant::now();
    let v = f()?;
    let wall = t.elapsed().as_secs_f64();
    let cpu = cpu0.zip(cpu_seconds()).map(|(a, b)| b - a);
    Ok((v, wall, cpu))
}

/// Collects wall and CPU samples into a [`Timing`].
#[derive(Default)]
struct Samples {
    wall: Vec<f64>,
    cpu: Vec<f64>,
    cpu_missing: bool,
}

impl Samples {
    fn push(&mut self, wall: f64, cpu: Option<f64>) {
        self.wall.push(wall);
        match cpu {
            Some(c) => self.cpu.push(c),
            None => self.cpu_missing = true,
        }
    }

    fn timing(&self, key: &str, label: impl Into<String>) -> Option<Timing> {
        Some(Timing {
            key: key.to_owned(),
            label: label.into(),
            wall_s: Spread::of(&self.wall)?,
            cpu_s: if self.cpu_missing {
                None
            } else {
                Spread::of(&self.cpu)
            },
            samples: self.wall.len(),
            gevals_per_s: None,
            evaluations: None,
        })
    }
}

/// `repeats` timed runs of `work` (after one untimed warm-up when `warm_up`).
fn repeat(
    repeats: usize,
    warm_up: bool,
    mut work: impl FnMut() -> anyhow::Result<()>,
) -> anyhow::Result<Samples> {
    if warm_up {
        work()?;
    }
    let mut s = Samples::default();
    for _ in 0..repeats {
        let ((), wall, cpu) = timed(&mut work)?;
        s.push(wall, cpu);
    }
    Ok(s)
}

fn unit_grad(out: &RenderOutput) -> RenderOutput {
    let mut g = out.clone();
    for v in g
        .rgb
        .iter_mut()
        .chain(&mut g.depth)
        .chain(&mut g.normal)
        .chain(&mut g.alpha)
        .chain(&mut g.latent)
    {
        *v = 1e-3;
    }
    g
}

/// Forward and backward samples of `backend` on one view.
fn frame_samples(
    backend: &Backend,
    field: &GaussianField,
    cam: &Camera,
    channels: ChannelSet,
    repeats: usize,
) -> anyhow::Result<(Samples, Samples)> {
    let forward = repeat(repeats, true, || {
        backend.forward(field, cam, channels)?;
        Ok(())
    })?;
    let (out, state): (RenderOutput, BackendState) = backend.forward(field, cam, channels)?;
    let grad = unit_grad(&out);
    let backward = repeat(repeats, true, || {
        backend.backward(field, &state, &grad)?;
        Ok(())
    })?;
    Ok((forward, backward))
}

/// What a label says when the wgpu backend redid calls on the CPU rasterizer during a
/// measurement (a software adapter's loop bound; `splat::gpu` module docs), counted from
/// `before` ([`Backend::cpu_fallbacks`]); empty otherwise. Such a time is partly the CPU's.
fn fallback_note(backend: &Backend, before: Option<(usize, usize)>) -> String {
    match (before, backend.cpu_fallbacks()) {
        (Some((f0, b0)), Some((f1, b1))) if f1 + b1 > f0 + b0 => format!(
            " ({} renders and {} backwards on the CPU: the software adapter's loop bound)",
            f1 - f0,
            b1 - b0
        ),
        _ => String::new(),
    }
}

/// The backends `--backend` asks for, and why any did not open.
fn open_backends(choice: &str) -> anyhow::Result<(Vec<Backend>, Vec<String>)> {
    let mut backends = Vec::new();
    let mut unavailable = Vec::new();
    if choice != "wgpu" {
        backends.push(Backend::CPU);
    }
    if choice != "cpu" {
        match Backend::select(BackendChoice::Wgpu) {
            Ok(b) => backends.push(b),
            Err(e) if choice == "wgpu" => return Err(e).context("--backend wgpu"),
            Err(e) => unavailable.push(format!("wgpu: {e}")),
        }
    }
    Ok((backends, unavailable))
}

/// The raster part: timings, and the evaluations of the `rgb+depth` frame (each timing has
/// its own: the latent field is another draw).
fn raster_part(
    args: &PerfArgs,
    backends: &[Backend],
    timings: &mut Vec<Timing>,
) -> anyhow::Result<u64> {
    let cam =
        Camera::from_world_from_camera(640, 480, [385.86, 385.38, 325.68, 243.56], Mat4::IDENTITY);
    let sets = [
        (
            "rgb+depth",
            ChannelSet::of(&[Channel::Rgb, Channel::Depth]),
            0,
        ),
        (
            "rgb+depth+normal",
            ChannelSet::of(&[Channel::Rgb, Channel::Depth, Channel::Normal]),
            0,
        ),
        ("latent-32", ChannelSet::NONE.with(Channel::Latent), 32),
    ];
    let mut first = None;
    for (name, channels, latent_dim) in sets {
        let field = splat::field::throughput_field(args.gaussians, latent_dim, &cam)?;
        let (_, cpu_state) = splat::raster::forward(
            &field,
            &cam,
            channels,
            splat::Pixels::Full,
            &splat::RasterConfig::default(),
        )?;
        let evaluations = cpu_state.evaluations();
        first.get_or_insert(evaluations);
        for backend in backends {
            eprintln!("bench perf: raster {} {name}", backend.name());
            let before = backend.cpu_fallbacks();
            let (fw, bw) = frame_samples(backend, &field, &cam, channels, args.repeats)?;
            let label = format!(
                "{} {name}{}",
                backend.name(),
                fallback_note(backend, before)
            );
            for (key, s) in [("raster_forward_s", fw), ("raster_backward_s", bw)] {
                if let Some(mut t) = s.timing(key, label.clone()) {
                    t.gevals_per_s = Some(evaluations as f64 / t.wall_s.median / 1e9);
                    t.evaluations = Some(evaluations);
                    timings.push(t);
                }
            }
        }
    }
    Ok(first.unwrap_or(0))
}

/// The preset's first scene, captured and perceived as `bench run` does.
struct SceneFixture {
    config: BenchConfig,
    scene: scenes::scene::Scene,
    frames: Vec<scenes::frame::Frame>,
    models: perception::SimModels2d,
    ctx: perception::SceneContext,
    outputs: Vec<perception::ViewOutput2d>,
}

/// The first `views` scan views of a capture, as `bench run` trains on them.
fn scan_frames(frames: &[scenes::frame::Frame], views: u32) -> Vec<&scenes::frame::Frame> {
    frames
        .iter()
        .filter(|f| f.camera.role == scenes::camera::ViewRole::Scan)
        .take(views as usize)
        .collect()
}

impl SceneFixture {
    fn capture(preset: &str, seed: u64) -> anyhow::Result<Self> {
        let mut config = BenchConfig {
            preset: preset.to_owned(),
            seed,
            ..BenchConfig::default()
        };
        config.apply_budget(preset);
        let catalogue = scenes::catalogue::Catalogue::standard();
        let (scene, frames) = grasper::fixtures::capture_preset_scene(
            scenes::presets::Preset::from_name(preset)?,
            0,
            seed,
            (config.resolution.width, config.resolution.height),
            config.effective_sensor(),
            &catalogue,
        )?;
        let models = perception::SimModels2d::new(
            perception::Vocabulary::from_catalogue(&catalogue),
            &config.effective_models_2d(),
            seed,
        )?;
        let ctx = perception::SceneContext::from_scene(0, &scene, models.text.vocabulary())?;
        let outputs = grasper::eval::perceive(&scan_frames(&frames, config.views), &ctx, &models)?;
        Ok(Self {
            config,
            scene,
            frames,
            models,
            ctx,
            outputs,
        })
    }

    fn scans(&self) -> Vec<&scenes::frame::Frame> {
        scan_frames(&self.frames, self.config.views)
    }

    fn supervision<'s>(
        &'s self,
        patches: &'s [perception::PatchFeatures],
    ) -> Vec<ViewSupervision<'s>> {
        self.scans()
            .into_iter()
            .zip(&self.outputs)
            .enumerate()
            .map(|(i, (frame, o))| ViewSupervision {
                frame,
                features: &o.features,
                patches: patches.get(i),
                dense_clip: None,
            })
            .collect()
    }

    fn geometry_config(&self) -> GeometryConfig {
        let mut g = self.config.grasper_config().geometry;
        g.seed = self.config.seed;
        g
    }

    fn feature_config(&self) -> FeatureConfig {
        let mut f = self.config.grasper_config().features;
        f.seed = self.config.seed;
        f
    }
}

/// The marginal cost of one iteration from trainings of `a` and `b` iterations (s each):
/// wall and CPU.
fn marginal(
    (a, b): (u32, u32),
    mut train: impl FnMut(u32) -> anyhow::Result<()>,
) -> anyhow::Result<(f64, Option<f64>)> {
    let ((), wa, ca) = timed(|| train(a))?;
    let ((), wb, cb) = timed(|| train(b))?;
    let n = f64::from(b - a);
    Ok(((wb - wa) / n, ca.zip(cb).map(|(x, y)| (y - x) / n)))
}

/// A converged reconstruction's fields, kept for the later parts.
struct Reconstructed {
    geometry: GaussianField,
    ours: Option<grasper::features::FeatureField>,
}

fn reconstruction_part(
    fx: &SceneFixture,
    backend: &Backend,
    repeats: usize,
    timings: &mut Vec<Timing>,
) -> anyhow::Result<Reconstructed> {
    let scans = fx.scans();
    let sup = fx.supervision(&[]);
    let (mut total, mut geo, mut feat) =
        (Samples::default(), Samples::default(), Samples::default());
    let mut last = None;
    let before = backend.cpu_fallbacks();
    for r in 0..repeats {
        eprintln!(
            "bench perf: reconstruction {} ({}/{repeats})",
            backend.name(),
            r + 1
        );
        let (g, wg, cg) = timed(|| Ok(train_geometry(&scans, &fx.geometry_config(), backend)?))?;
        let ((ff, _), wf, cf) = timed(|| {
            Ok(train_features(
                &g.field,
                &sup,
                FeatureVariant::Ours,
                &fx.feature_config(),
                backend,
            )?)
        })?;
        geo.push(wg, cg);
        feat.push(wf, cf);
        total.push(wg + wf, cg.zip(cf).map(|(a, b)| a + b));
        last = Some(Reconstructed {
            geometry: g.field,
            ours: Some(ff),
        });
    }
    let name = backend.name();
    for (key, s) in [
        ("reconstruction_s", &total),
        ("reconstruction_geometry_s", &geo),
        ("reconstruction_features_s", &feat),
    ] {
        timings.extend(s.timing(
            key,
            format!("{name} geometry + ours{}", fallback_note(backend, before)),
        ));
    }
    last.context("no repeat")
}

fn iterations_part(
    fx: &SceneFixture,
    backend: &Backend,
    repeats: usize,
    geometry: Option<&GaussianField>,
    timings: &mut Vec<Timing>,
) -> anyhow::Result<()> {
    let scans = fx.scans();
    let name = backend.name();
    let mut s = Samples::default();
    let mut short = None;
    let before = backend.cpu_fallbacks();
    for r in 0..repeats {
        eprintln!(
            "bench perf: geometry iteration {name} ({}/{repeats})",
            r + 1
        );
        let (wall, cpu) = marginal(MARGINAL_ITERATIONS, |n| {
            let g = train_geometry(
                &scans,
                &GeometryConfig {
                    iterations: Some(n),
                    ..fx.geometry_config()
                },
                backend,
            )?;
            short = Some(g.field);
            Ok(())
        })?;
        s.push(wall, cpu);
    }
    let field = match (geometry, &short) {
        (Some(g), _) => g,
        (None, Some(g)) => g,
        (None, None) => anyhow::bail!("no geometry"),
    };
    timings.extend(s.timing(
        "geometry_iteration_s",
        format!(
            "{name} {} at 1/{} of {}{}",
            fx.config.preset,
            fx.geometry_config().train_downsample.max(1),
            fx.config.resolution,
            fallback_note(backend, before)
        ),
    ));
    let patches = grasper::eval::patch_features(&scans, &fx.ctx, &fx.models)?;
    let sup = fx.supervision(&patches);
    for variant in [
        FeatureVariant::Ours,
        FeatureVariant::OursNoDistillModule,
        FeatureVariant::Lerf,
    ] {
        let mut s = Samples::default();
        let before = backend.cpu_fallbacks();
        for r in 0..repeats {
            eprintln!(
                "bench perf: feature iteration {name} {} ({}/{repeats})",
                variant.id(),
                r + 1
            );
            let (wall, cpu) = marginal(MARGINAL_ITERATIONS, |n| {
                train_features(
                    field,
                    &sup,
                    variant,
                    &FeatureConfig {
                        iterations: Some(n),
                        ..fx.feature_config()
                    },
                    backend,
                )?;
                Ok(())
            })?;
            s.push(wall, cpu);
        }
        timings.extend(s.timing(
            "feature_iteration_s",
            format!("{name} {}{}", variant.id(), fallback_note(backend, before)),
        ));
    }
    Ok(())
}

fn query_part(
    fx: &SceneFixture,
    backend: &Backend,
    ours: &grasper::features::FeatureField,
    repeats: usize,
    timings: &mut Vec<Timing>,
) -> anyhow::Result<()> {
    let eval = fx
        .frames
        .iter()
        .find(|f| f.camera.role == scenes::camera::ViewRole::Eval)
        .context("the scene has no eval view")?;
    let cam = grasper::frames::camera_of(&eval.camera);
    let engine = grasper::query::QueryEngine::new(
        ours,
        &fx.models.text,
        fx.config.grasper.query.clone(),
        backend,
    )?;
    let name = backend.name();
    eprintln!("bench perf: query {name}");
    let cache_samples = repeat(repeats, true, || {
        engine.view_cache(&cam)?;
        Ok(())
    })?;
    timings.extend(cache_samples.timing(
        "view_cache_s",
        format!("{name} ours {}x{}", cam.width, cam.height),
    ));
    let cache = engine.view_cache(&cam)?;
    let texts: Vec<&str> = fx
        .scene
        .objects
        .iter()
        .map(|o| o.type_name.as_str())
        .collect();
    anyhow::ensure!(!texts.is_empty(), "the scene has no object to query");
    engine.query(&cache, texts[0])?;
    let mut s = Samples::default();
    for _ in 0..repeats {
        for text in &texts {
            let (_, wall, cpu) = timed(|| Ok(engine.query(&cache, text)?))?;
            s.push(wall, cpu);
        }
    }
    let label = format!("{name} ours {}x{}", cam.width, cam.height);
    timings.extend(s.timing("query_s", label.clone()));
    // The query's profile: its two parts, and the floor memory bandwidth puts under it.
    let (mut map_s, mut box_s) = (Samples::default(), Samples::default());
    for _ in 0..repeats {
        for text in &texts {
            let q = engine.encode(text)?;
            let (_, wall, cpu) = timed(|| Ok(engine.relevance_map(&cache, &q)?))?;
            map_s.push(wall, cpu);
            let (_, wall, cpu) = timed(|| Ok(engine.localise(&q)))?;
            box_s.push(wall, cpu);
        }
    }
    timings.extend(map_s.timing("query_map_s", label.clone()));
    timings.extend(box_s.timing("query_box_s", label));
    let bytes = cache.memory_bytes() + engine.memory_bytes();
    let floor = read_floor(bytes, repeats.max(5))?;
    timings.extend(floor.timing(
        "query_read_floor_s",
        format!(
            "one parallel read of the {:.1} MiB the query reads",
            bytes as f64 / f64::from(1u32 << 20)
        ),
    ));
    Ok(())
}

/// Times one parallel read of `bytes` bytes (a sum over an `f32` buffer, vectorised and split
/// over the rayon pool as the query is): the memory-bandwidth floor of a computation that
/// reads that much once.
fn read_floor(bytes: usize, repeats: usize) -> anyhow::Result<Samples> {
    use rayon::prelude::*;
    const LANES: usize = 16;
    let buffer = vec![1.0f32; bytes.div_ceil(4).max(LANES)];
    repeat(repeats, true, || {
        let total: f32 = buffer
            .par_chunks(1 << 16)
            .map(|chunk| {
                let mut acc = [0.0f32; LANES];
                let mut lanes = chunk.chunks_exact(LANES);
                for c in &mut lanes {
                    for (a, x) in acc.iter_mut().zip(c) {
                        *a += x;
                    }
                }
                acc.iter().sum::<f32>() + lanes.remainder().iter().sum::<f32>()
            })
            .sum();
        std::hint::black_box(total);
        Ok(())
    })
}

/// What a child `bench perf-child` run reports about itself.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ChildUsage {
    /// Peak resident set (bytes), where the OS reports it.
    pub peak_rss_bytes: Option<u64>,
    /// CPU time, user plus system (s), where the OS reports it.
    pub cpu_s: Option<f64>,
}

/// This process's usage so far (what `bench perf-child` writes when its run ends).
pub fn own_usage() -> ChildUsage {
    ChildUsage {
        peak_rss_bytes: peak_rss_bytes(),
        cpu_s: cpu_seconds(),
    }
}

/// A child run's results and usage, or its one-line failure.
struct ChildRun {
    results: serde_json::Value,
    usage: ChildUsage,
    wall_s: f64,
}

fn child_run(
    args: &PerfArgs,
    scene: &str,
    dir: &Path,
    run_args: &[&str],
) -> anyhow::Result<Result<ChildRun, String>> {
    let out = dir.join("run");
    let usage = dir.join("usage.json");
    let exe = std::env::current_exe().context("locating the bench binary")?;
    let backend = if args.backend == "all" {
        "auto"
    } else {
        &args.backend
    };
    let started = Instant::now();
    let mut child = Command::new(exe)
        .arg("perf-child")
        .arg("--usage")
        .arg(&usage)
        .args([
            "--preset",
            &args.preset,
            "--seed",
            &args.seed.to_string(),
            "--scenes",
            scene,
            "--backend",
            backend,
            "--force",
        ])
        .arg("--out")
        .arg(&out)
        .args(run_args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .context("starting a child bench run")?;
    let mut stderr = String::new();
    if let Some(mut e) = child.stderr.take() {
        e.read_to_string(&mut stderr)
            .context("reading a child bench run")?;
    }
    let status = child.wait().context("waiting for a child bench run")?;
    let wall_s = started.elapsed().as_secs_f64();
    if !status.success() {
        let line = stderr
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("no message")
            .trim()
            .to_owned();
        return Ok(Err(format!("{status}: {line}")));
    }
    let read = |p: &Path| -> anyhow::Result<String> {
        std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))
    };
    let results: serde_json::Value =
        serde_json::from_str(&read(&out.join(crate::run::RESULTS_FILE))?)?;
    let usage: ChildUsage = serde_json::from_str(&read(&usage)?)?;
    Ok(Ok(ChildRun {
        results,
        usage,
        wall_s,
    }))
}

fn records<'v>(results: &'v serde_json::Value, kind: &str) -> &'v [serde_json::Value] {
    results["detail"][kind]
        .as_array()
        .map_or(&[], Vec::as_slice)
}

fn stages_part(
    args: &PerfArgs,
    scene: &str,
    tmp: &Path,
    timings: &mut Vec<Timing>,
    not_measured: &mut Vec<String>,
) -> anyhow::Result<()> {
    let mut trials: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let (mut update, mut process) = (Samples::default(), Samples::default());
    let physics = if cfg!(feature = "mujoco") {
        "both"
    } else {
        "rapier"
    };
    for r in 0..args.repeats {
        eprintln!(
            "bench perf: Tables II and III, ours ({}/{})",
            r + 1,
            args.repeats
        );
        let dir = tmp.join(format!("stages-{r}"));
        let run = match child_run(
            args,
            scene,
            &dir,
            &[
                "--tables",
                "2,3",
                "--methods",
                "ours,ours-update",
                "--physics",
                physics,
            ],
        )? {
            Ok(run) => run,
            Err(reason) => {
                not_measured.push(format!("stages: {reason}"));
                return Ok(());
            }
        };
        for t in records(&run.results, "trial_records") {
            let engine = t["engine"].as_str().unwrap_or("rapier").to_owned();
            if let Some(s) = t["seconds"].as_f64() {
                trials.entry(engine).or_default().push(s);
            }
        }
        for u in records(&run.results, "update_records") {
            if u["method"] == "ours-update"
                && let Some(s) = u["time_s"].as_f64()
            {
                update.push(s, None);
            }
        }
        process.push(run.wall_s, run.usage.cpu_s);
    }
    for (engine, secs) in &trials {
        let mut s = Samples::default();
        for v in secs {
            s.push(*v, None);
        }
        timings.extend(s.timing("trial_s", format!("ours {engine}")));
    }
    timings.extend(update.timing("update_s", "ours-update 5 views"));
    timings.extend(process.timing("stages_process_s", "bench run --tables 2,3 ours"));
    Ok(())
}

/// The Table I methods of the memory part: `asked` (every one when empty), refused unless
/// each is a Table I method.
fn memory_methods(asked: &[String]) -> anyhow::Result<Vec<String>> {
    let registry = grasper::method::MethodRegistry::builtin();
    let rows = registry.row_ids(grasper::method::TableId::Table1);
    if let Some(bad) = asked.iter().find(|m| !rows.contains(&m.as_str())) {
        anyhow::bail!(
            "--methods: {bad} is not a Table I method (valid: {})",
            rows.join(", ")
        );
    }
    Ok(rows
        .into_iter()
        .filter(|m| asked.is_empty() || asked.iter().any(|a| a == m))
        .map(str::to_owned)
        .collect())
}

fn memory_part(
    args: &PerfArgs,
    scene: &str,
    tmp: &Path,
    memory: &mut Vec<MethodMemory>,
    not_measured: &mut Vec<String>,
) -> anyhow::Result<()> {
    for method in memory_methods(&args.methods)? {
        let method = method.as_str();
        eprintln!("bench perf: memory of {method}");
        let dir = tmp.join(format!("memory-{method}"));
        match child_run(args, scene, &dir, &["--tables", "1", "--methods", method])? {
            Ok(run) => {
                let cost = records(&run.results, "method_costs")
                    .iter()
                    .find(|c| c["method"] == method)
                    .with_context(|| format!("the run of {method} has no cost record"))?;
                memory.push(MethodMemory {
                    method: method.to_owned(),
                    training_arrays_bytes: cost["peak_memory_bytes"].as_u64().unwrap_or(0),
                    peak_rss_bytes: run.usage.peak_rss_bytes,
                    train_s: cost["train_seconds"].as_f64().unwrap_or(0.0),
                });
            }
            Err(reason) => not_measured.push(format!("memory of {method}: {reason}")),
        }
    }
    Ok(())
}

/// The label of the protocol part's memory row and timing.
pub const PROTOCOL_LABEL: &str = "bench run (every method, Tables I-III)";

fn protocol_part(
    args: &PerfArgs,
    scene: &str,
    tmp: &Path,
    timings: &mut Vec<Timing>,
    memory: &mut Vec<MethodMemory>,
    not_measured: &mut Vec<String>,
) -> anyhow::Result<()> {
    eprintln!("bench perf: the protocol on {scene}");
    let run = match child_run(args, scene, &tmp.join("protocol"), &[])? {
        Ok(run) => run,
        Err(reason) => {
            not_measured.push(format!("protocol: {reason}"));
            return Ok(());
        }
    };
    let costs = records(&run.results, "method_costs");
    let mut s = Samples::default();
    s.push(run.wall_s, run.usage.cpu_s);
    timings.extend(s.timing("protocol_scene_s", PROTOCOL_LABEL));
    memory.push(MethodMemory {
        method: PROTOCOL_LABEL.to_owned(),
        training_arrays_bytes: costs
            .iter()
            .filter_map(|c| c["peak_memory_bytes"].as_u64())
            .max()
            .unwrap_or(0),
        peak_rss_bytes: run.usage.peak_rss_bytes,
        train_s: costs
            .iter()
            .filter_map(|c| c["train_seconds"].as_f64())
            .sum(),
    });
    Ok(())
}

/// Measures (see the module docs).
pub fn measure(args: &PerfArgs) -> anyhow::Result<PerfReport> {
    anyhow::ensure!(args.repeats >= 1, "--repeats must be at least 1");
    anyhow::ensure!(args.gaussians >= 1, "--gaussians must be at least 1");
    crate::registry::check_preset(&args.preset)?;
    memory_methods(&args.methods)?;
    let skip = |p: Part| args.skip.contains(&p);
    let (backends, mut not_measured) = open_backends(&args.backend)?;
    for p in &args.skip {
        not_measured.push(format!(
            "{}: skipped (--skip)",
            p.to_possible_value()
                .map_or_else(|| format!("{p:?}"), |v| v.get_name().to_owned())
        ));
    }
    let mut timings = Vec::new();
    let mut memory = Vec::new();
    let evaluations = if skip(Part::Raster) {
        0
    } else {
        raster_part(args, &backends, &mut timings)?
    };
    let scene_name = crate::presets::scenes(
        &args.preset,
        args.seed,
        0.0,
        &scenes::catalogue::Catalogue::standard(),
    )?
    .first()
    .map(|s| s.name.clone())
    .context("the preset has no scene")?;
    let in_process = [Part::Iterations, Part::Reconstruction, Part::Query];
    if in_process.iter().any(|p| !skip(*p)) {
        eprintln!("bench perf: capturing {scene_name}");
        let fx = SceneFixture::capture(&args.preset, args.seed)
            .with_context(|| format!("capturing {scene_name}"))?;
        for backend in &backends {
            let rec = if skip(Part::Reconstruction) {
                None
            } else {
                Some(reconstruction_part(
                    &fx,
                    backend,
                    args.repeats,
                    &mut timings,
                )?)
            };
            if !skip(Part::Iterations) {
                iterations_part(
                    &fx,
                    backend,
                    args.repeats,
                    rec.as_ref().map(|r| &r.geometry),
                    &mut timings,
                )?;
            }
            if !skip(Part::Query) {
                match rec.as_ref().and_then(|r| r.ours.as_ref()) {
                    Some(ours) => query_part(&fx, backend, ours, args.repeats, &mut timings)?,
                    None => {
                        not_measured.push("query: needs the reconstruction's ours field".to_owned())
                    }
                }
            }
        }
    }
    if !skip(Part::Stages) || !skip(Part::Memory) || !skip(Part::Protocol) {
        let tmp = tempfile::Builder::new()
            .prefix("ggbench-perf-")
            .tempdir()
            .context("creating a folder for the child runs")?;
        if !skip(Part::Stages) {
            stages_part(
                args,
                &scene_name,
                tmp.path(),
                &mut timings,
                &mut not_measured,
            )?;
        }
        if !skip(Part::Memory) {
            memory_part(
                args,
                &scene_name,
                tmp.path(),
                &mut memory,
                &mut not_measured,
            )?;
        }
        if !skip(Part::Protocol) {
            protocol_part(
                args,
                &scene_name,
                tmp.path(),
                &mut timings,
                &mut memory,
                &mut not_measured,
            )?;
        }
    }
    Ok(PerfReport {
        schema: PERF_SCHEMA.to_owned(),
        revision: crate::run::git_revision(),
        preset: args.preset.clone(),
        seed: args.seed,
        scene: scene_name,
        threads: rayon::current_num_threads(),
        repeats: args.repeats,
        backends: backends
            .iter()
            .map(|b| format!("{} ({})", b.name(), b.device_name()))
            .collect(),
        gaussians: args.gaussians,
        evaluations,
        timings,
        memory,
        not_measured,
    })
}

fn fmt_s(s: f64) -> String {
    if s >= 10.0 {
        format!("{s:.1} s")
    } else if s >= 1.0 {
        format!("{s:.2} s")
    } else {
        format!("{:.1} ms", s * 1e3)
    }
}

fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / f64::from(1u32 << 20))
}

/// The report as a markdown table (also what `bench perf` prints).
pub fn markdown(report: &PerfReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# bench perf: preset {}, scene {}, seed {} (revision {})\n",
        report.preset, report.scene, report.seed, report.revision
    );
    let _ = writeln!(
        s,
        "{} CPU threads; backends: {}; median of {} (min-max); raster: {} Gaussians at \
         640 x 480, {:.3} G splat-pixel evaluations per rgb+depth frame.\n",
        report.threads,
        report.backends.join(", "),
        report.repeats,
        report.gaussians,
        report.evaluations as f64 / 1e9
    );
    let _ = writeln!(
        s,
        "| key | what | wall (median) | wall min-max | CPU (median) | samples | G splat-px/s |"
    );
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|");
    for t in &report.timings {
        let _ = writeln!(
            s,
            "| `{}` | {} | {} | {} - {} | {} | {} | {} |",
            t.key,
            t.label,
            fmt_s(t.wall_s.median),
            fmt_s(t.wall_s.min),
            fmt_s(t.wall_s.max),
            t.cpu_s.map_or("-".to_owned(), |c| fmt_s(c.median)),
            t.samples,
            t.gevals_per_s.map_or("-".to_owned(), |g| format!("{g:.3}"))
        );
    }
    if !report.memory.is_empty() {
        let _ = writeln!(
            s,
            "\n| method | training arrays | process peak RSS | train time |"
        );
        let _ = writeln!(s, "|---|---:|---:|---:|");
        for m in &report.memory {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} |",
                m.method,
                mib(m.training_arrays_bytes),
                m.peak_rss_bytes.map_or("-".to_owned(), mib),
                fmt_s(m.train_s)
            );
        }
    }
    if !report.not_measured.is_empty() {
        let _ = writeln!(s, "\nNot measured:\n");
        for n in &report.not_measured {
            let _ = writeln!(s, "- {n}");
        }
    }
    s
}

/// `bench perf`.
pub fn perf_command(args: &PerfArgs) -> anyhow::Result<()> {
    if let Some(out) = &args.out {
        if out.exists() && !out.is_dir() {
            anyhow::bail!("--out {} exists and is not a folder", out.display());
        }
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    }
    let report = measure(args)?;
    let table = markdown(&report);
    print!("{table}");
    if let Some(out) = &args.out {
        crate::run::write_json(&out.join(PERF_FILE), &report)?;
        crate::scenes_cmd::write_atomic(&out.join(PERF_TABLE_FILE), table.as_bytes())?;
    }
    Ok(())
}

/// Reads a `perf.json` (or a folder holding one); `None` when the file is not a perf file
/// (no `ggbench-perf` schema), so the caller can treat it as a results file.
pub fn read_perf(path: &Path) -> Result<Option<PerfReport>, String> {
    let file = if path.is_dir() {
        let f = path.join(PERF_FILE);
        if !f.is_file() {
            return Ok(None);
        }
        f
    } else {
        path.to_owned()
    };
    let Ok(text) = std::fs::read_to_string(&file) else {
        return Ok(None);
    };
    let Ok(value) = serde_json::from_str::<serde_json::Value>(&text) else {
        return Ok(None);
    };
    match value.get("schema").and_then(|s| s.as_str()) {
        Some(s) if s == PERF_SCHEMA => serde_json::from_value(value)
            .map(Some)
            .map_err(|e| format!("{}: not a {PERF_SCHEMA} file: {e}", file.display())),
        Some(s) if s.starts_with("ggbench-perf") => Err(format!(
            "{}: schema {s:?} is not {PERF_SCHEMA:?}, the schema this build writes; refusing to \
             compare",
            file.display()
        )),
        _ => Ok(None),
    }
}

/// The comparison of two perf reports: markdown and whether anything regressed.
pub struct PerfComparison {
    /// The report.
    pub markdown: String,
    /// Whether a time or a memory value grew beyond its tolerance.
    pub regressed: bool,
}

/// Compares two perf reports with the time tolerances of [`metrics::compare::Tolerances`]
/// (a median wall time, or a training-array account or peak RSS, regresses when it grows by
/// more than the relative tolerance and by more than the absolute floor; memory has no floor):
/// one row per measurement of either side, matched by key and label.
pub fn compare_perf(
    baseline: &PerfReport,
    new: &PerfReport,
    tol: &metrics::compare::Tolerances,
) -> PerfComparison {
    use std::fmt::Write as _;
    let mut s = String::new();
    let mut regressed = false;
    let _ = writeln!(
        s,
        "# bench compare (perf): {} ({}) against baseline {} ({})\n",
        new.preset, new.revision, baseline.preset, baseline.revision
    );
    if baseline.preset != new.preset || baseline.threads != new.threads {
        let _ = writeln!(
            s,
            "Note: preset {} / {} and threads {} / {} (baseline / new).\n",
            baseline.preset, new.preset, baseline.threads, new.threads
        );
    }
    let _ = writeln!(
        s,
        "Tolerance: {:+.0}% and at least {} s on times, {:+.0}% on memory.\n",
        100.0 * tol.time_relative,
        tol.time_floor_s,
        100.0 * tol.memory_relative
    );
    let _ = writeln!(s, "| key | what | baseline | new | ratio | verdict |");
    let _ = writeln!(s, "|---|---|---:|---:|---:|---|");
    let judge = |b: f64, n: f64, rel: f64, floor: f64| -> &'static str {
        if n > b * (1.0 + rel) && n - b > floor {
            "regressed"
        } else if n < b / (1.0 + rel) && b - n > floor {
            "improved"
        } else {
            "within tolerance"
        }
    };
    for t in &baseline.timings {
        match new.timing(&t.key, &t.label) {
            Some(n) => {
                let (b, v) = (t.wall_s.median, n.wall_s.median);
                let verdict = judge(b, v, tol.time_relative, tol.time_floor_s);
                regressed |= verdict == "regressed";
                let _ = writeln!(
                    s,
                    "| `{}` | {} | {} | {} | {:.2} | {verdict} |",
                    t.key,
                    t.label,
                    fmt_s(b),
                    fmt_s(v),
                    v / b.max(f64::MIN_POSITIVE)
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "| `{}` | {} | {} | - | - | not in the new report |",
                    t.key,
                    t.label,
                    fmt_s(t.wall_s.median)
                );
            }
        }
    }
    for n in &new.timings {
        if baseline.timing(&n.key, &n.label).is_none() {
            let _ = writeln!(
                s,
                "| `{}` | {} | - | {} | - | new |",
                n.key,
                n.label,
                fmt_s(n.wall_s.median)
            );
        }
    }
    for m in &baseline.memory {
        let Some(n) = new.memory.iter().find(|x| x.method == m.method) else {
            let _ = writeln!(
                s,
                "| memory | {} | {} | - | - | not in the new report |",
                m.method,
                mib(m.training_arrays_bytes)
            );
            continue;
        };
        let pairs = [
            (
                "training arrays",
                Some(m.training_arrays_bytes),
                Some(n.training_arrays_bytes),
            ),
            ("peak RSS", m.peak_rss_bytes, n.peak_rss_bytes),
        ];
        for (what, b, v) in pairs {
            if let (Some(b), Some(v)) = (b, v) {
                let verdict = judge(b as f64, v as f64, tol.memory_relative, 0.0);
                regressed |= verdict == "regressed";
                let _ = writeln!(
                    s,
                    "| memory | {} {what} | {} | {} | {:.2} | {verdict} |",
                    m.method,
                    mib(b),
                    mib(v),
                    v as f64 / (b as f64).max(1.0)
                );
            }
        }
    }
    let _ = writeln!(
        s,
        "\n{}",
        if regressed {
            "Result: REGRESSION (a time or memory value grew beyond its tolerance)."
        } else {
            "Result: no regression."
        }
    );
    PerfComparison {
        markdown: s,
        regressed,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args() -> PerfArgs {
        PerfArgs {
            preset: "smoke".into(),
            seed: 0,
            backend: "cpu".into(),
            gaussians: 3000,
            repeats: 1,
            skip: vec![
                Part::Iterations,
                Part::Reconstruction,
                Part::Query,
                Part::Stages,
                Part::Memory,
                Part::Protocol,
            ],
            out: None,
            methods: Vec::new(),
        }
    }

    #[test]
    fn the_cpu_is_timed_per_channel_set_with_the_evaluations_of_its_binned_tiles() {
        let r = measure(&args()).expect("perf");
        assert_eq!(r.schema, PERF_SCHEMA);
        assert_eq!(r.backends.len(), 1);
        assert!(r.evaluations > 0, "the field covers the image");
        for set in ["rgb+depth", "rgb+depth+normal", "latent-32"] {
            let label = format!("cpu {set}");
            let fw = r.timing("raster_forward_s", &label).expect("forward");
            let bw = r.timing("raster_backward_s", &label).expect("backward");
            assert!(fw.wall_s.median > 0.0 && bw.wall_s.median > 0.0);
            let evaluations = fw.evaluations.expect("evaluations");
            assert!(evaluations > 0);
            if set == "rgb+depth" {
                assert_eq!(evaluations, r.evaluations);
            }
            let expected = evaluations as f64 / fw.wall_s.median / 1e9;
            let got = fw.gevals_per_s.expect("rate");
            assert!(
                (got - expected).abs() <= 1e-9 * expected,
                "{got} {expected}"
            );
            assert_eq!(fw.samples, 1);
        }
        assert_eq!(r.not_measured.len(), 6, "every skipped part is listed");
        let t = markdown(&r);
        assert!(t.contains("`raster_forward_s` | cpu latent-32"), "{t}");
        let bad = PerfArgs {
            repeats: 0,
            ..args()
        };
        assert!(measure(&bad).is_err(), "zero repeats are refused");
    }

    #[test]
    fn spreads_take_the_lower_middle_and_the_extremes() {
        let s = Spread::of(&[3.0, 1.0, 2.0, 10.0]).expect("spread");
        assert_eq!((s.median, s.min, s.max), (2.0, 1.0, 10.0));
        assert!(Spread::of(&[]).is_none());
    }

    fn report(query_s: f64, rss: u64) -> PerfReport {
        let spread = |v| Spread {
            median: v,
            min: v,
            max: v,
        };
        PerfReport {
            schema: PERF_SCHEMA.into(),
            revision: "r".into(),
            preset: "smoke".into(),
            seed: 0,
            scene: "smoke-00".into(),
            threads: 2,
            repeats: 3,
            backends: vec!["cpu (cpu)".into()],
            gaussians: 1,
            evaluations: 1,
            timings: vec![Timing {
                key: "query_s".into(),
                label: "cpu ours 320x240".into(),
                wall_s: spread(query_s),
                cpu_s: None,
                samples: 3,
                gevals_per_s: None,
                evaluations: None,
            }],
            memory: vec![MethodMemory {
                method: "ours".into(),
                training_arrays_bytes: 100 << 20,
                peak_rss_bytes: Some(rss),
                train_s: 1.0,
            }],
            not_measured: Vec::new(),
        }
    }

    #[test]
    fn a_slower_time_or_a_larger_memory_beyond_the_tolerance_regresses() {
        let tol = metrics::compare::Tolerances::default();
        let base = report(0.1, 1 << 30);
        assert!(!compare_perf(&base, &base, &tol).regressed);
        // +40 %: inside the default +50 %.
        assert!(!compare_perf(&base, &report(0.14, 1 << 30), &tol).regressed);
        let slow = compare_perf(&base, &report(0.2, 1 << 30), &tol);
        assert!(slow.regressed, "{}", slow.markdown);
        assert!(slow.markdown.contains("| regressed |"), "{}", slow.markdown);
        let fat = compare_perf(&base, &report(0.1, 2 << 30), &tol);
        assert!(fat.regressed, "{}", fat.markdown);
        let faster = compare_perf(&base, &report(0.01, 1 << 30), &tol);
        assert!(!faster.regressed && faster.markdown.contains("improved"));
        // Below the absolute floor (0.01 s) a time never regresses.
        let tiny = report(0.001, 1 << 30);
        assert!(!compare_perf(&tiny, &report(0.005, 1 << 30), &tol).regressed);
    }

    #[test]
    fn perf_files_are_told_apart_from_results_files() {
        let dir = std::env::temp_dir().join(format!("ggbench-perf-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let perf = dir.join("perf.json");
        std::fs::write(&perf, serde_json::to_string(&report(0.1, 1)).unwrap()).unwrap();
        assert!(read_perf(&perf).unwrap().is_some());
        assert!(
            read_perf(&dir).unwrap().is_some(),
            "a folder with perf.json"
        );
        let results = dir.join("results.json");
        std::fs::write(&results, r#"{"schema": "ggbench-results/v1"}"#).unwrap();
        assert!(read_perf(&results).unwrap().is_none());
        let other = dir.join("old.json");
        std::fs::write(&other, r#"{"schema": "ggbench-perf/v0"}"#).unwrap();
        assert!(read_perf(&other).is_err(), "another perf schema is refused");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
