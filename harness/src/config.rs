//! The resolved configuration of a run: defaults, then the `--config` TOML file, then the
//! command-line flags. Its hash decides whether an existing run folder can be resumed.

use std::collections::BTreeMap;
use std::path::Path;
use std::str::FromStr;

use anyhow::{Context as _, bail};
use metrics::BootstrapConfig;
use perception::Models2dConfig;
use scenes::rig::SCAN_VIEWS;
use scenes::sensor::SensorConfig;
use serde::{Deserialize, Serialize};

use grasper::eval::Table1Config;
use grasper::features::{FeatureVariant, Supervision};
use grasper::method::{Method, MethodContext, MethodRegistry};
use splat::{BackendChoice, DeviceFailure};

use crate::capture::Resolution;
use crate::registry::{self, Ablation, ComponentState, TableId};

/// Default preset of `bench run`.
pub const DEFAULT_PRESET: &str = "paper";

/// The parameters that decide a run's results (everything but threads, output folder,
/// shard and machine). Hashed into `config_hash`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchConfig {
    /// Preset name (default: `paper`).
    pub preset: String,
    /// Run seed of scene generation, rig jitter, sensor noise and 2D-model errors (default: 0).
    pub seed: u64,
    /// Scenes to run, by name, in preset order (default: empty = every scene of the preset).
    pub scenes: Vec<String>,
    /// Scan views the stages use (the first N of the rig's 16; 2D statistics included),
    /// 1..=16 (default: 16).
    pub views: u32,
    /// Image size of every view (default: 640x480).
    pub resolution: Resolution,
    /// Tables requested, in order (default: 1, 2, 3).
    pub tables: Vec<TableId>,
    /// Method ids requested, in registry order (default: every method of the requested tables).
    pub methods: Vec<String>,
    /// Every ablation's state (default: all enabled; `--ablate NAME` ablates one).
    pub ablations: BTreeMap<Ablation, ComponentState>,
    /// Sensor model (default: D455).
    pub sensor: SensorConfig,
    /// Simulated 2D models (default: their documented error models).
    pub models_2d: Models2dConfig,
    /// Bootstrap of the tables' CIs (default: B = 2000, 95%, seed 0).
    pub bootstrap: BootstrapConfig,
    /// Reconstruction, feature distillation and query (default: `grasper`'s documented
    /// defaults; the ablations are applied on top, see [`BenchConfig::grasper_config`]).
    pub grasper: Table1Config,
    /// Grasp proposals (default: `grasp`'s documented defaults).
    pub proposals: grasp::ProposalConfig,
    /// The normal-guided filter (default: theta_thre 90 degrees, fallback on the proposal
    /// score order; see `grasp::FilterConfig`).
    pub filter: grasp::FilterConfig,
    /// Grasp execution on the simulated UR5 (default: `robots`' documented settings).
    pub execution: robots::ExecConfig,
    /// Grasp trials per graspable object in Table II (default: 3, the paper).
    pub grasp_trials: u32,
    /// What differs between the grasp trials of one object (default: `proposal-seed`).
    pub trial_variation: TrialVariation,
    /// The Table III scene update (default: `grasper::update::UpdateConfig`'s documented
    /// defaults: 60 fine-tuning iterations at 160 x 120 on the 5 update views).
    pub update: grasper::update::UpdateConfig,
    /// The rasterizer backend (default: `auto`, the GPU backend where one is built in and a
    /// hardware adapter is found, else the CPU; recorded only when not the default, and never
    /// part of the hash: backends agree to float tolerance).
    #[serde(default, skip_serializing_if = "is_default_backend")]
    pub backend: BackendChoice,
    /// What the wgpu backend does when its device is lost or out of memory during a run
    /// (default: `fail`, the field or stage that hit it fails on that scene with the reason
    /// and the scene goes on; after a loss the later scenes are left unfinished for a rerun;
    /// `cpu`: the call is redone on the CPU rasterizer, a training that
    /// lost its device state restarts there, and the rest of the run renders on the CPU).
    /// Recorded only when not the default, never part of the hash (as `backend`).
    #[serde(default, skip_serializing_if = "is_default_device_failure")]
    pub device_failure: DeviceFailure,
    /// The physics engine(s) of the grasp trials (default: `rapier`; recorded only when not
    /// the default, so it changes the hash only then).
    #[serde(default, skip_serializing_if = "PhysicsChoice::is_default")]
    pub physics: PhysicsChoice,
    /// One scalar on every sensor error term (`scenes::sensor::SensorConfig::with_noise_scale`
    /// of `sensor`): 0 = no noise or dropouts, 1 = `sensor` as configured, 2 = twice its
    /// errors; in [0, [`MAX_SENSOR_NOISE_SCALE`]] (default: 1; recorded only when not 1, so
    /// it changes the hash only then). The sweep key `sensor_noise_scale`.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub sensor_noise_scale: f32,
    /// One scalar on every simulated 2D-model error term
    /// (`perception::Models2dConfig::with_error_scale` of `models_2d`): 0 = ideal models, 1 =
    /// `models_2d` as configured, 2 = twice their errors; in [0, [`MAX_MODEL_ERROR_SCALE`]]
    /// (default: 1; recorded only when not 1). The sweep key `model_error_scale`.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub model_error_scale: f32,
    /// Scene clutter in [0, 1] (`scenes::generate::SceneGenConfig::clutter`): 0 keeps the
    /// objects 2 cm apart, uniformly over the reachable area; towards 1 they may touch and
    /// are drawn next to each other in tight groups (default: 0; recorded only when not 0).
    /// The sweep key `clutter`.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub clutter: f32,
}

