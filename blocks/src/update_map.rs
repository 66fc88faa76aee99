//! The mission map and its `updateMap()` (thesis 5.6, Fig. 5.6, eq. 5.15): per gate id,
//! the gate's position, its endpoints E1, E2 and crossing heading ψ_d, all in the fixed
//! frame (x horizontal, y altitude up, z from the origin marker towards the drone), as
//! computed by [`crate::gate_endpoints`].
//!
//! This is a library type used by the `planner_core` block (5.6.1); it is not a block.
//!
//! # updateMap (Fig. 5.6)
//! For each gate of the current frame (the thesis's *gateContainer*):
//! * an id not in the map is inserted (an empty map thus receives every gate);
//! * an id in the map is compared with the stored entry by (5.15),
//!   d = |p_current − p_old| < η: if d < η the old entry is **kept** (this is what
//!   keeps the trajectory from being recomputed on every frame's noise), otherwise it
//!   is **replaced** and its `revision` is incremented so that the supervisor
//!   recomputes its segment.
//!
//! # Confirmation (an extension, `confirm`)
//! A small tag far away is often solved with the other attitude of the planar pose
//! ambiguity (docs/vision.md): its heading jumps by twice its angle to the line of
//! sight, its endpoints by tens of centimetres, and (5.15) would replace the entry and
//! restart the segment on each such frame. With `confirm` = k > 1, an entry is replaced
//! only after k consecutive detections that are all ≥ η from it and < η from one
//! another (the first of the run is the *pending* entry); a detection within η of the
//! stored entry clears the run. The replacement is the latest detection of the run.
//! k = 1 (the default of [`MissionMap::new`]) is the thesis's rule exactly.
//!
//! # The distance of (5.15)
//! The thesis writes a vector inequality d⃗ < η⃗. Two readings are offered ([`Norm`]):
//! * [`Norm::Euclidean`] (default): d = ‖Δ‖₂, one threshold in metres, independent of
//!   the axes' orientation;
//! * [`Norm::PerAxis`]: the componentwise reading, keep iff |Δx|, |Δy|, |Δz| are all < η,
//!   i.e. d = ‖Δ‖∞.
//!
//! "Position" is taken as the three points that define the crossing: the gate centre,
//! E1 and E2; d is the largest of their three displacements. A translation moves all
//! three equally, so then d = |Δp_gate| exactly as (5.15) reads; a pure change of the
//! gate's heading δ (which moves no centre) moves E_i by 2‖O_i‖ sin(δ/2) and is caught
//! too. Equality (d = η) replaces, as the thesis's strict `<` says.
//!
//! # Storage
//! The thesis uses `std::map` keyed by id. Here a fixed array of [`MAP_CAPACITY`]
//! entries kept sorted by id (binary search, ordered iteration like a `BTreeMap`): no
//! allocation ever, deterministic order. A new id when the map is full is refused
//! ([`Update::Full`]) and counted.
//!
//! # Safe behaviour
//! Non-finite entries are refused ([`Update::Rejected`]) and counted; the map is unchanged.

use crate::gate_endpoints::GateEndpoints;
use nalgebra::Vector3;

/// Number of gates the map holds.
pub const MAP_CAPACITY: usize = 16;

/// The distance used by (5.15).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Norm {
    /// ‖Δ‖₂.
    #[default]
    Euclidean,
    /// ‖Δ‖∞: the componentwise comparison.
    PerAxis,
}

impl Norm {
    /// Parses the `planner_core` parameter text.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "euclidean" => Some(Self::Euclidean),
            "per_axis" => Some(Self::PerAxis),
            _ => None,
        }
    }

    fn of(self, v: &Vector3<f64>) -> f64 {
        match self {
            Self::Euclidean => v.norm(),
            Self::PerAxis => v.amax(),
        }
    }
}

