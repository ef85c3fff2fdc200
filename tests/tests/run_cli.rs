//! `bench run` through the binary on the smoke and quick presets (small images): output
//! files, determinism across thread counts, resume after a kill, shard + merge, bad input,
//! the config file and ablation flags in config.json (`bench compare`: `compare_gate.rs`).

use std::path::{Path, PathBuf};
use std::process::Command;

use clap::Parser as _;
use harness::cli::{Cli, Command as Sub, RunArgs};
use serde_json::{Value, json};

/// Image size of the test runs (keeps each scene well under a second).
const RES: &str = "160x120";

/// A small training budget for the test runs (`--config`): the stages run for real, on few
/// iterations and one grasp trial per object, so that every run takes seconds.
const FAST_TOML: &str = "grasp_trials = 1\n[grasper.geometry]\niterations = 8\n\
                         [grasper.features]\niterations = 4\n";

/// Tables and methods of the infrastructure tests (resume, shards): Table I with one field
/// method and the two per-view baselines.
const LIGHT: [&str; 4] = ["--tables", "1", "--methods", "ours,lseg,sam-clip"];

/// Writes [`FAST_TOML`] beside `out` and returns its path.
fn fast_config(out: &Path) -> PathBuf {
    let path = out.with_extension("fast.toml");
    std::fs::write(&path, FAST_TOML).unwrap();
    path
}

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

/// The `src` and `href` targets of an HTML page that are files (not anchors, not data).
fn references(html: &str) -> Vec<String> {
    let mut refs = Vec::new();
    for attr in ["src=\"", "href=\""] {
        for part in html.split(attr).skip(1) {
            let target = part.split('"').next().unwrap_or_default();
            if !(target.starts_with('#') || target.starts_with("data:")) {
                refs.push(target.to_owned());
            }
        }
    }
    refs
}

/// [`run_ok`], returning stdout.
fn run_ok_stdout(preset: &str, out: &Path, extra: &[&str]) -> String {
    run_with(preset, out, extra).0
}

fn run_ok(preset: &str, out: &Path, extra: &[&str]) -> String {
    run_with(preset, out, extra).1
}

/// Runs `bench run` on `preset` with the test settings; (stdout, stderr) of a run that must
/// succeed.
fn run_with(preset: &str, out: &Path, extra: &[&str]) -> (String, String) {
    let mut args = vec![
        "run",
        "--preset",
        preset,
        "--resolution",
        RES,
        "--seed",
        "5",
    ];
    let config = fast_config(out);
    if !extra.contains(&"--config") {
        args.extend(["--config", config.to_str().unwrap()]);
    }
    args.extend(["--out", out.to_str().unwrap()]);
    args.extend(extra);
    let (code, stdout, err) = bench(&args);
    assert_eq!(code, 0, "bench {args:?} failed: {err}");
    (stdout, err)
}

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Drops every wall-time field: `timings`, each `seconds` and `stage_seconds`.
fn redact_times(v: &mut Value) {
    match v {
        Value::Object(m) => {
            // Wall times: every `*seconds` field, `time_per_query_s` and `timings`.
            m.retain(|k, _| !(k == "timings" || k.ends_with("seconds") || k == "time_per_query_s"));
            m.values_mut().for_each(redact_times);
        }
        Value::Array(a) => a.iter_mut().for_each(redact_times),
        _ => {}
    }
}

fn results(dir: &Path) -> Value {
    let mut v = read_json(&dir.join("results.json"));
    redact_times(&mut v);
    v
}

fn check_row(row: &Value) {
    assert_eq!(row["views"], 16, "16 scan views per scene: {row}");
    assert!(row["masks"].as_u64().unwrap() > 0, "{row}");
    for f in [
        "top1_accuracy",
        "cross_view_pair_disagreement",
        "boundary_iou_sam",
        "boundary_iou_lseg",
    ] {
        let x = row[f].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&x), "{f} = {x} outside [0, 1]");
    }
}