/// Largest `sensor_noise_scale` (8 times the D455's errors: every dropout fraction is 1 and the
/// grazing limit 10 degrees well before it).
pub const MAX_SENSOR_NOISE_SCALE: f32 = 8.0;
/// Largest `model_error_scale` (4 times the documented errors: every probability is clamped
/// at 1 or its cap well before it).
pub const MAX_MODEL_ERROR_SCALE: f32 = 4.0;

fn one() -> f32 {
    1.0
}

fn is_one(x: &f32) -> bool {
    *x == 1.0
}

fn is_zero(x: &f32) -> bool {
    *x == 0.0
}

fn is_default_backend(b: &BackendChoice) -> bool {
    *b == BackendChoice::default()
}

fn is_default_device_failure(p: &DeviceFailure) -> bool {
    *p == DeviceFailure::default()
}

/// Which physics engine simulates the grasp trials of Tables II and III (`--physics`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PhysicsChoice {
    /// rapier only (default).
    #[default]
    Rapier,
    /// MuJoCo only (a build with the `mujoco` feature).
    Mujoco,
    /// Every trial in rapier and in MuJoCo from the identical plan; Table II gets a row per
    /// engine and the `physics_agreement` rows (a build with the `mujoco` feature). Table III's
    /// scene update follows rapier's pick-and-place.
    Both,
}

impl PhysicsChoice {
    /// Every choice, in `--physics` order.
    pub const ALL: [PhysicsChoice; 3] = [Self::Rapier, Self::Mujoco, Self::Both];

    /// The kebab-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Rapier => "rapier",
            Self::Mujoco => "mujoco",
            Self::Both => "both",
        }
    }

    /// Parses a `--physics` value.
    pub fn from_name(name: &str) -> anyhow::Result<Self> {
        Self::ALL
            .into_iter()
            .find(|c| c.name() == name.trim())
            .ok_or_else(|| anyhow::anyhow!("unknown physics {name:?}; valid: rapier, mujoco, both"))
    }

    fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// The engines of each trial, the one whose outcome drives the run (the scene update of
    /// Table III) first; refused in one line, before any work, when this build lacks MuJoCo or
    /// the library loaded is not the version it binds.
    pub fn engines(self) -> anyhow::Result<Vec<robots::PhysicsBackend>> {
        use robots::PhysicsBackend;
        let engines = match self {
            Self::Rapier => vec![PhysicsBackend::Rapier],
            #[cfg(feature = "mujoco")]
            Self::Mujoco => vec![PhysicsBackend::Mujoco],
            #[cfg(feature = "mujoco")]
            Self::Both => vec![PhysicsBackend::Rapier, PhysicsBackend::Mujoco],
            #[cfg(not(feature = "mujoco"))]
            Self::Mujoco | Self::Both => bail!(
                "--physics {} needs the MuJoCo engine, which this build lacks: run scripts/install-mujoco.sh, then build with `cargo build --release -p harness --features mujoco`",
                self.name()
            ),
        };
        for e in &engines {
            e.check_available()
                .map_err(|why| anyhow::anyhow!("--physics {}: {why}", self.name()))?;
        }
        Ok(engines)
    }

    /// Whether trial records carry their engine (every choice but the default).
    pub fn records_engine(self) -> bool {
        self != Self::Rapier
    }
}

/// What differs between the Table II grasp trials of one object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrialVariation {
    /// Every trial uses the run's capture and the fields trained on it (Table I's); the grasp
    /// proposals are sampled with a new seed per trial (default). The paper's three real
    /// attempts differ by the detector's sampling and the robot's execution; the simulation has
    /// no execution noise, so the sampling is what varies.
    #[default]
    ProposalSeed,
    /// Trial t > 0 re-captures the scene with new sensor noise and new 2D-model noise and
    /// retrains the field methods on it (about 3x the stage's time on the field methods).
    Recapture,
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            preset: DEFAULT_PRESET.into(),
            seed: 0,
            scenes: Vec::new(),
            views: SCAN_VIEWS as u32,
            resolution: Resolution::default(),
            tables: TableId::ALL.to_vec(),
            methods: Vec::new(),
            ablations: Ablation::ALL
                .into_iter()
                .map(|a| (a, ComponentState::Enabled))
                .collect(),
            sensor: SensorConfig::d455(),
            models_2d: Models2dConfig::default(),
            bootstrap: BootstrapConfig::default(),
            grasper: Table1Config::default(),
            proposals: grasp::ProposalConfig::default(),
            filter: grasp::FilterConfig::default(),
            execution: robots::ExecConfig::default(),
            grasp_trials: 3,
            trial_variation: TrialVariation::default(),
            update: grasper::update::UpdateConfig::default(),
            backend: BackendChoice::default(),
            device_failure: DeviceFailure::default(),
            physics: PhysicsChoice::default(),
            sensor_noise_scale: 1.0,
            model_error_scale: 1.0,
            clutter: 0.0,
        }
    }
}

