//! Drivers declared in graph files (DESIGN.md §2 "Edges"): the only impure code, as
//! nodes of the graph.
//!
//! A graph file binds a driver kind with its parameters to the wires it feeds and
//! drains, in a `drivers:` section beside `blocks:` (docs/graphs.md, docs/drivers.md):
//!
//! ```ron
//! drivers: {
//!     "link": (kind: "serial_link", rate: 200, process: "nav",
//!              params: (path: "/dev/ttyACM0", baud: 921600)),
//! },
//! wires: ["link.rx -> link_rx.frame", "link_tx.frame -> link.tx"],
//! ```
//!
//! A **driver node** is checked like a block (kind with "did you mean", rate, parameters,
//! port types, placement; every error at its `FILE:LINE:COL`) against the
//! [`DriverSpec`] of its kind: outputs it publishes from the device (and the standard
//! `health` output with the driver's counters), inputs it drains to the device.
//!
//! **Who feeds a driver node.** No executor steps it:
//! * in real time, [`start`] opens every driver of the graph (or of one process of it)
//!   and runs it on its own thread; it publishes through the executor's
//!   [`SourceHandle`] (stamped with the tick of arrival) and reads its inputs through a
//!   [`SinkHandle`] (a tap on the LET ring at the producers' publication ticks);
//! * in lockstep and on replay its outputs are fed from a log (the recorder always
//!   records them, like every source's), so a flight recorded through the drivers
//!   re-executes every block on the desk bit for bit.
//!
//! **A driver's rate** is the most it publishes per output: [`DriverOut::sleep_for_window`]
//! waits until one period has passed since the port's last publication. Ports listed in
//! [`DriverSpec::streams`] (byte streams: every sample matters) are checked against
//! their readers: a block slower than the driver would miss samples, since a release
//! reads only the latest one.

use crate::block::{
    Block, BlockSpec, BuildContext, Context, HEALTH_PORT, In, Io, Out, PortSpec, RateSpec,
};
use crate::exec::{RtExecutor, SinkHandle, SourceHandle};
use crate::graph::GraphError;
use crate::msg::{Health, Message, MsgType};
use crate::param::{ParamError, ParamSpec, Params};
use crate::time::Tick;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Checks a driver's parameters without touching any device (`dart graph check`).
pub type CheckFn = fn(&Params, &DriverContext) -> Result<(), ParamError>;
/// Opens the devices of a driver node.
pub type OpenFn = fn(&Params, &DriverContext) -> Result<Box<dyn Driver>, DeviceError>;
/// Probes the devices of a driver node for bring-up (`dart devices`).
pub type ProbeFn = fn(&Params, &DriverContext, Duration) -> Vec<Probe>;

/// Everything the registry and the graph checker know about a driver kind.
#[derive(Clone, Copy)]
pub struct DriverSpec {
    pub kind: &'static str,
    /// One paragraph: the device, the protocol, what is published and drained.
    pub doc: &'static str,
    /// Wires drained to the device.
    pub inputs: &'static [PortSpec],
    /// Wires fed from the device, with the standard `health` output (required).
    pub outputs: &'static [PortSpec],
    pub params: &'static [ParamSpec],
    pub rates: RateSpec,
    pub default_rate: u32,
    /// Outputs of which every sample matters (byte streams): their readers must run at
    /// least at the driver's rate.
    pub streams: &'static [&'static str],
    pub check: CheckFn,
    pub open: OpenFn,
    pub probe: ProbeFn,
}

impl DriverSpec {
    /// The block spec the executors and the checker hold for a driver node: its ports,
    /// parameters and rates (the built "block" is [`DriverNode`], never stepped).
    pub fn block_spec(&self) -> BlockSpec {
        BlockSpec {
            kind: self.kind,
            doc: self.doc,
            inputs: self.inputs,
            outputs: self.outputs,
            params: self.params,
            rates: self.rates,
            default_rate: self.default_rate,
            // never executed: replay feeds a driver node's outputs from the log anywhere
            portable: true,
            build: driver_node,
        }
    }

