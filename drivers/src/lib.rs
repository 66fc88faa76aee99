//! Sources and sinks (DESIGN.md §2 "Edges"): the only impure code. The device layer
//! (one module per device or protocol) and, in [`node`], the driver kinds a graph file
//! declares ([`all`]).

pub mod autopilot;
pub mod camera;
pub mod clock;
pub mod error;
pub mod i2c;
pub mod lis3mdl;
pub mod lps;
pub mod lsm6;
pub mod mav_link;
pub mod mounting;
pub mod node;
pub mod pose_input;
pub mod serial;
pub mod stats;

pub use node::all;
