//! DART framework core (see `shared/DESIGN.md` §2).
//!
//! * [`block`]: the [`Block`] trait, typed ports, the step [`Context`].
//! * [`msg`]: plain `#[repr(C)]` messages, their field walker and CDR codec.
//! * [`param`]: parameter schemas and validated parameter values.
//! * [`driver`]: driver kinds ([`DriverSpec`]), driver nodes in graphs, starting them.
//! * [`graph`]: RON graph files with includes, checked against the [`Registry`].
//! * [`time`]: integer tick time base (LCM of the graph's rates).
//! * [`exec`]: the lockstep executor with logical-execution-time semantics.
//! * [`record`]: MCAP record and bit-exact replay.
//! * [`files`]: opening user-named files without hanging: bounded reads, FIFOs, directories.

// the derive macros name `::dart_framework::...`, also inside this crate
extern crate self as dart_framework;

pub mod block;
pub mod driver;
pub mod exec;
pub mod files;
pub mod graph;
pub mod math;
pub mod msg;
pub mod param;
pub mod platform;
pub mod record;
pub mod registry;
pub mod testing;
pub mod time;

pub use block::{Block, BlockSpec, Context, In, Io, Out, PortSpec, RateSpec};
pub use driver::DriverSpec;
pub use graph::{Graph, GraphError, GraphSource};
pub use msg::{Message, MsgType};
pub use param::{ParamKind, ParamSpec, Params};
pub use registry::Registry;
pub use time::{Tick, TimeBase};
