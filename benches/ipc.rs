//! One hop of a message (issue 11): through the in-process LET ring (two threads), through
//! iceoryx2 shared memory to another process (`exec::ipc::Wire`, the real-time path: the
//! reader polls, no wake-up; and woken by an event, as a blocking reader would be), and
//! through UDP on loopback (blocking `recv`, the kernel wakes the reader), for the three
//! payloads that cross processes in the gate mission: `Pose` (T265 / estimator, 112
//! bytes), `MarkerDetections` (the detector's output, 528 bytes) and a 660x660
//! `GrayFrame` (the rendered camera frame, 435,616 bytes; UDP: 7 datagrams).
//!
//! Each sample is a round trip to an echo (a thread for the ring, a process otherwise)
//! that copies what it received into a new publication (ring: into a slot, then a
//! publish; iceoryx2: from the received sample into a new loan; UDP: into a buffer and
//! back), so one hop is half of it. Criterion times the round trips (it reports means);
//! the p50 / p99 of every round trip it made, and the hop (half), are printed in a table
//! at the end, with the iceoryx2 : UDP ratio of the p99s per payload (target for the
//! frame: at most 1/3).
//!
//! The echo processes are this bench binary again, started with `DART_IPC_BENCH_ROLE`.
//!
//! `cargo bench --bench ipc -- --quick`

use criterion::Criterion;
use dart_framework::exec::ipc::iceoryx2::port::listener::Listener;
use dart_framework::exec::ipc::iceoryx2::port::notifier::Notifier;
use dart_framework::exec::ipc::iceoryx2::prelude::{Node, ServiceName, ipc};
use dart_framework::exec::ipc::{
    Child, Domain, Join, PREFIX_ENV, Payload, Qos, Wire, WirePublisher, WireSubscriber,
    service_name,
};
use dart_framework::exec::let_ring::{LetRing, MAX_STAMP, Pick};
use dart_framework::msg::{GrayFrame, MarkerDetections, Message, Pose, Slot};
use std::net::UdpSocket;
use std::os::fd::AsRawFd;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const ROLE: &str = "DART_IPC_BENCH_ROLE";
const PEER: &str = "DART_IPC_BENCH_PEER";
const DATAGRAM: usize = 65_000;
const STOP_TICK: u64 = u64::MAX;
const TIMEOUT: Duration = Duration::from_secs(10);

/// A message type of the bench.
trait BenchMsg: Message + Payload + Default + Send + Sync {
    const KEY: &'static str;
}
impl BenchMsg for Pose {
    const KEY: &'static str = "pose";
}
impl BenchMsg for MarkerDetections {
    const KEY: &'static str = "markers";
}
impl BenchMsg for GrayFrame {
    const KEY: &'static str = "frame";
}

/// Spins politely: a hint, and the CPU to others now and then (a loaded machine).
fn spin(n: &mut u32) {
    *n += 1;
    if n.is_multiple_of(64) {
        std::thread::yield_now();
    } else {
        std::hint::spin_loop();
    }
}

// ---- the in-process LET ring ---------------------------------------------------------------

/// A round trip through two LET rings between this thread and an echo thread, both
/// polling (the executor's readers find a sample at their release, no wake-up).
struct RingPeer<T: BenchMsg> {
    ping: Arc<LetRing>,
    pong: Arc<LetRing>,
    out: Box<Slot<T>>,
    stop: Arc<AtomicBool>,
    echo: Option<std::thread::JoinHandle<()>>,
    seq: u64,
}

/// The latest stamp of `ring`, if it is beyond `after`.
fn newer(ring: &LetRing, after: u64) -> Option<u64> {
    match ring.pin(MAX_STAMP) {
        Pick::Found(p) => p.slot().tick().filter(|&t| t > after),
        Pick::Nothing | Pick::Evicted => None,
    }
}

impl<T: BenchMsg> RingPeer<T> {
    fn start() -> Self {
        let ping = Arc::new(LetRing::new(4, Slot::<T>::boxed));
        let pong = Arc::new(LetRing::new(4, Slot::<T>::boxed));
        let stop = Arc::new(AtomicBool::new(false));
        let (pi, po, st) = (ping.clone(), pong.clone(), stop.clone());
        let echo = std::thread::Builder::new()
            .stack_size(8 << 20)
            .spawn(move || {
                let mut copy: Box<Slot<T>> = Box::default();
                let (mut last, mut n) = (0u64, 0u32);
                while !st.load(Ordering::Relaxed) {
                    let Pick::Found(p) = pi.pin(MAX_STAMP) else {
                        spin(&mut n);
                        continue;
                    };
                    let Some(t) = p.slot().tick().filter(|&t| t > last) else {
                        drop(p);
                        spin(&mut n);
                        continue;
                    };
                    copy.value = p.slot().as_any().downcast_ref::<Slot<T>>().unwrap().value;
                    drop(p);
                    last = t;
                    assert!(po.publish(t, &*copy), "the echo's ring is full");
                }
            })
            .expect("echo thread");
        Self {
            ping,
            pong,
            out: Box::default(),
            stop,
            echo: Some(echo),
            seq: 1,
        }
    }

