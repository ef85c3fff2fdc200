//! `bench`: the ggbench command line. See `bench --help`.

/// mimalloc keeps freed pages for reuse: the trainings allocate and drop buffers of several
/// MiB every iteration, which glibc's allocator hands back to the kernel and faults in again
/// (measured on `bench run --preset smoke --tables 1`, 2 cores: 56 s of 299 s CPU in the
/// kernel with glibc, 4 s with pages kept). A binary of your own that calls
/// [`harness::cli::main`] with its registry can set the same allocator.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    harness::cli::main(&grasper::method::MethodRegistry::builtin())
}
