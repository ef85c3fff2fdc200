//! Agreement of two physics engines on the same grasp trials (`bench run --physics both`).
//!
//! A run with both engines records every Table II trial twice, once per engine, from the
//! identical plan (same proposal, same arm path, same object poses): the records share scene,
//! method, target instance and trial and differ in [`TrialRecord::engine`]. Per method,
//! [`physics_agreement`] pairs them and counts the four outcomes (both succeed, both fail,
//! only rapier, only MuJoCo), and gives Cohen's kappa of the two success labels with a
//! percentile bootstrap CI over the paired trials, and every trial where the engines disagree
//! with the failure reason of each.
//!
//! Cohen's kappa: p_o = (both_success + both_fail) / n, p_e = p_r p_m + (1 - p_r)(1 - p_m) with
//! p_r, p_m the engines' success rates; kappa = (p_o - p_e) / (1 - p_e). It is undefined when
//! p_e = 1 (both engines give one and the same label to every trial): then `kappa` is `None`,
//! and so is a resample's (the CI is taken over the resamples where it is defined, `None` when
//! fewer than half are).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::MetricsError;
use crate::records::{TrialRecord, UpdateRecord};
use crate::stats::{BootstrapConfig, Interval, quantile_sorted, stable_hash};
use crate::tables::ordered_methods;

/// The engine every other is compared against.
pub const REFERENCE_ENGINE: &str = "rapier";
/// The cross-check engine.
pub const CROSS_CHECK_ENGINE: &str = "mujoco";

/// One trial on which the engines disagree.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Disagreement {
    /// Scene name.
    pub scene: String,
    /// Catalogue type of the target.
    pub target_type: String,
    /// Instance id of the target.
    pub target_instance: u16,
    /// Trial index.
    pub trial: u32,
    /// rapier's outcome (`success` or the failure reason).
    pub rapier: String,
    /// MuJoCo's outcome.
    pub mujoco: String,
}

/// Per method: how often rapier and MuJoCo agree on the same trials.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgreementRow {
    /// Method id.
    pub method: String,
    /// Paired trials (records of both engines).
    pub trials: u32,
    /// Trials both engines count as successes.
    pub both_success: u32,
    /// Trials both engines count as failures.
    pub both_fail: u32,
    /// Trials only rapier counts as successes.
    pub only_rapier: u32,
    /// Trials only MuJoCo counts as successes.
    pub only_mujoco: u32,
    /// Cohen's kappa of the success labels; `None` when undefined (see the module doc).
    pub kappa: Option<f64>,
    /// Percentile bootstrap CI of kappa over paired trials; `None` when undefined.
    pub kappa_ci: Option<Interval>,
    /// The trials where the engines disagree, in record order.
    pub disagreements: Vec<Disagreement>,
}

impl AgreementRow {
    /// Share of paired trials where the engines agree, in \[0, 1\].
    pub fn agreement(&self) -> f64 {
        f64::from(self.both_success + self.both_fail) / f64::from(self.trials.max(1))
    }
}

/// Cohen's kappa of paired binary labels `(reference, cross_check)`; `None` when undefined.
pub fn cohen_kappa(pairs: &[(bool, bool)]) -> Option<f64> {
    if pairs.is_empty() {
        return None;
    }
    let n = pairs.len() as f64;
    let agree = pairs.iter().filter(|(a, b)| a == b).count() as f64 / n;
    let pa = pairs.iter().filter(|(a, _)| *a).count() as f64 / n;
    let pb = pairs.iter().filter(|(_, b)| *b).count() as f64 / n;
    let chance = pa * pb + (1.0 - pa) * (1.0 - pb);
    if (1.0 - chance).abs() < 1e-12 {
        return None;
    }
    Some((agree - chance) / (1.0 - chance))
}

