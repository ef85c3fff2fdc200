//! Fig. 5: proposals on the `ours` object cloud before and after the normal-guided filter,
//! for the first graspable object (scene order) that the `ours` field localises in 3D and
//! whose cloud gives proposals (Table II's trial-0 seed). With Table II in the run the
//! pictures are drawn from Table II's own products (its clouds, proposals and filter
//! verdicts, [`crate::grasping::TargetProposals`]); without it the figures stage builds them
//! the same way ([`computed`]).

use grasp::draw::{Pinhole, draw_proposals};
use grasp::normal_filter;
use grasper::method::{GraspInputs, field_cloud};
use grasper::query::{QueryEngine, TextQuery, encode_query};
use image::{Rgb, RgbImage, imageops};

use super::draw::{Display, Panel, crop_around, legend, slug, strip, write_figure};
use super::{ChosenView, DRAWN_PROPOSALS, pixels_of};
use crate::grasping::{
    TargetProposals, cloud_cameras, cloud_proposals, graspable_objects, proposal_seed,
};
use crate::stages::{Figure, FigureKind, SceneInput};

/// Whether the field localises `q` in 3D (Fig. 5 skips objects it does not).
fn localised(engine: &QueryEngine<'_>, q: &TextQuery) -> bool {
    engine.localise(q).aabb.is_some()
}

/// Fig. 5 from Table II's products: the first target in `list` that qualifies.
pub(crate) fn from_products(
    input: &SceneInput<'_, '_>,
    view: &ChosenView<'_>,
    engine: &QueryEngine<'_>,
    list: &[TargetProposals],
) -> anyhow::Result<Vec<Figure>> {
    for tp in list {
        let q = encode_query(&input.models.text, &tp.type_name)?;
        if !localised(engine, &q) {
            continue;
        }
        if let Some(f) = draw(input, view, tp)? {
            return Ok(vec![f]);
        }
    }
    Ok(Vec::new())
}

/// Fig. 5 without Table II: the `ours` object cloud, proposals and filter built as Table II
/// builds them, object by object until one qualifies (the clouds of every object the field
/// localises come from one pass over the scan cameras).
pub(crate) fn computed(
    input: &SceneInput<'_, '_>,
    view: &ChosenView<'_>,
    engine: &QueryEngine<'_>,
) -> anyhow::Result<Vec<Figure>> {
    let targets = graspable_objects(input);
    if targets.is_empty() {
        return Ok(Vec::new());
    }
    let models = input.models;
    let scans = input.scan();
    let cameras = cloud_cameras(&scans);
    let canonical = grasper::query::canonical_embeddings(&models.text)?;
    // The objects the field localises, each with its cloud from one pass over the cameras.
    let mut localised_targets = Vec::new();
    for (target, type_name) in targets {
        let q = encode_query(&models.text, type_name)?;
        if localised(engine, &q) {
            localised_targets.push((target, type_name, q));
        }
    }
    if localised_targets.is_empty() {
        return Ok(Vec::new());
    }
    let queries: Vec<_> = localised_targets.iter().map(|t| t.2.clone()).collect();
    let clouds = grasper::clouds::FieldClouds::build(engine, &cameras, &queries)?;
    for (target, type_name, q) in localised_targets {
        let inputs = GraspInputs {
            scans: &scans,
            scan_2d: &[],
            engine: Some(engine),
            clouds: Some(&clouds),
            canonical: &canonical,
            config: input.grasper,
        };
        let cloud = field_cloud(&inputs, "ours", &q)?;
        // Table II's seed of trial 0, so the picture shows what `ours` chose from there.
        let seed = proposal_seed(input, 0, target);
        let proposals = cloud_proposals(input, &cloud, target, seed);
        let tp = TargetProposals {
            target,
            type_name: type_name.to_owned(),
            cloud,
            proposals,
            filter: None,
        };
        if let Some(f) = draw(input, view, &tp)? {
            return Ok(vec![f]);
        }
    }
    Ok(Vec::new())
}

/// The picture of one target's proposals, `None` when it has none.
fn draw(
    input: &SceneInput<'_, '_>,
    view: &ChosenView<'_>,
    tp: &TargetProposals,
) -> anyhow::Result<Option<Figure>> {
    let Ok(proposals) = &tp.proposals else {
        return Ok(None);
    };
    let (pc, grasps) = (&proposals.cloud, &proposals.grasps);
    if grasps.is_empty() {
        return Ok(None);
    }
    let (target, type_name) = (tp.target, tp.type_name.as_str());
    let scans = input.scan();
    let computed_filter;
    let filter = match &tp.filter {
        Some(f) => f,
        None => {
            computed_filter = normal_filter(grasps, &pc.points, pc, &input.config.filter)
                .map_err(|e| anyhow::anyhow!("normal filter: {e}"))?;
            &computed_filter
        }
    };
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
    draw_proposals(&mut before, &camera, grasps, None, Some(0), top, gripper);
    let mut after = base;
    let chosen = filter.selection.index();
    draw_proposals(
        &mut after,
        &camera,
        grasps,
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
    Ok(Some(write_figure(
        input,
        &file,
        &caption,
        FigureKind::GraspProposals,
        &strip(&[
            Panel::new(before, format!("best {top} by score")),
            Panel::new(after, "after the normal filter"),
            legend(
                d.height,
                &[
                    (grasp::draw::score_colour(0.0), "low score"),
                    (grasp::draw::score_colour(0.5), "mid score"),
                    (grasp::draw::score_colour(1.0), "high score"),
                    (grasp::draw::REJECTED_COLOUR, "x: rejected"),
                    (grasp::draw::CONTACT_NORMAL_COLOUR, "contact normal"),
                ],
            ),
        ])?,
    )?))
}
