//! The CPU tile rasterizer: binning, per-tile depth order, front-to-back compositing and the
//! exact backward pass, for full images and sparse pixel lists.
//!
//! Constants follow original 3DGS / current gsplat: alpha = min(0.99, o exp(-sigma)); a splat
//! with sigma < 0 or alpha < 1/255 is skipped; a pixel stops (exclusively) before the splat that
//! would bring its transmittance to <= 1e-4.
//!
//! Determinism: every tile is composited by one thread; per-tile partial gradients are reduced
//! into per-Gaussian gradients sequentially in tile order, so the result does not depend on the
//! thread count or scheduling.

use multiversion::multiversion;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::channels::{ChannelSet, FeatureLayout, RenderOutput};
use crate::error::SplatError;
use crate::fastmath::exp_nonpositive;
use crate::field::{FieldGrad, GaussianField};
use crate::project::{self, ALPHA_THRESHOLD, CamPre, Projected, TILE_SIZE};

/// Largest alpha of one splat at one pixel.
pub const MAX_ALPHA: f32 = 0.99;
/// A pixel stops before the splat that would bring its transmittance to this or below.
pub const TRANSMITTANCE_THRESHOLD: f32 = 1e-4;

/// Whether parameters and gradients are scanned for NaN and infinity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CheckMode {
    /// No scan (fastest).
    #[default]
    Off,
    /// Scan the field before every forward and the gradient after every backward; the first
    /// non-finite value is an error naming the parameter and Gaussian.
    Finite,
}

/// Rasterizer settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RasterConfig {
    /// Near plane (m): Gaussians whose centre has camera z below it are culled (default: 0.01).
    pub near_m: f32,
    /// Low-pass added to the diagonal of every 2D covariance (px^2) (default: 0.3).
    pub blur_px2: f32,
    /// NaN/Inf scanning (default: off).
    pub check: CheckMode,
}

impl RasterConfig {
    /// The documented defaults, as a constant.
    pub const DEFAULT: Self = Self {
        near_m: 0.01,
        blur_px2: 0.3,
        check: CheckMode::Off,
    };
}

impl Default for RasterConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// One tile's worth of pixels to composite.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Job {
    pub(crate) tile: u32,
    pub(crate) start: u32,
    pub(crate) end: u32,
}

/// Everything a backward pass needs from its forward pass. Opaque; pass it back unchanged.
#[derive(Clone, Debug)]
pub struct ForwardState {
    camera: Camera,
    config: RasterConfig,
    layout: FeatureLayout,
    gaussian_count: usize,
    pixel_count: usize,
    vis_ids: Vec<u32>,
    proj: Vec<Projected>,
    feats: Vec<f32>,
    tile_offsets: Vec<u32>,
    tile_splats: Vec<u32>,
    /// Per visible splat: binned into at least one rendered tile.
    used: Vec<bool>,
    jobs: Vec<Job>,
    /// `(u, v, output index)` per pixel, in job order.
    pix: Vec<[u32; 3]>,
    t_final: Vec<f32>,
    n_contrib: Vec<u32>,
}

impl ForwardState {
    /// Number of Gaussians that survived culling.
    pub fn visible_count(&self) -> usize {
        self.vis_ids.len()
    }

    /// Number of (tile, Gaussian) pairs binned.
    pub fn intersection_count(&self) -> usize {
        self.tile_splats.len()
    }

    /// Number of splat-pixel evaluations the forward performed (each pixel visits its tile's
    /// splats until it saturates).
    pub fn evaluations(&self) -> u64 {
        self.jobs
            .iter()
            .map(|job| {
                let len =
                    self.tile_offsets[job.tile as usize + 1] - self.tile_offsets[job.tile as usize];
                u64::from(len) * u64::from(job.end - job.start)
            })
            .sum()
    }
}

/// Which pixels to render.
#[derive(Clone, Copy, Debug)]
pub enum Pixels<'a> {
    /// Every pixel of the image, outputs row-major.
    Full,
    /// Only these `(u, v)` pixels, outputs in this order.
    Sparse(&'a [[u32; 2]]),
}

pub(crate) fn validate_inputs(
    field: &GaussianField,
    camera: &Camera,
    config: &RasterConfig,
) -> Result<(), SplatError> {
    field.validate()?;
    validate_view(camera, config)?;
    if config.check == CheckMode::Finite {
        field.check_finite()?;
    }
    Ok(())
}

/// The camera and rasterizer-settings part of [`validate_inputs`] (for a field already
/// checked, such as one held on a device).
pub(crate) fn validate_view(camera: &Camera, config: &RasterConfig) -> Result<(), SplatError> {
    camera.validate()?;
    if !(config.near_m.is_finite() && config.near_m > 0.0) {
        return Err(SplatError::InvalidConfig {
            name: "near_m",
            problem: format!("must be finite and positive, got {}", config.near_m),
        });
    }
    if !(config.blur_px2.is_finite() && config.blur_px2 >= 0.0) {
        return Err(SplatError::InvalidConfig {
            name: "blur_px2",
            problem: format!("must be finite and non-negative, got {}", config.blur_px2),
        });
    }
    Ok(())
}

