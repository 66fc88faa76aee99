//! Wind at the drone, fixed frame (x horizontal, y up, z horizontal): a steady wind,
//! Dryden turbulence ([`super::dryden`]) and discrete 1-cosine gusts
//! ([`super::discrete_gust`]), summed:
//!
//! ```text
//! w(t) = W d + R_wind (u, v, w)_Dryden(t) + Σ gusts(t)
//! d    = (sin ψ_w, 0, cos ψ_w)                      the direction the air moves to
//! R_wind: u along d, v along e_y × d (horizontal, across), w along +y (up)
//! ```
//!
//! ψ_w is drawn once per flight, uniformly in [ψ₀ − spread, ψ₀ + spread], from the
//! plant's generator (the `wind_direction` and `wind_direction_spread` parameters), so
//! that another seed blows from another direction. The turbulence is advected past the
//! drone at V = max(W, `turbulence_speed`) (Taylor's frozen field, [`super::dryden`]).
//!
//! It acts on the airframe through the drag of the air-relative velocity
//! ([`super::quadrotor`]): F_drag = −c_d (v − w), with the airframe's linear drag c_d
//! (the rotor "H-force" plus parasitic drag lumped into one linear term, PX4 SIH's
//! model; RotorPy writes the same rotor drag as −Ω_i K_d v_air per rotor).
//!
//! The wind is sampled once per plant release and held over its RK4 substeps.

use super::discrete_gust::GustTrain;
use super::dryden::{Dryden, LowAltitude};
use nalgebra::Vector3;

/// The wind parameters (all off by default).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct WindParams {
    /// Steady wind speed W, m/s.
    pub speed: f64,
    /// Direction ψ₀ the air moves to, rad about +y_fixed (0: +z_fixed, away from the marker).
    pub direction: f64,
    /// Half-width of the uniform draw of the direction, rad (π: any direction).
    pub direction_spread: f64,
    /// W₂₀ of the Dryden intensities, m/s (0: no turbulence).
    pub turbulence_w20: f64,
    /// Height used for the Dryden scale lengths, m (clamped to [10 ft, 1000 ft]).
    pub turbulence_height: f64,
    /// Lowest advection speed of the frozen field, m/s.
    pub turbulence_speed: f64,
    /// Horizontal-to-vertical intensity ratio σ_u/σ_w = σ_v/σ_w (0: the low-altitude
    /// form's 1/(0.177 + 0.000823 h)^0.4; 1: isotropic, MIL-F-8785C's form above
    /// 2000 ft).
    pub turbulence_horizontal: f64,
    /// Gust amplitude V_m, m/s (0: no gusts).
    pub gust_amplitude: f64,
    /// Gust length d_m, m.
    pub gust_length: f64,
    /// Mean gusts per second.
    pub gust_rate: f64,
}

impl WindParams {
    /// True when some part of the wind is on.
    pub fn any(&self) -> bool {
        self.speed > 0.0
            || self.turbulence_w20 > 0.0
            || (self.gust_amplitude > 0.0 && self.gust_rate > 0.0)
    }
}

/// The wind model of one flight.
#[derive(Clone, Debug, PartialEq)]
pub struct Wind {
    pub params: WindParams,
    /// Direction of this flight (drawn at the first sample).
    pub direction: Option<f64>,
    pub dryden: Option<Dryden>,
    pub gusts: Option<GustTrain>,
    /// The last wind sample, fixed frame, m/s.
    pub now: Vector3<f64>,
}

impl Wind {
    /// The model sampled every `dt` seconds.
    pub fn new(params: WindParams, dt: f64) -> Self {
        let speed = params.speed.max(params.turbulence_speed).max(1e-3);
        Self {
            params,
            direction: None,
            dryden: (params.turbulence_w20 > 0.0).then(|| {
                let mut s = LowAltitude::new(params.turbulence_height, params.turbulence_w20);
                if params.turbulence_horizontal > 0.0 {
                    s.sigma_u = params.turbulence_horizontal * s.sigma_w;
                    s.sigma_v = s.sigma_u;
                }
                Dryden::with_scales(s, speed, dt)
            }),
            gusts: (params.gust_amplitude > 0.0 && params.gust_rate > 0.0).then(|| {
                GustTrain::new(
                    params.gust_amplitude,
                    params.gust_length,
                    speed,
                    params.gust_rate,
                )
            }),
            now: Vector3::zeros(),
        }
    }

