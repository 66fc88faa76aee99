//! `dart launch GRAPH --lockstep --sim ADDR` (docs/hil.md "The multi-process drone
//! stack"): the drone's graph as several real processes (iceoryx2 between them) against
//! a real `dart sim-server` over UDP loopback. Its recorded log equals, publication for
//! publication, the single-process `dart run GRAPH --lockstep --sim ADDR` log of the
//! same mission and seed, through the end of the mission the server decides.

mod common;
use common::{Topics, by_topic, free_port};

use dart_framework::record::Log;
use std::process::{Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_dart");

/// One session: `dart sim-server --once --json` and the drone command `drone` (with
/// `--sim ADDR` appended); returns the drone's exit code and stderr, the server's exit
/// code and JSON summary.
fn session(
    scenario: &str,
    server_args: &[&str],
    drone: &[&str],
) -> (i32, String, i32, serde_json::Value) {
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    // the server's silence timeout is 2 s: the nodes of `dart launch` take longer to
    // start on a loaded machine, the launcher keeps the session alive meanwhile
    let srv = Command::new(BIN)
        .args(["sim-server", "--once", "--json", "--timeout", "2"])
        .args(["--scenario", scenario, "--bind", &addr])
        .args(server_args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // the server binds before it prints; give it a moment, the drone repeats Hello
    std::thread::sleep(std::time::Duration::from_millis(300));
    let mut args = drone.to_vec();
    args.extend(["--sim", &addr, "--sim-timeout", "30"]);
    let (code, out, err) = common::dart(&args);
    let s = srv.wait_with_output().unwrap();
    let summary = serde_json::from_slice(&s.stdout).unwrap_or_else(|e| {
        panic!(
            "server summary ({e}): {}{}",
            String::from_utf8_lossy(&s.stdout),
            String::from_utf8_lossy(&s.stderr)
        )
    });
    (
        code,
        format!("{out}{err}"),
        s.status.code().unwrap_or(-1),
        summary,
    )
}

/// The first divergence of `mp` from `single`, topic by topic.
fn assert_same(single: &Topics, mp: &Topics, what: &str) {
    let a: Vec<&String> = single.keys().collect();
    let b: Vec<&String> = mp.keys().collect();
    assert_eq!(a, b, "{what}: topics");
    for (t, s) in single {
        let m = &mp[t];
        for (i, (x, y)) in s.iter().zip(m).enumerate() {
            assert!(
                x == y,
                "{what}: publication {i} of `{t}` differs (tick {} vs {})",
                x.0,
                y.0
            );
        }
        assert_eq!(s.len(), m.len(), "{what}: publications of `{t}`");
    }
}

/// Both runs of a mission: the multi-process log by topic, the server's summary of
/// that session and the log's time base.
fn mission(scenario: &str, graph: &str, seconds: &str) -> (Topics, serde_json::Value, u64) {
    mission_with(scenario, &[], graph, seconds)
}

fn mission_with(
    scenario: &str,
    server_args: &[&str],
    graph: &str,
    seconds: &str,
) -> (Topics, serde_json::Value, u64) {
    let dir = common::tmp("hil-launch", &format!("{scenario}{}", server_args.len()));
    let _ = std::fs::create_dir_all(&dir);
    let single = dir.join("single.mcap");
    let mp = dir.join("mp.mcap");
    let common_args = ["--lockstep", "--seed", "1", "--duration", seconds];
    let mut run = vec!["run", graph];
    run.extend(common_args);
    run.extend(["--record", single.to_str().unwrap()]);
    let (code, err, s_code, s_single) = session(scenario, server_args, &run);
    assert_eq!(code, 0, "dart run --sim: {err}");
    let mut launch = vec!["launch", graph];
    launch.extend(common_args);
    launch.extend(["--record", mp.to_str().unwrap()]);
    let (code, err, s_code_mp, s_mp) = session(scenario, server_args, &launch);
    assert_eq!(code, 0, "dart launch --sim: {err}");
    // the processes of the run, the HIL link in the one that holds the pose and the
    // mixer link
    assert!(
        err.contains("the HIL link in process `nav`"),
        "dart launch --sim: {err}"
    );
    assert!(err.contains("started process `vision`"), "{err}");
    assert!(err.contains("started process `log`"), "{err}");
    assert_eq!(s_code, s_code_mp, "the server's verdicts");
    // the server ran the same mission against both
    assert_eq!(s_single["windows"], s_mp["windows"]);
    for k in [
        "completed",
        "gates_crossed",
        "sigma_truth_cm",
        "sigma_estimate_cm",
        "estimator_rms_error_cm",
        "sim_seconds",
        "samples",
    ] {
        assert_eq!(s_single["mission"][k], s_mp["mission"][k], "mission `{k}`");
    }
    let single = Log::read_file(single.to_str().unwrap()).unwrap();
    let single = by_topic(&single, single.base_hz);
    let mp_log = Log::read_file(mp.to_str().unwrap()).unwrap();
    let mp = by_topic(&mp_log, mp_log.base_hz);
    assert_same(&single, &mp, &format!("{graph} multi-process"));
    let _ = std::fs::remove_dir_all(&dir);
    (mp, s_mp, mp_log.base_hz)
}

/// The gate mission to its end: the server ends the session 3 s after the mission
/// reports complete (a stop the bridge process hands to every process).
#[test]
fn launch_gates_against_the_sim_server_equals_the_single_process_run() {
    let (mp, summary, base) = mission("gates", "dart2_drone", "60");
    // the mission completed, and the device outputs crossed the link into `nav`
    assert_eq!(summary["mission"]["completed"], true, "{summary}");
    assert!(mp["vio.pose"].len() > 40 * 200, "{}", mp["vio.pose"].len());
    assert!(!mp["detector.detections"].is_empty());
    assert!(!mp["link.rx"].is_empty() && !mp["link_tx.frame"].is_empty());
    // the run ended where the server ended it, short of the 60 s asked for
    let last = mp["vio.pose"].last().unwrap().0;
    assert!(last < 55 * base, "last pose at tick {last}");
}

/// The DART-1.2 line mission of chapter 4 to its end (the drone flies sim_dart1.ron's
/// hover thrust): it completes through HIL, single-process and multi-process alike.
#[test]
fn launch_line_mission_completes_and_equals_the_single_process_run() {
    let (mp, summary, base) = mission("line", "dart12_drone", "90");
    assert_eq!(summary["mission"]["completed"], true, "{summary}");
    // the line flown level: the altitude tracks its set-point within a centimetre
    let sy = summary["mission"]["sigma_truth_cm"]["y"].as_f64().unwrap();
    assert!(sy < 1.0, "altitude error {sy} cm");
    assert!(mp["imu.imu"].len() > 60 * 200, "{}", mp["imu.imu"].len());
    assert!(!mp["detector.detections"].is_empty());
    let last = mp["imu.imu"].last().unwrap().0;
    assert!(last < 80 * base, "last IMU sample at tick {last}");
}

/// Rendered frames would reach the drone's detector in `vision` from the bridge `nav`:
/// a placement the bridge cannot keep exact, refused with what to change.
#[test]
fn launch_refuses_a_placement_that_reads_the_link_outside_the_bridge() {
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let mut srv = Command::new(BIN)
        .args([
            "sim-server",
            "--once",
            "--timeout",
            "2",
            "--vision",
            "rendered",
        ])
        .args(["--bind", &addr])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    let (code, _, err) = common::dart(&[
        "launch",
        "dart2_drone",
        "--lockstep",
        "--duration",
        "2",
        "--sim",
        &addr,
    ]);
    // told Bye, the server ends the session without waiting for its 2 s timeout
    let t = std::time::Instant::now();
    let _ = srv.wait();
    assert!(
        t.elapsed().as_secs_f64() < 2.0,
        "the server waited {:?}",
        t.elapsed()
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains(
            "`detector` reads `camera.frame`, fed over the HIL link, but runs in process \
             `vision`, the link in `nav`: place it in `nav`"
        ),
        "{err}"
    );
}

/// Through a lossy link (the server drops 10 % of what it sends, reorders 5 %,
/// duplicates 2 %): the bridge asks again for what is lost, the logs stay equal.
#[test]
fn launch_through_10_percent_loss_equals_the_single_process_run() {
    let (mp, summary, _) = mission_with(
        "gates",
        &["--net-faults", "loss=0.1,reorder=0.05,dup=0.02"],
        "dart2_drone",
        "6",
    );
    let link = &summary["link"];
    let lost = link["fault_lost"].as_u64().unwrap();
    let sent = link["datagrams_sent"].as_u64().unwrap() + lost;
    assert!(lost * 20 > sent && lost * 6 < sent, "{lost} of {sent} lost");
    assert!(link["retransmitted"].as_u64().unwrap() > 0);
    assert!(mp["vio.pose"].len() > 6 * 190, "{}", mp["vio.pose"].len());
}

/// `dart launch dart2_drone --sim ADDR` in real time (no `--lockstep`): the processes
/// nav, vision and log against a real-time `dart sim-server`, the HIL link's threads in
/// `nav` (docs/hil.md "The multi-process drone stack"). The server's clock starts with
/// the drone's (its first sample), not at the handshake seconds earlier: the drone
/// flies the gate mission (gate 0 crossed in 15 s, position held within centimetres),
/// and the recorded log's replay agrees with the run's own verdict (a loaded machine
/// may miss deadlines: the test never asks that it did not).
#[test]
fn launch_in_real_time_flies_and_its_replay_agrees_with_the_verdict() {
    let dir = common::tmp("hil-launch", "rt");
    let _ = std::fs::create_dir_all(&dir);
    let log = dir.join("rt.mcap");
    let l = log.to_str().unwrap();
    let (code, err, s_code, s) = session(
        "gates",
        &[],
        &[
            "launch",
            "dart2_drone",
            "--seed",
            "1",
            "--duration",
            "15",
            "--record",
            l,
        ],
    );
    assert_eq!(code, 0, "dart launch --sim: {err}");
    assert!(s_code == 0 || s_code == 1, "server: {s}");
    assert_eq!(s["realtime"], true, "{s}");
    assert!(err.contains("real time, 3 channels out, 3 in, the HIL link in process `nav`"));
    // the bridge's link line: samples both ways, none lost on loopback
    let line = err
        .lines()
        .find(|l| l.starts_with("HIL real time over UDP"))
        .unwrap_or_else(|| panic!("no HIL line:\n{err}"));
    assert!(line.contains("15.000 s;"), "{line}");
    assert!(!line.contains(" 0 received"), "{line}");
    // the mission flew: the server's tracking figures (truth against set-point) are
    // within 20 cm, and the pose it fed (the T265's, through the bridge and the
    // recorder: +y is up) shows the flight
    let m = &s["mission"];
    assert_eq!(m["sim_seconds"].as_f64().unwrap(), 15.0, "{m}");
    for axis in ["x", "y", "z"] {
        let sigma = m["sigma_truth_cm"][axis].as_f64().unwrap();
        assert!(sigma < 20.0, "{axis}: {sigma} cm\n{m}");
    }
    // the log holds what the network fed the bridge (sent on to the recorder)
    let rec = Log::read_file(l).unwrap();
    let poses: Vec<(u64, dart_framework::msg::Pose)> = common::series(&rec, "vio.pose");
    // it starts hovering at 1 m (hil_dart2.ron): it stays airborne, within 20 cm of
    // that height, and flies the course (-z) for more than 3 m
    let lowest = poses.iter().map(|p| p.1.p_fixed.y).fold(f64::MAX, f64::min);
    let highest = poses.iter().map(|p| p.1.p_fixed.y).fold(f64::MIN, f64::max);
    assert!(
        lowest > 0.8 && highest < 1.2,
        "height {lowest}..{highest} m"
    );
    let z0 = poses[0].1.p_fixed.z;
    let flown = poses.iter().map(|p| z0 - p.1.p_fixed.z).fold(0.0, f64::max);
    assert!(
        flown > 3.0,
        "flew {flown} m along the course in {} poses",
        poses.len()
    );
    let topics = by_topic(&rec, rec.base_hz);
    for t in [
        "vio.pose",
        "link.rx",
        "detector.detections",
        "control.command",
    ] {
        let n = topics.get(t).map_or(0, Vec::len);
        assert!(n > 0, "no `{t}` in the log: {:?}", topics.keys());
    }
    // the run's own verdict agrees with the replay of its log (the network-fed nodes
    // fed back, as for `dart run --sim`)
    let verdict = err
        .lines()
        .find_map(|l| l.strip_prefix("verdict: "))
        .unwrap_or_else(|| panic!("no verdict:\n{err}"));
    let (rcode, out, rerr) = common::dart(&["replay", l, "--sources", "vio,camera,link,detector"]);
    if verdict.starts_with("reproducible") || verdict.starts_with("outputs exact") {
        assert_eq!(rcode, 0, "{verdict}\n{out}{rerr}");
        assert!(out.contains("replay ok"), "{out}");
    } else {
        assert!(rcode == 0 || rcode == 1, "replay read the log: {out}{rerr}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A server stopped (SIGSTOP) during a real-time `dart launch --sim`: in `nav`, the
/// bridge, the pose goes stale and the controller holds, the telemetry goes stale and
/// the mode turns manual; after `--sim-timeout` the bridge ends the run with the
/// message of the single-process HIL, `nav` exits with status 4, and so the launcher
/// with 2 (a process failed at the end of the run).
#[test]
fn launch_in_real_time_against_a_stopped_server_fails_safe() {
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let srv = Command::new(BIN)
        .args(["sim-server", "--once", "--json", "--timeout", "2"])
        .args(["--scenario", "gates", "--bind", &addr])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    let mut launch = Command::new(BIN)
        .args(["launch", "dart2_drone", "--seed", "1", "--duration", "60"])
        .args(["--sim", &addr, "--sim-timeout", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // the launcher's stderr, line by line; once the processes are ready the flight
    // goes on for 5 s
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let pipe = launch.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        use std::io::BufRead;
        let mut all = String::new();
        for line in std::io::BufReader::new(pipe).lines().map_while(Result::ok) {
            let _ = tx.send(line.clone());
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    while let Ok(line) = rx.recv_timeout(std::time::Duration::from_secs(120)) {
        if line.contains("processes ready") {
            break;
        }
    }
    std::thread::sleep(std::time::Duration::from_secs(5));
    let sig = |s: &str| {
        let _ = Command::new("kill")
            .args([s, &srv.id().to_string()])
            .status();
    };
    sig("-STOP");
    let status = launch.wait().unwrap();
    sig("-CONT");
    let mut srv = srv;
    let _ = srv.wait();
    let err = reader.join().unwrap();
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(
        err.contains("process `nav` exited with status 4 at the end of the run"),
        "{err}"
    );
    assert!(err.contains("the simulator went silent at"), "{err}");
    assert!(
        err.contains("safe behaviours on the stale inputs")
            && err.contains("control.held_steps")
            && err.contains("mode.link_timeouts"),
        "{err}"
    );
}