impl BenchConfig {
    /// The defaults with `preset` and its training budget
    /// ([`crate::presets::apply_budget`]).
    pub fn for_preset(preset: &str) -> Self {
        let mut c = Self {
            preset: preset.to_owned(),
            ..Self::default()
        };
        c.apply_budget(preset);
        c
    }

    /// The training and trial budget a preset sets before `--config` and the flags: `paper`
    /// keeps every component's documented default (640 x 480, the reconstruction and feature
    /// iteration counts of `grasper`, 3 grasp trials); `quick` and `smoke` trade quality for
    /// time so that the whole run (every table) finishes in minutes (`quick`) or under a
    /// minute (`smoke`) on a 2-core laptop. Presets differ in scenes, capture resolution and
    /// grasp trials, never in training: every field trains to its plateau (each stage's
    /// `convergence` rule) whatever the preset.
    ///
    /// | preset | scenes | capture | training resolution | grasp trials |
    /// |---|---:|---|---|---:|
    /// | paper | 10 | 640 x 480 | 160 x 120 | 3 |
    /// | quick | 3 | 320 x 240 | 160 x 120 | 1 |
    /// | smoke | 1 | 320 x 240 | 160 x 120 | 1 |
    ///
    /// Geometry and the update train at half the capture resolution for quick and smoke (160
    /// x 120, as the paper preset's quarter of 640 x 480), and their feature stage takes the
    /// frozen-geometry latent path ([`grasper::features::LatentBackward::Contributions`]: the
    /// same latents and gradients as the full rasterizer to float rounding, about 2x faster
    /// for `ours` and 4x for the 512-d ablation, for somewhat more memory).
    pub fn apply_budget(&mut self, preset: &str) {
        let (resolution, trials) = match preset {
            "quick" | "smoke" => ((320, 240), 1),
            _ => return,
        };
        self.resolution = Resolution {
            width: resolution.0,
            height: resolution.1,
        };
        // The same 160 x 120 training resolution as the paper preset's 640 x 480 / 4, so the
        // fields are sized and trained alike; every training runs to its plateau.
        self.grasper.geometry.train_downsample = 2;
        self.grasper.features.latent_backward = grasper::features::LatentBackward::Contributions;
        self.grasp_trials = trials;
        self.update.train_downsample = 2;
    }

    /// One line on what `preset` captures and trains (for `bench list`).
    pub fn budget_line(preset: &str) -> String {
        let mut c = Self::default();
        c.apply_budget(preset);
        let d = c.grasper.geometry.train_downsample.max(1);
        format!(
            "capture {}x{}, training {}x{}, {} grasp trial(s) per object; every field trains \
             to its plateau",
            c.resolution.width,
            c.resolution.height,
            c.resolution.width / d,
            c.resolution.height / d,
            c.grasp_trials,
        )
    }

    /// The grasper configuration of a run: `grasper` with the ablations applied
    /// (`depth-loss`/`normal-loss`: geometry weights 0; `contrastive`: weight and pairs 0;
    /// `sam-prior`: fixed-patch supervision; `distill-module`: `ours` trains the 512-d
    /// variant).
    pub fn grasper_config(&self) -> Table1Config {
        let mut c = self.grasper.clone();
        if self.is_ablated(Ablation::DepthLoss) {
            c.geometry.depth_weight = 0.0;
        }
        if self.is_ablated(Ablation::NormalLoss) {
            c.geometry.normal_weight = 0.0;
        }
        if self.is_ablated(Ablation::Contrastive) {
            // No pairs are drawn at all, so the recorded contrastive loss is 0 (the
            // distillation pixels stay as configured; the `ours-no-contrastive` row gives it
            // the pair pixels).
            c.features.contrastive_weight = 0.0;
            c.features.contrastive_pairs = 0;
        }
        if self.is_ablated(Ablation::SamPrior) {
            c.features.supervision = Supervision::FixedPatches;
        }
        c.ours_variant = self.ours_variant();
        c
    }

    /// The feature variant that trains the `ours` rows of every table: `ours`, or
    /// `ours-no-distill-module` when `distill-module` is ablated (otherwise the configured
    /// `grasper.ours_variant`).
    pub fn ours_variant(&self) -> FeatureVariant {
        if self.is_ablated(Ablation::DistillModule) {
            FeatureVariant::OursNoDistillModule
        } else {
            self.grasper.ours_variant
        }
    }

