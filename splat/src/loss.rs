//! Image losses with their gradients: L1, SSIM (separable Gaussian window), depth L1 on valid
//! pixels and the paper's normal loss (eq. 9). Each returns the loss value and d loss / d
//! prediction with the prediction's shape.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::SplatError;

fn check_len(name: &'static str, expected: usize, actual: usize) -> Result<(), SplatError> {
    if expected == actual {
        Ok(())
    } else {
        Err(SplatError::Shape {
            name,
            expected,
            actual,
        })
    }
}

/// A loss value with its gradient.
#[derive(Clone, Debug, PartialEq)]
pub struct LossGrad {
    /// The loss.
    pub value: f32,
    /// d loss / d prediction, same shape as the prediction.
    pub grad: Vec<f32>,
}

/// Mean absolute error over all elements. Gradient `sign(pred - target) / n` (0 at equality).
pub fn l1(pred: &[f32], target: &[f32]) -> Result<LossGrad, SplatError> {
    check_len("target", pred.len(), target.len())?;
    Ok(l1_over(pred, target, pred.len(), |_| true))
}

/// Sum of `|pred - target|` over the elements whose target passes `include`, divided by
/// `count` (at least 1); gradient `sign(pred - target) / count` there (0 at equality), 0
/// elsewhere. Lengths are checked by the callers.
fn l1_over(pred: &[f32], target: &[f32], count: usize, include: impl Fn(f32) -> bool) -> LossGrad {
    let n = count.max(1) as f32;
    let mut value = 0.0f64;
    let grad = pred
        .iter()
        .zip(target)
        .map(|(p, t)| {
            if !include(*t) {
                return 0.0;
            }
            let d = p - t;
            value += f64::from(d.abs());
            if d > 0.0 {
                1.0 / n
            } else if d < 0.0 {
                -1.0 / n
            } else {
                0.0
            }
        })
        .collect();
    LossGrad {
        value: (value / f64::from(n)) as f32,
        grad,
    }
}

/// Depth L1 averaged over valid pixels (target depth above `min_valid_depth_m`; the official
/// code uses 0.05 m). `[P]` in, `[P]` gradient out; zero loss when no pixel is valid.
pub fn depth_l1(
    pred_m: &[f32],
    target_m: &[f32],
    min_valid_depth_m: f32,
) -> Result<LossGrad, SplatError> {
    check_len("target_m", pred_m.len(), target_m.len())?;
    let valid = target_m.iter().filter(|t| **t > min_valid_depth_m).count();
    Ok(l1_over(pred_m, target_m, valid, |t| {
        t > min_valid_depth_m && t.is_finite()
    }))
}

/// Which form of the normal loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NormalLossForm {
    /// Paper eq. 9: mean over valid pixels of `|N^ - N|^2 + 1 - N^ . N`.
    #[default]
    Paper,
    /// The official code: `0.5 MSE(N^, N)` (mean over the 3 components of valid pixels) plus
    /// `0.5 (1 - cos(N^, N))` (cosine similarity, eps 1e-8), averaged over valid pixels.
    OfficialHalf,
}

/// Normal loss between rendered normals `pred` `[P, 3]` and target normals `target` `[P, 3]`;
/// a pixel is valid when `valid[p]` is true. Zero loss when no pixel is valid.
pub fn normal_loss(
    pred: &[f32],
    target: &[f32],
    valid: &[bool],
    form: NormalLossForm,
) -> Result<LossGrad, SplatError> {
    check_len("target", pred.len(), target.len())?;
    check_len("valid", pred.len() / 3, valid.len())?;
    check_len("pred", 3 * valid.len(), pred.len())?;
    let n = valid.iter().filter(|v| **v).count().max(1) as f32;
    let mut value = 0.0f64;
    let mut grad = vec![0.0f32; pred.len()];
    for (p, ok) in valid.iter().enumerate() {
        if !ok {
            continue;
        }
        let a = &pred[3 * p..3 * p + 3];
        let b = &target[3 * p..3 * p + 3];
        let g = &mut grad[3 * p..3 * p + 3];
        match form {
            NormalLossForm::Paper => {
                let mut sq = 0.0;
                let mut dot = 0.0;
                for c in 0..3 {
                    sq += (a[c] - b[c]) * (a[c] - b[c]);
                    dot += a[c] * b[c];
                    g[c] = (2.0 * (a[c] - b[c]) - b[c]) / n;
                }
                value += f64::from(sq + 1.0 - dot);
            }
            NormalLossForm::OfficialHalf => {
                const EPS: f32 = 1e-8;
                let na = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt().max(EPS);
                let nb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt().max(EPS);
                let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
                let cos = dot / (na * nb);
                let mut sq = 0.0;
                for c in 0..3 {
                    sq += (a[c] - b[c]) * (a[c] - b[c]);
                    // d cos / d a = b / (|a||b|) - cos a / |a|^2 (|a| above eps).
                    let dcos = b[c] / (na * nb) - cos * a[c] / (na * na);
                    g[c] = (0.5 * 2.0 * (a[c] - b[c]) / 3.0 - 0.5 * dcos) / n;
                }
                value += f64::from(0.5 * sq / 3.0 + 0.5 * (1.0 - cos));
            }
        }
    }
    Ok(LossGrad {
        value: (value / f64::from(n)) as f32,
        grad,
    })
}