pub(crate) fn build_jobs(
    camera: &Camera,
    pixels: Pixels<'_>,
    cam: &CamPre,
) -> Result<(Vec<Job>, Vec<[u32; 3]>), SplatError> {
    let mut jobs = Vec::new();
    let mut pix = Vec::new();
    match pixels {
        Pixels::Full => {
            pix.reserve(camera.pixel_count());
            for ty in 0..cam.tiles_y {
                for tx in 0..cam.tiles_x {
                    let start = pix.len() as u32;
                    // 4 x 2 pixel blocks, so each group of 8 lanes covers a compact box.
                    for by in (0..TILE_SIZE).step_by(2) {
                        for bx in (0..TILE_SIZE).step_by(4) {
                            for dy in 0..2 {
                                for dx in 0..4 {
                                    let (u, v) =
                                        (tx * TILE_SIZE + bx + dx, ty * TILE_SIZE + by + dy);
                                    if u < camera.width && v < camera.height {
                                        pix.push([u, v, v * camera.width + u]);
                                    }
                                }
                            }
                        }
                    }
                    jobs.push(Job {
                        tile: ty * cam.tiles_x + tx,
                        start,
                        end: pix.len() as u32,
                    });
                }
            }
        }
        Pixels::Sparse(samples) => {
            let mut keyed = Vec::with_capacity(samples.len());
            for (index, &[u, v]) in samples.iter().enumerate() {
                check_sample(camera, index, [u, v])?;
                let tile = (v / TILE_SIZE) * cam.tiles_x + u / TILE_SIZE;
                keyed.push((tile, index as u32, u, v));
            }
            keyed.sort_unstable();
            for &(tile, index, u, v) in &keyed {
                if jobs.last().is_none_or(|j: &Job| j.tile != tile) {
                    jobs.push(Job {
                        tile,
                        start: pix.len() as u32,
                        end: pix.len() as u32,
                    });
                }
                pix.push([u, v, index]);
                if let Some(job) = jobs.last_mut() {
                    job.end = pix.len() as u32;
                }
            }
        }
    }
    Ok((jobs, pix))
}

/// Bins visible splats into the tiles that have jobs, each tile sorted front to back
/// (camera z, then visible index).
pub(crate) fn bin(proj: &[Projected], jobs: &[Job], cam: &CamPre) -> (Vec<u32>, Vec<u32>) {
    let tile_count = (cam.tiles_x * cam.tiles_y) as usize;
    let mut needed = vec![false; tile_count];
    for job in jobs {
        needed[job.tile as usize] = true;
    }
    let mut counts = vec![0u32; tile_count + 1];
    for p in proj {
        for ty in p.tiles[1]..p.tiles[3] {
            for tx in p.tiles[0]..p.tiles[2] {
                let t = (ty * cam.tiles_x + tx) as usize;
                if needed[t] {
                    counts[t + 1] += 1;
                }
            }
        }
    }
    for t in 0..tile_count {
        counts[t + 1] += counts[t];
    }
    let offsets = counts;
    let mut cursor = offsets.clone();
    let mut keys = vec![0u64; offsets[tile_count] as usize];
    for (s, p) in proj.iter().enumerate() {
        let key_hi = u64::from(p.depth.to_bits()) << 32;
        for ty in p.tiles[1]..p.tiles[3] {
            for tx in p.tiles[0]..p.tiles[2] {
                let t = (ty * cam.tiles_x + tx) as usize;
                if needed[t] {
                    keys[cursor[t] as usize] = key_hi | s as u64;
                    cursor[t] += 1;
                }
            }
        }
    }
    // Depth is positive (>= near), so its bit pattern orders like the value.
    let mut slices = Vec::with_capacity(tile_count);
    let mut rest = keys.as_mut_slice();
    for t in 0..tile_count {
        let (head, tail) = rest.split_at_mut((offsets[t + 1] - offsets[t]) as usize);
        slices.push(head);
        rest = tail;
    }
    slices.par_iter_mut().for_each(|s| s.sort_unstable());
    let splats = keys.iter().map(|k| (*k & 0xffff_ffff) as u32).collect();
    (offsets, splats)
}

/// Tile-local packed splat arrays (structure of arrays, contiguous for the inner loop).
pub(crate) struct TileSplats {
    pub(crate) x: Vec<f32>,
    pub(crate) y: Vec<f32>,
    pub(crate) a: Vec<f32>,
    pub(crate) b: Vec<f32>,
    pub(crate) c: Vec<f32>,
    pub(crate) o: Vec<f32>,
    /// `0.5 a` and `0.5 c` (exact halvings, so sigma is bit-identical to `0.5 (a dx^2 + c dy^2) + b dx dy`).
    pub(crate) ha: Vec<f32>,
    pub(crate) hc: Vec<f32>,
    /// Half-extents (px) of the box outside which alpha < 1/255, slightly padded.
    pub(crate) rx: Vec<f32>,
    pub(crate) ry: Vec<f32>,
    pub(crate) feat: Vec<f32>,
}

