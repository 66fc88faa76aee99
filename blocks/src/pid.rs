//! `Pid`: one scalar PID controller, the lowest level (level 3) of the control thread
//! of Fig. 5.3 (the thesis's `pid()` class, 5.4.1). Not a block: [`crate::pid3d::Pid3d`]
//! holds four of them and the `control_routine` block drives those.
//!
//! One step with error e_k (set-point minus measurement) and sample time T:
//!
//! * proportional: P_k = K_p e_k
//! * integral (rectangular rule, only while enabled): I_k = I_{k−1} + K_i e_k T,
//!   so a constant error e held for N enabled steps gives I_N = K_i e N T;
//! * derivative on the error, first-order filtered with time constant τ_d
//!   (D(s) = K_d s / (τ_d s + 1), discretised with the backward difference
//!   s ≈ (1 − z⁻¹)/T):
//!   δ_k = α δ_{k−1} + (1 − α)(e_k − e_{k−1})/T, α = τ_d / (τ_d + T), D_k = K_d δ_k.
//!   On the first step after a reset there is no e_{k−1}: δ = 0 (no derivative kick).
//!   A ramp e = r t therefore gives δ_k = r (1 − α^k): the filter settles at r.
//! * output u_k = clamp(P_k + I_k + D_k, u_min, u_max).
//!
//! Anti-windup by clamping (conditional integration): the integral alone is kept in
//! [u_min, u_max], and an increment K_i e_k T is refused when the output with it
//! would be beyond a limit *and* the increment pushes further beyond that limit. So a
//! saturated controller does not keep charging its integral, and leaves saturation as
//! soon as the error changes sign.
//!
//! Units: the gains carry the units of the loop (e.g. rad/m for a position → angle
//! loop); T and τ_d in s. Non-finite errors or sample times, and finite errors so
//! extreme that a term overflows, leave the state untouched and return the previous
//! output (so the output is always finite and inside the limits).

use dart_framework::msg::frames::wrap_pi;

/// Proportional, integral and derivative gains of one [`Pid`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PidGains {
    /// K_p, output units per error unit.
    pub kp: f64,
    /// K_i, output units per (error unit · s).
    pub ki: f64,
    /// K_d, output units per (error unit / s).
    pub kd: f64,
}

impl PidGains {
    pub const fn new(kp: f64, ki: f64, kd: f64) -> Self {
        Self { kp, ki, kd }
    }
}

/// A configuration problem of a [`Pid`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PidError {
    #[error("gains must be finite")]
    NonFiniteGain,
    #[error("the derivative filter time constant must be finite and >= 0")]
    BadTimeConstant,
    #[error("output limits must be finite with min <= max")]
    BadLimits,
}

/// The P, I and D contributions of the last step (for logs and tests).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PidTerms {
    pub p: f64,
    pub i: f64,
    pub d: f64,
}

/// A scalar PID with filtered derivative, output limits and clamping anti-windup.
#[derive(Clone, Debug, PartialEq)]
pub struct Pid {
    gains: PidGains,
    tau_d: f64,
    out_min: f64,
    out_max: f64,
    integral_enabled: bool,
    /// I_k, in output units.
    integral: f64,
    /// e_{k−1}; `None` right after a reset.
    prev_error: Option<f64>,
    /// δ_k, the filtered error derivative (error units / s).
    d_filt: f64,
    terms: PidTerms,
    output: f64,
}

impl Pid {
    /// A controller with the integral enabled and empty state.
    pub fn new(gains: PidGains, tau_d: f64, out_min: f64, out_max: f64) -> Result<Self, PidError> {
        if !(gains.kp.is_finite() && gains.ki.is_finite() && gains.kd.is_finite()) {
            return Err(PidError::NonFiniteGain);
        }
        if !(tau_d.is_finite() && tau_d >= 0.0) {
            return Err(PidError::BadTimeConstant);
        }
        if !(out_min.is_finite() && out_max.is_finite() && out_min <= out_max) {
            return Err(PidError::BadLimits);
        }
        Ok(Self {
            gains,
            tau_d,
            out_min,
            out_max,
            integral_enabled: true,
            integral: 0.0,
            prev_error: None,
            d_filt: 0.0,
            terms: PidTerms::default(),
            output: 0.0,
        })
    }

