//! The EFD decoder Psi: `Linear(in, hidden) - ReLU - Linear(hidden, out)`, forward and backward
//! written by hand (checked against finite differences in the tests), with its own Adam.
//!
//! Weights are row-major: `w1[j * in + i]` maps input `i` to hidden unit `j`, `w2[k * hidden + j]`
//! maps hidden `j` to output `k`. Initialisation is PyTorch's `nn.Linear` default
//! (uniform in `+-1/sqrt(fan_in)` for weights and biases), from a seeded stream.

use multiversion::multiversion;
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// A two-layer perceptron with a ReLU between the layers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Decoder {
    /// Input dimension (the latent dimension D, plus 1 for a scale-conditioned decoder).
    pub in_dim: usize,
    /// Hidden dimension (default: 128).
    pub hidden_dim: usize,
    /// Output dimension (512, the CLIP dimension).
    pub out_dim: usize,
    /// `[hidden, in]` first-layer weights.
    pub w1: Vec<f32>,
    /// `[hidden]` first-layer bias.
    pub b1: Vec<f32>,
    /// `[out, hidden]` second-layer weights.
    pub w2: Vec<f32>,
    /// `[out]` second-layer bias.
    pub b2: Vec<f32>,
}

/// Gradient of a loss with respect to every decoder parameter (same shapes as [`Decoder`]).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct DecoderGrad {
    /// d loss / d w1.
    pub w1: Vec<f32>,
    /// d loss / d b1.
    pub b1: Vec<f32>,
    /// d loss / d w2.
    pub w2: Vec<f32>,
    /// d loss / d b2.
    pub b2: Vec<f32>,
}

impl Decoder {
    /// A decoder with PyTorch's default initialisation drawn from `rng`.
    pub fn new(in_dim: usize, hidden_dim: usize, out_dim: usize, rng: &mut impl Rng) -> Self {
        let mut uniform = |n: usize, fan_in: usize| -> Vec<f32> {
            let bound = 1.0 / (fan_in.max(1) as f32).sqrt();
            (0..n).map(|_| rng.random_range(-bound..bound)).collect()
        };
        let w1 = uniform(hidden_dim * in_dim, in_dim);
        let b1 = uniform(hidden_dim, in_dim);
        let w2 = uniform(out_dim * hidden_dim, hidden_dim);
        let b2 = uniform(out_dim, hidden_dim);
        Self {
            in_dim,
            hidden_dim,
            out_dim,
            w1,
            b1,
            w2,
            b2,
        }
    }

    /// Number of parameters.
    pub fn parameter_count(&self) -> usize {
        self.w1.len() + self.b1.len() + self.w2.len() + self.b2.len()
    }

    /// First-layer pre-activation `w1 x + b1` of one input (`[in]` -> `[hidden]`).
    pub fn pre_activation(&self, x: &[f32], out: &mut [f32]) {
        for (j, o) in out.iter_mut().enumerate() {
            let row = &self.w1[j * self.in_dim..(j + 1) * self.in_dim];
            *o = self.b1[j] + row.iter().zip(x).map(|(w, v)| w * v).sum::<f32>();
        }
    }

    /// Output `w2 h + b2` of one hidden activation (`[hidden]` -> `[out]`).
    pub fn output(&self, h: &[f32], out: &mut [f32]) {
        for (k, o) in out.iter_mut().enumerate() {
            let row = &self.w2[k * self.hidden_dim..(k + 1) * self.hidden_dim];
            *o = self.b2[k] + row.iter().zip(h).map(|(w, v)| w * v).sum::<f32>();
        }
    }

    /// `w2` transposed to `[hidden, out]` (column `j` of `w2` contiguous).
    fn w2_by_hidden(&self) -> Vec<f32> {
        let (nh, no) = (self.hidden_dim, self.out_dim);
        let mut t = vec![0.0f32; nh * no];
        for k in 0..no {
            for j in 0..nh {
                t[j * no + k] = self.w2[k * nh + j];
            }
        }
        t
    }

