//! The tile rasterizer's forward pass against the naive f64 per-pixel reference
//! ([`splat::reference::render_naive`]: every Gaussian at every pixel, sorted by depth).
//! Tolerance: 1e-5 absolute on every channel (f32 accumulation of at most ~30 terms of
//! magnitude <= 3 m).

mod common;

use splat::raster::{self, Pixels};
use splat::reference::render_naive;
use splat::{ChannelSet, RasterConfig, RenderOutput};

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "channel lengths differ");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn compare(tile: &RenderOutput, naive: &RenderOutput) {
    for (name, a, b) in [
        ("rgb", &tile.rgb, &naive.rgb),
        ("depth", &tile.depth, &naive.depth),
        ("normal", &tile.normal, &naive.normal),
        ("latent", &tile.latent, &naive.latent),
        ("alpha", &tile.alpha, &naive.alpha),
    ] {
        let diff = max_abs_diff(a, b);
        assert!(diff < 1e-5, "{name}: max |tile - naive| = {diff}");
    }
}

#[test]
fn full_frame_matches_naive_reference() {
    for (seed, degree, dim) in [(1, 3, 8), (2, 0, 16), (3, 1, 32), (4, 2, 8)] {
        let cam = common::camera(64, 48);
        let field = common::random_field(seed, 40, degree, dim, &cam);
        let config = RasterConfig::default();
        let (out, state) =
            raster::forward(&field, &cam, ChannelSet::ALL, Pixels::Full, &config).expect("forward");
        assert!(
            state.visible_count() >= 30,
            "most Gaussians must be visible"
        );
        let pixels: Vec<[u32; 2]> = (0..cam.height)
            .flat_map(|v| (0..cam.width).map(move |u| [u, v]))
            .collect();
        let naive = render_naive(&field, &cam, ChannelSet::ALL, &pixels, &config).to_f32(dim);
        compare(&out, &naive);
        assert!(
            out.alpha.iter().any(|a| *a > 0.5),
            "the scene must cover some pixels"
        );
    }
}

#[test]
fn sparse_equals_full_at_the_same_pixels_bit_for_bit() {
    let cam = common::camera(64, 48);
    let field = common::random_field(9, 40, 3, 8, &cam);
    let config = RasterConfig::default();
    let (full, _) =
        raster::forward(&field, &cam, ChannelSet::ALL, Pixels::Full, &config).expect("forward");
    let samples = common::random_pixels(5, 300, &cam);
    let (sparse, state) = raster::forward(
        &field,
        &cam,
        ChannelSet::ALL,
        Pixels::Sparse(&samples),
        &config,
    )
    .expect("sparse forward");
    assert!(state.intersection_count() > 0, "sparse mode binned nothing");
    for (k, &[u, v]) in samples.iter().enumerate() {
        let o = (v * cam.width + u) as usize;
        assert_eq!(sparse.alpha[k], full.alpha[o], "alpha at sample {k}");
        assert_eq!(sparse.depth[k], full.depth[o], "depth at sample {k}");
        assert_eq!(
            &sparse.rgb[3 * k..3 * k + 3],
            &full.rgb[3 * o..3 * o + 3],
            "rgb at {k}"
        );
        assert_eq!(
            &sparse.latent[8 * k..8 * k + 8],
            &full.latent[8 * o..8 * o + 8],
            "latent at {k}"
        );
    }
}

#[test]
fn sparse_mode_bins_only_the_sampled_tiles() {
    let cam = common::camera(160, 128);
    let field = common::random_field(11, 200, 0, 8, &cam);
    let config = RasterConfig::default();
    let (_, full) =
        raster::forward(&field, &cam, ChannelSet::ALL, Pixels::Full, &config).expect("forward");
    let samples = [[3u32, 3u32], [4, 5]];
    let (_, sparse) = raster::forward(
        &field,
        &cam,
        ChannelSet::ALL,
        Pixels::Sparse(&samples),
        &config,
    )
    .expect("sparse forward");
    assert!(
        sparse.intersection_count() * 20 < full.intersection_count(),
        "one tile sampled: {} intersections vs {} for the full frame",
        sparse.intersection_count(),
        full.intersection_count()
    );
}

