//! `dart`: the command line of the DART navigation stack.

mod cli;
mod foxglove;
mod plot_fonts;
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
        Ok(exit) => exit.into(),
        Err(e) => {
            eprintln!("{}", e.report());
            ExitCode::from(e.status())
        }
    }
}
