//! A method defined outside the library crates ([`ggbench_tests::LargestSamMask`]) and
//! registered with one line appears in `bench list`, is accepted by `--methods`, and gets a
//! Table I row through `bench run --preset smoke`; without it the id is refused with the list
//! of registered methods; a second method under one id is refused naming the id.

use std::process::Command;
use std::sync::Arc;

use grasper::method::MethodRegistry;
use serde_json::Value;

fn run(bin: &str, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(bin)
        .args(args)
        .output()
        .expect("run the program");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

const PLUGIN: &str = env!("CARGO_BIN_EXE_ggbench-plugin");
const BENCH: &str = env!("CARGO_BIN_EXE_ggbench");

#[test]
fn the_plugged_in_method_is_listed_accepted_and_gets_a_table1_row() {
    let (code, list, err) = run(PLUGIN, &["list"]);
    assert_eq!(code, 0, "{err}");
    let line = list
        .lines()
        .find(|l| l.trim_start().starts_with("largest-sam-mask"))
        .unwrap_or_else(|| panic!("not listed:\n{list}"));
    assert!(line.contains("largest SAM mask"), "{line}");
    let table1 = list.split("Table 2").next().unwrap_or_default();
    assert!(
        table1.contains("largest-sam-mask"),
        "listed under Table I:\n{list}"
    );

    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let (code, _, err) = run(
        PLUGIN,
        &[
            "run",
            "--preset",
            "smoke",
            "--tables",
            "1",
            "--methods",
            "largest-sam-mask,sam-clip",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert_eq!(code, 0, "{err}");
    let results: Value =
        serde_json::from_slice(&std::fs::read(out.join("results.json")).unwrap()).unwrap();
    let rows = results["table1"].as_array().unwrap();
    let ids: Vec<&str> = rows.iter().filter_map(|r| r["method"].as_str()).collect();
    assert_eq!(
        ids,
        ["sam-clip", "largest-sam-mask"],
        "row order: built-in rows, then the plug-in"
    );
    let row = &rows[1];
    assert!(row["records"].as_u64().unwrap() > 0, "{row}");
    let miou = row["miou"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&miou), "{row}");
    // Its records are Table I query records like any method's.
    let records: Vec<&Value> = results["detail"]["query_records"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["method"] == "largest-sam-mask")
        .collect();
    assert_eq!(records.len() as u64, row["records"].as_u64().unwrap());
    let config: Value =
        serde_json::from_slice(&std::fs::read(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(
        config["method_rows"]["1"]
            .as_array()
            .unwrap()
            .last()
            .unwrap(),
        "largest-sam-mask"
    );
    // Every row of a table carries its one-line statement, the plug-in's included.
    let tables = std::fs::read_to_string(out.join("tables.md")).unwrap();
    let section = tables
        .split("## Table I")
        .nth(1)
        .and_then(|t| t.split("\n## ").next())
        .unwrap_or_default();
    for line in [
        "- `sam-clip`: the 2D pseudo-labels themselves",
        "- `largest-sam-mask`: test plug-in: relevance 1 inside the view's largest SAM mask",
    ] {
        assert!(section.contains(line), "{line}:\n{section}");
    }
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("<li><small><code>largest-sam-mask</code>: test plug-in"),
        "report.html lists the rows"
    );
}

#[test]
fn without_the_plugin_its_id_is_refused_with_the_registered_methods() {
    let (code, _, err) = run(
        BENCH,
        &["run", "--preset", "smoke", "--methods", "largest-sam-mask"],
    );
    assert_eq!(code, 1, "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("unknown method \"largest-sam-mask\"")
            && err.contains("valid methods: ours, lerf, lseg, sam-clip"),
        "{err}"
    );
}

#[test]
fn a_second_method_under_one_id_is_refused_naming_it() {
    let mut r = MethodRegistry::builtin();
    r.register(Arc::new(ggbench_tests::LargestSamMask)).unwrap();
    let e = r
        .register(Arc::new(ggbench_tests::LargestSamMask))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("\"largest-sam-mask\"") && e.contains("twice"),
        "{e}"
    );
}
