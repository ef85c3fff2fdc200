//! Open-vocabulary query (paper Sec. III-C-1): LERF's relevance against the canonical phrases
//! "object", "things", "stuff", "texture", per pixel of any camera and per Gaussian, the
//! mask of relevance at least 0.85, and 3D localisation (points above threshold, outliers removed, axis-aligned
//! box, parry convex hull).
//!
//! Relevance: `min_c exp(T s_q) / (exp(T s_q) + exp(T s_c))` with `s` the cosine between the
//! decoded feature and the text, `T` = 10 (LERF code, `softmax(10 * sims)`; the paper gives no
//! temperature).
//!
//! Query time is first-class, so everything that does not depend on the text is cached: per
//! camera ([`ViewCache`]) the rendered latents' first-layer pre-activations
//! `a = W1 L + b1` `[P, 128]`, and per decoder scale the norm `|f|` of the decoded feature
//! `f = W2 relu(a) + b2` (via `|f|^2 = h^T (W2^T W2) h + 2 (W2^T b2) . h + |b2|^2`) and the four
//! canonical cosines; per Gaussian the same. A text then costs one 512 x 128 product
//! `W2^T t` and per pixel `(relu(a) . W2^T t + b2 . t) / |f|`: 2 x 128 operations.
//! Without the distillation module (512-d features per Gaussian) the per-pixel norm and
//! canonical cosines are cached from a chunked 512-d render, and a text renders the per-Gaussian
//! scalar `l_i . t` (the composite is linear in the latents).

use std::collections::HashMap;
use std::time::Instant;

use glam::Vec3;
use perception::{CANONICAL_PHRASES, Embedding, TextEncoder};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use splat::{Backend, Camera, Channel, ChannelSet, GaussianField, Rasterizer};

use crate::decoder::Decoder;
use crate::error::{GrasperError, Result};
use crate::features::{FeatureField, FeatureVariant};

/// Query settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct QueryConfig {
    /// Relevance threshold of the mask (default: 0.85, the paper).
    pub threshold: f32,
    /// Softmax temperature (default: 10, LERF's code).
    pub temperature: f32,
    /// Gaussians below this opacity are not localised (default: 0.3).
    pub min_opacity: f32,
    /// Voxel size of the radius outlier removal (m) (default: 0.01).
    pub outlier_voxel_m: f32,
    /// A point is an outlier when its voxel and the 26 around it hold fewer than this many
    /// points in all (default: 4).
    pub outlier_min_neighbours: usize,
}

impl Default for QueryConfig {
    fn default() -> Self {
        Self {
            threshold: 0.85,
            temperature: 10.0,
            min_opacity: 0.3,
            outlier_voxel_m: 0.01,
            outlier_min_neighbours: 4,
        }
    }
}

/// LERF's relevance from the query cosine and the canonical cosines.
pub fn relevance(query_cos: f32, canonical_cos: &[f32], temperature: f32) -> f32 {
    canonical_cos
        .iter()
        .map(|c| 1.0 / (1.0 + (temperature * (c - query_cos)).exp()))
        .fold(1.0, f32::min)
}

/// The canonical phrase embeddings.
pub fn canonical_embeddings(text: &dyn TextEncoder) -> Result<Vec<Embedding>> {
    CANONICAL_PHRASES
        .iter()
        .map(|p| text.encode_text(p).map_err(GrasperError::from))
        .collect()
}

/// An encoded text.
#[derive(Clone, Debug, PartialEq)]
pub struct TextQuery {
    /// The text as given.
    pub text: String,
    /// Its unit embedding.
    pub embedding: Embedding,
}

/// Encodes a text with unit norm (an error only for empty text).
pub fn encode_query(text: &dyn TextEncoder, query: &str) -> Result<TextQuery> {
    let mut e = text.encode_text(query)?;
    let n = e.iter().map(|x| x * x).sum::<f32>().sqrt();
    if n > 0.0 {
        for x in &mut e {
            *x /= n;
        }
    }
    Ok(TextQuery {
        text: query.to_owned(),
        embedding: e,
    })
}

/// A relevance map of one camera.
#[derive(Clone, Debug, PartialEq)]
pub struct RelevanceMap {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// `[H * W]` relevance in [0, 1].
    pub relevance: Vec<f32>,
    /// The decoder scale used (LERF's best scale), `None` for single-scale methods.
    pub scale_index: Option<usize>,
}

impl RelevanceMap {
    /// Pixels at or above `threshold`.
    pub fn mask(&self, threshold: f32) -> Vec<bool> {
        self.relevance.iter().map(|r| *r >= threshold).collect()
    }

