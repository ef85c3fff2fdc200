//! Issue 17, the regression gate: `bench compare` through the binary. One smoke run (Table I,
//! `ours` and `lseg`, small images, a tiny training budget) is shared by the comparisons: a
//! planted -0.05 IoU on every `ours` Table I record is a paired regression, the identical run passes `--exact` (a run
//! folder accepted for its results.json), the smoke run against the paper baseline is refused
//! for the preset; files of another schema are refused in either position.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use serde_json::Value;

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

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A paper-preset results file: the paper run of rev f78c70c (before the converged-training
/// defaults; kept as a fixture of another preset and configuration).
fn paper_baseline() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/paper-f78c70c.results.json")
}

/// A folder for this test binary's files, removed at the start of the next test run.
fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("compare_gate");
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    })
}

/// A small training budget (as `run_cli.rs`): the stages run for real, in seconds.
const FAST_TOML: &str = "grasp_trials = 1\n[grasper.geometry]\niterations = 8\n\
                         [grasper.features]\niterations = 4\n";

/// `bench run` arguments of the shared smoke run, into `out`, with `extra` flags.
fn smoke_args(out: &Path, extra: &[&str]) -> Vec<String> {
    let config = scratch().join("fast.toml");
    if !config.exists() {
        std::fs::write(&config, FAST_TOML).unwrap();
    }
    let args = [
        "run",
        "--preset",
        "smoke",
        "--resolution",
        "160x120",
        "--seed",
        "5",
        "--config",
        s(&config),
        "--tables",
        "1",
        "--methods",
        "ours,lseg",
        "--out",
        s(out),
    ];
    args.iter().chain(extra).map(|a| (*a).to_owned()).collect()
}

/// The shared smoke run (Table I, `ours` and `lseg`), made once per test binary.
fn smoke_run() -> &'static Path {
    static RUN: OnceLock<PathBuf> = OnceLock::new();
    RUN.get_or_init(|| {
        let out = scratch().join("smoke");
        let args = smoke_args(&out, &[]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, _, err) = bench(&args);
        assert_eq!(code, 0, "bench {args:?} failed: {err}");
        out
    })
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Writes `v` as `DIR/results.json` (a folder of its own, no config.json) and returns it.
fn write_results(name: &str, v: &Value) -> PathBuf {
    let dir = scratch().join(name);
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("results.json");
    std::fs::write(&p, serde_json::to_string_pretty(v).unwrap()).unwrap();
    p
}

#[test]
fn a_planted_iou_drop_on_every_ours_record_is_a_paired_regression() {
    // The run is the new side; the baseline is the same run with every `ours` IoU 0.05 higher
    // (IoUs stay in [0, 1]: at this budget `ours` scores low), so that every matched `ours`
    // record of the new run is 0.05 worse.
    let run = smoke_run();
    let mut v = read_json(&run.join("results.json"));
    let mut planted = 0;
    for r in v["detail"]["query_records"].as_array_mut().unwrap() {
        if r["method"] == "ours" {
            let iou = r["iou"].as_f64().unwrap();
            assert!(iou <= 0.95, "room for the plant: {iou}");
            r["iou"] = Value::from(iou + 0.05);
            planted += 1;
        }
    }
    assert!(planted > 0, "the smoke run has ours records");
    let base = write_results("planted", &v);
    let html = scratch().join("planted.html");
    let (code, out, err) = bench(&["compare", s(&base), s(run), "--html", s(&html)]);
    assert_eq!(code, 1, "{out}{err}");
    let row = out
        .lines()
        .find(|l| l.starts_with("| table1 | ours | miou |"))
        .unwrap_or_else(|| panic!("{out}"));
    assert!(
        row.contains(&format!("| {planted} |"))
            && row.contains("| -0.0500 | [-0.0500, -0.0500] |")
            && row.ends_with("| Regressed |"),
        "{row}"
    );
    assert!(
        err.contains("1 regression against") && err.contains(": table1 ours miou"),
        "only ours' mIoU regressed: {err}"
    );
    assert!(out.contains("Every record is matched."), "{out}");
    assert!(
        out.contains("note: views, resolution and methods not checked"),
        "{out}"
    );
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(page.contains("<tr class=\"regressed\"><td>table1</td><td>ours</td><td>miou</td>"));
    assert!(!page.contains("NaN") && !out.contains("NaN"));
    assert!(!scratch().join(".planted.html.partial").exists());
    // Exact mode names the changed values.
    let (code, _, err) = bench(&["compare", s(&base), s(run), "--exact"]);
    assert_eq!(code, 1);
    assert!(
        err.contains(&format!("{planted} values differ (--exact)")),
        "{err}"
    );
}

