//! The per-view 2D pass of the paper: segment, NMS, compose, embed; plus the dense encoder.
//! The pass sees only the traits of [`crate::models`].

use rayon::prelude::*;

use crate::clip::SimClip;
use crate::config::{ClipConfig, LsegConfig, MaskClipConfig, PatchConfig, SamConfig};
use crate::dense::{DenseFeatures, SimLseg, SimMaskClip};
use crate::error::Result;
use crate::models::{DenseEncoder, ImageEncoder, Segmenter};
use crate::patch::SimPatchEncoder;
use crate::sam::SimSam;
use crate::segmap::{FeatureMap, SegmentationMap};
use crate::text::{HashTextEncoder, Vocabulary};
use crate::view::ViewInput;

/// Configuration of all simulated models.
#[derive(Clone, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Models2dConfig {
    /// The SAM-like segmenter.
    pub sam: SamConfig,
    /// The mask-aligned CLIP encoder.
    pub clip: ClipConfig,
    /// The LSeg-like dense encoder.
    pub lseg: LsegConfig,
    /// The LERF-style patch encoder.
    pub patch: PatchConfig,
    /// The MaskCLIP-like dense CLIP encoder (the `ours-no-efd` supervision).
    pub maskclip: MaskClipConfig,
}

impl Models2dConfig {
    /// Every model without error.
    pub fn ideal() -> Self {
        Self {
            sam: SamConfig::ideal(),
            clip: ClipConfig::ideal(),
            lseg: LsegConfig::ideal(),
            patch: PatchConfig::ideal(),
            maskclip: MaskClipConfig::ideal(),
        }
    }
}

/// The simulated models, built once per run (seeded by the run seed).
#[derive(Clone, Debug)]
pub struct SimModels2d {
    /// Text tower.
    pub text: HashTextEncoder,
    /// SAM-like segmenter.
    pub sam: SimSam,
    /// Mask-aligned CLIP.
    pub clip: SimClip,
    /// LSeg-like dense encoder.
    pub lseg: SimLseg,
    /// LERF-style patch encoder.
    pub patch: SimPatchEncoder,
    /// MaskCLIP-like dense CLIP encoder.
    pub maskclip: SimMaskClip,
}

impl SimModels2d {
    /// Builds every simulated model over a vocabulary.
    pub fn new(vocabulary: Vocabulary, config: &Models2dConfig, seed: u64) -> Result<Self> {
        let text = HashTextEncoder::new(vocabulary);
        Ok(Self {
            sam: SimSam::new(config.sam.clone(), seed)?,
            clip: SimClip::new(&text, config.clip.clone(), seed)?,
            lseg: SimLseg::new(&text, config.lseg.clone(), seed)?,
            patch: SimPatchEncoder::new(&text, config.patch.clone(), seed)?,
            maskclip: SimMaskClip::new(&text, config.maskclip.clone(), seed)?,
            text,
        })
    }
}

/// SAM proposals -> NMS -> segmentation map -> CLIP per mask: the paper's feature map F.
pub fn feature_map(
    view: &ViewInput<'_>,
    segmenter: &dyn Segmenter,
    encoder: &dyn ImageEncoder,
) -> Result<FeatureMap> {
    let proposals = segmenter.propose(view)?;
    let seg = SegmentationMap::from_proposals(
        view.width(),
        view.height(),
        &proposals,
        segmenter.nms_iou(),
    )?;
    FeatureMap::new(view, seg, encoder)
}

/// What the 2D pass produces for one view.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewOutput2d {
    /// View index.
    pub view_index: u32,
    /// SAM + CLIP feature map F.
    pub features: FeatureMap,
    /// LSeg-like dense features.
    pub dense: DenseFeatures,
}

/// Runs the 2D pass over views in parallel (each view has its own random streams, so the
/// result does not depend on the thread count).
pub fn run_views(
    views: &[ViewInput<'_>],
    segmenter: &dyn Segmenter,
    encoder: &dyn ImageEncoder,
    dense: &dyn DenseEncoder,
) -> Result<Vec<ViewOutput2d>> {
    views
        .par_iter()
        .map(|v| {
            Ok(ViewOutput2d {
                view_index: v.frame.camera.index,
                features: feature_map(v, segmenter, encoder)?,
                dense: dense.encode_dense(v)?,
            })
        })
        .collect()
}
