//! `bench run --preset smoke --tables 3` through the binary: Table III rows for `ours-full`,
//! `ours-update` and `lerf-full` (viewpoints 16 / 5 / 16, the update's quality columns against
//! the full rebuild, second-grasp outcomes), the Fig. 6 picture; and a budget too small for
//! `ours` to find any object records a `table3` scene failure with its reason instead of
//! failing the run.
//!
//! Budget (60-100 s on the shared 2-core box): 320 x 240 images (at 160 x 120 the
//! half-resolution object clouds of the smoke objects vanish under the 2 px erosion),
//! geometry 30 iterations at 160 x 120 with 10k Gaussians, features 100 iterations, update 30
//! iterations.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

const TOML: &str = "grasp_trials = 1\n[grasper.geometry]\niterations = 30\ntrain_downsample = 2\n\
                    target_gaussians = 10000\n[grasper.features]\niterations = 100\n\
                    [update]\niterations = 30\n";
/// Too few iterations from the official random start for any relevance to reach 0.85 (the
/// default weighted-average start finds objects before the first iteration).
const TINY_TOML: &str = "grasp_trials = 1\n[grasper.geometry]\niterations = 4\n\
                         [grasper.features]\niterations = 2\nlatent_start = \"random\"\n";

fn run(out: &Path, toml: &str) {
    let config = out.with_extension("toml");
    std::fs::write(&config, toml).unwrap();
    let args = [
        "run",
        "--preset",
        "smoke",
        "--resolution",
        "320x240",
        "--seed",
        "5",
        "--tables",
        "3",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let o = Command::new(env!("CARGO_BIN_EXE_ggbench"))
        .args(args)
        .output()
        .expect("run bench");
    assert!(
        o.status.success(),
        "bench {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn per_scene(out: &Path) -> Value {
    let r = read_json(&out.join("results.json"));
    let scene = r["scenes"][0].as_str().unwrap().to_owned();
    read_json(&out.join("per_scene").join(format!("{scene}.json")))
}

#[test]
fn table3_rows_quality_second_grasp_and_figure() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("t3");
    run(&out, TOML);
    let r = read_json(&out.join("results.json"));
    let rows = r["table3"].as_array().unwrap();
    let methods: Vec<&str> = rows.iter().map(|x| x["method"].as_str().unwrap()).collect();
    assert_eq!(methods, ["ours-full", "ours-update", "lerf-full"], "{r}");
    let views: Vec<u64> = rows
        .iter()
        .map(|x| x["viewpoints"].as_u64().unwrap())
        .collect();
    assert_eq!(views, [16, 5, 16]);
    for row in rows {
        assert!(row["time_s"].as_f64().unwrap() > 0.0, "{row}");
        assert!(row["peak_memory_bytes"].as_u64().unwrap() > 0, "{row}");
    }
    let update = &rows[1];
    let psnr = update["psnr_db"].as_f64().unwrap();
    assert!(psnr.is_finite() && psnr > 15.0, "{update}");
    let depth = update["depth_error_m"].as_f64().unwrap();
    assert!((0.0..0.5).contains(&depth), "{update}");
    // The update is cheaper than the full rebuild in time and memory.
    assert!(
        update["time_s"].as_f64() < rows[0]["time_s"].as_f64(),
        "{r}"
    );
    assert!(update["peak_memory_bytes"].as_u64() < rows[0]["peak_memory_bytes"].as_u64());
    // Second grasps: tried for ours-full and ours-update, not for lerf-full.
    assert_eq!(rows[0]["second_grasp_trials"], 1);
    assert_eq!(rows[1]["second_grasp_trials"], 1);
    assert_eq!(rows[2]["second_grasp_trials"], 0);

    let per = per_scene(&out);
    assert_eq!(per["failures"].as_array().unwrap().len(), 0, "{per}");
    assert_eq!(per["update_records"].as_array().unwrap().len(), 3);
    let figures = per["figures"].as_array().unwrap();
    let fig = figures
        .iter()
        .find(|f| f["kind"] == "update_before_after")
        .expect("a Fig. 6 picture");
    assert!(
        fig["caption"].as_str().unwrap().starts_with("\"put the "),
        "{fig}"
    );
    let png = out.join(fig["path"].as_str().unwrap());
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    // Panels at the eval views' 320 x 240 (not the training resolution) under a title band:
    // before, after, their difference, its colour bar, the full rebuild, the captured image.
    let width = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    let panels: Vec<&str> = fig["panels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_str().unwrap())
        .collect();
    assert_eq!(panels.len(), 6, "{panels:?}");
    assert_eq!(panels[2], "|before - after|");
    assert_eq!(height, 240 + 12, "one title line over 240 px panels");
    assert!(
        width > 5 * 320,
        "five 320 px panels and a colour bar: {width}"
    );
}

#[test]
fn nothing_moved_is_a_scene_failure_with_its_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("tiny");
    run(&out, TINY_TOML);
    let per = per_scene(&out);
    let failures = per["failures"].as_array().unwrap();
    assert_eq!(failures.len(), 1, "{per}");
    assert_eq!(failures[0]["stage"], "table3");
    let reason = failures[0]["reason"].as_str().unwrap();
    assert!(reason.starts_with("nothing was moved: "), "{reason}");
    assert!(per["update_records"].as_array().unwrap().is_empty());
    assert_eq!(
        read_json(&out.join("results.json"))["table3"],
        Value::Array(vec![])
    );
}
