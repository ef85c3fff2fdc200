//! Drawing helpers the figures share: panel sizes, box averaging, the colour map, mask
//! outlines, strips of panels, crops, and the PNG writer.

use std::path::PathBuf;

use anyhow::Context as _;
use image::{Rgb, RgbImage, imageops};
use scenes::frame::Frame;

use crate::stages::{Figure, FigureKind, SceneInput};

/// Panels are at most this wide (px); the view is box-averaged by an integer factor.
pub const MAX_PANEL_WIDTH_PX: u32 = 320;

/// White gap between the panels of a strip (px).
pub const PANEL_GAP_PX: u32 = 4;

/// Fig. 3 draws at most this many queries per scene.
pub const MAX_QUERIES: usize = 3;

/// Fig. 5 draws this many of the best-scoring proposals.
pub const DRAWN_PROPOSALS: usize = 20;

/// Fig. 4 counts a pixel as rendered when its accumulated alpha is at least this.
pub const MIN_ALPHA: f32 = 0.5;

/// Outline colour of masks (red).
pub(crate) const OUTLINE: Rgb<u8> = Rgb([255, 40, 40]);

/// Colour of pixels without a value (no surface, not rendered).
pub(crate) const NO_VALUE: Rgb<u8> = Rgb([0, 0, 0]);

/// A file-name-safe form of a text (lower-case letters and digits, `-` elsewhere).
pub(crate) fn slug(text: &str) -> String {
    let s: String = text
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect();
    s.trim_matches('-').to_owned()
}

/// Display size of a view: box-averaged by `factor`, at most [`MAX_PANEL_WIDTH_PX`] wide.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Display {
    /// Source width (px).
    pub(crate) src_width: u32,
    /// Source height (px).
    pub(crate) src_height: u32,
    /// Box size (px).
    pub(crate) factor: u32,
    /// Panel width (px).
    pub(crate) width: u32,
    /// Panel height (px).
    pub(crate) height: u32,
}

impl Display {
    pub(crate) fn of(width: u32, height: u32) -> Self {
        let factor = width.div_ceil(MAX_PANEL_WIDTH_PX).max(1);
        Self {
            src_width: width,
            src_height: height,
            factor,
            width: (width / factor).max(1),
            height: (height / factor).max(1),
        }
    }

    pub(crate) fn of_frame(frame: &Frame) -> Self {
        Self::of(frame.width(), frame.height())
    }

    /// Per panel pixel, the mean of the values of its `factor x factor` block; `None` when
    /// fewer than half of the block's pixels have a value.
    pub(crate) fn block_mean<const K: usize>(
        &self,
        at: impl Fn(usize) -> Option<[f32; K]>,
    ) -> Vec<Option<[f32; K]>> {
        let f = self.factor as usize;
        let sw = self.src_width as usize;
        let sh = self.src_height as usize;
        let mut v = Vec::with_capacity(self.width as usize * self.height as usize);
        for y in 0..self.height as usize {
            for x in 0..self.width as usize {
                let (mut sum, mut n, mut total) = ([0.0f32; K], 0usize, 0usize);
                for sy in y * f..((y + 1) * f).min(sh) {
                    for sx in x * f..((x + 1) * f).min(sw) {
                        total += 1;
                        if let Some(a) = at(sy * sw + sx) {
                            n += 1;
                            for (s, a) in sum.iter_mut().zip(a) {
                                *s += a;
                            }
                        }
                    }
                }
                v.push((n > 0 && 2 * n >= total).then(|| sum.map(|s| s / n as f32)));
            }
        }
        v
    }

    /// The panel of per-pixel colours (`None` drawn as [`NO_VALUE`]).
    pub(crate) fn image(&self, colours: &[Option<[f32; 3]>]) -> RgbImage {
        RgbImage::from_fn(self.width, self.height, |x, y| {
            match colours[(y * self.width + x) as usize] {
                Some(c) => Rgb(c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)),
                None => NO_VALUE,
            }
        })
    }

    /// A full-resolution mask at panel resolution (a panel pixel is in when at least half
    /// of its block is).
    pub(crate) fn mask(&self, mask: &[bool]) -> Vec<bool> {
        self.block_mean(|p| Some([f32::from(u8::from(mask[p]))]))
            .into_iter()
            .map(|m| m.is_some_and(|[v]| v >= 0.5))
            .collect()
    }

    /// The frame's RGB at panel resolution.
    pub(crate) fn rgb(&self, frame: &Frame) -> Vec<Option<[f32; 3]>> {
        self.block_mean(|p| Some(frame.rgb[p].map(|c| f32::from(c) / 255.0)))
    }
}

