//! Messages of the built-in simulator (crate `dart-sim`, `sim/`): motor commands from the
//! simulated flight controller to the plant, and the plant's ground truth.
//!
//! Frames (see [`super::frames`]): the simulator's world frame IS the fixed frame
//! (origin at the reference marker, x horizontal, y altitude up, z from the marker
//! plane towards the drone); gravity is (0, −9.81, 0) in it. Body is FRD.

use super::Message;
use nalgebra::{UnitQuaternion, Vector3};

/// Normalised motor commands (ESC throttle), 0..1 per rotor.
///
/// Rotor order (PX4 quad-X): 0 front-right (CCW seen from above), 1 rear-left (CCW),
/// 2 front-left (CW), 3 rear-right (CW).
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "MotorCommands")]
pub struct MotorCommands {
    pub throttle: [f64; 4],
}

/// Ground truth of the simulated rigid body at the tick it is published.
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "BodyState")]
pub struct BodyState {
    /// Position of the centre of thrust in the fixed frame, m.
    pub p_fixed: Vector3<f64>,
    /// Velocity in the fixed frame, m/s.
    pub v_fixed: Vector3<f64>,
    /// Attitude: rotates body (FRD) vectors into the fixed frame.
    pub q_fixed_body: UnitQuaternion<f64>,
    /// Angular rate of the body in the body frame, rad/s (what a gyro reads).
    pub w_body: Vector3<f64>,
    /// Specific force in the body frame, m/s² (what an accelerometer reads:
    /// (0, 0, −9.81) hovering level).
    pub f_body: Vector3<f64>,
    /// Rotor speeds, rad/s, in the order of [`MotorCommands`].
    pub rotor_speed: [f64; 4],
    /// The body rests on the ground plane.
    pub on_ground: bool,
}
