//! The lockstep window protocol between a coordinator (the launcher) and its workers
//! (research/iceoryx2.md §3, "Phase 1"):
//!
//! ```text
//! C  Coordinator::create: creates the control services (and, by the caller, every data wire)
//! C  Coordinator::spawn per worker (env: prefix, worker index, graph hash); pidfd per child
//! W  Worker::from_env / open: opens everything (fails fast if C did not create it); ports
//! W  Worker::ready: Ready{index, pid, graph hash, dart version}; notify
//! C  Coordinator::wait_ready: N x Ready, each checked against the child and this graph
//! C  Coordinator::grant(Grant{k, from: T, to: T'}); notify
//! W  Worker::next -> Command::Grant: drain the data wires, releases T..T'-1,
//!    publish outputs (data before the ack), Worker::ack(k, digest); notify
//! C  Coordinator::wait_acks(k): N acks, or a child's death (pidfd), or the deadline
//! C  Coordinator::stop: Stop; every worker exits 0; reaped
//! ```
//!
//! Messages travel on two [`Wire`]s (`dart/ctl/grant`: coordinator to workers,
//! `dart/ctl/ack`: workers to coordinator), so every control message has a `seq` and a
//! lost one is an error, never a silent skip; an event service of the same name each way
//! wakes the other side (only a listener has a file descriptor). Control services carry
//! no graph hash in their names: a worker of another graph is told so by its `Ready`.
//!
//! Death of a worker is seen at once (its pidfd is in the coordinator's WaitSet, beside
//! the ack listener); a hang (a stopped or looping worker stays `Alive` to iceoryx2) is
//! seen at the deadline. A worker that waits longer than its timeout for a grant
//! (its coordinator died) gets an error and should exit.

use super::domain::{Domain, PREFIX_ENV};
use super::supervise::{Child, ExitReport};
use super::wire::{Join, Qos, Wire, WirePublisher, WireSubscriber};
use super::{IpcError, iox};
use crate::time::Tick;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use std::process::Command as Process;
use std::time::{Duration, Instant};

/// The dart version a worker must run (the coordinator's).
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
/// Environment of a spawned worker: its index (0..N).
pub const WORKER_ENV: &str = "DART_IPC_WORKER";
/// Environment of a spawned worker: the graph hash, 16 hex digits.
pub const GRAPH_ENV: &str = "DART_IPC_GRAPH";

const GRANT: &str = "dart/ctl/grant";
const ACK: &str = "dart/ctl/ack";

const READY: u32 = 1;
const GRANT_MSG: u32 = 2;
const ACK_MSG: u32 = 3;
const STOP: u32 = 4;

/// One control message on the wire (all kinds share the layout).
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[type_name("DartControl")]
#[repr(C)]
struct Msg {
    kind: u32,
    /// Worker index (Ready, Ack).
    index: u32,
    /// Worker pid (Ready).
    pid: u32,
    _reserved: u32,
    /// Window number (Grant, Ack).
    k: u64,
    /// Window [from, to) (Grant).
    from: u64,
    to: u64,
    graph_hash: u64,
    digest: u64,
    /// Dart version, NUL-padded (Ready).
    version: [u8; 32],
}

fn version_bytes() -> [u8; 32] {
    let mut v = [0u8; 32];
    let b = VERSION.as_bytes();
    let n = b.len().min(32);
    v[..n].copy_from_slice(&b[..n]);
    v
}

fn version_str(v: &[u8; 32]) -> String {
    let end = v.iter().position(|&b| b == 0).unwrap_or(32);
    String::from_utf8_lossy(&v[..end]).into_owned()
}

/// The window a worker may run: releases at ticks `from..to`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Grant {
    pub k: u64,
    pub from: Tick,
    pub to: Tick,
}

/// What a worker is told to do next.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    Grant(Grant),
    Stop,
}

