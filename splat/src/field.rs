//! The Gaussian field: structure of arrays, one row per Gaussian.

use serde::{Deserialize, Serialize};

use crate::error::SplatError;

/// Largest supported spherical-harmonics degree.
pub const MAX_SH_DEGREE: u32 = 3;

/// Number of SH coefficients per colour channel for a degree: `(degree + 1)^2`.
pub fn sh_coeff_count(degree: u32) -> usize {
    ((degree + 1) * (degree + 1)) as usize
}

/// The parameter arrays of a field (or of its gradient), named for errors and optimiser groups.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Param {
    /// `means` `[N, 3]`.
    Means,
    /// `log_scales` `[N, 3]`.
    LogScales,
    /// `rotations` `[N, 4]`.
    Rotations,
    /// `opacity_logits` `[N]`.
    Opacity,
    /// `sh` `[N, K, 3]`.
    Sh,
    /// `latents` `[N, D]`.
    Latent,
}

impl Param {
    /// All parameter arrays in a fixed order.
    pub const ALL: [Param; 6] = [
        Param::Means,
        Param::LogScales,
        Param::Rotations,
        Param::Opacity,
        Param::Sh,
        Param::Latent,
    ];

    /// The field name of the array.
    pub fn name(self) -> &'static str {
        match self {
            Param::Means => "means",
            Param::LogScales => "log_scales",
            Param::Rotations => "rotations",
            Param::Opacity => "opacity_logits",
            Param::Sh => "sh",
            Param::Latent => "latents",
        }
    }

    /// The gradient array's name in errors.
    pub fn grad_name(self) -> &'static str {
        match self {
            Param::Means => "grad.means",
            Param::LogScales => "grad.log_scales",
            Param::Rotations => "grad.rotations",
            Param::Opacity => "grad.opacity_logits",
            Param::Sh => "grad.sh",
            Param::Latent => "grad.latents",
        }
    }
}

/// A 3D Gaussian field in structure-of-arrays layout. Row `i` of every array is Gaussian `i`.
///
/// - `means` `[N, 3]`: centre in the world frame (m).
/// - `log_scales` `[N, 3]`: natural log of the standard deviations along the three local axes (log m).
/// - `rotations` `[N, 4]`: quaternion `(w, x, y, z)` rotating local axes into the world; stored
///   unnormalised as optimised, normalised in every use (a zero quaternion culls the Gaussian).
/// - `opacity_logits` `[N]`: opacity before the sigmoid.
/// - `sh` `[N, K, 3]`, `K = (sh_degree + 1)^2`: real SH coefficients per colour channel, 3DGS basis
///   and sign convention; colour = `max(SH(view dir) + 0.5, 0)`. `sh[i, 0, :]` is the DC term.
/// - `latents` `[N, D]`: the latent feature composited into the latent channels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaussianField {
    /// SH degree, 0 to 3.
    pub sh_degree: u32,
    /// Latent dimension D (default 32).
    pub latent_dim: usize,
    /// `[N, 3]` world-frame centres (m).
    pub means: Vec<f32>,
    /// `[N, 3]` log standard deviations (log m).
    pub log_scales: Vec<f32>,
    /// `[N, 4]` quaternions `(w, x, y, z)`.
    pub rotations: Vec<f32>,
    /// `[N]` opacity logits.
    pub opacity_logits: Vec<f32>,
    /// `[N, (sh_degree + 1)^2, 3]` SH coefficients.
    pub sh: Vec<f32>,
    /// `[N, D]` latent features.
    pub latents: Vec<f32>,
}

impl GaussianField {
    /// `n` Gaussians at the origin: unit scale (log-scale 0), identity rotation, opacity 0.5
    /// (logit 0), zero SH, zero latents.
    pub fn new(n: usize, sh_degree: u32, latent_dim: usize) -> Result<Self, SplatError> {
        if sh_degree > MAX_SH_DEGREE {
            return Err(SplatError::InvalidConfig {
                name: "sh_degree",
                problem: format!("{sh_degree} is above the supported maximum {MAX_SH_DEGREE}"),
            });
        }
        let mut rotations = vec![0.0; 4 * n];
        for q in rotations.chunks_exact_mut(4) {
            q[0] = 1.0;
        }
        Ok(Self {
            sh_degree,
            latent_dim,
            means: vec![0.0; 3 * n],
            log_scales: vec![0.0; 3 * n],
            rotations,
            opacity_logits: vec![0.0; n],
            sh: vec![0.0; 3 * sh_coeff_count(sh_degree) * n],
            latents: vec![0.0; latent_dim * n],
        })
    }

    /// Number of Gaussians N.
    pub fn len(&self) -> usize {
        self.opacity_logits.len()
    }

    /// True when the field holds no Gaussian.
    pub fn is_empty(&self) -> bool {
        self.opacity_logits.is_empty()
    }

