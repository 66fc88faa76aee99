//! `Pid3d`: the four decoupled controllers C_x, C_y, C_z and C_ψ of Fig. 4.2, the
//! middle level (level 2) of the control thread of Fig. 5.3 (the thesis's `pid3D()`
//! class, 5.4.1). Not a block: the `control_routine` block (level 1) passes it the
//! mixed error vector e^b of (5.3) and the heading error and gets the raw controller
//! outputs back; mapping them to roll, pitch, thrust and yaw rate (signs, hover
//! thrust) is level 1's job, so another control law can replace levels 2-3 without
//! touching level 1 (the thesis's argument for the three levels).
//!
//! Each axis is a [`Pid`] (level 3). The heading loop uses [`Pid::step_angle`], so a
//! heading error crossing ±π does not kick its derivative.
//!
//! Axes of the error vector: those of the heading frame of `control_routine`
//! (x: the body's right, y: up, z: the body's back, all level), i.e. e^b of (5.1).

use crate::pid::{Pid, PidTerms};
use nalgebra::Vector3;

/// Raw outputs of the four controllers (output units of each [`Pid`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pid3dOutput {
    /// (u_x, u_y, u_z) of C_x, C_y, C_z.
    pub u: Vector3<f64>,
    /// u_ψ of C_ψ.
    pub u_psi: f64,
}

/// C_x, C_y, C_z and C_ψ.
#[derive(Clone, Debug, PartialEq)]
pub struct Pid3d {
    pub x: Pid,
    pub y: Pid,
    pub z: Pid,
    pub psi: Pid,
}

impl Pid3d {
    pub fn new(x: Pid, y: Pid, z: Pid, psi: Pid) -> Self {
        Self { x, y, z, psi }
    }

    fn each(&mut self, mut f: impl FnMut(&mut Pid)) {
        f(&mut self.x);
        f(&mut self.y);
        f(&mut self.z);
        f(&mut self.psi);
    }

    /// One step of all four controllers with the error vector `e` (heading frame), the
    /// wrapped heading error `e_psi` (rad) and the sample time `dt` (s).
    pub fn step(&mut self, e: &Vector3<f64>, e_psi: f64, dt: f64) -> Pid3dOutput {
        Pid3dOutput {
            u: Vector3::new(
                self.x.step(e.x, dt),
                self.y.step(e.y, dt),
                self.z.step(e.z, dt),
            ),
            u_psi: self.psi.step_angle(e_psi, dt),
        }
    }

    /// Enables or freezes all four integrals.
    pub fn set_integral_enabled(&mut self, on: bool) {
        self.each(|p| p.set_integral_enabled(on));
    }

    /// Clears all state (integrals, derivative memories).
    pub fn reset(&mut self) {
        self.each(Pid::reset);
    }

    /// Forgets the derivative memories, keeps the integrals (after a measurement gap).
    pub fn reset_derivative(&mut self) {
        self.each(Pid::reset_derivative);
    }

    /// The integrals (I_x, I_y, I_z, I_ψ).
    pub fn integrals(&self) -> [f64; 4] {
        [
            self.x.integral(),
            self.y.integral(),
            self.z.integral(),
            self.psi.integral(),
        ]
    }

    /// The P, I, D terms of the last step of (C_x, C_y, C_z, C_ψ).
    pub fn terms(&self) -> [PidTerms; 4] {
        [
            self.x.terms(),
            self.y.terms(),
            self.z.terms(),
            self.psi.terms(),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pid::PidGains;
    use approx::assert_relative_eq;

    fn make() -> Pid3d {
        let p = |kp, ki, kd| Pid::new(PidGains::new(kp, ki, kd), 0.0, -1.0, 1.0).unwrap();
        Pid3d::new(
            p(0.3, 0.1, 0.0),
            p(0.1, 0.2, 0.0),
            p(0.5, 0.3, 0.0),
            p(1.0, 0.0, 0.5),
        )
    }

    #[test]
    fn axes_are_decoupled() {
        let mut c = make();
        let out = c.step(&Vector3::new(1.0, 0.0, 0.0), 0.0, 0.5);
        assert_relative_eq!(out.u.x, 0.3 + 0.1 * 0.5, epsilon = 1e-15);
        assert_eq!((out.u.y, out.u.z, out.u_psi), (0.0, 0.0, 0.0));
        let mut c = make();
        let out = c.step(&Vector3::new(0.0, -1.0, 2.0), 0.5, 0.5);
        assert_eq!(out.u.x, 0.0);
        assert_relative_eq!(out.u.y, -0.1 - 0.2 * 0.5, epsilon = 1e-15);
        assert_relative_eq!(out.u.z, 1.0, epsilon = 1e-15); // 1.0 + 0.3 saturates at 1
        assert_relative_eq!(out.u_psi, 0.5, epsilon = 1e-15);
        assert_eq!(c.integrals(), [0.0, -0.1, 0.0, 0.0]);
        assert_relative_eq!(c.terms()[2].p, 1.0, epsilon = 1e-15);
    }

    #[test]
    fn enable_and_reset_reach_every_axis() {
        let mut c = make();
        c.set_integral_enabled(false);
        c.step(&Vector3::new(0.5, 0.5, 0.5), 0.5, 0.5);
        assert_eq!(c.integrals(), [0.0; 4]);
        c.set_integral_enabled(true);
        c.step(&Vector3::new(0.5, 0.5, 0.5), 0.5, 0.5);
        assert_relative_eq!(c.integrals()[0], 0.025, epsilon = 1e-15);
        assert_relative_eq!(c.integrals()[1], 0.05, epsilon = 1e-15);
        assert_relative_eq!(c.integrals()[2], 0.075, epsilon = 1e-15);
        c.reset();
        assert_eq!(c.integrals(), [0.0; 4]);
        // the heading derivative memory went too: a new error gives no D kick
        // (without the reset: 0.8 + 0.5 · (0.8 − 0.5)/0.5 = 1.1, saturated at 1)
        let out = c.step(&Vector3::zeros(), 0.8, 0.5);
        assert_relative_eq!(out.u_psi, 0.8, epsilon = 1e-15);
    }
}
