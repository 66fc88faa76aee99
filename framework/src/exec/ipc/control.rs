//! The control plane of a multi-process run, between a coordinator (the launcher) and
//! its workers (one per process of the graph):
//!
//! ```text
//! C  Coordinator::create: the control services (and, by the caller, every data wire)
//! C  Coordinator::spawn per worker (env: prefix, worker index and count, graph hash)
//! W  Worker::from_env: opens everything (fails fast if C did not create it); data ports
//! W  Worker::ready: Ready{index, pid, graph hash, dart version}
//! C  Coordinator::wait_ready: N x Ready, each checked against the child and this graph
//! C  Coordinator::send(Down::Start{t0})
//! W  runs; lockstep: publishes its Progress after every window and wakes the workers
//!    that wait for it; real time: Heartbeat every 100 ms; Up::Stopped when a block of
//!    it asked to stop; Up::Done at its end, Up::Failed on an error
//! C  Coordinator::next: Up messages, a worker's death (its pidfd), or the timeout
//! C  Coordinator::stop: Down::Stop; every worker exits 0; reaped
//! ```
//!
//! Services: `dart/ctl/down` (coordinator to every worker), `dart/ctl/up` (every worker
//! to the coordinator), `dart/ctl/progress/<i>` (worker i's [`Progress`], history 1, read
//! by every other worker and the coordinator). A worker sleeps on its futex doorbell
//! ([`Doorbells`], `doorbell.rs`: iceoryx2's events can lose a wake-up, which stalled
//! lockstep runs); the coordinator on the event service `dart/ctl/wake/coordinator`
//! beside the workers' pidfds in a WaitSet, in slices of at most [`SLICE`]. Every
//! control message has a `seq`, and a lost one is an error, never a silent skip.
//! Control services carry no graph hash in their names: a worker of another graph is
//! told so by its `Ready`.
//!
//! Death of a worker is seen at once (its pidfd is in the coordinator's WaitSet beside
//! the wake listener); a hang (a stopped or looping worker stays `Alive` to iceoryx2) is
//! seen by the coordinator's caller when progress or heartbeats stop for longer than its
//! timeout. A worker whose coordinator is gone gets no more messages: it is started
//! with a parent-death signal ([`Coordinator::spawn`]).

use super::domain::{Domain, PREFIX_ENV};
use super::doorbell::Doorbells;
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
/// Environment of a spawned worker: the number of workers N.
pub const WORKERS_ENV: &str = "DART_IPC_WORKERS";
/// Environment of a spawned worker: the graph hash, 16 hex digits.
pub const GRAPH_ENV: &str = "DART_IPC_GRAPH";
/// The coordinator's pid, for a node started by hand (`dart node --domain`): it watches
/// its coordinator through a pidfd, since it has no parent-death signal.
pub const COORDINATOR_ENV: &str = "DART_IPC_COORDINATOR";
/// How often a waiting worker looks whether its hand-started coordinator still lives.
const COORDINATOR_CHECK: Duration = Duration::from_millis(50);

const DOWN: &str = "dart/ctl/down";
const UP: &str = "dart/ctl/up";
const WAKE_COORDINATOR: &str = "dart/ctl/wake/coordinator";

fn progress_name(i: usize) -> String {
    format!("dart/ctl/progress/{i}")
}

const READY: u32 = 1;
const START: u32 = 2;
const STOP: u32 = 3;
const DONE: u32 = 4;
const FAILED: u32 = 5;
const HEARTBEAT: u32 = 6;
const END_AT: u32 = 7;
const DIED: u32 = 8;
const STOPPED: u32 = 9;
const FLUSH: u32 = 10;

const TEXT: usize = 160;

/// The longest the coordinator sleeps before it looks at its queue again. Its wake-ups
/// are iceoryx2 events, which can be lost (`doorbell.rs`): a lost one costs at most
/// this. (A worker's death is never lost: its pidfd is level-triggered.)
const SLICE: Duration = Duration::from_millis(10);

/// One control message on the wire (all kinds share the layout).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("DartControl")]
#[repr(C)]
struct Msg {
    kind: u32,
    /// Worker index (worker messages; Died: the dead worker).
    index: u32,
    /// Worker pid (Ready).
    pid: u32,
    _reserved: u32,
    /// A tick (Done, Heartbeat, EndAt, Stopped) or the start time in ns (Start).
    tick: u64,
    /// Stopped: the block index.
    value: u64,
    graph_hash: u64,
    /// Ready: the dart version; Failed, Stopped: the reason. UTF-8, NUL-padded.
    text: [u8; TEXT],
}

