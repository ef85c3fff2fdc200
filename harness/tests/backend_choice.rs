//! `--backend` (issue 22): a wgpu backend that cannot open is refused in one line before any
//! work, naming the adapters tried; with the `wgpu` feature and an adapter (llvmpipe in CI),
//! `bench perf` times it next to the CPU.

use std::process::Command;

fn bench() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bench"))
}

#[test]
fn a_wgpu_backend_that_cannot_open_is_refused_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let o = bench()
        .args(["run", "--preset", "smoke", "--backend", "wgpu", "--out"])
        .arg(&out)
        .env("GGBENCH_WGPU_ADAPTER", "no-such-adapter-anywhere")
        .output()
        .unwrap();
    assert!(!o.status.success(), "must fail");
    let stderr = String::from_utf8_lossy(&o.stderr);
    let line = stderr
        .lines()
        .find(|l| l.contains("rasterizer backend"))
        .unwrap_or_else(|| panic!("no backend error in {stderr}"));
    if cfg!(feature = "wgpu") {
        assert!(
            line.contains("no wgpu adapter named like \"no-such-adapter-anywhere\"")
                && line.contains("tried:"),
            "{line}"
        );
    } else {
        assert!(line.contains("not built into this binary"), "{line}");
    }
    assert!(!out.exists(), "nothing is written before the backend opens");
}

