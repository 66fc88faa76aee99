//! `dart launch` and `dart node` on real processes (docs/multiprocess.md): the built-in
//! missions placed in `sim`, `nav`, `vision` and `log`, in lockstep (the log equals the
//! single-process one byte for byte) and in real time (the verdict agrees with the
//! replay), killed and stopped processes, clean start and stop. Every run has its own
//! iceoryx2 domain (`--domain`), and every test checks that nothing of it is left in
//! /dev/shm or /tmp/iceoryx2.

mod common;
use common::{dart, dart_env, series, tmp};

/// A domain prefix of this test process, unique per call.
fn domain(tag: &str) -> String {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    format!("mpt-{}-{tag}-{n}_", std::process::id())
}

/// Every file of domain `prefix` in /dev/shm and under /tmp/iceoryx2 (recursively).
fn leftovers(prefix: &str) -> Vec<String> {
    fn walk(dir: &std::path::Path, prefix: &str, out: &mut Vec<String>) {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        for e in rd.flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with(prefix) {
                out.push(p.display().to_string());
            }
            if p.is_dir() {
                walk(&p, prefix, out);
            }
        }
    }
    let mut out = Vec::new();
    walk(std::path::Path::new("/dev/shm"), prefix, &mut out);
    walk(std::path::Path::new("/tmp/iceoryx2"), prefix, &mut out);
    out
}

fn assert_clean(prefix: &str) {
    let left = leftovers(prefix);
    assert!(left.is_empty(), "left behind by {prefix}: {left:#?}");
}

/// `dart launch G --lockstep --record` and `dart run G --lockstep --record` of the same
/// graph and seed write the same bytes, and `dart replay` accepts the launcher's log.
fn lockstep_log_equals_single_process(graph: &str, duration: &str, seed: &str) -> String {
    let (multi, single) = (
        tmp("multiprocess", &format!("{graph}-{seed}-multi.mcap")),
        tmp("multiprocess", &format!("{graph}-{seed}-single.mcap")),
    );
    let (m, s) = (multi.to_str().unwrap(), single.to_str().unwrap());
    let dom = domain("lockstep");
    let common = ["--lockstep", "--duration", duration, "--seed", seed];
    let mut args = vec!["launch", graph, "--record", m, "--domain", &dom];
    args.extend_from_slice(&common);
    let (code, _, launched) = dart(&args);
    assert_eq!(code, 0, "{launched}");
    assert!(
        launched.contains("4 processes ready: nav, sim, vision, log"),
        "{launched}"
    );
    assert_clean(&dom);
    let mut args = vec!["run", graph, "--record", s];
    args.extend_from_slice(&common);
    let (code, _, err) = dart(&args);
    assert_eq!(code, 0, "{err}");
    let (a, b) = (std::fs::read(m).unwrap(), std::fs::read(s).unwrap());
    assert!(a.len() > 100_000, "{} bytes", a.len());
    assert!(
        a == b,
        "{graph}: the logs differ ({} and {} bytes)",
        a.len(),
        b.len()
    );
    let (code, out, err) = dart(&["replay", m]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("replay ok"), "{out}");
    // the launcher's publication count and digest are those of the single-process run
    // (its log: every publication before the end tick), the same again without the
    // recorder (3 processes, other windows)
    let log = dart_framework::record::Log::read_file(s).unwrap();
    let digest = log.messages.iter().fold(0u64, |d, msg| {
        let mut b = (msg.topic as u64).to_le_bytes().to_vec();
        b.extend_from_slice(&msg.tick.to_le_bytes());
        b.extend_from_slice(&msg.bytes);
        d.wrapping_add(dart_framework::msg::fnv1a(&b))
    });
    let expected = (log.messages.len() as u64, digest);
    assert_eq!(summary_figures(&launched), expected, "{launched}");
    let dom = domain("lockstep-norec");
    let mut args = vec!["launch", graph, "--domain", &dom];
    args.extend_from_slice(&common);
    let (code, _, again) = dart(&args);
    assert_eq!(code, 0, "{again}");
    assert!(again.contains("3 processes ready"), "{again}");
    assert_clean(&dom);
    assert_eq!(summary_figures(&again), expected, "{again}");
    let _ = std::fs::remove_file(m);
    let _ = std::fs::remove_file(s);
    launched
}

/// The publication count and digest of `dart launch --lockstep`'s last line.
fn summary_figures(err: &str) -> (u64, u64) {
    let line = err
        .lines()
        .find(|l| l.contains(" publications, digest "))
        .unwrap_or_else(|| panic!("no summary line: {err}"));
    let words: Vec<&str> = line.split_whitespace().collect();
    let at = words.iter().position(|w| *w == "publications,").unwrap();
    (
        words[at - 1].parse().unwrap(),
        u64::from_str_radix(words[at + 2], 16).unwrap(),
    )
}

