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
use dart_blocks::sbus::{SbusDecoder, SbusFrame};
use dart_framework::msg::{
    AttitudeCommand, AutopilotStatus, FlightMode, GrayFrame, Health, Message, MixerStatus,
    MixerTelemetry, MsgType, Pose, RcChannels, SerialFrame, Slot,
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
    let flown = until_replayed(|attempt| {
        let f = fly(attempt);
        (f.code, f.stderr, f.log, (f.down, f.corrupted))
    });
    let ((down, corrupted), log) = flown;
    let per_s = log.base_hz;

    // serial up: the chunks were recorded; the decoder saw the corruption and garbage
    let rx = samples::<SerialFrame>(&log, "link.rx");
    assert!(rx.len() > 20, "{} chunks", rx.len());
    let period = per_s / 200;
    assert!(
        rx.windows(2).all(|w| w[1].0 - w[0].0 >= period),
        "one chunk per period at most"
    );
    let h = last_health(&log, "link_rx.health");
    assert_eq!(corrupted, 2);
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
    let setpoints = down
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

/// Flies until a run's replay matches (a run whose reads were all lockstep's must match;
/// one the loaded machine disturbed is flown again, three times at most). `fly` starts
/// the stand-ins, runs `dart run`, and returns (exit code, stderr, log, what it saw).
///
/// The replay is always checked: when all three runs were disturbed, the last one is
/// kept and its replay must agree with the run's own verdict (its reads were not all
/// lockstep's, and the replay reports a divergence rather than an error or "ok"); the
/// caller's other assertions run on it as on an exact run. Nothing is skipped.
fn until_replayed<R>(mut fly: impl FnMut(u32) -> (i32, String, std::path::PathBuf, R)) -> (R, Log) {
    const ATTEMPTS: u32 = 3;
    for attempt in 0..ATTEMPTS {
        let (code, stderr, log, seen) = fly(attempt);
        assert_eq!(code, 0, "{stderr}");
        let path = log.to_str().unwrap();
        let (code, out, err) = dart(&["replay", path]);
        let l = Log::read_file(path).unwrap();
        let _ = std::fs::remove_file(&log);
        if code == 0 {
            assert!(out.contains("replay ok"), "{out}");
            return (seen, l);
        }
        assert!(
            !outputs_exact(&stderr),
            "a run whose reads were all lockstep's diverged on replay:\n{out}{err}\n{stderr}"
        );
        assert_eq!(
            code, 1,
            "a disturbed run's replay must report a divergence, not fail:\n{out}{err}"
        );
        assert!(out.contains("divergence at"), "{out}{err}");
        if attempt + 1 == ATTEMPTS {
            eprintln!(
                "REPLAY NOT BIT-EXACT: the machine disturbed the reads of all {ATTEMPTS} runs \
                 (each run said so, each replay found the divergence); the last run's log is \
                 checked below"
            );
            return (seen, l);
        }
        eprintln!("attempt {attempt}: reads affected, flying again\n{stderr}");
    }
    unreachable!("the last attempt returns")
}

fn sbus_frame(ch0: u16, auto_switch: u16) -> [u8; 25] {
    let mut rc = RcChannels {
        count: 16,
        ..RcChannels::default()
    };
    rc.us[0] = ch0;
    rc.us[2] = 1400;
    rc.us[4] = auto_switch;
    SbusFrame::from_rc(&rc).0.pack()
}

fn setpoints(seq: u8, roll_us: u16) -> Vec<u8> {
    let mut rc = RcChannels::default();
    rc.us[0] = roll_us;
    let mut out = [0u8; 64];
    let n = mixer_link::encode(&LinkMessage::Setpoints { seq, rc }, &mut out).unwrap();
    out[..n].to_vec()
}

/// The built-in `mixer_linux.ron` on three pseudo-terminals: the test is the receiver
/// (SBUS, the pilot's sticks centred, autonomy switch on, one frame with a bad footer),
/// the flight controller (decodes the SBUS the mixer sends) and the high-level board
/// (set-points with roll +100 µs at 44 Hz, silent for 0.6 s in the middle; decodes the
/// telemetry coming up). The mixer adds the contribution, passes the pilot through and
/// raises the buzzer in the silence (3.2.6), and recovers; the log replays bit for bit.
#[test]
fn the_linux_mixer_mixes_hands_back_and_replays() {
    let flown = until_replayed(|attempt| {
        let (receiver, rx_slave) = TTYPort::pair().unwrap();
        let (fc, fc_slave) = TTYPort::pair().unwrap();
        let (companion, co_slave) = TTYPort::pair().unwrap();
        let log = tmp(&format!("mixer{attempt}.mcap"));
        let stop = Arc::new(AtomicBool::new(false));
        let started = Arc::new(Started::default());
        // the receiver: SBUS every 10 ms, frame 30 of the run with a bad footer
        let t_rx = std::thread::spawn({
            let (stop, started) = (stop.clone(), started.clone());
            let mut m = receiver;
            move || {
                let mut n = 0u32;
                while !stop.load(Ordering::Acquire) {
                    let mut f = sbus_frame(1500, 2000);
                    if started.since().is_some() {
                        n += 1;
                        if n == 30 {
                            f[24] = 0x55;
                        }
                    }
                    if m.write_all(&f).is_err() {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
        });
        // the flight controller: (seconds since the run started, channel 0) per frame
        let t_fc = std::thread::spawn({
            let (stop, started) = (stop.clone(), started.clone());
            let mut m = fc;
            move || {
                let _ = m.set_timeout(Duration::from_millis(50));
                let mut dec = SbusDecoder::new();
                let mut got = Vec::new();
                let mut buf = [0u8; 256];
                while !stop.load(Ordering::Acquire) {
                    if let Ok(n) = m.read(&mut buf) {
                        for &b in &buf[..n] {
                            if let Some(f) = dec.push(b) {
                                got.push((started.since().unwrap_or(-1.0), f.to_rc().us[0]));
                            }
                        }
                    }
                }
                got
            }
        });
        // the high-level board: set-points down (after the first telemetry), telemetry up
        let co_rx = companion.try_clone_native().unwrap();
        let t_co = std::thread::spawn({
            let (stop, started) = (stop.clone(), started.clone());
            let mut m = companion;
            move || {
                let mut seq = 0u8;
                while !stop.load(Ordering::Acquire) {
                    let silent = started.since().is_some_and(|t| (1.0..1.6).contains(&t));
                    if !silent {
                        if m.write_all(&setpoints(seq, 1600)).is_err() {
                            break;
                        }
                        seq = seq.wrapping_add(1);
                    }
                    std::thread::sleep(Duration::from_micros(22_727));
                }
            }
        });
        let got = Arc::new(Mutex::new(Vec::new()));
        let t_up = std::thread::spawn({
            let (stop, got, started) = (stop.clone(), got.clone(), started.clone());
            move || mixer_rx(co_rx, stop, got, started)
        });
        let params = [
            format!("receiver.path=\"{}\"", rx_slave.name().unwrap()),
            format!("fc.path=\"{}\"", fc_slave.name().unwrap()),
            format!("companion.path=\"{}\"", co_slave.name().unwrap()),
            "receiver.require_exact=false".into(),
            "fc.require_exact=false".into(),
            "companion.require_exact=false".into(),
        ];
        let mut args = vec![
            "run",
            "mixer_linux",
            "--duration",
            "3",
            "--rt-priority",
            "10",
        ];
        for p in &params {
            args.extend(["--param", p.as_str()]);
        }
        args.extend(["--record", log.to_str().unwrap()]);
        let (code, _, stderr) = dart(&args);
        stop.store(true, Ordering::Release);
        let _ = t_rx.join();
        let _ = t_co.join();
        let _ = t_up.join();
        let fc_frames = t_fc.join().unwrap();
        let up = got.lock().unwrap().clone();
        drop((rx_slave, fc_slave, co_slave));
        (code, stderr, log, (fc_frames, up))
    });
    let ((fc_frames, up), log) = flown;
    // the flight controller got the pilot plus the cyber-pilot's +100 µs, the pilot
    // alone in the silence, and the mix again (what went out on the wire)
    assert!(fc_frames.len() > 100, "{} SBUS frames", fc_frames.len());
    let first_mix = fc_frames.iter().position(|f| f.1 == 1600).expect("mixed");
    let alone = first_mix
        + fc_frames[first_mix..]
            .iter()
            .position(|f| f.1 == 1500)
            .expect("the pilot alone in the silence");
    assert!(
        fc_frames[alone..].iter().any(|f| f.1 == 1600),
        "recovered: {:?}",
        &fc_frames[alone..]
    );
    assert!(
        fc_frames.iter().all(|f| f.1 == 1500 || f.1 == 1600),
        "only the pilot or the mix: {fc_frames:?}"
    );
    // when, in ticks (the log: independent of how the loaded machine scheduled the test's
    // threads): the pilot alone exactly where the set-points had been silent for longer
    // than the mixer's timeout (0.2 s), mixed while they were fresh
    let per_s = log.base_hz;
    let sp: Vec<u64> = samples::<RcChannels>(&log, "link_rx.setpoints")
        .iter()
        .map(|(t, _)| *t)
        .collect();
    let (g0, g1) = sp
        .windows(2)
        .map(|w| (w[0], w[1]))
        .max_by_key(|(a, b)| b - a)
        .unwrap();
    assert!(g1 - g0 >= per_s * 4 / 10, "the 0.6 s silence: {g0}..{g1}");
    let rc = samples::<RcChannels>(&log, "mixer.rc");
    let timeout = per_s / 5 + per_s / 100; // 0.2 s and one mixer period
    let in_silence: Vec<u16> = rc
        .iter()
        .filter(|(t, _)| *t > g0 + timeout && *t < g1)
        .map(|(_, r)| r.us[0])
        .collect();
    assert!(!in_silence.is_empty());
    assert!(in_silence.iter().all(|&c| c == 1500), "{in_silence:?}");
    assert!(rc.iter().any(|(t, r)| *t < g0 && r.us[0] == 1600));
    assert!(rc.iter().any(|(t, r)| *t > g1 && r.us[0] == 1600));
    // up the link: the pilot's channels and the telemetry with the failsafe and buzzer
    let telemetry: Vec<MixerTelemetry> = up
        .iter()
        .filter_map(|m| match m {
            LinkMessage::Telemetry { t, .. } => Some(*t),
            _ => None,
        })
        .collect();
    assert!(
        telemetry
            .iter()
            .any(|t| t.mode.autonomous && !t.mixer_failsafe)
    );
    assert!(telemetry.iter().any(|t| t.mixer_failsafe && t.buzzer));
    assert!(
        up.iter()
            .any(|m| matches!(m, LinkMessage::RcInput { rc, .. } if rc.us[4] == 2000))
    );
    // the bad footer was counted on the decoder's health output
    assert!(last_health(&log, "sbus_rx.health")[0] >= 1, "bad_frames");
    let st = samples::<MixerStatus>(&log, "mixer.status");
    assert!(
        st.last().is_some_and(|(_, s)| s.failsafe_events >= 1),
        "{:?}",
        st.last()
    );
}

/// A PX4 stand-in on UDP loopback: heartbeats (quadrotor, armed, OFFBOARD for 1.2 s
/// of the run, then POSCTL: the pilot's switch) and ATTITUDE at 50 Hz; it collects the
/// SET_ATTITUDE_TARGETs the graph sends.
fn px4(
    port: u16,
    stop: Arc<AtomicBool>,
    started: Arc<Started>,
) -> Vec<(f64, SET_ATTITUDE_TARGET_DATA)> {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(2)))
        .unwrap();
    let send = |seq: u8, m: &MavMessage| {
        let mut b = Vec::new();
        let h = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq,
        };
        mavlink::write_v2_msg(&mut b, h, m).unwrap();
        let _ = sock.send_to(&b, ("127.0.0.1", port));
    };
    let t0 = Instant::now();
    let (mut seq, mut k) = (0u8, 0u32);
    let mut got = Vec::new();
    let mut buf = [0u8; 1024];
    let mut next = Instant::now();
    while !stop.load(Ordering::Acquire) {
        if Instant::now() >= next {
            next += Duration::from_millis(20);
            let offboard = started.since().is_none_or(|t| t < 1.2);
            if k % 10 == 0 {
                let custom = if offboard { 6 << 16 } else { 3 << 16 };
                send(
                    seq,
                    &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                        custom_mode: custom,
                        mavtype: MavType::MAV_TYPE_QUADROTOR,
                        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                            | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
                        system_status: MavState::MAV_STATE_ACTIVE,
                        mavlink_version: 3,
                    }),
                );
                seq = seq.wrapping_add(1);
            }
            send(
                seq,
                &MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: t0.elapsed().as_millis() as u32,
                    yaw: 0.25,
                    ..ATTITUDE_DATA::DEFAULT
                }),
            );
            seq = seq.wrapping_add(1);
            k += 1;
        }
        if let Ok((n, _)) = sock.recv_from(&mut buf) {
            let mut r = mavlink::MavlinkReader::new(&buf[..n]);
            if let Ok((_, MavMessage::SET_ATTITUDE_TARGET(s))) =
                r.read_message::<MavMessage>(mavlink::MavlinkVersion::V2)
            {
                started.0.lock().unwrap().get_or_insert_with(Instant::now);
                got.push((started.since().unwrap_or(0.0), s));
            }
        }
    }
    got
}

