//! Airframe parameter sets shared by the plant ([`super::quadrotor`]), the simulated
//! flight controller ([`super::flight_controller`]) and the simulated pilot
//! ([`super::pilot`]), so that they agree on the hover throttle and the mixer.
//!
//! * `dart1`: DART-1.0 (thesis 3.2.7-3.2.8): 1.0 kg with battery, 250 mm frame
//!   (motor-to-motor diagonal, arm 0.125 m), 2205-2550 kV motors with 5045 props,
//!   570 g maximum thrust per motor (Fig. 3.9).
//! * `dart2`: DART-1.1/1.2/2.x (thesis 3.3, 3.4): 1.37 kg, 350 mm frame (arm
//!   0.175 m), 2508-1200 kV motors with 7" props, 1182.52 g and 17305 rpm at 100 %
//!   throttle (Fig. 3.10).
//!
//! Not in the thesis, scaled from PX4 SIH (`simulator_sih/sih_params.yaml`: 1 kg,
//! I = diag(0.025, 0.025, 0.03) kg m², arm 0.2 m, linear drag 1.0 N/(m/s), angular
//! damping 0.025 N m/(rad/s)): inertia scaled by m·l² (a point-mass arm model), drag
//! scaled by m and angular damping by the inertia scale, so that the translational
//! and rotational damping time constants stay SIH's (1 s). The moment constant
//! 0.016 m is PX4 x500's (`model.sdf`). Motor time constants (25 ms, 35 ms) are
//! assumptions inside the 12.5-50 ms range of x500/SIH. DART-1.0's loaded rotor speed
//! at full throttle (2500 rad/s, 84 % of the 28416 rpm no-load figure of Fig. 3.9) is
//! an assumption; it only sets the vibration frequency.

use nalgebra::Vector3;

/// Standard gravity, used to turn the manufacturers' grams into newtons.
pub const G0: f64 = 9.80665;
/// Gravity magnitude of the simulated world (fixed frame: (0, −G, 0)).
pub const G: f64 = 9.81;

/// Physical parameters of an X quadrotor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Airframe {
    /// kg
    pub mass: f64,
    /// Centre-to-motor distance, m (half the motor-to-motor diagonal).
    pub arm: f64,
    /// Principal moments of inertia (body x, y, z), kg m².
    pub inertia: Vector3<f64>,
    /// Maximum thrust of one rotor, N.
    pub max_thrust: f64,
    /// Rotor speed at full throttle, rad/s.
    pub max_rotor_speed: f64,
    /// First-order rotor-speed time constant, s.
    pub motor_tau: f64,
    /// Yaw reaction torque per newton of thrust, m.
    pub moment_constant: f64,
    /// Linear translational drag, N/(m/s).
    pub drag: f64,
    /// Angular damping, N m/(rad/s).
    pub angular_damping: f64,
}

const SIH_MASS: f64 = 1.0;
const SIH_ARM: f64 = 0.2;
const SIH_INERTIA: [f64; 3] = [0.025, 0.025, 0.03];
const SIH_DRAG: f64 = 1.0;
const SIH_ANG_DAMPING: f64 = 0.025;

const fn scaled(mass: f64, arm: f64, max_thrust: f64, max_rotor_speed: f64, tau: f64) -> Airframe {
    let s = (mass / SIH_MASS) * (arm / SIH_ARM) * (arm / SIH_ARM);
    Airframe {
        mass,
        arm,
        inertia: Vector3::new(SIH_INERTIA[0] * s, SIH_INERTIA[1] * s, SIH_INERTIA[2] * s),
        max_thrust,
        max_rotor_speed,
        motor_tau: tau,
        moment_constant: 0.016,
        drag: SIH_DRAG * mass / SIH_MASS,
        angular_damping: SIH_ANG_DAMPING * s,
    }
}

/// DART-1.0.
pub const DART1: Airframe = scaled(1.0, 0.125, 0.570 * G0, 2500.0, 0.025);
/// DART-1.1, 1.2, 2.0, 2.1 (17305 rpm = 1812.2 rad/s).
pub const DART2: Airframe = scaled(
    1.37,
    0.175,
    1.18252 * G0,
    17305.0 * std::f64::consts::TAU / 60.0,
    0.035,
);

/// The preset names accepted by the `preset` parameters.
pub const PRESETS: &[&str] = &["dart1", "dart2"];

impl Airframe {
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "dart1" => Some(DART1),
            "dart2" => Some(DART2),
            _ => None,
        }
    }

    /// Throttle (0..1, thrust linear in throttle) that holds the weight.
    pub fn hover_throttle(&self) -> f64 {
        self.mass * G / (4.0 * self.max_thrust)
    }

    /// Thrust coefficient k_f of T = k_f ω², N/(rad/s)².
    pub fn k_f(&self) -> f64 {
        self.max_thrust / (self.max_rotor_speed * self.max_rotor_speed)
    }

    /// Rotor positions in the body frame (FRD), order of `MotorCommands`.
    pub fn rotor_positions(&self) -> [Vector3<f64>; 4] {
        let d = self.arm * std::f64::consts::FRAC_1_SQRT_2;
        [
            Vector3::new(d, d, 0.0),   // 0 front-right
            Vector3::new(-d, -d, 0.0), // 1 rear-left
            Vector3::new(d, -d, 0.0),  // 2 front-left
            Vector3::new(-d, d, 0.0),  // 3 rear-right
        ]
    }
}

/// Spin direction of each rotor: +1 counter-clockwise seen from above, whose
/// reaction torque on the body is about +z_body (nose right); −1 clockwise.
pub const SPIN: [f64; 4] = [1.0, 1.0, -1.0, -1.0];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_match_the_thesis() {
        // 4 x 570 g against 1 kg: thrust/weight 2.28 (3.2.8); 4 x 1182 g against 1.37 kg: 3.45
        let tw1 = 4.0 * DART1.max_thrust / (DART1.mass * G0);
        assert!((tw1 - 2.28).abs() < 1e-9, "{tw1}");
        let tw2 = 4.0 * DART2.max_thrust / (DART2.mass * G0);
        assert!((tw2 - 4.0 * 1.18252 / 1.37).abs() < 1e-9, "{tw2}");
        // SIH scaling: (0.125/0.2)^2 = 0.390625
        assert!((DART1.inertia.x - 0.025 * 0.390625).abs() < 1e-15);
        assert!((DART1.hover_throttle() - 9.81 / (4.0 * 0.570 * G0)).abs() < 1e-15);
        assert!((DART2.max_rotor_speed - 1812.18).abs() < 0.01);
    }

    #[test]
    fn rotor_layout_is_an_x() {
        let r = DART2.rotor_positions();
        let sum: Vector3<f64> = r.iter().sum();
        assert!(sum.norm() < 1e-15);
        for p in r {
            assert!((p.norm() - DART2.arm).abs() < 1e-15);
        }
        // the CCW pair is diagonal (front-right, rear-left)
        assert!((r[0] + r[1]).norm() < 1e-15 && SPIN[0] == SPIN[1]);
        assert_eq!(SPIN.iter().sum::<f64>(), 0.0);
    }
}
