//! The serial layer against pseudo-terminals: the test writes scripted byte streams to
//! the master side, the driver reads the slave side by its path, exactly as it would
//! read `/dev/ttyAMA0`, and the blocks' decoders (used as a library) decode the chunks.
//! Every test runs the reader on the test thread (the pty buffers what was written),
//! so nothing depends on thread scheduling.

use dart_blocks::mixer_link::{self, LinkDecoder, LinkMessage};
use dart_blocks::sbus::{SbusDecoder, SbusFrame};
use dart_drivers::error::ErrorKind;
use dart_drivers::serial::{
    LostCause, Parity, ReadEvent, ReopenPolicy, SerialChunk, SerialConfig, SerialLink,
    SerialReader, StopBits,
};
use dart_framework::msg::{FlightMode, MixerTelemetry, RcChannels};
use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::time::Duration;

const READ_TIMEOUT: Duration = Duration::from_millis(5);
const SILENCE: Duration = Duration::from_millis(60);

fn pty() -> (TTYPort, TTYPort, String) {
    let (master, slave) = TTYPort::pair().expect("pseudo-terminal pair");
    let path = slave.name().expect("pty slave path");
    (master, slave, path)
}

fn test_config(path: &str) -> SerialConfig {
    SerialConfig {
        read_timeout: READ_TIMEOUT,
        silence_timeout: SILENCE,
        reopen: ReopenPolicy::Never,
        require_exact: false,
        ..SerialConfig::new(path, 460_800)
    }
}

/// Reads until `n` bytes have arrived; returns the chunks (panics after 4000 reads,
/// 20 s: the bytes were already written, so they are in the pty buffer).
fn read_bytes(r: &mut SerialReader, n: usize) -> Vec<SerialChunk> {
    let mut got = Vec::new();
    let mut total = 0;
    for _ in 0..4000 {
        if total >= n {
            break;
        }
        match r.read() {
            ReadEvent::Data(c) => {
                total += c.bytes().len();
                got.push(c);
            }
            ReadEvent::Idle { .. } | ReadEvent::LinkLost(LostCause::Silence { .. }) => {}
            other => panic!("unexpected {other:?} after {total} of {n} bytes"),
        }
    }
    assert_eq!(total, n, "bytes received");
    got
}

fn rc(base: u16) -> RcChannels {
    let mut r = RcChannels::default();
    for (i, v) in r.us.iter_mut().take(8).enumerate() {
        *v = base + 10 * i as u16;
    }
    r
}

fn frame(m: &LinkMessage) -> Vec<u8> {
    let mut out = [0u8; 64];
    let n = mixer_link::encode(m, &mut out).expect("encodes");
    out[..n].to_vec()
}

/// 24 mixer-link frames up (RC input and telemetry alternating), with one flipped
/// byte in frame 3, frame 8 cut short by 3 bytes and 11 garbage bytes (one false
/// sync `A5 00`) between frames 5 and 6.
struct Script {
    bytes: Vec<u8>,
    good: Vec<LinkMessage>,
    skipped: u64,
}

