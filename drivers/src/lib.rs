//! Sources and sinks (DESIGN.md §2 "Edges"): the only impure code.

pub mod autopilot;
pub mod camera;
pub mod clock;
pub mod counters;
pub mod error;
pub mod i2c;
pub mod lis3mdl;
pub mod lps;
pub mod lsm6;
pub mod mav_link;
pub mod mounting;
pub mod pose_input;
pub mod serial;
pub mod stats;
