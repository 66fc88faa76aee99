//! Checking a merged graph against the [`Registry`], in one pass that reports every
//! error it can: kinds, rates, deadlines, `wcet`, parameters, the time base, wires,
//! unconnected inputs, placement, and finally building every block with its
//! parameters (what `dart run` would do), so that `dart graph check` accepts exactly
//! what `run` accepts.
//!
//! A check whose inputs are wrong is skipped rather than reported again: the wires of
//! a block of unknown kind, the deadline of a block whose rate was refused, the build
//! of a block with a wrong parameter, the unconnected inputs of a graph one of whose
//! files could not be read.

use super::file::Item;
use super::limits::{MAX_FILE_BYTES, mib};
use super::merge::{Decl, Merged, WireDecl, reference};
use super::{Graph, GraphBlock, GraphError, GraphWire, Loc, placement};
use crate::block::{BlockSpec, BuildContext, PortSpec};
use crate::driver::{DriverContext, DriverSpec};
use crate::param::{self, ParamError, Params};
use crate::registry::{Registry, closest};
use crate::time::{TimeBase, TimeError, checked_lcm, rate_list};
use std::collections::{HashMap, HashSet};

/// What the checks of one block entry found.
struct Checked<'r> {
    spec: &'r BlockSpec,
    /// A driver node: its kind.
    driver: Option<DriverSpec>,
    rate_hz: u32,
    /// The rate is admissible and part of the time base.
    rate_ok: bool,
    deadline: Option<(f64, Loc)>,
    wcet_s: Option<f64>,
    params: Params,
    params_ok: bool,
}

impl Merged {
    /// Checks the merged graph against `registry`; returns every error found
    /// (loading and merging errors first).
    pub fn check(&self, registry: &Registry) -> Result<Graph, Vec<GraphError>> {
        let mut errors = self.errors.clone();
        // the parameters as the merged graph writes them out (named values expanded)
        let mut written = 0u64;
        let mut checked: Vec<Option<Checked>> = self
            .decls
            .iter()
            .map(|d| check_decl(d, self, registry, &mut errors, &mut written))
            .collect();
        let time = time_base(&self.decls, &mut checked, &mut errors);
        let mut blocks = Vec::new();
        // per block: its declaration, and whether it can be built
        let mut decl_of = Vec::new();
        let mut buildable = Vec::new();
        let mut index = vec![None; self.decls.len()];
        // blocks first, then driver nodes, each in declaration order: the order in which
        // `graph expand` writes them, so that the expanded file is the same graph
        let order = (0..self.decls.len())
            .filter(|&i| !self.decls[i].driver)
            .chain((0..self.decls.len()).filter(|&i| self.decls[i].driver));
        for i in order {
            let d = &self.decls[i];
            let Some(c) = checked[i].take() else { continue };
            let period = time.period_ticks(c.rate_hz);
            let deadline_ticks = match (&c.deadline, c.rate_ok) {
                (Some((secs, loc)), true) => deadline(*secs, loc, &time, &c, &mut errors),
                _ => period,
            };
            index[i] = Some(blocks.len());
            decl_of.push(d);
            buildable.push(c.rate_ok && c.params_ok);
            blocks.push(GraphBlock {
                name: d.name.text.clone(),
                kind: d.kind.text.clone(),
                spec: *c.spec,
                rate_hz: c.rate_hz,
                deadline_ticks,
                params: c.params,
                process: self.process_of(d).map(|p| p.text.clone()),
                wcet_s: c.wcet_s,
                loc: d.name.loc.clone(),
                driver: c.driver,
            });
        }
        // a partial file of named values only (a file that graphs include for them) is
        // fine; any other graph without blocks is a mistake
        let values_only = self.partial && !self.values.is_empty();
        if self.decls.is_empty() && errors.is_empty() && !values_only {
            errors.push(GraphError {
                loc: None,
                message: "the graph has no blocks".into(),
            });
        }
        let (wires, wire_decls) = self.check_wires(&blocks, &index, &mut errors);
        if !self.partial && !self.incomplete {
            self.check_connected(&blocks, &index, &mut errors);
        }
        placement::check_wires(&blocks, &wires, &wire_decls, &mut errors);
        check_streams(&blocks, &wires, &wire_decls, &mut errors);
        placement::check_recorder(self.recorder.as_ref(), &blocks, &mut errors);
        for ((b, d), ok) in blocks.iter().zip(decl_of).zip(buildable) {
            if ok {
                build(b, d, self, &time, &mut errors);
            }
        }
        let text = self.to_ron();
        if text.len() as u64 > MAX_FILE_BYTES {
            errors.push(GraphError {
                loc: None,
                message: format!(
                    "the merged graph is {} bytes, larger than the {} a graph file may have",
                    text.len(),
                    mib(MAX_FILE_BYTES)
                ),
            });
        }
        if !errors.is_empty() {
            return Err(errors);
        }
        Ok(Graph {
            blocks,
            wires,
            time,
            text,
            recorder: self.recorder.as_ref().map(|r| r.text.clone()),
        })
    }
}

