//! What a flight controller reports over MAVLink (`drivers/src/autopilot.rs`, the
//! `mavlink_autopilot` driver): connection, arming, whether it follows the cyber-pilot's
//! commands, and its attitude. The `autopilot_mode` block turns it into the
//! [`super::FlightMode`] of the cyber-pilot (the pilot's mode switch is the override).

use super::Message;

/// The state of a PX4 or ArduPilot flight controller as its `HEARTBEAT` and `ATTITUDE`
/// report it. Angles are Z-Y-X Euler angles of body FRD in the autopilot's NED frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "AutopilotStatus")]
pub struct AutopilotStatus {
    /// A heartbeat arrived within `heartbeat_timeout`.
    pub connected: bool,
    /// Armed (`MAV_MODE_FLAG_SAFETY_ARMED`).
    pub armed: bool,
    /// In the mode that follows our commands (PX4 OFFBOARD, ArduCopter GUIDED(_NOGPS)).
    pub offboard: bool,
    /// `MAV_AUTOPILOT` of the heartbeat (12 PX4, 3 ArduPilot; 0 before the first).
    pub autopilot: u8,
    /// `MAV_TYPE` (2 quadrotor).
    pub vehicle_type: u8,
    pub system_id: u8,
    pub component_id: u8,
    pub base_mode: u8,
    pub custom_mode: u32,
    /// `MAV_STATE` (3 standby, 4 active, 5 critical, 6 emergency).
    pub system_status: u8,
    pub heartbeats: u64,
    /// Heartbeats whose mode or armed state differed from the previous one.
    pub mode_changes: u64,
    /// Times `connected` went from true to false.
    pub connection_losses: u64,
    pub last_heartbeat_ns: u64,
    /// An `ATTITUDE` has been received.
    pub attitude_valid: bool,
    /// The autopilot's attitude, rad (Z-Y-X Euler angles of body FRD in its NED).
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
    pub last_attitude_ns: u64,
}
