//! The build script of `robots`, `harness` and `tests` (their manifests point here).
//!
//! - With the package's `mujoco` feature: writes the MuJoCo library folder
//!   (`MUJOCO_DYNAMIC_LINK_DIR`, set by `.cargo/config.toml` to the `.mujoco/lib` of
//!   `scripts/install-mujoco.sh`) into the run path of this package's binaries, tests and
//!   benchmarks, so that they find `libmujoco.so.3.17.0` with no `LD_LIBRARY_PATH`. Without the
//!   feature it does nothing for MuJoCo.
//! - For `harness`: the git revision of the checkout it is built from, as the compile-time
//!   variable `GGBENCH_GIT_REVISION` (`unknown` outside a git checkout), so that a run's
//!   provenance does not depend on the folder it is started from. Rebuilt when HEAD moves.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
        .filter(|s| !s.is_empty())
}

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var("CARGO_PKG_NAME").as_deref() == Ok("harness") {
        let revision = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".into());
        println!("cargo::rustc-env=GGBENCH_GIT_REVISION={revision}");
        if let Some(dir) = git(&["rev-parse", "--absolute-git-dir"]) {
            println!("cargo::rerun-if-changed={dir}/HEAD");
        }
        if let Some(common) = git(&["rev-parse", "--path-format=absolute", "--git-common-dir"]) {
            // A path that does not exist would rerun the script on every build.
            for path in [
                format!("{common}/refs/heads"),
                format!("{common}/packed-refs"),
            ] {
                if std::path::Path::new(&path).exists() {
                    println!("cargo::rerun-if-changed={path}");
                }
            }
        }
    }
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return;
    }
    if let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.to_string_lossy());
    }
}