    /// The method context of a run under `grasper` (see [`Self::grasper_config`]).
    pub fn method_context<'a>(&self, grasper: &'a Table1Config) -> MethodContext<'a> {
        MethodContext {
            config: grasper,
            normal_filter: self
                .ablations
                .get(&Ablation::NormalFilter)
                .copied()
                .unwrap_or_default(),
        }
    }

    /// Whether `ablation` is switched off.
    pub fn is_ablated(&self, ablation: Ablation) -> bool {
        self.ablations.get(&ablation) == Some(&ComponentState::Ablated)
    }

    /// The requested methods of a table, in `registry`'s row order.
    pub fn methods_of<'r>(
        &self,
        registry: &'r MethodRegistry,
        table: TableId,
    ) -> Vec<&'r std::sync::Arc<dyn Method>> {
        if !self.tables.contains(&table) {
            return Vec::new();
        }
        registry
            .rows(table)
            .into_iter()
            .filter(|m| self.methods.iter().any(|x| x == m.id()))
            .collect()
    }

    /// The sensor the run captures with: `sensor` with its error terms scaled by
    /// `sensor_noise_scale`.
    pub fn effective_sensor(&self) -> SensorConfig {
        if self.sensor_noise_scale == 1.0 {
            self.sensor.clone()
        } else {
            self.sensor.with_noise_scale(self.sensor_noise_scale)
        }
    }

    /// The simulated 2D models of the run: `models_2d` with their error terms scaled by
    /// `model_error_scale`.
    pub fn effective_models_2d(&self) -> Models2dConfig {
        if self.model_error_scale == 1.0 {
            self.models_2d.clone()
        } else {
            self.models_2d.with_error_scale(self.model_error_scale)
        }
    }

    /// [`Self::resolve_with`] the built-in methods.
    pub fn resolve(self) -> anyhow::Result<Self> {
        self.resolve_with(&MethodRegistry::builtin())
    }

    /// Checks names and ranges against `registry` and the ablations and presets; fills
    /// `methods` with every method of the requested tables when empty; sorts tables and
    /// methods into registry order; then checks every section and the table/method
    /// combination ([`Self::validate`]), so a bad configuration is refused before any work.
    pub fn resolve_with(mut self, registry: &MethodRegistry) -> anyhow::Result<Self> {
        registry::check_preset(&self.preset)?;
        if !(1..=SCAN_VIEWS as u32).contains(&self.views) {
            bail!(
                "views {} out of range: the rig has {SCAN_VIEWS} scan views (1..={SCAN_VIEWS})",
                self.views
            );
        }
        if self.tables.is_empty() {
            bail!("no tables requested; valid tables: 1, 2, 3");
        }
        self.tables.sort_unstable();
        self.tables.dedup();
        for m in &self.methods {
            registry.check(m).map_err(|_| unknown_method(m, registry))?;
        }
        if self.methods.is_empty() {
            self.methods = registry
                .ids()
                .into_iter()
                .filter(|m| self.tables.iter().any(|t| registry.row_ids(*t).contains(m)))
                .map(str::to_owned)
                .collect();
        } else {
            self.methods = registry
                .ids()
                .into_iter()
                .filter(|m| self.methods.iter().any(|x| x == m))
                .map(str::to_owned)
                .collect();
        }
        for a in Ablation::ALL {
            self.ablations.entry(a).or_insert(ComponentState::Enabled);
        }
        self.validate(registry)?;
        self.physics.engines()?;
        Ok(self)
    }

    /// Stable hash (FNV-1a 64, hex) of this configuration and the stage list: runs with equal
    /// hashes produce the same results.
    pub fn hash(&self, stages: &[String]) -> anyhow::Result<String> {
        // The backend is left out: backends agree to float tolerance (issue 22), so a run's
        // identity, and whether a folder may be resumed, does not depend on it.
        let mut hashed = self.clone();
        hashed.backend = BackendChoice::default();
        hashed.device_failure = DeviceFailure::default();
        let text = serde_json::to_string(&(&hashed, stages)).context("serialising the config")?;
        Ok(format!("{:016x}", metrics::stats::stable_hash(&text)))
    }
}

/// The one-line refusal of an unknown method id, with every registered id.
fn unknown_method(name: &str, registry: &MethodRegistry) -> anyhow::Error {
    anyhow::anyhow!(
        "unknown method {name:?}; valid methods: {}",
        registry.ids().join(", ")
    )
}

/// `--shard I/N`: the scenes whose preset position p (0-based) has p mod N = I - 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, 1..=count.
    pub index: u32,
    /// Number of shards.
    pub count: u32,
}