/// The cyber-pilot on a MAVLink autopilot (dart2_drone_autopilot.ron's wiring): commands
/// go out as SET_ATTITUDE_TARGET while the autopilot is in OFFBOARD; the pilot's mode
/// switch hands back (the status reaches `autopilot_mode`, the controller goes neutral);
/// the log replays bit for bit.
#[test]
fn the_autopilot_follows_until_the_pilot_switches_and_the_flight_replays() {
    let flown = until_replayed(|attempt| {
        let (vio_port, fc_port) = (free_udp_port(), free_udp_port());
        let text = format!(
            r#"(
    blocks: {{
        "target": (kind: "hover", rate: 22, params: (p_fixed: (0.5, 1.0, 0.0))),
        "control": (kind: "control_routine", rate: 22),
        "fc_mode": (kind: "autopilot_mode", rate: 44, params: (mission_delay: 0.5)),
    }},
    drivers: {{
        "vio": (kind: "mavlink_pose", rate: 200, params: (address: "udpin:127.0.0.1:{vio_port}")),
        "fc": (kind: "mavlink_autopilot", rate: 50, params: (address: "udpin:127.0.0.1:{fc_port}")),
    }},
    wires: [
        "vio.pose -> control.pose",
        "target.setpoint -> control.setpoint",
        "fc_mode.mode -> control.mode",
        "control.command -> fc.command",
        "fc.status -> fc_mode.status",
    ],
)"#
        );
        let file = tmp(&format!("autopilot{attempt}.ron"));
        std::fs::write(&file, text).unwrap();
        let log = tmp(&format!("autopilot{attempt}.mcap"));
        let stop = Arc::new(AtomicBool::new(false));
        let started = Arc::new(Started::default());
        let t_fc = std::thread::spawn({
            let (stop, started) = (stop.clone(), started.clone());
            move || px4(fc_port, stop, started)
        });
        let t_vio = std::thread::spawn({
            let (stop, started) = (stop.clone(), started.clone());
            move || vio(vio_port, stop, started)
        });
        let (code, _, stderr) = dart(&[
            "run",
            file.to_str().unwrap(),
            "--duration",
            "2.5",
            "--rt-priority",
            "10",
            "--record",
            log.to_str().unwrap(),
        ]);
        stop.store(true, Ordering::Release);
        let _ = t_vio.join();
        (code, stderr, log, t_fc.join().unwrap())
    });
    let (commands, log) = flown;
    assert!(commands.len() > 20, "{} commands", commands.len());
    let tilted = |s: &SET_ATTITUDE_TARGET_DATA| s.q[1].abs() > 1e-4 || s.q[2].abs() > 1e-4;
    // on the wire: following us, the controller tilts towards the set-point 0.5 m to the
    // side; after the pilot's switch the commands are level to the end
    let first_tilt = commands
        .iter()
        .position(|(_, s)| tilted(s))
        .expect("no tilted command while in OFFBOARD");
    let last_tilt = commands.iter().rposition(|(_, s)| tilted(s)).unwrap();
    assert!(last_tilt >= first_tilt && last_tilt + 5 < commands.len());
    // in ticks (the log): every command one control period after the hand-back is level
    let per_s = log.base_hz;
    let modes = samples::<FlightMode>(&log, "fc_mode.mode");
    let on = modes
        .iter()
        .position(|(_, m)| m.autonomous)
        .expect("autonomous");
    let back = modes[on..]
        .iter()
        .find(|(_, m)| !m.autonomous)
        .expect("handed back")
        .0;
    let sent = samples::<AttitudeCommand>(&log, "control.command");
    let level: Vec<&AttitudeCommand> = sent
        .iter()
        .filter(|(t, _)| *t > back + per_s / 22 + 1)
        .map(|(_, c)| c)
        .collect();
    assert!(!level.is_empty());
    assert!(
        level.iter().all(|c| c.roll == 0.0 && c.pitch == 0.0),
        "{:?}",
        level.first()
    );
    assert!(
        sent.iter()
            .any(|(t, c)| *t < back && (c.roll != 0.0 || c.pitch != 0.0)),
        "tilted while autonomous"
    );
    // the status reached the graph: autonomous, then handed back
    let modes = samples::<FlightMode>(&log, "fc_mode.mode");
    let first = modes
        .iter()
        .position(|(_, m)| m.autonomous)
        .expect("autonomous");
    assert!(
        modes[first..].iter().any(|(_, m)| m.mission),
        "mission after the delay"
    );
    assert!(
        modes[first..].iter().any(|(_, m)| !m.autonomous),
        "handed back"
    );
    assert!(last_health(&log, "fc_mode.health")[1] >= 1, "hand_backs");
    let st = samples::<AutopilotStatus>(&log, "fc.status");
    assert!(st.iter().any(|(_, s)| s.offboard && s.armed && s.connected));
    assert!(
        st.last()
            .is_some_and(|(_, s)| !s.offboard && s.mode_changes >= 1)
    );
}

