//! The build script of `robots`, `harness` and `tests` (their manifests point here). With the
//! package's `mujoco` feature: writes the MuJoCo library folder (`MUJOCO_DYNAMIC_LINK_DIR`, set
//! by `.cargo/config.toml` to the `.mujoco/lib` of `scripts/install-mujoco.sh`) into the run
//! path of this package's binaries, tests and benchmarks, so that they find
//! `libmujoco.so.3.17.0` with no `LD_LIBRARY_PATH`. Without the feature it does nothing.

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return;
    }
    if let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.to_string_lossy());
    }
}