/// Percentile bootstrap CI of [`cohen_kappa`], resampling the pairs with replacement.
fn kappa_ci(
    pairs: &[(bool, bool)],
    cfg: &BootstrapConfig,
    stream: &str,
) -> Result<Option<Interval>, MetricsError> {
    cfg.check()?;
    if pairs.is_empty() {
        return Ok(None);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ stable_hash(stream));
    let n = pairs.len();
    let mut resample = Vec::with_capacity(n);
    let mut stats: Vec<f64> = Vec::with_capacity(cfg.resamples as usize);
    for _ in 0..cfg.resamples {
        resample.clear();
        resample.extend((0..n).map(|_| pairs[rng.random_range(0..n)]));
        if let Some(k) = cohen_kappa(&resample) {
            stats.push(k);
        }
    }
    if stats.len() * 2 < cfg.resamples as usize {
        return Ok(None);
    }
    stats.sort_by(f64::total_cmp);
    let alpha = 1.0 - cfg.confidence;
    Ok(Some(Interval {
        lo: quantile_sorted(&stats, alpha / 2.0),
        hi: quantile_sorted(&stats, 1.0 - alpha / 2.0),
    }))
}

/// The agreement rows of a run's trial records, methods in `order` (then any others); empty
/// when no record carries both engines. A record of one engine whose twin is missing is not
/// paired (the run failed that trial's other engine; the scene's failure says why).
pub fn physics_agreement(
    trials: &[TrialRecord],
    order: &[String],
    cfg: &BootstrapConfig,
) -> Result<Vec<AgreementRow>, MetricsError> {
    let mut by_engine: BTreeMap<(String, String, u16, u32), [Option<&TrialRecord>; 2]> =
        BTreeMap::new();
    let mut first_seen: Vec<(String, String, u16, u32)> = Vec::new();
    for t in trials {
        let slot = match t.engine.as_deref() {
            Some(REFERENCE_ENGINE) => 0,
            Some(CROSS_CHECK_ENGINE) => 1,
            _ => continue,
        };
        let k = (
            t.method.clone(),
            t.scene.clone(),
            t.target_instance,
            t.trial,
        );
        let entry = by_engine.entry(k.clone()).or_insert_with(|| {
            first_seen.push(k);
            [None, None]
        });
        entry[slot] = Some(t);
    }
    let methods = ordered_methods(
        by_engine
            .iter()
            .filter(|(_, v)| v[0].is_some() && v[1].is_some())
            .map(|(k, _)| k.0.as_str()),
        order,
    );
    // (Pairs are visited in the order their first record came, which is the run's order.)
    let mut rows = Vec::with_capacity(methods.len());
    for method in methods {
        let mut pairs = Vec::new();
        let mut disagreements = Vec::new();
        for k in first_seen.iter().filter(|k| k.0 == method) {
            let [Some(r), Some(m)] = by_engine[k] else {
                continue;
            };
            pairs.push((r.success, m.success));
            if r.success != m.success {
                disagreements.push(Disagreement {
                    scene: r.scene.clone(),
                    target_type: r.target_type.clone(),
                    target_instance: r.target_instance,
                    trial: r.trial,
                    rapier: r.reason.clone(),
                    mujoco: m.reason.clone(),
                });
            }
        }
        let count = |f: fn(&(bool, bool)) -> bool| pairs.iter().filter(|p| f(p)).count() as u32;
        rows.push(AgreementRow {
            trials: pairs.len() as u32,
            both_success: count(|p| p.0 && p.1),
            both_fail: count(|p| !p.0 && !p.1),
            only_rapier: count(|p| p.0 && !p.1),
            only_mujoco: count(|p| !p.0 && p.1),
            kappa: cohen_kappa(&pairs),
            kappa_ci: kappa_ci(&pairs, cfg, &format!("physics_agreement/kappa/{method}"))?,
            disagreements,
            method,
        });
    }
    Ok(rows)
}

/// The agreement table and the disagreeing trials as markdown.
pub fn agreement_markdown(rows: &[AgreementRow]) -> String {
    let mut s = String::from(
        "| Method | trials | both succeed | both fail | only rapier | only MuJoCo | agreement % | Cohen's kappa [95% CI] |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        let kappa = match (r.kappa, r.kappa_ci) {
            (Some(k), Some(ci)) => format!("{k:.2} [{:.2}, {:.2}]", ci.lo, ci.hi),
            (Some(k), None) => format!("{k:.2} [undefined]"),
            _ => "undefined (one label for every trial)".to_owned(),
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {:.1} | {} |",
            r.method,
            r.trials,
            r.both_success,
            r.both_fail,
            r.only_rapier,
            r.only_mujoco,
            100.0 * r.agreement(),
            kappa
        );
    }
    s
}

