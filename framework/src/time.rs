//! Integer logical time (DESIGN.md §2 "Time").
//!
//! The base tick rate is the least common multiple of every rate in the graph
//! (6600 Hz for 200/44/30/22/20 Hz); release `k` of a block of rate `r` happens at
//! tick `k * (base / r)`. Seconds are only ever *derived* from ticks, never summed.
//!
//! Two bounds keep every tick and every log time exact:
//! * the base rate is below 1 GHz ([`MAX_BASE_HZ`]): MCAP log times are nanoseconds,
//!   and `tick -> ns` ([`TimeBase::nanos`]) is one-to-one, with [`TimeBase::tick_from_nanos`]
//!   its exact inverse, only while a tick lasts at least one nanosecond;
//! * a logical time is at most [`MAX_SECONDS`] (about 31.7 years): at the largest base
//!   rate that is 10^18 ticks, so a tick count, the nanosecond log time and any
//!   `tick + deadline` stay far inside `u64` (1.8 * 10^19).
//!
//! Seconds become ticks in exactly one place, [`TimeBase::ticks`], with one rounding
//! rule: the nearest tick (half a tick rounds away from zero).

/// Logical time in base ticks since the start of the run.
pub type Tick = u64;

/// The largest base tick rate, Hz: below 1 GHz, so that a tick lasts at least one
/// nanosecond and log times (nanoseconds) map to ticks one to one.
pub const MAX_BASE_HZ: u64 = 1_000_000_000 - 1;

/// The longest logical time, seconds (10^9 s, about 31.7 years).
pub const MAX_SECONDS: f64 = 1e9;

/// A duration or a rate set that has no exact tick representation.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TimeError {
    #[error("{} s is not a number of seconds >= 0", fmt_seconds(*.0))]
    NotSeconds(f64),
    #[error(
        "{} s is longer than the longest logical time, 1e9 s (about 31.7 years)",
        fmt_seconds(*.0)
    )]
    TooLong(f64),
    #[error("a rate of 0 Hz")]
    ZeroRate,
    #[error("no rates")]
    NoRates,
    #[error(
        "the base tick rate (the least common multiple of the rates {rates}) is {}, \
         above the limit of 999999999 Hz: log times are nanoseconds, exact only while a \
         tick lasts at least 1 ns; choose rates with a smaller common multiple",
        base.map_or("more than 2^64 Hz".to_string(), |b| format!("{b} Hz"))
    )]
    BaseTooHigh {
        /// The rates, as `a, b, c Hz`.
        rates: String,
        /// The base rate, when it fits in `u64`.
        base: Option<u64>,
    },
}

/// The time base of one graph.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TimeBase {
    /// Base tick rate in Hz (LCM of all block rates), 1..=[`MAX_BASE_HZ`].
    pub base_hz: u64,
}

pub fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

/// Least common multiple; `None` when it does not fit in `u64`.
pub fn checked_lcm(a: u64, b: u64) -> Option<u64> {
    if a == 0 || b == 0 {
        return Some(a.max(b));
    }
    (a / gcd(a, b)).checked_mul(b)
}

/// Seconds for messages: `0.5`, `600`, `1e19`, `1e-9` (not twenty digits).
pub fn fmt_seconds(s: f64) -> String {
    if s != 0.0 && s.is_finite() && !(1e-4..1e7).contains(&s.abs()) {
        format!("{s:e}")
    } else {
        format!("{s}")
    }
}

/// `a, b, c Hz` (sorted, without repeats).
pub fn rate_list(rates: impl IntoIterator<Item = u32>) -> String {
    let mut r: Vec<u32> = rates.into_iter().collect();
    r.sort_unstable();
    r.dedup();
    let s: Vec<String> = r.iter().map(u32::to_string).collect();
    format!("{} Hz", s.join(", "))
}

