//! The per-scene stage plug-in point.
//!
//! A run captures each scene once and hands every stage a [`SceneInput`] (the scene, all
//! captured frames, the catalogue, the simulated 2D models, the resolved configuration, the
//! run's method registry and rasterizer backend, the seed, a figures folder, a progress bar
//! and the typed products earlier stages of the scene left, [`SceneProducts`]). A stage appends records, figures and
//! per-method failures to a fresh [`SceneResult`]; the run merges it into the scene's result
//! when the stage returns `Ok`. When a stage returns `Err` (or panics), everything it added
//! is discarded and one [`SceneFailure`] with the error is recorded; the run goes on with the
//! next stage and scene.
//!
//! Memory: after each stage the run frees what of [`SceneProducts`] no stage still to run
//! reads ([`SceneStage::table1_reads`], default: everything), so a stage that reads nothing of
//! Table I says so to let the run free it.
//!
//! Table stages are registered in ONE place, `crate::run::table_stages`; a table without a
//! registered stage is reported "not built". This module holds only the types stages share:
//! it imports no stage and no orchestration module.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use grasper::eval::Table1Config;
use grasper::features::FeatureVariant;
use grasper::method::{Method, MethodContext, MethodRegistry};
use grasper::pipeline::SceneFields;
use indicatif::ProgressBar;
use metrics::{MethodCost, QueryRecord, SceneFailure, TrialRecord, UpdateRecord};
use perception::stats::ConfigStats;
use perception::{SimModels2d, ViewOutput2d, Vocabulary};
use scenes::camera::{Intrinsics, ViewRole};
use scenes::catalogue::Catalogue;
use scenes::frame::Frame;
use scenes::scene::Scene;
use scenes::sensor::Sensor;
use serde::{Deserialize, Serialize};

use splat::Backend;

use crate::config::BenchConfig;
use crate::registry::TableId;
use crate::results::PerceptionRow;
pub use crate::results::{Figure, FigureKind, FigureNote};

/// `OUT/per_scene/<scene>.json`: everything one scene produced.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SceneResult {
    /// Scene name.
    pub scene: String,
    /// Index of the scene in the preset.
    pub index: u32,
    /// 2D-model statistics row (the perception stage), if it ran.
    pub perception: Option<PerceptionRow>,
    /// The raw 2D-model statistics, for pooling over scenes.
    pub perception_stats: Option<ConfigStats>,
    /// Table I records: one per method x query x eval view.
    pub query_records: Vec<QueryRecord>,
    /// Table I cost records: one per method.
    pub method_costs: Vec<MethodCost>,
    /// Table II records: one per method x object x trial.
    pub trial_records: Vec<TrialRecord>,
    /// Table III records.
    pub update_records: Vec<UpdateRecord>,
    /// Stages (or methods) that failed on this scene.
    pub failures: Vec<SceneFailure>,
    /// Figures written by the stages.
    pub figures: Vec<Figure>,
    /// Why a figure of this scene was not drawn.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub figure_notes: Vec<FigureNote>,
    /// The trained fields written as PLY (`--save-fields`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fields: Vec<crate::results::SavedField>,
    /// Where the wgpu device failed during this scene, and what the run did then.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub backend_notes: Vec<crate::results::BackendNote>,
    /// Stages that completed, in order.
    pub stages_completed: Vec<String>,
    /// Wall time per stage (s), `capture` included.
    pub stage_seconds: BTreeMap<String, f64>,
    /// Wall time of the whole scene (s).
    pub seconds: f64,
}

impl SceneResult {
    /// An empty result for a scene.
    pub fn new(scene: &str, index: u32) -> Self {
        Self {
            scene: scene.to_owned(),
            index,
            ..Self::default()
        }
    }

    /// Records a failure of a stage (and optionally one method) on this scene.
    pub fn fail(&mut self, stage: &str, method: Option<&str>, reason: impl std::fmt::Display) {
        self.failures.push(SceneFailure {
            scene: self.scene.clone(),
            stage: stage.to_owned(),
            method: method.map(str::to_owned),
            reason: reason.to_string().replace('\n', " "),
        });
    }

    /// Records why a figure of `kind` was not drawn on this scene.
    pub fn no_figure(&mut self, kind: FigureKind, reason: impl Into<String>) {
        self.figure_notes.push(FigureNote {
            scene: self.scene.clone(),
            kind,
            reason: reason.into(),
        });
    }

    /// The first non-finite number among the records, named by record kind and field.
    pub fn non_finite(&self) -> Option<String> {
        let bad = |x: f64| !x.is_finite();
        let opt = |x: Option<f64>| x.is_some_and(bad);
        for q in &self.query_records {
            if bad(q.iou) || bad(q.query_seconds) {
                return Some(format!(
                    "query record ({}, {}, view {}): iou {} / query_seconds {}",
                    q.method, q.query, q.view, q.iou, q.query_seconds
                ));
            }
        }
        for c in &self.method_costs {
            if bad(c.train_seconds) {
                return Some(format!(
                    "method cost ({}): train_seconds {}",
                    c.method, c.train_seconds
                ));
            }
        }
        for t in &self.trial_records {
            if bad(t.lift_m) || bad(t.seconds) {
                return Some(format!(
                    "trial record ({}, {}, trial {}): lift_m {} / seconds {}",
                    t.method, t.target_type, t.trial, t.lift_m, t.seconds
                ));
            }
        }
        for u in &self.update_records {
            if bad(u.time_s) || opt(u.psnr_db) || opt(u.depth_error_m) || opt(u.moved_object_iou) {
                return Some(format!(
                    "update record ({}): a time or quality value is not finite",
                    u.method
                ));
            }
        }
        None
    }

