//! The lock of a run folder: `OUT/.bench.lock` holds the PID of the `bench run` writing into
//! `OUT`, so that a second run into the same folder is refused instead of mixing two runs'
//! files under one `config_hash`.
//!
//! The file is locked with the OS's advisory lock ([`std::fs::File::try_lock`]), which the
//! OS releases when the holder exits however it exits; a lock file whose lock nobody holds
//! (a killed run) is stale and is taken over, with a note naming its PID. On a file system
//! without advisory locks the PID decides: the lock is held while `/proc/PID` exists (Linux;
//! elsewhere a recorded PID other than ours counts as held). The lock file is removed when the
//! run ends.

use std::fs::{File, OpenOptions};
use std::io::{Read as _, Seek as _, Write as _};
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};

/// Name of the lock file in the run folder.
pub const LOCK_FILE: &str = ".bench.lock";

/// A held run-folder lock; dropping it removes the lock file and releases the lock.
#[derive(Debug)]
pub struct RunLock {
    file: File,
    path: PathBuf,
}

/// Whether process `pid` is running (`/proc/PID` exists on Linux; elsewhere assumed).
pub fn pid_alive(pid: u32) -> bool {
    if cfg!(target_os = "linux") {
        Path::new("/proc").join(pid.to_string()).exists()
    } else {
        true
    }
}

fn recorded_pid(file: &mut File) -> Option<u32> {
    let mut s = String::new();
    file.rewind().ok()?;
    file.read_to_string(&mut s).ok()?;
    s.trim().parse().ok()
}

/// Whether `file` is still the file at `path` (not removed or replaced meanwhile).
fn still_at(file: &File, path: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt as _;
        match (file.metadata(), std::fs::metadata(path)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        let _ = (file, path);
        true
    }
}

impl RunLock {
    /// Creates `out` if needed and locks it for this process; refuses, naming the holder's
    /// PID, when another process holds the lock.
    pub fn acquire(out: &Path) -> anyhow::Result<Self> {
        if out.exists() && !out.is_dir() {
            bail!("output {} exists and is not a folder", out.display());
        }
        std::fs::create_dir_all(out)
            .with_context(|| format!("cannot create output folder {}", out.display()))?;
        let path = out.join(LOCK_FILE);
        let me = std::process::id();
        let held = |pid: Option<u32>| {
            anyhow::anyhow!(
                "output folder {} is in use by another bench run ({}; lock file {}): wait for it \
                 to finish or use another --out",
                out.display(),
                pid.map_or_else(|| "PID not yet recorded".to_owned(), |p| format!("PID {p}")),
                path.display()
            )
        };
        // A lock file removed by its holder between our open and our lock is no lock: retry.
        for _ in 0..8 {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .with_context(|| format!("cannot open the lock file {}", path.display()))?;
            let previous = match file.try_lock() {
                Ok(()) => recorded_pid(&mut file),
                Err(std::fs::TryLockError::WouldBlock) => {
                    return Err(held(recorded_pid(&mut file)));
                }
                Err(std::fs::TryLockError::Error(_)) => {
                    // No advisory locks here: the recorded PID decides.
                    let pid = recorded_pid(&mut file);
                    if let Some(p) = pid.filter(|&p| p != me && pid_alive(p)) {
                        return Err(held(Some(p)));
                    }
                    pid
                }
            };
            if !still_at(&file, &path) {
                continue;
            }
            if let Some(p) = previous.filter(|&p| p != me) {
                eprintln!(
                    "note: taking over the stale lock {} of PID {p} ({})",
                    path.display(),
                    if pid_alive(p) {
                        "that process no longer holds it"
                    } else {
                        "not running"
                    }
                );
            }
            file.set_len(0)
                .and_then(|()| file.rewind())
                .and_then(|()| writeln!(file, "{me}"))
                .and_then(|()| file.sync_all())
                .with_context(|| format!("cannot write the lock file {}", path.display()))?;
            return Ok(Self { file, path });
        }
        bail!(
            "cannot lock {}: the lock file keeps being replaced",
            path.display()
        )
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Removed while still locked: whoever opened this file meanwhile sees it replaced.
        let _ = std::fs::remove_file(&self.path);
        let _ = self.file.unlock();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_lock_is_refused_and_a_stale_one_taken_over() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("run");
        let lock = RunLock::acquire(&out).unwrap();
        assert_eq!(
            std::fs::read_to_string(lock.path()).unwrap().trim(),
            std::process::id().to_string()
        );
        // A second lock, even from this process, is refused (another open file description).
        let e = RunLock::acquire(&out).unwrap_err().to_string();
        assert!(
            e.contains(&format!("PID {}", std::process::id())) && e.contains(".bench.lock"),
            "{e}"
        );
        drop(lock);
        assert!(!out.join(LOCK_FILE).exists(), "removed when released");
        // A lock file left by a dead process (no lock held) is stale.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        std::fs::write(out.join(LOCK_FILE), format!("{dead}\n")).unwrap();
        let lock = RunLock::acquire(&out).unwrap();
        assert_eq!(
            std::fs::read_to_string(lock.path()).unwrap().trim(),
            std::process::id().to_string()
        );
    }
}
