//! What a finished sweep writes: `sweep.json` (schema [`crate::sweep_plan::SWEEP_SCHEMA`]: one
//! entry per point with its parameter values, its `table1`/`table2`/`table3` rows as in
//! `results.json`, the CIs of Table III's means and the paired differences of `ours` against
//! each baseline), `sweep.md` (the same as tables) and `sweep.html` (the tables and the plots:
//! each headline metric against the swept parameter, one line per method with its CI band,
//! and each paired difference with its CI, marking where it crosses 0).
//!
//! Paired differences are taken record by record within a point (the same scenes, queries,
//! views and trials for every method): Table I `ours` minus each other row over the matched
//! query records (IoU and hit), clusters = (scene, query) as in the tables' CIs; Table II
//! `ours` minus each other row over matched trials (scene, object, trial, engine), clusters =
//! (scene, object); Table III `ours-update` minus each rebuild over scenes (moved-object IoU,
//! time). The CIs are cluster-bootstrap percentile intervals with the run's bootstrap
//! settings.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context as _;
use metrics::plots::{BandPoint, BandSeries, band_chart_svg};
use metrics::stats::{cluster_bootstrap_ci, clusters_by_label};
use metrics::{BootstrapConfig, Interval, Table1Row, Table2Row, Table3Row};
use serde::{Deserialize, Serialize};

use crate::report::escape;
use crate::results::{CONFIG_FILE, RESULTS_FILE, RunConfig, RunResults};
use crate::run::read_json;
use crate::sweep_plan::{Axis, POINTS_DIR, SWEEP_SCHEMA, SweepKey, SweepPlan, show_value};

/// `sweep.json`.
pub const SWEEP_JSON: &str = "sweep.json";
/// `sweep.md`.
pub const SWEEP_MD: &str = "sweep.md";
/// `sweep.html`.
pub const SWEEP_HTML: &str = "sweep.html";

/// The reference row of each table's paired differences.
const REFERENCE: [(&str, &str); 3] = [
    ("table1", "ours"),
    ("table2", "ours"),
    ("table3", "ours-update"),
];

/// A bootstrap CI of one Table III mean over scenes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeanCi {
    /// Method id.
    pub method: String,
    /// `moved_object_iou`, `psnr_db` or `time_s`.
    pub metric: String,
    /// 95% (the run's confidence) bootstrap CI of the mean over scenes.
    pub ci: Interval,
}

/// `reference - baseline` of one metric over matched records of one point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairedDifference {
    /// `table1`, `table2` or `table3`.
    pub table: String,
    /// `miou`, `accuracy`, `success_rate`, `moved_object_iou` or `time_s`.
    pub metric: String,
    /// The method the difference is taken from (`ours`, `ours-update`).
    pub reference: String,
    /// The method subtracted.
    pub baseline: String,
    /// Matched records.
    pub pairs: usize,
    /// Mean of `reference - baseline` over the pairs (fractions in \[-1, 1\], seconds).
    pub difference: f64,
    /// Its cluster-bootstrap CI.
    pub ci: Interval,
}

/// One point of `sweep.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepPoint {
    /// The point's folder name under `points/`.
    pub name: String,
    /// Each swept key's value.
    pub values: BTreeMap<String, f64>,
    /// The point's `config_hash`.
    pub config_hash: String,
    /// Table I rows, as in the point's `results.json`.
    pub table1: Vec<Table1Row>,
    /// Table II rows.
    pub table2: Vec<Table2Row>,
    /// Table III rows.
    pub table3: Vec<Table3Row>,
    /// CIs of Table III's means over scenes (the rows carry none).
    pub table3_ci: Vec<MeanCi>,
    /// Paired differences of the reference rows against every other row.
    pub differences: Vec<PairedDifference>,
    /// Stage failures recorded by the point's run.
    pub failures: usize,
    /// Trainings that stopped at their maximum without converging.
    pub unconverged_fields: usize,
    /// Sum of the point's scene wall times (s).
    pub seconds: f64,
}

