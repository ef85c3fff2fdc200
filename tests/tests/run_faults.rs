//! Issue 17, faults 1-8 through the binary: a second `bench run` into a folder another
//! process holds is refused naming the holder's PID, a stale lock (its process gone) is taken
//! over; a scene whose capture could not be written is not recorded as done and a resume
//! retries it; configuration errors, impossible table/method requests and a run too large for
//! the memory are refused before any scene; a resumed per-scene file out of range and a
//! truncated shard are refused naming the file (and a failed merge leaves OUT as it was);
//! non-UTF-8 arguments and bad values get one `error:` line naming the input.

use std::path::Path;
use std::process::{Command, Output};

use harness::lock::{LOCK_FILE, RunLock};

fn bench_os(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ggbench"))
        .args(args)
        .output()
        .expect("run bench")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn bench(args: &[&str]) -> Output {
    bench_os(&args.iter().map(std::ffi::OsStr::new).collect::<Vec<_>>())
}

/// `bench run` on the smoke preset with one per-view baseline method (no field training).
fn light_run(out: &Path) -> Output {
    light_run_with(out, &[])
}

/// [`light_run`] with more arguments.
fn light_run_with(out: &Path, more: &[&str]) -> Output {
    let args = [
        "run",
        "--preset",
        "smoke",
        "--resolution",
        "160x120",
        "--tables",
        "1",
        "--methods",
        "lseg",
        "--out",
        out.to_str().unwrap(),
    ];
    let mut all: Vec<&str> = args.to_vec();
    all.extend_from_slice(more);
    bench(&all)
}

/// The exit status and the stderr of a run, asserting the status.
fn expect(o: &Output, code: i32) -> String {
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(code), "{err}");
    err
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn a_second_run_into_a_held_folder_is_refused_naming_the_holder() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let lock = RunLock::acquire(&out).unwrap();
    let o = light_run(&out);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(
        err.trim_end(),
        format!(
            "error: output folder {} is in use by another bench run (PID {}; lock file {}): wait \
             for it to finish or use another --out",
            out.display(),
            std::process::id(),
            out.join(LOCK_FILE).display()
        )
    );
    assert!(!out.join("config.json").exists(), "nothing written");
    drop(lock);
}

#[test]
fn a_stale_lock_is_taken_over_and_the_lock_removed_at_the_end() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    std::fs::create_dir_all(&out).unwrap();
    let mut child = Command::new("true").spawn().unwrap();
    let dead = child.id();
    child.wait().unwrap();
    std::fs::write(out.join(LOCK_FILE), format!("{dead}\n")).unwrap();
    let o = light_run(&out);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains(&format!(
            "note: taking over the stale lock {} of PID {dead} (not running)",
            out.join(LOCK_FILE).display()
        )),
        "{err}"
    );
    assert!(out.join("results.json").exists());
    assert!(!out.join(LOCK_FILE).exists(), "released at the end");
}

#[cfg(unix)]
#[test]
fn a_non_utf8_argument_is_one_error_line_not_a_panic() {
    use std::ffi::{OsStr, OsString};
    use std::os::unix::ffi::OsStringExt as _;
    let bad = OsString::from_vec(b"caf\xe9".to_vec());
    let cases: [Vec<&OsStr>; 3] = [
        vec![OsStr::new("run"), OsStr::new("--out"), &bad],
        vec![OsStr::new("run"), OsStr::new("--scenes"), &bad],
        vec![&bad],
    ];
    for args in cases {
        let o = bench_os(&args);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        let i = args.len();
        assert_eq!(
            err.trim_end(),
            format!(
                "error: argument {i} (\"caf\\xE9\") is not valid UTF-8; bench takes UTF-8 names \
                 and paths only"
            ),
            "{args:?}"
        );
    }
}

/// Fault 2: with `OUT/scenes` unwritable the scene used to be committed as finished with a
/// `capture` failure and never retried. Now it is not recorded as done (exit 1 naming it), and
/// once the folder is writable a resume computes it.
#[cfg(target_os = "linux")]
#[test]
fn a_scene_whose_capture_cannot_be_written_is_retried_on_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    expect(&light_run(&out), 0);
    let per_scene = out.join("per_scene/smoke-00.json");
    std::fs::remove_file(&per_scene).unwrap();
    // An unwritable scenes folder, even for root: /proc refuses new folders.
    let scenes = out.join("scenes");
    std::fs::remove_dir_all(&scenes).unwrap();
    std::os::unix::fs::symlink("/proc/self", &scenes).unwrap();
    let err = expect(&light_run(&out), 1);
    assert!(
        err.contains(
            "error: 1 of 1 scenes not finished for an I/O or environment reason, not recorded as \
             done: smoke-00 (capture: "
        ) && err.contains("fix the cause and rerun the same command to retry them"),
        "{err}"
    );
    assert!(
        !per_scene.exists(),
        "an I/O failure is not a finished scene"
    );
    std::fs::remove_file(&scenes).unwrap();
    let err = expect(&light_run(&out), 0);
    assert!(err.contains("1 scenes computed, 0 resumed"), "{err}");
    let r = json(&out.join("results.json"));
    assert_eq!(r["table1"][0]["method"], "lseg");
    assert!(
        r["failures"].as_array().unwrap().is_empty(),
        "{}",
        r["failures"]
    );
}

