//! The report's figures (the paper's Figs. 3, 4 and 5), drawn per scene from what Table I
//! left behind, on one held-out eval view.
//!
//! - **Eval view.** The eval view in which the most objects are visible (at least
//!   `grasper.min_visible_px` ground-truth pixels, Table I's rule); ties go to the first.
//! - **Fig. 3** ([`FigureKind::RelevanceMap`]). For the first [`MAX_QUERIES`] objects of the scene
//!   (scene order) visible in that view, one strip per query: the eval RGB, the ground-truth
//!   mask, then the relevance map of every Table I method that ran, in row order (field methods
//!   from the stashed fields through [`QueryEngine`] at the panel's resolution, `lseg` and
//!   `sam-clip` from the view's own 2D outputs at full resolution, box-averaged), the region
//!   at or above the threshold outlined. The caption gives each method's IoU from Table I's record
//!   of that query and view (full resolution; at most 320 px wide the panels are Table I's
//!   maps themselves).
//! - **Fig. 4** ([`FigureKind::DepthNormal`]). The `ours` field's rendered depth and normals at
//!   that view against the frame's ground truth: `[rendered depth | GT depth | |depth error| |
//!   rendered normals | GT normals]`, with the mean absolute depth error (mm) and the mean
//!   normal angle error (deg) over the valid pixels (a ground-truth surface and rendered alpha
//!   >= [`MIN_ALPHA`]).
//! - **Fig. 5** ([`FigureKind::GraspProposals`]). For the first graspable object (scene order)
//!   that the `ours` field localises in 3D and whose `ours` object cloud (built as the Table II
//!   stage builds it: every scan view at half resolution) gives proposals: the proposal generator with Table II's trial-0 seed, then the
//!   normal-guided filter; the best [`DRAWN_PROPOSALS`] drawn ([`grasp::draw`]) before and after
//!   the filter on a crop around the object, in the view where it shows most.
//!
//! A figure whose inputs did not run (no `ours` field, no baseline, nothing visible) is left out
//! without a failure; an error while computing or writing a figure is recorded as a failure of
//! stage `figures` and the other figures are still drawn. Panels are at most
//! [`MAX_PANEL_WIDTH_PX`] wide: the view is box-averaged by the smallest integer factor that fits.

use std::path::PathBuf;

use anyhow::Context as _;
use glam::Vec3;
use grasp::draw::{Pinhole, draw_proposals};
use grasp::normal_filter;
use grasper::baselines::{lseg_relevance, sam_clip_relevance};
use grasper::clouds::{cloud_views, field_object_cloud_cached};
use grasper::eval::{Method, Table1Config, perceive};
use grasper::features::FeatureField;
use grasper::frames::{camera_downsampled, camera_of};
use grasper::query::{QueryEngine, RelevanceMap, canonical_embeddings, encode_query};
use image::{Rgb, RgbImage, imageops};
use perception::SceneContext;
use scenes::frame::Frame;
use splat::{Channel, ChannelSet, CpuRasterizer, Rasterizer};

use crate::grasping::{cloud_cameras, cloud_proposals, graspable_objects, proposal_seed};
use crate::registry::TableId;
use crate::stages::{Figure, FigureKind, SceneInput, SceneResult, SceneStage};
use crate::table1::{FIELDS_KEY, grasper_config};

/// Name of the stage (in failures, timings and `config.json`).
pub const STAGE_NAME: &str = "figures";

/// Panels are at most this wide (px); the view is box-averaged by an integer factor.
pub const MAX_PANEL_WIDTH_PX: u32 = 320;

/// White gap between the panels of a strip (px).
pub const PANEL_GAP_PX: u32 = 4;

/// Fig. 3 draws at most this many queries per scene.
pub const MAX_QUERIES: usize = 3;

/// Fig. 5 draws this many of the best-scoring proposals.
pub const DRAWN_PROPOSALS: usize = 20;

/// Fig. 4 counts a pixel as rendered when its accumulated alpha is at least this.
pub const MIN_ALPHA: f32 = 0.5;

/// Outline colour of masks (red).
const OUTLINE: Rgb<u8> = Rgb([255, 40, 40]);

/// Colour of pixels without a value (no surface, not rendered).
const NO_VALUE: Rgb<u8> = Rgb([0, 0, 0]);

/// The figures stage: Figs. 3, 4 and 5 of the paper for every scene (runs with Table I).
pub struct FiguresStage;

