//! `exec::ipc` between real processes. Each test spawns children by re-executing this
//! test binary with `--exact child_process` and a role in `DART_IPC_TEST_ROLE` (so the
//! child runs this very build's code, no helper target and no path guessing), gives each
//! domain its own prefix (tests run in parallel), and asserts at the end that nothing of
//! the prefix is left in `/dev/shm` or under `/tmp/iceoryx2`.

use dart_framework::exec::ipc::{
    Child, Coordinator, DOCKER_DEFAULT_SHM, Domain, Down, Event, ExitReport, IpcError, Join,
    PREFIX_ENV, Progress, Qos, Up, Wire, Worker, ZeroCopySend, leftovers, service_name, wait_start,
    wait_stop,
};
use std::io::Write;
use std::process::Stdio;
use std::time::Duration;

const ROLE: &str = "DART_IPC_TEST_ROLE";
/// Generous bounds for a loaded 2-core machine: they end a broken test, they time nothing.
const LONG: Duration = Duration::from_secs(30);

/// A small test payload (derived).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("TestSample")]
#[repr(C)]
struct TestSample {
    tick: u64,
    value: f64,
}

/// A 660x660 8-bit frame (implemented by hand).
#[derive(Clone, Copy)]
#[repr(C)]
struct Frame {
    px: [u8; 660 * 660],
}
impl std::fmt::Debug for Frame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Frame")
    }
}
// SAFETY: a plain byte array, `#[repr(C)]`, no pointers; the same layout everywhere.
unsafe impl ZeroCopySend for Frame {
    unsafe fn type_name() -> &'static str {
        "TestFrame"
    }
}

// ---- the lockstep scenario shared by parent and children -----------------------------

/// Producer (worker 0): period 3 ticks, LET deadline 3; consumer (worker 1): period 5.
const P: u64 = 3;
const D: u64 = 3;
const C: u64 = 5;
/// How far the producer may run ahead of the consumer's progress.
const LEAD: u64 = 7;
const END: u64 = 60;
const GRAPH: u64 = 0x0dd5_eed0_c0ff_ee01;
const WIRE: &str = "src.y";

fn value(r: u64) -> f64 {
    (r * r + 7) as f64 * 0.5
}

fn fold(h: u64, t: u64, v: f64) -> u64 {
    (h ^ t ^ v.to_bits().rotate_left(17)).wrapping_mul(0x0000_0100_0000_01b3)
}

/// What a single process computes for the whole run: (producer digest, consumer
/// digest). The consumer released at `t` reads the latest sample published at a tick
/// `<= t`, i.e. of release `r = floor((t - D) / P) * P` (closed form, no buffer).
fn expected() -> (u64, u64) {
    let (mut hp, mut hc) = (0, 0);
    for t in 0..END {
        if t % P == 0 {
            hp = fold(hp, t, value(t));
        }
        if t % C == 0 {
            let v = if t >= D { value((t - D) / P * P) } else { -1.0 };
            hc = fold(hc, t, v);
        }
    }
    (hp, hc)
}

fn qos() -> Qos {
    // between two drains of the consumer the producer runs at most 2 LEAD + D ahead
    Qos::for_wire(P, &[2 * LEAD + D + C], 0)
}

/// The window of research/iceoryx2.md §3 refined by the consumer's releases: the first
/// consumer release that can see the producer's first release not yet run.
fn consumer_limit(producer_done: u64) -> u64 {
    if producer_done >= END {
        return END;
    }
    let r = producer_done.div_ceil(P) * P;
    (r + D).div_ceil(C) * C
}