impl Default for Msg {
    fn default() -> Self {
        Self {
            kind: 0,
            index: 0,
            pid: 0,
            _reserved: 0,
            tick: 0,
            value: 0,
            graph_hash: 0,
            text: [0; TEXT],
        }
    }
}

fn text_bytes<const N: usize>(s: &str) -> [u8; N] {
    let mut v = [0u8; N];
    // cut at a character boundary
    let mut n = s.len().min(N);
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    v[..n].copy_from_slice(&s.as_bytes()[..n]);
    v
}

fn text_str(v: &[u8]) -> String {
    let end = v.iter().position(|&b| b == 0).unwrap_or(v.len());
    String::from_utf8_lossy(&v[..end]).into_owned()
}

/// What the coordinator tells the workers.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Down {
    /// Start running. Real time: tick 0 is at `t0_ns` on CLOCK_MONOTONIC (the same clock
    /// in every process of the machine); lockstep: 0.
    Start { t0_ns: u64 },
    /// Real time: end the run before tick `tick` (a block of another process asked to
    /// stop at `tick - 1`, for `reason`).
    EndAt { tick: Tick, reason: String },
    /// Real time, to the recorder: every other process has ended (or died); write what
    /// is left and end the log.
    Flush,
    /// Worker `index` has died: do not wait for it.
    Died { index: usize },
    /// Exit now.
    Stop,
}

/// What a worker tells the coordinator.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Up {
    /// Every release of the worker before `tick` is done; it waits for `Stop`. `exact`:
    /// its outputs are those lockstep computes (real time: no LET violation, nothing
    /// lost); `summary`: its verdict in words.
    Done {
        index: usize,
        tick: Tick,
        exact: bool,
        summary: String,
    },
    /// The worker cannot go on.
    Failed { index: usize, reason: String },
    /// Real time: alive, every release before `tick` done.
    Heartbeat { index: usize, tick: Tick },
    /// Real time: block `block` of the worker asked to stop at `tick` (`reason`).
    Stopped {
        index: usize,
        tick: Tick,
        block: usize,
        reason: String,
    },
}

/// A lockstep worker's progress, published after every window (history 1): every
/// release before `done` has run and its outputs are sent.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("DartProgress")]
#[repr(C)]
pub struct Progress {
    pub done: u64,
    /// The tick at which a block of the worker asked to stop (`u64::MAX`: none).
    pub stop_tick: u64,
    /// That block (graph index).
    pub stop_block: u64,
    /// Placement-independent digest of the worker's publications so far.
    pub digest: u64,
    /// Publications so far.
    pub publications: u64,
    reason: [u8; 96],
}

impl Progress {
    pub fn new(done: Tick) -> Self {
        Self {
            done,
            stop_tick: u64::MAX,
            stop_block: 0,
            digest: 0,
            publications: 0,
            reason: [0; 96],
        }
    }

    /// Records a stop request of block `block` at `tick`.
    pub fn with_stop(mut self, tick: Tick, block: usize, reason: &str) -> Self {
        self.stop_tick = tick;
        self.stop_block = block as u64;
        self.reason = text_bytes(reason);
        self
    }

    /// (tick, block, reason) of the stop request, if any.
    pub fn stop(&self) -> Option<(Tick, usize, String)> {
        (self.stop_tick != u64::MAX).then(|| {
            (
                self.stop_tick,
                self.stop_block as usize,
                text_str(&self.reason),
            )
        })
    }
}

impl Default for Progress {
    fn default() -> Self {
        Self::new(0)
    }
}

fn control_qos(publishers: usize, subscribers: usize, buffer: usize, workers: usize) -> Qos {
    Qos {
        buffer,
        max_publishers: publishers.max(1),
        max_subscribers: subscribers.max(1),
        borrowed: 2,
        loaned: 2,
        history: 0,
        max_nodes: workers + 1,
    }
}

/// Down: the coordinator publishes, every worker reads; a handful of messages per run.
fn down_qos(workers: usize) -> Qos {
    control_qos(1, workers, 8, workers)
}

/// Up: every worker publishes (Ready, heartbeats every 100 ms, Stopped, Done), the
/// coordinator drains at least every 100 ms.
fn up_qos(workers: usize) -> Qos {
    control_qos(workers, 1, 64, workers)
}