#[test]
fn the_gate_mission_in_four_processes_records_the_single_process_log() {
    // the whole mission: it ends with the planner's stop request ("mission complete")
    let err = lockstep_log_equals_single_process("dart2_gates", "60", "3");
    assert!(err.contains("(mission complete)"), "{err}");
}

#[test]
fn the_line_mission_in_four_processes_records_the_single_process_log() {
    lockstep_log_equals_single_process("dart12_scf_mf_3dof", "20", "0");
}

#[test]
fn a_process_the_graph_lacks_is_refused_with_its_processes() {
    let (code, _, err) = dart(&["node", "dart2_gates", "--process", "camera", "--lockstep"]);
    assert_eq!(code, 2);
    assert!(
        err.contains(
            "graph `dart2_gates` has no process `camera`; its processes: nav, sim, vision"
        ),
        "{err}"
    );
    // the recorder exists only when the run records
    let (code, _, err) = dart(&["node", "dart2_gates", "--process", "log", "--lockstep"]);
    assert_eq!(code, 2);
    assert!(err.contains("it is the recorder"), "{err}");
}

#[test]
fn a_node_without_its_launcher_says_how_to_start_it() {
    let (code, _, err) = dart_env(
        &["node", "dart2_gates", "--process", "nav", "--lockstep"],
        &[("DART_IPC_WORKER", None), ("DART_IPC_PREFIX", None)],
    );
    assert_eq!(code, 2);
    assert!(
        err.contains("start it with `dart launch dart2_gates`"),
        "{err}"
    );
}

/// How a worker is made to fail.
#[derive(Clone, Copy)]
enum Fault {
    /// `kill -9`: the launcher sees it through its pidfd.
    Kill,
    /// `kill -STOP`: alive, but silent; the launcher's heartbeat timeout kills it.
    Stop,
}

/// Launches the simulated gate mission in real time (4 s, the mission switched on at
/// 1.5 s) with `--fault kill:VICTIM@2.5` (SIGKILL) or `hang:VICTIM@2.5` (SIGSTOP) and
/// `--json`; returns the launcher's exit status and stderr, the log's path (None when the
/// recorder was the victim) and the fault's JSON report. Every file of the run's domain
/// is gone afterwards.
fn launch_and_fail(
    victim: &str,
    fault: Fault,
) -> (i32, String, Option<std::path::PathBuf>, serde_json::Value) {
    let tag = match fault {
        Fault::Kill => "kill",
        Fault::Stop => "hang",
    };
    let log = tmp("multiprocess", &format!("{tag}-{victim}.mcap"));
    let dom = domain(&format!("{tag}-{victim}"));
    let f = format!("{tag}:{victim}@2.5");
    let (code, out, err) = dart(&[
        "launch",
        "dart2_gates",
        "--duration",
        "4",
        "--rt-priority",
        "10",
        "--param",
        "pilot.mission_at=1.5",
        "--domain",
        &dom,
        "--record",
        log.to_str().unwrap(),
        "--fault",
        &f,
        "--json",
    ]);
    assert_clean(&dom);
    let v: serde_json::Value =
        serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}\n{err}"));
    let faults = v["faults"].as_array().expect("faults");
    assert_eq!(faults.len(), 1, "{v:#}");
    let r = faults[0].clone();
    assert_eq!(r["kind"], f.split('@').next().unwrap(), "{r:#}");
    assert_eq!(r["at_s"], 2.5);
    // the signal went at 2.5 s of the run (a loaded machine may be late by a few ms)
    let inj = r["injected_at_s"].as_f64().unwrap();
    assert!((2.5..2.9).contains(&inj), "{r:#}");
    (code, err, (victim != "log").then_some(log), r)
}

/// The launcher's JSON says what the stack did: the action, detected by whom, and when.
fn assert_reported(r: &serde_json::Value, action: &str, by: &str, within: (f64, f64)) {
    assert_eq!(r["outcome"], "failed safe", "{r:#}");
    let actions: Vec<&str> = r["actions"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|a| a.as_str())
        .collect();
    assert!(actions.iter().any(|a| a.starts_with(action)), "{r:#}");
    assert!(r["detected_by"].as_str().unwrap().starts_with(by), "{r:#}");
    let t = r["detected_at_s"].as_f64().unwrap();
    assert!((within.0..within.1).contains(&t), "detected at {t}: {r:#}");
    let dev = r["max_deviation_cm"].as_f64().unwrap();
    assert!(dev.is_finite() && dev >= 0.0, "{r:#}");
}

/// The time, in seconds after the start, at which the launcher says `victim` was lost.
fn loss_time(err: &str, victim: &str) -> f64 {
    let l = err
        .lines()
        .find(|l| {
            l.starts_with(&format!("process `{victim}` (pid ")) && l.contains(" after the start")
        })
        .unwrap_or_else(|| panic!("no loss of `{victim}` reported:\n{err}"));
    let head = l.split(" s after the start").next().unwrap();
    head.rsplit(' ').next().unwrap().parse().unwrap()
}

