//! Closed-form start of the feature stage on frozen geometry.
//!
//! With the geometry frozen, a rendered latent is linear in the Gaussians' latents:
//! `L(p) = sum_i w_i(p) l_i` with the compositing weights `w_i(p) = alpha_i T_i` of pixel p.
//! The start used here is the per-Gaussian weighted average of the 2D targets it renders to,
//! `l_i = sum_p w_i(p) z(p) / sum_p w_i(p)` over the sampled pixels of every scan view, where
//! `z(p)` is the pixel's target in the latent space:
//!
//! - for a 512-d field (no distillation module) `z(p)` is the target embedding itself;
//! - for a decoded field (latent D < 512), the targets are first reduced to their D leading
//!   principal directions about the origin (orthonormal basis `B` of the targets'
//!   area-weighted second moment, by subspace iteration; `mu` = 0, so that latents of similar
//!   targets point the same way, as the contrastive cosine wants), `z(p) = B^T (F(p) - mu)`,
//!   and the decoder starts as
//!   the exact linear map back, `Psi(z) = mu + B z`, written as a ReLU network: hidden unit k
//!   is `ReLU(z_k)` and unit D + k is `ReLU(-z_k)`, with output weights `B_k` and `-B_k` (the
//!   other hidden units keep their random first-layer weights and zero output weights, so
//!   training can recruit them).
//!
//! This is the least-squares-optimal rank-D decoder of the targets and, for each Gaussian,
//! the target average over the pixels it dominates. The paper's losses then train from it
//! (`FeatureConfig::latent_start`); the official code starts from uniform random latents.

use rand::Rng;

use crate::decoder::Decoder;

/// A mean and an orthonormal basis of a target subspace.
#[derive(Clone, Debug, PartialEq)]
pub struct Projection {
    /// `[E]` the targets' weighted mean.
    pub mean: Vec<f32>,
    /// `[K, E]` orthonormal rows: the leading principal directions.
    pub basis: Vec<f32>,
    /// K.
    pub rank: usize,
    /// E.
    pub dim: usize,
}

impl Projection {
    /// The identity (no reduction): zero mean, no basis; [`Projection::project`] copies.
    pub fn identity(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            basis: Vec::new(),
            rank: dim,
            dim,
        }
    }

    fn is_identity(&self) -> bool {
        self.basis.is_empty()
    }

    /// `z = B^T (t - mu)` into `out` (`[K]`).
    pub fn project(&self, target: &[f32], out: &mut [f32]) {
        if self.is_identity() {
            out.copy_from_slice(target);
            return;
        }
        for (k, o) in out.iter_mut().enumerate() {
            let row = &self.basis[k * self.dim..(k + 1) * self.dim];
            *o = row
                .iter()
                .zip(target.iter().zip(&self.mean))
                .map(|(b, (t, m))| b * (t - m))
                .sum();
        }
    }
}

/// Whether the principal directions are taken about the mean or about the origin.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Centring {
    /// About the weighted mean (the covariance; `mu` = the mean).
    Mean,
    /// About the origin (the second moment; `mu` = 0): the first direction is about the
    /// targets' common direction, so latents of similar targets point the same way, which is
    /// what the contrastive loss's cosine measures.
    Origin,
}

