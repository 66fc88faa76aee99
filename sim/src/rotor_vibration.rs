//! IMU vibration from the four rotors' imbalance (`imu_sensor`'s `vibration_model:
//! "rotors"`). A rotor with mass imbalance m e spinning at Ω pushes the frame with a
//! force m e Ω² rotating at Ω, so each rotor adds a sinusoid at its own speed whose
//! amplitude grows with its speed squared:
//!
//! ```text
//! a_axis(t_k) = Σ_i (A_axis / 2) (Ω_i / Ω_ref)² sin(θ_i,k + δ_axis)
//! θ_i,k+1   = θ_i,k + h Ω_i Δt   (wrapped to [0, 2π)),  θ_i,0 ~ U(0, 2π) per flight
//! ```
//!
//! with h the harmonic (1: once per revolution), δ_axis = 0, 2π/3, 4π/3 and Ω_ref the
//! mean rotor speed of the first sample (hover, so that A is the amplitude at hover:
//! four equal rotors at random phases have the RMS of one sinusoid of amplitude A).
//! Sampled at the IMU's rate, the 150-300 Hz rotor frequencies alias to low
//! frequencies, and the four slightly different rotor speeds beat, as on a real IMU
//! (the rotor-speed-correlated vibration of PX4's IMU notch-filter documentation).
//! The amplitudes are the `gyro_vibration` and `accel_vibration` parameters.

use nalgebra::Vector3;
use std::f64::consts::TAU;

const AXIS_PHASE: [f64; 3] = [0.0, TAU / 3.0, 2.0 * TAU / 3.0];

/// The vibration state of one flight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RotorVibration {
    /// Rotor phases, rad.
    pub phase: [f64; 4],
    /// Ω_ref, rad/s (set at the first sample).
    pub reference: f64,
    pub harmonic: f64,
    pub dt: f64,
}

impl RotorVibration {
    /// Phases drawn from `rng` (four uniform draws); Ω_ref from the first rotor speeds.
    pub fn start(rotor: &[f64; 4], harmonic: f64, dt: f64, rng: &mut impl rand::Rng) -> Self {
        let mut phase = [0.0; 4];
        for p in phase.iter_mut() {
            *p = rng.random::<f64>() * TAU;
        }
        let mean = rotor.iter().sum::<f64>() / 4.0;
        Self {
            phase,
            reference: if mean > 0.0 { mean } else { 1.0 },
            harmonic,
            dt,
        }
    }

    /// The vibration of amplitude `amp` at the current phases.
    pub fn at(&self, rotor: &[f64; 4], amp: &Vector3<f64>) -> Vector3<f64> {
        let mut v = Vector3::zeros();
        for (p, o) in self.phase.iter().zip(rotor) {
            let s = o / self.reference;
            let k = 0.5 * s * s;
            for (axis, d) in AXIS_PHASE.iter().enumerate() {
                v[axis] += amp[axis] * k * libm::sin(p + d);
            }
        }
        v
    }

    /// Advances the phases by one sample.
    pub fn advance(&mut self, rotor: &[f64; 4]) {
        for (p, o) in self.phase.iter_mut().zip(rotor) {
            *p = (*p + o * self.harmonic * self.dt).rem_euclid(TAU);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn amplitude_grows_with_speed_squared_and_aliases() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let hover = [1000.0; 4];
        let mut v = RotorVibration::start(&hover, 1.0, 0.005, &mut rng);
        let amp = Vector3::new(1.0, 1.0, 1.0);
        // one rotor alone: the others at 0 speed contribute nothing
        let one = [1000.0, 0.0, 0.0, 0.0];
        let x = v.at(&one, &amp);
        assert!((x.x - 0.5 * libm::sin(v.phase[0])).abs() < 1e-15);
        // twice the speed: four times the amplitude
        let two = [2000.0, 0.0, 0.0, 0.0];
        assert!((v.at(&two, &amp).x - 4.0 * x.x).abs() < 1e-12);
        // sampled at 200 Hz, a rotor at 1000 rad/s (159.2 Hz) advances 5 rad per
        // sample: the samples are sin(θ0 + 5k), the alias at 200 - 159.2 = 40.8 Hz
        let th0 = v.phase[0];
        for k in 0..50 {
            let want = 0.5 * libm::sin((th0 + 5.0 * k as f64).rem_euclid(TAU));
            assert!((v.at(&one, &amp).x - want).abs() < 1e-9, "{k}");
            v.advance(&one);
        }
        // RMS of four equal rotors at hover over a long run: that of amplitude A (1/√2)
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let mut sum = 0.0;
        let n = 20_000;
        for _ in 0..n {
            let w = RotorVibration::start(&hover, 1.0, 0.005, &mut rng);
            let x = w.at(&hover, &amp).x;
            sum += x * x;
        }
        let rms = (sum / n as f64).sqrt();
        assert!(
            (rms - std::f64::consts::FRAC_1_SQRT_2).abs() < 0.02,
            "{rms}"
        );
    }
}