/// Ticks per period of a block releasing at `hz`.
fn period(log: &dart_framework::record::Log, hz: u64) -> u64 {
    assert_eq!(log.base_hz % hz, 0);
    log.base_hz / hz
}

/// `nav` gone (its `comm.rc` stops): the mixer hands back to the pilot and sounds the
/// buzzer, no later than its timeout (0.2 s) after the last cyber-pilot frame plus one
/// release and its deadline, and stays so.
fn assert_mixer_fails_safe(log: &std::path::Path) {
    use dart_framework::msg::{MixerStatus, RcChannels};
    let log = dart_framework::record::Log::read_file(log.to_str().unwrap()).unwrap();
    let rc = series::<RcChannels>(&log, "comm.rc");
    let status = series::<MixerStatus>(&log, "mixer.status");
    let last_rc = rc.last().expect("the cyber-pilot sent frames").0;
    assert!(
        status.iter().any(|(t, s)| *t < last_rc && s.auto_active),
        "the cyber-pilot flew before the fault"
    );
    let timeout = (0.2 * log.base_hz as f64).ceil() as u64;
    let bound = last_rc + timeout + 2 * period(&log, 44);
    let (first, _) = status
        .iter()
        .find(|(t, s)| *t > last_rc && s.failsafe && s.buzzer && !s.auto_active)
        .expect("a failsafe status after the cyber-pilot's last frame");
    assert!(
        *first <= bound,
        "failsafe at tick {first}, last frame at {last_rc}, bound {bound}"
    );
    let after: Vec<_> = status.iter().filter(|(t, _)| t >= first).collect();
    assert!(
        after.len() > 10,
        "the mixer went on: {} statuses",
        after.len()
    );
    assert!(
        after
            .iter()
            .all(|(_, s)| s.failsafe && s.buzzer && !s.auto_active)
    );
}

#[test]
fn a_killed_nav_process_hands_the_drone_back_to_the_pilot_with_the_buzzer() {
    let (code, err, log, r) = launch_and_fail("nav", Fault::Kill);
    // an injected loss is the run's purpose: exit 0, and the report says what followed
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        r["launcher_detected_by"],
        "launcher: the process's pidfd (it ended)"
    );
    assert_reported(&r, "mixer failsafe (pilot, buzzer)", "mixer", (2.0, 3.5));
    assert!(err.contains("was killed by signal 9 (SIGKILL)"), "{err}");
    // seen at once (pidfd), not at the end of the 4 s run
    let t = loss_time(&err, "nav");
    assert!((2.0..3.5).contains(&t), "{t} s\n{err}");
    assert!(
        err.contains("process `log`:"),
        "the recording went on:\n{err}"
    );
    assert_mixer_fails_safe(&log.unwrap());
}

#[test]
fn a_stopped_nav_process_is_killed_as_hung_and_the_drone_goes_back_to_the_pilot() {
    let (code, err, log, r) = launch_and_fail("nav", Fault::Stop);
    assert_eq!(code, 0, "{err}");
    assert!(
        r["launcher_detected_by"]
            .as_str()
            .unwrap()
            .starts_with("launcher: no heartbeat for 1.0 s"),
        "{r:#}"
    );
    // the stack does not wait for the launcher's timeout: the mixer's is 0.2 s
    assert_reported(&r, "mixer failsafe (pilot, buzzer)", "mixer", (2.0, 3.5));
    assert!(
        err.contains("hung (no heartbeat for 1.0 s) and was killed"),
        "{err}"
    );
    // stopped at 2.5 s, no heartbeat for 1 s: killed a little after 3.5 s
    let t = loss_time(&err, "nav");
    assert!((3.0..4.5).contains(&t), "{t} s\n{err}");
    assert_mixer_fails_safe(&log.unwrap());
}

#[test]
fn a_killed_sim_process_makes_the_controller_hold() {
    use dart_framework::msg::{AttitudeCommand, Pose};
    let (code, err, log, r) = launch_and_fail("sim", Fault::Kill);
    assert_eq!(code, 0, "{err}");
    assert_reported(&r, "hold", "control", (2.0, 3.5));
    assert!(err.contains("process `sim` (pid "), "{err}");
    let t = loss_time(&err, "sim");
    assert!((2.0..3.5).contains(&t), "{t} s\n{err}");
    let log = dart_framework::record::Log::read_file(log.unwrap().to_str().unwrap()).unwrap();
    let pose = series::<Pose>(&log, "t265.pose");
    let cmd = series::<AttitudeCommand>(&log, "control.command");
    let last_pose = pose.last().unwrap().0;
    let moving = |c: &AttitudeCommand| c.roll != 0.0 || c.pitch != 0.0 || c.yaw_rate != 0.0;
    assert!(
        cmd.iter().any(|(t, c)| *t < last_pose && moving(c)),
        "flew before"
    );
    // stale two t265 periods after its last pose, seen at the next control release,
    // published one control period later at the latest
    let bound = last_pose + 2 * period(&log, 200) + 2 * period(&log, 22);
    let late: Vec<_> = cmd.iter().filter(|(t, _)| *t > bound).collect();
    assert!(late.len() > 5, "control went on: {} commands", late.len());
    assert!(
        late.iter().all(|(_, c)| !moving(c)),
        "holds after {bound}: {late:?}"
    );
}