    /// SH coefficients per colour channel, `(sh_degree + 1)^2`.
    pub fn sh_coeffs(&self) -> usize {
        sh_coeff_count(self.sh_degree)
    }

    /// Values per Gaussian of a parameter array.
    pub fn row_len(&self, param: Param) -> usize {
        match param {
            Param::Means | Param::LogScales => 3,
            Param::Rotations => 4,
            Param::Opacity => 1,
            Param::Sh => 3 * self.sh_coeffs(),
            Param::Latent => self.latent_dim,
        }
    }

    /// The array of a parameter.
    pub fn param(&self, param: Param) -> &[f32] {
        match param {
            Param::Means => &self.means,
            Param::LogScales => &self.log_scales,
            Param::Rotations => &self.rotations,
            Param::Opacity => &self.opacity_logits,
            Param::Sh => &self.sh,
            Param::Latent => &self.latents,
        }
    }

    /// The mutable array of a parameter.
    pub fn param_mut(&mut self, param: Param) -> &mut Vec<f32> {
        match param {
            Param::Means => &mut self.means,
            Param::LogScales => &mut self.log_scales,
            Param::Rotations => &mut self.rotations,
            Param::Opacity => &mut self.opacity_logits,
            Param::Sh => &mut self.sh,
            Param::Latent => &mut self.latents,
        }
    }

    /// Checks every array against its documented shape and the SH degree against its range.
    pub fn validate(&self) -> Result<(), SplatError> {
        if self.sh_degree > MAX_SH_DEGREE {
            return Err(SplatError::InvalidConfig {
                name: "sh_degree",
                problem: format!(
                    "{} is above the supported maximum {MAX_SH_DEGREE}",
                    self.sh_degree
                ),
            });
        }
        let n = self.len();
        for param in Param::ALL {
            let expected = n * self.row_len(param);
            let actual = self.param(param).len();
            if expected != actual {
                return Err(SplatError::Shape {
                    name: param.name(),
                    expected,
                    actual,
                });
            }
        }
        Ok(())
    }

    /// Checked mode: the first NaN or infinity in any parameter, as an error naming the array,
    /// the Gaussian and the component. Infinitely negative log-scales (zero scale) are allowed.
    pub fn check_finite(&self) -> Result<(), SplatError> {
        for param in Param::ALL {
            let row = self.row_len(param).max(1);
            for (k, value) in self.param(param).iter().enumerate() {
                let allowed = param == Param::LogScales && *value == f32::NEG_INFINITY;
                if !value.is_finite() && !allowed {
                    return Err(SplatError::NonFinite {
                        parameter: param.name(),
                        index: k / row,
                        component: k % row,
                    });
                }
            }
        }
        Ok(())
    }

    /// A new field holding the Gaussians at `indices`, in that order (repeats allowed).
    pub fn select(&self, indices: &[usize]) -> GaussianField {
        let mut out = GaussianField {
            sh_degree: self.sh_degree,
            latent_dim: self.latent_dim,
            means: Vec::new(),
            log_scales: Vec::new(),
            rotations: Vec::new(),
            opacity_logits: Vec::new(),
            sh: Vec::new(),
            latents: Vec::new(),
        };
        for param in Param::ALL {
            let row = self.row_len(param);
            let src = self.param(param);
            let dst = out.param_mut(param);
            dst.reserve(indices.len() * row);
            for &i in indices {
                dst.extend_from_slice(&src[i * row..(i + 1) * row]);
            }
        }
        out
    }

    /// Appends all Gaussians of `other` (same SH degree and latent dimension required).
    pub fn append(&mut self, other: &GaussianField) -> Result<(), SplatError> {
        if other.sh_degree != self.sh_degree || other.latent_dim != self.latent_dim {
            return Err(SplatError::InvalidConfig {
                name: "append",
                problem: format!(
                    "fields differ: sh_degree {} vs {}, latent_dim {} vs {}",
                    self.sh_degree, other.sh_degree, self.latent_dim, other.latent_dim
                ),
            });
        }
        for param in Param::ALL {
            let src = other.param(param).to_vec();
            self.param_mut(param).extend_from_slice(&src);
        }
        Ok(())
    }
}

