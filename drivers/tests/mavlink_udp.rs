//! MAVLink drivers over real UDP loopback sockets (and one pty): a test sender and a
//! fake autopilot built with the `mavlink` crate talk to the drivers. Datagrams are
//! sent before the driver polls (the kernel queues them in order), so the counts do
//! not depend on scheduling.

use dart_drivers::autopilot::{AutopilotConfig, AutopilotLink, CommandOutcome, Withheld};
use dart_drivers::mav_link::{MavPoll, STX_V1, STX_V2};
use dart_drivers::pose_input::{
    FrameAlignment, Invalid, PoseConfig, PoseInput, PoseKind, PoseSample,
};
use dart_framework::msg::AttitudeCommand;
use mavlink::dialects::common::*;
use mavlink::{MavConnection, MavHeader, MavlinkReader, MavlinkVersion};
use nalgebra::{UnitQuaternion, Vector3};
use serialport::{SerialPort, TTYPort};
use std::io::Write;
use std::net::UdpSocket;
use std::time::Duration;

const VIO: MavHeader = MavHeader {
    system_id: 1,
    component_id: 197, // MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY
    sequence: 0,
};

fn odometry(t_us: u64, x: f32, quality: i8, reset: u8) -> MavMessage {
    MavMessage::ODOMETRY(ODOMETRY_DATA {
        time_usec: t_us,
        x,
        y: 0.5,
        z: -1.0,
        q: [1.0, 0.0, 0.0, 0.0],
        frame_id: MavFrame::MAV_FRAME_LOCAL_FRD,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        reset_counter: reset,
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VIO,
        quality,
        ..ODOMETRY_DATA::DEFAULT
    })
}

fn v2(seq: u8, m: &MavMessage) -> Vec<u8> {
    let mut b = Vec::new();
    mavlink::write_v2_msg(
        &mut b,
        MavHeader {
            sequence: seq,
            ..VIO
        },
        m,
    )
    .unwrap();
    b
}

fn no_marker(b: &[u8]) -> bool {
    !b[1..].iter().any(|&x| x == STX_V1 || x == STX_V2)
}

fn alignment() -> FrameAlignment {
    FrameAlignment {
        origin_fixed: Vector3::new(0.0, 0.1, 4.0),
        yaw0: 0.0,
    }
}

/// Polls until `datagrams` datagrams have been read.
fn drain(input: &mut PoseInput, datagrams: u64) -> Vec<PoseSample> {
    let mut got = Vec::new();
    for _ in 0..2000 {
        if input.stats().0.datagrams >= datagrams {
            break;
        }
        input.poll(|s| got.push(s));
    }
    assert_eq!(input.stats().0.datagrams, datagrams, "datagrams read");
    got
}