/// Fault 3: configuration errors are refused before the first scene, naming the key.
#[test]
fn configuration_errors_are_refused_before_any_scene() {
    let tmp = tempfile::tempdir().unwrap();
    let cases = [
        (
            "[bootstrap]\nresamples = 0\n",
            "[bootstrap] resamples = 0: must be at least 1",
        ),
        (
            "[bootstrap]\nconfidence = 1.5\n",
            "[bootstrap] confidence = 1.5: must be in (0, 1), e.g. 0.95",
        ),
        (
            "[update]\ntrain_downsample = 0\n",
            "[update] invalid config `update.train_downsample`: must be at least 1",
        ),
        (
            "[grasper.features]\nlatent_dim = 0\n",
            "[grasper.features] invalid config `latent_dim`: latent and hidden dimensions must \
             be positive",
        ),
        (
            "[filter]\ntheta_thre_rad = -1.0\n",
            "[filter] filter config: theta_thre_rad must be >= 0 and finite (is -1)",
        ),
        (
            "[bootstrap]\nconfidence = nan\n",
            "`bootstrap.confidence = NaN`: not a finite number",
        ),
        (
            "[grasper.geometry]\niterations = \"many\"\n",
            "`grasper.geometry.iterations` (line 2): invalid type: string \"many\", expected u32",
        ),
    ];
    for (i, (toml, want)) in cases.into_iter().enumerate() {
        let config = tmp.path().join(format!("c{i}.toml"));
        std::fs::write(&config, toml).unwrap();
        let out = tmp.path().join(format!("run{i}"));
        let err = expect(
            &light_run_with(&out, &["--config", config.to_str().unwrap()]),
            1,
        );
        assert!(err.trim_end().ends_with(want), "{toml}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(!out.exists(), "{toml}: nothing written");
    }
}

/// Fault 3: `bench reconstruct --out` that is a folder or in a missing folder is refused
/// before the dataset is read or anything trains.
#[test]
fn reconstruct_refuses_a_bad_out_before_training() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().to_str().unwrap();
    let err = expect(&bench(&["reconstruct", "--dataset", dir, "--out", dir]), 1);
    assert_eq!(
        err.trim_end(),
        format!(
            "error: --out {dir} is a folder; bench reconstruct writes one PLY file (e.g. \
             {dir}/field.ply)"
        )
    );
    let missing = format!("{dir}/no/field.ply");
    let err = expect(
        &bench(&["reconstruct", "--dataset", dir, "--out", &missing]),
        1,
    );
    assert_eq!(
        err.trim_end(),
        format!("error: --out {missing}: folder {dir}/no does not exist")
    );
}

