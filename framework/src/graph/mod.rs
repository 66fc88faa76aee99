//! Graph files (DESIGN.md §2 "Graph"): loading with includes and overrides, checking
//! against the [`Registry`], and the checked [`Graph`] the executors run.
//!
//! Merge rules, applied in order (each included file first, then the including one):
//! * a block name seen again **in a later file** overrides the fields it gives; when
//!   its `kind` changes, the earlier parameters are dropped, otherwise parameters are
//!   merged name by name. The same name twice **in one file** is an error.
//! * `remove: ["name"]` deletes an earlier block and every wire touching it.
//! * a wire into an input that an earlier file already feeds replaces that wire; two
//!   wires into one input in the same file are an error.
//! * `partial: true` marks a base file meant to be included (e.g. the navigation stack
//!   without its sensors): checked on its own, its unconnected required inputs are not
//!   errors. A file that includes it is complete again unless it says `partial` too.

mod dot;
mod file;
mod source;

pub use dot::to_dot;
pub use source::{FsSource, GraphSource, Loc, MemSource, line_col};

use crate::block::BlockSpec;
use crate::param::{self, Params};
use crate::registry::Registry;
use crate::time::{Tick, TimeBase};
use file::RawFile;
use ron::value::RawValue;
use std::sync::Arc;

/// A graph error with the place it refers to.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub struct GraphError {
    pub loc: Option<Loc>,
    pub message: String,
}

impl std::fmt::Display for GraphError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.loc {
            Some(l) => write!(f, "{l}: error: {}", self.message),
            None => write!(f, "error: {}", self.message),
        }
    }
}

impl GraphError {
    fn at(loc: &Loc, message: impl Into<String>) -> Self {
        Self {
            loc: Some(loc.clone()),
            message: message.into(),
        }
    }
}

/// A value as written, with where it was written.
#[derive(Clone, Debug)]
struct Item {
    text: String,
    loc: Loc,
}

#[derive(Clone, Debug)]
struct Decl {
    name: Item,
    kind: Item,
    rate: Option<Item>,
    deadline: Option<Item>,
    process: Option<Item>,
    wcet: Option<Item>,
    /// (name, value) pairs; the name's loc points at the key.
    params: Vec<(Item, Item)>,
    /// Index of the file that declared it last.
    file: usize,
}

#[derive(Clone, Debug)]
struct WireDecl {
    from: (Item, Item),
    to: (Item, Item),
    file: usize,
}

/// The merged, not yet checked contents of a graph and its includes.
#[derive(Clone, Debug, Default)]
pub struct Merged {
    decls: Vec<Decl>,
    wires: Vec<WireDecl>,
    files: usize,
    /// The top-level file declared `partial: true` (a base for includes).
    pub partial: bool,
}

struct FileCtx<'t> {
    name: Arc<str>,
    text: &'t str,
}

impl FileCtx<'_> {
    fn loc_of(&self, s: &str) -> Loc {
        let off = (s.as_ptr() as usize).saturating_sub(self.text.as_ptr() as usize);
        self.loc_at(off)
    }
    fn loc_at(&self, off: usize) -> Loc {
        let (line, col) = line_col(self.text, off);
        Loc {
            file: self.name.clone(),
            line,
            col,
        }
    }
    fn item(&self, raw: &RawValue) -> Item {
        Item {
            text: raw.get_ron().to_string(),
            loc: self.loc_of(raw.get_ron()),
        }
    }
    /// A string value: its contents, located at its first character inside the quotes.
    fn string(&self, raw: &RawValue, what: &str) -> Result<Item, GraphError> {
        let loc = self.loc_of(raw.get_ron());
        let text = raw
            .into_rust::<String>()
            .map_err(|_| GraphError::at(&loc, format!("{what} must be a string")))?;
        Ok(Item {
            text,
            loc: self.loc_of(&raw.get_ron()[1.min(raw.get_ron().len())..]),
        })
    }
}