fn hint(found: Option<&str>) -> String {
    found
        .map(|s| format!(" (did you mean `{s}`?)"))
        .unwrap_or_default()
}

fn check_decl<'r>(
    d: &Decl,
    m: &Merged,
    registry: &'r Registry,
    errors: &mut Vec<GraphError>,
    written: &mut u64,
) -> Option<Checked<'r>> {
    let kind = d.kind.text.as_str();
    let found = if d.driver {
        registry.driver_block(kind)
    } else {
        registry.get(kind)
    };
    let Some(spec) = found else {
        let message = match (d.driver, registry.get(kind), registry.driver(kind)) {
            (true, Some(_), _) => {
                format!("`{kind}` is a block kind, not a driver: declare it under `blocks:`")
            }
            (false, _, Some(_)) => {
                format!("`{kind}` is a driver kind, not a block: declare it under `drivers:`")
            }
            (true, ..) => format!(
                "unknown driver kind `{kind}`{}; `dart drivers` lists them",
                hint(registry.suggest_driver(kind))
            ),
            (false, ..) => format!(
                "unknown block kind `{kind}`{}; `dart blocks` lists them",
                hint(registry.suggest(kind))
            ),
        };
        errors.push(GraphError::at(&d.kind.loc, message));
        return None;
    };
    let driver = if d.driver {
        registry.driver(kind).copied()
    } else {
        None
    };
    if driver.is_some() {
        for (field, item) in [("deadline", &d.deadline), ("wcet", &d.wcet)] {
            if let Some(item) = item {
                errors.push(GraphError::at(
                    &item.loc,
                    format!(
                        "a driver has no `{field}` (it publishes at the arrival of its samples; its `rate` bounds how often)"
                    ),
                ));
            }
        }
    }
    if spec.default_rate == 0 {
        // a registry mistake, not the graph's: without a rate there is no period
        errors.push(GraphError::at(
            &d.kind.loc,
            format!("block kind `{}` declares a default rate of 0 Hz", spec.kind),
        ));
        return None;
    }
    let (rate_hz, rate_ok) = match &d.rate {
        None => (spec.default_rate, true),
        Some(r) => match ron::from_str::<u32>(&r.text) {
            Ok(hz) if hz > 0 && spec.rates.allows(hz) => (hz, true),
            Ok(hz) => {
                errors.push(GraphError::at(
                    &r.loc,
                    format!(
                        "rate {hz} Hz is not allowed for `{}` (allowed: {})",
                        spec.kind, spec.rates
                    ),
                ));
                (spec.default_rate, false)
            }
            Err(_) => {
                errors.push(GraphError::at(
                    &r.loc,
                    "`rate` must be a positive integer (Hz)",
                ));
                (spec.default_rate, false)
            }
        },
    };
    let deadline = d
        .deadline
        .as_ref()
        .filter(|_| driver.is_none())
        .and_then(|item| match ron::from_str::<f64>(&item.text) {
            Ok(v) if v.is_finite() && v > 0.0 => Some((v, item.loc.clone())),
            _ => {
                errors.push(GraphError::at(
                    &item.loc,
                    "`deadline` must be a positive number of seconds (0 is not allowed)",
                ));
                None
            }
        });
    let wcet_s =
        d.wcet
            .as_ref()
            .filter(|_| driver.is_none())
            .and_then(|item| match ron::from_str::<f64>(&item.text) {
                Ok(v) if v.is_finite() && v > 0.0 && v <= 3600.0 => Some(v),
                _ => {
                    errors.push(GraphError::at(
                        &item.loc,
                        "`wcet` must be a positive number of seconds (worst-case step time)",
                    ));
                    None
                }
            });
    let after_fields = errors.len();
    let (params, resolved) = check_params(d, m, spec, errors, written);
    Some(Checked {
        spec,
        driver,
        rate_hz,
        rate_ok,
        deadline,
        wcet_s,
        params,
        params_ok: resolved && errors.len() == after_fields,
    })
}