impl TileSplats {
    /// Whether splat `j`'s box misses the pixel-centre box `[x0, x1] x [y0, y1]`, so that alpha
    /// is below 1/255 at all of its pixels (the forward and backward passes skip it alike).
    #[inline(always)]
    pub(crate) fn misses(&self, j: usize, bounds: [f32; 4]) -> bool {
        let [x0, x1, y0, y1] = bounds;
        self.x[j] + self.rx[j] < x0
            || self.x[j] - self.rx[j] > x1
            || self.y[j] + self.ry[j] < y0
            || self.y[j] - self.ry[j] > y1
    }

    pub(crate) fn gather(list: &[u32], proj: &[Projected], feats: &[f32], dim: usize) -> Self {
        let mut t = TileSplats {
            x: Vec::with_capacity(list.len()),
            y: Vec::with_capacity(list.len()),
            a: Vec::with_capacity(list.len()),
            b: Vec::with_capacity(list.len()),
            c: Vec::with_capacity(list.len()),
            o: Vec::with_capacity(list.len()),
            ha: Vec::with_capacity(list.len()),
            hc: Vec::with_capacity(list.len()),
            rx: Vec::with_capacity(list.len()),
            ry: Vec::with_capacity(list.len()),
            feat: Vec::with_capacity(list.len() * dim),
        };
        for &s in list {
            let p = &proj[s as usize];
            t.x.push(p.xy[0]);
            t.y.push(p.xy[1]);
            t.a.push(p.conic[0]);
            t.b.push(p.conic[1]);
            t.c.push(p.conic[2]);
            t.o.push(p.opacity);
            t.ha.push(0.5 * p.conic[0]);
            t.hc.push(0.5 * p.conic[2]);
            let [rx, ry] = skip_extent(p);
            t.rx.push(rx);
            t.ry.push(ry);
            t.feat
                .extend_from_slice(&feats[s as usize * dim..(s as usize + 1) * dim]);
        }
        t
    }
}

/// Renders `field` from `camera`: the forward pass. Returns the outputs and the state the
/// backward pass needs.
pub fn forward(
    field: &GaussianField,
    camera: &Camera,
    channels: ChannelSet,
    pixels: Pixels<'_>,
    config: &RasterConfig,
) -> Result<(RenderOutput, ForwardState), SplatError> {
    forward_impl(field, camera, channels, pixels, None, config)
}

/// A full render (outputs row-major, as [`forward`] with [`Pixels::Full`]) that composites only
/// the pixels a loss reads: `active` (`[H * W]`) marks them, and every 4 x 2 pixel block with
/// an active pixel is composited with exactly the arithmetic of a full render, so those pixels
/// get a full render's values bit for bit; blocks without one are left at zero (alpha 0) and
/// cost nothing. The state is a full render's (every tile binned), so [`backward`] of it, given
/// a gradient that is zero outside `active`, returns a full render's gradient bit for bit (zero
/// gradients are skipped there too).
pub fn forward_masked(
    field: &GaussianField,
    camera: &Camera,
    channels: ChannelSet,
    active: &[bool],
    config: &RasterConfig,
) -> Result<(RenderOutput, ForwardState), SplatError> {
    check_active(camera, active)?;
    forward_impl(field, camera, channels, Pixels::Full, Some(active), config)
}

/// Refuses an active-pixel mask that is not `[H * W]` for `camera` (every backend's masked
/// render checks this).
pub(crate) fn check_active(camera: &Camera, active: &[bool]) -> Result<(), SplatError> {
    if active.len() != camera.pixel_count() {
        return Err(SplatError::Shape {
            name: "active",
            expected: camera.pixel_count(),
            actual: active.len(),
        });
    }
    Ok(())
}

/// Half-extents (px) of the box outside which a projected splat's alpha is below 1/255,
/// slightly padded: the compositing skips a splat whose box misses a lane group's pixels.
pub(crate) fn skip_extent(p: &Projected) -> [f32; 2] {
    p.radius.map(|r| r * (1.0 + 1e-3) + 1e-2)
}