/// SSIM settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SsimConfig {
    /// Gaussian window size (px, odd) (default: 11).
    pub window: usize,
    /// Gaussian window standard deviation (px) (default: 1.5).
    pub sigma_px: f32,
    /// Stabiliser `C1 = (k1 L)^2` with `L = 1` (default: 0.01^2).
    pub c1: f32,
    /// Stabiliser `C2 = (k2 L)^2` (default: 0.03^2).
    pub c2: f32,
}

impl Default for SsimConfig {
    fn default() -> Self {
        Self {
            window: 11,
            sigma_px: 1.5,
            c1: 0.01 * 0.01,
            c2: 0.03 * 0.03,
        }
    }
}

/// Separable Gaussian blur of one `[H, W]` plane with zero padding ("same" size, like the 3DGS
/// `conv2d(padding = window / 2)`). The operator is self-adjoint.
fn blur(
    plane: &[f32],
    width: usize,
    height: usize,
    kernel: &[f32],
    tmp: &mut Vec<f32>,
    out: &mut Vec<f32>,
) {
    let r = kernel.len() / 2;
    tmp.clear();
    tmp.resize(width * height, 0.0);
    out.clear();
    out.resize(width * height, 0.0);
    // Each output sums its taps left to right from 0.0 (edge pixels over the taps inside the
    // image); the interior runs tap by tap over the whole row, which vectorises and adds in
    // the same order.
    let interior = r..width.saturating_sub(r).max(r);
    for y in 0..height {
        let row = &plane[y * width..(y + 1) * width];
        let dst = &mut tmp[y * width..(y + 1) * width];
        for x in (0..width).filter(|x| !interior.contains(x)) {
            let lo = x.saturating_sub(r);
            let hi = (x + r).min(width - 1);
            let mut s = 0.0;
            for (xx, value) in row.iter().enumerate().take(hi + 1).skip(lo) {
                s += kernel[xx + r - x] * value;
            }
            dst[x] = s;
        }
        if interior.is_empty() {
            continue;
        }
        let out_row = &mut dst[interior.clone()];
        for (t, &k) in kernel.iter().enumerate() {
            let src = &row[interior.start - r + t..interior.end - r + t];
            for (d, v) in out_row.iter_mut().zip(src) {
                *d += k * v;
            }
        }
    }
    for y in 0..height {
        let lo = y.saturating_sub(r);
        let hi = (y + r).min(height - 1);
        for yy in lo..=hi {
            let k = kernel[yy + r - y];
            let src = &tmp[yy * width..(yy + 1) * width];
            let dst = &mut out[y * width..(y + 1) * width];
            for (d, s) in dst.iter_mut().zip(src) {
                *d += k * s;
            }
        }
    }
}

/// Mean SSIM between interleaved images `pred` and `target` `[H, W, C]` and d SSIM / d pred.
/// Use `1 - value` (gradient negated) as a loss.
pub fn ssim(
    pred: &[f32],
    target: &[f32],
    width: usize,
    height: usize,
    channels: usize,
    config: &SsimConfig,
) -> Result<LossGrad, SplatError> {
    ssim_within(
        pred,
        target,
        width,
        height,
        channels,
        config,
        [0, 0, width, height],
    )
}

