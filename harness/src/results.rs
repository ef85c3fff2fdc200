//! The shared result types of a run: `config.json` ([`RunConfig`]), `results.json`
//! ([`RunResults`]) and their parts, and the run folder's file names.

use std::collections::BTreeMap;

use metrics::{MethodCost, QueryRecord, SceneFailure, Tables, TrialRecord, UpdateRecord};
use perception::stats::ConfigStats;
use serde::{Deserialize, Serialize};

use crate::config::{BenchConfig, Shard};
use crate::registry::TableId;

/// The `schema` value of `results.json`.
pub const RESULTS_SCHEMA: &str = "ggbench-results/v1";
/// File name of the resolved configuration.
pub const CONFIG_FILE: &str = "config.json";
/// File name of the results.
pub const RESULTS_FILE: &str = "results.json";
/// File name of the markdown tables.
pub const TABLES_FILE: &str = "tables.md";
/// File name of the HTML report.
pub const REPORT_FILE: &str = "report.html";
/// `OUT/compare.md`: the comparison with the baseline of `bench run --baseline`.
pub const COMPARE_FILE: &str = "compare.md";
/// Sub-folder of the output holding the rendered dataset.
pub const SCENES_DIR: &str = "scenes";
/// Sub-folder of the per-scene result files.
pub const PER_SCENE_DIR: &str = "per_scene";
/// Sub-folder of the figures (one folder per scene).
pub const FIGURES_DIR: &str = "figures";
/// Name of the built-in 2D statistics stage.
pub const PERCEPTION_STAGE: &str = "perception_2d";
/// The machine a run ran on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Machine {
    /// `std::env::consts::OS`.
    pub os: String,
    /// `std::env::consts::ARCH`.
    pub arch: String,
    /// Available parallelism.
    pub cpus: usize,
    /// The processor's model name (`/proc/cpuinfo`; empty where unknown).
    #[serde(default)]
    pub cpu_model: String,
    /// Physical memory (bytes; `/proc/meminfo`, 0 where unknown).
    #[serde(default)]
    pub memory_bytes: u64,
}

impl Machine {
    /// This machine.
    pub fn this() -> Self {
        let read = |path: &str| std::fs::read_to_string(path).unwrap_or_default();
        let cpu_model = read("/proc/cpuinfo")
            .lines()
            .find_map(|l| l.strip_prefix("model name"))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_owned())
            .unwrap_or_default();
        let memory_bytes = read("/proc/meminfo")
            .lines()
            .find_map(|l| l.strip_prefix("MemTotal:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .map_or(0, |kib| kib * 1024);
        Self {
            os: std::env::consts::OS.into(),
            arch: std::env::consts::ARCH.into(),
            cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
            cpu_model,
            memory_bytes,
        }
    }
}

fn is_linked(r: &ReportImages) -> bool {
    *r == ReportImages::Linked
}

/// How `report.html` refers to its images.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReportImages {
    /// Relative links to the PNGs under `figures/` (default: a small page that loads images
    /// lazily; keep the run folder together).
    #[default]
    Linked,
    /// Every image embedded as a data URI (`bench run --self-contained`): one file that shows
    /// everything on its own, e.g. as a CI artifact or an e-mail attachment.
    Embedded,
}

/// `config.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    /// The resolved configuration (hashed).
    pub config: BenchConfig,
    /// How the report refers to its images (not hashed; default linked).
    #[serde(default, skip_serializing_if = "is_linked")]
    pub report_images: ReportImages,
    /// Stages of this build, in run order (hashed with `config`).
    pub stages: Vec<String>,
    /// Tables that have a registered stage in this build.
    pub tables_built: Vec<TableId>,
    /// [`BenchConfig::hash`] of `config` and `stages`.
    pub config_hash: String,
    /// Scenes of the run in preset order (before sharding).
    pub scene_order: Vec<String>,
    /// The shard this folder holds, if any.
    pub shard: Option<Shard>,
    /// Band width (px) of the boundary IoU (2% of the image diagonal, Cheng et al. 2021).
    pub boundary_band_px: u32,
    /// Threads of the rayon pool (results do not depend on it).
    pub threads: usize,
    /// `git rev-parse HEAD` of the working directory, or "unknown".
    pub git_revision: String,
    /// The machine.
    pub machine: Machine,
    /// The rasterizer backend the run used (`cpu` or `wgpu`; absent in runs before it was
    /// recorded). Not part of `config_hash`.
    #[serde(default)]
    pub backend: String,
    /// The device that rendered: `cpu`, or the wgpu adapter as `name (API, device type)`
    /// (absent in runs before it was recorded).
    #[serde(default)]
    pub backend_device: String,
    /// Each table's method rows in order, as the run's registry had them (how `results.json`
    /// orders its rows; absent in runs before they were recorded: the built-in order).
    #[serde(default)]
    pub method_rows: BTreeMap<TableId, Vec<String>>,
    /// Per method id, the registry's one-line statement of what the row is and how it differs
    /// from the original system (`bench list`'s text), printed under each table (absent in
    /// runs before it was recorded: no statements).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub method_descriptions: BTreeMap<String, String>,
}

