//! Executors. [`Runtime`] holds the built blocks and the wire slots and implements
//! the logical-execution-time rules once (DESIGN.md §2 "Semantics"):
//!
//! * a block released at tick `t` reads, on each input, the latest sample published
//!   at a tick `<= t`;
//! * what it writes is published at `t + deadline` (default: one period);
//! * at a tick, all publications happen before any release, so a sample published
//!   at `t` is visible to a release at `t`.
//!
//! Results therefore depend on neither block order nor step duration, and the
//! real-time executor [`RtExecutor`] (rate-monotonic threads on the wall clock,
//! wait-free [`let_ring`] wires) produces the same outputs as lockstep whenever every
//! deadline is met. [`rta`] checks that offline (response-time analysis).
//!
//! Both number their channels (one per output port) by one [`Wiring`] table, and hand
//! every publication to one [`Observer`] ([`Fanout`] shares it among several).
//!
//! [`ipc`] (cargo feature `ipc`, on by default) holds the pieces of the multi-process
//! executor: iceoryx2 domains, typed cross-process wires, the lockstep window protocol,
//! child supervision.

#[cfg(feature = "ipc")]
pub mod ipc;
pub mod let_ring;
mod lockstep;
mod observer;
mod realtime;
pub mod rta;
pub(crate) mod spsc;
pub mod stats;
mod sys;
mod wiring;

pub use lockstep::{BuildError, Injection, RunEnd, Runtime};
pub use observer::{Fanout, Observer};
pub use realtime::{
    BlockReport, RtConfig, RtExecutor, RtReport, SinkHandle, SourceHandle, StopHandle, ThreadReport,
};
pub use wiring::{Channel, Reader, Wiring};
