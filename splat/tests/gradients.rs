//! Finite-difference checks of the backward pass, for every parameter group through every
//! channel, in full and sparse modes, and for a masked render (`raster::forward_masked`) whose
//! loss reads only part of the image (the backward skips the pixels with zero gradient).
//!
//! # Tolerance policy
//!
//! The loss is a fixed random linear functional of one channel's outputs, `L = sum_p w_p . out_p`,
//! so `d L / d out = w`. The analytic gradient comes from the f32 rasterizer; the reference is
//! a central difference of the **f64** naive renderer ([`splat::reference::render_naive`]), with
//! the parameter stepped in f32 by `h = 1e-5 max(1, |x|)` and the exact step `fl(x + h) - fl(x - h)`
//! in the denominator, so truncation (O(h^2)) and rounding (~1e-16 / h) errors are far below the
//! tolerance.
//!
//! Rendering has kinks and jumps (alpha skip at 1/255, the 0.99 clamp, the transmittance stop,
//! colour clamp at 0, the shortest-axis choice). A component is *ill-conditioned* when its
//! one-sided differences disagree by more than 10 % of the group scale (a jump or kink
//! within h); such components are skipped and counted, and at most 3 % may be skipped.
//!
//! A well-conditioned component passes when `|analytic - fd| <= 1e-3 max(|fd|, 1e-2 g)` where `g` is
//! the largest `|fd|` of its parameter group (relative error below 1e-3, with a floor so that
//! components 100x smaller than their group, dominated by f32 cancellation, are compared at
//! 1e-5 of the group scale).

mod common;

use splat::raster::{self, Pixels};
use splat::reference::{NaiveOutput, render_naive};
use splat::{Camera, Channel, ChannelSet, GaussianField, Param, RasterConfig, RenderOutput};

/// Which pixels are rendered and read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    /// Every pixel, every pixel read.
    Full,
    /// 150 random pixels.
    Sparse,
    /// A masked render of the top-left block of the image, the loss reading the block minus
    /// every third pixel (zero gradient elsewhere).
    Masked,
}

/// Which channel the loss reads.
#[derive(Clone, Copy, Debug)]
enum Target {
    Channel(Channel),
    Alpha,
}

struct Setup {
    cam: Camera,
    field: GaussianField,
    pixels: Vec<[u32; 2]>,
    mode_sparse: Option<Vec<[u32; 2]>>,
    /// The pixels a masked render composites (`Mode::Masked`).
    active: Option<Vec<bool>>,
    channels: ChannelSet,
    grad: RenderOutput,
}

fn setup(target: Target, mode: Mode, seed: u64) -> Setup {
    let cam = common::camera(48, 40);
    let field = common::random_field(seed, 12, 3, 8, &cam);
    let all: Vec<[u32; 2]> = (0..cam.height)
        .flat_map(|v| (0..cam.width).map(move |u| [u, v]))
        .collect();
    let mode_sparse = (mode == Mode::Sparse).then(|| common::random_pixels(seed + 100, 150, &cam));
    let pixels = mode_sparse.clone().unwrap_or(all);
    let channels = match target {
        Target::Channel(c) => ChannelSet::NONE.with(c),
        Target::Alpha => ChannelSet::NONE,
    };
    let p = pixels.len();
    let mut grad = RenderOutput::zeros(p, channels, field.latent_dim);
    let w = common::weights(seed + 7, p * 8);
    match target {
        Target::Channel(Channel::Rgb) => grad.rgb.copy_from_slice(&w[..3 * p]),
        Target::Channel(Channel::Depth) => grad.depth.copy_from_slice(&w[..p]),
        Target::Channel(Channel::Normal) => grad.normal.copy_from_slice(&w[..3 * p]),
        Target::Channel(Channel::Latent) => grad.latent.copy_from_slice(&w[..8 * p]),
        Target::Alpha => {}
    }
    match target {
        Target::Alpha => grad.alpha.copy_from_slice(&w[..p]),
        Target::Channel(_) => grad.alpha.fill(0.0),
    }
    let active = (mode == Mode::Masked).then(|| {
        let active: Vec<bool> = pixels.iter().map(|&[u, v]| u < 30 && v < 26).collect();
        let dim = field.latent_dim;
        for (o, &a) in active.iter().enumerate() {
            if a && o % 3 != 0 {
                continue;
            }
            for (v, per) in [
                (&mut grad.rgb, 3),
                (&mut grad.normal, 3),
                (&mut grad.latent, dim),
                (&mut grad.depth, 1),
                (&mut grad.alpha, 1),
            ] {
                if !v.is_empty() {
                    v[per * o..per * (o + 1)].fill(0.0);
                }
            }
        }
        active
    });
    Setup {
        cam,
        field,
        pixels,
        mode_sparse,
        active,
        channels,
        grad,
    }
}

fn dot(a: &[f64], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * f64::from(*y)).sum()
}

fn loss(out: &NaiveOutput, grad: &RenderOutput) -> f64 {
    let mut l = dot(&out.alpha, &grad.alpha);
    if !grad.rgb.is_empty() {
        l += dot(&out.rgb, &grad.rgb);
    }
    if !grad.depth.is_empty() {
        l += dot(&out.depth, &grad.depth);
    }
    if !grad.normal.is_empty() {
        l += dot(&out.normal, &grad.normal);
    }
    if !grad.latent.is_empty() {
        l += dot(&out.latent, &grad.latent);
    }
    l
}

