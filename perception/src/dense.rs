//! The LSeg-like dense encoder: per-pixel embeddings on a coarse grid, bilinearly upsampled on
//! demand, with weaker text alignment than the mask encoder.
//!
//! Memory: a full 640 x 480 x 512 f32 map is 630 MB per view. A cell's feature is the
//! normalised pixel-share mixture of the view's few slot embeddings (table + visible
//! objects), so [`DenseFeatures`] stores the slot embeddings (K x 512) and K coefficients per
//! cell: at 640 x 480 with factor 4 and K = 11 that is 19 200 x 11 floats, under 1 MB. Any
//! pixel's feature, or a whole-image similarity map with a text, is computed exactly from
//! them on demand.

use rayon::prelude::*;

use crate::config::{LsegConfig, MaskClipConfig};
use crate::embed::{EMBED_DIM, Embedding, dot, normalize_in_place};
use crate::error::{PerceptionError, Result};
use crate::models::DenseEncoder;
use crate::text::HashTextEncoder;
use crate::view::ViewInput;
use crate::visual::VisualModel;

/// Dense features of one view at reduced resolution.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseFeatures {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Cell side (px): the grid is `ceil(width / f) x ceil(height / f)`.
    pub downsample_factor: u32,
    /// Grid width (cells).
    pub grid_width: u32,
    /// Grid height (cells).
    pub grid_height: u32,
    /// Unit slot embeddings, `[K][EMBED_DIM]`.
    pub slot_embeddings: Vec<Embedding>,
    /// Per cell, row-major, `[cells * K]`: coefficients `a` with the cell's unit feature
    /// `f = sum_k a_k e_k`.
    pub coefficients: Vec<f32>,
    gram: Vec<f32>,
}

impl DenseFeatures {
    /// Builds dense features from per-cell slot pixel counts (`[cells * K]`).
    pub fn from_counts(
        width: u32,
        height: u32,
        downsample_factor: u32,
        slot_embeddings: Vec<Embedding>,
        counts: &[u32],
    ) -> Result<Self> {
        if width == 0 || height == 0 || downsample_factor == 0 || slot_embeddings.is_empty() {
            return Err(PerceptionError::InvalidConfig {
                field: "dense features",
                value: format!(
                    "{width} x {height}, factor {downsample_factor}, {} slots",
                    slot_embeddings.len()
                ),
                reason: "need a non-empty image, a factor >= 1 and at least one slot",
            });
        }
        let k = slot_embeddings.len();
        let gw = width.div_ceil(downsample_factor);
        let gh = height.div_ceil(downsample_factor);
        let cells = gw as usize * gh as usize;
        if counts.len() != cells * k {
            return Err(PerceptionError::Dimension {
                got: counts.len(),
                want: cells * k,
            });
        }
        let mut gram = vec![0.0f32; k * k];
        for a in 0..k {
            for b in 0..k {
                gram[a * k + b] = dot(&slot_embeddings[a], &slot_embeddings[b]);
            }
        }
        let mut coefficients = vec![0.0f32; cells * k];
        for c in 0..cells {
            let cnt = &counts[c * k..(c + 1) * k];
            let total: u32 = cnt.iter().sum();
            if total == 0 {
                continue;
            }
            let coef = &mut coefficients[c * k..(c + 1) * k];
            for (x, &n) in coef.iter_mut().zip(cnt) {
                *x = n as f32 / total as f32;
            }
            let n2 = quad(&gram, coef, k);
            if n2 > 0.0 {
                let inv = 1.0 / n2.sqrt();
                coef.iter_mut().for_each(|x| *x *= inv);
            }
        }
        Ok(Self {
            width,
            height,
            downsample_factor,
            grid_width: gw,
            grid_height: gh,
            slot_embeddings,
            coefficients,
            gram,
        })
    }

    fn k(&self) -> usize {
        self.slot_embeddings.len()
    }

    /// Bilinear coefficients of pixel (u, v) (cell centres at `(c + 0.5) f - 0.5` px).
    fn pixel_coefficients(&self, u: u32, v: u32, out: &mut [f32]) {
        let k = self.k();
        let f = self.downsample_factor as f32;
        let x = ((u as f32 + 0.5) / f - 0.5).clamp(0.0, (self.grid_width - 1) as f32);
        let y = ((v as f32 + 0.5) / f - 0.5).clamp(0.0, (self.grid_height - 1) as f32);
        let (x0, y0) = (x.floor() as u32, y.floor() as u32);
        let (x1, y1) = (
            (x0 + 1).min(self.grid_width - 1),
            (y0 + 1).min(self.grid_height - 1),
        );
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        out.iter_mut().for_each(|o| *o = 0.0);
        for (cx, cy, wgt) in [
            (x0, y0, (1.0 - fx) * (1.0 - fy)),
            (x1, y0, fx * (1.0 - fy)),
            (x0, y1, (1.0 - fx) * fy),
            (x1, y1, fx * fy),
        ] {
            if wgt == 0.0 {
                continue;
            }
            let c = (cy * self.grid_width + cx) as usize;
            for (o, a) in out.iter_mut().zip(&self.coefficients[c * k..(c + 1) * k]) {
                *o += wgt * a;
            }
        }
    }

    /// The unit feature at pixel (u, v) (bilinearly upsampled, renormalised).
    pub fn feature_at(&self, u: u32, v: u32) -> Result<Embedding> {
        if u >= self.width || v >= self.height {
            return Err(PerceptionError::PixelOutOfBounds {
                u,
                v,
                width: self.width,
                height: self.height,
            });
        }
        let mut a = vec![0.0; self.k()];
        self.pixel_coefficients(u, v, &mut a);
        let mut e = vec![0.0; EMBED_DIM];
        for (s, &x) in self.slot_embeddings.iter().zip(&a) {
            crate::embed::add_scaled(&mut e, x, s);
        }
        normalize_in_place(&mut e);
        Ok(e)
    }

