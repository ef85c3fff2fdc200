//! The figures stage (paper Figs. 3, 4, 5): a smoke run through the binary writes the PNGs,
//! they decode at the expected sizes, the per-scene results and `results.json` list them with
//! their kinds, `report.html` shows them, and the Fig. 3 captions carry Table I's IoUs. Runs
//! without `ours` draw only the relevance maps; a figure that cannot be written is a recorded
//! failure of stage `figures` and the other figures are still drawn.

use std::path::Path;
use std::process::Command;

use harness::config::BenchConfig;
use harness::figures::{FiguresStage, draw::PANEL_GAP_PX};
use harness::registry::TableId;
use harness::run::{OutMode, RunOptions, run_benchmark};
use harness::scenes_cmd::Resolution;
use harness::stages::{SceneInput, SceneResult, SceneStage};
use harness::table1::Table1Stage;
use serde_json::Value;

/// Image size of the test runs; panels are at full size (160 <= 320 px).
const RES: &str = "160x120";
const PANEL: (u32, u32) = (160, 120);

/// The small training budget of `run_cli.rs`, with the relevance threshold lowered to 0.3:
/// on so short a training at 160 x 120 no `ours` relevance reaches the paper's 0.85, and
/// Fig. 5 needs an object cloud.
const FAST_TOML: &str = "grasp_trials = 1\n[grasper.geometry]\niterations = 8\n\
                         [grasper.features]\niterations = 4\n[grasper.query]\nthreshold = 0.3\n";

/// The smoke preset's one scene.
const SCENE: &str = "smoke-00";

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn strip_width(panels: u32) -> u32 {
    panels * PANEL.0 + (panels - 1) * PANEL_GAP_PX
}

/// A figure strip's layout: `images` panels of [`PANEL`] size and `panels` titled panels in
/// all (the rest colour bars or a legend), under a title band of one or two 10 px lines.
fn assert_strip(run: &Path, figure: &Value, images: u32, panels: usize) {
    let (w, h) = png_size(run, figure);
    let extra = panels as u32 - images;
    assert!(
        w > strip_width(images) + PANEL_GAP_PX * extra,
        "{figure}: width {w}"
    );
    assert!(
        [PANEL.1 + 12, PANEL.1 + 22].contains(&h),
        "{figure}: height {h}"
    );
    let titles = figure["panels"].as_array().unwrap();
    assert_eq!(titles.len(), panels, "{figure}");
    assert!(
        titles
            .iter()
            .all(|t| !t.as_str().unwrap().trim().is_empty()),
        "{figure}"
    );
}

/// The figures of kind `kind` in a list of figure entries.
fn of_kind<'a>(figures: &'a [Value], kind: &str) -> Vec<&'a Value> {
    figures.iter().filter(|f| f["kind"] == kind).collect()
}

