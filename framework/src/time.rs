//! Integer logical time (DESIGN.md §2 "Time").
//!
//! The base tick rate is the least common multiple of every rate in the graph
//! (6600 Hz for 200/44/30/22/20 Hz); release `k` of a block of rate `r` happens at
//! tick `k * (base / r)`. Seconds are only ever *derived* from ticks, never summed.

/// Logical time in base ticks since the start of the run.
pub type Tick = u64;

/// The time base of one graph.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TimeBase {
    /// Base tick rate in Hz (LCM of all block rates).
    pub base_hz: u64,
}

pub fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

pub fn lcm(a: u64, b: u64) -> u64 {
    if a == 0 || b == 0 {
        return a.max(b);
    }
    a / gcd(a, b) * b
}

impl TimeBase {
    /// Time base for a set of rates in Hz. Returns `None` for an empty set or a zero rate.
    pub fn from_rates(rates: impl IntoIterator<Item = u32>) -> Option<Self> {
        let mut base = 0u64;
        for r in rates {
            if r == 0 {
                return None;
            }
            base = lcm(base, u64::from(r));
        }
        (base > 0).then_some(Self { base_hz: base })
    }

    /// Ticks between two releases of a block running at `rate_hz`.
    pub fn period_ticks(&self, rate_hz: u32) -> Tick {
        self.base_hz / u64::from(rate_hz)
    }

    /// Seconds at a tick (derived, exact up to f64 rounding of one division).
    pub fn seconds(&self, tick: Tick) -> f64 {
        tick as f64 / self.base_hz as f64
    }

    /// The first tick at or after `seconds` (for durations given on the command line).
    pub fn ticks_ceil(&self, seconds: f64) -> Tick {
        (seconds * self.base_hz as f64).ceil().max(0.0) as Tick
    }

    /// Ticks of the hyperperiod of the given rates (the pattern of releases repeats after it).
    pub fn hyperperiod_ticks(&self, rates: impl IntoIterator<Item = u32>) -> Tick {
        rates.into_iter().map(|r| self.period_ticks(r)).fold(1, lcm)
    }

    /// Nanoseconds at a tick, rounded down (used for MCAP log times).
    pub fn nanos(&self, tick: Tick) -> u64 {
        (u128::from(tick) * 1_000_000_000 / u128::from(self.base_hz)) as u64
    }

    /// Inverse of [`TimeBase::nanos`]: exact as long as `base_hz < 1e9`.
    pub fn tick_from_nanos(&self, nanos: u64) -> Tick {
        (u128::from(nanos) * u128::from(self.base_hz)).div_ceil(1_000_000_000) as Tick
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_rates_give_6600_hz_and_half_second_hyperperiod() {
        let rates = [200, 44, 30, 22, 20];
        let tb = TimeBase::from_rates(rates).unwrap();
        assert_eq!(tb.base_hz, 6600);
        assert_eq!(tb.period_ticks(200), 33);
        assert_eq!(tb.period_ticks(44), 150);
        assert_eq!(tb.period_ticks(30), 220);
        assert_eq!(tb.period_ticks(22), 300);
        assert_eq!(tb.period_ticks(20), 330);
        assert_eq!(tb.hyperperiod_ticks(rates), 3300);
        assert_eq!(tb.seconds(3300), 0.5);
    }

    #[test]
    fn zero_rate_is_rejected() {
        assert_eq!(TimeBase::from_rates([200, 0]), None);
        assert_eq!(TimeBase::from_rates([]), None);
    }

    #[test]
    fn nanos_round_trip_is_exact() {
        let tb = TimeBase { base_hz: 6600 };
        for tick in (0..100_000u64).chain([u32::MAX as u64 * 7]) {
            assert_eq!(tb.tick_from_nanos(tb.nanos(tick)), tick);
        }
    }

    #[test]
    fn seconds_do_not_accumulate_error() {
        let tb = TimeBase { base_hz: 6600 };
        // one hour of 200 Hz releases: derived time is exact to one rounding
        let k = 200 * 3600u64;
        assert_eq!(tb.seconds(k * tb.period_ticks(200)), 3600.0);
    }
}
