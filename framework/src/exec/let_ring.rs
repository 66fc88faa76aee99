//! A wait-free LET channel: a ring of slots, each stamped with its logical
//! publication tick and pinned by its readers (docs/realtime.md "The LET ring").
//!
//! * The **writer** (the one thread that runs the producing block, or one driver) fills
//!   the oldest slot, `ring[w mod N]`, after its release at `t`, and stamps it with
//!   `t + deadline`: a tick no reader released before it may select, so the new sample
//!   is invisible until its publication tick although it is already in memory.
//! * A **reader** released at tick `r` selects the slot with the largest stamp `<= r`
//!   and pins it (reader count + 1, by compare-and-swap on the slot's state word), so the
//!   block's step reads it in place, through a plain `&dyn AnySlot`, for the whole step.
//! * The writer claims a slot only when its reader count is 0 (one compare-and-swap
//!   from `(stamp, 0 readers)` to `WRITING`), so no slot is ever read and written at once:
//!   the structure is free of data races in the Rust memory model, not merely "validated
//!   after the fact" like a seqlock (a block's step cannot be retried, it has state).
//!
//! Progress: the writer makes at most [`CLAIM_TRIES`] compare-and-swaps and never waits;
//! when the oldest slot is still pinned (a reader is later than the ring was sized for)
//! it drops the publication and counts it. A reader retries its pin only when the writer
//! reclaimed the slot between its scan and its pin, at most [`PIN_TRIES`] times.
//!
//! Sizing: [`ring_len`] gives enough slots that, when every block meets its deadline, a
//! reader's target is never the oldest slot while the reader may still hold it.

use crate::msg::AnySlot;
use crate::time::Tick;
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicU64, Ordering};

/// The stamp of a slot that is being written or was never written.
const NO_TICK: u64 = (1 << 48) - 1;
const READERS_MASK: u64 = 0xffff;
/// A slot claimed by a writer: no stamp, and a reader field no writer can claim from.
const WRITING: u64 = (NO_TICK << 16) | READERS_MASK;
/// Compare-and-swap attempts of a writer before it gives up (and counts a drop).
pub const CLAIM_TRIES: usize = 4;
/// Scan-and-pin attempts of a reader before it gives up (and counts a violation).
pub const PIN_TRIES: usize = 64;
/// Largest tick a stamp can hold (2^48 - 2: 1350 years at the thesis's 6600 Hz).
pub const MAX_STAMP: Tick = NO_TICK - 1;

fn pack(tick: u64, readers: u64) -> u64 {
    (tick << 16) | readers
}
fn stamp_of(state: u64) -> u64 {
    state >> 16
}
fn readers_of(state: u64) -> u64 {
    state & READERS_MASK
}

struct RingSlot {
    /// `stamp << 16 | readers`
    state: AtomicU64,
    value: UnsafeCell<Box<dyn AnySlot>>,
}

/// One wire's ring.
pub struct LetRing {
    slots: Box<[RingSlot]>,
    /// Publications so far (written by the writer only).
    writes: AtomicU64,
    /// Stamp of the first publication ever (`u64::MAX` before it).
    first: AtomicU64,
    /// Publications dropped because the oldest slot was still pinned.
    pub dropped: AtomicU64,
}

// SAFETY: a slot's value is written only by the one writer that moved its state from
// `(stamp, 0 readers)` to WRITING by compare-and-swap (Acquire; a second writer cannot
// claim a WRITING slot: its reader field is not 0), and read only through a `Pinned`
// guard (reader count > 0, which a claim requires to be 0; a WRITING slot has no stamp
// and is never pinned). The state word's Release/Acquire orderings order the accesses.
unsafe impl Sync for LetRing {}

/// A pinned slot: the sample cannot be overwritten while this guard lives.
pub struct Pinned<'a> {
    ring: &'a LetRing,
    index: usize,
}