/// Per Gaussian of `field`: whether, rendered from `camera`, it can add to a pixel `active`
/// (`[H * W]`) marks: its screen box (the half-extents outside which its alpha is below
/// 1/255, as the compositing skips by) grown by one pixel holds an active pixel's centre. A
/// Gaussian outside the set adds exactly nothing to those pixels, and the gradient of a loss
/// that reads only them (through [`forward_masked`]) is zero for it.
pub fn reaches_active_pixels(
    field: &GaussianField,
    camera: &Camera,
    active: &[bool],
    config: &RasterConfig,
) -> Result<Vec<bool>, SplatError> {
    validate_inputs(field, camera, config)?;
    check_active(camera, active)?;
    let cam = CamPre::new(camera, config.near_m, config.blur_px2);
    let (w, h) = (camera.width as usize, camera.height as usize);
    // Summed-area table of the active pixels: `sat[(y) (w + 1) + x]` counts those above and to
    // the left of (x, y).
    let mut sat = vec![0u32; (w + 1) * (h + 1)];
    for y in 0..h {
        let mut row = 0u32;
        for x in 0..w {
            row += u32::from(active[y * w + x]);
            sat[(y + 1) * (w + 1) + x + 1] = sat[y * (w + 1) + x + 1] + row;
        }
    }
    // Pixel index range [lo, hi) whose centres (i + 0.5) lie within `r` of `c`.
    let span = |c: f32, r: f32, n: usize| {
        let lo = (c - r - 0.5).ceil().max(0.0);
        let hi = ((c + r - 0.5).floor() + 1.0).min(n as f32);
        (lo as usize, (hi.max(lo)) as usize)
    };
    Ok((0..field.len())
        .into_par_iter()
        .map(|i| {
            project::project_one(field, i, &cam).is_some_and(|p| {
                let [rx, ry] = skip_extent(&p).map(|r| r + 1.0);
                let (x0, x1) = span(p.xy[0], rx, w);
                let (y0, y1) = span(p.xy[1], ry, h);
                x1 > x0
                    && y1 > y0
                    && sat[y1 * (w + 1) + x1] + sat[y0 * (w + 1) + x0]
                        > sat[y0 * (w + 1) + x1] + sat[y1 * (w + 1) + x0]
            })
        })
        .collect())
}

fn forward_impl(
    field: &GaussianField,
    camera: &Camera,
    channels: ChannelSet,
    pixels: Pixels<'_>,
    active: Option<&[bool]>,
    config: &RasterConfig,
) -> Result<(RenderOutput, ForwardState), SplatError> {
    validate_inputs(field, camera, config)?;
    let cam = CamPre::new(camera, config.near_m, config.blur_px2);
    let layout = FeatureLayout::new(channels, field.latent_dim);
    let dim = layout.dim;

    let projected: Vec<Option<Projected>> = (0..field.len())
        .into_par_iter()
        .map(|i| project::project_one(field, i, &cam))
        .collect();
    let mut vis_ids = Vec::new();
    let mut proj = Vec::new();
    for (i, p) in projected.into_iter().enumerate() {
        if let Some(p) = p {
            vis_ids.push(i as u32);
            proj.push(p);
        }
    }
    let (jobs, pix) = build_jobs(camera, pixels, &cam)?;
    let (tile_offsets, tile_splats) = bin(&proj, &jobs, &cam);
    // Features only for splats some requested tile needs (sparse renders touch few).
    let mut used = vec![false; proj.len()];
    for &s in &tile_splats {
        used[s as usize] = true;
    }
    let mut feats = vec![0.0f32; proj.len() * dim];
    if dim > 0 {
        feats
            .par_chunks_mut(dim)
            .zip(vis_ids.par_iter().zip(proj.par_iter()).zip(used.par_iter()))
            .for_each(|(out, ((&i, p), &u))| {
                if u {
                    project::features_one(field, i as usize, &cam, &layout, p.depth, out);
                }
            });
    }

    // Per pixel in job order, for a masked render: whether it is composited.
    let live: Option<Vec<bool>> = active.map(|a| pix.iter().map(|p| a[p[2] as usize]).collect());
    let results: Vec<(Vec<f32>, Vec<f32>, Vec<u32>)> = jobs
        .par_iter()
        .map(|job| {
            let range = job.start as usize..job.end as usize;
            let composited = live.as_deref().map(|l| &l[range.clone()]);
            if composited.is_some_and(|c| !c.contains(&true)) {
                let n = range.len();
                return (vec![0.0; n * dim], vec![1.0; n], vec![0; n]);
            }
            let list = &tile_splats[tile_offsets[job.tile as usize] as usize
                ..tile_offsets[job.tile as usize + 1] as usize];
            let tile = TileSplats::gather(list, &proj, &feats, dim);
            forward_job(&tile, &pix[range], composited, dim)
        })
        .collect();

    let pixel_count = match pixels {
        Pixels::Full => camera.pixel_count(),
        Pixels::Sparse(s) => s.len(),
    };
    let mut output = RenderOutput::zeros(pixel_count, channels, field.latent_dim);
    let mut t_final = Vec::with_capacity(pix.len());
    let mut n_contrib = Vec::with_capacity(pix.len());
    for (job, (out, t_out, n_out)) in jobs.iter().zip(&results) {
        for (k, p) in pix[job.start as usize..job.end as usize].iter().enumerate() {
            let o = p[2] as usize;
            let f = &out[k * dim..(k + 1) * dim];
            scatter_pixel(&mut output, &layout, o, f);
            output.alpha[o] = 1.0 - t_out[k];
        }
        t_final.extend_from_slice(t_out);
        n_contrib.extend_from_slice(n_out);
    }
    let state = ForwardState {
        camera: *camera,
        config: *config,
        layout,
        gaussian_count: field.len(),
        pixel_count,
        vis_ids,
        proj,
        feats,
        tile_offsets,
        tile_splats,
        used,
        jobs,
        pix,
        t_final,
        n_contrib,
    };
    Ok((output, state))
}