/// Loads a graph file and its includes and merges them.
pub fn load(source: &dyn GraphSource, name: &str) -> Result<Merged, GraphError> {
    let mut merged = Merged::default();
    let mut stack = Vec::new();
    load_into(source, name, None, None, &mut merged, &mut stack)?;
    Ok(merged)
}

fn load_into(
    source: &dyn GraphSource,
    name: &str,
    from: Option<&str>,
    at: Option<&Loc>,
    merged: &mut Merged,
    stack: &mut Vec<String>,
) -> Result<(), GraphError> {
    let (display, text) = source.load(name, from).map_err(|m| GraphError {
        loc: at.cloned(),
        message: m,
    })?;
    if stack.contains(&display) {
        return Err(GraphError {
            loc: at.cloned(),
            message: format!("include cycle: {} -> {display}", stack.join(" -> ")),
        });
    }
    let ctx = FileCtx {
        name: Arc::from(display.as_str()),
        text: &text,
    };
    let opts =
        ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME);
    let raw: RawFile = opts.from_str(&text).map_err(|e| GraphError {
        loc: Some(Loc {
            file: ctx.name.clone(),
            line: e.span.start.line,
            col: e.span.start.col,
        }),
        message: syntax_message(&e.code),
    })?;
    stack.push(display.clone());
    for inc in &raw.include {
        let inc_item = ctx.string(inc, "an include")?;
        load_into(
            source,
            &inc_item.text,
            Some(&display),
            Some(&inc_item.loc),
            merged,
            stack,
        )?;
    }
    stack.pop();
    merged.files += 1;
    let file = merged.files;
    // the last file merged is the top-level one
    merged.partial = raw.partial;
    merge_file(&ctx, &raw, file, merged)
}

fn syntax_message(code: &ron::Error) -> String {
    match code {
        ron::Error::NoSuchStructField {
            expected, found, ..
        } => format!(
            "unknown field `{found}` (expected one of: {})",
            expected.join(", ")
        ),
        other => format!("syntax: {other}"),
    }
}

fn merge_file(
    ctx: &FileCtx<'_>,
    raw: &RawFile<'_>,
    file: usize,
    m: &mut Merged,
) -> Result<(), GraphError> {
    for r in &raw.remove {
        let name = ctx.string(r, "a removed block name")?;
        let before = m.decls.len();
        m.decls.retain(|d| d.name.text != name.text);
        if m.decls.len() == before {
            return Err(GraphError::at(
                &name.loc,
                format!(
                    "cannot remove `{}`: no such block in the included files",
                    name.text
                ),
            ));
        }
        m.wires
            .retain(|w| w.from.0.text != name.text && w.to.0.text != name.text);
    }
    for (key, b) in &raw.blocks.0 {
        let name = ctx.string(key, "a block name")?;
        if !is_ident(&name.text) {
            return Err(GraphError::at(
                &name.loc,
                format!("block name `{}` must be letters, digits and `_`", name.text),
            ));
        }
        if let Some(prev) = m
            .decls
            .iter()
            .find(|d| d.name.text == name.text && d.file == file)
        {
            return Err(GraphError::at(
                &name.loc,
                format!(
                    "duplicate block name `{}` (first declared at {})",
                    name.text, prev.name.loc
                ),
            ));
        }
        let kind = b.kind.map(|k| ctx.string(k, "`kind`")).transpose()?;
        let mut params = Vec::new();
        for (pname, pval) in b.params.iter().flat_map(|p| p.0.iter()) {
            let key = Item {
                text: pname.to_string(),
                loc: ctx.loc_of(pname),
            };
            if let Some((first, _)) = params
                .iter()
                .find(|(k, _): &&(Item, Item)| k.text == key.text)
            {
                return Err(GraphError::at(
                    &key.loc,
                    format!(
                        "parameter `{}` given twice (first at {})",
                        key.text, first.loc
                    ),
                ));
            }
            params.push((key, ctx.item(pval)));
        }
        let new = Decl {
            name: name.clone(),
            kind: kind.clone().unwrap_or(Item {
                text: String::new(),
                loc: name.loc.clone(),
            }),
            rate: b.rate.map(|r| ctx.item(r)),
            deadline: b.deadline.map(|r| ctx.item(r)),
            process: b.process.map(|p| ctx.string(p, "`process`")).transpose()?,
            wcet: b.wcet.map(|r| ctx.item(r)),
            params,
            file,
        };
        match m.decls.iter_mut().find(|d| d.name.text == name.text) {
            Some(old) => override_decl(old, new, kind.is_some()),
            None if kind.is_none() => {
                return Err(GraphError::at(
                    &name.loc,
                    format!("block `{}` has no `kind`", name.text),
                ));
            }
            None => m.decls.push(new),
        }
    }
    for w in &raw.wires {
        let wire = parse_wire(ctx, w, file)?;
        if let Some(i) = m
            .wires
            .iter()
            .position(|o| o.to.0.text == wire.to.0.text && o.to.1.text == wire.to.1.text)
        {
            if m.wires[i].file == file {
                return Err(GraphError::at(
                    &wire.to.0.loc,
                    format!(
                        "input `{}.{}` is fed twice (first by the wire at {})",
                        wire.to.0.text, wire.to.1.text, m.wires[i].from.0.loc
                    ),
                ));
            }
            m.wires.remove(i);
        }
        m.wires.push(wire);
    }
    Ok(())
}

