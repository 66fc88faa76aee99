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
        let h = self.hash(tick, channel, slot);
        self.digest = self.digest.wrapping_add(h);
        self.publications += 1;
    }

    /// The hash of one publication (what [`PublicationDigest::add`] adds).
    pub fn hash(&mut self, tick: Tick, channel: usize, slot: &dyn AnySlot) -> u64 {
        self.buf.clear();
        self.buf.extend_from_slice(&(channel as u64).to_le_bytes());
        self.buf.extend_from_slice(&tick.to_le_bytes());
        slot.encode(&mut self.buf);
        fnv1a(&self.buf)
    }
}

impl Observer for PublicationDigest {
    fn published(&mut self, tick: Tick, channel: usize, slot: &dyn AnySlot) {
        self.add(tick, channel, slot);
    }
}

/// How a worker's share of a run ended.
#[derive(Clone, Debug, PartialEq)]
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
    /// What the run cost this process from `Start` on (its own counters).
    pub cost: Cost,
}

/// A process's CPU time and context switches over a span (`getrusage`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Cost {
    /// User + system CPU time, seconds.
    pub cpu_s: f64,
    /// Voluntary context switches (sleeps: waits for a neighbour or the coordinator).
    pub sleeps: u64,
    /// Involuntary context switches (preemptions).
    pub preempted: u64,
}

impl Cost {
    /// This process's counters since it started.
    pub fn now() -> Self {
        // SAFETY: getrusage fills the struct it is given.
        let mut u: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: a valid pointer to a rusage.
        unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
        let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
        Self {
            cpu_s: t(u.ru_utime) + t(u.ru_stime),
            sleeps: u.ru_nvcsw as u64,
            preempted: u.ru_nivcsw as u64,
        }
    }

    /// The counters from `start` to now.
    pub fn since(start: Self) -> Self {
        let n = Self::now();
        Self {
            cpu_s: n.cpu_s - start.cpu_s,
            sleeps: n.sleeps.saturating_sub(start.sleeps),
            preempted: n.preempted.saturating_sub(start.preempted),
        }
    }
}

impl std::fmt::Display for Cost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:.3} s CPU, {} sleeps, {} preemptions",
            self.cpu_s, self.sleeps, self.preempted
        )
    }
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
    /// `due(d, x, e)`: whether to run the window `[d, x)` now (a worker: whenever it
    /// is not empty; the recorder: [`Plan::recorder_due`]).
    fn next_window(
        &mut self,
        worker: &mut Worker,
        plan: &Plan,
        w: usize,
        end: Tick,
        due: impl Fn(Tick, Tick, Tick) -> bool,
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
            if due(d, x, e) {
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
    /// The digest of this worker's own publications at ticks before the last flush
    /// limit; `by_tick` holds (digest, count) per tick of those not yet known to be
    /// before the end of the run (a stop elsewhere may end it first): the worker's final
    /// figures count exactly the publications before the run's end tick.
    digest: PublicationDigest,
    by_tick: BTreeMap<Tick, (u64, u64)>,
    record: Option<&'a mut dyn Observer>,
    /// Own publications waiting for the end of the run to be known up to their tick
    /// (a stop in another process may end the run before them).
    pending: BTreeMap<(Tick, usize), Box<dyn AnySlot>>,
    new_slot: Vec<crate::msg::MsgType>,
    error: Option<IpcError>,
}

impl Outlet<'_> {
    /// Counts the publications stamped before `limit` in the digest and hands them to
    /// the recorder.
    fn flush(&mut self, limit: Tick) {
        while let Some(e) = self.by_tick.first_entry() {
            if *e.key() >= limit {
                break;
            }
            let (h, k) = e.remove();
            self.digest.digest = self.digest.digest.wrapping_add(h);
            self.digest.publications += k;
        }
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
            let h = self.digest.hash(tick, channel, slot);
            let e = self.by_tick.entry(tick).or_default();
            e.0 = e.0.wrapping_add(h);
            e.1 += 1;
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
        by_tick: BTreeMap::new(),
        record,
        pending: BTreeMap::new(),
        new_slot: plan.wiring.channels.iter().map(|c| c.msg).collect(),
        error: None,
    };
    // the recorder is rung only when it may have become due (Plan::recorder_due)
    let recorder = plan.recorder.filter(|&r| r != w);
    let mut wake = plan.neighbours(w);
    wake.retain(|&i| Some(i) != recorder);
    worker.ready()?;
    if wait_start(worker)?.is_none() {
        return Ok(None);
    }
    let started = Cost::now();
    let mut peers = Peers {
        done: vec![0; n],
        stop: None,
    };
    let mut windows = 0u64;
    let mut last = Progress::new(0);
    // the lowest progress of the processes that run blocks (the recorder stops nothing)
    let low = |done: &[Tick]| {
        (0..n)
            .filter(|&j| Some(j) != plan.recorder)
            .map(|j| done[j])
            .min()
            .unwrap_or(0)
    };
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
    while let Some(x) = peers.next_window(worker, plan, w, end, |d, x, _| x > d)? {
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
        let before = peers.done[w];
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
        outlet.flush(low(&peers.done));
        p.digest = outlet.digest.digest;
        p.publications = outlet.digest.publications;
        worker.publish_progress(&p, &wake)?;
        last = p;
        if let Some(r) = recorder
            && (plan.crosses_chunk(before, p.done) || p.stop().is_some())
        {
            worker.ring(r);
        }
    }
    // this worker's last progress may be what the recorder waits for
    if let Some(r) = recorder {
        worker.ring(r);
    }
    // the run's end is known once every process is past it (a stop in a process behind
    // this one may still lower it): count and record exactly the publications before it
    let e = loop {
        let seen = worker.bell();
        peers.read(worker)?;
        check_down(worker)?;
        let e = peers.end(end);
        if low(&peers.done) >= e {
            break e;
        }
        // the processes behind need not be neighbours (they ring others): look again soon
        worker.wait(seen, Duration::from_millis(1))?;
    };
    if let Some(h) = hook {
        h.finish(&mut rt, peers.done[w])?;
    }
    outlet.flush(e);
    // the final figures, for the launcher's summary (the same progress otherwise)
    if windows > 0 {
        last.digest = outlet.digest.digest;
        last.publications = outlet.digest.publications;
        worker.publish_progress(&last, &[])?;
    }
    Ok(Some(WorkerEnd {
        done: peers.done[w],
        end: e,
        stop: peers.stop,
        digest: outlet.digest.digest,
        publications: outlet.digest.publications,
        windows,
        cost: Cost::since(started),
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
    let started = Cost::now();
    let mut peers = Peers {
        done: vec![0; n],
        stop: None,
    };
    let mut written = 0u64;
    let mut windows = 0u64;
    while let Some(x) =
        peers.next_window(worker, plan, w, end, |d, x, e| plan.recorder_due(d, x, e))?
    {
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
            cost: Cost::since(started),
        },
    )))
}