    /// Appends everything of `other` (a stage's output) to this result.
    pub fn absorb(&mut self, other: SceneResult) {
        if other.perception.is_some() {
            self.perception = other.perception;
            self.perception_stats = other.perception_stats;
        }
        self.query_records.extend(other.query_records);
        self.method_costs.extend(other.method_costs);
        self.trial_records.extend(other.trial_records);
        self.update_records.extend(other.update_records);
        self.failures.extend(other.failures);
        self.figures.extend(other.figures);
    }
}

/// What Table I built for a scene, for the later stages of the same scene.
pub struct Table1Products<'a> {
    /// The capture's fields: the shared geometry and every Table I field method's features.
    pub fields: SceneFields<'a>,
    /// The eval views' 2D outputs (empty when no Table I method read them).
    pub eval_2d: Vec<ViewOutput2d>,
    /// The Table I methods that got a row on this scene, in row order.
    pub ran: Vec<String>,
}

impl Table1Products<'_> {
    /// Frees what `reads` does not name: the other variants' fields, the eval views' 2D
    /// outputs, and the scan views' 2D outputs unless named ([`Table1Reads::Everything`]
    /// keeps everything).
    pub fn retain(&mut self, reads: &Table1Reads) {
        let Table1Reads::Parts { variants, scan_2d } = reads else {
            return;
        };
        self.fields
            .features
            .retain(|f| variants.contains(&f.variant));
        if !scan_2d {
            self.fields.scan_2d = Vec::new();
        }
        self.eval_2d = Vec::new();
    }
}

/// What a stage reads of [`Table1Products`] ([`SceneStage::table1_reads`]). After each stage
/// the run keeps only what the scene's stages still to run read, so that Table I's ablation
/// fields and 2D outputs are not held through Tables II and III.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Table1Reads {
    /// Everything (the default of a stage that does not say).
    Everything,
    /// The fields of these variants (the shared geometry is always kept), and the scan views'
    /// 2D outputs when `scan_2d` (which [`SceneFields::covers`] requires).
    Parts {
        /// The feature variants whose fields are read.
        variants: Vec<FeatureVariant>,
        /// Whether the scan views' 2D outputs are read.
        scan_2d: bool,
    },
}

impl Table1Reads {
    /// Reads nothing.
    pub const NOTHING: Self = Self::Parts {
        variants: Vec::new(),
        scan_2d: false,
    };

    /// What either of `self` and `other` reads.
    pub fn union(self, other: Self) -> Self {
        match (self, other) {
            (Self::Everything, _) | (_, Self::Everything) => Self::Everything,
            (
                Self::Parts {
                    mut variants,
                    scan_2d,
                },
                Self::Parts {
                    variants: more,
                    scan_2d: more_2d,
                },
            ) => {
                for v in more {
                    if !variants.contains(&v) {
                        variants.push(v);
                    }
                }
                Self::Parts {
                    variants,
                    scan_2d: scan_2d || more_2d,
                }
            }
        }
    }

    /// Whether nothing is read.
    pub fn is_nothing(&self) -> bool {
        matches!(self, Self::Parts { variants, scan_2d: false } if variants.is_empty())
    }
}

/// Typed values the stages of one scene hand each other; dropped when the scene is done.
#[derive(Default)]
pub struct SceneProducts<'a> {
    /// Table I's fields and eval-view 2D outputs, once Table I ran.
    pub table1: OnceLock<Table1Products<'a>>,
}

/// Everything a stage gets for one scene (`'p`: the scene's captured frames and the products
/// built from them, alive for every stage of the scene; `'a`: this stage's call).
pub struct SceneInput<'a, 'p> {
    /// Index of the scene in the preset.
    pub index: u32,
    /// The scene.
    pub scene: &'a Scene,
    /// Every captured view in rig order: 16 scan, 5 update, 6 eval (see [`Self::scan`]).
    pub frames: &'p [Frame],
    /// The object catalogue.
    pub catalogue: &'a Catalogue,
    /// The run's sensor (for fresh captures, e.g. per grasp trial or after a scene update;
    /// see [`crate::scenes_cmd::capture_scene`]).
    pub sensor: &'a Sensor,
    /// Intrinsics of every view at the run's resolution.
    pub intrinsics: Intrinsics,
    /// The simulated 2D models of the run.
    pub models: &'a SimModels2d,
    /// The vocabulary of object names.
    pub vocabulary: &'a Vocabulary,
    /// The resolved configuration (methods, ablations, tables, views, ...).
    pub config: &'a BenchConfig,
    /// The run seed.
    pub seed: u64,
    /// The grasper configuration with the run's ablations applied
    /// ([`BenchConfig::grasper_config`]).
    pub grasper: &'a Table1Config,
    /// The run's methods.
    pub registry: &'a MethodRegistry,
    /// The run's rasterizer backend.
    pub backend: &'a Backend,
    /// The run folder.
    pub out_dir: &'a Path,
    /// This scene's figure folder, `OUT/figures/<scene>/` (exists).
    pub figures_dir: &'a Path,
    /// A progress bar for the stage's own steps: set its length and message, `inc` it.
    pub progress: &'a ProgressBar,
    /// Typed values earlier stages of this scene left.
    pub products: &'a SceneProducts<'p>,
    /// What earlier stages of this scene produced.
    pub earlier: &'a SceneResult,
}

