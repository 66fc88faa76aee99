//! A PX4 or ArduPilot flight controller as the alternative to the mixer: the control
//! routine's [`AttitudeCommand`] (Fig. 4.2: roll, pitch, yaw rate, thrust) goes out as
//! MAVLink `SET_ATTITUDE_TARGET` (#82), our `HEARTBEAT` goes out at 1 Hz, and the
//! autopilot's `HEARTBEAT` (mode, armed) and `ATTITUDE` come back into an
//! [`AutopilotStatus`].
//!
//! **The command** ([`attitude_target`]):
//! * `q` = `[w, x, y, z]` of the Z-Y-X Euler angles (ψ_sp, θ, φ): it rotates body FRD
//!   vectors into the autopilot's local NED frame (MAVLink: "from MAV_FRAME_LOCAL_NED to
//!   MAV_FRAME_BODY_FRD"). Roll positive right side down, pitch positive nose up, as
//!   in `AttitudeCommand`.
//! * the yaw inside `q` is a set-point ψ_sp integrated from the commanded yaw rate,
//!   ψ_sp ← ψ_sp + r·Δt, anchored at the autopilot's measured yaw whenever the
//!   autopilot is not following us (not armed in OFFBOARD / GUIDED_NOGPS) and kept
//!   within `max_yaw_lead` of it ([`YawSetpoint`]). Sending the measured yaw instead
//!   would make the vehicle hold its heading; sending 0 would turn it North.
//! * body rates `(0, 0, r)` are sent too (type_mask 0: nothing ignored): ArduPilot
//!   accepts either all three rates or none and uses them as feed-forward to the
//!   quaternion; PX4 takes the yaw rate as the yaw set-point's feed-forward where its
//!   version supports it (the integrated ψ_sp carries the turn either way).
//! * `thrust` = `AttitudeCommand.thrust`, clamped to 0..1. **ArduPilot** reads it as
//!   a climb rate (0.5 = hold altitude) unless `GUID_OPTIONS` bit 3 (value 8,
//!   "SetAttitudeTarget interprets Thrust As Thrust") is set: set it. PX4 reads it as
//!   normalised collective thrust (hover thrust `MPC_THR_HOVER`).
//!
//! **The pilot's override** is the flight controller's mode switch. The vehicle
//! follows our commands only while armed in PX4 `OFFBOARD` (custom main mode 6) or
//! ArduCopter `GUIDED` (4) / `GUIDED_NOGPS` (20, for flight without GPS, as here);
//! the pilot takes over by flipping the mode switch to a manual mode, and the
//! autopilot's own failsafe (PX4 `COM_OF_LOSS_T` / `COM_OBL_RC_ACT`, ArduPilot
//! `GUID_TIMEOUT`) acts when our commands stop. [`AutopilotStatus::offboard`] reports
//! whether the vehicle is following us. What the block graph must do with the status
//! (a later task wires it):
//! * `offboard == false` is the autonomous switch off (like `FlightMode.autonomous`
//!   from the mixer): hold the position controller's integrators, re-initialise the
//!   trajectory from the current pose when `offboard` turns true (bumpless), pause the
//!   mission supervisor;
//! * keep sending commands all the same: PX4 refuses to enter OFFBOARD unless
//!   set-points already stream (> 2 Hz), ArduPilot ignores them outside GUIDED;
//! * the sink must send only *fresh* commands (published since its last release), so
//!   that a stalled cyber-pilot stops the stream and the autopilot's failsafe acts;
//! * `connected == false` (no heartbeat for `heartbeat_timeout`) and `armed == false`
//!   are logged and shown; DART never arms, disarms or changes modes itself.
//!
//! Commands are withheld (and counted) until the autopilot has been heard and has
//! sent its attitude (the yaw anchor), and when a value is not finite or a tilt
//! exceeds 90°. Setup: enable the `ATTITUDE` stream on the companion link (the driver
//! also asks for it with `MAV_CMD_SET_MESSAGE_INTERVAL`); PX4 `MAV_x_MODE = Onboard`;
//! ArduPilot `SERIALx_PROTOCOL = 2` (MAVLink 2).

