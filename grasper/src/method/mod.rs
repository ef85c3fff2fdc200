//! Methods as plug-ins: the [`Method`] trait, one file per method, and the one
//! [`MethodRegistry`] that `bench list`, flag validation and every table are built from.
//!
//! A method is a row of one or more of the paper's tables. It says what it trains from a
//! capture ([`Method::trains`]: a feature field on the capture's shared geometry, or nothing
//! for a per-view method), how it answers a text on an eval view ([`Method::prepare_view`],
//! Table I and the figures), the object cloud it hands the grasp proposals
//! ([`Method::object_cloud`], Tables II and III), how it orders the proposals
//! ([`Method::grasp_ordering`]) and its Table III role ([`Method::update_role`]). The stages
//! iterate the registry's rows; none matches a method id.
//!
//! Built in: [`efd`] (`ours` and its ablation rows, `ours-no-normal-filter`, `ours-full`,
//! `ours-update`: configurations of one EFD method), [`lerf`] (`lerf`, `lerf-full`),
//! [`lerf_grasp`] (`lerf+grasp`), [`lseg`], [`lseg_depth`] (`lseg+depth`), [`sam_clip`].
//!
//! Adding a method: implement [`Method`] in one file (see [`sam_clip`] for a per-view method,
//! [`lerf`] for a field method), then register it with one line, `registry.register(Arc::new(
//! MyMethod))?` on [`MethodRegistry::builtin`]'s result (or in `builtin` itself for a built-in
//! method).

pub mod efd;
pub mod lerf;
pub mod lerf_grasp;
pub mod lseg;
pub mod lseg_depth;
pub mod sam_clip;

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

use perception::{Embedding, SimModels2d, ViewOutput2d};
use scenes::frame::Frame;
use serde::{Deserialize, Serialize};

use crate::baselines::back_project_measured;
use crate::clouds::{FieldClouds, ObjectCloud};
use crate::error::{GrasperError, Result};
use crate::eval::Table1Config;
use crate::features::FeatureVariant;
use crate::frames::camera_downsampled;
use crate::query::{
    QueryConfig, QueryEngine, RelevanceMap, TextQuery, ViewCache, encode_query, localise_points,
};

/// One of the paper's result tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum TableId {
    /// Table I: open-vocabulary localisation (mIoU, accuracy, time, memory).
    #[serde(rename = "1")]
    Table1,
    /// Table II: grasp success on the simulated UR5.
    #[serde(rename = "2")]
    Table2,
    /// Table III: scene update against full rebuilds.
    #[serde(rename = "3")]
    Table3,
}

impl TableId {
    /// Every table, in order.
    pub const ALL: [TableId; 3] = [TableId::Table1, TableId::Table2, TableId::Table3];

    /// The table's number (1, 2 or 3).
    pub fn number(self) -> u8 {
        match self {
            Self::Table1 => 1,
            Self::Table2 => 2,
            Self::Table3 => 3,
        }
    }

    /// The `results.json` key (`table1`, ...).
    pub fn key(self) -> &'static str {
        match self {
            Self::Table1 => "table1",
            Self::Table2 => "table2",
            Self::Table3 => "table3",
        }
    }

    /// A one-line description.
    pub fn description(self) -> &'static str {
        match self {
            Self::Table1 => "open-vocabulary localisation: mIoU, accuracy, time per query, memory",
            Self::Table2 => "language-guided grasping on a simulated UR5 + 2F-85: success rate",
            Self::Table3 => "scene update after pick-and-place against full rebuilds",
        }
    }

    /// Parses "1", "2" or "3".
    pub fn from_name(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|t| t.number().to_string() == name.trim())
            .ok_or_else(|| GrasperError::InvalidInput {
                input: "tables".into(),
                problem: format!("unknown table {name:?}; valid tables: 1, 2, 3"),
            })
    }
}

/// Whether a component runs or is ablated (how `config.json` records every ablation).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ComponentState {
    /// The component runs (default).
    #[default]
    Enabled,
    /// The component is switched off by `--ablate`.
    Ablated,
}

/// How a method orders its grasp proposals before the robot tries them in turn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GraspOrdering {
    /// By the proposal generator's score.
    Score,
    /// The normal-guided force-closure filter first (feasible by score, then the rest by
    /// contact angle sum; paper Sec. III-C-3).
    NormalFilter,
}

