//! `dart launch GRAPH --lockstep --sim ADDR` (docs/hil.md "The multi-process drone
//! stack"): the drone's graph as several processes against `dart sim-server`.
//!
//! The server serves one session per drone graph, so one process holds the HIL link:
//! the **bridge**, the process with most of the blocks that touch the link (the
//! producers of what the drone sends). The launcher makes the handshake, then every
//! process places the graph the same way ([`place`]): on the mission's time base, with
//! every network-fed node (the devices the server feeds and the blocks it models) moved
//! into the bridge. The bridge's lockstep worker runs the HIL windows of
//! [`super::run_lockstep`] through a [`WindowHook`] ([`Bridge`]): after it has run
//! every tick before `a`, it exchanges window `[a, b)` with the server, injects what
//! came (and sends it to the other processes that read it, the recorder among them),
//! and only then publishes its progress `a`: every network-fed sample up to `b` is sent
//! before any process can read it, so the windows of docs/multiprocess.md stay exact.

use super::link::{Link, LinkError, NetFaults, Sample};
use super::{Side, Welcome, rebase};
use dart_framework::exec::ipc::{HookStep, IpcError, WindowHook};
use dart_framework::exec::{Injection, Observer, Runtime};
use dart_framework::{Graph, Tick};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// The `Welcome` of the launcher's handshake (JSON), for every node.
pub const WELCOME_ENV: &str = "DART_HIL_WELCOME";
/// The bridge's socket: the launcher's, inherited (file descriptor number).
pub const FD_ENV: &str = "DART_HIL_FD";
/// The server's address.
pub const PEER_ENV: &str = "DART_HIL_PEER";
/// The session number of the handshake.
pub const SESSION_ENV: &str = "DART_HIL_SESSION";
/// The bridge's process name.
pub const BRIDGE_ENV: &str = "DART_HIL_BRIDGE";
/// `--sim-timeout`, seconds.
pub const TIMEOUT_ENV: &str = "DART_HIL_TIMEOUT";

/// The block named by a channel `block.port`.
fn block_of(channel: &str) -> &str {
    channel.split('.').next().unwrap_or_default()
}

/// Places the drone's graph for a multi-process HIL run: the mission's time base, every
/// network-fed block in the bridge process. Returns the graph and the bridge's name.
/// Refused (with the reason) when a block that reads a network-fed channel, or one
/// whose output goes to the server, runs in another process.
pub fn place(graph: Graph, w: &Welcome) -> Result<(Graph, String), String> {
    let mut g = rebase(graph, w)?;
    let find = |g: &Graph, name: &str| {
        g.block(name)
            .ok_or_else(|| format!("the server names `{name}`, not a block of the graph"))
    };
    // network-fed: producers of what the server sends, and the blocks it models
    let mut fed = Vec::new();
    for c in &w.receive {
        fed.push(find(&g, block_of(c))?);
    }
    for b in &w.replace {
        fed.push(find(&g, b)?);
    }
    let mut senders = Vec::new();
    for c in &w.send {
        senders.push(find(&g, block_of(c))?);
    }
    // the bridge: the process of most of the senders (ties: the first in graph order),
    // else of the network-fed blocks
    let pick = if senders.is_empty() { &fed } else { &senders };
    let processes: Vec<String> = g.processes().iter().map(|s| s.to_string()).collect();
    let count = |p: &str| pick.iter().filter(|&&b| g.process(b) == p).count();
    let bridge = processes
        .iter()
        .max_by_key(|p| {
            (
                count(p),
                std::cmp::Reverse(processes.iter().position(|q| q == *p)),
            )
        })
        .cloned()
        .ok_or("the graph has no process")?;
    for &b in &fed {
        g.blocks[b].process = Some(bridge.clone());
    }
    // a block the server models reads nothing: its inputs (the camera's frames for the
    // detector) would only cross processes for nothing
    let modelled: Vec<usize> = w.replace.iter().filter_map(|b| g.block(b)).collect();
    g.wires.retain(|x| !modelled.contains(&x.to));
    for &b in &senders {
        if g.process(b) != bridge {
            return Err(format!(
                "`{}` sends to the simulator but runs in process `{}`, the HIL link in `{bridge}`: \
                 place it in `{bridge}`",
                g.blocks[b].name,
                g.process(b)
            ));
        }
    }
    let wiring = dart_framework::exec::Wiring::new(&g);
    for c in &w.receive {
        let Some(ch) = wiring.channel(c) else {
            return Err(format!(
                "the server names `{c}`, not a channel of the graph"
            ));
        };
        for r in &wiring.channels[ch].readers {
            let reader = &g.blocks[r.block];
            if g.process(r.block) != bridge && !w.replace.contains(&reader.name) {
                return Err(format!(
                    "`{}` reads `{c}`, fed over the HIL link, but runs in process `{}`, the \
                     link in `{bridge}`: place it in `{bridge}`",
                    reader.name,
                    g.process(r.block)
                ));
            }
        }
    }
    Ok((g, bridge))
}