use crate::clock::monotonic_ns;
use crate::error::Result;
use crate::mav_link::{MavConfig, MavIn, MavLink, MavPoll, MavStats};
use dart_framework::msg::AttitudeCommand;
pub use dart_framework::msg::AutopilotStatus;
use dart_framework::msg::frames::wrap_pi;
use mavlink::dialects::common::{
    AttitudeTargetTypemask, COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavMessage,
    MavModeFlag, MavState, MavType, SET_ATTITUDE_TARGET_DATA,
};
use nalgebra::UnitQuaternion;
use std::time::Duration;

/// PX4 custom main mode OFFBOARD (`px4_custom_mode.h`).
pub const PX4_MAIN_MODE_OFFBOARD: u8 = 6;
/// ArduCopter flight mode GUIDED.
pub const COPTER_MODE_GUIDED: u32 = 4;
/// ArduCopter flight mode GUIDED_NOGPS.
pub const COPTER_MODE_GUIDED_NOGPS: u32 = 20;
/// MAVLink message id of ATTITUDE.
pub const ATTITUDE_ID: u32 = 30;

/// PX4's main mode: bits 16..24 of `custom_mode` (`union px4_custom_mode`).
pub fn px4_main_mode(custom_mode: u32) -> u8 {
    ((custom_mode >> 16) & 0xFF) as u8
}

fn multirotor(t: MavType) -> bool {
    use MavType::*;
    matches!(
        t,
        MAV_TYPE_QUADROTOR
            | MAV_TYPE_COAXIAL
            | MAV_TYPE_HELICOPTER
            | MAV_TYPE_HEXAROTOR
            | MAV_TYPE_OCTOROTOR
            | MAV_TYPE_TRICOPTER
            | MAV_TYPE_DODECAROTOR
            | MAV_TYPE_DECAROTOR
            | MAV_TYPE_GENERIC_MULTIROTOR
    )
}

/// Whether a heartbeat says the vehicle is in the mode that follows
/// `SET_ATTITUDE_TARGET`: PX4 OFFBOARD; ArduCopter (a multirotor type) GUIDED or
/// GUIDED_NOGPS. Other autopilots: false.
pub fn follows_offboard(hb: &HEARTBEAT_DATA) -> bool {
    let custom = hb
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED);
    match hb.autopilot {
        MavAutopilot::MAV_AUTOPILOT_PX4 => {
            custom && px4_main_mode(hb.custom_mode) == PX4_MAIN_MODE_OFFBOARD
        }
        MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => {
            custom
                && multirotor(hb.mavtype)
                && matches!(
                    hb.custom_mode,
                    COPTER_MODE_GUIDED | COPTER_MODE_GUIDED_NOGPS
                )
        }
        _ => false,
    }
}

/// The yaw set-point integrated from a yaw-rate command (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct YawSetpoint {
    sp: Option<f64>,
    /// Largest |ψ_sp − ψ_measured|, rad (keeps the set-point from winding up when the
    /// vehicle cannot turn as fast as commanded).
    pub max_lead: f64,
}

impl YawSetpoint {
    pub fn new(max_lead: f64) -> Self {
        Self { sp: None, max_lead }
    }

    /// Advances by `yaw_rate · dt` (rad/s, s) and returns ψ_sp in (−π, π]. When not
    /// `engaged` (the vehicle is not following us) the set-point is the measured yaw.
    pub fn update(&mut self, yaw_rate: f64, dt: f64, measured: f64, engaged: bool) -> f64 {
        let sp = match self.sp {
            Some(sp) if engaged => {
                let next = wrap_pi(sp + yaw_rate * dt);
                let lead = wrap_pi(next - measured).clamp(-self.max_lead, self.max_lead);
                wrap_pi(measured + lead)
            }
            _ => wrap_pi(measured),
        };
        self.sp = Some(sp);
        sp
    }
}

/// The `SET_ATTITUDE_TARGET` for a command with yaw set-point `yaw_sp` (see the module
/// doc; `cmd` must be finite).
pub fn attitude_target(
    cmd: &AttitudeCommand,
    yaw_sp: f64,
    target: (u8, u8),
    time_boot_ms: u32,
) -> SET_ATTITUDE_TARGET_DATA {
    let q = UnitQuaternion::from_euler_angles(cmd.roll, cmd.pitch, yaw_sp);
    SET_ATTITUDE_TARGET_DATA {
        time_boot_ms,
        q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        body_roll_rate: 0.0,
        body_pitch_rate: 0.0,
        body_yaw_rate: cmd.yaw_rate as f32,
        thrust: cmd.thrust.clamp(0.0, 1.0) as f32,
        target_system: target.0,
        target_component: target.1,
        type_mask: AttitudeTargetTypemask::empty(),
        thrust_body: [0.0; 3],
    }
}