/// The trials where the engines disagree as a markdown table (or one sentence when there are
/// none).
pub fn disagreements_markdown(rows: &[AgreementRow]) -> String {
    let mut s = String::new();
    let disagreeing: Vec<(&str, &Disagreement)> = rows
        .iter()
        .flat_map(|r| r.disagreements.iter().map(move |d| (r.method.as_str(), d)))
        .collect();
    if disagreeing.is_empty() {
        s.push_str("The engines agree on every paired trial.\n");
    } else {
        s.push_str(
            "| Method | scene | target | trial | rapier | MuJoCo |\n|---|---|---|---:|---|---|\n",
        );
        for (m, d) in disagreeing {
            let _ = writeln!(
                s,
                "| {m} | {} | {} ({}) | {} | {} | {} |",
                d.scene, d.target_type, d.target_instance, d.trial, d.rapier, d.mujoco
            );
        }
    }
    s
}

/// Table III's grasps in both engines as markdown (per method: second grasps that succeed in
/// each engine and in both, and the pick-and-place replays that moved the object), or `None`
/// when no update record carries a cross-check.
pub fn update_cross_check_markdown(records: &[UpdateRecord]) -> Option<String> {
    let checked: Vec<&UpdateRecord> = records.iter().filter(|r| r.cross_check.is_some()).collect();
    let first = checked.first()?.cross_check.as_ref()?;
    let engine = first.engine.clone();
    let mut s = format!(
        "| Method | scenes | pick-and-place moved the object in {engine} | second grasps | succeed in rapier | succeed in {engine} | same outcome |\n\
         |---|---:|---:|---:|---:|---:|---:|\n"
    );
    let mut methods: Vec<&str> = Vec::new();
    for r in &checked {
        if !methods.contains(&r.method.as_str()) {
            methods.push(&r.method);
        }
    }
    for m in methods {
        let mine: Vec<&&UpdateRecord> = checked.iter().filter(|r| r.method == m).collect();
        let moved = mine
            .iter()
            .filter(|r| {
                r.cross_check
                    .as_ref()
                    .is_some_and(|c| c.pick_and_place_moved)
            })
            .count();
        let pairs: Vec<(bool, bool)> = mine
            .iter()
            .filter_map(|r| {
                Some((
                    r.second_grasp_success?,
                    r.cross_check.as_ref()?.second_grasp_success?,
                ))
            })
            .collect();
        let _ = writeln!(
            s,
            "| {m} | {} | {moved} | {} | {} | {} | {} |",
            mine.len(),
            pairs.len(),
            pairs.iter().filter(|p| p.0).count(),
            pairs.iter().filter(|p| p.1).count(),
            pairs.iter().filter(|p| p.0 == p.1).count(),
        );
    }
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(method: &str, trial: u32, engine: &str, success: bool) -> TrialRecord {
        TrialRecord {
            scene: "s".into(),
            method: method.into(),
            target_type: "mug".into(),
            target_instance: 1,
            trial,
            success,
            reason: if success { "success" } else { "slipped" }.into(),
            lift_m: 0.0,
            seconds: 0.0,
            normal_filter: None,
            engine: Some(engine.into()),
        }
    }

    #[test]
    fn table3_cross_check_sums_the_replayed_grasps() {
        use crate::records::UpdateCrossCheck;
        let u = |scene: &str,
                 method: &str,
                 first: Option<bool>,
                 check: Option<(bool, Option<bool>)>| {
            UpdateRecord {
                scene: scene.into(),
                method: method.into(),
                viewpoints: 5,
                time_s: 1.0,
                peak_memory_bytes: 1,
                psnr_db: None,
                depth_error_m: None,
                moved_object_iou: None,
                second_grasp_success: first,
                cross_check: check.map(|(moved, second)| UpdateCrossCheck {
                    engine: "mujoco".into(),
                    pick_and_place_moved: moved,
                    second_grasp_success: second,
                }),
            }
        };
        assert_eq!(
            update_cross_check_markdown(&[u("a", "ours-update", Some(true), None)]),
            None
        );
        let md = update_cross_check_markdown(&[
            u("a", "ours-update", Some(true), Some((true, Some(false)))),
            u("b", "ours-update", Some(false), Some((false, Some(false)))),
            u("a", "lerf-full", None, Some((true, None))),
        ])
        .unwrap();
        assert!(
            md.contains("| ours-update | 2 | 1 | 2 | 1 | 0 | 1 |"),
            "{md}"
        );
        assert!(md.contains("| lerf-full | 1 | 1 | 0 | 0 | 0 | 0 |"), "{md}");
    }

    #[test]
    fn kappa_matches_a_hand_computed_table() {
        // 20 pairs: 8 both succeed, 7 both fail, 3 only rapier, 2 only MuJoCo.
        // p_o = 15/20 = 0.75; p_r = 11/20, p_m = 10/20; p_e = 0.55*0.5 + 0.45*0.5 = 0.5;
        // kappa = (0.75 - 0.5) / 0.5 = 0.5.
        let mut pairs = vec![(true, true); 8];
        pairs.extend(vec![(false, false); 7]);
        pairs.extend(vec![(true, false); 3]);
        pairs.extend(vec![(false, true); 2]);
        assert!((cohen_kappa(&pairs).unwrap() - 0.5).abs() < 1e-12);
        // Perfect agreement with both labels present: 1; chance-level: 0.
        assert!((cohen_kappa(&[(true, true), (false, false)]).unwrap() - 1.0).abs() < 1e-12);
        let chance = [(true, true), (true, false), (false, true), (false, false)];
        assert!(cohen_kappa(&chance).unwrap().abs() < 1e-12);
        // One label everywhere: undefined.
        assert_eq!(cohen_kappa(&[(true, true), (true, true)]), None);
        assert_eq!(cohen_kappa(&[]), None);
    }

    #[test]
    fn records_are_paired_by_trial_and_disagreements_listed() {
        let mut trials = Vec::new();
        for (t, (a, b)) in [(true, true), (true, false), (false, false), (false, true)]
            .into_iter()
            .enumerate()
        {
            trials.push(rec("ours", t as u32, "rapier", a));
            trials.push(rec("ours", t as u32, "mujoco", b));
        }
        // An unpaired record (its MuJoCo twin missing) and a record without engine are ignored.
        trials.push(rec("ours", 9, "rapier", true));
        let mut plain = rec("lerf+grasp", 0, "rapier", true);
        plain.engine = None;
        trials.push(plain);
        let rows =
            physics_agreement(&trials, &["ours".into()], &BootstrapConfig::default()).unwrap();
        assert_eq!(rows.len(), 1);
        let r = &rows[0];
        assert_eq!(
            (
                r.trials,
                r.both_success,
                r.both_fail,
                r.only_rapier,
                r.only_mujoco
            ),
            (4, 1, 1, 1, 1)
        );
        assert!(r.kappa.unwrap().abs() < 1e-12);
        let ci = r.kappa_ci.unwrap();
        assert!(ci.lo <= 0.0 && ci.hi >= 0.0, "{ci:?}");
        assert_eq!(r.disagreements.len(), 2);
        assert_eq!(
            (
                r.disagreements[0].trial,
                r.disagreements[0].rapier.as_str(),
                r.disagreements[0].mujoco.as_str()
            ),
            (1, "success", "slipped")
        );
        let md = agreement_markdown(&rows);
        assert!(md.contains("| ours | 4 | 1 | 1 | 1 | 1 | 50.0 |"), "{md}");
        let md = disagreements_markdown(&rows);
        assert!(
            md.contains("| ours | s | mug (1) | 3 | slipped | success |"),
            "{md}"
        );
        // No record with both engines: no rows.
        let none = physics_agreement(&trials[8..], &[], &BootstrapConfig::default()).unwrap();
        assert!(none.is_empty());
    }
}