#[test]
fn smoke_run_writes_every_file_and_is_deterministic_across_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    let b = tmp.path().join("b");
    run_ok("smoke", &a, &["--threads", "1", "--save-fields"]);
    let stdout_b = run_ok_stdout("smoke", &b, &["--threads", "2", "--self-contained"]);

    let config = read_json(&a.join("config.json"));
    assert_eq!(config["config"]["preset"], "smoke");
    assert_eq!(config["config"]["seed"], 5);
    assert_eq!(
        config["config"]["resolution"],
        json!({"width": 160, "height": 120})
    );
    assert_eq!(config["threads"], 1);
    assert_eq!(read_json(&b.join("config.json"))["threads"], 2);
    assert!(config["config"]["models_2d"]["sam"].is_object());
    assert_eq!(config["stages"][0], "perception_2d");
    assert_eq!(config["config"]["tables"], json!(["1", "2", "3"]));

    let r = read_json(&a.join("results.json"));
    assert_eq!(r["schema"], "ggbench-results/v1");
    assert_eq!(r["config_hash"], config["config_hash"]);
    assert_eq!(r["stages_not_built"], json!([]));
    // At this budget the Table III stage may move nothing; then it records why.
    let table3_failed = r["failures"]
        .as_array()
        .unwrap()
        .iter()
        .any(|f| f["stage"] == "table3");
    assert!(
        !r["table3"].as_array().unwrap().is_empty() || table3_failed,
        "Table III has neither rows nor a recorded failure"
    );
    let t1: Vec<&str> = r["table1"]
        .as_array()
        .unwrap()
        .iter()
        .map(|row| row["method"].as_str().unwrap())
        .collect();
    assert_eq!(
        t1,
        [
            "ours",
            "lerf",
            "lseg",
            "sam-clip",
            "ours-no-contrastive",
            "ours-no-distill-module",
            "ours-no-efd"
        ]
    );
    let t2: Vec<&str> = r["table2"]
        .as_array()
        .unwrap()
        .iter()
        .map(|row| row["method"].as_str().unwrap())
        .collect();
    assert_eq!(
        t2,
        ["lseg+depth", "lerf+grasp", "ours-no-normal-filter", "ours"]
    );
    for row in r["table2"].as_array().unwrap() {
        assert!(row["trials"].as_u64().unwrap() > 0, "{row}");
    }
    let per_scene = r["perception"]["per_scene"].as_array().unwrap();
    assert_eq!(per_scene.len(), 1);
    per_scene.iter().for_each(check_row);
    check_row(&r["perception"]["overall"]);
    let scene = r["scenes"][0].as_str().unwrap();
    let per = read_json(&a.join("per_scene").join(format!("{scene}.json")));
    assert_eq!(per["scene"], scene);
    assert_eq!(
        per["stages_completed"],
        json!(["perception_2d", "table1", "figures", "table2", "table3"])
    );
    assert!(!per["query_records"].as_array().unwrap().is_empty());
    assert!(!per["trial_records"].as_array().unwrap().is_empty());

    let tables = std::fs::read_to_string(a.join("tables.md")).unwrap();
    assert!(tables.contains(&format!("| {scene} | 16 |")), "{tables}");
    assert!(!tables.contains("is not built"), "{tables}");
    assert!(tables.contains("## Table III"), "{tables}");
    assert!(tables.contains("| ours |"), "{tables}");
    let html = std::fs::read_to_string(a.join("report.html")).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>") && html.trim_end().ends_with("</html>"));
    // Every file the linked report refers to exists in the run folder.
    let refs = references(&html);
    assert!(
        refs.iter().any(|r| r.ends_with(".png")),
        "no image: {refs:?}"
    );
    for r in &refs {
        assert!(
            a.join(r).is_file(),
            "report.html refers to {r}, which is missing"
        );
    }
    assert!(
        html.contains(&format!("id=\"scene-{scene}\"")),
        "a section per scene"
    );
    // The one-file report refers to no file at all.
    let one = std::fs::read_to_string(b.join("report.html")).unwrap();
    assert_eq!(references(&one), Vec::<String>::new(), "--self-contained");
    assert!(
        one.contains("src=\"data:image/png;base64,"),
        "embedded images"
    );
    // Every figure is a strip of titled panels.
    for f in r["figures"].as_array().unwrap() {
        let panels = f["panels"].as_array().map_or(0, Vec::len);
        assert!(
            panels >= 2,
            "figure {} lists {panels} panel titles",
            f["path"]
        );
        for p in f["panels"].as_array().unwrap() {
            assert!(!p.as_str().unwrap().trim().is_empty(), "{f}");
        }
    }
    // --save-fields: the geometry and every field method's features as PLY, listed.
    let fields = r["fields"].as_array().unwrap();
    assert!(
        fields.iter().any(|f| f["field"] == "geometry"),
        "{fields:?}"
    );
    assert!(
        fields
            .iter()
            .any(|f| f["field"] == "ours" && f["latent_dim"] == 32),
        "{fields:?}"
    );
    for f in fields {
        let path = a.join(f["path"].as_str().unwrap());
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.starts_with(b"ply\n"), "{}", path.display());
    }
    // The summary on stdout: the tables' rows and the report's path.
    assert!(
        stdout_b.starts_with("ggbench run: preset smoke, seed 5"),
        "{stdout_b}"
    );
    assert!(stdout_b.contains("Table I: localisation"), "{stdout_b}");
    assert!(stdout_b.trim_end().ends_with("report.html"), "{stdout_b}");
    let (code, _, err) = bench(&["inspect", a.join("scenes").to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    for entry in std::fs::read_dir(&a).unwrap() {
        let name = entry.unwrap().file_name();
        let name = name.to_string_lossy();
        assert!(
            !name.ends_with(".partial") && !name.contains("probe"),
            "{name}"
        );
    }
    // Only run a wrote fields; the rest is the same bytes.
    let mut ra = results(&a);
    ra.as_object_mut().unwrap().remove("fields");
    assert_eq!(ra, results(&b), "1 vs 2 threads: results differ");
}

fn wait_for_first_scene(dir: &Path, child: &mut std::process::Child) {
    let per_scene = dir.join("per_scene");
    for _ in 0..3000 {
        let n = std::fs::read_dir(&per_scene)
            .map(|d| {
                d.filter_map(Result::ok)
                    .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
                    .count()
            })
            .unwrap_or(0);
        if n >= 1 || child.try_wait().unwrap().is_some() {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

#[test]
fn resume_after_kill_and_after_a_lost_scene_equals_an_uninterrupted_run() {
    let tmp = tempfile::tempdir().unwrap();
    let full = tmp.path().join("full");
    run_ok("quick", &full, &LIGHT);
    let expected = results(&full);
    assert_eq!(expected["scenes"].as_array().unwrap().len(), 3);

    // Killed mid-run: at least one per-scene file written, the run not finished.
    let killed = tmp.path().join("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_ggbench"))
        .args([
            "run",
            "--preset",
            "quick",
            "--resolution",
            RES,
            "--seed",
            "5",
            "--tables",
            "1",
            "--methods",
            "ours,lseg,sam-clip",
            "--config",
        ])
        .arg(fast_config(&killed))
        .arg("--out")
        .arg(&killed)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    wait_for_first_scene(&killed, &mut child);
    let _ = child.kill();
    child.wait().unwrap();
    let err = run_ok("quick", &killed, &LIGHT);
    assert!(err.contains("resumed"), "{err}");
    assert_eq!(results(&killed), expected, "resumed after kill");

    // A lost per-scene file is recomputed, the others are not.
    let lost = tmp.path().join("lost");
    run_ok("quick", &lost, &LIGHT);
    let scene = expected["scenes"][1].as_str().unwrap();
    std::fs::remove_file(lost.join("per_scene").join(format!("{scene}.json"))).unwrap();
    std::fs::remove_file(lost.join("results.json")).unwrap();
    let err = run_ok("quick", &lost, &LIGHT);
    assert!(err.contains("1 scenes computed, 2 resumed"), "{err}");
    assert_eq!(results(&lost), expected, "resumed after a lost scene");

    // Another configuration is refused; --force starts over.
    let mut args = vec![
        "run",
        "--preset",
        "quick",
        "--resolution",
        RES,
        "--seed",
        "6",
    ];
    args.extend(["--out", lost.to_str().unwrap()]);
    let (code, _, err) = bench(&args);
    assert_ne!(code, 0);
    assert!(
        err.contains("another configuration") && err.contains("--force"),
        "{err}"
    );
    args.push("--force");
    let (code, _, err) = bench(&args);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("3 scenes computed, 0 resumed"), "{err}");
    assert_eq!(read_json(&lost.join("config.json"))["config"]["seed"], 6);
}

#[test]
fn shards_merged_equal_a_single_run() {
    let tmp = tempfile::tempdir().unwrap();
    let single = tmp.path().join("single");
    run_ok("quick", &single, &LIGHT);
    let s1 = tmp.path().join("s1");
    let s2 = tmp.path().join("s2");
    run_ok("quick", &s1, &[&LIGHT[..], &["--shard", "1/2"]].concat());
    run_ok("quick", &s2, &[&LIGHT[..], &["--shard", "2/2"]].concat());
    assert_eq!(results(&s1)["scenes"].as_array().unwrap().len(), 2);
    assert_eq!(results(&s2)["scenes"].as_array().unwrap().len(), 1);
    let merged = tmp.path().join("merged");
    let (code, _, err) = bench(&[
        "merge",
        merged.to_str().unwrap(),
        s2.to_str().unwrap(),
        s1.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(results(&merged), results(&single));
    let (code, _, err) = bench(&["inspect", merged.join("scenes").to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");

    // A missing shard and a shard of another configuration are refused.
    let (code, _, err) = bench(&[
        "merge",
        tmp.path().join("m2").to_str().unwrap(),
        s1.to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("lack scenes"), "{err}");
    let other = tmp.path().join("other");
    run_ok(
        "quick",
        &other,
        &[&LIGHT[..], &["--shard", "2/2", "--views", "4"]].concat(),
    );
    let (code, _, err) = bench(&[
        "merge",
        tmp.path().join("m3").to_str().unwrap(),
        s1.to_str().unwrap(),
        other.to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("another configuration"), "{err}");
}

#[test]
fn unknown_names_get_one_line_with_the_valid_names() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("o");
    let out = out.to_str().unwrap();
    let cases: [(&[&str], &str); 7] = [
        (
            &["run", "--preset", "nope"],
            "valid presets: paper, quick, smoke",
        ),
        (
            &["run", "--methods", "ours,nope"],
            "valid methods: ours, lerf",
        ),
        (
            &["run", "--ablate", "nope"],
            "valid ablations: normal-filter, contrastive",
        ),
        (&["run", "--tables", "4"], "valid tables: 1, 2, 3"),
        (&["run", "--bogus"], "valid flags of `run`: --preset"),
        (
            &["run", "--preset", "smoke", "--scenes", "nope"],
            "valid scenes: smoke-00",
        ),
        (&["frobnicate"], "subcommands: run"),
    ];
    for (args, valid) in cases {
        let mut a = args.to_vec();
        if a[0] == "run" {
            a.extend(["--out", out]);
        }
        let (code, _, err) = bench(&a);
        assert_ne!(code, 0, "{a:?}");
        assert_eq!(err.trim().lines().count(), 1, "{a:?}: {err}");
        assert!(err.contains(valid), "{a:?}: {err}");
    }
    for bad in [
        ["--threads", "0"],
        ["--sensor", "kinect"],
        ["--seed", "x"],
        ["--shard", "3/2"],
        ["--resolution", "big"],
    ] {
        let (code, _, err) = bench(&["run", "--out", out, bad[0], bad[1]]);
        assert_ne!(code, 0, "{bad:?}");
        assert_eq!(err.trim().lines().count(), 1, "{bad:?}: {err}");
        assert!(err.contains(bad[0]), "{bad:?}: {err}");
    }
    let (code, out_text, _) = bench(&["list"]);
    assert_eq!(code, 0);
    for name in [
        "sam-clip",
        "ours-no-distill-module",
        "lseg+depth",
        "lerf-full",
        "normal-loss",
        "smoke",
    ] {
        assert!(out_text.contains(name), "{name}: {out_text}");
    }
}

#[test]
fn ablations_and_config_file_are_recorded_in_config_json() {
    let tmp = tempfile::tempdir().unwrap();
    let names = [
        "normal-filter",
        "contrastive",
        "sam-prior",
        "distill-module",
        "depth-loss",
        "normal-loss",
    ];
    let plain = tmp.path().join("plain");
    run_ok("smoke", &plain, &[]);
    let c = read_json(&plain.join("config.json"));
    for n in names {
        assert_eq!(c["config"]["ablations"][n], "enabled", "{n}");
    }
    let mut hashes = vec![c["config_hash"].clone()];
    for n in names {
        let out = tmp.path().join(n);
        // Only Table II so that the run stays short; the flag is recorded either way.
        run_ok("smoke", &out, &["--ablate", n, "--tables", "2"]);
        let c = read_json(&out.join("config.json"));
        for m in names {
            let want = if m == n { "ablated" } else { "enabled" };
            assert_eq!(c["config"]["ablations"][m], want, "--ablate {n}: {m}");
        }
        assert_eq!(
            c["config"]["methods"],
            json!(["ours", "lseg+depth", "lerf+grasp", "ours-no-normal-filter"])
        );
        hashes.push(c["config_hash"].clone());
    }
    hashes.sort_by_key(|h| h.to_string());
    hashes.dedup();
    assert_eq!(hashes.len(), 7, "every ablation changes the config hash");

    let file = tmp.path().join("c.toml");
    std::fs::write(
        &file,
        "seed = 9\nviews = 4\nablate = [\"depth-loss\"]\ntables = [1]\n\
         methods = [\"lseg\", \"sam-clip\"]\n[bootstrap]\nresamples = 500\n",
    )
    .unwrap();
    let out = tmp.path().join("file");
    let (code, _, err) = bench(&[
        "run",
        "--preset",
        "smoke",
        "--resolution",
        RES,
        "--config",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let c = read_json(&out.join("config.json"))["config"].clone();
    assert_eq!(
        (c["seed"].clone(), c["views"].clone()),
        (json!(9), json!(4))
    );
    assert_eq!(c["ablations"]["depth-loss"], "ablated");
    assert_eq!(c["bootstrap"]["resamples"], 500);
    let r = read_json(&out.join("results.json"));
    assert_eq!(
        r["perception"]["per_scene"][0]["views"], 4,
        "--views reaches the stages"
    );
    std::fs::write(&file, "seed = 9\n[sensor]\nbogus = 1\n").unwrap();
    let (code, _, err) = bench(&[
        "run",
        "--config",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("bogus") && err.contains("c.toml"), "{err}");
}

#[test]
fn unwritable_output_fails_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("file");
    std::fs::write(&file, "x").unwrap();
    let (code, _, err) = bench(&[
        "run",
        "--preset",
        "paper",
        "--out",
        file.join("out").to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("cannot create output folder"), "{err}");
    // A full disk: the probe file is a link to /dev/full, where every write fails with ENOSPC.
    #[cfg(unix)]
    if Path::new("/dev/full").exists() {
        let full = tmp.path().join("full");
        std::fs::create_dir(&full).unwrap();
        std::os::unix::fs::symlink("/dev/full", full.join(".write-probe")).unwrap();
        let (code, _, err) = bench(&["run", "--preset", "paper", "--out", full.to_str().unwrap()]);
        assert_ne!(code, 0);
        assert!(err.contains("disk is (nearly) full"), "{err}");
        assert_eq!(
            std::fs::read_dir(&full).unwrap().count(),
            0,
            "nothing written"
        );
    }
    let (code, _, err) = bench(&["run", "--out", file.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(err.contains("not a folder"), "{err}");
    std::fs::create_dir(tmp.path().join("junk")).unwrap();
    std::fs::write(tmp.path().join("junk").join("x"), "x").unwrap();
    let (code, _, err) = bench(&["run", "--out", tmp.path().join("junk").to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(err.contains("not empty"), "{err}");
}

#[test]
fn run_arguments_default_to_what_bare_bench_runs() {
    let cli = Cli::try_parse_from(["bench", "run"]).unwrap();
    let Some(Sub::Run(args)) = cli.command else {
        panic!("run subcommand expected");
    };
    assert_eq!(args, RunArgs::default());
    let (opts, threads) = args.options(1234).unwrap();
    assert_eq!(opts.out, Path::new("results").join("run-1234"));
    assert_eq!(opts.config.preset, "paper");
    assert_eq!(opts.config.views, 16);
    assert_eq!(threads, None);
    assert!(Cli::try_parse_from(["bench"]).unwrap().command.is_none());
    let cli = Cli::try_parse_from([
        "bench",
        "run",
        "--preset",
        "quick",
        "--seed",
        "3",
        "--out",
        "o",
        "--threads",
        "2",
        "--sensor",
        "ideal",
        "--methods",
        "lerf,ours",
        "--tables",
        "1",
        "--views",
        "8",
    ])
    .unwrap();
    let Some(Sub::Run(args)) = cli.command else {
        panic!("run subcommand expected");
    };
    let (opts, threads) = args.options(0).unwrap();
    assert_eq!(
        (opts.config.preset.as_str(), opts.config.seed),
        ("quick", 3)
    );
    assert_eq!(opts.out, Path::new("o"));
    assert_eq!(threads, Some(2));
    assert_eq!(opts.config.sensor, scenes::sensor::SensorConfig::ideal());
    assert_eq!(opts.config.methods, ["ours", "lerf"], "registry order");
    assert_eq!(opts.config.views, 8);
}
