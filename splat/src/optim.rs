//! Adam with per-parameter groups and exponential learning-rate schedules, and adaptive density
//! control (clone, split, prune, opacity reset). Defaults are the official GaussianGrasper
//! (nerfstudio splatfacto) values (`reference/method.md` section 5).

use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::SplatError;
use crate::field::{FieldGrad, GaussianField, Param};
use crate::project::{rotation_matrix, sigmoid};

/// Parameters per parallel chunk of an Adam step.
const ADAM_CHUNK: usize = 16 * 1024;

/// One Adam update of a chunk (`[beta1, beta2, eps, lr, 1 - beta1^t, 1 - beta2^t]`), the
/// accumulated gradient reset to 0.
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+avx"))]
fn adam_update(xs: &mut [f32], ms: &mut [f32], vs: &mut [f32], accs: &mut [f32], c: [f32; 6]) {
    let [b1, b2, eps, lr, bc1, bc2] = c;
    for (((x, m), v), a) in xs.iter_mut().zip(ms).zip(vs).zip(accs) {
        *m = b1 * *m + (1.0 - b1) * *a;
        *v = b2 * *v + (1.0 - b2) * *a * *a;
        let m_hat = *m / bc1;
        let v_hat = *v / bc2;
        *x -= lr * m_hat / (v_hat.sqrt() + eps);
        *a = 0.0;
    }
}

/// An exponential learning-rate schedule: `lr(step) = exp(lerp(ln lr_init, ln lr_final, t))`
/// with `t = min(step / max_steps, 1)`; constant when `lr_final == lr_init`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LrSchedule {
    /// Learning rate at step 0.
    pub lr_init: f32,
    /// Learning rate from `max_steps` on.
    pub lr_final: f32,
    /// Steps over which the rate decays.
    pub max_steps: u32,
}

impl LrSchedule {
    /// A constant rate.
    pub fn constant(lr: f32) -> Self {
        Self {
            lr_init: lr,
            lr_final: lr,
            max_steps: 1,
        }
    }

    /// An exponential decay from `lr_init` to `lr_final` over `max_steps`.
    pub fn exponential(lr_init: f32, lr_final: f32, max_steps: u32) -> Self {
        Self {
            lr_init,
            lr_final,
            max_steps,
        }
    }

    /// The rate at `step`.
    pub fn at(&self, step: u32) -> f32 {
        let t = (step as f32 / self.max_steps.max(1) as f32).min(1.0);
        (self.lr_init.ln() * (1.0 - t) + self.lr_final.ln() * t).exp()
    }
}

/// One optimised parameter array.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroupConfig {
    /// Which array.
    pub param: Param,
    /// Its learning-rate schedule.
    pub lr: LrSchedule,
    /// Gradients are summed over this many steps before Adam updates the group (official: 10 for
    /// means, colour and latents, 1 otherwise).
    pub accumulate_steps: u32,
}

/// Adam settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    /// First-moment decay (default: 0.9).
    pub beta1: f32,
    /// Second-moment decay (default: 0.999).
    pub beta2: f32,
    /// Denominator epsilon (default: 1e-15, as the official code).
    pub eps: f32,
    /// The groups. Arrays without a group are not optimised. Defaults (30k-step schedules):
    /// means 1.6e-4 -> 1.6e-6, SH 5e-4 -> 1e-4, latents 5e-4 -> 1e-4, opacity 0.05,
    /// log-scales 5e-3 -> 1e-3, rotations 1e-3.
    pub groups: Vec<GroupConfig>,
}

