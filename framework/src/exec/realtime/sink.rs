//! A driver's handle on the wires a driver node drains to its device (a sink: the serial
//! link's `tx`, the autopilot's `command`).
//!
//! **Why a tap on the LET ring, not the observer queue.** The observer (recorder,
//! display) sees publications on the calling thread, at normal priority, behind a
//! horizon that trails the wall clock by the drivers' 10 ms of stamp slack, and only
//! when something observes. A sink reading there would add that lag to every set-point
//! sent to the mixer or the autopilot. The ring holds the sample at its publication
//! tick already: a sink sleeps until the next tick at which one of its inputs'
//! producers publishes (`k · period + deadline`, known from the graph) and pins the
//! latest sample stamped `<=` that tick, exactly what a block released at that tick
//! would read, with no added latency and no change to the class threads. A pin lasts
//! only for the copy out of the slot, as a block's read would.

use super::shared::Shared;
use crate::exec::let_ring::Pick;
use crate::exec::sys;
use crate::msg::{Message, Slot};
use crate::time::Tick;
use std::sync::Arc;
use std::sync::atomic::Ordering;

/// Longest single sleep of [`SinkHandle::sleep_until`]: a stop is seen at least this
/// often.
const SLICE_NS: u64 = 50_000_000;

/// Reads the input wires of a driver node (see the module doc). `Send`, one per node.
pub struct SinkHandle {
    pub(super) shared: Arc<Shared>,
    /// Per input port: the channel it reads (`None`: not wired).
    pub(super) inputs: Vec<Option<usize>>,
    /// Per input port: the stamp of the last sample handed out.
    pub(super) last: Vec<Option<Tick>>,
}

impl SinkHandle {
    /// Whether input `port` is wired in the graph.
    pub fn is_wired(&self, port: usize) -> bool {
        matches!(self.inputs.get(port), Some(Some(_)))
    }

    /// The current tick (0 before the run starts).
    pub fn now_tick(&self) -> Tick {
        self.shared.now_tick_or_zero()
    }

    /// The run has started (tick 0 is in the past).
    pub fn started(&self) -> bool {
        let start = self.shared.start_ns.load(Ordering::Acquire);
        start != 0 && sys::now_ns() >= start
    }

    /// The run is over, or ends before `tick`: nothing will be published at `tick`.
    pub fn over_at(&self, tick: Tick) -> bool {
        let s = &*self.shared;
        s.finished.load(Ordering::Acquire)
            || tick >= s.end.load(Ordering::Acquire)
            || tick > s.stop.load(Ordering::Acquire)
    }

    /// The first tick `> after` at which a producer of a wired input publishes: release
    /// `k` of a producer with period `p` and deadline `d` publishes at `k·p + d`. A
    /// producer fed by a driver publishes at arrival ticks; its period is the wait.
    /// `None` when no input is wired.
    pub fn next_publication(&self, after: Tick) -> Option<Tick> {
        let s = &*self.shared;
        self.inputs
            .iter()
            .flatten()
            .filter_map(|&ch| s.wiring.channels.get(ch))
            .map(|c| {
                let (p, d) = (c.period.max(1), c.deadline.min(c.period.max(1)));
                if after < d {
                    d
                } else {
                    // smallest k with k p + d > after
                    ((after - d) / p + 1) * p + d
                }
            })
            .min()
    }

    /// Sleeps until the wall time of `tick` (in slices of at most 50 ms; before the run
    /// starts, until it does). Returns false, at once or when noticed, if the run is
    /// over or ends before `tick`, or `keep_going` says stop.
    pub fn sleep_until(&self, tick: Tick, keep_going: &dyn Fn() -> bool) -> bool {
        loop {
            if self.over_at(tick) || !keep_going() {
                return false;
            }
            let start = self.shared.start_ns.load(Ordering::Acquire);
            let now = sys::now_ns();
            if start == 0 {
                sys::sleep_until_ns(now + 5_000_000);
                continue;
            }
            let at = start.saturating_add(self.shared.nanos(tick));
            if now >= at {
                return true;
            }
            sys::sleep_until_ns(at.min(now + SLICE_NS));
        }
    }

    /// The latest sample on input `port` stamped `<= at`, with its stamp, if it is newer
    /// than the last one this handle returned for the port (a copy: the pin is released
    /// before this returns). `None`: nothing new, the port is not wired, or `T` is not
    /// the wire's type.
    pub fn take<T: Message>(&mut self, port: usize, at: Tick) -> Option<(T, Tick)> {
        let ch = (*self.inputs.get(port)?)?;
        let ring = self.shared.rings.get(ch)?;
        let Pick::Found(pin) = ring.pin(at) else {
            return None;
        };
        let slot = pin.slot().as_any().downcast_ref::<Slot<T>>()?;
        let stamp = slot.tick?;
        let last = self.last.get_mut(port)?;
        if last.is_some_and(|l| l >= stamp) {
            return None;
        }
        *last = Some(stamp);
        Some((slot.value, stamp))
    }
}
