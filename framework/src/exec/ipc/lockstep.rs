//! What a lockstep worker process runs (docs/multiprocess.md "The window protocol"):
//! the blocks of its process in a [`Runtime`], window after window, with the outputs
//! other processes read sent at release and the samples it reads from them fed by
//! publication tick; and what the recorder process runs: every publication of every
//! process, written in the order a single process publishes them.
//!
//! A window of worker `W` (see [`Plan::limit`]):
//!
//! 1. read every other worker's [`Progress`] (a stop request lowers the end of the run
//!    to the tick after it);
//! 2. compute `X`; when it is not beyond `D_W`, sleep until a neighbour wakes it;
//! 3. drain the subscribers of its inputs into the runtime's feeds (a sample sent before
//!    a progress message is in the queue once the progress is read);
//! 4. run releases `D_W .. X` in the single-process canonical order; every output that
//!    another process reads is sent when it is written, stamped with its publication
//!    tick (release + deadline);
//! 5. publish `Progress{done: X}` and wake the neighbours.

use super::IpcError;
use super::control::{Down, Progress, Worker};
use super::erased::{AnyPublisher, AnySubscriber, open_any};
use super::plan::Plan;
use super::wire::Join;
use crate::exec::{Observer, RunEnd, Runtime};
use crate::msg::{AnySlot, fnv1a};
use crate::time::Tick;
use std::collections::BTreeMap;
use std::time::Duration;

/// How long a worker waits for the coordinator's `Start` after `Ready`.
pub const START_TIMEOUT: Duration = Duration::from_secs(120);
/// How long a worker sleeps between two looks at the coordinator while it waits for
/// its neighbours (a wake-up ends the sleep at once).
const NAP: Duration = Duration::from_millis(500);

/// A placement-independent digest of publications: the wrapping sum, over every
/// publication, of a hash of (channel, tick, CDR bytes). The same for a single-process
/// run and for the sum of the workers' digests of a multi-process one.
#[derive(Default)]
pub struct PublicationDigest {
    pub digest: u64,
    pub publications: u64,
    buf: Vec<u8>,
}

impl PublicationDigest {
    pub fn add(&mut self, tick: Tick, channel: usize, slot: &dyn AnySlot) {
        self.buf.clear();
        self.buf.extend_from_slice(&(channel as u64).to_le_bytes());
        self.buf.extend_from_slice(&tick.to_le_bytes());
        slot.encode(&mut self.buf);
        self.digest = self.digest.wrapping_add(fnv1a(&self.buf));
        self.publications += 1;
    }
}

impl Observer for PublicationDigest {
    fn published(&mut self, tick: Tick, channel: usize, slot: &dyn AnySlot) {
        self.add(tick, channel, slot);
    }
}

/// How a worker's share of a run ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WorkerEnd {
    /// Every release before this tick has run.
    pub done: Tick,
    /// The end of the run as this worker knows it: the requested end, or the tick
    /// after the earliest stop request.
    pub end: Tick,
    /// The earliest stop request known: (tick, block, reason).
    pub stop: Option<(Tick, usize, String)>,
    /// [`PublicationDigest`] of this worker's own publications before `end`.
    pub digest: u64,
    pub publications: u64,
    pub windows: u64,
}

/// Waits for the coordinator's `Start`; `false`: told to stop first.
pub fn wait_start(worker: &mut Worker) -> Result<Option<u64>, IpcError> {
    loop {
        match worker.next(START_TIMEOUT)? {
            Down::Start { t0_ns } => return Ok(Some(t0_ns)),
            Down::Stop => return Ok(None),
            Down::EndAt { .. } | Down::Died { .. } | Down::Flush => {}
        }
    }
}

/// Waits for the coordinator's `Stop` (after `Done`).
pub fn wait_stop(worker: &mut Worker) -> Result<(), IpcError> {
    loop {
        if worker.next(START_TIMEOUT)? == Down::Stop {
            return Ok(());
        }
    }
}