/// The time base of the admissible rates. The first rate that would push it above
/// [`crate::time::MAX_BASE_HZ`] (or out of `u64`) is reported with every rate of the
/// graph; that block and any later one that would do the same are left out of it.
fn time_base(
    decls: &[Decl],
    checked: &mut [Option<Checked>],
    errors: &mut Vec<GraphError>,
) -> TimeBase {
    let all: Vec<u32> = checked
        .iter()
        .flatten()
        .filter(|c| c.rate_ok)
        .map(|c| c.rate_hz)
        .collect();
    let mut base = 1u64;
    let mut reported = false;
    for (d, c) in decls.iter().zip(checked.iter_mut()) {
        let Some(c) = c.as_mut().filter(|c| c.rate_ok) else {
            continue;
        };
        match checked_lcm(base, u64::from(c.rate_hz)).map(TimeBase::new) {
            Some(Ok(tb)) => base = tb.base_hz,
            _ => {
                c.rate_ok = false;
                if !reported {
                    reported = true;
                    let e = TimeError::BaseTooHigh {
                        rates: rate_list(all.iter().copied()),
                        base: all
                            .iter()
                            .try_fold(1u64, |b, &r| checked_lcm(b, u64::from(r))),
                    };
                    let loc = d.rate.as_ref().map_or(&d.name.loc, |r| &r.loc);
                    errors.push(GraphError::at(
                        loc,
                        format!("rate {} Hz of `{}`: {e}", c.rate_hz, d.name.text),
                    ));
                }
            }
        }
    }
    TimeBase { base_hz: base }
}

/// A deadline in ticks: at least one tick, at most the period (else the period).
fn deadline(
    secs: f64,
    loc: &Loc,
    time: &TimeBase,
    c: &Checked,
    errors: &mut Vec<GraphError>,
) -> u64 {
    let period = time.period_ticks(c.rate_hz);
    match time.ticks(secs) {
        Ok(t) if (1..=period).contains(&t) => t,
        _ => {
            errors.push(GraphError::at(
                loc,
                format!(
                    "deadline {secs} s must be at least one base tick (1/{} s) and at most the period ({} s)",
                    time.base_hz,
                    1.0 / f64::from(c.rate_hz)
                ),
            ));
            period
        }
    }
}

