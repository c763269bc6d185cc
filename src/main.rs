//! The `wayfinder` binary: parses the command line and hands it to the library.

use clap::Parser;

/// An error is its message on standard error (never a backtrace, whatever
/// `RUST_BACKTRACE` says) and exit status 1.
fn main() -> std::process::ExitCode {
    wayfinder::keep_freed_memory();
    end_quietly_on_a_closed_pipe();
    let cli = wayfinder::cli::Cli::parse();
    match wayfinder::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Output piped into a reader that stops early (`wayfinder graph-stats ... | head -3`) ends the
/// process quietly, as it ends other command-line tools, instead of a panic in `println!`.
fn end_quietly_on_a_closed_pipe() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: restores the default disposition of one signal before any other thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
