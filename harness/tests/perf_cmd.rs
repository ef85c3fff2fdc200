//! `bench perf` (issue 18) end to end, at its cheapest: bad input is refused in one line
//! before any work; the memory part runs a child `bench run` of one method and reads its
//! peak resident set and training-array account into `OUT/perf.json` and `OUT/perf.md`; `bench
//! compare` of two perf files passes against itself, flags a grown memory value as a regression
//! (exit 1) and refuses a perf file against a results file (exit 2).

use std::process::Command;

fn bench() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bench"))
}

#[test]
fn bad_presets_parts_and_methods_are_refused_in_one_line() {
    for (args, expect) in [
        (vec!["perf", "--preset", "nope"], "paper, quick, smoke"),
        (vec!["perf", "--backend", "tpu"], "all, cpu, wgpu"),
        (vec!["perf", "--skip", "everything"], "raster"),
        (
            vec!["perf", "--methods", "nope", "--skip", "raster"],
            "not a Table I method",
        ),
    ] {
        let o = bench().args(&args).output().unwrap();
        assert!(!o.status.success(), "{args:?} must fail");
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(expect), "{args:?}: {stderr}");
    }
}

#[test]
fn the_memory_part_measures_a_child_run_and_compare_gates_on_it() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("perf");
    let o = bench()
        .args([
            "perf",
            "--preset",
            "smoke",
            "--backend",
            "cpu",
            "--repeats",
            "1",
            "--skip",
            "raster,iterations,reconstruction,query,stages,protocol",
            "--methods",
            "lseg",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("perf.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["schema"], "ggbench-perf/v1");
    assert_eq!(v["scene"], "smoke-00");
    let memory = v["memory"].as_array().unwrap();
    assert_eq!(memory.len(), 1, "{text}");
    assert_eq!(memory[0]["method"], "lseg");
    assert!(memory[0]["training_arrays_bytes"].as_u64().unwrap() > 0);
    if cfg!(unix) {
        // The child holds at least its captured frames: far more than 10 MiB.
        assert!(
            memory[0]["peak_rss_bytes"].as_u64().unwrap() > 10 << 20,
            "{text}"
        );
    }
    let table = std::fs::read_to_string(out.join("perf.md")).unwrap();
    assert!(table.contains("| lseg |"), "{table}");
    assert!(table.contains("raster: skipped (--skip)"), "{table}");

    let same = bench()
        .args(["compare"])
        .arg(&out)
        .arg(out.join("perf.json"))
        .output()
        .unwrap();
    assert_eq!(
        same.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&same.stderr)
    );
    assert!(String::from_utf8_lossy(&same.stdout).contains("no regression"));

    let mut grown = v.clone();
    let arrays = grown["memory"][0]["training_arrays_bytes"]
        .as_u64()
        .unwrap();
    grown["memory"][0]["training_arrays_bytes"] = (2 * arrays).into();
    let grown_path = tmp.path().join("grown.json");
    std::fs::write(&grown_path, serde_json::to_string(&grown).unwrap()).unwrap();
    let worse = bench()
        .args(["compare"])
        .arg(&out)
        .arg(&grown_path)
        .output()
        .unwrap();
    assert_eq!(worse.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&worse.stdout).contains("| regressed |"));

    let results = tmp.path().join("results.json");
    std::fs::write(&results, r#"{"schema": "ggbench-results/v1"}"#).unwrap();
    let mixed = bench()
        .args(["compare"])
        .arg(&out)
        .arg(&results)
        .output()
        .unwrap();
    assert_eq!(mixed.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&mixed.stderr).contains("bench perf file"));
}
