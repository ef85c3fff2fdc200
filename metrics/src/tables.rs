//! Aggregation of per-scene records into the rows of Tables I-III (the DESIGN schema).
//!
//! Rows follow a given method order; methods with records but not in the order come after,
//! sorted by id. Methods in the order without records get no row.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::MetricsError;
use crate::records::{FilterUse, MethodCost, QueryRecord, TrialRecord, UpdateRecord};
use crate::stats::{
    BootstrapConfig, Cluster, Interval, cluster_bootstrap_ci, mean, wilson_interval,
};

/// A row of Table I (open-vocabulary localisation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table1Row {
    /// Method id.
    pub method: String,
    /// Mean IoU over every (query, eval view) record, in \[0, 1\].
    pub miou: f64,
    /// 95% cluster bootstrap CI of `miou` over queries.
    pub miou_ci: Interval,
    /// Localisation accuracy: fraction of records whose top pixel hits the object, in \[0, 1\].
    pub accuracy: f64,
    /// 95% cluster bootstrap CI of `accuracy` over queries.
    pub accuracy_ci: Interval,
    /// Found share: fraction of records where some target pixel reaches the relevance
    /// threshold (the predicted mask touches the target), in \[0, 1\].
    #[serde(default)]
    pub found: f64,
    /// Mean wall time per query (s).
    pub time_per_query_s: f64,
    /// Largest peak memory over scenes (bytes; 0 without cost records).
    pub peak_memory_bytes: u64,
    /// Mean training wall time per scene (s; 0 without cost records).
    pub train_seconds: f64,
    /// Distinct (scene, query) pairs.
    pub queries: u32,
    /// Records (query x eval view).
    pub records: u32,
}

/// A row of Table II (grasp success).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table2Row {
    /// Method id.
    pub method: String,
    /// The physics engine of the row's trials, when the run recorded one (`--physics
    /// mujoco|both`; see [`TrialRecord::engine`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engine: Option<String>,
    /// Fraction of successful trials, in \[0, 1\].
    pub success_rate: f64,
    /// 95% percentile bootstrap CI of `success_rate` over trials.
    pub success_ci: Interval,
    /// 95% Wilson score interval of `success_rate` (the closed-form alternative).
    pub success_ci_wilson: Interval,
    /// Trials.
    pub trials: u32,
    /// Successful trials.
    pub successes: u32,
    /// Failed trials per reason (sorted by reason).
    pub failures: BTreeMap<String, u32>,
    /// Trials whose proposals the normal filter ordered (0 for methods without it).
    #[serde(default)]
    pub filter_trials: u32,
    /// Of those, trials where no proposal passed the filter (the score-order fallback).
    #[serde(default)]
    pub filter_none_passed: u32,
    /// Of those, trials whose executed grasp passed the filter.
    #[serde(default)]
    pub filter_executed_passed: u32,
}

/// A row of Table III (scene update against full rebuilds).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table3Row {
    /// Method id (`ours-full`, `ours-update`, `lerf-full`).
    pub method: String,
    /// Views used (the largest over scenes).
    pub viewpoints: u32,
    /// Largest peak memory over scenes (bytes).
    pub peak_memory_bytes: u64,
    /// Mean wall time over scenes (s).
    pub time_s: f64,
    /// Mean PSNR of the eval-view renders (dB), over scenes that measured it.
    pub psnr_db: Option<f64>,
    /// Mean absolute depth error (m), over scenes that measured it.
    pub depth_error_m: Option<f64>,
    /// Mean IoU of the moved object, in \[0, 1\], over scenes that measured it.
    pub moved_object_iou: Option<f64>,
    /// Success rate of the second grasp (after the update), in \[0, 1\], if tried.
    pub second_grasp_success: Option<f64>,
    /// Second grasps tried.
    pub second_grasp_trials: u32,
    /// Records (scenes).
    pub scenes: u32,
}

/// The three tables, as in `results.json` (`table1`, `table2`, `table3`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Tables {
    /// Table I rows.
    #[serde(default)]
    pub table1: Vec<Table1Row>,
    /// Table II rows.
    #[serde(default)]
    pub table2: Vec<Table2Row>,
    /// Table III rows.
    #[serde(default)]
    pub table3: Vec<Table3Row>,
}

