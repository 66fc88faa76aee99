//! One hop between two processes (issue 11): an iceoryx2 publisher to a subscriber in
//! another process (`exec::ipc::Wire`, woken by an event, no busy polling) against UDP
//! on loopback, for a 660x660 8-bit frame (435,600 bytes; UDP: 7 datagrams) and a
//! 100-byte payload. Each sample is a round trip to an echo process that sends the same
//! payload back (iceoryx2: copied from the received sample into a new loan; UDP: received
//! into a buffer and sent back), so one hop is about half of it. Criterion times the
//! round trips; the p50 / p99 of every round trip it made are printed after each group.
//!
//! The echo process is this bench binary again, started with `DART_IPC_BENCH_ROLE`.
//!
//! `cargo bench --bench ipc -- --quick`

use criterion::Criterion;
use dart_framework::exec::ipc::iceoryx2::port::listener::Listener;
use dart_framework::exec::ipc::iceoryx2::port::notifier::Notifier;
use dart_framework::exec::ipc::iceoryx2::prelude::{Node, ServiceName, ipc};
use dart_framework::exec::ipc::{
    Child, Domain, Join, PREFIX_ENV, Payload, Qos, Wire, WirePublisher, WireSubscriber,
    ZeroCopySend, service_name,
};
use std::net::UdpSocket;
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

const ROLE: &str = "DART_IPC_BENCH_ROLE";
const PEER: &str = "DART_IPC_BENCH_PEER";
const FRAME: usize = 660 * 660;
const DATAGRAM: usize = 65_000;
const STOP_TICK: u64 = u64::MAX;
const TIMEOUT: Duration = Duration::from_secs(5);

#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("BenchFrame")]
#[repr(C)]
struct Frame {
    px: [u8; FRAME],
}

#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("BenchSmall")]
#[repr(C)]
struct Small {
    b: [u8; 100],
}

// ---- iceoryx2 ---------------------------------------------------------------------------

/// One direction: a wire and the event that rings when a sample is on it.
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

fn wait_one<T: Payload>(
    sub: &mut WireSubscriber<T>,
    l: &Listener<ipc::Service>,
    mut f: impl FnMut(u64, &T),
) {
    let end = Instant::now() + TIMEOUT;
    loop {
        if let Some(r) = sub.receive().expect("receive") {
            assert_eq!(r.lost, 0, "a sample was lost");
            f(r.header().publish_tick, r.payload());
            return;
        }
        assert!(Instant::now() < end, "no answer from the echo process");
        l.timed_wait(|_| {}, TIMEOUT).expect("wait");
    }
}

fn iox_echo<T: Payload>() {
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
    publ.publish(0, zeroed::<T>()).expect("hello");
    pong_n.notify().expect("notify");
    loop {
        let mut stop = false;
        wait_one(&mut sub, &ping_l, |tick, v| {
            stop = tick == STOP_TICK;
            if !stop {
                publ.publish(tick, v).expect("echo");
            }
        });
        if stop {
            return;
        }
        pong_n.notify().expect("notify");
    }
}

/// A zeroed payload on the heap (a frame is too large for a test thread's stack).
fn zeroed<T: Payload>() -> &'static T {
    // (Box::new_zeroed needs Rust 1.92)
    let layout = std::alloc::Layout::new::<T>();
    assert!(layout.size() > 0);
    // SAFETY: a non-zero-sized layout; the payloads here are byte arrays, for which
    // all-zero is a valid value; the allocation is leaked, never freed.
    unsafe {
        let p = std::alloc::alloc_zeroed(layout).cast::<T>();
        if p.is_null() {
            std::alloc::handle_alloc_error(layout);
        }
        &*p
    }
}

struct IoxPeer<T: Payload> {
    publ: WirePublisher<T>,
    sub: WireSubscriber<T>,
    ping_n: Notifier<ipc::Service>,
    pong_l: Listener<ipc::Service>,
    child: Child,
    seq: u64,
    _wires: (Wire<T>, Wire<T>),
    _node: Node<ipc::Service>,
}

impl<T: Payload> IoxPeer<T> {
    fn start(d: &Domain, role: &str) -> Self {
        let node = d.node("bench").expect("node");
        let ping = wire::<T>(&node, "ping", true);
        let pong = wire::<T>(&node, "pong", true);
        let publ = ping.publisher().expect("pub");
        let mut sub = pong.subscriber(Join::AtStart).expect("sub");
        let (ping_n, _) = bell(&node, "bench/ping");
        let (_, pong_l) = bell(&node, "bench/pong");
        let child = Child::spawn(
            std::process::Command::new(std::env::current_exe().expect("exe"))
                .env(ROLE, role)
                .env(PREFIX_ENV, d.prefix()),
        )
        .expect("spawn");
        wait_one(&mut sub, &pong_l, |_, _| {});
        Self {
            publ,
            sub,
            ping_n,
            pong_l,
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
        self.ping_n.notify().expect("notify");
        let mut back = 0;
        wait_one(&mut self.sub, &self.pong_l, |tick, _| back = tick);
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
    // a frame is 435,600 bytes in flight: make room for it in the kernel queues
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

fn quantiles(name: &str, all: &mut [u64]) {
    all.sort_unstable();
    let q = |p: f64| all[((all.len() - 1) as f64 * p).round() as usize] as f64 / 1e3;
    println!(
        "{name:<28} {:>7} round trips   p50 {:>9.1} us   p99 {:>9.1} us   (one hop ~ half)",
        all.len(),
        q(0.5),
        q(0.99)
    );
}

fn payload<T: Payload>(c: &mut Criterion, label: &str, role: &str, size: usize, fill: &T) {
    let mut g = c.benchmark_group(format!("round trip {label}"));
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));

    let d = Domain::create(&Domain::fresh_prefix()).expect("domain");
    let mut peer = IoxPeer::<T>::start(&d, role);
    let mut all = Vec::new();
    g.bench_function("iceoryx2", |b| {
        b.iter_custom(|n| timed(n, &mut all, || peer.round_trip(fill)))
    });
    println!("{}", d.shm_usage());
    peer.stop(fill);
    d.finish().expect("clean-up");
    quantiles(&format!("iceoryx2 {label}"), &mut all);

    let mut peer = UdpPeer::start(size);
    let out = vec![1u8; size];
    let mut all = Vec::new();
    g.bench_function("udp loopback", |b| {
        b.iter_custom(|n| timed(n, &mut all, || peer.round_trip(&out)))
    });
    peer.stop();
    quantiles(&format!("udp {label}"), &mut all);
    g.finish();
}

fn main() {
    match std::env::var(ROLE).as_deref() {
        Ok("frame") => return iox_echo::<Frame>(),
        Ok("small") => return iox_echo::<Small>(),
        Ok("udp") => return udp_echo(),
        _ => {}
    }
    let mut c = Criterion::default().configure_from_args();
    let frame: &Frame = zeroed();
    payload(&mut c, "660x660 u8 frame", "frame", FRAME, frame);
    let small = Small { b: [1; 100] };
    payload(&mut c, "100 B", "small", 100, &small);
    c.final_summary();
}
