//! Placement of blocks in processes (`process:`), and what a wire between two
//! processes needs.
//!
//! A block's process is its own `process: "NAME"`, else the default of the file that
//! first declared it (the file's top-level `process:`, else the default of the last of
//! that file's includes that has one), else [`DEFAULT_PROCESS`]. A block entry of a
//! later file that gives `process:` moves the block, as any field override does; one
//! that overrides parameters or swaps the `kind` (an estimator variant) leaves it where
//! it is.
//!
//! Placement changes no result (LET semantics: a sample is visible at its publication
//! tick whichever thread or process computes it, and every block's generator is
//! seeded from its name), but a wire between processes must be able to cross:
//!
//! * its message must be a fixed-size `#[repr(C)]` value without pointers
//!   ([`crate::msg::Message::WIRE`]), copied as is into shared memory: checked here;
//! * its producer's LET deadline must be at least one tick, since it is how far the
//!   consumer's process may run ahead without waiting (the window of one
//!   synchronisation): every deadline is at least one tick already (a zero deadline
//!   is refused for every block), so this holds for every checked graph.

use super::file::{FileCtx, Item};
use super::merge::{WireDecl, is_ident};
use super::{GraphBlock, GraphError, GraphWire};
use ron::value::RawValue;

/// The process of blocks that name none (and of every block of a graph that never
/// says `process:`).
pub const DEFAULT_PROCESS: &str = "main";

/// A process name: letters, digits and `_` (it becomes part of the names of the
/// processes' shared-memory services).
pub(super) fn process_name(ctx: &FileCtx<'_>, raw: &RawValue) -> Result<Item, GraphError> {
    let p = ctx.string(raw, "`process`")?;
    if p.text.is_empty() {
        return Err(GraphError::at(&p.loc, "a process name must not be empty"));
    }
    if !is_ident(&p.text) {
        return Err(GraphError::at(
            &p.loc,
            format!("process name `{}` must be letters, digits and `_`", p.text),
        ));
    }
    Ok(p)
}

/// The process of a checked block, default applied.
pub(super) fn of(b: &GraphBlock) -> &str {
    b.process.as_deref().unwrap_or(DEFAULT_PROCESS)
}

/// The recording process (`recorder:`) must host no block: it only gathers what the
/// other processes publish, and a logger must not share a process with the blocks.
pub(super) fn check_recorder(
    recorder: Option<&Item>,
    blocks: &[GraphBlock],
    errors: &mut Vec<GraphError>,
) {
    let Some(r) = recorder else { return };
    let hosted: Vec<&str> = blocks
        .iter()
        .filter(|b| of(b) == r.text)
        .map(|b| b.name.as_str())
        .collect();
    if !hosted.is_empty() {
        errors.push(GraphError::at(
            &r.loc,
            format!(
                "recorder process `{}` hosts blocks ({}): the recorder runs in a process \
                 of its own, without blocks",
                r.text,
                hosted.join(", ")
            ),
        ));
    }
}

/// Checks the wires between processes: `wires[i]` was declared by `decls[i]`.
pub(super) fn check_wires(
    blocks: &[GraphBlock],
    wires: &[GraphWire],
    decls: &[&WireDecl],
    errors: &mut Vec<GraphError>,
) {
    for (w, d) in wires.iter().zip(decls) {
        let (from, to) = (&blocks[w.from], &blocks[w.to]);
        let (pf, pt) = (of(from), of(to));
        if pf == pt {
            continue;
        }
        let msg = from.spec.outputs[w.from_port].msg;
        if !msg.can_cross_processes() {
            errors.push(GraphError::at(
                &d.loc,
                format!(
                    "wire `{}.{} -> {}.{}` crosses from process `{pf}` to `{pt}`, but its \
                     message {} cannot cross processes (not a fixed-size #[repr(C)] value: \
                     `Message::WIRE` is `None`); place both blocks in one process",
                    from.name,
                    from.spec.outputs[w.from_port].name,
                    to.name,
                    to.spec.inputs[w.to_port].name,
                    msg.name
                ),
            ));
        }
        // the producer's deadline is at least one tick (how far the consumer may run
        // ahead): the deadline check refuses anything shorter for every block
    }
}