/// One row of the 2D statistics: a scene, or all scenes pooled.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PerceptionRow {
    /// Scene name ("overall" for the pooled row).
    pub scene: String,
    /// Scan views the models ran on.
    pub views: u32,
    /// Masks evaluated for top-1 accuracy (masks owning mostly one object's pixels).
    pub masks: u32,
    /// Fraction of evaluated masks whose top-1 label among the scene's object names is
    /// their dominant object's type, in \[0, 1\].
    pub top1_accuracy: f32,
    /// Fraction of same-object view pairs with different top-1 labels, in \[0, 1\].
    pub cross_view_pair_disagreement: f32,
    /// Mean boundary IoU of the SAM + CLIP label map against ground truth, in \[0, 1\].
    pub boundary_iou_sam: f32,
    /// Mean boundary IoU of the LSeg-like label map against ground truth, in \[0, 1\].
    pub boundary_iou_lseg: f32,
    /// Wall time of the 2D models on these views (s).
    pub seconds: f64,
}

impl PerceptionRow {
    /// The row of one scene's statistics `s` over `views` scan views.
    pub fn new(scene: String, views: u32, s: &ConfigStats, seconds: f64) -> Self {
        Self {
            scene,
            views,
            masks: s.mask_accuracy.evaluated,
            top1_accuracy: s.mask_accuracy.fraction(),
            cross_view_pair_disagreement: s.cross_view.pair_disagreement(),
            boundary_iou_sam: s.sam_boundary_iou,
            boundary_iou_lseg: s.lseg_boundary_iou,
            seconds,
        }
    }
}

/// The `perception` section of `results.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PerceptionResults {
    /// One row per scene, in preset order.
    pub per_scene: Vec<PerceptionRow>,
    /// All scenes pooled (counts summed, boundary IoUs weighted by views); absent without
    /// scenes.
    pub overall: Option<PerceptionRow>,
}

/// Per-record detail of `results.json`, for drill-down.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Detail {
    /// Every Table I record.
    pub query_records: Vec<QueryRecord>,
    /// Every Table I cost record.
    pub method_costs: Vec<MethodCost>,
    /// Every Table II record.
    pub trial_records: Vec<TrialRecord>,
    /// Every Table III record.
    pub update_records: Vec<UpdateRecord>,
}

/// Wall times (s).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Timings {
    /// Sum of the scenes' wall times.
    pub total_seconds: f64,
    /// Wall time per scene.
    pub per_scene: BTreeMap<String, f64>,
    /// Wall time per stage, summed over scenes.
    pub per_stage: BTreeMap<String, f64>,
}

/// `results.json` (schema [`RESULTS_SCHEMA`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunResults {
    /// Always [`RESULTS_SCHEMA`].
    pub schema: String,
    /// The run's `config_hash`.
    pub config_hash: String,
    /// Preset name.
    pub preset: String,
    /// Run seed.
    pub seed: u64,
    /// Scenes with results, in preset order.
    pub scenes: Vec<String>,
    /// Stages that ran (perception and table stages).
    pub stages_built: Vec<String>,
    /// Requested tables with no registered stage (`table1`, ...).
    pub stages_not_built: Vec<String>,
    /// Table I rows.
    pub table1: Vec<metrics::Table1Row>,
    /// Table II rows.
    pub table2: Vec<metrics::Table2Row>,
    /// Table III rows.
    pub table3: Vec<metrics::Table3Row>,
    /// Per method, how the two physics engines agree on the same Table II trials (runs with
    /// `--physics both` only; absent otherwise).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub physics_agreement: Vec<metrics::AgreementRow>,
    /// 2D statistics.
    pub perception: PerceptionResults,
    /// Every failure, scene by scene.
    pub failures: Vec<SceneFailure>,
    /// Every figure, scene by scene.
    pub figures: Vec<Figure>,
    /// Why a scene lacks a figure it would show, scene by scene.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub figure_notes: Vec<FigureNote>,
    /// Where the wgpu device failed, scene by scene (absent when it never did).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub backend_notes: Vec<BackendNote>,
    /// The trained fields written as PLY (`--save-fields`), scene by scene.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fields: Vec<SavedField>,
    /// Per-record detail.
    pub detail: Detail,
    /// Wall times.
    pub timings: Timings,
}

