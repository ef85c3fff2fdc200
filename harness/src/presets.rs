//! Scene presets: the adapter between `bench` and [`scenes::presets::Preset`] (their
//! training budgets: [`crate::config::BenchConfig::apply_budget`]).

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

/// The scenes of a preset for a run seed: the default scene generation config with `clutter`
/// (in [0, 1], [`SceneGenConfig::clutter`]; 0 is the default).
pub fn scenes(
    preset: &str,
    seed: u64,
    clutter: f32,
    catalogue: &Catalogue,
) -> anyhow::Result<Vec<Scene>> {
    let preset = Preset::from_name(preset)?;
    let config = SceneGenConfig {
        clutter,
        ..SceneGenConfig::default()
    };
    preset
        .generate(seed, &config, catalogue)
        .with_context(|| format!("generating preset {}", preset.name()))
}