    fn round_trip(&mut self) {
        let t = self.seq;
        self.seq += 1;
        assert!(self.ping.publish(t, &*self.out), "the ring is full");
        let end = Instant::now() + TIMEOUT;
        let mut n = 0;
        while newer(&self.pong, t - 1).is_none() {
            assert!(Instant::now() < end, "no answer from the echo thread");
            spin(&mut n);
        }
    }
}

impl<T: BenchMsg> Drop for RingPeer<T> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.echo.take() {
            h.join().expect("echo thread");
        }
    }
}

// ---- iceoryx2 ---------------------------------------------------------------------------

/// One direction: the event that rings when a sample is on a wire.
fn bell(node: &Node<ipc::Service>, name: &str) -> (Notifier<ipc::Service>, Listener<ipc::Service>) {
    let ev = node
        .service_builder(&ServiceName::new(name).expect("name"))
        .event()
        .open_or_create()
        .expect("event service");
    (
        ev.notifier_builder().create().expect("notifier"),
        ev.listener_builder().create().expect("listener"),
    )
}

fn wire<T: Payload>(node: &Node<ipc::Service>, name: &str, create: bool) -> Wire<T> {
    let q = Qos::for_wire(1, &[1], 1);
    let n = service_name(0, name).expect("name");
    if create {
        Wire::create(node, &n, q).expect("wire")
    } else {
        Wire::open(node, &n, q).expect("wire")
    }
}

/// Waits for the next sample: polling (`l` = None) or woken by the event.
fn wait_one<T: Payload>(
    sub: &mut WireSubscriber<T>,
    l: Option<&Listener<ipc::Service>>,
    mut f: impl FnMut(u64, &T),
) {
    let end = Instant::now() + TIMEOUT;
    let mut n = 0;
    loop {
        if let Some(r) = sub.receive().expect("receive") {
            assert_eq!(r.lost, 0, "a sample was lost");
            f(r.header().publish_tick, r.payload());
            return;
        }
        assert!(Instant::now() < end, "no answer from the echo process");
        match l {
            Some(l) => {
                l.timed_wait(|_| {}, Duration::from_millis(20))
                    .expect("wait");
            }
            None => spin(&mut n),
        }
    }
}

fn iox_echo<T: BenchMsg>(woken: bool) {
    let d = Domain::from_env().expect("domain");
    let node = d.node("echo").expect("node");
    let ping = wire::<T>(&node, "ping", false);
    let pong = wire::<T>(&node, "pong", false);
    let mut sub = ping.subscriber(Join::AtStart).expect("sub");
    let mut publ = pong.publisher().expect("pub");
    let (_, ping_l) = bell(&node, "bench/ping");
    let (pong_n, _) = bell(&node, "bench/pong");
    publ.update_connections().expect("connect");
    // hello: the parent waits for it before timing
    publ.publish(0, &T::default()).expect("hello");
    pong_n.notify().expect("notify");
    let l = woken.then_some(&ping_l);
    loop {
        let mut stop = false;
        wait_one(&mut sub, l, |tick, v| {
            stop = tick == STOP_TICK;
            if !stop {
                publ.publish(tick, v).expect("echo");
            }
        });
        if stop {
            return;
        }
        if woken {
            pong_n.notify().expect("notify");
        }
    }
}

struct IoxPeer<T: Payload> {
    publ: WirePublisher<T>,
    sub: WireSubscriber<T>,
    ping_n: Notifier<ipc::Service>,
    pong_l: Listener<ipc::Service>,
    woken: bool,
    child: Child,
    seq: u64,
    _wires: (Wire<T>, Wire<T>),
    _node: Node<ipc::Service>,
}