    /// Forward pass of a batch `x` `[B, in]`: returns hidden activations `[B, hidden]` (after
    /// ReLU) and outputs `[B, out]`.
    ///
    /// Bit-identical to [`Decoder::pre_activation`], ReLU and [`Decoder::output`] per sample
    /// (checked in the tests): each output's terms are summed in the same order (hidden unit
    /// 0, 1, ...), only many outputs at once (vectorised over outputs, not over the sum), and
    /// a hidden unit the ReLU zeroed is skipped (its terms are zeros, which leave a non-zero
    /// sum unchanged).
    pub fn forward(&self, x: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let b = x.len() / self.in_dim.max(1);
        let mut h = vec![0.0f32; b * self.hidden_dim];
        let mut f = vec![0.0f32; b * self.out_dim];
        let w2t = self.w2_by_hidden();
        h.par_chunks_mut(self.hidden_dim)
            .zip(f.par_chunks_mut(self.out_dim))
            .zip(x.par_chunks(self.in_dim))
            .for_each(|((hr, fr), xr)| {
                self.pre_activation(xr, hr);
                for v in hr.iter_mut() {
                    *v = v.max(0.0);
                }
                output_by_hidden(&w2t, &self.b2, hr, fr);
            });
        (h, f)
    }

    /// Backward pass of a batch: given inputs `x` `[B, in]`, the hidden activations `h` of
    /// [`Decoder::forward`] and `grad_f` = d loss / d outputs `[B, out]`, returns the parameter
    /// gradient and d loss / d inputs `[B, in]`. Deterministic (fixed-order reductions: every
    /// sum over samples runs in sample order, every sum over outputs in output order).
    pub fn backward(&self, x: &[f32], h: &[f32], grad_f: &[f32]) -> (DecoderGrad, Vec<f32>) {
        let (ni, nh, no) = (self.in_dim, self.hidden_dim, self.out_dim);
        let b = x.len() / ni.max(1);
        // d loss / d pre-activation, per sample.
        let mut grad_a = vec![0.0f32; b * nh];
        grad_a.par_chunks_mut(nh).enumerate().for_each(|(s, ga)| {
            hidden_grad(
                &self.w2,
                &grad_f[s * no..(s + 1) * no],
                &h[s * nh..(s + 1) * nh],
                ga,
            );
        });
        // Parameter gradients: per output row, summed over samples in order.
        let mut w2 = vec![0.0f32; no * nh];
        w2.par_chunks_mut(nh).enumerate().for_each(|(k, row)| {
            outer_row(row, grad_f, k, no, h, nh);
        });
        let b2 = sample_sums(grad_f, no);
        let mut w1 = vec![0.0f32; nh * ni];
        w1.par_chunks_mut(ni).enumerate().for_each(|(j, row)| {
            outer_row(row, &grad_a, j, nh, x, ni);
        });
        let b1 = sample_sums(&grad_a, nh);
        let mut grad_x = vec![0.0f32; b * ni];
        grad_x
            .par_chunks_mut(ni)
            .zip(grad_a.par_chunks(nh))
            .for_each(|(gx, ga)| {
                for (j, g) in ga.iter().enumerate() {
                    if *g != 0.0 {
                        for (i, v) in gx.iter_mut().enumerate() {
                            *v += self.w1[j * ni + i] * g;
                        }
                    }
                }
            });
        (DecoderGrad { w1, b1, w2, b2 }, grad_x)
    }
}

/// `out += sum_j weights[j] * rows[j, :]` (`rows` is `[weights.len(), out.len()]`), summed
/// over `j` in order, rows whose weight is zero skipped, vectorised over `out`: every entry's
/// sum keeps the order of a per-entry loop, so the bytes are the same.
#[multiversion(targets("x86_64+avx2+fma", "x86_64+avx"))]
pub(crate) fn add_weighted_rows(rows: &[f32], weights: &[f32], out: &mut [f32]) {
    let n = out.len();
    for (j, wj) in weights.iter().enumerate() {
        if *wj != 0.0 {
            for (o, r) in out.iter_mut().zip(&rows[j * n..(j + 1) * n]) {
                *o += wj * r;
            }
        }
    }
}

/// `out = b2 + w2 h` of one sample from `w2` in `[hidden, out]` layout: each output's
/// products summed from `-0.0` (as `Iterator::sum`) in hidden order, zero hidden units skipped.
fn output_by_hidden(w2t: &[f32], b2: &[f32], h: &[f32], out: &mut [f32]) {
    out.fill(-0.0);
    add_weighted_rows(w2t, h, out);
    for (o, b) in out.iter_mut().zip(b2) {
        *o += b;
    }
}

/// d loss / d pre-activation of one sample: `sum_k grad_f[k] w2[k, :]` in output order, zeroed
/// where the ReLU was inactive.
fn hidden_grad(w2: &[f32], grad_f: &[f32], h: &[f32], ga: &mut [f32]) {
    add_weighted_rows(w2, grad_f, ga);
    for (a, hv) in ga.iter_mut().zip(h) {
        if *hv <= 0.0 {
            *a = 0.0;
        }
    }
}