pub(crate) fn scatter_pixel(
    output: &mut RenderOutput,
    layout: &FeatureLayout,
    o: usize,
    f: &[f32],
) {
    if let Some(at) = layout.rgb {
        output.rgb[3 * o..3 * o + 3].copy_from_slice(&f[at..at + 3]);
    }
    if let Some(at) = layout.depth {
        output.depth[o] = f[at];
    }
    if let Some(at) = layout.normal {
        output.normal[3 * o..3 * o + 3].copy_from_slice(&f[at..at + 3]);
    }
    if let Some(at) = layout.latent {
        let d = layout.latent_dim;
        output.latent[d * o..d * (o + 1)].copy_from_slice(&f[at..at + d]);
    }
}

/// Refuses a backward whose field or gradient does not belong to the forward that rendered
/// `gaussian_count` Gaussians into `pixel_count` pixels (every backend's backward checks this).
pub(crate) fn check_backward_inputs(
    (field_len, latent_dim): (usize, usize),
    gaussian_count: usize,
    pixel_count: usize,
    grad: &RenderOutput,
) -> Result<(), SplatError> {
    if field_len != gaussian_count {
        return Err(SplatError::StateMismatch {
            problem: format!("field has {field_len} Gaussians, forward had {gaussian_count}"),
        });
    }
    let p = pixel_count;
    if grad.pixel_count != p {
        return Err(SplatError::StateMismatch {
            problem: format!("gradient has {} pixels, forward had {p}", grad.pixel_count),
        });
    }
    check_grad_shape("grad.rgb", &grad.rgb, p, 3)?;
    check_grad_shape("grad.depth", &grad.depth, p, 1)?;
    check_grad_shape("grad.normal", &grad.normal, p, 3)?;
    check_grad_shape("grad.latent", &grad.latent, p, latent_dim)?;
    check_grad_shape("grad.alpha", &grad.alpha, p, 1)?;
    Ok(())
}

/// Refuses sample `index` at `(u, v)` when it lies outside `camera`'s image.
pub(crate) fn check_sample(
    camera: &Camera,
    index: usize,
    [u, v]: [u32; 2],
) -> Result<(), SplatError> {
    if u >= camera.width || v >= camera.height {
        return Err(SplatError::PixelOutOfRange {
            index,
            u,
            v,
            width: camera.width,
            height: camera.height,
        });
    }
    Ok(())
}

fn check_grad_shape(
    name: &'static str,
    v: &[f32],
    pixels: usize,
    per: usize,
) -> Result<(), SplatError> {
    if !v.is_empty() && v.len() != pixels * per {
        return Err(SplatError::Shape {
            name,
            expected: pixels * per,
            actual: v.len(),
        });
    }
    Ok(())
}

/// Gathers d loss / d packed features and d loss / d alpha of output pixel `o`.
pub(crate) fn gather_grad(
    grad: &RenderOutput,
    layout: &FeatureLayout,
    o: usize,
    g: &mut [f32],
) -> f32 {
    g.fill(0.0);
    if let Some(at) = layout.rgb
        && !grad.rgb.is_empty()
    {
        g[at..at + 3].copy_from_slice(&grad.rgb[3 * o..3 * o + 3]);
    }
    if let Some(at) = layout.depth
        && !grad.depth.is_empty()
    {
        g[at] = grad.depth[o];
    }
    if let Some(at) = layout.normal
        && !grad.normal.is_empty()
    {
        g[at..at + 3].copy_from_slice(&grad.normal[3 * o..3 * o + 3]);
    }
    if let Some(at) = layout.latent
        && !grad.latent.is_empty()
    {
        let d = layout.latent_dim;
        g[at..at + d].copy_from_slice(&grad.latent[d * o..d * (o + 1)]);
    }
    grad.alpha.get(o).copied().unwrap_or(0.0)
}

/// Whether output pixel `o` has a non-zero d loss / d output in any channel `layout` renders
/// (or in alpha).
fn pixel_has_grad(grad: &RenderOutput, layout: &FeatureLayout, o: usize) -> bool {
    let any = |v: &[f32], per: usize| {
        !v.is_empty() && v[per * o..per * (o + 1)].iter().any(|&x| x != 0.0)
    };
    (layout.rgb.is_some() && any(&grad.rgb, 3))
        || (layout.depth.is_some() && any(&grad.depth, 1))
        || (layout.normal.is_some() && any(&grad.normal, 3))
        || (layout.latent.is_some() && any(&grad.latent, layout.latent_dim))
        || any(&grad.alpha, 1)
}

