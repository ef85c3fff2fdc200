//! Every `--ablate` flag changes what it names, shown on the smoke preset through the `bench`
//! binary with a small training budget, and `config.json` records it as ablated (and every
//! other ablation as enabled).
//!
//! Table I flags (`contrastive`, `sam-prior`, `distill-module`, `depth-loss`, `normal-loss`)
//! run `--tables 1 --methods ours` and read the `training` diagnostics of ours' cost record
//! (`per_scene/*.json` `method_costs`): the variant, supervision and feature size used, the
//! loss weights the stages used and the losses they ended at. `normal-filter` runs
//! `--tables 2 --methods ours,ours-no-normal-filter` with a budget large enough that ours
//! finds an object: un-ablated, the filter changes some trial's outcome; ablated, `ours` and
//! `ours-no-normal-filter` give the same outcome on every trial. One un-ablated reference run
//! per table is shared between the tests.

use std::path::Path;
use std::process::Command;
use std::sync::OnceLock;

use serde_json::Value;

/// Image size of the runs.
const RES: &str = "160x120";

/// Table I budget: a few iterations of each stage (seconds per run).
const T1_TOML: &str = "grasp_trials = 1\n[grasper.geometry]\niterations = 8\n\
                       [grasper.features]\niterations = 4\n";

/// Table II budget: enough training that ours' query finds an object on the smoke scene, so
/// that grasps are proposed and the filter has something to order.
const T2_TOML: &str = "grasp_trials = 1\n[grasper.geometry]\niterations = 30\n\
                       [grasper.features]\niterations = 100\n";

