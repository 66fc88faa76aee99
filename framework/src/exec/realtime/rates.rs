//! `--displaySampleTime` (thesis 5.10): the active threads with their expected and
//! measured rates, printed once a second by the observer loop.

use super::shared::Shared;
use crate::exec::sys;
use std::sync::atomic::Ordering;

/// `--displaySampleTime`: the active threads, expected and measured rates, once a second.
pub(super) struct RatePrinter {
    pub(super) last_ns: u64,
    pub(super) last_releases: Vec<u64>,
}

impl RatePrinter {
    pub(super) fn new(s: &Shared, classes: usize) -> Self {
        Self {
            last_ns: s.start_ns.load(Ordering::Acquire),
            last_releases: vec![0; classes],
        }
    }
    pub(super) fn tick(&mut self, s: &Shared, meta: &[(u32, String)]) {
        let now = sys::now_ns();
        if now < self.last_ns + 1_000_000_000 {
            return;
        }
        let dt = (now - self.last_ns) as f64 / 1e9;
        let el = now.saturating_sub(s.start_ns.load(Ordering::Acquire)) as f64 / 1e9;
        let mut out = format!("[{el:7.1} s] active threads:\n");
        for (i, (rate, names)) in meta.iter().enumerate() {
            let l = &s.live[i];
            let r = l.releases.load(Ordering::Relaxed);
            // the first window also holds the release at tick 0: count intervals
            let prev = self
                .last_releases
                .get(i)
                .copied()
                .unwrap_or(0)
                .max(1)
                .min(r);
            let jit = l.max_jitter_ns.swap(0, Ordering::Relaxed);
            out.push_str(&format!(
                "  {rate:>5} Hz [{names}]: expected {:.2} Hz, measured {:.2} Hz, max jitter {:.1} us, deadline misses {}\n",
                f64::from(*rate),
                r.saturating_sub(prev) as f64 / dt,
                jit as f64 / 1e3,
                l.misses.load(Ordering::Relaxed)
            ));
            if let Some(p) = self.last_releases.get_mut(i) {
                *p = r;
            }
        }
        eprint!("{out}");
        self.last_ns = now;
    }
}
