//! A conservative estimate of a run's peak memory, checked against the memory available
//! before any work starts (issue 17, fault 6), so that `--resolution 8192x8192` is refused in
//! one line instead of growing until the machine swaps.
//!
//! With P = width x height pixels, V = `views`, G = `target_gaussians`, L = 512 (the widest
//! per-Gaussian feature any method trains) when a requested method trains a field, else no
//! field:
//!
//! - frames: every rig view is captured and held for the whole scene: 27 x P x 25 B (RGB 3,
//!   depth 4, ground-truth depth 4, instance 2, world normal 12);
//! - 2D outputs: the scan and eval views' simulated 2D outputs: (V + 6) x P x 64 B (mask id
//!   per pixel, mask bitmaps, dense coefficients);
//! - field (only when a method trains one): G x (59 + L) x 4 B x 4 (parameters, gradients, two
//!   Adam moments);
//! - training buffers (only with a field): the training targets and one render with its
//!   gradients of every scan view at the training resolution: V x P / d^2 x 32 B x 4, d =
//!   `grasper.geometry.train_downsample`.
//!
//! The check compares the sum with `MemAvailable` of `/proc/meminfo`; where that is not
//! readable (not Linux) it is skipped with a note.

use grasper::method::MethodRegistry;
use scenes::rig::{EVAL_VIEWS, SCAN_VIEWS, UPDATE_VIEWS};

use crate::config::BenchConfig;
use crate::registry::TableId;

/// The parts of the estimate, in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryEstimate {
    /// The captured frames of one scene.
    pub frames: u64,
    /// The scan and eval views' 2D outputs.
    pub outputs_2d: u64,
    /// The Gaussian field with its optimiser state.
    pub field: u64,
    /// Training targets and render buffers.
    pub training: u64,
}

impl MemoryEstimate {
    /// The estimate of a resolved configuration (see the module docs for the formula).
    pub fn of(config: &BenchConfig, registry: &MethodRegistry) -> Self {
        let px = u64::from(config.resolution.width) * u64::from(config.resolution.height);
        let views = u64::from(config.views);
        let frames = (SCAN_VIEWS + UPDATE_VIEWS + EVAL_VIEWS) as u64 * px * 25;
        let outputs_2d = (views + EVAL_VIEWS as u64) * px * 64;
        let grasper = config.grasper_config();
        let ctx = config.method_context(&grasper);
        let trains = TableId::ALL
            .into_iter()
            .flat_map(|t| config.methods_of(registry, t))
            .any(|m| m.trains(&ctx).is_some() || m.update_role().is_some());
        let (field, training) = if trains {
            let g = grasper.geometry.target_gaussians as u64;
            let d = u64::from(grasper.geometry.train_downsample.max(1));
            (
                g * (59 + perception::embed::EMBED_DIM as u64) * 4 * 4,
                views * (px / (d * d)) * 32 * 4,
            )
        } else {
            (0, 0)
        };
        Self {
            frames,
            outputs_2d,
            field,
            training,
        }
    }

    /// The whole estimate (bytes).
    pub fn total(&self) -> u64 {
        self.frames + self.outputs_2d + self.field + self.training
    }

    /// Refuses the run when the estimate exceeds `available` bytes.
    pub fn check(&self, config: &BenchConfig, available: u64) -> anyhow::Result<()> {
        if self.total() <= available {
            return Ok(());
        }
        anyhow::bail!(
            "--resolution {} --views {} needs an estimated {} of memory (frames {}, 2D outputs {}, \
             field {}, training {}; see harness::memory) but {} is available: use a smaller \
             --resolution or fewer --views",
            config.resolution,
            config.views,
            gib(self.total()),
            gib(self.frames),
            gib(self.outputs_2d),
            gib(self.field),
            gib(self.training),
            gib(available)
        )
    }
}

fn gib(bytes: u64) -> String {
    format!("{:.1} GiB", bytes as f64 / f64::from(1u32 << 30))
}

/// `MemAvailable` of `/proc/meminfo` in bytes, or `None` where it cannot be read.
pub fn available_bytes() -> Option<u64> {
    proc_kib_bytes("/proc/meminfo", "MemAvailable:")
}

/// The `KEY: N kB` line of a `/proc` file in bytes (`/proc/meminfo`, `/proc/self/status`),
/// or `None` where the file or the line cannot be read.
pub fn proc_kib_bytes(path: &str, key: &str) -> Option<u64> {
    let text = std::fs::read_to_string(path).ok()?;
    let kib: u64 = text
        .lines()
        .find_map(|l| l.strip_prefix(key))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kib * 1024)
}

/// Checks the run's estimate against the available memory (a note and no check where that
/// is unknown).
pub fn check_run(config: &BenchConfig, registry: &MethodRegistry) -> anyhow::Result<()> {
    let estimate = MemoryEstimate::of(config, registry);
    match available_bytes() {
        Some(available) => estimate.check(config, available),
        None => {
            eprintln!(
                "note: available memory unknown (no /proc/meminfo MemAvailable); not checking the \
                 run's estimated {}",
                gib(estimate.total())
            );
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture::Resolution;

    #[test]
    fn the_estimate_refuses_8192_squared_and_accepts_the_presets() {
        let registry = MethodRegistry::builtin();
        let mut c = BenchConfig::for_preset("smoke").resolve().unwrap();
        let small = MemoryEstimate::of(&c, &registry);
        assert!(small.total() < 2 << 30, "{small:?}");
        let paper = MemoryEstimate::of(&BenchConfig::default().resolve().unwrap(), &registry);
        assert!(paper.total() < 3 << 30, "{paper:?}");
        c.resolution = Resolution {
            width: 8192,
            height: 8192,
        };
        let big = MemoryEstimate::of(&c, &registry);
        let e = big.check(&c, 64 << 30).unwrap_err().to_string();
        assert!(
            e.starts_with("--resolution 8192x8192 --views 16 needs an estimated ")
                && e.contains("but 64.0 GiB is available"),
            "{e}"
        );
        big.check(&c, big.total()).unwrap();
    }
}