    /// The wind at time `t` (s), fixed frame; draws the flight's direction at the
    /// first call.
    pub fn sample(&mut self, t: f64, rng: &mut impl rand::Rng) -> Vector3<f64> {
        let psi = match self.direction {
            Some(p) => p,
            None => {
                let u: f64 = rng.random();
                let p = self.params.direction + self.params.direction_spread * (2.0 * u - 1.0);
                if let Some(d) = self.dryden.as_mut() {
                    d.start(rng);
                }
                self.direction = Some(p);
                p
            }
        };
        let d = Vector3::new(libm::sin(psi), 0.0, libm::cos(psi));
        let across = Vector3::new(d.z, 0.0, -d.x); // e_y × d
        let mut w = d * self.params.speed;
        if let Some(dr) = self.dryden.as_mut() {
            let [u, v, wz] = dr.step(rng);
            w += d * u + across * v + Vector3::new(0.0, wz, 0.0);
        }
        if let Some(g) = self.gusts.as_mut() {
            w += g.at(t, rng);
        }
        self.now = w;
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn steady_wind_blows_to_its_direction() {
        let p = WindParams {
            speed: 2.0,
            direction: std::f64::consts::FRAC_PI_2,
            ..Default::default()
        };
        let mut w = Wind::new(p, 0.001);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let v = w.sample(0.0, &mut rng);
        assert!((v - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-12, "{v}");
    }

    #[test]
    fn the_direction_is_drawn_per_seed() {
        let p = WindParams {
            speed: 1.0,
            direction_spread: std::f64::consts::PI,
            ..Default::default()
        };
        let dir = |seed| {
            let mut w = Wind::new(p, 0.001);
            w.sample(0.0, &mut ChaCha8Rng::seed_from_u64(seed));
            w.direction.unwrap()
        };
        assert_eq!(dir(1), dir(1));
        assert_ne!(dir(1), dir(2));
        assert!(dir(3).abs() <= std::f64::consts::PI);
    }

    #[test]
    fn turbulence_components_have_the_standard_intensities() {
        // 10 ft, W20 = 5 m/s: σ_w = 0.5, σ_u = σ_v = 0.5 / 0.185^0.4
        let p = WindParams {
            turbulence_w20: 5.0,
            turbulence_height: 1.0,
            turbulence_speed: 20.0,
            direction: 0.3,
            ..Default::default()
        };
        let mut w = Wind::new(p, 0.01);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let d = Vector3::new(libm::sin(0.3), 0.0, libm::cos(0.3));
        let n = 400_000;
        let (mut su, mut sw) = (0.0, 0.0);
        for k in 0..n {
            let v = w.sample(k as f64 * 0.01, &mut rng);
            su += v.dot(&d) * v.dot(&d);
            sw += v.y * v.y;
        }
        let s = LowAltitudeRef::at_10ft(5.0);
        let (eu, ew) = ((su / n as f64).sqrt(), (sw / n as f64).sqrt());
        // L_u = 23 m at 20 m/s: 1.2 s correlation, 4000 s: about 2 % standard error
        assert!((eu / s.0 - 1.0).abs() < 0.08, "{eu} vs {}", s.0);
        assert!((ew / s.1 - 1.0).abs() < 0.08, "{ew} vs {}", s.1);
    }

    #[test]
    fn the_horizontal_ratio_sets_sigma_u_and_sigma_v_from_sigma_w() {
        // W20 = 5 m/s at 10 ft: σ_w = 0.5; ratio 1.6: σ_u = σ_v = 0.8, σ_w unchanged
        let p = WindParams {
            turbulence_w20: 5.0,
            turbulence_height: 1.0,
            turbulence_speed: 20.0,
            turbulence_horizontal: 1.6,
            ..Default::default()
        };
        let w = Wind::new(p, 0.01);
        let s = w.dryden.unwrap().scales;
        assert_eq!(
            (s.sigma_u, s.sigma_v, s.sigma_w),
            (1.6 * 0.5, 1.6 * 0.5, 0.5)
        );
        // 0 keeps the low-altitude form
        let std = Wind::new(
            WindParams {
                turbulence_horizontal: 0.0,
                ..p
            },
            0.01,
        );
        let s0 = std.dryden.unwrap().scales;
        assert!((s0.sigma_u - LowAltitudeRef::at_10ft(5.0).0).abs() < 1e-12);
        assert_eq!((s0.l_u, s0.l_w), (s.l_u, s.l_w));
    }

    /// The formulas of the standard at 10 ft, written out independently.
    struct LowAltitudeRef;
    impl LowAltitudeRef {
        fn at_10ft(w20: f64) -> (f64, f64) {
            let sw = 0.1 * w20;
            (sw / libm::pow(0.177 + 0.00823, 0.4), sw)
        }
    }
}