/// The `rank` leading principal directions of `samples` (each a vector of length `dim` with a
/// non-negative weight) about the weighted mean or the origin, by subspace iteration on the
/// weighted covariance or second moment (deterministic: the start is the first `rank` unit
/// vectors, perturbed by a fixed pattern).
pub fn principal_basis(
    samples: &[(&[f32], f32)],
    dim: usize,
    rank: usize,
    centring: Centring,
) -> Projection {
    let total: f64 = samples
        .iter()
        .map(|(_, w)| f64::from(*w))
        .sum::<f64>()
        .max(1e-12);
    let mut mean = vec![0.0f64; dim];
    if centring == Centring::Mean {
        for (x, w) in samples {
            for (m, v) in mean.iter_mut().zip(x.iter()) {
                *m += f64::from(*w) * f64::from(*v) / total;
            }
        }
    }
    let mut cov = vec![0.0f64; dim * dim];
    for (x, w) in samples {
        let c: Vec<f64> = x
            .iter()
            .zip(&mean)
            .map(|(v, m)| f64::from(*v) - m)
            .collect();
        let w = f64::from(*w) / total;
        for a in 0..dim {
            let ca = w * c[a];
            if ca == 0.0 {
                continue;
            }
            let row = &mut cov[a * dim..(a + 1) * dim];
            for (r, cb) in row.iter_mut().zip(&c) {
                *r += ca * cb;
            }
        }
    }
    let rank = rank.min(dim);
    // Q: [rank, dim] rows.
    let mut q: Vec<f64> = (0..rank * dim)
        .map(|i| {
            let (k, j) = (i / dim, i % dim);
            if j == k % dim {
                1.0
            } else {
                1e-3 * (((i * 2_654_435_761) % 1000) as f64 / 1000.0 - 0.5)
            }
        })
        .collect();
    orthonormalise(&mut q, rank, dim);
    for _ in 0..60 {
        let mut next = vec![0.0f64; rank * dim];
        for k in 0..rank {
            let qk = &q[k * dim..(k + 1) * dim];
            let out = &mut next[k * dim..(k + 1) * dim];
            for (a, o) in out.iter_mut().enumerate() {
                *o = cov[a * dim..(a + 1) * dim]
                    .iter()
                    .zip(qk)
                    .map(|(c, v)| c * v)
                    .sum();
            }
        }
        q = next;
        orthonormalise(&mut q, rank, dim);
    }
    Projection {
        mean: mean.iter().map(|m| *m as f32).collect(),
        basis: q.iter().map(|v| *v as f32).collect(),
        rank,
        dim,
    }
}

/// Modified Gram-Schmidt on the rows of `q` (`[rank, dim]`); a row that vanishes becomes a
/// unit vector orthogonal to the others where one is found.
fn orthonormalise(q: &mut [f64], rank: usize, dim: usize) {
    for k in 0..rank {
        for j in 0..k {
            let d: f64 = (0..dim).map(|i| q[k * dim + i] * q[j * dim + i]).sum();
            for i in 0..dim {
                q[k * dim + i] -= d * q[j * dim + i];
            }
        }
        let norm = (0..dim).map(|i| q[k * dim + i].powi(2)).sum::<f64>().sqrt();
        if norm > 1e-12 {
            for i in 0..dim {
                q[k * dim + i] /= norm;
            }
        } else {
            for i in 0..dim {
                q[k * dim + i] = 0.0;
            }
        }
    }
}

/// Per-Gaussian weighted averages: accumulates `w * z` and `w` per Gaussian.
#[derive(Clone, Debug)]
pub struct LatentAverage {
    sums: Vec<f32>,
    weights: Vec<f32>,
    dim: usize,
}

impl LatentAverage {
    /// Zero sums for `gaussians` Gaussians of latent dimension `dim`.
    pub fn new(gaussians: usize, dim: usize) -> Self {
        Self {
            sums: vec![0.0; gaussians * dim],
            weights: vec![0.0; gaussians],
            dim,
        }
    }

    /// Adds one pixel: its contributors and weights, and its latent-space target `z`.
    pub fn add(&mut self, gaussians: &[u32], weights: &[f32], z: &[f32]) {
        for (&g, &w) in gaussians.iter().zip(weights) {
            let g = g as usize;
            self.weights[g] += w;
            for (s, v) in self.sums[g * self.dim..(g + 1) * self.dim]
                .iter_mut()
                .zip(z)
            {
                *s += w * v;
            }
        }
    }

    /// Bytes held.
    pub fn memory_bytes(&self) -> usize {
        4 * (self.sums.len() + self.weights.len())
    }

    /// The averages into `latents` (`[N, dim]`); a Gaussian that no sampled pixel saw keeps
    /// its value. Returns how many Gaussians were set.
    pub fn write(&self, latents: &mut [f32]) -> usize {
        let mut set = 0;
        for (g, w) in self.weights.iter().enumerate() {
            if *w > 1e-8 {
                for (l, s) in latents[g * self.dim..(g + 1) * self.dim]
                    .iter_mut()
                    .zip(&self.sums[g * self.dim..(g + 1) * self.dim])
                {
                    *l = s / w;
                }
                set += 1;
            }
        }
        set
    }
}

