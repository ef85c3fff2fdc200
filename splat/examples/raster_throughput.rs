//! Forward/backward throughput measured in CPU time (robust on a shared machine):
//! `cargo run --release -p splat --example raster_throughput -- [gaussians] [repeats]`.
//! Run with `RAYON_NUM_THREADS=1` for per-core numbers.

use std::time::Instant;

use glam::{Mat4, Vec3};
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use splat::raster::{self, Pixels};
use splat::{Camera, Channel, ChannelSet, RasterConfig, RenderOutput};

/// Process CPU time (user + system) in seconds, from `/proc/self/stat` (Linux; 0 elsewhere).
fn cpu_secs() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<f64> = rest
        .split_whitespace()
        .filter_map(|x| x.parse().ok())
        .collect();
    // rest starts at field 3 (state, not numeric, filtered out) -> utime is index 10 here.
    (f.get(10).copied().unwrap_or(0.0) + f.get(11).copied().unwrap_or(0.0)) / 100.0
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(100_000);
    let repeats: usize = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(3);
    let cam = Camera::from_world_from_camera(
        640,
        480,
        [385.86, 385.38, 325.68, 243.56],
        Mat4::from_translation(Vec3::ZERO),
    );
    let f = splat::field::throughput_field(n, 0, &cam).expect("field");
    let channels = ChannelSet::NONE.with(Channel::Rgb).with(Channel::Depth);
    let config = RasterConfig::default();
    let grad = RenderOutput {
        rgb: vec![1e-3; 3 * cam.pixel_count()],
        depth: vec![1e-3; cam.pixel_count()],
        ..RenderOutput::zeros(cam.pixel_count(), channels, 0)
    };
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for count in [256usize, 1024, 4096, 16384, 65536] {
        let samples: Vec<[u32; 2]> = (0..count)
            .map(|_| [rng.random_range(0..640), rng.random_range(0..480)])
            .collect();
        let sparse_grad = RenderOutput {
            rgb: vec![1e-3; 3 * count],
            depth: vec![1e-3; count],
            ..RenderOutput::zeros(count, channels, 0)
        };
        let cpu = cpu_secs();
        let wall = Instant::now();
        let reps = 5;
        for _ in 0..reps {
            let (_, state) = raster::forward(&f, &cam, channels, Pixels::Sparse(&samples), &config)
                .expect("sparse forward");
            raster::backward(&f, &state, &sparse_grad).expect("sparse backward");
        }
        println!(
            "sparse {count} px: forward+backward {:.1} ms wall, {:.1} ms CPU",
            wall.elapsed().as_secs_f64() * 1e3 / reps as f64,
            (cpu_secs() - cpu) * 1e3 / reps as f64
        );
    }
    for _ in 0..repeats {
        let wall = Instant::now();
        raster::forward(&f, &cam, channels, Pixels::Sparse(&[[320, 240]]), &config)
            .expect("sparse");
        println!(
            "projection + one-tile binning: {:.1} ms",
            wall.elapsed().as_secs_f64() * 1e3
        );
        let wall = Instant::now();
        let cpu = cpu_secs();
        let (_, state) =
            raster::forward(&f, &cam, channels, Pixels::Full, &config).expect("forward");
        let fwd = wall.elapsed().as_secs_f64();
        let fwd_cpu = cpu_secs() - cpu;
        let wall = Instant::now();
        let cpu = cpu_secs();
        let g = raster::backward(&f, &state, &grad).expect("backward");
        let bwd = wall.elapsed().as_secs_f64();
        let bwd_cpu = cpu_secs() - cpu;
        println!(
            "  CPU time: fwd {:.0} ms ({:.0} M/s per core), bwd {:.0} ms ({:.0} M/s per core)",
            fwd_cpu * 1e3,
            state.evaluations() as f64 / fwd_cpu.max(1e-9) / 1e6,
            bwd_cpu * 1e3,
            state.evaluations() as f64 / bwd_cpu.max(1e-9) / 1e6
        );
        let evals = state.evaluations() as f64;
        println!(
            "{n} Gaussians 640x480: fwd {:.1} ms ({:.0} M/s), bwd {:.1} ms ({:.0} M/s), {} evals, |g| {:.3e}",
            fwd * 1e3,
            evals / fwd / 1e6,
            bwd * 1e3,
            evals / bwd / 1e6,
            evals,
            g.means.iter().map(|v| v.abs()).sum::<f32>()
        );
    }
}
