//! Regression comparison of two runs, record by record.
//!
//! Both runs of a seeded, deterministic benchmark score the same queries and the same
//! trials, so a rate is judged *paired*: records are matched by key, Table I by
//! (scene, method, query, view), Table II by (scene, method, target_instance, trial),
//! Table III by (scene, method); the per-record differences `now - baseline` get a seeded
//! percentile cluster bootstrap CI of their mean ([`crate::stats::cluster_bootstrap_ci`]:
//! clusters are Table I's (scene, query), Table II's object (scene, target_instance) and
//! Table III's scene). A rate regresses when that CI lies entirely on the worse side of 0 by
//! more than its minimal effect ([`MinEffects`]): the CI's upper bound is below `-effect`
//! (for lower-is-better metrics, its lower bound above `+effect`); it improves symmetrically.
//! The baseline and now values of a paired metric are means over the matched records.
//!
//! Times and memory have no pairing worth the name (wall times depend on the machine): they
//! keep relative tolerances on the table rows ([`Tolerances`]).
//!
//! Records are never dropped silently: records of the baseline missing from the new run are
//! a regression (results that were not computed), records only in the new run are reported.
//! In [`Mode::Exact`] every difference of any compared value (every record field, every table
//! row field, the cost records; wall times excluded) and every unmatched record is a
//! regression: same seed and configuration, so the values must be bit-identical.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::MetricsError;
use crate::records::{MethodCost, QueryRecord, TrialRecord, UpdateRecord};
use crate::stats::{BootstrapConfig, Interval, cluster_bootstrap_ci, clusters_by_label};
use crate::tables::Tables;

/// Which direction is better for a metric.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Better {
    /// Larger is better (rates, PSNR).
    Higher,
    /// Smaller is better (times, memory, errors).
    Lower,
}

/// Outcome of one metric's comparison.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Within the minimal effect or tolerance.
    Unchanged,
    /// Better beyond the minimal effect or tolerance.
    Improved,
    /// Worse beyond the minimal effect or tolerance.
    Regressed,
    /// In the baseline, absent from the new run (a row, or values of matched records).
    Missing,
}

/// How the comparison decides.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Paired CIs against minimal effects, tolerances for times and memory (default).
    #[default]
    Paired,
    /// Any difference of a compared value is a regression (wall times excluded; they keep
    /// their tolerances).
    Exact,
}

/// Tolerances of times and memory (no CI): relative growth allowed on the table rows.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Tolerances {
    /// Relative growth of a time allowed before it regresses (default: 0.5, i.e. +50%;
    /// wall times vary with the machine and its load).
    pub time_relative: f64,
    /// Growth of a time (s) always allowed, whatever its relative size (default: 0.01 s): a
    /// query of 0.4 ms that takes 0.7 ms on a busy machine is noise, not a regression.
    #[serde(default = "default_time_floor_s")]
    pub time_floor_s: f64,
    /// Relative growth of a peak memory allowed (default: 0.1, i.e. +10%).
    pub memory_relative: f64,
}

fn default_time_floor_s() -> f64 {
    0.01
}

impl Default for Tolerances {
    fn default() -> Self {
        Self {
            time_relative: 0.5,
            time_floor_s: default_time_floor_s(),
            memory_relative: 0.1,
        }
    }
}

/// Minimal effects of the paired metrics: how far beyond 0 the CI of the mean paired
/// difference must lie before it counts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MinEffects {
    /// Table I mIoU (default: 0.02 IoU).
    pub miou: f64,
    /// Table I localisation accuracy (default: 0.02, i.e. 2 points).
    pub accuracy: f64,
    /// Table II grasp success rate (default: 0.05, i.e. 5 points; trials are binary and
    /// few).
    pub success: f64,
    /// Table III moved-object IoU and second-grasp success (default: 0.05).
    pub table3_rate: f64,
    /// Table III PSNR (dB, default: 0.5).
    pub psnr_db: f64,
    /// Table III depth error, relative to the baseline's mean over the matched scenes
    /// (default: 0.25, i.e. 25%).
    pub depth_error_relative: f64,
}

impl Default for MinEffects {
    fn default() -> Self {
        Self {
            miou: 0.02,
            accuracy: 0.02,
            success: 0.05,
            table3_rate: 0.05,
            psnr_db: 0.5,
            depth_error_relative: 0.25,
        }
    }
}

/// Everything that decides a comparison.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct CompareConfig {
    /// Paired (default) or exact.
    pub mode: Mode,
    /// Minimal effects of the paired metrics.
    pub min_effects: MinEffects,
    /// Tolerances of times and memory.
    pub tolerances: Tolerances,
    /// Bootstrap of the paired CIs (default: B = 2000, 95%, seed 0; each metric's stream is
    /// labelled `compare/TABLE/METHOD/METRIC`).
    pub bootstrap: BootstrapConfig,
}

/// What a run contributes to a comparison: its tables and its records.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunRecords {
    /// The aggregated tables.
    pub tables: Tables,
    /// Table I records.
    pub query_records: Vec<QueryRecord>,
    /// Table I cost records (compared in [`Mode::Exact`] only).
    pub method_costs: Vec<MethodCost>,
    /// Table II records.
    pub trial_records: Vec<TrialRecord>,
    /// Table III records.
    pub update_records: Vec<UpdateRecord>,
}

/// Unit of a metric, for printing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Unit {
    /// A fraction in \[0, 1\].
    Fraction,
    /// Seconds.
    Seconds,
    /// Bytes (printed in MiB).
    Bytes,
    /// Decibels.
    Decibels,
    /// Metres.
    Metres,
}

impl Unit {
    /// `x` in this unit; `-` for none.
    pub fn show(self, x: Option<f64>) -> String {
        self.show_with(x, false)
    }

    /// A signed difference in this unit; `-` for none.
    pub fn show_difference(self, x: Option<f64>) -> String {
        self.show_with(x, true)
    }

