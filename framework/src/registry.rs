//! The block registry compiled into the binary: every kind with its ports,
//! parameters and allowed rates, and the driver kinds beside them
//! ([`Registry::with_drivers`]). `dart blocks` and `dart drivers` print it.
//!
//! Built only by [`Registry::build`], which checks every spec before anything runs:
//! port list entry i declares index i (a reordered list is refused), unique names,
//! bounded port and counter counts, valid defaults and rates, and that every message
//! type on a port walks all of its bytes ([`crate::msg::check_coverage`]).

use crate::block::{BlockSpec, HEALTH_PORT, PortSpec};
use crate::driver::DriverSpec;
use crate::msg::{Health, MAX_COUNTERS, MsgType};
use std::any::TypeId;
use std::collections::HashSet;

/// Block kinds by name, in a stable (sorted) order.
#[derive(Clone, Default)]
pub struct Registry {
    specs: Vec<BlockSpec>,
    /// Driver kinds with the block spec of their nodes, sorted by kind.
    drivers: Vec<(DriverSpec, BlockSpec)>,
}

/// Most inputs a block may declare (the executor builds its input table on the stack).
pub const MAX_INPUTS: usize = 16;
/// Most outputs a block may declare (the written mask is a `u64`).
pub const MAX_OUTPUTS: usize = 64;

/// Why a set of block specs does not make a registry.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("block kind `{kind}`: {problem}")]
pub struct RegistryError {
    pub kind: &'static str,
    pub problem: String,
}

impl Registry {
    /// Checks every spec and builds the registry. Kinds come from several crates
    /// (`&[&dart_blocks::all(), &dart_sim::all()]`); a kind name may appear once.
    pub fn build(groups: &[&[BlockSpec]]) -> Result<Self, RegistryError> {
        let mut specs: Vec<BlockSpec> = Vec::new();
        let mut checked: HashSet<TypeId> = HashSet::new();
        for s in groups.iter().flat_map(|g| g.iter()) {
            let err = |problem: String| RegistryError {
                kind: s.kind,
                problem,
            };
            if specs.iter().any(|o| o.kind == s.kind) {
                return Err(err("declared twice".into()));
            }
            check_spec(s).map_err(err)?;
            for p in s.inputs.iter().chain(s.outputs) {
                if checked.insert(p.msg.type_id()) {
                    p.msg.check_coverage().map_err(|e| {
                        err(format!(
                            "message type `{}` of port `{}`: {e}",
                            p.msg.name, p.name
                        ))
                    })?;
                }
            }
            specs.push(*s);
        }
        specs.sort_by(|a, b| a.kind.cmp(b.kind));
        Ok(Self {
            specs,
            drivers: Vec::new(),
        })
    }

    /// Adds driver kinds (`&[&dart_drivers::all()]`), checked like block kinds (port
    /// lists, names, parameters, rates, message coverage), and: every driver declares
    /// the standard `health` output, its `streams` name outputs, and a kind name is
    /// used once among blocks and drivers.
    pub fn with_drivers(mut self, groups: &[&[DriverSpec]]) -> Result<Self, RegistryError> {
        let mut checked: HashSet<TypeId> = HashSet::new();
        for d in groups.iter().flat_map(|g| g.iter()) {
            let err = |problem: String| RegistryError {
                kind: d.kind,
                problem,
            };
            if self.get(d.kind).is_some() {
                return Err(err("is both a block kind and a driver kind".into()));
            }
            if self.driver(d.kind).is_some() {
                return Err(err("declared twice".into()));
            }
            let b = d.block_spec();
            check_spec(&b).map_err(err)?;
            if d.health().is_none() {
                return Err(err(format!(
                    "a driver declares the standard `{HEALTH_PORT}` output (`Out::health`)"
                )));
            }
            if let Some(s) = d
                .streams
                .iter()
                .find(|s| !d.outputs.iter().any(|p| p.name == **s))
            {
                return Err(err(format!("stream `{s}` is not an output")));
            }
            for p in d.inputs.iter().chain(d.outputs) {
                if checked.insert(p.msg.type_id()) {
                    p.msg.check_coverage().map_err(|e| {
                        err(format!(
                            "message type `{}` of port `{}`: {e}",
                            p.msg.name, p.name
                        ))
                    })?;
                }
            }
            self.drivers.push((*d, b));
        }
        self.drivers.sort_by(|a, b| a.0.kind.cmp(b.0.kind));
        Ok(self)
    }

    /// The driver kind `kind`.
    pub fn driver(&self, kind: &str) -> Option<&DriverSpec> {
        self.drivers.iter().find(|d| d.0.kind == kind).map(|d| &d.0)
    }

