//! What a real-time worker process runs (docs/multiprocess.md "Real time"): the
//! rate-monotonic executor for the blocks of its process, started at the one start time
//! of the run, with a [`Link`] to the other processes:
//!
//! * every output another process (or the recorder) reads is sent when its release
//!   ends, stamped with its publication tick; then the block's progress (releases
//!   completed) on `dart/<hash>/<block>/progress`;
//! * every class thread that reads a channel of another process polls its subscriber
//!   (never waits: no event, no WaitSet on the real-time path) before its releases, files
//!   the samples into its own LET ring by publication tick, and learns how far the
//!   producer has got, so that a sample due at or before `t` and not there at `t` is a
//!   LET violation, and a producer that wrote nothing is told from one that is late;
//! * a control thread (normal priority) talks to the launcher: heartbeats every 100 ms,
//!   the end of the run when a block of another process asked to stop.
//!
//! The recorder process polls every wire and every producer's progress every
//! [`RECORDER_POLL`] and writes publications in tick order (ties: channel order) once
//! every live producer is past them.

use super::control::{Down, Up, Worker};
use super::erased::{AnyPublisher, AnySubscriber, AnyWire, open_any};
use super::lockstep::{START_TIMEOUT, wait_start};
use super::plan::Plan;
use super::wire::{Join, Wire, WirePublisher, WireSubscriber};
use super::{Domain, IpcError, ZeroCopySend};
use crate::exec::{ClassLink, Inbox, Link, Observer, RtConfig, RtExecutor, RtReport, RunEnd};
use crate::graph::Graph;
use crate::msg::AnySlot;
use crate::time::Tick;
use iceoryx2::prelude::*;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// How often the recorder polls, and how often a worker sends a heartbeat.
pub const RECORDER_POLL: Duration = Duration::from_millis(5);
pub const HEARTBEAT: Duration = Duration::from_millis(100);

/// What the queues assume of the recorder's polling (a loaded machine may stretch
/// [`RECORDER_POLL`] a lot): 100 ms.
pub fn recorder_poll_ticks(base_hz: u64) -> Tick {
    (base_hz / 10).max(1)
}

/// A block's progress in real time: it has completed `completed` releases (and sent
/// their outputs).
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[type_name("DartBlockProgress")]
#[repr(C)]
pub struct BlockProgress {
    pub completed: u64,
}

fn service(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| IpcError::Iceoryx {
        what: format!("service name `{name}`"),
        detail: format!("{e:?}"),
    })
}

/// The real-time services of a run: the crossing channels and their producers' progress.
pub type Services = (Vec<Box<dyn AnyWire>>, Vec<Wire<BlockProgress>>);

/// Creates every real-time service of `plan` (the launcher): the crossing channels and
/// the progress of their producers. Keep the result alive for the run.
pub fn create_services(
    plan: &Plan,
    node: &Node<ipc::Service>,
    base_hz: u64,
) -> Result<Services, IpcError> {
    let poll = recorder_poll_ticks(base_hz);
    let mut wires = Vec::new();
    for ch in plan.crossing() {
        let msg = plan.wiring.channels[ch].msg;
        wires.push(super::erased::create_any(
            msg,
            node,
            &service(&plan.service(ch))?,
            plan.realtime_qos(ch, poll),
        )?);
    }
    let mut progress = Vec::new();
    for b in 0..plan.block_process.len() {
        if plan.has_progress(b) {
            progress.push(Wire::<BlockProgress>::create(
                node,
                &service(&plan.progress_service(b))?,
                plan.progress_qos(b, poll),
            )?);
        }
    }
    Ok((wires, progress))
}

/// The link of one worker: opens each class thread's ports.
struct IpcLink {
    plan: Plan,
    node: Arc<Node<ipc::Service>>,
    poll: Tick,
    /// Send or receive errors in class threads (they cannot print).
    errors: Arc<AtomicU64>,
}

/// One producer block of another process, as one class sees it.
struct Upstream {
    block: usize,
    progress: WireSubscriber<BlockProgress>,
    completed: u64,
}

/// An outside channel a class reads: (channel, subscriber, scratch slot).
type ClassInput = (usize, Box<dyn AnySubscriber>, Box<dyn AnySlot>);