/// Decodes a figure and returns its size.
fn png_size(run: &Path, figure: &Value) -> (u32, u32) {
    let path = run.join(figure["path"].as_str().unwrap());
    let img = image::open(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    (img.width(), img.height())
}

/// The number after `label (IoU ` in a caption.
fn caption_iou(caption: &str, label: &str) -> f64 {
    let key = format!("{label} (IoU ");
    let at = caption
        .find(&key)
        .unwrap_or_else(|| panic!("no {key:?} in {caption}"));
    let rest = &caption[at + key.len()..];
    rest[..rest.find(')').unwrap()].parse().unwrap()
}

/// The quoted query of a Fig. 3 caption.
fn caption_query(caption: &str) -> &str {
    let at = caption.find("query \"").unwrap() + "query \"".len();
    &caption[at..at + caption[at..].find('"').unwrap()]
}

/// The eval view index of a caption (`eval view N`).
fn caption_view(caption: &str) -> u64 {
    let at = caption.find("eval view ").unwrap() + "eval view ".len();
    let digits: String = caption[at..]
        .chars()
        .take_while(char::is_ascii_digit)
        .collect();
    digits.parse().unwrap()
}

/// `bench run` of the smoke preset (Table I: ours, lseg, sam-clip) into `run`.
fn smoke_run(run: &Path, config: &Path, threads: &str) {
    let out = Command::new(env!("CARGO_BIN_EXE_bench"))
        .args([
            "run",
            "--preset",
            "smoke",
            "--resolution",
            RES,
            "--seed",
            "5",
        ])
        .args(["--config", config.to_str().unwrap(), "--threads", threads])
        .args(["--tables", "1", "--methods", "ours,lseg,sam-clip"])
        .args(["--out", run.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn smoke_run_writes_figs_3_4_5_listed_and_shown_in_the_report() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let config = tmp.path().join("fast.toml");
    std::fs::write(&config, FAST_TOML).unwrap();
    smoke_run(&run, &config, "2");

    let per = read_json(&run.join("per_scene").join(format!("{SCENE}.json")));
    let stages: Vec<&str> = per["stages_completed"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect();
    assert_eq!(stages, ["perception_2d", "table1", "figures"]);
    let failures = per["failures"].as_array().unwrap();
    assert!(failures.is_empty(), "{failures:?}");
    let figures = per["figures"].as_array().unwrap().clone();

    // Fig. 3: one strip per query, [RGB | GT | ours | lseg | sam-clip], Table I's IoUs.
    let fig3 = of_kind(&figures, "relevance_map");
    assert!((1..=3).contains(&fig3.len()), "{fig3:?}");
    let records = per["query_records"].as_array().unwrap();
    let mut queries = Vec::new();
    for f in &fig3 {
        // RGB, ground truth, three methods, the relevance colour bar.
        assert_strip(&run, f, 5, 6);
        let caption = f["caption"].as_str().unwrap();
        assert!(
            caption.contains(" | ground truth: ") && caption.contains(" | ours (IoU "),
            "{caption}"
        );
        let (query, view) = (caption_query(caption), caption_view(caption));
        queries.push(query.to_owned());
        for method in ["ours", "lseg", "sam-clip"] {
            let record = records
                .iter()
                .find(|r| r["method"] == method && r["query"] == query && r["view"] == view)
                .unwrap_or_else(|| panic!("no Table I record of {method} {query} view {view}"));
            let table = record["iou"].as_f64().unwrap();
            let shown = caption_iou(caption, method);
            assert!(
                (shown - table).abs() <= 5e-4,
                "{method} {query}: caption IoU {shown}, Table I {table}"
            );
        }
    }
    queries.dedup();
    assert_eq!(
        queries.len(),
        fig3.len(),
        "one figure per query: {queries:?}"
    );

    // Fig. 4: five panels and finite errors in the caption.
    let fig4 = of_kind(&figures, "depth_normal");
    assert_eq!(fig4.len(), 1, "{figures:?}");
    // Five renders, colour bars for depth and error.
    assert_strip(&run, fig4[0], 5, 7);
    let caption = fig4[0]["caption"].as_str().unwrap();
    assert!(
        caption.contains(" mm, mean normal angle error ") && !caption.contains("NaN"),
        "{caption}"
    );

    // Fig. 5: before | after, with counts.
    let fig5 = of_kind(&figures, "grasp_proposals");
    assert_eq!(fig5.len(), 1, "{figures:?}");
    // Before and after the filter, the legend.
    assert_strip(&run, fig5[0], 2, 3);
    let caption = fig5[0]["caption"].as_str().unwrap();
    assert!(
        caption.contains(" proposals, ") && caption.contains(" feasible after the normal filter"),
        "{caption}"
    );

    // results.json lists the same figures; report.html shows each one.
    let results = read_json(&run.join("results.json"));
    assert_eq!(results["figures"].as_array().unwrap(), &figures);
    let html = std::fs::read_to_string(run.join("report.html")).unwrap();
    for f in &figures {
        let path = f["path"].as_str().unwrap();
        assert!(path.starts_with(&format!("figures/{SCENE}/")), "{path}");
        assert!(html.contains(&format!("<img src=\"{path}\"")), "{path}");
    }
    assert!(!html.contains("(file missing)"));

    // Same seed, one thread: the same figures, byte for byte.
    let again = tmp.path().join("again");
    smoke_run(&again, &config, "1");
    let per1 = read_json(&again.join("per_scene").join(format!("{SCENE}.json")));
    assert_eq!(per1["figures"].as_array().unwrap(), &figures);
    for f in &figures {
        let path = f["path"].as_str().unwrap();
        let (a, b) = (
            std::fs::read(run.join(path)).unwrap(),
            std::fs::read(again.join(path)).unwrap(),
        );
        assert!(a == b, "{path} differs between 2 and 1 threads");
    }
}

/// A library run of Table I (small budget) and the figures stage, plus `extra` stages between.
fn library_run(
    dir: &Path,
    methods: &[&str],
    extra: Vec<Box<dyn SceneStage>>,
) -> harness::run::RunResults {
    let mut config = BenchConfig {
        preset: "smoke".into(),
        resolution: Resolution {
            width: PANEL.0,
            height: PANEL.1,
        },
        tables: vec![TableId::Table1],
        methods: methods.iter().map(|m| (*m).to_owned()).collect(),
        ..BenchConfig::default()
    };
    config.grasper.geometry.iterations = Some(8);
    config.grasper.features.iterations = Some(4);
    let opts = RunOptions {
        config: config.resolve().unwrap(),
        registry: grasper::method::MethodRegistry::builtin(),
        out: dir.to_path_buf(),
        shard: None,
        mode: OutMode::Resume,
        outputs: harness::run::RunOutputs::default(),
    };
    let mut stages: Vec<Box<dyn SceneStage>> = vec![Box::new(Table1Stage)];
    stages.extend(extra);
    stages.push(Box::new(FiguresStage));
    run_benchmark(&opts, &stages, &indicatif::MultiProgress::new())
        .unwrap()
        .results
}

#[test]
fn without_ours_only_the_baselines_relevance_maps_are_drawn() {
    let tmp = tempfile::tempdir().unwrap();
    let r = library_run(&tmp.path().join("run"), &["lseg", "sam-clip"], Vec::new());
    assert!(r.failures.is_empty(), "{:?}", r.failures);
    let figures: Vec<Value> = r
        .figures
        .iter()
        .map(|f| serde_json::to_value(f).unwrap())
        .collect();
    let fig3 = of_kind(&figures, "relevance_map");
    assert!(!fig3.is_empty());
    for f in fig3 {
        assert_strip(&tmp.path().join("run"), f, 4, 5);
        let caption = f["caption"].as_str().unwrap();
        assert!(
            caption.contains(" | ground truth: ")
                && caption.contains(" | lseg (IoU ")
                && !caption.contains("ours"),
            "{caption}"
        );
    }
    assert_eq!(
        figures.len(),
        of_kind(&figures, "relevance_map").len(),
        "no Fig. 4/5"
    );
}

/// Puts a folder where Fig. 4's PNG goes, so writing it fails.
struct BlockFig4;

impl SceneStage for BlockFig4 {
    fn name(&self) -> &'static str {
        "block_fig4"
    }
    fn table(&self) -> Option<TableId> {
        None
    }
    fn run(&self, input: &SceneInput<'_, '_>, _: &mut SceneResult) -> anyhow::Result<()> {
        std::fs::create_dir_all(input.figures_dir.join("fig4_depth_normals.png"))?;
        Ok(())
    }
}

#[test]
fn a_figure_that_cannot_be_written_is_a_failure_of_stage_figures() {
    let tmp = tempfile::tempdir().unwrap();
    let r = library_run(
        &tmp.path().join("run"),
        &["ours", "lseg"],
        vec![Box::new(BlockFig4)],
    );
    let failures: Vec<_> = r.failures.iter().filter(|f| f.stage == "figures").collect();
    assert_eq!(failures.len(), 1, "{:?}", r.failures);
    assert!(
        failures[0].reason.contains("Fig. 4")
            && failures[0].reason.contains("fig4_depth_normals.png"),
        "{}",
        failures[0].reason
    );
    let kinds: Vec<String> = r
        .figures
        .iter()
        .map(|f| {
            serde_json::to_value(f.kind)
                .unwrap()
                .as_str()
                .unwrap()
                .to_owned()
        })
        .collect();
    assert!(kinds.iter().any(|k| k == "relevance_map"), "{kinds:?}");
    assert!(kinds.iter().all(|k| k != "depth_normal"), "{kinds:?}");
}
