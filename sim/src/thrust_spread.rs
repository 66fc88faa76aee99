//! Rotor-to-rotor spread: nominally identical motors and propellers differ. Each
//! rotor i gets a thrust gain and a yaw-moment gain drawn once per flight from the
//! plant's generator,
//!
//! ```text
//! T_i = g_T,i k_f Ω_i²,      Q_i = g_Q,i c_m T_i,      g = 1 + σ n,  n ~ N(0, 1) clipped to ±3
//! ```
//!
//! so that the allocation the flight controller inverts (identical rotors) is wrong by a
//! few per cent: a constant force and torque imbalance (the FC's integrators hold it)
//! and a leak of every roll and pitch correction into yaw (the moment gains differ
//! from the thrust gains). σ is an assumption: the thesis has no measurement of DART's
//! motors, and the profile's value (docs/simulator.md) is a few per cent, the order of
//! the tolerance of hobby propellers and motors of one batch.

use super::gauss;

/// Per-rotor gains of one flight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spread {
    pub thrust: [f64; 4],
    pub moment: [f64; 4],
}

impl Spread {
    /// Identical rotors.
    pub const NONE: Spread = Spread {
        thrust: [1.0; 4],
        moment: [1.0; 4],
    };

    /// Draws the gains with standard deviations `sigma_t` (thrust) and `sigma_q`
    /// (moment), in this order: four thrust gains, then four moment gains.
    pub fn draw(sigma_t: f64, sigma_q: f64, rng: &mut impl rand::Rng) -> Self {
        let mut s = Self::NONE;
        for g in s.thrust.iter_mut() {
            *g = 1.0 + sigma_t * gauss(rng).clamp(-3.0, 3.0);
        }
        for g in s.moment.iter_mut() {
            *g = 1.0 + sigma_q * gauss(rng).clamp(-3.0, 3.0);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn gains_have_the_spread_and_differ_per_seed() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let n = 20_000;
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let s = Spread::draw(0.03, 0.05, &mut rng);
            for k in 0..4 {
                s1 += (s.thrust[k] - 1.0) * (s.thrust[k] - 1.0);
                s2 += (s.moment[k] - 1.0) * (s.moment[k] - 1.0);
                assert!((s.thrust[k] - 1.0).abs() <= 0.09 + 1e-12);
            }
        }
        let sd1 = (s1 / (4.0 * n as f64)).sqrt();
        let sd2 = (s2 / (4.0 * n as f64)).sqrt();
        // the ±3σ clip removes 0.27 % of the mass: σ within 2 %
        assert!((sd1 / 0.03 - 1.0).abs() < 0.02, "{sd1}");
        assert!((sd2 / 0.05 - 1.0).abs() < 0.02, "{sd2}");
        let a = Spread::draw(0.03, 0.0, &mut ChaCha8Rng::seed_from_u64(1));
        let b = Spread::draw(0.03, 0.0, &mut ChaCha8Rng::seed_from_u64(1));
        let c = Spread::draw(0.03, 0.0, &mut ChaCha8Rng::seed_from_u64(2));
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_eq!(a.moment, [1.0; 4]);
    }
}
