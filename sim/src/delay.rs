//! A fixed-capacity delay line for latency models under LET.
//!
//! A block's output is published at release + deadline (the period by default), so
//! a latency longer than one period is modelled by keeping each sample in a ring
//! and writing it at the release whose publication tick equals capture + latency.
//! The ring is allocated in `build`; `push`/`pop_due` never allocate.

use dart_framework::Tick;

/// A FIFO of (due tick, value) with a capacity fixed at construction.
pub struct DelayLine<T: Copy> {
    buf: Vec<(Tick, T)>,
    head: usize,
    len: usize,
    /// Samples dropped because the ring was full (never with a consistent capacity).
    pub overflows: u64,
}

impl<T: Copy + Default> DelayLine<T> {
    pub fn new(capacity: usize) -> Self {
        Self {
            buf: vec![(0, T::default()); capacity.max(1)],
            head: 0,
            len: 0,
            overflows: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Queues `value`, due at `due`. Due ticks must be pushed in increasing order.
    pub fn push(&mut self, due: Tick, value: T) {
        let cap = self.buf.len();
        if self.len == cap {
            self.overflows += 1;
            return;
        }
        if let Some(slot) = self.buf.get_mut((self.head + self.len) % cap) {
            *slot = (due, value);
            self.len += 1;
        }
    }

    /// Removes and returns the oldest sample if it is due at or before `tick`.
    pub fn pop_due(&mut self, tick: Tick) -> Option<(Tick, T)> {
        if self.len == 0 {
            return None;
        }
        let item = *self.buf.get(self.head)?;
        if item.0 > tick {
            return None;
        }
        self.head = (self.head + 1) % self.buf.len();
        self.len -= 1;
        Some(item)
    }
}

/// Latency in whole periods of a block running at `rate_hz`, or why it is not one.
pub fn latency_periods(latency_s: f64, rate_hz: u32) -> Result<u64, String> {
    let n = latency_s * f64::from(rate_hz);
    let r = n.round();
    if (n - r).abs() > 1e-6 {
        return Err(format!(
            "{latency_s} s is {n:.3} periods at {rate_hz} Hz; choose a rate at which it is a whole number (a multiple of the frame rate)"
        ));
    }
    if r < 1.0 {
        return Err(format!(
            "must be at least one period (1/{rate_hz} s) under LET"
        ));
    }
    Ok(r as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fifo_with_due_ticks() {
        let mut d = DelayLine::<u32>::new(2);
        d.push(10, 1);
        d.push(20, 2);
        d.push(30, 3); // full
        assert_eq!(d.overflows, 1);
        assert_eq!(d.pop_due(9), None);
        assert_eq!(d.pop_due(10), Some((10, 1)));
        d.push(30, 3);
        assert_eq!(d.pop_due(100), Some((20, 2)));
        assert_eq!(d.pop_due(100), Some((30, 3)));
        assert!(d.is_empty());
    }

    #[test]
    fn latency_must_be_whole_periods() {
        assert_eq!(latency_periods(0.15, 60), Ok(9));
        assert_eq!(latency_periods(0.005, 200), Ok(1));
        assert!(latency_periods(0.15, 30).is_err());
        assert!(latency_periods(0.001, 200).is_err());
    }
}