impl SceneStage for FiguresStage {
    fn name(&self) -> &'static str {
        STAGE_NAME
    }

    fn table(&self) -> Option<TableId> {
        Some(TableId::Table1)
    }

    fn run(&self, input: &SceneInput<'_>, out: &mut SceneResult) -> anyhow::Result<()> {
        let config = grasper_config(input.config);
        let evals = input.eval();
        let Some(view) = chosen_eval_view(&evals, input, &config) else {
            return Ok(());
        };
        input.progress.set_length(3);
        input
            .progress
            .set_message(format!("figures {}", input.scene.name));
        let stash = input.stash.get::<Vec<FeatureField>>(FIELDS_KEY);
        let methods = methods_that_ran(input, &config, stash.as_deref().map_or(&[], Vec::as_slice));
        let ours = methods
            .iter()
            .find(|(m, _)| *m == Method::Ours)
            .and_then(|(_, f)| *f);
        let mut record = |what: &str, r: anyhow::Result<Vec<Figure>>| match r {
            Ok(figs) => out.figures.extend(figs),
            Err(e) => out.fail(STAGE_NAME, None, format!("{what}: {e:#}")),
        };
        record(
            "Fig. 3 (relevance maps)",
            relevance_figures(input, &config, &view, &methods),
        );
        input.progress.inc(1);
        if let Some(ours) = ours {
            record(
                "Fig. 4 (depth and normals)",
                depth_normal_figure(input, &view, ours),
            );
        }
        input.progress.inc(1);
        if let Some(ours) = ours {
            record(
                "Fig. 5 (grasp proposals)",
                grasp_figure(input, &config, &view, ours),
            );
        }
        input.progress.inc(1);
        Ok(())
    }
}

/// The Table I methods that produced a row for this scene, in row order, each field method
/// with its trained field. Table I stashes the fields of the field methods that ran, in
/// method order; when the counts do not match, fields are matched by variant instead (`ours`
/// by the run's `ours_variant`).
fn methods_that_ran<'f>(
    input: &SceneInput<'_>,
    config: &Table1Config,
    fields: &'f [FeatureField],
) -> Vec<(Method, Option<&'f FeatureField>)> {
    let scene = &input.scene.name;
    let ran: Vec<Method> = input
        .methods(TableId::Table1)
        .into_iter()
        .filter(|id| {
            input
                .earlier
                .method_costs
                .iter()
                .any(|c| c.method == *id && c.scene == *scene)
        })
        .filter_map(Method::from_id)
        .collect();
    let field_methods = ran
        .iter()
        .filter(|m| config.variant_of(**m).is_some())
        .count();
    let mut in_order = fields.iter();
    ran.into_iter()
        .filter_map(|m| {
            let Some(variant) = config.variant_of(m) else {
                return Some((m, None));
            };
            let ff = if field_methods == fields.len() {
                in_order.next()
            } else {
                fields.iter().find(|f| f.variant == variant)
            };
            ff.map(|f| (m, Some(f)))
        })
        .collect()
}

/// The eval view of the figures and the objects visible in it (instance id, type name), in
/// scene order.
struct ChosenView<'a> {
    frame: &'a Frame,
    visible: Vec<(u16, String)>,
    min_px: usize,
}

fn pixels_of(frame: &Frame, instance: u16) -> usize {
    frame.instance.iter().filter(|id| **id == instance).count()
}

/// The eval view with the most visible objects (first on ties), `None` without eval views.
fn chosen_eval_view<'a>(
    evals: &[&'a Frame],
    input: &SceneInput<'_>,
    config: &Table1Config,
) -> Option<ChosenView<'a>> {
    let min_px = config.min_visible();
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

/// A file-name-safe form of a text (lower-case letters and digits, `-` elsewhere).
fn slug(text: &str) -> String {
    let s: String = text
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect();
    s.trim_matches('-').to_owned()
}

/// Display size of a view: box-averaged by `factor`, at most [`MAX_PANEL_WIDTH_PX`] wide.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Display {
    /// Source width (px).
    src_width: u32,
    /// Source height (px).
    src_height: u32,
    /// Box size (px).
    factor: u32,
    /// Panel width (px).
    width: u32,
    /// Panel height (px).
    height: u32,
}

impl Display {
    fn of(width: u32, height: u32) -> Self {
        let factor = width.div_ceil(MAX_PANEL_WIDTH_PX).max(1);
        Self {
            src_width: width,
            src_height: height,
            factor,
            width: (width / factor).max(1),
            height: (height / factor).max(1),
        }
    }

    fn of_frame(frame: &Frame) -> Self {
        Self::of(frame.width(), frame.height())
    }

