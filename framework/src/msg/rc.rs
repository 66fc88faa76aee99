//! Messages of the RC / mixer-link domain (thesis 3.2.4, 3.2.6, 3.4.3): the hybrid
//! mixer's status, the mixer's telemetry to the high-level board and the counters of
//! the link decoders (PPM, SBUS, mixer link). RC channels themselves are
//! [`super::RcChannels`] and raw frames [`super::SerialFrame`] (core.rs); what each
//! channel means is [`channel`], the one channel map of the project.

use super::FlightMode;
use super::Message;

/// The RC channel map (3.2.4): what each entry of [`RcChannels::us`] means, for every
/// block that writes or reads channel intervals: the pilot's receiver (and the simulated
/// `pilot`), the cyber-pilot's encoder `rc_encoding`, the `hybrid_mixer` (which sums the
/// two, Fig. 3.3) and the angle-mode flight controller (the simulated
/// `flight_controller`). Intervals are in µs, centre 1500 µs, ±500 µs full scale:
///
/// | ch | constant | meaning | interval |
/// |---|---|---|---|
/// | 0 | [`ROLL`](channel::ROLL) | roll φ, + right side down | `1500 + 500 φ / max_angle` |
/// | 1 | [`PITCH`](channel::PITCH) | pitch θ, + nose up | `1500 + 500 θ / max_angle` |
/// | 2 | [`THROTTLE`](channel::THROTTLE) | thrust T in 0..1 | `1000 + 1000 T` |
/// | 3 | [`YAW`](channel::YAW) | yaw rate r, + nose right (about body z, down) | `1500 + 500 r / max_yaw_rate` |
/// | 4 | [`AUTONOMOUS`](channel::AUTONOMOUS) | autonomous-flight switch | 2000 on, 1000 off; on above 1700 |
/// | 5 | [`MISSION`](channel::MISSION) | mission switch | 2000 on, 1000 off; on above 1700 |
/// | 6.. | | unused (aux) | 1500 |
///
/// Pitch grows with *nose up* (the project's convention for the encoder and the
/// simulated flight controller); Betaflight and LibrePilot with default settings pitch
/// nose *down* for a higher channel, so a real flight controller needs that channel
/// reversed in its configuration.
pub mod channel {
    use crate::msg::{FlightMode, RcChannels};

    /// Roll φ (+ right side down).
    pub const ROLL: usize = 0;
    /// Pitch θ (+ nose up).
    pub const PITCH: usize = 1;
    /// Collective thrust, 0..1.
    pub const THROTTLE: usize = 2;
    /// Yaw rate (+ nose right, about body z down).
    pub const YAW: usize = 3;
    /// The pilot's autonomous-flight switch.
    pub const AUTONOMOUS: usize = 4;
    /// The pilot's mission switch.
    pub const MISSION: usize = 5;

    /// Centre (neutral) interval of a stick, µs.
    pub const CENTRE_US: u16 = 1500;
    /// Full-scale deflection either side of the centre, µs.
    pub const HALF_RANGE_US: f64 = 500.0;
    /// Throttle interval of zero thrust, µs (`THROTTLE_ZERO_US + 2 HALF_RANGE_US`: full).
    pub const THROTTLE_ZERO_US: f64 = 1000.0;
    /// A switch channel above this is on, µs.
    pub const SWITCH_ON_US: u16 = 1700;
    /// Interval of a switch that is on, µs.
    pub const SWITCH_HIGH_US: u16 = 2000;
    /// Interval of a switch that is off, µs.
    pub const SWITCH_LOW_US: u16 = 1000;

    /// The interval that encodes a switch position.
    pub const fn switch_us(on: bool) -> u16 {
        if on { SWITCH_HIGH_US } else { SWITCH_LOW_US }
    }

    /// The flight mode the switches of `rc` select (on above [`SWITCH_ON_US`]).
    pub fn flight_mode(rc: &RcChannels) -> FlightMode {
        FlightMode {
            autonomous: rc.us[AUTONOMOUS] > SWITCH_ON_US,
            mission: rc.us[MISSION] > SWITCH_ON_US,
        }
    }

    /// A stick interval as a deflection in −1..=1 (clamped).
    pub fn stick(us: u16) -> f64 {
        ((f64::from(us) - f64::from(CENTRE_US)) / HALF_RANGE_US).clamp(-1.0, 1.0)
    }

    /// The throttle interval as thrust in 0..=1 (clamped).
    pub fn thrust(us: u16) -> f64 {
        ((f64::from(us) - THROTTLE_ZERO_US) / (2.0 * HALF_RANGE_US)).clamp(0.0, 1.0)
    }
}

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

#[cfg(test)]
mod tests {
    use super::channel::*;
    use crate::msg::{FlightMode, RcChannels};

    #[test]
    fn channel_map_round_trips() {
        let mut rc = RcChannels::default();
        assert_eq!(flight_mode(&rc), FlightMode::default());
        rc.us[AUTONOMOUS] = switch_us(true);
        assert_eq!(
            flight_mode(&rc),
            FlightMode {
                autonomous: true,
                mission: false
            }
        );
        // the threshold: on strictly above 1700 µs
        rc.us[MISSION] = SWITCH_ON_US;
        assert!(!flight_mode(&rc).mission);
        rc.us[MISSION] = SWITCH_ON_US + 1;
        assert!(flight_mode(&rc).mission);
        // full scale both ways, centre, clamped beyond
        assert_eq!(stick(2000), 1.0);
        assert_eq!(stick(1000), -1.0);
        assert_eq!(stick(1750), 0.5);
        assert_eq!(stick(CENTRE_US), 0.0);
        assert_eq!(stick(2300), 1.0);
        assert_eq!(thrust(1000), 0.0);
        assert_eq!(thrust(1250), 0.25);
        assert_eq!(thrust(2000), 1.0);
        assert_eq!(thrust(800), 0.0);
    }
}