fn check(target: Target, mode: Mode, seed: u64) {
    let s = setup(target, mode, seed);
    let config = RasterConfig::default();
    let (_, state) = match (&s.mode_sparse, &s.active) {
        (Some(samples), _) => raster::forward(
            &s.field,
            &s.cam,
            s.channels,
            Pixels::Sparse(samples),
            &config,
        ),
        (None, Some(active)) => {
            raster::forward_masked(&s.field, &s.cam, s.channels, active, &config)
        }
        (None, None) => raster::forward(&s.field, &s.cam, s.channels, Pixels::Full, &config),
    }
    .expect("forward");
    let analytic = raster::backward(&s.field, &state, &s.grad).expect("backward");
    if mode == Mode::Full {
        // The off-screen edge cases (0: partly off the left edge, 5: beyond the Jacobian clamp)
        // and the occluded one (3) must take part, or their branches go unchecked.
        for i in [0usize, 3, 5] {
            let g: f32 = analytic.means[3 * i..3 * i + 3]
                .iter()
                .map(|v| v.abs())
                .sum();
            assert!(
                g > 0.0,
                "{target:?}: edge-case Gaussian {i} has no gradient"
            );
        }
        let behind: f32 = analytic.means[12..15].iter().map(|v| v.abs()).sum();
        assert_eq!(behind, 0.0, "Gaussian 4 is behind the camera");
    }
    let eval = |f: &GaussianField| {
        loss(
            &render_naive(f, &s.cam, s.channels, &s.pixels, &config),
            &s.grad,
        )
    };
    let l0 = eval(&s.field);
    for param in Param::ALL {
        let values = s.field.param(param);
        let mut fds = Vec::with_capacity(values.len());
        let mut smooth = Vec::with_capacity(values.len());
        let mut field = s.field.clone();
        for (k, &x) in values.iter().enumerate() {
            let h = 1e-5 * x.abs().max(1.0);
            let (xp, xm) = (x + h, x - h);
            field.param_mut(param)[k] = xp;
            let lp = eval(&field);
            field.param_mut(param)[k] = xm;
            let lm = eval(&field);
            field.param_mut(param)[k] = x;
            let fd = (lp - lm) / (f64::from(xp) - f64::from(xm));
            let plus = (lp - l0) / (f64::from(xp) - f64::from(x));
            let minus = (l0 - lm) / (f64::from(x) - f64::from(xm));
            fds.push(fd);
            smooth.push((plus, minus));
        }
        let scale = fds.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut skipped = 0;
        let mut worst = 0.0f64;
        for (k, (&fd, &(plus, minus))) in fds.iter().zip(&smooth).enumerate() {
            if (plus - minus).abs() > 0.1 * scale.max(1e-12) {
                skipped += 1;
                continue;
            }
            let a = f64::from(analytic.param(param)[k]);
            let denom = fd.abs().max(1e-2 * scale);
            if denom == 0.0 {
                assert!(
                    a.abs() < 1e-9,
                    "{target:?} {mode:?} {param:?}[{k}]: analytic {a}, fd 0"
                );
                continue;
            }
            let rel = (a - fd).abs() / denom;
            worst = worst.max(rel);
            assert!(
                rel < 1e-3,
                "{target:?} {mode:?} {param:?}[{k}] (Gaussian {}): analytic {a:.8e} fd {fd:.8e} rel {rel:.2e}",
                k / s.field.row_len(param)
            );
        }
        assert!(
            skipped * 100 <= 3 * fds.len().max(1),
            "{target:?} {mode:?} {param:?}: {skipped} of {} components ill-conditioned",
            fds.len()
        );
        println!(
            "{target:?} {mode:?} {param:?}: {} comps, scale {scale:.3e}, worst rel {worst:.2e}, skipped {skipped}",
            fds.len()
        );
    }
}

#[test]
fn rgb_full() {
    check(Target::Channel(Channel::Rgb), Mode::Full, 1);
}

#[test]
fn rgb_sparse() {
    check(Target::Channel(Channel::Rgb), Mode::Sparse, 2);
}

#[test]
fn depth_full() {
    check(Target::Channel(Channel::Depth), Mode::Full, 3);
}

#[test]
fn depth_sparse() {
    check(Target::Channel(Channel::Depth), Mode::Sparse, 4);
}

#[test]
fn normal_full() {
    check(Target::Channel(Channel::Normal), Mode::Full, 5);
}

#[test]
fn normal_sparse() {
    check(Target::Channel(Channel::Normal), Mode::Sparse, 6);
}

#[test]
fn latent_full() {
    check(Target::Channel(Channel::Latent), Mode::Full, 7);
}

#[test]
fn latent_sparse() {
    check(Target::Channel(Channel::Latent), Mode::Sparse, 8);
}

#[test]
fn alpha_full() {
    check(Target::Alpha, Mode::Full, 9);
}

#[test]
fn alpha_sparse() {
    check(Target::Alpha, Mode::Sparse, 10);
}

#[test]
fn rgb_masked() {
    check(Target::Channel(Channel::Rgb), Mode::Masked, 11);
}

#[test]
fn depth_masked() {
    check(Target::Channel(Channel::Depth), Mode::Masked, 12);
}

#[test]
fn alpha_masked() {
    check(Target::Alpha, Mode::Masked, 13);
}