/// A method's row in Table III.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UpdateRole {
    /// Its field rebuilt from the new scene's 16 scan views (geometry + its features).
    FullRebuild,
    /// The field the pick ran on, moved and fine-tuned on the 5 update views.
    Update,
}

/// The run's settings a method reads.
#[derive(Clone, Copy, Debug)]
pub struct MethodContext<'a> {
    /// The grasper configuration with the run's ablations applied.
    pub config: &'a Table1Config,
    /// Whether the normal-guided filter runs (`--ablate normal-filter` switches it off).
    pub normal_filter: ComponentState,
}

/// What a method gets to answer Table I queries on the eval views of one capture.
pub struct EvalInputs<'a> {
    /// The eval views.
    pub evals: &'a [&'a Frame],
    /// Their 2D-model outputs (one per eval view; empty when no method of the run reads
    /// them, see [`Method::reads_eval_2d`]).
    pub eval_2d: &'a [ViewOutput2d],
    /// The query engine of the method's own field ([`Method::trains`]), `None` for per-view
    /// methods.
    pub engine: Option<&'a QueryEngine<'a>>,
    /// The run's 2D models (the text encoder among them).
    pub models: &'a SimModels2d,
    /// Embeddings of LERF's canonical phrases.
    pub canonical: &'a [Embedding],
    /// The grasper configuration (query threshold and temperature among it).
    pub config: &'a Table1Config,
}

impl<'a> EvalInputs<'a> {
    /// The engine of the method's field, or an error naming `method`.
    pub fn engine(&self, method: &str) -> Result<&'a QueryEngine<'a>> {
        self.engine.ok_or_else(|| GrasperError::InvalidInput {
            input: format!("method {method}"),
            problem: "no trained field for a field method".into(),
        })
    }

    /// The 2D outputs of eval view `view`, or an error naming `method`.
    pub fn view_2d(&self, method: &str, view: usize) -> Result<&'a ViewOutput2d> {
        self.eval_2d
            .get(view)
            .ok_or_else(|| GrasperError::InvalidInput {
                input: format!("method {method}"),
                problem: format!("no 2D outputs of eval view {view}"),
            })
    }
}

/// One query's answer on one view: the relevance map and the 3D localisation's outcome.
#[derive(Clone, Debug, PartialEq)]
pub struct Located {
    /// Relevance per pixel of the view.
    pub map: RelevanceMap,
    /// Seconds from text to relevance map plus 3D box.
    pub seconds: f64,
    /// Why the 3D localisation is empty, if it is.
    pub empty_reason: Option<String>,
}

/// A method prepared to answer texts on one view ([`Method::prepare_view`]).
pub trait ViewQueries {
    /// The relevance map of `q` on the view (at the resolution the view was prepared at).
    fn relevance(&self, q: &TextQuery) -> Result<RelevanceMap>;
    /// Table I's query: `text` to its relevance map and 3D localisation, timed.
    fn locate(&self, text: &str) -> Result<Located>;
    /// Bytes held for this view (e.g. a field's per-camera cache; default 0).
    fn memory_bytes(&self) -> usize {
        0
    }
}

/// What a method gets to build the object cloud of a query for grasping, from the scan
/// views of one capture.
pub struct GraspInputs<'a> {
    /// The scan views.
    pub scans: &'a [&'a Frame],
    /// Their 2D-model outputs.
    pub scan_2d: &'a [ViewOutput2d],
    /// The query engine of the method's field, `None` for per-view methods.
    pub engine: Option<&'a QueryEngine<'a>>,
    /// The field's object clouds from the scan cameras at half resolution, built in one pass
    /// for the queries the stage asks (any other query is computed on demand), `None` for
    /// per-view methods.
    pub clouds: Option<&'a FieldClouds<'a>>,
    /// Embeddings of LERF's canonical phrases.
    pub canonical: &'a [Embedding],
    /// The grasper configuration.
    pub config: &'a Table1Config,
}