fn mixer_script() -> Script {
    let mut bytes = Vec::new();
    let mut good = Vec::new();
    let mut skipped = 0u64;
    for i in 0..24u8 {
        let seq = i / 2;
        let m = if i % 2 == 0 {
            LinkMessage::RcInput {
                seq,
                rc: rc(1000 + 40 * u16::from(i)),
            }
        } else {
            LinkMessage::Telemetry {
                seq,
                t: MixerTelemetry {
                    // values on the codec's grid, so that they decode bit for bit
                    battery_v: f64::from(15_000 + 10 * u16::from(i)) / 1000.0,
                    mode: FlightMode {
                        autonomous: true,
                        mission: i > 10,
                    },
                    mixer_failsafe: false,
                    buzzer: false,
                    roll: f64::from(100 * i16::from(i)) * mixer_link::ANGLE_LSB,
                    pitch: f64::from(-200i16) * mixer_link::ANGLE_LSB,
                    yaw: f64::from(10_000i16) * mixer_link::ANGLE_LSB,
                },
            }
        };
        let mut f = frame(&m);
        assert!(
            !f[1..].contains(&mixer_link::SYNC0),
            "frame {i} holds a second sync byte: the expected counts below assume none"
        );
        match i {
            3 => {
                f[7] ^= 0x01;
                skipped += f.len() as u64;
            }
            8 => {
                f.truncate(f.len() - 3);
                skipped += f.len() as u64;
            }
            _ => good.push(m),
        }
        bytes.extend_from_slice(&f);
        if i == 5 {
            let garbage = [
                0x00, 0x11, 0x22, 0xA5, 0x00, 0x33, 0xFF, 0x5A, 0x44, 0x55, 0x66,
            ];
            skipped += garbage.len() as u64;
            bytes.extend_from_slice(&garbage);
        }
    }
    Script {
        bytes,
        good,
        skipped,
    }
}

#[test]
fn mixer_link_through_a_pty_with_corruption_silence_and_hang_up() {
    let (mut master, _slave, path) = pty();
    let link = SerialLink::open(test_config(&path)).expect("opens the pty slave");
    assert_eq!(link.applied().baud, 460_800);
    assert!(link.mismatches().is_empty(), "8N1 is kept by a pty");
    let (mut reader, mut writer) = link.split();

    let s = mixer_script();
    master.write_all(&s.bytes).unwrap();
    let chunks = read_bytes(&mut reader, s.bytes.len());

    // the driver moved every byte, in order, in chunks of 1..=64 with rising stamps
    let joined: Vec<u8> = chunks.iter().flat_map(|c| c.bytes().to_vec()).collect();
    assert_eq!(joined, s.bytes);
    assert!(chunks.iter().all(|c| (1..=64).contains(&c.bytes().len())));
    assert!(
        chunks
            .windows(2)
            .all(|w| w[0].arrival_ns <= w[1].arrival_ns)
    );

    // the blocks' decoder over the chunks, against the script and a one-shot decode
    let mut dec = LinkDecoder::new();
    let mut got = Vec::new();
    for c in &chunks {
        dec.push_bytes(c.bytes(), |m| got.push(m));
    }
    assert_eq!(got, s.good, "22 of 24 frames decode");
    let st = dec.stats;
    assert_eq!(st.frames, 22);
    assert_eq!(st.crc_errors, 2, "the flipped byte and the cut frame");
    assert_eq!((st.length_errors, st.type_errors), (0, 0));
    assert_eq!(st.frame_lost, 2, "one sequence gap per message type");
    assert_eq!(st.bytes_skipped, s.skipped);
    let mut whole = LinkDecoder::new();
    whole.push_bytes(&s.bytes, |_| {});
    assert_eq!(whole.stats, st, "chunking does not change the decode");

    // silence: reported once, at the first read after the timeout
    let mut last_idle = 0;
    let lost_after = loop {
        match reader.read() {
            ReadEvent::Idle { silent_for_ns } => last_idle = silent_for_ns,
            ReadEvent::LinkLost(LostCause::Silence { silent_for_ns }) => break silent_for_ns,
            other => panic!("unexpected {other:?} while silent"),
        }
    };
    let silence_ns = SILENCE.as_nanos() as u64;
    assert!(lost_after >= silence_ns, "{lost_after} ns");
    assert!(
        last_idle < silence_ns,
        "reported late: the read before saw {last_idle} ns"
    );
    assert!(
        matches!(reader.read(), ReadEvent::Idle { .. }),
        "once per episode"
    );
    let st = reader.stats();
    assert_eq!(st.link.link_lost, 1);
    assert!(!st.link.link_up);
    assert!(st.link.timeouts >= 2);
    assert_eq!(st.link.bytes, s.bytes.len() as u64);
    assert_eq!(st.link.frames_ok, chunks.len() as u64);
    assert!(!st.uart.available, "a pty has no UART counters");

    // bytes again: the link is up
    let again = frame(&LinkMessage::RcInput {
        seq: 12,
        rc: rc(1500),
    });
    master.write_all(&again).unwrap();
    let c = read_bytes(&mut reader, again.len());
    assert!(reader.stats().link.link_up);
    let mut n = 0;
    for c in &c {
        dec.push_bytes(c.bytes(), |_| n += 1);
    }
    assert_eq!(n, 1);
    assert!(reader.stats().link.longest_silence_ns >= silence_ns);

    // the master closes in the middle of a frame: hang-up, the half frame is dropped
    let half = frame(&LinkMessage::RcInput {
        seq: 13,
        rc: rc(1600),
    });
    master.write_all(&half[..10]).unwrap();
    let c = read_bytes(&mut reader, 10);
    for c in &c {
        dec.push_bytes(c.bytes(), |_| n += 1);
    }
    drop(master);
    drop(_slave);
    // the kernel delivers the hang-up through a work queue: on a loaded machine a read
    // or two may still time out first (Idle) before it is seen
    let hung_up_by = std::time::Instant::now() + std::time::Duration::from_secs(5);
    let ev = loop {
        match reader.read() {
            ReadEvent::Idle { .. } if std::time::Instant::now() < hung_up_by => {}
            ev => break ev,
        }
    };
    let ReadEvent::LinkLost(LostCause::HangUp(why)) = &ev else {
        panic!("expected a hang-up, got {ev:?}");
    };
    assert!(why.contains("hung up") || why.contains("POLLHUP"), "{why}");
    assert!(matches!(reader.read(), ReadEvent::Down { .. }));
    assert_eq!(n, 1, "the cut frame never completes");
    assert_eq!(dec.stats.frames, 23);
    let st = reader.stats();
    assert_eq!(st.link.link_lost, 2, "silence, then hang-up");
    assert_eq!(st.link.reopens, 0);
    let e = writer.write(&again).unwrap_err();
    assert!(matches!(e.kind, ErrorKind::LinkLost(_)), "{e}");
    assert!(e.to_string().starts_with(&path), "{e}");
    assert_eq!(reader.stats().writes_dropped, 1);
}

