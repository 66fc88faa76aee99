//! The block model (DESIGN.md §2 "Block").
//!
//! A block is state plus a [`Block::step`]: it reads its typed inputs through [`Io`],
//! writes its typed outputs through [`Io`], and sees logical time and a seeded random
//! generator through [`Context`]. It does no I/O, reads no clock, spawns no thread.
//!
//! Ports are typed handles, each the one declaration of its port:
//! `const IMU: In<ImuSample> = In::new(0, "imu", "IMU sample, body frame").required()` is
//! input 0 and can only yield an `ImuSample`. The [`BlockSpec`] of a kind lists
//! `IMU.spec()` so that graphs are checked before anything runs; the registry refuses a
//! list whose entry i is not port i, and [`Io`] refuses (records a [`PortFault`], which
//! ends the run) a read or write through a handle that is not the spec's port.

use crate::msg::{AnySlot, Health, Message, MsgType, Slot};
use crate::param::{ParamError, ParamSpec, Params};
use crate::time::{Tick, TimeBase};
use rand_chacha::ChaCha8Rng;
use std::cell::Cell;
use std::marker::PhantomData;

/// An algorithm with state, stepped once per release.
pub trait Block: Send {
    /// One release: read inputs, update state, write outputs. Must not allocate.
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>);
}

/// Typed handle of input port `index`: the port's one declaration. The block's
/// [`BlockSpec`] lists `IMU.spec()`, so index, name, type, required-ness and doc cannot
/// disagree between the handle and the spec; [`crate::Registry::build`] checks that the
/// entry at position i has index i.
///
/// ```ignore
/// const IMU: In<ImuSample> = In::new(0, "imu", "IMU sample, body frame").required();
/// ```
pub struct In<T> {
    index: usize,
    name: &'static str,
    doc: &'static str,
    required: bool,
    msg: PhantomData<fn() -> T>,
}

/// Typed handle of output port `index` (see [`In`]).
pub struct Out<T> {
    index: usize,
    name: &'static str,
    doc: &'static str,
    counters: &'static [CounterSpec],
    msg: PhantomData<fn() -> T>,
}

impl<T: Message> In<T> {
    /// An optional input (the graph may leave it unwired).
    pub const fn new(index: usize, name: &'static str, doc: &'static str) -> Self {
        Self {
            index,
            name,
            doc,
            required: false,
            msg: PhantomData,
        }
    }
    /// The graph must wire this input.
    pub const fn required(mut self) -> Self {
        self.required = true;
        self
    }
    pub const fn index(&self) -> usize {
        self.index
    }
    pub const fn name(&self) -> &'static str {
        self.name
    }
    /// The port's entry in the block's [`BlockSpec::inputs`].
    pub const fn spec(&self) -> PortSpec {
        PortSpec {
            index: self.index,
            name: self.name,
            msg: MsgType::of::<T>(),
            required: self.required,
            doc: self.doc,
            counters: &[],
        }
    }
}

impl<T: Message> Out<T> {
    pub const fn new(index: usize, name: &'static str, doc: &'static str) -> Self {
        Self {
            index,
            name,
            doc,
            counters: &[],
            msg: PhantomData,
        }
    }
    pub const fn index(&self) -> usize {
        self.index
    }
    pub const fn name(&self) -> &'static str {
        self.name
    }
    /// The port's entry in the block's [`BlockSpec::outputs`].
    pub const fn spec(&self) -> PortSpec {
        PortSpec {
            index: self.index,
            name: self.name,
            msg: MsgType::of::<T>(),
            required: false,
            doc: self.doc,
            counters: self.counters,
        }
    }
}

/// Name of the standard health output.
pub const HEALTH_PORT: &str = "health";

impl Out<Health> {
    /// The block's standard health output `health` at output `index`, with the
    /// counters it publishes (position i = counter index i = `counts.i`).
    pub const fn health(index: usize, counters: &'static [CounterSpec]) -> Self {
        Self {
            index,
            name: HEALTH_PORT,
            doc: "health counters (rejected or repaired samples), published when one grows",
            counters,
            msg: PhantomData,
        }
    }
}