/// Progress: only the latest matters (an overwritten one is superseded, not lost).
fn progress_qos(workers: usize) -> Qos {
    Qos {
        history: 1,
        ..control_qos(1, workers, 4, workers)
    }
}

fn event(
    node: &Node<ipc::Service>,
    name: &str,
    workers: usize,
    create: bool,
) -> Result<EventFactory<ipc::Service>, IpcError> {
    let sn = service(name)?;
    let b = node
        .service_builder(&sn)
        .event()
        .max_notifiers(workers + 1)
        .max_listeners(1)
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

fn notifier(
    f: &EventFactory<ipc::Service>,
    what: &str,
) -> Result<Notifier<ipc::Service>, IpcError> {
    f.notifier_builder()
        .create()
        .map_err(iox(format!("notifier of {what}")))
}

fn listener(
    f: &EventFactory<ipc::Service>,
    what: &str,
) -> Result<Listener<ipc::Service>, IpcError> {
    f.listener_builder()
        .create()
        .map_err(iox(format!("listener of {what}")))
}

/// The services a side keeps open while it runs.
struct Services {
    _msgs: Vec<Wire<Msg>>,
    _progress: Vec<Wire<Progress>>,
    _events: Vec<EventFactory<ipc::Service>>,
}

/// What [`Coordinator::next`] saw.
#[derive(Debug)]
pub enum Event {
    Up(Up),
    /// Worker `index` (pid) ended.
    Exited {
        index: usize,
        pid: u32,
        status: ExitReport,
    },
    /// Nothing within the timeout.
    Timeout,
}

/// The launcher's side: creates the control services, spawns and supervises the
/// workers, relays what concerns all of them.
pub struct Coordinator {
    down: WirePublisher<Msg>,
    up: WireSubscriber<Msg>,
    /// The workers' doorbells (created here).
    bells: Doorbells,
    woken: Listener<ipc::Service>,
    progress: Vec<WireSubscriber<Progress>>,
    latest: Vec<Option<Progress>>,
    workers: Vec<Child>,
    exited: Vec<Option<ExitReport>>,
    expected: usize,
    graph_hash: u64,
    prefix: String,
    _services: Services,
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
        let dw = Wire::<Msg>::create(&node, &service(DOWN)?, down_qos(workers))?;
        let uw = Wire::<Msg>::create(&node, &service(UP)?, up_qos(workers))?;
        let events = vec![event(&node, WAKE_COORDINATOR, workers, true)?];
        let bells = Doorbells::create(domain.prefix(), workers)?;
        let mut pws = Vec::new();
        for i in 0..workers {
            pws.push(Wire::<Progress>::create(
                &node,
                &service(&progress_name(i))?,
                progress_qos(workers),
            )?);
        }
        let woken = listener(&events[0], "the coordinator's wake-ups")?;
        let progress = pws
            .iter()
            .map(|w| w.subscriber(Join::Late))
            .collect::<Result<_, _>>()?;
        Ok(Self {
            down: dw.publisher()?,
            up: uw.subscriber(Join::AtStart)?,
            bells,
            woken,
            progress,
            latest: vec![None; workers],
            workers: Vec::new(),
            exited: Vec::new(),
            expected: workers,
            graph_hash,
            prefix: domain.prefix().to_string(),
            _services: Services {
                _msgs: vec![dw, uw],
                _progress: pws,
                _events: events,
            },
            node,
        })
    }

    /// The coordinator's node (to create the data wires before spawning).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Spawns the next worker (index = number spawned so far) with the domain prefix,
    /// its index, the number of workers and the graph hash in its environment, and with
    /// SIGKILL as its parent-death signal: a worker never outlives a dead launcher.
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
            .env(WORKERS_ENV, self.expected.to_string())
            .env(GRAPH_ENV, format!("{:016x}", self.graph_hash));
        // SAFETY: between fork and exec only async-signal-safe calls: prctl.
        unsafe {
            std::os::unix::process::CommandExt::pre_exec(cmd, || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        self.workers.push(Child::spawn(cmd)?);
        self.exited.push(None);
        Ok(index)
    }

    /// The workers, by index (signals, pipes, exit status).
    pub fn workers(&mut self) -> &mut [Child] {
        &mut self.workers
    }

    /// How worker `i` ended, once [`Coordinator::next`] saw it.
    pub fn exit_of(&self, i: usize) -> Option<ExitReport> {
        self.exited.get(i).copied().flatten()
    }

    /// Waits for every worker's `Ready`, checking its index, pid, graph and version.
    /// A worker that fails or dies before it is ready ends the wait with its reason.
    pub fn wait_ready(&mut self, timeout: Duration) -> Result<(), IpcError> {
        if self.workers.len() != self.expected {
            return Err(IpcError::Invalid(format!(
                "{} of {} workers spawned",
                self.workers.len(),
                self.expected
            )));
        }
        let end = Instant::now() + timeout;
        let mut seen = vec![false; self.expected];
        while !seen.iter().all(|&b| b) {
            while let Some(m) = self.receive_up("waiting for the workers' Ready")? {
                self.check_ready(&m, &mut seen)?;
            }
            if seen.iter().all(|&b| b) {
                break;
            }
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                let silent: Vec<String> = (0..self.expected)
                    .filter(|&i| !seen[i])
                    .map(|i| format!("{i} (pid {})", self.workers[i].pid()))
                    .collect();
                return Err(IpcError::Timeout {
                    waiting: format!(
                        "waiting for the workers' Ready: no answer from worker {}",
                        silent.join(", ")
                    ),
                    timeout,
                });
            }
            if let Some((index, pid, status)) = self.sleep(left.min(SLICE))? {
                return Err(IpcError::ChildExited {
                    index,
                    pid,
                    status,
                    waiting: "waiting for the workers' Ready".into(),
                });
            }
        }
        Ok(())
    }

    /// Waits up to `timeout` for the `Ready` of every worker of a run whose nodes were
    /// started by hand or by systemd (`dart node --domain`, not spawned by this
    /// coordinator): each is checked (graph, version) and supervised through its pidfd
    /// ([`Child::attach`]); `joined(index, pid)` is called as each arrives. The start
    /// barrier: nothing starts before every worker is ready.
    pub fn wait_attach(
        &mut self,
        timeout: Duration,
        mut joined: impl FnMut(usize, u32),
    ) -> Result<(), IpcError> {
        if !self.workers.is_empty() {
            return Err(IpcError::Invalid(
                "workers were spawned: wait_ready, not wait_attach".into(),
            ));
        }
        let end = Instant::now() + timeout;
        let mut got: Vec<Option<Child>> = (0..self.expected).map(|_| None).collect();
        while got.iter().any(Option::is_none) {
            while let Some(m) = self.receive_up("waiting for the nodes' Ready")? {
                let i = m.index as usize;
                if m.kind == FAILED && i < self.expected {
                    return Err(IpcError::Protocol(format!(
                        "worker {i} (pid {}) failed before it was ready: {}",
                        m.pid,
                        text_str(&m.text)
                    )));
                }
                if m.kind != READY || i >= self.expected || got[i].is_some() {
                    return Err(IpcError::Protocol(format!(
                        "expected Ready from each worker, got kind {} from worker {i} (pid {}): \
                         two nodes of one process?",
                        m.kind, m.pid
                    )));
                }
                self.check_hash_version(i, &m)?;
                got[i] = Some(Child::attach(m.pid)?);
                joined(i, m.pid);
            }
            if got.iter().all(Option::is_some) {
                break;
            }
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                let silent: Vec<String> = (0..self.expected)
                    .filter(|&i| got[i].is_none())
                    .map(|i| i.to_string())
                    .collect();
                return Err(IpcError::Timeout {
                    waiting: format!(
                        "waiting for the nodes' Ready: no node of worker {} joined",
                        silent.join(", ")
                    ),
                    timeout,
                });
            }
            self.sleep(left.min(SLICE))?;
        }
        self.workers = got.into_iter().flatten().collect();
        self.exited = vec![None; self.expected];
        Ok(())
    }

    fn check_hash_version(&self, i: usize, m: &Msg) -> Result<(), IpcError> {
        let hash = self.graph_hash;
        if m.graph_hash != hash {
            return Err(IpcError::Protocol(format!(
                "worker {i} (pid {}) runs graph {:016x}, the coordinator graph {hash:016x}: \
                 not the same graph file, seed and parameters",
                m.pid, m.graph_hash
            )));
        }
        let v = text_str(&m.text);
        if v != VERSION {
            return Err(IpcError::Protocol(format!(
                "worker {i} (pid {}) is dart {v}, the coordinator dart {VERSION}",
                m.pid
            )));
        }
        Ok(())
    }

    fn check_ready(&self, m: &Msg, seen: &mut [bool]) -> Result<(), IpcError> {
        let i = m.index as usize;
        if m.kind == FAILED && i < self.expected {
            return Err(IpcError::Protocol(format!(
                "worker {i} (pid {}) failed before it was ready: {}",
                self.workers[i].pid(),
                text_str(&m.text)
            )));
        }
        if m.kind != READY || i >= self.expected || seen[i] {
            return Err(IpcError::Protocol(format!(
                "expected Ready from each worker, got kind {} from worker {i}",
                m.kind
            )));
        }
        let pid = self.workers[i].pid();
        if m.pid != pid {
            return Err(IpcError::Protocol(format!(
                "Ready of worker {i} came from pid {}, the worker is pid {pid}",
                m.pid
            )));
        }
        self.check_hash_version(i, m)?;
        seen[i] = true;
        Ok(())
    }

    fn receive_up(&mut self, waiting: &str) -> Result<Option<Msg>, IpcError> {
        let Some(r) = self.up.receive()? else {
            return Ok(None);
        };
        if r.lost > 0 {
            return Err(IpcError::Protocol(format!(
                "{} control messages lost {waiting}",
                r.lost
            )));
        }
        Ok(Some(*r.payload()))
    }

    /// Sleeps until a wake-up, a worker's death or `timeout`; returns a death (reaped).
    fn sleep(&mut self, timeout: Duration) -> Result<Option<(usize, u32, ExitReport)>, IpcError> {
        let mut died = None;
        {
            let ws = WaitSetBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .map_err(iox("creating a WaitSet"))?;
            let g_wake = ws
                .attach_notification(&self.woken)
                .map_err(iox("attaching the wake listener"))?;
            let mut g_dead = Vec::new();
            for (i, c) in self.workers.iter().enumerate() {
                if self.exited[i].is_none() {
                    g_dead.push((
                        i,
                        ws.attach_notification(c.pidfd())
                            .map_err(iox("attaching a worker's pidfd"))?,
                    ));
                }
            }
            let woken = &self.woken;
            ws.wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&g_wake) {
                        // consume the notification, or the WaitSet wakes at once again
                        let _ = woken.try_wait(|_| {});
                    }
                    if let Some((i, _)) = g_dead.iter().find(|(_, g)| id.has_event_from(g)) {
                        died.get_or_insert(*i);
                    }
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(iox("waiting in the coordinator's WaitSet"))?;
        }
        let Some(i) = died else { return Ok(None) };
        let c = &mut self.workers[i];
        // the pidfd is readable: the process has ended, reaping does not block
        let status = match c.wait_timeout(Duration::from_secs(1))? {
            Some(s) => s,
            None => {
                return Err(IpcError::Protocol(format!(
                    "worker {i}'s pidfd fired but it runs"
                )));
            }
        };
        self.exited[i] = Some(status);
        Ok(Some((i, c.pid(), status)))
    }

    /// The next thing that happens: a worker's message, a worker's death (seen at once
    /// through its pidfd; it is reaped), or nothing for `timeout`.
    pub fn next(&mut self, timeout: Duration) -> Result<Event, IpcError> {
        let end = Instant::now() + timeout;
        loop {
            if let Some(m) = self.receive_up("while running")? {
                return self.up_event(m);
            }
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(Event::Timeout);
            }
            if let Some((index, pid, status)) = self.sleep(left.min(SLICE))? {
                return Ok(Event::Exited { index, pid, status });
            }
        }
    }

    fn up_event(&self, m: Msg) -> Result<Event, IpcError> {
        let index = m.index as usize;
        if index >= self.expected {
            return Err(IpcError::Protocol(format!(
                "a message from worker {index} of {}",
                self.expected
            )));
        }
        Ok(Event::Up(match m.kind {
            DONE => Up::Done {
                index,
                tick: m.tick,
                exact: m.value != 0,
                summary: text_str(&m.text),
            },
            FAILED => Up::Failed {
                index,
                reason: text_str(&m.text),
            },
            HEARTBEAT => Up::Heartbeat {
                index,
                tick: m.tick,
            },
            STOPPED => Up::Stopped {
                index,
                tick: m.tick,
                block: m.value as usize,
                reason: text_str(&m.text),
            },
            k => {
                return Err(IpcError::Protocol(format!(
                    "unexpected message kind {k} from worker {index}"
                )));
            }
        }))
    }

    /// The latest progress worker `i` published (lockstep).
    pub fn progress(&mut self, i: usize) -> Result<Option<Progress>, IpcError> {
        let Some(sub) = self.progress.get_mut(i) else {
            return Ok(None);
        };
        while let Some(r) = sub.receive()? {
            self.latest[i] = Some(*r.payload());
        }
        Ok(self.latest[i])
    }

    /// Tells every worker `d` and wakes them.
    pub fn send(&mut self, d: Down) -> Result<(), IpcError> {
        let m = match d {
            Down::Start { t0_ns } => Msg {
                kind: START,
                tick: t0_ns,
                ..Msg::default()
            },
            Down::EndAt { tick, reason } => Msg {
                kind: END_AT,
                tick,
                text: text_bytes(&reason),
                ..Msg::default()
            },
            Down::Flush => Msg {
                kind: FLUSH,
                ..Msg::default()
            },
            Down::Died { index } => Msg {
                kind: DIED,
                index: index as u32,
                ..Msg::default()
            },
            Down::Stop => Msg {
                kind: STOP,
                ..Msg::default()
            },
        };
        self.down.publish(0, &m)?;
        for i in 0..self.expected {
            self.bells.ring(i);
        }
        Ok(())
    }

    /// Tells every worker to stop and waits up to `timeout` for each to exit; one that
    /// does not is killed. Returns how each ended, by index.
    pub fn stop(&mut self, timeout: Duration) -> Result<Vec<ExitReport>, IpcError> {
        self.send(Down::Stop)?;
        let end = Instant::now() + timeout;
        let mut out = Vec::new();
        for (i, c) in self.workers.iter_mut().enumerate() {
            let left = end.saturating_duration_since(Instant::now());
            let s = match c.wait_timeout(left)? {
                Some(s) => s,
                None => c.kill()?,
            };
            self.exited[i] = Some(s);
            out.push(s);
        }
        Ok(out)
    }
}