    fn show_with(self, x: Option<f64>, signed: bool) -> String {
        let Some(x) = x else {
            return "-".into();
        };
        let s = |v: f64, prec: usize| {
            if signed {
                format!("{v:+.prec$}")
            } else {
                format!("{v:.prec$}")
            }
        };
        match self {
            Self::Fraction => s(x, 4),
            Self::Seconds => s(x, 3) + " s",
            Self::Bytes => s(x / (1024.0 * 1024.0), 1) + " MiB",
            Self::Decibels => s(x, 2) + " dB",
            Self::Metres => s(x, 4) + " m",
        }
    }
}

/// How a metric was judged.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rule {
    /// Paired CI beyond this minimal effect (in the metric's unit).
    MinEffect(f64),
    /// Relative tolerance on the table row.
    Relative(f64),
    /// Relative tolerance on the table row, with an absolute floor (in the metric's unit)
    /// below which a growth never counts.
    RelativeWithFloor(f64, f64),
}

impl Rule {
    fn show(self, unit: Unit) -> String {
        match self {
            Self::MinEffect(e) => format!("paired, effect {}", unit.show(Some(e))),
            Self::Relative(r) => format!("tolerance {:+.0}%", 100.0 * r),
            Self::RelativeWithFloor(r, floor) => {
                format!(
                    "tolerance {:+.0}%, at least {}",
                    100.0 * r,
                    unit.show(Some(floor))
                )
            }
        }
    }
}

/// One metric of one method compared.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricDelta {
    /// `table1`, `table2` or `table3`.
    pub table: String,
    /// Method id.
    pub method: String,
    /// Metric name (the results.json field).
    pub metric: String,
    /// Unit of the values.
    pub unit: Unit,
    /// Which direction is better.
    pub better: Better,
    /// Matched records with the value on both sides (0 for tolerance metrics).
    pub pairs: usize,
    /// Baseline value: the mean over the matched records, or the table row's value.
    pub baseline: Option<f64>,
    /// New value (same definition); `None` when missing.
    pub now: Option<f64>,
    /// `now - baseline`.
    pub difference: Option<f64>,
    /// Paired bootstrap CI of the mean difference (paired metrics).
    pub ci: Option<Interval>,
    /// The rule applied.
    pub rule: Rule,
    /// The verdict.
    pub verdict: Verdict,
}

/// Records of one table that have no partner in the other run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Unmatched {
    /// `table1`, `table2`, `table3` (records) or `method_costs`.
    pub table: String,
    /// Records of the baseline missing from the new run.
    pub only_in_baseline: usize,
    /// Records of the new run missing from the baseline.
    pub only_in_new: usize,
    /// Up to [`EXAMPLES`] keys of `only_in_baseline`.
    pub baseline_examples: Vec<String>,
    /// Up to [`EXAMPLES`] keys of `only_in_new`.
    pub new_examples: Vec<String>,
}

/// Examples kept per list of unmatched records or exact differences.
pub const EXAMPLES: usize = 5;

/// A value that differs between the runs ([`Mode::Exact`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExactDifference {
    /// `table1`, `table2`, `table3` (records), `method_costs` or `rows` (table rows).
    pub table: String,
    /// Key of the record or row.
    pub key: String,
    /// Field that differs.
    pub field: String,
    /// Baseline value (JSON; `-` when absent).
    pub baseline: String,
    /// New value (JSON; `-` when absent).
    pub now: String,
}

/// The whole comparison.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// The mode it ran in.
    pub mode: Mode,
    /// Every compared metric, in table, method and metric order.
    pub deltas: Vec<MetricDelta>,
    /// Unmatched records per table (tables with any).
    pub unmatched: Vec<Unmatched>,
    /// Number of differing values ([`Mode::Exact`] only; 0 otherwise).
    pub exact_differences: usize,
    /// The first [`EXAMPLES`] x 4 differing values.
    pub exact_examples: Vec<ExactDifference>,
}

impl Comparison {
    /// One line per regression: metrics regressed or missing, baseline records missing from
    /// the new run, and in exact mode every new-only record and the count of differing values.
    pub fn regressions(&self) -> Vec<String> {
        let mut v: Vec<String> = self
            .deltas
            .iter()
            .filter(|d| matches!(d.verdict, Verdict::Regressed | Verdict::Missing))
            .map(|d| format!("{} {} {}", d.table, d.method, d.metric))
            .collect();
        for u in &self.unmatched {
            if u.only_in_baseline > 0 {
                v.push(format!(
                    "{} records missing from the new run: {}",
                    u.table, u.only_in_baseline
                ));
            }
            if self.mode == Mode::Exact && u.only_in_new > 0 {
                v.push(format!(
                    "{} records only in the new run: {}",
                    u.table, u.only_in_new
                ));
            }
        }
        if self.exact_differences > 0 {
            v.push(format!(
                "{} values differ (--exact)",
                self.exact_differences
            ));
        }
        v
    }

