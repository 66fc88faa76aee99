//! `--rec FILE` and `--windows` (thesis 5.7, Fig. 5.8) of `dart run` and `dart sim`: the
//! display sink of `dart_vision::display`, fed as an executor observer.

use dart_framework::Graph;
use dart_vision::display::Display;

/// The display sink, or None when neither `--rec` nor `--windows` is asked. Fails
/// before the run: no display for `--windows`, an unwritable `--rec` file, a graph with
/// nothing to show. `prefer`: channel names (`block.port`) to read first.
pub fn open(
    graph: &Graph,
    rec: Option<&str>,
    windows: bool,
    prefer: &[&str],
) -> Result<Option<Display>, String> {
    if rec.is_none() && !windows {
        return Ok(None);
    }
    if windows {
        dart_vision::display::check_display()?;
    }
    let mut d = Display::new(graph, prefer)?;
    if let Some(path) = rec {
        d.record(path)?;
    }
    if windows {
        d.window()?;
    }
    Ok(Some(d))
}

/// Closes the sink and says what it produced (stderr).
pub fn close(d: Option<Display>, rec: Option<&str>) -> Result<(), String> {
    let Some(d) = d else { return Ok(()) };
    let r = d.finish()?;
    if let Some(path) = rec {
        eprintln!("wrote {} video frames to {path}", r.recorded);
    }
    if r.shown > 0 {
        eprintln!("showed {} frames in the display window", r.shown);
    }
    Ok(())
}