/// Keeps the earlier stop request.
fn earlier(a: &mut Option<(Tick, usize, String)>, b: Option<(Tick, usize, String)>) {
    if let Some(b) = b
        && a.as_ref().is_none_or(|a| (b.0, b.1) < (a.0, a.1))
    {
        *a = Some(b);
    }
}

/// What the others have done, as this worker last read it.
struct Peers {
    done: Vec<Tick>,
    stop: Option<(Tick, usize, String)>,
}

impl WorkerEnd {
    /// How the run ended, for a log's end record: the earliest stop request before the
    /// requested end `end`, else the duration (what `dart run` records).
    pub fn run_end(&self, end: Tick) -> RunEnd {
        match &self.stop {
            Some((tick, _, reason)) if *tick < end => RunEnd::Stopped {
                tick: *tick,
                reason: reason.clone(),
            },
            _ => RunEnd::Duration { tick: end },
        }
    }
}

impl Peers {
    fn read(&mut self, worker: &mut Worker) -> Result<(), IpcError> {
        for j in 0..self.done.len() {
            if j == worker.index() {
                continue;
            }
            if let Some(p) = worker.progress_of(j)? {
                self.done[j] = self.done[j].max(p.done);
                earlier(&mut self.stop, p.stop());
            }
        }
        Ok(())
    }

    /// Waits for worker `w`'s next window: `Some(limit)` once the others' progress lets
    /// it run its ticks up to `limit` (beyond what it has done), `None` when the run has ended (its end
    /// tick or a peer's stop reached). Reads the coordinator meanwhile ([`check_down`]).
    fn next_window(
        &mut self,
        worker: &mut Worker,
        plan: &Plan,
        w: usize,
        end: Tick,
    ) -> Result<Option<Tick>, IpcError> {
        loop {
            // the doorbell first: progress published after this read rings it
            let seen = worker.bell();
            self.read(worker)?;
            check_down(worker)?;
            let e = self.end(end);
            let d = self.done[w];
            if d >= e {
                return Ok(None);
            }
            let x = plan.limit(w, &self.done, e);
            if x > d {
                return Ok(Some(x));
            }
            worker.wait(seen, NAP)?;
        }
    }

    fn end(&self, end: Tick) -> Tick {
        self.stop
            .as_ref()
            .map_or(end, |s| end.min(s.0.saturating_add(1)))
    }
}

/// Reads the coordinator's messages: `Stop` or a peer's death end a lockstep run.
fn check_down(worker: &mut Worker) -> Result<(), IpcError> {
    while let Some(d) = worker.poll()? {
        match d {
            Down::Stop => {
                return Err(IpcError::Protocol(
                    "the launcher stopped the run before it ended".into(),
                ));
            }
            Down::Died { index } => {
                return Err(IpcError::Protocol(format!(
                    "worker {index} died: a lockstep run cannot go on without it"
                )));
            }
            Down::Start { .. } | Down::EndAt { .. } | Down::Flush => {}
        }
    }
    Ok(())
}

/// Sends the outputs other processes read when they are written, and digests (and
/// records, with `--record-each`) this worker's own publications.
struct Outlet<'a> {
    publishers: Vec<Option<Box<dyn AnyPublisher>>>,
    own: Vec<bool>,
    digest: PublicationDigest,
    record: Option<&'a mut dyn Observer>,
    /// Own publications waiting for the end of the run to be known up to their tick
    /// (a stop in another process may end the run before them).
    pending: BTreeMap<(Tick, usize), Box<dyn AnySlot>>,
    new_slot: Vec<crate::msg::MsgType>,
    error: Option<IpcError>,
}

