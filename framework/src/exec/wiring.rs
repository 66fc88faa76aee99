//! The wiring table of a checked [`Graph`]: one channel per output port, numbered in
//! graph order (block 0's outputs first, then block 1's, ...), with the producer that
//! owns it, the inputs that read it, its message type and the producer's schedule.
//!
//! Every executor numbers channels from this one table (lockstep [`Runtime`], real-time
//! [`RtExecutor`]), so a channel index means the same wire to every observer: the
//! recorder, the replay comparison and the display sink, which looks channels up by
//! message type ([`Wiring::of_type`]) and by who reads them ([`Wiring::feeds`]).
//!
//! [`Runtime`]: super::Runtime
//! [`RtExecutor`]: super::RtExecutor

use crate::graph::Graph;
use crate::msg::MsgType;
use crate::time::Tick;
use std::ops::Range;

/// An input port that reads a channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Reader {
    pub block: usize,
    pub port: usize,
}

/// One output port and the inputs wired to it.
#[derive(Clone, Debug)]
pub struct Channel {
    /// `block.port`.
    pub name: String,
    /// The producing block and its output port.
    pub block: usize,
    pub port: usize,
    pub msg: MsgType,
    /// The producer's period and LET deadline, ticks: release `k` at `k * period`
    /// publishes at `k * period + deadline`.
    pub period: Tick,
    pub deadline: Tick,
    /// Every input reading this channel, in wire order.
    pub readers: Vec<Reader>,
}

/// Which output feeds which input, for a whole graph.
#[derive(Clone, Debug, Default)]
pub struct Wiring {
    pub channels: Vec<Channel>,
    /// Per block: its channels (outputs, in port order).
    outputs: Vec<Range<usize>>,
    /// Per block, per input port: the channel it reads (None: unconnected).
    inputs: Vec<Vec<Option<usize>>>,
}

impl Wiring {
    pub fn new(g: &Graph) -> Self {
        let mut channels = Vec::new();
        let mut outputs = Vec::with_capacity(g.blocks.len());
        for (bi, b) in g.blocks.iter().enumerate() {
            let first = channels.len();
            for (pi, p) in b.spec.outputs.iter().enumerate() {
                channels.push(Channel {
                    name: g.output_name(bi, pi),
                    block: bi,
                    port: pi,
                    msg: p.msg,
                    period: b.period_ticks(&g.time),
                    deadline: b.deadline_ticks,
                    readers: Vec::new(),
                });
            }
            outputs.push(first..channels.len());
        }
        let mut inputs: Vec<Vec<Option<usize>>> = g
            .blocks
            .iter()
            .map(|b| vec![None; b.spec.inputs.len()])
            .collect();
        for w in &g.wires {
            let ch = outputs[w.from].start + w.from_port;
            inputs[w.to][w.to_port] = Some(ch);
            channels[ch].readers.push(Reader {
                block: w.to,
                port: w.to_port,
            });
        }
        Self {
            channels,
            outputs,
            inputs,
        }
    }

    pub fn len(&self) -> usize {
        self.channels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.channels.is_empty()
    }

    /// The channel of output `block.port`.
    pub fn channel(&self, name: &str) -> Option<usize> {
        self.channels.iter().position(|c| c.name == name)
    }

    /// The channels of a block's outputs, in port order.
    pub fn outputs(&self, block: usize) -> Range<usize> {
        self.outputs.get(block).cloned().unwrap_or(0..0)
    }

    /// The channel each input port of a block reads (None: unconnected).
    pub fn inputs(&self, block: usize) -> &[Option<usize>] {
        self.inputs.get(block).map_or(&[], |v| v.as_slice())
    }

    /// The channels carrying messages of type `msg`, in channel order.
    pub fn of_type(&self, msg: MsgType) -> impl Iterator<Item = usize> + '_ {
        (0..self.channels.len()).filter(move |&c| self.channels[c].msg == msg)
    }

    /// Whether channel `ch` is read by block `block`.
    pub fn feeds(&self, ch: usize, block: usize) -> bool {
        self.channels
            .get(ch)
            .is_some_and(|c| c.readers.iter().any(|r| r.block == block))
    }
}
