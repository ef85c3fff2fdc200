//! `bench reconstruct`: a captured smoke scene becomes a readable PLY field; a folder with a
//! missing view is refused with one error line naming it.

use std::process::Command;

fn bench(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_ggbench"))
        .args(args)
        .output()
        .expect("run bench");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn reconstruct_writes_a_ply_and_refuses_a_folder_with_a_missing_view() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let d = data.to_str().unwrap();
    let (code, err) = bench(&[
        "scenes",
        "--preset",
        "smoke",
        "--resolution",
        "160x120",
        "--out",
        d,
    ]);
    assert_eq!(code, 0, "{err}");
    let scene = data.join("smoke-00");
    let ply = tmp.path().join("field.ply");
    let (code, err) = bench(&[
        "reconstruct",
        "--dataset",
        scene.to_str().unwrap(),
        "--out",
        ply.to_str().unwrap(),
        "--features",
        "none",
    ]);
    assert_eq!(code, 0, "{err}");
    let field = splat::ply::read(&ply).expect("the PLY reads back");
    assert!(field.len() > 1000, "{} Gaussians", field.len());
    assert_eq!(field.latent_dim, 0);
    assert!(field.means.iter().all(|x| x.is_finite()));

    // Remove one scan view's depth: refused, naming the folder's file.
    let depth = std::fs::read_dir(scene.join("depth"))
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.path())
        .min()
        .unwrap();
    std::fs::remove_file(&depth).unwrap();
    let bad = tmp.path().join("bad.ply");
    let (code, err) = bench(&[
        "reconstruct",
        "--dataset",
        scene.to_str().unwrap(),
        "--out",
        bad.to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("smoke-00"), "{err}");
    assert!(!bad.exists(), "nothing half-written");
}