fn control_qos(workers: usize) -> Qos {
    Qos {
        // at most Ready or Ack, plus Stop, per publisher between two drains
        buffer: 4,
        max_publishers: workers.max(1),
        max_subscribers: workers.max(1),
        borrowed: 2,
        loaned: 2,
        history: 0,
        max_nodes: workers + 1,
    }
}

fn event(
    node: &Node<ipc::Service>,
    name: &str,
    workers: usize,
    create: bool,
) -> Result<EventFactory<ipc::Service>, IpcError> {
    let sn = ServiceName::new(name).map_err(iox(format!("service name `{name}`")))?;
    let b = node
        .service_builder(&sn)
        .event()
        .max_notifiers(workers + 1)
        .max_listeners(workers + 1)
        .max_nodes(workers + 1);
    if create {
        b.create()
            .map_err(iox(format!("creating event service `{name}`")))
    } else {
        b.open()
            .map_err(iox(format!("opening event service `{name}`")))
    }
}

fn service(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(iox(format!("service name `{name}`")))
}

/// The launcher's side: creates the control services, spawns and supervises the workers,
/// grants windows and collects acks.
pub struct Coordinator {
    grant: WirePublisher<Msg>,
    acks: WireSubscriber<Msg>,
    wake_workers: Notifier<ipc::Service>,
    woken: Listener<ipc::Service>,
    workers: Vec<Child>,
    expected: usize,
    graph_hash: u64,
    prefix: String,
    _services: (
        Wire<Msg>,
        Wire<Msg>,
        EventFactory<ipc::Service>,
        EventFactory<ipc::Service>,
    ),
    node: Node<ipc::Service>,
}

impl Coordinator {
    /// Creates the control services of a run of `workers` workers on graph `graph_hash`.
    pub fn create(domain: &Domain, graph_hash: u64, workers: usize) -> Result<Self, IpcError> {
        if workers == 0 {
            return Err(IpcError::Invalid(
                "a coordinator needs at least one worker".into(),
            ));
        }
        let node = domain.node("dart-coordinator")?;
        let q = control_qos(workers);
        let gw = Wire::<Msg>::create(&node, &service(GRANT)?, q)?;
        let aw = Wire::<Msg>::create(&node, &service(ACK)?, q)?;
        let ge = event(&node, GRANT, workers, true)?;
        let ae = event(&node, ACK, workers, true)?;
        let grant = gw.publisher()?;
        let acks = aw.subscriber(Join::AtStart)?;
        let wake_workers = ge
            .notifier_builder()
            .create()
            .map_err(iox("grant notifier"))?;
        let woken = ae
            .listener_builder()
            .create()
            .map_err(iox("ack listener"))?;
        Ok(Self {
            grant,
            acks,
            wake_workers,
            woken,
            workers: Vec::new(),
            expected: workers,
            graph_hash,
            prefix: domain.prefix().to_string(),
            _services: (gw, aw, ge, ae),
            node,
        })
    }

    /// The coordinator's node (to create the data wires before spawning).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Spawns the next worker (index = number spawned so far) with the domain prefix,
    /// its index and the graph hash in its environment.
    pub fn spawn(&mut self, cmd: &mut Process) -> Result<usize, IpcError> {
        let index = self.workers.len();
        if index >= self.expected {
            return Err(IpcError::Invalid(format!(
                "spawning worker {index}: the coordinator was created for {} workers",
                self.expected
            )));
        }
        cmd.env(PREFIX_ENV, &self.prefix)
            .env(WORKER_ENV, index.to_string())
            .env(GRAPH_ENV, format!("{:016x}", self.graph_hash));
        self.workers.push(Child::spawn(cmd)?);
        Ok(index)
    }

    /// The workers, by index (signals, pipes, exit status).
    pub fn workers(&mut self) -> &mut [Child] {
        &mut self.workers
    }