/// A method of the benchmark: one implementation per file, registered in
/// [`MethodRegistry`]. See the module docs for what each operation is for.
pub trait Method: Send + Sync {
    /// The id used on the command line and in results (e.g. `ours`, `lseg+depth`).
    fn id(&self) -> &str;
    /// A one-line description (`bench list`).
    fn description(&self) -> &str;
    /// The tables the method has a row in.
    fn tables(&self) -> Vec<TableId>;
    /// The feature field it trains from a capture, on the capture's shared geometry
    /// (default: none, a per-view method).
    fn trains(&self, ctx: &MethodContext<'_>) -> Option<FeatureVariant> {
        let _ = ctx;
        None
    }
    /// Whether it reads the eval views' 2D-model outputs in Table I (default: no).
    fn reads_eval_2d(&self) -> bool {
        false
    }
    /// Prepares eval view `view` (an index into [`EvalInputs::evals`]) for queries; field
    /// methods render at the view's camera with its resolution divided by `downsample` (1 for
    /// Table I), per-view methods answer at the view's own resolution. Default: a field
    /// method's own field through its query engine ([`FieldView`]); without a field, the
    /// method answers no Table I query.
    fn prepare_view<'a>(
        &'a self,
        inputs: &EvalInputs<'a>,
        view: usize,
        downsample: u32,
    ) -> Result<Box<dyn ViewQueries + 'a>> {
        if inputs.engine.is_none() {
            return Err(GrasperError::InvalidInput {
                input: format!("method {}", self.id()),
                problem: "it answers no Table I query".into(),
            });
        }
        Ok(Box::new(FieldView::new(
            inputs,
            self.id(),
            view,
            downsample,
        )?))
    }
    /// Bytes the method holds for Table I besides its per-view state: for field methods the
    /// training's peak is added by the caller; per-view methods count their 2D features here
    /// (default 0).
    fn memory_bytes(&self, inputs: &EvalInputs<'_>) -> usize {
        let _ = inputs;
        0
    }
    /// The object cloud of `q` for grasping; `None` when the method does not grasp (default).
    fn object_cloud(&self, inputs: &GraspInputs<'_>, q: &TextQuery) -> Result<Option<ObjectCloud>> {
        let _ = (inputs, q);
        Ok(None)
    }
    /// How it orders its grasp proposals (default: by score).
    fn grasp_ordering(&self, ctx: &MethodContext<'_>) -> GraspOrdering {
        let _ = ctx;
        GraspOrdering::Score
    }
    /// Its Table III role, if it has a Table III row (default: none).
    fn update_role(&self) -> Option<UpdateRole> {
        None
    }
}

/// A field method's answers on one camera: the per-camera cache of its [`QueryEngine`].
pub struct FieldView<'a> {
    engine: &'a QueryEngine<'a>,
    cache: ViewCache,
}

impl<'a> FieldView<'a> {
    /// Builds the cache of eval view `view` at its resolution divided by `downsample`.
    pub fn new(
        inputs: &EvalInputs<'a>,
        method: &str,
        view: usize,
        downsample: u32,
    ) -> Result<Self> {
        let engine = inputs.engine(method)?;
        let frame = inputs
            .evals
            .get(view)
            .ok_or_else(|| GrasperError::InvalidInput {
                input: format!("method {method}"),
                problem: format!("no eval view {view}"),
            })?;
        let cache = engine.view_cache(&camera_downsampled(&frame.camera, downsample.max(1)))?;
        Ok(Self { engine, cache })
    }
}

impl ViewQueries for FieldView<'_> {
    fn relevance(&self, q: &TextQuery) -> Result<RelevanceMap> {
        self.engine.relevance_map(&self.cache, q)
    }

    fn locate(&self, text: &str) -> Result<Located> {
        let out = self.engine.query(&self.cache, text)?;
        Ok(Located {
            map: out.map,
            seconds: out.seconds,
            empty_reason: out.localisation.empty_reason,
        })
    }

    fn memory_bytes(&self) -> usize {
        self.cache.memory_bytes()
    }
}

/// A per-view method's answers on one eval view: a relevance function of the view's own 2D
/// outputs, localised in 3D by back-projecting the >= threshold mask with the measured depth.
pub struct PerView<'a, F> {
    frame: &'a Frame,
    models: &'a SimModels2d,
    query: &'a QueryConfig,
    relevance: F,
}

