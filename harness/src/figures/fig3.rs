//! Fig. 3: for the first objects visible in the figures' eval view, one strip per query:
//! the eval RGB, the ground-truth mask, then the relevance map of every Table I method that
//! ran, in row order (through each method's own [`Method::prepare_view`]: field methods at the
//! panel's resolution, per-view methods at full resolution, box-averaged), with the region at
//! or above the threshold outlined and Table I's IoU in the caption.

use std::sync::Arc;

use anyhow::Context as _;
use grasper::method::{EvalInputs, Method};
use grasper::query::{QueryEngine, RelevanceMap, canonical_embeddings, encode_query};

use super::draw::{Display, OUTLINE, Panel, coloured, outline, slug, strip, write_figure};
use super::{ChosenView, MAX_QUERIES};
use crate::registry::TableId;
use crate::stages::{Figure, FigureKind, SceneInput, Table1Products};

/// Fig. 3: one strip per query.
pub(crate) fn relevance_figures(
    input: &SceneInput<'_, '_>,
    view: &ChosenView<'_>,
    products: &Table1Products<'_>,
) -> anyhow::Result<Vec<Figure>> {
    let config = input.grasper;
    let queries: Vec<&(u16, String)> = view.visible.iter().take(MAX_QUERIES).collect();
    let scene = &input.scene.name;
    let ctx = input.method_context();
    let methods: Vec<&Arc<dyn Method>> = input
        .methods(TableId::Table1)
        .into_iter()
        .filter(|m| products.ran.iter().any(|r| r == m.id()))
        .collect();
    if queries.is_empty() || methods.is_empty() {
        return Ok(Vec::new());
    }
    let frame = view.frame;
    let models = input.models;
    let thr = config.query.threshold;
    let canonical = canonical_embeddings(&models.text)?;
    let texts = queries
        .iter()
        .map(|(_, name)| encode_query(&models.text, name))
        .collect::<Result<Vec<_>, _>>()?;
    let d = Display::of_frame(frame);
    // The figures' view as Table I saw it: its index among the eval views and its 2D outputs.
    let evals = input.eval();
    let vi = evals
        .iter()
        .position(|f| std::ptr::eq(*f, frame))
        .context("the figures' view is not an eval view")?;
    let one_view = [frame];
    let view_2d = products.eval_2d.get(vi..=vi).unwrap_or(&[]);
    // Per method, per query: the relevance map (field methods at panel resolution, the
    // per-view methods at their view's full resolution).
    let mut maps: Vec<Vec<RelevanceMap>> = Vec::new();
    for m in &methods {
        let engine = match m.trains(&ctx) {
            Some(v) => Some(QueryEngine::new(
                products.fields.field(v)?,
                &models.text,
                config.query.clone(),
                input.backend,
            )?),
            None => None,
        };
        let inputs = EvalInputs {
            evals: &one_view,
            eval_2d: view_2d,
            engine: engine.as_ref(),
            models,
            canonical: &canonical,
            config,
        };
        // At the panel's resolution (Table I's own maps at full resolution cost the same
        // again as its query time per view).
        let prepared = m.prepare_view(&inputs, 0, d.factor)?;
        maps.push(
            texts
                .iter()
                .map(|q| prepared.relevance(q))
                .collect::<Result<Vec<_>, _>>()?,
        );
    }
    let rgb = d.rgb(frame);
    let mut figures = Vec::new();
    for (k, (id, name)) in queries.iter().enumerate() {
        let gt: Vec<bool> = frame.instance.iter().map(|i| i == id).collect();
        let gt_small = d.mask(&gt);
        let mut gt_panel = d.image(
            &rgb.iter()
                .zip(&gt_small)
                .map(|(c, g)| {
                    c.map(|c| {
                        if *g {
                            [0.5 * c[0], 0.5 + 0.5 * c[1], 0.5 * c[2]]
                        } else {
                            c.map(|v| 0.4 * v)
                        }
                    })
                })
                .collect::<Vec<_>>(),
        );
        outline(&mut gt_panel, &gt_small, OUTLINE);
        let view = frame.camera.index;
        let mut panels = vec![
            Panel::new(d.image(&rgb), format!("RGB, view {view}")),
            Panel::new(gt_panel, format!("ground truth: {name}")),
        ];
        for (m, per_query) in methods.iter().zip(&maps) {
            let map = &per_query[k];
            // Box-average a full-resolution map; a panel-resolution one is shown as it is.
            let (small, mask) = if map.width == frame.width() && map.height == frame.height() {
                let small = d.block_mean(|p| Some([map.relevance[p]]));
                (small, d.mask(&map.mask(thr)))
            } else {
                anyhow::ensure!(
                    map.width == d.width && map.height == d.height,
                    "{} map of {}x{} px for a {}x{} px panel",
                    m.id(),
                    map.width,
                    map.height,
                    d.width,
                    d.height
                );
                (
                    map.relevance.iter().map(|r| Some([*r])).collect(),
                    map.mask(thr),
                )
            };
            let iou = table1_iou(input, m.id(), name, *id, frame.camera.index)
                .with_context(|| format!("no Table I record of {} for {name}", m.id()))?;
            let mut panel = d.image(&coloured(&small, 0.0, 1.0));
            outline(&mut panel, &mask, OUTLINE);
            panels.push(Panel::new(panel, format!("{} (IoU {iou:.3})", m.id())));
        }
        let names: Vec<&str> = panels.iter().map(|p| p.title.as_str()).collect();
        let caption_panels = names.join(" | ");
        panels.push(Panel::colour_bar(d.height, "0", "1", "relevance"));
        let caption = format!(
            "Fig. 3, {scene}, eval view {view}, query \"{name}\" (instance {id}): {panels}. \
             Relevance from 0 (dark blue) to 1 (yellow); red outline: relevance >= {thr} \
             (ground truth panel: the object's pixels); IoU: Table I's, at full resolution \
             (field maps shown at panel resolution).",
            panels = caption_panels,
        );
        let file = format!("fig3_relevance_q{k}_{}.png", slug(name));
        figures.push(write_figure(
            input,
            &file,
            &caption,
            FigureKind::RelevanceMap,
            &strip(&panels)?,
        )?);
    }
    Ok(figures)
}

/// Table I's IoU of `method` for the query of `instance` on eval view `view`.
pub(crate) fn table1_iou(
    input: &SceneInput<'_, '_>,
    method: &str,
    query: &str,
    instance: u16,
    view: u32,
) -> Option<f64> {
    input
        .earlier
        .query_records
        .iter()
        .find(|r| {
            r.method == method
                && r.query == query
                && r.target_instance == instance
                && r.view == view
                && r.scene == input.scene.name
        })
        .map(|r| r.iou)
}
