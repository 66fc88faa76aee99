//! `dart run GRAPH --lockstep --sim ADDR`: the drone graph against `dart sim-server`
//! (docs/hil.md). The graph is the drone's own, unchanged: each device node is fed
//! over UDP instead of by its device, and so is every block the server says it models.

use dart::hil::link::{Link, NetFaults, size_buffers};
use dart::hil::proto::Kind;
use dart::hil::{self, Side, Welcome};
use dart::output::create_log;
use dart::{Error, Exit};
use dart_framework::exec::{Fanout, RunEnd, Runtime};
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

/// What `dart run --sim` needs besides the graph.
pub struct SimLink<'a> {
    pub addr: &'a str,
    pub timeout: Duration,
    pub faults: NetFaults,
    pub record: Option<&'a str>,
    pub wires: &'a [String],
    /// Real time (the real-time executor, the server paced on the wall clock).
    pub realtime: bool,
}

/// The drone side's start of a session with the server at `addr`: its address, a UDP
/// socket (buffers sized for a frame burst), the graph's runtime, the `Hello` and a
/// session number (pid and clock: another run's stale datagrams are told apart).
fn open_session(
    addr: &str,
    graph: dart_framework::Graph,
    name: &str,
    seed: u64,
    duration_s: f64,
    realtime: bool,
) -> Result<(UdpSocket, SocketAddr, Runtime, hil::Hello, u32), Error> {
    let peer: SocketAddr = addr
        .to_socket_addrs()
        .map_err(|e| Error::Input(format!("--sim {addr}: {e}")))?
        .next()
        .ok_or_else(|| Error::Input(format!("--sim {addr}: no address")))?;
    let local = if peer.is_ipv4() {
        "0.0.0.0:0"
    } else {
        "[::]:0"
    };
    let sock = UdpSocket::bind(local).map_err(|e| Error::Run(format!("udp socket: {e}")))?;
    size_buffers(&sock, 8 << 20);
    let rt = Runtime::new(graph, seed).map_err(Error::input)?;
    let mut hello = hil::hello(&rt, name, seed, duration_s);
    hello.realtime = realtime;
    let session = std::process::id()
        ^ (std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0));
    Ok((sock, peer, rt, hello, session))
}

pub fn run(
    name: &str,
    graph: dart_framework::Graph,
    seed: u64,
    duration_s: f64,
    s: &SimLink<'_>,
) -> Result<Exit, Error> {
    let (sock, peer, rt, hello, session) =
        open_session(s.addr, graph, name, seed, duration_s, s.realtime)?;
    let mut link = Link::new(sock, peer, session, s.timeout, s.faults, seed ^ 0x5eed);
    let welcome = handshake(&mut link, &hello, s.timeout)?;
    let graph =
        hil::rebase(rt.graph.clone(), &welcome).map_err(|e| Error::Run(format!("--sim: {e}")))?;
    drop(rt);
    if s.realtime {
        return super::hil_rt::run(name, graph, seed, &welcome, link, s);
    }
    let mut rt = Runtime::new(graph, seed).map_err(Error::input)?;
    for b in &welcome.replace {
        if let Some(i) = rt.graph.block(b) {
            rt.replace_with_feed(i);
        }
    }
    let find = |n: &String| {
        rt.channel(n)
            .ok_or_else(|| Error::Input(format!("the server names `{n}`, not a channel of {name}")))
    };
    let side = Side {
        send: welcome.send.iter().map(find).collect::<Result<_, _>>()?,
        recv: welcome.receive.iter().map(find).collect::<Result<_, _>>()?,
        scale: 1,
    };
    eprintln!(
        "{name} against the simulator at {peer}: lockstep, {} channels out, {} in{}",
        side.send.len(),
        side.recv.len(),
        if welcome.replace.is_empty() {
            String::new()
        } else {
            format!("; modelled by the server: {}", welcome.replace.join(", "))
        }
    );
    let mut rec = match s.record {
        Some(p) => Some(create_log(p, &rt.graph, seed, s.wires)?),
        None => None,
    };
    let wall = Instant::now();
    let result = {
        let mut obs = Fanout::new().with(rec.as_mut());
        let mut never = |_: u64| false;
        hil::run_lockstep(&mut rt, &mut link, &side, &welcome, &mut obs, &mut never)
    };
    let end = match result {
        Ok(e) => e,
        Err(e) => {
            if let Some(r) = rec.as_mut() {
                let _ = r.finish(&RunEnd::Stopped {
                    tick: rt.now(),
                    reason: format!("HIL link: {e}"),
                });
            }
            return Err(Error::Run(format!("--sim {}: {e}", s.addr)));
        }
    };
    if let Some(r) = rec.as_mut() {
        r.finish(&end.end)
            .map_err(|e| Error::Run(format!("--record {e}")))?;
        let mut fed: Vec<&str> = rt
            .graph
            .blocks
            .iter()
            .filter(|b| b.driver.is_some() || welcome.replace.contains(&b.name))
            .map(|b| b.name.as_str())
            .collect();
        fed.dedup();
        eprintln!(
            "recorded {} messages; replay them with `dart replay {} --sources {}`",
            r.messages,
            s.record.unwrap_or_default(),
            fed.join(",")
        );
    }
    let sim = rt.graph.time.seconds(end.end.tick());
    let wall = wall.elapsed().as_secs_f64();
    let c = &link.counters;
    eprintln!(
        "ran {sim:.3} s of logical time in {wall:.3} s ({:.1}x real time), {} windows; \
         datagrams {} sent, {} received; samples that did not decode {}; dropped bad {}, \
         duplicates {}, stale {}; nacks {} sent, {} received, {} retransmitted",
        sim / wall.max(1e-9),
        end.windows,
        c.datagrams_sent,
        c.datagrams_received,
        rt.injection_errors,
        c.dropped_bad(),
        c.duplicates,
        c.stale,
        c.nacks_sent,
        c.nacks_received,
        c.retransmitted
    );
    match end.end {
        RunEnd::Fault(f) => Err(Error::run(f)),
        _ => Ok(Exit::Ok),
    }
}