/// Method ids in row order: `order` first (those present), then the rest sorted.
pub fn ordered_methods<'a>(
    present: impl IntoIterator<Item = &'a str>,
    order: &[String],
) -> Vec<String> {
    let present: BTreeSet<&str> = present.into_iter().collect();
    let mut out: Vec<String> = order
        .iter()
        .filter(|m| present.contains(m.as_str()))
        .cloned()
        .collect();
    let mut seen: BTreeSet<String> = out.iter().cloned().collect();
    for m in present {
        if seen.insert(m.to_owned()) {
            out.push(m.to_owned());
        }
    }
    out
}

fn check_finite(x: f64, what: &'static str) -> Result<(), MetricsError> {
    if x.is_finite() {
        Ok(())
    } else {
        Err(MetricsError::NotFinite(what))
    }
}

/// Table I rows from query records and cost records.
pub fn table1(
    records: &[QueryRecord],
    costs: &[MethodCost],
    order: &[String],
    cfg: &BootstrapConfig,
) -> Result<Vec<Table1Row>, MetricsError> {
    let methods = ordered_methods(records.iter().map(|r| r.method.as_str()), order);
    let mut rows = Vec::with_capacity(methods.len());
    for method in methods {
        // (scene, query) -> (iou sum, hit sum, count)
        let mut groups: BTreeMap<(&str, &str), (f64, f64, f64)> = BTreeMap::new();
        let mut seconds = Vec::new();
        let mut found = 0u32;
        for r in records.iter().filter(|r| r.method == method) {
            check_finite(r.iou, "query record iou")?;
            check_finite(r.query_seconds, "query record query_seconds")?;
            let g = groups.entry((&r.scene, &r.query)).or_default();
            g.0 += r.iou;
            g.1 += f64::from(u8::from(r.hit));
            g.2 += 1.0;
            found += u32::from(r.found);
            seconds.push(r.query_seconds);
        }
        let iou: Vec<Cluster> = groups
            .values()
            .map(|g| Cluster {
                sum: g.0,
                count: g.2,
            })
            .collect();
        let hit: Vec<Cluster> = groups
            .values()
            .map(|g| Cluster {
                sum: g.1,
                count: g.2,
            })
            .collect();
        let n: f64 = groups.values().map(|g| g.2).sum();
        let method_costs: Vec<&MethodCost> = costs.iter().filter(|c| c.method == method).collect();
        let train: Vec<f64> = method_costs.iter().map(|c| c.train_seconds).collect();
        rows.push(Table1Row {
            miou: iou.iter().map(|c| c.sum).sum::<f64>() / n,
            miou_ci: cluster_bootstrap_ci(&iou, cfg, &format!("table1/miou/{method}"))?,
            accuracy: hit.iter().map(|c| c.sum).sum::<f64>() / n,
            accuracy_ci: cluster_bootstrap_ci(&hit, cfg, &format!("table1/accuracy/{method}"))?,
            found: f64::from(found) / n,
            time_per_query_s: mean(&seconds).unwrap_or(0.0),
            peak_memory_bytes: method_costs
                .iter()
                .map(|c| c.peak_memory_bytes)
                .max()
                .unwrap_or(0),
            train_seconds: mean(&train).unwrap_or(0.0),
            queries: groups.len() as u32,
            records: seconds.len() as u32,
            method,
        });
    }
    Ok(rows)
}