#[test]
fn bench_perf_times_every_backend_that_opens() {
    let o = bench()
        .args([
            "perf",
            "--gaussians",
            "2000",
            "--repeats",
            "1",
            "--skip",
            "iterations,reconstruction,query,stages,memory,protocol",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("2000 Gaussians"), "{stdout}");
    assert!(
        stdout.contains("| `raster_forward_s` | cpu rgb+depth |"),
        "{stdout}"
    );
    let wgpu_timed = stdout.contains("| `raster_forward_s` | wgpu rgb+depth |");
    let wgpu_refused = stdout.contains("- wgpu: ");
    assert!(
        wgpu_timed != wgpu_refused,
        "wgpu is timed or says why not: {stdout}"
    );
    if cfg!(not(feature = "wgpu")) {
        assert!(wgpu_refused, "{stdout}");
    }
}

/// Geometry and feature training with the wgpu backend keep the field, its gradient and Adam on
/// the device (`Residency::Device`; the features on the full-rasterizer path) and follow the
/// CPU: on the smoke scene at 80 x 60, 15 geometry iterations end at the same loss to 1 % with
/// the means apart by under 1 % of how far they moved, and 10 `ours` feature iterations at the same distillation and
/// contrastive losses to 1 %.
#[cfg(feature = "wgpu")]
#[test]
fn fields_train_on_the_device_and_follow_the_cpu() {
    use grasper::features::{FeatureConfig, FeatureVariant, ViewSupervision, train_features};
    use grasper::geometry::{GeometryConfig, Residency, train_geometry};
    use perception::{Models2dConfig, SceneContext, SimModels2d, Vocabulary};
    let backend = match splat::Backend::select(splat::BackendChoice::Wgpu) {
        Ok(b) => b,
        Err(e) => {
            println!("skipped: no wgpu adapter ({e})");
            return;
        }
    };
    println!("wgpu adapter: {}", backend.device_name());
    let catalogue = scenes::catalogue::Catalogue::standard();
    let (scene, frames) = grasper::fixtures::capture_preset_scene(
        scenes::presets::Preset::Smoke,
        0,
        3,
        (160, 120),
        scenes::sensor::SensorConfig::ideal(),
        &catalogue,
    )
    .expect("smoke scene");
    let scans: Vec<&scenes::frame::Frame> = frames
        .iter()
        .filter(|f| f.camera.role == scenes::camera::ViewRole::Scan)
        .collect();
    let config = GeometryConfig {
        iterations: Some(15),
        train_downsample: 2,
        ..GeometryConfig::default()
    };
    let cpu = train_geometry(&scans, &config, &splat::Backend::CPU).expect("cpu geometry");
    let gpu = train_geometry(&scans, &config, &backend).expect("wgpu geometry");
    assert_eq!(cpu.stats.residency, Residency::Host);
    assert_eq!(
        gpu.stats.residency,
        Residency::Device,
        "no densification: on the device"
    );
    assert_eq!(gpu.field.len(), cpu.field.len());
    let gap = (gpu.stats.final_loss - cpu.stats.final_loss).abs() / cpu.stats.final_loss;
    println!(
        "geometry, {} Gaussians, 15 iterations: cpu loss {:.5}, device-resident {:.5} ({:.3} %)",
        cpu.field.len(),
        cpu.stats.final_loss,
        gpu.stats.final_loss,
        100.0 * gap
    );
    assert!(gap <= 0.01, "losses differ by {:.3} %", 100.0 * gap);
    // Adam's early steps are nearly sign steps, so a coordinate whose gradient is at rounding
    // level can step either way on either backend: judge the means as a whole, against how far
    // training moved them.
    let start = grasper::geometry::initial_field(&scans, &config).expect("initial field");
    let mean_abs = |a: &[f32], b: &[f32]| -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| f64::from((x - y).abs()))
            .sum::<f64>()
            / a.len() as f64
    };
    let moved_m = mean_abs(&cpu.field.means, &start.means);
    let apart_m = mean_abs(&gpu.field.means, &cpu.field.means);
    let far = gpu
        .field
        .means
        .iter()
        .zip(&cpu.field.means)
        .filter(|(a, b)| (*a - *b).abs() > 1e-4)
        .count() as f64
        / cpu.field.means.len() as f64;
    println!(
        "geometry: means moved {moved_m:.2e} m on average, backends {apart_m:.2e} m apart; \
         {:.3} % of coordinates more than 0.1 mm apart",
        100.0 * far
    );
    assert!(apart_m <= 0.01 * moved_m, "the means follow the CPU's");
    assert!(
        far <= 0.01,
        "{:.3} % of coordinates more than 0.1 mm apart",
        100.0 * far
    );

    // `ours` features on the CPU-trained geometry, full-rasterizer path.
    let models = SimModels2d::new(
        Vocabulary::from_catalogue(&catalogue),
        &Models2dConfig::ideal(),
        3,
    )
    .expect("models");
    let ctx = SceneContext::from_scene(0, &scene, models.text.vocabulary()).expect("context");
    let outs = grasper::eval::perceive(&scans, &ctx, &models).expect("2d models");
    let sup: Vec<ViewSupervision<'_>> = scans
        .iter()
        .zip(&outs)
        .map(|(frame, o)| ViewSupervision {
            frame,
            features: &o.features,
            patches: None,
            dense_clip: None,
        })
        .collect();
    let features = FeatureConfig {
        iterations: Some(10),
        ..FeatureConfig::default()
    };
    let train = |b: &splat::Backend| {
        train_features(&cpu.field, &sup, FeatureVariant::Ours, &features, b).expect("features")
    };
    let (_, cpu_f) = train(&splat::Backend::CPU);
    let (_, gpu_f) = train(&backend);
    assert_eq!(cpu_f.residency, Residency::Host);
    assert_eq!(
        gpu_f.residency,
        Residency::Device,
        "32-d latents stay on the device"
    );
    for (what, c, g) in [
        (
            "distillation",
            cpu_f.final_distill_loss,
            gpu_f.final_distill_loss,
        ),
        (
            "contrastive",
            cpu_f.final_contrastive_loss,
            gpu_f.final_contrastive_loss,
        ),
    ] {
        let gap = (g - c).abs() / c.abs().max(1e-6);
        println!(
            "features: {what} loss cpu {c:.5}, device-resident {g:.5} ({:.3} %)",
            100.0 * gap
        );
        assert!(gap <= 0.01, "{what} losses differ by {:.3} %", 100.0 * gap);
    }
}