/// `Hello` until `Welcome` (every 200 ms, the first datagrams may be lost) or
/// `Refuse`; an error after `timeout` without an answer.
fn handshake(link: &mut Link, hello: &hil::Hello, timeout: Duration) -> Result<Welcome, Error> {
    let json = serde_json::to_vec(hello).map_err(Error::run)?;
    let dg = link.datagram(Kind::Hello, 0, &json);
    let start = Instant::now();
    let mut sent = None::<Instant>;
    loop {
        if sent.is_none_or(|t| t.elapsed() > Duration::from_millis(200)) {
            link.send(&dg).map_err(Error::run)?;
            sent = Some(Instant::now());
        }
        link.pump().map_err(Error::run)?;
        if let Some((h, p)) = link.recv(Duration::from_millis(10)).map_err(Error::run)? {
            match h.kind {
                Kind::Welcome => {
                    return serde_json::from_slice(&p).map_err(|e| {
                        Error::Run(format!(
                            "--sim {}: a Welcome that does not parse: {e}",
                            link.peer()
                        ))
                    });
                }
                Kind::Refuse => {
                    return Err(Error::Input(format!(
                        "--sim {}: the simulator refused {}: {}",
                        link.peer(),
                        hello.graph,
                        String::from_utf8_lossy(&p)
                    )));
                }
                _ => link.counters.stale += 1,
            }
        }
        if start.elapsed() > timeout {
            return Err(Error::Run(format!(
                "--sim {}: no simulator answered within {:?} (is `dart sim-server --bind {}` \
                 running, and the port open?)",
                link.peer(),
                timeout,
                link.peer()
            )));
        }
    }
}