impl Pinned<'_> {
    /// The pinned sample (value and stamp).
    pub fn slot(&self) -> &dyn AnySlot {
        // SAFETY: the slot is pinned (readers > 0) for the guard's lifetime, so no
        // writer can claim it; the reference cannot outlive the guard.
        unsafe { &**self.ring.slots[self.index].value.get() }
    }
}

impl Drop for Pinned<'_> {
    fn drop(&mut self) {
        self.ring.slots[self.index]
            .state
            .fetch_sub(1, Ordering::Release);
    }
}

/// What a reader found.
pub enum Pick<'a> {
    /// The latest sample stamped `<= r`, pinned.
    Found(Pinned<'a>),
    /// Nothing has been published at a tick `<= r`.
    Nothing,
    /// A sample stamped `<= r` existed but was overwritten before it could be pinned
    /// (the reader is late): the LET result is lost.
    Evicted,
}

/// Ring length for a wire whose producer has `period` and `deadline` ticks and whose
/// slowest reader may hold a sample for `reader_deadline` ticks after its release.
///
/// Between a reader's release `r` and the end of its step (`r + reader_deadline` when it
/// meets its deadline) the producer can start at most
/// `floor((reader_deadline + deadline - 1) / period) + 1` releases after the one whose
/// sample the reader needs (those released after `r - deadline`); each overwrites the
/// oldest slot. One more slot than that keeps the reader's sample; one spare for margin.
pub fn ring_len(period: Tick, deadline: Tick, reader_deadline: Tick) -> usize {
    let period = period.max(1);
    let writes = (reader_deadline + deadline).saturating_sub(1) / period + 1;
    (writes as usize + 2).clamp(3, 4096)
}

impl LetRing {
    /// `len` slots made by `new_slot` (the wire's message type).
    pub fn new(len: usize, new_slot: impl Fn() -> Box<dyn AnySlot>) -> Self {
        let slots = (0..len.max(2))
            .map(|_| RingSlot {
                state: AtomicU64::new(pack(NO_TICK, 0)),
                value: UnsafeCell::new(new_slot()),
            })
            .collect();
        Self {
            slots,
            writes: AtomicU64::new(0),
            first: AtomicU64::new(u64::MAX),
            dropped: AtomicU64::new(0),
        }
    }

    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Publications written so far.
    pub fn writes(&self) -> u64 {
        self.writes.load(Ordering::Acquire)
    }

    /// Writer: publishes a copy of `value` stamped `stamp`. Stamps of one ring must
    /// increase. Returns false (and counts a drop) when the oldest slot is still pinned
    /// by a late reader. Wait-free: at most [`CLAIM_TRIES`] compare-and-swaps.
    ///
    /// One thread should write a ring (the executor guarantees it); a second concurrent
    /// writer is safe but loses its publication (counted as a drop).
    pub fn publish(&self, stamp: Tick, value: &dyn AnySlot) -> bool {
        self.publish_with(value, || stamp).is_some()
    }

    /// Like [`LetRing::publish`], the stamp computed by `stamp` after the value is
    /// copied (drivers stamp the arrival tick as late as possible). Returns the stamp.
    pub fn publish_with(&self, value: &dyn AnySlot, stamp: impl FnOnce() -> Tick) -> Option<Tick> {
        let w = self.writes.load(Ordering::Relaxed);
        let slot = &self.slots[(w % self.slots.len() as u64) as usize];
        let mut claimed = false;
        for _ in 0..CLAIM_TRIES {
            let s = slot.state.load(Ordering::Acquire);
            if readers_of(s) != 0 {
                break;
            }
            if slot
                .state
                .compare_exchange(s, WRITING, Ordering::AcqRel, Ordering::Acquire)
                .is_ok()
            {
                claimed = true;
                break;
            }
        }
        if !claimed {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return None;
        }
        // SAFETY: the slot is WRITING with 0 readers; readers pin only stamped slots,
        // so this thread has exclusive access until the Release store below.
        let dst = unsafe { &mut *slot.value.get() };
        let ok = dst.copy_value_from(value);
        let stamp = stamp().min(MAX_STAMP);
        dst.set_tick(Some(stamp));
        if !ok {
            // type mismatch (never happens through the executor): leave the slot empty
            slot.state.store(pack(NO_TICK, 0), Ordering::Release);
            return None;
        }
        slot.state.store(pack(stamp, 0), Ordering::Release);
        if w == 0 {
            self.first.store(stamp, Ordering::Release);
        }
        self.writes.store(w + 1, Ordering::Release);
        Some(stamp)
    }

