//! Outputs of the commands that must fail before a run, not after it: the `--record`
//! log (a directory, a FIFO, a path without permission are input errors).

use crate::error::Error;
use dart_framework::record::McapRecorder;

/// Opens the `--record` log before the run: a path that cannot be created (a
/// directory, a FIFO, no permission) is an input error.
pub fn create_log(
    path: &str,
    graph: &dart_framework::Graph,
    seed: u64,
    wires: &[String],
) -> Result<McapRecorder<std::io::BufWriter<std::fs::File>>, Error> {
    dart_framework::files::check_seekable_output(std::path::Path::new(path))
        .map_err(|e| Error::Input(format!("--record {path}: {e}")))?;
    let mut rec = McapRecorder::create(path, graph, seed, wires)
        .map_err(|e| Error::Input(format!("--record {e}")))?;
    rec.set_platform(crate::load::platform());
    Ok(rec)
}
