//! The discrete gust of MIL-F-8785C §3.7.4 (the "1-cosine" gust; also MIL-HDBK-1797
//! and the Aerospace Blockset's "Discrete Wind Gust Model"):
//!
//! ```text
//! v(x) = 0                               x < 0
//! v(x) = V_m/2 (1 − cos(π x / d_m))      0 ≤ x ≤ d_m
//! v(x) = V_m                             x > d_m
//! ```
//!
//! with x the distance travelled into the gust, d_m the gust length and V_m its
//! amplitude. The standard's gust rises and stays; a gust that passes (as FAR 25.341's
//! 1-cosine gust, U_ds/2 (1 − cos(π s / H)) over 0 ≤ s ≤ 2H) is the rise followed by
//! its mirror image, which is what [`GustTrain`] plays: v(x) = V_m/2 (1 − cos(π x/d_m))
//! for 0 ≤ x ≤ 2 d_m. The frozen field is carried past the drone at speed V, so
//! x = V t.
//!
//! [`GustTrain`] draws the gusts of a flight from the block's generator: start times
//! of a Poisson process of rate `rate` (exponential gaps, counted from the end of the
//! previous gust) and a horizontal direction uniform in [0, 2π) per gust. Nothing is
//! drawn while `rate` is 0.

use nalgebra::Vector3;

/// The standard's gust profile at distance `x` into it (rise only).
pub fn gust_rise(x: f64, d_m: f64, v_m: f64) -> f64 {
    if x <= 0.0 {
        0.0
    } else if x >= d_m {
        v_m
    } else {
        v_m / 2.0 * (1.0 - libm::cos(std::f64::consts::PI * x / d_m))
    }
}

/// A gust that rises over d_m and falls back over the next d_m (0 outside [0, 2 d_m]).
pub fn gust_pass(x: f64, d_m: f64, v_m: f64) -> f64 {
    if x <= 0.0 || x >= 2.0 * d_m {
        0.0
    } else {
        v_m / 2.0 * (1.0 - libm::cos(std::f64::consts::PI * x / d_m))
    }
}

/// Gusts at random times and directions.
#[derive(Clone, Debug, PartialEq)]
pub struct GustTrain {
    /// Amplitude V_m, m/s.
    pub amplitude: f64,
    /// Gust length d_m, m.
    pub length: f64,
    /// Advection speed V, m/s.
    pub speed: f64,
    /// Mean gusts per second.
    pub rate: f64,
    /// Start time (s) and unit direction (fixed frame, horizontal) of the current or
    /// next gust.
    pub next: Option<(f64, Vector3<f64>)>,
    /// Gusts started so far.
    pub count: u64,
}

impl GustTrain {
    pub fn new(amplitude: f64, length: f64, speed: f64, rate: f64) -> Self {
        Self {
            amplitude,
            length,
            speed,
            rate,
            next: None,
            count: 0,
        }
    }

    /// Duration of one gust, s.
    pub fn duration(&self) -> f64 {
        2.0 * self.length / self.speed
    }

    fn draw(&mut self, after: f64, rng: &mut impl rand::Rng) {
        // exponential gap: −ln(1 − U) / rate, U in [0, 1)
        let u: f64 = rng.random();
        let gap = -libm::log1p(-u) / self.rate;
        let psi: f64 = rng.random::<f64>() * std::f64::consts::TAU;
        let d = Vector3::new(libm::sin(psi), 0.0, libm::cos(psi));
        self.next = Some((after + gap, d));
    }

    /// The gust velocity at time `t` (s, non-decreasing between calls), fixed frame.
    pub fn at(&mut self, t: f64, rng: &mut impl rand::Rng) -> Vector3<f64> {
        if self.rate <= 0.0 || self.amplitude == 0.0 {
            return Vector3::zeros();
        }
        if self.next.is_none() {
            self.draw(0.0, rng);
        }
        loop {
            let Some((t0, d)) = self.next else {
                return Vector3::zeros();
            };
            let end = t0 + self.duration();
            if t >= end {
                self.count += 1;
                self.draw(end, rng);
                continue;
            }
            return d * gust_pass((t - t0) * self.speed, self.length, self.amplitude);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_standard_profile() {
        let (d, v) = (10.0, 3.0);
        assert_eq!(gust_rise(-1.0, d, v), 0.0);
        assert!((gust_rise(5.0, d, v) - 1.5).abs() < 1e-15);
        assert!(
            (gust_rise(2.5, d, v) - 1.5 * (1.0 - libm::cos(std::f64::consts::PI / 4.0))).abs()
                < 1e-15
        );
        assert_eq!(gust_rise(20.0, d, v), 3.0);
        // the passing gust peaks at d_m and is back at 0 at 2 d_m, symmetric
        assert!((gust_pass(10.0, d, v) - 3.0).abs() < 1e-15);
        assert!((gust_pass(7.0, d, v) - gust_pass(13.0, d, v)).abs() < 1e-12);
        assert!(gust_pass(20.0, d, v).abs() < 1e-15);
        assert!(gust_pass(19.999, d, v).abs() < 1e-6);
    }

    #[test]
    fn poisson_gusts_at_the_rate() {
        // rate 0.05 /s, 2 s gusts: a gust every 20 + 2 s on average
        let mut g = GustTrain::new(1.0, 1.0, 1.0, 0.05);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let dt = 0.01;
        let n = 2_200_000; // 22 000 s
        let mut peak: f64 = 0.0;
        for k in 0..n {
            let v = g.at(k as f64 * dt, &mut rng);
            assert!(v.y == 0.0);
            peak = peak.max(v.norm());
        }
        let expected = 22_000.0 / 22.0;
        let c = g.count as f64;
        // Poisson count: standard deviation √1000 ≈ 32
        assert!((c - expected).abs() < 4.0 * expected.sqrt(), "{c} gusts");
        assert!((peak - 1.0).abs() < 1e-3, "{peak}");
    }

    #[test]
    fn no_rate_no_draw() {
        let mut g = GustTrain::new(1.0, 1.0, 1.0, 0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let before = rng.clone();
        assert_eq!(g.at(3.0, &mut rng), Vector3::zeros());
        assert_eq!(rng, before);
    }
}