    /// Waits for every worker's `Ready`, checking its index, pid, graph and version.
    pub fn wait_ready(&mut self, timeout: Duration) -> Result<(), IpcError> {
        if self.workers.len() != self.expected {
            return Err(IpcError::Invalid(format!(
                "{} of {} workers spawned",
                self.workers.len(),
                self.expected
            )));
        }
        let pids: Vec<u32> = self.workers.iter().map(Child::pid).collect();
        let (hash, n) = (self.graph_hash, self.expected);
        let mut seen = vec![false; n];
        self.collect(
            "waiting for the workers' Ready",
            timeout,
            &mut seen,
            |m, seen| {
                let i = m.index as usize;
                if m.kind != READY || i >= n || seen[i] {
                    return Err(IpcError::Protocol(format!(
                        "expected Ready from each worker, got kind {} from worker {i}",
                        m.kind
                    )));
                }
                if m.pid != pids[i] {
                    return Err(IpcError::Protocol(format!(
                        "Ready of worker {i} came from pid {}, the worker is pid {}",
                        m.pid, pids[i]
                    )));
                }
                if m.graph_hash != hash {
                    return Err(IpcError::Protocol(format!(
                        "worker {i} (pid {}) runs graph {:016x}, the coordinator graph {hash:016x}",
                        m.pid, m.graph_hash
                    )));
                }
                if m.version != version_bytes() {
                    return Err(IpcError::Protocol(format!(
                        "worker {i} (pid {}) is dart {}, the coordinator dart {VERSION}",
                        m.pid,
                        version_str(&m.version)
                    )));
                }
                seen[i] = true;
                Ok(())
            },
        )
    }

    fn send(&mut self, m: Msg) -> Result<(), IpcError> {
        self.grant.publish(m.k, &m)?;
        self.wake_workers
            .notify()
            .map_err(iox("waking the workers"))?;
        Ok(())
    }

    /// Grants every worker the window `g`.
    pub fn grant(&mut self, g: Grant) -> Result<(), IpcError> {
        if g.to <= g.from {
            return Err(IpcError::Invalid(format!(
                "grant {}: empty window [{}, {})",
                g.k, g.from, g.to
            )));
        }
        self.send(Msg {
            kind: GRANT_MSG,
            k: g.k,
            from: g.from,
            to: g.to,
            ..Msg::default()
        })
    }

    /// Waits for every worker's ack of window `k`; returns their digests by index. Ends
    /// early with [`IpcError::ChildExited`] when a worker dies and with
    /// [`IpcError::Timeout`] (naming the silent workers) at the deadline.
    pub fn wait_acks(&mut self, k: u64, timeout: Duration) -> Result<Vec<u64>, IpcError> {
        let n = self.expected;
        let mut digests: Vec<Option<u64>> = vec![None; n];
        self.collect(
            &format!("waiting for the acks of window {k}"),
            timeout,
            &mut digests,
            |m, d| {
                let i = m.index as usize;
                if m.kind != ACK_MSG || m.k != k || i >= n || d[i].is_some() {
                    return Err(IpcError::Protocol(format!(
                        "expected the ack of window {k}, got kind {} for window {} from worker {i}",
                        m.kind, m.k
                    )));
                }
                d[i] = Some(m.digest);
                Ok(())
            },
        )?;
        Ok(digests.into_iter().map(|d| d.unwrap_or(0)).collect())
    }

