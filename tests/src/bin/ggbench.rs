//! `bench` itself (the built-in methods), built in this crate for its end-to-end tests.

fn main() -> std::process::ExitCode {
    harness::cli::main(&grasper::method::MethodRegistry::builtin())
}
