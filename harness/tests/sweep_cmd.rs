//! `bench sweep` (issue 20) end to end, at its cheapest (the smoke scene, Table I's two
//! methods without a field): a two-point sweep sharded in two and collected equals the
//! unsharded sweep but for its wall times; a killed sweep resumes without recomputing its
//! finished points; bad sweeps are refused in one line before any work.

use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn bench() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bench"))
}

/// The cheap two-point sweep every test runs.
const SWEEP: [&str; 8] = [
    "sweep",
    "--preset",
    "smoke",
    "--tables",
    "1",
    "--methods",
    "lseg,sam-clip",
    "--vary=model_error_scale=0,1",
];

fn ok(o: &Output, what: &str) {
    assert!(
        o.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A JSON document without its wall times (keys ending in `seconds` or `_s`, and the
/// `timings` section, which differ from run to run).
fn without_times(v: serde_json::Value) -> serde_json::Value {
    match v {
        serde_json::Value::Object(m) => m
            .into_iter()
            .filter(|(k, _)| !(k.ends_with("seconds") || k.ends_with("_s") || k == "timings"))
            .map(|(k, v)| (k, without_times(v)))
            .collect(),
        serde_json::Value::Array(a) => a.into_iter().map(without_times).collect(),
        other => other,
    }
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    without_times(serde_json::from_str(&text).unwrap())
}

#[test]
fn a_sweep_sharded_in_two_and_collected_equals_the_unsharded_sweep() {
    let tmp = tempfile::tempdir().unwrap();
    let whole = tmp.path().join("whole");
    // The unsharded sweep takes its keys from a [sweep] section.
    let config = tmp.path().join("sweep.toml");
    std::fs::write(&config, "[sweep]\nvary = [\"model_error_scale=0,1\"]\n").unwrap();
    let o = bench()
        .args(&SWEEP[..7])
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(&whole)
        .output()
        .unwrap();
    ok(&o, "the unsharded sweep");
    let shards: Vec<_> = (1..=2)
        .map(|i| {
            let dir = tmp.path().join(format!("shard{i}"));
            let o = bench()
                .args(SWEEP)
                .args(["--shard", &format!("{i}/2"), "--out"])
                .arg(&dir)
                .output()
                .unwrap();
            ok(&o, "a shard");
            assert!(!dir.join("sweep.json").exists(), "a shard is not the sweep");
            dir
        })
        .collect();
    let merged = tmp.path().join("merged");
    let o = bench()
        .arg("merge")
        .arg(&merged)
        .args(&shards)
        .output()
        .unwrap();
    ok(&o, "bench merge of the sweep shards");
    let collected = tmp.path().join("collected");
    let o = bench()
        .args(["sweep", "--collect"])
        .args(&shards)
        .arg("--out")
        .arg(&collected)
        .output()
        .unwrap();
    ok(&o, "bench sweep --collect");
    let expected = json(&whole.join("sweep.json"));
    assert_eq!(expected["points"].as_array().unwrap().len(), 2);
    // The ideal 2D models must beat the documented ones somewhere, or nothing was swept.
    assert_ne!(
        expected["points"][0]["table1"], expected["points"][1]["table1"],
        "the two points gave the same Table I"
    );
    for out in [&merged, &collected] {
        assert_eq!(json(&out.join("sweep.json")), expected, "{}", out.display());
        for point in ["model_error_scale-0", "model_error_scale-1"] {
            let r = |d: &Path| json(&d.join("points").join(point).join("results.json"));
            assert_eq!(r(out), r(&whole), "{point} of {}", out.display());
        }
        for f in ["sweep.md", "sweep.html"] {
            assert!(out.join(f).is_file(), "{f} missing in {}", out.display());
        }
    }
    let html = std::fs::read_to_string(collected.join("sweep.html")).unwrap();
    assert!(
        html.contains("<svg") && html.contains("Table I: mIoU"),
        "no plot"
    );
    assert!(html.contains("ours") || html.contains("lseg"));
}

#[test]
fn a_killed_sweep_resumes_without_recomputing_its_finished_points() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sweep");
    let first = out
        .join("points")
        .join("model_error_scale-0")
        .join("results.json");
    let mut child = bench()
        .args(SWEEP)
        .arg("--out")
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !first.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "the first point never finished"
        );
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the sweep ended ({status}) before its first point was written");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let scene_file = out
        .join("points")
        .join("model_error_scale-0")
        .join("per_scene")
        .join("smoke-00.json");
    let before = std::fs::metadata(&scene_file).unwrap().modified().unwrap();
    let o = bench().args(SWEEP).arg("--out").arg(&out).output().unwrap();
    ok(&o, "the resumed sweep");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("point model_error_scale-0 (1/2): 0 scenes computed, 1 resumed"),
        "{stderr}"
    );
    let after = std::fs::metadata(&scene_file).unwrap().modified().unwrap();
    assert_eq!(before, after, "the finished point was computed again");
    assert!(out.join("sweep.json").is_file());
    // Another sweep into the same folder is refused.
    let o = bench()
        .args(&SWEEP[..7])
        .args(["--vary", "model_error_scale=0,2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("holds another sweep"));
}

#[test]
fn bad_sweeps_are_refused_in_one_line_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("never");
    for (vary, says) in [
        (
            vec!["frobs=1,2"],
            "unknown sweep key `frobs`; valid keys: views (integers in 1..=16)",
        ),
        (vec!["views=4,8.5"], "`views` takes integers in 1..=16"),
        (
            vec!["sensor_noise_scale=0,9"],
            "`sensor_noise_scale` takes numbers in [0, 8]",
        ),
        (vec!["clutter=0,2"], "`clutter` takes numbers in [0, 1]"),
        (
            vec!["theta_thre_deg=-5,90"],
            "`theta_thre_deg` takes degrees in (0, 180]",
        ),
        (vec!["views=8"], "at least two points"),
        (
            vec!["views=4,8", "clutter=0,1", "model_error_scale=0,1"],
            "at most 2 swept keys",
        ),
        (vec![], "needs --vary"),
    ] {
        let mut cmd = bench();
        cmd.args(["sweep", "--preset", "smoke", "--out"]).arg(&out);
        for v in &vary {
            cmd.args(["--vary", v]);
        }
        let o = cmd.output().unwrap();
        assert!(!o.status.success(), "{vary:?} must fail");
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(stderr.trim().lines().count(), 1, "{vary:?}: {stderr}");
        assert!(stderr.contains(says), "{vary:?}: {stderr}");
        assert!(!out.exists(), "{vary:?}: wrote {}", out.display());
    }
    // A [sweep] section is for bench sweep only.
    let config = tmp.path().join("sweep.toml");
    std::fs::write(&config, "[sweep]\nvary = [\"views=4,8\"]\n").unwrap();
    let o = bench()
        .args(["run", "--preset", "smoke", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("[sweep] section is read by bench sweep"));
    assert!(!out.exists());
    // --plan prints a command per job (2 points x 1 scene) and the collecting command.
    let o = bench()
        .args(SWEEP)
        .arg("--plan")
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    ok(&o, "--plan");
    let stdout = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 3, "{stdout}");
    assert!(lines[0].ends_with("--shard 1/2") && lines[1].ends_with("--shard 2/2"));
    assert!(lines[2].contains("sweep --collect"));
    assert!(!out.exists(), "--plan ran something");
}