#[test]
fn the_identical_run_passes_exact_and_a_tiny_change_does_not() {
    let run = smoke_run();
    let results = run.join("results.json");
    // A run folder is accepted for its results.json.
    let (code, out, err) = bench(&["compare", s(run), s(&results), "--exact"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(
        out.contains("0 values differ.") && out.contains("0 regressions."),
        "{out}"
    );
    // Memory prints in MiB, times in s; no raw byte counts.
    let mem = out
        .lines()
        .find(|l| l.starts_with("| table1 | ours | peak_memory_bytes |"))
        .unwrap_or_else(|| panic!("{out}"));
    assert!(mem.contains(" MiB |"), "{mem}");
    assert!(out.contains(" s |"), "{out}");

    let mut v = read_json(&results);
    let first = &mut v["detail"]["query_records"][0];
    first["iou"] = Value::from(first["iou"].as_f64().unwrap() + 1e-9);
    let now = write_results("tiny", &v);
    let (code, out, err) = bench(&["compare", s(run), s(&now)]);
    assert_eq!(code, 0, "a 1e-9 change is no paired regression: {out}{err}");
    let (code, out, err) = bench(&["compare", s(run), s(&now), "--exact"]);
    assert_eq!(code, 1, "{out}");
    assert!(
        out.contains("1 values differ.") && out.contains("`iou`"),
        "{out}"
    );
    assert!(err.contains("1 values differ (--exact)"), "{err}");
}

#[test]
fn a_smoke_run_against_the_paper_baseline_is_refused_unless_allowed() {
    let run = smoke_run();
    let base = paper_baseline();
    let (code, out, err) = bench(&["compare", s(&base), s(run)]);
    assert_eq!(code, 2, "{out}{err}");
    assert!(out.is_empty(), "nothing compared: {out}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with("error: refusing to compare ")
            && err.contains("they differ in preset: paper vs smoke, seed: 0 vs 5, config_hash: ")
            && err.contains("pass --allow-mismatch"),
        "{err}"
    );
    let (code, out, err) = bench(&["compare", s(&base), s(run), "--allow-mismatch"]);
    assert_eq!(
        code, 1,
        "paper's records are missing from a smoke run: {err}"
    );
    let top: Vec<&str> = out.lines().skip(2).take(3).collect();
    assert_eq!(
        top[0], "- MISMATCH (compared anyway, --allow-mismatch): preset: paper vs smoke",
        "{out}"
    );
    assert!(
        out.contains("only in the baseline (e.g. (paper-00, "),
        "{out}"
    );

    // Views, resolution and methods come from the config.json beside results.json.
    let dir = scratch().join("views");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(run.join("results.json"), dir.join("results.json")).unwrap();
    let mut config = read_json(&run.join("config.json"));
    config["config"]["views"] = Value::from(8);
    std::fs::write(dir.join("config.json"), config.to_string()).unwrap();
    let (code, _, err) = bench(&["compare", s(run), s(&dir)]);
    assert_eq!(code, 2);
    assert!(err.contains("they differ in views: 16 vs 8;"), "{err}");
}

#[test]
fn files_of_another_schema_or_shape_are_refused_naming_them() {
    let base = paper_baseline();
    let other = write_results("other", &serde_json::json!({"schema": "other/v9"}));
    for args in [[s(&other), s(&base)], [s(&base), s(&other)]] {
        let (code, out, err) = bench(&["compare", args[0], args[1]]);
        assert_eq!(code, 2, "{out}{err}");
        assert!(out.is_empty(), "{out}");
        assert_eq!(
            err.trim_end(),
            format!(
                "error: {}: schema \"other/v9\" is not \"ggbench-results/v1\", the schema this \
                 build writes; refusing to compare",
                other.display()
            )
        );
    }
    let bare = write_results("bare", &serde_json::json!({"schema": "ggbench-results/v1"}));
    let (code, _, err) = bench(&["compare", s(&base), s(&bare)]);
    assert_eq!(code, 2);
    assert!(
        err.contains("bare/results.json: not a ggbench results file: missing field"),
        "missing tables are not empty tables: {err}"
    );
    let corrupt = scratch().join("corrupt.json");
    std::fs::write(&corrupt, "{\"schema\": ").unwrap();
    let (code, _, err) = bench(&["compare", s(&corrupt), s(&base)]);
    assert_eq!(code, 2);
    assert!(
        err.contains("corrupt.json: not a ggbench results file"),
        "{err}"
    );
    let none = scratch().join("none.json");
    let (code, _, err) = bench(&["compare", s(&none), s(&base)]);
    assert_eq!(code, 2);
    assert!(
        err.contains("cannot read") && err.contains("none.json"),
        "{err}"
    );
    let empty = scratch().join("empty-folder");
    std::fs::create_dir_all(&empty).unwrap();
    let (code, _, err) = bench(&["compare", s(&base), s(&empty)]);
    assert_eq!(code, 2);
    assert!(err.contains("is a folder without results.json"), "{err}");
}

#[test]
fn run_with_a_baseline_compares_into_its_report_and_refuses_another_preset_first() {
    let base = smoke_run().join("results.json");
    // The same run again, against the first: paired, no regression, a section in the report.
    let out = scratch().join("with-baseline");
    let args = smoke_args(&out, &["--baseline", s(&base)]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, _, err) = bench(&args);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("against baseline"), "{err}");
    let md = std::fs::read_to_string(out.join("compare.md")).unwrap();
    assert!(md.contains("| table1 | ours | miou |"), "{md}");
    // Same seed and configuration: no rate or record differs; only a wall time may exceed its
    // tolerance (the tests share the cores).
    for line in md
        .lines()
        .filter(|l| l.contains("| Regressed |") || l.contains("| Missing |"))
    {
        assert!(
            ["seconds", "time_per_query_s", "time_s"]
                .iter()
                .any(|t| line.contains(t)),
            "{line}"
        );
    }
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("<h2>Against baseline"),
        "the report has the section"
    );
    assert!(html.trim_end().ends_with("</html>"));
    // Another preset's baseline is refused before any scene runs.
    let refused = scratch().join("refused-baseline");
    let args = smoke_args(&refused, &["--baseline", s(&paper_baseline())]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, _, err) = bench(&args);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--baseline") && err.contains("preset: paper vs smoke"),
        "{err}"
    );
    assert!(
        !refused.join("per_scene").exists(),
        "nothing ran before the refusal"
    );
    // A shard holds only some scenes: compared with a whole baseline, every other record
    // would count as missing.
    let args = smoke_args(&refused, &["--baseline", s(&base), "--shard", "1/2"]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, _, err) = bench(&args);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--baseline compares a whole run"), "{err}");
    assert!(!refused.join("per_scene").exists());
}