fn override_decl(old: &mut Decl, new: Decl, kind_given: bool) {
    if kind_given && new.kind.text != old.kind.text {
        old.params.clear();
    }
    if kind_given {
        old.kind = new.kind;
    }
    old.rate = new.rate.or(old.rate.take());
    old.deadline = new.deadline.or(old.deadline.take());
    old.process = new.process.or(old.process.take());
    old.wcet = new.wcet.or(old.wcet.take());
    for (k, v) in new.params {
        match old.params.iter_mut().find(|(ok, _)| ok.text == k.text) {
            Some(slot) => *slot = (k, v),
            None => old.params.push((k, v)),
        }
    }
    old.name = new.name;
    old.file = new.file;
}

fn is_ident(s: &str) -> bool {
    !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Parses `"block.port -> block.port"`, locating each part inside the string.
fn parse_wire(ctx: &FileCtx<'_>, raw: &RawValue, file: usize) -> Result<WireDecl, GraphError> {
    let s = ctx.string(raw, "a wire")?;
    let start = raw.get_ron().as_ptr() as usize - ctx.text.as_ptr() as usize + 1;
    let bad = || {
        GraphError::at(
            &s.loc,
            format!(
                "wire `{}` must look like \"block.port -> block.port\"",
                s.text
            ),
        )
    };
    let arrow = s.text.find("->").ok_or_else(bad)?;
    let end = |from: usize, part: &str| -> Result<(Item, Item), GraphError> {
        let lead = part.len() - part.trim_start().len();
        let part_t = part.trim();
        let (b, p) = part_t.split_once('.').ok_or_else(bad)?;
        if !is_ident(b) || !is_ident(p) {
            return Err(bad());
        }
        let b_off = start + from + lead;
        Ok((
            Item {
                text: b.to_string(),
                loc: ctx.loc_at(b_off),
            },
            Item {
                text: p.to_string(),
                loc: ctx.loc_at(b_off + b.len() + 1),
            },
        ))
    };
    Ok(WireDecl {
        from: end(0, &s.text[..arrow])?,
        to: end(arrow + 2, &s.text[arrow + 2..])?,
        file,
    })
}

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
    pub process: Option<String>,
    /// Declared worst-case step time, seconds (`wcet:`), for response-time analysis.
    pub wcet_s: Option<f64>,
    pub loc: Loc,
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
    /// The merged graph as one self-contained RON file (stored in logs).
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

    /// Blocks with no inputs at all (the sources replaced by recorded data on replay).
    pub fn sources(&self) -> Vec<usize> {
        (0..self.blocks.len())
            .filter(|i| self.blocks[*i].spec.inputs.is_empty())
            .collect()
    }
}