    /// Row-major index of the most relevant pixel (`None` for an empty map or one with NaN
    /// only).
    ///
    /// Ties: a piecewise-constant map (a per-view mask baseline, a saturated relevance) holds
    /// the maximum on a whole region, and the first pixel in row-major order is that region's
    /// top-left boundary pixel, where a mask's 1 px jitter puts it off the object half the time.
    /// Among the pixels that equal the maximum the one deepest inside them is taken: the largest
    /// city-block distance to a pixel below the maximum or to the image border (then the first
    /// in row-major order). A map whose maximum is unique is unaffected.
    pub fn argmax(&self) -> Option<usize> {
        let best = self
            .relevance
            .iter()
            .copied()
            .filter(|r| !r.is_nan())
            .fold(None, |m: Option<f32>, r| Some(m.map_or(r, |m| m.max(r))))?;
        let tied: Vec<usize> = (0..self.relevance.len())
            .filter(|i| self.relevance[*i] == best)
            .collect();
        if tied.len() == 1 {
            return tied.first().copied();
        }
        let (w, h) = (self.width as usize, self.height as usize);
        if w * h != self.relevance.len() {
            return tied.first().copied();
        }
        // Two-pass city-block distance transform of the tied set; outside pixels and the
        // border are at distance 0.
        let mut dist = vec![0u32; w * h];
        for &i in &tied {
            dist[i] = u32::MAX;
        }
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                if dist[i] == 0 {
                    continue;
                }
                let up = if v == 0 { 0 } else { dist[i - w] };
                let left = if u == 0 { 0 } else { dist[i - 1] };
                dist[i] = up.min(left).saturating_add(1);
            }
        }
        for v in (0..h).rev() {
            for u in (0..w).rev() {
                let i = v * w + u;
                if dist[i] == 0 {
                    continue;
                }
                let down = if v + 1 == h { 0 } else { dist[i + w] };
                let right = if u + 1 == w { 0 } else { dist[i + 1] };
                dist[i] = dist[i].min(down.min(right).saturating_add(1));
            }
        }
        let mut pick = tied[0];
        for &i in &tied {
            if dist[i] > dist[pick] {
                pick = i;
            }
        }
        Some(pick)
    }

    /// The highest relevance (0 for an empty map).
    pub fn max(&self) -> f32 {
        self.relevance.iter().copied().fold(0.0, f32::max)
    }
}

/// Axis-aligned box in the world frame (m).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// Minimum corner.
    pub min_world: Vec3,
    /// Maximum corner.
    pub max_world: Vec3,
}

/// A convex hull (parry), world frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConvexHull {
    /// Hull vertices (m).
    pub vertices_world: Vec<Vec3>,
    /// Triangles (indices into `vertices_world`).
    pub triangles: Vec<[u32; 3]>,
}

/// A 3D localisation: the points kept, their box and hull, or why there is none.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Localisation3d {
    /// Points kept after outlier removal (m, world).
    pub points_world: Vec<Vec3>,
    /// Their axis-aligned box (`None` when empty).
    pub aabb: Option<Aabb>,
    /// Their convex hull (`None` when empty or degenerate).
    pub hull: Option<ConvexHull>,
    /// Why the result is empty (`None` when it is not).
    pub empty_reason: Option<String>,
}

impl Localisation3d {
    /// An empty result with a reason.
    pub fn empty(reason: String) -> Self {
        Self {
            points_world: Vec::new(),
            aabb: None,
            hull: None,
            empty_reason: Some(reason),
        }
    }
}

/// Radius outlier removal on a voxel grid (see [`QueryConfig::outlier_min_neighbours`]), then
/// the largest 26-connected cluster of occupied voxels, then box and hull. Deterministic:
/// points keep their input order.
pub fn localise_points(points: &[Vec3], config: &QueryConfig) -> Localisation3d {
    if points.is_empty() {
        return Localisation3d::empty("no point above the relevance threshold".into());
    }
    let voxel = config.outlier_voxel_m.max(1e-6);
    let key = |p: Vec3| {
        let q = (p / voxel).floor();
        (q.x as i32, q.y as i32, q.z as i32)
    };
    let mut counts: HashMap<(i32, i32, i32), usize> = HashMap::new();
    for p in points {
        *counts.entry(key(*p)).or_default() += 1;
    }
    let kept: Vec<Vec3> = points
        .iter()
        .copied()
        .filter(|p| {
            let (x, y, z) = key(*p);
            let mut n = 0;
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        n += counts.get(&(x + dx, y + dy, z + dz)).copied().unwrap_or(0);
                    }
                }
            }
            n >= config.outlier_min_neighbours
        })
        .collect();
    if kept.is_empty() {
        return Localisation3d::empty(format!(
            "all {} points above the threshold are isolated outliers",
            points.len()
        ));
    }
    // Keep the largest 26-connected component of occupied voxels (a DBSCAN-like cluster
    // step): flying pixels at silhouettes and stray Gaussians form separate clusters.
    let kept = largest_cluster(&kept, &key);
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for p in &kept {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    // The hull of the occupied voxel centres' points (one per voxel) keeps parry fast.
    let mut seen = HashMap::new();
    let thin: Vec<Vec3> = kept
        .iter()
        .copied()
        .filter(|p| seen.insert(key(*p), ()).is_none())
        .collect();
    let hull = parry3d::transformation::try_convex_hull(&thin)
        .ok()
        .map(|(v, t)| ConvexHull {
            vertices_world: v,
            triangles: t,
        });
    Localisation3d {
        points_world: kept,
        aabb: Some(Aabb {
            min_world: lo,
            max_world: hi,
        }),
        hull,
        empty_reason: None,
    }
}