impl AdamConfig {
    /// The official schedules over `max_steps`, with every group updated every step.
    pub fn official(max_steps: u32) -> Self {
        let g = |param, lr| GroupConfig {
            param,
            lr,
            accumulate_steps: 1,
        };
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-15,
            groups: vec![
                g(
                    Param::Means,
                    LrSchedule::exponential(1.6e-4, 1.6e-6, max_steps),
                ),
                g(Param::Sh, LrSchedule::exponential(5e-4, 1e-4, max_steps)),
                g(
                    Param::Latent,
                    LrSchedule::exponential(5e-4, 1e-4, max_steps),
                ),
                g(Param::Opacity, LrSchedule::constant(0.05)),
                g(
                    Param::LogScales,
                    LrSchedule::exponential(5e-3, 1e-3, max_steps),
                ),
                g(Param::Rotations, LrSchedule::constant(1e-3)),
            ],
        }
    }

    /// [`AdamConfig::official`] with the official gradient accumulation (10 steps for means,
    /// SH and latents).
    pub fn official_with_accumulation(max_steps: u32) -> Self {
        let mut c = Self::official(max_steps);
        for g in &mut c.groups {
            if matches!(g.param, Param::Means | Param::Sh | Param::Latent) {
                g.accumulate_steps = 10;
            }
        }
        c
    }
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self::official(30_000)
    }
}

#[derive(Clone, Debug, Default)]
struct GroupState {
    m: Vec<f32>,
    v: Vec<f32>,
    accum: Vec<f32>,
    accumulated: u32,
    updates: u32,
}

/// Adam optimiser state for one field.
#[derive(Clone, Debug)]
pub struct Adam {
    /// Settings.
    pub config: AdamConfig,
    states: Vec<GroupState>,
}

impl Adam {
    /// Zero moments for `field`.
    pub fn new(config: AdamConfig, field: &GaussianField) -> Self {
        let states = config
            .groups
            .iter()
            .map(|g| {
                let n = field.param(g.param).len();
                GroupState {
                    m: vec![0.0; n],
                    v: vec![0.0; n],
                    accum: vec![0.0; n],
                    accumulated: 0,
                    updates: 0,
                }
            })
            .collect();
        Self { config, states }
    }

    /// One optimiser step at iteration `step` (which sets the learning rates).
    pub fn step(
        &mut self,
        field: &mut GaussianField,
        grad: &FieldGrad,
        step: u32,
    ) -> Result<(), SplatError> {
        let (b1, b2, eps) = (self.config.beta1, self.config.beta2, self.config.eps);
        for (g, st) in self.config.groups.iter().zip(&mut self.states) {
            let gr = grad.param(g.param);
            let values = field.param_mut(g.param);
            if gr.len() != values.len() || st.m.len() != values.len() {
                return Err(SplatError::Shape {
                    name: g.param.grad_name(),
                    expected: values.len(),
                    actual: gr.len().min(st.m.len()),
                });
            }
            st.accum
                .par_chunks_mut(ADAM_CHUNK)
                .zip(gr.par_chunks(ADAM_CHUNK))
                .for_each(|(acc, gc)| {
                    for (a, x) in acc.iter_mut().zip(gc) {
                        *a += *x;
                    }
                });
            st.accumulated += 1;
            if st.accumulated < g.accumulate_steps.max(1) {
                continue;
            }
            st.accumulated = 0;
            st.updates += 1;
            let lr = g.lr.at(step);
            let bc1 = 1.0 - b1.powi(st.updates as i32);
            let bc2 = 1.0 - b2.powi(st.updates as i32);
            // Element-wise, so chunks in parallel give the same bytes as one loop.
            values
                .par_chunks_mut(ADAM_CHUNK)
                .zip(st.m.par_chunks_mut(ADAM_CHUNK))
                .zip(st.v.par_chunks_mut(ADAM_CHUNK))
                .zip(st.accum.par_chunks_mut(ADAM_CHUNK))
                .for_each(|(((xs, ms), vs), accs)| {
                    adam_update(xs, ms, vs, accs, [b1, b2, eps, lr, bc1, bc2]);
                });
        }
        Ok(())
    }

