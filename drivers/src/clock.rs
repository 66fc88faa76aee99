//! Time stamps of the device layer. Every sample is stamped with `CLOCK_MONOTONIC` in
//! ns at the moment the driver received it (the executor's clock: the caller converts
//! it to a tick, `RtExecutor` tick 0 is its start time on the same clock). A sender's
//! own clock (MAVLink `time_usec`) is related to arrival time by [`SenderClock`].

/// Nanoseconds of `CLOCK_MONOTONIC` (the clock of the real-time executor).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

/// Samples in the sliding window of [`SenderClock`].
pub const CLOCK_WINDOW: usize = 64;

/// Relates a sender's time stamps to our arrival times without a time-sync protocol.
///
/// For every sample `d = arrival_ns − sender_ns` is the clock offset plus the transport
/// delay. The smallest `d` over the last [`CLOCK_WINDOW`] samples estimates the offset
/// plus the *minimum* delay (a min filter; the window follows clock drift, a 50 ppm
/// drift moves the offset 3 ms per minute). `excess_delay_ns = d − min` is then how
/// much later than the fastest recent sample this one arrived: the part of the latency
/// that varies. The absolute one-way delay cannot be known without TIMESYNC; a sender
/// that stamps its sample at capture time makes `excess + minimum delay` the age of
/// the sample.
///
/// A sender clock that steps backwards, or a `d` that changes by more than
/// `jump_ns` (a reboot, a switch between boot time and UNIX time), restarts the window
/// and is counted in `jumps`.
#[derive(Clone, Debug)]
pub struct SenderClock {
    window: [i64; CLOCK_WINDOW],
    n: usize,
    next: usize,
    last_sender_ns: Option<u64>,
    jump_ns: i64,
    /// Restarts of the window.
    pub jumps: u64,
}

impl SenderClock {
    /// `jump_ns`: a change of the offset larger than this is a clock step (1 s is
    /// plenty: network delays are ms).
    pub fn new(jump_ns: u64) -> Self {
        Self {
            window: [0; CLOCK_WINDOW],
            n: 0,
            next: 0,
            last_sender_ns: None,
            jump_ns: jump_ns.min(i64::MAX as u64) as i64,
            jumps: 0,
        }
    }

    fn min(&self) -> Option<i64> {
        self.window[..self.n].iter().copied().min()
    }

    /// Adds one sample; returns `(offset_ns, excess_delay_ns)` where `offset_ns` is the
    /// current estimate of `arrival − sender` at minimum delay.
    pub fn observe(&mut self, sender_ns: u64, arrival_ns: u64) -> (i64, u64) {
        let d = (i128::from(arrival_ns) - i128::from(sender_ns))
            .clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64;
        let backwards = self.last_sender_ns.is_some_and(|l| sender_ns < l);
        let jumped = self
            .min()
            .is_some_and(|m| d.saturating_sub(m).unsigned_abs() > self.jump_ns as u64);
        if backwards || jumped {
            self.n = 0;
            self.next = 0;
            self.jumps += 1;
        }
        self.last_sender_ns = Some(sender_ns);
        self.window[self.next] = d;
        self.next = (self.next + 1) % CLOCK_WINDOW;
        self.n = (self.n + 1).min(CLOCK_WINDOW);
        let m = self.min().unwrap_or(d);
        (m, d.saturating_sub(m).max(0) as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_filter_offset_and_excess() {
        let mut c = SenderClock::new(1_000_000_000);
        // sender clock 5 s behind ours; delays 3, 1, 4 ms
        let off = 5_000_000_000u64;
        let (o, e) = c.observe(1_000_000, 1_000_000 + off + 3_000_000);
        assert_eq!((o, e), ((off + 3_000_000) as i64, 0));
        let (o, e) = c.observe(2_000_000, 2_000_000 + off + 1_000_000);
        assert_eq!((o, e), ((off + 1_000_000) as i64, 0));
        let (o, e) = c.observe(3_000_000, 3_000_000 + off + 4_000_000);
        assert_eq!((o, e), ((off + 1_000_000) as i64, 3_000_000));
        assert_eq!(c.jumps, 0);
    }

    #[test]
    fn window_forgets_old_minimum() {
        let mut c = SenderClock::new(1_000_000_000);
        c.observe(0, 1_000); // a very fast sample
        for k in 1..=CLOCK_WINDOW as u64 {
            c.observe(k * 1_000, k * 1_000 + 5_000);
        }
        // the 1 µs sample has left the window: the minimum is 5 µs again
        assert_eq!(c.observe(100_000, 105_000), (5_000, 0));
    }

    #[test]
    fn clock_steps_restart_the_window() {
        let mut c = SenderClock::new(1_000_000_000);
        c.observe(10_000_000_000, 20_000_000_000);
        // the sender rebooted: its clock restarts near zero
        let (o, e) = c.observe(1_000_000, 20_010_000_000);
        assert_eq!((o, e), (20_009_000_000, 0));
        assert_eq!(c.jumps, 1);
        // the sender's clock steps 6 s forward while ours advances 10 ms
        c.observe(6_001_000_000, 20_020_000_000);
        assert_eq!(c.jumps, 2);
    }
}
