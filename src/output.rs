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

/// Creates the output directory of `flag` (`--report DIR`, `--csv DIR`) and its
/// parents before the work starts. A path that exists and is not a directory is named
/// with what it is (`create_dir_all` only says "File exists"); other failures keep the
/// system's reason.
pub fn create_dir(flag: &str, dir: &std::path::Path) -> Result<(), Error> {
    use std::os::unix::fs::FileTypeExt;
    let at = |why: String| Error::Input(format!("{flag} {}: {why}", dir.display()));
    if let Ok(m) = std::fs::metadata(dir) {
        let t = m.file_type();
        let what = if t.is_dir() {
            return Ok(());
        } else if t.is_char_device() || t.is_block_device() {
            "a device"
        } else if t.is_fifo() {
            "a FIFO"
        } else if t.is_socket() {
            "a socket"
        } else {
            "a file"
        };
        return Err(at(format!(
            "is {what}, not a directory ({flag} writes a directory of files)"
        )));
    }
    std::fs::create_dir_all(dir).map_err(|e| at(format!("cannot create the directory: {e}")))
}