/// `sweep.json` (schema [`SWEEP_SCHEMA`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepResults {
    /// Always [`SWEEP_SCHEMA`].
    pub schema: String,
    /// Preset name.
    pub preset: String,
    /// Run seed of every point.
    pub seed: u64,
    /// Scenes of every point.
    pub scenes: Vec<String>,
    /// The swept keys and values.
    pub axes: Vec<Axis>,
    /// One entry per point, in plan order (first key outermost).
    pub points: Vec<SweepPoint>,
}

/// Mean and cluster-bootstrap CI of `(cluster label, value)` samples.
fn clustered(
    samples: &[(String, f64)],
    boot: &BootstrapConfig,
    stream: &str,
) -> anyhow::Result<(f64, Interval)> {
    let mean = samples.iter().map(|s| s.1).sum::<f64>() / samples.len() as f64;
    let clusters = clusters_by_label(samples.iter().map(|(l, v)| (l.as_str(), *v)));
    let ci = cluster_bootstrap_ci(&clusters, boot, stream)?;
    Ok((mean, ci))
}

/// Paired differences of one point (see the module docs).
pub fn paired_differences(
    r: &RunResults,
    boot: &BootstrapConfig,
) -> anyhow::Result<Vec<PairedDifference>> {
    let mut out = Vec::new();
    let mut push = |table: &str,
                    metric: &str,
                    reference: &str,
                    baseline: &str,
                    samples: Vec<(String, f64)>|
     -> anyhow::Result<()> {
        if samples.is_empty() {
            return Ok(());
        }
        let stream = format!("sweep/{table}/{metric}/{reference}-{baseline}");
        let (difference, ci) = clustered(&samples, boot, &stream)?;
        out.push(PairedDifference {
            table: table.into(),
            metric: metric.into(),
            reference: reference.into(),
            baseline: baseline.into(),
            pairs: samples.len(),
            difference,
            ci,
        });
        Ok(())
    };
    let d = &r.detail;
    // Table I.
    let reference = REFERENCE[0].1;
    let key =
        |q: &metrics::QueryRecord| (q.scene.clone(), q.query.clone(), q.target_instance, q.view);
    let ours: BTreeMap<_, _> = d
        .query_records
        .iter()
        .filter(|q| q.method == reference)
        .map(|q| (key(q), q))
        .collect();
    if !ours.is_empty() {
        for row in r.table1.iter().filter(|row| row.method != reference) {
            let pairs: Vec<_> = d
                .query_records
                .iter()
                .filter(|q| q.method == row.method)
                .filter_map(|q| ours.get(&key(q)).map(|o| (*o, q)))
                .collect();
            let label = |o: &metrics::QueryRecord| format!("{}/{}", o.scene, o.query);
            let iou = pairs
                .iter()
                .map(|(o, b)| (label(o), o.iou - b.iou))
                .collect();
            push("table1", "miou", reference, &row.method, iou)?;
            let hit = pairs
                .iter()
                .map(|(o, b)| {
                    (
                        label(o),
                        f64::from(u8::from(o.hit)) - f64::from(u8::from(b.hit)),
                    )
                })
                .collect();
            push("table1", "accuracy", reference, &row.method, hit)?;
        }
    }
    // Table II.
    let reference = REFERENCE[1].1;
    let key = |t: &metrics::TrialRecord| {
        (
            t.scene.clone(),
            t.target_instance,
            t.trial,
            t.engine.clone(),
        )
    };
    let ours: BTreeMap<_, _> = d
        .trial_records
        .iter()
        .filter(|t| t.method == reference)
        .map(|t| (key(t), t))
        .collect();
    if !ours.is_empty() {
        let methods: Vec<&str> = r
            .table2
            .iter()
            .map(|row| row.method.as_str())
            .filter(|m| *m != reference)
            .fold(Vec::new(), |mut v, m| {
                if !v.contains(&m) {
                    v.push(m);
                }
                v
            });
        for m in methods {
            let samples = d
                .trial_records
                .iter()
                .filter(|t| t.method == m)
                .filter_map(|t| {
                    ours.get(&key(t)).map(|o| {
                        (
                            format!("{}/{}", o.scene, o.target_instance),
                            f64::from(u8::from(o.success)) - f64::from(u8::from(t.success)),
                        )
                    })
                })
                .collect();
            push("table2", "success_rate", reference, m, samples)?;
        }
    }
    // Table III.
    let reference = REFERENCE[2].1;
    let ours: BTreeMap<&str, &metrics::UpdateRecord> = d
        .update_records
        .iter()
        .filter(|u| u.method == reference)
        .map(|u| (u.scene.as_str(), u))
        .collect();
    if !ours.is_empty() {
        for row in r.table3.iter().filter(|row| row.method != reference) {
            let pairs: Vec<_> = d
                .update_records
                .iter()
                .filter(|u| u.method == row.method)
                .filter_map(|u| ours.get(u.scene.as_str()).map(|o| (*o, u)))
                .collect();
            let iou = pairs
                .iter()
                .filter_map(|(o, b)| {
                    Some((o.scene.clone(), o.moved_object_iou? - b.moved_object_iou?))
                })
                .collect();
            push("table3", "moved_object_iou", reference, &row.method, iou)?;
            let time = pairs
                .iter()
                .map(|(o, b)| (o.scene.clone(), o.time_s - b.time_s))
                .collect();
            push("table3", "time_s", reference, &row.method, time)?;
        }
    }
    Ok(out)
}

