//! The checked graph the executors run.

use super::{Loc, placement};
use crate::block::BlockSpec;
use crate::driver::DriverSpec;
use crate::param::Params;
use crate::time::{Tick, TimeBase};

/// A checked block instance.
#[derive(Clone)]
pub struct GraphBlock {
    pub name: String,
    pub kind: String,
    pub spec: BlockSpec,
    pub rate_hz: u32,
    /// Publication delay after each release (LET deadline), ticks, 1..=period.
    pub deadline_ticks: Tick,
    pub params: Params,
    /// The process the graph placed it in; `None` for [`placement::DEFAULT_PROCESS`]
    /// (use [`Graph::process`], which applies the default).
    pub process: Option<String>,
    /// Declared worst-case step time, seconds (`wcet:`), for response-time analysis.
    pub wcet_s: Option<f64>,
    pub loc: Loc,
    /// A driver node (declared under `drivers:`): its kind's spec. Its `spec` is
    /// [`DriverSpec::block_spec`]; no executor steps it (see [`crate::driver`]).
    pub driver: Option<DriverSpec>,
}

impl GraphBlock {
    pub fn period_ticks(&self, tb: &TimeBase) -> Tick {
        tb.period_ticks(self.rate_hz)
    }
}

/// A checked wire: output `from_port` of block `from` feeds input `to_port` of `to`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GraphWire {
    pub from: usize,
    pub from_port: usize,
    pub to: usize,
    pub to_port: usize,
}

/// A graph checked against a registry, ready to build and run.
#[derive(Clone)]
pub struct Graph {
    pub blocks: Vec<GraphBlock>,
    pub wires: Vec<GraphWire>,
    pub time: TimeBase,
    /// The merged graph as one self-contained RON file (stored in logs; printed by
    /// `dart graph expand`).
    pub text: String,
}

impl Graph {
    pub fn block(&self, name: &str) -> Option<usize> {
        self.blocks.iter().position(|b| b.name == name)
    }

    /// `block.port` name of an output.
    pub fn output_name(&self, block: usize, port: usize) -> String {
        let b = &self.blocks[block];
        format!("{}.{}", b.name, b.spec.outputs[port].name)
    }

    /// Blocks with no inputs at all and driver nodes: the sources, replaced by recorded
    /// data on replay (and always recorded).
    pub fn sources(&self) -> Vec<usize> {
        (0..self.blocks.len())
            .filter(|i| {
                let b = &self.blocks[*i];
                b.spec.inputs.is_empty() || b.driver.is_some()
            })
            .collect()
    }

    /// The driver nodes, in graph order.
    pub fn drivers(&self) -> Vec<usize> {
        (0..self.blocks.len())
            .filter(|i| self.blocks[*i].driver.is_some())
            .collect()
    }

    /// The process of block `block`, default applied.
    pub fn process(&self, block: usize) -> &str {
        placement::of(&self.blocks[block])
    }

    /// The processes of the graph, in the order of their first block.
    pub fn processes(&self) -> Vec<&str> {
        let mut out: Vec<&str> = Vec::new();
        for b in &self.blocks {
            let p = placement::of(b);
            if !out.contains(&p) {
                out.push(p);
            }
        }
        out
    }

    /// The wires whose two blocks are in different processes, in graph order.
    pub fn cross_process_wires(&self) -> impl Iterator<Item = &GraphWire> {
        self.wires
            .iter()
            .filter(|w| self.process(w.from) != self.process(w.to))
    }
}