    /// Per panel pixel, the mean of the values of its `factor x factor` block; `None` when
    /// fewer than half of the block's pixels have a value.
    fn block_mean<const K: usize>(
        &self,
        at: impl Fn(usize) -> Option<[f32; K]>,
    ) -> Vec<Option<[f32; K]>> {
        let f = self.factor as usize;
        let sw = self.src_width as usize;
        let sh = self.src_height as usize;
        let mut v = Vec::with_capacity(self.width as usize * self.height as usize);
        for y in 0..self.height as usize {
            for x in 0..self.width as usize {
                let (mut sum, mut n, mut total) = ([0.0f32; K], 0usize, 0usize);
                for sy in y * f..((y + 1) * f).min(sh) {
                    for sx in x * f..((x + 1) * f).min(sw) {
                        total += 1;
                        if let Some(a) = at(sy * sw + sx) {
                            n += 1;
                            for (s, a) in sum.iter_mut().zip(a) {
                                *s += a;
                            }
                        }
                    }
                }
                v.push((n > 0 && 2 * n >= total).then(|| sum.map(|s| s / n as f32)));
            }
        }
        v
    }

    /// The panel of per-pixel colours (`None` drawn as [`NO_VALUE`]).
    fn image(&self, colours: &[Option<[f32; 3]>]) -> RgbImage {
        RgbImage::from_fn(self.width, self.height, |x, y| {
            match colours[(y * self.width + x) as usize] {
                Some(c) => Rgb(c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)),
                None => NO_VALUE,
            }
        })
    }

    /// A full-resolution mask at panel resolution (a panel pixel is in when at least half
    /// of its block is).
    fn mask(&self, mask: &[bool]) -> Vec<bool> {
        self.block_mean(|p| Some([f32::from(u8::from(mask[p]))]))
            .into_iter()
            .map(|m| m.is_some_and(|[v]| v >= 0.5))
            .collect()
    }

    /// The frame's RGB at panel resolution.
    fn rgb(&self, frame: &Frame) -> Vec<Option<[f32; 3]>> {
        self.block_mean(|p| Some(frame.rgb[p].map(|c| f32::from(c) / 255.0)))
    }
}

/// Viridis-like colour map (piecewise linear through five of viridis' colours), `t` in [0, 1].
fn colour_map(t: f32) -> [f32; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [0.267, 0.005, 0.329],
        [0.231, 0.322, 0.545],
        [0.129, 0.569, 0.549],
        [0.369, 0.788, 0.384],
        [0.992, 0.906, 0.145],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (STOPS.len() - 1) as f32;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let w = x - i as f32;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    [0, 1, 2].map(|k| a[k] + w * (b[k] - a[k]))
}

/// Values mapped through [`colour_map`] over `[lo, hi]`.
fn coloured(values: &[Option<[f32; 1]>], lo: f32, hi: f32) -> Vec<Option<[f32; 3]>> {
    let span = (hi - lo).max(1e-12);
    values
        .iter()
        .map(|v| v.map(|[x]| colour_map((x - lo) / span)))
        .collect()
}

/// Paints the boundary of `mask` (in-mask pixels with a 4-neighbour outside it or on the
/// image border).
fn outline(image: &mut RgbImage, mask: &[bool], colour: Rgb<u8>) {
    let (w, h) = (image.width() as i64, image.height() as i64);
    let inside = |x: i64, y: i64| x >= 0 && y >= 0 && x < w && y < h && mask[(y * w + x) as usize];
    for y in 0..h {
        for x in 0..w {
            if inside(x, y)
                && !(inside(x - 1, y) && inside(x + 1, y) && inside(x, y - 1) && inside(x, y + 1))
            {
                image.put_pixel(x as u32, y as u32, colour);
            }
        }
    }
}

/// Panels side by side with [`PANEL_GAP_PX`] white gaps (all panels as tall as the tallest).
fn strip(panels: &[RgbImage]) -> RgbImage {
    let height = panels.iter().map(RgbImage::height).max().unwrap_or(1);
    let width = panels.iter().map(RgbImage::width).sum::<u32>()
        + PANEL_GAP_PX * (panels.len().saturating_sub(1) as u32);
    let mut s = RgbImage::from_pixel(width.max(1), height, Rgb([255, 255, 255]));
    let mut x = 0i64;
    for p in panels {
        imageops::replace(&mut s, p, x, 0);
        x += i64::from(p.width() + PANEL_GAP_PX);
    }
    s
}

/// Writes a PNG with the best deflate compression and adaptive filtering (measured on
/// paper-00: the Fig. 5 strip 127 KB instead of 215 KB at the default setting; the noisy
/// Fig. 3 and Fig. 4 strips stay at 280-370 KB either way), through a temporary file and a
/// rename.
pub(crate) fn save_png_small(image: &RgbImage, path: &std::path::Path) -> anyhow::Result<()> {
    use image::ImageEncoder as _;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    let mut bytes = Vec::new();
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Best, FilterType::Adaptive)
        .write_image(
            image.as_raw(),
            image.width(),
            image.height(),
            image::ExtendedColorType::Rgb8,
        )
        .with_context(|| format!("{}", path.display()))?;
    crate::scenes_cmd::write_atomic(path, &bytes)
}