impl Outlet<'_> {
    /// Hands the pending publications stamped before `limit` to the recorder.
    fn flush(&mut self, limit: Tick) {
        let Some(r) = self.record.as_deref_mut() else {
            return;
        };
        while let Some(e) = self.pending.first_entry() {
            let (t, ch) = *e.key();
            if t >= limit {
                break;
            }
            let slot = e.remove();
            r.published(t, ch, &*slot);
        }
    }
}

impl Observer for Outlet<'_> {
    fn published(&mut self, tick: Tick, channel: usize, slot: &dyn AnySlot) {
        if self.own.get(channel).copied().unwrap_or(false) {
            self.digest.add(tick, channel, slot);
            if self.record.is_some() {
                let mut copy = self.new_slot[channel].new_slot();
                copy.copy_value_from(slot);
                copy.set_tick(slot.tick());
                self.pending.insert((tick, channel), copy);
            }
        }
    }
    fn released(&mut self, stamp: Tick, channel: usize, slot: &dyn AnySlot) {
        if let Some(Some(p)) = self.publishers.get_mut(channel)
            && let Err(e) = p.publish(stamp, slot)
        {
            self.error.get_or_insert(e);
        }
    }
}

/// What a [`WindowHook`] lets its worker do next.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum HookStep {
    /// Run windows up to (not past) this tick.
    RunTo(Tick),
    /// End the run at the tick the hook was called with (a stop request of `block`).
    Stop { block: usize, reason: String },
}

/// A per-window hook of a lockstep worker (the hardware-in-the-loop bridge of `dart
/// launch --sim`, docs/hil.md): called after `Start` with `done` 0 and after every
/// window the worker ran to its end, when every release before `done` has run and
/// before the worker publishes that progress. It may inject samples into `rt` (and
/// send them to the other processes that read them through `out.released(tick, ch,
/// slot)`, stamped with their publication tick) and bounds the next window.
pub trait WindowHook {
    fn window(
        &mut self,
        rt: &mut Runtime,
        done: Tick,
        out: &mut dyn Observer,
    ) -> Result<HookStep, IpcError>;
    /// The worker's share of the run has ended at `done` (its end, or a stop anywhere).
    fn finish(&mut self, rt: &mut Runtime, done: Tick) -> Result<(), IpcError>;
}

/// Runs worker `w`'s blocks (`rt`, built with [`Runtime::new_placed`] for them) until
/// `end` or the earliest stop request of any worker. Opens the data ports, announces
/// the worker, waits for `Start`; does not send `Done` (the caller does, with what it
/// adds). `record`: gets this worker's own publications, in the order it makes them
/// (`dart launch --record-each`). `None`: told to stop before the start.
pub fn run_worker(
    worker: &mut Worker,
    plan: &Plan,
    rt: Runtime,
    end: Tick,
    record: Option<&mut dyn Observer>,
) -> Result<Option<WorkerEnd>, IpcError> {
    run_worker_hooked(worker, plan, rt, end, record, None)
}

