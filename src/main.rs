//! `dart`: the command line of the DART navigation stack.

mod cli;
mod sim;

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    // `dart blocks | head` must end quietly, not panic on a closed pipe
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let args = cli::Cli::parse();
    match cli::dispatch(args) {
        Ok(code) => code,
        Err(e) => {
            if e.starts_with("error:") || e.contains(": error: ") {
                eprintln!("{e}");
            } else {
                eprintln!("error: {e}");
            }
            ExitCode::from(2)
        }
    }
}