#[test]
fn writer_sends_frames_the_far_end_decodes() {
    let (mut master, _slave, path) = pty();
    let (_reader, mut writer) = SerialLink::open(test_config(&path)).unwrap().split();
    let mut enc = mixer_link::LinkEncode::default();
    let mut expect = Vec::new();
    let mut sent = 0usize;
    for k in 0..40u16 {
        let sp = rc(1100 + k);
        let f = enc.encode(Some(&sp), None, None);
        writer.write(f.bytes()).unwrap();
        sent += f.bytes().len();
        expect.push(sp);
    }
    master.set_timeout(Duration::from_secs(5)).unwrap();
    let mut buf = vec![0u8; sent];
    master.read_exact(&mut buf).unwrap();
    let mut dec = LinkDecoder::new();
    let mut got = Vec::new();
    dec.push_bytes(&buf, |m| {
        if let LinkMessage::Setpoints { rc, .. } = m {
            got.push(rc);
        }
    });
    assert_eq!(got, expect);
    assert_eq!(dec.stats.frame_lost, 0);
    let st = _reader.stats();
    assert_eq!((st.writes, st.bytes_written), (40, sent as u64));
    assert_eq!(st.write_timeouts, 0);
}

/// SBUS is 100 000 baud 8E2 on a UART. A pty keeps the baud rate and the stop bits
/// but drops the parity; parity (and inversion) can only be checked on a real UART.
#[test]
fn sbus_settings_and_frames_through_a_pty() {
    let (mut master, _slave, path) = pty();
    let e = SerialLink::open(SerialConfig::sbus(&path))
        .err()
        .expect("strict open refuses");
    let ErrorKind::Config { setting, detail } = &e.kind else {
        panic!("expected a configuration error, got {e}");
    };
    assert_eq!(*setting, "parity");
    assert!(
        detail.contains("asked Even, the device keeps None"),
        "{detail}"
    );
    assert!(e.to_string().starts_with(&path));

    let cfg = SerialConfig {
        require_exact: false,
        read_timeout: READ_TIMEOUT,
        ..SerialConfig::sbus(&path)
    };
    let link = SerialLink::open(cfg).unwrap();
    let a = link.applied();
    assert_eq!(
        a.baud, 100_000,
        "the non-standard rate is kept (termios2 BOTHER)"
    );
    assert_eq!(a.stop_bits, StopBits::Two);
    assert_eq!(a.parity, Parity::None, "the pty dropped the parity");
    assert_eq!(
        link.mismatches(),
        ["parity: asked Even, the device keeps None"]
    );
    let (mut reader, _w) = link.split();

    // 10 frames; frame 2 with an SBUS2 footer, frame 6 cut to 12 bytes, garbage after 4
    let mut stream = Vec::new();
    let mut good = Vec::new();
    for i in 0..10u16 {
        let mut ch = RcChannels {
            count: 16,
            ..RcChannels::default()
        };
        for (k, v) in ch.us.iter_mut().enumerate() {
            *v = 1000 + i + k as u16;
        }
        let (f, clamped) = SbusFrame::from_rc(&ch);
        assert_eq!(clamped, 0);
        let mut b = f.pack().to_vec();
        assert!(
            !b[1..].contains(&0x0F),
            "frame {i}: a false header would change the counts"
        );
        match i {
            2 => b[24] = 0x04,
            6 => b.truncate(12),
            _ => good.push(f),
        }
        stream.extend_from_slice(&b);
        if i == 4 {
            stream.extend_from_slice(&[0xAA, 0x55, 0x00, 0xFF, 0x10]);
        }
    }
    master.write_all(&stream).unwrap();
    let chunks = read_bytes(&mut reader, stream.len());
    let mut dec = SbusDecoder::new();
    let mut got = Vec::new();
    for c in &chunks {
        for &b in c.bytes() {
            got.extend(dec.push(b));
        }
    }
    assert_eq!(got, good, "8 of 10 frames decode, with their channels");
    assert_eq!(dec.stats.bad_frames, 2);
    let mut whole = SbusDecoder::new();
    for &b in &stream {
        whole.push(b);
    }
    assert_eq!(whole.stats, dec.stats);
}