    /// The block spec of a node of driver kind `kind` ([`DriverSpec::block_spec`]).
    pub fn driver_block(&self, kind: &str) -> Option<&BlockSpec> {
        self.drivers.iter().find(|d| d.0.kind == kind).map(|d| &d.1)
    }

    /// The driver kinds, sorted.
    pub fn drivers(&self) -> impl Iterator<Item = &DriverSpec> {
        self.drivers.iter().map(|d| &d.0)
    }

    /// Driver kinds whose name is close to `kind`.
    pub fn suggest_driver(&self, kind: &str) -> Option<&'static str> {
        closest(kind, self.drivers.iter().map(|d| d.0.kind))
    }

    pub fn get(&self, kind: &str) -> Option<&BlockSpec> {
        self.specs.iter().find(|s| s.kind == kind)
    }

    pub fn iter(&self) -> impl Iterator<Item = &BlockSpec> {
        self.specs.iter()
    }

    /// Kinds whose name is close to `kind`, for "did you mean" hints.
    pub fn suggest(&self, kind: &str) -> Option<&'static str> {
        closest(kind, self.specs.iter().map(|s| s.kind))
    }
}

/// One spec's internal consistency.
fn check_spec(s: &BlockSpec) -> Result<(), String> {
    check_ports("input", s.inputs, MAX_INPUTS)?;
    check_ports("output", s.outputs, MAX_OUTPUTS)?;
    if let Some(d) = duplicate(s.inputs.iter().chain(s.outputs).map(|p| p.name)) {
        return Err(format!("duplicate port `{d}`"));
    }
    if let Some(d) = duplicate(s.params.iter().map(|p| p.name)) {
        return Err(format!("duplicate parameter `{d}`"));
    }
    if let Some(p) = s.inputs.iter().find(|p| !p.counters.is_empty()) {
        return Err(format!("input `{}` declares health counters", p.name));
    }
    for p in s.outputs {
        let is_health = p.msg == MsgType::of::<Health>();
        if (p.name == HEALTH_PORT) != is_health {
            return Err(format!(
                "output `{}`: the `{HEALTH_PORT}` output, and only it, is of type `Health` (use `Out::health`)",
                p.name
            ));
        }
        if !is_health && !p.counters.is_empty() {
            return Err(format!("output `{}` declares health counters", p.name));
        }
        if p.counters.len() > MAX_COUNTERS {
            return Err(format!("more than {MAX_COUNTERS} health counters"));
        }
        for (i, c) in p.counters.iter().enumerate() {
            if c.index != i {
                return Err(format!(
                    "health counter `{}` (index {}) is entry {i} of the list: the counter list is out of order",
                    c.name, c.index
                ));
            }
        }
        if let Some(d) = duplicate(p.counters.iter().map(|c| c.name)) {
            return Err(format!("duplicate health counter `{d}`"));
        }
    }
    if !s.rates.allows(s.default_rate) {
        return Err(format!(
            "default rate {} Hz not allowed ({})",
            s.default_rate, s.rates
        ));
    }
    for p in s.params {
        if let Some(d) = p.default {
            crate::param::validate(p, d).map_err(|e| format!("default {e}"))?;
        }
    }
    Ok(())
}

/// Entry i of a port list must be the port of index i.
fn check_ports(what: &str, ports: &[PortSpec], max: usize) -> Result<(), String> {
    if ports.len() > max {
        return Err(format!("{} {what}s, at most {max} allowed", ports.len()));
    }
    for (i, p) in ports.iter().enumerate() {
        if p.index != i {
            let hint = ports
                .iter()
                .position(|q| q.index == i)
                .map_or(String::new(), |j| {
                    format!(", and `{}` (index {i}) is entry {j}", ports[j].name)
                });
            return Err(format!(
                "{what} `{}` (index {}) is entry {i} of the {what} list{hint}: the list is out of order",
                p.name, p.index
            ));
        }
    }
    Ok(())
}

fn duplicate<'a>(names: impl Iterator<Item = &'a str>) -> Option<&'a str> {
    let mut n: Vec<&str> = names.collect();
    n.sort_unstable();
    n.windows(2).find(|w| w[0] == w[1]).map(|w| w[0])
}

/// The candidate with the smallest edit distance, if reasonably close.
pub fn closest<'a>(word: &str, candidates: impl Iterator<Item = &'a str>) -> Option<&'a str> {
    candidates
        .map(|c| (strsim::levenshtein(word, c), c))
        .filter(|(d, c)| *d <= (c.len().max(word.len()) / 3).max(1))
        .min()
        .map(|(_, c)| c)
}
