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
            "--no-scene",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("2000 Gaussians"), "{stdout}");
    assert!(stdout.contains("\n  cpu "), "{stdout}");
    let wgpu_timed = stdout.contains("\n  wgpu ");
    let wgpu_refused = stdout.contains("not timed: wgpu");
    assert!(
        wgpu_timed != wgpu_refused,
        "wgpu is timed or says why not: {stdout}"
    );
    if cfg!(not(feature = "wgpu")) {
        assert!(wgpu_refused, "{stdout}");
    }
}