    /// Cosine similarity of every pixel's feature with each text, `[texts][H * W]`.
    pub fn similarity_maps(&self, texts: &[Embedding]) -> Vec<Vec<f32>> {
        let k = self.k();
        let dots: Vec<Vec<f32>> = texts
            .iter()
            .map(|t| {
                self.slot_embeddings
                    .iter()
                    .map(|s| dot(s, t) / crate::embed::norm(t).max(1e-12))
                    .collect()
            })
            .collect();
        let n = self.width as usize * self.height as usize;
        let w = self.width as usize;
        let mut maps = vec![vec![0.0f32; n]; texts.len()];
        let per_pixel: Vec<Vec<f32>> = (0..n)
            .into_par_iter()
            .map_init(
                || vec![0.0f32; k],
                |a, i| {
                    self.pixel_coefficients((i % w) as u32, (i / w) as u32, a);
                    let nn = quad(&self.gram, a, k).sqrt();
                    dots.iter()
                        .map(|d| {
                            if nn > 0.0 {
                                a.iter().zip(d).map(|(x, y)| x * y).sum::<f32>() / nn
                            } else {
                                0.0
                            }
                        })
                        .collect()
                },
            )
            .collect();
        for (i, sims) in per_pixel.into_iter().enumerate() {
            for (t, s) in sims.into_iter().enumerate() {
                maps[t][i] = s;
            }
        }
        maps
    }

    /// Per pixel, the index of the most similar text (ties to the lowest index), `[H * W]`.
    pub fn label_map(&self, texts: &[Embedding]) -> Vec<u16> {
        let maps = self.similarity_maps(texts);
        let n = self.width as usize * self.height as usize;
        (0..n)
            .map(|i| {
                let mut best = 0usize;
                for t in 1..maps.len() {
                    if maps[t][i] > maps[best][i] {
                        best = t;
                    }
                }
                best as u16
            })
            .collect()
    }

    /// Bytes held (slot embeddings, coefficients, Gram matrix).
    pub fn memory_bytes(&self) -> usize {
        4 * (self.slot_embeddings.len() * EMBED_DIM + self.coefficients.len() + self.gram.len())
    }
}

fn quad(gram: &[f32], a: &[f32], k: usize) -> f32 {
    let mut s = 0.0;
    for i in 0..k {
        if a[i] == 0.0 {
            continue;
        }
        for j in 0..k {
            s += a[i] * a[j] * gram[i * k + j];
        }
    }
    s.max(0.0)
}

/// The simulated LSeg dense encoder.
#[derive(Clone, Debug)]
pub struct SimLseg {
    config: LsegConfig,
    visual: VisualModel,
}

impl SimLseg {
    /// An encoder over the text encoder's vocabulary with the given error model and run seed.
    pub fn new(text: &HashTextEncoder, config: LsegConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        let visual = VisualModel::new(text, config.recognition.clone(), "lseg", seed);
        Ok(Self { config, visual })
    }

    /// The configuration.
    pub fn config(&self) -> &LsegConfig {
        &self.config
    }
}

impl DenseEncoder for SimLseg {
    fn dim(&self) -> usize {
        EMBED_DIM
    }

    fn encode_dense(&self, view: &ViewInput<'_>) -> Result<DenseFeatures> {
        encode_cells(&self.visual, self.config.downsample_factor, view)
    }
}

/// The simulated MaskCLIP dense encoder: per-token CLIP features on a grid of
/// `downsample_factor` px cells, bilinearly upsampled, with its own recognition error model
/// ([`MaskClipConfig`]) and its own random streams ("maskclip").
#[derive(Clone, Debug)]
pub struct SimMaskClip {
    config: MaskClipConfig,
    visual: VisualModel,
}

impl SimMaskClip {
    /// An encoder over the text encoder's vocabulary with the given error model and run seed.
    pub fn new(text: &HashTextEncoder, config: MaskClipConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        let visual = VisualModel::new(text, config.recognition.clone(), "maskclip", seed);
        Ok(Self { config, visual })
    }

    /// The configuration.
    pub fn config(&self) -> &MaskClipConfig {
        &self.config
    }
}

impl DenseEncoder for SimMaskClip {
    fn dim(&self) -> usize {
        EMBED_DIM
    }

    fn encode_dense(&self, view: &ViewInput<'_>) -> Result<DenseFeatures> {
        encode_cells(&self.visual, self.config.downsample_factor, view)
    }
}

/// A cell's feature is the pixel-share mixture of the view's slot embeddings under `visual`.
fn encode_cells(visual: &VisualModel, f: u32, view: &ViewInput<'_>) -> Result<DenseFeatures> {
    let slots = visual.view_slots(view);
    let k = slots.len();
    let (w, h) = (view.width(), view.height());
    let gw = w.div_ceil(f) as usize;
    let gh = h.div_ceil(f) as usize;
    let mut counts = vec![0u32; gw * gh * k];
    for (i, &s) in view.slot_of_pixel.iter().enumerate() {
        let (u, v) = (i % w as usize, i / w as usize);
        let c = (v / f as usize) * gw + u / f as usize;
        counts[c * k + s as usize] += 1;
    }
    DenseFeatures::from_counts(
        w,
        h,
        f,
        slots.into_iter().map(|s| s.embedding).collect(),
        &counts,
    )
}