/// The throughput workload of the rasterizer benchmarks (`benches/raster.rs`,
/// `examples/raster_throughput.rs`, `bench perf`): `n` Gaussians filling `camera`'s frustum at
/// 0.4-1.0 m, 2-8 mm in scale (a few px), random rotations, opacity 0.1-0.9, SH degree 0 with
/// random colour, latents in [-1, 1]; ChaCha8 seeded with 42.
pub fn throughput_field(
    n: usize,
    latent_dim: usize,
    camera: &crate::Camera,
) -> Result<GaussianField, SplatError> {
    use rand::{Rng as _, SeedableRng as _};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let mut f = GaussianField::new(n, 0, latent_dim)?;
    for i in 0..n {
        let z: f32 = rng.random_range(0.4..1.0);
        let u: f32 = rng.random_range(0.0..camera.width as f32);
        let v: f32 = rng.random_range(0.0..camera.height as f32);
        let p = [
            (u - camera.cx) / camera.fx * z,
            (v - camera.cy) / camera.fy * z,
            z,
        ];
        f.means[3 * i..3 * i + 3].copy_from_slice(&p);
        for a in 0..3 {
            f.log_scales[3 * i + a] = rng.random_range(0.002f32..0.008).ln();
        }
        for a in 0..4 {
            f.rotations[4 * i + a] = rng.random_range(-1.0..1.0);
        }
        let o: f32 = rng.random_range(0.1..0.9);
        f.opacity_logits[i] = (o / (1.0 - o)).ln();
        for c in 0..3 {
            f.sh[3 * i + c] = rng.random_range(-1.0..1.0);
        }
        for d in 0..latent_dim {
            f.latents[latent_dim * i + d] = rng.random_range(-1.0..1.0);
        }
    }
    Ok(f)
}

/// Gradient of a scalar loss with respect to every parameter of a [`GaussianField`]; same
/// layout and shapes as the field, plus the screen-space statistic densification needs.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct FieldGrad {
    /// `[N, 3]` d loss / d means.
    pub means: Vec<f32>,
    /// `[N, 3]` d loss / d log-scales.
    pub log_scales: Vec<f32>,
    /// `[N, 4]` d loss / d raw (unnormalised) quaternions.
    pub rotations: Vec<f32>,
    /// `[N]` d loss / d opacity logits.
    pub opacity_logits: Vec<f32>,
    /// `[N, K, 3]` d loss / d SH coefficients.
    pub sh: Vec<f32>,
    /// `[N, D]` d loss / d latents.
    pub latents: Vec<f32>,
    /// `[N]` Euclidean norm of d loss / d projected centre (px), 0 where not visible.
    pub mean2d_norm: Vec<f32>,
    /// `[N]` projected radius (px) of the larger bounding-box half-extent, 0 where culled.
    pub radius_px: Vec<f32>,
}

impl FieldGrad {
    /// A zero gradient shaped like `field`.
    pub fn zeros_like(field: &GaussianField) -> Self {
        let n = field.len();
        Self {
            means: vec![0.0; n * 3],
            log_scales: vec![0.0; n * 3],
            rotations: vec![0.0; n * 4],
            opacity_logits: vec![0.0; n],
            sh: vec![0.0; n * 3 * field.sh_coeffs()],
            latents: vec![0.0; n * field.latent_dim],
            mean2d_norm: vec![0.0; n],
            radius_px: vec![0.0; n],
        }
    }

    /// The gradient array of a parameter.
    pub fn param(&self, param: Param) -> &[f32] {
        match param {
            Param::Means => &self.means,
            Param::LogScales => &self.log_scales,
            Param::Rotations => &self.rotations,
            Param::Opacity => &self.opacity_logits,
            Param::Sh => &self.sh,
            Param::Latent => &self.latents,
        }
    }

    /// The mutable gradient array of a parameter.
    pub fn param_mut(&mut self, param: Param) -> &mut Vec<f32> {
        match param {
            Param::Means => &mut self.means,
            Param::LogScales => &mut self.log_scales,
            Param::Rotations => &mut self.rotations,
            Param::Opacity => &mut self.opacity_logits,
            Param::Sh => &mut self.sh,
            Param::Latent => &mut self.latents,
        }
    }

    /// Adds `other` element-wise (e.g. summing the gradients of several views); the
    /// screen-space statistics are summed too.
    pub fn add_assign(&mut self, other: &FieldGrad) -> Result<(), SplatError> {
        for param in Param::ALL {
            let src = other.param(param);
            let dst = self.param_mut(param);
            if dst.len() != src.len() {
                return Err(SplatError::Shape {
                    name: param.grad_name(),
                    expected: dst.len(),
                    actual: src.len(),
                });
            }
            for (d, s) in dst.iter_mut().zip(src) {
                *d += *s;
            }
        }
        for (d, s) in self.mean2d_norm.iter_mut().zip(&other.mean2d_norm) {
            *d += *s;
        }
        for (d, s) in self.radius_px.iter_mut().zip(&other.radius_px) {
            *d = d.max(*s);
        }
        Ok(())
    }

    /// Checked mode: the first NaN or infinity in any gradient array, naming array, Gaussian
    /// and component. `field` gives the row lengths.
    pub fn check_finite(&self, field: &GaussianField) -> Result<(), SplatError> {
        for param in Param::ALL {
            let row = field.row_len(param).max(1);
            for (k, value) in self.param(param).iter().enumerate() {
                if !value.is_finite() {
                    return Err(SplatError::NonFinite {
                        parameter: param.grad_name(),
                        index: k / row,
                        component: k % row,
                    });
                }
            }
        }
        Ok(())
    }
}