/// The block's parameters, each checked against its schema (a reference `"$name"`
/// replaced by its value), and whether every given one could be looked up.
/// `written`: bytes of parameter text of the graph so far. The merged graph writes every
/// use of a named value out, and must fit a graph file: a value used past that bound is
/// refused at its use, before it is copied (a 1 MiB value used by a thousand blocks
/// would otherwise take a gigabyte, and its checks minutes).
fn check_params(
    d: &Decl,
    m: &Merged,
    spec: &BlockSpec,
    errors: &mut Vec<GraphError>,
    written: &mut u64,
) -> (Params, bool) {
    let mut unresolved = false;
    for (k, _) in &d.params {
        if !spec.params.iter().any(|p| p.name == k.text) {
            errors.push(GraphError::at(
                &k.loc,
                format!(
                    "unknown parameter `{}` for `{}`{}",
                    k.text,
                    spec.kind,
                    hint(closest(&k.text, spec.params.iter().map(|p| p.name)))
                ),
            ));
        }
    }
    let mut values = Vec::new();
    for p in spec.params {
        let given = d.params.iter().find(|(k, _)| k.text == p.name);
        let text = match (given, p.default) {
            (Some((_, v)), _) => match m.resolve(v) {
                // `"$camera model"`: meant for a value whose name was refused, reported
                Ok(_) if m.refers_to_refused(v) => {
                    unresolved = true;
                    continue;
                }
                Ok(text) => text,
                Err(name) if m.incomplete || m.refused_values.contains(name) => {
                    // a file could not be read (it may have declared the value), or the
                    // value was refused and reported
                    unresolved = true;
                    continue;
                }
                Err(name) => {
                    errors.push(GraphError::at(
                        &v.loc,
                        format!(
                            "no value named `{name}`{} (values are declared in `values: {{...}}`)",
                            hint(closest(name, m.value_names()))
                        ),
                    ));
                    continue;
                }
            },
            (None, Some(def)) => {
                values.push((p.name.to_string(), def.to_string()));
                continue;
            }
            (None, None) => {
                errors.push(GraphError::at(
                    &d.name.loc,
                    format!(
                        "missing parameter `{}` ({}, {}) for block `{}` of kind `{}`",
                        p.name, p.kind, p.unit, d.name.text, spec.kind
                    ),
                ));
                continue;
            }
        };
        let before = *written;
        *written += text.text.len() as u64;
        if *written > MAX_FILE_BYTES {
            unresolved = true;
            if before > MAX_FILE_BYTES {
                continue; // reported once, at the use that passed the bound
            }
            let v = given.map_or(&text.loc, |(_, v)| &v.loc);
            let used = match given.map(|(_, v)| reference(&v.text)) {
                Some(Some(name)) => format!(" (value `{name}` written out here)"),
                _ => String::new(),
            };
            errors.push(GraphError::at(
                v,
                format!(
                    "parameter `{}` of block `{}`: the graph's parameters written out pass \
                     the {} a merged graph may have{used}",
                    p.name,
                    d.name.text,
                    mib(MAX_FILE_BYTES)
                ),
            ));
            continue;
        }
        if let Err(e) = param::validate(p, &text.text) {
            let loc = match e.offset {
                Some(off) if text.loc != Loc::command_line() => advance(&text.loc, &text.text, off),
                _ => text.loc.clone(),
            };
            // a named value: reported where it is written, saying which use failed
            let used = match given.map(|(_, v)| reference(&v.text)) {
                Some(Some(name)) => format!(" (value `{name}`, used by block `{}`)", d.name.text),
                _ => String::new(),
            };
            errors.push(GraphError::at(&loc, format!("{e}{used}")));
        }
        values.push((p.name.to_string(), text.text.clone()));
    }
    (Params::from_pairs(values), !unresolved)
}