/// Why a command was not sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Withheld {
    /// No heartbeat from an autopilot yet.
    NoAutopilot,
    /// No `ATTITUDE` yet: the yaw set-point has no anchor.
    NoAttitude,
    /// A value is NaN or infinite, or a tilt exceeds 90°.
    BadCommand,
}

/// The outcome of [`AutopilotLink::send_command`].
#[derive(Clone, Debug, PartialEq)]
pub enum CommandOutcome {
    Sent(SET_ATTITUDE_TARGET_DATA),
    Withheld(Withheld),
}

/// Counters of the autopilot link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(C)]
pub struct AutopilotStats {
    pub commands_sent: u64,
    pub commands_withheld: u64,
    /// Commands whose thrust was outside 0..1 (sent clamped).
    pub thrust_clamped: u64,
    pub heartbeats_sent: u64,
    pub heartbeat_send_failures: u64,
    /// `MAV_CMD_SET_MESSAGE_INTERVAL` requests for ATTITUDE sent.
    pub interval_requests: u64,
}

/// Parameters of the autopilot link.
#[derive(Clone, Debug, PartialEq)]
pub struct AutopilotConfig {
    pub link: MavConfig,
    /// The autopilot's system id (default: the first autopilot heard).
    pub target_system: Option<u8>,
    /// Our heartbeat period (default 1 s).
    pub heartbeat_period: Duration,
    /// No autopilot heartbeat for this long: not connected (default 3 s).
    pub heartbeat_timeout: Duration,
    /// See [`YawSetpoint::max_lead`] (default 0.5 rad).
    pub max_yaw_lead: f64,
    /// Ask the autopilot for ATTITUDE at this interval when it is first heard
    /// (default 20 ms, 50 Hz; `None`: do not ask).
    pub attitude_interval: Option<Duration>,
}

impl AutopilotConfig {
    pub fn new(address: impl Into<String>) -> Self {
        Self {
            link: MavConfig::new(address),
            target_system: None,
            heartbeat_period: Duration::from_secs(1),
            heartbeat_timeout: Duration::from_secs(3),
            max_yaw_lead: 0.5,
            attitude_interval: Some(Duration::from_millis(20)),
        }
    }
}

/// The autopilot state machine, without I/O (testable with hand-made messages).
#[derive(Clone, Debug)]
pub struct AutopilotState {
    target_system: Option<u8>,
    target_component: Option<u8>,
    timeout_ns: u64,
    pub status: AutopilotStatus,
}

impl AutopilotState {
    pub fn new(target_system: Option<u8>, heartbeat_timeout: Duration) -> Self {
        Self {
            target_system,
            target_component: None,
            timeout_ns: heartbeat_timeout.as_nanos() as u64,
            status: AutopilotStatus::default(),
        }
    }

    /// The (system, component) of the autopilot once heard.
    pub fn target(&self) -> Option<(u8, u8)> {
        Some((self.target_system?, self.target_component?))
    }

    /// Takes a received frame into account; true when it was the autopilot's first
    /// heartbeat since connecting (time to ask for the ATTITUDE stream).
    pub fn handle(&mut self, m: &MavIn) -> bool {
        let Ok(system) = u8::try_from(m.header.system_id) else {
            return false;
        };
        let component = m.header.component_id;
        match &m.msg {
            MavMessage::HEARTBEAT(hb) => {
                if hb.autopilot == MavAutopilot::MAV_AUTOPILOT_INVALID
                    || self.target_system.is_some_and(|s| s != system)
                    || self.target_component.is_some_and(|c| c != component)
                {
                    return false;
                }
                self.target_system = Some(system);
                self.target_component = Some(component);
                let s = &mut self.status;
                let armed = hb
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                if s.heartbeats > 0
                    && (s.custom_mode != hb.custom_mode || s.base_mode != hb.base_mode.bits())
                {
                    s.mode_changes += 1;
                }
                let first = !s.connected;
                s.connected = true;
                s.armed = armed;
                s.offboard = follows_offboard(hb);
                s.autopilot = hb.autopilot as u8;
                s.vehicle_type = hb.mavtype as u8;
                s.system_id = system;
                s.component_id = component;
                s.base_mode = hb.base_mode.bits();
                s.custom_mode = hb.custom_mode;
                s.system_status = hb.system_status as u8;
                s.heartbeats += 1;
                s.last_heartbeat_ns = m.arrival_ns;
                first
            }
            MavMessage::ATTITUDE(a) => {
                if self.target() != Some((system, component)) {
                    return false;
                }
                if [a.roll, a.pitch, a.yaw].iter().all(|v| v.is_finite()) {
                    let s = &mut self.status;
                    s.attitude_valid = true;
                    s.roll = f64::from(a.roll);
                    s.pitch = f64::from(a.pitch);
                    s.yaw = f64::from(a.yaw);
                    s.last_attitude_ns = m.arrival_ns;
                }
                false
            }
            _ => false,
        }
    }