struct IpcClassLink {
    /// Outside channels this class reads: (channel, subscriber, scratch slot).
    inputs: Vec<ClassInput>,
    upstream: Vec<Upstream>,
    /// Per channel: a publisher when another process reads it.
    outputs: BTreeMap<usize, Box<dyn AnyPublisher>>,
    /// Per local block with a progress service.
    progress: BTreeMap<usize, WirePublisher<BlockProgress>>,
    errors: Arc<AtomicU64>,
    _wires: Vec<Box<dyn AnyWire>>,
    _progress_wires: Vec<Wire<BlockProgress>>,
}

impl Link for IpcLink {
    fn open(
        &self,
        _rate_hz: u32,
        blocks: &[usize],
        inputs: &[usize],
    ) -> Result<Box<dyn ClassLink>, String> {
        let e = |e: IpcError| e.to_string();
        let p = &self.plan;
        let mut wires = Vec::new();
        let mut pwires = Vec::new();
        let mut ins = Vec::new();
        let mut upstream: Vec<Upstream> = Vec::new();
        for &ch in inputs {
            let c = &p.wiring.channels[ch];
            let q = p.realtime_qos(ch, self.poll);
            let w =
                open_any(c.msg, &self.node, &service(&p.service(ch)).map_err(e)?, q).map_err(e)?;
            ins.push((ch, w.subscriber(Join::Late).map_err(e)?, c.msg.new_slot()));
            wires.push(w);
            if !upstream.iter().any(|u| u.block == c.block) {
                let pw = Wire::<BlockProgress>::open(
                    &self.node,
                    &service(&p.progress_service(c.block)).map_err(e)?,
                    p.progress_qos(c.block, self.poll),
                )
                .map_err(e)?;
                upstream.push(Upstream {
                    block: c.block,
                    progress: pw.subscriber(Join::Late).map_err(e)?,
                    completed: 0,
                });
                pwires.push(pw);
            }
        }
        let mut outputs = BTreeMap::new();
        let mut progress = BTreeMap::new();
        for &b in blocks {
            for ch in p.wiring.outputs(b) {
                if p.channels[ch].remote.is_empty() {
                    continue;
                }
                let c = &p.wiring.channels[ch];
                let q = p.realtime_qos(ch, self.poll);
                let w = open_any(c.msg, &self.node, &service(&p.service(ch)).map_err(e)?, q)
                    .map_err(e)?;
                outputs.insert(ch, w.publisher().map_err(e)?);
                wires.push(w);
            }
            if p.has_progress(b) {
                let pw = Wire::<BlockProgress>::open(
                    &self.node,
                    &service(&p.progress_service(b)).map_err(e)?,
                    p.progress_qos(b, self.poll),
                )
                .map_err(e)?;
                progress.insert(b, pw.publisher().map_err(e)?);
                pwires.push(pw);
            }
        }
        Ok(Box::new(IpcClassLink {
            inputs: ins,
            upstream,
            outputs,
            progress,
            errors: self.errors.clone(),
            _wires: wires,
            _progress_wires: pwires,
        }))
    }
}

impl ClassLink for IpcClassLink {
    fn poll(&mut self, _t: Tick, inbox: &mut Inbox<'_>) {
        // progress first: whatever it counts was sent before it, so the data drained
        // below holds every sample of those releases
        for u in &mut self.upstream {
            loop {
                match u.progress.receive() {
                    Ok(Some(r)) => u.completed = u.completed.max(r.payload().completed),
                    Ok(None) => break,
                    Err(_) => {
                        self.errors.fetch_add(1, Ordering::Relaxed);
                        break;
                    }
                }
            }
        }
        for (ch, sub, scratch) in &mut self.inputs {
            loop {
                match sub.receive_into(&mut **scratch) {
                    Ok(Some((_, lost))) => {
                        if lost > 0 {
                            inbox.lost(lost);
                        }
                        inbox.file(*ch, &**scratch);
                    }
                    Ok(None) => break,
                    Err(_) => {
                        self.errors.fetch_add(1, Ordering::Relaxed);
                        break;
                    }
                }
            }
        }
        for u in &self.upstream {
            inbox.completed(u.block, u.completed);
        }
    }

