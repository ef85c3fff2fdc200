//! Regression comparison of two runs' tables.
//!
//! Per metric: the baseline value, the new value, their difference, whether the new value
//! lies outside the baseline's 95% CI, and a verdict. Rates with a CI (Table I mIoU and
//! accuracy, Table II success) regress when the new value is below the baseline CI; they
//! improve when above it. Metrics without a CI use documented tolerances
//! ([`Tolerances`]): times and memory regress when they grow by more than a relative
//! tolerance; Table III quality columns by more than an absolute one. A method row of the
//! baseline missing from the new run is a regression.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::stats::Interval;
use crate::tables::{Table3Row, Tables};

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
    /// Within the CI or tolerance.
    Unchanged,
    /// Better beyond the CI or tolerance.
    Improved,
    /// Worse beyond the CI or tolerance.
    Regressed,
    /// In the baseline, absent from the new run.
    Missing,
}

/// Tolerances of metrics without a confidence interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Tolerances {
    /// Relative growth of a time allowed before it regresses (default: 0.5, i.e. +50%;
    /// wall times vary with the machine and its load).
    pub time_relative: f64,
    /// Relative growth of a peak memory allowed (default: 0.1).
    pub memory_relative: f64,
    /// Absolute drop of a rate without CI (Table III IoU, second-grasp success) allowed
    /// (default: 0.05).
    pub rate_absolute: f64,
    /// Absolute drop of PSNR allowed (dB, default: 0.5).
    pub psnr_db_absolute: f64,
    /// Relative growth of the depth error allowed (default: 0.25).
    pub depth_error_relative: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Self {
            time_relative: 0.5,
            memory_relative: 0.1,
            rate_absolute: 0.05,
            psnr_db_absolute: 0.5,
            depth_error_relative: 0.25,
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
    /// Baseline value.
    pub baseline: f64,
    /// New value (NaN when missing).
    pub now: f64,
    /// `now - baseline`.
    pub difference: f64,
    /// The baseline's CI, for metrics that have one.
    pub baseline_ci: Option<Interval>,
    /// Whether `now` lies outside the baseline CI (or beyond the tolerance).
    pub outside: bool,
    /// The verdict.
    pub verdict: Verdict,
}

/// The whole comparison.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// Every compared metric, in table, baseline row and metric order.
    pub deltas: Vec<MetricDelta>,
}

impl Comparison {
    /// The regressions (verdict `Regressed` or `Missing`).
    pub fn regressions(&self) -> Vec<&MetricDelta> {
        self.deltas
            .iter()
            .filter(|d| matches!(d.verdict, Verdict::Regressed | Verdict::Missing))
            .collect()
    }

