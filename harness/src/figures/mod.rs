//! The report's figures (the paper's Figs. 3, 4 and 5), drawn per scene from what Table I
//! (and, for Fig. 5, Table II) left behind, on one held-out eval view: [`draw`] holds the
//! drawing helpers, [`fig3`], [`fig4`] and [`fig5`] one figure each; Fig. 6 is drawn by the
//! Table III stage.
//!
//! - **Eval view.** The eval view in which the most objects are visible (at least
//!   `grasper.min_visible_px` ground-truth pixels, Table I's rule); ties go to the first.
//! - **Fig. 3** ([`FigureKind::RelevanceMap`]). For the first [`MAX_QUERIES`] objects of the scene
//!   (scene order) visible in that view, one strip per query: the eval RGB, the ground-truth
//!   mask, then the relevance map of every Table I method that ran, in row order (each
//!   method's own view queries: field methods from Table I's fields at the panel's
//!   resolution, per-view methods from the view's own 2D outputs at full resolution,
//!   box-averaged), the region
//!   at or above the threshold outlined. The caption gives each method's IoU from Table I's record
//!   of that query and view (full resolution; at most 320 px wide the panels are Table I's
//!   maps themselves).
//! - **Fig. 4** ([`FigureKind::DepthNormal`]). The `ours` field's rendered depth and normals at
//!   that view against the frame's ground truth: `[rendered depth | GT depth | |depth error| |
//!   rendered normals | GT normals]`, with the mean absolute depth error (mm) and the mean
//!   normal angle error (deg) over the valid pixels (a ground-truth surface and rendered alpha
//!   >= [`MIN_ALPHA`]).
//! - **Fig. 5** ([`FigureKind::GraspProposals`]). For the first graspable object (scene order)
//!   that the `ours` field localises in 3D and whose `ours` object cloud (every scan view at
//!   half resolution) gives proposals: the proposal generator with Table II's trial-0 seed,
//!   then the normal-guided filter, all taken from Table II's products when Table II runs
//!   `ours` (it then draws the figure itself, [`fig5::from_products`]), else built here; the best [`DRAWN_PROPOSALS`] drawn ([`grasp::draw`]) before and after
//!   the filter on a crop around the object, in the view where it shows most.
//! - **Grasp keyframes** ([`FigureKind::GraspKeyframes`], [`grasps`]). Drawn by the Table II
//!   stage: per scene and method, the first successful trial and the first trial of each
//!   failure reason that reached the simulation, one panel per keyframe (pre-grasp, closed,
//!   lifted, hold end) rendered with the robot from a fixed overview camera.
//!
//! A figure whose inputs did not run (no `ours` field, no baseline, nothing visible) is left out
//! without a failure; an error while computing or writing a figure is recorded as a failure of
//! stage `figures` and the other figures are still drawn. Panels are at most
//! [`draw::MAX_PANEL_WIDTH_PX`] wide: the view is box-averaged by the smallest integer factor that fits.

pub mod draw;
pub mod fig3;
pub mod fig4;
pub mod fig5;
pub mod grasps;

use grasper::features::FeatureField;
use grasper::query::QueryEngine;
use scenes::frame::Frame;

pub use draw::save_png_small;

use crate::registry::TableId;
use crate::stages::{Figure, FigureKind, SceneInput, SceneResult, SceneStage, Table1Products};

/// Name of the stage (in failures, timings and `config.json`).
pub const STAGE_NAME: &str = "figures";

/// Fig. 3 draws at most this many queries per scene.
pub const MAX_QUERIES: usize = 3;

/// Fig. 5 draws this many of the best-scoring proposals.
pub const DRAWN_PROPOSALS: usize = 20;

/// Fig. 4 counts a pixel as rendered when its accumulated alpha is at least this.
pub const MIN_ALPHA: f32 = 0.5;

/// Why a scene has no figure: it has no eval view.
pub(crate) const NO_EVAL_VIEW: &str = "the scene has no eval view";

/// Why a scene has no Fig. 5: the `ours` field gave no proposals to draw.
pub(crate) const NO_PROPOSALS: &str =
    "no graspable object that the `ours` field localises in 3D gave proposals";

/// Why a scene has no figure of the `ours` field.
pub(crate) fn no_ours_note(input: &SceneInput<'_, '_>) -> String {
    format!(
        "no `{}` field: no Table I method that trains it has a row on this scene",
        input.grasper.ours_variant.id()
    )
}

/// The figures stage: Figs. 3, 4 and 5 of the paper for every scene (runs with Table I).
pub struct FiguresStage;

/// The `ours` field of Figs. 4 and 5: Table I's field of the run's `ours` variant, when a
/// Table I method that trains that variant got a row.
pub fn ours_field<'t>(
    input: &SceneInput<'_, '_>,
    products: &'t Table1Products<'_>,
) -> Option<&'t FeatureField> {
    let ctx = input.method_context();
    let ours = input.grasper.ours_variant;
    input
        .methods(TableId::Table1)
        .iter()
        .filter(|m| products.ran.iter().any(|r| r == m.id()))
        .any(|m| m.trains(&ctx) == Some(ours))
        .then(|| products.fields.field(ours).ok())
        .flatten()
}

/// Whether Table II will draw Fig. 5 from its own products: Table II is requested with a
/// method that trains the `ours` field.
pub fn table2_draws_fig5(input: &SceneInput<'_, '_>) -> bool {
    let ctx = input.method_context();
    input
        .methods(TableId::Table2)
        .iter()
        .any(|m| m.trains(&ctx) == Some(input.grasper.ours_variant))
}

