//! What connects a real-time executor to the world beyond its own blocks (another
//! process, a recorder): channels fed from outside by publication tick, and outputs
//! sent outside when they are written.
//!
//! A [`Link`] is handed to the executor ([`super::RtExecutor::set_link`]); each class
//! thread opens its own [`ClassLink`] from it, in that thread, before its first release
//! (iceoryx2's ports are not `Send`). At each release tick the class thread first
//! [`ClassLink::poll`]s: the link files every sample that arrived for the channels the
//! class reads from outside into the class's own LET ring of that channel (one ring per
//! channel and reading class: each has one writer), stamped with the publication tick
//! the producer gave it, and says how many releases each outside producer has completed
//! (so that a sample due at `t` and not there at `t` is a LET violation, and a producer
//! that wrote nothing is told from one that is late). After each release of one of its
//! blocks it hands the written outputs ([`ClassLink::output`]) and the completed count
//! ([`ClassLink::completed`]) to the link.

use super::shared::Shared;
use crate::msg::AnySlot;
use crate::time::Tick;
use std::sync::atomic::Ordering;

/// Opens one [`ClassLink`] per class thread.
pub trait Link: Send + Sync {
    /// Called in the class thread of `rate_hz`, which runs `blocks` (graph indices)
    /// and reads the outside channels `inputs`, before its first release.
    fn open(
        &self,
        rate_hz: u32,
        blocks: &[usize],
        inputs: &[usize],
    ) -> Result<Box<dyn ClassLink>, String>;
}

/// One class thread's connection.
pub trait ClassLink {
    /// Before the releases at tick `t`: hands everything that arrived to `inbox`.
    fn poll(&mut self, t: Tick, inbox: &mut Inbox<'_>);
    /// Block `block` wrote channel `ch`, published at `stamp`.
    fn output(&mut self, block: usize, ch: usize, stamp: Tick, slot: &dyn AnySlot);
    /// Block `block` has completed `releases` releases (its outputs were handed first).
    fn completed(&mut self, block: usize, releases: u64);
}

/// Where a [`ClassLink`] files what arrived.
pub struct Inbox<'a> {
    pub(super) shared: &'a Shared,
    /// (channel, ring) of every outside channel the class reads.
    pub(super) rings: &'a [(usize, usize)],
}

impl Inbox<'_> {
    /// Files a sample of outside channel `ch`, visible from its tick (`slot.tick()`).
    /// Samples of one channel must come in tick order. False: not a channel this class
    /// reads from outside, no tick, or the ring's oldest slot is still pinned.
    pub fn file(&mut self, ch: usize, slot: &dyn AnySlot) -> bool {
        let Some(tick) = slot.tick() else {
            return false;
        };
        let Some(&(_, ring)) = self.rings.iter().find(|(c, _)| *c == ch) else {
            return false;
        };
        self.shared.rings[ring].publish(tick, slot)
    }

    /// Outside producer block `block` has completed `releases` releases.
    pub fn completed(&mut self, block: usize, releases: u64) {
        if let Some(p) = self.shared.producers.get(block) {
            p.completed.fetch_max(releases, Ordering::AcqRel);
        }
    }

    /// `n` samples from outside were lost (a queue overflowed): the run is not
    /// reproducible.
    pub fn lost(&mut self, n: u64) {
        self.shared.link_lost.fetch_add(n, Ordering::Relaxed);
    }
}
