//! Sources and sinks (DESIGN.md §2 "Edges"): the only impure code.

pub mod autopilot;
pub mod clock;
pub mod error;
pub mod mav_link;
pub mod pose_input;
pub mod serial;
pub mod stats;
