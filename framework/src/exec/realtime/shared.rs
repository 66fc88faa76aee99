//! The state shared by the class threads, the observer loop and the handles other
//! threads hold (a stop request, a driver feeding a source block).

use crate::block::PortFault;
use crate::exec::let_ring::LetRing;
use crate::exec::spsc::SampleQueue;
use crate::exec::sys;
use crate::exec::wiring::Wiring;
use crate::msg::{AnySlot, Message, Slot};
use crate::time::Tick;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering, fence};
use std::sync::{Arc, Mutex};

/// Per producer block: its schedule and how many releases have completed.
pub(super) struct Producer {
    pub(super) period: Tick,
    pub(super) deadline: Tick,
    pub(super) completed: AtomicU64,
    /// Fed by a driver through a [`SourceHandle`]: no schedule to check.
    pub(super) fed: AtomicBool,
}

/// What the display and the recorder see of a class thread while it runs.
#[derive(Default)]
pub(super) struct Live {
    /// Every release of this class with a tick below this one has completed.
    pub(super) done_next: AtomicU64,
    pub(super) releases: AtomicU64,
    pub(super) misses: AtomicU64,
    pub(super) max_jitter_ns: AtomicU64,
}

pub(super) struct Shared {
    pub(super) base_hz: u64,
    /// CLOCK_MONOTONIC ns of tick 0 (0 before `run`).
    pub(super) start_ns: AtomicU64,
    pub(super) rings: Vec<LetRing>,
    pub(super) queues: Vec<SampleQueue>,
    /// Publications are queued for the observer.
    pub(super) observed: AtomicBool,
    pub(super) producers: Vec<Producer>,
    pub(super) wiring: Wiring,
    /// Releases at ticks >= end do not happen.
    pub(super) end: AtomicU64,
    /// The smallest tick at which a block requested a stop (u64::MAX: none).
    pub(super) stop: AtomicU64,
    pub(super) stop_reason: Mutex<Option<(Tick, String)>>,
    /// The earliest port fault: (block index, tick, fault); it also stops the run.
    pub(super) fault: Mutex<Option<(usize, Tick, PortFault)>>,
    pub(super) interrupted: AtomicBool,
    /// The run is over: drivers' samples are refused.
    pub(super) finished: AtomicBool,
    pub(super) live: Vec<Live>,
    pub(super) let_violations: AtomicU64,
    pub(super) late_injections: AtomicU64,
    pub(super) first_violation: AtomicU64,
}

impl Shared {
    pub(super) fn nanos(&self, tick: Tick) -> u64 {
        (u128::from(tick) * 1_000_000_000 / u128::from(self.base_hz)) as u64
    }
    /// The tick of the current wall time, rounded down (0 before tick 0; meaningless
    /// before `run` has set the start time: see [`Shared::now_tick_or_zero`]).
    pub(super) fn now_tick(&self) -> Tick {
        let start = self.start_ns.load(Ordering::Acquire);
        let el = sys::now_ns().saturating_sub(start);
        (u128::from(el) * u128::from(self.base_hz) / 1_000_000_000) as Tick
    }
    /// [`Shared::now_tick`], but 0 before the run has a start time (drivers ask early).
    pub(super) fn now_tick_or_zero(&self) -> Tick {
        if self.start_ns.load(Ordering::Acquire) == 0 {
            return 0;
        }
        self.now_tick()
    }
    pub(super) fn violation(&self, tick: Tick) {
        if tick <= self.stop.load(Ordering::Acquire) {
            self.let_violations.fetch_add(1, Ordering::Relaxed);
            self.first_violation.fetch_min(tick, Ordering::Relaxed);
        }
    }
}

/// Ends a run from another thread (Ctrl-C, SIGTERM, tests).
#[derive(Clone)]
pub struct StopHandle(pub(super) Arc<Shared>);

impl StopHandle {
    /// Ends the run at the next tick: no release at or after it happens, and the
    /// publications up to the current tick are all recorded.
    pub fn interrupt(&self) {
        let s = &self.0;
        s.interrupted.store(true, Ordering::Release);
        let end = if s.start_ns.load(Ordering::Acquire) == 0 {
            0
        } else {
            s.now_tick() + 1
        };
        s.end.fetch_min(end, Ordering::AcqRel);
    }
}

