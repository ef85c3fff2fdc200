//! Configuration of the simulated models: one struct per model, every error parameter
//! documented with meaning, unit and default, and an `ideal()` setting without error.

use serde::{Deserialize, Serialize};

use crate::error::{PerceptionError, Result};

/// How a CLIP-like image tower errs on one view of one object (shared by the mask encoder,
/// the patch encoder and, with weaker defaults, the LSeg-like dense encoder).
///
/// Per (view, object), with `visible` the pixel-based visible fraction times the viewpoint
/// factor ([`RecognitionConfig::profile_visible_fraction`]) and `h = 1 - visible`:
/// 1. confusion with probability
///    `p = min(max_prob, base_prob + occlusion_gain * h + grazing_gain * g)`,
///    `g = max(0, obliquity - obliquity_reference) / (1 - obliquity_reference)`; when confused
///    the embedding becomes `normalize((1 - s) v_true + s v_partner)`, `s ~ U(strength_min,
///    strength_max)`, the partner drawn from the confusion table;
/// 2. semantic noise of expected norm `semantic_noise_base_norm +
///    semantic_noise_occlusion_norm * h` in the span of the centred type embeddings;
/// 3. isotropic noise of expected norm `noise_base_norm + noise_occlusion_norm * h`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecognitionConfig {
    /// Norm of the shared image-side offset added to every visual embedding before
    /// normalisation: CLIP's modality gap (image and text embeddings live in different cones).
    /// Dimensionless, relative to the unit text embedding (default: 0.5, giving image-text
    /// cosine ~0.85 for a clean view; kept in `ideal()`, it does not change any ranking).
    pub modality_gap_norm: f32,
    /// Norm of a per-object appearance offset, fixed across views (this particular mug's
    /// colour, wear, lighting), relative to the unit text embedding (default: 0.3; ideal: 0).
    pub appearance_offset_norm: f32,
    /// Confusion probability of a fully visible, frontal object (default: 0.05: a clean crop
    /// of a type with look-alikes is mislabelled about one time in twenty; ideal: 0).
    pub confusion_base_prob: f32,
    /// Added confusion probability per unit of hidden fraction `1 - visible` (default: 0.6: a
    /// half-hidden object is confused about a third of the time; ideal: 0).
    pub confusion_occlusion_gain: f32,
    /// Added confusion probability at fully grazing view (obliquity 1), linear from the
    /// reference obliquity (default: 0.4; ideal: 0).
    pub confusion_grazing_gain: f32,
    /// Obliquity below which viewing angle adds no confusion (default: 1/3, a sphere's value:
    /// only views more oblique than a sphere's silhouette count as grazing).
    pub obliquity_reference: f32,
    /// Upper bound of the confusion probability (default: 0.8).
    pub confusion_max_prob: f32,
    /// Smallest pull towards the confusable type, fraction in [0, 1] (default: 0.6: once
    /// confused, the partner dominates).
    pub confusion_strength_min: f32,
    /// Largest pull towards the confusable type (default: 1.0).
    pub confusion_strength_max: f32,
    /// Relative weight of a partner from the same confusion-table group (default: 1.0).
    pub group_partner_weight: f32,
    /// Relative weight of any other type of the same category as a partner (default: 0.25:
    /// CLIP confuses look-alikes most, then things of the same kind).
    pub category_partner_weight: f32,
    /// Expected norm of the isotropic noise added to a fully visible object's unit embedding
    /// (default: 0.2; ideal: 0).
    pub noise_base_norm: f32,
    /// Added noise norm per unit of hidden fraction (default: 0.6; ideal: 0).
    pub noise_occlusion_norm: f32,
    /// Expected norm of the semantic noise for a fully visible object: a random combination
    /// `sum_j z_j (t_j - mean)` of all type text embeddings minus their mean, z_j ~ N(0, 1),
    /// scaled to this expected norm (centred, so it changes which label a crop resembles,
    /// not how object-like it is). It is the part of CLIP's view-to-view fluctuation that
    /// resembles other labels (a shiny red apple looks a little like a tomato, a little like
    /// a ball), which isotropic noise in 512-d barely has. Dimensionless, relative to the
    /// unit text embedding (default: 1.6; ideal: 0).
    ///
    /// Anchor: with the other defaults, a fully visible, frontal object is labelled right among
    /// 10 random names about 80% of the time ([`crate::visual::VisualModel::synthetic_top1`]).
    /// The tower embeds a *mask-aligned crop* (background zeroed, tight box around an object
    /// often 30-80 px across, resized to the encoder's input), not a photograph. CLIP ViT-B/16
    /// labels whole CIFAR-10 images right 91.6% of the time among 10 classes (Radford et al.
    /// 2021), but masked crops are out of its training distribution: OVSeg (Liang et al., CVPR
    /// 2023, Fig. 1) measures CLIP on ground-truth masked crops at 20.1% mIoU on ADE20K-150,
    /// against 66.5% for the same pipeline's proposals given oracle labels, and traces the gap
    /// to the blank (zeroed) background. We know of no published top-1 figure for masked
    /// tabletop crops among about ten names, so the 80% is our assumption (the 8.4% whole-image
    /// error among 10 classes about 2.4 times larger for a masked crop): OVSeg documents the
    /// direction and that the gap is large, not its size among ten names.
    pub semantic_noise_base_norm: f32,
    /// Fraction of an object's identifying profile lost when it is seen from straight above:
    /// CLIP learnt objects from photographs taken near eye level, and a wrist camera looking
    /// down sees a mug as a ring, a bottle as a disc. The recognition terms use the visible
    /// fraction times `1 - loss * t`, `t` rising linearly from 0 at `photo_elevation_rad` to 1
    /// at a straight-down view (default: 0.5, an assumption: a top-down view keeps about half
    /// the cues of a side view; ideal: 0).
    pub viewpoint_profile_loss: f32,
    /// Elevation up to which a view counts as photo-like (rad) (default: 30 degrees = 0.5236).
    pub photo_elevation_rad: f32,
    /// Added semantic noise norm per unit of hidden fraction (default: 0: with the other
    /// occlusion terms (confusion, isotropic noise) a half-hidden object's masked crop is
    /// already labelled right among 10 names about 64% of the time, against about 80% fully
    /// visible; an assumption, we know of no published occlusion curve for CLIP on tabletop
    /// crops; ideal: 0).
    pub semantic_noise_occlusion_norm: f32,
}