#[test]
fn pose_stream_with_garbage_corruption_v1_duplicates_and_reordering() {
    let cfg = PoseConfig {
        alignment: alignment(),
        ..PoseConfig::new("udpin:127.0.0.1:0")
    };
    let mut input = PoseInput::open(cfg).unwrap();
    let port = input.link().local_addr().unwrap().port();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let target = format!("127.0.0.1:{port}");
    let mut dgrams: Vec<Vec<u8>> = Vec::new();
    let mut skipped = 0u64;

    // an all-zero ODOMETRY (frame_id 0 = GLOBAL): MAVLink 2 trims it to 36 bytes
    let zero = MavMessage::ODOMETRY(ODOMETRY_DATA {
        time_usec: 5,
        x: 1.0,
        q: [1.0, 0.0, 0.0, 0.0],
        ..ODOMETRY_DATA::DEFAULT
    });
    let f = v2(0, &zero);
    assert_eq!(f.len(), 36, "trailing zeros trimmed");
    dgrams.push(f);
    dgrams.push(v2(1, &odometry(10_000, 1.0, 80, 0)));
    dgrams.push(vec![0x11; 20]); // garbage datagram
    skipped += 20;
    let mut d = vec![0x01, 0x02, 0x03, 0x04, 0x05];
    d.extend(v2(2, &odometry(20_000, 2.0, 80, 0)));
    d.extend([0x33, 0x44, 0x55]);
    skipped += 8;
    dgrams.push(d);
    let mut bad = v2(3, &odometry(30_000, 3.0, 80, 0));
    bad[14] ^= 0x40; // a payload byte: CRC mismatch
    assert!(no_marker(&bad));
    skipped += bad.len() as u64;
    dgrams.push(bad);
    // a MAVLink 1 frame (VISION_POSITION_ESTIMATE, id 102 < 256), seq 4
    let vpe = MavMessage::VISION_POSITION_ESTIMATE(VISION_POSITION_ESTIMATE_DATA {
        usec: 40_000,
        x: 4.0,
        ..VISION_POSITION_ESTIMATE_DATA::DEFAULT
    });
    let mut v1 = Vec::new();
    mavlink::write_v1_msg(&mut v1, MavHeader { sequence: 4, ..VIO }, &vpe).unwrap();
    assert_eq!(v1[0], STX_V1);
    dgrams.push(v1);
    dgrams.push(v2(4, &odometry(41_000, 9.0, 80, 0))); // duplicate number: dropped
    dgrams.push(v2(6, &odometry(60_000, 6.0, 80, 0))); // 5 missing
    dgrams.push(v2(5, &odometry(50_000, 5.0, 80, 0))); // older: dropped
    let mut cut = v2(7, &odometry(70_000, 7.0, 80, 0));
    cut.truncate(cut.len() - 4);
    assert!(no_marker(&cut));
    skipped += cut.len() as u64;
    dgrams.push(cut);
    dgrams.push(v2(8, &odometry(80_000, 8.0, 0, 0))); // quality unknown: accepted
    dgrams.push(v2(9, &odometry(90_000, 9.0, -1, 0))); // odometry failed
    dgrams.push(v2(10, &odometry(100_000, 10.0, 90, 1))); // origin reset
    // an id the common dialect does not know (an ardupilotmega message, say)
    let mut unknown = vec![
        STX_V2, 3, 0, 0, 11, 1, 197, 0x60, 0xEA, 0x00, 7, 8, 9, 0x12, 0x34,
    ];
    assert!(no_marker(&unknown));
    skipped += unknown.len() as u64;
    dgrams.push(std::mem::take(&mut unknown));
    for d in &dgrams {
        tx.send_to(d, &target).unwrap();
    }
    // three more from the crate's own UDP connection (its own sequence numbering),
    // from another component of the same system
    let conn = mavlink::connect::<MavMessage>(&format!("udpout:{target}")).unwrap();
    let other = MavHeader {
        component_id: 198,
        ..VIO
    };
    for k in 0..3u8 {
        conn.send(
            &other,
            &odometry(200_000 + u64::from(k), 20.0 + f32::from(k), 90, 1),
        )
        .unwrap();
    }

    let got = drain(&mut input, dgrams.len() as u64 + 3);
    let (mav, pose) = input.stats();
    // frames with a good CRC: 10 from the script, 3 from the connection
    assert_eq!(mav.link.frames_ok, 13);
    assert_eq!(mav.link.bad_crc, 1);
    assert_eq!(mav.truncated, 1);
    assert_eq!(mav.unknown_messages, 1);
    assert_eq!(mav.v1_frames, 1);
    assert_eq!((mav.duplicates, mav.out_of_order), (1, 1));
    assert_eq!(
        mav.seq_lost, 3,
        "3 (corrupted), 5 (arrived late, dropped) and 7 (cut)"
    );
    assert_eq!(mav.parse_errors, 0);
    assert_eq!(mav.link.framing_errors, 1, "the truncated frame");
    assert_eq!(mav.link.bytes_skipped, skipped);
    assert!(mav.link.link_up);

    // 11 poses in order of arrival, each with its reason when invalid
    let times: Vec<u64> = got.iter().map(|s| s.sender_time_us).collect();
    assert_eq!(
        times,
        [
            5, 10_000, 20_000, 40_000, 60_000, 80_000, 90_000, 100_000, 200_000, 200_001, 200_002
        ]
    );
    assert!(matches!(got[0].invalid, Some(Invalid::UnsupportedFrame(_))));
    assert!(!got[0].pose.valid && got[0].pose.p_fixed == Vector3::zeros());
    // x = 1 m forward of the VIO origin, 0.5 m right, 1 m up
    let p = got[1].pose;
    assert!(p.valid);
    assert!(
        (p.p_fixed - Vector3::new(0.5, 1.1, 3.0)).norm() < 1e-6,
        "{:?}",
        p.p_fixed
    );
    assert_eq!(got[3].kind, PoseKind::VisionPositionEstimate);
    assert!((got[3].pose.p_fixed - Vector3::new(0.0, 0.1, 0.0)).norm() < 1e-6);
    assert!(
        got[5].pose.valid,
        "quality 0 = unknown is accepted by min_quality 0"
    );
    assert_eq!(got[6].invalid, Some(Invalid::LowQuality(-1)));
    assert_eq!(got[7].invalid, Some(Invalid::Reset { samples_ago: 0 }));
    assert!(
        got[8..]
            .iter()
            .all(|s| s.pose.valid && s.reset_counter == 1)
    );
    assert_eq!(
        (pose.poses, pose.valid, pose.resets, pose.low_quality),
        (11, 8, 1, 1)
    );
    assert_eq!(pose.unsupported_frame, 1);
    // arrival stamps rise; the sender's clock is related to ours
    assert!(got.windows(2).all(|w| w[0].arrival_ns <= w[1].arrival_ns));
    assert!(got[1].clock_offset_ns > 0);
    // the driver answers the sender of the last valid frame
    assert!(input.link().peer().is_some());
}