/// The points of the largest 26-connected component of occupied voxels (ties: the component
/// found first in point order).
fn largest_cluster(points: &[Vec3], key: &dyn Fn(Vec3) -> (i32, i32, i32)) -> Vec<Vec3> {
    let mut voxel_ids: HashMap<(i32, i32, i32), usize> = HashMap::new();
    let mut voxels: Vec<(i32, i32, i32)> = Vec::new();
    let point_voxel: Vec<usize> = points
        .iter()
        .map(|p| {
            let k = key(*p);
            *voxel_ids.entry(k).or_insert_with(|| {
                voxels.push(k);
                voxels.len() - 1
            })
        })
        .collect();
    let mut component = vec![usize::MAX; voxels.len()];
    let mut sizes: Vec<usize> = Vec::new();
    for start in 0..voxels.len() {
        if component[start] != usize::MAX {
            continue;
        }
        let c = sizes.len();
        sizes.push(0);
        component[start] = c;
        let mut stack = vec![start];
        while let Some(v) = stack.pop() {
            let (x, y, z) = voxels[v];
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        if let Some(&n) = voxel_ids.get(&(x + dx, y + dy, z + dz))
                            && component[n] == usize::MAX
                        {
                            component[n] = c;
                            stack.push(n);
                        }
                    }
                }
            }
        }
    }
    for v in &point_voxel {
        sizes[component[*v]] += 1;
    }
    let best = (0..sizes.len()).fold(0, |b, c| if sizes[c] > sizes[b] { c } else { b });
    points
        .iter()
        .zip(&point_voxel)
        .filter(|(_, v)| component[**v] == best)
        .map(|(p, _)| *p)
        .collect()
}

/// Text-independent decoder quantities.
#[derive(Clone, Debug)]
struct DecoderCache {
    /// `[H, H]` `W2^T W2`.
    gram: Vec<f32>,
    /// `[H]` `W2^T b2`.
    u: Vec<f32>,
    /// `|b2|^2`.
    b2_sq: f32,
    /// Per canonical phrase: `W2^T c` `[H]` and `b2 . c`.
    canonical: Vec<(Vec<f32>, f32)>,
    /// `[H]` the scale column of `W1` (zeros for an unconditioned decoder).
    scale_col: Vec<f32>,
    /// Scale inputs (one `0.0` for an unconditioned decoder).
    scales: Vec<f32>,
}

impl DecoderCache {
    fn new(dec: &Decoder, canonical: &[Embedding], scales: &[f32], conditioned: bool) -> Self {
        let (nh, no) = (dec.hidden_dim, dec.out_dim);
        let mut gram = vec![0.0f32; nh * nh];
        gram.par_chunks_mut(nh).enumerate().for_each(|(j, row)| {
            for k in 0..no {
                let a = dec.w2[k * nh + j];
                let wr = &dec.w2[k * nh..(k + 1) * nh];
                for (g, b) in row.iter_mut().zip(wr) {
                    *g += a * b;
                }
            }
        });
        let project = |t: &[f32]| -> Vec<f32> {
            let mut out = vec![0.0f32; nh];
            for (k, tk) in t.iter().enumerate().take(no) {
                for (o, w) in out.iter_mut().zip(&dec.w2[k * nh..(k + 1) * nh]) {
                    *o += w * tk;
                }
            }
            out
        };
        let u = project(&dec.b2);
        let b2_sq = dec.b2.iter().map(|x| x * x).sum();
        let canonical = canonical
            .iter()
            .map(|c| (project(c), dec.b2.iter().zip(c).map(|(a, b)| a * b).sum()))
            .collect();
        let d = dec.in_dim;
        let scale_col = if conditioned {
            (0..nh).map(|j| dec.w1[j * d + d - 1]).collect()
        } else {
            vec![0.0; nh]
        };
        Self {
            gram,
            u,
            b2_sq,
            canonical,
            scale_col,
            scales: if conditioned {
                scales.to_vec()
            } else {
                vec![0.0]
            },
        }
    }

    fn text(&self, dec: &Decoder, t: &[f32]) -> (Vec<f32>, f32) {
        let nh = dec.hidden_dim;
        let mut w = vec![0.0f32; nh];
        for (k, tk) in t.iter().enumerate().take(dec.out_dim) {
            for (o, x) in w.iter_mut().zip(&dec.w2[k * nh..(k + 1) * nh]) {
                *o += x * tk;
            }
        }
        (w, dec.b2.iter().zip(t).map(|(a, b)| a * b).sum())
    }
}