    /// Re-indexes the state after the field was rebuilt: new row `r` takes old row
    /// `sources[r]`'s moments, or zeros for `None` (a new Gaussian).
    pub fn remap(&mut self, field: &GaussianField, sources: &[Option<usize>]) {
        for (g, st) in self.config.groups.iter().zip(&mut self.states) {
            let row = field.row_len(g.param);
            let remap = |old: &Vec<f32>| {
                let mut out = Vec::with_capacity(sources.len() * row);
                for s in sources {
                    match s {
                        Some(i) => out.extend_from_slice(&old[i * row..(i + 1) * row]),
                        None => out.extend(std::iter::repeat_n(0.0, row)),
                    }
                }
                out
            };
            st.m = remap(&st.m);
            st.v = remap(&st.v);
            st.accum = remap(&st.accum);
        }
    }

    /// Resets the moments of one array at one Gaussian (used by the opacity reset).
    fn reset_rows(&mut self, param: Param, field: &GaussianField, rows: &[usize]) {
        let row = field.row_len(param);
        for (g, st) in self.config.groups.iter().zip(&mut self.states) {
            if g.param != param {
                continue;
            }
            for &i in rows {
                st.m[i * row..(i + 1) * row].fill(0.0);
                st.v[i * row..(i + 1) * row].fill(0.0);
            }
        }
    }
}

/// Adaptive density control settings (official splatfacto values).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DensifyConfig {
    /// No refinement before this step (default: 500).
    pub warmup_steps: u32,
    /// Refine every this many steps (default: 100).
    pub refine_every: u32,
    /// Reset opacities every this many refinements (default: 30, i.e. every 3000 steps).
    pub reset_alpha_every: u32,
    /// Opacity reset value as a fraction of `cull_alpha_thresh` (default: 0.8, i.e. 0.08).
    pub reset_alpha_factor: f32,
    /// Densify where the mean screen-space positional gradient norm, times `0.5 max(H, W)`,
    /// exceeds this (default: 2e-4).
    pub densify_grad_thresh: f32,
    /// Split (above) or clone (at or below) by the largest scale (m) (default: 0.01).
    pub densify_size_thresh_m: f32,
    /// Copies a split Gaussian is replaced by (default: 2).
    pub n_split_samples: u32,
    /// Split copies' scales are divided by this (default: 1.6).
    pub split_scale_divisor: f32,
    /// Prune below this opacity (default: 0.1).
    pub cull_alpha_thresh: f32,
    /// After the first opacity reset, prune above this largest scale (m) (default: 0.5).
    pub cull_scale_thresh_m: f32,
    /// Prune above this screen size, radius / max(H, W) (default: 0.15).
    pub cull_screen_size: f32,
    /// Also split above this screen size (default: 0.05).
    pub split_screen_size: f32,
    /// Screen-size criteria apply before this step (default: 4000).
    pub stop_screen_size_at: u32,
    /// No densification from this step on (default: 15000).
    pub stop_split_at: u32,
    /// Seed for the split samples (default: 0).
    pub seed: u64,
}

impl Default for DensifyConfig {
    fn default() -> Self {
        Self {
            warmup_steps: 500,
            refine_every: 100,
            reset_alpha_every: 30,
            reset_alpha_factor: 0.8,
            densify_grad_thresh: 2e-4,
            densify_size_thresh_m: 0.01,
            n_split_samples: 2,
            split_scale_divisor: 1.6,
            cull_alpha_thresh: 0.1,
            cull_scale_thresh_m: 0.5,
            cull_screen_size: 0.15,
            split_screen_size: 0.05,
            stop_screen_size_at: 4000,
            stop_split_at: 15000,
            seed: 0,
        }
    }
}

impl DensifyConfig {
    /// Whether a refinement can ever run (`refine_every > 0` and a warm-up that ends; the
    /// geometry default's `warmup_steps = u32::MAX` turns densification off).
    pub fn refines(&self) -> bool {
        self.refine_every > 0 && self.warmup_steps < u32::MAX
    }