/// Declares and writes one figure.
fn write_figure(
    input: &SceneInput<'_>,
    file_name: &str,
    caption: &str,
    kind: FigureKind,
    image: &RgbImage,
) -> anyhow::Result<Figure> {
    let (path, figure): (PathBuf, Figure) = input.figure(file_name, caption, kind);
    save_png_small(image, &path)?;
    Ok(figure)
}

/// Fig. 3: one strip per query.
fn relevance_figures(
    input: &SceneInput<'_>,
    config: &Table1Config,
    view: &ChosenView<'_>,
    methods: &[(Method, Option<&FeatureField>)],
) -> anyhow::Result<Vec<Figure>> {
    let queries: Vec<&(u16, String)> = view.visible.iter().take(MAX_QUERIES).collect();
    let scene = &input.scene.name;
    if queries.is_empty() || methods.is_empty() {
        return Ok(Vec::new());
    }
    let frame = view.frame;
    let models = input.models;
    let thr = config.query.threshold;
    let temperature = config.query.temperature;
    let canonical = canonical_embeddings(&models.text)?;
    let texts = queries
        .iter()
        .map(|(_, name)| encode_query(&models.text, name))
        .collect::<Result<Vec<_>, _>>()?;
    let d = Display::of_frame(frame);
    // Per method, per query: the relevance map (field methods at panel resolution, the
    // per-view baselines at full resolution).
    let mut maps: Vec<Vec<RelevanceMap>> = Vec::new();
    let needs_2d = methods.iter().any(|(_, f)| f.is_none());
    let out2d = if needs_2d {
        let ctx = SceneContext::from_scene(
            u64::from(input.index),
            input.scene,
            models.text.vocabulary(),
        )?;
        perceive(&[frame], &ctx, models)?.into_iter().next()
    } else {
        None
    };
    for (m, ff) in methods {
        let per_query = match (ff, m, &out2d) {
            (Some(ff), _, _) => {
                // At the panel's resolution (Table I's own maps at full resolution cost the
                // same again as its query time per view).
                let engine = QueryEngine::new(ff, &models.text, config.query.clone())?;
                let cache = engine.view_cache(&camera_downsampled(&frame.camera, d.factor))?;
                texts
                    .iter()
                    .map(|q| engine.relevance_map(&cache, q))
                    .collect::<Result<Vec<_>, _>>()?
            }
            (None, Method::Lseg, Some(o)) => texts
                .iter()
                .map(|q| lseg_relevance(&o.dense, q, &canonical, temperature))
                .collect(),
            (None, _, Some(o)) => texts
                .iter()
                .map(|q| sam_clip_relevance(&o.features, q, &canonical, temperature))
                .collect(),
            (None, _, None) => anyhow::bail!("no 2D outputs for {}", m.id()),
        };
        maps.push(per_query);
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
        let mut panels = vec![d.image(&rgb), gt_panel];
        let mut names = vec!["RGB".to_owned(), "ground truth".to_owned()];
        for ((m, _), per_query) in methods.iter().zip(&maps) {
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
            panels.push(panel);
            names.push(format!("{} (IoU {iou:.3})", m.id()));
        }
        let caption = format!(
            "Fig. 3, {scene}, eval view {view}, query \"{name}\" (instance {id}): {panels}. \
             Relevance from 0 (dark blue) to 1 (yellow); red outline: relevance >= {thr} \
             (ground truth panel: the object's pixels); IoU: Table I's, at full resolution \
             (field maps shown at panel resolution).",
            view = frame.camera.index,
            panels = names.join(" | "),
        );
        let file = format!("fig3_relevance_q{k}_{}.png", slug(name));
        figures.push(write_figure(
            input,
            &file,
            &caption,
            FigureKind::RelevanceMap,
            &strip(&panels),
        )?);
    }
    Ok(figures)
}

