//! Messages of the RC / mixer-link domain (thesis 3.2.4, 3.2.6, 3.4.3): the hybrid
//! mixer's status, the mixer's telemetry to the high-level board and the counters of
//! the link decoders (PPM, SBUS, mixer link). RC channels themselves are
//! [`super::RcChannels`] and raw frames [`super::SerialFrame`] (core.rs).

use super::FlightMode;
use super::Message;

/// State of the hybrid mixer (Fig. 3.3) after one release.
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "MixerStatus")]
pub struct MixerStatus {
    /// The cyber-pilot's contribution is being mixed into the output this release.
    pub auto_active: bool,
    /// No valid cyber-pilot frame for longer than the timeout (3.2.6): pilot passed through.
    pub failsafe: bool,
    /// Buzzer on: failsafe while the pilot asks for autonomous flight (3.2.6).
    pub buzzer: bool,
    /// The pilot's receiver reports failsafe, or its frames are stale.
    pub pilot_failsafe: bool,
    /// Ticks since the last valid cyber-pilot frame (u64::MAX: never received).
    pub auto_age_ticks: u64,
    /// Valid cyber-pilot frames received.
    pub auto_frames: u64,
    /// Valid pilot frames received.
    pub pilot_frames: u64,
    /// Frames rejected (wrong channel count, channel outside the plausible range).
    pub bad_frames: u64,
    /// Number of times the cyber-pilot failsafe was entered.
    pub failsafe_events: u64,
}

/// Telemetry from the mixer to the high-level board (3.4.4: attitude, battery, mode).
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "MixerTelemetry")]
pub struct MixerTelemetry {
    /// Battery voltage, V.
    pub battery_v: f64,
    /// Flight mode decoded from the pilot's switches.
    pub mode: FlightMode,
    /// The mixer is in cyber-pilot failsafe.
    pub mixer_failsafe: bool,
    /// The mixer's buzzer is on.
    pub buzzer: bool,
    /// Attitude reported by the flight controller, rad: roll, pitch, yaw
    /// (Z-Y-X Euler angles of body FRD w.r.t. NED).
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

/// Counters of a link decoder (PPM, SBUS, mixer link). Fields a codec does not have
/// stay zero.
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "LinkStats")]
pub struct LinkStats {
    /// Good frames decoded.
    pub frames: u64,
    /// Frames rejected (all causes).
    pub bad_frames: u64,
    /// Bytes (PPM: intervals) discarded while searching for a frame start.
    pub bytes_skipped: u64,
    /// Times the decoder lost and searched again for synchronisation.
    pub resyncs: u64,
    /// Mixer link: CRC mismatches.
    pub crc_errors: u64,
    /// Mixer link: bad length field; PPM: wrong channel count or odd byte count.
    pub length_errors: u64,
    /// Mixer link: unknown message type or malformed payload.
    pub type_errors: u64,
    /// SBUS: frames with the frame-lost flag (bit 2); mixer link: messages missing
    /// from the per-type sequence numbers.
    pub frame_lost: u64,
    /// SBUS: frames with the failsafe flag (bit 3).
    pub failsafe_frames: u64,
    /// The decoder's output is in signal-loss failsafe (no good frame within its timeout).
    pub signal_lost: bool,
}
