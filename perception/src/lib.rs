//! Simulated 2D foundation models for ggbench: a SAM-like segmenter, a CLIP-like text tower
//! and mask/patch image towers, and an LSeg-like dense encoder, all driven by the renderer's
//! ground truth with explicit, seeded error models.
//!
//! The pipeline sees only the traits in [`models`] ([`Segmenter`], [`ImageEncoder`],
//! [`TextEncoder`], [`DenseEncoder`]); a real backend could implement them later.
//! [`pipeline::feature_map`] is the paper's 2D pass: SAM proposals, mask NMS (IoU 0.7),
//! a per-view segmentation map, and CLIP on each mask-aligned region painted into the feature
//! map F. Randomness comes only from `scenes::rng::rng_for(seed, component, [scene, view,
//! ...])`: the same seed gives the same masks and embeddings bit for bit, whatever the
//! thread count.
//!
//! # What is simulated (error models in plain words)
//!
//! **Text encoder** ([`HashTextEncoder`], 512-d, unit norm). Each word of the catalogue's
//! vocabulary (names, synonyms, categories, colours, materials) has a fixed pseudo-random
//! direction drawn from a hash of the word. A type's embedding mixes a direction shared by all
//! texts, its category's, its own and its attributes'; so two fruits are more alike (cosine
//! ~0.45) than a fruit and a stapler (~0.2), and a synonym is almost its type (~0.94).
//! Phrases ("the red apple") add their words' directions; articles and punctuation are
//! dropped; an unknown word gets its own direction, so a query for something absent matches
//! nothing well; "object", "things", "stuff", "texture" sit near the average of everything.
//! Empty or whitespace-only text is an error; any other text (10k characters, non-ASCII)
//! gives an embedding.
//!
//! **CLIP on a mask** ([`SimClip`]). What CLIP "sees" of an object in a view is its type's text
//! embedding plus a fixed offset for CLIP's modality gap (norm 0.5) and one for this object's
//! particular appearance (norm 0.3, the same in every view). The embedding of a mask is the
//! mixture of what it covers, weighted by pixel share, the table included: a mask spilling over
//! a neighbour gives a mixed feature. Independently in each view, three errors hit each object,
//! the first and the last growing with its hidden fraction `h`: (1) confusion: with probability
//! 5% + 60% h + 40% x grazing excess (capped at 80%) its embedding moves 60-100% of the way to
//! a look-alike's (confusion table: mug/cup/bowl/glass, orange/peach/apple/lemon/pear,
//! knife/fork/spoon, pot/turkey/pan, stapler/tape, ...; other types of the same category at a
//! quarter of the weight); (2) semantic noise: a random mix of all type directions (minus their
//! mean) of norm 1.6, so that it resembles other labels a little; (3) isotropic noise of norm
//! 0.2 + 0.6 h. The anchor: a fully visible object is labelled right among 10 random names
//! about 80% of the time (about 64% when half hidden). CLIP embeds a mask-aligned crop here
//! (background zeroed, a tight box around an object often 30-80 px across), not a photograph:
//! CLIP ViT-B/16 gets 91.6% on whole CIFAR-10 images among 10 classes (Radford et al. 2021),
//! but masked crops are outside what it was trained on (OVSeg, Liang et al. CVPR 2023: CLIP on
//! ground-truth masked crops reaches 20.1% mIoU on ADE20K-150, against 66.5% for proposals
//! given oracle labels). No published top-1 figure for masked tabletop crops among about ten
//! names is known to us, so the 80% is our assumption: the whole-image error about 2.4 times
//! larger. The hidden fraction is 1 - visible pixels / projected area of the ellipsoid
//! inscribed in the object's bounding box, further reduced for views from above (a top-down
//! view keeps about half the shape cues of an eye-level photo: visibility x (1 - 0.5 t), t from
//! 0 at 30 degrees elevation to 1 looking straight down). The grazing excess is how much more
//! oblique the visible surface is than a sphere's. Because views draw independently, the same
//! object can get different labels in different views. On the test scenes (8 catalogue objects,
//! 16 scan views) this gives a per-view top-1 accuracy of about 73% among the scene's names,
//! and about 45% of same-object view pairs disagree; on the benchmark's generated scenes, about
//! the same.
//!
//! **SAM** ([`SimSam`]). From the ground-truth instance map, per view: each object as a whole
//! mask with its boundary moved in or out by a rounded N(0, 1 px) radius (at most 3 px) and a
//! quarter of its boundary pixels flipped; two near-duplicates (which NMS removes); for
//! elongated objects (length/width >= 2.5), half of the time, two parts split across the
//! long axis; for touching neighbours, 30% of the time, a merged mask; three table
//! fragments. Objects under 50 px are never found; small ones (< 400 px) are missed 30% of
//! the time and heavily hidden ones (visible < 25%) 40%. Each proposal's predicted IoU is its
//! kind's base score (0.95 whole, 0.9 part or merge, 0.8 table) times its boundary quality,
//! plus N(0, 0.03) noise. Proposals under 0.7 are dropped, NMS at IoU 0.7 keeps the best,
//! and the map is painted from the largest mask to the smallest, so finer masks win.
//!
//! **LSeg** ([`SimLseg`]). The same kind of per-object visual embedding from a separate,
//! worse-aligned model (confusion 15% + 80% h + 50% x grazing, semantic noise 2.0 + 1.0 h,
//! about 62% right among 10 names when fully visible; isotropic noise 0.3 + 0.8 h), mixed
//! over 4 x 4 px cells and bilinearly upsampled, so labels bleed about a cell across every
//! boundary. Stored as the view's few slot embeddings plus per-cell coefficients (under 1 MB
//! per view instead of 630 MB for 640 x 480 x 512 floats); pixels are upsampled on demand.
//!
//! **LERF patches** ([`SimPatchEncoder`]). CLIP (the same per-view embeddings as the mask
//! encoder) on the square patch around a pixel, for 7 sizes from 5% to 50% of the image's
//! shorter side; a patch mixes everything it covers, the table included.
//!
//! Statistics of a configuration (top-1 accuracy among a scene's names, cross-view label
//! disagreement, boundary IoU of the SAM-based and the LSeg label maps) are in [`stats`];
//! [`visual::VisualModel::synthetic_top1`] reports the clean-crop accuracy the defaults are
//! anchored to.
//!
//! # Use
//!
//! Build [`SimModels2d`] once per run from a [`Vocabulary`] (`Vocabulary::from_catalogue`),
//! a [`Models2dConfig`] (defaults, or `Models2dConfig::ideal()`) and the run seed. Per scene,
//! [`SceneContext::from_scene`]; per captured frame, [`ViewInput::new`]; then
//! [`run_views`] gives each view's feature map F ([`FeatureMap`]: segmentation map + one
//! embedding per mask) and LSeg-like [`DenseFeatures`]; `models.patch.prepare(&view)` gives
//! LERF-style multi-scale patch embeddings; `models.text.encode_text(query)` the query
//! embedding and [`stats::lerf_relevance`] the paper's relevance score (eq. 5).