    /// Collects one message from every worker into `state`, through `take`, until each
    /// index has answered (`Answered::done`), a worker dies, or `timeout` passes.
    fn collect<S: Answered>(
        &mut self,
        waiting: &str,
        timeout: Duration,
        state: &mut S,
        mut take: impl FnMut(&Msg, &mut S) -> Result<(), IpcError>,
    ) -> Result<(), IpcError> {
        let end = Instant::now() + timeout;
        let mut died = None;
        {
            let ws = WaitSetBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .map_err(iox("creating a WaitSet"))?;
            let g_ack = ws
                .attach_notification(&self.woken)
                .map_err(iox("attaching the ack listener"))?;
            let mut g_dead = Vec::new();
            for c in &self.workers {
                g_dead.push(
                    ws.attach_notification(c.pidfd())
                        .map_err(iox("attaching a worker's pidfd"))?,
                );
            }
            loop {
                // messages may have arrived before the wait: drain first
                while let Some(r) = self.acks.receive()? {
                    if r.lost > 0 {
                        return Err(IpcError::Protocol(format!(
                            "{} control messages lost {waiting}",
                            r.lost
                        )));
                    }
                    take(r.payload(), state)?;
                }
                if state.done() || died.is_some() {
                    break;
                }
                let left = end.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    let silent: Vec<String> = state
                        .missing()
                        .into_iter()
                        .map(|i| format!("{i} (pid {})", self.workers[i].pid()))
                        .collect();
                    return Err(IpcError::Timeout {
                        waiting: format!("{waiting}: no answer from worker {}", silent.join(", ")),
                        timeout,
                    });
                }
                let woken = &self.woken;
                ws.wait_and_process_once_with_timeout(
                    |id| {
                        if id.has_event_from(&g_ack) {
                            // consume the notification, or the WaitSet wakes at once again
                            let _ = woken.try_wait(|_| {});
                        }
                        if let Some(i) = g_dead.iter().position(|g| id.has_event_from(g)) {
                            died = Some(i);
                        }
                        CallbackProgression::Continue
                    },
                    left,
                )
                .map_err(iox(format!("WaitSet {waiting}")))?;
            }
        }
        match died {
            Some(i) if !state.done() => Err(self.exited(i, waiting)),
            _ => Ok(()),
        }
    }

    fn exited(&mut self, i: usize, waiting: &str) -> IpcError {
        let c = &mut self.workers[i];
        // the pidfd is readable: the process has ended, reaping does not block
        let status = match c.wait_timeout(Duration::from_secs(1)) {
            Ok(Some(s)) => s,
            Ok(None) => return IpcError::Protocol(format!("worker {i}'s pidfd fired but it runs")),
            Err(e) => return e,
        };
        IpcError::ChildExited {
            index: i,
            pid: c.pid(),
            status,
            waiting: waiting.to_string(),
        }
    }

    /// Tells every worker to stop and waits up to `timeout` for each to exit; one that
    /// does not is killed. Returns how each ended, by index.
    pub fn stop(&mut self, timeout: Duration) -> Result<Vec<ExitReport>, IpcError> {
        self.send(Msg {
            kind: STOP,
            ..Msg::default()
        })?;
        let end = Instant::now() + timeout;
        let mut out = Vec::new();
        for c in &mut self.workers {
            let left = end.saturating_duration_since(Instant::now());
            out.push(match c.wait_timeout(left)? {
                Some(s) => s,
                None => c.kill()?,
            });
        }
        Ok(out)
    }
}

/// What [`Coordinator::collect`] gathers: one answer per worker.
trait Answered {
    fn done(&self) -> bool;
    fn missing(&self) -> Vec<usize>;
}

impl Answered for Vec<bool> {
    fn done(&self) -> bool {
        self.iter().all(|&b| b)
    }
    fn missing(&self) -> Vec<usize> {
        (0..self.len()).filter(|&i| !self[i]).collect()
    }
}

impl Answered for Vec<Option<u64>> {
    fn done(&self) -> bool {
        self.iter().all(Option::is_some)
    }
    fn missing(&self) -> Vec<usize> {
        (0..self.len()).filter(|&i| self[i].is_none()).collect()
    }
}

/// A worker's side: announces itself, waits for grants, acks windows.
pub struct Worker {
    grants: WireSubscriber<Msg>,
    ack: WirePublisher<Msg>,
    woken: Listener<ipc::Service>,
    wake_coordinator: Notifier<ipc::Service>,
    index: usize,
    graph_hash: u64,
    _services: (
        Wire<Msg>,
        Wire<Msg>,
        EventFactory<ipc::Service>,
        EventFactory<ipc::Service>,
    ),
    node: Node<ipc::Service>,
}