#[test]
fn silence_is_a_link_loss_reported_once() {
    let mut cfg = PoseConfig::new("udpin:127.0.0.1:0");
    cfg.link.read_timeout = Duration::from_millis(5);
    cfg.link.silence_timeout = Duration::from_millis(80);
    let mut input = PoseInput::open(cfg).unwrap();
    let port = input.link().local_addr().unwrap().port();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    tx.send_to(&v2(0, &odometry(1, 1.0, 90, 0)), ("127.0.0.1", port))
        .unwrap();
    let mut n = 0;
    while n == 0 {
        input.poll(|_| n += 1);
    }
    let mut last_idle = 0;
    let mut polls = 0;
    loop {
        match input.poll(|_| {}) {
            MavPoll::Idle { silent_for_ns } => last_idle = silent_for_ns,
            MavPoll::LinkLost(why) => {
                assert!(why.contains("no valid MAVLink frame"), "{why}");
                break;
            }
            other => panic!("{other:?}"),
        }
        polls += 1;
        assert!(polls < 5000);
    }
    assert!(
        last_idle < 80_000_000,
        "reported at the first poll past the timeout"
    );
    assert!(matches!(input.poll(|_| {}), MavPoll::Idle { .. }), "once");
    let st = input.stats().0;
    assert_eq!(st.link.link_lost, 1);
    assert!(!st.link.link_up && st.link.timeouts > 0);
    // a valid frame restores the link
    tx.send_to(&v2(1, &odometry(2, 1.0, 90, 0)), ("127.0.0.1", port))
        .unwrap();
    let mut n = 0;
    while n == 0 {
        input.poll(|_| n += 1);
    }
    assert!(input.stats().0.link.link_up);
    assert!(input.stats().0.link.longest_silence_ns >= 80_000_000);
}

#[test]
fn pose_over_a_serial_port_with_frames_split_across_reads() {
    let (mut master, _slave) = TTYPort::pair().unwrap();
    let path = _slave.name().unwrap();
    let cfg = PoseConfig {
        alignment: alignment(),
        ..PoseConfig::new(format!("serial:{path}:921600"))
    };
    let mut input = PoseInput::open(cfg).unwrap();
    let mut bytes = Vec::new();
    for k in 0..20u8 {
        bytes.extend(v2(
            k,
            &odometry(u64::from(k) * 1000 + 1, f32::from(k), 90, 0),
        ));
        if k == 9 {
            bytes.extend([0x00; 7]);
        }
    }
    // write in odd pieces so frames straddle chunks
    for piece in bytes.chunks(37) {
        master.write_all(piece).unwrap();
    }
    let mut got = Vec::new();
    for _ in 0..2000 {
        if got.len() == 20 {
            break;
        }
        input.poll(|s| got.push(s));
    }
    assert_eq!(got.len(), 20);
    for (k, s) in got.iter().enumerate() {
        assert!(s.pose.valid);
        let want = Vector3::new(0.5, 1.1, 4.0 - k as f64);
        assert!(
            (s.pose.p_fixed - want).norm() < 1e-6,
            "{k}: {:?}",
            s.pose.p_fixed
        );
    }
    let st = input.stats().0;
    assert_eq!(
        (st.link.bytes_skipped, st.seq_lost, st.link.bad_crc),
        (7, 0, 0)
    );
}

/// A fake flight controller: a plain UDP socket speaking MAVLink through the crate.
struct FakeAutopilot {
    sock: UdpSocket,
    peer: Option<std::net::SocketAddr>,
    seq: u8,
    system: u8,
}

