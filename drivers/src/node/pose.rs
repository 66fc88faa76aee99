//! `mavlink_pose`: a [`PoseInput`] (MAVLink `ODOMETRY` / `VISION_POSITION_ESTIMATE`
//! from any visual-inertial odometry, the T265's replacement) as a driver node
//! publishing [`Pose`]s in the fixed frame, each stamped with the tick of its arrival,
//! at most one per period of the node (a faster sender's extra poses are replaced by
//! the newest).
//! Tracking loss, origin resets, non-finite values and frames the conversion does not
//! handle are published as an invalid pose (`valid = false`) and counted; a silent link
//! publishes nothing (a stale pose downstream).

use super::{device_error, probe_error, seconds};
use crate::mav_link::{MavConfig, MavLink, MavPoll, MavStats};
use crate::pose_input::{FrameAlignment, PoseConfig, PoseInput, PoseStats};
use dart_framework::block::Counter;
use dart_framework::driver::{
    DeviceError, Driver, DriverContext, DriverIo, DriverOut, Probe, ProbeStatus,
};
use dart_framework::msg::{Health, Pose};
use dart_framework::param::ParamError;
use dart_framework::{DriverSpec, Out, ParamKind, ParamSpec, Params, RateSpec};
use mavlink::Message as _;
use mavlink::dialects::common::MavMessage;
use std::time::{Duration, Instant};

const POSE: Out<Pose> = Out::new(
    0,
    "pose",
    "body pose in the fixed frame; valid = false on tracking loss or an origin reset",
);
const LINK_LOST: Counter = Counter::new(
    0,
    "link_lost",
    "link-lost episodes: no valid frame for silence_timeout (serial: or a hang-up)",
);
const BAD_CRC: Counter = Counter::new(1, "bad_crc", "frames whose checksum did not match");
const FRAMING: Counter = Counter::new(
    2,
    "framing_errors",
    "frames cut short, with unsupported flags, or whose payload did not parse",
);
const SEQ_LOST: Counter = Counter::new(
    3,
    "seq_lost",
    "frames missing from the sender's sequence numbers",
);
const DROPPED: Counter = Counter::new(
    4,
    "dropped",
    "frames dropped as duplicates or out of order (never older than one delivered)",
);
const INVALID: Counter = Counter::new(
    5,
    "invalid",
    "poses published invalid: low quality (tracking lost), non-finite, unsupported frame",
);
const RESETS: Counter = Counter::new(6, "resets", "origin resets (reset_counter changed)");
const CLOCK_JUMPS: Counter = Counter::new(
    7,
    "clock_jumps",
    "sender clock steps (reboot, time base change)",
);
const HEALTH: Out<Health> = Out::health(
    1,
    &[
        LINK_LOST.spec(),
        BAD_CRC.spec(),
        FRAMING.spec(),
        SEQ_LOST.spec(),
        DROPPED.spec(),
        INVALID.spec(),
        RESETS.spec(),
        CLOCK_JUMPS.spec(),
    ],
);

pub const ADDRESS: ParamSpec = ParamSpec::new("address", ParamKind::Str { choices: &[] }, "1").doc(
    "udpin:HOST:PORT (bind, answer the sender), udpout:HOST:PORT (send there), serial:PATH:BAUD",
);