pub mod clip;
pub mod config;
pub mod dense;
pub mod embed;
pub mod error;
pub mod mask;
pub mod models;
pub mod patch;
pub mod pipeline;
pub mod sam;
pub mod segmap;
pub mod stats;
pub mod text;
pub mod view;
pub mod visual;

pub use clip::SimClip;
pub use config::{
    ClipConfig, LsegConfig, MaskClipConfig, PatchConfig, RecognitionConfig, SamConfig,
};
pub use dense::{DenseFeatures, SimLseg, SimMaskClip};
pub use embed::{EMBED_DIM, Embedding};
pub use error::{PerceptionError, Result};
pub use mask::{Mask, mask_nms};
pub use models::{DenseEncoder, ImageEncoder, MaskProposal, ProposalKind, Region, Segmenter};
pub use patch::{PatchFeatures, SimPatchEncoder};
pub use pipeline::{Models2dConfig, SimModels2d, ViewOutput2d, feature_map, run_views};
pub use sam::SimSam;
pub use segmap::{FeatureMap, NO_MASK, SegmentationMap};
pub use text::{
    CANONICAL_PHRASES, HashTextEncoder, TABLE_TEXT, TextEncoder, TypeEntry, Vocabulary,
};
pub use view::{ObjectInfo, SceneContext, SlotStats, ViewInput};
