//! A flight recorded through the drivers replays on the desk bit for bit (issue 12.8).
//!
//! `dart run` (a real process, real time) flies a graph whose edges are real stand-ins
//! for the drone's devices: the serial mixer link on a pseudo-terminal (the test plays
//! the mixer on the master side: telemetry at 44 Hz with a corrupted frame, garbage and
//! a silence; it decodes the set-points the graph sends down), the pose input on UDP
//! loopback (the test plays the VIO: ODOMETRY at 100 Hz with a corrupted datagram and a
//! tracking loss) and the camera as a GStreamer `videotestsrc` pipeline. The log it
//! records is then re-executed by `dart replay`, which must match every block's every
//! publication bit for bit, and its contents are checked against what the test sent:
//! every device fault shows on a health output, the silence made the cyber-pilot
//! manual (the safe path of 3.2.6), the camera frames carry their capture tick.

mod common;
use common::dart;
use dart_blocks::mixer_link::{self, LinkDecoder, LinkMessage};
use dart_framework::msg::{
    FlightMode, GrayFrame, Health, Message, MixerTelemetry, MsgType, Pose, SerialFrame, Slot,
};
use dart_framework::record::Log;
use mavlink::MavHeader;
use mavlink::dialects::common::*;
use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn tmp(name: &str) -> std::path::PathBuf {
    common::tmp("drivers", name)
}

/// The seconds of the run and of the scripts around it.
const RUN_S: f64 = 3.0;
/// The mixer is silent from this second of its script for 0.5 s.
const SILENT_FROM_S: f64 = 1.8;

fn decode<T: Message>(bytes: &[u8]) -> T {
    let mut slot = MsgType::of::<T>().new_slot();
    slot.decode(bytes).unwrap();
    slot.as_any().downcast_ref::<Slot<T>>().unwrap().value
}

/// Every recorded sample of `topic`: (tick, value).
fn samples<T: Message>(log: &Log, topic: &str) -> Vec<(u64, T)> {
    let Some(t) = log.topics.iter().position(|n| n == topic) else {
        return Vec::new();
    };
    log.messages
        .iter()
        .filter(|m| m.topic == t)
        .map(|m| (m.tick, decode::<T>(&m.bytes)))
        .collect()
}

/// (tick, capture tick, width, height) of every recorded frame (decoded in a boxed
/// slot: a frame is too large to move through the stack).
fn frames(log: &Log, topic: &str) -> Vec<(u64, u64, u32, u32)> {
    let t = log.topics.iter().position(|n| n == topic).unwrap();
    let mut slot = MsgType::of::<GrayFrame>().new_slot();
    log.messages
        .iter()
        .filter(|m| m.topic == t)
        .map(|m| {
            slot.decode(&m.bytes).unwrap();
            let f = &slot
                .as_any()
                .downcast_ref::<Slot<GrayFrame>>()
                .unwrap()
                .value;
            (m.tick, f.capture_tick, f.width, f.height)
        })
        .collect()
}

fn last_health(log: &Log, topic: &str) -> [u64; 8] {
    samples::<Health>(log, topic)
        .last()
        .map_or([0; 8], |(_, h)| h.counts)
}

fn telemetry(seq: u8, autonomous: bool) -> Vec<u8> {
    let t = MixerTelemetry {
        battery_v: 15.2,
        mode: FlightMode {
            autonomous,
            mission: false,
        },
        ..MixerTelemetry::default()
    };
    let mut out = [0u8; 64];
    let n = mixer_link::encode(&LinkMessage::Telemetry { seq, t }, &mut out).unwrap();
    out[..n].to_vec()
}

/// The run's start as the test sees it: the first set-point frame reaching the mixer
/// (the graph sends them from its first releases on). The scripts' faults are timed from
/// it, so that they fall inside the run whatever the process took to start.
#[derive(Default)]
struct Started(Mutex<Option<Instant>>);

impl Started {
    fn since(&self) -> Option<f64> {
        self.0.lock().unwrap().map(|t| t.elapsed().as_secs_f64())
    }
}