    pub fn gains(&self) -> PidGains {
        self.gains
    }

    /// (u_min, u_max).
    pub fn limits(&self) -> (f64, f64) {
        (self.out_min, self.out_max)
    }

    /// Enables or freezes the integral (a frozen integral keeps its value).
    pub fn set_integral_enabled(&mut self, on: bool) {
        self.integral_enabled = on;
    }

    pub fn integral_enabled(&self) -> bool {
        self.integral_enabled
    }

    /// I_k, output units.
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// Clears the integral, the derivative memory and the last output.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.reset_derivative();
        self.terms = PidTerms::default();
        self.output = 0.0;
    }

    /// Forgets e_{k−1} and δ (after a gap in the measurements) but keeps the integral.
    pub fn reset_derivative(&mut self) {
        self.prev_error = None;
        self.d_filt = 0.0;
    }

    /// The terms of the last step.
    pub fn terms(&self) -> PidTerms {
        self.terms
    }

    /// The last output u_k.
    pub fn output(&self) -> f64 {
        self.output
    }

    /// One step with error `error` (set-point − measurement) and sample time `dt` s.
    pub fn step(&mut self, error: f64, dt: f64) -> f64 {
        self.step_impl(error, dt, false)
    }

    /// Like [`Pid::step`] for an angle error already wrapped to (−π, π] (the heading
    /// loop): the difference e_k − e_{k−1} of the derivative is wrapped too, so the
    /// error crossing ±π does not look like a 2π jump.
    pub fn step_angle(&mut self, error: f64, dt: f64) -> f64 {
        self.step_impl(error, dt, true)
    }

    fn step_impl(&mut self, error: f64, dt: f64, angle: bool) -> f64 {
        if !(error.is_finite() && dt.is_finite() && dt > 0.0) {
            return self.output;
        }
        let PidGains { kp, ki, kd } = self.gains;
        let p = kp * error;
        let d_filt = match self.prev_error {
            Some(prev) => {
                let alpha = self.tau_d / (self.tau_d + dt);
                let de = if angle {
                    wrap_pi(error - prev)
                } else {
                    error - prev
                };
                alpha * self.d_filt + (1.0 - alpha) * de / dt
            }
            None => 0.0,
        };
        let d = kd * d_filt;
        let mut integral = self.integral;
        if self.integral_enabled {
            let inc = ki * error * dt;
            let cand = (integral + inc).clamp(self.out_min, self.out_max);
            let u_try = p + cand + d;
            let winds_up =
                (u_try > self.out_max && inc > 0.0) || (u_try < self.out_min && inc < 0.0);
            if !winds_up && cand.is_finite() {
                integral = cand;
            }
        }
        let u = p + integral + d;
        if !(u.is_finite() && d_filt.is_finite()) {
            // overflow of an extreme (finite) error: treat it as garbage, keep the state
            return self.output;
        }
        self.d_filt = d_filt;
        self.prev_error = Some(error);
        self.integral = integral;
        self.terms = PidTerms { p, i: integral, d };
        self.output = u.clamp(self.out_min, self.out_max);
        self.output
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    const T: f64 = 1.0 / 22.0;

    fn pid(kp: f64, ki: f64, kd: f64, tau: f64) -> Pid {
        Pid::new(PidGains::new(kp, ki, kd), tau, -10.0, 10.0).unwrap()
    }

    #[test]
    fn p_only_is_kp_times_error() {
        let mut c = pid(0.3, 0.0, 0.0, 0.0);
        assert_relative_eq!(c.step(0.5, T), 0.15, epsilon = 1e-15);
        assert_relative_eq!(c.step(-2.0, T), -0.6, epsilon = 1e-15);
        // the derivative of a P-only controller is ignored, the integral is zero
        assert_eq!(c.integral(), 0.0);
    }

    #[test]
    fn integral_after_n_steps_is_ki_e_n_t() {
        let (ki, e) = (0.7, 0.25);
        let mut c = pid(0.0, ki, 0.0, 0.0);
        let mut u = 0.0;
        for _ in 0..40 {
            u = c.step(e, T);
        }
        assert_relative_eq!(u, ki * e * 40.0 * T, epsilon = 1e-12);
        assert_relative_eq!(c.integral(), 0.7 * 0.25 * 40.0 / 22.0, epsilon = 1e-12);
        // P + I together: kp e + ki e N T
        let mut c = pid(2.0, ki, 0.0, 0.0);
        for _ in 0..5 {
            u = c.step(e, T);
        }
        assert_relative_eq!(u, 2.0 * 0.25 + 0.7 * 0.25 * 5.0 / 22.0, epsilon = 1e-12);
    }

    #[test]
    fn frozen_integral_keeps_its_value() {
        let mut c = pid(0.0, 1.0, 0.0, 0.0);
        c.step(1.0, 0.5);
        c.set_integral_enabled(false);
        for _ in 0..10 {
            assert_relative_eq!(c.step(1.0, 0.5), 0.5, epsilon = 1e-15);
        }
        c.set_integral_enabled(true);
        assert_relative_eq!(c.step(1.0, 0.5), 1.0, epsilon = 1e-15);
        c.reset();
        assert_eq!(c.integral(), 0.0);
        assert_eq!(c.output(), 0.0);
    }

    #[test]
    fn derivative_of_a_ramp_settles_to_the_slope() {
        let (r, tau, kd) = (0.4, 0.1, 2.0);
        let alpha: f64 = tau / (tau + T);
        let mut c = pid(0.0, 0.0, kd, tau);
        // first step: no previous error, no kick
        assert_eq!(c.step(0.0, T), 0.0);
        for k in 1..=60 {
            let u = c.step(r * T * f64::from(k), T);
            let expect = kd * r * (1.0 - libm::pow(alpha, f64::from(k)));
            assert_relative_eq!(u, expect, epsilon = 1e-12);
        }
        // after 60 steps (2.7 s = 27 τ) the filter has settled at K_d r
        assert_relative_eq!(c.output(), kd * r, epsilon = 1e-9);
        // without the filter the first difference is exact from step 1
        let mut c = pid(0.0, 0.0, kd, 0.0);
        c.step(1.0, T);
        assert_relative_eq!(c.step(1.0 + r * T, T), kd * r, epsilon = 1e-12);
    }

    #[test]
    fn angle_derivative_ignores_the_wrap() {
        use std::f64::consts::PI;
        let mut c = pid(0.0, 0.0, 1.0, 0.0);
        c.step_angle(PI - 0.05, 0.5);
        // the wrapped error goes from π − 0.05 to −π + 0.05: a change of +0.1 rad
        assert_relative_eq!(c.step_angle(-PI + 0.05, 0.5), 0.2, epsilon = 1e-12);
        let mut c = pid(0.0, 0.0, 1.0, 0.0);
        c.step(PI - 0.05, 0.5);
        assert_relative_eq!(c.step(-PI + 0.05, 0.5), -10.0, epsilon = 1e-12);
    }

    #[test]
    fn reset_derivative_avoids_a_kick_after_a_gap() {
        let mut c = pid(0.0, 1.0, 1.0, 0.0);
        c.step(0.0, T);
        c.step(1.0, T);
        let i = c.integral();
        c.reset_derivative();
        c.step(5.0, T); // a jump, but no previous error: D = 0
        assert_eq!(c.terms().d, 0.0);
        assert_relative_eq!(c.integral(), i + 5.0 * T, epsilon = 1e-15);
    }

    #[test]
    fn output_saturates_and_integral_does_not_wind_up() {
        // kp 1, ki 1, limits ±1, T = 0.125 (binary-exact numbers)
        let mut c = Pid::new(PidGains::new(1.0, 1.0, 0.0), 0.0, -1.0, 1.0).unwrap();
        // e = 0.5: u = 0.5 + 0.0625 k until saturation at k = 8 (0.5 + 0.5 = 1.0)
        for k in 1..=8 {
            assert_eq!(c.step(0.5, 0.125), 0.5 + 0.0625 * f64::from(k));
        }
        // the next increment would put u above 1: refused, integral stays at 0.5
        for _ in 0..100 {
            assert_eq!(c.step(0.5, 0.125), 1.0);
        }
        assert_eq!(c.integral(), 0.5);
        // error reverses: leaves saturation at once, u = −0.25 + 0.5 − 0.03125
        assert_eq!(c.step(-0.25, 0.125), 0.21875);
        // (a wound-up integral, 0.5 + 100·0.0625 = 6.75, would have kept u at +1)
        // a large error saturates through P alone; the integral may still unwind
        let mut c = Pid::new(PidGains::new(1.0, 1.0, 0.0), 0.0, -1.0, 1.0).unwrap();
        assert_eq!(c.step(5.0, 0.1), 1.0);
        assert_eq!(c.integral(), 0.0);
    }

    #[test]
    fn integral_is_clamped_to_the_limits() {
        // P pulls the other way, so the output is not saturated, but I alone is capped
        let mut c = Pid::new(PidGains::new(0.0, 10.0, 0.0), 0.0, -0.3, 0.3).unwrap();
        for _ in 0..50 {
            c.step(1.0, 0.1);
        }
        assert_relative_eq!(c.integral(), 0.3, epsilon = 1e-12);
        assert_relative_eq!(c.output(), 0.3, epsilon = 1e-12);
    }

    #[test]
    fn asymmetric_limits() {
        let mut c = Pid::new(PidGains::new(1.0, 0.0, 0.0), 0.0, -0.3, 0.5).unwrap();
        assert_eq!(c.step(1.0, T), 0.5);
        assert_eq!(c.step(-1.0, T), -0.3);
        assert_relative_eq!(c.step(0.2, T), 0.2, epsilon = 1e-15);
    }

    #[test]
    fn garbage_holds_the_last_output() {
        let mut c = pid(1.0, 1.0, 1.0, 0.05);
        let u = c.step(0.3, T);
        let before = c.clone();
        assert_eq!(c.step(f64::NAN, T), u);
        assert_eq!(c.step(0.3, f64::INFINITY), u);
        assert_eq!(c.step(0.3, 0.0), u);
        assert_eq!(c.step(0.3, -T), u);
        assert_eq!(c, before);
    }

    #[test]
    fn overflowing_errors_are_garbage_too() {
        let mut c = pid(1.0, 1.0, 1.0, 0.05);
        let u = c.step(0.3, T);
        assert_eq!(c.step(f64::MAX, T), u); // kp·e fine, (e − 0.3)/T overflows
        assert_eq!(c.step(f64::MAX, T), u);
        assert_eq!(c.step(-f64::MAX, T), u);
        // and the state was kept: the next ordinary step continues from e = 0.3
        let mut d = pid(1.0, 1.0, 1.0, 0.05);
        d.step(0.3, T);
        assert_eq!(c.step(0.2, T), d.step(0.2, T));
    }

    #[test]
    fn bad_configuration_is_rejected() {
        let g = PidGains::new(1.0, 0.0, 0.0);
        assert_eq!(
            Pid::new(PidGains::new(f64::NAN, 0.0, 0.0), 0.0, -1.0, 1.0),
            Err(PidError::NonFiniteGain)
        );
        assert_eq!(Pid::new(g, -0.1, -1.0, 1.0), Err(PidError::BadTimeConstant));
        assert_eq!(Pid::new(g, 0.0, 1.0, -1.0), Err(PidError::BadLimits));
        assert_eq!(Pid::new(g, 0.0, 0.0, f64::NAN), Err(PidError::BadLimits));
        assert!(Pid::new(g, 0.0, 0.0, 0.0).is_ok());
    }
}