/// Fault 4: requests that compute nothing are refused naming the tables and methods.
#[test]
fn impossible_requests_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let o = bench(&[
        "run",
        "--preset",
        "smoke",
        "--tables",
        "1",
        "--methods",
        "lerf-full",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(
        expect(&o, 1).trim_end(),
        "error: --tables 1 --methods lerf-full: no requested method has a row in table 1; its \
         methods: ours, lerf, lseg, sam-clip, ours-no-contrastive, ours-no-distill-module, ours-no-efd"
    );
    let config = tmp.path().join("c.toml");
    std::fs::write(&config, "grasp_trials = 0\n").unwrap();
    let o = bench(&[
        "run",
        "--preset",
        "smoke",
        "--tables",
        "2",
        "--methods",
        "lseg+depth",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(
        expect(&o, 1).trim_end(),
        "error: grasp_trials = 0: Table II needs at least 1 grasp trial per object"
    );
    assert!(!out.exists());
}

/// Fault 6: a resolution whose estimated memory exceeds what is available is refused up front.
#[cfg(target_os = "linux")]
#[test]
fn a_run_larger_than_the_memory_is_refused_up_front() {
    let available = harness::memory::available_bytes().unwrap();
    if available > 160 << 30 {
        eprintln!("skipped: {available} bytes available, more than the 8192x8192 estimate");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let started = std::time::Instant::now();
    let o = bench(&[
        "run",
        "--preset",
        "smoke",
        "--resolution",
        "8192x8192",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = expect(&o, 1);
    assert!(
        err.starts_with("error: --resolution 8192x8192 --views 16 needs an estimated ")
            && err.contains(" is available: use a smaller --resolution or fewer --views"),
        "{err}"
    );
    assert!(started.elapsed().as_secs() < 20, "refused before any work");
    assert!(!out.exists(), "nothing written");
}

/// Fault 7: a resumed per-scene file out of range, or naming another scene, is refused naming
/// the file and the field (it used to print mIoU 500 %).
#[test]
fn a_bad_per_scene_file_is_refused_on_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    expect(&light_run(&out), 0);
    let file = out.join("per_scene/smoke-00.json");
    let good = std::fs::read_to_string(&file).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
    v["query_records"][0]["iou"] = 5.0.into();
    std::fs::write(&file, v.to_string()).unwrap();
    assert_eq!(
        expect(&light_run(&out), 1).trim_end(),
        format!(
            "error: {} is not a valid per-scene file: query_records[0].iou = 5 is not in [0, 1]; \
             delete it to recompute the scene",
            file.display()
        )
    );
    let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
    v["scene"] = "paper-03".into();
    std::fs::write(&file, v.to_string()).unwrap();
    assert!(
        expect(&light_run(&out), 1)
            .contains("is not a valid per-scene file: scene = \"paper-03\", expected \"smoke-00\"")
    );
    std::fs::write(&file, &good).unwrap();
    expect(&light_run(&out), 0);
}

/// Fault 7: a merge whose shard file is truncated names the shard's file and leaves OUT as it
/// was, so the retry after repairing the shard succeeds.
#[test]
fn a_truncated_shard_is_named_and_out_left_as_it_was() {
    let tmp = tempfile::tempdir().unwrap();
    let shard = tmp.path().join("shard");
    expect(&light_run_with(&shard, &["--shard", "1/1"]), 0);
    let file = shard.join("per_scene/smoke-00.json");
    let good = std::fs::read_to_string(&file).unwrap();
    std::fs::write(&file, &good[..good.len() / 2]).unwrap();
    let out = tmp.path().join("merged");
    let o = bench(&["merge", out.to_str().unwrap(), shard.to_str().unwrap()]);
    let err = expect(&o, 1);
    assert!(
        err.starts_with(&format!("error: {} is corrupt: ", file.display())),
        "{err}"
    );
    assert!(!out.exists(), "OUT left as it was (absent)");
    std::fs::create_dir(&out).unwrap();
    expect(
        &bench(&["merge", out.to_str().unwrap(), shard.to_str().unwrap()]),
        1,
    );
    assert_eq!(
        std::fs::read_dir(&out).unwrap().count(),
        0,
        "OUT left empty"
    );
    assert_eq!(
        std::fs::read_dir(tmp.path()).unwrap().count(),
        2,
        "no temp folder left"
    );
    std::fs::write(&file, &good).unwrap();
    let err = expect(
        &bench(&["merge", out.to_str().unwrap(), shard.to_str().unwrap()]),
        0,
    );
    assert!(err.contains("merged 1 shards, 1 scenes"), "{err}");
    assert!(out.join("results.json").exists());
}

/// Fault 8: bad values get one line naming the input and its valid values.
#[test]
fn bad_values_name_the_input_and_the_valid_values() {
    let tmp = tempfile::tempdir().unwrap();
    let cases: [(&[&str], &str); 3] = [
        (
            &["run", "--views=-1"],
            "error: invalid value '-1' for '--views <N>': -1 is not in 1..=16",
        ),
        (
            &["run", "--sensor", "foo"],
            "error: invalid value 'foo' for '--sensor <SENSOR>'; valid values: ideal, d455",
        ),
        (
            &[
                "reconstruct",
                "--dataset",
                "d",
                "--out",
                "f.ply",
                "--features",
                "bogus",
            ],
            "error: invalid value 'bogus' for '--features <FEATURES>'; valid values: ours, lerf, \
             none",
        ),
    ];
    for (args, want) in cases {
        assert_eq!(expect(&bench(args), 2).trim_end(), want, "{args:?}");
    }
    let missing = tmp.path().join("none");
    let ply = tmp.path().join("f.ply");
    let err = expect(
        &bench(&[
            "reconstruct",
            "--dataset",
            missing.to_str().unwrap(),
            "--out",
            ply.to_str().unwrap(),
        ]),
        1,
    );
    assert_eq!(
        err.matches(": missing").count(),
        1,
        "each error once: {err}"
    );
    #[cfg(unix)]
    {
        let link = tmp.path().join("link");
        std::os::unix::fs::symlink(tmp.path().join("gone"), &link).unwrap();
        assert_eq!(
            expect(&light_run(&link), 1).trim_end(),
            format!(
                "error: output {} is a symbolic link to {}, which does not exist: create the \
                 target or remove the link",
                link.display(),
                tmp.path().join("gone").display()
            )
        );
    }
}