impl SceneStage for FiguresStage {
    fn name(&self) -> &'static str {
        STAGE_NAME
    }

    fn table(&self) -> Option<TableId> {
        Some(TableId::Table1)
    }

    fn run(&self, input: &SceneInput<'_, '_>, out: &mut SceneResult) -> anyhow::Result<()> {
        let evals = input.eval();
        let kinds = [
            FigureKind::RelevanceMap,
            FigureKind::DepthNormal,
            FigureKind::GraspProposals,
        ];
        let Some(view) = chosen_eval_view(&evals, input) else {
            for kind in kinds {
                out.no_figure(kind, NO_EVAL_VIEW);
            }
            return Ok(());
        };
        let Some(products) = input.products.table1.get() else {
            for kind in kinds {
                out.no_figure(kind, "Table I left no fields or maps (see its failures)");
            }
            return Ok(());
        };
        input.progress.set_length(3);
        input
            .progress
            .set_message(format!("figures {}", input.scene.name));
        let config = input.grasper;
        let ours = ours_field(input, products);
        let figures_before = out.figures.len();
        let mut record = |what: &str, r: anyhow::Result<Vec<Figure>>| match r {
            Ok(figs) => out.figures.extend(figs),
            Err(e) => out.fail(STAGE_NAME, None, format!("{what}: {e:#}")),
        };
        record(
            "Fig. 3 (relevance maps)",
            fig3::relevance_figures(input, &view, products),
        );
        input.progress.inc(1);
        if let Some(ours) = ours {
            record(
                "Fig. 4 (depth and normals)",
                fig4::depth_normal_figure(input, &view, ours),
            );
        }
        input.progress.inc(1);
        if let Some(ours) = ours.filter(|_| !table2_draws_fig5(input)) {
            let figs = QueryEngine::new(
                ours,
                &input.models.text,
                config.query.clone(),
                input.backend,
            )
            .map_err(anyhow::Error::from)
            .and_then(|engine| fig5::computed(input, &view, &engine));
            record("Fig. 5 (grasp proposals)", figs);
        }
        let drawn = |kind: FigureKind, out: &SceneResult| {
            out.figures[figures_before..].iter().any(|f| f.kind == kind)
        };
        let failed = |label: &str, out: &SceneResult| {
            out.failures
                .iter()
                .any(|f| f.stage == STAGE_NAME && f.reason.starts_with(label))
        };
        if !drawn(FigureKind::RelevanceMap, out) && !failed("Fig. 3", out) {
            let reason = if view.visible.is_empty() {
                format!(
                    "no object shows at least {} px in eval view {}",
                    view.min_px, view.frame.camera.index
                )
            } else {
                "no Table I method has a row on this scene".to_owned()
            };
            out.no_figure(FigureKind::RelevanceMap, reason);
        }
        if ours.is_none() {
            let no_ours = no_ours_note(input);
            out.no_figure(FigureKind::DepthNormal, no_ours.clone());
            if !table2_draws_fig5(input) {
                out.no_figure(FigureKind::GraspProposals, no_ours);
            }
        } else if !table2_draws_fig5(input)
            && !drawn(FigureKind::GraspProposals, out)
            && !failed("Fig. 5", out)
        {
            out.no_figure(FigureKind::GraspProposals, NO_PROPOSALS);
        }
        input.progress.inc(1);
        Ok(())
    }
}

/// scene order.
pub(crate) struct ChosenView<'a> {
    pub(crate) frame: &'a Frame,
    pub(crate) visible: Vec<(u16, String)>,
    pub(crate) min_px: usize,
}

pub(crate) fn pixels_of(frame: &Frame, instance: u16) -> usize {
    frame.instance.iter().filter(|id| **id == instance).count()
}

/// The eval view with the most visible objects (first on ties), `None` without eval views.
pub(crate) fn chosen_eval_view<'a>(
    evals: &[&'a Frame],
    input: &SceneInput<'_, '_>,
) -> Option<ChosenView<'a>> {
    let min_px = input.grasper.min_visible();
    let mut best: Option<ChosenView<'a>> = None;
    for frame in evals {
        let visible: Vec<(u16, String)> = input
            .scene
            .objects
            .iter()
            .filter(|o| pixels_of(frame, o.instance_id) >= min_px)
            .map(|o| (o.instance_id, o.type_name.clone()))
            .collect();
        if best
            .as_ref()
            .is_none_or(|b| visible.len() > b.visible.len())
        {
            best = Some(ChosenView {
                frame,
                visible,
                min_px,
            });
        }
    }
    best
}

#[cfg(test)]
pub(crate) mod test_frames {
    use glam::Vec3;
    use scenes::frame::Frame;

    /// A 4 x 3 view of a surface 1 m away with normals +z, except pixel 0 (no surface).
    pub(crate) fn flat_frame() -> Frame {
        use scenes::camera::{CameraView, Intrinsics, ViewRole};
        let n = 12;
        let mut gt_depth_m = vec![1.0; n];
        gt_depth_m[0] = 0.0;
        let mut normal_world = vec![Vec3::Z; n];
        normal_world[0] = Vec3::ZERO;
        Frame {
            camera: CameraView {
                index: 0,
                role: ViewRole::Eval,
                intrinsics: Intrinsics {
                    width: 4,
                    height: 3,
                    fx: 10.0,
                    fy: 10.0,
                    cx: 2.0,
                    cy: 1.5,
                },
                world_from_camera: glam::Mat4::IDENTITY,
                wrist_joints_rad: None,
            },
            rgb: vec![[0; 3]; n],
            depth_m: gt_depth_m.clone(),
            gt_depth_m,
            instance: vec![0; n],
            normal_world,
        }
    }
}
