//! `mavlink_autopilot`: an [`AutopilotLink`] (a PX4 or ArduPilot flight controller over
//! MAVLink) as a driver node, the alternative to the mixer.
//!
//! One thread polls the link (every 2 ms at most: our heartbeat, the autopilot's
//! heartbeat and attitude) and, at each turn, takes the `command` published since the
//! last one, if any, and sends it as `SET_ATTITUDE_TARGET` (the yaw set-point advanced
//! by the yaw rate over the time between the two commands' publication ticks). Only
//! fresh commands are sent: a stalled cyber-pilot stops the stream and the autopilot's
//! own failsafe acts. `status` ([`AutopilotStatus`]) is published when it changes, at
//! most once per period: connection, armed, and whether the autopilot follows us (PX4
//! OFFBOARD, ArduCopter GUIDED / GUIDED_NOGPS); the `autopilot_mode` block turns it
//! into the cyber-pilot's flight mode, so that the pilot's mode switch hands control
//! back (bumpless: integrators held, trajectory restarted from the pose).

use super::pose::{ADDRESS, listen, mav_config};
use super::{device_error, probe_error, seconds};
use crate::autopilot::{AutopilotConfig, AutopilotLink, AutopilotStats, follows_offboard};
use crate::mav_link::{MavLink, MavStats};
use dart_framework::block::Counter;
use dart_framework::driver::{
    DeviceError, Driver, DriverContext, DriverIo, DriverOut, Probe, ProbeStatus,
};
use dart_framework::msg::{AttitudeCommand, AutopilotStatus, Health};
use dart_framework::param::ParamError;
use dart_framework::{DriverSpec, In, Out, ParamKind, ParamSpec, Params, RateSpec, Tick};
use mavlink::dialects::common::{MavAutopilot, MavMessage, MavModeFlag};
use std::time::Duration;

/// Longest wait of one poll of the link (bounds the command latency it adds).
pub const POLL: Duration = Duration::from_millis(2);

const COMMAND: In<AttitudeCommand> = In::new(
    0,
    "command",
    "attitude/thrust command, sent as SET_ATTITUDE_TARGET when fresh",
)
.required();
const STATUS: Out<AutopilotStatus> = Out::new(
    0,
    "status",
    "connected, armed, following us (offboard), attitude; on change",
);
const CONNECTION_LOSSES: Counter = Counter::new(
    0,
    "connection_losses",
    "autopilot heartbeat lost for heartbeat_timeout",
);
const BAD_CRC: Counter = Counter::new(1, "bad_crc", "frames whose checksum did not match");
const FRAMING: Counter = Counter::new(
    2,
    "framing_errors",
    "frames cut short, with unsupported flags, or whose payload did not parse",
);
const WITHHELD: Counter = Counter::new(
    3,
    "withheld",
    "commands not sent: no autopilot or attitude yet, non-finite, or tilt above 90 degrees",
);
const CLAMPED: Counter = Counter::new(
    4,
    "thrust_clamped",
    "commands sent with thrust clamped to 0..1",
);
const SEND_FAILURES: Counter = Counter::new(
    5,
    "send_failures",
    "commands or heartbeats that could not be sent",
);
const SEQ_LOST: Counter = Counter::new(
    6,
    "seq_lost",
    "frames missing from the autopilot's sequence numbers",
);
const LINK_LOST: Counter =
    Counter::new(7, "link_lost", "no valid frame at all for silence_timeout");
const HEALTH: Out<Health> = Out::health(
    1,
    &[
        CONNECTION_LOSSES.spec(),
        BAD_CRC.spec(),
        FRAMING.spec(),
        WITHHELD.spec(),
        CLAMPED.spec(),
        SEND_FAILURES.spec(),
        SEQ_LOST.spec(),
        LINK_LOST.spec(),
    ],
);

pub const SPEC: DriverSpec = DriverSpec {
    kind: "mavlink_autopilot",
    doc: "A PX4 or ArduPilot flight controller over MAVLink instead of the mixer: fresh \
          `command`s go out as SET_ATTITUDE_TARGET (yaw set-point integrated from the yaw \
          rate), with our heartbeat at 1 Hz; the autopilot's heartbeat (mode, armed) and \
          attitude come back as `status` (offboard = PX4 OFFBOARD / ArduCopter GUIDED_NOGPS). \
          DART never arms or changes modes: the pilot's mode switch is the override.",
    inputs: &[COMMAND.spec()],
    outputs: &[STATUS.spec(), HEALTH.spec()],
    params: &[
        ADDRESS,
        ParamSpec::new("target_system", ParamKind::Int { min: 0, max: 255 }, "1")
            .default("0")
            .doc("the autopilot's system id (0: the first autopilot heard)"),
        ParamSpec::new("system_id", ParamKind::Int { min: 1, max: 255 }, "1")
            .default("1")
            .doc("our system id (a companion computer uses the vehicle's)"),
        ParamSpec::new("component_id", ParamKind::Int { min: 1, max: 255 }, "1")
            .default("191")
            .doc("our component id (191: MAV_COMP_ID_ONBOARD_COMPUTER)"),
        ParamSpec::new(
            "heartbeat_timeout",
            ParamKind::Float {
                min: 1.0,
                max: 60.0,
            },
            "s",
        )
        .default("3.0")
        .doc("no autopilot heartbeat for this long: not connected"),
        ParamSpec::new(
            "max_yaw_lead",
            ParamKind::Float {
                min: 0.01,
                max: std::f64::consts::PI,
            },
            "rad",
        )
        .default("0.5")
        .doc("largest lead of the yaw set-point over the measured yaw"),
        ParamSpec::new(
            "attitude_rate",
            ParamKind::Float {
                min: 0.0,
                max: 500.0,
            },
            "Hz",
        )
        .default("50.0")
        .doc("ATTITUDE stream rate asked of the autopilot when first heard (0: do not ask)"),
        ParamSpec::new(
            "silence_timeout",
            ParamKind::Float {
                min: 0.01,
                max: 60.0,
            },
            "s",
        )
        .default("1.0")
        .doc("no valid frame for this long is a link loss"),
    ],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 50,
    streams: &[],
    check: |p, _| autopilot_config(p).map(drop),
    open,
    probe,
};

