//! The parts of the `dart` command line that its commands, tests, benches and tools
//! share: the full block registry of the binary (flight blocks, vision, simulator) and
//! the built-in graph files ([`load`]), the typed error of the commands and the table
//! of exit statuses ([`error`]), the video sink of `--video`/`--windows` ([`display`]),
//! and the CSV engine of `dart block` (in the library so that the fuzz targets of
//! `fuzz/` reach it).

pub mod block_csv;
pub mod display;
pub mod docs;
pub mod error;
pub mod load;
pub mod output;

pub use error::{Error, Exit};
pub use load::{builtin_graphs, platform, registry};

/// Ends a real-time run on Ctrl-C / SIGTERM (installed once per process).
pub fn on_interrupt(h: dart_framework::exec::StopHandle) {
    if let Err(e) = ctrlc::set_handler(move || h.interrupt()) {
        eprintln!("warning: cannot install the Ctrl-C handler: {e}");
    }
}