/// A health counter of a block: `counts[index]` of its [`Health`] output.
#[derive(Clone, Copy, Debug)]
pub struct Counter {
    index: usize,
    name: &'static str,
    doc: &'static str,
}

impl Counter {
    pub const fn new(index: usize, name: &'static str, doc: &'static str) -> Self {
        Self { index, name, doc }
    }
    pub const fn index(&self) -> usize {
        self.index
    }
    /// The counter's entry in [`Out::health`].
    pub const fn spec(&self) -> CounterSpec {
        CounterSpec {
            index: self.index,
            name: self.name,
            doc: self.doc,
        }
    }
}

/// A health counter as listed by the registry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CounterSpec {
    pub index: usize,
    pub name: &'static str,
    pub doc: &'static str,
}

impl<T> Clone for In<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for In<T> {}
impl<T> Clone for Out<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Out<T> {}

/// A port of a block kind, as listed by the registry. Made by [`In::spec`] /
/// [`Out::spec`] from the port's handle.
#[derive(Clone, Copy, Debug)]
pub struct PortSpec {
    /// Position in the block's input (or output) list; checked by the registry.
    pub index: usize,
    pub name: &'static str,
    pub msg: MsgType,
    /// Inputs only: the graph must wire it.
    pub required: bool,
    pub doc: &'static str,
    /// The health output only: its counters.
    pub counters: &'static [CounterSpec],
}

/// The rates (integer Hz) a block kind may run at.
#[derive(Clone, Copy, Debug)]
pub enum RateSpec {
    /// Only these rates.
    List(&'static [u32]),
    /// Any rate in `min..=max`.
    Range { min: u32, max: u32 },
}

impl RateSpec {
    pub fn allows(&self, hz: u32) -> bool {
        match self {
            Self::List(l) => l.contains(&hz),
            Self::Range { min, max } => (*min..=*max).contains(&hz),
        }
    }
}

impl std::fmt::Display for RateSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::List(l) => {
                let s: Vec<String> = l.iter().map(|r| format!("{r}")).collect();
                write!(f, "{} Hz", s.join("|"))
            }
            Self::Range { min, max } => write!(f, "{min}..={max} Hz"),
        }
    }
}

/// What the builder of a block learns about its placement.
pub struct BuildContext {
    /// The instance name in the graph.
    pub name: String,
    /// The block's rate, Hz.
    pub rate_hz: u32,
    /// The graph's base tick rate, Hz.
    pub base_hz: u64,
}

impl BuildContext {
    /// The block's period in seconds.
    pub fn period_s(&self) -> f64 {
        1.0 / f64::from(self.rate_hz)
    }

    /// `seconds`, the value of parameter `param`, as base ticks: [`TimeBase::ticks`], the
    /// one conversion of seconds to ticks, whose rule is **the nearest tick** (half a tick
    /// rounds up). A value without a tick (negative, not finite, above 10^9 s) is an
    /// error naming `param`.
    pub fn ticks(&self, param: &str, seconds: f64) -> Result<Tick, ParamError> {
        TimeBase::new(self.base_hz)
            .and_then(|t| t.ticks(seconds))
            .map_err(|e| ParamError::new(param, e.to_string()))
    }

    /// A timeout: [`BuildContext::ticks`] (the nearest tick), and at least one tick, so
    /// that a timeout shorter than half a tick does not expire at every release that
    /// does not coincide with a sample.
    pub fn timeout_ticks(&self, param: &str, seconds: f64) -> Result<Tick, ParamError> {
        Ok(self.ticks(param, seconds)?.max(1))
    }
}

/// Builds a block instance from its validated parameters.
pub type BuildFn = fn(&Params, &BuildContext) -> Result<Box<dyn Block>, ParamError>;

/// Everything the registry and the graph checker know about a block kind.
#[derive(Clone, Copy)]
pub struct BlockSpec {
    pub kind: &'static str,
    /// One paragraph: what it computes, the thesis equations, frames.
    pub doc: &'static str,
    pub inputs: &'static [PortSpec],
    pub outputs: &'static [PortSpec],
    pub params: &'static [ParamSpec],
    pub rates: RateSpec,
    pub default_rate: u32,
    pub build: BuildFn,
    /// Whether the block computes the same bits on every machine (docs/determinism.md):
    /// true for Rust code whose math goes through `libm`; false for a block whose result
    /// depends on the architecture or the CPU (third-party C code built per
    /// architecture, where GCC contracts `a * b + c` into FMA on aarch64). `dart replay`
    /// on a platform that differs from the log's feeds such a block's recorded outputs
    /// instead of re-executing it.
    pub portable: bool,
}