impl<T: BenchMsg> IoxPeer<T> {
    fn start(d: &Domain, woken: bool) -> Self {
        let node = d.node("bench").expect("node");
        let ping = wire::<T>(&node, "ping", true);
        let pong = wire::<T>(&node, "pong", true);
        let publ = ping.publisher().expect("pub");
        let mut sub = pong.subscriber(Join::AtStart).expect("sub");
        let (ping_n, _) = bell(&node, "bench/ping");
        let (_, pong_l) = bell(&node, "bench/pong");
        let mode = if woken { "event" } else { "poll" };
        let child = Child::spawn(
            std::process::Command::new(std::env::current_exe().expect("exe"))
                .env(ROLE, format!("iox-{mode}-{}", T::KEY))
                .env(PREFIX_ENV, d.prefix()),
        )
        .expect("spawn");
        wait_one(&mut sub, Some(&pong_l), |_, _| {});
        Self {
            publ,
            sub,
            ping_n,
            pong_l,
            woken,
            child,
            seq: 1,
            _wires: (ping, pong),
            _node: node,
        }
    }

    fn round_trip(&mut self, v: &T) {
        let t = self.seq;
        self.seq += 1;
        self.publ.publish(t, v).expect("ping");
        if self.woken {
            self.ping_n.notify().expect("notify");
        }
        let mut back = 0;
        let l = self.woken.then_some(&self.pong_l);
        wait_one(&mut self.sub, l, |tick, _| back = tick);
        assert_eq!(back, t);
    }

    fn stop(mut self, v: &T) {
        self.publ.publish(STOP_TICK, v).expect("stop");
        self.ping_n.notify().expect("notify");
        let s = self.child.wait_timeout(TIMEOUT).expect("wait");
        assert!(s.is_some_and(|s| s.success()), "echo process: {s:?}");
    }
}

// ---- UDP ----------------------------------------------------------------------------------