/// The device layer's configuration of a node's parameters (nothing opened).
pub fn autopilot_config(p: &Params) -> Result<AutopilotConfig, ParamError> {
    let mut link = mav_config(p)?;
    link.read_timeout = POLL;
    link.system_id = p.i64("system_id")? as u8;
    link.component_id = p.i64("component_id")? as u8;
    let target = p.i64("target_system")?;
    let rate = p.f64("attitude_rate")?;
    Ok(AutopilotConfig {
        link,
        target_system: (target > 0).then_some(target as u8),
        heartbeat_period: Duration::from_secs(1),
        heartbeat_timeout: seconds(p, "heartbeat_timeout")?,
        max_yaw_lead: p.f64("max_yaw_lead")?,
        attitude_interval: (rate > 0.0).then(|| Duration::from_secs_f64(1.0 / rate)),
    })
}

fn open(p: &Params, _: &DriverContext) -> Result<Box<dyn Driver>, DeviceError> {
    let cfg = autopilot_config(p).map_err(|e| DeviceError::new("mavlink", e.to_string()))?;
    let link = AutopilotLink::open(cfg).map_err(device_error)?;
    Ok(Box::new(AutopilotNode { link }))
}

/// An open autopilot link as a driver node.
pub struct AutopilotNode {
    link: AutopilotLink,
}

impl AutopilotNode {
    pub fn new(link: AutopilotLink) -> Self {
        Self { link }
    }
}

impl Driver for AutopilotNode {
    fn run(mut self: Box<Self>, io: DriverIo) {
        let DriverIo { mut out, mut input } = io;
        let mut last_cmd: Option<Tick> = None;
        let mut published: Option<AutopilotStatus> = None;
        let tick_s = 1.0 / out.base_hz() as f64;
        while out.running() {
            self.link.poll();
            if let Some((cmd, t)) = input.take_now(COMMAND) {
                // the time since the previous command, from publication ticks
                let dt = last_cmd.map_or(0.0, |l| t.saturating_sub(l) as f64 * tick_s);
                last_cmd = Some(t);
                // withheld commands and send failures are counted by the link
                let _ = self.link.send_command(&cmd, dt);
            }
            let st = self.link.status();
            if published != Some(st) && out.window_open(STATUS) && out.publish(STATUS, st).is_some()
            {
                published = Some(st);
            }
            let (m, a) = self.link.stats();
            count(&mut out, &m, &a, &st);
        }
    }
}

fn count(out: &mut DriverOut, m: &MavStats, a: &AutopilotStats, st: &AutopilotStatus) {
    out.count_to(CONNECTION_LOSSES.index(), st.connection_losses);
    out.count_to(BAD_CRC.index(), m.link.bad_crc);
    out.count_to(
        FRAMING.index(),
        m.link.framing_errors + m.truncated + m.bad_flags,
    );
    out.count_to(WITHHELD.index(), a.commands_withheld);
    out.count_to(CLAMPED.index(), a.thrust_clamped);
    out.count_to(
        SEND_FAILURES.index(),
        m.send_failures + a.heartbeat_send_failures,
    );
    out.count_to(SEQ_LOST.index(), m.seq_lost);
    out.count_to(LINK_LOST.index(), m.link.link_lost);
    out.flush_health();
}

/// `dart devices`: open the link and wait for an autopilot's heartbeat.
fn probe(p: &Params, _: &DriverContext, wait: Duration) -> Vec<Probe> {
    let cfg = match autopilot_config(p) {
        Ok(c) => c,
        Err(e) => return vec![Probe::new("mavlink", ProbeStatus::Failed, e.to_string())],
    };
    let address = cfg.link.address.clone();
    let mut link = match MavLink::open(cfg.link) {
        Ok(l) => l,
        Err(e) => return vec![probe_error(&e)],
    };
    let (heard, hb) = listen(&mut link, wait, |m, sys, comp| match m {
        MavMessage::HEARTBEAT(h) if h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID => {
            Some(format!(
                "{:?} {:?}, system {sys}/{comp}, custom mode {:#x}{}, {}",
                h.autopilot,
                h.mavtype,
                h.custom_mode,
                if follows_offboard(h) {
                    " (following offboard)"
                } else {
                    ""
                },
                if h.base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
                {
                    "ARMED"
                } else {
                    "disarmed"
                }
            ))
        }
        _ => None,
    });
    vec![match (hb, heard.is_empty()) {
        (Some(d), _) => Probe::new(address, ProbeStatus::Ok, d),
        (None, true) => Probe::new(
            address,
            ProbeStatus::Silent,
            format!("no MAVLink frame within {:.1} s", wait.as_secs_f64()),
        ),
        (None, false) => Probe::new(
            address,
            ProbeStatus::Wrong,
            format!(
                "MAVLink heard ({}), but no autopilot heartbeat",
                heard.join(", ")
            ),
        ),
    }]
}
