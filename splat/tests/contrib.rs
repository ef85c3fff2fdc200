//! The latent-only path on frozen geometry ([`splat::contrib`]) against the full rasterizer.
//!
//! Tolerances:
//! - rendered latents and alpha: **bit-identical** to `raster::forward` (same weights, same
//!   summation order from 0);
//! - latent gradient: `|contrib - backward| <= 1e-5 * max(1, largest |backward| of the field)`
//!   per component (both sum the same products `w_i(p) g(p)`, in pixel order here and in tile /
//!   lane order in the backward, so they differ by f32 rounding only; observed ~1e-7 relative);
//! - finite differences: the f64 naive renderer, central differences with `h = 1e-3` (the
//!   latent channel is linear in the latents, so truncation error is zero), relative error
//!   below 1e-3 with a floor of 1e-2 of the largest component.

mod common;

use splat::contrib::{FrozenView, contributions};
use splat::raster::{self, Pixels};
use splat::reference::render_naive;
use splat::{Camera, Channel, ChannelSet, GaussianField, RasterConfig, RenderOutput, SplatError};

/// (seed, Gaussians, width, height, pixels): sparse and dense fields, one and several tiles.
const CASES: [(u64, usize, u32, u32, usize); 5] = [
    (1, 12, 48, 40, 150),
    (2, 60, 48, 40, 400),
    (3, 400, 48, 40, 300),
    (4, 250, 100, 70, 700),
    (5, 800, 64, 48, 200),
];

fn latent_only() -> ChannelSet {
    ChannelSet::NONE.with(Channel::Latent)
}

fn setup(
    case: (u64, usize, u32, u32, usize),
    dim: usize,
) -> (Camera, GaussianField, Vec<[u32; 2]>) {
    let (seed, n, w, h, p) = case;
    let cam = common::camera(w, h);
    let field = common::random_field(seed, n, 0, dim, &cam);
    let mut pixels = common::random_pixels(seed + 100, p, &cam);
    // A repeated pixel and the image corners.
    pixels.push(pixels[0]);
    pixels.extend([[0, 0], [w - 1, h - 1], [w - 1, 0], [0, h - 1]]);
    (cam, field, pixels)
}

#[test]
fn rendered_latent_and_alpha_are_the_forward_bit_for_bit() {
    let config = RasterConfig::default();
    let mut saturated = 0usize;
    for case in CASES {
        for dim in [1, 8, 33] {
            let (cam, field, pixels) = setup(case, dim);
            let (out, _) = raster::forward(
                &field,
                &cam,
                latent_only(),
                Pixels::Sparse(&pixels),
                &config,
            )
            .expect("forward");
            let c = contributions(&field, &cam, &pixels, &config).expect("contributions");
            assert_eq!(c.pixel_count(), pixels.len());
            let latent = c.render_latent(&field).expect("render");
            assert_eq!(latent.len(), out.latent.len());
            for (k, (a, b)) in latent.iter().zip(&out.latent).enumerate() {
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "case {case:?} D {dim}: latent value {k}: {a} vs forward {b}"
                );
            }
            for (k, (a, b)) in c.alpha().iter().zip(&out.alpha).enumerate() {
                assert_eq!(a.to_bits(), b.to_bits(), "case {case:?}: alpha {k}");
            }
            // Weights are alpha T front to back: they sum to the accumulated alpha.
            for p in 0..c.pixel_count() {
                let (g, w) = c.pixel(p);
                assert_eq!(g.len(), w.len());
                assert!(w.iter().all(|x| *x > 0.0 && *x <= 0.99), "pixel {p}");
                let s: f32 = w.iter().sum();
                assert!(
                    (s - c.alpha()[p]).abs() < 1e-5,
                    "pixel {p}: {s} vs {}",
                    c.alpha()[p]
                );
                saturated += usize::from(c.alpha()[p] > 0.999);
            }
        }
    }
    assert!(
        saturated > 100,
        "the dense cases reach the transmittance stop"
    );
}