/// One row of an outer-product gradient: `row += sum_s coef[s, k] * input[s, :]`, in sample
/// order (`coef` is `[B, coef_width]`, `input` `[B, width]`).
#[multiversion(targets("x86_64+avx2+fma", "x86_64+avx"))]
fn outer_row(
    row: &mut [f32],
    coef: &[f32],
    k: usize,
    coef_width: usize,
    input: &[f32],
    width: usize,
) {
    for (s, inp) in input.chunks_exact(width).enumerate() {
        let g = coef[s * coef_width + k];
        if g != 0.0 {
            for (r, v) in row.iter_mut().zip(inp) {
                *r += g * v;
            }
        }
    }
}

/// Per column of a `[B, width]` matrix, the sum over rows in row order, from `-0.0` (as
/// `Iterator::sum`).
#[multiversion(targets("x86_64+avx2+fma", "x86_64+avx"))]
fn sample_sums(rows: &[f32], width: usize) -> Vec<f32> {
    let mut out = vec![-0.0f32; width];
    for r in rows.chunks_exact(width.max(1)) {
        for (o, v) in out.iter_mut().zip(r) {
            *o += v;
        }
    }
    out
}

/// Adam for a [`Decoder`] (beta1 0.9, beta2 0.999, eps 1e-15 as the official code).
#[derive(Clone, Debug)]
pub struct DecoderAdam {
    m: DecoderGrad,
    v: DecoderGrad,
    steps: i32,
}

impl DecoderAdam {
    /// Zero moments for `decoder`.
    pub fn new(decoder: &Decoder) -> Self {
        let zeros = DecoderGrad {
            w1: vec![0.0; decoder.w1.len()],
            b1: vec![0.0; decoder.b1.len()],
            w2: vec![0.0; decoder.w2.len()],
            b2: vec![0.0; decoder.b2.len()],
        };
        Self {
            m: zeros.clone(),
            v: zeros,
            steps: 0,
        }
    }

    /// Bytes of optimiser state.
    pub fn memory_bytes(&self) -> usize {
        4 * 2 * (self.m.w1.len() + self.m.b1.len() + self.m.w2.len() + self.m.b2.len())
    }

    /// One step with learning rate `lr`.
    pub fn step(&mut self, decoder: &mut Decoder, grad: &DecoderGrad, lr: f32) {
        const B1: f32 = 0.9;
        const B2: f32 = 0.999;
        const EPS: f32 = 1e-15;
        self.steps += 1;
        let bc1 = 1.0 - B1.powi(self.steps);
        let bc2 = 1.0 - B2.powi(self.steps);
        let update = |x: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]| {
            for (((x, g), m), v) in x.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
                *m = B1 * *m + (1.0 - B1) * g;
                *v = B2 * *v + (1.0 - B2) * g * g;
                *x -= lr * (*m / bc1) / ((*v / bc2).sqrt() + EPS);
            }
        };
        update(&mut decoder.w1, &grad.w1, &mut self.m.w1, &mut self.v.w1);
        update(&mut decoder.b1, &grad.b1, &mut self.m.b1, &mut self.v.b1);
        update(&mut decoder.w2, &grad.w2, &mut self.m.w2, &mut self.v.w2);
        update(&mut decoder.b2, &grad.b2, &mut self.m.b2, &mut self.v.b2);
    }
}

