//! `bench run --physics`: refused in one line, before any work, where the build lacks MuJoCo;
//! with the `mujoco` feature, `--physics both` gives a Table II row per engine from the same
//! trials and the agreement rows.

use std::process::Command;

fn bench(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_ggbench"))
        .args(args)
        .output()
        .expect("run bench");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[cfg(not(feature = "mujoco"))]
#[test]
fn physics_mujoco_without_the_feature_is_refused_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    for choice in ["mujoco", "both"] {
        let (code, _, err) = bench(&[
            "run",
            "--preset",
            "smoke",
            "--physics",
            choice,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_ne!(code, 0, "{choice}");
        assert_eq!(err.trim().lines().count(), 1, "{choice}: {err}");
        assert!(
            err.contains("--features mujoco") && err.contains("install-mujoco.sh"),
            "{choice}: {err}"
        );
        assert!(!out.exists(), "{choice}: nothing may be written");
    }
}

#[cfg(feature = "mujoco")]
#[test]
fn physics_both_gives_a_row_per_engine_and_the_agreement_from_the_same_trials() {
    use serde_json::Value;
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let (code, _, err) = bench(&[
        "run",
        "--preset",
        "smoke",
        "--tables",
        "2",
        "--methods",
        "lseg+depth",
        "--physics",
        "both",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let text = std::fs::read_to_string(out.join("results.json")).unwrap();
    let r: Value = serde_json::from_str(&text).unwrap();
    let rows = r["table2"].as_array().unwrap();
    let engines: Vec<&str> = rows.iter().map(|x| x["engine"].as_str().unwrap()).collect();
    assert_eq!(engines, ["rapier", "mujoco"], "{rows:?}");
    assert_eq!(rows[0]["trials"], rows[1]["trials"]);
    // Every trial has one record per engine, the same (scene, target, trial) in both.
    let records = r["detail"]["trial_records"].as_array().unwrap();
    let key = |x: &Value| {
        (
            x["scene"].as_str().unwrap().to_owned(),
            x["target_instance"].as_u64().unwrap(),
            x["trial"].as_u64().unwrap(),
        )
    };
    let of = |e: &str| -> Vec<_> {
        records
            .iter()
            .filter(|x| x["engine"] == e)
            .map(key)
            .collect()
    };
    assert!(!of("rapier").is_empty());
    assert_eq!(of("rapier"), of("mujoco"));
    let agreement = r["physics_agreement"].as_array().unwrap();
    assert_eq!(agreement.len(), 1);
    let a = &agreement[0];
    let n = a["trials"].as_u64().unwrap();
    let sum: u64 = ["both_success", "both_fail", "only_rapier", "only_mujoco"]
        .iter()
        .map(|k| a[*k].as_u64().unwrap())
        .sum();
    assert_eq!(sum, n);
    assert_eq!(n, rows[0]["trials"].as_u64().unwrap());
    assert_eq!(
        a["disagreements"].as_array().unwrap().len() as u64,
        a["only_rapier"].as_u64().unwrap() + a["only_mujoco"].as_u64().unwrap()
    );
    let tables = std::fs::read_to_string(out.join("tables.md")).unwrap();
    assert!(tables.contains("rapier against MuJoCo"), "{tables}");
    assert!(tables.contains("lseg+depth [mujoco]"), "{tables}");
    let report = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(report.contains("rapier against MuJoCo"));
}
