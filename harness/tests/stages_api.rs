//! The stage plug-in API through the library: a registered table stage's records reach
//! `results.json`, `tables.md` and `report.html` (with its figure); a failing and a
//! panicking stage are recorded per scene and the run goes on.

use harness::config::BenchConfig;
use harness::registry::TableId;
use harness::run::{OutMode, RunOptions, run_benchmark};
use harness::scenes_cmd::Resolution;
use harness::stages::{FigureKind, SceneInput, SceneResult, SceneStage};
use metrics::QueryRecord;

/// Scores "the ground-truth mask" of every object on every eval view against a mask that
/// drops each object's first pixel row: a known IoU per record, so the aggregation is checked.
struct OracleTable1;

impl SceneStage for OracleTable1 {
    fn name(&self) -> &'static str {
        "table1"
    }
    fn table(&self) -> Option<TableId> {
        Some(TableId::Table1)
    }
    fn run(&self, input: &SceneInput<'_, '_>, out: &mut SceneResult) -> anyhow::Result<()> {
        assert_eq!(input.scan().len(), input.config.views as usize);
        assert_eq!(input.update().len(), 5);
        for method in input.methods(TableId::Table1) {
            for (v, frame) in input.eval().iter().enumerate() {
                for o in &input.scene.objects {
                    let gt: Vec<bool> =
                        frame.instance.iter().map(|&i| i == o.instance_id).collect();
                    if !gt.iter().any(|&b| b) {
                        continue;
                    }
                    let first = gt.iter().position(|&b| b).unwrap();
                    let row = first / frame.width() as usize;
                    let w = frame.width() as usize;
                    let pred: Vec<bool> = gt
                        .iter()
                        .enumerate()
                        .map(|(k, &b)| b && k / w != row)
                        .collect();
                    out.query_records.push(QueryRecord {
                        scene: input.scene.name.clone(),
                        method: method.id().to_owned(),
                        query: o.type_name.clone(),
                        target_type: o.type_name.clone(),
                        target_instance: o.instance_id,
                        view: v as u32,
                        iou: metrics::stats::mask_iou(&pred, &gt)?,
                        hit: true,
                        found: true,
                        query_seconds: 0.0,
                    });
                }
            }
        }
        let (path, fig) = input.figure(
            "eval0_rgb.txt",
            "eval view 0 (test figure)",
            FigureKind::RelevanceMap,
        );
        std::fs::write(path, "x")?;
        out.figures.push(fig);
        Ok(())
    }
}

struct Failing;

impl SceneStage for Failing {
    fn name(&self) -> &'static str {
        "table2"
    }
    fn table(&self) -> Option<TableId> {
        Some(TableId::Table2)
    }
    fn run(&self, input: &SceneInput<'_, '_>, out: &mut SceneResult) -> anyhow::Result<()> {
        assert!(
            input.products.table1.get().is_none(),
            "no Table I products without the Table I stage"
        );
        assert_eq!(input.earlier.figures.len(), 1, "earlier stages are visible");
        out.fail("table2", Some("ours"), "recorded by the stage itself");
        anyhow::bail!("NaN in training")
    }
}

/// Produces a NaN IoU: the stage is failed, its records discarded, the aggregate still built.
struct NanStage;

impl SceneStage for NanStage {
    fn name(&self) -> &'static str {
        "table1_nan"
    }
    fn table(&self) -> Option<TableId> {
        Some(TableId::Table1)
    }
    fn run(&self, input: &SceneInput<'_, '_>, out: &mut SceneResult) -> anyhow::Result<()> {
        out.query_records.push(QueryRecord {
            scene: input.scene.name.clone(),
            method: "lerf".into(),
            query: "mug".into(),
            target_type: "mug".into(),
            target_instance: 1,
            view: 0,
            iou: f64::NAN,
            hit: false,
            found: false,
            query_seconds: 0.1,
        });
        Ok(())
    }
}

struct Panicking;

impl SceneStage for Panicking {
    fn name(&self) -> &'static str {
        "table3"
    }
    fn table(&self) -> Option<TableId> {
        Some(TableId::Table3)
    }
    fn run(&self, _: &SceneInput<'_, '_>, _: &mut SceneResult) -> anyhow::Result<()> {
        panic!("index out of bounds")
    }
}

#[test]
fn registered_stages_fill_tables_and_failures_are_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let config = BenchConfig {
        preset: "smoke".into(),
        resolution: Resolution {
            width: 160,
            height: 120,
        },
        methods: vec!["ours".into(), "lseg".into()],
        ..BenchConfig::default()
    }
    .resolve()
    .unwrap();
    let opts = RunOptions {
        config,
        registry: grasper::method::MethodRegistry::builtin(),
        out: tmp.path().join("run"),
        shard: None,
        mode: OutMode::Resume,
        outputs: harness::run::RunOutputs::default(),
    };
    let stages: Vec<Box<dyn SceneStage>> = vec![
        Box::new(OracleTable1),
        Box::new(NanStage),
        Box::new(Failing),
        Box::new(Panicking),
    ];
    let summary = run_benchmark(&opts, &stages, &indicatif::MultiProgress::new()).unwrap();
    let r = &summary.results;
    assert!(r.stages_not_built.is_empty(), "{:?}", r.stages_not_built);
    let methods: Vec<&str> = r.table1.iter().map(|row| row.method.as_str()).collect();
    assert_eq!(methods, ["ours", "lseg"], "registry order");
    let records: Vec<&QueryRecord> = r
        .detail
        .query_records
        .iter()
        .filter(|q| q.method == "ours")
        .collect();
    let expected = records.iter().map(|q| q.iou).sum::<f64>() / records.len() as f64;
    assert!(expected < 1.0 && expected > 0.3, "{expected}");
    assert!((r.table1[0].miou - expected).abs() < 1e-12);
    assert!(r.table1[0].miou_ci.lo <= expected && expected <= r.table1[0].miou_ci.hi);
    assert_eq!(r.table1[0].accuracy, 1.0);
    assert!(r.table2.is_empty() && r.table3.is_empty());
    // The failing stage's own records are discarded with it; its error and the panic stay.
    let f: Vec<(&str, &str)> = r
        .failures
        .iter()
        .map(|f| (f.stage.as_str(), f.reason.as_str()))
        .collect();
    assert_eq!(
        f,
        [
            (
                "table1_nan",
                "non-finite value: query record (lerf, mug, view 0): iou NaN / query_seconds 0.1"
            ),
            ("table2", "NaN in training"),
            ("table3", "panic: index out of bounds")
        ]
    );

    let out = &opts.out;
    let tables = std::fs::read_to_string(out.join("tables.md")).unwrap();
    assert!(
        tables.contains("| ours | ") && tables.contains("| 58.2 | 87.5 |"),
        "{tables}"
    );
    assert!(tables.contains("Table 2 has no rows"), "{tables}");
    assert!(
        tables.contains("| smoke-00 | table3 | — | panic: index out of bounds |"),
        "{tables}"
    );
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("<img src=\"figures/smoke-00/eval0_rgb.txt\""),
        "figure linked"
    );
    assert!(
        html.contains("<svg") && html.contains("Table I: mIoU"),
        "inline plots"
    );
    assert!(!html.contains("(file missing)"));
}