    /// Re-evaluates `connected` at `now_ns`.
    pub fn tick(&mut self, now_ns: u64) {
        let s = &mut self.status;
        if s.connected && now_ns.saturating_sub(s.last_heartbeat_ns) > self.timeout_ns {
            s.connected = false;
            s.offboard = false;
            s.connection_losses += 1;
        }
    }
}

/// The flight-controller driver: a [`MavLink`] with the state machine, our heartbeat
/// and the command encoder.
pub struct AutopilotLink {
    link: MavLink,
    state: AutopilotState,
    yaw: YawSetpoint,
    heartbeat_period_ns: u64,
    next_heartbeat_ns: u64,
    attitude_interval: Option<Duration>,
    opened_ns: u64,
    stats: AutopilotStats,
}

impl AutopilotLink {
    pub fn open(cfg: AutopilotConfig) -> Result<Self> {
        let bad = |p, d| Err(crate::error::DriverError::invalid(&cfg.link.address, p, d));
        if !(cfg.max_yaw_lead.is_finite() && cfg.max_yaw_lead > 0.0) {
            return bad("max_yaw_lead", "must be a positive angle");
        }
        if cfg.heartbeat_period.is_zero() || cfg.heartbeat_timeout < cfg.heartbeat_period {
            return bad(
                "heartbeat_timeout",
                "must be at least the (positive) heartbeat period",
            );
        }
        Ok(Self {
            state: AutopilotState::new(cfg.target_system, cfg.heartbeat_timeout),
            yaw: YawSetpoint::new(cfg.max_yaw_lead),
            heartbeat_period_ns: cfg.heartbeat_period.as_nanos() as u64,
            next_heartbeat_ns: 0,
            attitude_interval: cfg.attitude_interval,
            opened_ns: monotonic_ns(),
            stats: AutopilotStats::default(),
            link: MavLink::open(cfg.link)?,
        })
    }

    pub fn link(&self) -> &MavLink {
        &self.link
    }

    pub fn status(&self) -> AutopilotStatus {
        self.state.status
    }

    pub fn stats(&self) -> (MavStats, AutopilotStats) {
        (self.link.stats(), self.stats)
    }

    /// Sends our heartbeat if one is due at `now_ns` (period from the configuration);
    /// true when sent. A failure (no peer yet on `udpin`) is counted, not returned.
    pub fn heartbeat_due(&mut self, now_ns: u64) -> bool {
        if now_ns < self.next_heartbeat_ns {
            return false;
        }
        self.next_heartbeat_ns = now_ns.saturating_add(self.heartbeat_period_ns);
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        match self.link.send(&hb) {
            Ok(()) => {
                self.stats.heartbeats_sent += 1;
                true
            }
            Err(_) => {
                self.stats.heartbeat_send_failures += 1;
                false
            }
        }
    }

