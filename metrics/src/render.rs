//! Markdown rendering of Tables I-III: the paper's rows and columns, our numbers as
//! percentages with their CIs, and the paper's numbers beside them (labelled "paper").

use std::fmt::Write as _;

use crate::paper;
use crate::stats::Interval;
use crate::tables::{Table1Row, Table2Row, Table3Row};

fn pct(x: f64) -> String {
    format!("{:.1}", 100.0 * x)
}

fn pct_ci(x: f64, ci: &Interval) -> String {
    format!("{} [{}, {}]", pct(x), pct(ci.lo), pct(ci.hi))
}

/// Bytes as a human-readable size (binary units).
pub fn bytes(b: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut x = b as f64;
    let mut u = 0;
    while x >= 1024.0 && u + 1 < UNITS.len() {
        x /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{b} B")
    } else {
        format!("{x:.1} {}", UNITS[u])
    }
}

fn opt(x: Option<f64>, f: impl Fn(f64) -> String) -> String {
    x.map(f).unwrap_or_else(|| "—".into())
}

/// Table I as markdown (percentages; CIs are 95% cluster bootstrap over queries).
pub fn table1_markdown(rows: &[Table1Row]) -> String {
    let mut s = String::from(
        "| Method | mIoU % [95% CI] | Loc. acc. % [95% CI] | found % | s / query | train s / scene | peak memory | queries | paper mIoU | paper acc. | paper s / step | paper s / query | paper memory |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        let p = paper::table1(&r.method);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {:.3} | {:.1} | {} | {} | {} | {} | {} | {} | {} |",
            r.method,
            pct_ci(r.miou, &r.miou_ci),
            pct_ci(r.accuracy, &r.accuracy_ci),
            100.0 * r.found,
            r.time_per_query_s,
            r.train_seconds,
            bytes(r.peak_memory_bytes),
            r.queries,
            opt(p.map(|p| p.miou_pct), |x| format!("{x:.1}")),
            opt(p.map(|p| p.accuracy_pct), |x| format!("{x:.1}")),
            opt(p.and_then(|p| p.seconds_per_step), |x| format!("{x:.2}")),
            opt(p.and_then(|p| p.seconds_per_query), |x| format!("{x:.2}")),
            opt(p.and_then(|p| p.memory_gb), |x| format!("{x:.0} GB")),
        );
    }
    s
}

/// Table II as markdown (percentages; bootstrap CI over trials, Wilson interval beside it).
pub fn table2_markdown(rows: &[Table2Row]) -> String {
    let mut s = String::from(
        "| Method | success % [95% CI] | Wilson 95% | trials | failures | filter: none passed / executed passed | paper success % |\n\
         |---|---:|---:|---:|---|---:|---:|\n",
    );
    for r in rows {
        let failures = if r.failures.is_empty() {
            "—".to_owned()
        } else {
            r.failures
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let _ = writeln!(
            s,
            "| {} | {} | [{}, {}] | {} | {} | {} | {} |",
            crate::records::row_label(&r.method, r.engine.as_deref()),
            pct_ci(r.success_rate, &r.success_ci),
            pct(r.success_ci_wilson.lo),
            pct(r.success_ci_wilson.hi),
            r.trials,
            failures,
            if r.filter_trials == 0 {
                "—".to_owned()
            } else {
                format!(
                    "{} / {} of {}",
                    r.filter_none_passed, r.filter_executed_passed, r.filter_trials
                )
            },
            opt(paper::table2(&r.method), |x| format!("{x:.1}")),
        );
    }
    s
}

/// Table III as markdown.
pub fn table3_markdown(rows: &[Table3Row]) -> String {
    let mut s = String::from(
        "| Method | viewpoints | peak memory | time s | PSNR dB | depth err. mm | moved-object IoU % | second grasp % | paper viewpoints | paper memory | paper time |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        let p = paper::table3(&r.method);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {} | {} | {} | {} | {} | {} | {} |",
            r.method,
            r.viewpoints,
            bytes(r.peak_memory_bytes),
            r.time_s,
            opt(r.psnr_db, |x| format!("{x:.2}")),
            opt(r.depth_error_m, |x| format!("{:.1}", 1000.0 * x)),
            opt(r.moved_object_iou, pct),
            match r.second_grasp_success {
                Some(x) => format!("{} ({} trials)", pct(x), r.second_grasp_trials),
                None => "—".into(),
            },
            opt(p.map(|p| f64::from(p.viewpoints)), |x| format!("{x:.0}")),
            opt(p.map(|p| p.memory_gb), |x| format!("{x:.0} GB")),
            opt(p.map(|p| p.time_min), |x| format!("{x:.0} min")),
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    #[test]
    fn tables_show_percentages_and_paper_numbers() {
        let ci = Interval { lo: 0.5, hi: 0.7 };
        let t1 = table1_markdown(&[Table1Row {
            method: "ours".into(),
            miou: 0.6,
            miou_ci: ci,
            accuracy: 0.875,
            accuracy_ci: ci,
            found: 0.9,
            time_per_query_s: 0.05,
            peak_memory_bytes: 3 << 30,
            train_seconds: 40.0,
            queries: 10,
            records: 60,
        }]);
        assert!(
            t1.contains("| ours | 60.0 [50.0, 70.0] | 87.5 [50.0, 70.0] | 90.0 | 0.050 |"),
            "{t1}"
        );
        assert!(
            t1.contains("3.0 GiB") && t1.contains("| 58.2 | 87.5 | 0.19 | 0.22 | 6 GB |"),
            "{t1}"
        );
        let t2 = table2_markdown(&[Table2Row {
            engine: None,
            method: "lseg+depth".into(),
            success_rate: 0.25,
            success_ci: ci,
            success_ci_wilson: ci,
            trials: 4,
            successes: 1,
            failures: BTreeMap::from([("missed".to_owned(), 2), ("slipped".to_owned(), 1)]),
            filter_trials: 0,
            filter_none_passed: 0,
            filter_executed_passed: 0,
        }]);
        assert!(
            t2.contains("| 4 | missed 2, slipped 1 | — | 26.7 |"),
            "{t2}"
        );
        let t2 = table2_markdown(&[Table2Row {
            engine: None,
            method: "ours".into(),
            success_rate: 0.5,
            success_ci: ci,
            success_ci_wilson: ci,
            trials: 4,
            successes: 2,
            failures: BTreeMap::new(),
            filter_trials: 4,
            filter_none_passed: 1,
            filter_executed_passed: 2,
        }]);
        assert!(t2.contains("| 1 / 2 of 4 | 85.0 |"), "{t2}");
        let t3 = table3_markdown(&[Table3Row {
            method: "ours-update".into(),
            viewpoints: 5,
            peak_memory_bytes: 1024,
            time_s: 12.0,
            psnr_db: Some(30.0),
            depth_error_m: None,
            moved_object_iou: Some(0.8),
            second_grasp_success: None,
            second_grasp_trials: 0,
            scenes: 1,
        }]);
        assert!(
            t3.contains(
                "| ours-update | 5 | 1.0 KiB | 12.0 | 30.00 | — | 80.0 | — | 5 | 4 GB | 1 min |"
            ),
            "{t3}"
        );
    }
}