/// `bench run --preset smoke --tables 1 --resolution 160x120` on `backend` into a fresh
/// folder under `tmp`, with `env` set; returns `results.json`.
#[cfg(feature = "wgpu")]
fn smoke_table1(
    tmp: &std::path::Path,
    name: &str,
    backend: &[&str],
    env: &[(&str, &str)],
) -> serde_json::Value {
    let out = tmp.join(name);
    let o = bench()
        .args([
            "run",
            "--preset",
            "smoke",
            "--tables",
            "1",
            "--resolution",
            "160x120",
            "--backend",
        ])
        .args(backend)
        .arg("--out")
        .arg(&out)
        .envs(env.iter().copied())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let text = std::fs::read_to_string(out.join("results.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// The CPU run of [`smoke_table1`], made once for the tests of this file that compare with it.
#[cfg(feature = "wgpu")]
fn cpu_smoke_table1() -> &'static serde_json::Value {
    static RUN: std::sync::OnceLock<serde_json::Value> = std::sync::OnceLock::new();
    RUN.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        smoke_table1(tmp.path(), "cpu", &["cpu"], &[])
    })
}

/// A Table I row without its timings (which differ from run to run).
#[cfg(feature = "wgpu")]
fn untimed(row: &serde_json::Value) -> serde_json::Value {
    let mut row = row.clone();
    if let Some(o) = row.as_object_mut() {
        o.retain(|k, _| !k.ends_with("_s") && !k.ends_with("_seconds"));
    }
    row
}