/// The location `off` bytes into `text`, which starts at `loc`.
fn advance(loc: &Loc, text: &str, off: usize) -> Loc {
    // the char boundary at or before `off` (str::floor_char_boundary needs Rust 1.91)
    let mut end = off.min(text.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let before = &text[..end];
    let lines = before.matches('\n').count();
    let last = before.rsplit('\n').next().map_or(0, |l| l.chars().count());
    Loc {
        file: loc.file.clone(),
        line: loc.line + lines,
        col: if lines == 0 { loc.col + last } else { last + 1 },
    }
}

impl Merged {
    /// The checked wires, each with the declaration it came from.
    fn check_wires<'m>(
        &'m self,
        blocks: &[GraphBlock],
        index: &[Option<usize>],
        errors: &mut Vec<GraphError>,
    ) -> (Vec<GraphWire>, Vec<&'m WireDecl>) {
        let by_name: HashMap<&str, usize> = self
            .decls
            .iter()
            .enumerate()
            .map(|(i, d)| (d.name.text.as_str(), i))
            .collect();
        // "did you mean" costs a comparison with every name: for the first few only
        let mut hints = 32;
        // Some(Some(b)): block b; Some(None): a block whose kind is unknown (its
        // wires cannot be checked, and that was reported); None: reported here
        let mut find = |it: &Item, errors: &mut Vec<GraphError>| -> Option<Option<usize>> {
            if let Some(&i) = by_name.get(it.text.as_str()) {
                return Some(index[i]);
            }
            if !(self.incomplete || self.refused.contains(&it.text)) {
                let names = self.decls.iter().map(|d| d.name.text.as_str());
                hints -= 1;
                errors.push(GraphError::at(
                    &it.loc,
                    format!(
                        "no block named `{}`{}",
                        it.text,
                        hint((hints > 0).then(|| closest(&it.text, names)).flatten())
                    ),
                ));
            }
            None
        };
        let mut wires = Vec::new();
        let mut decls = Vec::new();
        for w in &self.wires {
            let (f, t) = (find(&w.from.0, errors), find(&w.to.0, errors));
            let (Some(Some(fb)), Some(Some(tb))) = (f, t) else {
                continue;
            };
            let (from, to) = (&blocks[fb], &blocks[tb]);
            let out = from.spec.output(&w.from.1.text);
            let inp = to.spec.input(&w.to.1.text);
            let (Some((op, ospec)), Some((ip, ispec))) = (out, inp) else {
                if out.is_none() {
                    errors.push(port_error(from, &w.from.1, "output", from.spec.outputs));
                }
                if inp.is_none() {
                    errors.push(port_error(to, &w.to.1, "input", to.spec.inputs));
                }
                continue;
            };
            if ospec.msg != ispec.msg {
                errors.push(GraphError::at(
                    &w.to.0.loc,
                    format!(
                        "type mismatch: `{}.{}` publishes {} but `{}.{}` expects {}",
                        from.name, ospec.name, ospec.msg.name, to.name, ispec.name, ispec.msg.name
                    ),
                ));
                continue;
            }
            wires.push(GraphWire {
                from: fb,
                from_port: op,
                to: tb,
                to_port: ip,
            });
            decls.push(w);
        }
        (wires, decls)
    }

    /// Every required input must be fed by a wire. The error points at the top-level
    /// file (the file the user checks or runs): at the block there when that file
    /// names it, else at the `include` entry that brought the block in, naming where
    /// the block is declared.
    fn check_connected(
        &self,
        blocks: &[GraphBlock],
        index: &[Option<usize>],
        errors: &mut Vec<GraphError>,
    ) {
        let fed: HashSet<(&str, &str)> = self
            .wires
            .iter()
            .map(|w| (w.to.0.text.as_str(), w.to.1.text.as_str()))
            .chain(self.attempted.iter().map(|(b, p)| (b.as_str(), p.as_str())))
            .collect();
        for (d, i) in self.decls.iter().zip(index) {
            let Some(b) = i.map(|i| &blocks[i]) else {
                continue;
            };
            for p in b.spec.inputs.iter().filter(|p| p.required) {
                if fed.contains(&(b.name.as_str(), p.name)) {
                    continue;
                }
                let msg = format!(
                    "required input `{}.{}` ({}) is not connected",
                    b.name, p.name, p.msg.name
                );
                let declared = format!("block `{}` is declared at {}", b.name, d.declared_at);
                errors.push(match &self.files[d.file].via {
                    None if d.declared_at.file == d.name.loc.file => {
                        GraphError::at(&d.name.loc, msg)
                    }
                    None => GraphError::at(&d.name.loc, format!("{msg} ({declared})")),
                    Some(entry) => {
                        GraphError::at(entry, format!("{msg} ({declared}, included here)"))
                    }
                });
            }
        }
    }
}