/// A worker's side: announces itself, publishes and reads progress, talks to the
/// coordinator.
pub struct Worker {
    down: WireSubscriber<Msg>,
    up: WirePublisher<Msg>,
    /// Every worker's doorbell (this one's is where it sleeps).
    bells: Doorbells,
    wake_coordinator: Notifier<ipc::Service>,
    progress_out: WirePublisher<Progress>,
    progress_in: Vec<Option<WireSubscriber<Progress>>>,
    latest: Vec<Option<Progress>>,
    index: usize,
    graph_hash: u64,
    /// A hand-started node's coordinator ([`COORDINATOR_ENV`]): its pid, its pidfd and
    /// when this worker last looked at it.
    coordinator: Option<(u32, super::supervise::PidFd, std::cell::Cell<Instant>)>,
    _services: Services,
    node: Node<ipc::Service>,
}

impl Worker {
    /// Opens the control services of the coordinator of `domain` as worker `index` of
    /// `workers`, on graph `graph_hash`.
    pub fn open(
        domain: &Domain,
        graph_hash: u64,
        index: usize,
        workers: usize,
    ) -> Result<Self, IpcError> {
        if index >= workers {
            return Err(IpcError::Invalid(format!(
                "worker index {index} of {workers} workers"
            )));
        }
        let node = domain.node(&format!("dart-worker-{index}"))?;
        // opening checks minimum sizes: what this one worker needs
        let dw = Wire::<Msg>::open(&node, &service(DOWN)?, down_qos(1))?;
        let uw = Wire::<Msg>::open(&node, &service(UP)?, up_qos(1))?;
        let ce = event(&node, WAKE_COORDINATOR, 0, false)?;
        let bells = Doorbells::open(domain.prefix(), workers)?;
        let mut events = Vec::new();
        let mut pws = Vec::new();
        for i in 0..workers {
            pws.push(Wire::<Progress>::open(
                &node,
                &service(&progress_name(i))?,
                progress_qos(1),
            )?);
        }
        let progress_in = pws
            .iter()
            .enumerate()
            .map(|(i, w)| (i != index).then(|| w.subscriber(Join::Late)).transpose())
            .collect::<Result<_, _>>()?;
        let progress_out = pws[index].publisher()?;
        let wake_coordinator = notifier(&ce, "the coordinator's wake-ups")?;
        events.push(ce);
        let coordinator = match std::env::var(COORDINATOR_ENV) {
            Ok(v) => {
                let pid = v
                    .parse::<u32>()
                    .map_err(|e| IpcError::Invalid(format!("{COORDINATOR_ENV}={v}: {e}")))?;
                let fd = super::supervise::PidFd::open(pid).map_err(|e| {
                    IpcError::Protocol(format!(
                        "the coordinator of domain `{}` (pid {pid}) is gone: {e}",
                        domain.prefix()
                    ))
                })?;
                Some((pid, fd, std::cell::Cell::new(Instant::now())))
            }
            Err(_) => None,
        };
        Ok(Self {
            down: dw.subscriber(Join::AtStart)?,
            up: uw.publisher()?,
            bells,
            wake_coordinator,
            progress_out,
            progress_in,
            latest: vec![None; workers],
            index,
            graph_hash,
            coordinator,
            _services: Services {
                _msgs: vec![dw, uw],
                _progress: pws,
                _events: events,
            },
            node,
        })
    }