    pub fn health(&self) -> Option<&PortSpec> {
        self.outputs.iter().find(|p| p.name == HEALTH_PORT)
    }
}

/// What a driver instance knows about its place in the graph.
#[derive(Clone, Debug)]
pub struct DriverContext {
    /// The node's name in the graph.
    pub name: String,
    /// The node's rate (most publications per second on one output), Hz.
    pub rate_hz: u32,
    /// The graph's base tick rate, Hz.
    pub base_hz: u64,
}

impl DriverContext {
    pub fn period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / f64::from(self.rate_hz.max(1)))
    }
}

/// A device a driver could not open: what, and why, in the user's terms.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{device}: {message}")]
pub struct DeviceError {
    /// Device path, address, bus or pipeline, as the graph wrote it.
    pub device: String,
    pub message: String,
}

impl DeviceError {
    pub fn new(device: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            device: device.into(),
            message: message.into(),
        }
    }
}

/// What probing a device found (`dart devices`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProbeStatus {
    /// Present, accessible, and it identified itself (identity register, first frame,
    /// first message).
    Ok,
    /// Opened, but nothing arrived within the wait (the far end is off or silent).
    Silent,
    /// No such device.
    Missing,
    /// The process may not open it.
    Denied,
    /// Another process holds it.
    Busy,
    /// Something else answered (wrong identity register, wrong frame size).
    Wrong,
    /// Any other failure.
    Failed,
}

impl ProbeStatus {
    pub fn label(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::Silent => "silent",
            Self::Missing => "missing",
            Self::Denied => "denied",
            Self::Busy => "busy",
            Self::Wrong => "wrong",
            Self::Failed => "failed",
        }
    }
}

/// One device of a driver node, probed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Probe {
    pub device: String,
    pub status: ProbeStatus,
    /// What identified it, or what went wrong (one line).
    pub detail: String,
}

impl Probe {
    pub fn new(device: impl Into<String>, status: ProbeStatus, detail: impl Into<String>) -> Self {
        Self {
            device: device.into(),
            status,
            detail: detail.into(),
        }
    }
}

/// An open driver, ready to run on its own thread.
pub trait Driver: Send {
    /// The driver's loops: publish what the device sends through `io.out`, drain the
    /// inputs through `io.input` to the device, count what goes wrong on the health
    /// output, until [`DriverOut::running`] / [`DriverIn::running`] turn false (stop
    /// requested or run over); every wait must be bounded (≤ 100 ms) so that a stop is
    /// seen. Never panics. A driver that needs two loops spawns a scoped thread.
    fn run(self: Box<Self>, io: DriverIo);
}

/// The two halves of a driver's access to its node (each may move to its own thread).
pub struct DriverIo {
    pub out: DriverOut,
    pub input: DriverIn,
}

/// Publishes a driver node's outputs (see [`SourceHandle`]).
pub struct DriverOut {
    handle: SourceHandle,
    outputs: &'static [PortSpec],
    health_port: Option<usize>,
    /// The health counters last published, and the totals to publish.
    published: Health,
    totals: Health,
    period: Tick,
    base_hz: u64,
    stop: Arc<AtomicBool>,
}

impl DriverOut {
    fn check<T: Message>(&self, port: Out<T>) -> bool {
        self.outputs.get(port.index()).is_some_and(|p| {
            p.index == port.index() && p.name == port.name() && p.msg == MsgType::of::<T>()
        })
    }

    /// Keep going: no stop requested and the run is not over.
    pub fn running(&self) -> bool {
        !self.stop.load(Ordering::Acquire) && !self.handle.finished()
    }

    /// The tick a sample arriving now is stamped with when nothing holds it back (the
    /// next tick). The window compares this, not the stamp a publication would get: a
    /// stamp already pushed past the clock (two samples in one tick) must not open
    /// the window early, or stamps would run ahead of the clock.
    fn arrival(&self) -> Tick {
        self.handle.now_tick() + 1
    }

    /// The run has started and is not over: a publication now is accepted.
    pub fn accepting(&self) -> bool {
        self.handle.accepting()
    }

