//! Stage 2: language features on the frozen geometry.
//!
//! DESIGN DECISION: features are trained in a second stage on the frozen geometry of
//! [`crate::geometry`], so that every feature variant of one capture shares one geometry and the
//! ablations isolate the feature effect. The paper (and its code) trains geometry and features
//! jointly; here only the latents (and the decoder) are optimised in this stage, so the
//! feature losses cannot move the Gaussians.
//!
//! Latent gradient (`FeatureConfig::latent_backward`): by default every iteration runs the full
//! rasterizer's sparse forward and backward; [`LatentBackward::Contributions`] (opt-in) uses
//! [`splat::contrib`] instead: each scan view's projection and binning once, per iteration the
//! sampled pixels' contributor lists, latents rendered from them (bit-identical) and a
//! latent-only gradient (equal to float rounding). `FeatureConfig::latent_optimizer` can swap
//! dense Adam for a row-sparse (lazy) Adam on that path, which changes the optimiser. On a
//! backend with device-resident training (wgpu), the full-rasterizer path keeps the latents and
//! their Adam state on the device ([`splat::ResidentTraining`], recorded as
//! [`FeatureStats::residency`]); the decoder and the losses stay on the host.
//!
//! Variants ([`FeatureVariant`]):
//! - `ours` (EFD, paper Sec. III-B-2): latent D = 32 per Gaussian, decoder
//!   `Linear(D, 128) - ReLU - Linear(128, 512)` trained jointly with the latents. Contrastive
//!   loss `1 - mean cos(L(u), L(v))` over pixel pairs inside each SAM mask (pairs proportional to
//!   the mask's area with a fixed total n, the paper; or the official code's fixed number per
//!   mask); distillation `1 - cos(Psi(L(p)), F(p))` on k pixels spread evenly across the masks
//!   (k / masks per mask, capped by its area), F = the SAM + CLIP feature map. Latents are
//!   rendered only at the sampled pixels (sparse mode). Optional negative term (off by
//!   default): `mean max(0, cos(L(a), L(b)))` for pixels of different masks.
//! - `ours-no-contrastive`: no contrastive term; the pixels the pairs would have used are given
//!   to distillation instead (k + 2n distillation pixels), as the paper says.
//! - `ours-no-distill-module`: no decoder; a 512-d feature per Gaussian is rendered and
//!   supervised directly (`1 - cos(L(p), F(p))`, plus the contrastive term). Its memory is the
//!   point of the ablation.
//! - Supervision without the SAM prior ([`Supervision::FixedPatches`], the `sam-prior`
//!   ablation; applies to the three EFD variants, not to `lerf`): the image is cut into a fixed
//!   grid of square cells of side s = the patch side of scale `fixed_patch_scale` of the
//!   simulated patch encoder (default index 3 of the 7 default scales: 0.158 of the shorter
//!   image side, 19 px at 160 x 120, 76 px at 640 x 480); the pixels of the strip left over at
//!   the right and bottom border (narrower than s) join the last cell of their row or column.
//!   The distillation target of a cell is the patch encoder's CLIP embedding of the s x s patch
//!   of that cell (same error model as the LERF supervision), and the cells take the place of
//!   the SAM masks everywhere else: distillation pixels are spread evenly over the cells, and
//!   contrastive pairs (and push-apart pairs) are drawn inside (and across) cells, so no SAM
//!   mask enters training.
//! - `lerf` (LERF, Kerr et al. 2023, on our geometry): the multi-scale CLIP crop pyramid of
//!   `perception::SimPatchEncoder` (7 levels, 5 % to 50 % of the shorter image side) distilled
//!   into the field as LERF does it: `lerf_samples_per_step` pixels (LERF's rays, default 4096)
//!   uniform over the image, each at a patch side drawn uniformly between the smallest and the
//!   largest level, its target the linear blend of the two adjacent levels' embeddings; the
//!   decoder `Linear(D + 1, 128) - ReLU - Linear(128, 512)` is conditioned on the METRIC scale,
//!   the patch's side at the pixel's depth (`side_px x depth / f_y`, m; depth rendered once per
//!   view from the frozen geometry, the measured depth where the render's alpha is below 0.5);
//!   no SAM masks, no contrastive loss. The same convergence rule as every field, with the
//!   iteration maximum matched to the EFD variants' in samples seen (see
//!   `FeatureConfig::lerf_samples_per_step`). At query time the relevance is searched over
//!   `lerf_query_scales` (30, LERF's `get_max_across`) metric scales geometrically spaced over
//!   the range seen in training, and the scale whose map maximum is highest is kept. Differences
//!   from real LERF: LERF is a NeRF with its own hash-grid language field, trained jointly with
//!   its density for 30k steps; here it shares our depth-supervised Gaussian geometry (like the
//!   paper's LERF*), so the comparison isolates the supervision, not the representation. Its
//!   DINO head is left out: DINO only regularises LERF's language field (no query reads it) and
//!   this project simulates no DINO model; a stand-in from the renderer's instance map would
//!   hand LERF the object boundaries that SAM gives `ours`. LERF's Huber loss on unit vectors
//!   is replaced by the cosine loss every variant uses (both fall as the angle closes), and its
//!   query scales span the trained range geometrically instead of 0 to 1.5 m linearly (the
//!   floor seen at grazing angles stretches the range to about 2 m while objects need 2 to
//!   20 cm; a linear grid would give them two scales, and an untrained scale is extrapolated).

use std::time::Instant;

use std::borrow::Cow;

use perception::{DenseFeatures, FeatureMap, NO_MASK, PatchFeatures, ViewOutput2d};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use scenes::frame::Frame;
use serde::{Deserialize, Serialize};
use splat::optim::{Adam, AdamConfig, GroupConfig, LrSchedule};
use splat::sparse_adam::RowSparseAdam;
use splat::{
    Backend, BackendState, Camera, Channel, ChannelSet, Contributions, FieldGrad, FrozenView,
    GaussianField, Param, Rasterizer, RenderOutput,
};

use crate::decoder::{Decoder, DecoderAdam, cosine_loss};
use crate::error::{GrasperError, Result};
use crate::frames::camera_downsampled;
use crate::geometry::{Residency, field_bytes};

/// Which feature method trains the latents.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum FeatureVariant {
    /// Efficient Feature Distillation (contrastive + distillation, latent + decoder) (default).
    #[default]
    Ours,
    /// EFD without the contrastive loss.
    OursNoContrastive,
    /// EFD without the distillation module (512-d features per Gaussian).
    OursNoDistillModule,
    /// LERF-style multi-scale patch distillation with a scale-conditioned decoder.
    Lerf,
    /// The paper's "w/o EFD": 512-d features per Gaussian distilled from dense MaskCLIP-like
    /// per-pixel features, no SAM masks, no decoder (last, so the other variants' random
    /// streams keep their index).
    OursNoEfd,
}

impl FeatureVariant {
    /// The method id (`ours`, `ours-no-contrastive`, `ours-no-distill-module`, `lerf`,
    /// `ours-no-efd`).
    pub fn id(self) -> &'static str {
        match self {
            Self::Ours => "ours",
            Self::OursNoContrastive => "ours-no-contrastive",
            Self::OursNoDistillModule => "ours-no-distill-module",
            Self::Lerf => "lerf",
            Self::OursNoEfd => "ours-no-efd",
        }
    }

    /// Every variant.
    pub fn all() -> [Self; 5] {
        [
            Self::Ours,
            Self::OursNoContrastive,
            Self::OursNoDistillModule,
            Self::Lerf,
            Self::OursNoEfd,
        ]
    }

    /// Whether the variant is supervised per pixel (uniformly sampled pixels with their own
    /// targets: `lerf`'s patches, `ours-no-efd`'s dense features) rather than per SAM mask.
    pub fn per_pixel(self) -> bool {
        matches!(self, Self::Lerf | Self::OursNoEfd)
    }
}

/// How contrastive pairs are spread over the SAM masks of a view.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PairSampling {
    /// Paper eq. 3: a fixed total of `contrastive_pairs` per view, per mask proportional to its
    /// area; the loss is the mean over all pairs (default).
    #[default]
    AreaProportional,
    /// The official code: `contrastive_pairs` pairs in every mask (capped by its area); the loss
    /// is the mean per mask, averaged over masks.
    FixedPerMask,
}

/// What the EFD variants distil and where their contrastive pairs come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Supervision {
    /// SAM masks: the SAM + CLIP feature map, pairs inside each mask (the paper; default).
    #[default]
    SamMasks,
    /// No SAM prior: CLIP features of a fixed grid of square patches at one scale of the patch
    /// encoder (`FeatureConfig::fixed_patch_scale`), pairs inside each cell (the `sam-prior`
    /// ablation; needs the views' patch features).
    FixedPatches,
}

impl Supervision {
    /// The kebab-case name (`sam-masks`, `fixed-patches`).
    pub fn name(self) -> &'static str {
        match self {
            Self::SamMasks => "sam-masks",
            Self::FixedPatches => "fixed-patches",
        }
    }
}

/// The optional push-apart term.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NegativeTerm {
    /// Positive pairs only, as the official code (default).
    #[default]
    Off,
    /// `weight * mean max(0, cos(L(a), L(b)))` over `pairs` pixel pairs from different masks.
    PushApart {
        /// Loss weight.
        weight: f32,
        /// Pairs per view and iteration.
        pairs: usize,
    },
}

/// How the feature stage computes d loss / d latents (the geometry is frozen in this stage).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LatentBackward {
    /// `forward_sparse` + `backward_sparse` of the full rasterizer every iteration: every
    /// Gaussian projected, gradients of every parameter group, a full `FieldGrad` (default).
    #[default]
    FullRasterizer,
    /// [`splat::contrib`]: each view's projection and tile binning computed once
    /// ([`splat::FrozenView`], geometry frozen), per iteration only the sampled pixels'
    /// contributor lists, the latents rendered from them (bit-identical to the full forward)
    /// and a latent-only gradient of the touched Gaussians (equal to the full backward's to
    /// float rounding), added into one reused latent gradient buffer.
    Contributions,
}