    /// A markdown report: the metrics table, unmatched records, exact differences and a
    /// summary line.
    pub fn report(&self) -> String {
        let mut s = format!(
            "Mode: {}.\n\n| table | method | metric | pairs | baseline | now | difference | 95% CI of difference | rule | verdict |\n\
             |---|---|---|---:|---:|---:|---:|---|---|---|\n",
            match self.mode {
                Mode::Paired =>
                    "paired (rates: CI of the mean paired difference against a minimal effect)",
                Mode::Exact =>
                    "exact (any difference of a compared value is a regression; wall times keep their tolerance)",
            }
        );
        for d in &self.deltas {
            let ci =
                d.ci.map(|c| {
                    format!(
                        "[{}, {}]",
                        d.unit.show_difference(Some(c.lo)),
                        d.unit.show_difference(Some(c.hi))
                    )
                })
                .unwrap_or_else(|| "-".into());
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {:?} |",
                d.table,
                d.method,
                d.metric,
                d.pairs,
                d.unit.show(d.baseline),
                d.unit.show(d.now),
                d.unit.show_difference(d.difference),
                ci,
                d.rule.show(d.unit),
                d.verdict
            );
        }
        if self.unmatched.is_empty() {
            s += "\nEvery record is matched.\n";
        } else {
            s += "\nUnmatched records:\n\n";
            for u in &self.unmatched {
                let _ = writeln!(
                    s,
                    "- {}: {} only in the baseline{}; {} only in the new run{}",
                    u.table,
                    u.only_in_baseline,
                    examples(&u.baseline_examples),
                    u.only_in_new,
                    examples(&u.new_examples)
                );
            }
        }
        if self.mode == Mode::Exact {
            let _ = writeln!(s, "\n{} values differ.", self.exact_differences);
            for e in &self.exact_examples {
                let _ = writeln!(
                    s,
                    "- {} {} `{}`: {} -> {}",
                    e.table, e.key, e.field, e.baseline, e.now
                );
            }
        }
        let r = self.regressions().len();
        let _ = writeln!(
            s,
            "\n{} metrics compared, {} regression{}.",
            self.deltas.len(),
            r,
            if r == 1 { "" } else { "s" }
        );
        s
    }

    /// A small self-contained HTML page of the comparison; `title` heads it and `notes`
    /// (e.g. accepted mismatches) are listed first.
    pub fn html(&self, title: &str, notes: &[String]) -> String {
        let mut s = format!(
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\n\
             <style>body{{font-family:sans-serif;margin:2em}}table{{border-collapse:collapse}}\
             td,th{{border:1px solid #ccc;padding:2px 8px;text-align:right}}td:nth-child(-n+3){{text-align:left}}\
             .regressed,.missing{{background:#fdd}}.improved{{background:#dfd}}</style></head><body>\n<h1>{t}</h1>\n",
            t = escape(title)
        );
        s += &self.html_section(notes);
        s += "</body></html>\n";
        s
    }

    /// The body of [`Self::html`] without page, title or style (for embedding, e.g. in a
    /// run's report): the notes, the verdict, the table of deltas (rows with class
    /// `regressed`, `missing`, `improved`, ...), unmatched records and exact differences.
    pub fn html_section(&self, notes: &[String]) -> String {
        let mut s = String::new();
        if !notes.is_empty() {
            s += "<ul>\n";
            for n in notes {
                let _ = writeln!(s, "<li>{}</li>", escape(n));
            }
            s += "</ul>\n";
        }
        let r = self.regressions();
        let _ = writeln!(
            s,
            "<p>Mode: {:?}. {} metrics compared, {} regression{}.</p>",
            self.mode,
            self.deltas.len(),
            r.len(),
            if r.len() == 1 { "" } else { "s" }
        );
        if !r.is_empty() {
            s += "<ul>\n";
            for line in &r {
                let _ = writeln!(s, "<li>{}</li>", escape(line));
            }
            s += "</ul>\n";
        }
        s += "<table><tr><th>table</th><th>method</th><th>metric</th><th>pairs</th><th>baseline</th>\
              <th>now</th><th>difference</th><th>95% CI of difference</th><th>rule</th><th>verdict</th></tr>\n";
        for d in &self.deltas {
            let ci = d.ci.map_or_else(
                || "-".to_owned(),
                |c| {
                    format!(
                        "[{}, {}]",
                        d.unit.show_difference(Some(c.lo)),
                        d.unit.show_difference(Some(c.hi))
                    )
                },
            );
            let _ = writeln!(
                s,
                "<tr class=\"{v}\"><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>\
                 <td>{}</td><td>{}</td><td>{}</td><td>{v}</td></tr>",
                escape(&d.table),
                escape(&d.method),
                escape(&d.metric),
                d.pairs,
                d.unit.show(d.baseline),
                d.unit.show(d.now),
                d.unit.show_difference(d.difference),
                escape(&ci),
                escape(&d.rule.show(d.unit)),
                v = format!("{:?}", d.verdict).to_lowercase(),
            );
        }
        s += "</table>\n";
        for u in &self.unmatched {
            let _ = writeln!(
                s,
                "<p>{}: {} records only in the baseline{}; {} only in the new run{}.</p>",
                escape(&u.table),
                u.only_in_baseline,
                escape(&examples(&u.baseline_examples)),
                u.only_in_new,
                escape(&examples(&u.new_examples))
            );
        }
        for e in &self.exact_examples {
            let _ = writeln!(
                s,
                "<p>{} {} <code>{}</code>: {} &rarr; {}</p>",
                escape(&e.table),
                escape(&e.key),
                escape(&e.field),
                escape(&e.baseline),
                escape(&e.now)
            );
        }
        s
    }
}

fn examples(v: &[String]) -> String {
    if v.is_empty() {
        String::new()
    } else {
        format!(" (e.g. {})", v.join("; "))
    }
}

/// Escapes text for HTML.
fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Records keyed by their match key, refusing duplicates.
fn keyed<'a, T>(
    table: &str,
    records: &'a [T],
    key: impl Fn(&T) -> String,
) -> Result<BTreeMap<String, &'a T>, MetricsError> {
    let mut m = BTreeMap::new();
    for r in records {
        let k = key(r);
        if m.insert(k.clone(), r).is_some() {
            return Err(MetricsError::InvalidParameter {
                name: "records",
                problem: format!("two {table} records have the key {k}"),
            });
        }
    }
    Ok(m)
}

/// The pairs of two keyed sets and their unmatched keys.
struct Matched<'a, T> {
    pairs: Vec<(&'a T, &'a T)>,
    unmatched: Option<Unmatched>,
}