impl RecognitionConfig {
    /// The mask-aligned CLIP defaults (see each field).
    pub fn clip_default() -> Self {
        Self {
            modality_gap_norm: 0.5,
            appearance_offset_norm: 0.3,
            confusion_base_prob: 0.05,
            confusion_occlusion_gain: 0.6,
            confusion_grazing_gain: 0.4,
            obliquity_reference: 1.0 / 3.0,
            confusion_max_prob: 0.8,
            confusion_strength_min: 0.6,
            confusion_strength_max: 1.0,
            group_partner_weight: 1.0,
            category_partner_weight: 0.25,
            noise_base_norm: 0.2,
            noise_occlusion_norm: 0.6,
            semantic_noise_base_norm: 1.6,
            semantic_noise_occlusion_norm: 0.0,
            viewpoint_profile_loss: 0.5,
            photo_elevation_rad: 30.0f32.to_radians(),
        }
    }

    /// The LSeg-like defaults: a pixel-level decoder trained on a few fixed label sets aligns
    /// worse with open text than CLIP on a whole crop: base confusion 0.15, occlusion gain
    /// 0.8, grazing gain 0.5, noise 0.3 + 0.8 per hidden fraction, semantic noise 2.0 + 1.0 per
    /// hidden fraction (about 62% right among 10 names when fully visible, against about 80%
    /// for [`Self::clip_default`]); other fields as [`Self::clip_default`].
    pub fn lseg_default() -> Self {
        Self {
            confusion_base_prob: 0.15,
            confusion_occlusion_gain: 0.8,
            confusion_grazing_gain: 0.5,
            noise_base_norm: 0.3,
            noise_occlusion_norm: 0.8,
            semantic_noise_base_norm: 2.0,
            semantic_noise_occlusion_norm: 1.0,
            ..Self::clip_default()
        }
    }