#[test]
fn a_killed_vision_process_suspends_the_mission() {
    use dart_framework::msg::{GateTarget, MarkerDetections, Phase};
    let (code, err, log, r) = launch_and_fail("vision", Fault::Kill);
    assert_eq!(code, 0, "{err}");
    assert_reported(&r, "mission suspended", "planner", (2.0, 3.5));
    let t = loss_time(&err, "vision");
    assert!((2.0..3.5).contains(&t), "{t} s\n{err}");
    let log = dart_framework::record::Log::read_file(log.unwrap().to_str().unwrap()).unwrap();
    let markers = series::<MarkerDetections>(&log, "camera.markers");
    let target = series::<GateTarget>(&log, "planner.target");
    let last = markers.last().unwrap().0;
    assert!(
        target
            .iter()
            .any(|(t, g)| *t < last && g.phase != Phase::Off.code()),
        "the mission ran before"
    );
    let bound = last + 2 * period(&log, 30) + 2 * period(&log, 200);
    let late: Vec<_> = target.iter().filter(|(t, _)| *t > bound).collect();
    assert!(late.len() > 10, "the planner went on: {}", late.len());
    assert!(
        late.iter().all(|(_, g)| g.phase == Phase::Off.code()),
        "suspended after {bound}"
    );
}

#[test]
fn a_killed_recorder_leaves_the_flight_going() {
    let (code, err, _, r) = launch_and_fail("log", Fault::Kill);
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        r["outcome"], "the flight went on; the recording ended",
        "{r:#}"
    );
    let t = loss_time(&err, "log");
    assert!((2.0..3.5).contains(&t), "{t} s\n{err}");
    // every flying process ran to the end and gave its verdict
    for p in ["nav", "sim", "vision"] {
        assert!(err.contains(&format!("process `{p}`: ")), "{p}:\n{err}");
    }
}

/// Real time across processes: one start time, non-blocking cross-process reads; the
/// log gathers every process's publications, and the launcher's verdict agrees with
/// the replay (a run called reproducible or exact replays bit for bit; a loaded
/// machine may make it neither, then the replay must still read the log and run).
#[test]
fn a_real_time_run_across_processes_records_a_log_whose_replay_agrees_with_the_verdict() {
    use dart_framework::record::Log;
    for attempt in 0..2 {
        let log = tmp("multiprocess", &format!("rt-{attempt}.mcap"));
        let l = log.to_str().unwrap();
        let dom = domain("rt");
        let (code, _, err) = dart(&[
            "launch",
            "dart2_gates",
            "--duration",
            "1.5",
            "--rt-priority",
            "10",
            "--record",
            l,
            "--domain",
            &dom,
        ]);
        assert_eq!(code, 0, "{err}");
        assert_clean(&dom);
        for p in ["nav", "sim", "vision"] {
            assert!(err.contains(&format!("process `{p}`: ")), "{p}:\n{err}");
        }
        let verdict = err
            .lines()
            .find_map(|l| l.strip_prefix("verdict: "))
            .unwrap_or_else(|| panic!("no verdict:\n{err}"));
        // publications of every process, up to the end
        assert_every_process_recorded_to_the_end(&Log::read_file(l).unwrap());
        let replayed = replay_agrees_with(verdict, l);
        let _ = std::fs::remove_file(&log);
        let Err(rcode) = replayed else { return };
        eprintln!("attempt {attempt}: {verdict}; replay exit {rcode}\n{err}");
    }
    eprintln!("machine too loaded: no run met its deadlines; equality not asserted");
}

type Ready = (
    std::process::Child,
    std::io::Lines<std::io::BufReader<std::process::ChildStderr>>,
    Vec<(String, i32)>,
    String,
);

/// A real-time `dart launch GRAPH --duration S` on domain `dom`, its stderr read up to
/// "processes ready": (the launcher, the rest of its stderr, the started processes'
/// (name, pid), the lines read).
fn launch_until_ready(graph: &str, duration: &str, dom: &str) -> Ready {
    use std::io::BufRead;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dart"))
        .args([
            "launch",
            graph,
            "--duration",
            duration,
            "--rt-priority",
            "0",
        ])
        .args(["--domain", dom])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(child.stderr.take().unwrap()).lines();
    let (mut pids, mut seen) = (Vec::new(), String::new());
    for l in lines.by_ref() {
        let l = l.unwrap();
        seen.push_str(&l);
        seen.push('\n');
        if let Some(rest) = l.strip_prefix("started process `") {
            let (name, pid) = rest.split_once("` (pid ").unwrap();
            pids.push((name.to_string(), pid.trim_end_matches(')').parse().unwrap()));
        }
        if l.contains("processes ready") {
            break;
        }
    }
    (child, lines, pids, seen)
}

