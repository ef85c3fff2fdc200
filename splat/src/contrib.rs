//! Latent-only rendering and gradients on frozen geometry (issue: cheap feature iterations).
//!
//! When only the latents change (the feature stage trains on frozen geometry), a sparse render
//! is linear in the latents: `latent(p) = sum_i w_i(p) l_i` with `w_i = alpha_i T_i`, and
//! `d Loss / d l_i = sum_p w_i(p) g(p)` where `g(p) = d Loss / d latent(p)`. The weights depend
//! on the geometry only, so they can be computed once per view and pixel set.
//!
//! - [`FrozenView`]: one view's projection and 16 x 16 tile binning of every tile, computed once
//!   (exactly the forward pass's: same culling, clamps, per-tile order).
//! - [`FrozenView::contributions`]: per sampled pixel its contributors in compositing order
//!   (CSR: offsets, Gaussian indices, weights `alpha T`) and its accumulated alpha, from the same
//!   lane-grouped compositing as [`crate::raster::forward`] (alpha clamp 0.99, skip below 1/255,
//!   exclusive stop at T <= 1e-4, the same pixel-group bounds test), so the weights are the
//!   forward's bit for bit.
//! - [`Contributions::render_latent`]: the latent channel; it sums `w_i l_i` in the forward's
//!   order starting from 0, so it equals the forward's latent output bit for bit (finite latents).
//! - [`Contributions::latent_grad`]: the latent gradient as rows of the touched Gaussians only
//!   ([`RowGrad`]); it sums in pixel order, not the backward's tile / lane order, so it equals
//!   [`crate::raster::backward`]'s latent gradient to float rounding.
//!
//! Background and alpha: like the forward pass, the latent is not divided by accumulated alpha
//! and no background is added; callers composite their own with `1 - alpha`.

use multiversion::multiversion;
use rayon::prelude::*;

use crate::camera::Camera;
use crate::error::SplatError;
use crate::fastmath::exp_nonpositive;
use crate::field::GaussianField;
use crate::project::{self, ALPHA_THRESHOLD, CamPre, Projected};
use crate::raster::{
    Job, LANES, MAX_ALPHA, Pixels, RasterConfig, TRANSMITTANCE_THRESHOLD, TileSplats, bin,
    build_jobs, lane_bounds, validate_inputs,
};

/// One view's frozen projection and binning: everything of a sparse forward pass that does not
/// depend on the latents or on the sampled pixels.
///
/// Memory: `56 B` per visible Gaussian (projected splat and index) plus `4 B` per (tile,
/// Gaussian) intersection plus `4 B` per tile ([`FrozenView::memory_bytes`]).
#[derive(Clone, Debug)]
pub struct FrozenView {
    camera: Camera,
    cam: CamPre,
    gaussian_count: usize,
    vis_ids: Vec<u32>,
    proj: Vec<Projected>,
    tile_offsets: Vec<u32>,
    tile_splats: Vec<u32>,
}

impl FrozenView {
    /// Projects every Gaussian of `field` into `camera` and bins every tile. The field's
    /// geometry (means, scales, rotations, opacity) must not change while the view is used;
    /// latents may.
    pub fn new(
        field: &GaussianField,
        camera: &Camera,
        config: &RasterConfig,
    ) -> Result<Self, SplatError> {
        validate_inputs(field, camera, config)?;
        let cam = CamPre::new(camera, config.near_m, config.blur_px2);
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
        let jobs: Vec<Job> = (0..cam.tiles_x * cam.tiles_y)
            .map(|tile| Job {
                tile,
                start: 0,
                end: 0,
            })
            .collect();
        let (tile_offsets, tile_splats) = bin(&proj, &jobs, &cam);
        Ok(Self {
            camera: *camera,
            cam,
            gaussian_count: field.len(),
            vis_ids,
            proj,
            tile_offsets,
            tile_splats,
        })
    }

    /// The camera the view was built for.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Number of Gaussians of the field the view was built from.
    pub fn gaussian_count(&self) -> usize {
        self.gaussian_count
    }

    /// Number of Gaussians that survived culling.
    pub fn visible_count(&self) -> usize {
        self.vis_ids.len()
    }

