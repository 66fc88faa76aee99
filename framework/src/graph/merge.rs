//! Merging the files of a graph into one [`Merged`] graph, file by file in load order
//! (each included file before the file that includes it). The rules, also in
//! `docs/graphs.md`:
//!
//! * a block name seen again **in a later file** overrides the fields it gives; when
//!   its `kind` changes, the earlier parameters are dropped, otherwise parameters are
//!   merged name by name. The same name twice **in one file** is an error.
//! * `remove: ["name"]` deletes an earlier block and every wire touching it.
//! * a wire into an input that an earlier file already feeds replaces that wire; two
//!   wires into one input in the same file are an error.
//! * a named value (`values: {"name": VALUE}`) given again in a later file replaces
//!   the earlier one; the same name twice in one file is an error. A parameter whose
//!   value is the string `"$name"` stands for the value, as the last file gave it
//!   ([`Merged::resolve`]): references are resolved after every file is merged (and
//!   after `--param`), by the checker and by the merged text.
//!
//! Errors do not stop the merge: the faulty entry is left out, the rest goes on, and
//! what was left out is remembered so that the checker does not report its
//! consequences again.

use super::file::{FileCtx, Item, RawBlock, RawFile};
use super::limits::{MAX_BLOCKS, MAX_WIRES};
use super::{GraphError, Loc, Override, placement};
use ron::value::RawValue;
use std::collections::{HashMap, HashSet};

/// One block after merging.
#[derive(Clone, Debug)]
pub(super) struct Decl {
    /// The name as written in the file that mentioned the block last.
    pub name: Item,
    pub kind: Item,
    pub rate: Option<Item>,
    pub deadline: Option<Item>,
    /// `process:` given on the block itself.
    pub process: Option<Item>,
    pub wcet: Option<Item>,
    /// (name, value) pairs; the name's loc points at the key.
    pub params: Vec<(Item, Item)>,
    /// Index (in [`Merged::files`]) of the file that mentioned it last.
    pub file: usize,
    /// Index of the file that first declared the block: that file's default process
    /// applies (a later file that swaps the `kind` keeps the placement).
    pub origin: usize,
    /// Where the block's `kind` was given last.
    pub declared_at: Loc,
    /// Declared under `drivers:` (a driver node), not `blocks:`.
    pub driver: bool,
}

/// One wire after merging.
#[derive(Clone, Debug)]
pub(super) struct WireDecl {
    /// The wire string (its first character inside the quotes).
    pub loc: Loc,
    pub from: (Item, Item),
    pub to: (Item, Item),
    pub file: usize,
}

/// A named value after merging.
#[derive(Clone, Debug)]
pub(super) struct ValueDecl {
    pub name: Item,
    pub value: Item,
}

/// A file of the graph, in load order (the top-level file is the last).
#[derive(Clone, Debug)]
pub(super) struct FileInfo {
    /// The `include` entry of the top-level file through which this file came in
    /// (`None` for the top-level file).
    pub via: Option<Loc>,
    /// Default process of the blocks this file declares: its own `process:`, else the
    /// default of the last of its includes that has one.
    pub process: Option<Item>,
}

/// The merged, not yet checked contents of a graph and its includes, with the
/// errors found while loading and merging.
#[derive(Clone, Debug, Default)]
pub struct Merged {
    pub(super) decls: Vec<Decl>,
    pub(super) wires: Vec<WireDecl>,
    pub(super) values: Vec<ValueDecl>,
    pub(super) files: Vec<FileInfo>,
    /// The top-level file declared `partial: true` (a base for includes).
    pub partial: bool,
    /// The recording process (`recorder:`), from the last file merged that names one.
    pub(super) recorder: Option<Item>,
    pub(super) errors: Vec<GraphError>,
    /// A file could not be read or parsed: the checks that need the whole graph
    /// (wires naming unknown blocks, unconnected inputs, removals) are skipped.
    pub(super) incomplete: bool,
    /// Names of blocks whose declaration was refused (reported once, not again by
    /// the wires that name them).
    pub(super) refused: HashSet<String>,
    /// Names of values whose declaration was refused (not reported again by their uses).
    pub(super) refused_values: HashSet<String>,
    /// Inputs named by a wire that was refused (not reported as unconnected).
    pub(super) attempted: HashSet<(String, String)>,
}

impl Merged {
    /// Errors found while loading and merging (the checker reports them first).
    pub fn errors(&self) -> &[GraphError] {
        &self.errors
    }

