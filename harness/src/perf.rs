//! `bench perf`: the rasterizer's throughput per backend, and the cost of one geometry
//! iteration at the paper preset's settings.
//!
//! Two workloads, each timed as the median of `--repeats` runs after one warm-up:
//!
//! - **Throughput**: a synthetic field of `--gaussians` (default 100k) random Gaussians 0.4 to
//!   1 m in front of a 640 x 480 D455 camera, 2 to 8 mm in scale; forward (RGB + depth) and
//!   backward per frame, and splat-pixel evaluations per second, counted as the CPU backend's
//!   binned tile-splat x tile-pixel pairs ([`splat::ForwardState::evaluations`]), the same work
//!   for every backend.
//! - **Geometry iteration**: the paper preset's first scene (seed 0, D455), its initial field
//!   (`grasper::geometry::initial_field`, default settings) and its first scan view at the
//!   training resolution; forward (RGB, depth, normal) plus backward, the rasterizer's part of one
//!   geometry iteration (losses and Adam are host code shared by every backend).
//!
//! Times are wall-clock on whatever else the machine runs; a wgpu time includes uploading the
//! field and reading the outputs back, which the current backend does at every call.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context as _;
use clap::Args;
use glam::Mat4;
use serde::Serialize;
use splat::{
    Backend, BackendChoice, BackendState, Camera, Channel, ChannelSet, GaussianField, Rasterizer,
    RenderOutput,
};

/// Arguments of `bench perf`.
#[derive(Debug, Args)]
pub struct PerfArgs {
    /// Backends to time: all (the CPU, and wgpu where built in and an adapter opens), cpu or
    /// wgpu.
    #[arg(long, default_value = "all", value_parser = ["all", "cpu", "wgpu"])]
    pub backend: String,
    /// Gaussians of the synthetic throughput field.
    #[arg(long, default_value_t = 100_000)]
    pub gaussians: usize,
    /// Timed repeats per measurement (the median is reported); at least 1.
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Skip the paper-scene geometry iteration (it captures the scene first, about 10 s).
    #[arg(long)]
    pub no_scene: bool,
    /// Also write the numbers as JSON to this file (atomically).
    #[arg(long, value_name = "FILE.json")]
    pub json: Option<PathBuf>,
}

/// One backend's numbers.
#[derive(Clone, Debug, Serialize)]
pub struct BackendPerf {
    /// `cpu` or `wgpu`.
    pub backend: String,
    /// The device (`cpu`, or the wgpu adapter).
    pub device: String,
    /// Median forward time of one 640 x 480 frame (ms).
    pub forward_ms: f64,
    /// Median backward time of one 640 x 480 frame (ms).
    pub backward_ms: f64,
    /// Forward splat-pixel evaluations per second (G/s).
    pub forward_gevals_per_s: f64,
    /// Backward splat-pixel evaluations per second (G/s).
    pub backward_gevals_per_s: f64,
    /// Median forward + backward of one paper-preset geometry view (ms), when measured.
    pub geometry_iteration_ms: Option<f64>,
}

/// Everything `bench perf` measured.
#[derive(Clone, Debug, Serialize)]
pub struct PerfReport {
    /// Gaussians of the throughput field.
    pub gaussians: usize,
    /// Splat-pixel evaluations of one throughput frame.
    pub evaluations: u64,
    /// Timed repeats per measurement.
    pub repeats: usize,
    /// CPU threads of the rayon pool.
    pub threads: usize,
    /// The paper scene's initial Gaussian count and training resolution, when measured.
    pub geometry_view: Option<(usize, u32, u32)>,
    /// Per backend.
    pub backends: Vec<BackendPerf>,
    /// Backends asked for that could not be opened, with the reason.
    pub unavailable: Vec<String>,
}