/// A domain in use by a live run is refused; once that run's launcher is killed (its
/// nodes die with it: PR_SET_PDEATHSIG) what it left in /dev/shm and /tmp/iceoryx2 is
/// removed by the next launch of the domain, which runs and leaves nothing.
#[test]
fn a_live_domain_is_refused_and_a_crashed_one_is_cleaned_up_by_the_next_launch() {
    let dom = domain("reuse");
    let (mut first, _lines, pids, _) = launch_until_ready("dart12_scf_mf_3dof", "30", &dom);
    let pids: Vec<i32> = pids.into_iter().map(|(_, pid)| pid).collect();
    assert_eq!(pids.len(), 3, "nav, sim, vision");
    let (code, _, err) = dart(&[
        "launch",
        "dart12_scf_mf_3dof",
        "--lockstep",
        "--domain",
        &dom,
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains(&format!(
            "iceoryx2 domain `{dom}` is in use by a live process"
        )),
        "{err}"
    );
    first.kill().unwrap();
    first.wait().unwrap();
    for pid in pids {
        // the nodes die with their launcher; reaped by init
        let gone = (0..200).any(|_| {
            std::thread::sleep(std::time::Duration::from_millis(20));
            // SAFETY: signal 0 only checks that the process exists.
            let exists = unsafe { libc::kill(pid, 0) } == 0;
            !exists
                || std::fs::read_to_string(format!("/proc/{pid}/stat"))
                    .is_ok_and(|s| s.split(' ').nth(2) == Some("Z"))
        });
        assert!(gone, "node {pid} outlived its launcher");
    }
    assert!(!leftovers(&dom).is_empty(), "a crash leaves files behind");
    let (code, _, err) = dart(&[
        "launch",
        "dart12_scf_mf_3dof",
        "--lockstep",
        "--duration",
        "1",
        "--domain",
        &dom,
    ]);
    assert_eq!(code, 0, "{err}");
    assert_clean(&dom);
}

/// Ctrl-C at the terminal (SIGINT to the whole process group) ends a real-time run
/// cleanly: the nodes ignore it, the launcher ends every process at the next tick, the
/// log is finished with the end reason `interrupted`, and nothing is left.
#[test]
fn ctrl_c_ends_a_real_time_run_in_every_process_and_finishes_the_log() {
    use std::io::BufRead;
    use std::os::unix::process::CommandExt;
    let log = tmp("multiprocess", "interrupted.mcap");
    let dom = domain("int");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dart"))
        .args([
            "launch",
            "dart2_gates",
            "--duration",
            "30",
            "--rt-priority",
            "0",
        ])
        .args(["--domain", &dom, "--record", log.to_str().unwrap()])
        .process_group(0)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(child.stderr.take().unwrap()).lines();
    let mut err = String::new();
    for l in lines.by_ref() {
        let l = l.unwrap();
        err.push_str(&l);
        err.push('\n');
        if l.contains("processes ready") {
            break;
        }
    }
    // one second of lead, then a second of flight
    std::thread::sleep(std::time::Duration::from_millis(2000));
    // SAFETY: kill(2) on the process group our child leads.
    assert_eq!(unsafe { libc::kill(-(child.id() as i32), libc::SIGINT) }, 0);
    for l in lines {
        err.push_str(&l.unwrap());
        err.push('\n');
    }
    let code = child.wait().unwrap().code().unwrap_or(-1);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("interrupted at "), "{err}");
    assert!(err.contains("verdict: "), "{err}");
    assert_clean(&dom);
    let parsed = dart_framework::record::Log::read_file(log.to_str().unwrap()).unwrap();
    assert_eq!(parsed.end_reason, "interrupted");
    assert!(parsed.stopped);
    // stopped during the flight, far from the 30 s duration
    let secs = parsed.end_tick as f64 / parsed.base_hz as f64;
    assert!((0.5..10.0).contains(&secs), "ended at {secs} s");
    let _ = std::fs::remove_file(&log);
}

/// Bad options of `dart launch` are input errors (exit 2) before any process starts.
#[test]
fn bad_launch_options_are_refused_before_any_process_starts() {
    let dir = tmp("multiprocess", "");
    let dir = dir.to_str().unwrap();
    for (args, says) in [
        (
            vec!["--hang-timeout=-1"],
            "--hang-timeout -1 must be a positive number",
        ),
        (
            vec!["--domain", "bad/x_"],
            "iceoryx2 domain prefix `bad/x_`",
        ),
        (vec!["--record", dir], "is a directory"),
        (vec!["--duration", "0"], "--duration 0"),
    ] {
        let mut all = vec!["launch", "dart2_gates"];
        all.extend_from_slice(&args);
        let (code, _, err) = dart(&all);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!err.contains("started process"), "{args:?}: {err}");
    }
}

