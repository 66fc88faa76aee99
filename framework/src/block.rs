//! The block model (DESIGN.md §2 "Block").
//!
//! A block is state plus a [`Block::step`]: it reads its typed inputs through [`Io`],
//! writes its typed outputs through [`Io`], and sees logical time and a seeded random
//! generator through [`Context`]. It does no I/O, reads no clock, spawns no thread.
//!
//! Ports are typed handles: `const IMU: In<ImuSample> = In::new(0)` is input 0 and can
//! only yield an `ImuSample`. The [`BlockSpec`] of a kind lists the same ports by name
//! and message type so that graphs are checked before anything runs.

use crate::msg::{AnySlot, Message, MsgType, Slot};
use crate::param::{ParamError, ParamSpec, Params};
use crate::time::Tick;
use rand_chacha::ChaCha8Rng;
use std::marker::PhantomData;

/// An algorithm with state, stepped once per release.
pub trait Block: Send {
    /// One release: read inputs, update state, write outputs. Must not allocate.
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>);
}

/// Typed handle of input port `index`.
pub struct In<T>(usize, PhantomData<fn() -> T>);
/// Typed handle of output port `index`.
pub struct Out<T>(usize, PhantomData<fn() -> T>);

impl<T: Message> In<T> {
    pub const fn new(index: usize) -> Self {
        Self(index, PhantomData)
    }
    pub const fn index(&self) -> usize {
        self.0
    }
    /// The port's entry in a [`BlockSpec`]; `required` inputs must be wired.
    pub const fn spec(&self, name: &'static str, required: bool, doc: &'static str) -> PortSpec {
        PortSpec {
            name,
            msg: MsgType::of::<T>(),
            required,
            doc,
        }
    }
}

impl<T: Message> Out<T> {
    pub const fn new(index: usize) -> Self {
        Self(index, PhantomData)
    }
    pub const fn index(&self) -> usize {
        self.0
    }
    pub const fn spec(&self, name: &'static str, doc: &'static str) -> PortSpec {
        PortSpec {
            name,
            msg: MsgType::of::<T>(),
            required: false,
            doc,
        }
    }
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

/// A port of a block kind, as listed by the registry.
#[derive(Clone, Copy, Debug)]
pub struct PortSpec {
    pub name: &'static str,
    pub msg: MsgType,
    /// Inputs only: the graph must wire it.
    pub required: bool,
    pub doc: &'static str,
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
        self.inputs.iter().enumerate().find(|(_, p)| p.name == name)
    }
    pub fn output(&self, name: &str) -> Option<(usize, &PortSpec)> {
        self.outputs
            .iter()
            .enumerate()
            .find(|(_, p)| p.name == name)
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

/// The inputs and outputs of one release. Inputs are references into the published
/// slots (no copy per reader); outputs are the block's pending slots, published at
/// release + deadline.
pub struct Io<'a> {
    pub(crate) inputs: &'a [Option<&'a dyn AnySlot>],
    pub(crate) outputs: &'a mut [Box<dyn AnySlot>],
    /// Tick of the previous release of this block (for freshness).
    pub(crate) prev_release: Option<Tick>,
    /// Bit i set when output i was written during this release.
    written: u64,
}

impl<'a> Io<'a> {
    /// Builds an `Io` over explicit slots (tests, `dart block`, other executors).
    pub fn new(
        inputs: &'a [Option<&'a dyn AnySlot>],
        outputs: &'a mut [Box<dyn AnySlot>],
        prev_release: Option<Tick>,
    ) -> Self {
        Self {
            inputs,
            outputs,
            prev_release,
            written: 0,
        }
    }

    /// Bit i is set when output i was written during this release (at most 64 outputs).
    pub fn written_mask(&self) -> u64 {
        self.written
    }

    fn slot<T: Message>(&self, port: In<T>) -> Option<&Slot<T>> {
        let s = (*self.inputs.get(port.0)?)?;
        let s = s.as_any().downcast_ref::<Slot<T>>()?;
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

    /// Whether input `port` is wired in the graph.
    pub fn is_wired<T: Message>(&self, port: In<T>) -> bool {
        matches!(self.inputs.get(port.0), Some(Some(_)))
    }

    /// Writes an output; it is published at release + deadline.
    pub fn write<T: Message>(&mut self, port: Out<T>, value: T) {
        if let Some(v) = self.output_mut(port) {
            *v = value;
        }
    }

    /// In-place access to an output (large messages); marks it written.
    pub fn output_mut<T: Message>(&mut self, port: Out<T>) -> Option<&mut T> {
        let s = self.outputs.get_mut(port.0)?;
        let s = s.as_any_mut().downcast_mut::<Slot<T>>()?;
        self.written |= 1u64.checked_shl(port.0 as u32).unwrap_or(0);
        Some(&mut s.value)
    }
}
