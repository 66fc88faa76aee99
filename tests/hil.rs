//! Hardware in the loop over UDP loopback (docs/hil.md): `dart sim-server` and
//! `dart run dart2_drone --lockstep --sim ADDR` as two real processes. The logs of both
//! sides equal the in-process `dart sim hil_dart2` run publication for publication, on
//! a clean link and through 10 % loss; bad datagrams are counted; a mismatched drone
//! graph is refused; a server that stops answering ends the run with a clear message.

mod common;

use dart_framework::record::Log;
use std::collections::BTreeMap;
use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_dart");
const SECONDS: &str = "6";

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Starts `dart sim-server --once --json` on `port` and waits until it listens.
fn server(port: u16, extra: &[&str]) -> (Child, Stderr) {
    let mut c = Command::new(BIN)
        .args(["sim-server", "--once", "--json", "--bind"])
        .arg(format!("127.0.0.1:{port}"))
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let e = wait_line(&mut c, "dart sim-server:");
    (c, e)
}

/// The rest of a child's stderr, read by a thread.
type Stderr = std::thread::JoinHandle<String>;

/// Reads the child's stderr up to a line containing `what` (the rest is kept for the
/// end: a thread forwards it into a pipe the child's output is read from).
fn wait_line(c: &mut Child, what: &str) -> Stderr {
    use std::io::BufRead;
    let err = c.stderr.take().unwrap();
    let mut r = std::io::BufReader::new(err);
    let mut line = String::new();
    let mut seen = String::new();
    loop {
        line.clear();
        if r.read_line(&mut line).unwrap() == 0 {
            panic!("the child ended before `{what}`: {seen}");
        }
        seen.push_str(&line);
        if line.contains(what) {
            break;
        }
    }
    // keep draining (a full pipe would block the child)
    std::thread::spawn(move || {
        let _ = std::io::Read::read_to_string(&mut r, &mut seen);
        seen
    })
}