    /// Whether the refinements of steps up to `steps` only clone and split Gaussians (whose
    /// mean screen-space gradient passes the threshold): no opacity or screen-size cull, no
    /// opacity reset, and so no scale cull (which starts after the first reset). A training
    /// whose gradient reaches only some Gaussians then leaves every other one exactly as it
    /// was (Adam moves nothing that never had a gradient).
    pub fn only_densifies(&self, steps: u32) -> bool {
        let refinements = steps.checked_div(self.refine_every).unwrap_or(0);
        let screen_cull = self.cull_screen_size.is_finite()
            && self.stop_screen_size_at > self.warmup_steps.saturating_add(1);
        !self.refines()
            || (self.cull_alpha_thresh <= 0.0
                && !screen_cull
                && self.reset_alpha_every > refinements)
    }
}

/// The layout a refinement gave the field: new row `r` holds old row `rows[r]`; rows below
/// `kept` are the old Gaussians themselves (in their old order), the rest new ones (clones,
/// then split samples) made from `rows[r]`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Relayout {
    /// Old row of each new row (the source of a new Gaussian).
    pub rows: Vec<usize>,
    /// How many leading rows are kept old Gaussians.
    pub kept: usize,
}

/// What one refinement did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DensifyStats {
    /// Gaussians cloned.
    pub cloned: usize,
    /// Gaussians split (each replaced by `n_split_samples`).
    pub split: usize,
    /// Gaussians pruned.
    pub pruned: usize,
    /// Whether opacities were reset.
    pub opacity_reset: bool,
}

/// Accumulates screen-space statistics between refinements and applies them.
#[derive(Clone, Debug)]
pub struct Densifier {
    /// Settings.
    pub config: DensifyConfig,
    grad_norm_sum: Vec<f32>,
    vis_count: Vec<u32>,
    max_screen: Vec<f32>,
    max_side_px: u32,
    last: Option<Relayout>,
}

impl Densifier {
    /// Empty statistics for `n` Gaussians.
    pub fn new(config: DensifyConfig, n: usize) -> Self {
        Self {
            config,
            grad_norm_sum: vec![0.0; n],
            vis_count: vec![0; n],
            max_screen: vec![0.0; n],
            max_side_px: 1,
            last: None,
        }
    }

    /// The layout of the latest refinement that ran (`None` before the first).
    pub fn last_relayout(&self) -> Option<&Relayout> {
        self.last.as_ref()
    }

    /// Records one view's backward pass (image `width` x `height`).
    pub fn record(&mut self, grad: &FieldGrad, width: u32, height: u32) {
        let side = width.max(height).max(1);
        self.max_side_px = side;
        for i in 0..self.vis_count.len().min(grad.radius_px.len()) {
            if grad.radius_px[i] > 0.0 {
                self.vis_count[i] += 1;
                self.grad_norm_sum[i] += grad.mean2d_norm[i];
                self.max_screen[i] = self.max_screen[i].max(grad.radius_px[i] / side as f32);
            }
        }
    }