    /// Bytes this view holds.
    pub fn memory_bytes(&self) -> usize {
        self.vis_ids.len() * (4 + size_of::<Projected>())
            + 4 * (self.tile_offsets.len() + self.tile_splats.len())
    }

    /// The contributors of each of `pixels` (`(u, v)` pairs; outputs in this order).
    pub fn contributions(&self, pixels: &[[u32; 2]]) -> Result<Contributions, SplatError> {
        let (jobs, pix) = build_jobs(&self.camera, Pixels::Sparse(pixels), &self.cam)?;
        let results: Vec<JobContrib> = jobs
            .par_iter()
            .map(|job| {
                let list = self.tile_list(job.tile);
                let tile = TileSplats::gather(list, &self.proj, &[], 0);
                let mut r = contrib_job(&tile, &pix[job.start as usize..job.end as usize]);
                for j in &mut r.splats {
                    *j = self.vis_ids[list[*j as usize] as usize];
                }
                r
            })
            .collect();
        let p = pixels.len();
        let mut counts = vec![0u32; p];
        let mut alpha = vec![0.0f32; p];
        for (job, r) in jobs.iter().zip(&results) {
            for (k, px) in pix[job.start as usize..job.end as usize].iter().enumerate() {
                counts[px[2] as usize] = r.offsets[k + 1] - r.offsets[k];
                alpha[px[2] as usize] = 1.0 - r.t_final[k];
            }
        }
        let mut offsets = Vec::with_capacity(p + 1);
        let mut total = 0usize;
        offsets.push(0usize);
        for c in &counts {
            total += *c as usize;
            offsets.push(total);
        }
        let mut gaussians = vec![0u32; total];
        let mut weights = vec![0.0f32; total];
        for (job, r) in jobs.iter().zip(&results) {
            for (k, px) in pix[job.start as usize..job.end as usize].iter().enumerate() {
                let (s0, s1) = (r.offsets[k] as usize, r.offsets[k + 1] as usize);
                let o = offsets[px[2] as usize];
                gaussians[o..o + s1 - s0].copy_from_slice(&r.splats[s0..s1]);
                weights[o..o + s1 - s0].copy_from_slice(&r.weights[s0..s1]);
            }
        }
        Ok(Contributions {
            gaussian_count: self.gaussian_count,
            offsets,
            gaussians,
            weights,
            alpha,
        })
    }

    fn tile_list(&self, tile: u32) -> &[u32] {
        &self.tile_splats[self.tile_offsets[tile as usize] as usize
            ..self.tile_offsets[tile as usize + 1] as usize]
    }
}

/// [`FrozenView::new`] then [`FrozenView::contributions`]: the contributors of a one-off
/// sparse render.
pub fn contributions(
    field: &GaussianField,
    camera: &Camera,
    pixels: &[[u32; 2]],
    config: &RasterConfig,
) -> Result<Contributions, SplatError> {
    FrozenView::new(field, camera, config)?.contributions(pixels)
}

/// Per sampled pixel, the Gaussians that contribute to it, front to back, with their weights
/// `w = alpha T` (CSR), and its accumulated alpha `1 - T_final`.
///
/// Memory: `8 B` per (pixel, contributor) entry plus `12 B` per pixel
/// ([`Contributions::memory_bytes`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Contributions {
    gaussian_count: usize,
    offsets: Vec<usize>,
    gaussians: Vec<u32>,
    weights: Vec<f32>,
    alpha: Vec<f32>,
}

impl Contributions {
    /// Number of pixels P.
    pub fn pixel_count(&self) -> usize {
        self.alpha.len()
    }

    /// Number of Gaussians of the field the contributions were computed for.
    pub fn gaussian_count(&self) -> usize {
        self.gaussian_count
    }

    /// Total (pixel, contributor) entries.
    pub fn entry_count(&self) -> usize {
        self.gaussians.len()
    }

    /// Bytes held.
    pub fn memory_bytes(&self) -> usize {
        8 * self.gaussians.len() + 12 * self.alpha.len()
    }

    /// Pixel `p`'s contributors (field indices) and weights, front to back; empty when `p` is
    /// out of range.
    pub fn pixel(&self, p: usize) -> (&[u32], &[f32]) {
        match (self.offsets.get(p), self.offsets.get(p + 1)) {
            (Some(&a), Some(&b)) => (&self.gaussians[a..b], &self.weights[a..b]),
            _ => (&[], &[]),
        }
    }

