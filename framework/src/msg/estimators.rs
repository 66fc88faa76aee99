//! Messages of the position estimators and the latency filter (thesis 4.5, 4.7).
//! Frames as in [`super::frames`].

use super::Message;
use nalgebra::Vector3;

/// Diagnostics of the `latency_filter` block (4.23-4.30), published beside its pose.
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "LatencyFilterStatus")]
pub struct LatencyFilterStatus {
    /// True while the gravity auto-calibration runs: the pose output is then the vision
    /// position passed through unfiltered.
    pub calibrating: bool,
    /// Samples averaged so far by the auto-calibration (stops at the configured count).
    pub calib_samples: u32,
    /// The calibrated a_g (4.26): mean specific force at rest in the fixed frame, m/s²
    /// (ideally (0, +9.81, 0): the accelerometer's reaction to gravity points up, +y_fixed).
    pub a_g_fixed: Vector3<f64>,
    /// Gravity-free acceleration a^f − a_g fed to the filter this release, fixed frame, m/s².
    pub a_fixed: Vector3<f64>,
    /// Inputs rejected as non-finite since start.
    pub rejected: u32,
}