/// Worker side of the scenario. `DART_IPC_DIE_AT`: exit 3 at that window;
/// `DART_IPC_TEST_HASH`: the graph hash this worker claims (default GRAPH).
fn worker() -> Result<i32, IpcError> {
    let hash = std::env::var("DART_IPC_TEST_HASH")
        .ok()
        .and_then(|s| u64::from_str_radix(&s, 16).ok())
        .unwrap_or(GRAPH);
    let (_domain, mut w) = Worker::from_env(hash)?;
    let die_at: Option<u64> = std::env::var("DART_IPC_DIE_AT")
        .ok()
        .and_then(|s| s.parse().ok());
    let wire = Wire::<TestSample>::open(w.node(), &service_name(GRAPH, WIRE)?, qos())?;
    let me = w.index();
    let mut publisher = (me == 0).then(|| wire.publisher()).transpose()?;
    let mut subscriber = (me == 1)
        .then(|| wire.subscriber(Join::AtStart))
        .transpose()?;
    let mut let_ring = std::collections::BTreeMap::new();
    w.ready()?;
    if wait_start(&mut w)?.is_none() {
        return Ok(0);
    }
    let (mut done, mut h, mut k) = (0u64, 0u64, 0u64);
    while done < END {
        let seen = w.bell();
        if w.poll()? == Some(Down::Stop) {
            return Ok(0);
        }
        let other = w.progress_of(1 - me)?.map_or(0, |p| p.done);
        let x = if me == 0 {
            END.min(other + LEAD)
        } else {
            consumer_limit(other)
        };
        if x <= done {
            w.wait(seen, LONG)?;
            continue;
        }
        if die_at == Some(k) {
            std::process::exit(3);
        }
        if let Some(s) = subscriber.as_mut() {
            while let Some(r) = s.receive()? {
                if r.lost > 0 {
                    eprintln!("consumer: {} samples lost", r.lost);
                    return Ok(4);
                }
                let_ring.insert(r.header().publish_tick, r.payload().value);
            }
        }
        for t in done..x {
            if let Some(p) = publisher.as_mut()
                && t % P == 0
            {
                let s = TestSample {
                    tick: t,
                    value: value(t),
                };
                p.publish(t + D, &s)?;
                h = fold(h, t, s.value);
            }
            if subscriber.is_some() && t % C == 0 {
                let v = let_ring.range(..=t).next_back().map_or(-1.0, |(_, v)| *v);
                h = fold(h, t, v);
            }
        }
        done = x;
        k += 1;
        let mut p = Progress::new(done);
        p.digest = h;
        p.publications = k;
        w.publish_progress(&p, &[1 - me])?;
    }
    w.send(Up::Done {
        index: me,
        tick: done,
        exact: true,
        summary: format!("{k} windows"),
    })?;
    wait_stop(&mut w)?;
    Ok(0)
}

/// Holds a node, a wire publisher and an event listener until stdin closes.
fn holder() -> Result<i32, IpcError> {
    let d = Domain::from_env()?;
    let node = d.node("holder")?;
    let wire = Wire::<TestSample>::create(&node, &service_name(GRAPH, "held")?, qos())?;
    let mut p = wire.publisher()?;
    p.publish(0, &TestSample::default())?;
    println!("DART-READY");
    let _ = std::io::stdout().flush();
    let mut s = String::new();
    while std::io::stdin().read_line(&mut s).is_ok_and(|n| n > 0) {}
    Ok(0)
}

/// Publishes `DART_IPC_N` samples on the parent's wire, then on the line `go` updates
/// its connections (history for late joiners); exits when stdin closes.
fn publisher() -> Result<i32, IpcError> {
    let d = Domain::from_env()?;
    let n: u64 = std::env::var("DART_IPC_N").map_or(0, |s| s.parse().unwrap_or(0));
    let q: usize = std::env::var("DART_IPC_BUFFER").map_or(0, |s| s.parse().unwrap_or(0));
    let node = d.node("publisher")?;
    let mut qos = Qos::for_wire(10, &[10], 0);
    qos.buffer = q;
    let wire = Wire::<TestSample>::open(&node, &service_name(GRAPH, "seq")?, qos)?;
    let mut p = wire.publisher()?;
    for i in 0..n {
        p.publish(
            10 * i,
            &TestSample {
                tick: i,
                value: i as f64,
            },
        )?;
    }
    println!("DART-READY");
    let _ = std::io::stdout().flush();
    let mut line = String::new();
    while std::io::stdin().read_line(&mut line).is_ok_and(|n| n > 0) {
        if line.trim() == "go" {
            p.update_connections()?;
            println!("DART-UPDATED");
            let _ = std::io::stdout().flush();
        }
        line.clear();
    }
    Ok(0)
}