/// [`run_worker`] with a [`WindowHook`] around every window.
pub fn run_worker_hooked(
    worker: &mut Worker,
    plan: &Plan,
    mut rt: Runtime,
    end: Tick,
    record: Option<&mut dyn Observer>,
    mut hook: Option<&mut dyn WindowHook>,
) -> Result<Option<WorkerEnd>, IpcError> {
    let w = worker.index();
    let n = plan.processes.len();
    let channels = plan.wiring.channels.len();
    let mut wires = Vec::new();
    let mut subs: Vec<(usize, Box<dyn AnySubscriber>)> = Vec::new();
    let mut publishers: Vec<Option<Box<dyn AnyPublisher>>> = (0..channels).map(|_| None).collect();
    for ch in plan.inputs_of(w) {
        let c = &plan.wiring.channels[ch];
        let name = service(&plan.service(ch))?;
        let wire = open_any(c.msg, worker.node(), &name, plan.lockstep_qos(ch))?;
        subs.push((ch, wire.subscriber(Join::AtStart)?));
        wires.push(wire);
    }
    for ch in plan.outputs_of(w) {
        let c = &plan.wiring.channels[ch];
        let name = service(&plan.service(ch))?;
        let wire = open_any(c.msg, worker.node(), &name, plan.lockstep_qos(ch))?;
        let p = wire.publisher()?;
        p.update_connections()?;
        publishers[ch] = Some(p);
        wires.push(wire);
    }
    let own = (0..channels)
        .map(|ch| plan.channels[ch].producer == w)
        .collect();
    let mut outlet = Outlet {
        publishers,
        own,
        digest: PublicationDigest::default(),
        record,
        pending: BTreeMap::new(),
        new_slot: plan.wiring.channels.iter().map(|c| c.msg).collect(),
        error: None,
    };
    let wake = plan.neighbours(w);
    worker.ready()?;
    if wait_start(worker)?.is_none() {
        return Ok(None);
    }
    let mut peers = Peers {
        done: vec![0; n],
        stop: None,
    };
    let mut windows = 0u64;
    // the hook's bound on the windows
    let mut cap = Tick::MAX;
    if let Some(h) = hook.as_deref_mut() {
        match h.window(&mut rt, 0, &mut outlet)? {
            HookStep::RunTo(t) => cap = t,
            HookStep::Stop { reason, .. } => {
                return Err(IpcError::Protocol(format!(
                    "worker {w}: the run ended before its first window: {reason}"
                )));
            }
        }
    }
    while let Some(x) = peers.next_window(worker, plan, w, end)? {
        let x = x.min(cap);
        for (ch, sub) in &mut subs {
            loop {
                let Some(mut slot) = rt.feed_slot(*ch) else {
                    break;
                };
                if sub.receive_into(&mut *slot)?.is_none() {
                    rt.feed_back(*ch, slot);
                    break;
                }
                rt.feed(*ch, slot).map_err(|e| {
                    IpcError::Protocol(format!(
                        "worker {w}: {} on `{}`",
                        e, plan.wiring.channels[*ch].name
                    ))
                })?;
            }
        }
        if let Some((ch, lost)) = subs
            .iter()
            .find_map(|(c, s)| (s.lost() > 0).then(|| (*c, s.lost())))
        {
            return Err(IpcError::Protocol(format!(
                "worker {w}: {lost} samples of `{}` lost (queue too short)",
                plan.wiring.channels[ch].name
            )));
        }
        let r = rt.run_until(x, &mut outlet);
        if let Some(e) = outlet.error.take() {
            return Err(e);
        }
        windows += 1;
        let mut p = Progress::new(x);
        match r {
            RunEnd::Duration { .. } => {}
            RunEnd::Stopped { tick, reason } => {
                let block = rt.stopped_by().unwrap_or(0);
                earlier(&mut peers.stop, Some((tick, block, reason.clone())));
                p = Progress::new(tick + 1).with_stop(tick, block, &reason);
            }
            RunEnd::Fault(f) => return Err(IpcError::Invalid(f.to_string())),
        }
        if let (Some(h), true) = (hook.as_deref_mut(), p.stop().is_none()) {
            match h.window(&mut rt, x, &mut outlet)? {
                HookStep::RunTo(t) => cap = t,
                HookStep::Stop { block, reason } => {
                    // the run ends at x: a stop request at x - 1 (x > 0 here)
                    earlier(&mut peers.stop, Some((x - 1, block, reason.clone())));
                    p = Progress::new(x).with_stop(x - 1, block, &reason);
                }
            }
            if let Some(e) = outlet.error.take() {
                return Err(e);
            }
        }
        peers.done[w] = p.done;
        // every process is past these ticks: a stop before them would be known
        outlet.flush(peers.done.iter().copied().min().unwrap_or(0));
        p.digest = outlet.digest.digest;
        p.publications = outlet.digest.publications;
        worker.publish_progress(&p, &wake)?;
    }
    peers.read(worker)?;
    if let Some(h) = hook {
        h.finish(&mut rt, peers.done[w])?;
    }
    outlet.flush(peers.end(end));
    Ok(Some(WorkerEnd {
        done: peers.done[w],
        end: peers.end(end),
        stop: peers.stop,
        digest: outlet.digest.digest,
        publications: outlet.digest.publications,
        windows,
    }))
}