    /// The MaskCLIP-like defaults: the same embedding space and modality gap as CLIP on a crop,
    /// but a token is read out of an attention layer that was only ever trained to pool the
    /// whole image, so it recognises worse: base confusion 0.10 (CLIP 0.05), occlusion gain
    /// 0.8 (0.6), noise 0.4 + 0.8 per hidden fraction (0.2 + 0.6); other fields as
    /// [`Self::clip_default`]. Chosen from that reasoning, between CLIP on a crop and the
    /// LSeg-like model, not fitted to any result.
    pub fn maskclip_default() -> Self {
        Self {
            confusion_base_prob: 0.10,
            confusion_occlusion_gain: 0.8,
            noise_base_norm: 0.4,
            noise_occlusion_norm: 0.8,
            ..Self::clip_default()
        }
    }

    /// No recognition error: no confusion, no noise, no appearance offset (modality gap kept).
    pub fn ideal() -> Self {
        Self {
            appearance_offset_norm: 0.0,
            confusion_base_prob: 0.0,
            confusion_occlusion_gain: 0.0,
            confusion_grazing_gain: 0.0,
            noise_base_norm: 0.0,
            noise_occlusion_norm: 0.0,
            semantic_noise_base_norm: 0.0,
            semantic_noise_occlusion_norm: 0.0,
            viewpoint_profile_loss: 0.0,
            ..Self::clip_default()
        }
    }

    /// This model with every error term scaled by `scale` (0 = [`Self::ideal`], 1 = this
    /// model, 2 = twice its errors): the appearance offset, the three confusion terms, the
    /// isotropic and semantic noise norms and the viewpoint profile loss (clamped to [0, 1])
    /// are multiplied by `scale` (their ideal value is 0). Kept: the modality gap (it ranks
    /// nothing), the confusion cap and strengths, the partner weights and the reference
    /// angles (how an error looks, not how often or how large). A negative scale counts as 0.
    pub fn with_error_scale(&self, scale: f32) -> Self {
        let s = scale.max(0.0);
        Self {
            appearance_offset_norm: s * self.appearance_offset_norm,
            confusion_base_prob: s * self.confusion_base_prob,
            confusion_occlusion_gain: s * self.confusion_occlusion_gain,
            confusion_grazing_gain: s * self.confusion_grazing_gain,
            noise_base_norm: s * self.noise_base_norm,
            noise_occlusion_norm: s * self.noise_occlusion_norm,
            semantic_noise_base_norm: s * self.semantic_noise_base_norm,
            semantic_noise_occlusion_norm: s * self.semantic_noise_occlusion_norm,
            viewpoint_profile_loss: (s * self.viewpoint_profile_loss).clamp(0.0, 1.0),
            ..self.clone()
        }
    }

    /// The confusion probability for a visible fraction and obliquity (both in [0, 1]).
    pub fn confusion_prob(&self, visible_fraction: f32, obliquity: f32) -> f32 {
        let hidden = (1.0 - visible_fraction).clamp(0.0, 1.0);
        let denom = (1.0 - self.obliquity_reference).max(1e-6);
        let graze = ((obliquity - self.obliquity_reference) / denom).clamp(0.0, 1.0);
        (self.confusion_base_prob
            + self.confusion_occlusion_gain * hidden
            + self.confusion_grazing_gain * graze)
            .clamp(0.0, self.confusion_max_prob)
    }

    /// The noise norm for a visible fraction.
    pub fn noise_norm(&self, visible_fraction: f32) -> f32 {
        self.noise_base_norm + self.noise_occlusion_norm * (1.0 - visible_fraction).clamp(0.0, 1.0)
    }

    /// The semantic noise norm for a visible fraction.
    pub fn semantic_noise_norm(&self, visible_fraction: f32) -> f32 {
        self.semantic_noise_base_norm
            + self.semantic_noise_occlusion_norm * (1.0 - visible_fraction).clamp(0.0, 1.0)
    }