/// How the latents are stepped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LatentOptimizer {
    /// Adam over every latent every iteration ([`splat::optim::Adam`]) (default).
    #[default]
    DenseAdam,
    /// Row-sparse (lazy) Adam ([`splat::sparse_adam::RowSparseAdam`]): only the rows of
    /// Gaussians with a gradient this iteration are updated; other rows keep their values and
    /// moments (dense Adam decays every row's moments and keeps moving rows with a zero
    /// gradient by their momentum). A different optimiser, not an exact speed-up. Needs
    /// [`LatentBackward::Contributions`].
    RowSparseAdam,
}

fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

/// How the latents (and the decoder) start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LatentStart {
    /// Uniform random latents and a PyTorch-initialised decoder (the official code).
    Random,
    /// The per-Gaussian weighted average of the 2D targets in the targets' leading principal
    /// subspace, and a decoder that starts as the linear map back ([`crate::feature_init`];
    /// default).
    #[default]
    WeightedAverage,
}

/// Feature training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FeatureConfig {
    /// A fixed iteration count, one scan view each, instead of the convergence rule (default:
    /// none: `convergence` decides; the official code trains jointly for 30k). The record
    /// still says whether the rule's plateau was reached within the count.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iterations: Option<u32>,
    /// When training stops (default: windows of 32 iterations, stop once a window's mean loss
    /// improves by less than 0.5 % on the previous one, at most 1500 iterations).
    pub convergence: splat::Convergence,
    /// Iterations over which the learning rates decay from their initial to their final value
    /// (default: 400), constant after, whatever the stopping rule.
    pub schedule_iterations: u32,
    /// How the latents and the decoder start (default: weighted average of the targets).
    pub latent_start: LatentStart,
    /// The weighted-average start samples the full-resolution pixels on a grid of this pitch
    /// (px) in every scan view (default: 2).
    pub init_pixel_stride: u32,
    /// Least-squares refinement passes of the start (SIRT on the sampled pixels, see
    /// [`crate::feature_init`]) (default: 2; 0 = the weighted average alone. Measured on the
    /// smoke scene with ideal 2D models and converged fields: 0 passes mIoU 0.781 and
    /// localisation accuracy 1.000, 2 passes 0.827 / 1.000, 8 passes 0.834 / 0.818: more
    /// passes overshoot at object boundaries and the best pixel can fall just outside).
    pub init_refine_passes: u32,
    /// Latent dimension D of the decoded variants (default: 32, official).
    pub latent_dim: usize,
    /// Hidden width of the decoder (default: 128, official).
    pub hidden_dim: usize,
    /// Distillation pixels k per view and iteration (default: 1000, official).
    pub distill_pixels: usize,
    /// Contrastive pairs: the total n per view (area-proportional) or per mask (fixed)
    /// (default: 800, the official per-mask count).
    pub contrastive_pairs: usize,
    /// Pair spreading (default: area-proportional, the paper).
    pub pair_sampling: PairSampling,
    /// Push-apart term (default: off).
    pub negative: NegativeTerm,
    /// Supervision of the EFD variants (default: SAM masks; `lerf` ignores it).
    pub supervision: Supervision,
    /// Scale index (into the patch encoder's scales) of the fixed grid cells of
    /// [`Supervision::FixedPatches`] (default: 3, the middle of the 7 default scales: cells of
    /// 0.158 x the shorter image side).
    pub fixed_patch_scale: usize,
    /// Weight of the contrastive term (default: 1, official).
    pub contrastive_weight: f32,
    /// Weight of the distillation term (default: 1, official).
    pub distill_weight: f32,
    /// Latent learning rate, start and end of an exponential schedule over
    /// `schedule_iterations` (default: 1e-3 -> 1e-4; official 5e-4 -> 1e-4 over 30k steps with
    /// 10-step accumulation. Measured on the smoke scene from the weighted-average start, 256
    /// iterations: 2.5e-2 (the old default for a random start) mIoU 0.868, 5e-3 0.873, 1e-3
    /// 0.909: a large rate first undoes the start).
    pub latent_lr: [f32; 2],
    /// Decoder learning rate, start and end (default: 1e-3 -> 5e-5, the official rates, over
    /// `schedule_iterations`; with the random start 1e-2 was needed to fit in 100 iterations).
    pub decoder_lr: [f32; 2],
    /// Latents are rendered with the camera's resolution divided by this integer factor; a
    /// pixel sampled in the full-resolution masks is rendered at the low-resolution pixel that
    /// contains it (default: 1; measured on the paper preset: 4 is slower, not faster, because
    /// a sparse sample's cost grows with the Gaussians in its 16 x 16 tile, more at low
    /// resolution).
    pub render_downsample: u32,
    /// Initial latents are uniform in [-latent_init, latent_init] per component (default: 0.05).
    /// Measured on the smoke scene (default 2D models, 100 iterations): with 1.0 the
    /// contrastive loss stays at 0.87 (pixels of one mask nearly orthogonal: a Gaussian is
    /// sampled a few times in a CPU budget, so its random start dominates its latent), with
    /// 0.05 the latents of a mask agree.
    pub latent_init: f32,
    /// Seed of the pixel sampling and the decoder initialisation (default: 0).
    pub seed: u64,
    /// `lerf` only: pixels (LERF's rays) per training step, uniform over the image (default:
    /// 4096, LERF's batch). Its iteration maximum is `convergence`'s maximum scaled so that
    /// both reach it after the same number of samples: `ceil(max x (distill_pixels + 2 x
    /// contrastive_pairs) / lerf_samples_per_step)` (the stopping rule is the same).
    pub lerf_samples_per_step: usize,
    /// `lerf` only: scales the query searches (LERF's `get_max_across`, default: 30),
    /// geometrically spaced over the metric scales (m) the field was trained on.
    pub lerf_query_scales: usize,
    /// Latent gradient path (default: full rasterizer). Not serialised at its default, so
    /// configuration hashes of runs that do not set it are unchanged.
    #[serde(skip_serializing_if = "is_default")]
    pub latent_backward: LatentBackward,
    /// Latent optimiser (default: dense Adam). Not serialised at its default.
    #[serde(skip_serializing_if = "is_default")]
    pub latent_optimizer: LatentOptimizer,
}

impl Default for FeatureConfig {
    fn default() -> Self {
        Self {
            iterations: None,
            convergence: splat::Convergence::new(32, 0.005, 1500),
            schedule_iterations: 400,
            latent_start: LatentStart::WeightedAverage,
            init_pixel_stride: 2,
            init_refine_passes: 2,
            latent_dim: 32,
            hidden_dim: 128,
            distill_pixels: 1000,
            contrastive_pairs: 800,
            pair_sampling: PairSampling::AreaProportional,
            negative: NegativeTerm::Off,
            supervision: Supervision::SamMasks,
            fixed_patch_scale: 3,
            contrastive_weight: 1.0,
            distill_weight: 1.0,
            latent_lr: [1e-3, 1e-4],
            decoder_lr: [1e-3, 5e-5],
            render_downsample: 1,
            latent_init: 0.05,
            seed: 0,
            lerf_samples_per_step: 4096,
            lerf_query_scales: 30,
            latent_backward: LatentBackward::FullRasterizer,
            latent_optimizer: LatentOptimizer::DenseAdam,
        }
    }
}

impl FeatureConfig {
    /// Checks every value against its documented range.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, problem: String| {
            Err(GrasperError::InvalidConfig { name, problem })
        };
        if self.latent_dim == 0 || self.hidden_dim == 0 {
            return bad(
                "latent_dim",
                "latent and hidden dimensions must be positive".into(),
            );
        }
        if self.render_downsample == 0 {
            return bad("render_downsample", "must be at least 1".into());
        }
        if self.distill_pixels == 0 {
            return bad("distill_pixels", "must be positive".into());
        }
        if self.lerf_samples_per_step == 0 {
            return bad("lerf_samples_per_step", "must be positive".into());
        }
        if self.lerf_query_scales == 0 {
            return bad("lerf_query_scales", "must be positive".into());
        }
        self.convergence.validate("convergence")?;
        if self.iterations == Some(0) {
            return bad("iterations", "a fixed count must be at least 1".into());
        }
        if self.schedule_iterations == 0 {
            return bad("schedule_iterations", "must be at least 1".into());
        }
        if self.init_pixel_stride == 0 {
            return bad("init_pixel_stride", "must be at least 1".into());
        }
        if self.latent_optimizer == LatentOptimizer::RowSparseAdam
            && self.latent_backward != LatentBackward::Contributions
        {
            return bad(
                "latent_optimizer",
                "row-sparse-adam needs latent_backward = contributions".into(),
            );
        }
        for (name, v) in [
            ("latent_lr", self.latent_lr[0]),
            ("latent_lr", self.latent_lr[1]),
            ("decoder_lr", self.decoder_lr[0]),
            ("decoder_lr", self.decoder_lr[1]),
            ("contrastive_weight", self.contrastive_weight),
            ("latent_init", self.latent_init),
            ("distill_weight", self.distill_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, format!("{v} is not finite and >= 0"));
            }
        }
        Ok(())
    }
}

/// A feature field: the geometry with trained latents and (except for
/// `ours-no-distill-module`) the decoder.
#[derive(Clone, Debug)]
pub struct FeatureField {
    /// Which method trained it.
    pub variant: FeatureVariant,
    /// Geometry plus latents (`latent_dim` 32, or 512 without the distillation module).
    pub field: GaussianField,
    /// The decoder Psi (`None` for `ours-no-distill-module`).
    pub decoder: Option<Decoder>,
    /// `lerf`: the metric scales (m) the query searches, geometrically spaced over those seen
    /// in training; empty for the other variants.
    pub scales: Vec<f32>,
}

