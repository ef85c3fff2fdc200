//! `bench`: the ggbench command line. See `bench --help`.
//!
//! Exit status: 0 success, 1 failure (or a regression found by `bench compare`), 2 a
//! command-line error or input `bench compare` refuses.

use clap::Parser as _;

fn main() -> std::process::ExitCode {
    let argv = match harness::argv::utf8_args(std::env::args_os()) {
        Ok(argv) => argv,
        Err(line) => {
            eprintln!("error: {line}");
            return std::process::ExitCode::from(2);
        }
    };
    let cli = match harness::cli::Cli::try_parse_from(&argv) {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            // --help, --version.
            let _ = e.print();
            return std::process::ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("{}", harness::cli::one_line_error(&e, &argv));
            return std::process::ExitCode::from(2);
        }
    };
    match harness::cli::run(&cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.is::<harness::compare_cmd::Refused>() {
                std::process::ExitCode::from(2)
            } else {
                std::process::ExitCode::FAILURE
            }
        }
    }
}
