//! SVG plots for `report.html` (plotters, SVG backend, no font files needed): bar charts
//! with CI whiskers and stacked failure-reason bars.

use std::collections::{BTreeMap, BTreeSet};

use plotters::prelude::*;

use crate::MetricsError;
use crate::stats::Interval;

/// One bar: a label, a value and an optional CI drawn as a whisker.
#[derive(Clone, Debug, PartialEq)]
pub struct Bar {
    /// Label under the bar (method id).
    pub label: String,
    /// Bar height (in the chart's unit).
    pub value: f64,
    /// Whisker from `lo` to `hi`, if any.
    pub ci: Option<Interval>,
    /// The paper's value of the same quantity, drawn as a red diamond (legend "paper"), if
    /// the paper reports one.
    pub paper: Option<f64>,
}

/// One line of a line chart.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// Points (x, y) in order of x.
    pub points: Vec<(f64, f64)>,
}

/// Size of every plot (px).
pub const PLOT_SIZE_PX: (u32, u32) = (900, 380);

fn plot_err(title: &str, e: impl std::fmt::Display) -> MetricsError {
    MetricsError::Plot {
        title: title.to_owned(),
        problem: e.to_string(),
    }
}

/// A bar chart with CI whiskers, y from 0 to `y_max`, as an SVG document.
pub fn bar_chart_svg(
    title: &str,
    y_label: &str,
    bars: &[Bar],
    y_max: f64,
) -> Result<String, MetricsError> {
    if bars.is_empty() {
        return Err(MetricsError::Empty("bar chart bars"));
    }
    if !(y_max.is_finite() && y_max > 0.0) {
        return Err(MetricsError::InvalidParameter {
            name: "bar chart y_max",
            problem: format!("{y_max} is not a positive number"),
        });
    }
    if bars.iter().any(|b| !b.value.is_finite()) {
        return Err(MetricsError::NotFinite("bar chart value"));
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, PLOT_SIZE_PX).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(title, e))?;
        let n = bars.len() as u32;
        let labels: Vec<String> = bars.iter().map(|b| b.label.clone()).collect();
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((0..n - 1).into_segmented(), 0.0..y_max)
            .map_err(|e| plot_err(title, e))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .y_desc(y_label)
            .x_labels(bars.len())
            .x_label_style(("sans-serif", 11))
            .x_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) => labels.get(*i as usize).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .draw()
            .map_err(|e| plot_err(title, e))?;
        chart
            .draw_series(
                Histogram::vertical(&chart)
                    .style(BLUE.mix(0.6).filled())
                    .margin(16)
                    .data(
                        bars.iter()
                            .enumerate()
                            .map(|(i, b)| (i as u32, b.value.min(y_max))),
                    ),
            )
            .map_err(|e| plot_err(title, e))?;
        let whisker = BLACK.stroke_width(2);
        for (i, b) in bars.iter().enumerate() {
            let Some(ci) = b.ci else { continue };
            let x = || SegmentValue::CenterOf(i as u32);
            let (lo, hi) = (ci.lo.clamp(0.0, y_max), ci.hi.clamp(0.0, y_max));
            chart
                .draw_series([PathElement::new(vec![(x(), lo), (x(), hi)], whisker)])
                .map_err(|e| plot_err(title, e))?;
            for y in [lo, hi] {
                chart
                    .draw_series([EmptyElement::at((x(), y))
                        + PathElement::new(vec![(-8, 0), (8, 0)], whisker)])
                    .map_err(|e| plot_err(title, e))?;
            }
        }
        let paper: Vec<(usize, f64)> = bars
            .iter()
            .enumerate()
            .filter_map(|(i, b)| b.paper.filter(|v| v.is_finite()).map(|v| (i, v)))
            .collect();
        if !paper.is_empty() {
            chart
                .draw_series(paper.iter().map(|&(i, v)| {
                    EmptyElement::at((SegmentValue::CenterOf(i as u32), v.clamp(0.0, y_max)))
                        + Polygon::new(vec![(0, -7), (7, 0), (0, 7), (-7, 0)], RED.filled())
                }))
                .map_err(|e| plot_err(title, e))?
                .label("paper (RA-L 2024)")
                .legend(|(x, y)| {
                    Polygon::new(
                        vec![(x + 5, y - 5), (x + 10, y), (x + 5, y + 5), (x, y)],
                        RED.filled(),
                    )
                });
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.9))
                .border_style(BLACK)
                .draw()
                .map_err(|e| plot_err(title, e))?;
        }
        root.present().map_err(|e| plot_err(title, e))?;
    }
    Ok(svg)
}

