//! Fixed-size timing statistics for the real-time threads: no allocation once built.

/// Sub-buckets per power of two (relative resolution 1/16 = 6.25 %).
const SUB: usize = 16;
const SUB_BITS: u32 = 4;
/// Powers of two covered: values up to 2^44 ns (about 4.9 hours).
const EXPS: usize = 45;

/// A log-linear histogram of nanosecond values with exact min, max and mean.
#[derive(Clone)]
pub struct Histogram {
    buckets: Box<[u64; SUB * EXPS]>,
    pub count: u64,
    pub sum: u128,
    pub min: u64,
    pub max: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self {
            buckets: Box::new([0; SUB * EXPS]),
            count: 0,
            sum: 0,
            min: u64::MAX,
            max: 0,
        }
    }
}

fn bucket_of(v: u64) -> usize {
    if v < SUB as u64 {
        return v as usize;
    }
    let e = 63 - v.leading_zeros(); // >= SUB_BITS
    let sub = ((v >> (e - SUB_BITS)) as usize) & (SUB - 1);
    let i = (e - SUB_BITS + 1) as usize * SUB + sub;
    i.min(SUB * EXPS - 1)
}

/// Smallest value of bucket `i` and its width.
fn bucket_range(i: usize) -> (u64, u64) {
    if i < SUB {
        return (i as u64, 1);
    }
    let e = (i / SUB) as u32 - 1 + SUB_BITS;
    let sub = (i % SUB) as u64;
    let width = 1u64 << (e - SUB_BITS);
    ((1u64 << e) + sub * width, width)
}

impl Histogram {
    pub fn record(&mut self, v: u64) {
        self.buckets[bucket_of(v)] += 1;
        self.count += 1;
        self.sum += u128::from(v);
        self.min = self.min.min(v);
        self.max = self.max.max(v);
    }

    pub fn mean(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum as f64 / self.count as f64)
    }

    /// The `q` quantile (0..=1): the upper edge of the bucket holding it, clamped to
    /// [min, max] (so it errs high by at most one bucket, 6.25 %).
    pub fn quantile(&self, q: f64) -> Option<u64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &c) in self.buckets.iter().enumerate() {
            seen += c;
            if seen >= rank {
                let (lo, w) = bucket_range(i);
                return Some((lo + w - 1).clamp(self.min, self.max));
            }
        }
        Some(self.max)
    }

    pub fn merge(&mut self, o: &Histogram) {
        for (a, b) in self.buckets.iter_mut().zip(o.buckets.iter()) {
            *a += b;
        }
        self.count += o.count;
        self.sum += o.sum;
        self.min = self.min.min(o.min);
        self.max = self.max.max(o.max);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_tile_the_line() {
        let mut next = 0u64;
        for i in 0..SUB * EXPS - 1 {
            let (lo, w) = bucket_range(i);
            assert_eq!(lo, next, "bucket {i}");
            assert_eq!(bucket_of(lo), i);
            assert_eq!(bucket_of(lo + w - 1), i);
            next = lo + w;
        }
    }

    #[test]
    fn quantiles_within_one_bucket() {
        let mut h = Histogram::default();
        for v in 1..=10_000u64 {
            h.record(v * 1000); // 1 us .. 10 ms
        }
        assert_eq!(h.count, 10_000);
        assert_eq!(h.min, 1000);
        assert_eq!(h.max, 10_000_000);
        assert_eq!(h.mean(), Some(5_000_500.0));
        for (q, exact) in [(0.5, 5_000_000.0), (0.99, 9_900_000.0), (1.0, 10_000_000.0)] {
            let got = h.quantile(q).unwrap() as f64;
            assert!(got >= exact && got <= exact * 1.0625, "q {q}: {got}");
        }
        assert_eq!(Histogram::default().quantile(0.5), None);
    }

    #[test]
    fn small_values_are_exact() {
        let mut h = Histogram::default();
        for v in [3, 3, 3, 7] {
            h.record(v);
        }
        assert_eq!(h.quantile(0.5), Some(3));
        assert_eq!(h.quantile(1.0), Some(7));
        let mut g = Histogram::default();
        g.record(100);
        g.merge(&h);
        assert_eq!((g.count, g.min, g.max), (5, 3, 100));
    }
}