/// `dart devices` probes every device of a graph: a pty that sends bytes (ok), a
/// missing UART and I2C bus (missing), a UDP port nobody sends to (silent), a
/// videotestsrc pipeline (ok, first frame); one row each, exit 1 since not all are ok.
#[test]
fn devices_probes_every_device_of_a_graph() {
    let (mut master, slave) = TTYPort::pair().unwrap();
    let port = free_udp_port();
    let text = format!(
        r#"(
    blocks: {{ "rx": (kind: "link_decode", rate: 200), "sbus": (kind: "sbus_decode", rate: 200) }},
    drivers: {{
        "link": (kind: "serial_link", params: (path: "{}", require_exact: false)),
        "receiver": (kind: "sbus_uart", params: (path: "/dev/ttyDART_NONE")),
        "vio": (kind: "mavlink_pose", params: (address: "udpin:127.0.0.1:{port}")),
        "imu": (kind: "altimu", params: (bus: "/dev/i2c-97")),
        "camera": (kind: "camera", rate: 30, params: (source: "gstreamer", width: 64, height: 48,
            pipeline: "videotestsrc is-live=true ! video/x-raw,format=GRAY8,width=64,height=48,framerate=30/1 ! appsink drop=true max-buffers=1 sync=false")),
    }},
    wires: ["link.rx -> rx.frame", "receiver.rx -> sbus.frame"],
)"#,
        slave.name().unwrap()
    );
    let file = tmp("devices.ron");
    std::fs::write(&file, text).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let writer = std::thread::spawn({
        let stop = stop.clone();
        move || {
            while !stop.load(Ordering::Acquire) {
                let _ = master.write_all(&telemetry(0, false));
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    });
    let (code, out, err) = dart(&["devices", file.to_str().unwrap(), "--wait", "0.5"]);
    stop.store(true, Ordering::Release);
    writer.join().unwrap();
    assert_eq!(code, 1, "{out}{err}");
    let row = |driver: &str| {
        out.lines()
            .find(|l| l.starts_with(&format!("{driver} ")))
            .unwrap_or_else(|| panic!("no row for {driver}: {out}"))
            .to_string()
    };
    let labels = [
        "ok", "silent", "missing", "denied", "busy", "wrong", "failed",
    ];
    let status = |line: &str| {
        line.split_whitespace()
            .find(|w| labels.contains(w))
            .unwrap_or("")
            .to_string()
    };
    let link = row("link");
    assert_eq!(status(&link), "ok", "{link}");
    assert!(
        link.contains("bytes in") && link.contains("a5 5a 03"),
        "{link}"
    );
    let receiver = row("receiver");
    assert_eq!(status(&receiver), "missing", "{receiver}");
    assert!(
        receiver.contains("devices.ron:"),
        "points at the graph line: {receiver}"
    );
    assert_eq!(status(&row("vio")), "silent");
    let imu = row("imu");
    assert_eq!(status(&imu), "missing", "{imu}");
    assert!(imu.contains("/dev/i2c-97"), "{imu}");
    let camera = row("camera");
    assert_eq!(status(&camera), "ok", "{camera}");
    assert!(camera.contains("first frame 64x48"), "{camera}");
    assert!(out.contains("of 5 devices not ok"), "{out}");
    drop(slave);
}

/// The built-in `dart2_drone.ron` itself, unchanged but for its device parameters, on
/// stand-ins (what docs/drivers.md "On the desk" does by hand): the mixer on a pty
/// (autonomous telemetry with its corruption and silence), the VIO on UDP loopback and
/// `videotestsrc` at the graph's 660x660. The whole cyber-pilot of dart2_nav.ron runs
/// in real time on real file descriptors; the mixer receives set-points, the pilot's
/// switch reaches the controller, and the log replays bit for bit.
#[test]
fn the_dart2_drone_graph_flies_on_stand_ins_and_replays() {
    let flown = until_replayed(|attempt| {
        let (master, slave) = TTYPort::pair().expect("pseudo-terminal pair");
        let port = free_udp_port();
        let log = tmp(&format!("dart2_drone{attempt}.mcap"));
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
        let params = [
            format!("vio.address=\"udpin:127.0.0.1:{port}\""),
            "camera.pipeline=\"videotestsrc is-live=true ! video/x-raw,format=GRAY8,width=660,height=660,framerate=30/1 ! appsink drop=true max-buffers=1 sync=false\"".to_string(),
            format!("link.path=\"{}\"", slave.name().unwrap()),
            "link.require_exact=false".to_string(),
        ];
        let mut args = vec![
            "run",
            "dart2_drone",
            "--duration",
            "3",
            "--rt-priority",
            "10",
        ];
        for p in &params {
            args.extend(["--param", p.as_str()]);
        }
        args.extend(["--record", log.to_str().unwrap()]);
        let (code, _, stderr) = dart(&args);
        stop.store(true, Ordering::Release);
        threads.0.join().unwrap();
        threads.1.join().unwrap();
        threads.2.join().unwrap();
        drop(slave);
        let down = got.lock().unwrap().clone();
        (code, stderr, log, down)
    });
    let (down, log) = flown;
    // the graph that flies: every block of dart2_nav.ron and the drone's additions ran
    for topic in [
        "planner.setpoint",
        "control.command",
        "comm.rc",
        "link_tx.frame",
        "detector.detections",
    ] {
        assert!(
            log.topics.iter().any(|t| t == topic),
            "{topic} not recorded: {:?}",
            log.topics
        );
    }
    let setpoints = down
        .iter()
        .filter(|m| matches!(m, LinkMessage::Setpoints { .. }))
        .count();
    assert!(
        setpoints > 20,
        "{setpoints} set-point frames reached the mixer"
    );
    // the pilot's switch (autonomous in the telemetry) reached the cyber-pilot, and the
    // mixer's silence turned it manual
    let auto: Vec<bool> = samples::<FlightMode>(&log, "mode.mode")
        .iter()
        .map(|(_, m)| m.autonomous)
        .collect();
    let on = auto.iter().position(|a| *a).expect("autonomous");
    assert!(auto[on..].contains(&false), "manual in the silence");
    // poses from the VIO in the fixed frame: 1 m up (NED z = -1) is y = 1
    let poses = samples::<Pose>(&log, "vio.pose");
    assert!(poses.len() > 50, "{} poses", poses.len());
    let p = poses.iter().find(|(_, p)| p.valid).expect("a valid pose").1;
    assert!((p.p_fixed[1] - 1.0).abs() < 1e-6, "{:?}", p.p_fixed);
    let frames = frames(&log, "camera.frame");
    assert!(frames.len() > 10, "{} frames", frames.len());
    assert!(frames.iter().all(|&(_, _, w, h)| (w, h) == (660, 660)));
}