impl BlockSpec {
    pub fn input(&self, name: &str) -> Option<(usize, &PortSpec)> {
        self.inputs
            .iter()
            .find(|p| p.name == name)
            .map(|p| (p.index, p))
    }
    pub fn output(&self, name: &str) -> Option<(usize, &PortSpec)> {
        self.outputs
            .iter()
            .find(|p| p.name == name)
            .map(|p| (p.index, p))
    }
    /// The standard `health` output, if the kind declares one.
    pub fn health(&self) -> Option<&PortSpec> {
        self.outputs.iter().find(|p| p.name == HEALTH_PORT)
    }
}

/// Logical time and randomness of one release.
pub struct Context<'a> {
    /// Release tick.
    pub tick: Tick,
    /// Release number k (tick = k * period_ticks).
    pub k: u64,
    /// The base tick rate, Hz.
    pub base_hz: u64,
    /// The block's rate, Hz.
    pub rate_hz: u32,
    /// The seeded generator of this block instance.
    pub rng: &'a mut ChaCha8Rng,
    pub(crate) stop: &'a mut Option<String>,
}

impl<'a> Context<'a> {
    /// A context outside an executor (tests, benches, tools): release `k` at `tick`.
    pub fn new(
        tick: Tick,
        k: u64,
        base_hz: u64,
        rate_hz: u32,
        rng: &'a mut ChaCha8Rng,
        stop: &'a mut Option<String>,
    ) -> Self {
        Self {
            tick,
            k,
            base_hz,
            rate_hz,
            rng,
            stop,
        }
    }

    /// A context for tools that step one block at its own rate (`dart block`):
    /// release `k` at tick `k`, base rate = block rate.
    pub fn for_tool(
        tick: Tick,
        k: u64,
        rate_hz: u32,
        rng: &'a mut ChaCha8Rng,
        stop: &'a mut Option<String>,
    ) -> Self {
        Self::new(tick, k, u64::from(rate_hz), rate_hz, rng, stop)
    }

    /// Logical time of this release in seconds, derived from the tick.
    pub fn seconds(&self) -> f64 {
        self.tick as f64 / self.base_hz as f64
    }
    /// The block's period in seconds.
    pub fn period_s(&self) -> f64 {
        1.0 / f64::from(self.rate_hz)
    }
    /// Asks the executor to end the run after this tick (e.g. mission complete).
    pub fn request_stop(&mut self, reason: &str) {
        if self.stop.is_none() {
            *self.stop = Some(reason.to_string());
        }
    }
}

/// A read, write or count through a handle that is not the block's declared port (or a
/// wire of another type): recorded by [`Io`], it ends the run with an error (the read
/// yields `None` meanwhile).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PortFault {
    /// `"input"`, `"output"` or `"counter"`.
    pub what: &'static str,
    pub index: usize,
    /// The handle used: name and message type (`""` for a counter).
    pub handle: (&'static str, &'static str),
    /// What the spec declares at that index: name and type (`None`: nothing).
    pub spec: Option<(&'static str, &'static str)>,
    /// The type of the wired slot, when the handle matches the spec but the slot does not.
    pub wire: Option<&'static str>,
}

impl std::fmt::Display for PortFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (what, i, (hn, ht)) = (self.what, self.index, self.handle);
        if let Some(w) = self.wire {
            return write!(
                f,
                "{what} {i} `{hn}: {ht}` is wired to a slot of type `{w}`"
            );
        }
        match (what, self.spec) {
            ("counter", None) => write!(
                f,
                "counter {i} `{hn}` is not declared by the block's `{HEALTH_PORT}` output"
            ),
            ("counter", Some((sn, _))) => write!(
                f,
                "counter {i} `{hn}` is counted, but the `{HEALTH_PORT}` output declares counter {i} as `{sn}`"
            ),
            (_, None) => write!(
                f,
                "{what} {i} is used through the handle `{hn}: {ht}`, but the spec declares no {what} {i}"
            ),
            (_, Some((sn, st))) => write!(
                f,
                "{what} {i} is used through the handle `{hn}: {ht}`, but the spec declares {what} {i} as `{sn}: {st}`"
            ),
        }
    }
}