/// Rows per block of [`RowCache::blocked`]: the text-dependent sum runs over the rows of a
/// block at once (one SIMD lane each), every row's own sum in hidden-unit order.
const ROW_LANES: usize = 8;

/// Per-row (pixel or Gaussian) text-independent quantities of a decoded feature.
#[derive(Clone, Debug, Default)]
struct RowCache {
    /// Rows M.
    rows: usize,
    /// The pre-activations `W1 L + b1` (without the scale input) in blocks of [`ROW_LANES`]
    /// rows: `[ceil(M / ROW_LANES), H, ROW_LANES]`, hidden unit `j` of row `i` at
    /// `((i / ROW_LANES) * H + j) * ROW_LANES + i % ROW_LANES`; the last block padded with
    /// zeros.
    blocked: Vec<f32>,
    /// Per scale: `[M]` `1 / |f|`.
    inv_norm: Vec<Vec<f32>>,
    /// Per scale: `[M, 4]` canonical cosines.
    canonical_cos: Vec<Vec<f32>>,
}

/// Bytes of a direct (512-d) cache: `1 / |l|` and the canonical cosines.
fn direct_bytes(direct: Option<&(Vec<f32>, Vec<f32>)>) -> usize {
    direct.map_or(0, |(a, b)| 4 * (a.len() + b.len()))
}

impl RowCache {
    fn memory_bytes(&self) -> usize {
        4 * (self.blocked.len()
            + self.inv_norm.iter().map(Vec::len).sum::<usize>()
            + self.canonical_cos.iter().map(Vec::len).sum::<usize>())
    }
}

fn decoded_rows(dec: &Decoder, dc: &DecoderCache, latents: &[f32], d: usize) -> RowCache {
    let nh = dec.hidden_dim;
    let m = latents.len() / d.max(1);
    let mut pre = vec![0.0f32; m * nh];
    pre.par_chunks_mut(nh)
        .zip(latents.par_chunks(d))
        .for_each(|(a, l)| {
            for (j, o) in a.iter_mut().enumerate() {
                let row = &dec.w1[j * dec.in_dim..j * dec.in_dim + d];
                *o = dec.b1[j] + row.iter().zip(l).map(|(w, x)| w * x).sum::<f32>();
            }
        });
    let nc = dc.canonical.len();
    let mut inv_norm = Vec::new();
    let mut canonical_cos = Vec::new();
    for &s in &dc.scales {
        let per: Vec<(f32, Vec<f32>)> = pre
            .par_chunks(nh)
            .map_init(
                || (vec![0.0f32; nh], vec![0.0f32; nh]),
                |(h, y), a| {
                    for j in 0..nh {
                        h[j] = (a[j] + s * dc.scale_col[j]).max(0.0);
                    }
                    // y = G h (G symmetric).
                    y.fill(0.0);
                    crate::decoder::add_weighted_rows(&dc.gram, h, y);
                    let quad: f32 = h.iter().zip(y.iter()).map(|(a, b)| a * b).sum();
                    let lin: f32 = h.iter().zip(&dc.u).map(|(a, b)| a * b).sum();
                    let inv = 1.0 / (quad + 2.0 * lin + dc.b2_sq).max(1e-12).sqrt();
                    let cos = dc
                        .canonical
                        .iter()
                        .map(|(w, b)| (h.iter().zip(w).map(|(a, b)| a * b).sum::<f32>() + b) * inv)
                        .collect();
                    (inv, cos)
                },
            )
            .collect();
        let mut inv = Vec::with_capacity(m);
        let mut cc = Vec::with_capacity(m * nc);
        for (i, c) in per {
            inv.push(i);
            cc.extend(c);
        }
        inv_norm.push(inv);
        canonical_cos.push(cc);
    }
    // Blocked for the text-dependent sum (the row-major copy is not kept).
    let mut blocked = vec![0.0f32; m.div_ceil(ROW_LANES) * nh * ROW_LANES];
    blocked
        .par_chunks_mut(nh * ROW_LANES)
        .zip(pre.par_chunks(nh * ROW_LANES))
        .for_each(|(blk, rows)| {
            for (l, a) in rows.chunks_exact(nh).enumerate() {
                for (j, v) in a.iter().enumerate() {
                    blk[j * ROW_LANES + l] = *v;
                }
            }
        });
    RowCache {
        rows: m,
        blocked,
        inv_norm,
        canonical_cos,
    }
}

/// `b + sum_j max(a_j + c_j, 0) w_j` of every row of one block (`[H, ROW_LANES]`), each
/// row's terms added in hidden-unit order (the sum of a per-row loop, bit for bit),
/// vectorised over the rows.
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+avx"))]
fn block_dots(block: &[f32], shift: &[f32], w: &[f32], b: f32) -> [f32; ROW_LANES] {
    let mut acc = [b; ROW_LANES];
    for ((col, c), wj) in block.chunks_exact(ROW_LANES).zip(shift).zip(w) {
        for (o, a) in acc.iter_mut().zip(col) {
            *o += (a + c).max(0.0) * wj;
        }
    }
    acc
}

