//! Issue 17, faults 1 and 5 through the binary: a second `bench run` into a folder another
//! process holds is refused naming the holder's PID, a stale lock (its process gone) is taken
//! over; a non-UTF-8 argument gets one `error:` line, not a panic.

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

/// `bench run` on the smoke preset with one per-view baseline method (no field training).
fn light_run(out: &Path) -> Output {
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
    bench_os(&args.map(std::ffi::OsStr::new))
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
