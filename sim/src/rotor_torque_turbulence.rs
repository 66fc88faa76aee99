//! Rotor-scale inflow turbulence on each rotor's drag torque: the yaw-moment
//! disturbance of a drone hovering in its own recirculating wake.
//!
//! Momentum theory of a rotor in axial flow (Leishman, *Principles of Helicopter
//! Aerodynamics*, 2nd ed., 2006, 2.8, eq. 2.109 ff.) gives the induced power at thrust
//! T and axial inflow V_c as P = T (V_c/2 + √((V_c/2)² + v_h²)), v_h = √(T / 2ρA),
//! so a small axial inflow fluctuation δV_c changes the drag torque Q = P/Ω by
//!
//! ```text
//! δQ / Q = δV_c / (2 v_h)                           (at fixed thrust)
//! Q_i(t) = g_Q,i c_m T_i (1 + n_i(t))               n_i: one process per rotor
//! n_i    = first-order Dryden (MIL-F-8785C, u form) H(s) = σ_q √(2L/πV) / (1 + (L/V) s)
//! ```
//!
//! Each rotor sees its own inflow (the four are independent), so the sum of the four
//! reaction torques of the FRD yaw axis fluctuates by 2 σ_q c_m T̄ (RMS) about its mean,
//! with the corner frequency V/L of the eddies carried past the rotor (L the eddy
//! scale, V the plant's `turbulence_speed`). The thrust counterpart of the same
//! inflow is left out: the body-scale Dryden of [`super::wind`] carries the
//! translational part. σ_q is a calibration (docs/simulator.md, "Weather and
//! realism"): the thesis has no inflow measurement; the profile's value and the
//! inflow fluctuation it implies are written there. Sampled once per plant release and
//! held over its RK4 substeps, like the wind; nothing is drawn when σ_q = 0.

use super::dryden::FirstOrder;

/// The four rotors' relative drag-torque fluctuations n_i of one flight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TorqueTurbulence {
    sigma: f64,
    filters: [FirstOrder; 4],
    started: bool,
    /// n_i of this release (0 before the first).
    pub now: [f64; 4],
}

impl TorqueTurbulence {
    /// σ_q (relative), eddy scale L (m), advection speed V (m/s), release period Δt (s).
    pub fn new(sigma: f64, l: f64, v: f64, dt: f64) -> Self {
        Self {
            sigma,
            filters: [FirstOrder::new(sigma, l, v, dt); 4],
            started: false,
            now: [0.0; 4],
        }
    }

    /// The next release's n_i (the first drawn from the stationary distribution):
    /// four normal draws per release, rotor 0 first.
    pub fn sample(&mut self, rng: &mut impl rand::Rng) -> [f64; 4] {
        if !self.started {
            for f in self.filters.iter_mut() {
                f.start(self.sigma, rng);
            }
            self.started = true;
        } else {
            for f in self.filters.iter_mut() {
                f.step(rng);
            }
        }
        self.now = self.filters.map(|f| f.x);
        self.now
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn each_rotor_has_the_intensity_and_correlation_time_and_they_are_independent() {
        // σ 0.05, L/V = 0.5 s, Δt 5 ms: lag-1 correlation e^{-Δt V/L} = e^{-0.01}
        let mut t = TorqueTurbulence::new(0.05, 0.5, 1.0, 0.005);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let n = 400_000;
        let (mut s, mut c01, mut lag) = ([0.0; 4], 0.0, 0.0);
        let mut prev = t.sample(&mut rng);
        for _ in 0..n {
            let x = t.sample(&mut rng);
            for k in 0..4 {
                s[k] += x[k] * x[k];
            }
            c01 += x[0] * x[1];
            lag += x[2] * prev[2];
            prev = x;
        }
        let var: Vec<f64> = s.iter().map(|v| v / n as f64).collect();
        // 2000 s of a 0.5 s process: about 2 % standard error on σ
        for v in &var {
            assert!((v.sqrt() / 0.05 - 1.0).abs() < 0.06, "{var:?}");
        }
        let rho01 = c01 / n as f64 / var[0];
        assert!(rho01.abs() < 0.06, "{rho01}");
        let rho_lag = lag / n as f64 / var[2];
        assert!((rho_lag - libm::exp(-0.01)).abs() < 0.003, "{rho_lag}");
    }

    #[test]
    fn same_seed_same_bits() {
        let run = |seed| {
            let mut t = TorqueTurbulence::new(0.05, 1.0, 1.0, 0.005);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            (0..100).map(|_| t.sample(&mut rng)).collect::<Vec<_>>()
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }
}
