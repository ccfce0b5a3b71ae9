//! The `pedcast` binary: parse the command line, run it, map errors to exit codes.

use std::process::ExitCode;

/// mimalloc, set by the binary (a library leaves the allocator to its user): the
/// recordings and the network's batches allocate many short-lived buffers, which
/// glibc's malloc returned to the OS and page-faulted back.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let cli = pedcast::cli::parse();
    if !cli.uses_sockets() {
        // As command-line tools do: output into a closed pipe (`pedcast eval | head`)
        // ends the process quietly by SIGPIPE. Rust ignores the signal, so every write
        // failed and the error message, written to a closed stderr, panicked (exit 101).
        // Commands that stream to a viewer keep ignoring it: a closed socket is an error
        // they report.
        // SAFETY: resetting a signal's disposition to its default before any other
        // thread exists.
        #[cfg(unix)]
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    match pedcast::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", pedcast::cli::message(&e));
            match e {
                pedcast::Error::Param(_) => ExitCode::from(2),
                pedcast::Error::Interrupted(_) => ExitCode::from(130),
                _ => ExitCode::FAILURE,
            }
        }
    }
}