pub const SPEC: DriverSpec = DriverSpec {
    kind: "mavlink_pose",
    doc: "Pose input replacing the T265: MAVLink ODOMETRY (#331) or VISION_POSITION_ESTIMATE \
          (#102) over UDP or a serial port from any VIO, converted from NED/FRD (or ENU/FLU) \
          into the fixed frame (y up, z from the marker) by one tested conversion; tracking \
          loss and origin resets give an invalid pose; bad frames counted.",
    inputs: &[],
    outputs: &[POSE.spec(), HEALTH.spec()],
    params: &[
        ADDRESS,
        ParamSpec::new(
            "origin",
            ParamKind::Vec3 {
                min: -1000.0,
                max: 1000.0,
            },
            "m",
        )
        .default("(0.0, 0.0, 0.0)")
        .doc("the VIO's origin in the fixed frame (started 4 m in front of the marker, 0.1 m high: (0, 0.1, 4))"),
        ParamSpec::new(
            "yaw0",
            ParamKind::Float {
                min: -7.0,
                max: 7.0,
            },
            "rad",
        )
        .default("0.0")
        .doc("heading of the VIO's x axis from the direction towards the marker, clockwise from above"),
        ParamSpec::new("min_quality", ParamKind::Int { min: -1, max: 100 }, "1")
            .default("0")
            .doc("lowest ODOMETRY.quality accepted (-1 failed, 0 unknown, 1..100; ArduPilot's VISO_QUAL_MIN)"),
        ParamSpec::new("reset_hold", ParamKind::Int { min: 1, max: 10_000 }, "1")
            .default("1")
            .doc("poses published invalid from an origin reset on"),
        ParamSpec::new("source_system", ParamKind::Int { min: 0, max: 255 }, "1")
            .default("0")
            .doc("accept poses from this MAVLink system id only (0: any)"),
        ParamSpec::new(
            "silence_timeout",
            ParamKind::Float {
                min: 0.01,
                max: 60.0,
            },
            "s",
        )
        .default("0.5")
        .doc("no valid frame for this long is a link loss"),
    ],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 200,
    streams: &[],
    check: |p, _| pose_config(p).map(drop),
    open,
    probe,
};

/// Checks `udpin:HOST:PORT`, `udpout:HOST:PORT`, `serial:PATH:BAUD` without resolving a
/// host name (that happens when the link opens).
pub fn check_address(s: &str) -> Result<(), ParamError> {
    let bad = |d: &str| Err(ParamError::new("address", format!("`{s}`: {d}")));
    if let Some(hp) = s
        .strip_prefix("udpin:")
        .or_else(|| s.strip_prefix("udpout:"))
    {
        let Some((host, port)) = hp.rsplit_once(':') else {
            return bad("expected HOST:PORT after udpin: / udpout:");
        };
        if host.is_empty() || port.parse::<u16>().is_err() {
            return bad("expected HOST:PORT with a port in 0..=65535");
        }
        return Ok(());
    }
    if s.starts_with("serial:") {
        return crate::mav_link::MavAddress::parse(s)
            .map(drop)
            .map_err(|e| ParamError::new("address", e.kind.to_string()));
    }
    bad("expected udpin:HOST:PORT, udpout:HOST:PORT or serial:PATH:BAUD")
}

/// The link configuration shared by both MAVLink nodes.
pub fn mav_config(p: &Params) -> Result<MavConfig, ParamError> {
    let address = p.string("address")?;
    check_address(&address)?;
    let mut c = MavConfig::new(address);
    if p.text("silence_timeout").is_ok() {
        c.silence_timeout = seconds(p, "silence_timeout")?;
    }
    Ok(c)
}

/// The device layer's configuration of a node's parameters (nothing opened).
pub fn pose_config(p: &Params) -> Result<PoseConfig, ParamError> {
    let link = mav_config(p)?;
    let system = p.i64("source_system")?;
    Ok(PoseConfig {
        link,
        alignment: FrameAlignment {
            origin_fixed: p.vec3("origin")?,
            yaw0: p.f64("yaw0")?,
        },
        min_quality: p.i64("min_quality")? as i8,
        reset_hold_samples: p.i64("reset_hold")? as u32,
        source_system: (system > 0).then_some(system as u8),
    })
}

fn open(p: &Params, _: &DriverContext) -> Result<Box<dyn Driver>, DeviceError> {
    let cfg = pose_config(p).map_err(|e| DeviceError::new("mavlink", e.to_string()))?;
    let input = PoseInput::open(cfg).map_err(device_error)?;
    Ok(Box::new(PoseNode { input }))
}

/// An open pose input as a driver node.
pub struct PoseNode {
    input: PoseInput,
}

impl PoseNode {
    pub fn new(input: PoseInput) -> Self {
        Self { input }
    }
}