fn median_ms(repeats: usize, mut work: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<f64> {
    work()?;
    let mut times = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let t = Instant::now();
        work()?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

fn unit_grad(out: &RenderOutput) -> RenderOutput {
    let mut g = out.clone();
    for v in g
        .rgb
        .iter_mut()
        .chain(&mut g.depth)
        .chain(&mut g.normal)
        .chain(&mut g.alpha)
    {
        *v = 1e-3;
    }
    g
}

/// Forward and backward medians (ms) of `backend` on one view.
fn frame_ms(
    backend: &Backend,
    field: &GaussianField,
    cam: &Camera,
    channels: ChannelSet,
    repeats: usize,
) -> anyhow::Result<(f64, f64)> {
    let forward = median_ms(repeats, || {
        backend.forward(field, cam, channels)?;
        Ok(())
    })?;
    let (out, state): (RenderOutput, BackendState) = backend.forward(field, cam, channels)?;
    let grad = unit_grad(&out);
    let backward = median_ms(repeats, || {
        backend.backward(field, &state, &grad)?;
        Ok(())
    })?;
    Ok((forward, backward))
}

/// The paper preset's first scene: its initial field and first scan view at the training
/// resolution.
fn paper_view() -> anyhow::Result<(GaussianField, Camera)> {
    use scenes::camera::ViewRole;
    let catalogue = scenes::catalogue::Catalogue::standard();
    let (_, frames) = grasper::fixtures::capture_preset_scene(
        scenes::presets::Preset::Paper,
        0,
        0,
        (640, 480),
        scenes::sensor::SensorConfig::d455(),
        &catalogue,
    )?;
    let scans: Vec<&scenes::frame::Frame> = frames
        .iter()
        .filter(|f| f.camera.role == ViewRole::Scan)
        .collect();
    let config = grasper::geometry::GeometryConfig::default();
    let first = scans.first().context("the paper scene has no scan view")?;
    let view = grasper::frames::TrainView::new(first, config.train_downsample, config.max_depth_m)?;
    let field = grasper::geometry::initial_field(&scans, &config)?;
    Ok((field, view.camera))
}

/// Measures (see the module docs).
pub fn measure(args: &PerfArgs) -> anyhow::Result<PerfReport> {
    anyhow::ensure!(args.repeats >= 1, "--repeats must be at least 1");
    anyhow::ensure!(args.gaussians >= 1, "--gaussians must be at least 1");
    let mut backends = Vec::new();
    let mut unavailable = Vec::new();
    if args.backend != "wgpu" {
        backends.push(Backend::CPU);
    }
    if args.backend != "cpu" {
        match Backend::select(BackendChoice::Wgpu) {
            Ok(b) => backends.push(b),
            Err(e) if args.backend == "wgpu" => return Err(e).context("--backend wgpu"),
            Err(e) => unavailable.push(format!("wgpu: {e}")),
        }
    }
    let cam =
        Camera::from_world_from_camera(640, 480, [385.86, 385.38, 325.68, 243.56], Mat4::IDENTITY);
    let field = splat::field::throughput_field(args.gaussians, 0, &cam)?;
    let channels = ChannelSet::NONE.with(Channel::Rgb).with(Channel::Depth);
    let (_, cpu_state) = splat::raster::forward(
        &field,
        &cam,
        channels,
        splat::Pixels::Full,
        &splat::RasterConfig::default(),
    )?;
    let evaluations = cpu_state.evaluations();
    let scene = if args.no_scene {
        None
    } else {
        Some(paper_view().context("capturing the paper scene for the geometry iteration")?)
    };
    let geometry_channels = ChannelSet::of(&[Channel::Rgb, Channel::Depth, Channel::Normal]);
    let mut rows = Vec::new();
    for backend in &backends {
        eprintln!(
            "bench perf: timing {} ({})",
            backend.name(),
            backend.device_name()
        );
        let (forward_ms, backward_ms) = frame_ms(backend, &field, &cam, channels, args.repeats)?;
        let geometry_iteration_ms = match &scene {
            Some((f, c)) => {
                let (fw, bw) = frame_ms(backend, f, c, geometry_channels, args.repeats)?;
                Some(fw + bw)
            }
            None => None,
        };
        let rate = |ms: f64| evaluations as f64 / (ms * 1e-3) / 1e9;
        rows.push(BackendPerf {
            backend: backend.name().to_owned(),
            device: backend.device_name(),
            forward_ms,
            backward_ms,
            forward_gevals_per_s: rate(forward_ms),
            backward_gevals_per_s: rate(backward_ms),
            geometry_iteration_ms,
        });
    }
    Ok(PerfReport {
        gaussians: args.gaussians,
        evaluations,
        repeats: args.repeats,
        threads: rayon::current_num_threads(),
        geometry_view: scene.as_ref().map(|(f, c)| (f.len(), c.width, c.height)),
        backends: rows,
        unavailable,
    })
}

/// The report as a plain-text table.
pub fn text(report: &PerfReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "bench perf: {} Gaussians at 640 x 480 (RGB + depth), {:.2} G splat-pixel evaluations \
         per frame; median of {} after a warm-up; {} CPU threads",
        report.gaussians,
        report.evaluations as f64 / 1e9,
        report.repeats,
        report.threads
    );
    let geometry = report.geometry_view.map(|(n, w, h)| {
        format!("paper geometry view ms ({n} Gaussians, {w} x {h}, RGB + depth + normal)")
    });
    let _ = writeln!(
        s,
        "  {:<7} {:<44} {:>11} {:>12} {:>10} {:>11}  {}",
        "backend",
        "device",
        "forward ms",
        "backward ms",
        "fwd G/s",
        "bwd G/s",
        geometry.as_deref().unwrap_or("")
    );
    for b in &report.backends {
        let _ = writeln!(
            s,
            "  {:<7} {:<44} {:>11.1} {:>12.1} {:>10.3} {:>11.3}  {}",
            b.backend,
            b.device,
            b.forward_ms,
            b.backward_ms,
            b.forward_gevals_per_s,
            b.backward_gevals_per_s,
            b.geometry_iteration_ms
                .map_or(String::new(), |ms| format!("{ms:.1}"))
        );
    }
    for u in &report.unavailable {
        let _ = writeln!(s, "  not timed: {u}");
    }
    s
}

/// `bench perf`.
pub fn perf_command(args: &PerfArgs) -> anyhow::Result<()> {
    let report = measure(args)?;
    print!("{}", text(&report));
    if let Some(path) = &args.json {
        crate::run::write_json(path, &report)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cpu_is_timed_with_the_evaluations_of_its_binned_tiles() {
        let args = PerfArgs {
            backend: "cpu".into(),
            gaussians: 3000,
            repeats: 1,
            no_scene: true,
            json: None,
        };
        let r = measure(&args).expect("perf");
        assert_eq!(r.backends.len(), 1);
        let cpu = &r.backends[0];
        assert_eq!(cpu.backend, "cpu");
        assert!(r.evaluations > 0, "the field covers the image");
        assert!(cpu.forward_ms > 0.0 && cpu.backward_ms > 0.0);
        let expected = r.evaluations as f64 / (cpu.forward_ms * 1e-3) / 1e9;
        assert!((cpu.forward_gevals_per_s - expected).abs() <= 1e-9 * expected);
        assert!(cpu.geometry_iteration_ms.is_none(), "--no-scene");
        let t = text(&r);
        assert!(
            t.contains("3000 Gaussians") && t.contains("\n  cpu "),
            "{t}"
        );
        let bad = PerfArgs { repeats: 0, ..args };
        assert!(measure(&bad).is_err(), "zero repeats are refused");
    }
}