    /// Applies command-line parameter overrides (`--param BLOCK.NAME=VALUE`).
    pub fn apply(&mut self, overrides: &[Override]) {
        for o in overrides {
            let loc = Loc::command_line();
            let Some(d) = self.decls.iter_mut().find(|d| d.name.text == o.block) else {
                self.errors.push(GraphError::at(
                    &loc,
                    format!("--param: no block named `{}`", o.block),
                ));
                continue;
            };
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
    }

    /// What a parameter's value stands for: the value itself, or, for a reference
    /// `"$name"`, the named value (`Err(name)` when there is none).
    pub(super) fn resolve<'a>(&'a self, v: &'a Item) -> Result<&'a Item, &'a str> {
        match reference(&v.text) {
            None => Ok(v),
            Some(name) => self
                .values
                .iter()
                .find(|d| d.name.text == name)
                .map(|d| &d.value)
                .ok_or(name),
        }
    }

    /// Whether `v` is `"$NAME"` for a value whose declaration was refused (a name
    /// that is not letters, digits and `_`, or a value referring to a value).
    pub(super) fn refers_to_refused(&self, v: &Item) -> bool {
        v.text
            .trim()
            .strip_prefix("\"$")
            .and_then(|t| t.strip_suffix('"'))
            .is_some_and(|name| self.refused_values.contains(name))
    }

    /// The names of the named values (`values: {...}`), in the order first given.
    pub fn value_names(&self) -> impl Iterator<Item = &str> {
        self.values.iter().map(|d| d.name.text.as_str())
    }

    /// The process a block was placed in: its own `process:`, else the default of the
    /// file that first declared it; `None` when neither says.
    pub(super) fn process_of<'a>(&'a self, d: &'a Decl) -> Option<&'a Item> {
        d.process.as_ref().or(self.files[d.origin].process.as_ref())
    }
}

/// Merges one parsed file (index `file`) into `m`.
pub(super) fn merge_file(ctx: &FileCtx<'_>, raw: &RawFile<'_>, file: usize, m: &mut Merged) {
    merge_values(ctx, raw, m);
    remove_blocks(ctx, raw, m);
    // blocks and drivers share one namespace (wires name either)
    let mut here: HashMap<String, (Loc, bool)> = HashMap::new();
    merge_entries(ctx, &raw.blocks.0, false, file, &mut here, m);
    merge_entries(ctx, &raw.drivers.0, true, file, &mut here, m);
    merge_wires(ctx, raw, file, m);
}