/// What feature training did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FeatureStats {
    /// Wall-clock seconds of this stage.
    pub seconds: f64,
    /// Iterations run.
    pub iterations: u32,
    /// The loss curve and whether the convergence rule was met.
    pub fit: splat::FitRecord,
    /// Gaussians whose latent the weighted-average start set (0 for a random start).
    pub initialised_gaussians: usize,
    /// Wall-clock seconds of the weighted-average start (part of `seconds`).
    pub init_seconds: f64,
    /// Mean distillation loss over the last 10% of iterations.
    pub final_distill_loss: f32,
    /// Mean contrastive loss over the last 10% of iterations (0 when unused).
    pub final_contrastive_loss: f32,
    /// Pixels rendered and supervised over the whole training (distillation, pair and
    /// push-apart samples; LERF's rays), the start not counted.
    #[serde(default)]
    pub samples_seen: u64,
    /// Bytes of the training state: field with latents, full field gradient, latent Adam
    /// moments and accumulator, decoder with its gradient and Adam moments, sample buffers (an
    /// exact account of what this stage allocates; rasterizer scratch not included).
    pub peak_memory_bytes: usize,
    /// Where the latents and their Adam state lived (default host; the full-rasterizer path
    /// on a backend with device-resident training: device). Not recorded at its default.
    #[serde(default, skip_serializing_if = "Residency::is_host")]
    pub residency: Residency,
}

/// The 2D supervision of one scan view.
#[derive(Clone, Copy, Debug)]
pub struct ViewSupervision<'a> {
    /// The captured frame (its camera is used).
    pub frame: &'a Frame,
    /// SAM + CLIP feature map F of the frame (EFD variants).
    pub features: &'a FeatureMap,
    /// Multi-scale patch features of the frame (LERF; `None` for the others).
    pub patches: Option<&'a PatchFeatures>,
    /// Dense MaskCLIP-like features of the frame (`ours-no-efd`; `None` for the others).
    pub dense_clip: Option<&'a DenseFeatures>,
}

impl<'a> ViewSupervision<'a> {
    /// The supervision of every scan view: frame `i` with the feature map of `outputs[i]` and
    /// the patch features `patches[i]` (LERF) and dense features `dense_clip[i]`
    /// (`ours-no-efd`) when given.
    pub fn of_views(
        frames: &[&'a Frame],
        outputs: &'a [ViewOutput2d],
        patches: &'a [PatchFeatures],
        dense_clip: &'a [DenseFeatures],
    ) -> Vec<Self> {
        frames
            .iter()
            .zip(outputs)
            .enumerate()
            .map(|(i, (frame, out))| Self {
                frame,
                features: &out.features,
                patches: patches.get(i),
                dense_clip: dense_clip.get(i),
            })
            .collect()
    }
}

/// One sampled training pixel and its role.
struct Samples {
    pixels: Vec<[u32; 2]>,
    /// (sample index, target mask id) for distillation (EFD variants).
    distill: Vec<(usize, usize)>,
    /// (sample index, patch side in px) for LERF distillation.
    lerf: Vec<(usize, f32)>,
    /// (a, b, mask id) contrastive pairs.
    pairs: Vec<(usize, usize, usize)>,
    /// (a, b) negative pairs.
    negatives: Vec<(usize, usize)>,
}

fn owned_pixels(fm: &FeatureMap) -> Vec<Vec<u32>> {
    let mut lists = vec![Vec::new(); fm.segmentation.masks.len()];
    for (p, m) in fm.segmentation.mask_of_pixel.iter().enumerate() {
        if *m != NO_MASK {
            lists[*m as usize].push(p as u32);
        }
    }
    lists
}

/// The fixed patch grid of one view ([`Supervision::FixedPatches`]): the pixels of each cell
/// (row-major cells, pixels as `v * width + u`) and each cell's CLIP embedding (the patch
/// encoder's embedding of the cell's `side x side` patch).
#[derive(Clone, Debug, PartialEq)]
pub struct PatchGrid {
    /// Cell side (px).
    pub side_px: u32,
    /// Cells per row and per column.
    pub cells: [u32; 2],
    /// Pixels of each cell.
    pub pixels: Vec<Vec<u32>>,
    /// CLIP embedding of each cell.
    pub embeddings: Vec<perception::Embedding>,
}

impl PatchGrid {
    /// The grid of a `width x height` view at patch scale `scale_index` of `patches`; the
    /// side is capped by the image's shorter side, and the border strip narrower than a cell
    /// joins the last cell of its row or column.
    pub fn new(
        patches: &PatchFeatures,
        width: u32,
        height: u32,
        scale_index: usize,
    ) -> Result<Self> {
        let side =
            *patches
                .sizes_px()
                .get(scale_index)
                .ok_or_else(|| GrasperError::InvalidConfig {
                    name: "fixed_patch_scale",
                    problem: format!(
                        "scale index {scale_index} but the patch encoder has {} scales",
                        patches.sizes_px().len()
                    ),
                })?;
        let side = side.min(width).min(height).max(1);
        let (nx, ny) = ((width / side).max(1), (height / side).max(1));
        let mut pixels = vec![Vec::new(); (nx * ny) as usize];
        for v in 0..height {
            let cy = (v / side).min(ny - 1);
            for u in 0..width {
                let cx = (u / side).min(nx - 1);
                pixels[(cy * nx + cx) as usize].push(v * width + u);
            }
        }
        let mut embeddings = Vec::with_capacity(pixels.len());
        for cy in 0..ny {
            for cx in 0..nx {
                // patch_bounds starts a patch of side s centred on c at c - s / 2: the cell.
                let (u, v) = (cx * side + side / 2, cy * side + side / 2);
                embeddings.push(patches.embedding_px(u, v, side)?);
            }
        }
        Ok(Self {
            side_px: side,
            cells: [nx, ny],
            pixels,
            embeddings,
        })
    }
}

#[allow(clippy::too_many_arguments)]
fn sample_efd(
    lists: &[Vec<u32>],
    width: u32,
    distill_k: usize,
    pairs_n: usize,
    sampling: PairSampling,
    negative_pairs: usize,
    rng: &mut ChaCha8Rng,
) -> Samples {
    let mut s = Samples {
        pixels: Vec::new(),
        distill: Vec::new(),
        lerf: Vec::new(),
        pairs: Vec::new(),
        negatives: Vec::new(),
    };
    let live: Vec<usize> = (0..lists.len()).filter(|&m| !lists[m].is_empty()).collect();
    if live.is_empty() {
        return s;
    }
    let push = |s: &mut Samples, p: u32| {
        s.pixels.push([p % width, p / width]);
        s.pixels.len() - 1
    };
    let per_mask = (distill_k / live.len()).max(1);
    for &m in &live {
        let list = &lists[m];
        for _ in 0..per_mask.min(list.len()) {
            let p = list[rng.random_range(0..list.len())];
            let i = push(&mut s, p);
            s.distill.push((i, m));
        }
    }
    if pairs_n > 0 {
        let total: usize = live.iter().map(|&m| lists[m].len()).sum();
        for &m in &live {
            let list = &lists[m];
            let count = match sampling {
                PairSampling::AreaProportional => {
                    ((pairs_n as f64 * list.len() as f64 / total as f64).round() as usize).max(1)
                }
                PairSampling::FixedPerMask => pairs_n.min(list.len()),
            };
            for _ in 0..count {
                let a = push(&mut s, list[rng.random_range(0..list.len())]);
                let b = push(&mut s, list[rng.random_range(0..list.len())]);
                s.pairs.push((a, b, m));
            }
        }
    }
    if live.len() >= 2 {
        for _ in 0..negative_pairs {
            let i = rng.random_range(0..live.len());
            let mut j = rng.random_range(0..live.len() - 1);
            if j >= i {
                j += 1;
            }
            let (li, lj) = (&lists[live[i]], &lists[live[j]]);
            let a = push(&mut s, li[rng.random_range(0..li.len())]);
            let b = push(&mut s, lj[rng.random_range(0..lj.len())]);
            s.negatives.push((a, b));
        }
    }
    s
}

/// The inputs of the weighted-average start ([`crate::feature_init`]).
struct WeightedStart<'v, 'a> {
    views: &'v [ViewSupervision<'a>],
    variant: FeatureVariant,
    /// Per view, the pixels of each region (SAM mask or fixed cell).
    lists: &'v [Vec<Vec<u32>>],
    /// Per view, each region's target embedding.
    region_embeddings: &'v [&'v [perception::Embedding]],
    /// Per view, the render camera.
    cameras: &'v [Camera],
    render_downsample: u32,
    stride: u32,
    refine_passes: u32,
}

/// The latent-space targets of one view's sampled pixels.
enum Targets<'d> {
    /// `[P, D]` per pixel (LERF).
    PerPixel(Vec<f32>),
    /// Region index per pixel and the regions' targets (EFD variants).
    Regions(Vec<u32>, Vec<Vec<f32>>),
    /// The pixels of a dense 512-d feature map, read on demand (`ours-no-efd`: a stored
    /// `[P, 512]` would be 512 floats per pixel).
    Dense(&'d DenseFeatures, Vec<[u32; 2]>),
}

impl Targets<'_> {
    fn of(&self, k: usize, dim: usize) -> Result<Cow<'_, [f32]>> {
        Ok(match self {
            Self::PerPixel(z) => Cow::Borrowed(&z[k * dim..(k + 1) * dim]),
            Self::Regions(r, table) => Cow::Borrowed(&table[r[k] as usize]),
            Self::Dense(d, px) => Cow::Owned(d.feature_at(px[k][0], px[k][1])?),
        })
    }

    fn memory_bytes(&self) -> usize {
        match self {
            Self::PerPixel(z) => 4 * z.len(),
            Self::Regions(r, table) => 4 * (r.len() + table.iter().map(Vec::len).sum::<usize>()),
            Self::Dense(_, px) => 8 * px.len(),
        }
    }
}

/// The dense target of `ours-no-efd` at a pixel.
fn dense_target(view: &ViewSupervision<'_>, u: u32, v: u32) -> Result<Vec<f32>> {
    let dense = view.dense_clip.ok_or_else(|| GrasperError::InvalidInput {
        input: format!("view {}", view.frame.camera.index),
        problem: "ours-no-efd needs the view's dense CLIP features".into(),
    })?;
    Ok(dense.feature_at(u, v)?)
}