impl TimeBase {
    /// A time base of `base_hz`, which must be in 1..=[`MAX_BASE_HZ`].
    pub fn new(base_hz: u64) -> Result<Self, TimeError> {
        match base_hz {
            0 => Err(TimeError::ZeroRate),
            b if b > MAX_BASE_HZ => Err(TimeError::BaseTooHigh {
                rates: format!("{b} Hz"),
                base: Some(b),
            }),
            b => Ok(Self { base_hz: b }),
        }
    }

    /// Time base for a set of rates in Hz: their least common multiple, which must not
    /// exceed [`MAX_BASE_HZ`] (checked arithmetic: it never wraps).
    pub fn from_rates(rates: impl IntoIterator<Item = u32>) -> Result<Self, TimeError> {
        let rates: Vec<u32> = rates.into_iter().collect();
        let mut base = 0u64;
        for &r in &rates {
            if r == 0 {
                return Err(TimeError::ZeroRate);
            }
            base = match checked_lcm(base, u64::from(r)) {
                Some(b) if b <= MAX_BASE_HZ => b,
                _ => {
                    return Err(TimeError::BaseTooHigh {
                        rates: rate_list(rates.iter().copied()),
                        base: rates
                            .iter()
                            .try_fold(0u64, |b, &r| checked_lcm(b, u64::from(r))),
                    });
                }
            };
        }
        if base == 0 {
            return Err(TimeError::NoRates);
        }
        Ok(Self { base_hz: base })
    }

    /// Ticks between two releases of a block running at `rate_hz`.
    pub fn period_ticks(&self, rate_hz: u32) -> Tick {
        self.base_hz / u64::from(rate_hz)
    }

    /// Seconds at a tick (derived, exact up to f64 rounding of one division).
    pub fn seconds(&self, tick: Tick) -> f64 {
        tick as f64 / self.base_hz as f64
    }

    /// The tick nearest to `seconds` (half a tick rounds up): the one conversion of
    /// seconds to ticks (durations on the command line, deadlines in graph files).
    /// `seconds` must be finite, >= 0 and at most [`MAX_SECONDS`].
    pub fn ticks(&self, seconds: f64) -> Result<Tick, TimeError> {
        if !(seconds.is_finite() && seconds >= 0.0) {
            return Err(TimeError::NotSeconds(seconds));
        }
        if seconds > MAX_SECONDS {
            return Err(TimeError::TooLong(seconds));
        }
        // <= 1e9 s * 1e9 Hz = 1e18 < 2^63: the cast is exact up to f64's own rounding
        Ok((seconds * self.base_hz as f64).round() as Tick)
    }

    /// Ticks of the hyperperiod of the given rates (the pattern of releases repeats after
    /// it). Every period divides the base, so their LCM does too: it never overflows.
    pub fn hyperperiod_ticks(&self, rates: impl IntoIterator<Item = u32>) -> Tick {
        rates
            .into_iter()
            .map(|r| self.period_ticks(r))
            .fold(1, |a, b| checked_lcm(a, b).unwrap_or(self.base_hz))
    }

    /// Nanoseconds at a tick, rounded down (used for MCAP log times).
    pub fn nanos(&self, tick: Tick) -> u64 {
        (u128::from(tick) * 1_000_000_000 / u128::from(self.base_hz)) as u64
    }

    /// Inverse of [`TimeBase::nanos`]: exact because `base_hz` <= [`MAX_BASE_HZ`].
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
    fn zero_rate_and_no_rates_are_rejected() {
        assert_eq!(TimeBase::from_rates([200, 0]), Err(TimeError::ZeroRate));
        assert_eq!(TimeBase::from_rates([]), Err(TimeError::NoRates));
        assert_eq!(TimeBase::new(0), Err(TimeError::ZeroRate));
    }