/// The legend beside a chart: a line in series `k`'s colour (`Palette99::pick(k)`) and its
/// label, one row each.
fn legend<'a, DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    labels: impl Iterator<Item = &'a str>,
    title: &str,
) -> Result<(), MetricsError> {
    for (k, label) in labels.enumerate() {
        let y = 40 + 18 * k as i32;
        area.draw(&PathElement::new(
            vec![(5, y), (25, y)],
            Palette99::pick(k).mix(0.9).stroke_width(3),
        ))
        .map_err(|e| plot_err(title, e))?;
        area.draw(&Text::new(
            label.to_owned(),
            (30, y - 6),
            ("sans-serif", 12),
        ))
        .map_err(|e| plot_err(title, e))?;
    }
    Ok(())
}

/// A line chart of `series` (each its own colour, legend at the right, outside the plot
/// area); `log_y` draws y on a log scale (every y must then be positive).
pub fn line_chart_svg(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    log_y: bool,
) -> Result<String, MetricsError> {
    let points = || series.iter().flat_map(|s| s.points.iter().copied());
    if points().next().is_none() {
        return Err(MetricsError::Empty("line chart points"));
    }
    if points().any(|(x, y)| !(x.is_finite() && y.is_finite()) || (log_y && y <= 0.0)) {
        return Err(MetricsError::NotFinite("line chart point"));
    }
    let x_max = points()
        .map(|p| p.0)
        .fold(f64::NEG_INFINITY, f64::max)
        .max(1.0);
    let (y_lo, y_hi) = points().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
        (lo.min(p.1), hi.max(p.1))
    });
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, PLOT_SIZE_PX).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(title, e))?;
        let (plot, legend_area) = root.split_horizontally(PLOT_SIZE_PX.0 - 240);
        let mut builder = ChartBuilder::on(&plot);
        builder
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(70);
        let colour = |k: usize| Palette99::pick(k).mix(0.9);
        // On a log axis the lines are drawn through log10(y) on a linear axis whose labels
        // are the values themselves.
        let to_axis = |y: f64| if log_y { y.log10() } else { y };
        let (lo, hi) = (to_axis(y_lo), to_axis(y_hi));
        let pad = ((hi - lo) * 0.05).max(1e-9);
        let mut chart = builder
            .build_cartesian_2d(0.0..x_max, (lo - pad)..(hi + pad))
            .map_err(|e| plot_err(title, e))?;
        let label = |v: &f64| {
            let y = if log_y { 10f64.powf(*v) } else { *v };
            format!("{y:.3}")
        };
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .y_label_formatter(&label)
            .draw()
            .map_err(|e| plot_err(title, e))?;
        for (k, s) in series.iter().enumerate() {
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().map(|&(x, y)| (x, to_axis(y))),
                    colour(k).stroke_width(2),
                ))
                .map_err(|e| plot_err(title, e))?;
        }
        // The legend beside the plot, never over a line.
        legend(&legend_area, series.iter().map(|s| s.label.as_str()), title)?;
        root.present().map_err(|e| plot_err(title, e))?;
    }
    Ok(svg)
}

/// One point of a [`BandSeries`]: a value and its CI, if any.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandPoint {
    /// Position on the x axis (the swept parameter).
    pub x: f64,
    /// The value.
    pub y: f64,
    /// Its confidence interval, drawn as a shaded band, if any.
    pub ci: Option<Interval>,
}

/// One line with a CI band.
#[derive(Clone, Debug, PartialEq)]
pub struct BandSeries {
    /// Legend label.
    pub label: String,
    /// Points in order of x.
    pub points: Vec<BandPoint>,
}

/// Where a line changes sign, as x: between two points of opposite sign by linear
/// interpolation, or, where points at exactly 0 lie between them, at the middle of those
/// points. A line that only touches 0 and turns back does not cross it.
pub fn zero_crossings(points: &[BandPoint]) -> Vec<f64> {
    let mut out = Vec::new();
    let mut last: Option<usize> = None;
    for (i, p) in points.iter().enumerate() {
        if p.y == 0.0 {
            continue;
        }
        if let Some(j) = last {
            let a = points[j];
            if a.y.signum() != p.y.signum() {
                out.push(if i == j + 1 {
                    a.x + (p.x - a.x) * a.y / (a.y - p.y)
                } else {
                    let zeros = &points[j + 1..i];
                    zeros.iter().map(|z| z.x).sum::<f64>() / zeros.len() as f64
                });
            }
        }
        last = Some(i);
    }
    out
}

