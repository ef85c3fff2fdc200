//! Faults around the per-scene files (issue 17, faults 2 and 7): which stage failures are the
//! environment's (an I/O error: the scene is not recorded as done and a resume retries it)
//! rather than a method's result, and the checks a per-scene file must pass before a resume
//! or a merge uses it.

use std::path::Path;

use crate::stages::SceneResult;

/// Whether an error is the environment's rather than a method's result: anywhere in its
/// chain an OS I/O error (a write that failed, a folder that could not be created), also
/// one a dataset error carries in its message.
pub fn is_environment_failure(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>().is_some()
            || matches!(
                c.downcast_ref::<scenes::dataset::DatasetError>(),
                Some(scenes::dataset::DatasetError::Io { .. })
            )
    })
}

/// A stage of a scene that failed for an environment reason: the scene is not finished.
#[derive(Clone, Debug)]
pub struct Unfinished {
    /// Scene name.
    pub scene: String,
    /// The stage (`capture`, `table1`, ...).
    pub stage: String,
    /// The error, in one line.
    pub reason: String,
}

impl std::fmt::Display for Unfinished {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({}: {})", self.scene, self.stage, self.reason)
    }
}

/// Reads and checks one per-scene file: it parses, names `expected` (its file name), and
/// every value is in range (fractions and IoUs in [0, 1], times, losses and quality values
/// finite, times >= 0). The error names the file and the field.
pub fn read_checked(path: &Path, expected: &str) -> anyhow::Result<SceneResult> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
    let r: SceneResult = serde_json::from_str(&text)
        .map_err(|e| anyhow::anyhow!("{} is corrupt: {e}", path.display()))?;
    check(&r, expected).map_err(|what| {
        anyhow::anyhow!(
            "{} is not a valid per-scene file: {what}; delete it to recompute the scene",
            path.display()
        )
    })?;
    Ok(r)
}

/// The first problem of a per-scene result, naming the field.
pub fn check(r: &SceneResult, expected: &str) -> Result<(), String> {
    if r.scene != expected {
        return Err(format!("scene = {:?}, expected {expected:?}", r.scene));
    }
    let unit = |field: String, v: f64| {
        if (0.0..=1.0).contains(&v) {
            Ok(())
        } else {
            Err(format!("{field} = {v} is not in [0, 1]"))
        }
    };
    let time = |field: String, v: f64| {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(format!("{field} = {v} is not a finite time >= 0"))
        }
    };
    let finite = |field: String, v: f64| {
        if v.is_finite() {
            Ok(())
        } else {
            Err(format!("{field} = {v} is not finite"))
        }
    };
    let named = |field: String, scene: &str| {
        if scene == expected {
            Ok(())
        } else {
            Err(format!("{field} = {scene:?}, expected {expected:?}"))
        }
    };
    time("seconds".into(), r.seconds)?;
    for (k, v) in &r.stage_seconds {
        time(format!("stage_seconds.{k}"), *v)?;
    }
    for (i, q) in r.query_records.iter().enumerate() {
        named(format!("query_records[{i}].scene"), &q.scene)?;
        unit(format!("query_records[{i}].iou"), q.iou)?;
        time(format!("query_records[{i}].query_seconds"), q.query_seconds)?;
    }
    for (i, c) in r.method_costs.iter().enumerate() {
        named(format!("method_costs[{i}].scene"), &c.scene)?;
        time(format!("method_costs[{i}].train_seconds"), c.train_seconds)?;
    }
    for (i, t) in r.trial_records.iter().enumerate() {
        named(format!("trial_records[{i}].scene"), &t.scene)?;
        finite(format!("trial_records[{i}].lift_m"), t.lift_m)?;
        time(format!("trial_records[{i}].seconds"), t.seconds)?;
    }
    for (i, u) in r.update_records.iter().enumerate() {
        named(format!("update_records[{i}].scene"), &u.scene)?;
        time(format!("update_records[{i}].time_s"), u.time_s)?;
        if let Some(v) = u.moved_object_iou {
            unit(format!("update_records[{i}].moved_object_iou"), v)?;
        }
        if let Some(v) = u.psnr_db {
            finite(format!("update_records[{i}].psnr_db"), v)?;
        }
        if let Some(v) = u.depth_error_m {
            finite(format!("update_records[{i}].depth_error_m"), v)?;
            if v < 0.0 {
                return Err(format!(
                    "update_records[{i}].depth_error_m = {v} is negative"
                ));
            }
        }
    }
    for (i, f) in r.failures.iter().enumerate() {
        named(format!("failures[{i}].scene"), &f.scene)?;
    }
    if let Some(p) = &r.perception {
        named("perception.scene".into(), &p.scene)?;
        for (k, v) in [
            ("top1_accuracy", p.top1_accuracy),
            (
                "cross_view_pair_disagreement",
                p.cross_view_pair_disagreement,
            ),
            ("boundary_iou_sam", p.boundary_iou_sam),
            ("boundary_iou_lseg", p.boundary_iou_lseg),
        ] {
            // NaN marks "not measured" in the 2D statistics (no pair, no boundary).
            if !v.is_nan() {
                unit(format!("perception.{k}"), f64::from(v))?;
            }
        }
        time("perception.seconds".into(), p.seconds)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_of_range_values_and_foreign_scenes_are_named() {
        let mut r = SceneResult::new("smoke-00", 0);
        r.query_records.push(metrics::QueryRecord {
            scene: "smoke-00".into(),
            method: "lseg".into(),
            query: "mug".into(),
            target_type: "mug".into(),
            target_instance: 1,
            view: 0,
            iou: 0.5,
            hit: true,
            found: true,
            query_seconds: 0.1,
        });
        assert_eq!(check(&r, "smoke-00"), Ok(()));
        assert_eq!(
            check(&r, "paper-03"),
            Err("scene = \"smoke-00\", expected \"paper-03\"".into())
        );
        r.query_records[0].iou = 5.0;
        assert_eq!(
            check(&r, "smoke-00"),
            Err("query_records[0].iou = 5 is not in [0, 1]".into())
        );
    }

    #[test]
    fn io_errors_are_the_environments() {
        let io = anyhow::Error::new(std::io::Error::other("disk full")).context("writing");
        assert!(is_environment_failure(&io));
        let ds = anyhow::Error::new(scenes::dataset::DatasetError::Io {
            path: "x".into(),
            cause: std::io::Error::other("denied"),
        });
        assert!(is_environment_failure(&ds));
        assert!(!is_environment_failure(&anyhow::anyhow!("no object found")));
    }
}