    /// A plain-text report: one markdown table row per metric, then a summary line.
    pub fn report(&self) -> String {
        let mut s = String::from(
            "| table | method | metric | baseline | now | difference | baseline CI | outside | verdict |\n\
             |---|---|---|---:|---:|---:|---|---|---|\n",
        );
        for d in &self.deltas {
            let ci = d
                .baseline_ci
                .map(|c| format!("[{:.4}, {:.4}]", c.lo, c.hi))
                .unwrap_or_else(|| "tolerance".into());
            let _ = writeln!(
                s,
                "| {} | {} | {} | {:.4} | {:.4} | {:+.4} | {} | {} | {:?} |",
                d.table,
                d.method,
                d.metric,
                d.baseline,
                d.now,
                d.difference,
                ci,
                d.outside,
                d.verdict
            );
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
}

/// Reads an optional Table III column.
type Getter = fn(&Table3Row) -> Option<f64>;

/// How a metric is judged.
enum Rule {
    Ci(Interval),
    Relative(f64),
    Absolute(f64),
}

fn judge(
    table: &str,
    method: &str,
    metric: &str,
    baseline: f64,
    now: Option<f64>,
    better: Better,
    rule: Rule,
) -> MetricDelta {
    let Some(now) = now else {
        return MetricDelta {
            table: table.into(),
            method: method.into(),
            metric: metric.into(),
            baseline,
            now: f64::NAN,
            difference: f64::NAN,
            baseline_ci: None,
            outside: true,
            verdict: Verdict::Missing,
        };
    };
    let (lo, hi, ci) = match rule {
        Rule::Ci(ci) => (ci.lo, ci.hi, Some(ci)),
        Rule::Relative(r) => (baseline * (1.0 - r), baseline * (1.0 + r), None),
        Rule::Absolute(a) => (baseline - a, baseline + a, None),
    };
    let (worse, improved) = match better {
        Better::Higher => (now < lo, now > hi),
        Better::Lower => (now > hi, now < lo),
    };
    MetricDelta {
        table: table.into(),
        method: method.into(),
        metric: metric.into(),
        baseline,
        now,
        difference: now - baseline,
        baseline_ci: ci,
        outside: worse || improved || now.is_nan(),
        verdict: if worse || now.is_nan() {
            Verdict::Regressed
        } else if improved {
            Verdict::Improved
        } else {
            Verdict::Unchanged
        },
    }
}

/// Compares a new run's tables against a baseline's.
pub fn compare(baseline: &Tables, now: &Tables, tol: &Tolerances) -> Comparison {
    let mut deltas = Vec::new();
    for b in &baseline.table1 {
        let n = now.table1.iter().find(|r| r.method == b.method);
        let m = b.method.as_str();
        deltas.push(judge(
            "table1",
            m,
            "miou",
            b.miou,
            n.map(|r| r.miou),
            Better::Higher,
            Rule::Ci(b.miou_ci),
        ));
        deltas.push(judge(
            "table1",
            m,
            "accuracy",
            b.accuracy,
            n.map(|r| r.accuracy),
            Better::Higher,
            Rule::Ci(b.accuracy_ci),
        ));
        deltas.push(judge(
            "table1",
            m,
            "time_per_query_s",
            b.time_per_query_s,
            n.map(|r| r.time_per_query_s),
            Better::Lower,
            Rule::Relative(tol.time_relative),
        ));
        deltas.push(judge(
            "table1",
            m,
            "peak_memory_bytes",
            b.peak_memory_bytes as f64,
            n.map(|r| r.peak_memory_bytes as f64),
            Better::Lower,
            Rule::Relative(tol.memory_relative),
        ));
    }
    for b in &baseline.table2 {
        let n = now.table2.iter().find(|r| r.method == b.method);
        deltas.push(judge(
            "table2",
            &b.method,
            "success_rate",
            b.success_rate,
            n.map(|r| r.success_rate),
            Better::Higher,
            Rule::Ci(b.success_ci),
        ));
    }
    for b in &baseline.table3 {
        let n = now.table3.iter().find(|r| r.method == b.method);
        let m = b.method.as_str();
        deltas.push(judge(
            "table3",
            m,
            "time_s",
            b.time_s,
            n.map(|r| r.time_s),
            Better::Lower,
            Rule::Relative(tol.time_relative),
        ));
        deltas.push(judge(
            "table3",
            m,
            "peak_memory_bytes",
            b.peak_memory_bytes as f64,
            n.map(|r| r.peak_memory_bytes as f64),
            Better::Lower,
            Rule::Relative(tol.memory_relative),
        ));
        let optional: [(&str, Getter, Better, Rule); 4] = [
            (
                "psnr_db",
                |r| r.psnr_db,
                Better::Higher,
                Rule::Absolute(tol.psnr_db_absolute),
            ),
            (
                "depth_error_m",
                |r| r.depth_error_m,
                Better::Lower,
                Rule::Relative(tol.depth_error_relative),
            ),
            (
                "moved_object_iou",
                |r| r.moved_object_iou,
                Better::Higher,
                Rule::Absolute(tol.rate_absolute),
            ),
            (
                "second_grasp_success",
                |r| r.second_grasp_success,
                Better::Higher,
                Rule::Absolute(tol.rate_absolute),
            ),
        ];
        for (metric, get, better, rule) in optional {
            if let Some(base) = get(b) {
                deltas.push(judge(
                    "table3",
                    m,
                    metric,
                    base,
                    n.and_then(get),
                    better,
                    rule,
                ));
            }
        }
    }
    Comparison { deltas }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tables::{Table1Row, Table2Row};
    use std::collections::BTreeMap;

    fn tables() -> Tables {
        Tables {
            table1: vec![Table1Row {
                method: "ours".into(),
                miou: 0.6,
                miou_ci: Interval { lo: 0.55, hi: 0.65 },
                accuracy: 0.8,
                accuracy_ci: Interval { lo: 0.7, hi: 0.9 },
                time_per_query_s: 0.05,
                peak_memory_bytes: 1000,
                train_seconds: 10.0,
                queries: 10,
                records: 60,
            }],
            table2: vec![Table2Row {
                method: "ours".into(),
                success_rate: 0.8,
                success_ci: Interval { lo: 0.7, hi: 0.9 },
                success_ci_wilson: Interval { lo: 0.7, hi: 0.9 },
                trials: 30,
                successes: 24,
                failures: BTreeMap::new(),
            }],
            table3: vec![Table3Row {
                method: "ours-update".into(),
                viewpoints: 5,
                peak_memory_bytes: 100,
                time_s: 10.0,
                psnr_db: Some(30.0),
                depth_error_m: None,
                moved_object_iou: Some(0.7),
                second_grasp_success: None,
                second_grasp_trials: 0,
                scenes: 1,
            }],
        }
    }

    #[test]
    fn identical_tables_pass() {
        let t = tables();
        let c = compare(&t, &t, &Tolerances::default());
        assert_eq!(c.deltas.len(), 4 + 1 + 4);
        assert!(c.regressions().is_empty(), "{}", c.report());
        assert!(c.report().contains("0 regressions"));
    }

    #[test]
    fn injected_regressions_are_flagged() {
        let base = tables();
        let mut now = base.clone();
        now.table1[0].miou = 0.5; // below the CI
        now.table1[0].accuracy = 0.85; // inside the CI
        now.table1[0].time_per_query_s = 0.2; // 4x slower
        now.table2[0].success_rate = 0.95; // better
        now.table3[0].psnr_db = None;
        let c = compare(&base, &now, &Tolerances::default());
        let bad: Vec<(&str, Verdict)> = c
            .regressions()
            .iter()
            .map(|d| (d.metric.as_str(), d.verdict))
            .collect();
        assert_eq!(
            bad,
            [
                ("miou", Verdict::Regressed),
                ("time_per_query_s", Verdict::Regressed),
                ("psnr_db", Verdict::Missing)
            ]
        );
        let success = c.deltas.iter().find(|d| d.table == "table2").unwrap();
        assert_eq!(success.verdict, Verdict::Improved);
        assert!(success.outside);
        let miou = &c.deltas[0];
        assert!((miou.difference + 0.1).abs() < 1e-12 && miou.outside);
        let mut gone = base.clone();
        gone.table1.clear();
        let c = compare(&base, &gone, &Tolerances::default());
        assert_eq!(c.regressions().len(), 4);
    }
}