/// The logs `--record-each DIR` wrote for the processes of dart2_gates, merged by
/// `dart log merge` into `out`.
fn merge_each(dir: &std::path::Path, out: &std::path::Path) {
    let inputs: Vec<String> = ["nav", "sim", "vision"]
        .iter()
        .map(|p| dir.join(format!("{p}.mcap")).display().to_string())
        .collect();
    // no recorder process: no log of it
    assert!(!dir.join("log.mcap").exists());
    let mut args = vec!["log", "merge"];
    args.extend(inputs.iter().map(String::as_str));
    args.extend(["-o", out.to_str().unwrap()]);
    let (code, o, e) = dart(&args);
    assert_eq!(code, 0, "{o}{e}");
}

/// The publications of a log as (topic name, tick, CDR bytes), in log order.
fn publications(log: &dart_framework::record::Log) -> Vec<(&str, u64, &[u8])> {
    log.messages
        .iter()
        .map(|m| (log.topics[m.topic].as_str(), m.tick, m.bytes.as_slice()))
        .collect()
}

#[test]
fn each_process_records_its_own_log_and_the_merge_is_the_single_process_log() {
    use dart_framework::record::Log;
    let dir = tmp("multiprocess", "each-lockstep");
    let _ = std::fs::remove_dir_all(&dir);
    let merged = tmp("multiprocess", "each-lockstep-merged.mcap");
    let single = tmp("multiprocess", "each-lockstep-single.mcap");
    let dom = domain("each");
    let common = ["--lockstep", "--duration", "60", "--seed", "3"];
    let mut args = vec!["launch", "dart2_gates", "--domain", &dom, "--record-each"];
    args.push(dir.to_str().unwrap());
    args.extend_from_slice(&common);
    let (code, _, err) = dart(&args);
    assert_eq!(code, 0, "{err}");
    // three processes: no recorder
    assert!(err.contains("3 processes ready: nav, sim, vision"), "{err}");
    assert!(err.contains("(mission complete)"), "{err}");
    assert!(err.contains("dart log merge"), "{err}");
    assert_clean(&dom);
    merge_each(&dir, &merged);
    let mut args = vec!["run", "dart2_gates", "--record", single.to_str().unwrap()];
    args.extend_from_slice(&common);
    let (code, _, err) = dart(&args);
    assert_eq!(code, 0, "{err}");
    let (m, s) = (
        Log::read_file(merged.to_str().unwrap()).unwrap(),
        Log::read_file(single.to_str().unwrap()).unwrap(),
    );
    assert_eq!(m.graph_text, s.graph_text);
    assert_eq!((m.seed, m.base_hz), (s.seed, s.base_hz));
    assert_eq!(
        (m.end_tick, &m.end_reason, m.stopped),
        (s.end_tick, &s.end_reason, s.stopped)
    );
    assert!(
        s.stopped && s.end_reason.contains("mission complete"),
        "{}",
        s.end_reason
    );
    let (pm, ps) = (publications(&m), publications(&s));
    assert!(ps.len() > 10_000, "{} publications", ps.len());
    assert_eq!(pm.len(), ps.len(), "as many publications");
    if let Some(i) = (0..ps.len()).find(|&i| pm[i] != ps[i]) {
        panic!(
            "publication {i} differs: merged {:?} @ {}, single {:?} @ {}",
            pm[i].0, pm[i].1, ps[i].0, ps[i].1
        );
    }
    let (code, out, err) = dart(&["replay", merged.to_str().unwrap()]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("replay ok"), "{out}");
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(&merged);
    let _ = std::fs::remove_file(&single);
}

#[test]
fn each_process_records_its_own_log_in_real_time_and_the_merge_replays_as_the_verdict_says() {
    for attempt in 0..2 {
        let dir = tmp("multiprocess", &format!("each-rt-{attempt}"));
        let _ = std::fs::remove_dir_all(&dir);
        let merged = tmp("multiprocess", &format!("each-rt-{attempt}.mcap"));
        let dom = domain("each-rt");
        let (code, _, err) = dart(&[
            "launch",
            "dart2_gates",
            "--duration",
            "1.5",
            "--rt-priority",
            "10",
            "--record-each",
            dir.to_str().unwrap(),
            "--domain",
            &dom,
        ]);
        assert_eq!(code, 0, "{err}");
        assert_clean(&dom);
        let verdict = err
            .lines()
            .find_map(|l| l.strip_prefix("verdict: "))
            .unwrap_or_else(|| panic!("no verdict:\n{err}"))
            .to_string();
        merge_each(&dir, &merged);
        // every process's wires are in the merged log, up to the end
        assert_every_process_recorded_to_the_end(
            &dart_framework::record::Log::read_file(merged.to_str().unwrap()).unwrap(),
        );
        let replayed = replay_agrees_with(&verdict, merged.to_str().unwrap());
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::remove_file(&merged);
        let Err(rcode) = replayed else { return };
        eprintln!("attempt {attempt}: {verdict}; replay exit {rcode}\n{err}");
    }
    eprintln!("machine too loaded: no run met its deadlines; equality not asserted");
}

