//! Fig. 4: the `ours` field's rendered depth and normals at the figures' eval view against
//! the frame's ground truth, with the mean depth and normal errors.

use anyhow::Context as _;
use glam::Vec3;
use grasper::features::FeatureField;
use grasper::frames::camera_of;
use scenes::frame::Frame;
use splat::{Channel, ChannelSet, Rasterizer};

use super::draw::{Display, Panel, coloured, strip, write_figure};
use super::{ChosenView, MIN_ALPHA};
use crate::stages::{Figure, FigureKind, SceneInput};

#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct DepthNormalErrors {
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
pub(crate) fn percentile(sorted: &[f32], pct: usize) -> Option<f32> {
    let n = sorted.len();
    sorted
        .get((n * pct / 100).min(n.saturating_sub(1)))
        .copied()
}

/// Rendered (expected depth / alpha) depth of pixel `p`, `None` below [`MIN_ALPHA`].
pub(crate) fn rendered_depth(depth: &[f32], alpha: &[f32], p: usize) -> Option<f32> {
    (alpha[p] >= MIN_ALPHA).then(|| depth[p] / alpha[p])
}

/// The unit rendered normal of pixel `p`.
pub(crate) fn rendered_normal(normal: &[f32], alpha: &[f32], p: usize) -> Option<Vec3> {
    if alpha[p] < MIN_ALPHA {
        return None;
    }
    Vec3::from_slice(&normal[3 * p..3 * p + 3]).try_normalize()
}

pub(crate) fn gt_surface(frame: &Frame, p: usize) -> bool {
    frame.gt_depth_m[p] > 0.0 && frame.normal_world[p].length_squared() > 0.25
}

pub(crate) fn depth_normal_errors(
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
pub(crate) fn depth_normal_figure(
    input: &SceneInput<'_, '_>,
    view: &ChosenView<'_>,
    ours: &FeatureField,
) -> anyhow::Result<Vec<Figure>> {
    let frame = view.frame;
    let camera = camera_of(&frame.camera);
    let (r, _) = input
        .backend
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
        Panel::new(
            d.image(&coloured(&rendered, lo, hi)),
            "ours: rendered depth",
        ),
        Panel::new(d.image(&coloured(&gt, lo, hi)), "ground-truth depth"),
        Panel::colour_bar(
            d.height,
            &format!("{lo:.2}"),
            &format!("{hi:.2}"),
            "depth m",
        ),
        Panel::new(d.image(&coloured(&err, 0.0, err_max)), "|depth error|"),
        Panel::colour_bar(d.height, "0", &format!("{:.0}", 1000.0 * err_max), "mm"),
        Panel::new(d.image(&rn), "ours: rendered normals"),
        Panel::new(d.image(&gn), "ground-truth normals"),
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
        &strip(&panels)?,
    )?])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::figures::test_frames::flat_frame;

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
}