/// Relevance of every row at one scale.
fn decoded_relevance(
    rows: &RowCache,
    dc: &DecoderCache,
    scale: usize,
    w: &[f32],
    b: f32,
    temperature: f32,
) -> Vec<f32> {
    const BLOCKS_PER_TASK: usize = 32;
    let nh = w.len();
    let s = dc.scales[scale];
    let nc = dc.canonical.len();
    let inv = &rows.inv_norm[scale];
    let cc = &rows.canonical_cos[scale];
    let shift: Vec<f32> = dc.scale_col.iter().map(|c| s * c).collect();
    let mut out = vec![0.0f32; rows.rows];
    out.par_chunks_mut(ROW_LANES * BLOCKS_PER_TASK)
        .zip(rows.blocked.par_chunks(nh * ROW_LANES * BLOCKS_PER_TASK))
        .enumerate()
        .for_each(|(task, (out, blocks))| {
            for (k, (o, block)) in out
                .chunks_mut(ROW_LANES)
                .zip(blocks.chunks_exact(nh * ROW_LANES))
                .enumerate()
            {
                let dots = block_dots(block, &shift, w, b);
                let first = (task * BLOCKS_PER_TASK + k) * ROW_LANES;
                for (l, (r, dot)) in o.iter_mut().zip(dots).enumerate() {
                    let i = first + l;
                    *r = relevance(dot * inv[i], &cc[i * nc..(i + 1) * nc], temperature);
                }
            }
        });
    out
}

/// The text-independent cache of one camera.
#[derive(Clone, Debug)]
pub struct ViewCache {
    /// The camera.
    pub camera: Camera,
    rows: RowCache,
    /// Direct (512-d) features: per pixel `1 / |L|` and canonical cosines.
    direct: Option<(Vec<f32>, Vec<f32>)>,
}

impl ViewCache {
    /// Bytes held by the cache.
    pub fn memory_bytes(&self) -> usize {
        self.rows.memory_bytes() + direct_bytes(self.direct.as_ref())
    }
}

/// What a query returns.
#[derive(Clone, Debug, PartialEq)]
pub struct QueryOutput {
    /// The relevance map of the camera.
    pub map: RelevanceMap,
    /// The 3D localisation from the Gaussians.
    pub localisation: Localisation3d,
    /// Seconds from text to map plus box (text encoding included).
    pub seconds: f64,
}

/// A feature field ready to answer queries.
pub struct QueryEngine<'a> {
    ff: &'a FeatureField,
    text: &'a dyn TextEncoder,
    backend: &'a Backend,
    /// Settings.
    pub config: QueryConfig,
    canonical: Vec<Embedding>,
    dc: Option<DecoderCache>,
    gauss: RowCache,
    /// Direct features per Gaussian: `1 / |l|` and canonical cosines.
    gauss_direct: Option<(Vec<f32>, Vec<f32>)>,
}

impl<'a> QueryEngine<'a> {
    /// Precomputes the per-Gaussian cache of a feature field; renders with `backend`.
    pub fn new(
        ff: &'a FeatureField,
        text: &'a dyn TextEncoder,
        config: QueryConfig,
        backend: &'a Backend,
    ) -> Result<Self> {
        let canonical = canonical_embeddings(text)?;
        let d = ff.field.latent_dim;
        let (dc, gauss, gauss_direct) = match &ff.decoder {
            Some(dec) => {
                let conditioned = ff.variant == FeatureVariant::Lerf;
                let dc = DecoderCache::new(dec, &canonical, &ff.scales, conditioned);
                let rows = decoded_rows(dec, &dc, &ff.field.latents, d);
                (Some(dc), rows, None)
            }
            None => {
                let direct = direct_stats(&ff.field.latents, d, &canonical);
                (None, RowCache::default(), Some(direct))
            }
        };
        Ok(Self {
            ff,
            text,
            backend,
            config,
            canonical,
            dc,
            gauss,
            gauss_direct,
        })
    }

    /// Bytes of the per-Gaussian cache (what the 3D box of a query reads).
    pub fn memory_bytes(&self) -> usize {
        self.gauss.memory_bytes() + direct_bytes(self.gauss_direct.as_ref())
    }

    /// The feature field.
    pub fn feature_field(&self) -> &FeatureField {
        self.ff
    }