#[test]
#[ignore = "the child process of the ipc tests (started by them with a role)"]
fn child_process() {
    let Ok(role) = std::env::var(ROLE) else {
        return;
    };
    let r = match role.as_str() {
        "worker" => worker(),
        "holder" => holder(),
        "publisher" => publisher(),
        r => Err(IpcError::Invalid(format!("unknown role {r}"))),
    };
    std::process::exit(match r {
        Ok(code) => code,
        Err(e) => {
            eprintln!("child {role}: error: {e}");
            2
        }
    });
}

// ---- the parent's helpers -----------------------------------------------------------------

fn child_cmd(role: &str) -> std::process::Command {
    let mut c = std::process::Command::new(std::env::current_exe().unwrap());
    c.args([
        "--exact",
        "child_process",
        "--ignored",
        "--nocapture",
        "--test-threads=1",
    ])
    .env(ROLE, role)
    .stdin(Stdio::null())
    .stdout(Stdio::null());
    c
}

/// A child with piped stdin/stdout in domain `d`.
fn spawn_piped(role: &str, d: &Domain, env: &[(&str, String)]) -> Child {
    let mut c = child_cmd(role);
    c.env(PREFIX_ENV, d.prefix())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped());
    for (k, v) in env {
        c.env(k, v);
    }
    Child::spawn(&mut c).unwrap()
}