    /// [`Worker::open`] with the domain, index and count a [`Coordinator::spawn`] put
    /// in the environment; `graph_hash` is the hash of the graph this worker loaded,
    /// which its `Ready` reports (the coordinator refuses another graph's worker).
    /// [`GRAPH_ENV`] holds the coordinator's hash: [`Worker::coordinator_hash`].
    pub fn from_env(graph_hash: u64) -> Result<(Domain, Self), IpcError> {
        let var = |k: &str| {
            std::env::var(k).map_err(|_| {
                IpcError::Invalid(format!(
                    "{k} is not set: not started by a coordinator (`dart launch`)"
                ))
            })
        };
        let num = |k: &str| -> Result<usize, IpcError> {
            var(k)?
                .parse::<usize>()
                .map_err(|e| IpcError::Invalid(format!("{k}: {e}")))
        };
        let index = num(WORKER_ENV)?;
        let workers = num(WORKERS_ENV)?;
        let d = Domain::from_env()?;
        let w = Self::open(&d, graph_hash, index, workers)?;
        Ok((d, w))
    }

    /// The graph hash the coordinator put in the environment ([`GRAPH_ENV`]).
    pub fn coordinator_hash() -> Option<u64> {
        u64::from_str_radix(&std::env::var(GRAPH_ENV).ok()?, 16).ok()
    }

