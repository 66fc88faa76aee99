//! The lockstep executor: one thread, virtual clock, as fast as the CPU allows.

use super::Observer;
use super::wiring::Wiring;
use crate::block::{Block, BlockFault, BuildContext, Context, Io};
use crate::graph::{Graph, GraphError};
use crate::msg::{AnySlot, Health, Message, Slot, fnv1a};
use crate::registry::MAX_INPUTS;
use crate::time::Tick;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A sample fed from outside (a log on replay): CDR bytes published on `channel` at `tick`.
pub struct Injection {
    pub tick: Tick,
    pub channel: usize,
    pub bytes: Vec<u8>,
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RunEnd {
    /// Reached the requested end tick.
    Duration { tick: Tick },
    /// A block asked to stop (mission complete) during the release at `tick`.
    Stopped { tick: Tick, reason: String },
    /// A block used a port handle that is not its declared port: an error.
    Fault(BlockFault),
}

impl RunEnd {
    pub fn tick(&self) -> Tick {
        match self {
            Self::Duration { tick } | Self::Stopped { tick, .. } => *tick,
            Self::Fault(f) => f.tick,
        }
    }
}

/// A block could not be built from its parameters.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{0}")]
pub struct BuildError(pub GraphError);

struct Node {
    block: Box<dyn Block>,
    period: Tick,
    deadline: Tick,
    next_release: Tick,
    k: u64,
    prev_release: Option<Tick>,
    inputs: Vec<Option<usize>>,
    outputs: std::ops::Range<usize>,
    pending: Vec<Box<dyn AnySlot>>,
    /// Outputs written by the last release (bit per output), published at `pending_at`.
    pending_mask: u64,
    pending_at: Option<Tick>,
    rng: ChaCha8Rng,
    /// Fed from outside instead of being stepped (replayed sources).
    replaced: bool,
    steps: u64,
    rate_hz: u32,
    /// Longest step so far, ns (only with [`Runtime::enable_profiling`]).
    max_step_ns: u64,
    /// Running totals of the block's health counters.
    health: Health,
}

/// Builds block `bi` of `graph` and its generator (seeded with `seed` mixed with the
/// block's name, so adding a block changes no other stream). Shared by the executors.
pub(crate) fn build_block(
    graph: &Graph,
    bi: usize,
    seed: u64,
) -> Result<(Box<dyn Block>, ChaCha8Rng), BuildError> {
    let b = &graph.blocks[bi];
    let ctx = BuildContext {
        name: b.name.clone(),
        rate_hz: b.rate_hz,
        base_hz: graph.time.base_hz,
    };
    let block = (b.spec.build)(&b.params, &ctx).map_err(|e| {
        BuildError(GraphError {
            loc: Some(b.loc.clone()),
            message: format!("block `{}` ({}): {e}", b.name, b.kind),
        })
    })?;
    Ok((
        block,
        ChaCha8Rng::seed_from_u64(seed ^ fnv1a(b.name.as_bytes())),
    ))
}

/// A built graph: blocks, wire slots and the logical clock.
pub struct Runtime {
    pub graph: Graph,
    wiring: Wiring,
    nodes: Vec<Node>,
    channels: Vec<Box<dyn AnySlot>>,
    injections: std::collections::VecDeque<Injection>,
    /// The next tick not yet processed.
    now: Tick,
    stop: Option<String>,
    fault: Option<BlockFault>,
    pub injection_errors: u64,
    profiling: bool,
}

impl Runtime {
    /// Builds every block of a checked graph. `seed` seeds each block's generator
    /// (mixed with the block's name, so adding a block changes no other stream).
    pub fn new(graph: Graph, seed: u64) -> Result<Self, BuildError> {
        let wiring = Wiring::new(&graph);
        let channels = wiring.channels.iter().map(|c| c.msg.new_slot()).collect();
        let mut nodes = Vec::new();
        for (bi, b) in graph.blocks.iter().enumerate() {
            let (block, rng) = build_block(&graph, bi, seed)?;
            nodes.push(Node {
                block,
                period: b.period_ticks(&graph.time),
                deadline: b.deadline_ticks,
                next_release: 0,
                k: 0,
                prev_release: None,
                inputs: wiring.inputs(bi).to_vec(),
                outputs: wiring.outputs(bi),
                pending: b.spec.outputs.iter().map(|p| p.msg.new_slot()).collect(),
                pending_mask: 0,
                pending_at: None,
                rng,
                // a driver node's outputs come from a log here (its device in real time)
                replaced: b.driver.is_some(),
                steps: 0,
                rate_hz: b.rate_hz,
                max_step_ns: 0,
                health: Health::default(),
            });
        }
        Ok(Self {
            graph,
            wiring,
            nodes,
            channels,
            injections: Default::default(),
            now: 0,
            stop: None,
            fault: None,
            injection_errors: 0,
            profiling: false,
        })
    }

    /// Which output feeds which input (the channel numbering of every executor).
    pub fn wiring(&self) -> &Wiring {
        &self.wiring
    }

    /// Channel index of output `block.port`.
    pub fn channel(&self, name: &str) -> Option<usize> {
        self.wiring.channel(name)
    }

    pub fn channel_count(&self) -> usize {
        self.channels.len()
    }

    /// `block.port` of a channel.
    pub fn channel_name(&self, ch: usize) -> String {
        self.wiring.channels[ch].name.clone()
    }

    /// (block index, output port index) of a channel.
    pub fn channel_owner(&self, ch: usize) -> (usize, usize) {
        let c = &self.wiring.channels[ch];
        (c.block, c.port)
    }

