//! Sources and sinks (DESIGN.md §2 "Edges"): the only impure code.

pub mod camera;
pub mod clock;
pub mod counters;