/// The wires of every process of the 1.5 s real-time gate mission are in the log, in
/// tick order, up to at least 1.3 s (any channel id of a name counts).
fn assert_every_process_recorded_to_the_end(log: &dart_framework::record::Log) {
    for topic in [
        "t265.pose",
        "control.command",
        "camera.markers",
        "mixer.status",
    ] {
        let ids: Vec<usize> = (0..log.topics.len())
            .filter(|&i| log.topics[i] == topic)
            .collect();
        let ticks: Vec<u64> = log
            .messages
            .iter()
            .filter(|m| ids.contains(&m.topic))
            .map(|m| m.tick)
            .collect();
        assert!(
            ticks.windows(2).all(|w| w[0] < w[1]),
            "{topic} in tick order"
        );
        let last = *ticks.last().unwrap_or(&0);
        assert!(
            last * 10 > log.base_hz * 13,
            "{topic} recorded up to {last} of 1.5 s"
        );
    }
}

/// Replays a real-time run's log. A run whose verdict says it is reproducible must
/// replay bit for bit (Ok); otherwise the replay must still read the log, and its exit
/// code is returned (Err) for the caller's retry.
fn replay_agrees_with(verdict: &str, log: &str) -> Result<(), i32> {
    let (rcode, out, rerr) = dart(&["replay", log]);
    if verdict.starts_with("reproducible") || verdict.starts_with("outputs exact") {
        assert_eq!(rcode, 0, "{verdict}\n{out}{rerr}");
        assert!(out.contains("replay ok"), "{out}");
        return Ok(());
    }
    assert!(rcode == 0 || rcode == 1, "replay read the log: {out}{rerr}");
    Err(rcode)
}

/// Starts `dart ARGS` with stderr into `err` (read after it ends).
fn start(args: &[&str], err: &std::path::Path) -> std::process::Child {
    std::process::Command::new(env!("CARGO_BIN_EXE_dart"))
        .args(args)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(err).unwrap())
        .spawn()
        .unwrap()
}

#[test]
fn nodes_started_by_hand_in_any_order_join_their_coordinator_and_run_the_same_bits() {
    let dom = domain("hand");
    let multi = tmp("multiprocess", "hand-multi.mcap");
    let single = tmp("multiprocess", "hand-single.mcap");
    let m = multi.to_str().unwrap();
    let common = [
        "--lockstep",
        "--duration",
        "60",
        "--seed",
        "3",
        "--record",
        m,
    ];
    let node = |p: &str| {
        let mut v = vec![
            "node",
            "dart2_gates",
            "--process",
            p,
            "--domain",
            dom.as_str(),
        ];
        v.extend_from_slice(&common);
        let e = tmp("multiprocess", &format!("hand-{p}.err"));
        (start(&v, &e), e)
    };
    let ms = std::time::Duration::from_millis;
    // one node before the coordinator (it waits for it), the others after, with delays
    let mut nodes = vec![(String::from("vision"), node("vision"))];
    std::thread::sleep(ms(700));
    let mut args = vec![
        "launch",
        "dart2_gates",
        "--domain",
        dom.as_str(),
        "--attach",
    ];
    args.extend_from_slice(&common);
    let launcher_err = tmp("multiprocess", "hand-launcher.err");
    let mut launcher = start(&args, &launcher_err);
    for (p, delay) in [("log", 300), ("sim", 100), ("nav", 600)] {
        std::thread::sleep(ms(delay));
        nodes.push((p.to_string(), node(p)));
    }
    let code = launcher.wait().unwrap().code().unwrap_or(-1);
    let err = std::fs::read_to_string(&launcher_err).unwrap();
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("waiting for 4 processes in domain"), "{err}");
    for p in ["nav", "sim", "vision", "log"] {
        assert!(
            err.contains(&format!("process `{p}` (pid ")),
            "{p} joined:\n{err}"
        );
    }
    assert!(err.contains("(mission complete)"), "{err}");
    for (p, (mut c, e)) in nodes {
        let status = c.wait().unwrap();
        let text = std::fs::read_to_string(&e).unwrap_or_default();
        assert!(status.success(), "node {p}: {status}\n{text}");
        if p == "vision" {
            assert!(text.contains("waiting for the coordinator"), "{text}");
        }
    }
    assert_clean(&dom);
    let (code, _, err) = dart(&[
        "run",
        "dart2_gates",
        "--lockstep",
        "--duration",
        "60",
        "--seed",
        "3",
        "--record",
        single.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        std::fs::read(&multi).unwrap() == std::fs::read(&single).unwrap(),
        "the logs differ"
    );
    let _ = std::fs::remove_file(&multi);
    let _ = std::fs::remove_file(&single);
}