/// Waits for a child with a bound: (code, stdout, stderr).
fn wait((mut c, err): (Child, Stderr), secs: u64) -> (i32, String, String) {
    for _ in 0..secs * 20 {
        if c.try_wait().unwrap().is_some() {
            let out = c.wait_with_output().unwrap();
            return (
                out.status.code().unwrap_or(-1),
                String::from_utf8_lossy(&out.stdout).into_owned(),
                err.join().unwrap(),
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = c.kill();
    let out = c.wait_with_output().unwrap();
    panic!(
        "no exit within {secs} s: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Per topic: (time as tick * (ref base / log base), bytes), in order.
fn by_topic(log: &Log, ref_base: u64) -> BTreeMap<String, Vec<(u64, Vec<u8>)>> {
    assert_eq!(ref_base % log.base_hz, 0);
    let scale = ref_base / log.base_hz;
    let mut m: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    for msg in &log.messages {
        m.entry(log.topics[msg.topic].clone())
            .or_default()
            .push((msg.tick * scale, msg.bytes.clone()));
    }
    m
}

/// The drone's device outputs are the mission's simulator outputs.
/// With rendered vision the detector is the drone's own: it reads the rendered frames.
fn drone_topic(t: &str, rendered: bool) -> &str {
    match t {
        "vio.pose" => "t265.pose",
        "link.rx" => "mixer_tx.frame",
        "detector.detections" if !rendered => "camera_model.markers",
        "camera.frame" => "render.frame",
        other => other,
    }
}

/// Every topic of `side` equals the reference's (after the drone's renaming), and
/// returns the reference topics covered.
fn assert_equal(
    reference: &BTreeMap<String, Vec<(u64, Vec<u8>)>>,
    side: &BTreeMap<String, Vec<(u64, Vec<u8>)>>,
    what: &str,
) -> Vec<String> {
    let rendered = what.starts_with("rendered");
    let mut covered = Vec::new();
    // the earliest divergence over every topic (where it started, not where it shows)
    let mut first: Option<(u64, String)> = None;
    for (t, msgs) in side {
        let r = drone_topic(t, rendered);
        let empty = Vec::new();
        let want = reference.get(r).unwrap_or(&empty);
        if want.is_empty() && first.as_ref().is_none_or(|(f, _)| msgs[0].0 < *f) {
            first = Some((
                msgs[0].0,
                format!("`{t}` (tick {}) is not in the in-process log", msgs[0].0),
            ));
        }
        for (i, (a, b)) in msgs.iter().zip(want).enumerate() {
            if a != b {
                let at = a.0.min(b.0);
                if first.as_ref().is_none_or(|(f, _)| at < *f) {
                    first = Some((
                        at,
                        format!("publication {i} of `{t}` (tick {} vs {})", a.0, b.0),
                    ));
                }
                break;
            }
        }
        if msgs.len() != want.len() && first.is_none() {
            first = Some((
                u64::MAX,
                format!("`{t}`: {} publications, `{r}` {}", msgs.len(), want.len()),
            ));
        }
        covered.push(r.to_string());
    }
    if let Some((_, m)) = first {
        panic!("{what}: first divergence from the in-process run: {m}");
    }
    covered
}

fn hil_run(
    dir: &std::path::Path,
    tag: &str,
    faults: Option<&str>,
    vision: &str,
    seconds: &str,
) -> (Log, Log, serde_json::Value) {
    let port = free_port();
    let s_log = dir.join(format!("{tag}_server.mcap"));
    let d_log = dir.join(format!("{tag}_drone.mcap"));
    let mut extra = vec!["--record", s_log.to_str().unwrap(), "--vision", vision];
    if let Some(f) = faults {
        extra.extend(["--net-faults", f]);
    }
    let srv = server(port, &extra);
    let addr = format!("127.0.0.1:{port}");
    let mut args = vec![
        "run",
        "dart2_drone",
        "--lockstep",
        "--seed",
        "1",
        "--duration",
        seconds,
        "--sim",
        &addr,
        "--record",
        d_log.to_str().unwrap(),
    ];
    if let Some(f) = faults {
        args.extend(["--net-faults", f]);
    }
    let (code, _, err) = common::dart(&args);
    assert_eq!(code, 0, "drone: {err}");
    let (code, out, err) = wait(srv, 60);
    // a 6 s flight does not complete the mission: the verdict is 1, the table is there
    assert_eq!(code, 1, "server: {err}");
    let summary: serde_json::Value = serde_json::from_str(&out).unwrap();
    (
        Log::read_file(s_log.to_str().unwrap()).unwrap(),
        Log::read_file(d_log.to_str().unwrap()).unwrap(),
        summary,
    )
}

#[test]
fn lockstep_hil_logs_equal_the_in_process_run_on_a_clean_and_a_lossy_link() {
    let dir = common::tmp("hil-equal", "x")
        .parent()
        .unwrap()
        .to_path_buf();
    let ref_log = dir.join("ref.mcap");
    let (code, _, err) = common::dart(&[
        "sim",
        "hil_dart2",
        "--seed",
        "1",
        "--duration",
        SECONDS,
        "--record",
        ref_log.to_str().unwrap(),
    ]);
    assert!(code == 0 || code == 1, "dart sim: {err}");
    let reference = Log::read_file(ref_log.to_str().unwrap()).unwrap();
    let base = reference.base_hz;
    let r = by_topic(&reference, base);

    for (tag, faults) in [
        ("clean", None),
        ("lossy", Some("loss=0.1,reorder=0.05,dup=0.02")),
    ] {
        let (server, drone, summary) = hil_run(&dir, tag, faults, "modelled", SECONDS);
        assert_eq!(server.base_hz, base);
        let mut covered = assert_equal(&r, &by_topic(&drone, base), &format!("{tag} drone"));
        covered.extend(assert_equal(
            &r,
            &by_topic(&server, base),
            &format!("{tag} server"),
        ));
        // together the two sides published everything the in-process run did
        for t in r.keys() {
            assert!(covered.contains(t), "{tag}: `{t}` is in neither side's log");
        }
        // the device outputs crossed the link
        let d = by_topic(&drone, base);
        assert!(
            d["vio.pose"].len() > 1000,
            "{tag}: {} poses",
            d["vio.pose"].len()
        );
        assert!(!d["link.rx"].is_empty() && !d["detector.detections"].is_empty());
        let link = &summary["link"];
        let lost = link["fault_lost"].as_u64().unwrap();
        match faults {
            // (a loaded machine may still stall a side past the 20 ms Nack interval: a
            // retransmission on a clean link is no error)
            None => assert_eq!(lost, 0),
            Some(_) => {
                // about 10 % of what the server sent was dropped, and sent again
                let sent = link["datagrams_sent"].as_u64().unwrap() + lost;
                assert!(lost * 20 > sent && lost * 6 < sent, "{lost} of {sent} lost");
                assert!(link["retransmitted"].as_u64().unwrap() > 0);
            }
        }
        assert_eq!(summary["windows"].as_u64().unwrap(), 6 * 200 + 1);
        // each side's log replays bit for bit on its own, the network-fed nodes fed back
        let d_log = dir.join(format!("{tag}_drone.mcap"));
        let (code, out, err) = common::dart(&[
            "replay",
            d_log.to_str().unwrap(),
            "--sources",
            "vio,camera,link,detector",
        ]);
        assert_eq!(code, 0, "drone replay: {out}{err}");
        assert!(
            out.contains("replay ok") || err.contains("replay ok"),
            "{out}{err}"
        );
        let s_log = dir.join(format!("{tag}_server.mcap"));
        let (code, out, err) = common::dart(&[
            "replay",
            s_log.to_str().unwrap(),
            "--sources",
            "pilot,planner,control,comm,link_tx,link_rx,mode",
        ]);
        assert_eq!(code, 0, "server replay: {out}{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn datagram(version: u8, kind: u8, payload: &[u8]) -> Vec<u8> {
    let mut d = b"DHIL".to_vec();
    d.extend([version, kind, 0, 0]);
    d.extend(7u32.to_le_bytes());
    d.extend(0u32.to_le_bytes());
    d.extend(0u64.to_le_bytes());
    d.extend(payload);
    let crc = crc32fast::hash(&d);
    d.extend(crc.to_le_bytes());
    d
}

#[test]
fn bad_datagrams_are_counted_and_a_mismatched_drone_is_refused() {
    let port = free_port();
    let srv = server(port, &[]);
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    let to = format!("127.0.0.1:{port}");
    let mut bad_crc = datagram(1, 1, b"{}");
    let n = bad_crc.len();
    bad_crc[n - 1] ^= 1;
    for d in [
        b"GET / HTTP/1.1\r\n\r\n".to_vec(),
        datagram(2, 1, b"{}"),
        datagram(1, 1, b"{}")[..20].to_vec(),
        bad_crc,
        datagram(1, 42, b""),
        // a Hello whose JSON is not a Hello
        datagram(1, 1, b"{\"graph\": 3}"),
    ] {
        s.send_to(&d, &to).unwrap();
    }
    std::thread::sleep(Duration::from_millis(100));
    // a drone whose planner is not the mission's
    let (code, _, err) = common::dart(&[
        "run",
        "dart2_drone",
        "--lockstep",
        "--duration",
        "1",
        "--sim",
        &to,
        "--param",
        "planner.speed=0.5",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("refused dart2_drone") && err.contains("block `planner`"),
        "{err}"
    );
    let (code, _, err) = wait(srv, 30);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("refused dart2_drone"), "{err}");
    // the HTTP request, version 2, the 20-byte cut, the flipped CRC bit, kind 42, and
    // the Hello whose JSON is no Hello (counted as truncated)
    assert!(
        err.contains(
            "dropped 6 bad datagrams before the session: 1 of another protocol, 1 of \
             another version, 2 truncated, 1 with a bad CRC, 1 of an unknown kind"
        ),
        "{err}"
    );
}

#[test]
fn a_silent_or_vanished_simulator_ends_the_run_with_a_message() {
    // nobody answers
    let quiet = UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = quiet.local_addr().unwrap().to_string();
    let (code, _, err) = common::dart(&[
        "run",
        "dart2_drone",
        "--lockstep",
        "--sim",
        &addr,
        "--sim-timeout",
        "0.5",
    ]);
    assert_eq!(code, 4, "{err}");
    assert!(err.contains("no simulator answered"), "{err}");
    // a server killed in the middle of a session
    let port = free_port();
    let (mut srv, _srv_err) = server(port, &[]);
    let addr = format!("127.0.0.1:{port}");
    let mut drone = Command::new(BIN)
        .args([
            "run",
            "dart2_drone",
            "--lockstep",
            "--duration",
            "600",
            "--sim-timeout",
            "1",
            "--sim",
            &addr,
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let drone_err = wait_line(&mut drone, "against the simulator");
    std::thread::sleep(Duration::from_millis(200));
    srv.kill().unwrap();
    srv.wait().unwrap();
    let (code, _, err) = wait((drone, drone_err), 30);
    assert_eq!(code, 4, "{err}");
    assert!(err.contains("stopped answering"), "{err}");
}

/// Real time over UDP: the drone on the real-time executor, the server on the wall
/// clock. What can be asserted whatever the machine's load: samples cross both ways,
/// the mission table is printed, and with 20 % of the server's datagrams dropped the
/// drone counts the lost samples and calls the run not reproducible.
#[test]
fn real_time_over_udp_counts_lost_samples_and_reports_not_reproducible() {
    let port = free_port();
    let srv = server(port, &["--net-faults", "loss=0.2"]);
    let addr = format!("127.0.0.1:{port}");
    let (code, _, err) = common::dart(&[
        "run",
        "dart2_drone",
        "--seed",
        "1",
        "--duration",
        "3",
        "--sim",
        &addr,
    ]);
    assert_eq!(code, 0, "{err}");
    let line = err
        .lines()
        .find(|l| l.starts_with("HIL real time over UDP"))
        .unwrap_or_else(|| panic!("no HIL summary: {err}"));
    let received: u64 = line
        .split("samples ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .unwrap()
        .parse()
        .unwrap();
    assert!(received > 100, "{line}");
    let lost: u64 = line
        .split("lost ")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .unwrap()
        .parse()
        .unwrap();
    // 20 % of about 600 samples a second for 3 s
    assert!(lost * 10 > received / 4 && lost < received, "{line}");
    assert!(line.contains("NOT reproducible"), "{line}");
    let (code, out, err) = wait(srv, 30);
    assert_eq!(code, 1, "{err}");
    let summary: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(summary["realtime"], true);
    assert!(summary["link"]["samples_received"].as_u64().unwrap() > 100);
    assert!(summary["link"]["fault_lost"].as_u64().unwrap() > 0);
}

/// Rendered vision: 660x660 frames in 380 datagrams each, through 5 % loss; the drone's
/// own detector finds the gates; both logs equal the in-process rendered run.
#[test]
fn rendered_frames_cross_in_chunks_and_the_logs_equal_the_in_process_run() {
    let dir = common::tmp("hil-rendered", "x")
        .parent()
        .unwrap()
        .to_path_buf();
    let ref_log = dir.join("ref_rendered.mcap");
    let (code, _, err) = common::dart(&[
        "sim",
        "hil_dart2",
        "--vision",
        "rendered",
        "--seed",
        "1",
        "--duration",
        "2",
        "--record",
        ref_log.to_str().unwrap(),
    ]);
    assert!(code == 0 || code == 1, "dart sim: {err}");
    let reference = Log::read_file(ref_log.to_str().unwrap()).unwrap();
    let base = reference.base_hz;
    let r = by_topic(&reference, base);
    let (server, drone, summary) = hil_run(&dir, "rendered", Some("loss=0.05"), "rendered", "2");
    let mut covered = assert_equal(&r, &by_topic(&drone, base), "rendered drone");
    covered.extend(assert_equal(
        &r,
        &by_topic(&server, base),
        "rendered server",
    ));
    for t in r.keys() {
        assert!(covered.contains(t), "`{t}` is in neither side's log");
    }
    let d = by_topic(&drone, base);
    // 30 frames a second, each 435,600 pixels
    assert!(
        d["camera.frame"].len() >= 55,
        "{} frames",
        d["camera.frame"].len()
    );
    assert!(d["camera.frame"][10].1.len() > 660 * 660);
    assert!(summary["link"]["datagrams_sent"].as_u64().unwrap() > 55 * 380);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Two network namespaces joined by a veth pair (where the machine permits it: root and
/// `ip`; otherwise the test says so and passes on loopback's tests alone). netem is not
/// available here (no `sch_netem`), so the shim delays every datagram by 2 ms each way.
/// The drone's log still equals the in-process run.
#[test]
fn lockstep_across_two_network_namespaces_equals_the_in_process_run() {
    struct Netns(Vec<String>);
    impl Drop for Netns {
        fn drop(&mut self) {
            for n in &self.0 {
                let _ = Command::new("ip").args(["netns", "del", n]).status();
            }
        }
    }
    let ip = |args: &[&str]| {
        Command::new("ip")
            .args(args)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    let id = std::process::id() % 10_000;
    let (a, b) = (format!("dart-hil-a{id}"), format!("dart-hil-b{id}"));
    let (va, vb) = (format!("dha{id}"), format!("dhb{id}"));
    if !ip(&["netns", "add", &a]) {
        eprintln!("network namespaces not permitted here: covered on loopback only");
        return;
    }
    let _guard = Netns(vec![a.clone(), b.clone()]);
    for args in [
        vec!["netns", "add", &b],
        vec!["link", "add", &va, "type", "veth", "peer", "name", &vb],
        vec!["link", "set", &va, "netns", &a],
        vec!["link", "set", &vb, "netns", &b],
        vec!["-n", &a, "addr", "add", "10.78.0.1/24", "dev", &va],
        vec!["-n", &b, "addr", "add", "10.78.0.2/24", "dev", &vb],
        vec!["-n", &a, "link", "set", &va, "up"],
        vec!["-n", &b, "link", "set", &vb, "up"],
    ] {
        assert!(ip(&args), "ip {args:?}");
    }
    let dir = common::tmp("hil-netns", "x")
        .parent()
        .unwrap()
        .to_path_buf();
    let ref_log = dir.join("ref_netns.mcap");
    let d_log = dir.join("netns_drone.mcap");
    let (code, _, err) = common::dart(&[
        "sim",
        "hil_dart2",
        "--seed",
        "1",
        "--duration",
        "2",
        "--record",
        ref_log.to_str().unwrap(),
    ]);
    assert!(code == 0 || code == 1, "{err}");
    let mut srv = Command::new("ip")
        .args(["netns", "exec", &a, BIN, "sim-server", "--once", "--json"])
        .args(["--bind", "10.78.0.1:5760", "--net-faults", "delay=2ms"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let srv_err = wait_line(&mut srv, "dart sim-server:");
    let out = Command::new("ip")
        .args([
            "netns",
            "exec",
            &b,
            BIN,
            "run",
            "dart2_drone",
            "--lockstep",
            "--seed",
            "1",
        ])
        .args([
            "--duration",
            "2",
            "--sim",
            "10.78.0.1:5760",
            "--net-faults",
            "delay=2ms",
        ])
        .args(["--record", d_log.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "drone: {err}");
    let (code, _, serr) = wait((srv, srv_err), 60);
    assert_eq!(code, 1, "{serr}");
    let reference = Log::read_file(ref_log.to_str().unwrap()).unwrap();
    let base = reference.base_hz;
    let drone = Log::read_file(d_log.to_str().unwrap()).unwrap();
    assert_equal(
        &by_topic(&reference, base),
        &by_topic(&drone, base),
        "netns drone",
    );
    let _ = std::fs::remove_dir_all(&dir);
}