    /// Reader released at `r`: selects and pins the latest sample stamped `<= r`.
    pub fn pin(&self, r: Tick) -> Pick<'_> {
        for _ in 0..PIN_TRIES {
            let mut best: Option<(usize, u64)> = None;
            for (i, s) in self.slots.iter().enumerate() {
                let st = s.state.load(Ordering::Acquire);
                let t = stamp_of(st);
                if t != NO_TICK && t <= r && best.is_none_or(|(_, bt)| stamp_of(bt) < t) {
                    best = Some((i, st));
                }
            }
            let Some((i, mut st)) = best else {
                let first = self.first.load(Ordering::Acquire);
                return if first <= r {
                    Pick::Evicted
                } else {
                    Pick::Nothing
                };
            };
            let want = stamp_of(st);
            let slot = &self.slots[i];
            loop {
                if stamp_of(st) != want || readers_of(st) == READERS_MASK {
                    break; // reclaimed by the writer: scan again
                }
                match slot.state.compare_exchange_weak(
                    st,
                    st + 1,
                    Ordering::AcqRel,
                    Ordering::Acquire,
                ) {
                    Ok(_) => {
                        return Pick::Found(Pinned {
                            ring: self,
                            index: i,
                        });
                    }
                    Err(now) => st = now,
                }
            }
        }
        Pick::Evicted
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{Scalar, Slot};

    fn scalar(v: f64) -> Box<dyn AnySlot> {
        Box::new(Slot {
            value: Scalar { value: v },
            tick: None,
        })
    }
    fn value(p: &Pinned<'_>) -> (f64, Option<Tick>) {
        let s = p.slot();
        let v = s.as_any().downcast_ref::<Slot<Scalar>>().unwrap();
        (v.value.value, v.tick)
    }
    fn ring(n: usize) -> LetRing {
        LetRing::new(n, Slot::<Scalar>::boxed)
    }

    #[test]
    fn reader_sees_the_latest_stamp_not_after_its_release() {
        let r = ring(4);
        assert!(matches!(r.pin(100), Pick::Nothing));
        r.publish(33, &*scalar(1.0));
        r.publish(66, &*scalar(2.0));
        r.publish(99, &*scalar(3.0));
        assert!(matches!(r.pin(32), Pick::Nothing));
        for (rel, want) in [
            (33, 1.0),
            (65, 1.0),
            (66, 2.0),
            (98, 2.0),
            (99, 3.0),
            (1000, 3.0),
        ] {
            let Pick::Found(p) = r.pin(rel) else {
                panic!("release {rel}")
            };
            assert_eq!(value(&p).0, want, "release {rel}");
            drop(p);
        }
        // the stamp is the publication tick the block sees through read_stamped
        let Pick::Found(p) = r.pin(70) else { panic!() };
        assert_eq!(value(&p), (2.0, Some(66)));
        drop(p);
    }

    #[test]
    fn a_future_stamp_is_invisible_although_written() {
        let r = ring(3);
        r.publish(10, &*scalar(1.0));
        r.publish(20, &*scalar(2.0)); // release 10 + deadline 10: in memory, not yet visible
        let Pick::Found(p) = r.pin(19) else { panic!() };
        assert_eq!(value(&p).0, 1.0);
        drop(p);
    }