/// A driver's handle on a source block: publishes samples on its outputs stamped with
/// the tick of their arrival (the first tick after the wall-clock time of the call).
/// `Send`, one per block: each output has exactly one writer.
pub struct SourceHandle {
    pub(super) shared: Arc<Shared>,
    pub(super) outputs: Vec<usize>,
    pub(super) scratch: Vec<Box<dyn AnySlot>>,
    pub(super) last: Vec<Option<Tick>>,
}

impl SourceHandle {
    /// The run has started (tick 0 is in the past) and is not over: a publication now
    /// would be accepted.
    pub fn accepting(&self) -> bool {
        let s = &*self.shared;
        let start = s.start_ns.load(Ordering::Acquire);
        start != 0 && sys::now_ns() >= start && !s.finished.load(Ordering::Acquire)
    }

    /// The run is over: publications are refused from now on.
    pub fn finished(&self) -> bool {
        self.shared.finished.load(Ordering::Acquire)
    }

    /// The current tick (0 before the run starts).
    pub fn now_tick(&self) -> Tick {
        self.shared.now_tick_or_zero()
    }

    /// The tick of `CLOCK_MONOTONIC` time `ns` (rounded down; 0 for a time before tick 0
    /// or before the run starts): a device's capture time as a tick.
    pub fn tick_of_ns(&self, ns: u64) -> Tick {
        let s = &*self.shared;
        let start = s.start_ns.load(Ordering::Acquire);
        if start == 0 {
            return 0;
        }
        (u128::from(ns.saturating_sub(start)) * u128::from(s.base_hz) / 1_000_000_000) as Tick
    }

    /// The stamp of the last sample published on output `port`.
    pub fn last_stamp(&self, port: usize) -> Option<Tick> {
        *self.last.get(port)?
    }

    /// The stamp a publication on `port` would get now (see [`SourceHandle::publish`]).
    pub fn stamp_now(&self, port: usize) -> Tick {
        let floor = self.last_stamp(port).map_or(0, |l| l + 1);
        (self.shared.now_tick_or_zero() + 1).max(floor)
    }

    /// Publishes `value` on output `port`; returns its stamp, or `None` when the run has
    /// not started or is over, or the port or type is wrong. Two samples of one port
    /// never share a tick: a second one within a tick is stamped one tick later.
    pub fn publish<T: Message>(&mut self, port: usize, value: T) -> Option<Tick> {
        self.publish_with(port, |v: &mut T| *v = value)
    }

    /// Like [`SourceHandle::publish`], the value written in place by `fill` into the
    /// handle's own slot (which holds the port's previous value): large messages (a
    /// camera frame) are not moved through the stack.
    pub fn publish_with<T: Message>(
        &mut self,
        port: usize,
        fill: impl FnOnce(&mut T),
    ) -> Option<Tick> {
        let s = &*self.shared;
        let start = s.start_ns.load(Ordering::Acquire);
        if start == 0 || sys::now_ns() < start || s.finished.load(Ordering::Acquire) {
            return None;
        }
        let ch = *self.outputs.get(port)?;
        let scratch = self.scratch.get_mut(port)?;
        fill(&mut scratch.as_any_mut().downcast_mut::<Slot<T>>()?.value);
        let last = self.last.get_mut(port)?;
        let floor = last.map_or(0, |l| l + 1);
        let stamp = s.rings[ch].publish_with(&**scratch, || (s.now_tick() + 1).max(floor))?;
        *last = Some(stamp);
        // the stamp must be in memory before the wall clock reaches it: check afterwards
        fence(Ordering::SeqCst);
        if s.now_tick() >= stamp {
            s.late_injections.fetch_add(1, Ordering::Relaxed);
        }
        if s.observed.load(Ordering::Acquire) {
            s.queues[ch].push(stamp, &**scratch);
        }
        Some(stamp)
    }
}
