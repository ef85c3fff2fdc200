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

impl Models2dConfig {
    /// Every model with its error terms scaled by `scale` (one scalar for all the simulated 2D
    /// models: 0 = [`Self::ideal`]'s errors, 1 = this configuration, 2 = twice its errors):
    /// SAM by [`SamConfig::with_error_scale`], every recognition model (CLIP, LSeg, the patch
    /// encoder, MaskCLIP) by [`crate::config::RecognitionConfig::with_error_scale`], and the
    /// coarse feature grids of LSeg and MaskCLIP geometrically: `downsample_factor` becomes
    /// `2^round(scale * log2(factor))`, capped at the coarsest allowed (8 for LSeg, 16 for
    /// MaskCLIP), so 0 is full resolution. The patch encoder's crop scales are kept.
    pub fn with_error_scale(&self, scale: f32) -> Self {
        let s = scale.max(0.0);
        let grid = |factor: u32, max_log2: u32| {
            let log2 = (s * (factor.max(1) as f32).log2()).round() as u32;
            1u32 << log2.min(max_log2)
        };
        Self {
            sam: self.sam.with_error_scale(s),
            clip: ClipConfig {
                recognition: self.clip.recognition.with_error_scale(s),
            },
            lseg: LsegConfig {
                downsample_factor: grid(self.lseg.downsample_factor, 3),
                recognition: self.lseg.recognition.with_error_scale(s),
            },
            patch: PatchConfig {
                recognition: self.patch.recognition.with_error_scale(s),
                ..self.patch.clone()
            },
            maskclip: MaskClipConfig {
                downsample_factor: grid(self.maskclip.downsample_factor, 4),
                recognition: self.maskclip.recognition.with_error_scale(s),
            },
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

#[cfg(test)]
mod error_scale_tests {
    use super::Models2dConfig;

    #[test]
    fn one_scale_moves_every_model_and_zero_is_ideal() {
        let d = Models2dConfig::default();
        assert_eq!(d.with_error_scale(1.0), d);
        let zero = d.with_error_scale(0.0);
        let ideal = Models2dConfig::ideal();
        assert_eq!(zero.sam, ideal.sam);
        assert_eq!(zero.clip, ideal.clip);
        assert_eq!(zero.lseg, ideal.lseg);
        assert_eq!(zero.maskclip, ideal.maskclip);
        assert_eq!(zero.patch, ideal.patch);
        let grids = |s: f32| {
            let c = d.with_error_scale(s);
            (c.lseg.downsample_factor, c.maskclip.downsample_factor)
        };
        assert_eq!(grids(0.5), (2, 4));
        assert_eq!(grids(1.5), (8, 16));
        assert_eq!(grids(2.0), (8, 16));
    }
}