impl RunResults {
    /// Every training that stopped at its maximum without converging: (scene, method,
    /// `geometry` or `features`), in record order.
    pub fn unconverged_fields(&self) -> Vec<(&str, &str, &'static str)> {
        self.detail
            .method_costs
            .iter()
            .filter_map(|c| c.training.as_ref().map(|t| (c, t)))
            .flat_map(|(c, t)| {
                [("geometry", &t.geometry), ("features", &t.features)]
                    .into_iter()
                    .filter(|(_, f)| f.as_ref().is_some_and(|f| !f.converged))
                    .map(move |(what, _)| (c.scene.as_str(), c.method.as_str(), what))
            })
            .collect()
    }

    /// The three tables.
    pub fn tables(&self) -> Tables {
        Tables {
            table1: self.table1.clone(),
            table2: self.table2.clone(),
            table3: self.table3.clone(),
        }
    }
}

/// What a figure shows; the report groups figures by kind (the paper's figures).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FigureKind {
    /// Relevance maps of the methods for a query (paper Fig. 3).
    RelevanceMap,
    /// Rendered depth and normals against ground truth (paper Fig. 4).
    DepthNormal,
    /// Grasp proposals, before and after the normal filter (paper Fig. 5).
    GraspProposals,
    /// Keyframes of Table II grasp trials: the robot and the scene at pre-grasp, closed,
    /// lifted and hold end.
    GraspKeyframes,
    /// Renders before and after a scene update (paper Fig. 6).
    UpdateBeforeAfter,
    /// Anything else.
    Other,
}

impl FigureKind {
    /// Every kind, in report order.
    pub const ALL: [FigureKind; 6] = [
        FigureKind::RelevanceMap,
        FigureKind::DepthNormal,
        FigureKind::GraspProposals,
        FigureKind::GraspKeyframes,
        FigureKind::UpdateBeforeAfter,
        FigureKind::Other,
    ];

    /// The report section title.
    pub fn title(self) -> &'static str {
        match self {
            Self::RelevanceMap => "Relevance maps (paper Fig. 3)",
            Self::DepthNormal => "Rendered depth and normals against ground truth (paper Fig. 4)",
            Self::GraspProposals => "Grasp proposals (paper Fig. 5)",
            Self::GraspKeyframes => "Grasp trial keyframes (Table II)",
            Self::UpdateBeforeAfter => "Before and after the scene update (paper Fig. 6)",
            Self::Other => "Other figures",
        }
    }
}

/// Why a figure a scene would show was not drawn (the stage ran, but found nothing to draw).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FigureNote {
    /// Scene name.
    pub scene: String,
    /// The figure kind.
    pub kind: FigureKind,
    /// Why there is none (e.g. "no `ours` field: the ours method failed in Table I").
    pub reason: String,
}

/// What happened to the rasterizer's device on a scene: where the wgpu device was lost or
/// given up (issue 22), and what the run did about it (`device_failure`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BackendNote {
    /// Scene name.
    pub scene: String,
    /// The stage during which it happened.
    pub stage: String,
    /// What happened and what the run did then.
    pub note: String,
}

/// A trained field written by `bench run --save-fields`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedField {
    /// Scene name.
    pub scene: String,
    /// `geometry` (the shared geometry, no latents) or the feature variant's id.
    pub field: String,
    /// Path relative to the run folder (`fields/SCENE/FIELD.ply`), a 3DGS PLY with the
    /// latents as `f_latent_*` properties.
    pub path: String,
    /// Gaussians in the field.
    pub gaussians: u64,
    /// Latent components per Gaussian (0 for the geometry).
    pub latent_dim: u64,
}

/// A picture a stage wrote, declared in its scene's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Figure {
    /// Path relative to the run folder, with `/` separators (e.g.
    /// `figures/paper-00/relevance_ours_mug.png`).
    pub path: String,
    /// One-line caption.
    pub caption: String,
    /// What it shows.
    pub kind: FigureKind,
    /// The title of each of its panels, left to right (every figure is a strip of titled
    /// panels; empty only in results written before panels had titles).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub panels: Vec<String>,
}
