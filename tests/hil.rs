//! Hardware in the loop over UDP loopback (docs/hil.md): `dart sim-server` and
//! `dart run dart2_drone --lockstep --sim ADDR` as two real processes. The logs of both
//! sides equal the in-process `dart sim hil_dart2` run publication for publication, on
//! a clean link and through 10 % loss; bad datagrams are counted; a mismatched drone
//! graph is refused; a server that stops answering ends the run with a clear message.

mod common;
use common::{Topics, by_topic, free_port, series};

use dart_framework::record::Log;
use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_dart");
const SECONDS: &str = "6";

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

/// The drone's device outputs are the mission's simulator outputs.
/// With rendered vision the detector is the drone's own: it reads the rendered frames.
fn drone_topic(t: &str, rendered: bool) -> &str {
    match t {
        "vio.pose" => "t265.pose",
        "imu.imu" => "imu_model.imu",
        "link.rx" => "mixer_tx.frame",
        "detector.detections" if !rendered => "camera_model.markers",
        "camera.frame" => "render.frame",
        other => other,
    }
}

/// Every topic of `side` equals the reference's (after the drone's renaming), and
/// returns the reference topics covered.
fn assert_equal(reference: &Topics, side: &Topics, what: &str) -> Vec<String> {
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

/// The gate mission (`dart sim-server --scenario gates`, `dart2_drone`).
const GATES: (&str, &str) = ("gates", "dart2_drone");
/// The line mission (`dart sim-server --scenario line`, `dart12_drone`).
const LINE: (&str, &str) = ("line", "dart12_drone");

fn hil_run(
    dir: &std::path::Path,
    tag: &str,
    faults: Option<&str>,
    vision: &str,
    seconds: &str,
) -> (Log, Log, serde_json::Value) {
    hil_mission(dir, GATES, tag, faults, vision, seconds)
}

fn hil_mission(
    dir: &std::path::Path,
    (scenario, drone): (&str, &str),
    tag: &str,
    faults: Option<&str>,
    vision: &str,
    seconds: &str,
) -> (Log, Log, serde_json::Value) {
    let port = free_port();
    let s_log = dir.join(format!("{tag}_server.mcap"));
    let d_log = dir.join(format!("{tag}_drone.mcap"));
    let mut extra = vec![
        "--record",
        s_log.to_str().unwrap(),
        "--vision",
        vision,
        "--scenario",
        scenario,
    ];
    if let Some(f) = faults {
        extra.extend(["--net-faults", f]);
    }
    let srv = server(port, &extra);
    let addr = format!("127.0.0.1:{port}");
    let mut args = vec![
        "run",
        drone,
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

/// The in-process reference: `dart sim GRAPH --seed 1 --duration SECONDS ARGS --record`,
/// by topic, with its base rate.
fn in_process_reference(
    dir: &std::path::Path,
    graph: &str,
    seconds: &str,
    args: &[&str],
) -> (Topics, u64) {
    let ref_log = dir.join(format!("ref_{graph}.mcap"));
    let mut cmd = vec!["sim", graph, "--seed", "1", "--duration", seconds];
    cmd.extend(args);
    cmd.extend(["--record", ref_log.to_str().unwrap()]);
    let (code, out, err) = common::dart(&cmd);
    assert!(code == 0 || code == 1, "dart sim: {out}{err}");
    let reference = Log::read_file(ref_log.to_str().unwrap()).unwrap();
    let base = reference.base_hz;
    (by_topic(&reference, base), base)
}

/// Both sides' logs equal the reference publication for publication and together
/// cover every topic of it; returns the drone's topics.
fn assert_sides_equal(r: &Topics, drone: &Log, server: &Log, base: u64, tag: &str) -> Topics {
    let d = by_topic(drone, base);
    let mut covered = assert_equal(r, &d, &format!("{tag} drone"));
    covered.extend(assert_equal(
        r,
        &by_topic(server, base),
        &format!("{tag} server"),
    ));
    for t in r.keys() {
        assert!(covered.contains(t), "{tag}: `{t}` is in neither side's log");
    }
    d
}

#[test]
fn lockstep_hil_logs_equal_the_in_process_run_on_a_clean_and_a_lossy_link() {
    let dir = common::tmp("hil-equal", "x")
        .parent()
        .unwrap()
        .to_path_buf();
    let (r, base) = in_process_reference(&dir, "hil_dart2", SECONDS, &[]);

    for (tag, faults) in [
        ("clean", None),
        ("lossy", Some("loss=0.1,reorder=0.05,dup=0.02")),
    ] {
        let (server, drone, summary) = hil_run(&dir, tag, faults, "modelled", SECONDS);
        assert_eq!(server.base_hz, base);
        // together the two sides published everything the in-process run did
        let d = assert_sides_equal(&r, &drone, &server, base, tag);
        // the device outputs crossed the link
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

/// The DART-1.2 line mission of chapter 4: `dart sim-server --scenario line` against
/// `dart run dart12_drone --lockstep --sim`; through 10 % loss both logs equal the
/// in-process `dart sim hil_dart12` run (the line: the graph has a `trajectory` block).
#[test]
fn lockstep_line_mission_logs_equal_the_in_process_run_through_loss() {
    let dir = common::tmp("hil-line", "x").parent().unwrap().to_path_buf();
    let (r, base) = in_process_reference(&dir, "hil_dart12", SECONDS, &["--scenario", "line"]);
    let faults = "loss=0.1,reorder=0.05,dup=0.02";
    let (server, drone, summary) =
        hil_mission(&dir, LINE, "line", Some(faults), "modelled", SECONDS);
    let d = assert_sides_equal(&r, &drone, &server, base, "line");
    // the IMU (200 Hz), the detections (30 Hz) and the mixer's telemetry crossed; the
    // estimate came back for the mission table
    assert_eq!(d["imu.imu"], r["imu_model.imu"]);
    assert!(
        d["imu.imu"].len() > 6 * 190,
        "{} IMU samples",
        d["imu.imu"].len()
    );
    assert!(d["detector.detections"].len() > 100);
    assert!(!d["link.rx"].is_empty() && !d["link_tx.frame"].is_empty());
    let s = by_topic(&server, base);
    assert_eq!(s["estimator.pose"], r["estimator.pose"]);
    let link = &summary["link"];
    assert!(link["fault_lost"].as_u64().unwrap() > 0);
    assert!(link["retransmitted"].as_u64().unwrap() > 0);
    assert_eq!(summary["windows"].as_u64().unwrap(), 6 * 200 + 1);
    assert_eq!(summary["mission"]["graph"], "hil_dart12.ron");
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
    let (r, base) = in_process_reference(&dir, "hil_dart2", "2", &["--vision", "rendered"]);
    let (server, drone, summary) = hil_run(&dir, "rendered", Some("loss=0.05"), "rendered", "2");
    let d = assert_sides_equal(&r, &drone, &server, base, "rendered");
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

/// The ticks of `topic`'s publications.
fn ticks(log: &Log, topic: &str) -> Vec<u64> {
    by_topic(log, log.base_hz)
        .get(topic)
        .map(|v| v.iter().map(|m| m.0).collect())
        .unwrap_or_default()
}

/// Sends a signal to a child we started (SIGSTOP, SIGCONT).
fn signal(c: &Child, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &c.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill {sig} {}", c.id());
}

/// A number in a summary line: the word after `before`.
fn number_after(line: &str, before: &str) -> u64 {
    line.split(before)
        .nth(1)
        .and_then(|s| s.split([' ', ',']).next())
        .unwrap_or_else(|| panic!("no `{before}` in {line}"))
        .parse()
        .unwrap_or_else(|_| panic!("`{before}` in {line}"))
}

/// Rendered frames in real time: 380 datagrams a frame, no retransmission; with 0.2 %
/// of the server's datagrams dropped about half of the frames miss a chunk. Those are
/// dropped and counted, never published in part: every frame the drone's camera node
/// published equals, byte for byte, a frame the server rendered.
#[test]
fn real_time_frames_cross_in_chunks_and_a_frame_missing_one_is_dropped_and_counted() {
    let dir = common::tmp("hil-rt-rendered", "x")
        .parent()
        .unwrap()
        .to_path_buf();
    let (s_log, d_log) = (dir.join("rt_server.mcap"), dir.join("rt_drone.mcap"));
    let port = free_port();
    let srv = server(
        port,
        &[
            "--vision",
            "rendered",
            "--net-faults",
            "loss=0.002",
            "--record",
            s_log.to_str().unwrap(),
        ],
    );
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
        "--record",
        d_log.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let line = err
        .lines()
        .find(|l| l.starts_with("HIL real time over UDP"))
        .unwrap_or_else(|| panic!("no HIL summary: {err}"));
    let (code, _, serr) = wait(srv, 60);
    assert!(code == 0 || code == 1, "{serr}");
    let server = Log::read_file(s_log.to_str().unwrap()).unwrap();
    let drone = Log::read_file(d_log.to_str().unwrap()).unwrap();
    let rendered: Vec<Vec<u8>> = by_topic(&server, server.base_hz)["render.frame"]
        .iter()
        .map(|m| m.1.clone())
        .collect();
    let got = by_topic(&drone, drone.base_hz);
    let frames = got.get("camera.frame").map_or(&[][..], |v| &v[..]);
    // whole frames only, each one the server rendered, in the order it rendered them
    let mut at = 0;
    for (i, f) in frames.iter().enumerate() {
        assert!(f.1.len() > 660 * 660, "frame {i}: {} bytes", f.1.len());
        let k = rendered[at..]
            .iter()
            .position(|r| *r == f.1)
            .unwrap_or_else(|| panic!("frame {i} of the drone is no frame of the server"));
        at += k + 1;
    }
    let incomplete = number_after(line, "incomplete ");
    // P(a frame whole) = 0.998^380 = 0.47 of about 90 frames: both happen (where the
    // kernel grants the 8 MiB receive buffer: root, or net.core.rmem_max raised; with
    // the default 208 kB a frame's burst may overflow it and few frames arrive whole)
    let probe = UdpSocket::bind("127.0.0.1:0").unwrap();
    let (granted, _) = dart::hil::link::size_buffers(&probe, 8 << 20);
    assert!(incomplete > 0, "{line}");
    if granted >= 2 << 20 {
        assert!(!frames.is_empty(), "no whole frame: {line}");
    }
    assert!(
        frames.len() as u64 + incomplete <= rendered.len() as u64,
        "{} whole + {incomplete} incomplete of {} rendered",
        frames.len(),
        rendered.len()
    );
    assert!(line.contains("NOT reproducible"), "{line}");
    // the drone's own detector looked at the whole frames
    assert!(!got.get("detector.detections").is_none_or(Vec::is_empty));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The server stopped (SIGSTOP) in the middle of a real-time flight: the drone's pose
/// goes stale and the controller holds (level: roll = pitch = yaw rate = 0) within a
/// few control periods of the last pose; the telemetry goes stale and the mode turns
/// manual after link_mode's 0.3 s; after `--sim-timeout` the run ends with exit status
/// 4 and a message saying when the simulator went quiet and which safe behaviours
/// acted. The other way round, a stopped drone: the server's mixer hands back to the
/// pilot (cyber-pilot failsafe after its 0.2 s) and the session ends with a message.
#[test]
fn a_server_gone_quiet_in_real_time_is_detected_and_the_safe_behaviours_act() {
    use dart_framework::msg::{AttitudeCommand, FlightMode, MixerStatus};
    let dir = common::tmp("hil-quiet", "x")
        .parent()
        .unwrap()
        .to_path_buf();
    let d_log = dir.join("quiet_drone.mcap");
    let port = free_port();
    let (srv, srv_err) = server(port, &[]);
    let addr = format!("127.0.0.1:{port}");
    let mut drone = Command::new(BIN)
        .args(["run", "dart2_drone", "--seed", "1", "--duration", "60"])
        .args(["--sim-timeout", "1", "--sim", &addr, "--record"])
        .arg(&d_log)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let drone_err = wait_line(&mut drone, "against the simulator");
    // autonomous from 1 s, the mission from 3 s (the pilot of hil_dart2.ron)
    std::thread::sleep(Duration::from_millis(4000));
    signal(&srv, "-STOP");
    let (code, _, err) = wait((drone, drone_err), 60);
    signal(&srv, "-CONT");
    assert_eq!(code, 4, "{err}");
    assert!(err.contains("the simulator went silent at"), "{err}");
    assert!(
        err.contains("safe behaviours on the stale inputs")
            && err.contains("control.held_steps")
            && err.contains("mode.link_timeouts"),
        "{err}"
    );
    assert!(err.contains("NOT reproducible"), "{err}");
    // the drone says goodbye: the resumed server ends its session
    let (code, _, serr) = wait((srv, srv_err), 60);
    assert!(code == 0 || code == 1, "{serr}");
    let log = Log::read_file(d_log.to_str().unwrap()).unwrap();
    let hz = log.base_hz as f64;
    let last_pose = *ticks(&log, "vio.pose").last().unwrap();
    let last_rx = *ticks(&log, "link.rx").last().unwrap();
    // the controller holds: level from at most 0.1 s after the last pose (stale after
    // two 5 ms periods, then the next 22 Hz release and its 45 ms deadline: 56 ms)
    let cmds: Vec<(u64, AttitudeCommand)> = series(&log, "control.command");
    let after: Vec<&(u64, AttitudeCommand)> = cmds
        .iter()
        .filter(|(t, _)| *t as f64 > last_pose as f64 + 0.1 * hz)
        .collect();
    assert!(
        after.len() > 10,
        "{} commands after the pose stopped",
        after.len()
    );
    for (t, c) in &after {
        assert!(
            c.roll == 0.0 && c.pitch == 0.0 && c.yaw_rate == 0.0,
            "at {:.3} s (pose stopped at {:.3} s): {c:?}",
            *t as f64 / hz,
            last_pose as f64 / hz
        );
    }
    // the mode: autonomous while the telemetry came, manual 0.3 s after it stopped
    // (and no later than 0.4 s: the next 44 Hz release, on a loaded machine)
    let modes: Vec<(u64, FlightMode)> = series(&log, "mode.mode");
    let before = modes.iter().rev().find(|(t, _)| *t <= last_rx).unwrap();
    assert!(
        before.1.autonomous,
        "not autonomous before the stop: {before:?}"
    );
    let manual = modes
        .iter()
        .find(|(t, m)| *t > last_rx && !m.autonomous)
        .expect("the mode never turned manual");
    let dt = (manual.0 - last_rx) as f64 / hz;
    assert!(
        (0.29..=0.4).contains(&dt),
        "manual {dt:.3} s after the telemetry"
    );
    assert!(modes.iter().all(|(t, m)| *t < manual.0 || !m.autonomous));

    // the other way round: the drone stopped, the server's mixer hands back
    let s_log = dir.join("quiet_server.mcap");
    let port = free_port();
    let srv = server(
        port,
        &["--timeout", "1", "--record", s_log.to_str().unwrap()],
    );
    let addr = format!("127.0.0.1:{port}");
    let mut drone = Command::new(BIN)
        .args(["run", "dart2_drone", "--seed", "1", "--duration", "60"])
        .args(["--sim", &addr])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(4000));
    signal(&drone, "-STOP");
    let (code, _, serr) = wait(srv, 60);
    let _ = drone.kill();
    let _ = drone.wait();
    assert_eq!(code, 4, "{serr}");
    assert!(
        serr.contains("went quiet") && serr.contains("failsafe_events"),
        "{serr}"
    );
    let log = Log::read_file(s_log.to_str().unwrap()).unwrap();
    let hz = log.base_hz as f64;
    let last_frame = *ticks(&log, "link_tx.frame").last().unwrap();
    let status: Vec<(u64, MixerStatus)> = series(&log, "mixer.status");
    let before = status.iter().rev().find(|(t, _)| *t <= last_frame).unwrap();
    assert!(
        !before.1.failsafe,
        "in failsafe before the stop: {before:?}"
    );
    let fs = status
        .iter()
        .find(|(t, s)| *t > last_frame && s.failsafe)
        .expect("the mixer never handed back");
    let dt = (fs.0 - last_frame) as f64 / hz;
    // the mixer's 0.2 s timeout, at 100 Hz
    assert!(
        (0.19..=0.3).contains(&dt),
        "failsafe {dt:.3} s after the last frame"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
