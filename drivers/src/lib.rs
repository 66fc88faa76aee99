//! Sources and sinks (DESIGN.md §2 "Edges"): the only impure code.

pub mod clock;
pub mod error;
pub mod serial;
pub mod stats;