/// Per-splat gradient row: `[x, y, conic a, b, c, opacity, features F]`.
const GEOM: usize = 6;

/// The backward pass: d loss / d every field parameter, given d loss / d outputs of the
/// forward that produced `state` (same field, unchanged).
pub fn backward(
    field: &GaussianField,
    state: &ForwardState,
    grad: &RenderOutput,
) -> Result<FieldGrad, SplatError> {
    check_backward_inputs(
        (field.len(), field.latent_dim),
        state.gaussian_count,
        state.pixel_count,
        grad,
    )?;
    let layout = &state.layout;
    let dim = layout.dim;
    let row = GEOM + dim;
    let proj = &state.proj;

    // A pixel whose gradient is zero in every channel adds exactly zero to every splat's row
    // (each term is a product with it), so tiles and lane groups without a non-zero gradient
    // are skipped: the result is the same bit for bit, at a cost that follows the pixels a
    // loss reads (a masked loss, a masked render).
    let has_grad: Vec<bool> = state
        .pix
        .iter()
        .map(|p| pixel_has_grad(grad, layout, p[2] as usize))
        .collect();
    let partials: Vec<Vec<f32>> = state
        .jobs
        .par_iter()
        .map(|job| {
            if !has_grad[job.start as usize..job.end as usize]
                .iter()
                .any(|&h| h)
            {
                return Vec::new();
            }
            let list = &state.tile_splats[state.tile_offsets[job.tile as usize] as usize
                ..state.tile_offsets[job.tile as usize + 1] as usize];
            let tile = TileSplats::gather(list, proj, &state.feats, dim);
            backward_job(&tile, state, job, grad, &has_grad, dim)
        })
        .collect();

    // Fixed-order reduction: tiles in job order, splats in tile order (a skipped tile adds
    // nothing).
    let mut vis_grad = vec![0.0f32; proj.len() * row];
    for (job, local) in state.jobs.iter().zip(&partials) {
        if local.is_empty() {
            continue;
        }
        let list = &state.tile_splats[state.tile_offsets[job.tile as usize] as usize
            ..state.tile_offsets[job.tile as usize + 1] as usize];
        for (l, &s) in list.iter().enumerate() {
            let dst = &mut vis_grad[s as usize * row..(s as usize + 1) * row];
            for (d, v) in dst.iter_mut().zip(&local[l * row..(l + 1) * row]) {
                *d += *v;
            }
        }
    }

    let cam = CamPre::new(&state.camera, state.config.near_m, state.config.blur_px2);
    // The projection backward is linear in a splat's row, so a row of zeros (a splat no
    // differentiated pixel reached) gives zeros and is skipped (those Gaussians' gradients
    // stay at zero).
    let geom: Vec<Option<project::GeomGrad>> = state
        .vis_ids
        .par_iter()
        .zip(vis_grad.par_chunks(row))
        .map(|(&i, gr)| {
            gr.iter()
                .any(|&v| v != 0.0)
                .then(|| project::backward_one(field, i as usize, &cam, layout, gr))
        })
        .collect();

    let mut out = FieldGrad::zeros_like(field);
    let k = field.sh_coeffs();
    let d = field.latent_dim;
    for (s, (&i, gg)) in state.vis_ids.iter().zip(&geom).enumerate() {
        if !state.used[s] {
            continue;
        }
        let i = i as usize;
        let gr = &vis_grad[s * row..(s + 1) * row];
        if let Some(gg) = gg {
            out.means[3 * i..3 * i + 3].copy_from_slice(&gg.mean);
            out.log_scales[3 * i..3 * i + 3].copy_from_slice(&gg.log_scale);
            out.rotations[4 * i..4 * i + 4].copy_from_slice(&gg.rotation);
            out.opacity_logits[i] = gg.opacity_logit;
            if layout.rgb.is_some() {
                let dst = &mut out.sh[3 * k * i..3 * k * (i + 1)];
                for (c, basis) in gg.basis.iter().take(k).enumerate() {
                    for ch in 0..3 {
                        dst[3 * c + ch] = basis * gg.rgb_grad[ch];
                    }
                }
            }
        }
        if let Some(at) = layout.latent {
            out.latents[d * i..d * (i + 1)].copy_from_slice(&gr[GEOM + at..GEOM + at + d]);
        }
        out.mean2d_norm[i] = (gr[0] * gr[0] + gr[1] * gr[1]).sqrt();
        out.radius_px[i] = proj[s].radius[0].max(proj[s].radius[1]);
    }
    if state.config.check == CheckMode::Finite {
        out.check_finite(field)?;
    }
    Ok(out)
}