impl Shard {
    /// Whether the scene at position `p` (0-based, among the run's scenes) is in this shard.
    pub fn contains(&self, p: usize) -> bool {
        p % self.count as usize == (self.index - 1) as usize
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = || format!("expected I/N with 1 <= I <= N (e.g. 2/4), got {s:?}");
        let (i, n) = s.split_once('/').ok_or_else(err)?;
        let index: u32 = i.trim().parse().map_err(|_| err())?;
        let count: u32 = n.trim().parse().map_err(|_| err())?;
        if index == 0 || index > count {
            return Err(err());
        }
        Ok(Self { index, count })
    }
}

/// The `--config FILE` TOML: any of these keys; unknown keys (at any depth) are refused. A
/// section (`[grasper.geometry]`, `[execution]`, ...) changes only the keys it names: the rest
/// keep the values they had (the preset's budget, else the documented defaults).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigFile {
    /// The file as parsed (for merging sections key by key).
    #[serde(skip)]
    pub raw: toml::Table,
    /// Preset name.
    pub preset: Option<String>,
    /// Run seed.
    pub seed: Option<u64>,
    /// Scene names.
    pub scenes: Option<Vec<String>>,
    /// Scan views used.
    pub views: Option<u32>,
    /// Image size "WxH".
    pub resolution: Option<String>,
    /// Tables (numbers).
    pub tables: Option<Vec<u8>>,
    /// Method ids.
    pub methods: Option<Vec<String>>,
    /// Ablation names.
    pub ablate: Option<Vec<String>>,
    /// Threads of the rayon pool.
    pub threads: Option<u16>,
    /// Sensor configuration (any fields of `scenes::sensor::SensorConfig`; the rest D455).
    pub sensor: Option<SensorConfig>,
    /// 2D-model configuration (any fields of `perception::Models2dConfig`).
    pub models_2d: Option<Models2dConfig>,
    /// Bootstrap settings (`resamples`, `confidence`, `seed`).
    pub bootstrap: Option<BootstrapConfig>,
    /// Reconstruction / features / query settings (any fields of `Table1Config`).
    pub grasper: Option<Table1Config>,
    /// Grasp-proposal settings (any fields of `grasp::ProposalConfig`).
    pub proposals: Option<grasp::ProposalConfig>,
    /// Normal-filter settings (any fields of `grasp::FilterConfig`).
    pub filter: Option<grasp::FilterConfig>,
    /// Execution settings (any fields of `robots::ExecConfig`).
    pub execution: Option<robots::ExecConfig>,
    /// Grasp trials per object (Table II).
    pub grasp_trials: Option<u32>,
    /// What differs between grasp trials (`proposal-seed` or `recapture`).
    pub trial_variation: Option<TrialVariation>,
    /// Scene-update settings (any fields of `grasper::update::UpdateConfig`).
    pub update: Option<grasper::update::UpdateConfig>,
    /// Rasterizer backend (`auto`, `cpu` or `wgpu`).
    pub backend: Option<BackendChoice>,
    /// What the wgpu backend does when its device fails (`fail` or `cpu`).
    pub device_failure: Option<DeviceFailure>,
    /// Physics engine(s) of the grasp trials (`rapier`, `mujoco` or `both`).
    pub physics: Option<PhysicsChoice>,
    /// Scale of every sensor error term (0 = none, 1 = as configured).
    pub sensor_noise_scale: Option<f32>,
    /// Scale of every simulated 2D-model error term (0 = ideal models, 1 = as configured).
    pub model_error_scale: Option<f32>,
    /// Scene clutter in [0, 1].
    pub clutter: Option<f32>,
    /// The `[sweep]` section of `bench sweep` (refused by `bench run`).
    pub sweep: Option<SweepSection>,
}

/// The `[sweep]` section of a `bench sweep --config` file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSection {
    /// One or two swept keys, each as on the command line: `vary = ["views=4,8,12,16"]`.
    pub vary: Vec<String>,
}