    /// The rasterizer backend the engine renders with.
    pub fn backend(&self) -> &'a Backend {
        self.backend
    }

    /// Renders the camera's latents and builds its text-independent cache.
    pub fn view_cache(&self, camera: &Camera) -> Result<ViewCache> {
        let field = &self.ff.field;
        let d = field.latent_dim;
        let rast = self.backend;
        let ch = ChannelSet::NONE.with(Channel::Latent);
        match (&self.ff.decoder, &self.dc) {
            (Some(dec), Some(dc)) => {
                let (out, _) = rast.forward(field, camera, ch)?;
                Ok(ViewCache {
                    camera: *camera,
                    rows: decoded_rows(dec, dc, &out.latent, d),
                    direct: None,
                })
            }
            _ => {
                // 512-d latents: render in row bands so no full [P, 512] image is held.
                let (w, h) = (camera.width, camera.height);
                let band = (8192 / w.max(1)).max(1);
                let mut inv = Vec::with_capacity(camera.pixel_count());
                let mut cc = Vec::with_capacity(camera.pixel_count() * self.canonical.len());
                let mut v0 = 0;
                while v0 < h {
                    let v1 = (v0 + band).min(h);
                    let pixels: Vec<[u32; 2]> =
                        (v0..v1).flat_map(|v| (0..w).map(move |u| [u, v])).collect();
                    let (out, _) = rast.forward_sparse(field, camera, ch, &pixels)?;
                    let (i, c) = direct_stats(&out.latent, d, &self.canonical);
                    inv.extend(i);
                    cc.extend(c);
                    v0 = v1;
                }
                Ok(ViewCache {
                    camera: *camera,
                    rows: RowCache::default(),
                    direct: Some((inv, cc)),
                })
            }
        }
    }

    /// Encodes a text (an error only for empty text).
    pub fn encode(&self, query: &str) -> Result<TextQuery> {
        encode_query(self.text, query)
    }

    /// The relevance map of a cached camera.
    pub fn relevance_map(&self, cache: &ViewCache, q: &TextQuery) -> Result<RelevanceMap> {
        let t = self.config.temperature;
        let (relevance, scale_index) = match (&self.ff.decoder, &self.dc) {
            (Some(dec), Some(dc)) => {
                let (w, b) = dc.text(dec, &q.embedding);
                best_scale(dc.scales.len(), self.ff.variant, |s| {
                    decoded_relevance(&cache.rows, dc, s, &w, b, t)
                })
            }
            _ => {
                let (inv, cc) =
                    cache
                        .direct
                        .as_ref()
                        .ok_or_else(|| GrasperError::InvalidInput {
                            input: "view cache".into(),
                            problem: "built for another feature field".into(),
                        })?;
                let dots = self.render_text_dots(&cache.camera, q)?;
                let nc = self.canonical.len();
                let r = dots
                    .par_iter()
                    .enumerate()
                    .map(|(i, dt)| relevance(dt * inv[i], &cc[i * nc..(i + 1) * nc], t))
                    .collect();
                (r, None)
            }
        };
        Ok(RelevanceMap {
            width: cache.camera.width,
            height: cache.camera.height,
            relevance,
            scale_index,
        })
    }

    /// Renders `sum_i w_i (l_i . t)` per pixel (512-d features; linear in the latents).
    fn render_text_dots(&self, camera: &Camera, q: &TextQuery) -> Result<Vec<f32>> {
        let field = &self.ff.field;
        let d = field.latent_dim;
        let mut scalar = GaussianField {
            latents: Vec::new(),
            latent_dim: 1,
            ..field.clone_geometry()
        };
        scalar.latents = field
            .latents
            .par_chunks(d)
            .map(|l| l.iter().zip(&q.embedding).map(|(a, b)| a * b).sum())
            .collect();
        let (out, _) =
            self.backend
                .forward(&scalar, camera, ChannelSet::NONE.with(Channel::Latent))?;
        Ok(out.latent)
    }

    /// Relevance of every Gaussian (and the scale used, for LERF).
    pub fn relevance_gaussians(&self, q: &TextQuery) -> (Vec<f32>, Option<usize>) {
        let t = self.config.temperature;
        match (&self.ff.decoder, &self.dc) {
            (Some(dec), Some(dc)) => {
                let (w, b) = dc.text(dec, &q.embedding);
                best_scale(dc.scales.len(), self.ff.variant, |s| {
                    decoded_relevance(&self.gauss, dc, s, &w, b, t)
                })
            }
            _ => {
                let (inv, cc) = self.gauss_direct.as_ref().expect("direct cache");
                let d = self.ff.field.latent_dim;
                let nc = self.canonical.len();
                let r = self
                    .ff
                    .field
                    .latents
                    .par_chunks(d)
                    .enumerate()
                    .map(|(i, l)| {
                        let dt: f32 = l.iter().zip(&q.embedding).map(|(a, b)| a * b).sum();
                        relevance(dt * inv[i], &cc[i * nc..(i + 1) * nc], t)
                    })
                    .collect();
                (r, None)
            }
        }
    }

    /// 3D localisation from the Gaussians: centres of those at or above the threshold (and
    /// opaque enough), outliers removed, box and hull; empty with a reason when none passes.
    pub fn localise(&self, q: &TextQuery) -> Localisation3d {
        let (rel, _) = self.relevance_gaussians(q);
        let field = &self.ff.field;
        let min_logit = logit(self.config.min_opacity);
        let mut best = 0.0f32;
        let points: Vec<Vec3> = rel
            .iter()
            .enumerate()
            .filter(|(i, r)| {
                best = best.max(**r);
                **r >= self.config.threshold && field.opacity_logits[*i] >= min_logit
            })
            .map(|(i, _)| Vec3::from_slice(&field.means[3 * i..3 * i + 3]))
            .collect();
        if points.is_empty() {
            return Localisation3d::empty(format!(
                "no Gaussian reaches relevance {} for {:?} (highest {best:.3})",
                self.config.threshold, q.text
            ));
        }
        localise_points(&points, &self.config)
    }

    /// Text to relevance map of a cached camera plus the 3D box, timed.
    pub fn query(&self, cache: &ViewCache, text: &str) -> Result<QueryOutput> {
        let started = Instant::now();
        let q = self.encode(text)?;
        let map = self.relevance_map(cache, &q)?;
        let localisation = self.localise(&q);
        Ok(QueryOutput {
            map,
            localisation,
            seconds: started.elapsed().as_secs_f64(),
        })
    }
}

