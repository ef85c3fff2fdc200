//! `bench` with one more method: the built-in registry plus [`ggbench_tests::LargestSamMask`].

use std::sync::Arc;

use grasper::method::MethodRegistry;

fn main() -> std::process::ExitCode {
    let mut registry = MethodRegistry::builtin();
    // The one line that plugs a method in.
    if let Err(e) = registry.register(Arc::new(ggbench_tests::LargestSamMask)) {
        eprintln!("error: {e}");
        return std::process::ExitCode::FAILURE;
    }
    harness::cli::main(&registry)
}