/// A parameter override from the command line: `BLOCK.NAME=VALUE` (RON value).
#[derive(Clone, Debug, PartialEq)]
pub struct Override {
    pub block: String,
    pub param: String,
    pub value: String,
}

impl std::str::FromStr for Override {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (lhs, value) = s
            .split_once('=')
            .ok_or_else(|| format!("`{s}`: expected BLOCK.NAME=VALUE"))?;
        let (block, param) = lhs
            .split_once('.')
            .ok_or_else(|| format!("`{s}`: expected BLOCK.NAME=VALUE"))?;
        Ok(Self {
            block: block.trim().to_string(),
            param: param.trim().to_string(),
            value: value.trim().to_string(),
        })
    }
}

impl Merged {
    /// Applies command-line parameter overrides.
    pub fn apply(&mut self, overrides: &[Override]) -> Result<(), GraphError> {
        for o in overrides {
            let loc = Loc::command_line();
            let d = self
                .decls
                .iter_mut()
                .find(|d| d.name.text == o.block)
                .ok_or_else(|| {
                    GraphError::at(&loc, format!("--param: no block named `{}`", o.block))
                })?;
            let key = Item {
                text: o.param.clone(),
                loc: loc.clone(),
            };
            let val = Item {
                text: o.value.clone(),
                loc,
            };
            match d.params.iter_mut().find(|(k, _)| k.text == o.param) {
                Some(slot) => *slot = (key, val),
                None => d.params.push((key, val)),
            }
        }
        Ok(())
    }

    /// Checks the merged graph against `registry`; returns every error found.
    pub fn check(&self, registry: &Registry) -> Result<Graph, Vec<GraphError>> {
        let mut errors = Vec::new();
        let mut blocks = Vec::new();
        for d in &self.decls {
            match check_decl(d, registry) {
                Ok(b) => blocks.push(Some(b)),
                Err(mut e) => {
                    errors.append(&mut e);
                    blocks.push(None);
                }
            }
        }
        let time = TimeBase::from_rates(blocks.iter().flatten().map(|b| b.0.rate_hz))
            .unwrap_or(TimeBase { base_hz: 1 });
        let mut checked: Vec<GraphBlock> = Vec::new();
        for (d, b) in self.decls.iter().zip(blocks) {
            let Some((mut b, deadline)) = b else { continue };
            let period = time.period_ticks(b.rate_hz);
            b.deadline_ticks = match deadline {
                None => period,
                Some((secs, loc)) => {
                    let t = (secs * time.base_hz as f64).round();
                    if !(t >= 1.0 && t as Tick <= period) {
                        errors.push(GraphError::at(
                            &loc,
                            format!(
                                "deadline {secs} s must be at least one base tick (1/{} s) and at most the period ({} s)",
                                time.base_hz,
                                1.0 / f64::from(b.rate_hz)
                            ),
                        ));
                        period
                    } else {
                        t as Tick
                    }
                }
            };
            let _ = d;
            checked.push(b);
        }
        if !errors.is_empty() {
            return Err(errors);
        }
        let wires = check_wires(&self.wires, &checked, &mut errors);
        for (bi, b) in checked.iter().enumerate() {
            for (pi, p) in b.spec.inputs.iter().enumerate() {
                if p.required
                    && !self.partial
                    && !wires.iter().any(|w| w.to == bi && w.to_port == pi)
                {
                    errors.push(GraphError::at(
                        &b.loc,
                        format!(
                            "required input `{}.{}` ({}) is not connected",
                            b.name, p.name, p.msg.name
                        ),
                    ));
                }
            }
        }
        if checked.is_empty() {
            errors.push(GraphError {
                loc: None,
                message: "the graph has no blocks".into(),
            });
        }
        if !errors.is_empty() {
            return Err(errors);
        }
        let text = self.to_ron();
        Ok(Graph {
            blocks: checked,
            wires,
            time,
            text,
        })
    }

