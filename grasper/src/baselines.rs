//! Per-view baselines without a 3D field, scored with the same relevance function as the
//! field methods ([`crate::query::relevance`]).
//!
//! - `lseg`: the LSeg-like dense features (`perception::SimLseg`) of the evaluated view itself,
//!   per-pixel relevance (cells of 4 px bilinearly upsampled, so the map is smooth and its
//!   maximum is almost always one pixel). Differs from LSeg: the simulated model's error model
//!   replaces the real network (see perception). Its grasping row `lseg+depth` builds the
//!   object's 3D point set from every SCAN view: the view's own LSeg >= 0.85 mask
//!   back-projected with that view's MEASURED depth (no normals), the union over views, then
//!   the same outlier removal and largest cluster as every method's localisation
//!   ([`crate::clouds::lseg_object_cloud`]).
//! - `sam-clip`: the SAM + CLIP pseudo-label feature map F of the evaluated view itself (the
//!   paper's 2D comparison): every pixel of a mask carries the mask's CLIP embedding; pixels
//!   outside every mask have relevance 0. The map is piecewise constant, so its maximum is a
//!   whole mask.
//!
//! Localisation accuracy of both (and of every method) takes the highest-relevance pixel
//! ([`RelevanceMap::argmax`]); on a tie (a whole mask at the maximum) the pixel deepest inside
//! the tied region (largest city-block distance to a lower pixel or the border), then the
//! first in row-major order. Before this rule the first pixel in row-major order was taken:
//! the tied mask's top-left boundary pixel, which the SAM masks' 1 px jitter puts off the
//! object about half the time (quick preset: `sam-clip` accuracy 0.205 with mIoU 0.277; with
//! the rule 0.563, mIoU unchanged).

use glam::{Vec3, Vec4};
use perception::{DenseFeatures, Embedding, FeatureMap, NO_MASK};
use scenes::frame::Frame;

use crate::query::{RelevanceMap, TextQuery, relevance};

/// `lseg` relevance of every pixel of a view.
pub fn lseg_relevance(
    dense: &DenseFeatures,
    q: &TextQuery,
    canonical: &[Embedding],
    temperature: f32,
) -> RelevanceMap {
    let mut texts = vec![q.embedding.clone()];
    texts.extend(canonical.iter().cloned());
    let maps = dense.similarity_maps(&texts);
    let n = dense.width as usize * dense.height as usize;
    let mut sc = vec![0.0f32; canonical.len()];
    let rel = (0..n)
        .map(|i| {
            for (k, s) in sc.iter_mut().enumerate() {
                *s = maps[k + 1][i];
            }
            relevance(maps[0][i], &sc, temperature)
        })
        .collect();
    RelevanceMap {
        width: dense.width,
        height: dense.height,
        relevance: rel,
        scale_index: None,
    }
}

fn cosine(a: &[f32], b: &[f32]) -> f32 {
    let na = a.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-12);
    let nb = b.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-12);
    a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>() / (na * nb)
}

/// `sam-clip` relevance of every pixel of a view (0 outside every mask).
pub fn sam_clip_relevance(
    fm: &FeatureMap,
    q: &TextQuery,
    canonical: &[Embedding],
    temperature: f32,
) -> RelevanceMap {
    let per_mask: Vec<f32> = fm
        .embeddings
        .iter()
        .map(|e| {
            let sc: Vec<f32> = canonical.iter().map(|c| cosine(e, c)).collect();
            relevance(cosine(e, &q.embedding), &sc, temperature)
        })
        .collect();
    let seg = &fm.segmentation;
    RelevanceMap {
        width: seg.width,
        height: seg.height,
        relevance: seg
            .mask_of_pixel
            .iter()
            .map(|m| {
                if *m == NO_MASK {
                    0.0
                } else {
                    per_mask[*m as usize]
                }
            })
            .collect(),
        scale_index: None,
    }
}

/// World points of the pixels of `mask` back-projected with the frame's MEASURED depth
/// (pixels without valid depth are skipped).
pub fn back_project_measured(frame: &Frame, mask: &[bool]) -> Vec<Vec3> {
    let i = frame.camera.intrinsics;
    let w = frame.width() as usize;
    let m = frame.camera.world_from_camera;
    mask.iter()
        .enumerate()
        .filter(|(p, inside)| **inside && frame.depth_m.get(*p).is_some_and(|d| *d > 0.0))
        .map(|(p, _)| {
            let z = frame.depth_m[p];
            let (u, v) = ((p % w) as f32 + 0.5, (p / w) as f32 + 0.5);
            let c = Vec4::new((u - i.cx) / i.fx * z, (v - i.cy) / i.fy * z, z, 1.0);
            (m * c).truncate()
        })
        .collect()
}
