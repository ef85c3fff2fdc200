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

/// Height of one line of panel-title text (px): the 8 x 8 font with 2 px of leading.
pub const TITLE_LINE_PX: u32 = 10;

/// A panel title wraps onto at most this many lines; the rest is cut with "..".
pub const MAX_TITLE_LINES: usize = 2;

/// Title text colour (near black).
const TITLE_INK: Rgb<u8> = Rgb([20, 20, 20]);

/// One panel of a strip: its image and the title drawn above it.
#[derive(Clone, Debug)]
pub(crate) struct Panel {
    /// The panel's pixels.
    pub(crate) image: RgbImage,
    /// What the panel shows (method, view, quantity); never empty.
    pub(crate) title: String,
}

impl Panel {
    /// A titled panel.
    pub(crate) fn new(image: RgbImage, title: impl Into<String>) -> Self {
        Self {
            image,
            title: title.into(),
        }
    }

    /// A vertical colour bar of [`colour_map`] (`hi` at the top), `height` px tall, with the
    /// labels of its ends beside it, titled `title` (the quantity and its unit).
    pub(crate) fn colour_bar(height: u32, lo: &str, hi: &str, title: &str) -> Self {
        const BAR_PX: u32 = 12;
        let label_px = 8 * lo.chars().count().max(hi.chars().count()) as u32;
        // Wide enough for its labels and its title on one line.
        let width = (BAR_PX + 4 + label_px + 2).max(8 * title.chars().count() as u32 + 2);
        let height = height.max(20);
        let mut image = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
        for y in 0..height {
            let t = 1.0 - y as f32 / (height - 1) as f32;
            let c = Rgb(colour_map(t).map(|v| (v * 255.0).round() as u8));
            for x in 0..BAR_PX {
                image.put_pixel(x, y, c);
            }
        }
        draw_text(&mut image, BAR_PX + 4, 0, hi, TITLE_INK);
        draw_text(&mut image, BAR_PX + 4, height - 8, lo, TITLE_INK);
        Self::new(image, title)
    }
}

/// A legend panel titled "legend": a colour swatch and its meaning per line.
pub(crate) fn legend(height: u32, entries: &[(Rgb<u8>, &str)]) -> Panel {
    let text_px = 8 * entries
        .iter()
        .map(|(_, t)| t.chars().count())
        .max()
        .unwrap_or(0) as u32;
    let width = 2 + 10 + 4 + text_px + 2;
    let height = height.max(12 * entries.len() as u32 + 2);
    let mut image = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    for (k, (colour, text)) in entries.iter().enumerate() {
        let y = 2 + 12 * k as u32;
        for dy in 0..8 {
            for dx in 0..10 {
                image.put_pixel(2 + dx, y + dy, *colour);
            }
        }
        draw_text(&mut image, 16, y, text, TITLE_INK);
    }
    Panel::new(image, "legend")
}

/// A strip of titled panels, with where each panel sits (for checks of the layout).
#[derive(Clone, Debug)]
pub(crate) struct Strip {
    /// The drawn strip: a title band on top, the panels below it.
    pub(crate) image: RgbImage,
    /// Each panel's title, in order.
    pub(crate) titles: Vec<String>,
    /// Each panel's left edge (px).
    #[cfg_attr(not(test), expect(dead_code, reason = "read by the layout tests"))]
    pub(crate) panel_x: Vec<u32>,
    /// Height of the title band (px); the panels start there.
    #[cfg_attr(not(test), expect(dead_code, reason = "read by the layout tests"))]
    pub(crate) band_px: u32,
}

/// Draws `text` with the 8 x 8 font, top-left at (`x`, `y`), clipped to the image; a
/// character outside printable ASCII is drawn as `?`. Returns the width drawn (px).
pub(crate) fn draw_text(image: &mut RgbImage, x: u32, y: u32, text: &str, ink: Rgb<u8>) -> u32 {
    let mut cx = x;
    for ch in text.chars() {
        let code = if ch.is_ascii_graphic() || ch == ' ' {
            ch as usize
        } else {
            '?' as usize
        };
        let glyph = font8x8::legacy::BASIC_LEGACY[code];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8u32 {
                // Bit 0 is the leftmost pixel.
                if bits >> col & 1 == 1 {
                    let (px, py) = (cx + col, y + row as u32);
                    if px < image.width() && py < image.height() {
                        image.put_pixel(px, py, ink);
                    }
                }
            }
        }
        cx += 8;
    }
    cx - x
}

/// `title` broken into lines of at most `width_px / 8` characters (at spaces where it can),
/// at most [`MAX_TITLE_LINES`], the last cut with ".." when the text does not fit.
pub(crate) fn wrap_title(title: &str, width_px: u32) -> Vec<String> {
    let per_line = (width_px / 8).max(3) as usize;
    let mut lines: Vec<String> = Vec::new();
    let mut rest: Vec<char> = title.trim().chars().collect();
    while !rest.is_empty() && lines.len() < MAX_TITLE_LINES {
        if rest.len() <= per_line {
            lines.push(rest.iter().collect());
            rest.clear();
            break;
        }
        let cut = rest[..=per_line]
            .iter()
            .rposition(|c| *c == ' ')
            .filter(|i| *i > 0)
            .unwrap_or(per_line);
        lines.push(rest[..cut].iter().collect::<String>().trim_end().to_owned());
        rest = rest[cut..]
            .iter()
            .copied()
            .skip_while(|c| *c == ' ')
            .collect();
    }
    if !rest.is_empty()
        && let Some(last) = lines.last_mut()
    {
        let keep: String = last.chars().take(per_line.saturating_sub(2)).collect();
        *last = format!("{keep}..");
    }
    lines
}