/// Pixels composited together: one lane each, so the inner loops vectorise.
///
/// [`forward_job`] and [`backward_job`] are compiled several times by `multiversion` and the
/// widest the CPU supports is picked at run time (AVX-512 / AVX2 / AVX / baseline SSE2), so the
/// 8 lanes fill one register without `target-cpu`. The clones run the same IEEE operations per
/// lane (Rust never contracts `a * b + c` into an FMA, and lane sums keep their order), so
/// results are bit-identical whichever clone runs. Measured (criterion, 100k Gaussians
/// 640 x 480, 2-core box): forward ~1.4x with AVX2 and ~2x with AVX-512 over SSE2;
/// backward ~1.07x with AVX2 and no gain from AVX-512, so it has no AVX-512 clone.
pub(crate) const LANES: usize = 8;

/// The box `[x0, x1, y0, y1]` of the given pixel centres.
pub(crate) fn lane_bounds(px: &[f32], py: &[f32]) -> [f32; 4] {
    let mut b = [
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
    ];
    for (&x, &y) in px.iter().zip(py) {
        b[0] = b[0].min(x);
        b[1] = b[1].max(x);
        b[2] = b[2].min(y);
        b[3] = b[3].max(y);
    }
    b
}

/// Composites the pixels of one job front to back, `LANES` pixels at a time. Returns packed
/// features `[pixels, F]`, final transmittance and contributor count per pixel.
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512bw+avx512dq",
    "x86_64+avx2+fma",
    "x86_64+avx"
))]
fn forward_job(
    tile: &TileSplats,
    pix: &[[u32; 3]],
    composited: Option<&[bool]>,
    dim: usize,
) -> (Vec<f32>, Vec<f32>, Vec<u32>) {
    let npix = pix.len();
    let mut out = vec![0.0f32; npix * dim];
    let mut t_out = vec![1.0f32; npix];
    let mut n_out = vec![0u32; npix];
    let mut acc = vec![[0.0f32; LANES]; dim];
    let len = tile.x.len();
    for (g, group) in pix.chunks(LANES).enumerate() {
        // A group no loss reads stays at zero, transmittance 1 (lanes are independent, so
        // skipping it changes no other pixel).
        if composited.is_some_and(|c| !c[g * LANES..g * LANES + group.len()].contains(&true)) {
            continue;
        }
        let mut px = [0.0f32; LANES];
        let mut py = [0.0f32; LANES];
        let mut live = [false; LANES];
        for (l, p) in group.iter().enumerate() {
            px[l] = p[0] as f32 + 0.5;
            py[l] = p[1] as f32 + 0.5;
            live[l] = true;
        }
        let bounds = lane_bounds(&px[..group.len()], &py[..group.len()]);
        let mut t = [1.0f32; LANES];
        let mut n = [0u32; LANES];
        for a in acc.iter_mut() {
            *a = [0.0; LANES];
        }
        for j in 0..len {
            if tile.misses(j, bounds) {
                continue;
            }
            let (xj, yj, bj, oj) = (tile.x[j], tile.y[j], tile.b[j], tile.o[j]);
            let (haj, hcj) = (tile.ha[j], tile.hc[j]);
            let mut w = [0.0f32; LANES];
            for l in 0..LANES {
                let dx = xj - px[l];
                let dy = yj - py[l];
                let sigma = haj * dx * dx + hcj * dy * dy + bj * dx * dy;
                let alpha = (oj * exp_nonpositive(-sigma)).min(MAX_ALPHA);
                let next = t[l] * (1.0 - alpha);
                let valid = live[l] & (sigma >= 0.0) & (alpha >= ALPHA_THRESHOLD);
                let stop = valid & (next <= TRANSMITTANCE_THRESHOLD);
                let take = valid & !stop;
                live[l] &= !stop;
                w[l] = if take { alpha * t[l] } else { 0.0 };
                t[l] = if take { next } else { t[l] };
                n[l] = if take { j as u32 + 1 } else { n[l] };
            }
            let feat = &tile.feat[j * dim..(j + 1) * dim];
            for (a, v) in acc.iter_mut().zip(feat) {
                for l in 0..LANES {
                    a[l] += w[l] * v;
                }
            }
            if !live.iter().any(|&x| x) {
                break;
            }
        }
        for l in 0..group.len() {
            let k = g * LANES + l;
            for (f, a) in acc.iter().enumerate() {
                out[k * dim + f] = a[l];
            }
            t_out[k] = t[l];
            n_out[k] = n[l];
        }
    }
    (out, t_out, n_out)
}