/// `dart launch GRAPH --lockstep --sim ADDR`: the handshake, made by the launcher
/// before any node starts (docs/hil.md "The multi-process drone stack"). Sets the
/// environment its nodes inherit: the `Welcome` (every node places the graph with it,
/// `dart::hil::launch::place`) and the socket of the session (close-on-exec cleared:
/// the bridge process takes it over). Returns the bridge's process name.
pub fn launch_handshake(
    name: &str,
    graph: dart_framework::Graph,
    seed: u64,
    duration_s: f64,
    addr: &str,
    timeout: Duration,
    realtime: bool,
) -> Result<String, Error> {
    use dart::hil::launch as hl;
    use std::os::fd::IntoRawFd;
    let (sock, peer, rt, hello, session) =
        open_session(addr, graph, name, seed, duration_s, realtime)?;
    let mut link = Link::new(
        sock.try_clone()
            .map_err(|e| Error::Run(format!("udp socket: {e}")))?,
        peer,
        session,
        timeout,
        NetFaults::default(),
        seed,
    );
    let welcome = handshake(&mut link, &hello, timeout)?;
    let (_, bridge) = match hl::place(rt.graph.clone(), &welcome) {
        Ok(x) => x,
        Err(e) => {
            // the server need not wait for its timeout
            let _ = link.close(0, Duration::ZERO);
            return Err(Error::Input(format!("--sim {addr}: {e}")));
        }
    };
    drop(link);
    let keep = sock
        .try_clone()
        .map_err(|e| Error::Run(format!("udp socket: {e}")))?;
    let fd = sock.into_raw_fd();
    // SAFETY: fd is the socket just made, left open for the nodes to inherit
    if unsafe { libc::fcntl(fd, libc::F_SETFD, 0) } != 0 {
        return Err(Error::Run(format!(
            "--sim: cannot pass the socket on: {}",
            std::io::Error::last_os_error()
        )));
    }
    let json = serde_json::to_string(&welcome).map_err(Error::run)?;
    // SAFETY: the launcher has started no thread yet (this runs before the Ctrl-C
    // handler and the nodes)
    unsafe {
        std::env::set_var(hl::WELCOME_ENV, json);
        std::env::set_var(hl::FD_ENV, fd.to_string());
        std::env::set_var(hl::BRIDGE_ENV, &bridge);
        std::env::set_var(hl::PEER_ENV, peer.to_string());
        std::env::set_var(hl::SESSION_ENV, session.to_string());
        std::env::set_var(hl::TIMEOUT_ENV, timeout.as_secs_f64().to_string());
    }
    // until the run starts (the nodes take seconds to start on a loaded machine), ask
    // the server every 250 ms for the End of its first window: it hears from the drone
    // and does not time out (`--timeout`); the bridge drops the repeated End
    std::thread::spawn(move || {
        let mut p = Vec::new();
        dart::hil::proto::Nack {
            all: false,
            missing: Vec::new(),
        }
        .encode(&mut p);
        let mut dg = Vec::new();
        let mut seq = 1u32 << 30;
        while !LAUNCH_STARTED.load(std::sync::atomic::Ordering::Acquire) {
            dg.clear();
            let h = dart::hil::proto::Header {
                kind: Kind::Nack,
                session,
                seq,
                window: 0,
            };
            dart::hil::proto::encode(&h, &p, &mut dg);
            let _ = dart::hil::link::send_to(&keep, &dg, peer);
            seq = seq.wrapping_add(1);
            std::thread::sleep(Duration::from_millis(250));
        }
    });
    eprintln!(
        "{name} against the simulator at {peer}: {}, {} channels out, {} in, the HIL \
         link in process `{bridge}`{}",
        if realtime { "real time" } else { "lockstep" },
        welcome.send.len(),
        welcome.receive.len(),
        if welcome.replace.is_empty() {
            String::new()
        } else {
            format!("; modelled by the server: {}", welcome.replace.join(", "))
        }
    );
    Ok(bridge)
}

/// Set when the launcher has started the run: the bridge process has the link.
static LAUNCH_STARTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// `dart launch --sim`: the run has started (the keep-alive of [`launch_handshake`]
/// ends).
pub fn launch_started() {
    LAUNCH_STARTED.store(true, std::sync::atomic::Ordering::Release);
}

/// `dart launch --sim ADDR`: loads the graph of the run and makes the handshake
/// ([`launch_handshake`]).
pub fn launch_for_sim(
    shape: &super::node::RunShape,
    addr: &str,
    timeout_s: f64,
) -> Result<(), Error> {
    if !(timeout_s.is_finite() && timeout_s > 0.0 && timeout_s <= 3600.0) {
        return Err(Error::Input(format!(
            "--sim-timeout {timeout_s} must be a positive number of seconds (at most 3600)"
        )));
    }
    dart::load::positive_seconds("duration", shape.duration)?;
    let graph = dart::load::load_runnable(&shape.graph, &shape.params)?;
    launch_handshake(
        &shape.graph,
        graph,
        shape.seed,
        shape.duration,
        addr,
        Duration::from_secs_f64(timeout_s),
        !shape.lockstep,
    )
    .map(|_| ())
}