fn port_error(b: &GraphBlock, it: &Item, dir: &str, ports: &[PortSpec]) -> GraphError {
    let names: Vec<&str> = ports.iter().map(|p| p.name).collect();
    GraphError::at(
        &it.loc,
        format!(
            "`{}` ({}) has no {dir} port `{}` (its {dir}s: {})",
            b.name,
            b.kind,
            it.text,
            if names.is_empty() {
                "none".into()
            } else {
                names.join(", ")
            }
        ),
    )
}

/// Builds the block as the executors will, and reports a refusal at the parameter it
/// names (its value in the file, or the block when the value is the default).
fn build(b: &GraphBlock, d: &Decl, m: &Merged, time: &TimeBase, errors: &mut Vec<GraphError>) {
    let result = match b.driver {
        // a driver reads its parameters into its configuration, without the device
        Some(driver) => (driver.check)(
            &b.params,
            &DriverContext {
                name: b.name.clone(),
                rate_hz: b.rate_hz,
                base_hz: time.base_hz,
            },
        ),
        None => {
            let ctx = BuildContext {
                name: b.name.clone(),
                rate_hz: b.rate_hz,
                base_hz: time.base_hz,
            };
            (b.spec.build)(&b.params, &ctx).map(drop)
        }
    };
    if let Err(e) = result {
        errors.push(build_error(b, d, m, &e));
    }
}

/// A driver's stream output (every sample matters: byte chunks) read by a block slower
/// than the driver loses samples, since a release reads only the latest one: refused.
fn check_streams(
    blocks: &[GraphBlock],
    wires: &[GraphWire],
    decls: &[&WireDecl],
    errors: &mut Vec<GraphError>,
) {
    for (w, d) in wires.iter().zip(decls) {
        let (from, to) = (&blocks[w.from], &blocks[w.to]);
        let Some(driver) = from.driver else { continue };
        let port = from.spec.outputs[w.from_port].name;
        if !driver.streams.contains(&port) || to.driver.is_some() || to.rate_hz >= from.rate_hz {
            continue;
        }
        errors.push(GraphError::at(
            &d.loc,
            format!(
                "`{}.{port}` delivers every chunk of a byte stream, at most one per period of \
                 `{}` ({} Hz), and a release reads only the latest: `{}` at {} Hz would miss \
                 chunks; run it at {} Hz or more, or lower the driver's rate",
                from.name, from.name, from.rate_hz, to.name, to.rate_hz, from.rate_hz
            ),
        ));
    }
}

fn build_error(b: &GraphBlock, d: &Decl, m: &Merged, e: &ParamError) -> GraphError {
    let node = if b.driver.is_some() {
        "driver"
    } else {
        "block"
    };
    let what = format!("{node} `{}` ({}): {e}", b.name, b.kind);
    if let Some((_, v)) = d.params.iter().find(|(k, _)| k.text == e.param) {
        // a named value: at the reference, saying where the value is written
        let from = match (reference(&v.text), m.resolve(v)) {
            (Some(name), Ok(value)) => format!(" (value `{name}`, written at {})", value.loc),
            _ => String::new(),
        };
        return GraphError::at(&v.loc, format!("{what}{from}"));
    }
    let default = b.spec.params.iter().any(|p| p.name == e.param);
    GraphError::at(
        &d.name.loc,
        if default {
            format!("{what} (the parameter's default value)")
        } else {
            what
        },
    )
}