/// Table II rows from trial records.
pub fn table2(
    trials: &[TrialRecord],
    order: &[String],
    cfg: &BootstrapConfig,
) -> Result<Vec<Table2Row>, MetricsError> {
    let methods = ordered_methods(trials.iter().map(|r| r.method.as_str()), order);
    let mut rows = Vec::with_capacity(methods.len());
    // Per method, one row per engine recorded (rapier, the reference engine, first, then the
    // others by name), or one row when the records carry no engine.
    let groups = methods.into_iter().flat_map(|method| {
        let engines: BTreeSet<(bool, Option<String>)> = trials
            .iter()
            .filter(|t| t.method == method)
            .map(|t| {
                let reference = t.engine.as_deref() == Some(crate::agreement::REFERENCE_ENGINE);
                (!reference, t.engine.clone())
            })
            .collect();
        engines.into_iter().map(move |(_, e)| (method.clone(), e))
    });
    for (method, engine) in groups {
        let mine: Vec<&TrialRecord> = trials
            .iter()
            .filter(|t| t.method == method && t.engine == engine)
            .collect();
        let label = crate::records::row_label(&method, engine.as_deref());
        let values: Vec<f64> = mine
            .iter()
            .map(|t| f64::from(u8::from(t.success)))
            .collect();
        let successes = mine.iter().filter(|t| t.success).count() as u32;
        let n = mine.len() as u32;
        let mut failures = BTreeMap::new();
        for t in mine.iter().filter(|t| !t.success) {
            *failures.entry(t.reason.clone()).or_insert(0) += 1;
        }
        let filtered: Vec<&FilterUse> = mine
            .iter()
            .filter_map(|t| t.normal_filter.as_ref())
            .collect();
        rows.push(Table2Row {
            filter_trials: filtered.len() as u32,
            filter_none_passed: filtered.iter().filter(|f| f.passed == 0).count() as u32,
            filter_executed_passed: filtered.iter().filter(|f| f.executed_passed).count() as u32,
            success_rate: f64::from(successes) / f64::from(n),
            success_ci: crate::stats::bootstrap_mean_ci(
                &values,
                cfg,
                &format!("table2/success/{label}"),
            )?,
            success_ci_wilson: wilson_interval(successes, n, cfg.confidence)?,
            trials: n,
            successes,
            failures,
            method,
            engine,
        });
    }
    Ok(rows)
}

fn mean_some(values: impl Iterator<Item = Option<f64>>) -> Result<Option<f64>, MetricsError> {
    let v: Vec<f64> = values.flatten().collect();
    for &x in &v {
        check_finite(x, "update record quality value")?;
    }
    Ok(mean(&v))
}