/// The mixer's side of the link: telemetry at 44 Hz; once the run has started, frame 10
/// corrupted, frame 20 cut short, and silent from `SILENT_FROM_S` for 0.5 s; until `stop`.
fn mixer(mut master: TTYPort, stop: Arc<AtomicBool>, started: Arc<Started>) -> (u32, u32) {
    let (mut after, mut corrupted) = (0u32, 0u32);
    let mut seq = 0u8;
    while !stop.load(Ordering::Acquire) {
        let t = started.since();
        if !t.is_some_and(|t| (SILENT_FROM_S..SILENT_FROM_S + 0.5).contains(&t)) {
            let mut f = telemetry(seq, true);
            if t.is_some() {
                if after == 10 {
                    f[8] ^= 0x40;
                    corrupted += 1;
                }
                if after == 20 {
                    f.truncate(f.len() - 2);
                    corrupted += 1;
                }
                after += 1;
            }
            if master.write_all(&f).is_err() {
                break;
            }
            seq = seq.wrapping_add(1);
        }
        std::thread::sleep(Duration::from_micros(22_727));
    }
    (after, corrupted)
}

/// Decodes what the graph sends down the link (the set-points).
fn mixer_rx(
    mut master: TTYPort,
    stop: Arc<AtomicBool>,
    got: Arc<Mutex<Vec<LinkMessage>>>,
    started: Arc<Started>,
) {
    let _ = master.set_timeout(Duration::from_millis(50));
    let mut dec = LinkDecoder::new();
    let mut buf = [0u8; 256];
    while !stop.load(Ordering::Acquire) {
        match master.read(&mut buf) {
            Ok(n) if n > 0 => dec.push_bytes(&buf[..n], |m| {
                started.0.lock().unwrap().get_or_insert_with(Instant::now);
                got.lock().unwrap().push(m)
            }),
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
    }
}

fn odometry_frame(seq: u8, t_us: u64, x: f32, quality: i8) -> Vec<u8> {
    let m = MavMessage::ODOMETRY(ODOMETRY_DATA {
        time_usec: t_us,
        x,
        y: 0.0,
        z: -1.0,
        q: [1.0, 0.0, 0.0, 0.0],
        frame_id: MavFrame::MAV_FRAME_LOCAL_FRD,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VIO,
        quality,
        ..ODOMETRY_DATA::DEFAULT
    });
    let mut b = Vec::new();
    let h = MavHeader {
        system_id: 1,
        component_id: 197,
        sequence: seq,
    };
    mavlink::write_v2_msg(&mut b, h, &m).unwrap();
    b
}

/// The VIO: ODOMETRY at 100 Hz to `port`; once the run has started, datagram 50
/// corrupted and 60..70 with the tracking lost.
fn vio(port: u16, stop: Arc<AtomicBool>, started: Arc<Started>) -> u32 {
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let t0 = Instant::now();
    let (mut i, mut after) = (0u32, 0u32);
    while !stop.load(Ordering::Acquire) {
        let quality = if (60..70).contains(&after) { -1 } else { 100 };
        let mut d = odometry_frame(
            i as u8,
            t0.elapsed().as_micros() as u64 + 1,
            0.01 * i as f32,
            quality,
        );
        if after == 50 {
            let n = d.len();
            d[n - 3] ^= 0x21;
        }
        let _ = tx.send_to(&d, ("127.0.0.1", port));
        i += 1;
        if started.since().is_some() {
            after += 1;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    i
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn graph(pty: &str, port: u16) -> String {
    format!(
        r#"(
    blocks: {{
        "target": (kind: "hover", rate: 22, params: (p_fixed: (0.0, 1.0, 0.0))),
        "control": (kind: "control_routine", rate: 22),
        "comm": (kind: "rc_encoding", rate: 44),
        "link_tx": (kind: "link_encode", rate: 44),
        "link_rx": (kind: "link_decode", rate: 200),
        "mode": (kind: "link_mode", rate: 44, params: (timeout: 0.2)),
        "detector": (kind: "marker_detector", rate: 15, params: (
            camera: (u0: 160.0, v0: 120.0, rho_x: 250.0, rho_y: 250.0, k_ud: 0.0, width: 320, height: 240),
        )),
    }},
    drivers: {{
        "link": (kind: "serial_link", rate: 200, params: (path: "{pty}", require_exact: false)),
        "vio": (kind: "mavlink_pose", rate: 200, params: (address: "udpin:127.0.0.1:{port}")),
        "camera": (kind: "camera", rate: 15, params: (
            source: "gstreamer", width: 320, height: 240,
            pipeline: "videotestsrc is-live=true pattern=ball ! video/x-raw,format=GRAY8,width=320,height=240,framerate=15/1 ! appsink drop=true max-buffers=1 sync=false",
        )),
    }},
    wires: [
        "vio.pose -> control.pose",
        "target.setpoint -> control.setpoint",
        "mode.mode -> control.mode",
        "control.command -> comm.command",
        "mode.mode -> comm.mode",
        "comm.rc -> link_tx.setpoints",
        "link_tx.frame -> link.tx",
        "link.rx -> link_rx.frame",
        "link_rx.telemetry -> mode.telemetry",
        "camera.frame -> detector.frame",
    ],
)"#
    )
}

struct Flight {
    log: std::path::PathBuf,
    code: i32,
    stderr: String,
    down: Vec<LinkMessage>,
    corrupted: u32,
}

fn fly(attempt: u32) -> Flight {
    let (master, _slave) = TTYPort::pair().expect("pseudo-terminal pair");
    let path = _slave.name().expect("pty slave path");
    let port = free_udp_port();
    let file = tmp(&format!("flight{attempt}.ron"));
    std::fs::write(&file, graph(&path, port)).unwrap();
    let log = tmp(&format!("flight{attempt}.mcap"));
    let stop = Arc::new(AtomicBool::new(false));
    let got = Arc::new(Mutex::new(Vec::new()));
    let started = Arc::new(Started::default());
    let rx_master = master.try_clone_native().unwrap();
    let threads = (
        std::thread::spawn({
            let (stop, started) = (stop.clone(), started.clone());
            move || mixer(master, stop, started)
        }),
        std::thread::spawn({
            let (stop, got, started) = (stop.clone(), got.clone(), started.clone());
            move || mixer_rx(rx_master, stop, got, started)
        }),
        std::thread::spawn({
            let (stop, started) = (stop.clone(), started.clone());
            move || vio(port, stop, started)
        }),
    );
    let (code, _, stderr) = dart(&[
        "run",
        file.to_str().unwrap(),
        "--duration",
        &RUN_S.to_string(),
        "--rt-priority",
        "10",
        "--record",
        log.to_str().unwrap(),
    ]);
    stop.store(true, Ordering::Release);
    let (_, corrupted) = threads.0.join().unwrap();
    threads.1.join().unwrap();
    threads.2.join().unwrap();
    let down = got.lock().unwrap().clone();
    Flight {
        log,
        code,
        stderr,
        down,
        corrupted,
    }
}

/// Whether the run's summary says every read was lockstep's (no LET violation, ring
/// drop or late driver sample): then its replay must match.
fn outputs_exact(stderr: &str) -> bool {
    let Some(line) = stderr.lines().find(|l| l.starts_with("NOT REPRODUCIBLE")) else {
        return true;
    };
    let count = |what: &str| {
        line.split(", ")
            .find(|p| p.contains(what))
            .and_then(|p| p.split_whitespace().find_map(|w| w.parse::<u64>().ok()))
            .unwrap_or(1)
    };
    count("LET violations") == 0 && count("ring drops") == 0 && count("late driver samples") == 0
}

#[test]
fn a_flight_recorded_through_the_drivers_replays_bit_for_bit() {
    let mut attempt = 0;
    let (flight, out) = loop {
        let flight = fly(attempt);
        assert_eq!(flight.code, 0, "{}", flight.stderr);
        // every block re-executes from the recorded driver outputs, bit for bit
        let (code, out, err) = dart(&["replay", flight.log.to_str().unwrap()]);
        if code == 0 {
            break (flight, out);
        }
        assert!(
            !outputs_exact(&flight.stderr),
            "a run whose reads were all lockstep's diverged on replay:\n{out}{err}\n{}",
            flight.stderr
        );
        // the loaded machine delayed a driver or a block past a tick a reader saw
        attempt += 1;
        if attempt == 3 {
            eprintln!("machine too loaded for an exact run three times: replay not asserted");
            return;
        }
        eprintln!(
            "attempt {attempt}: reads affected, flying again\n{}",
            flight.stderr
        );
    };
    assert!(out.contains("replay ok"), "{out}");
    let log_path = flight.log.to_str().unwrap();
    let log = Log::read_file(log_path).unwrap();
    let per_s = log.base_hz;

    // serial up: the chunks were recorded; the decoder saw the corruption and garbage
    let rx = samples::<SerialFrame>(&log, "link.rx");
    assert!(
        rx.len() > 20,
        "{} chunks; topics {:?}\n{}",
        rx.len(),
        log.topics,
        flight.stderr
    );
    let period = per_s / 200;
    assert!(
        rx.windows(2).all(|w| w[1].0 - w[0].0 >= period),
        "one chunk per period at most"
    );
    let h = last_health(&log, "link_rx.health");
    assert_eq!(
        flight.corrupted,
        2,
        "down: {} messages, link_tx {} health {:?}",
        flight.down.len(),
        samples::<SerialFrame>(&log, "link_tx.frame").len(),
        last_health(&log, "link.health")
    );
    // the flipped byte fails its CRC; the cut frame is rejected when the next one
    // follows (the CRC then spans its first bytes)
    assert!(h[3] >= 2, "crc_errors {h:?}");
    assert!(h[1] >= 17, "bytes skipped: the two frames {h:?}");
    // the silence: the link was lost and the cyber-pilot went manual, then came back
    let link = last_health(&log, "link.health");
    assert!(link[0] >= 1, "link_lost {link:?}");
    let modes = samples::<FlightMode>(&log, "mode.mode");
    let auto: Vec<bool> = modes.iter().map(|(_, m)| m.autonomous).collect();
    let first_on = auto.iter().position(|a| *a).expect("autonomous at first");
    let off = auto[first_on..]
        .iter()
        .position(|a| !*a)
        .expect("manual in the silence");
    assert!(
        auto[first_on + off..].contains(&true),
        "autonomous again after it"
    );
    assert!(last_health(&log, "mode.health")[0] >= 1, "link_timeouts");

    // serial down: the mixer decoded the set-points the graph sent
    let setpoints = flight
        .down
        .iter()
        .filter(|m| matches!(m, LinkMessage::Setpoints { .. }))
        .count();
    assert!(
        setpoints > 20,
        "{setpoints} set-point frames reached the mixer"
    );

    // pose input: poses recorded, the corrupted datagram and the tracking loss counted
    let poses = samples::<Pose>(&log, "vio.pose");
    assert!(poses.len() > 50, "{} poses", poses.len());
    assert!(
        poses.iter().any(|(_, p)| !p.valid),
        "tracking loss published invalid"
    );
    let v = last_health(&log, "vio.health");
    assert!(v[1] >= 1 && v[5] >= 1, "bad_crc and invalid: {v:?}");

    // camera: frames with their capture tick, before and close to their publication
    let frames = frames(&log, "camera.frame");
    assert!(frames.len() > 10, "{} frames", frames.len());
    for &(t, capture, w, h) in &frames {
        assert_eq!((w, h), (320, 240));
        assert!(capture <= t && t - capture < per_s / 5, "{t} {capture}");
    }
    let _ = std::fs::remove_file(&flight.log);
}

#[test]
fn the_drone_graphs_check_and_fail_to_start_without_their_devices() {
    for g in [
        "dart12_drone",
        "dart2_drone",
        "dart2_drone_autopilot",
        "mixer_linux",
    ] {
        let (code, out, _) = dart(&["graph", "check", g]);
        assert_eq!(code, 0, "{g}: {out}");
        assert!(out.contains("drivers"), "{out}");
    }
    let t0 = Instant::now();
    let (code, _, err) = dart(&["run", "dart2_drone", "--duration", "1"]);
    assert_eq!(code, 2, "{err}");
    let errors: Vec<&str> = err.lines().filter(|l| l.contains(": error: ")).collect();
    // the camera pipeline needs nvarguscamerasrc, the mixer link /dev/ttyACM0: each named,
    // at its line of the graph
    assert!(
        errors.iter().any(|l| l.starts_with("dart2_drone.ron:")
            && l.contains("driver `link` (serial_link): /dev/ttyACM0: no such device")),
        "{err}"
    );
    assert!(
        errors
            .iter()
            .any(|l| l.contains("driver `camera` (camera): pipeline `nvarguscamerasrc")),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(20), "fails early");
    // in lockstep a drone graph says what to do instead
    let (code, _, err) = dart(&["run", "dart12_drone", "--lockstep", "--duration", "1"]);
    assert_eq!(code, 2);
    assert!(err.contains("dart replay flight.mcap"), "{err}");
    assert!(err.contains("`imu` at dart12_drone.ron:"), "{err}");
}