fn service(name: &str) -> Result<iceoryx2::prelude::ServiceName, IpcError> {
    iceoryx2::prelude::ServiceName::new(name).map_err(|e| IpcError::Iceoryx {
        what: format!("service name `{name}`"),
        detail: format!("{e:?}"),
    })
}

/// The recorder worker: gathers every publication of every process and hands them to
/// `obs` in tick order (ties: channel order), as a single process publishes them, up
/// to the end of the run. Returns how the run ended (for the log's end record) and the
/// worker's end. `None`: told to stop before the start.
pub fn run_recorder(
    worker: &mut Worker,
    plan: &Plan,
    obs: &mut dyn Observer,
    end: Tick,
) -> Result<Option<(RunEnd, WorkerEnd)>, IpcError> {
    let w = worker.index();
    let n = plan.processes.len();
    let mut wires = Vec::new();
    let mut subs: Vec<(usize, Box<dyn AnySubscriber>)> = Vec::new();
    for ch in plan.inputs_of(w) {
        let c = &plan.wiring.channels[ch];
        let name = service(&plan.service(ch))?;
        let wire = open_any(c.msg, worker.node(), &name, plan.lockstep_qos(ch))?;
        subs.push((ch, wire.subscriber(Join::AtStart)?));
        wires.push(wire);
    }
    let mut pool: Vec<Vec<Box<dyn AnySlot>>> = (0..plan.wiring.channels.len())
        .map(|_| Vec::new())
        .collect();
    let mut pending: BTreeMap<(Tick, usize), Box<dyn AnySlot>> = BTreeMap::new();
    let wake = plan.neighbours(w);
    worker.ready()?;
    if wait_start(worker)?.is_none() {
        return Ok(None);
    }
    let mut peers = Peers {
        done: vec![0; n],
        stop: None,
    };
    let mut written = 0u64;
    let mut windows = 0u64;
    while let Some(x) = peers.next_window(worker, plan, w, end)? {
        for (ch, sub) in &mut subs {
            loop {
                let mut slot = pool[*ch]
                    .pop()
                    .unwrap_or_else(|| plan.wiring.channels[*ch].msg.new_slot());
                let Some((h, _)) = sub.receive_into(&mut *slot)? else {
                    pool[*ch].push(slot);
                    break;
                };
                pending.insert((h.publish_tick, *ch), slot);
            }
            if sub.lost() > 0 {
                return Err(IpcError::Protocol(format!(
                    "recorder: {} samples of `{}` lost (queue too short)",
                    sub.lost(),
                    plan.wiring.channels[*ch].name
                )));
            }
        }
        while let Some(entry) = pending.first_entry() {
            let (t, ch) = *entry.key();
            if t >= x {
                break;
            }
            let slot = entry.remove();
            obs.published(t, ch, &*slot);
            written += 1;
            pool[ch].push(slot);
        }
        windows += 1;
        peers.done[w] = x;
        worker.publish_progress(&Progress::new(x), &wake)?;
    }
    peers.read(worker)?;
    let e = peers.end(end);
    let run_end = match &peers.stop {
        Some((tick, _, reason)) if *tick < end => RunEnd::Stopped {
            tick: *tick,
            reason: reason.clone(),
        },
        _ => RunEnd::Duration { tick: end },
    };
    Ok(Some((
        run_end,
        WorkerEnd {
            done: peers.done[w],
            end: e,
            stop: peers.stop,
            digest: 0,
            publications: written,
            windows,
        },
    )))
}