/// Table III rows from update records.
pub fn table3(updates: &[UpdateRecord], order: &[String]) -> Result<Vec<Table3Row>, MetricsError> {
    let methods = ordered_methods(updates.iter().map(|r| r.method.as_str()), order);
    let mut rows = Vec::with_capacity(methods.len());
    for method in methods {
        let mine: Vec<&UpdateRecord> = updates.iter().filter(|u| u.method == method).collect();
        let times: Vec<f64> = mine.iter().map(|u| u.time_s).collect();
        for &t in &times {
            check_finite(t, "update record time_s")?;
        }
        let second: Vec<bool> = mine.iter().filter_map(|u| u.second_grasp_success).collect();
        rows.push(Table3Row {
            viewpoints: mine.iter().map(|u| u.viewpoints).max().unwrap_or(0),
            peak_memory_bytes: mine.iter().map(|u| u.peak_memory_bytes).max().unwrap_or(0),
            time_s: mean(&times).unwrap_or(0.0),
            psnr_db: mean_some(mine.iter().map(|u| u.psnr_db))?,
            depth_error_m: mean_some(mine.iter().map(|u| u.depth_error_m))?,
            moved_object_iou: mean_some(mine.iter().map(|u| u.moved_object_iou))?,
            second_grasp_success: (!second.is_empty())
                .then(|| second.iter().filter(|&&s| s).count() as f64 / second.len() as f64),
            second_grasp_trials: second.len() as u32,
            scenes: mine.len() as u32,
            method,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn q(scene: &str, method: &str, query: &str, view: u32, iou: f64, hit: bool) -> QueryRecord {
        QueryRecord {
            scene: scene.into(),
            method: method.into(),
            query: query.into(),
            target_type: query.into(),
            target_instance: 1,
            view,
            iou,
            hit,
            found: iou > 0.0,
            query_seconds: 0.1,
        }
    }

    fn t(method: &str, trial: u32, reason: &str) -> TrialRecord {
        TrialRecord {
            scene: "s".into(),
            method: method.into(),
            target_type: "mug".into(),
            target_instance: 1,
            trial,
            success: reason == "success",
            reason: reason.into(),
            lift_m: 0.1,
            seconds: 0.5,
            normal_filter: (method == "ours").then_some(FilterUse {
                proposals: 10,
                passed: trial,
                executed_passed: trial > 1,
            }),
            engine: None,
        }
    }

    #[test]
    fn table1_pools_records_and_orders_methods() {
        let recs = vec![
            q("a", "lerf", "mug", 0, 0.5, true),
            q("a", "ours", "mug", 0, 1.0, true),
            q("a", "ours", "mug", 1, 0.5, false),
            q("a", "ours", "bowl", 0, 0.0, false),
            q("b", "zeta", "bowl", 0, 0.2, true),
        ];
        let costs = vec![
            MethodCost {
                scene: "a".into(),
                method: "ours".into(),
                train_seconds: 4.0,
                peak_memory_bytes: 10,
                gaussians: 5,
                training: None,
            },
            MethodCost {
                scene: "b".into(),
                method: "ours".into(),
                train_seconds: 2.0,
                peak_memory_bytes: 30,
                gaussians: 5,
                training: None,
            },
        ];
        let order = vec!["ours".to_owned(), "lerf".to_owned(), "lseg".to_owned()];
        let rows = table1(&recs, &costs, &order, &BootstrapConfig::default()).unwrap();
        let names: Vec<&str> = rows.iter().map(|r| r.method.as_str()).collect();
        assert_eq!(names, ["ours", "lerf", "zeta"]);
        let ours = &rows[0];
        assert!((ours.miou - 0.5).abs() < 1e-12);
        assert!((ours.accuracy - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!((ours.queries, ours.records), (2, 3));
        assert_eq!(ours.peak_memory_bytes, 30);
        assert!((ours.train_seconds - 3.0).abs() < 1e-12);
        assert!(ours.miou_ci.lo <= ours.miou && ours.miou <= ours.miou_ci.hi);
        // Input order does not matter.
        let mut rev = recs.clone();
        rev.reverse();
        assert_eq!(
            rows,
            table1(&rev, &costs, &order, &BootstrapConfig::default()).unwrap()
        );
        let mut bad = recs;
        bad[0].iou = f64::NAN;
        assert!(table1(&bad, &costs, &order, &BootstrapConfig::default()).is_err());
    }

    #[test]
    fn table2_counts_failures_by_reason() {
        let trials = vec![
            t("ours", 0, "success"),
            t("ours", 1, "slipped"),
            t("ours", 2, "success"),
            t("ours", 3, "arm_collision"),
            t("ours", 4, "slipped"),
        ];
        let rows = table2(&trials, &["ours".into()], &BootstrapConfig::default()).unwrap();
        let r = &rows[0];
        assert_eq!((r.trials, r.successes), (5, 2));
        assert!((r.success_rate - 0.4).abs() < 1e-12);
        assert_eq!(r.failures["slipped"], 2);
        assert_eq!(r.failures["arm_collision"], 1);
        assert_eq!(r.failures.keys().next().unwrap(), "arm_collision");
        assert!(r.success_ci_wilson.contains(0.4) && r.success_ci.contains(0.4));
        // passed = trial: trial 0 had none passing; trials 2-4 executed a passing grasp.
        assert_eq!(
            (
                r.filter_trials,
                r.filter_none_passed,
                r.filter_executed_passed
            ),
            (5, 1, 3)
        );
    }

    #[test]
    fn table3_means_quality_over_measured_scenes() {
        let u = |scene: &str, psnr: Option<f64>, second: Option<bool>| UpdateRecord {
            scene: scene.into(),
            method: "ours-update".into(),
            viewpoints: 5,
            time_s: 2.0,
            peak_memory_bytes: 100,
            psnr_db: psnr,
            depth_error_m: None,
            moved_object_iou: Some(0.5),
            second_grasp_success: second,
            cross_check: None,
        };
        let rows = table3(
            &[
                u("a", Some(30.0), Some(true)),
                u("b", None, Some(false)),
                u("c", Some(20.0), None),
            ],
            &[],
        )
        .unwrap();
        let r = &rows[0];
        assert_eq!(r.psnr_db, Some(25.0));
        assert_eq!(r.depth_error_m, None);
        assert_eq!(r.second_grasp_success, Some(0.5));
        assert_eq!((r.second_grasp_trials, r.scenes, r.viewpoints), (2, 3, 5));
    }
}