/// LERF's scale rule: the scale whose highest relevance is largest (single-scale methods use
/// their one scale).
fn best_scale(
    scales: usize,
    variant: FeatureVariant,
    mut at: impl FnMut(usize) -> Vec<f32>,
) -> (Vec<f32>, Option<usize>) {
    if variant != FeatureVariant::Lerf || scales <= 1 {
        return (at(0), None);
    }
    let mut best: Option<(Vec<f32>, usize, f32)> = None;
    for s in 0..scales {
        let r = at(s);
        let m = r.iter().copied().fold(0.0f32, f32::max);
        if best.as_ref().is_none_or(|(_, _, bm)| m > *bm) {
            best = Some((r, s, m));
        }
    }
    let (r, s, _) = best.expect("at least one scale");
    (r, Some(s))
}

fn logit(p: f32) -> f32 {
    let p = p.clamp(1e-6, 1.0 - 1e-6);
    (p / (1.0 - p)).ln()
}

/// `1 / |x|` and canonical cosines of rows of direct features.
fn direct_stats(latents: &[f32], d: usize, canonical: &[Embedding]) -> (Vec<f32>, Vec<f32>) {
    let per: Vec<(f32, Vec<f32>)> = latents
        .par_chunks(d)
        .map(|l| {
            let inv = 1.0 / l.iter().map(|x| x * x).sum::<f32>().max(1e-12).sqrt();
            let cos = canonical
                .iter()
                .map(|c| l.iter().zip(c).map(|(a, b)| a * b).sum::<f32>() * inv)
                .collect();
            (inv, cos)
        })
        .collect();
    let mut inv = Vec::with_capacity(per.len());
    let mut cc = Vec::with_capacity(per.len() * canonical.len());
    for (i, c) in per {
        inv.push(i);
        cc.extend(c);
    }
    (inv, cc)
}

/// Geometry-only copy helper.
trait CloneGeometry {
    fn clone_geometry(&self) -> GaussianField;
}