/// A line chart of `series` against a swept parameter, each line with its CI as a shaded
/// band and a marker per point (legend at the right). With `zero_line` the y axis includes 0,
/// a black line marks y = 0 and a black cross each place a line crosses it (a paired
/// difference changing sign).
pub fn band_chart_svg(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[BandSeries],
    zero_line: bool,
) -> Result<String, MetricsError> {
    let points = || series.iter().flat_map(|s| s.points.iter().copied());
    if points().next().is_none() {
        return Err(MetricsError::Empty("band chart points"));
    }
    if points().any(|p| {
        !(p.x.is_finite() && p.y.is_finite())
            || p.ci
                .is_some_and(|c| !(c.lo.is_finite() && c.hi.is_finite()))
    }) {
        return Err(MetricsError::NotFinite("band chart point"));
    }
    let (x_lo, x_hi) = points().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
        (lo.min(p.x), hi.max(p.x))
    });
    let (mut y_lo, mut y_hi) = points().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
        let (l, h) = p.ci.map_or((p.y, p.y), |c| (c.lo.min(p.y), c.hi.max(p.y)));
        (lo.min(l), hi.max(h))
    });
    if zero_line {
        y_lo = y_lo.min(0.0);
        y_hi = y_hi.max(0.0);
    }
    let x_pad = ((x_hi - x_lo) * 0.05).max(0.05);
    let y_pad = ((y_hi - y_lo) * 0.08).max(1e-3);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, PLOT_SIZE_PX).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(title, e))?;
        let (plot, legend_area) = root.split_horizontally(PLOT_SIZE_PX.0 - 240);
        let mut chart = ChartBuilder::on(&plot)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(
                (x_lo - x_pad)..(x_hi + x_pad),
                (y_lo - y_pad)..(y_hi + y_pad),
            )
            .map_err(|e| plot_err(title, e))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            // No "-0.000" on the axis.
            .y_label_formatter(&|v: &f64| format!("{:.3}", if v.abs() < 5e-4 { 0.0 } else { *v }))
            .draw()
            .map_err(|e| plot_err(title, e))?;
        let colour = |k: usize| Palette99::pick(k).mix(0.9);
        for (k, s) in series.iter().enumerate() {
            let banded: Vec<(f64, Interval)> = s
                .points
                .iter()
                .filter_map(|p| p.ci.map(|c| (p.x, c)))
                .collect();
            if banded.len() >= 2 {
                let outline: Vec<(f64, f64)> = banded
                    .iter()
                    .map(|(x, c)| (*x, c.hi))
                    .chain(banded.iter().rev().map(|(x, c)| (*x, c.lo)))
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        outline,
                        Palette99::pick(k).mix(0.15).filled(),
                    )))
                    .map_err(|e| plot_err(title, e))?;
            } else {
                for (x, c) in &banded {
                    chart
                        .draw_series(std::iter::once(PathElement::new(
                            vec![(*x, c.lo), (*x, c.hi)],
                            colour(k).stroke_width(1),
                        )))
                        .map_err(|e| plot_err(title, e))?;
                }
            }
        }
        if zero_line {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(x_lo - x_pad, 0.0), (x_hi + x_pad, 0.0)],
                    BLACK.stroke_width(1),
                )))
                .map_err(|e| plot_err(title, e))?;
        }
        for (k, s) in series.iter().enumerate() {
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().map(|p| (p.x, p.y)),
                    colour(k).stroke_width(2),
                ))
                .map_err(|e| plot_err(title, e))?;
            chart
                .draw_series(
                    s.points
                        .iter()
                        .map(|p| Circle::new((p.x, p.y), 3, colour(k).filled())),
                )
                .map_err(|e| plot_err(title, e))?;
            if zero_line {
                chart
                    .draw_series(
                        zero_crossings(&s.points)
                            .into_iter()
                            .map(|x| Cross::new((x, 0.0), 6, BLACK.stroke_width(2))),
                    )
                    .map_err(|e| plot_err(title, e))?;
            }
        }
        legend(&legend_area, series.iter().map(|s| s.label.as_str()), title)?;
        if zero_line {
            let y = 40 + 18 * series.len() as i32;
            legend_area
                .draw(&Cross::new((15, y), 6, BLACK.stroke_width(2)))
                .map_err(|e| plot_err(title, e))?;
            legend_area
                .draw(&Text::new("crosses 0", (30, y - 6), ("sans-serif", 12)))
                .map_err(|e| plot_err(title, e))?;
        }
        root.present().map_err(|e| plot_err(title, e))?;
    }
    Ok(svg)
}