/// [`ssim`]'s part from the rectangle `[x0, y0, x1, y1]` (pixels `x0 <= x < x1`,
/// `y0 <= y < y1`) of the `width` x `height` image: the SSIM map is computed on the rectangle
/// alone (zero padding at its edges), the value is its sum over the rectangle divided by the
/// whole image's `width * height * channels`, and the gradient (whole-image shape, zero
/// outside the rectangle) equals [`ssim`]'s bit for bit at every pixel whose two-window-radius
/// neighbourhood lies inside the rectangle or beyond an image edge. A loss that reads a small
/// region pays for that region only.
pub fn ssim_within(
    pred: &[f32],
    target: &[f32],
    width: usize,
    height: usize,
    channels: usize,
    config: &SsimConfig,
    rect: [usize; 4],
) -> Result<LossGrad, SplatError> {
    check_len("pred", width * height * channels, pred.len())?;
    check_len("target", pred.len(), target.len())?;
    if config.window.is_multiple_of(2) {
        return Err(SplatError::InvalidConfig {
            name: "window",
            problem: format!("must be odd, got {}", config.window),
        });
    }
    let [x0, y0, x1, y1] = rect;
    if !(x0 <= x1 && x1 <= width && y0 <= y1 && y1 <= height) {
        return Err(SplatError::InvalidConfig {
            name: "rect",
            problem: format!("{rect:?} is not inside the {width} x {height} image"),
        });
    }
    let r = config.window / 2;
    let mut kernel: Vec<f32> = (0..config.window)
        .map(|i| {
            let d = i as f32 - r as f32;
            (-d * d / (2.0 * config.sigma_px * config.sigma_px)).exp()
        })
        .collect();
    let total: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= total);
    let m = (width * height * channels).max(1) as f32;
    let (rw, rh) = (x1 - x0, y1 - y0);
    let hw = rw * rh;
    // Whole-image element index of rectangle pixel `p`, channel `ch`.
    let at =
        |p: usize, ch: usize| ((y0 + p / rw.max(1)) * width + x0 + p % rw.max(1)) * channels + ch;
    // Channels are independent: each is computed on its own thread; the value is then summed
    // pixel by pixel in channel order, as one loop would.
    let per_channel: Vec<(Vec<f32>, Vec<f32>)> = (0..channels)
        .into_par_iter()
        .map(|ch| {
            let (mut tmp, mut buf) = (Vec::new(), Vec::new());
            let mut blurred = |plane: &[f32]| {
                blur(plane, rw, rh, &kernel, &mut tmp, &mut buf);
                buf.clone()
            };
            let x: Vec<f32> = (0..hw).map(|p| pred[at(p, ch)]).collect();
            let y: Vec<f32> = (0..hw).map(|p| target[at(p, ch)]).collect();
            let xx: Vec<f32> = x.iter().map(|v| v * v).collect();
            let yy: Vec<f32> = y.iter().map(|v| v * v).collect();
            let xy: Vec<f32> = x.iter().zip(&y).map(|(a, b)| a * b).collect();
            let mu_x = blurred(&x);
            let mu_y = blurred(&y);
            let e_xx = blurred(&xx);
            let e_yy = blurred(&yy);
            let e_xy = blurred(&xy);
            let mut ssim_map = vec![0.0f32; hw];
            let mut d_mu = vec![0.0f32; hw];
            let mut d_exx = vec![0.0f32; hw];
            let mut d_exy = vec![0.0f32; hw];
            for p in 0..hw {
                let (mx, my) = (mu_x[p], mu_y[p]);
                let a1 = 2.0 * mx * my + config.c1;
                let a2 = 2.0 * (e_xy[p] - mx * my) + config.c2;
                let b1 = mx * mx + my * my + config.c1;
                let b2 = (e_xx[p] - mx * mx) + (e_yy[p] - my * my) + config.c2;
                let s = a1 * a2 / (b1 * b2);
                ssim_map[p] = s;
                let ds_a1 = a2 / (b1 * b2);
                let ds_a2 = a1 / (b1 * b2);
                let ds_b1 = -s / b1;
                let ds_b2 = -s / b2;
                d_mu[p] =
                    (ds_a1 * 2.0 * my - ds_a2 * 2.0 * my + ds_b1 * 2.0 * mx - ds_b2 * 2.0 * mx) / m;
                d_exx[p] = ds_b2 / m;
                d_exy[p] = 2.0 * ds_a2 / m;
            }
            let g_mu = blurred(&d_mu);
            let g_exx = blurred(&d_exx);
            let g_exy = blurred(&d_exy);
            let g: Vec<f32> = (0..hw)
                .map(|p| g_mu[p] + 2.0 * x[p] * g_exx[p] + y[p] * g_exy[p])
                .collect();
            (ssim_map, g)
        })
        .collect();
    let mut grad = vec![0.0f32; pred.len()];
    let mut value = 0.0f64;
    for (ch, (ssim_map, g)) in per_channel.iter().enumerate() {
        for p in 0..hw {
            value += f64::from(ssim_map[p]);
            grad[at(p, ch)] = g[p];
        }
    }
    Ok(LossGrad {
        value: (value / f64::from(m)) as f32,
        grad,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pseudo(n: usize, seed: u32) -> Vec<f32> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (s >> 8) as f32 / (1u32 << 24) as f32
            })
            .collect()
    }

    fn fd_check(f: &dyn Fn(&[f32]) -> LossGrad, x: &[f32], tol: f32) {
        let analytic = f(x).grad;
        let h = 1e-3;
        let scale = analytic.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        for k in (0..x.len()).step_by(7) {
            let mut xp = x.to_vec();
            xp[k] += h;
            let mut xm = x.to_vec();
            xm[k] -= h;
            let fd = (f64::from(f(&xp).value) - f64::from(f(&xm).value)) / (2.0 * f64::from(h));
            let err = (fd as f32 - analytic[k]).abs();
            assert!(
                err <= tol * scale.max(1e-12),
                "component {k}: analytic {} fd {fd} (scale {scale})",
                analytic[k]
            );
        }
    }

    #[test]
    fn ssim_of_identical_images_is_one_and_gradient_matches_fd() {
        let (w, h) = (20, 14);
        let x = pseudo(w * h * 3, 1);
        let y = pseudo(w * h * 3, 2);
        let same = ssim(&x, &x, w, h, 3, &SsimConfig::default()).expect("ssim");
        assert!(
            (same.value - 1.0).abs() < 1e-5,
            "SSIM(x, x) = {}",
            same.value
        );
        let f = |p: &[f32]| ssim(p, &y, w, h, 3, &SsimConfig::default()).expect("ssim");
        assert!(
            f(&x).value < 0.5,
            "unrelated noise images must have low SSIM"
        );
        fd_check(&f, &x, 2e-2);
    }

    #[test]
    fn normal_losses_match_fd() {
        let p = 40;
        let a: Vec<f32> = pseudo(3 * p, 3).iter().map(|v| v - 0.5).collect();
        let b: Vec<f32> = pseudo(3 * p, 4).iter().map(|v| v - 0.5).collect();
        let valid: Vec<bool> = (0..p).map(|i| i % 5 != 0).collect();
        for form in [NormalLossForm::Paper, NormalLossForm::OfficialHalf] {
            let f = |x: &[f32]| normal_loss(x, &b, &valid, form).expect("normal loss");
            fd_check(&f, &a, 1e-2);
        }
        let same = normal_loss(&b, &b, &valid, NormalLossForm::OfficialHalf).expect("loss");
        assert!(
            same.value.abs() < 1e-5,
            "identical normals give zero official loss"
        );
    }

    #[test]
    fn l1_and_depth_l1_values() {
        let l = l1(&[1.0, 2.0, 3.0], &[1.5, 2.0, 1.0]).expect("l1");
        assert!((l.value - 2.5 / 3.0).abs() < 1e-6, "l1 = {}", l.value);
        assert_eq!(l.grad, vec![-1.0 / 3.0, 0.0, 1.0 / 3.0]);
        let d = depth_l1(&[0.5, 0.7, 0.9], &[0.0, 0.6, 1.0], 0.05).expect("depth");
        assert!((d.value - 0.1).abs() < 1e-6, "depth l1 = {}", d.value);
        assert_eq!(d.grad[0], 0.0, "invalid pixel has no gradient");
        assert!(
            l1(&[1.0], &[1.0, 2.0]).is_err(),
            "length mismatch is an error"
        );
    }

    #[test]
    fn ssim_within_a_rectangle_is_the_whole_image_gradient_well_inside_it() {
        let (w, h, c) = (40usize, 30usize, 3usize);
        let a = pseudo(w * h * c, 11);
        let b = pseudo(w * h * c, 12);
        let config = SsimConfig::default();
        let whole = ssim(&a, &b, w, h, c, &config).expect("ssim");
        let rect = [3, 12, 36, 30];
        let part = ssim_within(&a, &b, w, h, c, &config, rect).expect("ssim within");
        let reach = 2 * (config.window / 2);
        let mut compared = 0;
        for y in 0..h {
            for x in 0..w {
                let inside = |v: usize, lo: usize, hi: usize, n: usize| {
                    (v >= lo + reach || lo == 0) && (v + reach < hi || hi == n)
                };
                for ch in 0..c {
                    let k = (y * w + x) * c + ch;
                    if !(x >= rect[0] && x < rect[2] && y >= rect[1] && y < rect[3]) {
                        assert_eq!(part.grad[k], 0.0, "outside the rectangle at ({x}, {y})");
                    } else if inside(x, rect[0], rect[2], w) && inside(y, rect[1], rect[3], h) {
                        assert_eq!(
                            part.grad[k].to_bits(),
                            whole.grad[k].to_bits(),
                            "({x}, {y})"
                        );
                        compared += 1;
                    }
                }
            }
        }
        assert!(compared > 100, "{compared} elements compared");
        let same = ssim_within(&a, &b, w, h, c, &config, [0, 0, w, h]).expect("whole rect");
        assert_eq!(same.value.to_bits(), whole.value.to_bits());
        assert!(ssim_within(&a, &b, w, h, c, &config, [0, 0, w + 1, h]).is_err());
    }
}