/// The first key of `input` (dotted path) that `known` lacks.
fn unknown_key(
    input: &serde_json::Value,
    known: &serde_json::Value,
    prefix: &str,
) -> Option<String> {
    let (serde_json::Value::Object(i), serde_json::Value::Object(k)) = (input, known) else {
        return None;
    };
    for (key, value) in i {
        let path = if prefix.is_empty() {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        match k.get(key) {
            None => return Some(path),
            Some(kv) => {
                if let Some(p) = unknown_key(value, kv, &path) {
                    return Some(p);
                }
            }
        }
    }
    None
}

/// The first float of `table` (dotted path) that is NaN or infinite, with its text.
fn non_finite(table: &toml::Table, prefix: &str) -> Option<(String, String)> {
    fn walk(v: &toml::Value, path: &str) -> Option<(String, String)> {
        match v {
            toml::Value::Float(f) if !f.is_finite() => Some((path.to_owned(), f.to_string())),
            toml::Value::Table(t) => non_finite(t, path),
            toml::Value::Array(a) => a
                .iter()
                .enumerate()
                .find_map(|(i, x)| walk(x, &format!("{path}[{i}]"))),
            _ => None,
        }
    }
    table.iter().find_map(|(k, v)| {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        walk(v, &path)
    })
}

/// The dotted key whose value starts at byte `offset` of the TOML `text` (the last
/// `[table]` header above it plus the key of its line), and the line number (1-based).
fn key_at(text: &str, offset: usize) -> Option<(String, usize)> {
    let mut header = String::new();
    let mut start = 0;
    for (n, line) in text.split_inclusive('\n').enumerate() {
        let end = start + line.len();
        let t = line.trim();
        if t.starts_with('[') && offset >= end {
            header = t.trim_matches(|c| c == '[' || c == ']').trim().to_owned();
        }
        if (start..end).contains(&offset) {
            let key = t.split_once('=')?.0.trim().trim_matches('"');
            let full = if header.is_empty() || t.starts_with('[') {
                key.to_owned()
            } else {
                format!("{header}.{key}")
            };
            return Some((full, n + 1));
        }
        start = end;
    }
    None
}

impl ConfigFile {
    /// Reads and checks a TOML config file.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read config file {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("config file {}", path.display()))
    }

    /// Parses TOML text, refusing unknown keys by their dotted path, and non-finite numbers
    /// (`nan`, `inf`) and values of the wrong type naming their key.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let table: toml::Table =
            toml::from_str(text).map_err(|e| anyhow::anyhow!("{}", e.message()))?;
        if let Some((key, v)) = non_finite(&table, "") {
            bail!("`{key} = {v}`: not a finite number");
        }
        let parsed: ConfigFile = toml::from_str(text).map_err(|e: toml::de::Error| {
            match e.span().and_then(|span| key_at(text, span.start)) {
                Some((key, line)) => anyhow::anyhow!("`{key}` (line {line}): {}", e.message()),
                None => anyhow::anyhow!("{}", e.message()),
            }
        })?;
        let input = serde_json::to_value(&table)?;
        let mut known = serde_json::to_value(&parsed)?;
        // `execution.mujoco` is left out of the serialised ExecConfig when it is the default
        // (so that config_hash stays as before the MuJoCo engine); it is a known key all the same.
        if let (Some(e), Some(obj)) = (
            &parsed.execution,
            known.get_mut("execution").and_then(|v| v.as_object_mut()),
        ) {
            obj.insert("mujoco".into(), serde_json::to_value(&e.mujoco)?);
        }
        if let Some(key) = unknown_key(&input, &known, "") {
            bail!("unknown key `{key}`");
        }
        Ok(Self {
            raw: table,
            ..parsed
        })
    }

    /// Applies the file's keys over `c`.
    pub fn apply(&self, c: &mut BenchConfig) -> anyhow::Result<()> {
        if let Some(v) = &self.preset {
            c.preset = v.clone();
        }
        if let Some(v) = self.seed {
            c.seed = v;
        }
        if let Some(v) = &self.scenes {
            c.scenes = v.clone();
        }
        if let Some(v) = self.views {
            c.views = v;
        }
        if let Some(v) = &self.resolution {
            c.resolution = v
                .parse()
                .map_err(|e: String| anyhow::anyhow!("resolution: {e}"))?;
        }
        if let Some(v) = &self.tables {
            c.tables = v
                .iter()
                .map(|t| registry::parse_table(&t.to_string()))
                .collect::<anyhow::Result<_>>()?;
        }
        if let Some(v) = &self.methods {
            c.methods = v.clone();
        }
        if let Some(v) = &self.ablate {
            set_ablations(c, v)?;
        }
        if let Some(v) = &self.sensor {
            merge_section(&mut c.sensor, self.raw.get("sensor"), v, "sensor")?;
        }
        if let Some(v) = &self.models_2d {
            merge_section(&mut c.models_2d, self.raw.get("models_2d"), v, "models_2d")?;
        }
        if let Some(v) = &self.bootstrap {
            merge_section(&mut c.bootstrap, self.raw.get("bootstrap"), v, "bootstrap")?;
        }
        if let Some(v) = &self.grasper {
            merge_section(&mut c.grasper, self.raw.get("grasper"), v, "grasper")?;
        }
        if let Some(v) = &self.proposals {
            merge_section(&mut c.proposals, self.raw.get("proposals"), v, "proposals")?;
        }
        if let Some(v) = &self.filter {
            merge_section(&mut c.filter, self.raw.get("filter"), v, "filter")?;
        }
        if let Some(v) = &self.execution {
            merge_section(&mut c.execution, self.raw.get("execution"), v, "execution")?;
        }
        if let Some(v) = self.grasp_trials {
            c.grasp_trials = v;
        }
        if let Some(v) = self.trial_variation {
            c.trial_variation = v;
        }
        if let Some(v) = &self.update {
            merge_section(&mut c.update, self.raw.get("update"), v, "update")?;
        }
        if let Some(v) = self.backend {
            c.backend = v;
        }
        if let Some(v) = self.device_failure {
            c.device_failure = v;
        }
        if let Some(v) = self.physics {
            c.physics = v;
        }
        if let Some(v) = self.sensor_noise_scale {
            c.sensor_noise_scale = v;
        }
        if let Some(v) = self.model_error_scale {
            c.model_error_scale = v;
        }
        if let Some(v) = self.clutter {
            c.clutter = v;
        }
        Ok(())
    }
}