    /// The visible fraction the recognition terms use: the pixel-based visible fraction
    /// times `1 - viewpoint_profile_loss * t`, with `t` rising linearly from 0 at
    /// `photo_elevation_rad` to 1 looking straight down.
    pub fn profile_visible_fraction(&self, visible_fraction: f32, elevation_rad: f32) -> f32 {
        let span = (std::f32::consts::FRAC_PI_2 - self.photo_elevation_rad).max(1e-6);
        let t = ((elevation_rad - self.photo_elevation_rad) / span).clamp(0.0, 1.0);
        visible_fraction.clamp(0.0, 1.0) * (1.0 - self.viewpoint_profile_loss * t)
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=1.0).contains(&self.viewpoint_profile_loss) {
            return Err(invalid(
                "viewpoint_profile_loss",
                self.viewpoint_profile_loss,
                "must be in [0, 1]",
            ));
        }
        if !(0.0..std::f32::consts::FRAC_PI_2).contains(&self.photo_elevation_rad) {
            return Err(invalid(
                "photo_elevation_rad",
                self.photo_elevation_rad,
                "must be in [0, pi/2)",
            ));
        }
        let non_negative = [
            ("semantic_noise_base_norm", self.semantic_noise_base_norm),
            (
                "semantic_noise_occlusion_norm",
                self.semantic_noise_occlusion_norm,
            ),
            ("modality_gap_norm", self.modality_gap_norm),
            ("appearance_offset_norm", self.appearance_offset_norm),
            ("confusion_base_prob", self.confusion_base_prob),
            ("confusion_occlusion_gain", self.confusion_occlusion_gain),
            ("confusion_grazing_gain", self.confusion_grazing_gain),
            ("confusion_max_prob", self.confusion_max_prob),
            ("group_partner_weight", self.group_partner_weight),
            ("category_partner_weight", self.category_partner_weight),
            ("noise_base_norm", self.noise_base_norm),
            ("noise_occlusion_norm", self.noise_occlusion_norm),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(invalid(field, value, "must be finite and >= 0"));
            }
        }
        if !(0.0..1.0).contains(&self.obliquity_reference) {
            return Err(invalid(
                "obliquity_reference",
                self.obliquity_reference,
                "must be in [0, 1)",
            ));
        }
        if !(0.0 <= self.confusion_strength_min
            && self.confusion_strength_min <= self.confusion_strength_max
            && self.confusion_strength_max <= 1.0)
        {
            return Err(invalid(
                "confusion_strength_min",
                self.confusion_strength_min,
                "need 0 <= strength_min <= strength_max <= 1",
            ));
        }
        Ok(())
    }
}

fn invalid(field: &'static str, value: impl ToString, reason: &'static str) -> PerceptionError {
    PerceptionError::InvalidConfig {
        field,
        value: value.to_string(),
        reason,
    }
}

/// The SAM-like segmenter's error model. All probabilities per object and view.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SamConfig {
    /// Objects with fewer visible pixels are never proposed (px; default: 50, about SAM's
    /// `min_mask_region_area` at 640 x 480; ideal: 1).
    pub min_area_px: u32,
    /// Below this many visible pixels an object counts as small (px; default: 400, a 20 x 20
    /// px blob, where SAM's 32 x 32 point grid puts at most one or two prompts).
    pub small_area_px: u32,
    /// Probability of missing a small object (default: 0.3; ideal: 0).
    pub miss_small_prob: f32,
    /// Below this visible fraction an object counts as heavily occluded (default: 0.25).
    pub occluded_visible_fraction: f32,
    /// Probability of missing a heavily occluded object (default: 0.4; ideal: 0).
    pub miss_occluded_prob: f32,
    /// Standard deviation of the boundary offset (px): each proposal is dilated (positive) or
    /// eroded (negative) by a rounded N(0, sigma) radius (default: 1.0; ideal: 0).
    pub jitter_sigma_px: f32,
    /// Largest boundary offset (px; default: 3).
    pub jitter_max_px: u32,
    /// Probability that a pixel on the proposal's boundary flips (ragged edges) (default:
    /// 0.25; ideal: 0).
    pub boundary_flip_prob: f32,
    /// Extra near-duplicate proposals per object (several point prompts hit the same object;
    /// NMS must remove them) (default: 2; ideal: 0).
    pub duplicates_per_object: u32,
    /// Objects whose mask is at least this elongated (length / width from the principal-axis
    /// eigenvalues) may also be proposed as two parts split across the long axis (default:
    /// 2.5).
    pub part_min_elongation: f32,
    /// Probability of part proposals for an elongated object (default: 0.5; ideal: 0).
    pub part_prob: f32,
    /// Two objects touch when at least this many 4-neighbour pixel pairs join them (px;
    /// default: 10).
    pub merge_min_contact_px: u32,
    /// Probability of a merged proposal for a touching pair (default: 0.3; ideal: 0).
    pub merge_prob: f32,
    /// Number of table/background fragments proposed (Voronoi cells of random seeds; default:
    /// 3; ideal: 1, the whole background as one mask).
    pub table_fragments: u32,
    /// Standard deviation of the noise on the predicted-IoU score (default: 0.03; ideal: 0).
    pub score_noise: f32,
    /// Proposals scoring below this are dropped before NMS (SAM's `pred_iou_thresh`; default:
    /// 0.7).
    pub min_score: f32,
    /// NMS IoU threshold (default: 0.7).
    pub nms_iou: f32,
}