    fn output(&mut self, _block: usize, ch: usize, stamp: Tick, slot: &dyn AnySlot) {
        if let Some(p) = self.outputs.get_mut(&ch)
            && p.publish(stamp, slot).is_err()
        {
            self.errors.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn completed(&mut self, block: usize, releases: u64) {
        if let Some(p) = self.progress.get_mut(&block)
            && p.publish(
                releases,
                &BlockProgress {
                    completed: releases,
                },
            )
            .is_err()
        {
            self.errors.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// How a real-time worker ended.
pub struct RtWorkerEnd {
    pub report: RtReport,
    /// Send or receive errors between processes.
    pub link_errors: u64,
}

/// What a process that also talks to the outside runs in place of the bare executor
/// run (`dart launch --sim`'s bridge, docs/hil.md): given the executor at the run's
/// start time (its device nodes' sources and sinks still to take) and the worker's link
/// to the other processes (through which it sends what those nodes publish), it runs
/// `ex.run(end, ..)` among its own threads and returns the report.
pub trait RunHook {
    fn run(
        &mut self,
        ex: &mut RtExecutor,
        link: Arc<dyn Link>,
        end: Tick,
        obs: Option<&mut dyn Observer>,
    ) -> RtReport;
}

/// Runs worker `w`'s blocks in real time from the launcher's start time until `end`,
/// a stop request (its own blocks', or another process's through the launcher) or the
/// launcher's `Stop`. The control thread announces the worker, relays the start time,
/// sends heartbeats and finally `Done` with the verdict. `None`: told to stop before
/// the start.
pub fn run_realtime_worker(
    plan: &Plan,
    w: usize,
    graph: Graph,
    seed: u64,
    cfg: RtConfig,
    end: Tick,
    record: Option<&mut dyn Observer>,
) -> Result<Option<RtWorkerEnd>, IpcError> {
    run_realtime_worker_hooked(plan, w, graph, seed, cfg, end, record, None)
}

/// [`run_realtime_worker`], the run made by `hook` ([`RunHook`]) when there is one.
#[allow(clippy::too_many_arguments)]
pub fn run_realtime_worker_hooked(
    plan: &Plan,
    w: usize,
    graph: Graph,
    seed: u64,
    cfg: RtConfig,
    end: Tick,
    record: Option<&mut dyn Observer>,
    hook: Option<&mut dyn RunHook>,
) -> Result<Option<RtWorkerEnd>, IpcError> {
    let domain = Domain::from_env()?;
    let node = Arc::new(domain.node(&format!("dart-data-{w}"))?);
    let mut ex = RtExecutor::new_placed(graph, seed, cfg, |b| plan.block_process[b] == w)
        .map_err(|e| IpcError::Invalid(e.to_string()))?;
    for warn in ex.warnings() {
        eprintln!("[{}] warning: {warn}", plan.processes[w]);
    }
    let errors = Arc::new(AtomicU64::new(0));
    let link: Arc<dyn Link> = Arc::new(IpcLink {
        plan: plan.clone(),
        node,
        poll: recorder_poll_ticks(ex.graph.time.base_hz),
        errors: errors.clone(),
    });
    ex.set_link(link.clone());
    let stop = ex.stop_handle();
    let hash = plan.hash;
    let (tx_start, rx_start) = std::sync::mpsc::channel::<Result<Option<u64>, IpcError>>();
    let (tx_end, rx_end) = std::sync::mpsc::channel::<Up>();
    let control = std::thread::Builder::new()
        .name("dart-control".into())
        .spawn(move || -> Result<(), IpcError> {
            let (_d, mut worker) = match Worker::from_env(hash) {
                Ok(x) => x,
                Err(e) => {
                    let _ = tx_start.send(Err(IpcError::Invalid(e.to_string())));
                    return Err(e);
                }
            };
            let r = worker.ready().and_then(|()| wait_start(&mut worker));
            let started = matches!(r, Ok(Some(_)));
            let _ = tx_start.send(r);
            if !started {
                return Ok(());
            }
            let mut last_beat = Instant::now() - HEARTBEAT;
            loop {
                let seen = worker.bell();
                while let Some(d) = worker.poll()? {
                    match d {
                        Down::EndAt { tick, .. } => stop.end_before(tick),
                        Down::Stop => stop.interrupt(),
                        Down::Start { .. } | Down::Died { .. } | Down::Flush => {}
                    }
                }
                match rx_end.try_recv() {
                    Ok(up) => {
                        if let Up::Stopped { .. } = up {
                            worker.send(up)?;
                            continue;
                        }
                        worker.send(up)?;
                        // wait for the launcher's Stop
                        loop {
                            if worker.next(START_TIMEOUT)? == Down::Stop {
                                return Ok(());
                            }
                        }
                    }
                    Err(std::sync::mpsc::TryRecvError::Disconnected) => return Ok(()),
                    Err(std::sync::mpsc::TryRecvError::Empty) => {}
                }
                if last_beat.elapsed() >= HEARTBEAT {
                    let tick = stop.progress();
                    worker.send(Up::Heartbeat { index: w, tick })?;
                    last_beat = Instant::now();
                }
                worker.wait(seen, Duration::from_millis(20))?;
            }
        })
        .map_err(|e| IpcError::Invalid(format!("cannot start the control thread: {e}")))?;
    let t0 = match rx_start.recv() {
        Ok(Ok(Some(t0))) => t0,
        Ok(Ok(None)) => {
            let _ = control.join();
            return Ok(None);
        }
        Ok(Err(e)) => {
            let _ = control.join();
            return Err(e);
        }
        Err(_) => {
            return Err(IpcError::Protocol("the control thread ended".into()));
        }
    };
    ex.set_start(t0);
    // `--record-each`: this process's own publications only (the others record theirs)
    let mut own = record.map(|inner| OwnOnly {
        own: (0..plan.channels.len())
            .map(|c| plan.channels[c].producer == w)
            .collect(),
        inner,
    });
    let obs = own.as_mut().map(|o| o as &mut dyn Observer);
    let report = match hook {
        Some(h) => h.run(&mut ex, link, end, obs),
        None => ex.run(end, obs),
    };
    if let RunEnd::Stopped { tick, reason } = &report.end
        && reason != "interrupted"
    {
        // (in real time the block is not needed: the earliest tick wins, and two
        // stops at one tick in two processes are not ordered by the wall clock anyway)
        let _ = tx_end.send(Up::Stopped {
            index: w,
            tick: *tick,
            block: 0,
            reason: reason.clone(),
        });
    }
    let link_errors = errors.load(Ordering::Acquire);
    let exact = report.outputs_exact() && link_errors == 0;
    let summary = if report.reproducible() && link_errors == 0 {
        "reproducible".to_string()
    } else {
        let mut s = format!("not reproducible: {}", report.verdict_counts());
        if link_errors > 0 {
            s.push_str(&format!(", {link_errors} errors between processes"));
        }
        s
    };
    let _ = tx_end.send(Up::Done {
        index: w,
        tick: report.end.tick(),
        exact,
        summary,
    });
    match control.join() {
        Ok(r) => r?,
        Err(_) => return Err(IpcError::Protocol("the control thread panicked".into())),
    }
    Ok(Some(RtWorkerEnd {
        report,
        link_errors,
    }))
}

/// Passes on the publications of one process's own channels.
struct OwnOnly<'a> {
    own: Vec<bool>,
    inner: &'a mut dyn Observer,
}

impl Observer for OwnOnly<'_> {
    fn published(&mut self, tick: Tick, channel: usize, slot: &dyn AnySlot) {
        if self.own.get(channel).copied().unwrap_or(false) {
            self.inner.published(tick, channel, slot);
        }
    }
}

/// How the real-time recorder ended.
pub struct RtRecorderEnd {
    pub end: RunEnd,
    pub written: u64,
    /// Samples lost in the recorder's queues (the recording is incomplete).
    pub lost: u64,
}

/// The real-time recorder: polls every wire and producer progress, hands publications
/// to `obs` in tick order once every live producer is past them, until the launcher's
/// `Flush` (everyone else has ended). Publications at or after the end of the run (the
/// requested end, or the tick after the earliest stop) are not written.
pub fn run_realtime_recorder(
    worker: &mut Worker,
    plan: &Plan,
    obs: &mut dyn Observer,
    base_hz: u64,
    end: Tick,
) -> Result<Option<RtRecorderEnd>, IpcError> {
    let w = worker.index();
    let poll = recorder_poll_ticks(base_hz);
    let mut wires = Vec::new();
    let mut subs: Vec<(usize, Box<dyn AnySubscriber>)> = Vec::new();
    for ch in plan.inputs_of(w) {
        let c = &plan.wiring.channels[ch];
        let wire = open_any(
            c.msg,
            worker.node(),
            &service(&plan.service(ch))?,
            plan.realtime_qos(ch, poll),
        )?;
        subs.push((ch, wire.subscriber(Join::AtStart)?));
        wires.push(wire);
    }
    // every producer block: (block, its process, progress subscriber, completed)
    let mut producers = Vec::new();
    let mut pwires = Vec::new();
    for b in 0..plan.block_process.len() {
        if !plan.has_progress(b) {
            continue;
        }
        let pw = Wire::<BlockProgress>::open(
            worker.node(),
            &service(&plan.progress_service(b))?,
            plan.progress_qos(b, poll),
        )?;
        producers.push((
            b,
            plan.block_process[b],
            pw.subscriber(Join::AtStart)?,
            0u64,
        ));
        pwires.push(pw);
    }
    let deadline = |b: usize| {
        plan.wiring
            .outputs(b)
            .next()
            .map_or(1, |c| plan.wiring.channels[c].deadline)
    };
    let mut pool: Vec<Vec<Box<dyn AnySlot>>> = (0..plan.wiring.channels.len())
        .map(|_| Vec::new())
        .collect();
    let mut pending: BTreeMap<(Tick, usize), Box<dyn AnySlot>> = BTreeMap::new();
    worker.ready()?;
    if wait_start(worker)?.is_none() {
        return Ok(None);
    }
    let mut dead = vec![false; plan.processes.len()];
    let mut limit = end;
    let mut stop: Option<(Tick, String)> = None;
    let mut flush = false;
    let (mut written, mut lost) = (0u64, 0u64);
    let mut last_beat = Instant::now();
    loop {
        while let Some(d) = worker.poll()? {
            match d {
                Down::EndAt { tick, reason } => {
                    if tick < limit {
                        limit = tick;
                        stop = Some((tick.saturating_sub(1), reason));
                    }
                }
                Down::Died { index } => {
                    if let Some(x) = dead.get_mut(index) {
                        *x = true;
                    }
                }
                Down::Flush => flush = true,
                Down::Stop => return Err(IpcError::Protocol("stopped before the flush".into())),
                Down::Start { .. } => {}
            }
        }
        for (_, _, sub, completed) in &mut producers {
            while let Some(r) = sub.receive()? {
                *completed = (*completed).max(r.payload().completed);
            }
        }
        for (ch, sub) in &mut subs {
            loop {
                let mut slot = pool[*ch]
                    .pop()
                    .unwrap_or_else(|| plan.wiring.channels[*ch].msg.new_slot());
                let Some((h, l)) = sub.receive_into(&mut *slot)? else {
                    pool[*ch].push(slot);
                    break;
                };
                lost += l;
                pending.insert((h.publish_tick, *ch), slot);
            }
        }
        // every live producer has sent every publication at a tick <= its horizon
        let horizon = if flush {
            Tick::MAX
        } else {
            producers
                .iter()
                .filter(|(_, p, _, _)| !dead[*p])
                .map(|(b, _, _, k)| (k * plan.period(*b) + deadline(*b)).saturating_sub(1))
                .min()
                .unwrap_or(Tick::MAX)
        };
        while let Some(entry) = pending.first_entry() {
            let (t, ch) = *entry.key();
            if t > horizon {
                break;
            }
            let slot = entry.remove();
            if t < limit {
                obs.published(t, ch, &*slot);
                written += 1;
            }
            pool[ch].push(slot);
        }
        if flush {
            break;
        }
        if last_beat.elapsed() >= HEARTBEAT {
            let tick = if horizon == Tick::MAX { end } else { horizon };
            worker.send(Up::Heartbeat { index: w, tick })?;
            last_beat = Instant::now();
        }
        std::thread::sleep(RECORDER_POLL);
    }
    let end = match stop {
        Some((tick, reason)) => RunEnd::Stopped { tick, reason },
        None => RunEnd::Duration { tick: end },
    };
    drop(wires);
    drop(pwires);
    Ok(Some(RtRecorderEnd { end, written, lost }))
}