    /// One wait of the link: reads what arrives into the status, sends our heartbeat
    /// when due, asks for the ATTITUDE stream when the autopilot is first heard.
    pub fn poll(&mut self) -> MavPoll {
        self.heartbeat_due(monotonic_ns());
        let state = &mut self.state;
        let mut first = false;
        let r = self.link.poll(|m| first |= state.handle(m));
        self.state.tick(monotonic_ns());
        if first
            && let (Some(iv), Some((sys, comp))) = (self.attitude_interval, self.state.target())
        {
            let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: ATTITUDE_ID as f32,
                param2: iv.as_micros() as f32,
                command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                target_system: sys,
                target_component: comp,
                ..COMMAND_LONG_DATA::DEFAULT
            });
            if self.link.send(&cmd).is_ok() {
                self.stats.interval_requests += 1;
            }
        }
        r
    }

    /// Sends the command as `SET_ATTITUDE_TARGET`, advancing the yaw set-point by
    /// `cmd.yaw_rate · dt_s` (`dt_s`: the command period, from ticks). Withheld (and
    /// counted) until the autopilot and its attitude are known, or for a bad command.
    pub fn send_command(&mut self, cmd: &AttitudeCommand, dt_s: f64) -> Result<CommandOutcome> {
        let withheld = |s: &mut AutopilotStats, w| {
            s.commands_withheld += 1;
            Ok(CommandOutcome::Withheld(w))
        };
        let vals = [cmd.roll, cmd.pitch, cmd.yaw_rate, cmd.thrust, dt_s];
        if !vals.iter().all(|v| v.is_finite())
            || dt_s < 0.0
            || cmd.roll.abs() > std::f64::consts::FRAC_PI_2
            || cmd.pitch.abs() > std::f64::consts::FRAC_PI_2
        {
            return withheld(&mut self.stats, Withheld::BadCommand);
        }
        let Some(target) = self.state.target() else {
            return withheld(&mut self.stats, Withheld::NoAutopilot);
        };
        let st = self.state.status;
        if !st.attitude_valid {
            return withheld(&mut self.stats, Withheld::NoAttitude);
        }
        let engaged = st.connected && st.armed && st.offboard;
        let yaw_sp = self.yaw.update(cmd.yaw_rate, dt_s, st.yaw, engaged);
        if !(0.0..=1.0).contains(&cmd.thrust) {
            self.stats.thrust_clamped += 1;
        }
        let ms = (monotonic_ns().saturating_sub(self.opened_ns) / 1_000_000) as u32;
        let m = attitude_target(cmd, yaw_sp, target, ms);
        self.link
            .send(&MavMessage::SET_ATTITUDE_TARGET(m.clone()))?;
        self.stats.commands_sent += 1;
        Ok(CommandOutcome::Sent(m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn quaternion_of_a_command_by_hand() {
        let c = |roll, pitch| AttitudeCommand {
            roll,
            pitch,
            yaw_rate: 0.3,
            thrust: 0.55,
        };
        // roll 0.2 alone: q = (cos 0.1, sin 0.1, 0, 0)
        let m = attitude_target(&c(0.2, 0.0), 0.0, (1, 1), 5);
        let want = [libm::cos(0.1f64), libm::sin(0.1f64), 0.0, 0.0];
        for (a, b) in m.q.iter().zip(want) {
            assert!((f64::from(*a) - b).abs() < 1e-7, "{:?}", m.q);
        }
        // yaw 90° then pitch 0.4: q = q_z(π/2) ⊗ q_y(0.4)
        // = (c45 c, −s45 s, c45 s, s45 c) with c = cos 0.2, s = sin 0.2
        let m = attitude_target(&c(0.0, 0.4), FRAC_PI_2, (1, 1), 5);
        let (h, cc, s) = (libm::cos(PI / 4.0), libm::cos(0.2f64), libm::sin(0.2f64));
        let want = [h * cc, -h * s, h * s, h * cc];
        for (a, b) in m.q.iter().zip(want) {
            assert!((f64::from(*a) - b).abs() < 1e-7, "{:?} vs {want:?}", m.q);
        }
        // positive roll puts the right side down: body y → (0, cos, sin) in NED
        let q = UnitQuaternion::from_euler_angles(0.2, 0.0, 0.0);
        let y = q * nalgebra::Vector3::y();
        assert!(y.z > 0.0 && (y.y - libm::cos(0.2f64)).abs() < 1e-12);
        assert_eq!(
            m.type_mask,
            AttitudeTargetTypemask::empty(),
            "rates and attitude used"
        );
        assert_eq!(
            (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate),
            (0.0, 0.0, 0.3)
        );
        assert_eq!(m.thrust, 0.55);
        let m = attitude_target(
            &AttitudeCommand {
                thrust: 1.7,
                ..c(0.0, 0.0)
            },
            0.0,
            (1, 1),
            0,
        );
        assert_eq!(m.thrust, 1.0);
    }

    #[test]
    fn modes_that_follow_offboard() {
        let hb = |ap, t, custom, flags: MavModeFlag| HEARTBEAT_DATA {
            custom_mode: custom,
            mavtype: t,
            autopilot: ap,
            base_mode: flags,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        };
        let f = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        let px4 = MavAutopilot::MAV_AUTOPILOT_PX4;
        let ap = MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA;
        let quad = MavType::MAV_TYPE_QUADROTOR;
        // PX4 OFFBOARD: main mode 6 in bits 16..24 = 0x0006_0000
        assert!(follows_offboard(&hb(px4, quad, 6 << 16, f)));
        // PX4 POSCTL (3), and AUTO.LOITER (main 4, sub 3)
        assert!(!follows_offboard(&hb(px4, quad, 3 << 16, f)));
        assert!(!follows_offboard(&hb(px4, quad, (4 << 16) | (3 << 24), f)));
        assert!(follows_offboard(&hb(ap, quad, 20, f)), "GUIDED_NOGPS");
        assert!(follows_offboard(&hb(ap, quad, 4, f)), "GUIDED");
        assert!(!follows_offboard(&hb(ap, quad, 0, f)), "STABILIZE");
        assert!(
            !follows_offboard(&hb(ap, MavType::MAV_TYPE_FIXED_WING, 4, f)),
            "plane mode numbers differ"
        );
        assert!(
            !follows_offboard(&hb(ap, quad, 20, MavModeFlag::empty())),
            "custom mode flag off"
        );
    }

    #[test]
    fn yaw_setpoint_integrates_and_anchors() {
        let mut y = YawSetpoint::new(0.5);
        // not engaged: follows the measured yaw
        assert_eq!(y.update(1.0, 0.1, 0.3, false), 0.3);
        // engaged: 0.3 + 1.0 · 0.1, then + 0.1 again, measured stays 0.3
        assert!((y.update(1.0, 0.1, 0.3, true) - 0.4).abs() < 1e-12);
        assert!((y.update(1.0, 0.1, 0.3, true) - 0.5).abs() < 1e-12);
        // the lead is bounded: 0.3 + 0.5
        for _ in 0..20 {
            y.update(1.0, 0.1, 0.3, true);
        }
        assert!((y.update(1.0, 0.1, 0.3, true) - 0.8).abs() < 1e-12);
        // across ±π: measured 3.1, rate +1 for 0.1 s → 3.2 wrapped to 3.2 − 2π
        let mut y = YawSetpoint::new(0.5);
        y.update(0.0, 0.0, 3.1, false);
        let sp = y.update(1.0, 0.1, 3.1, true);
        assert!((sp - (3.2 - 2.0 * PI)).abs() < 1e-12, "{sp}");
    }

    fn hb(autopilot: MavAutopilot, custom: u32, arrival_ns: u64, system: u32) -> MavIn {
        MavIn {
            header: mavlink::MavHeader {
                system_id: system,
                component_id: 1,
                sequence: 0,
            },
            version: mavlink::MavlinkVersion::V2,
            msg: MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: custom,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot,
                base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                system_status: MavState::MAV_STATE_STANDBY,
                mavlink_version: 3,
            }),
            arrival_ns,
        }
    }

    #[test]
    fn heartbeat_timeout_and_target_lock() {
        let s = 1_000_000_000u64;
        let mut st = AutopilotState::new(None, Duration::from_secs(3));
        assert!(
            st.handle(&hb(MavAutopilot::MAV_AUTOPILOT_PX4, 6 << 16, s, 7)),
            "first heartbeat"
        );
        assert!(!st.handle(&hb(MavAutopilot::MAV_AUTOPILOT_PX4, 6 << 16, 2 * s, 7)));
        // another system's autopilot is ignored once locked on system 7
        assert!(!st.handle(&hb(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 4, 2 * s, 8)));
        assert_eq!(st.status.heartbeats, 2);
        assert!(st.status.offboard && !st.status.armed);
        st.tick(5 * s);
        assert!(
            st.status.connected,
            "3 s since the last heartbeat is not more than the timeout"
        );
        st.tick(5 * s + 1);
        assert!(!st.status.connected && !st.status.offboard);
        assert_eq!(st.status.connection_losses, 1);
        // heard again: connected, and the stream is asked for again
        assert!(st.handle(&hb(MavAutopilot::MAV_AUTOPILOT_PX4, 3 << 16, 6 * s, 7)));
        assert!(st.status.connected && !st.status.offboard);
        assert_eq!(st.status.mode_changes, 1);
    }
}