fn match_records<'a, T>(
    table: &str,
    base: &BTreeMap<String, &'a T>,
    now: &BTreeMap<String, &'a T>,
    base_order: &[T],
    key: impl Fn(&T) -> String,
) -> Matched<'a, T> {
    // Pairs in the baseline's record order (scene by scene, as aggregated).
    let pairs: Vec<(&T, &T)> = base_order
        .iter()
        .filter_map(|b| {
            let k = key(b);
            Some((*base.get(&k)?, *now.get(&k)?))
        })
        .collect();
    let only_b: Vec<&String> = base.keys().filter(|k| !now.contains_key(*k)).collect();
    let only_n: Vec<&String> = now.keys().filter(|k| !base.contains_key(*k)).collect();
    let unmatched = (!only_b.is_empty() || !only_n.is_empty()).then(|| Unmatched {
        table: table.into(),
        only_in_baseline: only_b.len(),
        only_in_new: only_n.len(),
        baseline_examples: only_b.iter().take(EXAMPLES).map(|k| (*k).clone()).collect(),
        new_examples: only_n.iter().take(EXAMPLES).map(|k| (*k).clone()).collect(),
    });
    Matched { pairs, unmatched }
}

fn query_key(r: &QueryRecord) -> String {
    format!(
        "({}, {}, {:?}, view {})",
        r.scene, r.method, r.query, r.view
    )
}

fn trial_key(r: &TrialRecord) -> String {
    let engine = r
        .engine
        .as_ref()
        .map_or_else(String::new, |e| format!(", engine {e}"));
    format!(
        "({}, {}, instance {}, trial {}{engine})",
        r.scene, r.method, r.target_instance, r.trial
    )
}

fn update_key(r: &UpdateRecord) -> String {
    format!("({}, {})", r.scene, r.method)
}

fn cost_key(r: &MethodCost) -> String {
    format!("({}, {})", r.scene, r.method)
}

/// Methods in first-appearance order.
fn methods_in<'a>(names: impl Iterator<Item = &'a str>) -> Vec<&'a str> {
    let mut v: Vec<&str> = Vec::new();
    for n in names {
        if !v.contains(&n) {
            v.push(n);
        }
    }
    v
}

/// One paired sample: its cluster label, the baseline value and the new value.
type Sample = (String, f64, f64);

/// Inputs of one paired metric.
struct Paired<'a> {
    table: &'a str,
    method: &'a str,
    metric: &'a str,
    unit: Unit,
    better: Better,
    /// Matched samples with a value on both sides.
    samples: Vec<Sample>,
    /// Baseline values of matched records without a new value.
    baseline_only: Vec<f64>,
    /// Minimal effect (absolute, in `unit`).
    effect: f64,
}

fn judge_paired(p: Paired<'_>, boot: &BootstrapConfig) -> Result<MetricDelta, MetricsError> {
    let n = p.samples.len();
    let clusters = clusters_by_label(p.samples.iter().map(|(l, b, now)| (l.as_str(), now - b)));
    let (baseline, now, difference, ci) = if n == 0 {
        let k = p.baseline_only.len() as f64;
        let b = (k > 0.0).then(|| p.baseline_only.iter().sum::<f64>() / k);
        (b, None, None, None)
    } else {
        let nf = n as f64;
        let b = p.samples.iter().map(|s| s.1).sum::<f64>() / nf;
        let m = p.samples.iter().map(|s| s.2).sum::<f64>() / nf;
        let d = p.samples.iter().map(|s| s.2 - s.1).sum::<f64>() / nf;
        let stream = format!("compare/{}/{}/{}", p.table, p.method, p.metric);
        let ci = cluster_bootstrap_ci(&clusters, boot, &stream)?;
        (Some(b), Some(m), Some(d), Some(ci))
    };
    let verdict = if !p.baseline_only.is_empty() {
        Verdict::Missing
    } else {
        match (ci, p.better) {
            (Some(c), Better::Higher) if c.hi < -p.effect => Verdict::Regressed,
            (Some(c), Better::Higher) if c.lo > p.effect => Verdict::Improved,
            (Some(c), Better::Lower) if c.lo > p.effect => Verdict::Regressed,
            (Some(c), Better::Lower) if c.hi < -p.effect => Verdict::Improved,
            _ => Verdict::Unchanged,
        }
    };
    Ok(MetricDelta {
        table: p.table.into(),
        method: p.method.into(),
        metric: p.metric.into(),
        unit: p.unit,
        better: p.better,
        pairs: n,
        baseline,
        now,
        difference,
        ci,
        rule: Rule::MinEffect(p.effect),
        verdict,
    })
}

/// Judges a table-row value by a relative tolerance with an absolute floor, `(relative,
/// floor)`: it regresses when it grows by more than both (lower is better).
fn judge_relative(
    table: &str,
    method: &str,
    metric: &str,
    unit: Unit,
    baseline: f64,
    now: Option<f64>,
    (tolerance, floor): (f64, f64),
) -> MetricDelta {
    let allowed = (baseline * tolerance).max(floor);
    let verdict = match now {
        None => Verdict::Missing,
        Some(n) if n.is_nan() || n > baseline + allowed => Verdict::Regressed,
        Some(n) if n < baseline - allowed => Verdict::Improved,
        Some(_) => Verdict::Unchanged,
    };
    MetricDelta {
        table: table.into(),
        method: method.into(),
        metric: metric.into(),
        unit,
        better: Better::Lower,
        pairs: 0,
        baseline: Some(baseline),
        now,
        difference: now.map(|n| n - baseline),
        ci: None,
        rule: if floor > 0.0 {
            Rule::RelativeWithFloor(tolerance, floor)
        } else {
            Rule::Relative(tolerance)
        },
        verdict,
    }
}

/// Whether a JSON field is a wall time (excluded from [`Mode::Exact`]).
fn is_time_field(k: &str) -> bool {
    k == "timings" || k.ends_with("seconds") || k == "time_per_query_s" || k == "time_s"
}