    /// `[P]` accumulated alpha `1 - T_final`, as the forward pass's `alpha` output.
    pub fn alpha(&self) -> &[f32] {
        &self.alpha
    }

    fn check_field(&self, field: &GaussianField) -> Result<(), SplatError> {
        if field.len() != self.gaussian_count {
            return Err(SplatError::StateMismatch {
                problem: format!(
                    "field has {} Gaussians, contributions were computed for {}",
                    field.len(),
                    self.gaussian_count
                ),
            });
        }
        Ok(())
    }

    /// `[P, D]` latent channel of `field` (D = `field.latent_dim`): `sum_i w_i l_i` per pixel,
    /// bit-identical to [`crate::raster::forward`]'s latent output for the same geometry.
    pub fn render_latent(&self, field: &GaussianField) -> Result<Vec<f32>, SplatError> {
        self.check_field(field)?;
        let dim = field.latent_dim;
        let mut out = vec![0.0f32; self.pixel_count() * dim];
        if dim == 0 {
            return Ok(out);
        }
        let latents = &field.latents;
        out.par_chunks_mut(dim).enumerate().for_each(|(p, acc)| {
            let (a, b) = (self.offsets[p], self.offsets[p + 1]);
            for (&g, &w) in self.gaussians[a..b].iter().zip(&self.weights[a..b]) {
                let l = &latents[g as usize * dim..(g as usize + 1) * dim];
                for (o, v) in acc.iter_mut().zip(l) {
                    *o += w * v;
                }
            }
        });
        Ok(out)
    }

    /// d loss / d latents from `grad_latent` = d loss / d latent output (`[P, D]`), for the
    /// Gaussians that contribute to some pixel ([`RowGrad`]; every other row is zero). Sums in
    /// pixel order, so it equals [`crate::raster::backward`]'s latent gradient to float
    /// rounding.
    pub fn latent_grad(&self, grad_latent: &[f32], dim: usize) -> Result<RowGrad, SplatError> {
        let p = self.pixel_count();
        if grad_latent.len() != p * dim {
            return Err(SplatError::Shape {
                name: "grad_latent",
                expected: p * dim,
                actual: grad_latent.len(),
            });
        }
        // Transpose the CSR (counting sort by Gaussian; entries keep pixel order).
        let mut row_of = vec![u32::MAX; self.gaussian_count];
        let mut rows = Vec::new();
        for &g in &self.gaussians {
            if row_of[g as usize] == u32::MAX {
                row_of[g as usize] = 0;
                rows.push(g);
            }
        }
        rows.sort_unstable();
        for (r, &g) in rows.iter().enumerate() {
            row_of[g as usize] = r as u32;
        }
        let mut starts = vec![0usize; rows.len() + 1];
        for &g in &self.gaussians {
            starts[row_of[g as usize] as usize + 1] += 1;
        }
        for r in 0..rows.len() {
            starts[r + 1] += starts[r];
        }
        let mut cursor = starts.clone();
        let mut entries = vec![(0u32, 0.0f32); self.gaussians.len()];
        for px in 0..p {
            let (a, b) = (self.offsets[px], self.offsets[px + 1]);
            for (&g, &w) in self.gaussians[a..b].iter().zip(&self.weights[a..b]) {
                let r = row_of[g as usize] as usize;
                entries[cursor[r]] = (px as u32, w);
                cursor[r] += 1;
            }
        }
        let mut values = vec![0.0f32; rows.len() * dim];
        if dim > 0 {
            values.par_chunks_mut(dim).enumerate().for_each(|(r, acc)| {
                for &(px, w) in &entries[starts[r]..starts[r + 1]] {
                    let g = &grad_latent[px as usize * dim..(px as usize + 1) * dim];
                    for (o, v) in acc.iter_mut().zip(g) {
                        *o += w * v;
                    }
                }
            });
        }
        Ok(RowGrad { dim, rows, values })
    }
}

