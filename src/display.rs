//! `--video FILE.avi` (the thesis's `--rec`) and `--windows` (thesis 5.7, Fig. 5.8) of
//! `dart run` and `dart sim`: the display sink of `dart_vision::display`, fed as an
//! executor observer.

use crate::error::Error;
use dart_framework::Graph;
use dart_vision::display::Display;

/// The display sink, or None when neither `--video` nor `--windows` is asked. Fails
/// before the run: no display for `--windows`, an unwritable `--video` file, a graph
/// with nothing to show. `prefer`: channel names (`block.port`) to read first.
pub fn open(
    graph: &Graph,
    video: Option<&str>,
    windows: bool,
    prefer: &[&str],
) -> Result<Option<Display>, Error> {
    if video.is_none() && !windows {
        return Ok(None);
    }
    if windows {
        dart_vision::display::check_display()?;
    }
    let mut d = Display::new(graph, prefer)?;
    if let Some(path) = video {
        // an AVI is written, then its index: no directory, no FIFO
        dart_framework::files::check_seekable_output(std::path::Path::new(path))
            .map_err(|e| format!("--video {path}: {e}"))?;
        d.record(path).map_err(|e| format!("--video {e}"))?;
    }
    if windows {
        d.window()?;
    }
    Ok(Some(d))
}

/// Closes the sink and says what it produced (stderr). A video that could not be
/// finished is a failed run.
pub fn close(d: Option<Display>, video: Option<&str>) -> Result<(), Error> {
    let Some(d) = d else { return Ok(()) };
    let r = d.finish().map_err(Error::Run)?;
    if let Some(path) = video {
        eprintln!("wrote {} video frames to {path}", r.recorded);
    }
    if r.shown > 0 {
        eprintln!("showed {} frames in the display window", r.shown);
    }
    Ok(())
}