impl FakeAutopilot {
    fn new() -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        Self {
            sock,
            peer: None,
            seq: 0,
            system: 7,
        }
    }

    fn port(&self) -> u16 {
        self.sock.local_addr().unwrap().port()
    }

    /// The next message the driver sent.
    fn recv(&mut self) -> (MavHeader, MavMessage) {
        let mut buf = [0u8; 1024];
        let (n, from) = self
            .sock
            .recv_from(&mut buf)
            .expect("a datagram from the driver");
        self.peer = Some(from);
        let mut r = MavlinkReader::new(&buf[..n]);
        r.read_message::<MavMessage>(MavlinkVersion::V2)
            .expect("a valid MAVLink 2 frame")
    }

    /// Receives until a message matching `f`.
    fn recv_until<T>(&mut self, mut f: impl FnMut(&MavMessage) -> Option<T>) -> T {
        for _ in 0..50 {
            let (_, m) = self.recv();
            if let Some(t) = f(&m) {
                return t;
            }
        }
        panic!("message not received");
    }

    fn send(&mut self, m: &MavMessage) {
        let mut b = Vec::new();
        let h = MavHeader {
            system_id: u32::from(self.system),
            component_id: 1,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        mavlink::write_v2_msg(&mut b, h, m).unwrap();
        self.sock
            .send_to(&b, self.peer.expect("driver heard first"))
            .unwrap();
    }

    fn heartbeat(&mut self, autopilot: MavAutopilot, custom_mode: u32, armed: bool) {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot,
            base_mode: base,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }));
    }

    fn attitude(&mut self, yaw: f32) {
        self.send(&MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: 1,
            yaw,
            ..ATTITUDE_DATA::DEFAULT
        }));
    }
}

/// Polls until the driver has read `n` more frames.
fn poll_frames(ap: &mut AutopilotLink, n: u64) {
    let want = ap.stats().0.link.frames_ok + n;
    for _ in 0..2000 {
        if ap.stats().0.link.frames_ok >= want {
            return;
        }
        ap.poll();
    }
    panic!("frames not received");
}

/// Z-Y-X Euler angles → quaternion, written out (independent of nalgebra).
fn q_zyx(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (cr, sr) = (libm::cos(roll / 2.0), libm::sin(roll / 2.0));
    let (cp, sp) = (libm::cos(pitch / 2.0), libm::sin(pitch / 2.0));
    let (cy, sy) = (libm::cos(yaw / 2.0), libm::sin(yaw / 2.0));
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

fn assert_q(got: [f32; 4], want: [f64; 4]) {
    for (a, b) in got.iter().zip(want) {
        assert!((f64::from(*a) - b).abs() < 1e-6, "{got:?} vs {want:?}");
    }
}

#[test]
fn px4_offboard_commands_heartbeats_and_the_pilot_override() {
    let mut fc = FakeAutopilot::new();
    let mut cfg = AutopilotConfig::new(format!("udpout:127.0.0.1:{}", fc.port()));
    cfg.link.read_timeout = Duration::from_millis(5);
    let mut ap = AutopilotLink::open(cfg).unwrap();
    let cmd = AttitudeCommand {
        roll: 0.1,
        pitch: -0.05,
        yaw_rate: 0.2,
        thrust: 0.6,
    };
    assert_eq!(
        ap.send_command(&cmd, 0.02).unwrap(),
        CommandOutcome::Withheld(Withheld::NoAutopilot)
    );

    // our heartbeat goes out on the first poll
    ap.poll();
    let (h, m) = fc.recv();
    let MavMessage::HEARTBEAT(hb) = m else {
        panic!("expected a heartbeat, got {m:?}");
    };
    assert_eq!((h.system_id, h.component_id), (1, 191));
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_INVALID);

    // PX4 in POSCTL (main mode 3), armed
    fc.heartbeat(MavAutopilot::MAV_AUTOPILOT_PX4, 3 << 16, true);
    poll_frames(&mut ap, 1);
    let st = ap.status();
    assert!(st.connected && st.armed && !st.offboard);
    assert_eq!((st.autopilot, st.system_id, st.component_id), (12, 7, 1));
    // it asked for the ATTITUDE stream at 50 Hz
    let (p1, p2) = fc.recv_until(|m| match m {
        MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
            assert_eq!((c.target_system, c.target_component), (7, 1));
            Some((c.param1, c.param2))
        }
        _ => None,
    });
    assert_eq!((p1, p2), (30.0, 20_000.0));
    assert_eq!(
        ap.send_command(&cmd, 0.02).unwrap(),
        CommandOutcome::Withheld(Withheld::NoAttitude)
    );

    fc.attitude(1.0);
    poll_frames(&mut ap, 1);
    // not in OFFBOARD: the yaw set-point is the measured yaw; still sent (PX4 wants
    // set-points streaming before it accepts OFFBOARD)
    let CommandOutcome::Sent(_) = ap.send_command(&cmd, 0.02).unwrap() else {
        panic!("not sent");
    };
    let t = fc.recv_until(|m| match m {
        MavMessage::SET_ATTITUDE_TARGET(t) => Some(t.clone()),
        _ => None,
    });
    assert_eq!((t.target_system, t.target_component), (7, 1));
    assert_eq!(t.type_mask, AttitudeTargetTypemask::empty());
    assert_q(t.q, q_zyx(0.1, -0.05, 1.0));
    assert_eq!(
        (t.body_roll_rate, t.body_pitch_rate, t.body_yaw_rate),
        (0.0, 0.0, 0.2)
    );
    assert!((t.thrust - 0.6).abs() < 1e-7);

    // the pilot switches to OFFBOARD: the yaw set-point advances 0.2 rad/s · 0.02 s
    fc.heartbeat(MavAutopilot::MAV_AUTOPILOT_PX4, 6 << 16, true);
    poll_frames(&mut ap, 1);
    assert!(ap.status().offboard);
    assert_eq!(ap.status().mode_changes, 1);
    for k in 1..=3 {
        ap.send_command(&cmd, 0.02).unwrap();
        let t = fc.recv_until(|m| match m {
            MavMessage::SET_ATTITUDE_TARGET(t) => Some(t.clone()),
            _ => None,
        });
        assert_q(t.q, q_zyx(0.1, -0.05, 1.0 + 0.004 * f64::from(k)));
    }

    // the pilot's override: back to POSCTL, the set-point re-anchors on the measured yaw
    fc.heartbeat(MavAutopilot::MAV_AUTOPILOT_PX4, 3 << 16, true);
    fc.attitude(-0.5);
    poll_frames(&mut ap, 2);
    assert!(!ap.status().offboard);
    ap.send_command(&cmd, 0.02).unwrap();
    let t = fc.recv_until(|m| match m {
        MavMessage::SET_ATTITUDE_TARGET(t) => Some(t.clone()),
        _ => None,
    });
    assert_q(t.q, q_zyx(0.1, -0.05, -0.5));

    let bad = AttitudeCommand {
        thrust: f64::NAN,
        ..cmd
    };
    assert_eq!(
        ap.send_command(&bad, 0.02).unwrap(),
        CommandOutcome::Withheld(Withheld::BadCommand)
    );
    let (mav, s) = ap.stats();
    assert_eq!(s.commands_sent, 5);
    assert_eq!(s.commands_withheld, 3);
    assert_eq!(s.interval_requests, 1);
    assert!(s.heartbeats_sent >= 1);
    assert_eq!(mav.link.bad_crc, 0);
    assert_eq!(
        mav.sent,
        s.commands_sent + s.heartbeats_sent + s.interval_requests
    );
}