fn socket() -> UdpSocket {
    let s = UdpSocket::bind("127.0.0.1:0").expect("bind");
    // a frame is 435,616 bytes in flight: make room for it in the kernel queues
    let size: libc::c_int = 8 << 20;
    for opt in [libc::SO_RCVBUFFORCE, libc::SO_SNDBUFFORCE] {
        // SAFETY: setsockopt with a valid socket and a c_int option value.
        unsafe {
            libc::setsockopt(
                s.as_raw_fd(),
                libc::SOL_SOCKET,
                opt,
                (&size as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            );
        }
    }
    s.set_read_timeout(Some(TIMEOUT)).expect("timeout");
    s
}

fn send_all(s: &UdpSocket, buf: &[u8]) {
    for c in buf.chunks(DATAGRAM) {
        s.send(c).expect("send");
    }
}

fn recv_all(s: &UdpSocket, buf: &mut [u8]) {
    let mut got = 0;
    while got < buf.len() {
        got += s.recv(&mut buf[got..]).expect("recv (lost datagram?)");
    }
}

fn udp_echo() {
    let peer = std::env::var(PEER).expect("peer");
    let size: usize = std::env::var("DART_IPC_BENCH_SIZE")
        .expect("size")
        .parse()
        .expect("size");
    let s = socket();
    s.connect(&peer).expect("connect");
    s.send(b"hello").expect("hello");
    let mut buf = vec![0u8; size];
    loop {
        recv_all(&s, &mut buf);
        if buf[0] == 0xff {
            return;
        }
        send_all(&s, &buf);
    }
}

struct UdpPeer {
    s: UdpSocket,
    buf: Vec<u8>,
    child: Child,
}

impl UdpPeer {
    fn start(size: usize) -> Self {
        let s = socket();
        let child = Child::spawn(
            std::process::Command::new(std::env::current_exe().expect("exe"))
                .env(ROLE, "udp")
                .env(PEER, s.local_addr().expect("addr").to_string())
                .env("DART_IPC_BENCH_SIZE", size.to_string()),
        )
        .expect("spawn");
        let mut hello = [0u8; 16];
        let (_, from) = s.recv_from(&mut hello).expect("hello");
        s.connect(from).expect("connect");
        Self {
            s,
            buf: vec![0u8; size],
            child,
        }
    }

    fn round_trip(&mut self, out: &[u8]) {
        send_all(&self.s, out);
        recv_all(&self.s, &mut self.buf);
    }

    fn stop(mut self) {
        let mut stop = vec![0u8; self.buf.len()];
        stop[0] = 0xff;
        send_all(&self.s, &stop);
        let s = self.child.wait_timeout(TIMEOUT).expect("wait");
        assert!(s.is_some_and(|s| s.success()), "echo process: {s:?}");
    }
}

// ---- the benchmark ----------------------------------------------------------------------

/// Times `iters` round trips one by one into `all`; returns the total.
fn timed(iters: u64, all: &mut Vec<u64>, mut rt: impl FnMut()) -> Duration {
    let mut total = Duration::ZERO;
    for _ in 0..iters {
        let t = Instant::now();
        rt();
        let e = t.elapsed();
        all.push(e.as_nanos() as u64);
        total += e;
    }
    total
}

/// (p50, p99) of the round trips, µs.
fn quantiles(all: &mut [u64]) -> (f64, f64) {
    all.sort_unstable();
    let q = |p: f64| all[((all.len() - 1) as f64 * p).round() as usize] as f64 / 1e3;
    (q(0.5), q(0.99))
}

/// One row of the summary.
struct Row {
    payload: &'static str,
    transport: &'static str,
    trips: usize,
    p50: f64,
    p99: f64,
}

fn payload<T: BenchMsg>(c: &mut Criterion, rows: &mut Vec<Row>) {
    let label = T::NAME;
    let size = std::mem::size_of::<T>();
    let mut g = c.benchmark_group(format!("round trip {label} ({size} B)"));
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    let mut row = |transport, all: &mut Vec<u64>| {
        let (p50, p99) = quantiles(all);
        rows.push(Row {
            payload: T::NAME,
            transport,
            trips: all.len(),
            p50,
            p99,
        });
    };

    let mut ring = RingPeer::<T>::start();
    let mut all = Vec::new();
    g.bench_function("LET ring (2 threads, polling)", |b| {
        b.iter_custom(|n| timed(n, &mut all, || ring.round_trip()))
    });
    drop(ring);
    row("LET ring, 2 threads, polling", &mut all);

    let fill: Box<T> = Box::default();
    for woken in [false, true] {
        let d = Domain::create(&Domain::fresh_prefix()).expect("domain");
        let mut peer = IoxPeer::<T>::start(&d, woken);
        let mut all = Vec::new();
        let name = if woken {
            "iceoryx2 (event wake-up)"
        } else {
            "iceoryx2 (polling)"
        };
        g.bench_function(name, |b| {
            b.iter_custom(|n| timed(n, &mut all, || peer.round_trip(&fill)))
        });
        peer.stop(&fill);
        d.finish().expect("clean-up");
        row(
            if woken {
                "iceoryx2, event wake-up"
            } else {
                "iceoryx2, polling"
            },
            &mut all,
        );
    }

    let mut peer = UdpPeer::start(size);
    let out = vec![1u8; size];
    let mut all = Vec::new();
    g.bench_function("udp loopback (blocking recv)", |b| {
        b.iter_custom(|n| timed(n, &mut all, || peer.round_trip(&out)))
    });
    peer.stop();
    row("UDP loopback, blocking recv", &mut all);
    g.finish();
}

fn main() {
    match std::env::var(ROLE).as_deref() {
        Ok("iox-poll-pose") => return iox_echo::<Pose>(false),
        Ok("iox-event-pose") => return iox_echo::<Pose>(true),
        Ok("iox-poll-markers") => return iox_echo::<MarkerDetections>(false),
        Ok("iox-event-markers") => return iox_echo::<MarkerDetections>(true),
        Ok("iox-poll-frame") => return iox_echo::<GrayFrame>(false),
        Ok("iox-event-frame") => return iox_echo::<GrayFrame>(true),
        Ok("udp") => return udp_echo(),
        Ok(r) => panic!("unknown role {r}"),
        Err(_) => {}
    }
    let mut c = Criterion::default().configure_from_args();
    let mut rows = Vec::new();
    payload::<Pose>(&mut c, &mut rows);
    payload::<MarkerDetections>(&mut c, &mut rows);
    payload::<GrayFrame>(&mut c, &mut rows);
    c.final_summary();
    println!();
    println!(
        "{:<18} {:<30} {:>8} {:>12} {:>12} {:>11} {:>11}",
        "payload", "transport", "trips", "RTT p50 us", "RTT p99 us", "hop p50", "hop p99"
    );
    for r in &rows {
        println!(
            "{:<18} {:<30} {:>8} {:>12.2} {:>12.2} {:>11.2} {:>11.2}",
            r.payload,
            r.transport,
            r.trips,
            r.p50,
            r.p99,
            r.p50 / 2.0,
            r.p99 / 2.0
        );
    }
    for p in [Pose::NAME, MarkerDetections::NAME, GrayFrame::NAME] {
        let p99 = |t: &str| {
            rows.iter()
                .find(|r| r.payload == p && r.transport.starts_with(t))
                .map_or(f64::NAN, |r| r.p99)
        };
        let udp = p99("UDP");
        println!(
            "{p}: iceoryx2 p99 / UDP p99 = {:.3} (polling), {:.3} (event wake-up)",
            p99("iceoryx2, polling") / udp,
            p99("iceoryx2, event") / udp
        );
    }
}
