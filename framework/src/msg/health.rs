//! The standard health output of a block (`block.health`): the counters of samples it
//! rejected or repaired, so that sensor garbage shows up in recordings, replay
//! comparisons and CSV like any wire.
//!
//! A block declares its counters on its health port,
//! `const HEALTH: Out<Health> = Out::health(1, &[REJECTED_NAN.spec()]);`, and counts
//! through its [`Io`](crate::Io): `io.count(REJECTED_NAN)`. The executor keeps the
//! running totals; `health` is published, with the block's other outputs, at each
//! release where a counter grew. `dart blocks KIND` lists what `counts.i` means.

use super::Message;

/// Most counters one block may declare.
pub const MAX_COUNTERS: usize = 8;

/// Running totals of a block's health counters, `counts[i]` for the counter of index
/// `i` of its `health` port (the rest stay zero).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Message)]
#[repr(C)]
#[message(name = "Health")]
pub struct Health {
    pub counts: [u64; MAX_COUNTERS],
}