impl Worker {
    /// Opens the control services of the coordinator of `domain` as worker `index` of
    /// graph `graph_hash`.
    pub fn open(domain: &Domain, graph_hash: u64, index: usize) -> Result<Self, IpcError> {
        let node = domain.node(&format!("dart-worker-{index}"))?;
        // opening checks the minimum sizes: one worker is what this one needs
        let q = control_qos(1);
        let gw = Wire::<Msg>::open(&node, &service(GRANT)?, q)?;
        let aw = Wire::<Msg>::open(&node, &service(ACK)?, q)?;
        let ge = event(&node, GRANT, 0, false)?;
        let ae = event(&node, ACK, 0, false)?;
        let grants = gw.subscriber(Join::AtStart)?;
        let ack = aw.publisher()?;
        let woken = ge
            .listener_builder()
            .create()
            .map_err(iox("grant listener"))?;
        let wake_coordinator = ae
            .notifier_builder()
            .create()
            .map_err(iox("ack notifier"))?;
        Ok(Self {
            grants,
            ack,
            woken,
            wake_coordinator,
            index,
            graph_hash,
            _services: (gw, aw, ge, ae),
            node,
        })
    }

    /// [`Worker::open`] with the domain, index and graph hash a [`Coordinator::spawn`]
    /// put in the environment.
    pub fn from_env() -> Result<(Domain, Self), IpcError> {
        let var = |k: &str| {
            std::env::var(k).map_err(|_| {
                IpcError::Invalid(format!("{k} is not set: not started by a coordinator"))
            })
        };
        let index = var(WORKER_ENV)?
            .parse::<usize>()
            .map_err(|e| IpcError::Invalid(format!("{WORKER_ENV}: {e}")))?;
        let hash = u64::from_str_radix(&var(GRAPH_ENV)?, 16)
            .map_err(|e| IpcError::Invalid(format!("{GRAPH_ENV}: {e}")))?;
        let d = Domain::from_env()?;
        let w = Self::open(&d, hash, index)?;
        Ok((d, w))
    }

    pub fn index(&self) -> usize {
        self.index
    }

    /// The worker's node (to open the data wires).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    fn send(&mut self, m: Msg) -> Result<(), IpcError> {
        self.ack.publish(m.k, &m)?;
        self.wake_coordinator
            .notify()
            .map_err(iox("waking the coordinator"))?;
        Ok(())
    }

    /// Announces this worker (after its data ports exist).
    pub fn ready(&mut self) -> Result<(), IpcError> {
        self.send(Msg {
            kind: READY,
            index: self.index as u32,
            pid: std::process::id(),
            graph_hash: self.graph_hash,
            version: version_bytes(),
            ..Msg::default()
        })
    }

    /// Waits up to `timeout` for the next grant or the stop.
    pub fn next(&mut self, timeout: Duration) -> Result<Command, IpcError> {
        let end = Instant::now() + timeout;
        loop {
            if let Some(r) = self.grants.receive()? {
                if r.lost > 0 {
                    return Err(IpcError::Protocol(format!(
                        "worker {}: {} control messages lost",
                        self.index, r.lost
                    )));
                }
                let m = *r.payload();
                return match m.kind {
                    GRANT_MSG => Ok(Command::Grant(Grant {
                        k: m.k,
                        from: m.from,
                        to: m.to,
                    })),
                    STOP => Ok(Command::Stop),
                    k => Err(IpcError::Protocol(format!(
                        "worker {}: unexpected message kind {k}",
                        self.index
                    ))),
                };
            }
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(IpcError::Timeout {
                    waiting: format!("worker {} waited for a grant", self.index),
                    timeout,
                });
            }
            self.woken
                .timed_wait(|_| {}, left)
                .map_err(iox("waiting for a grant"))?;
        }
    }

    /// Acks window `k` (after its outputs were published) with the window's digest.
    pub fn ack(&mut self, k: u64, digest: u64) -> Result<(), IpcError> {
        self.send(Msg {
            kind: ACK_MSG,
            index: self.index as u32,
            k,
            digest,
            ..Msg::default()
        })
    }
}