/// Differing top-level fields of two serialised records (wall times excluded).
fn field_differences(
    table: &str,
    key: &str,
    b: &impl Serialize,
    n: &impl Serialize,
    out: &mut Vec<ExactDifference>,
) {
    let (Ok(Value::Object(b)), Ok(Value::Object(n))) =
        (serde_json::to_value(b), serde_json::to_value(n))
    else {
        return;
    };
    let mut fields: Vec<&String> = b.keys().chain(n.keys()).collect();
    fields.sort();
    fields.dedup();
    for f in fields {
        if is_time_field(f) {
            continue;
        }
        let (x, y) = (b.get(f), n.get(f));
        if x != y {
            let show = |v: Option<&Value>| v.map_or_else(|| "-".to_owned(), Value::to_string);
            out.push(ExactDifference {
                table: table.into(),
                key: key.into(),
                field: f.clone(),
                baseline: show(x),
                now: show(y),
            });
        }
    }
}

/// Exact differences of table rows matched by method (a row on one side only differs too).
fn row_differences<T: Serialize>(
    table: &str,
    base: &[T],
    now: &[T],
    method: impl Fn(&T) -> String,
    out: &mut Vec<ExactDifference>,
) {
    for b in base {
        match now.iter().find(|n| method(n) == method(b)) {
            Some(n) => field_differences(table, &method(b), b, n, out),
            None => out.push(ExactDifference {
                table: table.into(),
                key: method(b),
                field: "row".into(),
                baseline: "present".into(),
                now: "-".into(),
            }),
        }
    }
    for n in now {
        if !base.iter().any(|b| method(b) == method(n)) {
            out.push(ExactDifference {
                table: table.into(),
                key: method(n),
                field: "row".into(),
                baseline: "-".into(),
                now: "present".into(),
            });
        }
    }
}

