//! The end-of-run summary `bench run` prints on stdout (progress and notes stay on stderr):
//! the headline rows of Tables I-III with their 95% CIs, whether every field converged, the
//! failures with their reasons, and where the report is.

use std::fmt::Write as _;
use std::path::Path;

use crate::results::RunResults;

/// A percentage with its CI: `88.3 [81.9, 93.1]`.
fn pct_ci(v: f64, ci: metrics::Interval) -> String {
    format!(
        "{:5.1} [{:.1}, {:.1}]",
        100.0 * v,
        100.0 * ci.lo,
        100.0 * ci.hi
    )
}

/// Width of a table's method column: its longest label, at least the header's.
fn method_width(labels: impl Iterator<Item = usize>) -> usize {
    labels.fold("method".len(), usize::max)
}

/// Minutes and seconds.
fn duration(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    if s >= 60 {
        format!("{} min {:02} s", s / 60, s % 60)
    } else {
        format!("{s} s")
    }
}

/// The summary of a finished run in `out` (`computed` and `resumed` scene counts of this
/// invocation).
pub fn run_summary(r: &RunResults, out: &Path, computed: usize, resumed: usize) -> String {
    let mut s = format!(
        "ggbench run: preset {}, seed {}, {} scene{} ({computed} computed, {resumed} resumed), \
         {} of scene work\n",
        r.preset,
        r.seed,
        r.scenes.len(),
        if r.scenes.len() == 1 { "" } else { "s" },
        duration(r.timings.total_seconds),
    );
    if !r.table1.is_empty() {
        let w = method_width(r.table1.iter().map(|x| x.method.len()));
        let _ = writeln!(
            s,
            "\nTable I: localisation\n  {:w$}  {:<20}  {:<20}  found %",
            "method", "mIoU % [95% CI]", "loc. acc. % [95% CI]"
        );
        for row in &r.table1 {
            let _ = writeln!(
                s,
                "  {:w$}  {:<20}  {:<20}  {:5.1}",
                row.method,
                pct_ci(row.miou, row.miou_ci),
                pct_ci(row.accuracy, row.accuracy_ci),
                100.0 * row.found,
            );
        }
    }
    if !r.table2.is_empty() {
        let label = |row: &metrics::Table2Row| {
            metrics::records::row_label(&row.method, row.engine.as_deref())
        };
        let w = method_width(r.table2.iter().map(|x| label(x).len()));
        let _ = writeln!(
            s,
            "\nTable II: grasping\n  {:w$}  {:<20}  successes",
            "method", "success % [95% CI]"
        );
        for row in &r.table2 {
            let _ = writeln!(
                s,
                "  {:w$}  {:<20}  {}/{}",
                label(row),
                pct_ci(row.success_rate, row.success_ci),
                row.successes,
                row.trials,
            );
        }
    }
    if !r.table3.is_empty() {
        let w = method_width(r.table3.iter().map(|x| x.method.len()));
        let _ = writeln!(
            s,
            "\nTable III: scene update\n  {:w$}  moved-object IoU %  2nd grasp  time s",
            "method"
        );
        for row in &r.table3 {
            let iou = row
                .moved_object_iou
                .map_or_else(|| "-".to_owned(), |v| format!("{:.1}", 100.0 * v));
            let second = row.second_grasp_success.map_or_else(
                || "-".to_owned(),
                |v| {
                    format!(
                        "{}/{}",
                        (v * f64::from(row.second_grasp_trials)).round(),
                        row.second_grasp_trials
                    )
                },
            );
            let _ = writeln!(
                s,
                "  {:w$}  {iou:>18}  {second:>9}  {:6.1}",
                row.method, row.time_s,
            );
        }
    }
    let fields = r.unconverged_fields();
    let trained = r
        .detail
        .method_costs
        .iter()
        .filter(|c| c.training.is_some())
        .count();
    if trained > 0 {
        if fields.is_empty() {
            let _ = writeln!(
                s,
                "\nFields: every training converged ({trained} trained fields over scenes and methods)."
            );
        } else {
            let _ = writeln!(
                s,
                "\nFields: {} training(s) stopped at their maximum WITHOUT converging:",
                fields.len()
            );
            for (scene, method, what) in &fields {
                let _ = writeln!(s, "  {scene} {method} {what}");
            }
        }
    }
    for n in &r.backend_notes {
        let _ = writeln!(s, "Rasterizer device: {} {}: {}", n.scene, n.stage, n.note);
    }
    if r.failures.is_empty() {
        s += "Failures: none.\n";
    } else {
        let _ = writeln!(s, "Failures: {}", r.failures.len());
        for f in &r.failures {
            let _ = writeln!(
                s,
                "  {} {}{}: {}",
                f.scene,
                f.stage,
                f.method
                    .as_deref()
                    .map(|m| format!(" {m}"))
                    .unwrap_or_default(),
                f.reason
            );
        }
    }
    let report = out.join(crate::run::REPORT_FILE);
    let shown = std::path::absolute(&report).unwrap_or(report);
    let _ = writeln!(s, "Report: {}", shown.display());
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn baseline(name: &str) -> RunResults {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../results/baselines")
            .join(name);
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
    }

    #[test]
    fn the_summary_has_every_table_row_with_its_ci_and_the_report_path() {
        let r = baseline("quick.json");
        let s = run_summary(&r, Path::new("/tmp/run-x"), 3, 0);
        println!("{s}");
        assert!(
            s.starts_with("ggbench run: preset quick, seed 0, 3 scenes (3 computed, 0 resumed)")
        );
        for row in &r.table1 {
            let line = format!(
                "  {:w$}  {}",
                row.method,
                pct_ci(row.miou, row.miou_ci),
                w = 22
            );
            assert!(s.contains(line.trim_end()), "{line:?} not in\n{s}");
        }
        for row in &r.table2 {
            assert!(
                s.contains(&format!("{}/{}", row.successes, row.trials)),
                "{s}"
            );
        }
        for row in &r.table3 {
            assert!(s.contains(&format!("  {}", row.method)), "{s}");
        }
        assert!(s.contains("Fields: every training converged"), "{s}");
        assert!(s.contains("Failures: none."), "{s}");
        assert!(
            s.trim_end().ends_with("Report: /tmp/run-x/report.html"),
            "{s}"
        );
    }

    #[test]
    fn unconverged_fields_and_failures_are_listed_by_name() {
        let mut r = baseline("smoke.json");
        let cost = r
            .detail
            .method_costs
            .iter_mut()
            .find(|c| c.training.is_some())
            .unwrap();
        let method = cost.method.clone();
        cost.training
            .as_mut()
            .unwrap()
            .features
            .as_mut()
            .unwrap()
            .converged = false;
        r.failures.push(metrics::SceneFailure {
            scene: "smoke-00".into(),
            stage: "table3".into(),
            method: None,
            reason: "nothing was moved".into(),
        });
        let s = run_summary(&r, Path::new("out"), 0, 1);
        assert!(
            s.contains("1 training(s) stopped at their maximum WITHOUT converging"),
            "{s}"
        );
        assert!(s.contains(&format!("  smoke-00 {method} features")), "{s}");
        assert!(
            s.contains("Failures: 1\n  smoke-00 table3: nothing was moved"),
            "{s}"
        );
    }
}