/// LERF: a pixel whose rendered alpha is below this reads the measured depth instead.
const LERF_MIN_DEPTH_ALPHA: f32 = 0.5;

/// LERF: depth (m) of a pixel with neither rendered nor measured depth.
const LERF_FALLBACK_DEPTH_M: f32 = 1.0;

/// The LERF target of a pixel at a patch side between the pyramid's levels (px): the linear
/// blend of the two adjacent levels' embeddings (LERF interpolates its crop pyramid the same
/// way); clamped to the smallest and largest level.
fn lerf_patch_target(patches: &PatchFeatures, u: u32, v: u32, size_px: f32) -> Result<Vec<f32>> {
    let sizes = patches.sizes_px();
    let k = sizes
        .iter()
        .rposition(|s| *s as f32 <= size_px)
        .unwrap_or(0);
    if k + 1 >= sizes.len() || sizes[k + 1] <= sizes[k] || (size_px - sizes[k] as f32) <= 0.0 {
        return Ok(patches.embedding_px(u, v, sizes[k])?);
    }
    let t = (size_px - sizes[k] as f32) / (sizes[k + 1] - sizes[k]) as f32;
    let a = patches.embedding_px(u, v, sizes[k])?;
    let b = patches.embedding_px(u, v, sizes[k + 1])?;
    Ok(a.iter()
        .zip(&b)
        .map(|(x, y)| (1.0 - t) * x + t * y)
        .collect())
}

/// LERF pixels sampled per view for the principal subspace.
const LERF_BASIS_PIXELS_PER_VIEW: usize = 256;

impl WeightedStart<'_, '_> {
    /// The LERF target of a pixel: the mean of its patch embeddings over every scale.
    fn lerf_target(view: &ViewSupervision<'_>, u: u32, v: u32) -> Result<Vec<f32>> {
        let patches = view.patches.ok_or_else(|| GrasperError::InvalidInput {
            input: format!("view {}", view.frame.camera.index),
            problem: "lerf needs the view's patch features".into(),
        })?;
        let scales = patches.sizes_px().len();
        let mut t = vec![0.0f32; perception::EMBED_DIM];
        for k in 0..scales {
            for (a, b) in t.iter_mut().zip(patches.embedding(u, v, k)?) {
                *a += b / scales as f32;
            }
        }
        Ok(t)
    }