/// An unplanned death: a real `kill -9` from outside the launcher, at a time nobody
/// planned (after the start, while the processes run), ends `dart launch` with status 4
/// and a message naming the process and the signal; nothing of the run is left.
#[test]
fn a_process_killed_from_outside_makes_the_launcher_exit_4_naming_it() {
    let dom = domain("outside");
    let (mut child, lines, pids, seen) = launch_until_ready("dart2_gates", "4", &dom);
    let sim = pids.iter().find(|(name, _)| name == "sim").map(|p| p.1);
    let sim = sim.unwrap_or_else(|| panic!("no sim process: {seen}"));
    // some time into the run (it starts 1 s after "ready"), not at a tick anyone chose
    std::thread::sleep(std::time::Duration::from_millis(1700));
    // SAFETY: SIGKILL to the sim node this launcher started (still its child: alive).
    assert_eq!(unsafe { libc::kill(sim, libc::SIGKILL) }, 0);
    let rest: Vec<String> = lines.map(|l| l.unwrap()).collect();
    let status = child.wait().unwrap();
    let err = rest.join("\n");
    assert_eq!(status.code(), Some(4), "{seen}{err}");
    assert!(
        err.contains(&format!(
            "process `sim` (pid {sim}) was killed by signal 9 (SIGKILL)"
        )),
        "{err}"
    );
    assert_clean(&dom);
}

/// A hand-started node has no parent-death signal: it watches its coordinator (the pid
/// in the domain's marker, a pidfd). The coordinator killed in the middle of a lockstep
/// run (one node frozen, so that the run cannot end first): the other nodes, waiting
/// for a window, stop with status 4 and say that the coordinator died.
#[test]
fn hand_started_nodes_stop_when_their_coordinator_dies_during_the_run() {
    let dom = domain("orphan");
    let common = ["--lockstep", "--duration", "60", "--seed", "3"];
    let mut args = vec![
        "launch",
        "dart2_gates",
        "--domain",
        dom.as_str(),
        "--attach",
    ];
    args.extend_from_slice(&common);
    let launcher_err = tmp("multiprocess", "orphan-launcher.err");
    let mut launcher = start(&args, &launcher_err);
    let mut nodes = Vec::new();
    for p in ["nav", "sim", "vision"] {
        let mut v = vec![
            "node",
            "dart2_gates",
            "--process",
            p,
            "--domain",
            dom.as_str(),
        ];
        v.extend_from_slice(&common);
        let e = tmp("multiprocess", &format!("orphan-{p}.err"));
        nodes.push((p, start(&v, &e), e));
    }
    let t = std::time::Instant::now();
    while !std::fs::read_to_string(&launcher_err)
        .unwrap()
        .contains("processes ready")
    {
        assert!(t.elapsed().as_secs() < 120, "the nodes never got ready");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    // SAFETY: signals to processes this test started and has not reaped.
    unsafe {
        assert_eq!(libc::kill(nodes[1].1.id() as i32, libc::SIGSTOP), 0);
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    for (p, c, e) in &mut nodes {
        assert!(
            c.try_wait().unwrap().is_none(),
            "node {p} ended before the coordinator was killed: {}",
            std::fs::read_to_string(e).unwrap_or_default()
        );
    }
    let coordinator = launcher.id();
    launcher.kill().unwrap();
    launcher.wait().unwrap();
    for (p, c, e) in &mut nodes {
        if *p == "sim" {
            c.kill().unwrap();
            c.wait().unwrap();
            continue;
        }
        let t = std::time::Instant::now();
        let status = loop {
            if let Some(s) = c.try_wait().unwrap() {
                break s;
            }
            assert!(
                t.elapsed().as_secs() < 20,
                "node {p} outlived its coordinator"
            );
            std::thread::sleep(std::time::Duration::from_millis(10));
        };
        let text = std::fs::read_to_string(&*e).unwrap_or_default();
        assert_eq!(status.code(), Some(4), "node {p}: {text}");
        assert!(
            text.contains(&format!("the coordinator (pid {coordinator}) died")),
            "node {p}: {text}"
        );
    }
    // what the dead coordinator left is removed by the next run of the domain
    let (code, _, err) = dart(&[
        "launch",
        "dart12_scf_mf_3dof",
        "--lockstep",
        "--duration",
        "1",
        "--domain",
        &dom,
    ]);
    assert_eq!(code, 0, "{err}");
    assert_clean(&dom);
}