#[test]
fn ardupilot_guided_nogps_is_followed() {
    let mut fc = FakeAutopilot::new();
    let mut cfg = AutopilotConfig::new(format!("udpout:127.0.0.1:{}", fc.port()));
    cfg.link.read_timeout = Duration::from_millis(5);
    cfg.attitude_interval = None;
    let mut ap = AutopilotLink::open(cfg).unwrap();
    ap.poll();
    fc.recv(); // our heartbeat
    // a ground station's heartbeat on the same link is not the autopilot
    fc.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..HEARTBEAT_DATA::DEFAULT
    }));
    poll_frames(&mut ap, 1);
    assert_eq!(ap.status().heartbeats, 0);
    fc.heartbeat(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 20, true);
    fc.attitude(0.0);
    poll_frames(&mut ap, 2);
    let st = ap.status();
    assert!(st.offboard && st.armed && st.connected);
    assert_eq!(st.autopilot, 3);
    let cmd = AttitudeCommand {
        roll: 0.0,
        pitch: 0.0,
        yaw_rate: -1.0,
        thrust: 0.5,
    };
    // the first command anchors on the measured yaw, the next advances by (−1 rad/s)(0.1 s)
    let mut yaws = Vec::new();
    for _ in 0..2 {
        ap.send_command(&cmd, 0.1).unwrap();
        let t = fc.recv_until(|m| match m {
            MavMessage::SET_ATTITUDE_TARGET(t) => Some(t.clone()),
            _ => None,
        });
        assert_eq!(t.body_yaw_rate, -1.0);
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            f64::from(t.q[0]),
            f64::from(t.q[1]),
            f64::from(t.q[2]),
            f64::from(t.q[3]),
        ));
        yaws.push(q.euler_angles().2);
    }
    assert!(
        yaws[0].abs() < 1e-6 && (yaws[1] + 0.1).abs() < 1e-6,
        "{yaws:?}"
    );
}
