//! Ground effect: the thrust of a rotor near the ground at a fixed power, from
//! Cheeseman & Bennett, "The effect of the ground on a helicopter rotor in forward
//! flight", ARC R&M 3021 (1955), by the method of images:
//!
//! ```text
//! T_IGE / T_OGE = 1 / (1 − (R / 4z)²)
//! ```
//!
//! with R the rotor radius and z the height of the rotor above the ground. The formula
//! diverges at z = R/4 and is not valid that close (it was fitted for z/R ≳ 0.5); the
//! ratio is bounded by evaluating it at z ≥ z_min = R/2, where it is 4/3 (measurements
//! on small quadrotor rotors, e.g. Sanchez-Cuevas et al., "Characterization of the
//! aerodynamic ground effect and its influence in multirotor control", Int. J.
//! Aerospace Eng. 2017, stay below about 1.3 at z/R = 0.5).

/// Lowest height (in rotor radii) at which the formula is evaluated.
pub const Z_MIN_OVER_R: f64 = 0.5;

/// T_IGE / T_OGE for a rotor of radius `r` at height `z` above the ground (m).
pub fn thrust_ratio(r: f64, z: f64) -> f64 {
    if r <= 0.0 {
        return 1.0;
    }
    let z = z.max(Z_MIN_OVER_R * r);
    let q = r / (4.0 * z);
    1.0 / (1.0 - q * q)
}

/// Rotor radius of the presets: DART-1.0 5-inch props, DART-1.1/2.x 7-inch props
/// (thesis 3.2.8, 3.3), m.
pub fn preset_radius(preset: &str) -> f64 {
    match preset {
        "dart1" => 5.0 * 0.0254 / 2.0,
        _ => 7.0 * 0.0254 / 2.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cheeseman_bennett_at_given_heights() {
        let r = 0.0889;
        // z = R: 1 / (1 - 1/16) = 16/15
        assert!((thrust_ratio(r, r) - 16.0 / 15.0).abs() < 1e-12);
        // z = 2R: 1 / (1 - 1/64) = 64/63
        assert!((thrust_ratio(r, 2.0 * r) - 64.0 / 63.0).abs() < 1e-12);
        // 2.5 m up (the gate mission): below 1e-4
        assert!(thrust_ratio(r, 2.5) - 1.0 < 1e-4);
        // bounded near the floor: 4/3 at and below R/2, never infinite
        assert!((thrust_ratio(r, 0.5 * r) - 4.0 / 3.0).abs() < 1e-12);
        assert_eq!(thrust_ratio(r, 0.0), thrust_ratio(r, 0.5 * r));
        assert_eq!(thrust_ratio(r, -1.0), thrust_ratio(r, 0.5 * r));
        // decreasing with height
        let mut last = f64::INFINITY;
        for k in 1..100 {
            let v = thrust_ratio(r, k as f64 * 0.02);
            assert!(v <= last && v >= 1.0);
            last = v;
        }
        assert_eq!(thrust_ratio(0.0, 0.1), 1.0);
    }
}