/// One value of an update record, if measured.
type UpdateMetric = fn(&metrics::UpdateRecord) -> Option<f64>;

/// Bootstrap CIs over scenes of Table III's means.
fn table3_cis(r: &RunResults, boot: &BootstrapConfig) -> anyhow::Result<Vec<MeanCi>> {
    let mut out = Vec::new();
    for row in &r.table3 {
        let records: Vec<&metrics::UpdateRecord> = r
            .detail
            .update_records
            .iter()
            .filter(|u| u.method == row.method)
            .collect();
        let metrics: [(&str, UpdateMetric); 3] = [
            ("moved_object_iou", |u| u.moved_object_iou),
            ("psnr_db", |u| u.psnr_db),
            ("time_s", |u| Some(u.time_s)),
        ];
        for (metric, get) in metrics {
            let samples: Vec<(String, f64)> = records
                .iter()
                .filter_map(|u| get(u).map(|v| (u.scene.clone(), v)))
                .collect();
            if samples.is_empty() {
                continue;
            }
            let stream = format!("sweep/table3/{metric}/{}", row.method);
            let (_, ci) = clustered(&samples, boot, &stream)?;
            out.push(MeanCi {
                method: row.method.clone(),
                metric: metric.into(),
                ci,
            });
        }
    }
    Ok(out)
}

/// The sweep's results from its points' run folders.
pub fn collect_results(dir: &Path, plan: &SweepPlan) -> anyhow::Result<SweepResults> {
    let mut points = Vec::new();
    for p in &plan.points {
        let folder = dir.join(POINTS_DIR).join(&p.name);
        let r: RunResults = read_json(&folder.join(RESULTS_FILE))
            .with_context(|| format!("sweep point {}", p.name))?;
        let config: RunConfig = read_json(&folder.join(CONFIG_FILE))
            .with_context(|| format!("sweep point {}", p.name))?;
        if r.config_hash != p.config_hash {
            anyhow::bail!(
                "sweep point {}: {} holds config_hash {}, the plan expects {}",
                p.name,
                folder.display(),
                r.config_hash,
                p.config_hash
            );
        }
        let boot = &config.config.bootstrap;
        points.push(SweepPoint {
            name: p.name.clone(),
            values: p
                .values
                .iter()
                .map(|(k, v)| (k.name().to_owned(), *v))
                .collect(),
            config_hash: p.config_hash.clone(),
            table1: r.table1.clone(),
            table2: r.table2.clone(),
            table3: r.table3.clone(),
            table3_ci: table3_cis(&r, boot)?,
            differences: paired_differences(&r, boot)?,
            failures: r.failures.len(),
            unconverged_fields: r.unconverged_fields().len(),
            seconds: r.timings.total_seconds,
        });
    }
    Ok(SweepResults {
        schema: SWEEP_SCHEMA.to_owned(),
        preset: plan.preset.clone(),
        seed: plan.seed,
        scenes: plan.scenes.clone(),
        axes: plan.axes.clone(),
        points,
    })
}

/// A headline metric of the plots and tables.
struct Metric {
    table: &'static str,
    key: &'static str,
    title: &'static str,
    unit: &'static str,
}