    /// The published slot of a channel.
    pub fn slot(&self, ch: usize) -> &dyn AnySlot {
        &*self.channels[ch]
    }

    /// Latest published value of a channel, with its tick (tools, tests, the simulator's report).
    pub fn read<T: Message>(&self, ch: usize) -> Option<(&T, Tick)> {
        let s = self.channels.get(ch)?.as_any().downcast_ref::<Slot<T>>()?;
        Some((&s.value, s.tick?))
    }

    /// Stops stepping `block` and feeds its outputs from injections instead.
    pub fn replace_with_feed(&mut self, block: usize) {
        self.nodes[block].replaced = true;
    }

    /// Queues samples to publish at their ticks (must be sorted by tick).
    pub fn inject(&mut self, injections: impl IntoIterator<Item = Injection>) {
        self.injections.extend(injections);
    }

    /// The next tick to be processed.
    pub fn now(&self) -> Tick {
        self.now
    }

    /// Times every step from now on (calibration of worst-case step times).
    pub fn enable_profiling(&mut self) {
        self.profiling = true;
    }

    /// The longest step of each block so far, ns (0 unless profiling was enabled).
    pub fn max_step_ns(&self) -> Vec<u64> {
        self.nodes.iter().map(|n| n.max_step_ns).collect()
    }

    /// Number of steps each block has taken.
    pub fn step_counts(&self) -> Vec<u64> {
        self.nodes.iter().map(|n| n.steps).collect()
    }

    fn next_event(&self) -> Tick {
        let mut t = self.injections.front().map_or(Tick::MAX, |i| i.tick);
        for n in &self.nodes {
            if !n.replaced {
                t = t.min(n.next_release);
            }
            if let Some(p) = n.pending_at {
                t = t.min(p);
            }
        }
        t
    }

    /// Runs until tick `end` (exclusive) or until a block requests a stop.
    pub fn run_until<O: Observer + ?Sized>(&mut self, end: Tick, obs: &mut O) -> RunEnd {
        loop {
            let t = self.next_event().max(self.now);
            if t >= end {
                self.now = end;
                return RunEnd::Duration { tick: end };
            }
            self.process_tick(t, obs);
            self.now = t + 1;
            if let Some(f) = self.fault.take() {
                return RunEnd::Fault(f);
            }
            if let Some(reason) = self.stop.take() {
                return RunEnd::Stopped { tick: t, reason };
            }
        }
    }

    fn process_tick<O: Observer + ?Sized>(&mut self, t: Tick, obs: &mut O) {
        self.publish_pending(t, obs);
        self.publish_injections(t, obs);
        self.release(t);
    }

    fn publish_pending<O: Observer + ?Sized>(&mut self, t: Tick, obs: &mut O) {
        for n in &mut self.nodes {
            if n.pending_at != Some(t) {
                continue;
            }
            n.pending_at = None;
            let mask = std::mem::take(&mut n.pending_mask);
            for (i, (slot, ch)) in n.pending.iter_mut().zip(n.outputs.clone()).enumerate() {
                if mask & (1 << i) == 0 {
                    continue;
                }
                // swap, not copy: large messages move by pointer
                std::mem::swap(slot, &mut self.channels[ch]);
                let published = &mut self.channels[ch];
                published.set_tick(Some(t));
                obs.published(t, ch, &**published);
            }
        }
    }

    fn publish_injections<O: Observer + ?Sized>(&mut self, t: Tick, obs: &mut O) {
        while self.injections.front().is_some_and(|i| i.tick <= t) {
            let Some(inj) = self.injections.pop_front() else {
                break;
            };
            let Some(slot) = self.channels.get_mut(inj.channel) else {
                self.injection_errors += 1;
                continue;
            };
            if slot.decode(&inj.bytes).is_err() {
                self.injection_errors += 1;
                continue;
            }
            slot.set_tick(Some(t));
            obs.published(t, inj.channel, &**slot);
        }
    }

    fn release(&mut self, t: Tick) {
        let base_hz = self.graph.time.base_hz;
        for (bi, n) in self.nodes.iter_mut().enumerate() {
            if n.replaced || n.next_release != t {
                continue;
            }
            let b = &self.graph.blocks[bi];
            let mut refs: [Option<&dyn AnySlot>; MAX_INPUTS] = [None; MAX_INPUTS];
            for (r, ch) in refs.iter_mut().zip(&n.inputs) {
                *r = ch.map(|c| &*self.channels[c]);
            }
            let inputs = &refs[..n.inputs.len()];
            let mut io =
                Io::new(&b.spec, inputs, &mut n.pending, n.prev_release).with_health(&mut n.health);
            let mut ctx = Context {
                tick: t,
                k: n.k,
                base_hz,
                rate_hz: n.rate_hz,
                rng: &mut n.rng,
                stop: &mut self.stop,
            };
            if self.profiling {
                let t0 = std::time::Instant::now();
                n.block.step(&mut io, &mut ctx);
                n.max_step_ns = n.max_step_ns.max(t0.elapsed().as_nanos() as u64);
            } else {
                n.block.step(&mut io, &mut ctx);
            }
            n.pending_mask = io.written_mask();
            if let Some(fault) = io.fault() {
                self.fault.get_or_insert(BlockFault {
                    tick: t,
                    block: b.name.clone(),
                    kind: b.spec.kind,
                    fault,
                });
            }
            n.steps += 1;
            if n.pending_mask != 0 {
                n.pending_at = Some(t + n.deadline);
            }
            n.prev_release = Some(t);
            n.k += 1;
            n.next_release = t + n.period;
        }
    }
}