/// `1 - cos(a, b)` and its gradient with respect to `a` (eps 1e-8 on the norms).
pub fn cosine_loss(a: &[f32], b: &[f32], grad_a: &mut [f32]) -> f32 {
    const EPS: f32 = 1e-8;
    let na = a.iter().map(|x| x * x).sum::<f32>().sqrt().max(EPS);
    let nb = b.iter().map(|x| x * x).sum::<f32>().sqrt().max(EPS);
    let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    let cos = dot / (na * nb);
    for ((g, x), y) in grad_a.iter_mut().zip(a).zip(b) {
        *g = -(y / (na * nb) - cos * x / (na * na));
    }
    1.0 - cos
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn loss(d: &Decoder, x: &[f32], target: &[f32]) -> f64 {
        let (_, f) = d.forward(x);
        let mut g = vec![0.0; d.out_dim];
        f.chunks(d.out_dim)
            .zip(target.chunks(d.out_dim))
            .map(|(a, b)| f64::from(cosine_loss(a, b, &mut g)))
            .sum()
    }

    #[test]
    fn decoder_backward_matches_finite_differences() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let d = Decoder::new(5, 7, 6, &mut rng);
        let b = 4;
        let x: Vec<f32> = (0..b * 5).map(|_| rng.random_range(-1.0..1.0)).collect();
        let target: Vec<f32> = (0..b * 6).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (h, f) = d.forward(&x);
        let mut grad_f = vec![0.0; f.len()];
        for ((a, t), g) in f.chunks(6).zip(target.chunks(6)).zip(grad_f.chunks_mut(6)) {
            cosine_loss(a, t, g);
        }
        let (g, gx) = d.backward(&x, &h, &grad_f);
        let eps = 1e-3f32;
        let check = |analytic: f32, plus: f64, minus: f64, what: &str| {
            let numeric = (plus - minus) / (2.0 * f64::from(eps));
            let err = (f64::from(analytic) - numeric).abs();
            assert!(
                err < 2e-3 + 2e-2 * numeric.abs(),
                "{what}: analytic {analytic}, numeric {numeric}"
            );
        };
        type Field = fn(&mut Decoder) -> &mut Vec<f32>;
        let params: [(&str, Field, &Vec<f32>); 4] = [
            ("w1", |d| &mut d.w1, &g.w1),
            ("b1", |d| &mut d.b1, &g.b1),
            ("w2", |d| &mut d.w2, &g.w2),
            ("b2", |d| &mut d.b2, &g.b2),
        ];
        for (name, get, analytic) in params {
            for (i, a) in analytic.iter().enumerate() {
                let mut p = d.clone();
                get(&mut p)[i] += eps;
                let mut m = d.clone();
                get(&mut m)[i] -= eps;
                check(
                    *a,
                    loss(&p, &x, &target),
                    loss(&m, &x, &target),
                    &format!("{name}[{i}]"),
                );
            }
        }
        for i in 0..x.len() {
            let mut xp = x.clone();
            xp[i] += eps;
            let mut xm = x.clone();
            xm[i] -= eps;
            check(
                gx[i],
                loss(&d, &xp, &target),
                loss(&d, &xm, &target),
                &format!("x[{i}]"),
            );
        }
    }

    #[test]
    fn forward_matches_the_per_sample_reference_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let d = Decoder::new(9, 128, 512, &mut rng);
        let b = 37;
        let x: Vec<f32> = (0..b * 9).map(|_| rng.random_range(-2.0..2.0)).collect();
        let (h, f) = d.forward(&x);
        let mut zeros = 0;
        for s in 0..b {
            let mut hr = vec![0.0f32; 128];
            d.pre_activation(&x[s * 9..(s + 1) * 9], &mut hr);
            for v in &mut hr {
                *v = v.max(0.0);
            }
            zeros += hr.iter().filter(|v| **v == 0.0).count();
            let mut fr = vec![0.0f32; 512];
            d.output(&hr, &mut fr);
            assert_eq!(&h[s * 128..(s + 1) * 128], &hr[..], "hidden of sample {s}");
            for (k, (a, r)) in f[s * 512..(s + 1) * 512].iter().zip(&fr).enumerate() {
                assert_eq!(
                    a.to_bits(),
                    r.to_bits(),
                    "output {k} of sample {s}: {a} vs {r}"
                );
            }
        }
        // The ReLU zeroed some hidden units, so the skip path was exercised.
        assert!(zeros > 0);
    }

    #[test]
    fn adam_reduces_the_cosine_loss() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut d = Decoder::new(4, 16, 8, &mut rng);
        let x: Vec<f32> = (0..8 * 4).map(|_| rng.random_range(-1.0..1.0)).collect();
        let t: Vec<f32> = (0..8 * 8).map(|_| rng.random_range(-1.0..1.0)).collect();
        let before = loss(&d, &x, &t);
        let mut adam = DecoderAdam::new(&d);
        for _ in 0..200 {
            let (h, f) = d.forward(&x);
            let mut gf = vec![0.0; f.len()];
            for ((a, b), g) in f.chunks(8).zip(t.chunks(8)).zip(gf.chunks_mut(8)) {
                cosine_loss(a, b, g);
            }
            let (g, _) = d.backward(&x, &h, &gf);
            adam.step(&mut d, &g, 1e-2);
        }
        let after = loss(&d, &x, &t);
        assert!(after < 0.5 * before, "loss {before} -> {after}");
    }
}