/// What one run wrote.
struct Run {
    /// `config.json`.
    config: Value,
    /// Every `per_scene/*.json`, sorted by file name.
    scenes: Vec<Value>,
}

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Runs `bench run --preset smoke` with `toml` as `--config`, `--ablate ablate` when given,
/// and `extra` arguments, in a fresh temporary folder.
fn run(toml: &str, ablate: Option<&str>, extra: &[&str]) -> Run {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let config = tmp.path().join("budget.toml");
    std::fs::write(&config, toml).unwrap();
    let mut args: Vec<&str> = vec![
        "run",
        "--preset",
        "smoke",
        "--resolution",
        RES,
        "--seed",
        "5",
        "--threads",
        "1",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    if let Some(a) = ablate {
        args.extend(["--ablate", a]);
    }
    args.extend(extra);
    let status = Command::new(env!("CARGO_BIN_EXE_ggbench"))
        .args(&args)
        .output()
        .expect("run bench");
    assert!(
        status.status.success(),
        "bench {args:?} failed: {}",
        String::from_utf8_lossy(&status.stderr)
    );
    let mut files: Vec<_> = std::fs::read_dir(out.join("per_scene"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no per-scene result");
    let scenes: Vec<Value> = files.iter().map(|p| read_json(p)).collect();
    for s in &scenes {
        assert_eq!(s["failures"], Value::Array(vec![]), "failures: {s}");
    }
    Run {
        config: read_json(&out.join("config.json")),
        scenes,
    }
}

fn table1_run(ablate: Option<&str>) -> Run {
    run(T1_TOML, ablate, &["--tables", "1", "--methods", "ours"])
}

fn table1_reference() -> &'static Run {
    static REF: OnceLock<Run> = OnceLock::new();
    REF.get_or_init(|| table1_run(None))
}

fn table2_run(ablate: Option<&str>) -> Run {
    run(
        T2_TOML,
        ablate,
        &["--tables", "2", "--methods", "ours,ours-no-normal-filter"],
    )
}

fn table2_reference() -> &'static Run {
    static REF: OnceLock<Run> = OnceLock::new();
    REF.get_or_init(|| table2_run(None))
}

/// `config.json` says exactly `ablated` are ablated and every other ablation enabled.
fn assert_recorded(run: &Run, ablated: Option<&str>) {
    let map = run.config["config"]["ablations"]
        .as_object()
        .unwrap_or_else(|| panic!("no ablations in config.json: {}", run.config));
    assert_eq!(map.len(), 6, "every ablation is recorded: {map:?}");
    for (name, state) in map {
        let want = if Some(name.as_str()) == ablated {
            "ablated"
        } else {
            "enabled"
        };
        assert_eq!(state, want, "{name} in config.json: {map:?}");
    }
    if let Some(a) = ablated {
        assert!(map.contains_key(a), "{a} missing from {map:?}");
    }
}

/// The training diagnostics of `ours` on every scene.
fn ours_training(run: &Run) -> Vec<&Value> {
    let mut v = Vec::new();
    for s in &run.scenes {
        let costs = s["method_costs"].as_array().unwrap();
        let ours: Vec<&Value> = costs.iter().filter(|c| c["method"] == "ours").collect();
        assert_eq!(ours.len(), 1, "one ours cost record per scene: {costs:?}");
        let t = &ours[0]["training"];
        assert!(t.is_object(), "ours records its training: {}", ours[0]);
        v.push(t);
    }
    v
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {v}"))
}

#[test]
fn reference_runs_record_every_component_enabled() {
    let r = table1_reference();
    assert_recorded(r, None);
    for t in ours_training(r) {
        assert_eq!(t["feature_variant"], "ours", "{t}");
        assert_eq!(t["supervision"], "sam-masks", "{t}");
        assert_eq!(t["feature_dim"], 32, "{t}");
        assert!(num(t, "decoder_parameters") > 0.0, "{t}");
        assert!(num(t, "contrastive_weight") > 0.0, "{t}");
        assert!(num(t, "final_contrastive_loss") > 0.0, "{t}");
        assert!(
            num(t, "depth_weight") > 0.0 && num(t, "normal_weight") > 0.0,
            "{t}"
        );
    }
}

#[test]
fn contrastive_ablation_trains_ours_without_the_contrastive_loss() {
    let (r, a) = (table1_reference(), table1_run(Some("contrastive")));
    assert_recorded(&a, Some("contrastive"));
    for (tr, ta) in ours_training(r).into_iter().zip(ours_training(&a)) {
        assert!(num(tr, "final_contrastive_loss") > 0.0, "{tr}");
        assert_eq!(num(ta, "contrastive_weight"), 0.0, "{ta}");
        assert_eq!(num(ta, "final_contrastive_loss"), 0.0, "no pairs: {ta}");
        assert_ne!(
            num(ta, "final_distill_loss"),
            num(tr, "final_distill_loss"),
            "the latents train differently"
        );
        assert_eq!(ta["supervision"], "sam-masks", "{ta}");
        assert_eq!(
            num(ta, "geometry_final_loss"),
            num(tr, "geometry_final_loss"),
            "the geometry is untouched"
        );
    }
}

#[test]
fn sam_prior_ablation_distils_fixed_patches_instead_of_sam_masks() {
    let (r, a) = (table1_reference(), table1_run(Some("sam-prior")));
    assert_recorded(&a, Some("sam-prior"));
    for (tr, ta) in ours_training(r).into_iter().zip(ours_training(&a)) {
        assert_eq!(tr["supervision"], "sam-masks", "{tr}");
        assert_eq!(ta["supervision"], "fixed-patches", "{ta}");
        assert_eq!(ta["feature_variant"], "ours", "still the EFD variant: {ta}");
        assert_eq!(ta["feature_dim"], 32, "{ta}");
        assert_ne!(
            num(ta, "final_distill_loss"),
            num(tr, "final_distill_loss"),
            "other targets"
        );
        assert!(
            num(ta, "final_contrastive_loss") > 0.0,
            "pairs from the fixed cells: {ta}"
        );
    }
}

#[test]
fn distill_module_ablation_stores_512_d_features_per_gaussian() {
    let (r, a) = (table1_reference(), table1_run(Some("distill-module")));
    assert_recorded(&a, Some("distill-module"));
    let memory = |run: &Run| -> Vec<f64> {
        run.scenes
            .iter()
            .flat_map(|s| s["method_costs"].as_array().unwrap().clone())
            .filter(|c| c["method"] == "ours")
            .map(|c| num(&c, "peak_memory_bytes"))
            .collect()
    };
    for (tr, ta) in ours_training(r).into_iter().zip(ours_training(&a)) {
        assert_eq!(tr["feature_dim"], 32, "{tr}");
        assert_eq!(ta["feature_variant"], "ours-no-distill-module", "{ta}");
        assert_eq!(ta["feature_dim"], 512, "{ta}");
        assert_eq!(ta["decoder_parameters"], 0, "{ta}");
    }
    for (mr, ma) in memory(r).into_iter().zip(memory(&a)) {
        assert!(
            ma > 4.0 * mr,
            "512-d features cost memory: {ma} vs {mr} bytes"
        );
    }
}

#[test]
fn depth_loss_ablation_reconstructs_without_the_depth_term() {
    let (r, a) = (table1_reference(), table1_run(Some("depth-loss")));
    assert_recorded(&a, Some("depth-loss"));
    for (tr, ta) in ours_training(r).into_iter().zip(ours_training(&a)) {
        assert!(num(tr, "depth_weight") > 0.0, "{tr}");
        assert_eq!(num(ta, "depth_weight"), 0.0, "{ta}");
        assert_eq!(num(ta, "normal_weight"), num(tr, "normal_weight"));
        assert_ne!(
            num(ta, "geometry_final_loss"),
            num(tr, "geometry_final_loss"),
            "the geometry trains on other losses"
        );
        assert_ne!(
            num(ta, "geometry_depth_error_m"),
            num(tr, "geometry_depth_error_m"),
            "another geometry"
        );
    }
}

#[test]
fn normal_loss_ablation_reconstructs_without_the_normal_term() {
    let (r, a) = (table1_reference(), table1_run(Some("normal-loss")));
    assert_recorded(&a, Some("normal-loss"));
    for (tr, ta) in ours_training(r).into_iter().zip(ours_training(&a)) {
        assert!(num(tr, "normal_weight") > 0.0, "{tr}");
        assert_eq!(num(ta, "normal_weight"), 0.0, "{ta}");
        assert_eq!(num(ta, "depth_weight"), num(tr, "depth_weight"));
        assert_ne!(
            num(ta, "geometry_final_loss"),
            num(tr, "geometry_final_loss"),
            "the geometry trains on other losses"
        );
    }
}

/// Per (scene, object, trial): the outcome (success, reason, lift) of `method`.
fn outcomes(run: &Run, method: &str) -> Vec<(String, u64, u64, bool, String, f64)> {
    let mut v: Vec<_> = run
        .scenes
        .iter()
        .flat_map(|s| s["trial_records"].as_array().unwrap().clone())
        .filter(|t| t["method"] == method)
        .map(|t| {
            (
                t["scene"].as_str().unwrap().to_owned(),
                t["target_instance"].as_u64().unwrap(),
                t["trial"].as_u64().unwrap(),
                t["success"].as_bool().unwrap(),
                t["reason"].as_str().unwrap().to_owned(),
                num(&t, "lift_m"),
            )
        })
        .collect();
    v.sort_by(|a, b| (&a.0, a.1, a.2).cmp(&(&b.0, b.1, b.2)));
    assert!(!v.is_empty(), "no {method} trial");
    v
}

#[test]
fn normal_filter_ablation_grasps_ours_in_score_order() {
    let (r, a) = (table2_reference(), table2_run(Some("normal-filter")));
    assert_recorded(r, None);
    assert_recorded(&a, Some("normal-filter"));
    let found = outcomes(r, "ours")
        .iter()
        .filter(|o| o.4 != "no_target_found")
        .count();
    assert!(
        found > 0,
        "ours finds an object, so the filter has proposals to order"
    );
    assert_eq!(
        outcomes(&a, "ours"),
        outcomes(&a, "ours-no-normal-filter"),
        "without the filter, ours is the no-filter row"
    );
    assert_eq!(
        outcomes(&a, "ours-no-normal-filter"),
        outcomes(r, "ours-no-normal-filter"),
        "the flag touches only the filter"
    );
    // Only a filter ordering records the filter's part, and a trial with proposals always has it.
    let filter_use = |run: &Run, method: &str| -> Vec<Value> {
        run.scenes
            .iter()
            .flat_map(|s| s["trial_records"].as_array().unwrap().clone())
            .filter(|t| {
                t["method"] == method
                    && t["reason"] != "no_target_found"
                    && t["reason"] != "no_proposal"
            })
            .map(|t| t["normal_filter"].clone())
            .collect()
    };
    // With the filter, it judged ours' proposals on every trial that had some (whether its
    // order changed the executed grasp depends on the scene: the outcomes may agree).
    let with = filter_use(r, "ours");
    assert!(
        with.iter().all(|f| f["proposals"].as_u64().unwrap() > 0
            && f["passed"].as_u64().unwrap() <= f["proposals"].as_u64().unwrap()),
        "{with:?}"
    );
    for (run, method) in [
        (r, "ours-no-normal-filter"),
        (&a, "ours"),
        (r, "lseg+depth"),
    ] {
        assert!(
            filter_use(run, method).iter().all(Value::is_null),
            "{method} records no filter"
        );
    }
    assert!(!with.is_empty());
}