/// A node's graph: placed by [`place`] when the launcher made a HIL handshake
/// ([`WELCOME_ENV`] set), else unchanged.
pub fn place_from_env(graph: Graph) -> Result<Graph, String> {
    match welcome_from_env()? {
        Some(w) => Ok(place(graph, &w)?.0),
        None => Ok(graph),
    }
}

/// A real-time node's graph (every process, the recorder's log among them): the blocks
/// the server models become network-fed nodes ([`super::feed_from_network`]), as in
/// `dart run --sim`, so that `dart replay` feeds their recorded outputs back.
pub fn feed_from_env(graph: &mut Graph) -> Result<(), String> {
    if let Some(w) = welcome_from_env()? {
        super::feed_from_network(graph, &w.replace);
    }
    Ok(())
}

fn welcome_from_env() -> Result<Option<Welcome>, String> {
    match std::env::var(WELCOME_ENV) {
        Ok(j) => serde_json::from_str(&j)
            .map(Some)
            .map_err(|e| format!("${WELCOME_ENV}: {e}")),
        Err(_) => Ok(None),
    }
}

fn env(name: &str) -> Result<String, String> {
    std::env::var(name)
        .map_err(|_| format!("${name} is not set (start the run with `dart launch --sim`)"))
}

/// The HIL bridge of the process `process`, when it is the bridge of a HIL run: the
/// link on the launcher's socket; the blocks the server models are fed in `rt`.
pub fn bridge_from_env(rt: &mut Runtime, process: &str) -> Result<Option<Bridge>, String> {
    let Some((welcome, link)) = link_from_env(process)? else {
        return Ok(None);
    };
    for b in &welcome.replace {
        if let Some(i) = rt.graph.block(b) {
            rt.replace_with_feed(i);
        }
    }
    let find = |n: &String| {
        rt.channel(n)
            .ok_or_else(|| format!("the server names `{n}`, not a channel of the graph"))
    };
    let side = Side {
        send: welcome.send.iter().map(find).collect::<Result<_, _>>()?,
        recv: welcome.receive.iter().map(find).collect::<Result<_, _>>()?,
        scale: 1,
    };
    let block = side.recv.first().map_or(0, |&ch| rt.channel_owner(ch).0);
    Ok(Some(Bridge {
        link,
        side,
        welcome,
        k: 0,
        a: 0,
        closed: false,
        block,
        started: Instant::now(),
    }))
}

/// The `Welcome` and the HIL link (the launcher's socket) of process `process`, when it
/// is the bridge of a `dart launch --sim` run.
pub fn link_from_env(process: &str) -> Result<Option<(Welcome, Link)>, String> {
    let Some(welcome) = welcome_from_env()? else {
        return Ok(None);
    };
    if env(BRIDGE_ENV)? != process {
        return Ok(None);
    }
    let fd: i32 = env(FD_ENV)?
        .parse()
        .map_err(|e| format!("${FD_ENV}: {e}"))?;
    let peer: SocketAddr = env(PEER_ENV)?
        .parse()
        .map_err(|e| format!("${PEER_ENV}: {e}"))?;
    let session: u32 = env(SESSION_ENV)?
        .parse()
        .map_err(|e| format!("${SESSION_ENV}: {e}"))?;
    let timeout: f64 = env(TIMEOUT_ENV)?
        .parse()
        .map_err(|e| format!("${TIMEOUT_ENV}: {e}"))?;
    // SAFETY: the launcher passed this descriptor, its UDP socket, to this process
    // (close-on-exec cleared); nothing else here owns it
    let sock = unsafe { <UdpSocket as std::os::fd::FromRawFd>::from_raw_fd(fd) };
    sock.local_addr()
        .map_err(|e| format!("${FD_ENV} {fd} is not the launcher's UDP socket: {e}"))?;
    let timeout = Duration::from_secs_f64(timeout);
    let mut link = Link::new(sock, peer, session, timeout, NetFaults::default(), 0);
    link.base_hz = welcome.base_hz;
    Ok(Some((welcome, link)))
}