/// A decoder that starts as the linear map `z -> mu + B z` of `projection` (see the module
/// documentation), with `extra_inputs` more inputs (the LERF scale) that start unused. Needs
/// `hidden_dim >= 2 K`; otherwise the PyTorch-initialised decoder is returned.
pub fn linear_decoder(
    projection: &Projection,
    extra_inputs: usize,
    hidden_dim: usize,
    rng: &mut impl Rng,
) -> Decoder {
    let k = projection.rank;
    let in_dim = k + extra_inputs;
    let mut d = Decoder::new(in_dim, hidden_dim, projection.dim, rng);
    if hidden_dim < 2 * k || projection.is_identity() {
        return d;
    }
    for j in 0..2 * k {
        let row = &mut d.w1[j * in_dim..(j + 1) * in_dim];
        row.fill(0.0);
        row[j % k] = if j < k { 1.0 } else { -1.0 };
        d.b1[j] = 0.0;
    }
    for o in 0..projection.dim {
        let row = &mut d.w2[o * hidden_dim..(o + 1) * hidden_dim];
        row.fill(0.0);
        for j in 0..k {
            let b = projection.basis[j * projection.dim + o];
            row[j] = b;
            row[k + j] = -b;
        }
        d.b2[o] = projection.mean[o];
    }
    d
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng as _;

    use super::*;

    #[test]
    fn principal_basis_recovers_a_planted_subspace() {
        // Points mu + a e0 + b e3 in 8-d: the rank-2 basis spans e0 and e3.
        let dim = 8;
        let data: Vec<Vec<f32>> = (0..50)
            .map(|i| {
                let (a, b) = ((i as f32 * 0.37).sin(), (i as f32 * 0.11).cos() * 0.5);
                let mut x = vec![0.2f32; dim];
                x[0] += a;
                x[3] += b;
                x
            })
            .collect();
        let samples: Vec<(&[f32], f32)> = data.iter().map(|x| (x.as_slice(), 1.0)).collect();
        let p = principal_basis(&samples, dim, 2, Centring::Mean);
        for k in 0..2 {
            let row = &p.basis[k * dim..(k + 1) * dim];
            let in_plane = row[0].powi(2) + row[3].powi(2);
            assert!((in_plane - 1.0).abs() < 1e-4, "row {k} {row:?}");
        }
        let mut z = vec![0.0; 2];
        p.project(&data[7], &mut z);
        // Reconstruction mu + B z equals the point.
        for (i, x) in data[7].iter().enumerate() {
            let r = p.mean[i] + (0..2).map(|k| p.basis[k * dim + i] * z[k]).sum::<f32>();
            assert!((r - x).abs() < 1e-4, "component {i}: {r} vs {x}");
        }
    }

    #[test]
    fn the_linear_decoder_reconstructs_through_its_relu_pairs() {
        let dim = 6;
        let data: Vec<Vec<f32>> = (0..30)
            .map(|i| {
                (0..dim)
                    .map(|j| ((i * 7 + j * 3) as f32 * 0.1).sin())
                    .collect()
            })
            .collect();
        let samples: Vec<(&[f32], f32)> = data.iter().map(|x| (x.as_slice(), 1.0)).collect();
        let p = principal_basis(&samples, dim, dim, Centring::Origin);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let d = linear_decoder(&p, 1, 16, &mut rng);
        let mut z = vec![0.0; dim];
        p.project(&data[4], &mut z);
        z.push(0.7); // the unused extra input
        let (_, f) = d.forward(&z);
        for (a, b) in f.iter().zip(&data[4]) {
            assert!((a - b).abs() < 1e-3, "{a} vs {b}");
        }
    }

    #[test]
    fn averages_are_weighted_and_unseen_gaussians_keep_their_value() {
        let mut avg = LatentAverage::new(3, 2);
        avg.add(&[0, 1], &[0.5, 0.25], &[1.0, 0.0]);
        avg.add(&[0], &[0.5], &[0.0, 1.0]);
        let mut latents = vec![9.0; 6];
        assert_eq!(avg.write(&mut latents), 2);
        assert_eq!(&latents[0..2], &[0.5, 0.5]);
        assert_eq!(&latents[2..4], &[1.0, 0.0]);
        assert_eq!(&latents[4..6], &[9.0, 9.0], "unseen");
    }
}