    /// The node's period in ticks.
    pub fn period_ticks(&self) -> Tick {
        self.period
    }

    /// The graph's base tick rate, Hz.
    pub fn base_hz(&self) -> u64 {
        self.base_hz
    }

    /// The tick of a `CLOCK_MONOTONIC` time (a capture time), 0 before the run starts.
    pub fn tick_of_ns(&self, ns: u64) -> Tick {
        self.handle.tick_of_ns(ns)
    }

    /// Publishes `value` on `port`, stamped with the next tick (arrival). `None` before
    /// the run starts, after it ends, or for a handle that is not the spec's port.
    pub fn publish<T: Message>(&mut self, port: Out<T>, value: T) -> Option<Tick> {
        if !self.check(port) {
            return None;
        }
        self.handle.publish(port.index(), value)
    }

    /// Like [`DriverOut::publish`], the value written in place into the handle's slot
    /// (which holds the port's previous value): for large messages (camera frames).
    pub fn publish_with<T: Message>(
        &mut self,
        port: Out<T>,
        fill: impl FnOnce(&mut T),
    ) -> Option<Tick> {
        if !self.check(port) {
            return None;
        }
        self.handle.publish_with(port.index(), fill)
    }

    /// How long until [`DriverOut::window_open`] (zero when open).
    pub fn window_wait<T: Message>(&self, port: Out<T>) -> Duration {
        let i = port.index();
        let Some(last) = self.handle.last_stamp(i) else {
            return Duration::ZERO;
        };
        let (want, now) = (last + self.period, self.arrival());
        if now >= want {
            return Duration::ZERO;
        }
        Duration::from_nanos(
            (u128::from(want - now) * 1_000_000_000 / u128::from(self.base_hz)) as u64,
        )
    }

    /// Whether a publication on `port` now would be at least one period after the
    /// port's last one (always true for the first).
    pub fn window_open<T: Message>(&self, port: Out<T>) -> bool {
        let i = port.index();
        match self.handle.last_stamp(i) {
            None => true,
            Some(l) => self.arrival() >= l + self.period,
        }
    }

    /// Sleeps until [`DriverOut::window_open`] (at most one period, in slices of at most
    /// 50 ms); false when the driver should stop instead.
    pub fn sleep_for_window<T: Message>(&self, port: Out<T>) -> bool {
        while self.running() {
            let wait = self.window_wait(port);
            if wait.is_zero() {
                return true;
            }
            std::thread::sleep(wait.clamp(Duration::from_micros(20), Duration::from_millis(50)));
        }
        false
    }

    /// Raises health counter `i` to the running total `total` (the driver's own count).
    pub fn count_to(&mut self, i: usize, total: u64) {
        if let Some(c) = self.totals.counts.get_mut(i) {
            *c = (*c).max(total);
        }
    }

    /// Publishes the health output if a counter grew since it was last published and one
    /// period has passed since then (counts are running totals: nothing is lost by
    /// publishing later). Call it at every turn of the driver's loop.
    pub fn flush_health(&mut self) {
        let Some(h) = self.health_port else { return };
        if self.totals == self.published || !self.accepting() {
            return;
        }
        let open = match self.handle.last_stamp(h) {
            None => true,
            Some(l) => self.arrival() >= l + self.period,
        };
        if open && self.handle.publish(h, self.totals).is_some() {
            self.published = self.totals;
        }
    }
}

/// Reads a driver node's inputs, the wires it drains to its device (see [`SinkHandle`]).
pub struct DriverIn {
    handle: SinkHandle,
    inputs: &'static [PortSpec],
    /// The tick of the last [`DriverIn::wait`].
    at: Option<Tick>,
    stop: Arc<AtomicBool>,
}

impl DriverIn {
    fn check<T: Message>(&self, port: In<T>) -> bool {
        self.inputs.get(port.index()).is_some_and(|p| {
            p.index == port.index() && p.name == port.name() && p.msg == MsgType::of::<T>()
        })
    }