impl Default for SamConfig {
    fn default() -> Self {
        Self {
            min_area_px: 50,
            small_area_px: 400,
            miss_small_prob: 0.3,
            occluded_visible_fraction: 0.25,
            miss_occluded_prob: 0.4,
            jitter_sigma_px: 1.0,
            jitter_max_px: 3,
            boundary_flip_prob: 0.25,
            duplicates_per_object: 2,
            part_min_elongation: 2.5,
            part_prob: 0.5,
            merge_min_contact_px: 10,
            merge_prob: 0.3,
            table_fragments: 3,
            score_noise: 0.03,
            min_score: 0.7,
            nms_iou: 0.7,
        }
    }
}

impl SamConfig {
    /// Every mask equals a ground-truth instance (plus one whole-background mask).
    pub fn ideal() -> Self {
        Self {
            min_area_px: 1,
            miss_small_prob: 0.0,
            miss_occluded_prob: 0.0,
            jitter_sigma_px: 0.0,
            boundary_flip_prob: 0.0,
            duplicates_per_object: 0,
            part_prob: 0.0,
            merge_prob: 0.0,
            table_fragments: 1,
            score_noise: 0.0,
            ..Self::default()
        }
    }

    /// This segmenter with every error term scaled by `scale` relative to [`Self::ideal`]
    /// (0 = ideal, 1 = this model, 2 = twice its errors): each term becomes `ideal + scale *
    /// (self - ideal)`, probabilities clamped to [0, 1], counts rounded (`min_area_px` and
    /// `table_fragments` at least 1). The terms: `min_area_px`, both miss probabilities, the
    /// boundary jitter and flips, the duplicates, part and merge proposals, the table
    /// fragments and the score noise. Kept: the thresholds that define "small", "occluded",
    /// "elongated" and "touching", the jitter cap, the score threshold and NMS. A negative
    /// scale counts as 0.
    pub fn with_error_scale(&self, scale: f32) -> Self {
        let s = scale.max(0.0);
        let ideal = Self::ideal();
        let lerp = |i: f32, v: f32| i + s * (v - i);
        let count = |i: u32, v: u32| lerp(i as f32, v as f32).round().max(0.0) as u32;
        let prob = |i: f32, v: f32| lerp(i, v).clamp(0.0, 1.0);
        Self {
            min_area_px: count(ideal.min_area_px, self.min_area_px).max(1),
            miss_small_prob: prob(ideal.miss_small_prob, self.miss_small_prob),
            miss_occluded_prob: prob(ideal.miss_occluded_prob, self.miss_occluded_prob),
            jitter_sigma_px: lerp(ideal.jitter_sigma_px, self.jitter_sigma_px).max(0.0),
            boundary_flip_prob: prob(ideal.boundary_flip_prob, self.boundary_flip_prob),
            duplicates_per_object: count(ideal.duplicates_per_object, self.duplicates_per_object),
            part_prob: prob(ideal.part_prob, self.part_prob),
            merge_prob: prob(ideal.merge_prob, self.merge_prob),
            table_fragments: count(ideal.table_fragments, self.table_fragments).max(1),
            score_noise: lerp(ideal.score_noise, self.score_noise).max(0.0),
            ..self.clone()
        }
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        for (field, p) in [
            ("miss_small_prob", self.miss_small_prob),
            ("miss_occluded_prob", self.miss_occluded_prob),
            ("boundary_flip_prob", self.boundary_flip_prob),
            ("part_prob", self.part_prob),
            ("merge_prob", self.merge_prob),
            ("nms_iou", self.nms_iou),
            ("occluded_visible_fraction", self.occluded_visible_fraction),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(invalid(field, p, "must be in [0, 1]"));
            }
        }
        for (field, v) in [
            ("jitter_sigma_px", self.jitter_sigma_px),
            ("score_noise", self.score_noise),
            ("part_min_elongation", self.part_min_elongation),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(field, v, "must be finite and >= 0"));
            }
        }
        if !self.min_score.is_finite() {
            return Err(invalid("min_score", self.min_score, "must be finite"));
        }
        Ok(())
    }
}

