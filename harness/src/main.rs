//! `bench`: the ggbench command line. See `bench --help`.
//!
//! The system allocator. mimalloc (v3, the crate's default) was used for speed: glibc returns
//! the trainings' large per-iteration buffers to the kernel and faults them in again (`bench
//! run --preset smoke --tables 1`: 56 s of 299 s CPU in the kernel, against 4 s). But it kept the freed
//! buffers of the 512-d feature trainings resident through its purge delay (about 240 MiB a
//! step: the full latent gradient, the per-splat gradient rows and the gathered features),
//! and that set the paper run's peak. Measured on the 2-core box, `bench run --preset paper
//! --scenes paper-00 --tables 1 --methods ours,ours-no-distill-module`: mimalloc 167 s wall
//! (260 s user, 14 s system), 1.42 GiB peak RSS; glibc 176 s (233 s user, 55 s system), 1.15
//! GiB.

fn main() -> std::process::ExitCode {
    harness::cli::main(&grasper::method::MethodRegistry::builtin())
}
