//! The last [`POSE_HISTORY`] body poses with their publication ticks, for pairing a
//! gate detection with the pose at its capture instant (thesis 5.4).
//!
//! (5.4) insists that ψ_b^f and ψ_g^c (and, for 5.11-5.13, the whole body pose) come
//! from the same instant. A detection carries the `capture_tick` of its frame and
//! arrives 100-200 ms later; the mission planner keeps every pose sample it reads in
//! this ring and asks for the one whose tick is closest to `capture_tick`
//! ([`PoseRing::nearest`]; ties: the later sample), within a largest distance. A fixed
//! array, overwritten oldest first: no allocation, bounded memory whatever the input.
//! At the T265's 200 Hz the 64 samples cover 320 ms.

use crate::gate_endpoints::BodyPose;
use dart_framework::Tick;
use nalgebra::{UnitQuaternion, Vector3};

/// Pose samples kept.
pub const POSE_HISTORY: usize = 64;

/// A ring of the last [`POSE_HISTORY`] `(publication tick, pose)` samples.
#[derive(Clone, Debug)]
pub struct PoseRing {
    slots: [(Tick, BodyPose); POSE_HISTORY],
    /// Filled slots (at most [`POSE_HISTORY`]).
    len: usize,
    /// The slot the next sample goes to (the oldest one once full).
    next: usize,
}

impl Default for PoseRing {
    fn default() -> Self {
        Self::new()
    }
}

impl PoseRing {
    /// An empty ring.
    pub fn new() -> Self {
        let origin = BodyPose {
            p_fixed: Vector3::zeros(),
            q_fixed_body: UnitQuaternion::identity(),
        };
        Self {
            slots: [(0, origin); POSE_HISTORY],
            len: 0,
            next: 0,
        }
    }

    /// Samples kept.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Keeps `pose`, published at `tick`; once full, the oldest sample goes.
    pub fn push(&mut self, tick: Tick, pose: BodyPose) {
        if let Some(slot) = self.slots.get_mut(self.next) {
            *slot = (tick, pose);
        }
        self.next = (self.next + 1) % POSE_HISTORY;
        self.len = (self.len + 1).min(POSE_HISTORY);
    }

    /// The kept sample whose tick is closest to `capture` (ties: the later one), if it
    /// is at most `max_ticks` away.
    pub fn nearest(&self, capture: Tick, max_ticks: u64) -> Option<BodyPose> {
        let mut best: Option<(u64, Tick, BodyPose)> = None;
        // slots 0..len are the filled ones (the ring fills from slot 0)
        for (t, b) in self.slots.iter().take(self.len) {
            let d = t.abs_diff(capture);
            let better = match best {
                None => true,
                Some((bd, bt, _)) => d < bd || (d == bd && *t > bt),
            };
            if better {
                best = Some((d, *t, *b));
            }
        }
        best.filter(|(d, _, _)| *d <= max_ticks).map(|(_, _, b)| b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pose that names its tick: at x = tick.
    fn at(tick: Tick) -> BodyPose {
        BodyPose {
            p_fixed: Vector3::new(tick as f64, 0.0, 0.0),
            q_fixed_body: UnitQuaternion::identity(),
        }
    }

    fn tick_of(b: Option<BodyPose>) -> Option<Tick> {
        b.map(|b| b.p_fixed.x as Tick)
    }

    #[test]
    fn nearest_sample_within_the_window_ties_to_the_later() {
        let mut r = PoseRing::new();
        assert!(r.is_empty());
        assert_eq!(r.nearest(0, u64::MAX), None);
        for t in [10, 20, 30] {
            r.push(t, at(t));
        }
        assert_eq!(r.len(), 3);
        assert_eq!(tick_of(r.nearest(21, 5)), Some(20));
        assert_eq!(tick_of(r.nearest(29, 5)), Some(30));
        // 25 is 5 from both 20 and 30: the later
        assert_eq!(tick_of(r.nearest(25, 5)), Some(30));
        // before the first and after the last sample
        assert_eq!(tick_of(r.nearest(0, 10)), Some(10));
        assert_eq!(tick_of(r.nearest(40, 10)), Some(30));
        // outside the window: nothing
        assert_eq!(r.nearest(0, 9), None);
        assert_eq!(r.nearest(41, 10), None);
        assert_eq!(tick_of(r.nearest(20, 0)), Some(20));
    }

    #[test]
    fn a_full_ring_forgets_the_oldest() {
        let mut r = PoseRing::new();
        let n = POSE_HISTORY as Tick;
        for t in 0..n + 10 {
            r.push(t, at(t));
        }
        assert_eq!(r.len(), POSE_HISTORY);
        // the ten oldest samples were overwritten: the closest to tick 0 is now 10
        assert_eq!(tick_of(r.nearest(0, u64::MAX)), Some(10));
        assert_eq!(r.nearest(0, 9), None);
        assert_eq!(tick_of(r.nearest(5, 5)), Some(10));
        // every kept tick is found exactly
        for t in 10..n + 10 {
            assert_eq!(tick_of(r.nearest(t, 0)), Some(t));
        }
        assert_eq!(tick_of(r.nearest(1000, u64::MAX)), Some(n + 9));
    }
}