    /// Refines `field` (and `adam`'s state) if `step` is a refinement step; returns what was done.
    pub fn step(
        &mut self,
        step: u32,
        field: &mut GaussianField,
        adam: &mut Adam,
    ) -> Result<DensifyStats, SplatError> {
        let c = self.config;
        let mut stats = DensifyStats::default();
        if step <= c.warmup_steps || c.refine_every == 0 || !step.is_multiple_of(c.refine_every) {
            return Ok(stats);
        }
        let n = field.len();
        if self.vis_count.len() != n {
            return Err(SplatError::StateMismatch {
                problem: format!(
                    "densifier tracks {} Gaussians, field has {n}",
                    self.vis_count.len()
                ),
            });
        }
        let max_scale = |f: &GaussianField, i: usize| {
            f.log_scales[3 * i..3 * i + 3]
                .iter()
                .fold(f32::NEG_INFINITY, |m, v| m.max(*v))
                .exp()
        };
        let screen_ok = step < c.stop_screen_size_at;
        let mut clone_ids = Vec::new();
        let mut split_ids = Vec::new();
        if step < c.stop_split_at {
            for i in 0..n {
                if self.vis_count[i] == 0 {
                    continue;
                }
                let avg = self.grad_norm_sum[i] / self.vis_count[i] as f32
                    * 0.5
                    * self.max_side_px as f32;
                if avg <= c.densify_grad_thresh {
                    continue;
                }
                let s = max_scale(field, i);
                if s > c.densify_size_thresh_m
                    || (screen_ok && self.max_screen[i] > c.split_screen_size)
                {
                    split_ids.push(i);
                } else {
                    clone_ids.push(i);
                }
            }
        }
        let refinements = step / c.refine_every;
        let after_reset = refinements > c.reset_alpha_every;
        let mut keep = vec![true; n];
        for &i in &split_ids {
            keep[i] = false;
        }
        for (i, k) in keep.iter_mut().enumerate() {
            let opacity = sigmoid(field.opacity_logits[i]);
            let too_big = (after_reset && max_scale(field, i) > c.cull_scale_thresh_m)
                || (screen_ok && self.max_screen[i] > c.cull_screen_size);
            if *k && (opacity < c.cull_alpha_thresh || too_big) {
                *k = false;
                stats.pruned += 1;
            }
        }
        // New layout: kept originals, clones, split samples.
        let mut sources: Vec<Option<usize>> = Vec::new();
        let mut rows: Vec<usize> = Vec::new();
        for (i, k) in keep.iter().enumerate() {
            if *k {
                sources.push(Some(i));
                rows.push(i);
            }
        }
        for &i in &clone_ids {
            sources.push(None);
            rows.push(i);
        }
        let kept = rows.len() - clone_ids.len();
        let split_start = rows.len();
        for &i in &split_ids {
            for _ in 0..c.n_split_samples {
                sources.push(None);
                rows.push(i);
            }
        }
        let mut new_field = field.select(&rows);
        let mut rng =
            ChaCha8Rng::seed_from_u64(c.seed ^ u64::from(step).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let shrink = c.split_scale_divisor.ln();
        for (r, &i) in rows.iter().enumerate().skip(split_start) {
            let q = &field.rotations[4 * i..4 * i + 4];
            let norm = q.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12);
            let rot = rotation_matrix([q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm]);
            let mut z = [0.0f32; 3];
            for (a, zk) in z.iter_mut().enumerate() {
                // Box-Muller.
                let u1: f32 = rng.random_range(f32::EPSILON..1.0);
                let u2: f32 = rng.random_range(0.0..1.0);
                *zk = (-2.0 * u1.ln()).sqrt()
                    * (std::f32::consts::TAU * u2).cos()
                    * field.log_scales[3 * i + a].exp();
            }
            let offset = rot * glam::Vec3::from_array(z);
            for a in 0..3 {
                new_field.means[3 * r + a] += offset[a];
                new_field.log_scales[3 * r + a] -= shrink;
            }
        }
        stats.cloned = clone_ids.len();
        stats.split = split_ids.len();
        *field = new_field;
        adam.remap(field, &sources);
        self.last = Some(Relayout { rows, kept });
        if c.reset_alpha_every > 0 && refinements.is_multiple_of(c.reset_alpha_every) {
            let reset = c.reset_alpha_factor * c.cull_alpha_thresh;
            let logit = (reset / (1.0 - reset)).ln();
            let mut rows = Vec::new();
            for (i, l) in field.opacity_logits.iter_mut().enumerate() {
                if *l > logit {
                    *l = logit;
                    rows.push(i);
                }
            }
            adam.reset_rows(Param::Opacity, field, &rows);
            stats.opacity_reset = true;
        }
        let n = field.len();
        self.grad_norm_sum = vec![0.0; n];
        self.vis_count = vec![0; n];
        self.max_screen = vec![0.0; n];
        Ok(stats)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_is_exponential_between_its_ends() {
        let s = LrSchedule::exponential(1.6e-4, 1.6e-6, 30_000);
        assert!((s.at(0) - 1.6e-4).abs() < 1e-9, "start");
        assert!((s.at(30_000) - 1.6e-6).abs() < 1e-10, "end");
        assert!(
            (s.at(15_000) - 1.6e-5).abs() < 1e-9,
            "geometric midpoint, got {}",
            s.at(15_000)
        );
        assert_eq!(s.at(60_000), s.at(30_000), "constant after max_steps");
    }

    #[test]
    fn only_densifies_while_no_cull_or_reset_can_run() {
        // The scene update's schedule: warm-up 31, every 21, no opacity or screen cull.
        let update = DensifyConfig {
            warmup_steps: 31,
            refine_every: 21,
            cull_alpha_thresh: 0.0,
            cull_screen_size: f32::INFINITY,
            ..DensifyConfig::default()
        };
        assert!(
            update.only_densifies(600),
            "28 refinements, the reset is at 30"
        );
        assert!(
            !update.only_densifies(630),
            "the 30th refinement resets opacities"
        );
        let culls = DensifyConfig {
            cull_alpha_thresh: 0.1,
            ..update
        };
        assert!(!culls.only_densifies(600));
        let screen = DensifyConfig {
            cull_screen_size: 0.15,
            ..update
        };
        assert!(!screen.only_densifies(600));
        let never_resets = DensifyConfig {
            reset_alpha_every: 0,
            ..update
        };
        assert!(
            !never_resets.only_densifies(600),
            "with no reset the scale cull runs from the first refinement"
        );
        let off = DensifyConfig {
            warmup_steps: u32::MAX,
            ..culls
        };
        assert!(off.only_densifies(600), "no refinement at all");
    }

    #[test]
    fn adam_minimises_a_quadratic() {
        let mut field = GaussianField::new(4, 0, 2).expect("field");
        let target = [
            0.3f32, -0.2, 0.1, 0.5, 0.0, -0.4, 0.2, 0.2, 0.1, -0.1, 0.3, 0.0,
        ];
        let mut cfg = AdamConfig::official(1000);
        cfg.groups[0].lr = LrSchedule::constant(1e-2);
        let mut adam = Adam::new(cfg, &field);
        for step in 0..2000 {
            let mut g = FieldGrad::zeros_like(&field);
            for (k, t) in target.iter().enumerate() {
                g.means[k] = 2.0 * (field.means[k] - t);
            }
            adam.step(&mut field, &g, step).expect("step");
        }
        for (k, t) in target.iter().enumerate() {
            assert!(
                (field.means[k] - t).abs() < 2e-2,
                "mean {k}: {} vs {t}",
                field.means[k]
            );
        }
    }

    #[test]
    fn densifier_clones_splits_and_prunes() {
        let mut field = GaussianField::new(4, 0, 3).expect("field");
        field.log_scales[0..3].fill(0.005f32.ln()); // small -> clone
        field.log_scales[3..6].fill(0.05f32.ln()); // large -> split
        field.log_scales[6..9].fill(0.005f32.ln());
        field.log_scales[9..12].fill(0.005f32.ln());
        field.opacity_logits = vec![2.0, 2.0, 2.0, -5.0]; // last is transparent -> pruned
        field.latents[3] = 7.0; // Gaussian 1's latent travels with its split copies
        let mut adam = Adam::new(AdamConfig::default(), &field);
        let mut d = Densifier::new(DensifyConfig::default(), 4);
        let mut g = FieldGrad::zeros_like(&field);
        g.mean2d_norm = vec![1e-3, 1e-3, 0.0, 0.0];
        g.radius_px = vec![2.0, 2.0, 2.0, 2.0];
        d.record(&g, 640, 480);
        let stats = d.step(600, &mut field, &mut adam).expect("refine");
        assert_eq!(stats.cloned, 1, "{stats:?}");
        assert_eq!(stats.split, 1, "{stats:?}");
        assert_eq!(stats.pruned, 1, "{stats:?}");
        // kept: 0, 2; clone of 0; two samples of 1.
        assert_eq!(field.len(), 5, "field size after refinement");
        assert_eq!(field.latents[3 * 3], 7.0, "split copy keeps the latent");
        let s = field.log_scales[3 * 4].exp();
        assert!((s - 0.05 / 1.6).abs() < 1e-4, "split scale {s}");
        field.validate().expect("consistent shapes");
    }
}
