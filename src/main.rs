//! The `pedcast` binary: parse the command line, run it, map errors to exit codes.

use clap::Parser;
use std::process::ExitCode;

/// mimalloc, set by the binary (a library leaves the allocator to its user): the
/// recordings and the candle reference allocate many short-lived buffers, which glibc's
/// malloc returned to the OS and page-faulted back.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let cli = pedcast::cli::Cli::parse();
    match pedcast::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            match e {
                pedcast::Error::Param(_) => ExitCode::from(2),
                pedcast::Error::Interrupted(_) => ExitCode::from(130),
                _ => ExitCode::FAILURE,
            }
        }
    }
}