/// Stacked bars of failure counts: one bar per method, one colour per reason (legend).
pub fn stacked_failures_svg(
    title: &str,
    methods: &[(String, BTreeMap<String, u32>)],
) -> Result<String, MetricsError> {
    if methods.is_empty() {
        return Err(MetricsError::Empty("failure chart methods"));
    }
    let reasons: BTreeSet<&str> = methods
        .iter()
        .flat_map(|(_, f)| f.keys().map(String::as_str))
        .collect();
    let totals: Vec<u32> = methods.iter().map(|(_, f)| f.values().sum()).collect();
    let y_max = f64::from(totals.iter().copied().max().unwrap_or(0).max(1)) * 1.15;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, PLOT_SIZE_PX).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(title, e))?;
        // The legend gets its own column at the right, so it covers no bar.
        let (plot, legend_area) = root.split_horizontally(PLOT_SIZE_PX.0 - 200);
        let n = methods.len() as u32;
        let labels: Vec<String> = methods.iter().map(|m| m.0.clone()).collect();
        let mut chart = ChartBuilder::on(&plot)
            .caption(title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((0..n - 1).into_segmented(), 0.0..y_max)
            .map_err(|e| plot_err(title, e))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .y_desc("failed trials")
            .x_labels(methods.len())
            .x_label_style(("sans-serif", 11))
            .x_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) => labels.get(*i as usize).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .draw()
            .map_err(|e| plot_err(title, e))?;
        let mut base = vec![0.0f64; methods.len()];
        for (k, reason) in reasons.iter().enumerate() {
            let colour = Palette99::pick(k).mix(0.8);
            let heights: Vec<f64> = methods
                .iter()
                .map(|(_, f)| f64::from(f.get(*reason).copied().unwrap_or(0)))
                .collect();
            let below = base.clone();
            chart
                .draw_series(
                    Histogram::vertical(&chart)
                        .style(colour.filled())
                        .margin(16)
                        .baseline_func(move |v| match v {
                            SegmentValue::Exact(i) | SegmentValue::CenterOf(i) => {
                                below.get(*i as usize).copied().unwrap_or(0.0)
                            }
                            SegmentValue::Last => 0.0,
                        })
                        .data(
                            heights
                                .iter()
                                .enumerate()
                                .map(|(i, h)| (i as u32, base[i] + h)),
                        ),
                )
                .map_err(|e| plot_err(title, e))?;
            let y = 40 + 18 * k as i32;
            legend_area
                .draw(&Rectangle::new([(5, y - 5), (17, y + 5)], colour.filled()))
                .map_err(|e| plot_err(title, e))?;
            legend_area
                .draw(&Text::new(
                    reason.to_string(),
                    (22, y - 6),
                    ("sans-serif", 12),
                ))
                .map_err(|e| plot_err(title, e))?;
            for (b, h) in base.iter_mut().zip(&heights) {
                *b += h;
            }
        }
        root.present().map_err(|e| plot_err(title, e))?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bar_chart_is_an_svg_with_labels_and_whiskers() {
        let bars = [
            Bar {
                label: "ours".into(),
                value: 60.0,
                ci: Some(Interval { lo: 50.0, hi: 70.0 }),
                paper: None,
            },
            Bar {
                label: "lerf".into(),
                value: 40.0,
                ci: None,
                paper: None,
            },
        ];
        let svg = bar_chart_svg("Table I mIoU", "%", &bars, 100.0).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("ours") && svg.contains("lerf") && svg.contains("Table I mIoU"));
        // Two bars + background rectangles; whisker polylines exist.
        assert!(svg.matches("<rect").count() >= 3, "{svg}");
        assert!(svg.contains("<polyline"), "{svg}");
        assert!(bar_chart_svg("t", "%", &[], 1.0).is_err());
        assert!(bar_chart_svg("t", "%", &bars, f64::NAN).is_err());
        assert!(!svg.contains("paper"), "no paper value, no marker");
        let mut with_paper = bars.clone();
        with_paper[0].paper = Some(58.2);
        let svg = bar_chart_svg("Table I mIoU", "%", &with_paper, 100.0).unwrap();
        assert!(svg.contains("paper (RA-L 2024)"), "legend of the markers");
        assert!(svg.contains("<polygon"), "the diamond");
    }

    #[test]
    fn line_charts_draw_each_series_with_its_label_and_refuse_bad_points() {
        let series = [
            Series {
                label: "geometry".into(),
                points: vec![(32.0, 0.5), (64.0, 0.3), (96.0, 0.29)],
            },
            Series {
                label: "features ours".into(),
                points: vec![(32.0, 0.9), (64.0, 0.6)],
            },
        ];
        for log_y in [false, true] {
            let svg = line_chart_svg("loss", "iteration", "window loss", &series, log_y).unwrap();
            assert!(
                svg.contains("geometry") && svg.contains("features ours"),
                "{svg}"
            );
            // Palette99's first two colours: one per series (line and legend key).
            for colour in ["#E6194B", "#3CB44B"] {
                assert!(svg.matches(colour).count() >= 2, "{colour} missing: {svg}");
            }
        }
        let bad = [Series {
            label: "x".into(),
            points: vec![(1.0, 0.0)],
        }];
        assert!(
            line_chart_svg("t", "x", "y", &bad, true).is_err(),
            "0 on a log axis"
        );
        assert!(line_chart_svg("t", "x", "y", &[], false).is_err());
    }

    #[test]
    fn failure_chart_has_a_legend_entry_per_reason() {
        let m = vec![
            (
                "ours".to_owned(),
                BTreeMap::from([("slipped".to_owned(), 2), ("missed".to_owned(), 1)]),
            ),
            (
                "lerf+grasp".to_owned(),
                BTreeMap::from([("missed".to_owned(), 4)]),
            ),
        ];
        let svg = stacked_failures_svg("failures", &m).unwrap();
        assert!(svg.contains("slipped") && svg.contains("missed") && svg.contains("lerf+grasp"));
        // Nothing failed: still a valid chart.
        let none = vec![("ours".to_owned(), BTreeMap::new())];
        assert!(
            stacked_failures_svg("failures", &none)
                .unwrap()
                .contains("</svg>")
        );
    }

    #[test]
    fn zero_crossings_interpolate_between_points_of_opposite_sign() {
        let p = |x: f64, y: f64| BandPoint { x, y, ci: None };
        assert_eq!(zero_crossings(&[p(0.0, 1.0), p(1.0, -1.0)]), vec![0.5]);
        assert_eq!(zero_crossings(&[p(0.0, -3.0), p(4.0, 1.0)]), vec![3.0]);
        assert!(zero_crossings(&[p(0.0, 1.0), p(1.0, 2.0), p(2.0, 0.5)]).is_empty());
        assert_eq!(
            zero_crossings(&[p(0.0, 1.0), p(1.0, 0.0), p(2.0, -1.0)]),
            vec![1.0]
        );
        // Touching 0 and turning back is no crossing.
        assert!(zero_crossings(&[p(0.0, 0.0), p(1.0, 0.1), p(2.0, 0.0), p(3.0, 0.2)]).is_empty());
        assert_eq!(
            zero_crossings(&[p(0.0, -1.0), p(1.0, 0.0), p(2.0, 0.0), p(3.0, 1.0)]),
            vec![1.5]
        );
    }

    #[test]
    fn band_chart_draws_bands_lines_and_the_zero_crossings() {
        let ci = |lo, hi| Some(Interval { lo, hi });
        let series = [BandSeries {
            label: "ours - lseg".into(),
            points: vec![
                BandPoint {
                    x: 0.0,
                    y: -0.1,
                    ci: ci(-0.2, 0.0),
                },
                BandPoint {
                    x: 1.0,
                    y: 0.3,
                    ci: ci(0.2, 0.4),
                },
            ],
        }];
        let svg = band_chart_svg("difference", "scale", "mIoU", &series, true).unwrap();
        assert!(svg.contains("<polygon"), "no band: {svg}");
        assert!(svg.contains("ours - lseg") && svg.contains("crosses 0"));
        let empty = band_chart_svg("x", "x", "y", &[], false).unwrap_err();
        assert!(empty.to_string().contains("band chart"), "{empty}");
    }
}