/// A gradient that is zero outside some rows: `values[r]` is the gradient row of Gaussian
/// `rows[r]`.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct RowGrad {
    /// Row length D.
    pub dim: usize,
    /// Gaussian indices of the non-zero rows, ascending.
    pub rows: Vec<u32>,
    /// `[rows, D]` the rows.
    pub values: Vec<f32>,
}

impl RowGrad {
    /// Adds the rows into a dense `[N, D]` array.
    pub fn add_into(&self, dense: &mut [f32]) -> Result<(), SplatError> {
        let d = self.dim;
        self.check_dense(dense)?;
        for (&g, v) in self.rows.iter().zip(self.values.chunks_exact(d.max(1))) {
            for (o, x) in dense[g as usize * d..(g as usize + 1) * d]
                .iter_mut()
                .zip(v)
            {
                *o += x;
            }
        }
        Ok(())
    }

    /// Zeroes this gradient's rows in a dense `[N, D]` array (undoes [`RowGrad::add_into`] on a
    /// buffer that was zero).
    pub fn clear_in(&self, dense: &mut [f32]) -> Result<(), SplatError> {
        let d = self.dim;
        self.check_dense(dense)?;
        for &g in &self.rows {
            dense[g as usize * d..(g as usize + 1) * d].fill(0.0);
        }
        Ok(())
    }

    fn check_dense(&self, dense: &[f32]) -> Result<(), SplatError> {
        let need = self.rows.last().map_or(0, |&g| (g as usize + 1) * self.dim);
        if dense.len() < need || (self.dim > 0 && !dense.len().is_multiple_of(self.dim)) {
            return Err(SplatError::Shape {
                name: "dense latent gradient",
                expected: need,
                actual: dense.len(),
            });
        }
        Ok(())
    }
}

/// One job's contributors: CSR over the job's pixels (job order), tile-local splat indices
/// (replaced by field indices by the caller), weights and final transmittance.
struct JobContrib {
    offsets: Vec<u32>,
    splats: Vec<u32>,
    weights: Vec<f32>,
    t_final: Vec<f32>,
}

/// [`crate::raster::forward`]'s compositing of one job without features: the same lane groups,
/// bounds test, alpha, skip, clamp and stop, recording each taken splat and its weight.
///
/// Kept as a copy of `raster::forward_job`'s loop on purpose: sharing the per-splat lane step
/// through an inlined helper measured the full forward pass 17 % slower (criterion
/// `raster_640x480_100k/forward_rgb_depth`, 2-core box); `tests/contrib.rs` checks the two agree
/// bit for bit.
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512bw+avx512dq",
    "x86_64+avx2+fma",
    "x86_64+avx"
))]
fn contrib_job(tile: &TileSplats, pix: &[[u32; 3]]) -> JobContrib {
    let npix = pix.len();
    let mut r = JobContrib {
        offsets: Vec::with_capacity(npix + 1),
        splats: Vec::new(),
        weights: Vec::new(),
        t_final: vec![1.0f32; npix],
    };
    r.offsets.push(0);
    let mut lane_splats: [Vec<u32>; LANES] = Default::default();
    let mut lane_weights: [Vec<f32>; LANES] = Default::default();
    let len = tile.x.len();
    for (g, group) in pix.chunks(LANES).enumerate() {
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
        for l in 0..LANES {
            lane_splats[l].clear();
            lane_weights[l].clear();
        }
        for j in 0..len {
            if tile.misses(j, bounds) {
                continue;
            }
            let (xj, yj, bj, oj) = (tile.x[j], tile.y[j], tile.b[j], tile.o[j]);
            let (haj, hcj) = (tile.ha[j], tile.hc[j]);
            let mut w = [0.0f32; LANES];
            let mut took = [false; LANES];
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
                took[l] = take;
            }
            for l in 0..LANES {
                if took[l] {
                    lane_splats[l].push(j as u32);
                    lane_weights[l].push(w[l]);
                }
            }
            if !live.iter().any(|&x| x) {
                break;
            }
        }
        for l in 0..group.len() {
            r.splats.extend_from_slice(&lane_splats[l]);
            r.weights.extend_from_slice(&lane_weights[l]);
            r.offsets.push(r.splats.len() as u32);
            r.t_final[g * LANES + l] = t[l];
        }
    }
    r
}