impl std::error::Error for PortFault {}

/// A [`PortFault`] of one block instance of a graph, at the release that made it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BlockFault {
    pub tick: Tick,
    /// Instance name in the graph.
    pub block: String,
    pub kind: &'static str,
    pub fault: PortFault,
}

impl std::fmt::Display for BlockFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "block `{}` ({}) at tick {}: {}",
            self.block, self.kind, self.tick, self.fault
        )
    }
}

impl std::error::Error for BlockFault {}

/// After how many ticks without a publication an input whose producer releases every
/// `producer_period` ticks is stale: two periods. A live producer's samples are
/// published at `r + deadline` for its releases `r`, so at any release of the reader the
/// latest one is less than one period old, and one missed publication is tolerated.
pub const fn stale_after(producer_period: Tick) -> Tick {
    2 * producer_period
}

/// The inputs and outputs of one release. Inputs are references into the published
/// slots (no copy per reader); outputs are the block's pending slots, published at
/// release + deadline. Every access through a handle is checked against the block's
/// [`BlockSpec`]: a handle that is not the spec's port records a [`PortFault`].
pub struct Io<'a> {
    spec: &'a BlockSpec,
    inputs: &'a [Option<&'a dyn AnySlot>],
    outputs: &'a mut [Box<dyn AnySlot>],
    /// Tick of the previous release of this block (for freshness).
    prev_release: Option<Tick>,
    /// Bit i set when output i was written during this release.
    written: u64,
    fault: Cell<Option<PortFault>>,
    /// Running totals of the health counters, kept by the executor.
    health: Option<&'a mut Health>,
    /// The release tick, when the executor tells staleness ([`Io::with_staleness`]).
    now: Option<Tick>,
    /// Per input: ticks without a publication after which it is stale.
    stale_after: &'a [Tick],
}