/// Viridis-like colour map (piecewise linear through five of viridis' colours), `t` in [0, 1].
pub(crate) fn colour_map(t: f32) -> [f32; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [0.267, 0.005, 0.329],
        [0.231, 0.322, 0.545],
        [0.129, 0.569, 0.549],
        [0.369, 0.788, 0.384],
        [0.992, 0.906, 0.145],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (STOPS.len() - 1) as f32;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let w = x - i as f32;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    [0, 1, 2].map(|k| a[k] + w * (b[k] - a[k]))
}

/// Values mapped through [`colour_map`] over `[lo, hi]`.
pub(crate) fn coloured(values: &[Option<[f32; 1]>], lo: f32, hi: f32) -> Vec<Option<[f32; 3]>> {
    let span = (hi - lo).max(1e-12);
    values
        .iter()
        .map(|v| v.map(|[x]| colour_map((x - lo) / span)))
        .collect()
}

/// Paints the boundary of `mask` (in-mask pixels with a 4-neighbour outside it or on the
/// image border).
pub(crate) fn outline(image: &mut RgbImage, mask: &[bool], colour: Rgb<u8>) {
    let (w, h) = (image.width() as i64, image.height() as i64);
    let inside = |x: i64, y: i64| x >= 0 && y >= 0 && x < w && y < h && mask[(y * w + x) as usize];
    for y in 0..h {
        for x in 0..w {
            if inside(x, y)
                && !(inside(x - 1, y) && inside(x + 1, y) && inside(x, y - 1) && inside(x, y + 1))
            {
                image.put_pixel(x as u32, y as u32, colour);
            }
        }
    }
}

/// Panels side by side with [`PANEL_GAP_PX`] white gaps (all panels as tall as the tallest).
pub(crate) fn strip(panels: &[RgbImage]) -> RgbImage {
    let height = panels.iter().map(RgbImage::height).max().unwrap_or(1);
    let width = panels.iter().map(RgbImage::width).sum::<u32>()
        + PANEL_GAP_PX * (panels.len().saturating_sub(1) as u32);
    let mut s = RgbImage::from_pixel(width.max(1), height, Rgb([255, 255, 255]));
    let mut x = 0i64;
    for p in panels {
        imageops::replace(&mut s, p, x, 0);
        x += i64::from(p.width() + PANEL_GAP_PX);
    }
    s
}

/// Writes a PNG with the best deflate compression and adaptive filtering (measured on
/// paper-00: the Fig. 5 strip 127 KB instead of 215 KB at the default setting; the noisy
/// Fig. 3 and Fig. 4 strips stay at 280-370 KB either way), through a temporary file and a
/// rename.
pub fn save_png_small(image: &RgbImage, path: &std::path::Path) -> anyhow::Result<()> {
    use image::ImageEncoder as _;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    let mut bytes = Vec::new();
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Best, FilterType::Adaptive)
        .write_image(
            image.as_raw(),
            image.width(),
            image.height(),
            image::ExtendedColorType::Rgb8,
        )
        .with_context(|| format!("{}", path.display()))?;
    crate::capture::write_atomic(path, &bytes)
}

/// Declares and writes one figure.
pub(crate) fn write_figure(
    input: &SceneInput<'_, '_>,
    file_name: &str,
    caption: &str,
    kind: FigureKind,
    image: &RgbImage,
) -> anyhow::Result<Figure> {
    let (path, figure): (PathBuf, Figure) = input.figure(file_name, caption, kind);
    save_png_small(image, &path)?;
    Ok(figure)
}