/// One gate of the map.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GateEntry {
    pub id: u32,
    /// Endpoints, heading and position, fixed frame.
    pub gate: GateEndpoints,
    /// 0 when inserted, +1 at each replacement.
    pub revision: u32,
    /// First detection of the current run of differing ones, and the run's length.
    pending: GateEndpoints,
    pending_count: u32,
}

/// What [`MissionMap::update`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Update {
    Inserted,
    /// d < η: the stored entry was kept.
    Kept,
    /// d ≥ η: the entry was replaced (revision + 1).
    Replaced,
    /// d ≥ η, not yet confirmed (`confirm` > 1): the stored entry is kept.
    Pending,
    /// A new id and no room: nothing stored.
    Full,
    /// Non-finite values: nothing stored.
    Rejected,
}

/// The mission map: gates by id, ordered, fixed capacity.
#[derive(Clone, Debug)]
pub struct MissionMap {
    entries: [GateEntry; MAP_CAPACITY],
    len: usize,
    /// η of (5.15), m.
    pub eta: f64,
    pub norm: Norm,
    /// Consecutive differing detections needed to replace an entry (>= 1).
    pub confirm: u32,
    /// New ids refused because the map was full.
    pub full_count: u64,
    /// Non-finite entries refused.
    pub rejected_count: u64,
}

fn finite(g: &GateEndpoints) -> bool {
    g.e1_fixed
        .iter()
        .chain(g.e2_fixed.iter())
        .chain(g.p_gate_fixed.iter())
        .all(|c| c.is_finite())
        && g.psi_d.is_finite()
        && g.psi_gate_cam.is_finite()
}

impl MissionMap {
    /// An empty map with threshold `eta` (m) and the distance `norm`.
    pub fn new(eta: f64, norm: Norm) -> Self {
        Self {
            entries: [GateEntry::default(); MAP_CAPACITY],
            len: 0,
            eta,
            norm,
            confirm: 1,
            full_count: 0,
            rejected_count: 0,
        }
    }

    /// The map with `confirm` consecutive differing detections to replace an entry.
    pub fn confirming(self, confirm: u32) -> Self {
        Self {
            confirm: confirm.max(1),
            ..self
        }
    }

    /// d of (5.15) between two versions of a gate (see the module doc).
    pub fn distance(&self, old: &GateEndpoints, new: &GateEndpoints) -> f64 {
        let n = self.norm;
        n.of(&(new.p_gate_fixed - old.p_gate_fixed))
            .max(n.of(&(new.e1_fixed - old.e1_fixed)))
            .max(n.of(&(new.e2_fixed - old.e2_fixed)))
    }

    /// updateMap for one gate of the current frame: insert, keep or replace (5.15).
    pub fn update(&mut self, id: u32, gate: &GateEndpoints) -> Update {
        if !finite(gate) {
            self.rejected_count += 1;
            return Update::Rejected;
        }
        match self.position(id) {
            Ok(i) => {
                let Some(e) = self.entries.get(i).copied() else {
                    return Update::Rejected;
                };
                // (5.15): keep iff d < η
                let keep = self.distance(&e.gate, gate) < self.eta;
                let continues_run =
                    e.pending_count > 0 && self.distance(&e.pending, gate) < self.eta;
                let (confirm, Some(slot)) = (self.confirm.max(1), self.entries.get_mut(i)) else {
                    return Update::Rejected;
                };
                if keep {
                    slot.pending_count = 0;
                    return Update::Kept;
                }
                if continues_run {
                    slot.pending_count += 1;
                } else {
                    slot.pending = *gate;
                    slot.pending_count = 1;
                }
                if slot.pending_count >= confirm {
                    slot.gate = *gate;
                    slot.revision = slot.revision.wrapping_add(1);
                    slot.pending_count = 0;
                    Update::Replaced
                } else {
                    Update::Pending
                }
            }
            Err(i) => {
                if self.len >= MAP_CAPACITY {
                    self.full_count += 1;
                    return Update::Full;
                }
                // shift the tail right by one to keep the ids sorted
                self.entries.copy_within(i..self.len, i + 1);
                if let Some(slot) = self.entries.get_mut(i) {
                    *slot = GateEntry {
                        id,
                        gate: *gate,
                        ..GateEntry::default()
                    };
                }
                self.len += 1;
                Update::Inserted
            }
        }
    }