    /// The worker index and count a coordinator put in the environment.
    pub fn env_index() -> Option<(usize, usize)> {
        let n = |k: &str| std::env::var(k).ok()?.parse::<usize>().ok();
        Some((n(WORKER_ENV)?, n(WORKERS_ENV)?))
    }

    pub fn index(&self) -> usize {
        self.index
    }

    /// The worker's node (to open the data wires).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    fn send_msg(&mut self, m: Msg) -> Result<(), IpcError> {
        self.up.publish(0, &m)?;
        self.wake_coordinator
            .notify()
            .map_err(iox("waking the coordinator"))?;
        Ok(())
    }

    /// Announces this worker (after its data ports exist) with `graph_hash`, the hash
    /// of the graph this worker loaded (the coordinator compares it with its own).
    pub fn ready(&mut self) -> Result<(), IpcError> {
        self.send_msg(Msg {
            kind: READY,
            index: self.index as u32,
            pid: std::process::id(),
            graph_hash: self.graph_hash,
            text: text_bytes(VERSION),
            ..Msg::default()
        })
    }

    /// Tells the coordinator `u` (the index in `u` is replaced by this worker's).
    pub fn send(&mut self, u: Up) -> Result<(), IpcError> {
        let index = self.index as u32;
        let m = match u {
            Up::Done {
                tick,
                exact,
                summary,
                ..
            } => Msg {
                kind: DONE,
                index,
                tick,
                value: u64::from(exact),
                text: text_bytes(&summary),
                ..Msg::default()
            },
            Up::Failed { reason, .. } => Msg {
                kind: FAILED,
                index,
                text: text_bytes(&reason),
                ..Msg::default()
            },
            Up::Heartbeat { tick, .. } => Msg {
                kind: HEARTBEAT,
                index,
                tick,
                ..Msg::default()
            },
            Up::Stopped {
                tick,
                block,
                reason,
                ..
            } => Msg {
                kind: STOPPED,
                index,
                tick,
                value: block as u64,
                text: text_bytes(&reason),
                ..Msg::default()
            },
        };
        if matches!(m.kind, HEARTBEAT) {
            // heartbeats are polled, they wake nobody
            self.up.publish(0, &m)?;
            return Ok(());
        }
        self.send_msg(m)
    }

    /// The coordinator's next message, if one is queued (never blocks).
    pub fn poll(&mut self) -> Result<Option<Down>, IpcError> {
        let Some(r) = self.down.receive()? else {
            return Ok(None);
        };
        if r.lost > 0 {
            return Err(IpcError::Protocol(format!(
                "worker {}: {} control messages lost",
                self.index, r.lost
            )));
        }
        let m = *r.payload();
        Ok(Some(match m.kind {
            START => Down::Start { t0_ns: m.tick },
            END_AT => Down::EndAt {
                tick: m.tick,
                reason: text_str(&m.text),
            },
            FLUSH => Down::Flush,
            DIED => Down::Died {
                index: m.index as usize,
            },
            STOP => Down::Stop,
            k => {
                return Err(IpcError::Protocol(format!(
                    "worker {}: unexpected message kind {k}",
                    self.index
                )));
            }
        }))
    }

    /// This worker's doorbell now. Read it *before* looking at what to wait for (the
    /// others' progress, the coordinator's messages), then [`Worker::wait`] with it:
    /// news that comes in between ends the wait at once (`doorbell.rs`: iceoryx2's
    /// events can lose a wake-up, the doorbell cannot).
    pub fn bell(&self) -> u32 {
        self.bells.seen(self.index)
    }

    /// Sleeps until another process rings this worker's doorbell after it read `seen`
    /// ([`Worker::bell`]) or `timeout` passes. May return early: look again.
    /// A hand-started node also looks, every [`COORDINATOR_CHECK`] at most, whether its
    /// coordinator still lives: its death is an error (a lockstep run would otherwise
    /// wait forever for windows nobody grants).
    pub fn wait(&self, seen: u32, timeout: Duration) -> Result<(), IpcError> {
        let timeout = match &self.coordinator {
            Some(_) => timeout.min(COORDINATOR_CHECK),
            None => timeout,
        };
        self.bells.wait(self.index, seen, timeout);
        if let Some((pid, fd, last)) = &self.coordinator {
            let now = Instant::now();
            if now.duration_since(last.get()) >= COORDINATOR_CHECK {
                last.set(now);
                if fd.has_ended() {
                    return Err(IpcError::CoordinatorDied { pid: *pid });
                }
            }
        }
        Ok(())
    }

    /// Waits up to `timeout` for the coordinator's next message.
    pub fn next(&mut self, timeout: Duration) -> Result<Down, IpcError> {
        let end = Instant::now() + timeout;
        loop {
            let seen = self.bell();
            if let Some(d) = self.poll()? {
                return Ok(d);
            }
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(IpcError::Timeout {
                    waiting: format!(
                        "worker {} waited for its coordinator (the launcher)",
                        self.index
                    ),
                    timeout,
                });
            }
            self.wait(seen, left)?;
        }
    }

    /// Publishes this worker's progress and wakes the workers in `wake` (those that
    /// may be waiting for it).
    pub fn publish_progress(&mut self, p: &Progress, wake: &[usize]) -> Result<(), IpcError> {
        self.progress_out.publish(p.done, p)?;
        for &i in wake {
            if i != self.index && i < self.latest.len() {
                self.bells.ring(i);
            }
        }
        Ok(())
    }

    /// Rings worker `i`'s doorbell (after publishing what it may wait for).
    pub fn ring(&self, i: usize) {
        if i != self.index && i < self.latest.len() {
            self.bells.ring(i);
        }
    }

    /// Wakes the coordinator (it reads progress when it is woken).
    pub fn wake_coordinator(&self) -> Result<(), IpcError> {
        self.wake_coordinator
            .notify()
            .map(|_| ())
            .map_err(iox("waking the coordinator"))
    }

    /// The latest progress worker `i` published, if any.
    pub fn progress_of(&mut self, i: usize) -> Result<Option<Progress>, IpcError> {
        let Some(Some(sub)) = self.progress_in.get_mut(i) else {
            return Ok(None);
        };
        while let Some(r) = sub.receive()? {
            self.latest[i] = Some(*r.payload());
        }
        Ok(self.latest[i])
    }
}
