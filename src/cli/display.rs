//! `--rec FILE` and `--windows` (thesis 5.7, Fig. 5.8) of `dart run` and `dart sim`: the
//! display sink of `dart_vision::display`, fed as an executor observer.

use dart_framework::Graph;
use dart_framework::exec::Observer;
use dart_framework::msg::AnySlot;
use dart_framework::time::Tick;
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

/// Feeds every publication to an observer, then to an optional second one.
pub struct Tee<'a, A: Observer + ?Sized, B: Observer + ?Sized>(
    pub &'a mut A,
    pub Option<&'a mut B>,
);

impl<A: Observer + ?Sized, B: Observer + ?Sized> Observer for Tee<'_, A, B> {
    fn published(&mut self, tick: Tick, channel: usize, slot: &dyn AnySlot) {
        self.0.published(tick, channel, slot);
        if let Some(b) = self.1.as_mut() {
            b.published(tick, channel, slot);
        }
    }
}