/// Reads the child's stdout until `marker` (libtest prints its own text around it), at
/// most [`LONG`].
fn wait_for(c: &mut Child, marker: &str) {
    use std::io::Read;
    use std::os::fd::AsRawFd;
    let out = c.process().stdout.as_mut().unwrap();
    let end = std::time::Instant::now() + LONG;
    let mut seen = String::new();
    while !seen.contains(marker) {
        let left = end.saturating_duration_since(std::time::Instant::now());
        let mut p = libc::pollfd {
            fd: out.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        let r = unsafe { libc::poll(&mut p, 1, left.as_millis() as i32) };
        assert!(
            r > 0,
            "no {marker} from the child within {LONG:?}: {seen:?}"
        );
        let mut buf = [0u8; 4096];
        let n = out.read(&mut buf).unwrap();
        assert!(n > 0, "the child ended before {marker}: {seen:?}");
        seen.push_str(&String::from_utf8_lossy(&buf[..n]));
    }
}

fn say(c: &mut Child, line: &str) {
    let i = c.process().stdin.as_mut().unwrap();
    writeln!(i, "{line}").unwrap();
    i.flush().unwrap();
}

fn close_stdin(c: &mut Child) {
    drop(c.process().stdin.take());
}

/// Waits until the child `pid` has stopped (a signal takes effect at the process's next
/// entry into the kernel: without this, it may still answer a grant from user space).
fn stopped(pid: u32) {
    // SAFETY: waitid on our own child; WNOWAIT leaves it waitable for the real reaping.
    let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
    let r = unsafe {
        libc::waitid(
            libc::P_PID,
            pid as libc::id_t,
            &mut info,
            libc::WSTOPPED | libc::WNOWAIT,
        )
    };
    assert_eq!(r, 0, "waitid: {}", std::io::Error::last_os_error());
}

fn assert_clean(d: &Domain) {
    let left = d.leftovers();
    assert!(left.is_empty(), "left behind: {left:#?}");
    // the same check by the free function, for a domain already gone
    assert!(leftovers(d.prefix(), &d.root()).is_empty());
}

// ---- the tests ------------------------------------------------------------------------------

/// Runs the coordinator's side until both workers are done; returns their final
/// progress.
fn until_done(co: &mut Coordinator) -> Result<Vec<Progress>, String> {
    let mut done = [false; 2];
    while !done.iter().all(|&d| d) {
        match co.next(LONG).map_err(|e| e.to_string())? {
            Event::Up(Up::Done { index, tick, .. }) => {
                assert_eq!(tick, END);
                done[index] = true;
            }
            Event::Up(u) => return Err(format!("unexpected {u:?}")),
            Event::Exited { index, status, .. } => return Err(format!("{index} {status}")),
            Event::Timeout => return Err("timeout".into()),
        }
    }
    (0..2)
        .map(|i| {
            co.progress(i)
                .map_err(|e| e.to_string())?
                .ok_or("no progress".into())
        })
        .collect()
}

#[test]
fn lockstep_windows_across_processes_equal_the_single_process_result() {
    let d = Domain::create(&Domain::fresh_prefix()).unwrap();
    {
        let mut co = Coordinator::create(&d, GRAPH, 2).unwrap();
        // the launcher creates every data wire before any worker runs
        let _wire =
            Wire::<TestSample>::create(co.node(), &service_name(GRAPH, WIRE).unwrap(), qos())
                .unwrap();
        for _ in 0..2 {
            co.spawn(&mut child_cmd("worker")).unwrap();
        }
        co.wait_ready(LONG).unwrap();
        co.send(Down::Start { t0_ns: 0 }).unwrap();
        let p = until_done(&mut co).unwrap();
        let (hp, hc) = expected();
        assert_eq!((p[0].digest, p[1].digest), (hp, hc));
        // whatever the interleaving: the consumer is never more than D + C ahead of the
        // producer's progress, the producer never more than LEAD ahead of the consumer's,
        // so the producer needs at least END / (LEAD + D + C) windows
        assert!(
            p[0].publications >= END / (LEAD + D + C),
            "{}",
            p[0].publications
        );
        let ends = co.stop(LONG).unwrap();
        assert_eq!(ends, [ExitReport::Exited(0), ExitReport::Exited(0)]);
    }
    d.finish().unwrap();
    assert_clean(&d);
}

#[test]
fn a_worker_that_dies_is_reported_with_its_exit_status() {
    let d = Domain::create(&Domain::fresh_prefix()).unwrap();
    {
        let mut co = Coordinator::create(&d, GRAPH, 2).unwrap();
        let _wire =
            Wire::<TestSample>::create(co.node(), &service_name(GRAPH, WIRE).unwrap(), qos())
                .unwrap();
        co.spawn(&mut child_cmd("worker")).unwrap();
        co.spawn(child_cmd("worker").env("DART_IPC_DIE_AT", "2"))
            .unwrap();
        co.wait_ready(LONG).unwrap();
        co.send(Down::Start { t0_ns: 0 }).unwrap();
        let pid = co.workers()[1].pid();
        let e = until_done(&mut co).unwrap_err();
        assert_eq!(e, "1 exited with status 3");
        assert_eq!(co.exit_of(1), Some(ExitReport::Exited(3)));
        assert_eq!(co.workers()[1].pid(), pid);
        // worker 0 waits for the dead one: stopping it ends it cleanly
        let ends = co.stop(LONG).unwrap();
        assert_eq!(ends, [ExitReport::Exited(0), ExitReport::Exited(3)]);
    }
    // worker 1 left its node behind (exit without cleanup): finish removes it
    d.finish().unwrap();
    assert_clean(&d);
}

#[test]
fn a_killed_worker_is_seen_at_once_and_a_stopped_one_makes_no_progress() {
    let d = Domain::create(&Domain::fresh_prefix()).unwrap();
    {
        let mut co = Coordinator::create(&d, GRAPH, 2).unwrap();
        let _wire =
            Wire::<TestSample>::create(co.node(), &service_name(GRAPH, WIRE).unwrap(), qos())
                .unwrap();
        for _ in 0..2 {
            co.spawn(&mut child_cmd("worker")).unwrap();
        }
        co.wait_ready(LONG).unwrap();
        // a hang: SIGSTOP leaves the worker Alive to iceoryx2; nothing tells the
        // coordinator but the lack of progress
        co.workers()[1].signal(libc::SIGSTOP).unwrap();
        stopped(co.workers()[1].pid());
        co.send(Down::Start { t0_ns: 0 }).unwrap();
        let mut timeouts = 0;
        while timeouts < 3 {
            match co.next(Duration::from_millis(100)).unwrap() {
                Event::Timeout => timeouts += 1,
                e => panic!("expected nothing from a stopped consumer, got {e:?}"),
            }
        }
        // the producer ran to its lead and waits for the stopped consumer
        assert_eq!(co.progress(0).unwrap().map(|p| p.done), Some(LEAD));
        assert!(co.progress(1).unwrap().is_none());
        // kill -9 of the other one while the coordinator would wait for a whole minute
        co.workers()[0].signal(libc::SIGKILL).unwrap();
        let t = std::time::Instant::now();
        match co.next(Duration::from_secs(60)).unwrap() {
            Event::Exited {
                index: 0,
                status: ExitReport::Signaled(9),
                ..
            } => {}
            e => panic!("expected worker 0 killed by signal 9, got {e:?}"),
        }
        assert!(t.elapsed() < LONG);
        let e = co.workers()[1].kill().unwrap();
        assert_eq!(e, ExitReport::Signaled(libc::SIGKILL));
    }
    assert!(!d.leftovers().is_empty(), "the killed workers left files");
    d.finish().unwrap();
    assert_clean(&d);
}

#[test]
fn a_worker_of_another_graph_is_refused_at_ready() {
    let d = Domain::create(&Domain::fresh_prefix()).unwrap();
    {
        let mut co = Coordinator::create(&d, GRAPH ^ 1, 1).unwrap();
        let _wire =
            Wire::<TestSample>::create(co.node(), &service_name(GRAPH, WIRE).unwrap(), qos())
                .unwrap();
        // the worker claims GRAPH, the coordinator runs GRAPH ^ 1
        co.spawn(child_cmd("worker").env("DART_IPC_TEST_HASH", format!("{GRAPH:016x}")))
            .unwrap();
        match co.wait_ready(LONG) {
            Err(IpcError::Protocol(m)) => assert!(
                m.contains(&format!("runs graph {GRAPH:016x}"))
                    && m.contains(&format!("coordinator graph {:016x}", GRAPH ^ 1)),
                "{m}"
            ),
            r => panic!("expected a graph mismatch, got {r:?}"),
        }
        // dropping the coordinator kills the worker
    }
    d.finish().unwrap();
    assert_clean(&d);
}

#[test]
fn a_live_process_keeps_its_domain_and_a_killed_one_is_cleaned_up() {
    let prefix = Domain::fresh_prefix();
    let d = Domain::create(&prefix).unwrap();
    // a live holder: the domain is refused, naming the process
    let mut h = spawn_piped("holder", &d, &[]);
    wait_for(&mut h, "DART-READY");
    match Domain::create(&prefix) {
        Err(IpcError::DomainInUse { pid, node, .. }) => {
            assert_eq!(pid as u32, h.pid());
            assert_eq!(node, "holder");
        }
        r => panic!("expected the domain to be in use, got {r:?}"),
    }
    let msg = Domain::create(&prefix).unwrap_err().to_string();
    assert!(msg.contains(&format!("pid {}", h.pid())), "{msg}");
    // a clean exit: the domain is free again
    close_stdin(&mut h);
    assert_eq!(h.wait_timeout(LONG).unwrap(), Some(ExitReport::Exited(0)));
    let d = Domain::create(&prefix).unwrap();
    d.finish().unwrap();
    assert_clean(&d);

    // kill -9: the node, its service and its port stay behind until a clean-up
    let mut h = spawn_piped("holder", &d, &[]);
    wait_for(&mut h, "DART-READY");
    assert_eq!(h.kill().unwrap(), ExitReport::Signaled(libc::SIGKILL));
    let stale = d.leftovers();
    assert!(
        stale.iter().any(|p| p.starts_with("/dev/shm"))
            && stale
                .iter()
                .any(|p| p.to_string_lossy().contains("node_monitor")),
        "{stale:#?}"
    );
    // start-up clean-up of the same prefix removes the dead node's resources
    let d = Domain::create(&prefix).unwrap();
    d.finish().unwrap();
    assert_clean(&d);
}

#[test]
fn a_full_buffer_drops_the_oldest_and_the_gap_is_reported() {
    let d = Domain::create(&Domain::fresh_prefix()).unwrap();
    {
        let node = d.node("reader").unwrap();
        // producer every 10 ticks, consumer every 40: 4 per span + 1 = 5 samples
        let q = Qos::for_wire(10, &[40], 0);
        assert_eq!(q.buffer, 5);
        let wire =
            Wire::<TestSample>::create(&node, &service_name(GRAPH, "seq").unwrap(), q).unwrap();
        let mut sub = wire.subscriber(Join::AtStart).unwrap();
        // the consumer is late: 12 samples arrive before it reads
        let mut p = spawn_piped(
            "publisher",
            &d,
            &[("DART_IPC_N", "12".into()), ("DART_IPC_BUFFER", "5".into())],
        );
        wait_for(&mut p, "DART-READY");
        let mut got = Vec::new();
        while let Some(r) = sub.receive().unwrap() {
            got.push((
                r.header().seq,
                r.header().publish_tick,
                r.payload().tick,
                r.lost,
            ));
        }
        // the 5 newest survive; the first one says 7 were lost before it
        assert_eq!(
            got,
            [
                (7, 70, 7, 7),
                (8, 80, 8, 0),
                (9, 90, 9, 0),
                (10, 100, 10, 0),
                (11, 110, 11, 0)
            ]
        );
        assert_eq!((sub.lost(), sub.gaps()), (7, 1));
        close_stdin(&mut p);
        assert_eq!(p.wait_timeout(LONG).unwrap(), Some(ExitReport::Exited(0)));
    }
    d.finish().unwrap();
    assert_clean(&d);
}

#[test]
fn a_late_joiner_gets_the_last_sample_at_the_publishers_update() {
    let d = Domain::create(&Domain::fresh_prefix()).unwrap();
    {
        let node = d.node("late").unwrap();
        let q = Qos::for_wire(10, &[10], 0);
        let wire =
            Wire::<TestSample>::create(&node, &service_name(GRAPH, "seq").unwrap(), q).unwrap();
        let mut p = spawn_piped(
            "publisher",
            &d,
            &[
                ("DART_IPC_N", "3".into()),
                ("DART_IPC_BUFFER", q.buffer.to_string()),
            ],
        );
        wait_for(&mut p, "DART-READY");
        let mut sub = wire.subscriber(Join::Late).unwrap();
        // history is handed over only at the publisher's next send or update
        assert!(sub.receive().unwrap().is_none());
        say(&mut p, "go");
        wait_for(&mut p, "DART-UPDATED");
        let r = sub.receive().unwrap().expect("the history sample");
        assert_eq!(
            (r.header().seq, r.header().publish_tick, r.lost),
            (2, 20, 0)
        );
        assert_eq!(r.payload().tick, 2);
        drop(r);
        assert!(sub.receive().unwrap().is_none());
        assert_eq!(sub.lost(), 0);
        close_stdin(&mut p);
        assert_eq!(p.wait_timeout(LONG).unwrap(), Some(ExitReport::Exited(0)));
    }
    d.finish().unwrap();
    assert_clean(&d);
}

#[test]
fn shared_memory_of_a_frame_wire_is_accounted_for() {
    let d = Domain::create(&Domain::fresh_prefix()).unwrap();
    assert_eq!(d.shm_usage().files, 0);
    {
        let node = d.node("camera").unwrap();
        // a 30 Hz camera (220 ticks at 6600 Hz) read by a 200 Hz block (33 ticks)
        let q = Qos::for_wire(220, &[33], 0);
        assert_eq!(q.buffer, 2);
        assert_eq!(q.segment_samples(), 1 + 2 + 2 + 2); // 1 x (2 + 2) + history 1 + loans 2
        let wire =
            Wire::<Frame>::create(&node, &service_name(GRAPH, "camera.frame").unwrap(), q).unwrap();
        let before = d.shm_usage();
        let mut p = wire.publisher().unwrap();
        let u = d.shm_usage();
        let seg = (q.segment_samples() * std::mem::size_of::<Frame>()) as u64;
        let grown = u.bytes - before.bytes;
        assert!(
            grown >= seg && grown < seg + 64 * 1024,
            "segment {grown} B for {seg} B of samples"
        );
        assert!(u.check(DOCKER_DEFAULT_SHM).is_ok());
        let e = u.check(1 << 20).unwrap_err().to_string();
        assert!(e.contains("--shm-size"), "{e}");
        // the segment is sparse: pages are allocated when a sample is first written
        assert!(u.allocated < seg / 4, "{u}");
        let f = Frame { px: [7; 660 * 660] };
        p.publish(0, &f).unwrap();
        let after = d.shm_usage();
        assert!(
            // (one page of the frame may share an allocated page with the header)
            after.allocated - u.allocated + 4096 >= std::mem::size_of::<Frame>() as u64,
            "{u} -> {after}"
        );
    }
    d.finish().unwrap();
    assert_eq!(d.shm_usage().files, 0);
    assert_clean(&d);
}

#[test]
fn queue_depth_covers_every_span_between_two_drains() {
    // the thesis's rates at 6600 Hz: 200 Hz (33 ticks) read by 20 Hz (330 ticks)
    assert_eq!(Qos::for_wire(33, &[330], 0).buffer, 11);
    // a lockstep window longer than the consumer's period
    assert_eq!(Qos::for_wire(33, &[150], 300).buffer, 11);
    // one sample per drain at most
    assert_eq!(Qos::for_wire(220, &[33], 0).buffer, 2);
    assert_eq!(Qos::for_wire(33, &[33, 150], 0).max_subscribers, 2);
    // brute force: the most releases of a period-p producer in any span [a, a + s)
    // never exceeds buffer - 1, and reaches it
    for p in 1..12u64 {
        for s in 1..40u64 {
            let q = Qos::for_wire(p, &[s], 0);
            let most = (0..p)
                .map(|a| (a..a + s).filter(|t| t % p == 0).count())
                .max()
                .unwrap();
            assert_eq!(most + 1, q.buffer, "p {p}, span {s}");
        }
    }
}

#[test]
fn names_and_prefixes_are_checked() {
    assert_eq!(
        service_name(0xab, "planner.setpoint").unwrap().as_str(),
        "dart/00000000000000ab/planner.setpoint"
    );
    for bad in ["", "_", "dart", "da_rt_", "dart x_", "dart/x_"] {
        assert!(Domain::join(bad).is_err(), "{bad:?}");
    }
    assert!(Domain::join("dart-1-2-3_").is_ok());
    let (a, b) = (Domain::fresh_prefix(), Domain::fresh_prefix());
    assert_ne!(a, b);
    assert!(!a.starts_with(&b) && !b.starts_with(&a));
}