/// Sets `target` to the file's section: only the keys the file names (`raw`, at any depth)
/// replace `target`'s values; without the raw text (a `ConfigFile` built in code) the parsed
/// section `parsed` replaces `target` whole.
fn merge_section<T: Serialize + serde::de::DeserializeOwned + Clone>(
    target: &mut T,
    raw: Option<&toml::Value>,
    parsed: &T,
    name: &str,
) -> anyhow::Result<()> {
    let Some(raw) = raw else {
        *target = parsed.clone();
        return Ok(());
    };
    fn merge(into: &mut serde_json::Value, patch: &serde_json::Value) {
        match (into, patch) {
            (serde_json::Value::Object(a), serde_json::Value::Object(b)) => {
                for (k, v) in b {
                    match a.get_mut(k) {
                        Some(slot) => merge(slot, v),
                        None => {
                            a.insert(k.clone(), v.clone());
                        }
                    }
                }
            }
            (slot, v) => *slot = v.clone(),
        }
    }
    let mut current = serde_json::to_value(&*target).context("serialising the config")?;
    let patch = serde_json::to_value(raw).context("reading the config file")?;
    merge(&mut current, &patch);
    *target = serde_json::from_value(current).with_context(|| format!("section [{name}]"))?;
    Ok(())
}

/// Ablates the named components (every other one enabled).
pub fn set_ablations(c: &mut BenchConfig, names: &[String]) -> anyhow::Result<()> {
    for a in Ablation::ALL {
        c.ablations.insert(a, ComponentState::Enabled);
    }
    for n in names {
        c.ablations
            .insert(Ablation::from_name(n)?, ComponentState::Ablated);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_file_refuses_unknown_keys_by_path() {
        let ok = ConfigFile::parse("seed = 3\nviews = 5\n[bootstrap]\nresamples = 100\n").unwrap();
        let mut c = BenchConfig::default();
        ok.apply(&mut c).unwrap();
        assert_eq!((c.seed, c.views, c.bootstrap.resamples), (3, 5, 100));
        assert_eq!(c.bootstrap.confidence, 0.95);
        let e = ConfigFile::parse("sed = 3\n").unwrap_err().to_string();
        assert!(e.contains("sed"), "{e}");
        let e = ConfigFile::parse("[bootstrap]\nresample = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bootstrap.resample"), "{e}");
        let e = ConfigFile::parse("[models_2d]\nbogus = 1\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("models_2d.bogus"), "{e}");
    }

    /// Issue 22: the backend is recorded but not hashed (backends agree to float tolerance).
    #[test]
    fn the_backend_does_not_change_the_config_hash() {
        let stages = vec!["perception_2d".to_owned()];
        let auto = BenchConfig::default();
        let cpu = BenchConfig {
            backend: BackendChoice::Cpu,
            ..BenchConfig::default()
        };
        let wgpu = BenchConfig {
            backend: BackendChoice::Wgpu,
            ..BenchConfig::default()
        };
        let h = auto.hash(&stages).unwrap();
        assert_eq!(cpu.hash(&stages).unwrap(), h);
        assert_eq!(wgpu.hash(&stages).unwrap(), h);
        let mut other = BenchConfig::default();
        other.seed += 1;
        assert_ne!(
            other.hash(&stages).unwrap(),
            h,
            "the hash still sees the config"
        );
        let json = serde_json::to_string(&cpu).unwrap();
        assert!(
            json.contains("\"backend\":\"cpu\""),
            "recorded when not the default"
        );
    }

    /// Issue 17, fault 8: `nan`/`inf` and wrong-type values name their key.
    #[test]
    fn non_finite_and_wrong_type_values_name_the_key() {
        let e = ConfigFile::parse("[bootstrap]\nconfidence = nan\n")
            .unwrap_err()
            .to_string();
        assert_eq!(e, "`bootstrap.confidence = NaN`: not a finite number");
        let e = ConfigFile::parse("[grasper.geometry]\nlr_scale = -inf\n")
            .unwrap_err()
            .to_string();
        assert_eq!(e, "`grasper.geometry.lr_scale = -inf`: not a finite number");
        let e = ConfigFile::parse("seed = 1\n[grasper.geometry]\niterations = \"many\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("`grasper.geometry.iterations` (line 3): invalid type"),
            "{e}"
        );
        let e = ConfigFile::parse("threads = 70000\n")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("`threads` (line 1): "), "{e}");
    }

    #[test]
    fn config_sections_change_only_the_keys_they_name() {
        let mut c = BenchConfig::for_preset("smoke");
        let smoke_downsample = c.grasper.geometry.train_downsample;
        assert_ne!(
            smoke_downsample,
            BenchConfig::default().grasper.geometry.train_downsample
        );
        let f = ConfigFile::parse("[grasper.geometry]\niterations = 7\n[execution]\n").unwrap();
        f.apply(&mut c).unwrap();
        assert_eq!(c.grasper.geometry.iterations, Some(7));
        assert_eq!(c.grasper.geometry.train_downsample, smoke_downsample);
        assert_eq!(c.grasper.features.iterations, None);
        assert_eq!(c.execution, robots::ExecConfig::default());
        let paper = BenchConfig::for_preset("paper");
        assert_eq!(paper, BenchConfig::default());
    }

    #[test]
    fn resolve_checks_names_and_fills_methods() {
        let c = BenchConfig {
            tables: vec![TableId::Table3, TableId::Table3],
            ..BenchConfig::default()
        }
        .resolve()
        .unwrap();
        assert_eq!(c.tables, [TableId::Table3]);
        assert_eq!(c.methods, ["ours-full", "ours-update", "lerf-full"]);
        assert!(
            c.methods_of(&MethodRegistry::builtin(), TableId::Table1)
                .is_empty()
        );
        let bad = BenchConfig {
            methods: vec!["nope".into()],
            ..BenchConfig::default()
        };
        assert!(
            bad.resolve()
                .unwrap_err()
                .to_string()
                .contains("valid methods")
        );
        let bad = BenchConfig {
            views: 17,
            ..BenchConfig::default()
        };
        assert!(bad.resolve().is_err());
        let a = BenchConfig::default().resolve().unwrap();
        let mut b = a.clone();
        set_ablations(&mut b, &["contrastive".into()]).unwrap();
        assert!(b.is_ablated(Ablation::Contrastive) && !b.is_ablated(Ablation::DepthLoss));
        assert_ne!(a.hash(&[]).unwrap(), b.hash(&[]).unwrap());
        assert_eq!(a.hash(&[]).unwrap(), a.clone().hash(&[]).unwrap());
    }

    /// Issue 21: `--physics` and `[execution.mujoco]` leave a default run's configuration
    /// (and so its config_hash) as it was, are read from a config file, and are refused in one
    /// line naming the key or the missing build feature.
    #[test]
    fn physics_settings_are_recorded_only_when_not_the_default() {
        let json = serde_json::to_value(BenchConfig::default()).unwrap();
        assert!(json.get("physics").is_none(), "{json}");
        assert!(json["execution"].get("mujoco").is_none());
        let f =
            ConfigFile::parse("physics = \"both\"\n[execution.mujoco]\nimpratio = 10\n").unwrap();
        let mut c = BenchConfig::default();
        f.apply(&mut c).unwrap();
        assert_eq!(c.physics, PhysicsChoice::Both);
        assert_eq!(c.execution.mujoco, robots::MujocoSettings::default());
        let f = ConfigFile::parse("[execution.mujoco]\nnoslip_iterations = 2\n").unwrap();
        let mut c = BenchConfig::default();
        f.apply(&mut c).unwrap();
        assert_eq!(c.execution.mujoco.noslip_iterations, 2);
        assert_eq!(c.execution.mujoco.impratio, 10.0);
        let a = BenchConfig::default();
        assert_ne!(a.hash(&[]).unwrap(), c.hash(&[]).unwrap());
        let e = ConfigFile::parse("[execution.mujoco]\nbogus = 1\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("execution.mujoco.bogus") || e.contains("bogus"),
            "{e}"
        );
        let bad = BenchConfig {
            execution: robots::ExecConfig {
                mujoco: robots::MujocoSettings {
                    condim: 5,
                    ..robots::MujocoSettings::default()
                },
                ..robots::ExecConfig::default()
            },
            ..BenchConfig::default()
        };
        let e = bad.resolve().unwrap_err().to_string();
        assert!(e.contains("mujoco.condim"), "{e}");
        assert!(PhysicsChoice::from_name("nope").is_err());
        #[cfg(not(feature = "mujoco"))]
        for choice in [PhysicsChoice::Mujoco, PhysicsChoice::Both] {
            let e = BenchConfig {
                physics: choice,
                ..BenchConfig::default()
            }
            .resolve()
            .unwrap_err()
            .to_string();
            assert!(e.contains("--features mujoco") && !e.contains('\n'), "{e}");
        }
        #[cfg(feature = "mujoco")]
        assert_eq!(PhysicsChoice::Both.engines().unwrap().len(), 2);
    }

    #[test]
    fn shards_partition_the_scenes() {
        let s: Shard = "2/3".parse().unwrap();
        assert_eq!(
            (0..7).filter(|&p| s.contains(p)).collect::<Vec<_>>(),
            [1, 4]
        );
        assert!("0/3".parse::<Shard>().is_err() && "4/3".parse::<Shard>().is_err());
        assert!("x".parse::<Shard>().is_err());
    }
}