/// Backward of [`forward_job`]: per-splat gradient rows `[tile splats, GEOM + F]`, walking each
/// group of `LANES` pixels back to front from its last contributor. Lane sums are taken in lane
/// order, so the result is deterministic.
#[multiversion(targets("x86_64+avx2+fma", "x86_64+avx"))]
fn backward_job(
    tile: &TileSplats,
    state: &ForwardState,
    job: &Job,
    grad: &RenderOutput,
    has_grad: &[bool],
    dim: usize,
) -> Vec<f32> {
    let row = GEOM + dim;
    let len = tile.x.len();
    let mut local = vec![0.0f32; len * row];
    let mut g = vec![[0.0f32; LANES]; dim];
    let mut behind = vec![[0.0f32; LANES]; dim];
    let mut gpix = vec![0.0f32; dim];
    let start = job.start as usize;
    let end = job.end as usize;
    let mut k0 = start;
    while k0 < end {
        let k1 = (k0 + LANES).min(end);
        if !has_grad[k0..k1].iter().any(|&h| h) {
            k0 = k1;
            continue;
        }
        let mut px = [0.0f32; LANES];
        let mut py = [0.0f32; LANES];
        let mut g_alpha_out = [0.0f32; LANES];
        let mut t_final = [1.0f32; LANES];
        let mut n = [0u32; LANES];
        for gf in g.iter_mut() {
            *gf = [0.0; LANES];
        }
        for (l, k) in (k0..k1).enumerate() {
            let [u, v, o] = state.pix[k];
            px[l] = u as f32 + 0.5;
            py[l] = v as f32 + 0.5;
            g_alpha_out[l] = gather_grad(grad, &state.layout, o as usize, &mut gpix);
            for (gf, value) in g.iter_mut().zip(&gpix) {
                gf[l] = *value;
            }
            t_final[l] = state.t_final[k];
            n[l] = state.n_contrib[k];
        }
        for b in behind.iter_mut() {
            *b = [0.0; LANES];
        }
        let bounds = lane_bounds(&px[..k1 - k0], &py[..k1 - k0]);
        let mut t = t_final;
        let jmax = n.iter().copied().max().unwrap_or(0) as usize;
        for j in (0..jmax).rev() {
            if tile.misses(j, bounds) {
                continue;
            }
            let (xj, yj, aj, bj, cj, oj) = (
                tile.x[j], tile.y[j], tile.a[j], tile.b[j], tile.c[j], tile.o[j],
            );
            let (haj, hcj) = (tile.ha[j], tile.hc[j]);
            let mut dxs = [0.0f32; LANES];
            let mut dys = [0.0f32; LANES];
            let mut w = [0.0f32; LANES];
            let mut t_i = [0.0f32; LANES];
            let mut inv_one_minus = [0.0f32; LANES];
            let mut ga = [0.0f32; LANES];
            let mut gauss = [0.0f32; LANES];
            let mut raw = [0.0f32; LANES];
            let mut valid = [false; LANES];
            for l in 0..LANES {
                let dx = xj - px[l];
                let dy = yj - py[l];
                let sigma = haj * dx * dx + hcj * dy * dy + bj * dx * dy;
                let e = exp_nonpositive(-sigma);
                let r = oj * e;
                let alpha = r.min(MAX_ALPHA);
                let ok = ((j as u32) < n[l]) & (sigma >= 0.0) & (alpha >= ALPHA_THRESHOLD);
                let inv = 1.0 / (1.0 - alpha);
                let ti = t[l] * inv;
                dxs[l] = dx;
                dys[l] = dy;
                valid[l] = ok;
                inv_one_minus[l] = inv;
                t_i[l] = ti;
                w[l] = if ok { alpha * ti } else { 0.0 };
                ga[l] = g_alpha_out[l] * t_final[l] * inv;
                gauss[l] = e;
                raw[l] = r;
            }
            let feat = &tile.feat[j * dim..(j + 1) * dim];
            let out = &mut local[j * row..(j + 1) * row];
            for f in 0..dim {
                let v = feat[f];
                let gf = &g[f];
                let bf = &mut behind[f];
                let mut sum = 0.0f32;
                for l in 0..LANES {
                    ga[l] += gf[l] * (v * t_i[l] - bf[l] * inv_one_minus[l]);
                    sum += w[l] * gf[l];
                    bf[l] += w[l] * v;
                }
                out[GEOM + f] += sum;
            }
            let mut sums = [0.0f32; 6];
            for l in 0..LANES {
                let unclamped = valid[l] & (raw[l] <= MAX_ALPHA);
                let g_sigma = if unclamped { -raw[l] * ga[l] } else { 0.0 };
                let g_op = if unclamped { gauss[l] * ga[l] } else { 0.0 };
                let (dx, dy) = (dxs[l], dys[l]);
                sums[0] += g_sigma * (aj * dx + bj * dy);
                sums[1] += g_sigma * (cj * dy + bj * dx);
                sums[2] += g_sigma * 0.5 * dx * dx;
                sums[3] += g_sigma * dx * dy;
                sums[4] += g_sigma * 0.5 * dy * dy;
                sums[5] += g_op;
                t[l] = if valid[l] { t_i[l] } else { t[l] };
            }
            for (o, s) in out.iter_mut().zip(sums) {
                *o += s;
            }
        }
        k0 = k1;
    }
    local
}