const METRICS: [Metric; 6] = [
    Metric {
        table: "table1",
        key: "miou",
        title: "Table I: mIoU",
        unit: "mIoU",
    },
    Metric {
        table: "table1",
        key: "accuracy",
        title: "Table I: localisation accuracy",
        unit: "accuracy",
    },
    Metric {
        table: "table2",
        key: "success_rate",
        title: "Table II: grasp success",
        unit: "success rate",
    },
    Metric {
        table: "table3",
        key: "moved_object_iou",
        title: "Table III: moved-object IoU",
        unit: "IoU",
    },
    Metric {
        table: "table3",
        key: "psnr_db",
        title: "Table III: PSNR against the full rebuild",
        unit: "dB",
    },
    Metric {
        table: "table3",
        key: "time_s",
        title: "Table III: build / update time",
        unit: "s",
    },
];

/// Each method's value and CI of `metric` at `point`, in row order.
fn values_of(point: &SweepPoint, metric: &Metric) -> Vec<(String, f64, Option<Interval>)> {
    match (metric.table, metric.key) {
        ("table1", "miou") => point
            .table1
            .iter()
            .map(|r| (r.method.clone(), r.miou, Some(r.miou_ci)))
            .collect(),
        ("table1", "accuracy") => point
            .table1
            .iter()
            .map(|r| (r.method.clone(), r.accuracy, Some(r.accuracy_ci)))
            .collect(),
        ("table2", _) => point
            .table2
            .iter()
            .map(|r| {
                let label = metrics::records::row_label(&r.method, r.engine.as_deref());
                (label, r.success_rate, Some(r.success_ci))
            })
            .collect(),
        ("table3", key) => point
            .table3
            .iter()
            .filter_map(|r| {
                let v = match key {
                    "moved_object_iou" => r.moved_object_iou?,
                    "psnr_db" => r.psnr_db?,
                    _ => r.time_s,
                };
                let ci = point
                    .table3_ci
                    .iter()
                    .find(|c| c.method == r.method && c.metric == key)
                    .map(|c| c.ci);
                Some((r.method.clone(), v, ci))
            })
            .collect(),
        _ => Vec::new(),
    }
}

