//! What sees the publications of a run: recorders, the replay comparison, live displays,
//! the simulator's tracker. Every executor hands each publication to one [`Observer`],
//! in tick order (ties: channel order), on the thread that called `run`.

use crate::msg::AnySlot;
use crate::time::Tick;

/// Sees every publication (recorders, replay comparison, live displays).
pub trait Observer {
    fn published(&mut self, tick: Tick, channel: usize, slot: &dyn AnySlot);
    /// An output written by a release, to be published at `stamp` (release tick + LET
    /// deadline): called right after the release, before the publication, in release
    /// order (lockstep only). The multi-process worker sends outputs to other processes
    /// from here, so that they are there before the consumer's window needs them.
    fn released(&mut self, _stamp: Tick, _channel: usize, _slot: &dyn AnySlot) {}
}

impl Observer for () {
    fn published(&mut self, _: Tick, _: usize, _: &dyn AnySlot) {}
}

/// Hands every publication to several observers, in the order they were added.
///
/// ```ignore
/// let mut obs = Fanout::new().with(&mut tracker).with(recorder.as_mut()).with(video.as_mut());
/// rt.run_until(end, &mut obs);
/// ```
#[derive(Default)]
pub struct Fanout<'a>(Vec<&'a mut dyn Observer>);

impl<'a> Fanout<'a> {
    pub fn new() -> Self {
        Self(Vec::new())
    }

    /// Adds an observer; `None` (an optional one not asked for) adds nothing.
    pub fn with<O: Observer + 'a>(mut self, o: impl Into<Option<&'a mut O>>) -> Self {
        if let Some(o) = o.into() {
            self.0.push(o);
        }
        self
    }

    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

impl Observer for Fanout<'_> {
    fn published(&mut self, tick: Tick, channel: usize, slot: &dyn AnySlot) {
        for o in &mut self.0 {
            o.published(tick, channel, slot);
        }
    }
    fn released(&mut self, stamp: Tick, channel: usize, slot: &dyn AnySlot) {
        for o in &mut self.0 {
            o.released(stamp, channel, slot);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{Scalar, Slot};

    struct Log(&'static str, std::rc::Rc<std::cell::RefCell<Vec<String>>>);
    impl Observer for Log {
        fn published(&mut self, tick: Tick, channel: usize, slot: &dyn AnySlot) {
            let v = slot.as_any().downcast_ref::<Slot<Scalar>>().unwrap();
            self.1
                .borrow_mut()
                .push(format!("{} {tick} {channel} {}", self.0, v.value.value));
        }
    }

    #[test]
    fn every_observer_sees_every_publication_in_the_order_added() {
        let seen = std::rc::Rc::new(std::cell::RefCell::new(Vec::new()));
        let mut a = Log("a", seen.clone());
        let mut b = Log("b", seen.clone());
        let absent: Option<&mut Log> = None;
        let mut f = Fanout::new().with(&mut a).with(absent).with(&mut b);
        assert_eq!(f.len(), 2);
        let s = Slot {
            value: Scalar { value: 2.5 },
            tick: Some(7),
        };
        f.published(7, 3, &s);
        f.published(9, 0, &s);
        assert_eq!(
            *seen.borrow(),
            ["a 7 3 2.5", "b 7 3 2.5", "a 9 0 2.5", "b 9 0 2.5"]
        );
    }
}