/// The HIL link of the bridge process, window by window (the loop of
/// [`super::run_lockstep`], as a [`WindowHook`] of the multi-process worker).
pub struct Bridge {
    pub link: Link,
    side: Side,
    welcome: Welcome,
    /// The next HIL window and its first tick.
    k: u64,
    a: Tick,
    closed: bool,
    /// The block named by a stop the server asks for.
    block: usize,
    started: Instant,
}

fn link_error(e: LinkError) -> IpcError {
    IpcError::Protocol(format!("HIL link: {e}"))
}

impl Bridge {
    fn exchange_stop(&mut self) -> Result<(), IpcError> {
        if self.closed {
            return Ok(());
        }
        self.closed = true;
        self.link.window_tick = self.a;
        let r = self
            .link
            .exchange(self.k, &[], true, self.side.recv.len())
            .map_err(link_error);
        self.k += 1;
        self.link
            .close(self.k, Duration::from_millis(500))
            .map_err(|e| IpcError::Protocol(format!("HIL link: {e}")))?;
        r.map(|_| ())
    }

    /// The link's counters, one line (the bridge prints it at the end).
    pub fn summary(&self) -> String {
        let c = &self.link.counters;
        format!(
            "HIL link to {}: {} windows in {:.3} s; datagrams {} sent, {} received; dropped \
             bad {}, duplicates {}, stale {}; nacks {} sent, {} received, {} retransmitted",
            self.link.peer(),
            self.k,
            self.started.elapsed().as_secs_f64(),
            c.datagrams_sent,
            c.datagrams_received,
            c.dropped_bad(),
            c.duplicates,
            c.stale,
            c.nacks_sent,
            c.nacks_received,
            c.retransmitted
        )
    }
}

impl WindowHook for Bridge {
    fn window(
        &mut self,
        rt: &mut Runtime,
        done: Tick,
        out: &mut dyn Observer,
    ) -> Result<HookStep, IpcError> {
        if self.closed {
            return Ok(HookStep::RunTo(Tick::MAX));
        }
        if done < self.a {
            return Ok(HookStep::RunTo(self.a));
        }
        let plan = &self.welcome;
        let a = self.a;
        let b = (a + plan.window)
            .min((a / plan.chunk + 1) * plan.chunk)
            .min(plan.end_tick.max(a + 1));
        if a >= plan.end_tick {
            self.exchange_stop()?;
            return Ok(HookStep::RunTo(Tick::MAX));
        }
        let mut samples = Vec::new();
        let mut bytes = Vec::new();
        for (at, ch, slot) in rt.pending_before(b) {
            if let Some(wire) = self.side.send.iter().position(|&c| c == ch) {
                bytes.clear();
                slot.encode(&mut bytes);
                samples.push(Sample {
                    channel: wire as u16,
                    tick: at,
                    bytes: bytes.clone(),
                });
            }
        }
        samples.sort_by_key(|s| (s.tick, s.channel));
        self.link.window_tick = a;
        let (got, peer_stop) = self
            .link
            .exchange(self.k, &samples, false, self.side.recv.len())
            .map_err(link_error)?;
        self.k += 1;
        if peer_stop {
            self.closed = true;
            self.link
                .close(self.k, Duration::from_millis(500))
                .map_err(|e| IpcError::Protocol(format!("HIL link: {e}")))?;
            return Ok(HookStep::Stop {
                block: self.block,
                reason: "the simulator ended the session".into(),
            });
        }
        let mut inj: Vec<Injection> = got
            .into_iter()
            .map(|s| Injection {
                tick: s.tick,
                channel: self.side.recv[usize::from(s.channel)],
                bytes: s.bytes,
            })
            .collect();
        inj.sort_by_key(|i| (i.tick, i.channel));
        // the other processes that read them get them now, stamped with their tick
        for i in &inj {
            if let Some(mut slot) = rt.feed_slot(i.channel) {
                if slot.decode(&i.bytes).is_ok() {
                    slot.set_tick(Some(i.tick));
                    out.released(i.tick, i.channel, &*slot);
                }
                rt.feed_back(i.channel, slot);
            }
        }
        rt.inject(inj);
        self.a = b;
        Ok(HookStep::RunTo(b))
    }

    fn finish(&mut self, _rt: &mut Runtime, _done: Tick) -> Result<(), IpcError> {
        self.exchange_stop()
    }
}