    #[test]
    fn base_rate_is_checked_not_wrapped() {
        // eight primes near 10^4: their product is ~10^32, which wraps u64 twice over
        let primes = [9973u32, 9967, 9949, 9941, 9931, 9929, 9923, 9907];
        match TimeBase::from_rates(primes) {
            Err(TimeError::BaseTooHigh { rates, base: None }) => {
                assert_eq!(rates, "9907, 9923, 9929, 9931, 9941, 9949, 9967, 9973 Hz")
            }
            other => panic!("{other:?}"),
        }
        // 9.5e11 Hz = 5^11 * (2^10 * 19) fits u64 but not the nanosecond log clock
        let e = TimeBase::from_rates([48_828_125, 19_456]).unwrap_err();
        assert_eq!(
            e,
            TimeError::BaseTooHigh {
                rates: "19456, 48828125 Hz".into(),
                base: Some(950_000_000_000)
            }
        );
        assert!(
            e.to_string()
                .contains("is 950000000000 Hz, above the limit")
        );
        // the largest admissible base is one below 1 GHz: 999999999 = 3^4 * 37 * 333667
        assert_eq!(
            TimeBase::from_rates([81 * 37, 333_667]).unwrap().base_hz,
            MAX_BASE_HZ
        );
        assert!(TimeBase::new(1_000_000_000).is_err());
        assert_eq!(TimeBase::new(MAX_BASE_HZ).unwrap().base_hz, MAX_BASE_HZ);
    }

    #[test]
    fn seconds_to_ticks_rounds_to_the_nearest_tick() {
        let tb = TimeBase { base_hz: 33_000 };
        // 0.1 * 33000 = 3300.0000000000005 in f64: a ceiling would give 3301
        assert_eq!(tb.ticks(0.1).unwrap(), 3300);
        assert_eq!(tb.ticks(600.0).unwrap(), 19_800_000);
        assert_eq!(tb.ticks(0.0).unwrap(), 0);
        // half a tick rounds up, just under half rounds down (exact binary fractions)
        let quarter = TimeBase { base_hz: 4 };
        assert_eq!(quarter.ticks(0.375).unwrap(), 2);
        assert_eq!(quarter.ticks(0.125).unwrap(), 1);
        assert_eq!(quarter.ticks(0.12).unwrap(), 0);
        // every whole tick round-trips through seconds
        for t in (0..200_000u64).step_by(7).chain([tb.ticks(3.6e6).unwrap()]) {
            assert_eq!(tb.ticks(tb.seconds(t)).unwrap(), t);
        }
    }

    #[test]
    fn seconds_to_ticks_refuses_what_has_no_tick() {
        let tb = TimeBase::new(MAX_BASE_HZ).unwrap();
        assert_eq!(tb.ticks(-1.0), Err(TimeError::NotSeconds(-1.0)));
        assert!(matches!(tb.ticks(f64::NAN), Err(TimeError::NotSeconds(_))));
        assert_eq!(
            tb.ticks(f64::INFINITY),
            Err(TimeError::NotSeconds(f64::INFINITY))
        );
        assert_eq!(tb.ticks(1e19), Err(TimeError::TooLong(1e19)));
        assert_eq!(
            tb.ticks(1e19).unwrap_err().to_string(),
            "1e19 s is longer than the longest logical time, 1e9 s (about 31.7 years)"
        );
        // the longest time at the largest base fits with room for any deadline
        let t = tb.ticks(MAX_SECONDS).unwrap();
        assert_eq!(t, 999_999_999_000_000_000);
        assert!(t.checked_add(MAX_BASE_HZ).is_some());
        assert!(tb.nanos(t) <= 1_000_000_000_000_000_000);
    }

    #[test]
    fn nanos_round_trip_is_exact() {
        for base_hz in [6600, 33_000, 999_999_937, MAX_BASE_HZ] {
            let tb = TimeBase::new(base_hz).unwrap();
            let last = tb.ticks(MAX_SECONDS).unwrap();
            for tick in (0..100_000u64).chain([u32::MAX as u64 * 7, last - 1, last]) {
                assert_eq!(tb.tick_from_nanos(tb.nanos(tick)), tick, "{base_hz}");
            }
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