impl<'a> Io<'a> {
    /// Builds an `Io` of a block of kind `spec` over explicit slots (executors, tests,
    /// `dart block`). Without [`Io::with_health`], counters accumulate in the health
    /// output's slot (callers that keep their output slots between releases).
    pub fn new(
        spec: &'a BlockSpec,
        inputs: &'a [Option<&'a dyn AnySlot>],
        outputs: &'a mut [Box<dyn AnySlot>],
        prev_release: Option<Tick>,
    ) -> Self {
        Self {
            spec,
            inputs,
            outputs,
            prev_release,
            written: 0,
            fault: Cell::new(None),
            health: None,
            now: None,
            stale_after: &[],
        }
    }

    /// Tells the release tick `now` and, per input, after how many ticks without a
    /// publication it is stale (executors: [`stale_after`], two periods of the input's
    /// producer). Without it no input is ever stale (tools, unit tests).
    pub fn with_staleness(mut self, now: Tick, stale_after: &'a [Tick]) -> Self {
        self.now = Some(now);
        self.stale_after = stale_after;
        self
    }

    /// Keeps the health counters' running totals in `totals` (the executor's).
    pub fn with_health(mut self, totals: &'a mut Health) -> Self {
        self.health = Some(totals);
        self
    }

    /// Bit i is set when output i was written during this release (at most 64 outputs).
    pub fn written_mask(&self) -> u64 {
        self.written
    }

    /// The first fault of this release, if any: the executor ends the run with it.
    pub fn fault(&self) -> Option<PortFault> {
        self.fault.get()
    }

    fn record(&self, f: PortFault) {
        if self.fault.get().is_none() {
            self.fault.set(Some(f));
        }
    }

    /// Whether `(index, name, type)` is the spec's port `index` of `ports`; records a
    /// fault otherwise.
    fn check<T: Message>(&self, what: &'static str, index: usize, name: &'static str) -> bool {
        let ports = if what == "input" {
            self.spec.inputs
        } else {
            self.spec.outputs
        };
        let p = ports.get(index);
        if p.is_some_and(|p| p.index == index && p.name == name && p.msg == MsgType::of::<T>()) {
            return true;
        }
        self.record(PortFault {
            what,
            index,
            handle: (name, T::NAME),
            spec: p.map(|p| (p.name, p.msg.name)),
            wire: None,
        });
        false
    }

    fn wire_fault<T: Message>(
        &self,
        what: &'static str,
        index: usize,
        name: &'static str,
        wire: &'static str,
    ) {
        self.record(PortFault {
            what,
            index,
            handle: (name, T::NAME),
            spec: Some((name, T::NAME)),
            wire: Some(wire),
        });
    }

    fn slot<T: Message>(&self, port: In<T>) -> Option<&Slot<T>> {
        if !self.check::<T>("input", port.index, port.name) {
            return None;
        }
        let s = (*self.inputs.get(port.index)?)?;
        let Some(s) = s.as_any().downcast_ref::<Slot<T>>() else {
            self.wire_fault::<T>("input", port.index, port.name, s.msg_name());
            return None;
        };
        s.tick.is_some().then_some(s)
    }

    /// The latest sample published at a tick <= this release, if any ever was.
    pub fn read<T: Message>(&self, port: In<T>) -> Option<&T> {
        self.slot(port).map(|s| &s.value)
    }

    /// Like [`Io::read`], with the sample's publication tick.
    pub fn read_stamped<T: Message>(&self, port: In<T>) -> Option<(&T, Tick)> {
        self.slot(port).and_then(|s| Some((&s.value, s.tick?)))
    }

    /// The sample only if it was published after this block's previous release.
    pub fn fresh<T: Message>(&self, port: In<T>) -> Option<&T> {
        let s = self.slot(port)?;
        match (s.tick, self.prev_release) {
            (Some(t), Some(prev)) if t <= prev => None,
            _ => Some(&s.value),
        }
    }

    /// Whether input `port` is stale: wired, and no sample was published on it during
    /// the last [`stale_after`] ticks before this release (none at all counts from tick
    /// 0). Under LET a live producer publishes at least once per period, so a stale
    /// input means that its producer has stopped: a dead or hung process, a driver
    /// whose device went silent. It is a property of logical time (publication ticks
    /// against the release tick), the same in lockstep, in real time and on replay.
    pub fn is_stale<T: Message>(&self, port: In<T>) -> bool {
        let Some(now) = self.now else { return false };
        if !self.is_wired(port) {
            return false;
        }
        let Some(&bound) = self.stale_after.get(port.index) else {
            return false;
        };
        let last = self.slot(port).and_then(|s| s.tick).unwrap_or(0);
        now.saturating_sub(last) >= bound
    }

    /// [`Io::read`], except that a stale input ([`Io::is_stale`]) reads as nothing: the
    /// block applies the behaviour it has for a missing input instead of acting on an
    /// old sample for ever.
    pub fn read_live<T: Message>(&self, port: In<T>) -> Option<&T> {
        if self.is_stale(port) {
            return None;
        }
        self.read(port)
    }

    /// [`Io::read_stamped`] unless the input is stale.
    pub fn read_live_stamped<T: Message>(&self, port: In<T>) -> Option<(&T, Tick)> {
        if self.is_stale(port) {
            return None;
        }
        self.read_stamped(port)
    }

    /// Whether input `port` is wired in the graph.
    pub fn is_wired<T: Message>(&self, port: In<T>) -> bool {
        self.check::<T>("input", port.index, port.name)
            && matches!(self.inputs.get(port.index), Some(Some(_)))
    }

    /// Writes an output; it is published at release + deadline.
    pub fn write<T: Message>(&mut self, port: Out<T>, value: T) {
        if let Some(v) = self.output_mut(port) {
            *v = value;
        }
    }

    /// In-place access to an output (large messages); marks it written.
    pub fn output_mut<T: Message>(&mut self, port: Out<T>) -> Option<&mut T> {
        self.output_slot::<T>(port.index, port.name)
            .map(|s| &mut s.value)
    }

    fn output_slot<T: Message>(
        &mut self,
        index: usize,
        name: &'static str,
    ) -> Option<&mut Slot<T>> {
        if !self.check::<T>("output", index, name) {
            return None;
        }
        let wire = self
            .outputs
            .get(index)
            .map(|s| (s.as_any().is::<Slot<T>>(), s.msg_name()));
        match wire {
            Some((true, _)) => {}
            Some((false, w)) => {
                self.wire_fault::<T>("output", index, name, w);
                return None;
            }
            None => {
                self.wire_fault::<T>("output", index, name, "(no slot)");
                return None;
            }
        }
        self.written |= 1u64.checked_shl(index as u32).unwrap_or(0);
        self.outputs
            .get_mut(index)?
            .as_any_mut()
            .downcast_mut::<Slot<T>>()
    }

    /// Adds one to health counter `c` (see [`crate::msg::health`]).
    pub fn count(&mut self, c: Counter) {
        self.bump(c, |v| v.saturating_add(1));
    }

    /// Adds `n` to health counter `c`; the `health` output is published at this
    /// release when `n > 0`.
    pub fn count_by(&mut self, c: Counter, n: u64) {
        self.bump(c, |v| v.saturating_add(n));
    }

    /// Raises health counter `c` to `total`, a running total the block's algorithm
    /// keeps itself (a decoder's error count, say); published when it grows.
    pub fn count_to(&mut self, c: Counter, total: u64) {
        self.bump(c, |v| v.max(total));
    }

    fn bump(&mut self, c: Counter, next: impl FnOnce(u64) -> u64) {
        let spec: &'a BlockSpec = self.spec;
        let fault = |spec| PortFault {
            what: "counter",
            index: c.index,
            handle: (c.name, ""),
            spec,
            wire: None,
        };
        let Some(hp) = spec.health() else {
            self.record(fault(None));
            return;
        };
        let (port, declared, i) = (hp.index, hp.counters.get(c.index), c.index);
        if declared.is_none_or(|d| d.name != c.name) || i >= crate::msg::MAX_COUNTERS {
            self.record(fault(declared.map(|d| (d.name, ""))));
            return;
        }
        let cur = match self.health.as_deref() {
            Some(t) => t.counts[i],
            None => self
                .outputs
                .get(port)
                .and_then(|s| s.as_any().downcast_ref::<Slot<Health>>())
                .map_or(0, |s| s.value.counts[i]),
        };
        let new = next(cur);
        if new == cur {
            return;
        }
        let totals = self.health.take();
        let totals = match self.output_slot::<Health>(port, HEALTH_PORT) {
            Some(slot) => match totals {
                Some(t) => {
                    t.counts[i] = new;
                    slot.value = *t;
                    Some(t)
                }
                None => {
                    slot.value.counts[i] = new;
                    None
                }
            },
            None => totals,
        };
        self.health = totals;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn build_context_converts_seconds_with_the_time_base_rule() {
        let ctx = BuildContext {
            name: "b".into(),
            rate_hz: 44,
            base_hz: 33_000,
        };
        // the nearest tick, as TimeBase::ticks: 0.2 s, 1/44 s, and half a tick rounding up
        assert_eq!(ctx.ticks("t", 0.2), Ok(6600));
        assert_eq!(ctx.ticks("t", 1.0 / 44.0), Ok(750));
        let quarter = BuildContext {
            name: "q".into(),
            rate_hz: 4,
            base_hz: 4,
        };
        // exact binary fractions: 1.5 and 0.5 ticks round up, 0.48 down
        assert_eq!(quarter.ticks("t", 0.375), Ok(2));
        assert_eq!(quarter.ticks("t", 0.125), Ok(1));
        assert_eq!(quarter.ticks("t", 0.12), Ok(0));
        assert_eq!(quarter.timeout_ticks("t", 0.12), Ok(1));
        let e = ctx.ticks("timeout", -1.0).unwrap_err();
        assert_eq!(e.param, "timeout");
        assert!(ctx.ticks("t", f64::NAN).is_err());
        // a timeout is at least one tick; otherwise the same conversion
        assert_eq!(ctx.timeout_ticks("t", 0.0), Ok(1));
        assert_eq!(ctx.timeout_ticks("t", 0.2), Ok(6600));
    }
}