/// Merges the `blocks:` (or, with `driver`, the `drivers:`) entries of one file.
fn merge_entries(
    ctx: &FileCtx<'_>,
    entries: &[(&RawValue, RawBlock<'_>)],
    driver: bool,
    file: usize,
    here: &mut HashMap<String, (Loc, bool)>,
    m: &mut Merged,
) {
    let what = if driver { "driver" } else { "block" };
    for (key, b) in entries {
        let name = match ctx.string(key, &format!("a {what} name")) {
            Ok(n) => n,
            Err(e) => {
                m.errors.push(e);
                continue;
            }
        };
        if !is_ident(&name.text) {
            m.errors.push(GraphError::at(
                &name.loc,
                format!(
                    "{what} name `{}` must be letters, digits and `_`",
                    name.text
                ),
            ));
            m.refused.insert(name.text);
            continue;
        }
        if let Some((first, was_driver)) = here.get(&name.text) {
            let message = if *was_driver == driver {
                format!(
                    "duplicate {what} name `{}` (first declared at {first})",
                    name.text
                )
            } else {
                format!(
                    "duplicate name `{}` (first declared at {first}): a block and a driver cannot share a name",
                    name.text
                )
            };
            m.errors.push(GraphError::at(&name.loc, message));
            continue;
        }
        here.insert(name.text.clone(), (name.loc.clone(), driver));
        let kind = match b.kind.map(|k| ctx.string(k, "`kind`")).transpose() {
            Ok(k) => k,
            Err(e) => {
                m.errors.push(e);
                m.refused.insert(name.text);
                continue;
            }
        };
        let process = match b.process.map(|p| placement::process_name(ctx, p)) {
            Some(Err(e)) => {
                m.errors.push(e);
                None
            }
            Some(Ok(p)) => Some(p),
            None => None,
        };
        let new = Decl {
            name: name.clone(),
            kind: kind.clone().unwrap_or(Item {
                text: String::new(),
                loc: name.loc.clone(),
            }),
            rate: b.rate.map(|r| ctx.item(r)),
            deadline: b.deadline.map(|r| ctx.item(r)),
            process,
            wcet: b.wcet.map(|r| ctx.item(r)),
            params: params(ctx, b.params.iter().flat_map(|p| p.0.iter()), m),
            file,
            origin: file,
            declared_at: name.loc.clone(),
            driver,
        };
        let full = m.decls.len() == MAX_BLOCKS;
        match m.decls.iter_mut().find(|d| d.name.text == name.text) {
            Some(old) if old.driver != driver => {
                let (was, is) = if driver {
                    ("a block", "`drivers:`")
                } else {
                    ("a driver", "`blocks:`")
                };
                m.errors.push(GraphError::at(
                    &name.loc,
                    format!(
                        "`{}` is {was} (declared at {}), it cannot be overridden under {is}",
                        name.text, old.declared_at
                    ),
                ));
            }
            Some(old) => override_decl(old, new, kind.is_some()),
            None if kind.is_none() => {
                m.errors.push(GraphError::at(
                    &name.loc,
                    format!("{what} `{}` has no `kind`", name.text),
                ));
                m.refused.insert(name.text);
            }
            None if full => {
                m.errors.push(GraphError::at(
                    &name.loc,
                    format!(
                        "more than {MAX_BLOCKS} blocks: the rest of this file's blocks are not read"
                    ),
                ));
                m.incomplete = true;
                break;
            }
            None => m.decls.push(new),
        }
    }
}

/// The name a parameter value refers to, when it is a reference: the RON string
/// `"$name"`, `name` letters, digits and `_`.
pub(super) fn reference(text: &str) -> Option<&str> {
    let name = text.trim().strip_prefix("\"$")?.strip_suffix('"')?;
    is_ident(name).then_some(name)
}

fn merge_values(ctx: &FileCtx<'_>, raw: &RawFile<'_>, m: &mut Merged) {
    let mut here: HashMap<String, Loc> = HashMap::new();
    for (key, v) in &raw.values.0 {
        let name = match ctx.string(key, "a value name") {
            Ok(n) => n,
            Err(e) => {
                m.errors.push(e);
                continue;
            }
        };
        if !is_ident(&name.text) {
            m.errors.push(GraphError::at(
                &name.loc,
                format!("value name `{}` must be letters, digits and `_`", name.text),
            ));
            m.refused_values.insert(name.text);
            continue;
        }
        if let Some(first) = here.get(&name.text) {
            m.errors.push(GraphError::at(
                &name.loc,
                format!("value `{}` given twice (first at {first})", name.text),
            ));
            continue;
        }
        here.insert(name.text.clone(), name.loc.clone());
        let value = ctx.item(v);
        if let Some(other) = reference(&value.text) {
            m.errors.push(GraphError::at(
                &value.loc,
                format!(
                    "value `{}` refers to the value `{other}`: a value must be written out",
                    name.text
                ),
            ));
            m.refused_values.insert(name.text);
            continue;
        }
        let new = ValueDecl { name, value };
        match m.values.iter_mut().find(|d| d.name.text == new.name.text) {
            Some(old) => *old = new,
            None => m.values.push(new),
        }
    }
}

fn remove_blocks(ctx: &FileCtx<'_>, raw: &RawFile<'_>, m: &mut Merged) {
    let known: HashSet<String> = m.decls.iter().map(|d| d.name.text.clone()).collect();
    let mut gone: HashSet<String> = HashSet::new();
    for r in &raw.remove {
        let name = match ctx.string(r, "a removed block name") {
            Ok(n) => n,
            Err(e) => {
                m.errors.push(e);
                continue;
            }
        };
        if !known.contains(&name.text) && !m.incomplete && !m.refused.contains(&name.text) {
            m.errors.push(GraphError::at(
                &name.loc,
                format!(
                    "cannot remove `{}`: no such block in the included files",
                    name.text
                ),
            ));
        }
        gone.insert(name.text);
    }
    if !gone.is_empty() {
        m.decls.retain(|d| !gone.contains(&d.name.text));
        m.wires
            .retain(|w| !gone.contains(&w.from.0.text) && !gone.contains(&w.to.0.text));
    }
}

/// The parameters of one block entry; a name given twice is an error (the first wins).
fn params<'a>(
    ctx: &FileCtx<'_>,
    given: impl Iterator<Item = &'a (&'a str, &'a RawValue)>,
    m: &mut Merged,
) -> Vec<(Item, Item)> {
    let mut out: Vec<(Item, Item)> = Vec::new();
    let mut first: HashMap<&str, Loc> = HashMap::new();
    for (pname, pval) in given {
        let key = Item {
            text: pname.to_string(),
            loc: ctx.loc_of(pname),
        };
        if let Some(at) = first.get(pname) {
            m.errors.push(GraphError::at(
                &key.loc,
                format!("parameter `{}` given twice (first at {at})", key.text),
            ));
            continue;
        }
        first.insert(pname, key.loc.clone());
        out.push((key, ctx.item(pval)));
    }
    out
}

fn override_decl(old: &mut Decl, new: Decl, kind_given: bool) {
    if kind_given {
        if new.kind.text != old.kind.text {
            old.params.clear();
        }
        old.kind = new.kind;
        old.declared_at = new.declared_at;
    }
    old.rate = new.rate.or(old.rate.take());
    old.deadline = new.deadline.or(old.deadline.take());
    old.process = new.process.or(old.process.take());
    old.wcet = new.wcet.or(old.wcet.take());
    let mut at: HashMap<String, usize> = old
        .params
        .iter()
        .enumerate()
        .map(|(i, (k, _))| (k.text.clone(), i))
        .collect();
    for (k, v) in new.params {
        match at.get(&k.text) {
            Some(&i) => old.params[i] = (k, v),
            None => {
                at.insert(k.text.clone(), old.params.len());
                old.params.push((k, v));
            }
        }
    }
    old.name = new.name;
    old.file = new.file;
}

fn merge_wires(ctx: &FileCtx<'_>, raw: &RawFile<'_>, file: usize, m: &mut Merged) {
    // the wire feeding each input, and the wires replaced by this file
    let mut feeding: HashMap<(String, String), usize> = m
        .wires
        .iter()
        .enumerate()
        .map(|(i, w)| ((w.to.0.text.clone(), w.to.1.text.clone()), i))
        .collect();
    let mut replaced = vec![false; m.wires.len()];
    let mut live = m.wires.len();
    for w in &raw.wires {
        let wire = match parse_wire(ctx, w, file) {
            Ok(wire) => wire,
            Err((e, target)) => {
                m.errors.push(e);
                m.attempted.extend(target);
                continue;
            }
        };
        let input = (wire.to.0.text.clone(), wire.to.1.text.clone());
        if let Some(&i) = feeding.get(&input) {
            if m.wires[i].file == file {
                m.errors.push(GraphError::at(
                    &wire.to.0.loc,
                    format!(
                        "input `{}.{}` is fed twice (first by the wire at {})",
                        input.0, input.1, m.wires[i].from.0.loc
                    ),
                ));
                continue;
            }
            replaced[i] = true;
            live -= 1;
        }
        if live == MAX_WIRES {
            m.errors.push(GraphError::at(
                &wire.loc,
                format!("more than {MAX_WIRES} wires: the rest of this file's wires are not read"),
            ));
            m.incomplete = true;
            break;
        }
        feeding.insert(input, m.wires.len());
        m.wires.push(wire);
        replaced.push(false);
        live += 1;
    }
    let mut i = 0;
    m.wires.retain(|_| {
        i += 1;
        !replaced[i - 1]
    });
}

pub(super) fn is_ident(s: &str) -> bool {
    !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Parses `"block.port -> block.port"`, locating each part inside the string. On an
/// error, also returns the input the wire seems to feed (the `block.port` after the
/// last `>`), so that the checker does not call it unconnected as well.
#[allow(clippy::type_complexity)]
fn parse_wire(
    ctx: &FileCtx<'_>,
    raw: &RawValue,
    file: usize,
) -> Result<WireDecl, (GraphError, Option<(String, String)>)> {
    let s = ctx.string(raw, "a wire").map_err(|e| (e, None))?;
    let start = raw.get_ron().as_ptr() as usize - ctx.text.as_ptr() as usize + 1;
    let bad = || {
        let target = s.text.rsplit_once('>').and_then(|(_, t)| {
            let (b, p) = t.trim().split_once('.')?;
            (is_ident(b) && is_ident(p)).then(|| (b.to_string(), p.to_string()))
        });
        (
            GraphError::at(
                &s.loc,
                format!(
                    "wire `{}` must look like \"block.port -> block.port\"",
                    s.text
                ),
            ),
            target,
        )
    };
    let arrow = s.text.find("->").ok_or_else(bad)?;
    let end = |from: usize, part: &str| {
        let lead = part.len() - part.trim_start().len();
        let (b, p) = part.trim().split_once('.').ok_or_else(bad)?;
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
        loc: s.loc.clone(),
        from: end(0, &s.text[..arrow])?,
        to: end(arrow + 2, &s.text[arrow + 2..])?,
        file,
    })
}