    /// Sets the latents of `field` to the weighted averages; returns the Gaussians set, the
    /// decoder to start from (decoded variants) and the bytes the start held at its largest.
    fn apply(
        &self,
        field: &mut GaussianField,
        raster_config: &splat::RasterConfig,
        hidden_dim: usize,
        rng: &mut ChaCha8Rng,
    ) -> Result<(usize, Option<Decoder>, usize)> {
        let dim = field.latent_dim;
        let lerf = self.variant == FeatureVariant::Lerf;
        let per_pixel = self.variant.per_pixel();
        // The principal subspace of the targets (identity for a 512-d field).
        let projection = if dim >= perception::EMBED_DIM {
            crate::feature_init::Projection::identity(perception::EMBED_DIM)
        } else if lerf {
            let mut owned = Vec::new();
            for view in self.views {
                let (w, h) = (view.frame.width(), view.frame.height());
                for _ in 0..LERF_BASIS_PIXELS_PER_VIEW {
                    let (u, v) = (rng.random_range(0..w), rng.random_range(0..h));
                    owned.push(Self::lerf_target(view, u, v)?);
                }
            }
            let samples: Vec<(&[f32], f32)> = owned.iter().map(|t| (t.as_slice(), 1.0)).collect();
            crate::feature_init::principal_basis(
                &samples,
                perception::EMBED_DIM,
                dim,
                crate::feature_init::Centring::Origin,
            )
        } else {
            let samples: Vec<(&[f32], f32)> = self
                .region_embeddings
                .iter()
                .zip(self.lists)
                .flat_map(|(embs, lists)| {
                    embs.iter()
                        .zip(lists)
                        .filter(|(_, px)| !px.is_empty())
                        .map(|(e, px)| (e.as_slice(), px.len() as f32))
                })
                .collect();
            crate::feature_init::principal_basis(
                &samples,
                perception::EMBED_DIM,
                dim,
                crate::feature_init::Centring::Origin,
            )
        };
        let mut average = crate::feature_init::LatentAverage::new(field.len(), dim);
        let mut peak = average.memory_bytes();
        let mut kept: Vec<(Contributions, Targets<'_>)> = Vec::new();
        let mut kept_bytes = 0usize;
        let rd = self.render_downsample.max(1);
        let stride = self.stride.max(1);
        for (vi, view) in self.views.iter().enumerate() {
            let (w, h) = (view.frame.width(), view.frame.height());
            // Region of each pixel (EFD variants) and each region's projected target.
            let mut region_of = vec![u32::MAX; (w * h) as usize];
            let mut region_z: Vec<Vec<f32>> = Vec::new();
            if !per_pixel {
                for (m, px) in self.lists[vi].iter().enumerate() {
                    for p in px {
                        region_of[*p as usize] = m as u32;
                    }
                }
                region_z = self.region_embeddings[vi]
                    .iter()
                    .map(|e| {
                        let mut z = vec![0.0f32; dim];
                        projection.project(e, &mut z);
                        z
                    })
                    .collect();
            }
            let mut pixels = Vec::new();
            for v in (stride / 2..h).step_by(stride as usize) {
                for u in (stride / 2..w).step_by(stride as usize) {
                    if per_pixel || region_of[(v * w + u) as usize] != u32::MAX {
                        pixels.push([u, v]);
                    }
                }
            }
            let cam = &self.cameras[vi];
            let frozen = FrozenView::new(field, cam, raster_config)?;
            let low: Vec<[u32; 2]> = pixels
                .iter()
                .map(|[u, v]| [(u / rd).min(cam.width - 1), (v / rd).min(cam.height - 1)])
                .collect();
            let c = frozen.contributions(&low)?;
            let mut target = if lerf {
                Targets::PerPixel(Vec::with_capacity(pixels.len() * dim))
            } else if let Some(dense) = view.dense_clip.filter(|_| per_pixel) {
                Targets::Dense(dense, Vec::with_capacity(pixels.len()))
            } else {
                Targets::Regions(Vec::with_capacity(pixels.len()), region_z)
            };
            let mut z = vec![0.0f32; dim];
            for (k, [u, v]) in pixels.iter().enumerate() {
                let (ids, weights) = c.pixel(k);
                match &mut target {
                    Targets::PerPixel(zs) => {
                        projection.project(&Self::lerf_target(view, *u, *v)?, &mut z);
                        average.add(ids, weights, &z);
                        zs.extend_from_slice(&z);
                    }
                    Targets::Regions(regions, table) => {
                        let r = region_of[(v * w + u) as usize];
                        average.add(ids, weights, &table[r as usize]);
                        regions.push(r);
                    }
                    Targets::Dense(_, px) => {
                        // A 512-d field: the identity projection.
                        projection.project(&dense_target(view, *u, *v)?, &mut z);
                        average.add(ids, weights, &z);
                        px.push([*u, *v]);
                    }
                }
            }
            kept_bytes += c.memory_bytes() + target.memory_bytes();
            kept.push((c, target));
            peak = peak.max(
                average.memory_bytes() + frozen.memory_bytes() + kept_bytes + 4 * region_of.len(),
            );
        }
        let set = average.write(&mut field.latents);
        // Simultaneous iterative reconstruction (SIRT) of the least-squares latents
        // `min sum_p |sum_i w_i(p) l_i - z(p)|^2`, from the weighted average: per pass
        // `l_i += sum_p w_i(p) r(p) / alpha(p) / sum_p w_i(p)` with the residual
        // `r(p) = z(p) - L(p)` and `alpha(p) = sum_i w_i(p)` (convergent for non-negative
        // weights). It takes the blend out of Gaussians that straddle an object's boundary.
        let n = field.len();
        for _ in 0..self.refine_passes {
            let mut num = vec![0.0f32; n * dim];
            let mut den = vec![0.0f32; n];
            let mut rendered = vec![0.0f32; dim];
            for (c, target) in &kept {
                for k in 0..c.pixel_count() {
                    let (ids, weights) = c.pixel(k);
                    let alpha: f32 = weights.iter().sum();
                    if alpha < 1e-6 {
                        continue;
                    }
                    rendered.fill(0.0);
                    for (&g, &wt) in ids.iter().zip(weights) {
                        let l = &field.latents[g as usize * dim..(g as usize + 1) * dim];
                        for (o, v) in rendered.iter_mut().zip(l) {
                            *o += wt * v;
                        }
                    }
                    let zp = target.of(k, dim)?;
                    for (o, t) in rendered.iter_mut().zip(zp.iter()) {
                        *o = (t - *o) / alpha;
                    }
                    for (&g, &wt) in ids.iter().zip(weights) {
                        let g = g as usize;
                        den[g] += wt;
                        for (a, r) in num[g * dim..(g + 1) * dim].iter_mut().zip(&rendered) {
                            *a += wt * r;
                        }
                    }
                }
            }
            for (g, d) in den.iter().enumerate() {
                if *d > 1e-8 {
                    for (l, a) in field.latents[g * dim..(g + 1) * dim]
                        .iter_mut()
                        .zip(&num[g * dim..(g + 1) * dim])
                    {
                        *l += a / d;
                    }
                }
            }
            peak = peak.max(kept_bytes + 4 * (num.len() + den.len()));
        }
        let decoder = (dim < perception::EMBED_DIM).then(|| {
            crate::feature_init::linear_decoder(&projection, usize::from(lerf), hidden_dim, rng)
        });
        Ok((set, decoder, peak))
    }
}

/// What a feature step's render saved for its gradient.
enum LatentState {
    Full(Box<BackendState>),
    Contributions(Contributions),
}

/// Trains the features of `variant` on a copy of `geometry` (its latents are replaced). When
/// the backend's device fails during the training and its policy is
/// [`splat::DeviceFailure::Cpu`], the training starts again on the CPU
/// ([`Backend::retry_on_cpu`]).
pub fn train_features(
    geometry: &GaussianField,
    views: &[ViewSupervision<'_>],
    variant: FeatureVariant,
    config: &FeatureConfig,
    backend: &Backend,
) -> Result<(FeatureField, FeatureStats)> {
    backend.retry_on_cpu(|| train_features_once(geometry, views, variant, config, backend))
}

fn train_features_once(
    geometry: &GaussianField,
    views: &[ViewSupervision<'_>],
    variant: FeatureVariant,
    config: &FeatureConfig,
    backend: &Backend,
) -> Result<(FeatureField, FeatureStats)> {
    config.validate()?;
    if views.is_empty() {
        return Err(GrasperError::InvalidInput {
            input: "feature supervision".into(),
            problem: "no scan view".into(),
        });
    }
    for v in views {
        let fm = &v.features.segmentation;
        if (fm.width, fm.height) != (v.frame.width(), v.frame.height()) {
            return Err(GrasperError::InvalidInput {
                input: format!("feature map of view {}", v.frame.camera.index),
                problem: format!(
                    "{} x {} does not match the frame's {} x {}",
                    fm.width,
                    fm.height,
                    v.frame.width(),
                    v.frame.height()
                ),
            });
        }
        if variant == FeatureVariant::OursNoEfd && v.dense_clip.is_none() {
            return Err(GrasperError::InvalidInput {
                input: format!("view {}", v.frame.camera.index),
                problem: "ours-no-efd needs the view's dense CLIP features".into(),
            });
        }
        if variant == FeatureVariant::Lerf && v.patches.is_none() {
            return Err(GrasperError::InvalidInput {
                input: format!("view {}", v.frame.camera.index),
                problem: "lerf needs the view's patch features".into(),
            });
        }
        if !variant.per_pixel()
            && config.supervision == Supervision::FixedPatches
            && v.patches.is_none()
        {
            return Err(GrasperError::InvalidInput {
                input: format!("view {}", v.frame.camera.index),
                problem: "fixed-patch supervision (no SAM prior) needs the view's patch features"
                    .into(),
            });
        }
    }
    let started = Instant::now();
    let stage = format!("features {}", variant.id());
    let mut rng = scenes::rng::rng_for(config.seed, "grasper-features", &[variant as u64]);
    let dim = match variant {
        FeatureVariant::OursNoDistillModule | FeatureVariant::OursNoEfd => perception::EMBED_DIM,
        _ => config.latent_dim,
    };
    let n = geometry.len();
    let mut field = geometry.clone();
    field.latent_dim = dim;
    field.latents = (0..n * dim)
        .map(|_| rng.random_range(-config.latent_init..=config.latent_init))
        .collect();
    let sizes_px: Vec<u32> = views
        .iter()
        .find_map(|v| v.patches)
        .map(|p| p.sizes_px().to_vec())
        .unwrap_or_default();
    if variant == FeatureVariant::Lerf && sizes_px.is_empty() {
        return Err(GrasperError::InvalidInput {
            input: "patch features".into(),
            problem: "no patch scale".into(),
        });
    }
    let mut decoder = match variant {
        FeatureVariant::OursNoDistillModule | FeatureVariant::OursNoEfd => None,
        FeatureVariant::Lerf => Some(Decoder::new(
            dim + 1,
            config.hidden_dim,
            perception::EMBED_DIM,
            &mut rng,
        )),
        _ => Some(Decoder::new(
            dim,
            config.hidden_dim,
            perception::EMBED_DIM,
            &mut rng,
        )),
    };
    let iters = config.schedule_iterations.max(1);
    // The latents' Adam state is allocated after the start (below), which does not read it,
    // so that the two are not held at once.
    let adam_config = AdamConfig {
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-15,
        groups: vec![GroupConfig {
            param: Param::Latent,
            lr: LrSchedule::exponential(config.latent_lr[0], config.latent_lr[1], iters),
            accumulate_steps: 1,
        }],
    };
    let dec_lr = LrSchedule::exponential(config.decoder_lr[0], config.decoder_lr[1], iters);
    let rd = config.render_downsample;
    let cameras: Vec<Camera> = views
        .iter()
        .map(|v| camera_downsampled(&v.frame.camera, rd))
        .collect();
    let fixed = !variant.per_pixel() && config.supervision == Supervision::FixedPatches;
    let grids: Vec<PatchGrid> = if fixed {
        views
            .iter()
            .map(|v| {
                let patches = v.patches.ok_or_else(|| GrasperError::InvalidInput {
                    input: format!("view {}", v.frame.camera.index),
                    problem: "no patch features".into(),
                })?;
                PatchGrid::new(
                    patches,
                    v.frame.width(),
                    v.frame.height(),
                    config.fixed_patch_scale,
                )
            })
            .collect::<Result<_>>()?
    } else {
        Vec::new()
    };
    // Per view: the pixels of each region (SAM mask or fixed cell) and its target embedding.
    let lists: Vec<Vec<Vec<u32>>> = if fixed {
        grids.iter().map(|g| g.pixels.clone()).collect()
    } else {
        views.iter().map(|v| owned_pixels(v.features)).collect()
    };
    let region_embeddings: Vec<&[perception::Embedding]> = if fixed {
        grids.iter().map(|g| g.embeddings.as_slice()).collect()
    } else {
        views
            .iter()
            .map(|v| v.features.embeddings.as_slice())
            .collect()
    };
    let grid_bytes: usize = grids
        .iter()
        .map(|g| 4 * g.embeddings.len() * perception::EMBED_DIM)
        .sum();
    let list_bytes: usize = lists
        .iter()
        .map(|l| l.iter().map(|x| 4 * x.len()).sum::<usize>())
        .sum();
    let (distill_k, pairs_n) = match variant {
        FeatureVariant::OursNoContrastive => {
            (config.distill_pixels + 2 * config.contrastive_pairs, 0)
        }
        FeatureVariant::Lerf => (config.lerf_samples_per_step, 0),
        // No SAM masks, so no pairs: their pixels go to distillation, as without the
        // contrastive loss.
        FeatureVariant::OursNoEfd => (config.distill_pixels + 2 * config.contrastive_pairs, 0),
        _ => (config.distill_pixels, config.contrastive_pairs),
    };
    let negative_pairs = match config.negative {
        NegativeTerm::Off => 0,
        NegativeTerm::PushApart { pairs, .. } => pairs,
    };
    let rast = backend;
    let channels = ChannelSet::NONE.with(Channel::Latent);
    let contrib_path = config.latent_backward == LatentBackward::Contributions;
    // Contributions path: per view its frozen projection (built on first use), one latent
    // gradient buffer reused every step (only the touched rows are written and cleared).
    let mut frozen: Vec<Option<FrozenView>> = vec![None; views.len()];
    let mut frozen_bytes = 0usize;
    let mut latent_grad = FieldGrad {
        latents: if contrib_path {
            vec![0.0; field.latents.len()]
        } else {
            Vec::new()
        },
        ..FieldGrad::default()
    };
    let mut lazy_adam = (config.latent_optimizer == LatentOptimizer::RowSparseAdam)
        .then(|| RowSparseAdam::new(n, dim, 0.9, 0.999, 1e-15));
    let init_started = Instant::now();
    let mut initialised_gaussians = 0;
    let mut init_bytes = 0;
    if config.latent_start == LatentStart::WeightedAverage {
        let raster_config = rast
            .cpu_config()
            .ok_or_else(|| GrasperError::InvalidConfig {
                name: "latent_start",
                problem: format!(
                    "the weighted-average start needs the CPU rasterizer's contributions, not {}",
                    rast.name()
                ),
            })?;
        let start = WeightedStart {
            views,
            variant,
            lists: &lists,
            region_embeddings: &region_embeddings,
            cameras: &cameras,
            render_downsample: rd,
            stride: config.init_pixel_stride,
            refine_passes: config.init_refine_passes,
        };
        let (set, dec, bytes) =
            start.apply(&mut field, raster_config, config.hidden_dim, &mut rng)?;
        initialised_gaussians = set;
        init_bytes = bytes;
        if let (Some(d), Some(new)) = (&mut decoder, dec) {
            *d = new;
        }
    }
    // The decoder's moments start at zero for whichever decoder the start left.
    let mut dec_adam = decoder.as_ref().map(DecoderAdam::new);
    let mut adam = Adam::new(adam_config, &field);
    let init_seconds = init_started.elapsed().as_secs_f64();
    let latent_lr = LrSchedule::exponential(config.latent_lr[0], config.latent_lr[1], iters);
    let mut peak = 0usize;
    let mut batch_peak = 0usize;
    let rule = if variant == FeatureVariant::Lerf {
        // The same stopping rule; the maximum matched to the EFD variants' in samples seen.
        let efd_samples = (config.distill_pixels + 2 * config.contrastive_pairs) as u64;
        let max = (u64::from(config.convergence.max_iterations) * efd_samples)
            .div_ceil(config.lerf_samples_per_step as u64);
        splat::Convergence {
            max_iterations: u32::try_from(max)
                .unwrap_or(u32::MAX)
                .max(config.convergence.window),
            ..config.convergence
        }
    } else {
        config.convergence
    };
    let mut monitor = rule.monitor_for(config.iterations).labelled(stage.clone());
    // LERF: each scan view's depth rendered once from the frozen geometry (LERF reads its
    // NeRF's depth), to turn a patch side in pixels into the metric scale the decoder sees.
    let lerf_depth: Vec<Vec<f32>> = if variant == FeatureVariant::Lerf {
        cameras
            .iter()
            .map(|cam| {
                let (out, _) = rast.forward(&field, cam, ChannelSet::NONE.with(Channel::Depth))?;
                Ok(out
                    .depth
                    .iter()
                    .zip(&out.alpha)
                    .map(|(d, a)| {
                        if *a >= LERF_MIN_DEPTH_ALPHA {
                            d / a
                        } else {
                            f32::NAN
                        }
                    })
                    .collect())
            })
            .collect::<Result<_>>()?
    } else {
        Vec::new()
    };
    let lerf_depth_bytes: usize = lerf_depth.iter().map(|d| 4 * d.len()).sum();
    let (lerf_lo_px, lerf_hi_px) = (
        sizes_px.first().copied().unwrap_or(1) as f32,
        sizes_px.last().copied().unwrap_or(1) as f32,
    );
    let mut lerf_scale_range = (f32::INFINITY, f32::NEG_INFINITY);
    let mut samples_seen = 0u64;
    let mut step_losses: Vec<(f32, f32)> = Vec::new();
    // The full-rasterizer path on a backend that keeps fields on its device (wgpu): the
    // latents and their Adam state stay there, each iteration sends the sampled pixels and
    // d loss / d latent and gets the rendered latents back; the field comes back at the end.
    // (The row-sparse optimiser is refused off the contributions path, in `validate`.)
    let mut resident = if contrib_path {
        None
    } else {
        rast.resident_training(&field, &adam.config)?
    };
    for step in 0..monitor.max_iterations() {
        let vi = (step as usize * 7) % views.len();
        let view = &views[vi];
        let cam = &cameras[vi];
        let mut samples = if variant.per_pixel() {
            let mut s = Samples {
                pixels: Vec::with_capacity(distill_k),
                distill: Vec::new(),
                lerf: Vec::with_capacity(distill_k),
                pairs: Vec::new(),
                negatives: Vec::new(),
            };
            for i in 0..distill_k {
                s.pixels.push([
                    rng.random_range(0..view.frame.width()),
                    rng.random_range(0..view.frame.height()),
                ]);
                if variant == FeatureVariant::Lerf {
                    s.lerf.push((i, rng.random_range(lerf_lo_px..=lerf_hi_px)));
                } else {
                    s.distill.push((i, 0));
                }
            }
            s
        } else {
            sample_efd(
                &lists[vi],
                view.frame.width(),
                distill_k,
                pairs_n,
                config.pair_sampling,
                negative_pairs,
                &mut rng,
            )
        };
        if samples.pixels.is_empty() {
            continue;
        }
        let low: Vec<[u32; 2]> = samples
            .pixels
            .iter()
            .map(|[u, v]| [(u / rd).min(cam.width - 1), (v / rd).min(cam.height - 1)])
            .collect();
        let (out, state) = if contrib_path {
            let view = match &mut frozen[vi] {
                Some(view) => &*view,
                slot @ None => {
                    // The frozen-geometry latent path is CPU code (`splat::contrib`).
                    let raster_config =
                        rast.cpu_config()
                            .ok_or_else(|| GrasperError::InvalidConfig {
                                name: "latent_backward",
                                problem: format!(
                                    "the contributions path needs the CPU rasterizer, not {}",
                                    rast.name()
                                ),
                            })?;
                    let view = FrozenView::new(&field, cam, raster_config)?;
                    frozen_bytes += view.memory_bytes();
                    &*slot.insert(view)
                }
            };
            let c = view.contributions(&low)?;
            let out = RenderOutput {
                pixel_count: c.pixel_count(),
                latent_dim: dim,
                latent: c.render_latent(&field)?,
                alpha: c.alpha().to_vec(),
                ..RenderOutput::default()
            };
            (out, LatentState::Contributions(c))
        } else {
            let (out, state) = match &resident {
                Some(r) => r.forward_sparse(cam, channels, &low)?,
                None => rast.forward_sparse(&field, cam, channels, &low)?,
            };
            (out, LatentState::Full(Box::new(state)))
        };
        let s_count = out.pixel_count;
        let mut grad = RenderOutput::zeros(s_count, channels, dim);
        let lat = |i: usize| &out.latent[i * dim..(i + 1) * dim];
        // Distillation.
        let mut distill_loss = 0.0f32;
        samples_seen += samples.pixels.len() as u64;
        // LERF: each sample's metric scale, the patch side at the pixel's rendered depth.
        let mut lerf_scale_m = Vec::new();
        let targets: Vec<(usize, Vec<f32>)> = match variant {
            FeatureVariant::Lerf => {
                let patches = view.patches.expect("checked above");
                let fy = view.frame.camera.intrinsics.fy;
                let (w, h) = (view.frame.width(), view.frame.height());
                lerf_scale_m.reserve(samples.lerf.len());
                samples
                    .lerf
                    .iter()
                    .map(|&(i, size_px)| {
                        let [u, v] = samples.pixels[i];
                        let [lu, lv] = low[i];
                        let rendered = lerf_depth[vi][(lv * cam.width + lu) as usize];
                        let depth_m = if rendered.is_finite() && rendered > 0.0 {
                            rendered
                        } else {
                            let measured =
                                view.frame.depth_m[(v.min(h - 1) * w + u.min(w - 1)) as usize];
                            if measured > 0.0 {
                                measured
                            } else {
                                LERF_FALLBACK_DEPTH_M
                            }
                        };
                        let scale_m = size_px * depth_m / fy;
                        lerf_scale_range.0 = lerf_scale_range.0.min(scale_m);
                        lerf_scale_range.1 = lerf_scale_range.1.max(scale_m);
                        lerf_scale_m.push(scale_m);
                        lerf_patch_target(patches, u, v, size_px).map(|e| (i, e))
                    })
                    .collect::<Result<_>>()?
            }
            FeatureVariant::OursNoEfd => samples
                .distill
                .iter()
                .map(|&(i, _)| {
                    let [u, v] = samples.pixels[i];
                    dense_target(view, u, v).map(|e| (i, e))
                })
                .collect::<Result<_>>()?,
            _ => samples
                .distill
                .iter()
                .map(|&(i, m)| (i, region_embeddings[vi][m].clone()))
                .collect(),
        };
        let count = targets.len().max(1) as f32;
        match (&mut decoder, &mut dec_adam) {
            (Some(dec), Some(dadam)) => {
                let in_dim = dec.in_dim;
                let mut x = Vec::with_capacity(targets.len() * in_dim);
                for (t, (i, _)) in targets.iter().enumerate() {
                    x.extend_from_slice(lat(*i));
                    if variant == FeatureVariant::Lerf {
                        x.push(lerf_scale_m[t]);
                    }
                }
                let (h, f) = dec.forward(&x);
                let mut gf = vec![0.0f32; f.len()];
                for (t, (_, target)) in targets.iter().enumerate() {
                    let o = perception::EMBED_DIM;
                    distill_loss +=
                        cosine_loss(&f[t * o..(t + 1) * o], target, &mut gf[t * o..(t + 1) * o]);
                }
                let wgt = config.distill_weight / count;
                for g in &mut gf {
                    *g *= wgt;
                }
                let (dg, gx) = dec.backward(&x, &h, &gf);
                for (t, (i, _)) in targets.iter().enumerate() {
                    let g = &mut grad.latent[i * dim..(i + 1) * dim];
                    for (a, b) in g.iter_mut().zip(&gx[t * in_dim..t * in_dim + dim]) {
                        *a += b;
                    }
                }
                dadam.step(dec, &dg, dec_lr.at(step));
                batch_peak = batch_peak.max(4 * (x.len() + h.len() + 2 * f.len()));
            }
            _ => {
                let mut g = vec![0.0f32; dim];
                for (i, target) in &targets {
                    distill_loss += cosine_loss(lat(*i), target, &mut g);
                    for (a, b) in grad.latent[i * dim..(i + 1) * dim].iter_mut().zip(&g) {
                        *a += b * config.distill_weight / count;
                    }
                }
            }
        }
        distill_loss /= count;
        // Contrastive pairs.
        let mut contrast_loss = 0.0f32;
        if !samples.pairs.is_empty() {
            let mut per_mask_count = vec![0usize; region_embeddings[vi].len()];
            for &(_, _, m) in &samples.pairs {
                per_mask_count[m] += 1;
            }
            let masks_used = per_mask_count.iter().filter(|c| **c > 0).count().max(1);
            let mut ga = vec![0.0f32; dim];
            let mut gb = vec![0.0f32; dim];
            for &(a, b, m) in &samples.pairs {
                let w = match config.pair_sampling {
                    PairSampling::AreaProportional => 1.0 / samples.pairs.len() as f32,
                    PairSampling::FixedPerMask => {
                        1.0 / (per_mask_count[m] as f32 * masks_used as f32)
                    }
                };
                let l = cosine_loss(lat(a), lat(b), &mut ga);
                cosine_loss(lat(b), lat(a), &mut gb);
                contrast_loss += w * l;
                let cw = config.contrastive_weight * w;
                for (x, y) in grad.latent[a * dim..(a + 1) * dim].iter_mut().zip(&ga) {
                    *x += cw * y;
                }
                for (x, y) in grad.latent[b * dim..(b + 1) * dim].iter_mut().zip(&gb) {
                    *x += cw * y;
                }
            }
        }
        // Push-apart.
        if let NegativeTerm::PushApart { weight, .. } = config.negative
            && !samples.negatives.is_empty()
        {
            let w = weight / samples.negatives.len() as f32;
            let mut ga = vec![0.0f32; dim];
            let mut gb = vec![0.0f32; dim];
            for &(a, b) in &samples.negatives {
                let l = cosine_loss(lat(a), lat(b), &mut ga);
                // cos = 1 - l; the hinge max(0, cos) is active while cos > 0; d cos = -d l.
                if 1.0 - l > 0.0 {
                    cosine_loss(lat(b), lat(a), &mut gb);
                    for (x, y) in grad.latent[a * dim..(a + 1) * dim].iter_mut().zip(&ga) {
                        *x -= w * y;
                    }
                    for (x, y) in grad.latent[b * dim..(b + 1) * dim].iter_mut().zip(&gb) {
                        *x -= w * y;
                    }
                }
            }
        }
        let total =
            config.distill_weight * distill_loss + config.contrastive_weight * contrast_loss;
        if !total.is_finite() {
            return Err(GrasperError::NonFinite {
                stage,
                step,
                detail: format!("loss {total}"),
            });
        }
        step_losses.push((distill_loss, contrast_loss));
        let path_bytes = match state {
            LatentState::Full(state) => {
                match &mut resident {
                    Some(r) => {
                        r.backward(&state, &grad)?;
                        r.step(step)?;
                    }
                    None => {
                        let g = rast.backward_sparse(&field, &state, &grad)?;
                        adam.step(&mut field, &g, step)?;
                    }
                }
                field_bytes(&field) // the full gradient returned by the backward pass
                    + 3 * 4 * field.latents.len() // Adam m, v and accumulator
            }
            LatentState::Contributions(c) => {
                let rows = c.latent_grad(&grad.latent, dim)?;
                match &mut lazy_adam {
                    Some(lazy) => lazy.step(&mut field.latents, &rows, latent_lr.at(step))?,
                    None => {
                        rows.add_into(&mut latent_grad.latents)?;
                        adam.step(&mut field, &latent_grad, step)?;
                        rows.clear_in(&mut latent_grad.latents)?;
                    }
                }
                let optimiser = match &lazy_adam {
                    Some(lazy) => lazy.memory_bytes(),
                    None => 3 * 4 * field.latents.len(),
                };
                4 * latent_grad.latents.len()
                    + optimiser
                    + frozen_bytes
                    + c.memory_bytes()
                    + 4 * (rows.rows.len() + rows.values.len())
                    + 8 * c.entry_count() // the transposed entries inside latent_grad
            }
        };
        let bytes = field_bytes(&field)
            + path_bytes
            + list_bytes
            + grid_bytes
            + lerf_depth_bytes
            + 4 * 2 * (out.latent.len() + out.alpha.len())
            + 8 * samples.pixels.len();
        peak = peak.max(bytes + batch_peak);
        samples.pixels.clear();
        {
            // A device-resident field's latents are checked when they come back (a NaN
            // there reaches the rendered latents, and so the loss, first).
            let bad_latent = field.latents.iter().position(|v| !v.is_finite());
            let bad_decoder = decoder.as_ref().is_some_and(|d| {
                d.w1.iter()
                    .chain(&d.w2)
                    .chain(&d.b1)
                    .chain(&d.b2)
                    .any(|v| !v.is_finite())
            });
            if let Some(i) = bad_latent {
                return Err(GrasperError::NonFinite {
                    stage,
                    step,
                    detail: format!("latent of Gaussian {}", i / dim),
                });
            }
            if bad_decoder {
                return Err(GrasperError::NonFinite {
                    stage,
                    step,
                    detail: "decoder weight".into(),
                });
            }
        }
        if crate::geometry::stop_after(&mut monitor, total, &stage)? {
            break;
        }
    }
    let residency = match resident {
        Some(r) => {
            field = r.field()?;
            Residency::Device
        }
        None => Residency::Host,
    };
    let tail = (step_losses.len() / 10).max(1);
    let tail_losses = &step_losses[step_losses.len().saturating_sub(tail)..];
    let (tail_distill, tail_contrast) =
        tail_losses.iter().fold((0.0f64, 0.0f64), |(a, b), (d, c)| {
            (a + f64::from(*d), b + f64::from(*c))
        });
    let tail = tail_losses.len().max(1) as f64;
    let dec_total = decoder.as_ref().map_or(0, |d| 4 * 4 * d.parameter_count()); // weights, gradient, Adam m and v
    let scales = if variant == FeatureVariant::Lerf {
        let (lo, hi) = if lerf_scale_range.0 <= lerf_scale_range.1 {
            lerf_scale_range
        } else {
            (0.0, 0.0)
        };
        let n = config.lerf_query_scales;
        let lo = lo.max(1e-6);
        let hi = hi.max(lo);
        (0..n)
            .map(|j| {
                if n == 1 {
                    (lo * hi).sqrt()
                } else {
                    lo * (hi / lo).powf(j as f32 / (n - 1) as f32)
                }
            })
            .collect()
    } else {
        Vec::new()
    };
    let stats = FeatureStats {
        seconds: started.elapsed().as_secs_f64(),
        iterations: monitor.iterations(),
        fit: monitor.record(),
        initialised_gaussians,
        init_seconds,
        final_distill_loss: (tail_distill / tail) as f32,
        final_contrastive_loss: (tail_contrast / tail) as f32,
        samples_seen,
        peak_memory_bytes: (peak + dec_total).max(init_bytes),
        residency,
    };
    Ok((
        FeatureField {
            variant,
            field,
            decoder,
            scales,
        },
        stats,
    ))
}

#[cfg(test)]
mod tests {
    use perception::{Models2dConfig, SceneContext, SimModels2d, Vocabulary};
    use scenes::camera::ViewRole;
    use scenes::catalogue::Catalogue;
    use scenes::presets::Preset;
    use scenes::sensor::SensorConfig;

    use super::*;
    use crate::eval::{patch_features, perceive};
    use crate::geometry::{GeometryConfig, train_geometry};

    /// The smoke scene at 80 x 60 with the ideal sensor and the default 2D models: scan frames,
    /// their 2D outputs and patch features.
    fn supervision_inputs() -> (Vec<Frame>, Vec<ViewOutput2d>, Vec<PatchFeatures>) {
        let catalogue = Catalogue::standard();
        let (scene, frames) = crate::fixtures::capture_preset_scene(
            Preset::Smoke,
            0,
            5,
            (80, 60),
            SensorConfig::ideal(),
            &catalogue,
        )
        .unwrap();
        let scans: Vec<Frame> = frames
            .into_iter()
            .filter(|f| f.camera.role == ViewRole::Scan)
            .take(4)
            .collect();
        let models = SimModels2d::new(
            Vocabulary::from_catalogue(&catalogue),
            &Models2dConfig::default(),
            5,
        )
        .unwrap();
        let ctx = SceneContext::from_scene(0, &scene, models.text.vocabulary()).unwrap();
        let refs: Vec<&Frame> = scans.iter().collect();
        let outs = perceive(&refs, &ctx, &models).unwrap();
        let patches = patch_features(&refs, &ctx, &models).unwrap();
        (scans, outs, patches)
    }

    /// A 2-iteration, 2000-Gaussian geometry of `scans`.
    fn tiny_geometry(scans: &[&Frame]) -> crate::geometry::Geometry {
        train_geometry(
            scans,
            &GeometryConfig {
                iterations: Some(2),
                train_downsample: 1,
                target_gaussians: 2000,
                ..GeometryConfig::default()
            },
            &Backend::CPU,
        )
        .unwrap()
    }

    #[test]
    fn lerf_targets_blend_the_two_adjacent_pyramid_levels() {
        let (_, _, patches) = supervision_inputs();
        let p = &patches[0];
        let sizes = p.sizes_px().to_vec();
        assert!(sizes.len() >= 2 && sizes[0] < sizes[1], "{sizes:?}");
        let (u, v) = (40, 30);
        let at = |s: u32| p.embedding_px(u, v, s).unwrap();
        // On a level: that level's embedding; below the smallest and above the largest: clamped.
        assert_eq!(
            lerf_patch_target(p, u, v, sizes[1] as f32).unwrap(),
            at(sizes[1])
        );
        assert_eq!(lerf_patch_target(p, u, v, 0.5).unwrap(), at(sizes[0]));
        let last = *sizes.last().unwrap();
        assert_eq!(
            lerf_patch_target(p, u, v, last as f32 + 7.0).unwrap(),
            at(last)
        );
        // A quarter of the way from level 0 to level 1: 3/4 of one plus 1/4 of the other.
        let size = sizes[0] as f32 + 0.25 * (sizes[1] - sizes[0]) as f32;
        let (a, b) = (at(sizes[0]), at(sizes[1]));
        for (x, (ea, eb)) in lerf_patch_target(p, u, v, size)
            .unwrap()
            .iter()
            .zip(a.iter().zip(&b))
        {
            assert!((x - (0.75 * ea + 0.25 * eb)).abs() < 1e-6);
        }
    }

    #[test]
    fn lerf_trains_on_metric_scales_and_matches_the_sample_budget() {
        let (scans, outs, patches) = supervision_inputs();
        let refs: Vec<&Frame> = scans.iter().collect();
        let geo = tiny_geometry(&refs);
        let sup = ViewSupervision::of_views(&refs, &outs, &patches, &[]);
        let config = FeatureConfig {
            iterations: Some(3),
            lerf_samples_per_step: 300,
            lerf_query_scales: 5,
            ..FeatureConfig::default()
        };
        let (ff, stats) = train_features(
            &geo.field,
            &sup,
            FeatureVariant::Lerf,
            &config,
            &Backend::CPU,
        )
        .unwrap();
        assert_eq!(stats.samples_seen, 3 * 300);
        // Five query scales, increasing geometrically, in metres: a patch of 5 % to 50 % of the
        // 60 px side (3 to 30 px) seen from 0.3 m to the floor's 3 m with f_y = 57 px.
        assert_eq!(ff.scales.len(), 5);
        assert!(ff.scales.windows(2).all(|w| w[0] < w[1]), "{:?}", ff.scales);
        assert!(
            ff.scales[0] > 0.001 && ff.scales[4] < 5.0,
            "{:?}",
            ff.scales
        );
        let ratio = ff.scales[1] / ff.scales[0];
        for w in ff.scales.windows(2) {
            assert!(
                (w[1] / w[0] - ratio).abs() < 1e-3 * ratio,
                "geometric: {:?}",
                ff.scales
            );
        }
        // The iteration maximum is the EFD maximum scaled to the same samples.
        let budget = FeatureConfig {
            iterations: None,
            convergence: splat::Convergence::new(2, 1e-9, 6),
            distill_pixels: 100,
            contrastive_pairs: 100,
            lerf_samples_per_step: 600,
            ..config.clone()
        };
        let (_, stats) = train_features(
            &geo.field,
            &sup,
            FeatureVariant::Lerf,
            &budget,
            &Backend::CPU,
        )
        .unwrap();
        // 6 x 300 EFD samples = 3 LERF steps of 600, but never under the window's 2.
        assert!(stats.iterations <= 3, "{}", stats.iterations);
        for (key, bad) in [
            (
                "lerf_samples_per_step",
                FeatureConfig {
                    lerf_samples_per_step: 0,
                    ..FeatureConfig::default()
                },
            ),
            (
                "lerf_query_scales",
                FeatureConfig {
                    lerf_query_scales: 0,
                    ..FeatureConfig::default()
                },
            ),
        ] {
            let e = bad.validate().unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
    }

    #[test]
    fn no_efd_distils_dense_features_at_512_d_without_masks() {
        let (scans, outs, patches) = supervision_inputs();
        let refs: Vec<&Frame> = scans.iter().collect();
        let geo = tiny_geometry(&refs);
        let config = FeatureConfig {
            iterations: Some(3),
            ..FeatureConfig::default()
        };
        let no_dense = ViewSupervision::of_views(&refs, &outs, &patches, &[]);
        let err = train_features(
            &geo.field,
            &no_dense,
            FeatureVariant::OursNoEfd,
            &config,
            &Backend::CPU,
        )
        .map(|_| ())
        .unwrap_err()
        .to_string();
        assert!(err.contains("dense CLIP") && err.contains("view"), "{err}");
        let models = SimModels2d::new(
            Vocabulary::from_catalogue(&Catalogue::standard()),
            &Models2dConfig::default(),
            5,
        )
        .unwrap();
        let catalogue = Catalogue::standard();
        let (scene, _) = crate::fixtures::capture_preset_scene(
            Preset::Smoke,
            0,
            5,
            (80, 60),
            SensorConfig::ideal(),
            &catalogue,
        )
        .unwrap();
        let ctx = SceneContext::from_scene(0, &scene, models.text.vocabulary()).unwrap();
        let dense = crate::eval::dense_clip_features(&refs, &ctx, &models).unwrap();
        assert_eq!(dense[0].downsample_factor, 16);
        let sup = ViewSupervision::of_views(&refs, &outs, &patches, &dense);
        let (ff, stats) = train_features(
            &geo.field,
            &sup,
            FeatureVariant::OursNoEfd,
            &config,
            &Backend::CPU,
        )
        .unwrap();
        assert_eq!(ff.field.latent_dim, perception::EMBED_DIM);
        assert!(ff.decoder.is_none());
        assert_eq!(stats.final_contrastive_loss, 0.0, "no pairs without masks");
        assert_eq!(stats.samples_seen, 3 * (1000 + 2 * 800) as u64);
        // Its targets are not the SAM-mask features: the 512-d ablation ends elsewhere.
        let (_, mask_stats) = train_features(
            &geo.field,
            &sup,
            FeatureVariant::OursNoDistillModule,
            &config,
            &Backend::CPU,
        )
        .unwrap();
        assert_ne!(stats.final_distill_loss, mask_stats.final_distill_loss);
    }

    #[test]
    fn patch_grid_cells_tile_the_image_and_embed_their_own_square() {
        let (scans, _, patches) = supervision_inputs();
        let (w, h) = (scans[0].width(), scans[0].height());
        let p = &patches[0];
        let grid = PatchGrid::new(p, w, h, 3).unwrap();
        // 0.158 x 60 px = 9 px cells: 8 x 6 of them; the 8 px right strip joins the last column,
        // the 6 px bottom strip the last row.
        assert_eq!(grid.side_px, p.sizes_px()[3]);
        let s = grid.side_px;
        assert_eq!(grid.cells, [w / s, h / s]);
        let mut owner = vec![usize::MAX; (w * h) as usize];
        for (c, list) in grid.pixels.iter().enumerate() {
            for &px in list {
                assert_eq!(owner[px as usize], usize::MAX, "pixel {px} in two cells");
                owner[px as usize] = c;
            }
        }
        assert!(
            owner.iter().all(|o| *o != usize::MAX),
            "every pixel in a cell"
        );
        // Naive reference: pixel (u, v) belongs to cell (min(u / s, nx - 1), min(v / s, ny - 1)).
        let [nx, ny] = grid.cells;
        for v in 0..h {
            for u in 0..w {
                let c = ((v / s).min(ny - 1) * nx + (u / s).min(nx - 1)) as usize;
                assert_eq!(owner[(v * w + u) as usize], c, "pixel ({u}, {v})");
            }
        }
        // A cell's target is the patch encoder's embedding of exactly its s x s square.
        for (cy, cx) in [(0, 0), (ny - 1, nx - 1), (1, 2)] {
            let c = (cy * nx + cx) as usize;
            let counts = p.counts(cx * s + s / 2, cy * s + s / 2, s).unwrap();
            assert_eq!(
                counts.iter().sum::<u32>(),
                s * s,
                "cell {c} is a full square"
            );
            let e = p.embedding_px(cx * s + s / 2, cy * s + s / 2, s).unwrap();
            assert_eq!(grid.embeddings[c], e, "cell {c}");
        }
        let err = PatchGrid::new(p, w, h, 99).unwrap_err().to_string();
        assert!(
            err.contains("fixed_patch_scale") && err.contains("99"),
            "{err}"
        );
    }

    #[test]
    fn fixed_patch_supervision_needs_patches_and_trains_on_other_targets() {
        let (scans, outs, patches) = supervision_inputs();
        let refs: Vec<&Frame> = scans.iter().collect();
        let geo = tiny_geometry(&refs);
        let fixed = FeatureConfig {
            iterations: Some(3),
            supervision: Supervision::FixedPatches,
            ..FeatureConfig::default()
        };
        let no_patches = ViewSupervision::of_views(&refs, &outs, &[], &[]);
        let err = train_features(
            &geo.field,
            &no_patches,
            FeatureVariant::Ours,
            &fixed,
            &Backend::CPU,
        )
        .map(|_| ())
        .unwrap_err()
        .to_string();
        assert!(err.contains("fixed-patch") && err.contains("view"), "{err}");
        let sup = ViewSupervision::of_views(&refs, &outs, &patches, &[]);
        let (_, fixed_stats) = train_features(
            &geo.field,
            &sup,
            FeatureVariant::Ours,
            &fixed,
            &Backend::CPU,
        )
        .unwrap();
        let sam = FeatureConfig {
            supervision: Supervision::SamMasks,
            ..fixed.clone()
        };
        let (_, sam_stats) =
            train_features(&geo.field, &sup, FeatureVariant::Ours, &sam, &Backend::CPU).unwrap();
        assert_ne!(fixed_stats.final_distill_loss, sam_stats.final_distill_loss);
        assert!(
            fixed_stats.final_contrastive_loss > 0.0,
            "pairs inside the cells"
        );
        // The 512-d variant accepts the fixed-patch supervision too.
        let (ff, _) = train_features(
            &geo.field,
            &sup,
            FeatureVariant::OursNoDistillModule,
            &fixed,
            &Backend::CPU,
        )
        .unwrap();
        assert_eq!(ff.field.latent_dim, perception::EMBED_DIM);
    }

    #[test]
    fn contribution_path_trains_like_the_full_rasterizer() {
        let (scans, outs, patches) = supervision_inputs();
        let refs: Vec<&Frame> = scans.iter().collect();
        let geo = tiny_geometry(&refs);
        let sup = ViewSupervision::of_views(&refs, &outs, &patches, &[]);
        for variant in [FeatureVariant::Ours, FeatureVariant::OursNoDistillModule] {
            let full = FeatureConfig {
                iterations: Some(12),
                ..FeatureConfig::default()
            };
            let fast = FeatureConfig {
                latent_backward: LatentBackward::Contributions,
                ..full.clone()
            };
            let (a, sa) = train_features(&geo.field, &sup, variant, &full, &Backend::CPU).unwrap();
            let (b, sb) = train_features(&geo.field, &sup, variant, &fast, &Backend::CPU).unwrap();
            // Same losses and latents up to the float rounding of the gradient sums, which
            // Adam's normalisation can amplify for near-zero components: compare means.
            let rel = |x: f32, y: f32| (x - y).abs() / x.abs().max(1e-6);
            assert!(
                rel(sa.final_distill_loss, sb.final_distill_loss) < 1e-3,
                "{variant:?}: distill {} vs {}",
                sa.final_distill_loss,
                sb.final_distill_loss
            );
            assert!(
                rel(sa.final_contrastive_loss, sb.final_contrastive_loss) < 1e-3,
                "{variant:?}: contrastive {} vs {}",
                sa.final_contrastive_loss,
                sb.final_contrastive_loss
            );
            let n = a.field.latents.len() as f64;
            let mean_abs = a
                .field
                .latents
                .iter()
                .map(|v| f64::from(v.abs()))
                .sum::<f64>()
                / n;
            let mean_diff = a
                .field
                .latents
                .iter()
                .zip(&b.field.latents)
                .map(|(x, y)| f64::from((x - y).abs()))
                .sum::<f64>()
                / n;
            assert!(
                mean_diff < 1e-5 * mean_abs,
                "{variant:?}: mean latent difference {mean_diff:.3e} vs mean |latent| {mean_abs:.3e}"
            );
            println!(
                "{variant:?}: distill {} / {}, contrastive {} / {}, mean latent diff {mean_diff:.2e} of {mean_abs:.2e}",
                sa.final_distill_loss,
                sb.final_distill_loss,
                sa.final_contrastive_loss,
                sb.final_contrastive_loss
            );
            // Row-sparse Adam: a different optimiser that still trains.
            let lazy = FeatureConfig {
                latent_optimizer: LatentOptimizer::RowSparseAdam,
                ..fast.clone()
            };
            let (c, sc) = train_features(&geo.field, &sup, variant, &lazy, &Backend::CPU).unwrap();
            assert!(sc.final_distill_loss.is_finite());
            assert_ne!(
                c.field.latents, b.field.latents,
                "{variant:?}: lazy Adam differs"
            );
        }
    }

    #[test]
    fn row_sparse_adam_needs_the_contribution_path() {
        assert_eq!(
            FeatureConfig::default().latent_backward,
            LatentBackward::FullRasterizer
        );
        let bad = FeatureConfig {
            latent_optimizer: LatentOptimizer::RowSparseAdam,
            ..FeatureConfig::default()
        };
        let err = bad.validate().unwrap_err().to_string();
        assert!(err.contains("latent_optimizer"), "{err}");
    }
}
