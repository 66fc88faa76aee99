//! Graph files (DESIGN.md §2 "Graph"; the format, merge and placement rules and the
//! list of errors are in `docs/graphs.md`): loading with includes and overrides,
//! checking against the [`Registry`], and the checked [`Graph`] the executors run.
//!
//! One job per file, in the order a graph goes through them:
//!
//! | file | job |
//! |---|---|
//! | `source` | where files come from (disk, built in, memory), bounded reads, `file:line:col` |
//! | `file` | one file as written (RON, every value kept with its position), and locating its values |
//! | `load` | includes: depth first, each file merged once, cycles and bounds |
//! | `merge` | the merge rules (overrides, `remove`, replaced wires), `--param` |
//! | `check` | kinds, rates, deadlines, parameters, time base, wires, inputs, build |
//! | `placement` | `process:` and what a wire between processes needs |
//! | `expand` | the merged graph as one RON file (`dart graph expand`, logs) |
//! | `model` | the checked [`Graph`] |
//! | `dot` | Graphviz drawing |
//! | `limits` | the bounds on files, includes, blocks and wires |

mod check;
mod dot;
mod error;
mod expand;
mod file;
pub mod limits;
mod load;
mod merge;
mod model;
mod placement;
mod source;

pub use dot::to_dot;
pub use error::GraphError;
pub use load::load;
pub use merge::Merged;
pub use model::{Graph, GraphBlock, GraphWire};
pub use placement::DEFAULT_PROCESS;
pub use source::{FsSource, GraphSource, Loc, MemSource, line_col};

use crate::registry::Registry;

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

/// Loads, merges, overrides and checks a graph in one call; every error found.
pub fn load_checked(
    source: &dyn GraphSource,
    name: &str,
    registry: &Registry,
    overrides: &[Override],
) -> Result<Graph, Vec<GraphError>> {
    let mut merged = load(source, name);
    merged.apply(overrides);
    merged.check(registry)
}

/// [`load_checked`] for a graph that is to run (`dart run`, `dart sim`): a partial
/// base (`partial: true`) is refused as well, since its inputs are not all wired.
pub fn load_runnable(
    source: &dyn GraphSource,
    name: &str,
    registry: &Registry,
    overrides: &[Override],
) -> Result<Graph, Vec<GraphError>> {
    let mut merged = load(source, name);
    merged.apply(overrides);
    let checked = merged.check(registry);
    runnable(&merged, name, checked)
}

/// What [`load_runnable`] makes of `checked`, the result of `merged.check`: the same,
/// except that a partial base is refused. Public so that a caller holding both (the
/// fuzz target) checks once and gets exactly what `dart run` gets.
pub fn runnable(
    merged: &Merged,
    name: &str,
    checked: Result<Graph, Vec<GraphError>>,
) -> Result<Graph, Vec<GraphError>> {
    let partial = merged.partial && merged.errors().is_empty();
    match (partial, &checked) {
        (true, Ok(_)) => Err(vec![GraphError {
            loc: None,
            message: format!(
                "`{name}` is a partial graph (`partial: true`): a base meant to be included \
                 by a complete graph that wires its inputs, not run on its own"
            ),
        }]),
        _ => checked,
    }
}