impl<'a, F: Fn(&TextQuery) -> RelevanceMap> PerView<'a, F> {
    /// Answers on eval view `view` of `inputs` with `relevance`.
    pub fn new(inputs: &EvalInputs<'a>, method: &str, view: usize, relevance: F) -> Result<Self> {
        let frame = inputs
            .evals
            .get(view)
            .ok_or_else(|| GrasperError::InvalidInput {
                input: format!("method {method}"),
                problem: format!("no eval view {view}"),
            })?;
        Ok(Self {
            frame,
            models: inputs.models,
            query: &inputs.config.query,
            relevance,
        })
    }
}

impl<F: Fn(&TextQuery) -> RelevanceMap> ViewQueries for PerView<'_, F> {
    fn relevance(&self, q: &TextQuery) -> Result<RelevanceMap> {
        Ok((self.relevance)(q))
    }

    fn locate(&self, text: &str) -> Result<Located> {
        let started = Instant::now();
        let q = encode_query(&self.models.text, text)?;
        let map = (self.relevance)(&q);
        let pts = back_project_measured(self.frame, &map.mask(self.query.threshold));
        let loc = localise_points(&pts, self.query);
        Ok(Located {
            map,
            seconds: started.elapsed().as_secs_f64(),
            empty_reason: loc.empty_reason,
        })
    }
}

/// The object cloud of a field method: its field's >= threshold mask on every scan view at
/// half resolution, back-projected with the rendered depth and normals.
pub fn field_cloud(inputs: &GraspInputs<'_>, method: &str, q: &TextQuery) -> Result<ObjectCloud> {
    let missing = |what: &str| GrasperError::InvalidInput {
        input: format!("method {method}"),
        problem: format!("no {what} for a field method"),
    };
    let clouds = inputs.clouds.ok_or_else(|| missing("object clouds"))?;
    clouds.cloud(q)
}

/// Every registered method, and each table's rows in order.
#[derive(Clone, Default)]
pub struct MethodRegistry {
    methods: Vec<Arc<dyn Method>>,
    rows: BTreeMap<TableId, Vec<usize>>,
}

impl std::fmt::Debug for MethodRegistry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MethodRegistry")
            .field("methods", &self.ids())
            .finish()
    }
}

impl MethodRegistry {
    /// The built-in methods, in the paper's row order per table. THE list of built-in
    /// methods: a new built-in method is one line here.
    pub fn builtin() -> Self {
        use TableId::{Table1, Table2, Table3};
        let ours: Arc<dyn Method> = Arc::new(efd::Efd::ours());
        let rows: Vec<(Arc<dyn Method>, &[TableId])> = vec![
            (ours.clone(), &[Table1]),
            (Arc::new(lerf::Lerf::table1()), &[Table1]),
            (Arc::new(lseg::Lseg), &[Table1]),
            (Arc::new(sam_clip::SamClip), &[Table1]),
            (Arc::new(efd::Efd::no_contrastive()), &[Table1]),
            (Arc::new(efd::Efd::no_distill_module()), &[Table1]),
            (Arc::new(efd::Efd::no_efd()), &[Table1]),
            (Arc::new(lseg_depth::LsegDepth), &[Table2]),
            (Arc::new(lerf_grasp::LerfGrasp), &[Table2]),
            (Arc::new(efd::Efd::no_normal_filter()), &[Table2]),
            (ours, &[Table2]),
            (Arc::new(efd::Efd::full_rebuild()), &[Table3]),
            (Arc::new(efd::Efd::update()), &[Table3]),
            (Arc::new(lerf::Lerf::full_rebuild()), &[Table3]),
        ];
        let mut r = Self::default();
        for (m, tables) in rows {
            // The built-in list has unique ids; a clash is a programming error caught by the
            // registry's tests.
            if let Err(e) = r.add_rows(m, tables) {
                panic!("built-in method registry: {e}");
            }
        }
        r
    }

    /// Registers `method` with a row at the end of each of its tables.
    pub fn register(&mut self, method: Arc<dyn Method>) -> Result<()> {
        let tables = method.tables();
        self.add_rows(method, &tables)
    }