/// A device lost during the geometry training (injected: `GGBENCH_WGPU_FAULT=lose-after:40`
/// destroys the device at its 40th queue submission). With the default `--device-failure
/// fail` the run goes on: every field method fails on the scene with the loss as its reason,
/// the per-view methods keep the CPU run's rows, and the scene records where the device
/// failed. With `--device-failure cpu` the training restarts on the CPU and Table I is the CPU
/// run's, timings aside. With two scenes and the default policy, the second is not run but left
/// unfinished (non-zero exit) for a rerun.
#[cfg(feature = "wgpu")]
#[test]
fn a_lost_device_fails_its_fields_or_falls_back_to_the_cpu() {
    if let Err(e) = splat::Backend::select(splat::BackendChoice::Wgpu) {
        println!("skipped: no wgpu adapter ({e})");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let fault = [("GGBENCH_WGPU_FAULT", "lose-after:40")];
    let cpu = cpu_smoke_table1();
    let rows = |r: &serde_json::Value| -> Vec<serde_json::Value> {
        r["table1"]
            .as_array()
            .unwrap()
            .iter()
            .map(untimed)
            .collect()
    };
    let notes = |r: &serde_json::Value| r["backend_notes"].as_array().cloned().unwrap_or_default();

    let failed = smoke_table1(tmp.path(), "fail", &["wgpu"], &fault);
    let failures = failed["failures"].as_array().unwrap();
    println!("fail policy: {} failures", failures.len());
    assert!(!failures.is_empty(), "the field methods fail");
    for f in failures {
        let reason = f["reason"].as_str().unwrap();
        assert!(
            f["stage"] == "table1" && f["method"].is_string() && reason.contains("device lost"),
            "{f}"
        );
    }
    let failed_methods: Vec<&str> = failures
        .iter()
        .map(|f| f["method"].as_str().unwrap())
        .collect();
    assert!(failed_methods.contains(&"ours"), "{failed_methods:?}");
    // The rows that remain are the per-view methods', as on the CPU.
    let kept = rows(&failed);
    assert!(!kept.is_empty(), "the per-view methods still have rows");
    for row in &kept {
        let method = row["method"].as_str().unwrap();
        assert!(!failed_methods.contains(&method), "{method}");
        let on_cpu = rows(cpu)
            .into_iter()
            .find(|c| c["method"] == row["method"])
            .unwrap_or_else(|| panic!("{method} has no CPU row"));
        assert_eq!(row, &on_cpu, "{method}");
    }
    let fail_notes = notes(&failed);
    assert_eq!(fail_notes.len(), 1, "{fail_notes:?}");
    assert!(
        fail_notes[0]["note"]
            .as_str()
            .unwrap()
            .contains("device lost")
    );

    let fell_back = smoke_table1(
        tmp.path(),
        "fallback",
        &["wgpu", "--device-failure", "cpu"],
        &fault,
    );
    assert_eq!(
        fell_back["failures"].as_array().map(Vec::len),
        Some(0),
        "{}",
        fell_back["failures"]
    );
    assert_eq!(rows(&fell_back), rows(cpu), "Table I is the CPU run's");
    let cpu_notes = notes(&fell_back);
    assert_eq!(cpu_notes.len(), 1, "{cpu_notes:?}");
    let note = cpu_notes[0]["note"].as_str().unwrap();
    println!("cpu policy: {note}");
    assert!(
        note.contains("device lost") && note.contains("redone on the CPU"),
        "{note}"
    );

    // Two scenes, the device lost in the first: the second is not run but left unfinished
    // for a rerun, and the run says so and exits non-zero.
    let out = tmp.path().join("two");
    let o = bench()
        .args([
            "run",
            "--preset",
            "quick",
            "--scenes",
            "quick-00,quick-01",
            "--tables",
            "1",
        ])
        .args(["--resolution", "160x120", "--backend", "wgpu", "--out"])
        .arg(&out)
        .envs(fault)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{stderr}");
    assert!(
        stderr.contains("1 of 2 scenes not finished")
            && stderr.contains("quick-01 (start: not run: the rasterizer device"),
        "{stderr}"
    );
    assert!(out.join("per_scene/quick-00.json").exists());
    assert!(!out.join("per_scene/quick-01.json").exists());
}

/// Table I of the smoke scene with `--backend wgpu` against `--backend cpu` (the table-level
/// parity check), at a 160 x 120 capture (80 x 60 training), so that a software adapter runs it
/// in minutes (the full smoke preset takes about half an hour on llvmpipe): every method's
/// mIoU and localisation accuracy on wgpu lie inside the CPU's 95 % bootstrap CI, widened by
/// one record's weight (the backends agree to float rounding, which can flip one record).
#[cfg(feature = "wgpu")]
#[test]
fn smoke_table1_on_wgpu_lies_inside_the_cpu_intervals() {
    if let Err(e) = splat::Backend::select(splat::BackendChoice::Wgpu) {
        println!("skipped: no wgpu adapter ({e})");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let cpu = cpu_smoke_table1();
    let gpu = smoke_table1(tmp.path(), "wgpu", &["wgpu"], &[]);
    let rows = |r: &serde_json::Value| r["table1"].as_array().unwrap().clone();
    let (cpu_rows, gpu_rows) = (rows(cpu), rows(&gpu));
    assert_eq!(cpu_rows.len(), gpu_rows.len(), "the same methods");
    assert!(!cpu_rows.is_empty());
    for (c, g) in cpu_rows.iter().zip(&gpu_rows) {
        let method = c["method"].as_str().unwrap();
        assert_eq!(g["method"], c["method"]);
        let slack = 1.0 / c["records"].as_f64().unwrap().max(1.0);
        for (value, ci) in [("miou", "miou_ci"), ("accuracy", "accuracy_ci")] {
            let v = g[value].as_f64().unwrap();
            let (lo, hi) = (c[ci]["lo"].as_f64().unwrap(), c[ci]["hi"].as_f64().unwrap());
            println!(
                "{method:24} {value:8} cpu {:.3} [{lo:.3}, {hi:.3}], wgpu {v:.3}",
                c[value].as_f64().unwrap()
            );
            assert!(
                v >= lo - slack && v <= hi + slack,
                "{method} {value}: wgpu {v:.3} outside the CPU's [{lo:.3}, {hi:.3}]"
            );
        }
    }
}