impl Driver for PoseNode {
    fn run(mut self: Box<Self>, io: DriverIo) {
        let DriverIo { mut out, .. } = io;
        let mut pending = None;
        while out.running() {
            self.input.poll(|s| pending = Some(s.pose));
            // at most one pose per period of the node: a faster sender's extra poses are
            // replaced by the newest, not queued (before tick 0 they are refused)
            if pending.is_some()
                && out.window_open(POSE)
                && let Some(p) = pending.take()
            {
                out.publish(POSE, p);
            }
            let (m, p) = self.input.stats();
            count(&mut out, &m, &p);
        }
    }
}

fn count(out: &mut DriverOut, m: &MavStats, p: &PoseStats) {
    out.count_to(LINK_LOST.index(), m.link.link_lost);
    out.count_to(BAD_CRC.index(), m.link.bad_crc);
    out.count_to(
        FRAMING.index(),
        m.link.framing_errors + m.truncated + m.bad_flags,
    );
    out.count_to(SEQ_LOST.index(), m.seq_lost);
    out.count_to(DROPPED.index(), m.duplicates + m.out_of_order);
    out.count_to(INVALID.index(), p.poses - p.valid);
    out.count_to(RESETS.index(), p.resets);
    out.count_to(CLOCK_JUMPS.index(), p.clock_jumps);
    out.flush_health();
}

/// Listens on a MAVLink link for `wait`; returns what arrived: (message name, system,
/// component) of every distinct sender, and the first frame for which `wanted` says yes.
pub(crate) fn listen(
    link: &mut MavLink,
    wait: Duration,
    mut wanted: impl FnMut(&MavMessage, u8, u8) -> Option<String>,
) -> (Vec<String>, Option<String>) {
    let t0 = Instant::now();
    let mut heard: Vec<String> = Vec::new();
    let mut found = None;
    while t0.elapsed() < wait && found.is_none() {
        let r = link.poll(|m| {
            let (sys, comp) = (m.header.system_id as u8, m.header.component_id);
            let name = format!("{} from {sys}/{comp}", m.msg.message_name());
            if !heard.contains(&name) && heard.len() < 8 {
                heard.push(name);
            }
            if found.is_none() {
                found = wanted(&m.msg, sys, comp);
            }
        });
        if matches!(r, MavPoll::Down) {
            break;
        }
    }
    (heard, found)
}

/// `dart devices`: bind / open the link and wait for a pose message.
fn probe(p: &Params, _: &DriverContext, wait: Duration) -> Vec<Probe> {
    let cfg = match pose_config(p) {
        Ok(c) => c,
        Err(e) => return vec![Probe::new("mavlink", ProbeStatus::Failed, e.to_string())],
    };
    let address = cfg.link.address.clone();
    let mut link = match MavLink::open(cfg.link) {
        Ok(l) => l,
        Err(e) => return vec![probe_error(&e)],
    };
    let (heard, pose) = listen(&mut link, wait, |m, sys, comp| match m {
        MavMessage::ODOMETRY(o) => Some(format!(
            "ODOMETRY from {sys}/{comp}: frame {:?} / child {:?}, quality {}, position ({:.2}, {:.2}, {:.2})",
            o.frame_id, o.child_frame_id, o.quality, o.x, o.y, o.z
        )),
        MavMessage::VISION_POSITION_ESTIMATE(v) => Some(format!(
            "VISION_POSITION_ESTIMATE from {sys}/{comp}: position ({:.2}, {:.2}, {:.2})",
            v.x, v.y, v.z
        )),
        _ => None,
    });
    vec![match (pose, heard.is_empty()) {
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
                "MAVLink heard ({}), but no ODOMETRY or VISION_POSITION_ESTIMATE",
                heard.join(", ")
            ),
        ),
    }]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_are_checked_without_resolving() {
        assert!(check_address("udpin:0.0.0.0:14550").is_ok());
        assert!(check_address("udpout:vio.local:14580").is_ok());
        assert!(check_address("serial:/dev/ttyTHS1:921600").is_ok());
        for bad in [
            "udpin:14550",
            "udp:1.2.3.4:5",
            "udpout:host:99999",
            "serial:/dev/x",
        ] {
            let e = check_address(bad).unwrap_err();
            assert_eq!(e.param, "address", "{bad}");
        }
    }
}
