//! `bench`: the ggbench command line. See `bench --help`.

fn main() -> std::process::ExitCode {
    harness::cli::main(&grasper::method::MethodRegistry::builtin())
}