/// The mask-aligned CLIP encoder (SAM + CLIP, the paper's 2D teacher).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct ClipConfig {
    /// Recognition error model (default: [`RecognitionConfig::clip_default`]).
    pub recognition: RecognitionConfig,
}

impl Default for RecognitionConfig {
    fn default() -> Self {
        Self::clip_default()
    }
}

impl ClipConfig {
    /// No recognition error.
    pub fn ideal() -> Self {
        Self {
            recognition: RecognitionConfig::ideal(),
        }
    }
}

/// The LSeg-like dense encoder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LsegConfig {
    /// Features are computed on a grid `downsample_factor` times coarser than the image (box
    /// average of the pixels of a cell) and bilinearly upsampled, so boundaries bleed over
    /// about one cell; 1, 2, 4 or 8 (default: 4: LSeg's ViT-L/16 tokens cover 16 px and its
    /// DPT decoder recovers detail to about a quarter of the input resolution; ideal: 1).
    pub downsample_factor: u32,
    /// Recognition error model (default: [`RecognitionConfig::lseg_default`]).
    pub recognition: RecognitionConfig,
}

impl Default for LsegConfig {
    fn default() -> Self {
        Self {
            downsample_factor: 4,
            recognition: RecognitionConfig::lseg_default(),
        }
    }
}

impl LsegConfig {
    /// Full resolution and no recognition error.
    pub fn ideal() -> Self {
        Self {
            downsample_factor: 1,
            recognition: RecognitionConfig::ideal(),
        }
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        if ![1, 2, 4, 8].contains(&self.downsample_factor) {
            return Err(invalid(
                "downsample_factor",
                self.downsample_factor,
                "must be 1, 2, 4 or 8",
            ));
        }
        self.recognition.validate()
    }
}

/// The MaskCLIP-like dense CLIP encoder (Zhou et al., ECCV 2022): CLIP's own image tower read
/// out per patch token (the last attention layer's value embeddings through the final
/// projection), so every pixel gets a CLIP-space feature without masks or crops. The paper's
/// "w/o EFD" row distils these features (`ours-no-efd`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MaskClipConfig {
    /// Features are computed on a grid `downsample_factor` times coarser than the image (the
    /// pixel-share mixture of a cell) and bilinearly upsampled; 1, 2, 4, 8 or 16 (default: 16,
    /// the 16 px tokens of ViT-B/16 at the image's own resolution, with no decoder to recover
    /// detail; ideal: 1).
    pub downsample_factor: u32,
    /// Recognition error model (default: [`RecognitionConfig::maskclip_default`]).
    pub recognition: RecognitionConfig,
}

impl Default for MaskClipConfig {
    fn default() -> Self {
        Self {
            downsample_factor: 16,
            recognition: RecognitionConfig::maskclip_default(),
        }
    }
}

impl MaskClipConfig {
    /// Full resolution and no recognition error.
    pub fn ideal() -> Self {
        Self {
            downsample_factor: 1,
            recognition: RecognitionConfig::ideal(),
        }
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        if ![1, 2, 4, 8, 16].contains(&self.downsample_factor) {
            return Err(invalid(
                "downsample_factor",
                self.downsample_factor,
                "must be 1, 2, 4, 8 or 16",
            ));
        }
        self.recognition.validate()
    }
}