    #[test]
    fn oldest_first_reuse_and_eviction_is_detected() {
        let r = ring(3);
        for k in 1..=5u64 {
            r.publish(10 * k, &*scalar(k as f64));
        }
        // ring holds stamps 30, 40, 50; a reader released at 25 needed stamp 20
        assert!(matches!(r.pin(25), Pick::Evicted));
        assert!(matches!(r.pin(5), Pick::Nothing));
        let Pick::Found(p) = r.pin(35) else { panic!() };
        assert_eq!(value(&p).0, 3.0);
        drop(p);
        assert_eq!(r.writes(), 5);
    }

    #[test]
    fn a_pinned_slot_is_never_overwritten_the_publication_is_dropped() {
        let r = ring(2);
        r.publish(1, &*scalar(1.0));
        r.publish(2, &*scalar(2.0));
        let Pick::Found(p) = r.pin(1) else { panic!() };
        // the next write targets the oldest slot (stamp 1), which is pinned
        assert!(!r.publish(3, &*scalar(3.0)));
        assert_eq!(r.dropped.load(Ordering::Relaxed), 1);
        assert_eq!(value(&p), (1.0, Some(1)));
        drop(p);
        assert!(r.publish(3, &*scalar(3.0)));
        let Pick::Found(p) = r.pin(3) else { panic!() };
        assert_eq!(value(&p).0, 3.0);
        drop(p);
    }

    #[test]
    fn ring_len_covers_the_slowest_reader() {
        // 200 Hz producer (33 ticks), 20 Hz reader (330 ticks): at most 11 writes
        // after the reader's sample while it holds it -> 13 slots.
        assert_eq!(ring_len(33, 33, 330), 13);
        // 30 Hz producer (220 ticks) read by a 200 Hz reader (33 ticks): at most 2 writes
        // in (r - 220, r + 33) -> 4 slots.
        assert_eq!(ring_len(220, 220, 33), 4);
        // simulate: producer every 33 ticks, reader at r holds until r + 330; count the
        // writes that happen (release tick < r + 330) after the reader's sample.
        for r in 0..2000u64 {
            if r < 33 {
                continue;
            }
            let j = (r - 33) / 33; // producer release whose sample the reader needs
            let later = (j + 1..).take_while(|k| k * 33 < r + 330).count();
            assert!(later < ring_len(33, 33, 330), "r = {r}");
        }
    }

    #[test]
    fn concurrent_readers_never_see_a_torn_or_future_sample() {
        use std::sync::Arc;
        use std::sync::atomic::AtomicBool;
        let r = Arc::new(ring(8));
        let done = Arc::new(AtomicBool::new(false));
        // the latest stamp actually published (a reader preempted while it holds a pin
        // makes the writer drop publications: allowed, and counted)
        let latest = Arc::new(AtomicU64::new(0));
        let readers: Vec<_> = (0..2)
            .map(|_| {
                let (r, done, latest) = (r.clone(), done.clone(), latest.clone());
                std::thread::spawn(move || {
                    let mut n = 0u64;
                    while !done.load(Ordering::Relaxed) || n == 0 {
                        let rel = latest.load(Ordering::Acquire);
                        if let Pick::Found(p) = r.pin(rel) {
                            let (v, t) = value(&p);
                            // value k is always stamped 10 k and never later than rel
                            assert_eq!(t, Some(v as u64 * 10));
                            assert!(v as u64 * 10 <= rel);
                            drop(p);
                            n += 1;
                        }
                    }
                    n
                })
            })
            .collect();
        for k in 1..=20_000u64 {
            if r.publish(10 * k, &*scalar(k as f64)) {
                latest.store(10 * k, Ordering::Release);
            }
        }
        done.store(true, Ordering::Relaxed);
        for h in readers {
            assert!(h.join().unwrap() > 0);
        }
    }
}