    /// The merged graph as a single RON file with no includes.
    pub fn to_ron(&self) -> String {
        let mut s =
            String::from("// merged by dart: includes and overrides applied\n(\n    blocks: {\n");
        for d in &self.decls {
            s.push_str(&format!(
                "        {:?}: (kind: {:?}",
                d.name.text, d.kind.text
            ));
            if let Some(r) = &d.rate {
                s.push_str(&format!(", rate: {}", r.text));
            }
            if let Some(r) = &d.deadline {
                s.push_str(&format!(", deadline: {}", r.text));
            }
            if let Some(p) = &d.process {
                s.push_str(&format!(", process: {:?}", p.text));
            }
            if let Some(w) = &d.wcet {
                s.push_str(&format!(", wcet: {}", w.text));
            }
            if !d.params.is_empty() {
                s.push_str(", params: (");
                let ps: Vec<String> = d
                    .params
                    .iter()
                    .map(|(k, v)| format!("{}: {}", k.text, v.text))
                    .collect();
                s.push_str(&ps.join(", "));
                s.push(')');
            }
            s.push_str("),\n");
        }
        s.push_str("    },\n    wires: [\n");
        for w in &self.wires {
            s.push_str(&format!(
                "        \"{}.{} -> {}.{}\",\n",
                w.from.0.text, w.from.1.text, w.to.0.text, w.to.1.text
            ));
        }
        s.push_str("    ],\n)\n");
        s
    }
}

type Checked = (GraphBlock, Option<(f64, Loc)>);

fn check_decl(d: &Decl, registry: &Registry) -> Result<Checked, Vec<GraphError>> {
    let Some(spec) = registry.get(&d.kind.text) else {
        let hint = registry
            .suggest(&d.kind.text)
            .map(|s| format!(" (did you mean `{s}`?)"))
            .unwrap_or_default();
        return Err(vec![GraphError::at(
            &d.kind.loc,
            format!(
                "unknown block kind `{}`{hint}; `dart blocks` lists them",
                d.kind.text
            ),
        )]);
    };
    let mut errors = Vec::new();
    let rate_hz = match &d.rate {
        None => spec.default_rate,
        Some(r) => match ron::from_str::<u32>(&r.text) {
            Ok(hz) if spec.rates.allows(hz) => hz,
            Ok(hz) => {
                errors.push(GraphError::at(
                    &r.loc,
                    format!(
                        "rate {hz} Hz is not allowed for `{}` (allowed: {})",
                        spec.kind, spec.rates
                    ),
                ));
                spec.default_rate
            }
            Err(_) => {
                errors.push(GraphError::at(
                    &r.loc,
                    "`rate` must be a positive integer (Hz)",
                ));
                spec.default_rate
            }
        },
    };
    let deadline = match &d.deadline {
        None => None,
        Some(item) => match ron::from_str::<f64>(&item.text) {
            Ok(v) if v.is_finite() && v > 0.0 => Some((v, item.loc.clone())),
            _ => {
                errors.push(GraphError::at(
                    &item.loc,
                    "`deadline` must be a positive number of seconds (0 is not allowed)",
                ));
                None
            }
        },
    };
    let wcet_s = match &d.wcet {
        None => None,
        Some(item) => match ron::from_str::<f64>(&item.text) {
            Ok(v) if v.is_finite() && v > 0.0 && v <= 3600.0 => Some(v),
            _ => {
                errors.push(GraphError::at(
                    &item.loc,
                    "`wcet` must be a positive number of seconds (worst-case step time)",
                ));
                None
            }
        },
    };
    let params = check_params(d, spec, &mut errors);
    if !errors.is_empty() {
        return Err(errors);
    }
    Ok((
        GraphBlock {
            name: d.name.text.clone(),
            kind: d.kind.text.clone(),
            spec: *spec,
            rate_hz,
            deadline_ticks: 0,
            params,
            process: d.process.as_ref().map(|p| p.text.clone()),
            wcet_s,
            loc: d.name.loc.clone(),
        },
        deadline,
    ))
}