impl<'a, 'p> SceneInput<'a, 'p> {
    fn role(&self, role: ViewRole) -> impl Iterator<Item = &'p Frame> + use<'p> {
        self.frames.iter().filter(move |f| f.camera.role == role)
    }

    /// The scan views the run uses (the first `config.views` of the 16).
    pub fn scan(&self) -> Vec<&'p Frame> {
        self.role(ViewRole::Scan)
            .take(self.config.views as usize)
            .collect()
    }

    /// The 5 update views.
    pub fn update(&self) -> Vec<&'p Frame> {
        self.role(ViewRole::Update).collect()
    }

    /// The held-out eval views.
    pub fn eval(&self) -> Vec<&'p Frame> {
        self.role(ViewRole::Eval).collect()
    }

    /// The requested methods of a table, in row order.
    pub fn methods(&self, table: TableId) -> Vec<&'a Arc<dyn Method>> {
        self.config.methods_of(self.registry, table)
    }

    /// The run's method context (grasper configuration and ablation switches).
    pub fn method_context(&self) -> MethodContext<'a> {
        self.config.method_context(self.grasper)
    }

    /// Declares a figure: returns the absolute path to write the file to and the entry to
    /// push into [`SceneResult::figures`]. `file_name` is a plain file name (e.g.
    /// `relevance_ours_mug.png`).
    pub fn figure(&self, file_name: &str, caption: &str, kind: FigureKind) -> (PathBuf, Figure) {
        let rel = format!("figures/{}/{file_name}", self.scene.name);
        (
            self.figures_dir.join(file_name),
            Figure {
                path: rel,
                caption: caption.to_owned(),
                kind,
                panels: Vec::new(),
            },
        )
    }
}

/// One per-scene stage.
pub trait SceneStage: Send + Sync {
    /// Stage name (recorded in failures, timings and `config.json`).
    fn name(&self) -> &'static str;
    /// The table the stage fills, if any (it runs only when that table is requested).
    fn table(&self) -> Option<TableId>;
    /// Runs the stage on one scene, appending to `out` (a fresh, empty result).
    fn run(&self, input: &SceneInput<'_, '_>, out: &mut SceneResult) -> anyhow::Result<()>;
    /// What the stage reads of Table I's products under the run's configuration, methods and
    /// grasper configuration (default: everything); the run frees what no stage still to run
    /// reads.
    fn table1_reads(
        &self,
        config: &BenchConfig,
        registry: &MethodRegistry,
        grasper: &Table1Config,
    ) -> Table1Reads {
        let _ = (config, registry, grasper);
        Table1Reads::Everything
    }
}

/// Tables that have a registered stage.
pub fn built_tables(stages: &[Box<dyn SceneStage>]) -> Vec<TableId> {
    let mut t: Vec<TableId> = stages.iter().filter_map(|s| s.table()).collect();
    t.sort_unstable();
    t.dedup();
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parts(variants: &[FeatureVariant], scan_2d: bool) -> Table1Reads {
        Table1Reads::Parts {
            variants: variants.to_vec(),
            scan_2d,
        }
    }

    #[test]
    fn what_later_stages_read_is_the_union_of_their_reads() {
        use FeatureVariant::{Lerf, Ours as Efd, OursNoEfd};
        let nothing = Table1Reads::NOTHING;
        assert!(nothing.is_nothing());
        assert!(!parts(&[], true).is_nothing());
        assert!(!Table1Reads::Everything.is_nothing());
        // Table II (ours, lerf, the scan views' 2D outputs) then Table III (ours).
        let later = [parts(&[Efd, Lerf], true), parts(&[Efd], false)]
            .into_iter()
            .fold(Table1Reads::NOTHING, Table1Reads::union);
        assert_eq!(later, parts(&[Efd, Lerf], true));
        // A stage that reads everything (the figures, or one that does not say) keeps it all.
        let with_figures = later.clone().union(Table1Reads::Everything);
        assert_eq!(with_figures, Table1Reads::Everything);
        assert_eq!(
            Table1Reads::Everything.union(parts(&[OursNoEfd], false)),
            Table1Reads::Everything
        );
        assert_eq!(
            parts(&[Efd], false).union(parts(&[OursNoEfd, Efd], false)),
            parts(&[Efd, OursNoEfd], false)
        );
    }
}