    /// Adds rows of `method` at the end of `tables` (each one of [`Method::tables`]). The
    /// same method object may have rows in several tables (registered in several calls); a
    /// different method under an id already registered, or a second row of one method in one
    /// table, is refused naming the id.
    pub fn add_rows(&mut self, method: Arc<dyn Method>, tables: &[TableId]) -> Result<()> {
        let id = method.id().to_owned();
        let refuse = |problem: String| GrasperError::InvalidInput {
            input: format!("method registry, method {id:?}"),
            problem,
        };
        if id.trim().is_empty() || id.contains(',') || id.contains(char::is_whitespace) {
            return Err(refuse(
                "a method id is non-empty, without commas or spaces".into(),
            ));
        }
        let declared = method.tables();
        if let Some(t) = tables.iter().find(|t| !declared.contains(t)) {
            return Err(refuse(format!(
                "it declares no row in Table {}",
                t.number()
            )));
        }
        let index = match self.methods.iter().position(|m| m.id() == id) {
            Some(i) if Arc::ptr_eq(&self.methods[i], &method) => i,
            Some(_) => return Err(refuse("registered twice under one id".into())),
            None => {
                self.methods.push(method);
                self.methods.len() - 1
            }
        };
        for t in tables {
            let rows = self.rows.entry(*t).or_default();
            if rows.contains(&index) {
                return Err(refuse(format!("registered twice in Table {}", t.number())));
            }
            rows.push(index);
        }
        Ok(())
    }

    /// Every method id, in registration order.
    pub fn ids(&self) -> Vec<&str> {
        self.methods.iter().map(|m| m.id()).collect()
    }

    /// The method with this id.
    pub fn get(&self, id: &str) -> Option<&Arc<dyn Method>> {
        self.methods.iter().find(|m| m.id() == id)
    }

    /// The method with this id, or an error listing every registered id.
    pub fn check(&self, id: &str) -> Result<&Arc<dyn Method>> {
        self.get(id).ok_or_else(|| GrasperError::InvalidInput {
            input: "methods".into(),
            problem: format!(
                "unknown method {id:?}; valid methods: {}",
                self.ids().join(", ")
            ),
        })
    }

    /// The rows of `table`, in order.
    pub fn rows(&self, table: TableId) -> Vec<&Arc<dyn Method>> {
        self.rows
            .get(&table)
            .map(|r| r.iter().map(|&i| &self.methods[i]).collect())
            .unwrap_or_default()
    }

    /// The row ids of `table`, in order.
    pub fn row_ids(&self, table: TableId) -> Vec<&str> {
        self.rows(table).into_iter().map(|m| m.id()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_rows_follow_the_paper() {
        let r = MethodRegistry::builtin();
        assert_eq!(
            r.row_ids(TableId::Table1),
            [
                "ours",
                "lerf",
                "lseg",
                "sam-clip",
                "ours-no-contrastive",
                "ours-no-distill-module",
                "ours-no-efd"
            ]
        );
        assert_eq!(
            r.row_ids(TableId::Table2),
            ["lseg+depth", "lerf+grasp", "ours-no-normal-filter", "ours"]
        );
        assert_eq!(
            r.row_ids(TableId::Table3),
            ["ours-full", "ours-update", "lerf-full"]
        );
        assert_eq!(r.ids().len(), 13);
    }

    #[test]
    fn a_second_method_under_one_id_is_refused_by_name() {
        let mut r = MethodRegistry::builtin();
        let e = r
            .register(Arc::new(sam_clip::SamClip))
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"sam-clip\"") && e.contains("twice"), "{e}");
        let e = r
            .check("nope")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("valid methods: ours, lerf"), "{e}");
    }

    #[test]
    fn one_method_may_have_rows_in_several_tables_but_one_per_table() {
        let mut r = MethodRegistry::default();
        let ours: Arc<dyn Method> = Arc::new(efd::Efd::ours());
        r.add_rows(ours.clone(), &[TableId::Table1]).unwrap();
        r.add_rows(ours.clone(), &[TableId::Table2]).unwrap();
        assert!(r.add_rows(ours.clone(), &[TableId::Table2]).is_err());
        assert!(r.add_rows(ours, &[TableId::Table3]).is_err());
        assert_eq!(r.ids(), ["ours"]);
    }
}