    /// Keep going: no stop requested and the run is not over.
    pub fn running(&self) -> bool {
        let over = self.at.is_some_and(|t| self.handle.over_at(t));
        !self.stop.load(Ordering::Acquire) && !over
    }

    /// Whether input `port` is wired in the graph.
    pub fn is_wired<T: Message>(&self, port: In<T>) -> bool {
        self.check(port) && self.handle.is_wired(port.index())
    }

    /// Sleeps until the next tick at which a producer of a wired input publishes (never
    /// one already in the past: a sink that fell behind skips to the present, a stale
    /// set-point is not worth sending). False when the driver should stop.
    pub fn wait(&mut self) -> bool {
        let stop = self.stop.clone();
        let keep = move || !stop.load(Ordering::Acquire);
        let now = self.handle.now_tick();
        let after = self.at.unwrap_or(0).max(now.saturating_sub(1));
        let Some(t) = self.handle.next_publication(after) else {
            // nothing wired: idle until stopped
            while keep() && !self.handle.over_at(now) {
                std::thread::sleep(Duration::from_millis(50));
            }
            return false;
        };
        if !self.handle.sleep_until(t, &keep) {
            return false;
        }
        self.at = Some(t);
        true
    }

    /// The latest sample on `port` published up to now, if it was not taken before (for
    /// a driver that polls its device and its inputs in one loop).
    pub fn take_now<T: Message>(&mut self, port: In<T>) -> Option<(T, Tick)> {
        if !self.check(port) {
            return None;
        }
        let now = self.handle.now_tick();
        self.handle.take(port.index(), now)
    }

    /// The current tick (0 before the run starts).
    pub fn now_tick(&self) -> Tick {
        self.handle.now_tick()
    }

    /// The latest sample on `port` at the tick of the last [`DriverIn::wait`], with its
    /// publication tick, if it was not taken before. `None` for a handle that is not
    /// the spec's port.
    pub fn take<T: Message>(&mut self, port: In<T>) -> Option<(T, Tick)> {
        if !self.check(port) {
            return None;
        }
        let at = self.at?;
        self.handle.take(port.index(), at)
    }
}

/// The block the executors' tables hold for a driver node. Never stepped: a driver
/// node's outputs come from its device in real time ([`start`]) and from a log in
/// lockstep and on replay.
pub struct DriverNode;

impl Block for DriverNode {
    fn step(&mut self, _: &mut Io<'_>, _: &mut Context<'_>) {}
}

fn driver_node(_: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(DriverNode))
}

/// The driver threads of a run. [`RunningDrivers::stop`] (or dropping it) ends them.
pub struct RunningDrivers {
    stop: Arc<AtomicBool>,
    threads: Vec<(String, JoinHandle<()>)>,
}

impl RunningDrivers {
    /// The driver nodes running, by name.
    pub fn names(&self) -> Vec<&str> {
        self.threads.iter().map(|(n, _)| n.as_str()).collect()
    }

    /// Asks every driver to stop and waits up to 2 s for all of them; returns a warning
    /// per driver that did not stop (left behind: it ends with the process) or panicked.
    pub fn stop(mut self) -> Vec<String> {
        self.stop.store(true, Ordering::Release);
        let deadline = Instant::now() + Duration::from_secs(2);
        let mut warnings = Vec::new();
        for (name, h) in std::mem::take(&mut self.threads) {
            while !h.is_finished() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(5));
            }
            if !h.is_finished() {
                warnings.push(format!(
                    "driver `{name}` did not stop within 2 s (a device call blocks); left behind"
                ));
            } else if h.join().is_err() {
                warnings.push(format!("driver `{name}` panicked"));
            }
        }
        warnings
    }
}

impl Drop for RunningDrivers {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
    }
}