#[test]
fn open_errors_name_the_device() {
    let e = SerialLink::open(test_config("/dev/ttyDART_NOT_THERE"))
        .err()
        .unwrap();
    assert!(matches!(e.kind, ErrorKind::Missing), "{e}");
    assert!(
        e.to_string()
            .starts_with("/dev/ttyDART_NOT_THERE: no such device"),
        "{e}"
    );

    let (_m, _s, path) = pty();
    let first = SerialLink::open(test_config(&path)).unwrap();
    let e = SerialLink::open(test_config(&path))
        .err()
        .expect("exclusive");
    assert!(matches!(e.kind, ErrorKind::Busy(_)), "{e}");
    assert!(e.to_string().starts_with(&format!("{path}: busy")), "{e}");
    drop(first);
    SerialLink::open(test_config(&path)).expect("free again once closed");

    let bad = SerialConfig {
        baud: 0,
        ..test_config(&path)
    };
    let e = SerialLink::open(bad).err().unwrap();
    assert!(
        matches!(e.kind, ErrorKind::InvalidParam { param: "baud", .. }),
        "{e}"
    );
}

const CHILD_ENV: &str = "DART_TEST_SERIAL_PATH";

/// Root ignores file permissions, so as root the open is tried by a copy of this test
/// binary run as `nobody` (uid 65534; the copy sits in a world-readable temporary
/// directory, whatever the permissions of the build directory); otherwise the pty is
/// made unreadable.
#[test]
fn permission_denied_names_the_device() {
    use std::os::unix::fs::PermissionsExt;
    use std::os::unix::process::CommandExt;
    let (_m, _s, path) = pty();
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        let dir = std::env::temp_dir().join(format!("dart-perm-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
        let exe = dir.join("serial_pty_child");
        std::fs::copy(std::env::current_exe().unwrap(), &exe).unwrap();
        std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
        let out = std::process::Command::new(&exe)
            .args([
                "--ignored",
                "--exact",
                "open_as_unprivileged_child",
                "--nocapture",
            ])
            .env(CHILD_ENV, &path)
            .current_dir(&dir)
            .uid(65534)
            .gid(65534)
            .output()
            .expect("runs the child");
        let _ = std::fs::remove_dir_all(&dir);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "child failed:\n{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            stdout.contains(&format!("{path}: permission denied")),
            "{stdout}"
        );
    } else {
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o000)).unwrap();
        let e = SerialLink::open(test_config(&path)).err().unwrap();
        assert!(matches!(e.kind, ErrorKind::PermissionDenied), "{e}");
    }
}