#[test]
fn full_image_pixel_list_matches_the_full_forward() {
    let config = RasterConfig::default();
    let (cam, field, _) = setup(CASES[3], 4);
    let all: Vec<[u32; 2]> = (0..cam.height)
        .flat_map(|v| (0..cam.width).map(move |u| [u, v]))
        .collect();
    let (out, _) =
        raster::forward(&field, &cam, latent_only(), Pixels::Full, &config).expect("forward");
    let c = contributions(&field, &cam, &all, &config).expect("contributions");
    let latent = c.render_latent(&field).expect("render");
    assert!(
        latent
            .iter()
            .zip(&out.latent)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    assert!(
        c.alpha()
            .iter()
            .zip(&out.alpha)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
}

#[test]
fn a_frozen_view_serves_new_latents_and_new_pixels() {
    let config = RasterConfig::default();
    let (cam, mut field, _) = setup(CASES[3], 8);
    let view = FrozenView::new(&field, &cam, &config).expect("view");
    assert_eq!(view.gaussian_count(), field.len());
    assert!(view.visible_count() > 0 && view.memory_bytes() > 0);
    for round in 0..3u64 {
        let w = common::weights(50 + round, field.latents.len());
        field.latents.copy_from_slice(&w);
        let px = common::random_pixels(200 + round, 300, &cam);
        let (out, _) = raster::forward(&field, &cam, latent_only(), Pixels::Sparse(&px), &config)
            .expect("forward");
        let latent = view
            .contributions(&px)
            .expect("contributions")
            .render_latent(&field)
            .expect("render");
        assert!(
            latent
                .iter()
                .zip(&out.latent)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "round {round}"
        );
    }
}

#[test]
fn latent_gradient_equals_the_backward_pass() {
    let config = RasterConfig::default();
    for case in CASES {
        for dim in [1, 8, 33] {
            let (cam, field, pixels) = setup(case, dim);
            let channels = latent_only();
            let (_, state) =
                raster::forward(&field, &cam, channels, Pixels::Sparse(&pixels), &config)
                    .expect("forward");
            let mut grad = RenderOutput::zeros(pixels.len(), channels, dim);
            grad.latent
                .copy_from_slice(&common::weights(case.0 + 9, pixels.len() * dim));
            let full = raster::backward(&field, &state, &grad).expect("backward");
            let c = contributions(&field, &cam, &pixels, &config).expect("contributions");
            let rows = c.latent_grad(&grad.latent, dim).expect("latent grad");
            assert!(rows.rows.windows(2).all(|w| w[0] < w[1]), "rows ascending");
            let mut dense = vec![0.0f32; field.latents.len()];
            rows.add_into(&mut dense).expect("add");
            let scale = full.latents.iter().fold(1.0f32, |m, v| m.max(v.abs()));
            let mut worst = 0.0f32;
            for (k, (a, b)) in dense.iter().zip(&full.latents).enumerate() {
                let err = (a - b).abs();
                worst = worst.max(err / scale);
                assert!(
                    err <= 1e-5 * scale,
                    "case {case:?} D {dim}: latent grad {k} (Gaussian {}): {a} vs backward {b}",
                    k / dim
                );
            }
            // Rows outside the list have a zero backward gradient.
            let mut listed = vec![false; field.len()];
            for &g in &rows.rows {
                listed[g as usize] = true;
            }
            for (i, on) in listed.iter().enumerate() {
                if !on {
                    assert!(
                        full.latents[i * dim..(i + 1) * dim]
                            .iter()
                            .all(|v| *v == 0.0),
                        "Gaussian {i} has a backward gradient but no contribution"
                    );
                }
            }
            rows.clear_in(&mut dense).expect("clear");
            assert!(dense.iter().all(|v| *v == 0.0));
            println!("case {case:?} D {dim}: worst relative difference {worst:.2e}");
        }
    }
}

#[test]
fn latent_gradient_matches_finite_differences_of_the_naive_renderer() {
    let config = RasterConfig::default();
    let dim = 4;
    let (cam, field, pixels) = setup(CASES[1], dim);
    let weights = common::weights(77, pixels.len() * dim);
    let c = contributions(&field, &cam, &pixels, &config).expect("contributions");
    let rows = c.latent_grad(&weights, dim).expect("latent grad");
    let mut analytic = vec![0.0f32; field.latents.len()];
    rows.add_into(&mut analytic).expect("add");
    let eval = |f: &GaussianField| -> f64 {
        let out = render_naive(f, &cam, latent_only(), &pixels, &config);
        out.latent
            .iter()
            .zip(&weights)
            .map(|(a, b)| a * f64::from(*b))
            .sum()
    };
    let scale = analytic.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(scale > 0.0);
    let mut checked = 0;
    let mut f = field.clone();
    // A few latents of Gaussians that contribute, and one that does not.
    let mut picks: Vec<usize> = rows
        .rows
        .iter()
        .take(6)
        .map(|&g| g as usize * dim + 1)
        .collect();
    if let Some(i) = (0..field.len()).find(|i| !rows.rows.contains(&(*i as u32))) {
        picks.push(i * dim);
    }
    for k in picks {
        let h = 1e-3f32;
        let x = f.latents[k];
        f.latents[k] = x + h;
        let lp = eval(&f);
        f.latents[k] = x - h;
        let lm = eval(&f);
        f.latents[k] = x;
        let fd = (lp - lm) / (f64::from(x + h) - f64::from(x - h));
        let a = f64::from(analytic[k]);
        let denom = fd.abs().max(1e-2 * f64::from(scale));
        assert!(
            (a - fd).abs() <= 1e-3 * denom,
            "latent {k}: analytic {a:.6e} fd {fd:.6e}"
        );
        checked += 1;
    }
    assert!(checked >= 6);
}

#[test]
fn bad_inputs_are_errors() {
    let config = RasterConfig::default();
    let (cam, field, pixels) = setup(CASES[0], 3);
    let err = contributions(&field, &cam, &[[cam.width, 0]], &config).unwrap_err();
    assert!(matches!(err, SplatError::PixelOutOfRange { .. }), "{err}");
    let c = contributions(&field, &cam, &pixels, &config).expect("contributions");
    let err = c.latent_grad(&[0.0; 5], 3).unwrap_err();
    assert!(err.to_string().contains("grad_latent"), "{err}");
    let mut other = common::random_field(9, 20, 0, 3, &cam);
    other.latent_dim = 3;
    let err = c.render_latent(&other).unwrap_err();
    assert!(matches!(err, SplatError::StateMismatch { .. }), "{err}");
    let rows = c
        .latent_grad(&vec![1.0; pixels.len() * 3], 3)
        .expect("grad");
    let err = rows.add_into(&mut [0.0; 2]).unwrap_err();
    assert!(matches!(err, SplatError::Shape { .. }), "{err}");
}

#[test]
fn outputs_do_not_depend_on_the_thread_count() {
    let config = RasterConfig::default();
    let (cam, field, pixels) = setup(CASES[4], 8);
    let grad = common::weights(3, pixels.len() * 8);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| {
            let c = contributions(&field, &cam, &pixels, &config).expect("contributions");
            let latent = c.render_latent(&field).expect("render");
            let rows = c.latent_grad(&grad, 8).expect("grad");
            (c, latent, rows)
        })
    };
    let (c1, l1, r1) = run(1);
    let (c3, l3, r3) = run(3);
    assert_eq!(c1, c3);
    assert!(l1.iter().zip(&l3).all(|(a, b)| a.to_bits() == b.to_bits()));
    assert_eq!(r1.rows, r3.rows);
    assert!(
        r1.values
            .iter()
            .zip(&r3.values)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
}
