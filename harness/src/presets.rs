//! Scene presets: the adapter between `bench` and [`scenes::presets::Preset`].

use anyhow::Context as _;
use scenes::catalogue::Catalogue;
use scenes::generate::SceneGenConfig;
use scenes::presets::Preset;
use scenes::scene::Scene;

/// Preset names `bench scenes --preset` accepts, with a description, in registry order.
pub fn presets() -> Vec<(&'static str, &'static str)> {
    Preset::ALL
        .into_iter()
        .map(|p| (p.name(), p.description()))
        .collect()
}

/// The scenes of a preset for a run seed (default scene generation config).
pub fn scenes(preset: &str, seed: u64, catalogue: &Catalogue) -> anyhow::Result<Vec<Scene>> {
    let preset = Preset::from_name(preset)?;
    preset
        .generate(seed, &SceneGenConfig::default(), catalogue)
        .with_context(|| format!("generating preset {}", preset.name()))
}

/// The training and trial budget a preset sets before `--config` and the flags: `paper` keeps
/// every component's documented default (640 x 480, the reconstruction and feature iteration
/// counts of `grasper`, 3 grasp trials); `quick` and `smoke` trade quality for time so that the
/// whole run (every table) finishes in minutes (`quick`) or under a minute (`smoke`) on a
/// 2-core laptop. Their numbers are a pipeline check, not the paper's protocol.
///
/// | preset | resolution | geometry iterations | Gaussians | feature iterations | grasp trials | update iterations |
/// |---|---|---:|---:|---:|---:|---:|
/// | paper | 640 x 480 | 150 | 100 000 | 100 | 3 | 60 |
/// | quick | 320 x 240 | 100 | 40 000 | 60 | 1 | 40 |
/// | smoke | 320 x 240 | 40 | 20 000 | 30 | 1 | 20 |
///
/// Geometry and the update train at half the capture resolution for quick and smoke (160 x
/// 120, as the paper preset's quarter of 640 x 480), and their feature stage takes the
/// frozen-geometry latent path ([`grasper::features::LatentBackward::Contributions`]: the same
/// latents and gradients as the full rasterizer to float rounding, about 2x faster for `ours`
/// and 4x for the 512-d ablation, for somewhat more memory); the paper preset keeps the
/// default full-rasterizer path, which `results/baseline.json` was measured with.
pub fn apply_budget(preset: &str, c: &mut crate::config::BenchConfig) {
    let (resolution, geometry_iters, gaussians, feature_iters, trials, update_iters) = match preset
    {
        "quick" => ((320, 240), 100, 40_000, 60, 1, 40),
        "smoke" => ((320, 240), 40, 20_000, 30, 1, 20),
        _ => return,
    };
    c.resolution = crate::scenes_cmd::Resolution {
        width: resolution.0,
        height: resolution.1,
    };
    c.grasper.geometry.train_downsample = 2;
    c.grasper.geometry.iterations = geometry_iters;
    c.grasper.geometry.target_gaussians = gaussians;
    c.grasper.features.iterations = feature_iters;
    c.grasper.features.latent_backward = grasper::features::LatentBackward::Contributions;
    c.grasp_trials = trials;
    c.update.iterations = update_iters;
    c.update.train_downsample = 2;
}