#[test]
#[ignore = "run by permission_denied_names_the_device as an unprivileged child"]
fn open_as_unprivileged_child() {
    let path = std::env::var(CHILD_ENV).expect("started by permission_denied_names_the_device");
    let e = SerialLink::open(test_config(&path))
        .err()
        .expect("nobody may not open it");
    println!("{e}");
    assert!(matches!(e.kind, ErrorKind::PermissionDenied), "{e}");
}

/// A udev `/dev/serial/by-id/...` link finds a replugged adapter under a new tty
/// name; here a symlink is moved from one pty to the next.
#[test]
fn reopens_through_a_symlink_after_a_hang_up() {
    let dir = std::env::temp_dir().join(format!("dart-serial-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let link_path = dir.join("ttyDART");
    let _ = std::fs::remove_file(&link_path);
    let (m1, s1, p1) = pty();
    std::os::unix::fs::symlink(&p1, &link_path).unwrap();
    let cfg = SerialConfig {
        reopen: ReopenPolicy::Every(Duration::from_millis(20)),
        ..test_config(link_path.to_str().unwrap())
    };
    let (mut reader, mut writer) = SerialLink::open(cfg).unwrap().split();
    drop((m1, s1));
    assert!(matches!(
        reader.read(),
        ReadEvent::LinkLost(LostCause::HangUp(_))
    ));

    // the old tty is gone: attempts fail (and are counted) until the link points at a new one
    let mut downs = 0;
    while reader.stats().link.reopen_failures < 1 {
        assert!(matches!(reader.read(), ReadEvent::Down { .. }));
        downs += 1;
        assert!(downs < 2000, "no reopen attempt");
    }
    let (mut m2, _s2, p2) = pty();
    std::fs::remove_file(&link_path).unwrap();
    std::os::unix::fs::symlink(&p2, &link_path).unwrap();
    let mut n = 0;
    loop {
        match reader.read() {
            ReadEvent::Reopened => break,
            ReadEvent::Down { .. } => n += 1,
            other => panic!("unexpected {other:?}"),
        }
        assert!(n < 2000, "never reopened");
    }
    let st = reader.stats();
    assert_eq!((st.link.reopens, st.link.link_lost), (1, 1));
    assert!(st.link.link_up);

    // both directions work on the new device
    m2.write_all(b"\x0Fhello").unwrap();
    let c = read_bytes(&mut reader, 6);
    assert_eq!(
        c.iter()
            .flat_map(|c| c.bytes().to_vec())
            .collect::<Vec<_>>(),
        b"\x0Fhello"
    );
    writer.write(b"down").unwrap();
    m2.set_timeout(Duration::from_secs(5)).unwrap();
    let mut buf = [0u8; 4];
    m2.read_exact(&mut buf).unwrap();
    assert_eq!(&buf, b"down");
    let _ = std::fs::remove_dir_all(&dir);
}