fn check_params(d: &Decl, spec: &BlockSpec, errors: &mut Vec<GraphError>) -> Params {
    for (k, _) in &d.params {
        if !spec.params.iter().any(|p| p.name == k.text) {
            let hint = crate::registry::closest(&k.text, spec.params.iter().map(|p| p.name))
                .map(|s| format!(" (did you mean `{s}`?)"))
                .unwrap_or_default();
            errors.push(GraphError::at(
                &k.loc,
                format!("unknown parameter `{}` for `{}`{hint}", k.text, spec.kind),
            ));
        }
    }
    let mut values = Vec::new();
    for p in spec.params {
        let given = d.params.iter().find(|(k, _)| k.text == p.name);
        let text = match (given, p.default) {
            (Some((_, v)), _) => v,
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
        if let Err(e) = param::validate(p, &text.text) {
            let loc = match e.offset {
                Some(off) if text.loc.file.as_ref() != "<command line>" => {
                    advance(&text.loc, &text.text, off)
                }
                _ => text.loc.clone(),
            };
            errors.push(GraphError::at(&loc, format!("{e}")));
        }
        values.push((p.name.to_string(), text.text.clone()));
    }
    Params::from_pairs(values)
}

/// The location `off` bytes into `text`, which starts at `loc`.
fn advance(loc: &Loc, text: &str, off: usize) -> Loc {
    let before = &text[..text.floor_char_boundary(off.min(text.len()))];
    let lines = before.matches('\n').count();
    let last = before.rsplit('\n').next().map_or(0, |l| l.chars().count());
    Loc {
        file: loc.file.clone(),
        line: loc.line + lines,
        col: if lines == 0 { loc.col + last } else { last + 1 },
    }
}

fn check_wires(
    decls: &[WireDecl],
    blocks: &[GraphBlock],
    errors: &mut Vec<GraphError>,
) -> Vec<GraphWire> {
    let find_block = |it: &Item, errors: &mut Vec<GraphError>| {
        let i = blocks.iter().position(|b| b.name == it.text);
        if i.is_none() {
            let hint = crate::registry::closest(&it.text, blocks.iter().map(|b| b.name.as_str()))
                .map(|s| format!(" (did you mean `{s}`?)"))
                .unwrap_or_default();
            errors.push(GraphError::at(
                &it.loc,
                format!("no block named `{}`{hint}", it.text),
            ));
        }
        i
    };
    let mut wires = Vec::new();
    for w in decls {
        let (Some(fb), Some(tb)) = (find_block(&w.from.0, errors), find_block(&w.to.0, errors))
        else {
            continue;
        };
        let (from, to) = (&blocks[fb], &blocks[tb]);
        let out = from.spec.output(&w.from.1.text);
        let inp = to.spec.input(&w.to.1.text);
        let port_err = |b: &GraphBlock, it: &Item, dir: &str, ports: &[crate::block::PortSpec]| {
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
        };
        let (Some((op, ospec)), Some((ip, ispec))) = (out, inp) else {
            if out.is_none() {
                errors.push(port_err(from, &w.from.1, "output", from.spec.outputs));
            }
            if inp.is_none() {
                errors.push(port_err(to, &w.to.1, "input", to.spec.inputs));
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
    }
    wires
}

/// Loads, merges, overrides and checks a graph in one call.
pub fn load_checked(
    source: &dyn GraphSource,
    name: &str,
    registry: &Registry,
    overrides: &[Override],
) -> Result<Graph, Vec<GraphError>> {
    let mut merged = load(source, name).map_err(|e| vec![e])?;
    merged.apply(overrides).map_err(|e| vec![e])?;
    merged.check(registry)
}