/// Compares a new run against a baseline (see the module docs). Fails on duplicate record
/// keys and invalid bootstrap settings.
pub fn compare(
    baseline: &RunRecords,
    now: &RunRecords,
    cfg: &CompareConfig,
) -> Result<Comparison, MetricsError> {
    let e = &cfg.min_effects;
    let tol = &cfg.tolerances;
    let boot = &cfg.bootstrap;
    let mut deltas = Vec::new();
    let mut unmatched = Vec::new();
    let mut exact = Vec::new();

    // Table I: records and the rows' times and memory.
    let (bq, nq) = (
        keyed("table1", &baseline.query_records, query_key)?,
        keyed("table1", &now.query_records, query_key)?,
    );
    let m = match_records("table1", &bq, &nq, &baseline.query_records, query_key);
    unmatched.extend(m.unmatched);
    let methods = methods_in(
        baseline
            .tables
            .table1
            .iter()
            .map(|r| r.method.as_str())
            .chain(baseline.query_records.iter().map(|r| r.method.as_str())),
    );
    for method in &methods {
        let pairs: Vec<_> = m
            .pairs
            .iter()
            .filter(|(b, _)| b.method == *method)
            .collect();
        let label = |b: &QueryRecord| format!("{}/{}", b.scene, b.query);
        if !pairs.is_empty() {
            for (metric, effect, get) in [
                (
                    "miou",
                    e.miou,
                    (|r: &QueryRecord| r.iou) as fn(&QueryRecord) -> f64,
                ),
                ("accuracy", e.accuracy, |r| f64::from(u8::from(r.hit))),
            ] {
                deltas.push(judge_paired(
                    Paired {
                        table: "table1",
                        method,
                        metric,
                        unit: Unit::Fraction,
                        better: Better::Higher,
                        samples: pairs
                            .iter()
                            .map(|(b, n)| (label(b), get(b), get(n)))
                            .collect(),
                        baseline_only: Vec::new(),
                        effect,
                    },
                    boot,
                )?);
            }
        }
        if let Some(b) = baseline.tables.table1.iter().find(|r| r.method == *method) {
            let n = now.tables.table1.iter().find(|r| r.method == *method);
            deltas.push(judge_relative(
                "table1",
                method,
                "time_per_query_s",
                Unit::Seconds,
                b.time_per_query_s,
                n.map(|r| r.time_per_query_s),
                (tol.time_relative, tol.time_floor_s),
            ));
            deltas.push(judge_relative(
                "table1",
                method,
                "peak_memory_bytes",
                Unit::Bytes,
                b.peak_memory_bytes as f64,
                n.map(|r| r.peak_memory_bytes as f64),
                (tol.memory_relative, 0.0),
            ));
        }
    }
    if cfg.mode == Mode::Exact {
        for (b, n) in &m.pairs {
            field_differences("table1", &query_key(b), b, n, &mut exact);
        }
        let (bc, nc) = (
            keyed("method_costs", &baseline.method_costs, cost_key)?,
            keyed("method_costs", &now.method_costs, cost_key)?,
        );
        let c = match_records("method_costs", &bc, &nc, &baseline.method_costs, cost_key);
        for (b, n) in &c.pairs {
            field_differences("method_costs", &cost_key(b), b, n, &mut exact);
        }
        unmatched.extend(c.unmatched);
    }

    // Table II: trials, clustered by object.
    let (bt, nt) = (
        keyed("table2", &baseline.trial_records, trial_key)?,
        keyed("table2", &now.trial_records, trial_key)?,
    );
    let m = match_records("table2", &bt, &nt, &baseline.trial_records, trial_key);
    unmatched.extend(m.unmatched);
    // One judgement per Table II row: per method, and per engine when the trials carry one.
    let row_labels: Vec<String> = baseline
        .tables
        .table2
        .iter()
        .map(|r| crate::records::row_label(&r.method, r.engine.as_deref()))
        .chain(baseline.trial_records.iter().map(TrialRecord::row_label))
        .collect();
    let methods = methods_in(row_labels.iter().map(String::as_str));
    for method in &methods {
        let samples: Vec<Sample> = m
            .pairs
            .iter()
            .filter(|(b, _)| b.row_label() == *method)
            .map(|(b, n)| {
                (
                    format!("{}/{}", b.scene, b.target_instance),
                    f64::from(u8::from(b.success)),
                    f64::from(u8::from(n.success)),
                )
            })
            .collect();
        if !samples.is_empty() {
            deltas.push(judge_paired(
                Paired {
                    table: "table2",
                    method,
                    metric: "success_rate",
                    unit: Unit::Fraction,
                    better: Better::Higher,
                    samples,
                    baseline_only: Vec::new(),
                    effect: e.success,
                },
                boot,
            )?);
        }
    }
    if cfg.mode == Mode::Exact {
        for (b, n) in &m.pairs {
            field_differences("table2", &trial_key(b), b, n, &mut exact);
        }
    }

    // Table III: one record per (scene, method); rows for times and memory.
    let (bu, nu) = (
        keyed("table3", &baseline.update_records, update_key)?,
        keyed("table3", &now.update_records, update_key)?,
    );
    let m = match_records("table3", &bu, &nu, &baseline.update_records, update_key);
    unmatched.extend(m.unmatched);
    let methods = methods_in(
        baseline
            .tables
            .table3
            .iter()
            .map(|r| r.method.as_str())
            .chain(baseline.update_records.iter().map(|r| r.method.as_str())),
    );
    type Opt = fn(&UpdateRecord) -> Option<f64>;
    for method in &methods {
        let pairs: Vec<_> = m
            .pairs
            .iter()
            .filter(|(b, _)| b.method == *method)
            .collect();
        if let Some(b) = baseline.tables.table3.iter().find(|r| r.method == *method) {
            let n = now.tables.table3.iter().find(|r| r.method == *method);
            deltas.push(judge_relative(
                "table3",
                method,
                "time_s",
                Unit::Seconds,
                b.time_s,
                n.map(|r| r.time_s),
                (tol.time_relative, tol.time_floor_s),
            ));
            deltas.push(judge_relative(
                "table3",
                method,
                "peak_memory_bytes",
                Unit::Bytes,
                b.peak_memory_bytes as f64,
                n.map(|r| r.peak_memory_bytes as f64),
                (tol.memory_relative, 0.0),
            ));
        }
        let optional: [(&str, Unit, Better, Opt); 4] = [
            ("psnr_db", Unit::Decibels, Better::Higher, |r| r.psnr_db),
            ("depth_error_m", Unit::Metres, Better::Lower, |r| {
                r.depth_error_m
            }),
            ("moved_object_iou", Unit::Fraction, Better::Higher, |r| {
                r.moved_object_iou
            }),
            (
                "second_grasp_success",
                Unit::Fraction,
                Better::Higher,
                |r| r.second_grasp_success.map(|s| f64::from(u8::from(s))),
            ),
        ];
        for (metric, unit, better, get) in optional {
            let measured: Vec<_> = pairs.iter().filter(|(b, _)| get(b).is_some()).collect();
            if measured.is_empty() {
                continue;
            }
            let samples: Vec<Sample> = measured
                .iter()
                .filter_map(|(b, n)| Some((b.scene.clone(), get(b)?, get(n)?)))
                .collect();
            let effect = match metric {
                "psnr_db" => e.psnr_db,
                "depth_error_m" => {
                    let mean = measured.iter().filter_map(|(b, _)| get(b)).sum::<f64>()
                        / measured.len() as f64;
                    e.depth_error_relative * mean
                }
                _ => e.table3_rate,
            };
            deltas.push(judge_paired(
                Paired {
                    table: "table3",
                    method,
                    metric,
                    unit,
                    better,
                    baseline_only: measured
                        .iter()
                        .filter(|(_, n)| get(n).is_none())
                        .filter_map(|(b, _)| get(b))
                        .collect(),
                    samples,
                    effect,
                },
                boot,
            )?);
        }
    }
    if cfg.mode == Mode::Exact {
        for (b, n) in &m.pairs {
            field_differences("table3", &update_key(b), b, n, &mut exact);
        }
        let (b, n) = (&baseline.tables, &now.tables);
        row_differences(
            "table1 rows",
            &b.table1,
            &n.table1,
            |r| r.method.clone(),
            &mut exact,
        );
        row_differences(
            "table2 rows",
            &b.table2,
            &n.table2,
            |r| crate::records::row_label(&r.method, r.engine.as_deref()),
            &mut exact,
        );
        row_differences(
            "table3 rows",
            &b.table3,
            &n.table3,
            |r| r.method.clone(),
            &mut exact,
        );
    }

    let exact_differences = exact.len();
    exact.truncate(4 * EXAMPLES);
    Ok(Comparison {
        mode: cfg.mode,
        deltas,
        unmatched,
        exact_differences,
        exact_examples: exact,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tables::{Table1Row, Table2Row, Table3Row};
    use std::collections::BTreeMap;

    fn query(scene: &str, method: &str, q: &str, view: u32, iou: f64, hit: bool) -> QueryRecord {
        QueryRecord {
            scene: scene.into(),
            method: method.into(),
            query: q.into(),
            target_type: q.into(),
            target_instance: 1,
            view,
            iou,
            hit,
            found: iou > 0.0,
            query_seconds: 0.01,
        }
    }

    fn trial(method: &str, instance: u16, t: u32, success: bool) -> TrialRecord {
        TrialRecord {
            scene: "s0".into(),
            method: method.into(),
            target_type: "mug".into(),
            target_instance: instance,
            trial: t,
            success,
            reason: if success { "success" } else { "missed" }.into(),
            lift_m: if success { 0.12 } else { 0.0 },
            seconds: 1.0,
            normal_filter: None,
            engine: None,
        }
    }

    /// Two methods, 3 scenes x 4 queries x 3 views, 10 objects x 3 trials, one update row.
    fn run() -> RunRecords {
        let mut query_records = Vec::new();
        for method in ["ours", "lseg"] {
            for s in 0..3 {
                for q in 0..4 {
                    for v in 0..3 {
                        let iou = 0.3 + 0.1 * f64::from(q) + 0.02 * f64::from(v + s);
                        query_records.push(query(
                            &format!("s{s}"),
                            method,
                            &format!("q{q}"),
                            v,
                            iou,
                            (q + v) % 3 != 0,
                        ));
                    }
                }
            }
        }
        let trial_records = (0..10)
            .flat_map(|i: u16| {
                (0..3u32).map(move |t| trial("ours", i, t, (u32::from(i) + t) % 4 != 0))
            })
            .collect();
        let update_records = vec![UpdateRecord {
            scene: "s0".into(),
            method: "ours-update".into(),
            viewpoints: 5,
            time_s: 10.0,
            peak_memory_bytes: 100 << 20,
            psnr_db: Some(30.0),
            depth_error_m: None,
            moved_object_iou: Some(0.7),
            second_grasp_success: None,
            cross_check: None,
        }];
        let row1 = |method: &str| Table1Row {
            method: method.into(),
            miou: 0.5,
            miou_ci: Interval { lo: 0.4, hi: 0.6 },
            accuracy: 0.6,
            accuracy_ci: Interval { lo: 0.5, hi: 0.7 },
            found: 0.8,
            time_per_query_s: 0.05,
            peak_memory_bytes: 163_430_400,
            train_seconds: 10.0,
            queries: 12,
            records: 36,
        };
        RunRecords {
            tables: Tables {
                table1: vec![row1("ours"), row1("lseg")],
                table2: vec![Table2Row {
                    engine: None,
                    method: "ours".into(),
                    success_rate: 0.8,
                    success_ci: Interval { lo: 0.7, hi: 0.9 },
                    success_ci_wilson: Interval { lo: 0.7, hi: 0.9 },
                    trials: 30,
                    successes: 24,
                    failures: BTreeMap::new(),
                    filter_trials: 30,
                    filter_none_passed: 3,
                    filter_executed_passed: 25,
                }],
                table3: vec![Table3Row {
                    method: "ours-update".into(),
                    viewpoints: 5,
                    peak_memory_bytes: 100 << 20,
                    time_s: 10.0,
                    psnr_db: Some(30.0),
                    depth_error_m: None,
                    moved_object_iou: Some(0.7),
                    second_grasp_success: None,
                    second_grasp_trials: 0,
                    scenes: 1,
                }],
            },
            query_records,
            method_costs: Vec::new(),
            trial_records,
            update_records,
        }
    }

    fn verdicts(c: &Comparison) -> Vec<(String, String, Verdict)> {
        c.deltas
            .iter()
            .filter(|d| d.verdict != Verdict::Unchanged)
            .map(|d| (d.method.clone(), d.metric.clone(), d.verdict))
            .collect()
    }

    #[test]
    fn identical_runs_pass_in_both_modes() {
        let r = run();
        for mode in [Mode::Paired, Mode::Exact] {
            let cfg = CompareConfig {
                mode,
                ..CompareConfig::default()
            };
            let c = compare(&r, &r, &cfg).unwrap();
            // Table I: 2 methods x (miou, accuracy, time, memory); Table II: 1; Table III:
            // time, memory, psnr, moved-object IoU.
            assert_eq!(c.deltas.len(), 8 + 1 + 4, "{}", c.report());
            assert!(c.regressions().is_empty(), "{}", c.report());
            assert!(c.unmatched.is_empty());
            let miou = &c.deltas[0];
            assert_eq!(miou.pairs, 36);
            assert_eq!(miou.difference, Some(0.0));
            assert_eq!(miou.ci, Some(Interval { lo: 0.0, hi: 0.0 }));
        }
    }

    #[test]
    fn a_planted_iou_drop_on_one_method_is_a_paired_regression() {
        let base = run();
        let mut now = base.clone();
        for r in now.query_records.iter_mut().filter(|r| r.method == "ours") {
            r.iou -= 0.05;
        }
        let c = compare(&base, &now, &CompareConfig::default()).unwrap();
        assert_eq!(
            verdicts(&c),
            [("ours".into(), "miou".into(), Verdict::Regressed)],
            "{}",
            c.report()
        );
        let d = &c.deltas[0];
        assert!((d.difference.unwrap() + 0.05).abs() < 1e-12);
        let ci = d.ci.unwrap();
        assert!((ci.lo + 0.05).abs() < 1e-12 && (ci.hi + 0.05).abs() < 1e-12);
        assert_eq!(c.regressions(), ["table1 ours miou"]);
        // Paired: the same drop is far inside the spread of the IoUs across queries
        // (0.3..0.7), which an unpaired CI would have to swallow.
    }

    #[test]
    fn a_drop_smaller_than_the_minimal_effect_is_not_a_regression() {
        let base = run();
        let mut now = base.clone();
        for r in now.query_records.iter_mut().filter(|r| r.method == "ours") {
            r.iou -= 0.01;
        }
        let c = compare(&base, &now, &CompareConfig::default()).unwrap();
        assert!(c.regressions().is_empty(), "{}", c.report());
        // The same values are a regression in exact mode, each record's iou named.
        let cfg = CompareConfig {
            mode: Mode::Exact,
            ..CompareConfig::default()
        };
        let c = compare(&base, &now, &cfg).unwrap();
        // 36 records and the unchanged rows (the test edits records only).
        assert_eq!(c.exact_differences, 36, "{}", c.report());
        assert_eq!(c.exact_examples[0].field, "iou");
        assert_eq!(c.regressions(), ["36 values differ (--exact)"]);
    }

    #[test]
    fn noisy_differences_need_a_ci_beyond_the_effect() {
        let base = run();
        let mut now = base.clone();
        // Half the queries lose 0.1, half gain 0.06: mean -0.02, CI straddles 0.
        for r in now.query_records.iter_mut().filter(|r| r.method == "ours") {
            r.iou += if r.query.ends_with(['0', '2']) {
                -0.1
            } else {
                0.06
            };
        }
        let c = compare(&base, &now, &CompareConfig::default()).unwrap();
        let d = &c.deltas[0];
        let ci = d.ci.unwrap();
        assert!(ci.lo < -0.02 && ci.hi > 0.0, "{ci:?}");
        assert_eq!(d.verdict, Verdict::Unchanged);
        // Trials: 30 pairs; every success of objects 0..5 lost is a regression.
        let mut now = base.clone();
        for t in now
            .trial_records
            .iter_mut()
            .filter(|t| t.target_instance < 5)
        {
            t.success = false;
        }
        let c = compare(&base, &now, &CompareConfig::default()).unwrap();
        assert_eq!(
            verdicts(&c),
            [("ours".into(), "success_rate".into(), Verdict::Regressed)],
            "{}",
            c.report()
        );
    }

    #[test]
    fn unmatched_records_are_reported_and_missing_ones_regress() {
        let base = run();
        let mut now = base.clone();
        now.query_records
            .retain(|r| !(r.method == "lseg" && r.scene == "s2"));
        now.trial_records.push(trial("ours", 99, 0, true));
        let c = compare(&base, &now, &CompareConfig::default()).unwrap();
        assert_eq!(c.unmatched.len(), 2, "{}", c.report());
        let u = &c.unmatched[0];
        assert_eq!(
            (u.table.as_str(), u.only_in_baseline, u.only_in_new),
            ("table1", 12, 0)
        );
        assert_eq!(u.baseline_examples.len(), EXAMPLES);
        assert!(u.baseline_examples[0].starts_with("(s2, lseg, "), "{u:?}");
        assert_eq!(
            (c.unmatched[1].only_in_baseline, c.unmatched[1].only_in_new),
            (0, 1)
        );
        assert_eq!(
            c.regressions(),
            ["table1 records missing from the new run: 12"]
        );
        let report = c.report();
        assert!(
            report.contains("table1: 12 only in the baseline (e.g. (s2, lseg, "),
            "{report}"
        );
        // Exact mode: a new-only record differs too.
        let cfg = CompareConfig {
            mode: Mode::Exact,
            ..CompareConfig::default()
        };
        assert_eq!(compare(&base, &now, &cfg).unwrap().regressions().len(), 2);
    }

    #[test]
    fn duplicate_keys_are_refused() {
        let base = run();
        let mut now = base.clone();
        now.query_records.push(now.query_records[0].clone());
        let e = compare(&base, &now, &CompareConfig::default()).unwrap_err();
        assert!(
            e.to_string()
                .contains("two table1 records have the key (s0, ours, \"q0\", view 0)"),
            "{e}"
        );
    }

    #[test]
    fn a_sub_millisecond_time_that_grows_by_less_than_the_floor_is_not_a_regression() {
        let mut base = run();
        base.tables.table1[0].time_per_query_s = 0.0004;
        let mut now = base.clone();
        // +75 %, but only 0.3 ms: within the 10 ms floor.
        now.tables.table1[0].time_per_query_s = 0.0007;
        let c = compare(&base, &now, &CompareConfig::default()).unwrap();
        assert!(c.regressions().is_empty(), "{}", c.report());
        assert!(
            c.report().contains("tolerance +50%, at least 0.010 s"),
            "{}",
            c.report()
        );
        // Past the floor it counts.
        now.tables.table1[0].time_per_query_s = 0.0204;
        let c = compare(&base, &now, &CompareConfig::default()).unwrap();
        assert_eq!(c.regressions().len(), 1, "{}", c.report());
        // Memory has no floor: +10 % is +10 %.
        let mut now = base.clone();
        now.tables.table1[0].peak_memory_bytes = base.tables.table1[0].peak_memory_bytes * 12 / 10;
        let c = compare(&base, &now, &CompareConfig::default()).unwrap();
        assert_eq!(c.regressions().len(), 1, "{}", c.report());
    }

    #[test]
    fn times_and_memory_keep_tolerances_and_print_in_units() {
        let base = run();
        let mut now = base.clone();
        now.tables.table1[0].time_per_query_s = 0.2; // 4x slower
        now.tables.table3.clear(); // row gone
        now.update_records[0].psnr_db = None; // value gone
        let c = compare(&base, &now, &CompareConfig::default()).unwrap();
        assert_eq!(
            verdicts(&c),
            [
                ("ours".into(), "time_per_query_s".into(), Verdict::Regressed),
                ("ours-update".into(), "time_s".into(), Verdict::Missing),
                (
                    "ours-update".into(),
                    "peak_memory_bytes".into(),
                    Verdict::Missing
                ),
                ("ours-update".into(), "psnr_db".into(), Verdict::Missing),
            ],
            "{}",
            c.report()
        );
        let report = c.report();
        assert!(
            report.contains(
                "| table1 | ours | peak_memory_bytes | 0 | 155.9 MiB | 155.9 MiB | +0.0 MiB | - |"
            ),
            "{report}"
        );
        assert!(
            report.contains("| 0.050 s | 0.200 s | +0.150 s |"),
            "{report}"
        );
        assert!(
            report.contains("| table3 | ours-update | time_s | 0 | 10.000 s | - | - | - |"),
            "{report}"
        );
        assert!(!report.contains("NaN"), "{report}");
        let html = c.html("a <b>", &["note & more".into()]);
        assert!(html.contains("<title>a &lt;b&gt;</title>") && html.contains("note &amp; more"));
        assert!(html.contains("class=\"missing\""), "{html}");
    }
}