/// The label of a point's values (`views = 4`, `sensor_noise_scale = 2, theta_thre_deg = 45`).
fn point_label(axes: &[Axis], point: &SweepPoint) -> String {
    axes.iter()
        .map(|a| format!("{} = {}", a.key.name(), value_of(a, point)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A point's value of one axis, as shown.
fn value_of(axis: &Axis, point: &SweepPoint) -> String {
    show_value(
        point
            .values
            .get(axis.key.name())
            .copied()
            .unwrap_or(f64::NAN),
    )
}

/// The first cell of a table row: the point's values, in the order of the header's keys.
fn row_label(axes: &[Axis], point: &SweepPoint) -> String {
    axes.iter()
        .map(|a| value_of(a, point))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The series suffix of a point with two keys (the second key's value), else empty.
fn series_suffix(axes: &[Axis], point: &SweepPoint) -> String {
    match axes.get(1) {
        Some(a) => format!(
            " ({} = {})",
            a.key.name(),
            show_value(point.values.get(a.key.name()).copied().unwrap_or(f64::NAN))
        ),
        None => String::new(),
    }
}

fn x_of(axes: &[Axis], point: &SweepPoint) -> f64 {
    point
        .values
        .get(axes[0].key.name())
        .copied()
        .unwrap_or(f64::NAN)
}

/// Adds `(label, point)` to the series of that label, keeping first-seen order.
fn add_point(series: &mut Vec<BandSeries>, label: String, p: BandPoint) {
    match series.iter_mut().find(|s| s.label == label) {
        Some(s) => s.points.push(p),
        None => series.push(BandSeries {
            label,
            points: vec![p],
        }),
    }
}

fn show_ci(v: f64, ci: Option<Interval>, digits: usize) -> String {
    match ci {
        Some(c) => format!("{v:.digits$} [{:.digits$}, {:.digits$}]", c.lo, c.hi),
        None => format!("{v:.digits$}"),
    }
}

/// A table shared by the markdown and the HTML.
struct Grid {
    title: String,
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Grid {
    fn markdown(&self) -> String {
        let mut s = format!("## {}\n\n| {} |\n|", self.title, self.header.join(" | "));
        for _ in &self.header {
            s += "---|";
        }
        s += "\n";
        for r in &self.rows {
            s += &format!("| {} |\n", r.join(" | "));
        }
        s + "\n"
    }

    fn html(&self) -> String {
        let mut s = format!("<h2>{}</h2>\n<table>\n<tr>", escape(&self.title));
        for h in &self.header {
            s += &format!("<th>{}</th>", escape(h));
        }
        s += "</tr>\n";
        for r in &self.rows {
            s += "<tr>";
            for c in r {
                s += &format!("<td>{}</td>", escape(c));
            }
            s += "</tr>\n";
        }
        s + "</table>\n"
    }
}

/// The tables of `sweep.md` and `sweep.html`: per headline metric, points x methods; then
/// per table, points x paired differences.
fn grids(s: &SweepResults) -> Vec<Grid> {
    let key_header = s
        .axes
        .iter()
        .map(|a| a.key.name())
        .collect::<Vec<_>>()
        .join(", ");
    let mut out = Vec::new();
    for m in &METRICS {
        let mut methods: Vec<String> = Vec::new();
        for p in &s.points {
            for (method, _, _) in values_of(p, m) {
                if !methods.contains(&method) {
                    methods.push(method);
                }
            }
        }
        if methods.is_empty() {
            continue;
        }
        let digits = if m.key == "time_s" || m.key == "psnr_db" {
            1
        } else {
            3
        };
        let rows = s
            .points
            .iter()
            .map(|p| {
                let v = values_of(p, m);
                std::iter::once(row_label(&s.axes, p))
                    .chain(methods.iter().map(|method| {
                        v.iter()
                            .find(|x| &x.0 == method)
                            .map_or("-".to_owned(), |x| show_ci(x.1, x.2, digits))
                    }))
                    .collect()
            })
            .collect();
        out.push(Grid {
            title: format!("{} (95% CI)", m.title),
            header: std::iter::once(key_header.clone()).chain(methods).collect(),
            rows,
        });
    }
    for (table, reference) in REFERENCE {
        let mut columns: Vec<(String, String)> = Vec::new();
        for p in &s.points {
            for d in p.differences.iter().filter(|d| d.table == table) {
                let c = (d.metric.clone(), d.baseline.clone());
                if !columns.contains(&c) {
                    columns.push(c);
                }
            }
        }
        if columns.is_empty() {
            continue;
        }
        let rows = s
            .points
            .iter()
            .map(|p| {
                std::iter::once(row_label(&s.axes, p))
                    .chain(columns.iter().map(|(metric, baseline)| {
                        p.differences
                            .iter()
                            .find(|d| {
                                d.table == table && &d.metric == metric && &d.baseline == baseline
                            })
                            .map_or("-".to_owned(), |d| {
                                let digits = if metric == "time_s" { 1 } else { 3 };
                                let sign = if d.ci.lo > 0.0 || d.ci.hi < 0.0 {
                                    " *"
                                } else {
                                    ""
                                };
                                format!("{}{sign}", show_ci(d.difference, Some(d.ci), digits))
                            })
                    }))
                    .collect()
            })
            .collect();
        out.push(Grid {
            title: format!(
                "{}: paired differences, {reference} minus each row (95% CI; * where the CI excludes 0)",
                table_title(table)
            ),
            header: std::iter::once(key_header.clone())
                .chain(columns.iter().map(|(m, b)| format!("{m}: {reference} - {b}")))
                .collect(),
            rows,
        });
    }
    out.push(Grid {
        title: "Points".to_owned(),
        header: vec![
            key_header,
            "folder".into(),
            "config_hash".into(),
            "failures".into(),
            "unconverged fields".into(),
            "wall time (s)".into(),
        ],
        rows: s
            .points
            .iter()
            .map(|p| {
                vec![
                    row_label(&s.axes, p),
                    format!("{POINTS_DIR}/{}", p.name),
                    p.config_hash.clone(),
                    p.failures.to_string(),
                    p.unconverged_fields.to_string(),
                    format!("{:.0}", p.seconds),
                ]
            })
            .collect(),
    });
    out
}

fn table_title(table: &str) -> &'static str {
    match table {
        "table1" => "Table I",
        "table2" => "Table II",
        _ => "Table III",
    }
}

fn header_line(s: &SweepResults) -> String {
    format!(
        "Sweep of {} on preset {}, seed {}, scenes {}: every point runs the same scenes and \
         seeds, so the differences between methods are paired.",
        s.axes
            .iter()
            .map(|a| format!(
                "{} = {}",
                a.key.name(),
                a.values
                    .iter()
                    .map(|v| show_value(*v))
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
            .collect::<Vec<_>>()
            .join(" x "),
        s.preset,
        s.seed,
        s.scenes.join(", ")
    ) + if s.axes.iter().any(|a| a.key == SweepKey::Clutter) {
        " With clutter swept, a scene keeps its objects and seed but places them otherwise."
    } else {
        ""
    }
}

/// `sweep.md`.
pub fn markdown(s: &SweepResults) -> String {
    let mut md = format!("# ggbench sweep\n\n{}\n\n", header_line(s));
    for g in grids(s) {
        md += &g.markdown();
    }
    md
}

/// The plots of `sweep.html` as (title, SVG).
pub fn plots(s: &SweepResults) -> anyhow::Result<Vec<(String, String)>> {
    let Some(first) = s.axes.first() else {
        return Ok(Vec::new());
    };
    let x_label = first.key.axis_label();
    let mut out = Vec::new();
    for m in &METRICS {
        let mut series = Vec::new();
        for p in &s.points {
            for (method, y, ci) in values_of(p, m) {
                let label = format!("{method}{}", series_suffix(&s.axes, p));
                add_point(
                    &mut series,
                    label,
                    BandPoint {
                        x: x_of(&s.axes, p),
                        y,
                        ci,
                    },
                );
            }
        }
        if series.is_empty() {
            continue;
        }
        let svg = band_chart_svg(m.title, x_label, m.unit, &series, false)?;
        out.push((m.title.to_owned(), svg));
    }
    for (table, reference) in REFERENCE {
        let mut by_metric: Vec<(String, Vec<BandSeries>)> = Vec::new();
        for p in &s.points {
            for d in p.differences.iter().filter(|d| d.table == table) {
                let i = match by_metric.iter().position(|(m, _)| *m == d.metric) {
                    Some(i) => i,
                    None => {
                        by_metric.push((d.metric.clone(), Vec::new()));
                        by_metric.len() - 1
                    }
                };
                let label = format!("{reference} - {}{}", d.baseline, series_suffix(&s.axes, p));
                add_point(
                    &mut by_metric[i].1,
                    label,
                    BandPoint {
                        x: x_of(&s.axes, p),
                        y: d.difference,
                        ci: Some(d.ci),
                    },
                );
            }
        }
        for (metric, series) in by_metric {
            let title = format!(
                "{}: {reference} minus each row, {metric}",
                table_title(table)
            );
            let svg = band_chart_svg(
                &title,
                x_label,
                &format!("difference in {metric}"),
                &series,
                true,
            )?;
            out.push((title, svg));
        }
    }
    Ok(out)
}

/// `sweep.html`: the tables, then every plot.
pub fn html(s: &SweepResults) -> anyhow::Result<String> {
    let mut h = String::from(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>ggbench sweep</title>\n\
         <style>body{font-family:sans-serif;margin:2em;max-width:1200px}table{border-collapse:\
         collapse;margin-bottom:1.5em}td,th{border:1px solid #ccc;padding:3px 8px;font-size:\
         13px}th{background:#f3f3f3}figure{margin:1em 0}</style></head><body>\n<h1>ggbench \
         sweep</h1>\n",
    );
    h += &format!("<p>{}</p>\n", escape(&header_line(s)));
    h += "<h2>Plots</h2>\n<p>Each headline metric against the swept parameter, one line per \
          method with its 95% CI as a band; then each paired difference (the reference row \
          minus another row on the same records) with its CI, a black line at 0 and a cross \
          where a difference changes sign.</p>\n";
    for (title, svg) in plots(s)? {
        h += &format!(
            "<figure><figcaption>{}</figcaption>\n{svg}\n</figure>\n",
            escape(&title)
        );
    }
    for g in grids(s) {
        h += &g.html();
    }
    h += "</body></html>\n";
    Ok(h)
}

/// Writes `sweep.json`, `sweep.md` and `sweep.html` of the sweep in `dir` (each atomically).
pub fn write_outputs(dir: &Path, plan: &SweepPlan) -> anyhow::Result<SweepResults> {
    let s = collect_results(dir, plan)?;
    crate::run::write_json(&dir.join(SWEEP_JSON), &s)?;
    crate::capture::write_atomic(&dir.join(SWEEP_MD), markdown(&s).as_bytes())?;
    crate::capture::write_atomic(&dir.join(SWEEP_HTML), html(&s)?.as_bytes())?;
    Ok(s)
}

/// One line per point for the terminal: its values and each table's headline.
pub fn summary_lines(s: &SweepResults) -> Vec<String> {
    s.points
        .iter()
        .map(|p| {
            let mut parts = vec![point_label(&s.axes, p)];
            for r in p.table1.iter().filter(|r| r.method == "ours") {
                parts.push(format!("ours mIoU {:.3}", r.miou));
            }
            for r in p.table2.iter().filter(|r| r.method == "ours") {
                parts.push(format!("ours grasp success {:.3}", r.success_rate));
            }
            for r in p.table3.iter().filter(|r| r.method == "ours-update") {
                if let Some(iou) = r.moved_object_iou {
                    parts.push(format!("update IoU {iou:.3}"));
                }
                parts.push(format!("update {:.1} s", r.time_s));
            }
            parts.join("; ")
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::{Detail, PerceptionResults, Timings};

    fn row(method: &str) -> Table1Row {
        let ci = Interval { lo: 0.0, hi: 1.0 };
        Table1Row {
            method: method.into(),
            miou: 0.0,
            miou_ci: ci,
            accuracy: 0.0,
            accuracy_ci: ci,
            found: 0.0,
            time_per_query_s: 0.0,
            peak_memory_bytes: 0,
            train_seconds: 0.0,
            queries: 0,
            records: 0,
        }
    }

    fn query(scene: &str, method: &str, q: &str, view: u32, iou: f64) -> metrics::QueryRecord {
        metrics::QueryRecord {
            scene: scene.into(),
            method: method.into(),
            query: q.into(),
            target_type: q.into(),
            target_instance: 1,
            view,
            iou,
            hit: iou > 0.5,
            found: true,
            query_seconds: 0.0,
        }
    }

    #[test]
    fn paired_differences_match_records_and_skip_the_unmatched() {
        let mut records = Vec::new();
        for scene in ["a", "b"] {
            for q in ["mug", "bowl"] {
                for view in [20, 21] {
                    records.push(query(scene, "ours", q, view, 0.8));
                    records.push(query(scene, "lseg", q, view, 0.4));
                }
            }
        }
        // A view only lseg has: not a pair.
        records.push(query("a", "lseg", "mug", 22, 0.0));
        let r = RunResults {
            schema: String::new(),
            config_hash: String::new(),
            preset: "smoke".into(),
            seed: 0,
            scenes: vec!["a".into(), "b".into()],
            stages_built: Vec::new(),
            stages_not_built: Vec::new(),
            table1: vec![row("ours"), row("lseg")],
            table2: Vec::new(),
            table3: Vec::new(),
            physics_agreement: Vec::new(),
            perception: PerceptionResults {
                per_scene: Vec::new(),
                overall: None,
            },
            failures: Vec::new(),
            figures: Vec::new(),
            figure_notes: Vec::new(),
            backend_notes: Vec::new(),
            fields: Vec::new(),
            detail: Detail {
                query_records: records,
                ..Detail::default()
            },
            timings: Timings::default(),
        };
        let d = paired_differences(&r, &BootstrapConfig::default()).unwrap();
        assert_eq!(d.len(), 2, "{d:?}");
        let miou = &d[0];
        assert_eq!(
            (miou.metric.as_str(), miou.baseline.as_str()),
            ("miou", "lseg")
        );
        assert_eq!(miou.pairs, 8);
        assert!((miou.difference - 0.4).abs() < 1e-12, "{miou:?}");
        assert!(miou.ci.lo > 0.0 && miou.ci.contains(0.4), "{miou:?}");
        assert_eq!(d[1].metric, "accuracy");
        assert!((d[1].difference - 1.0).abs() < 1e-12);
    }
}