impl CloneGeometry for GaussianField {
    fn clone_geometry(&self) -> GaussianField {
        GaussianField {
            sh_degree: self.sh_degree,
            latent_dim: 0,
            means: self.means.clone(),
            log_scales: self.log_scales.clone(),
            rotations: self.rotations.clone(),
            opacity_logits: self.opacity_logits.clone(),
            sh: self.sh.clone(),
            latents: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn blocked_relevance_equals_the_per_row_sum_bit_for_bit() {
        // A scale-conditioned decoder (the LERF form: the scale column shifts every hidden unit)
        // and row counts around the block and task sizes; the reference is the per-row loop the
        // blocked layout replaced.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let (d, nh) = (5, 24);
        let dec = Decoder::new(d + 1, nh, 16, &mut rng);
        let canonical: Vec<Embedding> = (0..4)
            .map(|_| (0..16).map(|_| rng.random_range(-1.0..1.0)).collect())
            .collect();
        let dc = DecoderCache::new(&dec, &canonical, &[0.0, 0.03, 0.4], true);
        let text: Vec<f32> = (0..16).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (w, b) = dc.text(&dec, &text);
        for m in [1, 7, 8, 37, 8 * 32 + 3, 700] {
            let latents: Vec<f32> = (0..m * d).map(|_| rng.random_range(-2.0..2.0)).collect();
            let rows = decoded_rows(&dec, &dc, &latents, d);
            assert_eq!(rows.rows, m);
            for scale in 0..dc.scales.len() {
                let got = decoded_relevance(&rows, &dc, scale, &w, b, 10.0);
                assert_eq!(got.len(), m);
                let s = dc.scales[scale];
                for (i, l) in latents.chunks(d).enumerate() {
                    let mut dot = b;
                    for j in 0..nh {
                        let row = &dec.w1[j * dec.in_dim..j * dec.in_dim + d];
                        let a = dec.b1[j] + row.iter().zip(l).map(|(w, x)| w * x).sum::<f32>();
                        dot += (a + s * dc.scale_col[j]).max(0.0) * w[j];
                    }
                    let nc = dc.canonical.len();
                    let cc = &rows.canonical_cos[scale][i * nc..(i + 1) * nc];
                    let want = relevance(dot * rows.inv_norm[scale][i], cc, 10.0);
                    assert_eq!(
                        got[i].to_bits(),
                        want.to_bits(),
                        "row {i} of {m}, scale {s}"
                    );
                }
            }
        }
    }

    #[test]
    fn argmax_takes_the_deepest_pixel_of_a_tied_maximum() {
        // A 7 x 7 map whose maximum 0.9 covers a 5 x 5 block at u, v in 1..=5 plus a lone
        // pixel at (0, 0) with the same value: the block's centre (3, 3) is deepest.
        let (w, h) = (7u32, 7u32);
        let mut relevance = vec![0.2f32; (w * h) as usize];
        for v in 1..=5 {
            for u in 1..=5 {
                relevance[v * 7 + u] = 0.9;
            }
        }
        relevance[0] = 0.9;
        let map = RelevanceMap {
            width: w,
            height: h,
            relevance,
            scale_index: None,
        };
        assert_eq!(map.argmax(), Some(3 * 7 + 3));
        // A unique maximum wins whatever its neighbours, even on the border.
        let mut unique = map.clone();
        unique.relevance[6] = 0.95;
        assert_eq!(unique.argmax(), Some(6));
        // NaN is never picked; an empty map has no argmax.
        let mut nan = map.clone();
        nan.relevance[1] = f32::NAN;
        assert_eq!(nan.argmax(), Some(3 * 7 + 3));
        let empty = RelevanceMap {
            width: 0,
            height: 0,
            relevance: Vec::new(),
            scale_index: None,
        };
        assert_eq!(empty.argmax(), None);
    }

    #[test]
    fn cached_decoder_relevance_matches_a_full_decode() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for conditioned in [false, true] {
            let d = 6;
            let in_dim = d + usize::from(conditioned);
            let dec = Decoder::new(in_dim, 16, 24, &mut rng);
            let canonical: Vec<Embedding> = (0..4)
                .map(|_| (0..24).map(|_| rng.random_range(-1.0..1.0)).collect())
                .collect();
            let canonical: Vec<Embedding> = canonical
                .into_iter()
                .map(|c: Vec<f32>| {
                    let n = c.iter().map(|x| x * x).sum::<f32>().sqrt();
                    c.iter().map(|x| x / n).collect()
                })
                .collect();
            let scales = [0.1f32, 0.4];
            let dc = DecoderCache::new(&dec, &canonical, &scales, conditioned);
            let latents: Vec<f32> = (0..5 * d).map(|_| rng.random_range(-1.0..1.0)).collect();
            let rows = decoded_rows(&dec, &dc, &latents, d);
            let t: Vec<f32> = {
                let v: Vec<f32> = (0..24).map(|_| rng.random_range(-1.0..1.0)).collect();
                let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
                v.iter().map(|x| x / n).collect()
            };
            let (w, b) = dc.text(&dec, &t);
            for (si, &s) in dc.scales.iter().enumerate() {
                let fast = decoded_relevance(&rows, &dc, si, &w, b, 10.0);
                for (i, l) in latents.chunks(d).enumerate() {
                    let mut x = l.to_vec();
                    if conditioned {
                        x.push(s);
                    }
                    let (_, f) = dec.forward(&x);
                    let cos = |a: &[f32], b: &[f32]| {
                        let na = a.iter().map(|x| x * x).sum::<f32>().sqrt();
                        a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>() / na
                    };
                    let cc: Vec<f32> = canonical.iter().map(|c| cos(&f, c)).collect();
                    let slow = relevance(cos(&f, &t), &cc, 10.0);
                    assert!(
                        (fast[i] - slow).abs() < 1e-4,
                        "row {i} scale {si}: cached {} vs full {slow}",
                        fast[i]
                    );
                }
            }
        }
    }

    #[test]
    fn outliers_are_removed_and_empty_input_has_a_reason() {
        let mut pts: Vec<Vec3> = (0..100)
            .map(|i| {
                Vec3::new(
                    (i % 10) as f32 * 0.003,
                    (i / 10) as f32 * 0.003,
                    0.01 * (i % 3) as f32,
                )
            })
            .collect();
        pts.push(Vec3::new(1.0, 1.0, 1.0));
        let loc = localise_points(&pts, &QueryConfig::default());
        assert_eq!(loc.points_world.len(), 100);
        let b = loc.aabb.expect("box");
        assert!(b.max_world.x < 0.1, "the far outlier is dropped: {b:?}");
        assert!(loc.hull.is_some());
        let empty = localise_points(&[], &QueryConfig::default());
        assert!(empty.empty_reason.is_some() && empty.aabb.is_none());
    }
}