#[test]
fn masked_equals_full_where_active_and_gives_the_full_gradient_bit_for_bit() {
    let cam = common::camera(64, 48);
    let field = common::random_field(21, 40, 3, 8, &cam);
    let config = RasterConfig::default();
    let (full, full_state) =
        raster::forward(&field, &cam, ChannelSet::ALL, Pixels::Full, &config).expect("forward");
    // A disc of active pixels, and the loss reading an inner disc.
    let dist = |o: usize| {
        let (u, v) = ((o % 64) as f32, (o / 64) as f32);
        (u - 20.0).hypot(v - 22.0)
    };
    let active: Vec<bool> = (0..cam.pixel_count()).map(|o| dist(o) < 14.0).collect();
    let (masked, masked_state) =
        raster::forward_masked(&field, &cam, ChannelSet::ALL, &active, &config)
            .expect("masked forward");
    let d = field.latent_dim;
    for (o, &a) in active.iter().enumerate() {
        if !a {
            continue;
        }
        assert_eq!(masked.alpha[o], full.alpha[o], "alpha at {o}");
        assert_eq!(masked.depth[o], full.depth[o], "depth at {o}");
        assert_eq!(masked.rgb[3 * o..3 * o + 3], full.rgb[3 * o..3 * o + 3]);
        assert_eq!(
            masked.normal[3 * o..3 * o + 3],
            full.normal[3 * o..3 * o + 3]
        );
        assert_eq!(
            masked.latent[d * o..d * (o + 1)],
            full.latent[d * o..d * (o + 1)]
        );
    }
    // Far from the disc nothing is composited.
    let far: Vec<usize> = (0..cam.pixel_count()).filter(|&o| dist(o) > 20.0).collect();
    assert!(far.iter().all(|&o| masked.alpha[o] == 0.0));
    assert!(
        far.iter().any(|&o| full.alpha[o] > 0.1),
        "the full render covers pixels the masked one leaves out"
    );

    let mut grad = RenderOutput::zeros(cam.pixel_count(), ChannelSet::ALL, d);
    let w = common::weights(3, cam.pixel_count() * 16);
    for o in (0..cam.pixel_count()).filter(|&o| dist(o) < 9.0) {
        grad.rgb[3 * o..3 * o + 3].copy_from_slice(&w[16 * o..16 * o + 3]);
        grad.depth[o] = w[16 * o + 3];
        grad.normal[3 * o..3 * o + 3].copy_from_slice(&w[16 * o + 4..16 * o + 7]);
        grad.latent[d * o..d * (o + 1)].copy_from_slice(&w[16 * o + 7..16 * o + 7 + d]);
        grad.alpha[o] = w[16 * o + 15];
    }
    let from_full = raster::backward(&field, &full_state, &grad).expect("backward");
    let from_masked = raster::backward(&field, &masked_state, &grad).expect("masked backward");
    for param in splat::Param::ALL {
        assert_eq!(
            from_full.param(param),
            from_masked.param(param),
            "{param:?} gradient"
        );
        assert!(
            from_full.param(param).iter().any(|&g| g != 0.0),
            "{param:?}: the read pixels move the field"
        );
    }
    // Gaussians that cannot reach an active pixel take no gradient from a loss read there.
    let reach = raster::reaches_active_pixels(&field, &cam, &active, &config).expect("reach");
    let unreached: Vec<usize> = (0..field.len()).filter(|&i| !reach[i]).collect();
    assert!(
        !unreached.is_empty() && unreached.len() < field.len(),
        "the disc reaches some Gaussians, not all: {} unreached of {}",
        unreached.len(),
        field.len()
    );
    for param in splat::Param::ALL {
        let row = field.row_len(param);
        for &i in &unreached {
            assert!(
                from_full.param(param)[i * row..(i + 1) * row]
                    .iter()
                    .all(|&g| g == 0.0),
                "{param:?} gradient of unreached Gaussian {i}"
            );
        }
    }
    assert_eq!(from_full.mean2d_norm, from_masked.mean2d_norm);
    assert_eq!(from_full.radius_px, from_masked.radius_px);
    let wrong = vec![true; 10];
    assert!(
        raster::forward_masked(&field, &cam, ChannelSet::ALL, &wrong, &config).is_err(),
        "a mask of the wrong size is refused"
    );
}