    fn position(&self, id: u32) -> Result<usize, usize> {
        self.entries[..self.len].binary_search_by_key(&id, |e| e.id)
    }

    /// searchGateInMap (Fig. 5.7).
    pub fn contains(&self, id: u32) -> bool {
        self.position(id).is_ok()
    }

    /// getElementByMap (Fig. 5.7).
    pub fn get(&self, id: u32) -> Option<&GateEntry> {
        self.position(id).ok().and_then(|i| self.entries.get(i))
    }

    /// The entries in increasing id order.
    pub fn iter(&self) -> impl Iterator<Item = &GateEntry> {
        self.entries[..self.len].iter()
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn clear(&mut self) {
        self.len = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gate_at(p: Vector3<f64>, psi_d: f64) -> GateEndpoints {
        let n = Vector3::new(libm::sin(psi_d), 0.0, libm::cos(psi_d));
        GateEndpoints {
            e1_fixed: p + n,
            e2_fixed: p - n,
            psi_d,
            p_gate_fixed: p,
            psi_gate_cam: 0.0,
        }
    }

    #[test]
    fn confirm_ignores_isolated_flips_and_follows_a_real_move() {
        let mut m = MissionMap::new(0.3, Norm::Euclidean);
        m.confirm = 3;
        let p = Vector3::new(0.0, 1.0, -5.0);
        let good = gate_at(p, 0.0);
        // a flipped heading: same centre, endpoints 2 sin(0.3) = 0.59 m away
        let flip = gate_at(p, 0.6);
        assert_eq!(m.update(0, &good), Update::Inserted);
        // flip, flip, good, flip: never three in a row, never replaced
        for (g, want) in [
            (flip, Update::Pending),
            (flip, Update::Pending),
            (good, Update::Kept),
            (flip, Update::Pending),
            (good, Update::Kept),
        ] {
            assert_eq!(m.update(0, &g), want);
        }
        assert_eq!(m.get(0).unwrap().revision, 0);
        // a flip then two different moves: runs restart, no replacement
        let far = gate_at(p + Vector3::new(1.0, 0.0, 0.0), 0.0);
        assert_eq!(m.update(0, &flip), Update::Pending);
        assert_eq!(m.update(0, &far), Update::Pending);
        assert_eq!(m.update(0, &far), Update::Pending);
        // the third consistent one replaces, with the latest
        let far2 = gate_at(p + Vector3::new(1.05, 0.0, 0.0), 0.0);
        assert_eq!(m.update(0, &far2), Update::Replaced);
        let e = m.get(0).unwrap();
        assert_eq!((e.revision, e.gate.p_gate_fixed), (1, far2.p_gate_fixed));
        // confirm 1 is the thesis: the first differing detection replaces
        let mut t = MissionMap::new(0.3, Norm::Euclidean);
        t.update(0, &good);
        assert_eq!(t.update(0, &flip), Update::Replaced);
    }

    #[test]
    fn insert_keep_replace_at_the_threshold() {
        let mut m = MissionMap::new(0.25, Norm::Euclidean);
        let p = Vector3::new(1.0, 1.0, 1.0);
        assert_eq!(m.update(3, &gate_at(p, 0.0)), Update::Inserted);
        // just under η: kept, the stored value is the old one
        let under = gate_at(p + Vector3::new(0.0, 0.0, 0.249), 0.0);
        assert_eq!(m.update(3, &under), Update::Kept);
        assert_eq!(m.get(3).unwrap().gate.p_gate_fixed, p);
        assert_eq!(m.get(3).unwrap().revision, 0);
        // exactly η (1.25 − 1.0 = 0.25 exactly): d < η is false, replaced
        let at = gate_at(p + Vector3::new(0.25, 0.0, 0.0), 0.0);
        assert_eq!(m.update(3, &at), Update::Replaced);
        assert_eq!(m.get(3).unwrap().gate, at);
        assert_eq!(m.get(3).unwrap().revision, 1);
        // Euclidean: (0.2, 0.2, 0) has norm 0.283 > 0.25 although each axis < 0.25
        let diag = gate_at(at.p_gate_fixed + Vector3::new(0.2, 0.2, 0.0), 0.0);
        assert_eq!(m.update(3, &diag), Update::Replaced);
        assert_eq!(m.get(3).unwrap().revision, 2);
        assert_eq!(m.len(), 1);
    }

    #[test]
    fn per_axis_reading_of_5_15() {
        let mut m = MissionMap::new(0.25, Norm::PerAxis);
        let p = Vector3::new(1.0, 1.0, 1.0);
        m.update(1, &gate_at(p, 0.0));
        let diag = gate_at(p + Vector3::new(0.2, 0.2, -0.2), 0.0);
        assert_eq!(m.update(1, &diag), Update::Kept);
        let one_axis = gate_at(p + Vector3::new(0.0, -0.25, 0.0), 0.0);
        assert_eq!(m.update(1, &one_axis), Update::Replaced);
    }

    #[test]
    fn heading_change_moves_the_endpoints() {
        let mut m = MissionMap::new(0.1, Norm::Euclidean);
        let p = Vector3::new(0.0, 1.0, -2.0);
        m.update(7, &gate_at(p, 0.0));
        // 0.05 rad: endpoints move 2 sin(0.025) = 0.05 m < 0.1: kept
        assert_eq!(m.update(7, &gate_at(p, 0.05)), Update::Kept);
        // 0.2 rad: 2 sin(0.1) = 0.1997 m ≥ 0.1: replaced, centre unchanged
        let d = m.distance(&m.get(7).unwrap().gate, &gate_at(p, 0.2));
        assert!((d - 2.0 * libm::sin(0.1f64)).abs() < 1e-12);
        assert_eq!(m.update(7, &gate_at(p, 0.2)), Update::Replaced);
    }

    #[test]
    fn ordered_by_id_and_bounded() {
        let mut m = MissionMap::new(0.1, Norm::Euclidean);
        for id in [9u32, 2, 14, 0, 5] {
            assert_eq!(
                m.update(id, &gate_at(Vector3::new(id as f64, 0.0, 0.0), 0.0)),
                Update::Inserted
            );
        }
        let ids: Vec<u32> = m.iter().map(|e| e.id).collect();
        assert_eq!(ids, vec![0, 2, 5, 9, 14]);
        assert_eq!(m.get(9).unwrap().gate.p_gate_fixed.x, 9.0);
        assert!(m.contains(14) && !m.contains(3));
        for id in 100..100 + (MAP_CAPACITY as u32 - 5) {
            assert_eq!(
                m.update(id, &gate_at(Vector3::zeros(), 0.0)),
                Update::Inserted
            );
        }
        assert_eq!(m.len(), MAP_CAPACITY);
        assert_eq!(m.update(50, &gate_at(Vector3::zeros(), 0.0)), Update::Full);
        assert_eq!(m.full_count, 1);
        assert!(!m.contains(50));
        // existing ids still update when full
        assert_eq!(
            m.update(0, &gate_at(Vector3::new(5.0, 0.0, 0.0), 0.0)),
            Update::Replaced
        );
        let ids: Vec<u32> = m.iter().map(|e| e.id).collect();
        let mut sorted = ids.clone();
        sorted.sort();
        assert_eq!(ids, sorted);
    }

    #[test]
    fn non_finite_is_refused() {
        let mut m = MissionMap::new(0.1, Norm::Euclidean);
        let mut g = gate_at(Vector3::zeros(), 0.0);
        g.e2_fixed.z = f64::NAN;
        assert_eq!(m.update(1, &g), Update::Rejected);
        assert!(m.is_empty());
        assert_eq!(m.rejected_count, 1);
    }
}