/// Table I's IoU of `method` for the query of `instance` on eval view `view`.
fn table1_iou(
    input: &SceneInput<'_>,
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

/// Depth and normal errors of a render against the frame's ground truth.
#[derive(Clone, Copy, Debug, PartialEq)]
struct DepthNormalErrors {
    /// Pixels with a ground-truth surface and rendered alpha >= [`MIN_ALPHA`].
    valid_px: usize,
    /// Mean absolute depth error over them (m).
    mean_abs_depth_m: f64,
    /// Mean angle between rendered and ground-truth normals (rad), over the valid pixels
    /// whose rendered normal is not degenerate.
    mean_normal_angle_rad: f64,
    /// 95th percentile of the absolute depth error (m), the error colour scale.
    p95_abs_depth_m: f32,
}

/// The `pct`-th percentile (nearest rank below) of sorted values, `None` when empty.
fn percentile(sorted: &[f32], pct: usize) -> Option<f32> {
    let n = sorted.len();
    sorted
        .get((n * pct / 100).min(n.saturating_sub(1)))
        .copied()
}

/// Rendered (expected depth / alpha) depth of pixel `p`, `None` below [`MIN_ALPHA`].
fn rendered_depth(depth: &[f32], alpha: &[f32], p: usize) -> Option<f32> {
    (alpha[p] >= MIN_ALPHA).then(|| depth[p] / alpha[p])
}

/// The unit rendered normal of pixel `p`.
fn rendered_normal(normal: &[f32], alpha: &[f32], p: usize) -> Option<Vec3> {
    if alpha[p] < MIN_ALPHA {
        return None;
    }
    Vec3::from_slice(&normal[3 * p..3 * p + 3]).try_normalize()
}

fn gt_surface(frame: &Frame, p: usize) -> bool {
    frame.gt_depth_m[p] > 0.0 && frame.normal_world[p].length_squared() > 0.25
}

fn depth_normal_errors(
    frame: &Frame,
    depth: &[f32],
    normal: &[f32],
    alpha: &[f32],
) -> DepthNormalErrors {
    let mut abs_err: Vec<f32> = Vec::new();
    let (mut sum_d, mut sum_a, mut n_a) = (0.0f64, 0.0f64, 0usize);
    for p in 0..frame.gt_depth_m.len() {
        if !gt_surface(frame, p) {
            continue;
        }
        let Some(z) = rendered_depth(depth, alpha, p) else {
            continue;
        };
        let e = (z - frame.gt_depth_m[p]).abs();
        abs_err.push(e);
        sum_d += f64::from(e);
        if let Some(n) = rendered_normal(normal, alpha, p) {
            let c = n
                .dot(frame.normal_world[p].normalize_or_zero())
                .clamp(-1.0, 1.0);
            sum_a += f64::from(c.acos());
            n_a += 1;
        }
    }
    let valid_px = abs_err.len();
    abs_err.sort_by(f32::total_cmp);
    let p95 = percentile(&abs_err, 95).unwrap_or(0.0);
    DepthNormalErrors {
        valid_px,
        mean_abs_depth_m: if valid_px > 0 {
            sum_d / valid_px as f64
        } else {
            0.0
        },
        mean_normal_angle_rad: if n_a > 0 { sum_a / n_a as f64 } else { 0.0 },
        p95_abs_depth_m: p95,
    }
}

/// Fig. 4: the `ours` field's depth and normals against ground truth.
fn depth_normal_figure(
    input: &SceneInput<'_>,
    view: &ChosenView<'_>,
    ours: &FeatureField,
) -> anyhow::Result<Vec<Figure>> {
    let frame = view.frame;
    let camera = camera_of(&frame.camera);
    let (r, _) = CpuRasterizer::default()
        .forward(
            &ours.field,
            &camera,
            ChannelSet::of(&[Channel::Depth, Channel::Normal]),
        )
        .context("rendering the ours field")?;
    let n_px = frame.gt_depth_m.len();
    anyhow::ensure!(
        r.depth.len() == n_px && r.alpha.len() == n_px && r.normal.len() == 3 * n_px,
        "render of {} px for a view of {n_px} px",
        r.alpha.len()
    );
    let errors = depth_normal_errors(frame, &r.depth, &r.normal, &r.alpha);
    let mut gt_depths: Vec<f32> = (0..n_px)
        .filter(|p| gt_surface(frame, *p))
        .map(|p| frame.gt_depth_m[p])
        .collect();
    gt_depths.sort_by(f32::total_cmp);
    let (lo, hi) = match (percentile(&gt_depths, 2), percentile(&gt_depths, 98)) {
        (Some(lo), Some(hi)) if hi > lo => (lo, hi),
        _ => (0.0, 1.0),
    };
    let err_max = errors.p95_abs_depth_m.max(0.001);
    let d = Display::of_frame(frame);
    let normal_colour = |n: Vec3| ((n + Vec3::ONE) * 0.5).to_array();
    let rendered = d.block_mean(|p| rendered_depth(&r.depth, &r.alpha, p).map(|z| [z]));
    let gt = d.block_mean(|p| gt_surface(frame, p).then(|| [frame.gt_depth_m[p]]));
    let err = d.block_mean(|p| {
        if !gt_surface(frame, p) {
            return None;
        }
        rendered_depth(&r.depth, &r.alpha, p).map(|z| [(z - frame.gt_depth_m[p]).abs()])
    });
    let rn = d.block_mean(|p| rendered_normal(&r.normal, &r.alpha, p).map(normal_colour));
    let gn = d.block_mean(|p| {
        gt_surface(frame, p).then(|| normal_colour(frame.normal_world[p].normalize_or_zero()))
    });
    let panels = [
        d.image(&coloured(&rendered, lo, hi)),
        d.image(&coloured(&gt, lo, hi)),
        d.image(&coloured(&err, 0.0, err_max)),
        d.image(&rn),
        d.image(&gn),
    ];
    let caption = format!(
        "Fig. 4, {scene}, eval view {view}, ours field: rendered depth | ground-truth depth | \
         |depth error| | rendered normals | ground-truth normals. Mean abs depth error \
         {dmm:.1} mm, mean normal angle error {deg:.1} deg over {n} valid pixels ({pct:.0} % of \
         the view: a ground-truth surface and rendered alpha >= {MIN_ALPHA}). Depth colours \
         {lo:.2} to {hi:.2} m (2nd to 98th percentile of the ground truth), error colours 0 to {emm:.1} mm (95th percentile), normals (world \
         frame) as (n + 1) / 2 in RGB, black: no value.",
        scene = input.scene.name,
        view = frame.camera.index,
        dmm = 1000.0 * errors.mean_abs_depth_m,
        deg = errors.mean_normal_angle_rad.to_degrees(),
        n = errors.valid_px,
        pct = 100.0 * errors.valid_px as f64 / n_px.max(1) as f64,
        emm = 1000.0 * err_max,
    );
    Ok(vec![write_figure(
        input,
        "fig4_depth_normals.png",
        &caption,
        FigureKind::DepthNormal,
        &strip(&panels),
    )?])
}

/// A crop `[x0, y0, width, height]` (px) of the frame around the object's pixels with the
/// panel's aspect ratio: three times the object's extent, at least a quarter of the view.
fn crop_around(frame: &Frame, instance: u16, d: &Display) -> [u32; 4] {
    let (w, h) = (frame.width(), frame.height());
    let (mut u0, mut v0, mut u1, mut v1) = (w, h, 0, 0);
    for (p, id) in frame.instance.iter().enumerate() {
        if *id == instance {
            let (u, v) = ((p as u32) % w, (p as u32) / w);
            (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
        }
    }
    if u0 > u1 {
        return [0, 0, w, h];
    }
    let aspect = d.height as f32 / d.width as f32;
    let extent = ((u1 - u0 + 1) as f32).max((v1 - v0 + 1) as f32 / aspect);
    let cw = (3.0 * extent)
        .max(w as f32 / 4.0)
        .min(w as f32)
        .min(h as f32 / aspect);
    let (cw, ch) = (
        cw.round().max(1.0) as u32,
        (cw * aspect).round().max(1.0) as u32,
    );
    let centre = |a: u32, b: u32, size: u32, limit: u32| {
        let c = (a + b) / 2;
        c.saturating_sub(size / 2).min(limit.saturating_sub(size))
    };
    [
        centre(u0, u1, cw, w),
        centre(v0, v1, ch, h),
        cw.min(w),
        ch.min(h),
    ]
}

/// Fig. 5: proposals on the `ours` object cloud before and after the normal filter.
fn grasp_figure(
    input: &SceneInput<'_>,
    config: &Table1Config,
    view: &ChosenView<'_>,
    ours: &FeatureField,
) -> anyhow::Result<Vec<Figure>> {
    let targets = graspable_objects(input);
    if targets.is_empty() {
        return Ok(Vec::new());
    }
    let models = input.models;
    let engine = QueryEngine::new(ours, &models.text, config.query.clone())?;
    let scans = input.scan();
    let cameras = cloud_cameras(&scans);
    // The scan views' caches and renders are built once, for the first object the field
    // localises in 3D (objects it does not localise are skipped without them).
    let mut views = None;
    for (target, type_name) in targets {
        let q = encode_query(&models.text, type_name)?;
        if engine.localise(&q).aabb.is_none() {
            continue;
        }
        let views = match &mut views {
            Some(v) => v,
            None => views.insert(cloud_views(&engine, &cameras)?),
        };
        let cloud = field_object_cloud_cached(&engine, views, &q)?;
        // Table II's seed of trial 0, so the picture shows what `ours` chose from there.
        let seed = proposal_seed(input, 0, target);
        let Ok(proposals) = cloud_proposals(input, &cloud, target, seed) else {
            continue;
        };
        let (pc, grasps) = (proposals.cloud, proposals.grasps);
        if grasps.is_empty() {
            continue;
        }
        let filter = normal_filter(&grasps, &pc.points, &pc, &input.config.filter)
            .context("normal filter")?;
        let feasible = filter.verdicts.iter().filter(|v| v.feasible).count();
        // The view where the object shows most: the figures' eval view when it is visible
        // there, else the scan view with the most of its pixels.
        let frame = if pixels_of(view.frame, target) >= view.min_px {
            view.frame
        } else {
            scans
                .iter()
                .copied()
                .max_by_key(|f| (pixels_of(f, target), std::cmp::Reverse(f.camera.index)))
                .unwrap_or(view.frame)
        };
        let d = Display::of_frame(frame);
        let [x0, y0, cw, ch] = crop_around(frame, target, &d);
        let full = RgbImage::from_fn(frame.width(), frame.height(), |u, v| {
            Rgb(frame.rgb[frame.index(u, v)])
        });
        let crop = imageops::crop_imm(&full, x0, y0, cw, ch).to_image();
        let base = imageops::resize(&crop, d.width, d.height, imageops::FilterType::Triangle);
        let i = frame.camera.intrinsics;
        let (sx, sy) = (d.width as f32 / cw as f32, d.height as f32 / ch as f32);
        let camera = Pinhole {
            fx: i.fx * sx,
            fy: i.fy * sy,
            cx: (i.cx - x0 as f32) * sx,
            cy: (i.cy - y0 as f32) * sy,
            camera_from_world: frame.camera.camera_from_world(),
        };
        let gripper = &input.config.proposals.gripper;
        let top = DRAWN_PROPOSALS.min(grasps.len());
        let mut before = base.clone();
        draw_proposals(&mut before, &camera, &grasps, None, Some(0), top, gripper);
        let mut after = base;
        let chosen = filter.selection.index();
        draw_proposals(
            &mut after,
            &camera,
            &grasps,
            Some(&filter.verdicts),
            chosen,
            top,
            gripper,
        );
        let selection = match &filter.selection {
            grasp::Selection::Feasible { index } => format!("chosen: #{index}, feasible"),
            grasp::Selection::Fallback { index, rule } => {
                format!("no feasible proposal, fallback {rule:?}: #{index}")
            }
            grasp::Selection::NoGrasp { reason } => format!("no grasp: {reason}"),
        };
        let role = format!("{:?}", frame.camera.role).to_lowercase();
        let caption = format!(
            "Fig. 5, {scene}, {type_name} (instance {target}) on {role} view {vi}: ours object \
             cloud of {pts} points -> {np} proposals, {feasible} feasible after the normal \
             filter (contact angle sum <= {theta:.0} deg; {selection}). Left: the best {top} \
             by score, thick = the best (tried first without the filter). Right: the same with \
             the filter's verdicts: dashed with a magenta cross = rejected, blue = contact \
             normals, thick = the filter's choice. Colour: score, red (low) to green (high).",
            scene = input.scene.name,
            vi = frame.camera.index,
            pts = pc.points.len(),
            np = grasps.len(),
            theta = input.config.filter.theta_thre_rad.to_degrees(),
        );
        let file = format!("fig5_proposals_{}.png", slug(type_name));
        return Ok(vec![write_figure(
            input,
            &file,
            &caption,
            FigureKind::GraspProposals,
            &strip(&[before, after]),
        )?]);
    }
    Ok(Vec::new())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn display_fits_panels_in_320_px() {
        let d = Display::of(640, 480);
        assert_eq!((d.factor, d.width, d.height), (2, 320, 240));
        let d = Display::of(160, 120);
        assert_eq!((d.factor, d.width, d.height), (1, 160, 120));
        let d = Display::of(1280, 720);
        assert_eq!((d.factor, d.width, d.height), (4, 320, 180));
        let d = Display::of(700, 500);
        assert_eq!((d.factor, d.width, d.height), (3, 233, 166));
    }

    #[test]
    fn block_mean_averages_valid_pixels_and_drops_mostly_empty_blocks() {
        let d = Display::of(642, 2); // factor 3: blocks of 3 x 2
        let v = d.block_mean(|p| {
            let u = p % 642;
            (u != 0 || p >= 642).then_some([u as f32])
        });
        assert_eq!(v.len(), 214);
        // Block 0 holds u = 0 (row 1 only), 1, 2 in both rows: (0 + 1 + 2 + 1 + 2) / 5.
        assert!((v[0].unwrap()[0] - 1.2).abs() < 1e-6, "{:?}", v[0]);
        assert_eq!(v[1], Some([4.0]));
        let empty = d.block_mean(|p| (p % 642 == 3).then_some([1.0]));
        assert_eq!(empty[1], None, "1 of 6 pixels is not enough");
    }

    #[test]
    fn colour_map_runs_dark_blue_to_yellow_and_clamps() {
        assert_eq!(colour_map(0.0), [0.267, 0.005, 0.329]);
        assert_eq!(colour_map(1.0), [0.992, 0.906, 0.145]);
        assert_eq!(colour_map(2.0), colour_map(1.0));
        assert_eq!(colour_map(f32::NAN), colour_map(0.0));
        let mid = colour_map(0.5);
        assert!((mid[1] - 0.569).abs() < 1e-6);
        // Brightness rises monotonically.
        let lum = |c: [f32; 3]| 0.3 * c[0] + 0.6 * c[1] + 0.1 * c[2];
        let mut last = -1.0;
        for k in 0..=20 {
            let l = lum(colour_map(k as f32 / 20.0));
            assert!(l > last, "luminance not increasing at {k}");
            last = l;
        }
    }

    #[test]
    fn outline_marks_only_the_boundary() {
        let mut img = RgbImage::new(5, 5);
        let mask: Vec<bool> = (0..25)
            .map(|p| (1..4).contains(&(p % 5)) && (1..4).contains(&(p / 5)))
            .collect();
        outline(&mut img, &mask, OUTLINE);
        let marked: Vec<usize> = (0..25)
            .filter(|p| *img.get_pixel((p % 5) as u32, (p / 5) as u32) == OUTLINE)
            .collect();
        assert_eq!(
            marked,
            [6, 7, 8, 11, 13, 16, 17, 18],
            "a 3 x 3 square's ring"
        );
    }

    #[test]
    fn strips_place_panels_with_gaps() {
        let a = RgbImage::from_pixel(3, 2, Rgb([10, 0, 0]));
        let b = RgbImage::from_pixel(2, 2, Rgb([0, 20, 0]));
        let s = strip(&[a, b]);
        assert_eq!((s.width(), s.height()), (3 + PANEL_GAP_PX + 2, 2));
        assert_eq!(*s.get_pixel(2, 1), Rgb([10, 0, 0]));
        assert_eq!(*s.get_pixel(3, 0), Rgb([255, 255, 255]));
        assert_eq!(*s.get_pixel(3 + PANEL_GAP_PX, 0), Rgb([0, 20, 0]));
    }

    /// A 4 x 3 view of a surface 1 m away with normals +z, except pixel 0 (no surface).
    fn flat_frame() -> Frame {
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
            },
            rgb: vec![[0; 3]; n],
            depth_m: gt_depth_m.clone(),
            gt_depth_m,
            instance: vec![0; n],
            normal_world,
        }
    }

    #[test]
    fn depth_and_normal_errors_match_a_hand_count() {
        let frame = flat_frame();
        // Pixel 1 is not rendered (alpha 0.2); the others at alpha 0.8 with expected depth
        // z * alpha, z = 1.01 m on even pixels and 0.98 m on odd ones; normals tilted by
        // 10 degrees about x, unnormalised.
        let alpha: Vec<f32> = (0..12).map(|p| if p == 1 { 0.2 } else { 0.8 }).collect();
        let depth: Vec<f32> = (0..12)
            .map(|p| if p % 2 == 0 { 1.01 } else { 0.98 } * alpha[p])
            .collect();
        let tilt = 10f32.to_radians();
        let normal: Vec<f32> = (0..12)
            .flat_map(|_| [0.0, 3.0 * tilt.sin(), 3.0 * tilt.cos()])
            .collect();
        let e = depth_normal_errors(&frame, &depth, &normal, &alpha);
        // Valid: pixels 2..12 (0 has no surface, 1 is not rendered): 5 even, 5 odd.
        assert_eq!(e.valid_px, 10);
        let expected = (5.0 * 0.01 + 5.0 * 0.02) / 10.0;
        assert!((e.mean_abs_depth_m - expected).abs() < 1e-6, "{e:?}");
        assert!(
            (e.mean_normal_angle_rad.to_degrees() - 10.0).abs() < 1e-3,
            "{e:?}"
        );
        assert!((e.p95_abs_depth_m - 0.02).abs() < 1e-6, "{e:?}");
    }

    #[test]
    fn crops_keep_the_panel_aspect_and_stay_inside_the_view() {
        let mut frame = flat_frame();
        frame.instance[7] = 3; // (u, v) = (3, 1)
        let d = Display::of(4, 3);
        let [x0, y0, w, h] = crop_around(&frame, 3, &d);
        assert!(x0 + w <= 4 && y0 + h <= 3, "{:?}", [x0, y0, w, h]);
        assert_eq!(w * 3, h * 4, "4:3 like the panel");
        assert_eq!(
            crop_around(&frame, 9, &d),
            [0, 0, 4, 3],
            "absent object: whole view"
        );
    }

    #[test]
    fn slugs_are_file_name_safe() {
        assert_eq!(slug("Wine glass"), "wine-glass");
        assert_eq!(slug("  tape (roll) "), "tape--roll");
    }
}
