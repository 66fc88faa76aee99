//! The drivers' clock: CLOCK_MONOTONIC, the clock V4L2 stamps its buffers with
//! (`V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC`) and the one the real-time executor's ticks are
//! derived from. Drivers stamp in nanoseconds; converting to ticks is the caller's job.

/// CLOCK_MONOTONIC now, in nanoseconds.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC exists on every Linux
    // kernel, so the call cannot fail (it would return EINVAL only for a bad clock id).
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_ns_matches_std_instant_and_never_goes_back() {
        // std's Instant is CLOCK_MONOTONIC on Linux: an interval measured with both agrees.
        let t0 = std::time::Instant::now();
        let a = monotonic_ns();
        std::thread::sleep(std::time::Duration::from_millis(20));
        let b = monotonic_ns();
        let std_ns = t0.elapsed().as_nanos() as u64;
        assert!(b > a);
        assert!(b - a <= std_ns, "{} > {}", b - a, std_ns);
        assert!(b - a >= 20_000_000);
    }
}
