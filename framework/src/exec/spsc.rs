//! A bounded single-producer single-consumer queue of samples of one wire: the real-time
//! thread that publishes on the wire pushes a copy of each publication (a `memcpy`, no
//! allocation, never blocks); the low-priority recorder thread pops them. When the queue
//! is full the sample is not queued and the loss is counted (and reported).

use crate::msg::AnySlot;
use crate::time::Tick;
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

pub struct SampleQueue {
    slots: Box<[UnsafeCell<Box<dyn AnySlot>>]>,
    /// Next slot to pop (written by the consumer).
    head: AtomicUsize,
    /// Next slot to push (written by the producer).
    tail: AtomicUsize,
    pub lost: AtomicU64,
    pub pushed: AtomicU64,
}

// SAFETY: slot `i` is written by the producer only while `tail - head < len` says the
// consumer does not own it, and read by the consumer only between the producer's Release
// store of `tail` past it and its own Release store of `head` past it.
unsafe impl Sync for SampleQueue {}

impl SampleQueue {
    pub fn new(len: usize, new_slot: impl Fn() -> Box<dyn AnySlot>) -> Self {
        Self {
            slots: (0..len.max(1))
                .map(|_| UnsafeCell::new(new_slot()))
                .collect(),
            head: AtomicUsize::new(0),
            tail: AtomicUsize::new(0),
            lost: AtomicU64::new(0),
            pushed: AtomicU64::new(0),
        }
    }

    /// Producer: queues a copy of `value` stamped `tick`; false (and counted) when full.
    pub fn push(&self, tick: Tick, value: &dyn AnySlot) -> bool {
        let tail = self.tail.load(Ordering::Relaxed);
        let head = self.head.load(Ordering::Acquire);
        if tail.wrapping_sub(head) >= self.slots.len() {
            self.lost.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        // SAFETY: see the Sync impl: the consumer does not own this slot.
        let dst = unsafe { &mut *self.slots[tail % self.slots.len()].get() };
        dst.copy_value_from(value);
        dst.set_tick(Some(tick));
        self.tail.store(tail.wrapping_add(1), Ordering::Release);
        self.pushed.fetch_add(1, Ordering::Relaxed);
        true
    }

    /// Consumer: the oldest queued sample, without removing it.
    pub fn front(&self) -> Option<&dyn AnySlot> {
        let head = self.head.load(Ordering::Relaxed);
        if head == self.tail.load(Ordering::Acquire) {
            return None;
        }
        // SAFETY: see the Sync impl: the producer published this slot and will not
        // touch it until `head` moves past it.
        Some(unsafe { &**self.slots[head % self.slots.len()].get() })
    }

    /// Consumer: removes the oldest sample.
    pub fn pop(&self) {
        let head = self.head.load(Ordering::Relaxed);
        if head != self.tail.load(Ordering::Acquire) {
            self.head.store(head.wrapping_add(1), Ordering::Release);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{Scalar, Slot};

    #[test]
    fn fifo_and_counted_overflow() {
        let q = SampleQueue::new(2, Slot::<Scalar>::boxed);
        let s = |v| Slot {
            value: Scalar { value: v },
            tick: None,
        };
        assert!(q.push(1, &s(1.0)));
        assert!(q.push(2, &s(2.0)));
        assert!(!q.push(3, &s(3.0)));
        assert_eq!(q.lost.load(Ordering::Relaxed), 1);
        assert_eq!(q.front().and_then(|f| f.tick()), Some(1));
        q.pop();
        assert!(q.push(4, &s(4.0)));
        let f = q.front().unwrap();
        let v = f.as_any().downcast_ref::<Slot<Scalar>>().unwrap();
        assert_eq!((v.value.value, v.tick), (2.0, Some(2)));
        q.pop();
        assert_eq!(q.front().and_then(|f| f.tick()), Some(4));
        q.pop();
        q.pop(); // popping an empty queue is harmless
        assert!(q.front().is_none());
    }

    #[test]
    fn threads_pass_every_sample_in_order() {
        let q = std::sync::Arc::new(SampleQueue::new(16, Slot::<Scalar>::boxed));
        let p = q.clone();
        let h = std::thread::spawn(move || {
            let mut k = 0u64;
            while k < 50_000 {
                let s = Slot {
                    value: Scalar { value: k as f64 },
                    tick: None,
                };
                if p.push(k, &s) {
                    k += 1;
                } else {
                    std::thread::yield_now();
                }
            }
        });
        let mut want = 0u64;
        while want < 50_000 {
            if let Some(f) = q.front() {
                let v = f.as_any().downcast_ref::<Slot<Scalar>>().unwrap();
                assert_eq!((v.value.value, v.tick), (want as f64, Some(want)));
                q.pop();
                want += 1;
            } else {
                std::thread::yield_now();
            }
        }
        h.join().unwrap();
    }
}