/// A crop `[x0, y0, width, height]` (px) of the frame around the object's pixels with the
/// panel's aspect ratio: three times the object's extent, at least a quarter of the view.
pub(crate) fn crop_around(frame: &Frame, instance: u16, d: &Display) -> [u32; 4] {
    let (w, h) = (frame.width(), frame.height());
    let (mut u0, mut v0, mut u1, mut v1) = (w, h, 0, 0);
    for (p, id) in frame.instance.iter().enumerate() {
        if *id == instance {
            let (u, v) = ((p as u32) % w, (p as u32) / w);
            (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
        }
    }
    if u0 > u1 {
        return [0, 0, w, h];
    }
    let aspect = d.height as f32 / d.width as f32;
    let extent = ((u1 - u0 + 1) as f32).max((v1 - v0 + 1) as f32 / aspect);
    let cw = (3.0 * extent)
        .max(w as f32 / 4.0)
        .min(w as f32)
        .min(h as f32 / aspect);
    let (cw, ch) = (
        cw.round().max(1.0) as u32,
        (cw * aspect).round().max(1.0) as u32,
    );
    let centre = |a: u32, b: u32, size: u32, limit: u32| {
        let c = (a + b) / 2;
        c.saturating_sub(size / 2).min(limit.saturating_sub(size))
    };
    [
        centre(u0, u1, cw, w),
        centre(v0, v1, ch, h),
        cw.min(w),
        ch.min(h),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::figures::test_frames::flat_frame;

    #[test]
    fn display_fits_panels_in_320_px() {
        let d = Display::of(640, 480);
        assert_eq!((d.factor, d.width, d.height), (2, 320, 240));
        let d = Display::of(160, 120);
        assert_eq!((d.factor, d.width, d.height), (1, 160, 120));
        let d = Display::of(1280, 720);
        assert_eq!((d.factor, d.width, d.height), (4, 320, 180));
        let d = Display::of(700, 500);
        assert_eq!((d.factor, d.width, d.height), (3, 233, 166));
    }

    #[test]
    fn block_mean_averages_valid_pixels_and_drops_mostly_empty_blocks() {
        let d = Display::of(642, 2); // factor 3: blocks of 3 x 2
        let v = d.block_mean(|p| {
            let u = p % 642;
            (u != 0 || p >= 642).then_some([u as f32])
        });
        assert_eq!(v.len(), 214);
        // Block 0 holds u = 0 (row 1 only), 1, 2 in both rows: (0 + 1 + 2 + 1 + 2) / 5.
        assert!((v[0].unwrap()[0] - 1.2).abs() < 1e-6, "{:?}", v[0]);
        assert_eq!(v[1], Some([4.0]));
        let empty = d.block_mean(|p| (p % 642 == 3).then_some([1.0]));
        assert_eq!(empty[1], None, "1 of 6 pixels is not enough");
    }

    #[test]
    fn colour_map_runs_dark_blue_to_yellow_and_clamps() {
        assert_eq!(colour_map(0.0), [0.267, 0.005, 0.329]);
        assert_eq!(colour_map(1.0), [0.992, 0.906, 0.145]);
        assert_eq!(colour_map(2.0), colour_map(1.0));
        assert_eq!(colour_map(f32::NAN), colour_map(0.0));
        let mid = colour_map(0.5);
        assert!((mid[1] - 0.569).abs() < 1e-6);
        // Brightness rises monotonically.
        let lum = |c: [f32; 3]| 0.3 * c[0] + 0.6 * c[1] + 0.1 * c[2];
        let mut last = -1.0;
        for k in 0..=20 {
            let l = lum(colour_map(k as f32 / 20.0));
            assert!(l > last, "luminance not increasing at {k}");
            last = l;
        }
    }

    #[test]
    fn outline_marks_only_the_boundary() {
        let mut img = RgbImage::new(5, 5);
        let mask: Vec<bool> = (0..25)
            .map(|p| (1..4).contains(&(p % 5)) && (1..4).contains(&(p / 5)))
            .collect();
        outline(&mut img, &mask, OUTLINE);
        let marked: Vec<usize> = (0..25)
            .filter(|p| *img.get_pixel((p % 5) as u32, (p / 5) as u32) == OUTLINE)
            .collect();
        assert_eq!(
            marked,
            [6, 7, 8, 11, 13, 16, 17, 18],
            "a 3 x 3 square's ring"
        );
    }

    #[test]
    fn strips_place_panels_with_gaps() {
        let a = RgbImage::from_pixel(3, 2, Rgb([10, 0, 0]));
        let b = RgbImage::from_pixel(2, 2, Rgb([0, 20, 0]));
        let s = strip(&[a, b]);
        assert_eq!((s.width(), s.height()), (3 + PANEL_GAP_PX + 2, 2));
        assert_eq!(*s.get_pixel(2, 1), Rgb([10, 0, 0]));
        assert_eq!(*s.get_pixel(3, 0), Rgb([255, 255, 255]));
        assert_eq!(*s.get_pixel(3 + PANEL_GAP_PX, 0), Rgb([0, 20, 0]));
    }

    #[test]
    fn crops_keep_the_panel_aspect_and_stay_inside_the_view() {
        let mut frame = flat_frame();
        frame.instance[7] = 3; // (u, v) = (3, 1)
        let d = Display::of(4, 3);
        let [x0, y0, w, h] = crop_around(&frame, 3, &d);
        assert!(x0 + w <= 4 && y0 + h <= 3, "{:?}", [x0, y0, w, h]);
        assert_eq!(w * 3, h * 4, "4:3 like the panel");
        assert_eq!(
            crop_around(&frame, 9, &d),
            [0, 0, 4, 3],
            "absent object: whole view"
        );
    }

    #[test]
    fn slugs_are_file_name_safe() {
        assert_eq!(slug("Wine glass"), "wine-glass");
        assert_eq!(slug("  tape (roll) "), "tape--roll");
    }
}