/// The LERF-style multi-scale patch encoder (CLIP on square crops).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PatchConfig {
    /// Patch side lengths as fractions of the image's shorter side (default: 7 scales from
    /// 0.05 to 0.5, geometric, like LERF's crop pyramid).
    pub scales: Vec<f32>,
    /// Recognition error model of the CLIP tower (default: [`RecognitionConfig::clip_default`]).
    pub recognition: RecognitionConfig,
}

impl Default for PatchConfig {
    fn default() -> Self {
        let n = 7;
        let (lo, hi) = (0.05f32, 0.5f32);
        let scales = (0..n)
            .map(|i| lo * (hi / lo).powf(i as f32 / (n - 1) as f32))
            .collect();
        Self {
            scales,
            recognition: RecognitionConfig::clip_default(),
        }
    }
}

impl PatchConfig {
    /// Default scales, no recognition error.
    pub fn ideal() -> Self {
        Self {
            recognition: RecognitionConfig::ideal(),
            ..Self::default()
        }
    }

    /// Patch side (px) of scale `index` for an image of the given size (at least 1 px).
    pub fn patch_size_px(&self, index: usize, width: u32, height: u32) -> Option<u32> {
        let s = *self.scales.get(index)?;
        Some(((s * width.min(height) as f32).round() as u32).max(1))
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        if self.scales.is_empty() {
            return Err(invalid("scales", "[]", "need at least one scale"));
        }
        if let Some(s) = self
            .scales
            .iter()
            .find(|s| !(s.is_finite() && **s > 0.0 && **s <= 1.0))
        {
            return Err(invalid("scales", s, "each scale must be in (0, 1]"));
        }
        if let Some(w) = self.scales.windows(2).find(|w| w[0] >= w[1]) {
            return Err(invalid(
                "scales",
                format!("{:?}", self.scales),
                if w[0] == w[1] {
                    "scales must be distinct (strictly increasing)"
                } else {
                    "scales must be sorted in increasing order"
                },
            ));
        }
        self.recognition.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_patch_scale_set_that_is_empty_unsorted_or_non_positive_is_refused_by_key() {
        for (scales, why) in [
            (vec![], "at least one scale"),
            (vec![0.1, 0.05, 0.5], "sorted"),
            (vec![0.1, 0.1], "distinct"),
            (vec![0.0, 0.1], "(0, 1]"),
            (vec![-0.2, 0.1], "(0, 1]"),
        ] {
            let config = PatchConfig {
                scales: scales.clone(),
                ..PatchConfig::default()
            };
            let e = config.validate().unwrap_err().to_string();
            assert!(e.contains("scales") && e.contains(why), "{scales:?}: {e}");
        }
        PatchConfig::default().validate().unwrap();
        let bad = MaskClipConfig {
            downsample_factor: 3,
            ..MaskClipConfig::default()
        };
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains("downsample_factor") && e.contains('3'), "{e}");
    }

    #[test]
    fn the_error_scale_is_the_model_at_one_and_the_ideal_model_at_zero() {
        let sam = SamConfig::default();
        assert_eq!(sam.with_error_scale(1.0), sam);
        assert_eq!(sam.with_error_scale(0.0), SamConfig::ideal());
        let two = sam.with_error_scale(2.0);
        assert_eq!(two.duplicates_per_object, 4);
        assert_eq!(two.table_fragments, 5);
        assert_eq!(two.min_area_px, 99);
        assert!((two.miss_small_prob - 0.6).abs() < 1e-6);
        assert_eq!(two.part_prob, 1.0);
        two.validate().unwrap();
        for r in [
            RecognitionConfig::clip_default(),
            RecognitionConfig::lseg_default(),
            RecognitionConfig::maskclip_default(),
        ] {
            assert_eq!(r.with_error_scale(1.0), r);
            let zero = r.with_error_scale(0.0);
            assert_eq!(
                zero,
                RecognitionConfig {
                    modality_gap_norm: r.modality_gap_norm,
                    confusion_max_prob: r.confusion_max_prob,
                    ..RecognitionConfig::ideal()
                }
            );
            let half = r.with_error_scale(0.5);
            assert!((half.confusion_base_prob - 0.5 * r.confusion_base_prob).abs() < 1e-7);
            r.with_error_scale(4.0).validate().unwrap();
        }
    }
}
