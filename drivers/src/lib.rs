//! Sources and sinks (DESIGN.md §2 "Edges"): the only impure code.

pub mod camera;
pub mod clock;
pub mod counters;
pub mod i2c;
pub mod lis3mdl;
pub mod lps;
pub mod lsm6;
pub mod mounting;