/// Opens every driver of the executor's graph, or of process `process` only (what
/// `dart node --process NAME` starts), and runs each on its own thread. Drivers are
/// opened in graph order before any thread starts; when one cannot open its device the
/// start fails with one error per failing driver, at the node's line in the graph,
/// naming the device (`FILE:LINE:COL: error: driver `link` (serial_link):
/// /dev/ttyACM0: no such device ...`), and the drivers already opened are closed.
/// Call it after building the executor and before [`RtExecutor::run`]: samples arriving
/// before tick 0 are discarded.
pub fn start(
    ex: &mut RtExecutor,
    process: Option<&str>,
) -> Result<RunningDrivers, Vec<GraphError>> {
    let picks: Vec<usize> = (0..ex.graph.blocks.len())
        .filter(|&i| ex.graph.blocks[i].driver.is_some())
        .filter(|&i| process.is_none_or(|p| ex.graph.process(i) == p))
        .collect();
    let base_hz = ex.graph.time.base_hz;
    let mut opened = Vec::new();
    let mut errors = Vec::new();
    for &i in &picks {
        let b = &ex.graph.blocks[i];
        let Some(spec) = b.driver else { continue };
        let ctx = DriverContext {
            name: b.name.clone(),
            rate_hz: b.rate_hz,
            base_hz,
        };
        match (spec.open)(&b.params, &ctx) {
            Ok(d) => opened.push((i, d)),
            Err(e) => errors.push(GraphError::at(
                &b.loc,
                format!("driver `{}` ({}): {e}", b.name, b.kind),
            )),
        }
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    let mut running = RunningDrivers {
        stop: Arc::new(AtomicBool::new(false)),
        threads: Vec::new(),
    };
    for (i, driver) in opened {
        if let Err(e) = spawn(ex, i, driver, &mut running) {
            let _ = running.stop();
            return Err(vec![e]);
        }
    }
    Ok(running)
}

/// Runs `driver`, opened by the caller, as the driver of node `node`: a stand-in for
/// the node's kind (a bus replaying a recorded I2C session in a test, a simulator link
/// for hardware in the loop). The node's ports are the contract: the stand-in publishes
/// and drains them as the kind's spec says.
pub fn start_one(
    ex: &mut RtExecutor,
    node: &str,
    driver: Box<dyn Driver>,
) -> Result<RunningDrivers, GraphError> {
    let i = ex
        .graph
        .block(node)
        .filter(|&i| ex.graph.blocks[i].driver.is_some())
        .ok_or_else(|| GraphError {
            loc: None,
            message: format!("no driver node `{node}` in the graph"),
        })?;
    let mut running = RunningDrivers {
        stop: Arc::new(AtomicBool::new(false)),
        threads: Vec::new(),
    };
    spawn(ex, i, driver, &mut running)?;
    Ok(running)
}

/// Takes the handles of driver node `i` and runs `driver` on its own thread.
fn spawn(
    ex: &mut RtExecutor,
    i: usize,
    driver: Box<dyn Driver>,
    running: &mut RunningDrivers,
) -> Result<(), GraphError> {
    let b = &ex.graph.blocks[i];
    let Some(spec) = b.driver else {
        return Err(GraphError::at(
            &b.loc,
            format!("`{}` is not a driver node", b.name),
        ));
    };
    let (name, loc) = (b.name.clone(), b.loc.clone());
    let period = b.period_ticks(&ex.graph.time).max(1);
    let base_hz = ex.graph.time.base_hz;
    let fail = |m: String| GraphError::at(&loc, format!("driver `{name}`: {m}"));
    let source = ex.source(&name).map_err(fail)?;
    let sink = ex.sink(&name).map_err(fail)?;
    let stop = running.stop.clone();
    let io = DriverIo {
        out: DriverOut {
            handle: source,
            outputs: spec.outputs,
            health_port: spec.outputs.iter().position(|p| p.name == HEALTH_PORT),
            published: Health::default(),
            totals: Health::default(),
            period,
            base_hz,
            stop: stop.clone(),
        },
        input: DriverIn {
            handle: sink,
            inputs: spec.inputs,
            at: None,
            stop,
        },
    };
    let thread_name: String = format!("drv-{name}").chars().take(15).collect();
    let h = std::thread::Builder::new()
        .name(thread_name)
        .spawn(move || driver.run(io))
        .map_err(|e| fail(format!("cannot start its thread: {e}")))?;
    running.threads.push((name, h));
    Ok(())
}