/// Panels side by side with [`PANEL_GAP_PX`] white gaps, each under its title (all panels as
/// tall as the tallest; the title band as tall as the longest wrapped title). Fails on an
/// empty title: every panel of every figure says what it shows.
pub(crate) fn strip(panels: &[Panel]) -> anyhow::Result<Strip> {
    if let Some(i) = panels.iter().position(|p| p.title.trim().is_empty()) {
        anyhow::bail!("panel {i} of a figure strip has no title");
    }
    let wrapped: Vec<Vec<String>> = panels
        .iter()
        .map(|p| wrap_title(&p.title, p.image.width()))
        .collect();
    let lines = wrapped.iter().map(Vec::len).max().unwrap_or(1) as u32;
    let band_px = 2 + TITLE_LINE_PX * lines;
    let height = panels.iter().map(|p| p.image.height()).max().unwrap_or(1) + band_px;
    let width = panels.iter().map(|p| p.image.width()).sum::<u32>()
        + PANEL_GAP_PX * (panels.len().saturating_sub(1) as u32);
    let mut s = RgbImage::from_pixel(width.max(1), height, Rgb([255, 255, 255]));
    let mut x = 0u32;
    let mut panel_x = Vec::with_capacity(panels.len());
    for (p, lines) in panels.iter().zip(&wrapped) {
        for (k, line) in lines.iter().enumerate() {
            draw_text(&mut s, x + 1, 2 + TITLE_LINE_PX * k as u32, line, TITLE_INK);
        }
        imageops::replace(&mut s, &p.image, i64::from(x), i64::from(band_px));
        panel_x.push(x);
        x += p.image.width() + PANEL_GAP_PX;
    }
    Ok(Strip {
        image: s,
        titles: panels.iter().map(|p| p.title.clone()).collect(),
        panel_x,
        band_px,
    })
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

/// Declares and writes one figure: always a strip of titled panels.
pub(crate) fn write_figure(
    input: &SceneInput<'_, '_>,
    file_name: &str,
    caption: &str,
    kind: FigureKind,
    strip: &Strip,
) -> anyhow::Result<Figure> {
    let (path, mut figure): (PathBuf, Figure) = input.figure(file_name, caption, kind);
    save_png_small(&strip.image, &path)?;
    figure.panels.clone_from(&strip.titles);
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
    fn strips_place_titled_panels_with_gaps() {
        let a = RgbImage::from_pixel(30, 2, Rgb([10, 0, 0]));
        let b = RgbImage::from_pixel(20, 2, Rgb([0, 20, 0]));
        let s = strip(&[Panel::new(a, "A"), Panel::new(b, "B")]).unwrap();
        let band = s.band_px;
        assert_eq!(band, 2 + TITLE_LINE_PX);
        assert_eq!(
            (s.image.width(), s.image.height()),
            (30 + PANEL_GAP_PX + 20, 2 + band)
        );
        assert_eq!(s.panel_x, [0, 30 + PANEL_GAP_PX]);
        assert_eq!(*s.image.get_pixel(29, band + 1), Rgb([10, 0, 0]));
        assert_eq!(*s.image.get_pixel(30, band), Rgb([255, 255, 255]));
        assert_eq!(*s.image.get_pixel(30 + PANEL_GAP_PX, band), Rgb([0, 20, 0]));
        // Each title is drawn in its own panel's band.
        for x0 in s.panel_x {
            let inked = (x0..x0 + 9)
                .flat_map(|x| (0..band).map(move |y| (x, y)))
                .filter(|&(x, y)| *s.image.get_pixel(x, y) == TITLE_INK)
                .count();
            assert!(inked > 5, "no title ink over the panel at x = {x0}");
        }
        assert!(
            strip(&[Panel::new(RgbImage::new(4, 4), " ")]).is_err(),
            "an untitled panel is refused"
        );
    }

    #[test]
    fn titles_wrap_at_spaces_and_are_cut_past_two_lines() {
        assert_eq!(wrap_title("RGB", 160), ["RGB"]);
        // 40 px: 5 characters per line.
        assert_eq!(wrap_title("ours (IoU 0.5)", 40), ["ours", "(Io.."]);
        assert_eq!(wrap_title("abcdefghij", 40), ["abcde", "fghij"]);
        assert_eq!(wrap_title("abcdefghijk", 40), ["abcde", "fgh.."]);
    }

    #[test]
    fn colour_bars_run_from_the_low_colour_at_the_bottom_to_the_high_at_the_top() {
        let bar = Panel::colour_bar(100, "0", "1", "relevance");
        let top = *bar.image.get_pixel(0, 0);
        let bottom = *bar.image.get_pixel(0, 99);
        let expect = |t: f32| Rgb(colour_map(t).map(|v| (v * 255.0).round() as u8));
        assert_eq!(top, expect(1.0));
        assert_eq!(bottom, expect(0.0));
        assert_eq!(bar.title, "relevance");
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
